"""``magopt map info``, ``magopt map build`` and ``magopt map compare``: argparse parsers and handlers.

:mod:`magopt.cli.app` adds these to its ``map`` sub-command group::

    map_sub = map_parser.add_subparsers(dest="map_command")
    add_map_info_parser(map_sub)
    add_map_build_parser(map_sub)
    add_map_compare_parser(map_sub)
    ...
    args = parser.parse_args(argv)
    return args.func(args)             # an exit code

Handlers print their diagnostics to stdout and return 0; bad input (a missing
or malformed file, impossible options) gives exit code 2 and one line on
stderr naming the problem, never a traceback (``map info`` leaves that to
:func:`magopt.cli.app.main`).

Examples
--------
>>> import argparse
>>> p = argparse.ArgumentParser(prog="magopt map")
>>> sub = p.add_subparsers(dest="map_command")
>>> _ = add_map_build_parser(sub); _ = add_map_compare_parser(sub)
>>> args = p.parse_args(["build", "survey.csv", "-o", "map.nc", "--smoothing", "cv"])
>>> args.smoothing, args.func is run_map_build
('cv', True)
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from magopt.errors import MagoptError

__all__ = [
    "add_map_build_parser", "add_map_compare_parser", "add_map_info_parser", "run_map_build", "run_map_compare",
    "run_map_info",
]

EXIT_BAD_INPUT = 2


def _fail(message: str) -> int:
    print(f"magopt map: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def add_map_info_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``info`` sub-command to a ``map`` sub-command group.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The object returned by ``add_subparsers()`` of the ``map`` parser.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` is :func:`run_map_info`).
    """
    mi = subparsers.add_parser("info", help="describe a map file or built-in map")
    mi.add_argument("path", help="map file (.nc, .csv, .npz) or built-in name")
    mi.set_defaults(func=run_map_info)
    return mi


def run_map_info(args: argparse.Namespace) -> int:
    """Print a map's grid, extent, anomaly and gradient statistics.

    Parameters
    ----------
    args : argparse.Namespace
        Flags of :func:`add_map_info_parser`.

    Returns
    -------
    int
        Exit status 0.
    """
    import numpy as np

    from magopt.maps.builtin import resolve

    m = resolve(args.path)
    (x0, x1), (y0, y1) = m.bounds
    ny, nx = m.shape
    vals = m.values
    pts = np.c_[np.meshgrid(m.x, m.y)[0].ravel(), np.meshgrid(m.x, m.y)[1].ravel()]
    inside = m.contains(pts)
    g = m.gradient(pts[inside])
    gm = np.hypot(g[:, 0], g[:, 1])
    dx, dy = m.spacing
    print(f"map          {args.path}")
    print(f"grid         {nx} x {ny} nodes, spacing {dx:g} x {dy:g} m")
    print(f"extent       x = [{x0:g}, {x1:g}] m, y = [{y0:g}, {y1:g}] m")
    print(f"anomaly      min {np.nanmin(vals):.1f}, max {np.nanmax(vals):.1f}, mean {np.nanmean(vals):.1f} {m.units}")
    print(f"|gradient|   median {np.median(gm):.1f}, max {np.max(gm):.1f} {m.units}/m")
    print(f"heading      {'yes' if m.has_heading_model else 'no'}")
    print(f"valid nodes  {int(m.valid.sum())} of {nx * ny}")
    print(f"smoothing    {m.smoothing:g} {m.units} RMS")
    return 0


def add_map_build_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``build`` sub-command to a ``map`` sub-command group.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The object returned by ``add_subparsers()`` of the ``map`` parser.

    Returns
    -------
    argparse.ArgumentParser
        The ``build`` parser; its ``func`` default is :func:`run_map_build`.
    """
    p = subparsers.add_parser(
        "build",
        help="build a map (netCDF) from scattered survey readings (CSV)",
        description=(
            "Fit a magnetic anomaly map and its heading model to scattered survey readings. "
            "SURVEY.csv has the header x,y,value or x,y,heading_deg,value (metres, nT; heading in degrees "
            "counter-clockwise from east, the vehicle's theta). Prints fit diagnostics."
        ),
    )
    p.add_argument("survey", metavar="SURVEY.csv", help="survey readings")
    p.add_argument("-o", "--output", metavar="MAP.nc", required=True, help="output map (.nc, .npz or .csv)")
    p.add_argument(
        "--cell", metavar="M", type=float, default=None, help="grid cell size in metres (default: from the data)"
    )
    p.add_argument(
        "--smoothing",
        metavar="W|cv",
        default=None,
        help="smoothing weight (dimensionless, all fields), 'M,A,B' for separate weights, or 'cv' for "
        "cross-validation (default: 1e-4 on the anomaly, 0.3 on the heading coefficients)",
    )
    p.add_argument(
        "--huber", metavar="NT", type=float, default=None, help="Huber threshold in nT (default: 1.345 robust sigmas)"
    )
    p.add_argument("--least-squares", action="store_true", help="plain least squares instead of the Huber loss")
    p.add_argument(
        "--mask-radius",
        metavar="M",
        type=float,
        default=None,
        help="mask nodes farther than M metres from every reading (default: from the data; 'inf' disables)",
    )
    p.add_argument("--no-heading", action="store_true", help="ignore headings: fit the anomaly only")
    p.add_argument(
        "--interpolation",
        default="cubic",
        choices=["cubic", "bilinear"],
        help="how node values give the field at a reading (bilinear: cheaper, less accurate between nodes)",
    )
    p.add_argument("--solver", default="OSQP", choices=["OSQP", "CLARABEL", "SCS"], type=str.upper, help="cvxpy solver")
    p.add_argument("--no-stderr", action="store_true", help="skip the per-node standard errors")
    p.add_argument("--seed", type=int, default=0, help="seed of the cross-validation folds and trace probes")
    p.set_defaults(func=run_map_build)
    return p


def add_map_compare_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``compare`` sub-command to a ``map`` sub-command group.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The object returned by ``add_subparsers()`` of the ``map`` parser.

    Returns
    -------
    argparse.ArgumentParser
        The ``compare`` parser; its ``func`` default is :func:`run_map_compare`.
    """
    p = subparsers.add_parser(
        "compare",
        help="consistency of two maps (e.g. repeated surveys) on their common extent",
        description=(
            "Compare map B against map A on their common extent: mean absolute, mean relative "
            "(mean |B-A| / mean |A|) and RMS differences."
        ),
    )
    p.add_argument("map_a", metavar="A", help="reference map file or built-in map name")
    p.add_argument("map_b", metavar="B", help="other map file or built-in map name")
    p.add_argument("--diff", metavar="OUT.nc", default=None, help="write the difference grid (netCDF)")
    p.set_defaults(func=run_map_compare)
    return p


