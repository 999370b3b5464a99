"""``magopt bench`` and ``python benchmarks/dp_vs_nlp.py``: run :mod:`magopt.experiments.bench`, print its report."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from magopt.cli._deprecated import deprecated_alias
from magopt.experiments.bench import BenchConfig, BenchResult, run_bench
from magopt.guidance.problem import GOAL_TERMS

__all__ = ["add_bench_parser", "main", "run_bench_cmd"]


def _print_summary(res: BenchResult) -> None:
    md = [f for f in res.files if f.suffix == ".md"]
    if md:
        print(md[0].read_text())
    for name, ok, detail in res.targets:
        print(f"{'PASS' if ok else 'FAIL'}  {name}: {detail}")
    print("wrote " + ", ".join(str(f) for f in res.files))


def _ints(flag: str, text: str) -> tuple[int, ...]:
    from magopt.errors import InvalidInputError

    try:
        return tuple(int(x) for x in text.split(",") if x)
    except ValueError as exc:
        raise InvalidInputError(f"--{flag.replace('_', '-')} must be comma-separated integers, got {text!r}") from exc


def run_bench_cmd(args: argparse.Namespace) -> int:
    """Run the benchmark with the parsed flags and print its report.

    Parameters
    ----------
    args : argparse.Namespace
        Flags of :func:`add_bench_parser`.

    Returns
    -------
    int
        Exit status 0.
    """
    cfg = BenchConfig.quick() if args.quick else BenchConfig()
    if args.runs is not None:
        cfg = replace(cfg, seeds=int(args.runs))
    # a part of the benchmark (e.g. only what one target needs): maps, horizons, methods, poses
    if args.maps is not None:
        cfg = replace(cfg, maps=tuple(x for x in args.maps.split(",") if x))
    if args.methods is not None:
        cfg = replace(cfg, methods=tuple(x for x in args.methods.split(",") if x))
    if args.horizons is not None:
        cfg = replace(cfg, horizons=_ints("horizons", args.horizons))
    if args.closed_horizons is not None:
        cfg = replace(cfg, closed_loop_horizons=_ints("closed_horizons", args.closed_horizons))
    if args.states is not None:
        cfg = replace(cfg, open_loop_states=int(args.states))
    cfg = replace(cfg, goal_term=args.goal_term)
    res = run_bench(cfg, out=args.out, progress=True, resume=bool(args.resume))
    _print_summary(res)
    return 0


def add_bench_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``magopt bench`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``magopt`` subcommand registry.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` runs the benchmark and returns the exit status).
    """
    p = subparsers.add_parser(
        "bench", help="DP vs NLP benchmark: solve time per step, planned cost, closed loop (table + figure)",
        description="Benchmark DPPlanner (full, pruned) against NLPPlanner (shift, dp-seeded, multistart) on the "
                    "gaussian and lab maps for horizons 3..20; writes dp_vs_nlp.md/.csv/_time.png and prints "
                    "PASS/FAIL per target.",
    )
    p.add_argument("--quick", action="store_true", help="the one-minute version (fewer horizons, poses and seeds)")
    p.add_argument("--out", default="magopt-bench", help="output folder (default magopt-bench)")
    p.add_argument("--runs", type=int, default=None,
                   help="closed-loop runs (paired seeds) per method and horizon (default 20; quick 3; 0 skips)")
    deprecated_alias(p, "--seeds", "--runs", type=int)
    p.add_argument("--maps", default=None, help="comma-separated built-in maps (default gaussian,lab)")
    p.add_argument("--horizons", default=None, help="open-loop horizons, comma-separated (default 3,5,8,10,15,20)")
    p.add_argument("--closed-horizons", default=None,
                   help="closed-loop horizons, comma-separated (default 3,5,8,10,15,20)")
    p.add_argument("--methods", default=None,
                   help="comma-separated methods (default all: dp-full,dp-pruned,nlp-shift,nlp-dp,nlp-multistart,"
                        "nlp-shift-mx,nlp-shift-lbfgs)")
    p.add_argument("--states", type=int, default=None, help="open-loop poses per map (default 30)")
    p.add_argument("--goal-term", choices=GOAL_TERMS, default="route",
                   help="the problems' goal term (default route: the information of the best route; cost_to_go: the "
                        "map's median)")
    p.add_argument("--resume", action="store_true",
                   help="reuse the jobs an interrupted run with the same settings finished (OUT/cache/)")
    p.set_defaults(func=run_bench_cmd)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark from the command line (``python benchmarks/dp_vs_nlp.py [--quick]``).

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status (0).
    """
    ap = argparse.ArgumentParser(prog="dp_vs_nlp", description="DP vs NLP benchmark")
    sub = ap.add_subparsers(dest="command")
    add_bench_parser(sub)
    args = ap.parse_args(["bench", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))
