"""``magopt plot RUN.nc --out RUN.png``: the figure of a saved run (path over the map, trace of P, entropy)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from magopt.errors import MagoptError

__all__ = ["add_plot_parser", "run_plot"]

_FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def add_plot_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``magopt plot`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``magopt`` subcommand registry.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` is :func:`run_plot`).
    """
    p = subparsers.add_parser(
        "plot", help="figure of a saved run: path over the map, trace of P and entropy over time",
        description="Draw a run file written by `magopt run --out RUN.nc` (or Run.save): the true path and the "
                    "belief mean over the map, the trace of the position covariance and the belief entropy over "
                    "time. The map is the one named in the file (a built-in name or a map file) unless --map says.",
    )
    p.add_argument("run", metavar="RUN.nc", help="run file (netCDF)")
    p.add_argument("--out", required=True, metavar="OUT.png", help="output figure (.png, .pdf or .svg)")
    p.add_argument("--map", default=None, help="map to draw under the path (default: the run file's map)")
    p.add_argument("--title", default=None, help="figure title (default: planner, map, seed)")
    p.set_defaults(func=run_plot)
    return p


def run_plot(args: argparse.Namespace) -> int:
    """Draw a run file.

    Parameters
    ----------
    args : argparse.Namespace
        Flags of :func:`add_plot_parser`.

    Returns
    -------
    int
        Exit status 0.
    """
    from magopt._atomic import check_output
    from magopt.maps.catalog import resolve
    from magopt.sim.run import load_run

    out = check_output("--out", args.out, suffixes=_FIGURE_SUFFIXES)
    run = load_run(args.run)
    source = args.map if args.map is not None else (str(run.meta["map"]) if "map" in run.meta else None)
    m = None
    if args.map is not None:
        m = resolve(args.map)
    elif source is not None and source != "unnamed":
        try:
            m = resolve(source)
        except (MagoptError, OSError) as exc:
            print(f"magopt plot: note: the run's map {source!r} cannot be read ({exc}); drawing without it "
                  "(give one with --map)", file=sys.stderr)
    from magopt import plot

    plot.run_figure(run, m, path=out, title=args.title)
    print(f"wrote {out}")
    return 0
