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

The sweep is run twice, once per normalisation of the goal term (magopt.guidance.planners.eer):
``arc`` (the default: progress per arc, the same trade-off on any map and mission) and
``remaining`` (progress relative to the remaining distance). On this 8 m mission the
paper's ratios 0-2 bend the path clearly only with ``remaining``; ``arc`` needs far
larger ratios, and its one-arc look-ahead never sees the gradient ring from 3 m away.

Entropy reduction is ``H(start) - H(end)`` of the belief's position entropy (nats):
positive means the belief ended more certain than it started.

Writes to --out, for each normalisation G in (arc, remaining):
  virtual_sweep_eer_G.png          paths over the map and the covariance trace over time
  virtual_sweep_eer_G_entropy.png  entropy over time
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
    ap.add_argument("--goal-scale", choices=("arc", "remaining", "both"), default="both",
                    help="normalisation(s) of the goal term (see magopt.guidance.planners.eer)")
    ap.add_argument("--depth", type=int, default=1, help="EER look-ahead in arcs (1 = the paper)")
    ap.add_argument("--belief", choices=("grid", "particles"), default="grid")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    m = mo.maps.builtin("gaussian")
    ratios = [float(r) for r in args.ratios.split(",")]
    start = (args.start[0], args.start[1], math.radians(args.start[2]))
    scales = ("arc", "remaining") if args.goal_scale == "both" else (args.goal_scale,)
    print("entropy reduction = H(start) - H(end), nats (positive: the belief ended more certain)")
    for gs in scales:
        runs = []
        for w in tqdm(ratios, desc=f"ratios ({gs})"):
            prob = mo.GuidanceProblem(m, mo.Unicycle(), goal=tuple(args.goal), w_goal=1.0, w_obs=w)
            pf = ParticleFilter(m, prob.vehicle, n=1000, sigma=100.0)
            planner = EERPlanner(prob, belief=args.belief, depth=args.depth, goal_scale=gs)
            runs.append(simulate(prob, planner, pf, start=start, steps=args.steps, rng=args.seed))
        labels = [f"W_obs/W_goal = {w:g}" for w in ratios]
        plot.run_comparison(m, runs, labels, out / f"virtual_sweep_eer_{gs}.png",
                            title=f"EER paths on the virtual scenario (goal term per {gs}, depth {args.depth}, "
                                  f"seed {args.seed})")
        plot.entropies({lab: [r] for lab, r in zip(labels, runs, strict=True)},
                       out / f"virtual_sweep_eer_{gs}_entropy.png")
        print(f"\ngoal_scale = {gs!r}")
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
