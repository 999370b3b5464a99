"""Describe a map file without fitting its spline: what ``magopt map info`` prints.

:func:`describe` reads a file (or a built-in map's file) with the same readers as
:meth:`MagneticMap.load <magopt.maps.grid.MagneticMap.load>` but stops before the
spline fit and the evaluation tables, so a 2000 x 2000 grid is described in well
under two seconds and a few times the file's size in memory. Gradient statistics
come from node differences (``numpy.gradient``), not from the spline.

Examples
--------
>>> from magopt.maps.describe import describe
>>> info = describe("lab")
>>> info.shape, info.spacing
((17, 25), (0.25, 0.25))
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from magopt.errors import MapFileError

__all__ = ["MapInfo", "describe"]


@dataclass(frozen=True)
class MapInfo:
    """What a map file holds (see :func:`describe`).

    Parameters
    ----------
    source : str
        The file (or built-in name) described.
    format : str
        ``"netcdf"``, ``"csv"``, ``"npz"`` or ``"magnav"``.
    shape : tuple of int
        ``(ny, nx)`` nodes (after any geographic resampling).
    bounds : tuple
        ``((xmin, xmax), (ymin, ymax))``, metres.
    spacing : tuple of float
        Median node spacing ``(dx, dy)``, metres.
    units : str
        Units of the field values.
    smoothing : float
        Stored smoothing (target RMS misfit, in ``units``).
    valid_nodes : int
        Nodes holding data (not masked, finite).
    masked_nodes : int
        Nodes marked invalid by the file.
    nan_nodes : int
        Unmasked nodes with a NaN value (what the ``fill=`` policy handles).
    has_heading_model : bool
        Whether the file has ``heading_cos``/``heading_sin``.
    value_range : tuple of float
        ``(min, mean, max)`` of the valid node values, in ``units``.
    gradient : tuple of float
        ``(median, max)`` of the node-difference gradient magnitude, ``units``/m.
    crs : str or None
        The local projection of a geographic grid (PROJ string).
    attrs : dict
        The file's metadata.
    """

    source: str
    format: str
    shape: tuple[int, int]
    bounds: tuple[tuple[float, float], tuple[float, float]]
    spacing: tuple[float, float]
    units: str
    smoothing: float
    valid_nodes: int
    masked_nodes: int
    nan_nodes: int
    has_heading_model: bool
    value_range: tuple[float, float, float]
    gradient: tuple[float, float]
    crs: str | None = None
    attrs: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict (tuples as lists, NaN as ``None``, attrs as text or numbers)."""

        def clean(o: Any) -> Any:
            if isinstance(o, dict):
                return {str(k): clean(x) for k, x in o.items()}
            if isinstance(o, (list, tuple)):
                return [clean(x) for x in o]
            if isinstance(o, (np.integer, np.bool_)):
                return o.item()
            if isinstance(o, (float, np.floating)):
                return None if not math.isfinite(float(o)) else float(o)
            if isinstance(o, np.ndarray):
                return clean(o.tolist())
            return o if isinstance(o, (str, int, bool)) or o is None else str(o)

        return clean(asdict(self))  # type: ignore[no-any-return]

    def text(self) -> str:
        """Return the human-readable summary ``magopt map info`` prints."""
        (x0, x1), (y0, y1) = self.bounds
        ny, nx = self.shape
        vmin, vmean, vmax = self.value_range
        lines = [
            f"map          {self.source} ({self.format})",
            f"grid         {nx} x {ny} nodes, spacing {self.spacing[0]:g} x {self.spacing[1]:g} m",
            f"extent       x = [{x0:g}, {x1:g}] m, y = [{y0:g}, {y1:g}] m ({x1 - x0:g} m x {y1 - y0:g} m)",
            f"anomaly      min {vmin:.1f}, max {vmax:.1f}, mean {vmean:.1f} {self.units}",
            f"|gradient|   median {self.gradient[0]:.3g}, max {self.gradient[1]:.3g} {self.units}/m (node differences)",
            f"heading      {'yes' if self.has_heading_model else 'no'}",
            f"valid nodes  {self.valid_nodes} of {nx * ny} ({self.masked_nodes} masked, {self.nan_nodes} NaN)",
            f"smoothing    {self.smoothing:g} {self.units} RMS",
        ]
        if self.crs:
            lines.append(f"projection   {self.crs}")
        return "\n".join(lines)


