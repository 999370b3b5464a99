"""``magopt run``: one closed loop of a mission, a table on the terminal, optionally JSON and a figure."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from magopt._atomic import check_output, write_text
from magopt.cli._args import add_problem_arguments, fill_policy, scenario_from_args
from magopt.experiments.tables import run_table
from magopt.guidance.planners import PLANNER_NAMES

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
    r.add_argument("--planner", default="dp", choices=PLANNER_NAMES, help="planner (default dp)")
    r.add_argument("--fill", default=None, type=fill_policy, metavar="nearest|mask|NT",
                   help="NaN/empty node values in a map file: copy the nearest node, mask them (outside the map) "
                        "or set a value in nT (default: refuse, naming the nodes)")  # 14A
    r.add_argument("--out", default=None, metavar="RUN.nc",
                   help="write the run as a CF-style netCDF run file (read it with magopt.load_run or magopt plot)")
    r.add_argument("--json", default=None, metavar="OUT.json", help="write the summary, settings and arrays as JSON")
    r.add_argument("--plot", default=None, metavar="OUT.png", help="write a figure of the run (as magopt plot)")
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
    out = None if args.out is None else check_output("--out", args.out, suffixes=(".nc",))
    out_json = None if args.json is None else check_output("--json", args.json, suffixes=(".json",))
    out_plot = None if args.plot is None else check_output("--plot", args.plot, suffixes=(".png", ".pdf", ".svg"))
    sc = scenario_from_args(args)
    prob = sc.problem()
    run = sc.run(args.planner, progress=sys.stderr.isatty())
    summ = run.summary()
    print("\n".join(run_table([(args.planner, summ)])))
    if out_json is not None:
        data = {
            "summary": summ,
            "truth": run.truth.tolist(), "estimate": run.estimate.tolist(), "cov_trace": run.cov_trace.tolist(),
            "entropy": run.entropy.tolist(), "error": run.error.tolist(), "omega": run.omega.tolist(),
            "plan_time": run.plan_time.tolist(), "status": list(run.status),
            "settings": {"planner": args.planner, "map": args.map, "seed": args.seed, "start": sc.start_pose.tolist(),
                         "goal": prob.goal_xy.tolist(), "w_obs": prob.w_obs, "w_goal": prob.w_goal,
                         "horizon": prob.horizon},
        }
        write_text(out_json, json.dumps(data, indent=1))
        print(f"wrote {out_json}")
    if out is not None:
        run.save(out)
        print(f"wrote {out}")
    if out_plot is not None:
        from magopt import plot

        plot.run_figure(run, prob.map, path=out_plot)
        print(f"wrote {out_plot}")
    return 0
