"""``magopt figures``: every figure and summary table of a sweep results file."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from magopt.experiments.figures import write_figures
from magopt.experiments.results import open_results

__all__ = ["add_figures_parser", "run_figures"]


def add_figures_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``magopt figures`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``magopt`` subcommand registry.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` is :func:`run_figures`).
    """
    p = subparsers.add_parser(
        "figures", help="regenerate every figure (and summary tables) from a sweep results file",
    )
    p.add_argument("results", help="results file written by magopt sweep")
    p.add_argument("--out", default="figures", help="output folder (default figures)")
    p.add_argument("--format", default="png", choices=("png", "pdf", "svg"), help="image format (default png)")
    p.set_defaults(func=run_figures)
    return p


def run_figures(args: argparse.Namespace) -> int:
    """Write the figures of a results file.

    Parameters
    ----------
    args : argparse.Namespace
        Flags of :func:`add_figures_parser`.

    Returns
    -------
    int
        Exit status 0.
    """
    ds = open_results(args.results)
    written = write_figures(ds, Path(args.out), fmt=args.format)
    print(f"wrote {len(written)} files to {args.out}")
    for w in written:
        print(f"  {w}")
    return 0
