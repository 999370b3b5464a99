"""The paper's observability-based DP guidance on the lab map: W_obs = 0 vs 1.5, seeds, ratios, horizons.

Paper settings: 1000 particles, P0 = diag(0.1^2, 0.1^2, (2 deg)^2), 100 nT noise, actions
[-45, -22, 0, 22, 45] deg/s, 5-step horizon, W_goal = 1, start (-2, 0.5), goal (2, 2.5).

Writes to --out:
  lab_dp_single.png   paths over the map and covariance trace over time (seed 0; the paper's figures)
  lab_dp_seeds.png    mean covariance trace over time with a 95 % band, over --runs paired seeds
  lab_dp_ratios.png   mean +- std of the time-averaged trace per W_obs/W_goal ratio (--sweep-runs runs each)
  lab_dp_horizons.png relative trace reduction vs W_obs = 0 per horizon (pruned DP beyond 6 steps),
                      W_obs = 1.5 alone and with the paper's hybrid rule
  lab_dp.json         every number printed
Figures averaged over time use a common window: the first T steps that every compared run has.

Run: MPLBACKEND=Agg python examples/paper/lab_dp.py --out out/lab_dp [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy import stats
from tqdm import tqdm

import magopt as mo
from magopt import plot
from magopt.estimation.particle_filter import ParticleFilter
from magopt.guidance.planners.dp import DPPlanner
from magopt.sim.closed_loop import simulate
from magopt.sim.run import Run

START = (-2.0, 0.5, 0.0)
GOAL = (2.0, 2.5)
ACTIONS = (-45.0, -22.0, 0.0, 22.0, 45.0)
STEPS = 300
HYBRID = 0.01  # m^2, the hybrid rule's covariance-trace threshold (half the trace of P0)


def problem(w_obs: float, horizon: int) -> mo.GuidanceProblem:
    return mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=GOAL, w_goal=1.0, w_obs=w_obs,
                              horizon=horizon, sigma=100.0)


def one_run(task: tuple) -> Run:
    """One closed loop: ``(w_obs, horizon, seed)`` or ``(w_obs, horizon, seed, hybrid_cov_trace)``."""
    w_obs, horizon, seed = task[:3]
    hybrid = task[3] if len(task) > 3 else None
    prob = problem(w_obs, horizon)
    pf = ParticleFilter(prob.map, prob.vehicle, n=1000, sigma=100.0)
    dp = DPPlanner(prob, actions_deg=ACTIONS, hybrid_cov_trace=hybrid)
    return simulate(prob, dp, pf, start=START, steps=STEPS, rng=seed)


def run_all(tasks: list[tuple], workers: int, desc: str) -> list[Run]:
    if workers <= 1:
        return [one_run(t) for t in tqdm(tasks, desc=desc)]
    with ProcessPoolExecutor(workers) as ex:
        return list(tqdm(ex.map(one_run, tasks, chunksize=4), total=len(tasks), desc=desc))


def window(runs: list[Run]) -> int:
    return min(r.steps for r in runs)


def paired(a: list[Run], b: list[Run]) -> dict[str, float]:
    """Compare two paired groups over their common window (b relative to a)."""
    T = min(window(a), window(b))
    ta = np.array([r.summary(window=T)["mean_cov_trace"] for r in a])
    tb = np.array([r.summary(window=T)["mean_cov_trace"] for r in b])
    ra = np.array([r.summary(window=T)["rmse"] for r in a])
    rb = np.array([r.summary(window=T)["rmse"] for r in b])
    d = tb - ta
    return {
        "window_steps": T,
        "trace_a": float(ta.mean()),
        "trace_b": float(tb.mean()),
        "rel_change": float(d.mean() / ta.mean()),
        "diff_ci95": float(1.96 * d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else math.nan,
        "p_ttest": float(stats.ttest_rel(tb, ta).pvalue) if d.size > 1 else math.nan,
        "p_wilcoxon": float(stats.wilcoxon(tb, ta).pvalue) if d.size > 1 and np.any(d != 0) else math.nan,
        "rmse_a": float(ra.mean()),
        "rmse_b": float(rb.mean()),
        "reached_a": float(np.mean([r.reached for r in a])),
        "reached_b": float(np.mean([r.reached for r in b])),
        "steps_a": float(np.mean([r.steps for r in a])),
        "steps_b": float(np.mean([r.steps for r in b])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/lab_dp", help="output folder")
    ap.add_argument("--runs", type=int, default=50, help="paired seeds for W_obs = 0 vs 1.5")
    ap.add_argument("--sweep-runs", type=int, default=20, help="runs per ratio in the sweep")
    ap.add_argument("--horizons", default="3,5,8", help="horizons for the horizon study")
    ap.add_argument("--horizon-runs", type=int, default=30, help="paired seeds per horizon")
    ap.add_argument("--workers", type=int, default=2, help="worker processes")
    ap.add_argument("--quick", action="store_true", help="small counts (a smoke run)")
    args = ap.parse_args()
    if args.quick:
        args.runs, args.sweep_runs, args.horizon_runs, args.horizons = 6, 4, 4, "3,5,8"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, object] = {}
    m = mo.maps.builtin("lab")

    # 1. single runs (the paper's figures)
    single = [one_run((0.0, 5, 0)), one_run((1.5, 5, 0))]
    plot.run_comparison(m, single, ["W_obs = 0", "W_obs = 1.5"], out / "lab_dp_single.png",
                        title="DP guidance on lab, seed 0")
    results["single_seed0"] = {lab: r.summary() for lab, r in zip(("w0", "w1.5"), single, strict=True)}

    # 2. paired seeds
    seeds = list(range(args.runs))
    r0 = run_all([(0.0, 5, s) for s in seeds], args.workers, "W_obs=0")
    r1 = run_all([(1.5, 5, s) for s in seeds], args.workers, "W_obs=1.5")
    T = min(window(r0), window(r1))
    cut = {"W_obs = 0 (H=5)": [_cut(r, T) for r in r0], "W_obs = 1.5 (H=5)": [_cut(r, T) for r in r1]}
    plot.covariance_traces(cut, out / "lab_dp_seeds.png")
    cmp5 = paired(r0, r1)
    results["paired_h5"] = cmp5
    print(f"\nlab, horizon 5, {len(seeds)} paired seeds, common window {cmp5['window_steps']} steps")
    print(f"  mean cov trace  W_obs=0: {cmp5['trace_a']:.4f} m^2   W_obs=1.5: {cmp5['trace_b']:.4f} m^2 "
          f"({100 * cmp5['rel_change']:+.1f} %, paired t p={cmp5['p_ttest']:.2g}, Wilcoxon p={cmp5['p_wilcoxon']:.2g})")
    print(f"  RMSE            W_obs=0: {cmp5['rmse_a']:.3f} m      W_obs=1.5: {cmp5['rmse_b']:.3f} m "
          "(paper hardware run: 0.32 m without, 0.23 m with guidance)")
    print(f"  goal reached    W_obs=0: {100 * cmp5['reached_a']:.0f} %  W_obs=1.5: {100 * cmp5['reached_b']:.0f} %"
          f"   mean steps {cmp5['steps_a']:.1f} vs {cmp5['steps_b']:.1f}")

    # 3. ratio sweep
    ratios = [0.0, 0.5, 1.0, 1.5, 2.0]
    sweep = {w: run_all([(w, 5, 1000 + s) for s in range(args.sweep_runs)], args.workers, f"ratio {w}")
             for w in ratios}
    Ts = min(window(v) for v in sweep.values())
    means, stds, rows = [], [], {}
    for w, runs in sweep.items():
        tr = np.array([r.summary(window=Ts)["mean_cov_trace"] for r in runs])
        means.append(float(tr.mean()))
        stds.append(float(tr.std(ddof=1)) if tr.size > 1 else 0.0)
        rows[str(w)] = {"mean_trace": means[-1], "std_trace": stds[-1],
                        "reached": float(np.mean([r.reached for r in runs])),
                        "rmse": float(np.mean([r.summary(window=Ts)["rmse"] for r in runs]))}
    plot.bars([f"{w:g}" for w in ratios], means, stds, "mean trace of position covariance [m$^2$]",
              out / "lab_dp_ratios.png", xlabel="W_obs / W_goal",
              title=f"DP, H=5, {args.sweep_runs} runs per ratio, first {Ts} steps")
    results["ratio_sweep"] = {"window_steps": Ts, "rows": rows}
    print(f"\nratio sweep (H=5, {args.sweep_runs} runs each, common window {Ts} steps)")
    print(f"  {'ratio':>5} {'mean trace':>11} {'std':>8} {'reached':>8} {'rmse':>6}")
    for w in ratios:
        r = rows[str(w)]
        print(f"  {w:>5g} {r['mean_trace']:>11.4f} {r['std_trace']:>8.4f} {100 * r['reached']:>7.0f}% "
              f"{r['rmse']:>6.3f}")

    # 4. horizons: W_obs = 1.5 alone, and with the paper's hybrid rule (information term off while
    #    the belief's covariance trace is below HYBRID m^2)
    hs = [int(h) for h in args.horizons.split(",")]
    hres: dict[str, dict[int, dict[str, float]]] = {"w1.5": {}, "w1.5+hybrid": {}}
    for h in hs:
        sd = [2000 + s for s in range(args.horizon_runs)]
        a = run_all([(0.0, h, s) for s in sd], args.workers, f"H={h} W=0")
        b = run_all([(1.5, h, s) for s in sd], args.workers, f"H={h} W=1.5")
        c = run_all([(1.5, h, s, HYBRID) for s in sd], args.workers, f"H={h} W=1.5 hybrid")
        for key, runs in (("w1.5", b), ("w1.5+hybrid", c)):
            hres[key][h] = paired(a, runs)
            hres[key][h]["plan_ms"] = float(np.mean([np.mean(r.plan_time) for r in runs]) * 1e3)
    results["horizons"] = {k: {str(h): v for h, v in d.items()} for k, d in hres.items()}
    print(f"\nbenefit vs horizon ({args.horizon_runs} paired seeds each; hybrid: info term off while the "
          f"covariance trace < {HYBRID} m^2)")
    print(f"  {'variant':>12} {'H':>3} {'window':>6} {'trace 0':>8} {'trace W':>8} {'change':>8} {'p (t)':>8} "
          f"{'rmse 0':>7} {'rmse W':>7} {'reached 0/W':>12} {'ms/plan':>8}")
    for key, d in hres.items():
        for h, v in d.items():
            print(f"  {key:>12} {h:>3} {v['window_steps']:>6} {v['trace_a']:>8.4f} {v['trace_b']:>8.4f} "
                  f"{100 * v['rel_change']:>+7.1f}% {v['p_ttest']:>8.2g} {v['rmse_a']:>7.3f} {v['rmse_b']:>7.3f} "
                  f"{100 * v['reached_a']:>5.0f}/{100 * v['reached_b']:<5.0f}% {v['plan_ms']:>8.2f}")
    plt = plot.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    width = 0.38
    xs = np.arange(len(hs))
    for i, (key, d) in enumerate(hres.items()):
        red = [-100 * d[h]["rel_change"] for h in hs]
        err = [100 * d[h]["diff_ci95"] / d[h]["trace_a"] for h in hs]
        bars = ax.bar(xs + (i - 0.5) * width, red, width, yerr=err, capsize=3, label=key)
        for rect, h in zip(bars, hs, strict=True):
            ax.annotate(f"{100 * d[h]['reached_b']:.0f}%", (rect.get_x() + rect.get_width() / 2, rect.get_height()),
                        ha="center", va="bottom", fontsize=7)
    ax.set_xticks(xs, [str(h) for h in hs])
    ax.set_xlabel("horizon [steps] (labels: goal reached)")
    ax.set_ylabel("trace reduction vs W_obs = 0 [%]")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", alpha=0.3)
    plot.save(fig, out / "lab_dp_horizons.png")

    (out / "lab_dp.json").write_text(json.dumps(results, indent=2, default=float))
    print(f"\nwrote {out}/lab_dp_*.png and lab_dp.json")


def _cut(run: Run, T: int) -> Run:
    """A view of a run restricted to its first T steps (for plots over a common window)."""
    import dataclasses

    return dataclasses.replace(
        run, truth=run.truth[: T + 1], estimate=run.estimate[: T + 1], cov_trace=run.cov_trace[: T + 1],
        entropy=run.entropy[: T + 1], error=run.error[: T + 1], omega=run.omega[:T], plan_time=run.plan_time[:T],
        status=run.status[:T], measured=run.measured[: T + 1], z=run.z[: T + 1],
    )


if __name__ == "__main__":
    main()
