"""``magopt demo``: the main job, the planners side by side on the built-in lab map."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from magopt.cli._deprecated import deprecated_alias
from magopt.experiments.demo import run_demo

__all__ = ["add_demo_parser", "run_demo_cmd"]


def add_demo_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``magopt demo`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``magopt`` subcommand registry.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` is :func:`run_demo_cmd`).
    """
    d = subparsers.add_parser("demo", help="the main job: compare planners on the built-in lab map")
    d.add_argument("--out", default="magopt-demo", help="output folder for figures and tables")
    d.add_argument("--runs", type=int, default=3, help="number of runs (paired seeds) per planner (default 3)")
    deprecated_alias(d, "--seeds", "--runs", type=int)
    d.add_argument("--quick", action="store_true", help="fewer particles and seeds (a smoke run)")
    d.set_defaults(func=run_demo_cmd)
    return d


def run_demo_cmd(args: argparse.Namespace) -> int:
    """Run :func:`magopt.experiments.demo.run_demo` with the parsed flags.

    Parameters
    ----------
    args : argparse.Namespace
        Flags of :func:`add_demo_parser`.

    Returns
    -------
    int
        Exit status 0.
    """
    return run_demo(Path(args.out), seeds=args.runs, quick=args.quick)