def _parse_smoothing(text: str | None) -> Any:
    from magopt.maps.survey import Smoothing

    if text is None:
        return Smoothing()
    t = text.strip().lower()
    if t == "cv":
        return "cv"
    parts = [s for s in t.split(",") if s.strip()]
    try:
        vals = [float(s) for s in parts]
    except ValueError:
        raise MagoptError(f"--smoothing must be a number, M,A,B or 'cv', got {text!r}") from None
    if len(vals) == 1:
        return vals[0]
    if len(vals) == 3:
        return Smoothing(*vals)
    raise MagoptError(f"--smoothing takes one weight or three (M,A,B), got {len(vals)}: {text!r}")


def run_map_build(args: argparse.Namespace) -> int:
    """Handle ``magopt map build``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments of :func:`add_map_build_parser`.

    Returns
    -------
    int
        0 on success, 2 on bad input (message on stderr).
    """
    from magopt.maps.survey import Survey, build_map

    out = Path(args.output)
    try:
        if out.suffix.lower() not in (".nc", ".npz", ".csv"):
            raise MagoptError(f"output {out} must end in .nc, .npz or .csv")
        if not out.parent.exists():
            raise MagoptError(f"output folder {out.parent} does not exist")
        if args.cell is not None and not (math.isfinite(args.cell) and args.cell > 0):
            raise MagoptError(f"--cell must be a finite number of metres > 0, got {args.cell}")
        if args.least_squares and args.huber is not None:
            raise MagoptError("--huber and --least-squares exclude each other")
        survey = Survey.read_csv(args.survey)
        fit = build_map(
            survey,
            args.cell,
            smoothing=_parse_smoothing(args.smoothing),
            loss="lsq" if args.least_squares else "huber",
            huber=args.huber,
            mask_radius=args.mask_radius,
            heading_model=False if args.no_heading else None,
            interpolation=args.interpolation,
            solver=args.solver,
            stderr=not args.no_stderr,
            rng=args.seed,
        )
        fit.map.save(out)
    except (MagoptError, OSError, ValueError) as exc:
        return _fail(_one_line(exc))
    print(f"survey:     {args.survey}")
    print(fit.summary())
    if fit.cv_scores:
        print("cross-validation (mean held-out loss per reading, noise units):")
        for c in fit.cv_scores:
            s = c.smoothing
            print(f"  m={s.m:<8g} a={s.a:<8g} b={s.b:<8g} score {c.score:.4f} +- {c.spread:.4f}")
    print(f"wrote:      {out}")
    return 0


def run_map_compare(args: argparse.Namespace) -> int:
    """Handle ``magopt map compare``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments of :func:`add_map_compare_parser`.

    Returns
    -------
    int
        0 on success, 2 on bad input (message on stderr).
    """
    from magopt.maps.builtin import resolve
    from magopt.maps.survey import compare

    try:
        a = resolve(args.map_a)
        b = resolve(args.map_b)
        result = compare(a, b)
        if args.diff is not None:
            diff = Path(args.diff)
            if not diff.parent.exists():
                raise MagoptError(f"output folder {diff.parent} does not exist")
            result.to_xarray().to_netcdf(diff)
    except (MagoptError, OSError, ValueError) as exc:
        return _fail(_one_line(exc))
    print(f"A: {args.map_a}")
    print(f"B: {args.map_b}")
    print(result.summary())
    if args.diff is not None:
        print(f"wrote: {args.diff}")
    return 0
