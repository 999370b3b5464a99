"""The paper's virtual scenario (figure (a)): DP paths on the Gaussian map for several W_obs/W_goal ratios.

One symmetric source at the origin (built-in map ``gaussian``). The vehicle starts in a flat
corner and is sent to the opposite side; with W_obs = 0 it drives straight, with larger
ratios it bends toward the ring of strong gradients around the source (about 1.5 m from the
centre). The closed loop runs the particle filter (paper settings) so the paths are those a
vehicle would drive.

Measured (seed 0, H=5): the paths bend toward the source only a little and mostly at large
ratios (path 8.6 m at ratios 0-2, 8.8 m at 4, 10.3 m at 8 with a loop near the goal): a
5-step horizon covers 0.25 m, a sixth of the anomaly's width, so the information gradient
seen by the planner is small against the progress term. ``--horizon 10`` bends more.

Writes --out/virtual_sweep_dp.png and prints a summary table per ratio.

Run: MPLBACKEND=Agg python examples/paper/virtual_sweep_dp.py --out out/virtual
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from tqdm import tqdm

import magopt as mo
from magopt import plot
from magopt.estimation.particle_filter import ParticleFilter
from magopt.guidance.planners.dp import DPPlanner
from magopt.sim.closed_loop import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/virtual", help="output folder")
    ap.add_argument("--ratios", default="0,0.5,1,2,4,8", help="W_obs/W_goal ratios (W_goal = 1)")
    ap.add_argument("--start", type=float, nargs=3, default=(-4.0, -4.0, 0.0), metavar=("X", "Y", "THETA_DEG"))
    ap.add_argument("--goal", type=float, nargs=2, default=(4.0, -1.5), metavar=("X", "Y"))
    ap.add_argument("--horizon", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    m = mo.maps.builtin("gaussian")
    ratios = [float(r) for r in args.ratios.split(",")]
    start = (args.start[0], args.start[1], math.radians(args.start[2]))
    runs = []
    for w in tqdm(ratios, desc="ratios"):
        prob = mo.GuidanceProblem(m, mo.Unicycle(), goal=tuple(args.goal), w_goal=1.0, w_obs=w, horizon=args.horizon)
        pf = ParticleFilter(m, prob.vehicle, n=1000, sigma=100.0)
        runs.append(simulate(prob, DPPlanner(prob), pf, start=start, steps=args.steps, rng=args.seed))
    labels = [f"W_obs/W_goal = {w:g}" for w in ratios]
    plot.run_comparison(m, runs, labels, out / "virtual_sweep_dp.png",
                        title=f"DP paths on the virtual scenario (H={args.horizon}, seed {args.seed})")
    print(f"{'ratio':>6} {'reached':>8} {'steps':>6} {'path m':>7} {'mean trace':>11} {'rmse':>6} {'final dist':>10}")
    for w, r in zip(ratios, runs, strict=True):
        s = r.summary()
        print(f"{w:>6g} {s['reached']!s:>8} {s['steps']:>6} {s['path_length']:>7.2f} {s['mean_cov_trace']:>11.5f} "
              f"{s['rmse']:>6.3f} {s['final_goal_distance']:>10.2f}")
    print(f"wrote {out / 'virtual_sweep_dp.png'}")


if __name__ == "__main__":
    main()