def _gradient_stats(
    vals: np.ndarray, x: np.ndarray, y: np.ndarray, rows: int = 256
) -> tuple[float, float]:
    """Median and max of the node-difference gradient magnitude, in blocks of rows (bounded memory)."""
    mags: list[np.ndarray] = []
    ny = vals.shape[0]
    for j0 in range(0, ny, rows):
        lo, hi = max(j0 - 1, 0), min(j0 + rows + 1, ny)
        block = vals[lo:hi]
        if hi - lo > 1:
            gy, gx = np.gradient(block, y[lo:hi], x)
        else:
            gy, gx = np.zeros_like(block), np.gradient(block, x, axis=1)
        g = np.hypot(gx, gy)[j0 - lo : j0 - lo + min(rows, ny - j0)].astype(np.float32)
        mags.append(g[np.isfinite(g)])
    allg = np.concatenate(mags)
    if allg.size == 0:
        return (math.nan, math.nan)
    return (float(np.median(allg)), float(allg.max()))


def _file(source: str | Path) -> Path:
    from magopt.maps.catalog import names
    from magopt.maps.catalog import path as builtin_path

    if isinstance(source, str) and source in names():
        return builtin_path(source)
    p = Path(source).expanduser()
    if not p.is_file():
        raise MapFileError(
            f"{str(source)!r} is neither a built-in map ({', '.join(names())}) nor an existing file"
        )
    return p


def describe(
    source: str | Path, variable: str | None = None, *, xy_units: str = "auto", projection: str = "tmerc"
) -> MapInfo:
    """Describe a map file or built-in map without building its spline.

    Parameters
    ----------
    source : str or Path
        A built-in name (``"lab"``, ...) or a file in any format ``load`` reads.
    variable : str, optional
        netCDF variable, as for :meth:`MagneticMap.load <magopt.maps.grid.MagneticMap.load>`.
    xy_units : {"auto", "deg", "rad", "m"}
        Axis units of a MagNav.jl file, as for ``load``.
    projection : {"tmerc", "aeqd"}
        Local projection of a geographic grid, as for ``load``.

    Returns
    -------
    MapInfo
        Grid, extent, masks, value and gradient statistics, metadata.

    Raises
    ------
    MapFileError
        A missing, unreadable or malformed file (the same messages as ``load``).
    """
    from magopt.maps import io

    path = _file(source)
    suffix = path.suffix.lower()
    if suffix not in io.LOAD_SUFFIXES:
        raise MapFileError(f"cannot read {path}: unknown suffix {suffix!r}; use {', '.join(io.LOAD_SUFFIXES)}")
    if suffix == ".nc":
        kw, fmt = io._read_nc(path, variable, "mask", projection), "netcdf"
    elif suffix == ".npz":
        kw, fmt = io._read_npz(path), "npz"
    elif suffix == ".csv":
        kw, fmt = io._read_csv(path), "csv"
    else:
        from magopt.maps.readers import read_magnav

        kw, fmt = read_magnav(path, xy_units=xy_units, fill="mask", projection=projection), "magnav"  # type: ignore[arg-type]
    x = np.asarray(kw["x"], dtype=float)
    y = np.asarray(kw["y"], dtype=float)
    vals = np.asarray(kw["values"], dtype=float)
    if vals.shape != (y.size, x.size) or x.size < 2 or y.size < 2:
        raise MapFileError(f"map file {path}: values of shape {vals.shape} do not match {y.size} y and {x.size} x")
    mask = kw.get("mask")
    marked = np.ones(vals.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    finite = np.isfinite(vals)
    good = marked & finite
    del finite
    dx, dy = float(np.median(np.abs(np.diff(x)))), float(np.median(np.abs(np.diff(y))))
    nan_nodes = int(marked.sum() - good.sum())
    if good.any():
        if not good.all():
            vals = vals if vals.flags.writeable else vals.copy()
            vals[~good] = np.nan  # the reader's own array: no second copy of a big grid
        vr = (float(np.nanmin(vals)), float(np.nanmean(vals)), float(np.nanmax(vals)))
        grad = _gradient_stats(vals, x, y)
    else:
        grad, vr = (math.nan, math.nan), (math.nan, math.nan, math.nan)
    attrs = dict(kw.get("attrs") or {})
    return MapInfo(
        source=str(source),
        format=fmt,
        shape=(int(y.size), int(x.size)),
        bounds=((float(x.min()), float(x.max())), (float(y.min()), float(y.max()))),
        spacing=(dx, dy),
        units=str(kw.get("units", "nT")),
        smoothing=float(kw.get("smoothing", 0.0)),
        valid_nodes=int(good.sum()),
        masked_nodes=int((~marked).sum()),
        nan_nodes=nan_nodes,
        has_heading_model=kw.get("heading_cos") is not None,
        value_range=vr,
        gradient=grad,
        crs=str(attrs["crs"]) if isinstance(attrs.get("crs"), str) else None,
        attrs=attrs,
    )
