"""The paper's hardware experiment, simulated: DP guidance with and without W_obs, adaptive magnetometer rate.

The preset ``Scenario.preset("hardware")`` (magopt.sim.scenario): the lab map, 0.2 m/s, 1 s
steps, three yaw rates -10, 0, +10 deg/s, the magnetometer read at 0.25 Hz and at 0.5 Hz
after a plan flags high information (the DP's standardised observability metric at most
-0.5), start (-2, 0.5), goal (2, 2.5), 1000 particles, P0 = diag(0.1^2, 0.1^2, (2 deg)^2),
100 nT noise, W_goal = 1; a 12-step horizon (it spans the 1.15 m turning circle), terminal
viability and plans that stop at the goal (the paper gives no horizon for this run). Each
seed plays both settings (W_obs = 0 and 1.5) with the same truth and sensor noise streams
(paired design).

The paper ran each setting once on a Turtlebot 3 and reports an average position error of
32 cm without and 23 cm with the observability term; here the same comparison is made
over --runs paired seeds with 95 % intervals.

Writes to --out:
  hardware_paths.png  paths over the map with and without W_obs (seed 0 bold, true solid,
                      estimate dashed, readings as dots; the other seeds faint)
  hardware_trace.png  trace of P over time: seed 0 (the paper's figure) and the mean with a
                      95 % band over the seeds
  hardware.json       every number printed

Run: MPLBACKEND=Agg python examples/paper/hardware.py --out docs/figures [--runs 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

from magopt import plot
from magopt.experiments.stats import mean_ci, paired_test
from magopt.sim.run import Run
from magopt.sim.scenario import Scenario

W_OBS = 1.5
PAPER_RMSE_M = {0.0: 0.32, W_OBS: 0.23}  # the paper's hardware runs, one each


def one_run(task: tuple[float, int]) -> Run:
    """One closed loop of the hardware preset: ``(w_obs, seed)``."""
    w_obs, seed = task
    sc = Scenario.preset("hardware", w_obs=w_obs)
    return sc.run("dp", rng=np.random.SeedSequence(seed))


def run_all(tasks: list[tuple[float, int]], workers: int, desc: str) -> list[Run]:
    """Run the tasks (in ``workers`` processes when more than one)."""
    if workers <= 1:
        return [one_run(t) for t in tqdm(tasks, desc=desc)]
    with ProcessPoolExecutor(workers) as ex:
        return list(tqdm(ex.map(one_run, tasks, chunksize=2), total=len(tasks), desc=desc))


def paths_figure(runs: dict[float, list[Run]], path: Path) -> None:
    """Paths over the lab map: seed 0 bold with its readings, the other seeds faint."""
    plt = plot.pyplot()
    sc = Scenario.preset("hardware")
    fig, ax = plt.subplots(figsize=(8.5, 5.4), layout="constrained")
    plot.map_contours(sc.map, ax=ax, title=f"hardware preset: DP, W_obs = 0 vs {W_OBS:g}, {len(runs[0.0])} seeds")
    colors = {0.0: "tab:orange", W_OBS: "tab:red"}
    for w, rs in runs.items():
        c = colors[w]
        for r in rs[1:]:
            ax.plot(r.truth[:, 0], r.truth[:, 1], "-", color=c, lw=0.6, alpha=0.35)
        r0 = rs[0]
        ax.plot(r0.truth[:, 0], r0.truth[:, 1], "-", color=c, lw=2.2, label=f"W_obs = {w:g}, seed 0 (true)")
        ax.plot(r0.estimate[:, 0], r0.estimate[:, 1], "--", color=c, lw=1.2, label=f"W_obs = {w:g}, seed 0 (estimate)")
        m = r0.measured
        ax.plot(r0.truth[m, 0], r0.truth[m, 1], "o", color=c, ms=4, mec="k", mew=0.5)
    ax.plot(*sc.start_pose[:2], "ko", ms=7)
    ax.add_patch(plt.Circle(tuple(sc.goal_xy), float(sc.problem().goal_radius), fill=False, ls=":", color="w", lw=2))
    ax.plot(*sc.goal_xy, "w*", ms=13)
    ax.legend(fontsize=7, loc="lower right")
    plot.save(fig, path)
    plt.close(fig)


def trace_figure(runs: dict[float, list[Run]], path: Path) -> None:
    """Trace of P over time: seed 0 of each setting, and the mean with a 95 % band over the seeds."""
    plt = plot.pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.2), layout="constrained", sharey=True)
    colors = {0.0: "tab:orange", W_OBS: "tab:red"}
    for w, rs in runs.items():
        c = colors[w]
        r0 = rs[0]
        t0 = np.arange(r0.cov_trace.size) * r0.dt
        a1.plot(t0, r0.cov_trace, color=c, label=f"W_obs = {w:g}")
        a1.plot(t0[r0.measured], r0.cov_trace[r0.measured], "o", color=c, ms=3)
        n = min(r.cov_trace.size for r in rs)
        arr = np.stack([r.cov_trace[:n] for r in rs])
        ci = mean_ci(arr, axis=0)
        t = np.arange(n) * rs[0].dt
        a2.plot(t, ci.mean, color=c, label=f"W_obs = {w:g} (mean of {len(rs)})")
        a2.fill_between(t, ci.low, ci.high, color=c, alpha=0.2)
    a1.set_title("seed 0 (dots: magnetometer readings)")
    a2.set_title("mean over paired seeds, 95 % interval (common window)")
    for a in (a1, a2):
        a.set_xlabel("time [s]")
        plot.log_axis(a)
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    a1.set_ylabel("trace of position covariance [m$^2$]")
    plot.save(fig, path)
    plt.close(fig)


def summarise(runs: dict[float, list[Run]]) -> dict[str, object]:
    """RMSE with 95 % intervals per setting, the paired difference, and the other run figures."""
    out: dict[str, object] = {}
    rmse = {w: np.array([r.summary()["rmse"] for r in rs]) for w, rs in runs.items()}
    for w, rs in runs.items():
        s = [r.summary() for r in rs]
        ci = mean_ci(rmse[w])
        out[f"w_obs={w:g}"] = {
            "rmse_mean_m": float(ci.mean), "rmse_ci95_m": [float(ci.low), float(ci.high)],
            "paper_rmse_m": PAPER_RMSE_M[w],
            "mean_cov_trace_m2": float(np.mean([x["mean_cov_trace"] for x in s])),
            "reached": float(np.mean([x["reached"] for x in s])),
            "left_map": int(sum(x["termination"] == "left_map" for x in s)),
            "readings": float(np.mean([x["readings"] for x in s])),
            "duration_s": float(np.mean([x["duration_s"] for x in s])),
            "readings_per_s": float(np.mean([x["readings"] / max(x["duration_s"], 1e-12) for x in s])),
            "path_length_m": float(np.mean([x["path_length"] for x in s])),
            "planner_failures": float(np.mean([x["planner_failures"] for x in s])),
        }
    t = paired_test(rmse[W_OBS], rmse[0.0])
    out["paired_rmse_difference_m"] = {
        "n": t.n, "mean": t.mean_difference, "ci95": [t.low, t.high], "p_ttest": t.t_pvalue,
        "p_wilcoxon": t.wilcoxon_pvalue,
    }
    return out


def show(res: dict[str, object]) -> None:
    """Print the table beside the paper's numbers."""
    print(f"\n{'':<14} {'RMSE [cm] (95 % CI)':>24} {'paper':>6} {'tr P [m2]':>10} {'reached':>8} "
          f"{'left map':>8} {'readings':>9} {'duration [s]':>13} {'rate [Hz]':>9}")
    for w in (0.0, W_OBS):
        r = res[f"w_obs={w:g}"]
        assert isinstance(r, dict)
        lo, hi = r["rmse_ci95_m"]
        print(f"W_obs = {w:<6g} {100 * r['rmse_mean_m']:>8.1f} [{100 * lo:5.1f}, {100 * hi:5.1f}]"
              f"{'':>5} {100 * r['paper_rmse_m']:>5.0f} {r['mean_cov_trace_m2']:>10.4f} {100 * r['reached']:>7.0f}% "
              f"{r['left_map']:>8d} {r['readings']:>9.1f} {r['duration_s']:>13.1f} {r['readings_per_s']:>9.3f}")
    d = res["paired_rmse_difference_m"]
    assert isinstance(d, dict)
    print(f"paired difference (W_obs = {W_OBS:g} minus 0) over {d['n']} seeds: {100 * d['mean']:+.1f} cm "
          f"[{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}], paired t p = {d['p_ttest']:.2g}, "
          f"Wilcoxon p = {d['p_wilcoxon']:.2g}  (paper, one run each: 32 -> 23 cm)")


def main(argv: list[str] | None = None) -> dict[str, object]:
    """Run the experiment, write the figures and the JSON, print the table; return the numbers."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/hardware", help="output folder")
    ap.add_argument("--runs", type=int, default=20, help="paired seeds (default 20)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    args = ap.parse_args(argv)
    if args.runs < 2:
        ap.error(f"--runs must be at least 2 (for the intervals), got {args.runs}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.runs))
    runs = {w: run_all([(w, s) for s in seeds], args.workers, f"W_obs={w:g}") for w in (0.0, W_OBS)}
    paths_figure(runs, out / "hardware_paths.png")
    trace_figure(runs, out / "hardware_trace.png")
    res = summarise(runs)
    show(res)
    (out / "hardware.json").write_text(json.dumps(res, indent=2, default=float))
    print(f"\nwrote {out}/hardware_paths.png, hardware_trace.png and hardware.json")
    return res


if __name__ == "__main__":
    main()
