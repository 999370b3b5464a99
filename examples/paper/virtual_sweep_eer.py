"""The paper's virtual scenario (figure (b)): EER paths on the Gaussian map for several W_obs/W_goal ratios.

One symmetric source at the origin (built-in map ``gaussian``). The vehicle starts in the
flat south-west and is sent east along a line 3 m south of the source. With W_obs = 0 the
EER planner is pure goal seeking and drives straight; with larger ratios it turns toward
readings that are expected to shrink the belief's entropy, i.e. toward the strong
gradients around the source (their ring is at r = 1.5 m); at large ratios it circles
there and the goal slips away (as the paper notes for its large ratios). The closed loop
runs the particle filter with the paper's settings (1000 particles, P0 = diag(0.1^2, 0.1^2,
(2 deg)^2), 100 nT), and the planner bins its belief onto the map's 0.25 m cells
(``belief="grid"``, the paper's choice), one arc of five 5 cm steps per action.

The sweep is run for each look-ahead in --horizons (steps: the problem's horizon is the
EER planner's look-ahead, one arc per decision): the paper's 5 steps (one 0.25 m cell) and a
longer one that can see the gradient ring from the path. The goal and information terms are
the problem's, the same as DP's (magopt.guidance.planners.eer).

Entropy reduction is ``H(start) - H(end)`` of the belief's position entropy (nats):
positive means the belief ended more certain than it started.

Writes to --out, for each horizon H in --horizons:
  virtual_sweep_eer_hH.png          paths over the map and the covariance trace over time
  virtual_sweep_eer_hH_entropy.png  entropy over time
and prints a table per ratio.

Run: MPLBACKEND=Agg python examples/paper/virtual_sweep_eer.py --out out/virtual_eer
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from tqdm import tqdm

import magopt as mo
from magopt import plot
from magopt.estimation.particle_filter import ParticleFilter
from magopt.guidance.planners.eer import EERPlanner
from magopt.sim.closed_loop import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/virtual_eer", help="output folder")
    ap.add_argument("--ratios", default="0,0.5,1,2,4,8", help="W_obs/W_goal ratios (W_goal = 1)")
    ap.add_argument("--start", type=float, nargs=3, default=(-4.0, -3.0, 0.0), metavar=("X", "Y", "THETA_DEG"))
    ap.add_argument("--goal", type=float, nargs=2, default=(4.0, -3.0), metavar=("X", "Y"))
    ap.add_argument("--horizons", default="5,20", help="look-aheads in steps, comma-separated (5 = the paper)")
    ap.add_argument("--depth", type=int, default=1, help="arcs (decisions) the look-ahead is split into")
    ap.add_argument("--belief", choices=("grid", "particles"), default="grid")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    m = mo.maps.builtin("gaussian")
    ratios = [float(r) for r in args.ratios.split(",")]
    start = (args.start[0], args.start[1], math.radians(args.start[2]))
    horizons = [int(h) for h in args.horizons.split(",")]
    print("entropy reduction = H(start) - H(end), nats (positive: the belief ended more certain)")
    for hz in horizons:
        runs = []
        for w in tqdm(ratios, desc=f"ratios (H = {hz})"):
            prob = mo.GuidanceProblem(m, mo.Unicycle(), goal=tuple(args.goal), w_goal=1.0, w_obs=w, horizon=hz)
            pf = ParticleFilter(m, prob.vehicle, n=1000, sigma=100.0)
            planner = EERPlanner(prob, belief=args.belief, depth=min(args.depth, hz))
            runs.append(simulate(prob, planner, pf, start=start, steps=args.steps, rng=args.seed))
        labels = [f"W_obs/W_goal = {w:g}" for w in ratios]
        plot.run_comparison(m, runs, labels, out / f"virtual_sweep_eer_h{hz}.png",
                            title=f"EER paths on the virtual scenario (look-ahead {hz} steps, depth {args.depth}, "
                                  f"seed {args.seed})")
        plot.entropies({lab: [r] for lab, r in zip(labels, runs, strict=True)},
                       out / f"virtual_sweep_eer_h{hz}_entropy.png")
        print(f"\nhorizon = {hz} steps")
        print(f"{'ratio':>6} {'reached':>8} {'steps':>6} {'path m':>7} {'min |r| m':>9} {'H start':>8} {'H end':>7} "
              f"{'reduction':>9} {'rmse':>6}")
        for w, r in zip(ratios, runs, strict=True):
            s = r.summary()
            closest = float(np.min(np.hypot(r.truth[:, 0], r.truth[:, 1])))
            print(f"{w:>6g} {s['reached']!s:>8} {s['steps']:>6} {s['path_length']:>7.2f} {closest:>9.2f} "
                  f"{r.entropy[0]:>8.3f} {r.entropy[-1]:>7.3f} {s['entropy_reduction']:>9.3f} {s['rmse']:>6.3f}")
    print("\n(min |r|: closest approach to the source; its gradient ring is at r = 1.5 m)")
    print(f"wrote {out}/virtual_sweep_eer_*.png")


if __name__ == "__main__":
    main()
