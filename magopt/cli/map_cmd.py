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
>>> args = p.parse_args(["build", "survey.csv", "--out", "map.nc", "--smoothing", "cv"])
>>> args.smoothing, args.func is run_map_build
('cv', True)
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from magopt._atomic import atomic_path, check_output
from magopt.cli._deprecated import deprecated_alias
from magopt.cli._exit import exit_code
from magopt.errors import InvalidInputError, MagoptError

__all__ = [
    "add_map_build_parser", "add_map_compare_parser", "add_map_info_parser", "map_info", "run_map_build",
    "run_map_compare", "run_map_info",
]

EXIT_BAD_INPUT = 2


def _fail(message: str, exc: BaseException | None = None) -> int:
    print(f"magopt map: error: {message}", file=sys.stderr)
    if exc is None or (isinstance(exc, ValueError) and not isinstance(exc, MagoptError)):
        return EXIT_BAD_INPUT
    return exit_code(exc)  # issue 13: 2 input, 1 runtime failure (e.g. a full disk)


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
    mi.add_argument("--json", nargs="?", const="-", default=None, metavar="OUT.json",
                    help="print the figures as JSON (to OUT.json when given, else to stdout)")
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
    import json

    from magopt.maps.describe import describe  # 14A: reads the file without fitting the spline

    info = map_info(describe(args.path), args.path)
    if args.json is not None:
        text = json.dumps(info, indent=1)
        if args.json == "-":
            print(text)
        else:
            from magopt._atomic import check_output, write_text

            write_text(check_output("--json", args.json, suffixes=(".json",)), text + "\n")
            print(f"wrote {args.json}")
        return 0
    (x0, x1), (y0, y1) = info["x_range_m"], info["y_range_m"]
    u = info["units"]
    print(f"map          {args.path}")
    print(f"grid         {info['nx']} x {info['ny']} nodes, spacing {info['dx_m']:g} x {info['dy_m']:g} m")
    print(f"extent       x = [{x0:g}, {x1:g}] m, y = [{y0:g}, {y1:g}] m")
    print(f"anomaly      min {info['anomaly_min']:.1f}, max {info['anomaly_max']:.1f}, "
          f"mean {info['anomaly_mean']:.1f} {u}")
    print(f"|gradient|   median {info['gradient_median']:.1f}, max {info['gradient_max']:.1f} {u}/m")
    print(f"heading      {'yes' if info['heading_model'] else 'no'}")
    print(f"valid nodes  {info['valid_nodes']} of {info['nx'] * info['ny']}")
    print(f"smoothing    {info['smoothing']:g} {u} RMS")
    return 0


