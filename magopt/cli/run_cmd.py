"""``magopt run``: one closed loop of a mission, a table on the terminal, optionally JSON and a figure."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from magopt.cli._args import add_problem_arguments, scenario_from_args
from magopt.experiments.tables import run_table

__all__ = ["add_run_parser", "run_run"]


def add_run_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``magopt run`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``magopt`` subcommand registry.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` is :func:`run_run`).
    """
    r = subparsers.add_parser("run", help="one closed-loop run")
    add_problem_arguments(r)
    r.add_argument("--planner", default="dp", help="dp, nlp, eer or goal")
    r.add_argument("--json", default=None, metavar="OUT", help="write summary and arrays as JSON")
    r.add_argument("--plot", default=None, metavar="OUT.png", help="write a figure of the run")
    r.set_defaults(func=run_run)
    return r


def run_run(args: argparse.Namespace) -> int:
    """Run one closed loop from the parsed flags.

    Parameters
    ----------
    args : argparse.Namespace
        Flags of :func:`add_run_parser`.

    Returns
    -------
    int
        Exit status 0.
    """
    sc = scenario_from_args(args)
    prob = sc.problem()
    run = sc.run(args.planner, progress=sys.stderr.isatty())
    summ = run.summary()
    print("\n".join(run_table([(args.planner, summ)])))
    if args.json:
        out = {
            "summary": summ,
            "truth": run.truth.tolist(), "estimate": run.estimate.tolist(), "cov_trace": run.cov_trace.tolist(),
            "entropy": run.entropy.tolist(), "error": run.error.tolist(), "omega": run.omega.tolist(),
            "plan_time": run.plan_time.tolist(), "status": list(run.status),
            "settings": {"planner": args.planner, "map": args.map, "seed": args.seed, "start": sc.start_pose.tolist(),
                         "goal": prob.goal_xy.tolist(), "w_obs": prob.w_obs, "w_goal": prob.w_goal,
                         "horizon": prob.horizon},
        }
        Path(args.json).write_text(json.dumps(out, indent=1))
        print(f"wrote {args.json}")
    if args.plot:
        from magopt import plot

        plot.run_comparison(prob.map, [run], [args.planner], path=args.plot)
        print(f"wrote {args.plot}")
    return 0
