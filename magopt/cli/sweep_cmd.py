"""``magopt sweep``: a Monte-Carlo sweep of planners x W_obs/W_goal ratios x seeds from the command line."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from magopt._atomic import check_output
from magopt.cli._args import add_problem_arguments, fill_policy, floats, names, with_preset
from magopt.errors import InvalidInputError
from magopt.experiments.config import PlannerSpec, SweepConfig
from magopt.experiments.runner import sweep
from magopt.experiments.stats import interval, summary_table, windowed_summary
from magopt.experiments.tables import format_table, write_csv
from magopt.guidance.planners import PLANNER_NAMES

if TYPE_CHECKING:
    import xarray

__all__ = ["add_sweep_parser", "config_from_args", "run_sweep"]


def add_sweep_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``magopt sweep`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``magopt`` subcommand registry.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` is :func:`run_sweep`).
    """
    p = subparsers.add_parser(
        "sweep", conflict_handler="resolve",
        help="Monte-Carlo sweep over planners x W_obs/W_goal ratios x seeds (netCDF results)",
        description="Run closed loops over planners x ratios x seeds on local processes (default) or a Dask "
                    "cluster; finished runs are kept in OUT.parts/ so an interrupted sweep can be resumed.",
    )
    add_problem_arguments(p)
    p.add_argument("--w-obs", default=None, help=argparse.SUPPRESS)
    p.add_argument("--planners", type=names, default=["goal", "dp"],
                   help=f"comma-separated planners ({', '.join(PLANNER_NAMES)}); default goal,dp")
    p.add_argument("--ratios", type=floats, default=[0.0, 0.5, 1.0, 1.5, 2.0],
                   help="comma-separated W_obs/W_goal ratios (W_obs = ratio x W_goal); default 0,0.5,1,1.5,2")
    p.add_argument("--runs", type=int, default=20, help="runs (paired seeds) per planner and ratio (default 20)")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count; 0: "
                                                              "in this process)")
    ex.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="run on this Dask scheduler")
    p.add_argument("--out", default="results.nc", help="results file (netCDF, default results.nc)")
    p.add_argument("--resume", action="store_true", help="keep the finished runs on disk and run the rest")
    p.add_argument("--fill", default=None, type=fill_policy, metavar="nearest|mask|NT",
                   help="NaN/empty node values in a map file: copy the nearest node, mask them (outside the map) "
                        "or set a value in nT (default: refuse, naming the nodes)")
    p.add_argument("--chunk", type=int, default=16, help="finished runs per part file (default 16)")
    p.add_argument("--planner-option", action="append", default=[], metavar="PLANNER:KEY=VALUE",
                   help="a planner constructor option (VALUE parsed as JSON, else text); repeatable")
    p.add_argument("--table", default=None, metavar="CSV", help="also write the per-run summary table as CSV")
    p.set_defaults(func=run_sweep)
    return p


def config_from_args(args: argparse.Namespace) -> SweepConfig:
    """Build a configuration from the ``magopt sweep`` flags.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed flags of :func:`add_sweep_parser` (angles in degrees, as the configuration keeps them).

    Returns
    -------
    SweepConfig
        The configuration.
    """
    args = with_preset(args)  # issue 11B: --preset fills the flags left at their defaults
    options: dict[str, dict[str, Any]] = {}
    for item in args.planner_option or []:
        name, sep, rest = item.partition(":")
        key, eq, raw = rest.partition("=")
        if not sep or not eq or not key:
            raise InvalidInputError(f"--planner-option must look like PLANNER:KEY=VALUE, got {item!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        options.setdefault(name.strip(), {})[key.strip()] = value
    planner_names = list(args.planners)
    stray = sorted(set(options) - set(planner_names))
    if stray:
        raise InvalidInputError(f"--planner-option names planners not in --planners: {stray}")
    planners = tuple(PlannerSpec(n, None, options.get(n, {})) for n in planner_names)
    start = heading = None
    if args.start is not None:
        start, heading = (args.start[0], args.start[1]), args.start[2]
    p0 = p0h = None
    if args.p0 is not None:
        p0, p0h = (args.p0[0], args.p0[1]), args.p0[2]
    return SweepConfig(
        maps=(args.map,), planners=planners, ratios=tuple(args.ratios), runs=args.runs, seed=args.seed,
        w_goal=args.w_goal, horizon=args.horizon, particles=args.particles, sigma=args.sigma,
        speed=args.speed, dt=args.dt, sigma_xy=args.sigma_xy, sigma_theta_deg=args.sigma_theta,
        start=start, start_heading_deg=0.0 if heading is None else heading, goal=args.goal,
        p0_std=p0, p0_std_heading_deg=2.0 if p0h is None else p0h,
        actions_deg=None if args.actions is None else tuple(args.actions), metric=args.metric,
        steps=args.steps, sensor_rate=args.sensor_rate, sensor_rate_high=args.sensor_rate_high, fill=args.fill,
        viability=bool(args.viability), stop_at_goal=bool(args.stop_at_goal), goal_term=args.goal_term,
    )


def run_sweep(args: argparse.Namespace) -> int:
    """Run the sweep of the parsed flags, print its summary and write the results.

    Parameters
    ----------
    args : argparse.Namespace
        Flags of :func:`add_sweep_parser`.

    Returns
    -------
    int
        Exit status 0.
    """
    if args.w_obs is not None:
        raise InvalidInputError("--w-obs is set by --ratios in a sweep (W_obs = ratio x W_goal)")
    config = config_from_args(args)
    check_output("--out", args.out, suffixes=(".nc",), make_folder=True)  # issue 13: outputs checked before any run
    if args.table:
        check_output("--table", args.table, suffixes=(".csv",), make_folder=True)
    ds = sweep(config, out=args.out, workers=args.workers, client=args.scheduler, resume=args.resume,
               chunk=args.chunk, progress=True)
    _print_summary(ds)
    print(f"wrote {args.out} ({config.grid_size} runs)")
    if args.table:
        write_csv(summary_table(ds, as_frame=False), Path(args.table))
        print(f"wrote {args.table}")
    return 0


def _print_summary(ds: xarray.Dataset) -> None:
    for m in ds["map"].values:
        sub = ds.sel(map=m)
        ws = windowed_summary(sub)
        tr = interval(ws["mean_cov_trace"])
        en = interval(ws["entropy_reduction"])
        print(f"map {m}: means over {ds.sizes['run']} runs, first {ws.attrs['window']} steps, 95 % intervals")
        head = ("planner", "ratio", "mean tr(P) [m^2]", "H0-Hw [nat]", "reached", "plan [ms]")
        rows = []
        for p in sub["planner"].values:
            for r in sub["ratio"].values:
                c = {"planner": p, "ratio": r}
                reached = int(sub["reached"].sel(c).sum())
                rows.append((
                    str(p), f"{float(r):g}",
                    f"{float(tr['mean'].sel(c)):.4g} ± {_hw(tr['half_width'].sel(c))}",
                    f"{float(en['mean'].sel(c)):+.3g} ± {_hw(en['half_width'].sel(c))}",
                    f"{reached}/{sub.sizes['run']}",
                    f"{1e3 * float(sub['mean_plan_time_s'].sel(c).mean()):.2f}",
                ))
        print("\n".join(format_table(head, rows)))


def _hw(v: Any) -> str:
    x = float(v)
    return "n/a" if not math.isfinite(x) else f"{x:.2g}"