def map_info(m: Any, name: str) -> dict[str, Any]:
    """Return the figures ``magopt map info`` prints, as a JSON-ready dict.

    Parameters
    ----------
    m : MagneticMap or MapInfo
        The map, or a file described by :func:`magopt.maps.describe.describe`.
    name : str
        How the map was named on the command line.

    Returns
    -------
    dict
        ``map``, ``nx``, ``ny``, ``dx_m``, ``dy_m`` (median spacing, m), ``x_range_m``,
        ``y_range_m``, ``units``, ``anomaly_min``/``max``/``mean`` (map units),
        ``gradient_median``/``max`` (units per m, over the valid nodes),
        ``heading_model``, ``valid_nodes``, ``smoothing`` (units RMS).
    """
    import numpy as np

    from magopt.maps.describe import MapInfo

    if isinstance(m, MapInfo):  # 14A: a described file (no spline fit; gradients from node differences)
        (x0, x1), (y0, y1) = m.bounds
        return {
            "map": str(name), "nx": m.shape[1], "ny": m.shape[0], "dx_m": m.spacing[0], "dy_m": m.spacing[1],
            "x_range_m": [x0, x1], "y_range_m": [y0, y1], "units": m.units,
            "anomaly_min": m.value_range[0], "anomaly_max": m.value_range[2], "anomaly_mean": m.value_range[1],
            "gradient_median": m.gradient[0], "gradient_max": m.gradient[1],
            "heading_model": m.has_heading_model, "valid_nodes": m.valid_nodes, "smoothing": m.smoothing,
            "masked_nodes": m.masked_nodes, "nan_nodes": m.nan_nodes, "crs": m.crs, "format": m.format,
        }
    (x0, x1), (y0, y1) = m.bounds
    ny, nx = m.shape
    vals = m.values
    gx, gy = np.meshgrid(m.x, m.y)
    pts = np.c_[gx.ravel(), gy.ravel()]
    inside = m.contains(pts)
    g = m.gradient(pts[inside])
    gm = np.hypot(g[:, 0], g[:, 1])
    dx, dy = m.spacing
    return {
        "map": str(name), "nx": int(nx), "ny": int(ny), "dx_m": float(dx), "dy_m": float(dy),
        "x_range_m": [float(x0), float(x1)], "y_range_m": [float(y0), float(y1)], "units": str(m.units),
        "anomaly_min": float(np.nanmin(vals)), "anomaly_max": float(np.nanmax(vals)),
        "anomaly_mean": float(np.nanmean(vals)),
        "gradient_median": float(np.median(gm)) if gm.size else float("nan"),
        "gradient_max": float(np.max(gm)) if gm.size else float("nan"),
        "heading_model": bool(m.has_heading_model), "valid_nodes": int(m.valid.sum()),
        "smoothing": float(m.smoothing),
    }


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
            "counter-clockwise from east, the vehicle's theta), optionally with line (path id) and time (s) "
            "columns; a file without a header is x,y,value or x,y,heading_deg,value. Prints fit diagnostics and "
            "the error it expects on a new path (cross-validation over held-out path segments)."
        ),
    )
    p.add_argument("survey", metavar="SURVEY.csv", help="survey readings")
    p.add_argument("-o", "--out", metavar="MAP.nc", default=None, help="output map (.nc, .npz or .csv); required")
    deprecated_alias(p, "--output", "--out", metavar="MAP.nc")
    p.add_argument(
        "--cell", metavar="M", type=float, default=None, help="grid cell size in metres (default: from the data)"
    )
    p.add_argument(
        "--smoothing",
        metavar="W|cv|auto",
        default=None,
        help="smoothing weight (dimensionless, all fields), 'M,A,B' for separate weights, or 'cv' for "
        "cross-validation over held-out path segments or blocks (default 'auto': cv on a log or scattered "
        "readings, 1e-4 on the anomaly and 0.3 on the heading coefficients for a survey at lattice nodes)",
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
    p.add_argument(
        "--solver",
        default="SCIPY",
        choices=["SCIPY", "OSQP", "CLARABEL", "SCS"],
        type=str.upper,
        help="final fit: SCIPY (magopt's own, default; about linear in the readings) or a cvxpy solver",
    )
    p.add_argument(
        "--std-bias",
        action="store_true",
        help="add the cross-validated smoothing bias to the map's standard errors (off: measured to hurt the PF)",
    )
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
        return "auto"
    t = text.strip().lower()
    if t in ("cv", "auto"):
        return t
    parts = [s for s in t.split(",") if s.strip()]
    try:
        vals = [float(s) for s in parts]
    except ValueError:
        raise InvalidInputError(f"--smoothing must be a number, M,A,B, 'cv' or 'auto', got {text!r}") from None
    if len(vals) == 1:
        return vals[0]
    if len(vals) == 3:
        return Smoothing(*vals)
    raise InvalidInputError(f"--smoothing takes one weight or three (M,A,B), got {len(vals)}: {text!r}")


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

    if args.out is None:
        return _fail("the output map is required: --out MAP.nc (or -o MAP.nc)")
    out = Path(args.out)
    try:
        if out.suffix.lower() not in (".nc", ".npz", ".csv"):
            raise InvalidInputError(f"output {out} must end in .nc, .npz or .csv")
        if not out.parent.exists():
            raise InvalidInputError(f"output folder {out.parent} does not exist")
        if args.cell is not None and not (math.isfinite(args.cell) and args.cell > 0):
            raise InvalidInputError(f"--cell must be a finite number of metres > 0, got {args.cell}")
        if args.least_squares and args.huber is not None:
            raise InvalidInputError("--huber and --least-squares exclude each other")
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
            std_bias=args.std_bias,
            stderr=not args.no_stderr,
            rng=args.seed,
        )
        fit.map.save(out)
    except (MagoptError, OSError, ValueError) as exc:
        return _fail(_one_line(exc), exc)
    print(f"survey:     {args.survey}")
    print(fit.summary())
    if fit.cv_scores:
        print("cross-validation (mean held-out loss per reading, noise units):")
        for c in fit.cv_scores:
            s = c.smoothing
            print(f"  m={s.m:<8g} a={s.a:<8g} b={s.b:<8g} score {c.score:.4f} +- {c.spread:.4f}")
    if fit.holdout is not None:
        print(
            f"expected error on a new path: RMS {fit.holdout.rms:.4g} {fit.map.units} "
            f"(robust {fit.holdout.robust_rms:.4g} {fit.map.units}; held-out {fit.holdout.kind})"
        )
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
    from magopt.maps.catalog import resolve
    from magopt.maps.survey import compare

    try:
        if args.diff is not None:  # issue 13: refuse a bad output before any work
            check_output("--diff", args.diff, suffixes=(".nc",))
        a = resolve(args.map_a)
        b = resolve(args.map_b)
        result = compare(a, b)
        if args.diff is not None:
            diff = Path(args.diff)
            if not diff.parent.exists():
                raise InvalidInputError(f"output folder {diff.parent} does not exist")
            with atomic_path(diff) as tmp:  # issue 13: never a partial file
                result.to_xarray().to_netcdf(tmp)
    except (MagoptError, OSError, ValueError) as exc:
        return _fail(_one_line(exc), exc)
    print(f"A: {args.map_a}")
    print(f"B: {args.map_b}")
    print(result.summary())
    if args.diff is not None:
        print(f"wrote: {args.diff}")
    return 0
