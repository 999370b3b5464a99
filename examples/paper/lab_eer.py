"""The paper's EER guidance on the lab map: paths, entropy over time, paired seeds, ratios, depth 3.

Paper settings: 1000 particles, P0 = diag(0.1^2, 0.1^2, (2 deg)^2), 100 nT noise, actions
[-40, -20, 0, 20, 40] deg/s, the belief on the map's 0.25 m cells, W_goal = 1, start
(-2, 0.5), goal (2, 2.5). Each action is scored over an arc of five 5 cm steps (one cell)
that turns at its first step and then holds the heading; see magopt.guidance.planners.eer.

Sign convention: the entropy reduction of a run is H(start) - H(end), the belief's position
entropy in nats (the particle filter's histogram on the 0.25 m cells). Positive means the
belief ended more certain than it started. Here it is usually negative: the paper's P0 is
tighter than one cell-and-a-half and process noise spreads the belief on the way, so the
entropy grows; what guidance buys is that it grows less (a larger, less negative reduction).

Writes to --out:
  lab_eer_single.png     paths over the map with and without the EER term (seed 0) and the trace
  lab_eer_entropy.png    entropy of the belief over time for those two runs (the paper's figure)
  lab_eer_seeds.png      mean entropy over time with a 95 % band over the paired seeds
  lab_eer_ratios.png     total entropy reduction (mean +- 1 std) per W_obs/W_goal, --ratio-runs each
  lab_eer.json           every number printed

Acceptance (also a slow test, tests/test_paper_eer.py): over --runs paired seeds the EER
planner's (W_obs = 1.5) total entropy reduction is larger than the W_obs = 0 planner's
(paired t-test p < 0.05) and it reaches the goal in >= 95 % of runs; the depth-3 planner is
compared with depth 1 on the same seeds and reported either way.

Run: MPLBACKEND=Agg python examples/paper/lab_eer.py --out out/lab_eer [--quick] [--filter grid]
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

import magopt as mo
from magopt import plot
from magopt.estimation.grid_filter import GridFilter
from magopt.estimation.particle_filter import ParticleFilter
from magopt.experiments.stats import paired_test
from magopt.guidance.planners.eer import EERPlanner
from magopt.sim.closed_loop import simulate
from magopt.sim.run import Run

START = (-2.0, 0.5, 0.0)
GOAL = (2.0, 2.5)
ACTIONS = (-40.0, -20.0, 0.0, 20.0, 40.0)
STEPS = 400
W_OBS = 1.5


def problem(w_obs: float) -> mo.GuidanceProblem:
    return mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=GOAL, w_goal=1.0, w_obs=w_obs, sigma=100.0)


def one_run(task: tuple) -> Run:
    """One closed loop: ``(w_obs, depth, seed, filter)``, filter ``"particle"`` or ``"grid"``.

    Depth ``d > 1`` looks ``d`` arcs of 5 steps ahead (the horizon is ``5 d`` steps, one arc per decision).
    """
    w_obs, depth, seed, kind = task[:4]
    prob = problem(w_obs).with_(horizon=5 * depth)
    if kind == "grid":
        filt = GridFilter(prob.map, prob.vehicle, sigma=100.0)
    else:
        filt = ParticleFilter(prob.map, prob.vehicle, n=1000, sigma=100.0)
    planner = EERPlanner(prob, actions_deg=ACTIONS, depth=depth)
    return simulate(prob, planner, filt, start=START, steps=STEPS, rng=seed)


def run_all(tasks: list[tuple], workers: int, desc: str) -> list[Run]:
    if workers <= 1:
        return [one_run(t) for t in tqdm(tasks, desc=desc)]
    with ProcessPoolExecutor(workers) as ex:
        return list(tqdm(ex.map(one_run, tasks, chunksize=2), total=len(tasks), desc=desc))


def reductions(runs: list[Run]) -> np.ndarray:
    return np.array([r.summary()["entropy_reduction"] for r in runs])


def compare(a: list[Run], b: list[Run]) -> dict[str, float]:
    """Paired comparison of the total entropy reduction of b against a (same seeds)."""
    ea, eb = reductions(a), reductions(b)
    t = paired_test(eb, ea)
    return {
        "n": t.n,
        "reduction_a": float(ea.mean()),
        "reduction_b": float(eb.mean()),
        "mean_difference": t.mean_difference,
        "ci95_low": t.low,
        "ci95_high": t.high,
        "p_ttest": t.t_pvalue,
        "p_wilcoxon": t.wilcoxon_pvalue,
        "reached_a": float(np.mean([r.reached for r in a])),
        "reached_b": float(np.mean([r.reached for r in b])),
        "steps_a": float(np.mean([r.steps for r in a])),
        "steps_b": float(np.mean([r.steps for r in b])),
        "rmse_a": float(np.mean([r.summary()["rmse"] for r in a])),
        "rmse_b": float(np.mean([r.summary()["rmse"] for r in b])),
        "plan_ms_a": float(np.mean([np.mean(r.plan_time) for r in a]) * 1e3),
        "plan_ms_b": float(np.mean([np.mean(r.plan_time) for r in b]) * 1e3),
    }


def show(title: str, c: dict[str, float], la: str, lb: str) -> None:
    print(f"\n{title} ({c['n']} paired seeds)")
    print(f"  total entropy reduction  {la}: {c['reduction_a']:+.3f}   {lb}: {c['reduction_b']:+.3f} nats   "
          f"difference {c['mean_difference']:+.3f} [{c['ci95_low']:+.3f}, {c['ci95_high']:+.3f}] "
          f"(paired t p={c['p_ttest']:.2g}, Wilcoxon p={c['p_wilcoxon']:.2g})")
    print(f"  goal reached             {la}: {100 * c['reached_a']:.0f} %   {lb}: {100 * c['reached_b']:.0f} %   "
          f"mean steps {c['steps_a']:.1f} vs {c['steps_b']:.1f}")
    print(f"  RMSE                     {la}: {c['rmse_a']:.3f} m   {lb}: {c['rmse_b']:.3f} m   "
          f"plan time {c['plan_ms_a']:.2f} vs {c['plan_ms_b']:.2f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/lab_eer", help="output folder")
    ap.add_argument("--runs", type=int, default=50, help="paired seeds for W_obs = 0 vs 1.5 and depth 3 vs 1")
    ap.add_argument("--ratio-runs", type=int, default=20, help="runs per ratio in the bar chart (paper: 20)")
    ap.add_argument("--ratios", default="0,0.5,1,1.5,2", help="W_obs/W_goal ratios of the bar chart")
    ap.add_argument("--filter", choices=("particle", "grid"), default="particle", help="the closed loop's filter")
    ap.add_argument("--no-depth3", action="store_true", help="skip the depth-3 comparison (the slow part)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes")
    ap.add_argument("--quick", action="store_true", help="small counts (a smoke run)")
    args = ap.parse_args()
    if args.quick:
        args.runs, args.ratio_runs = 6, 4
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    m = mo.maps.builtin("lab")
    kind = args.filter
    results: dict[str, object] = {"filter": kind,
                                  "sign": "entropy reduction = H(start) - H(end), nats"}
    print("entropy reduction = H(start) - H(end) of the belief's position entropy, nats "
          "(positive: more certain at the end)")

    # 1. the paper's single-run figures
    single = [one_run((0.0, 1, 0, kind)), one_run((W_OBS, 1, 0, kind))]
    labels = ["W_obs = 0", f"W_obs = {W_OBS:g} (EER)"]
    plot.run_comparison(m, single, labels, out / "lab_eer_single.png", title=f"EER guidance on lab, seed 0 ({kind})")
    plot.entropies({lab: [r] for lab, r in zip(labels, single, strict=True)}, out / "lab_eer_entropy.png")
    results["single_seed0"] = {lab: r.summary() for lab, r in zip(("w0", f"w{W_OBS:g}"), single, strict=True)}

    # 2. acceptance: paired seeds, W_obs = 0 vs 1.5, depth 1
    seeds = list(range(args.runs))
    r0 = run_all([(0.0, 1, s, kind) for s in seeds], args.workers, "W_obs=0")
    r1 = run_all([(W_OBS, 1, s, kind) for s in seeds], args.workers, f"W_obs={W_OBS:g}")
    acc = compare(r0, r1)
    acc["passed"] = bool(acc["mean_difference"] > 0 and acc["p_ttest"] < 0.05 and acc["reached_b"] >= 0.95)
    results["acceptance"] = acc
    show("lab, depth 1: EER (W_obs = 1.5) vs W_obs = 0", acc, "W_obs=0", "EER")
    print(f"  acceptance (difference > 0, p < 0.05, goal reached >= 95 %): {'PASS' if acc['passed'] else 'FAIL'}")
    T = min(min(r.entropy.size for r in r0), min(r.entropy.size for r in r1))
    plot.entropies({"W_obs = 0": r0, f"W_obs = {W_OBS:g}": r1}, out / "lab_eer_seeds.png")
    results["entropy_common_window_steps"] = T - 1

    # 3. depth 3 vs depth 1 on the same seeds
    if not args.no_depth3:
        r3 = run_all([(W_OBS, 3, s, kind) for s in seeds], args.workers, "depth 3")
        d3 = compare(r1, r3)
        results["depth3_vs_depth1"] = d3
        show("lab, W_obs = 1.5: depth 3 vs depth 1", d3, "depth 1", "depth 3")
        d30 = compare(r0, r3)
        results["depth3_vs_w0"] = d30
        show("lab: depth 3 (W_obs = 1.5) vs W_obs = 0", d30, "W_obs=0", "depth 3")

    # 4. the paper's bar chart: total entropy reduction per ratio
    ratios = [float(r) for r in args.ratios.split(",")]
    rows: dict[str, dict[str, float]] = {}
    means, stds = [], []
    for w in ratios:
        runs = run_all([(w, 1, 1000 + s, kind) for s in range(args.ratio_runs)], args.workers, f"ratio {w:g}")
        e = reductions(runs)
        means.append(float(e.mean()))
        stds.append(float(e.std(ddof=1)) if e.size > 1 else 0.0)
        rows[f"{w:g}"] = {"mean_reduction": means[-1], "std_reduction": stds[-1],
                          "reached": float(np.mean([r.reached for r in runs])),
                          "steps": float(np.mean([r.steps for r in runs]))}
    plot.bars([f"{w:g}" for w in ratios], means, stds, "total entropy reduction H(start) - H(end) [nat]",
              out / "lab_eer_ratios.png", xlabel="W_obs / W_goal",
              title=f"EER on lab, {args.ratio_runs} runs per ratio (mean +- 1 std)")
    results["ratios"] = rows
    print(f"\nratio sweep ({args.ratio_runs} runs each, seeds 1000+)")
    print(f"  {'ratio':>5} {'reduction':>10} {'std':>7} {'reached':>8} {'steps':>6}")
    for w in ratios:
        r = rows[f"{w:g}"]
        print(f"  {w:>5g} {r['mean_reduction']:>+10.3f} {r['std_reduction']:>7.3f} {100 * r['reached']:>7.0f}% "
              f"{r['steps']:>6.1f}")

    (out / "lab_eer.json").write_text(json.dumps(results, indent=2, default=float))
    print(f"\nwrote {out}/lab_eer_*.png and lab_eer.json")


if __name__ == "__main__":
    main()
