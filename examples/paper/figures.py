"""Regenerate the paper's figure set from sweep results (running a small sweep when none is given).

From a results file written by ``magopt sweep`` (or by this script) it draws,
for every map, planner and W_obs/W_goal ratio in the file: paths over the map,
covariance trace and entropy over time with bands, ratio bars of the mean
covariance trace and of the entropy reduction with 95 % intervals, and writes
``summary.csv`` / ``paired.csv`` (see ``magopt figures``).

Usage (headless; writes into --out)::

    python examples/paper/figures.py --out figs                    # small sweep on the lab map, then figures
    python examples/paper/figures.py results.nc --out figs         # figures of an existing sweep
    python examples/paper/figures.py --map gaussian --planners dp,eer --ratios 0,1,2,4 --runs 5 --out figs

The small sweep takes about a minute on two cores (3 runs x 5 ratios x the
available planners, 300 particles); its results are kept as ``<out>/results.nc``.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

from magopt.experiments import SweepConfig, open_results, sweep, write_figures


def _available(names: list[str]) -> list[str]:
    modules = {
        "goal": "magopt.guidance.planners.goal", "dp": "magopt.guidance.planners.dp",
        "nlp": "magopt.guidance.planners.nlp", "eer": "magopt.guidance.planners.eer",
    }
    return [n for n in names if importlib.util.find_spec(modules[n]) is not None]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="?", help="results file of magopt sweep (default: run a small sweep)")
    ap.add_argument("--out", default="paper-figures", help="output folder (default paper-figures)")
    ap.add_argument("--map", default="lab", help="map of the small sweep (default lab)")
    ap.add_argument("--planners", default="goal,dp,nlp,eer", help="planners of the small sweep (those installed)")
    ap.add_argument("--ratios", default="0,0.5,1,1.5,2", help="W_obs/W_goal ratios of the small sweep")
    ap.add_argument("--runs", type=int, default=3, help="runs per planner and ratio of the small sweep (default 3)")
    ap.add_argument("--particles", type=int, default=300, help="particles of the small sweep (default 300)")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count)")
    ap.add_argument("--format", default="png", choices=("png", "pdf", "svg"))
    args = ap.parse_args()
    out = Path(args.out)
    t0 = time.perf_counter()
    if args.results:
        ds = open_results(args.results)
    else:
        planners = _available([p.strip() for p in args.planners.split(",") if p.strip()])
        cfg = SweepConfig(maps=(args.map,), planners=tuple(planners),
                          ratios=tuple(float(r) for r in args.ratios.split(",")), runs=args.runs,
                          particles=args.particles, seed=0)
        print(f"small sweep: {args.map}, planners {', '.join(planners)}, ratios {args.ratios}, {args.runs} runs "
              f"({cfg.grid_size} closed loops)")
        ds = sweep(cfg, out=out / "results.nc", workers=args.workers, resume=True)
        print(f"results: {out / 'results.nc'}")
    written = write_figures(ds, out, fmt=args.format)
    print(f"wrote {len(written)} files to {out} in {time.perf_counter() - t0:.1f} s")
    for w in written:
        print(f"  {w.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
