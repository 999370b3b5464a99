"""Magnetic anomaly maps: a smoothed cubic B-spline with numpy and CasADi faces.

A :class:`MagneticMap` fits one cubic smoothing spline to grid node values
(scipy's FITPACK, :class:`scipy.interpolate.RectBivariateSpline`) and exposes
that *same* spline twice:

* a vectorised numpy face (:meth:`MagneticMap.value`, :meth:`~MagneticMap.gradient`,
  :meth:`~MagneticMap.hessian`, :meth:`~MagneticMap.derivatives` on ``(N, 2)``
  points), evaluated from a per-cell bicubic coefficient table by a compiled
  kernel, and
* a CasADi face (:meth:`MagneticMap.casadi`), a differentiable
  ``casadi.Function`` built with ``casadi.Function.bspline`` from the fitted
  B-spline coefficients.

Both faces agree to round-off (values, gradients and Hessians, relative
differences around ``1e-14``) on any grid: regular or rectilinear, a
decimetre lab or a 500 m airborne grid far from the origin.

Conventions: ``x`` is east and ``y`` north, in metres; field values in nT (or
the units stored in :attr:`MagneticMap.units`). Grid values have shape
``(ny, nx)``: row ``j`` is ``y[j]``, column ``i`` is ``x[i]``.

Map files (:meth:`MagneticMap.save`, :meth:`MagneticMap.load`):

* netCDF ``.nc``: coordinates ``x``, ``y`` (m), variable ``anomaly`` with dims
  ``(y, x)``, optional ``heading_cos``, ``heading_sin`` (same dims) and
  ``valid`` (1 where a node holds data); attributes ``units``, ``smoothing``.
* CSV ``.csv``: header ``x,y,value`` (+ optional ``heading_cos,heading_sin``,
  ``valid``), one grid node per line in any order; optional leading
  ``# key: value`` comment lines (``units``, ``smoothing``).
* NPZ ``.npz``: arrays ``x``, ``y``, ``values`` (+ optional ``heading_cos``,
  ``heading_sin``, ``valid``, ``smoothing``, ``units``, ``attrs_json``).

Masked nodes are written as NaN (with ``valid = 0``).

Examples
--------
>>> import numpy as np
>>> import magopt as mo
>>> x = np.linspace(0.0, 3.0, 13); y = np.linspace(0.0, 2.0, 9)
>>> X, Y = np.meshgrid(x, y)
>>> m = mo.MagneticMap.from_grid(x, y, 100.0 * X + 50.0 * Y)
>>> round(float(m.value([[1.0, 1.0]])[0]), 9)
150.0
>>> m.gradient([[1.0, 1.0]]).round(6).tolist()
[[100.0, 50.0]]
>>> m.value([[4.0, 1.0]], outside="nan").tolist()
[nan]
"""

from __future__ import annotations

import csv
import io
import json
import math
import numbers
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import (
    InvalidInputError,
    MapAxisError,
    MapError,
    MapFileError,
    MapNaNError,
    OutsideMapError,
)
from magopt.maps._bicubic import BicubicTable, fit_table

if TYPE_CHECKING:
    import casadi
    import xarray

__all__ = ["MagneticMap", "OutsidePolicy", "as_points"]

OutsidePolicy = Literal["raise", "nan", "clamp"]
_OUTSIDE = ("raise", "nan", "clamp")
_FILL_WORDS = ("nearest", "mask")
_SUFFIXES = (".nc", ".csv", ".npz")
_GRID_NAMES = ("values", "heading_cos", "heading_sin")


def as_points(xy: ArrayLike, name: str = "xy") -> NDArray[np.float64]:
    """Return ``xy`` as a float array of shape ``(N, 2)``.

    A single point of shape ``(2,)`` becomes ``(1, 2)``.

    Parameters
    ----------
    xy : array_like, shape (N, 2) or (2,)
        Positions in metres.
    name : str
        Name used in the error message.

    Returns
    -------
    ndarray, shape (N, 2)
        The points as float64.

    Raises
    ------
    InvalidInputError
        Not numeric, or another shape.
    """
    try:
        arr = np.asarray(xy, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be numeric positions of shape (N, 2) in metres: {exc}") from exc
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InvalidInputError(f"{name} must have shape (N, 2) or (2,), got {arr.shape}")
    return arr


# ---------------------------------------------------------------------------- validation
def _as_float_array(a: Any, name: str, error: type[MapError]) -> NDArray[np.float64]:
    try:
        return np.array(a, dtype=float)  # a copy: the map owns its data
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be numeric: {exc}") from exc


def _check_axis(a: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = _as_float_array(a, f"axis {name}", MapAxisError)
    if arr.ndim != 1:
        raise MapAxisError(f"axis {name} must be 1-D, got shape {arr.shape}")
    if arr.size < 4:
        raise MapAxisError(f"axis {name} needs at least 4 nodes for a cubic spline, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        k = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise MapAxisError(f"axis {name} contains a non-finite coordinate {float(arr[k])!r} at index {k}")
    d = np.diff(arr)
    if np.any(d == 0):
        k = int(np.flatnonzero(d == 0)[0])
        raise MapAxisError(
            f"axis {name} has a duplicate coordinate {float(arr[k])!r} at indices {k} and {k + 1}; "
            "axes must be strictly increasing"
        )
    if np.any(d < 0):
        k = int(np.flatnonzero(d < 0)[0])
        raise MapAxisError(
            f"axis {name} must be strictly increasing; {float(arr[k + 1])!r} at index {k + 1} follows {float(arr[k])!r}"
        )
    return arr


def _check_grid(v: ArrayLike | None, shape: tuple[int, int], name: str) -> NDArray[np.float64] | None:
    if v is None:
        return None
    arr = _as_float_array(v, name, MapError)
    if arr.shape != shape:
        raise MapError(f"{name} must have shape (ny, nx) = {shape} (rows along y, columns along x), got {arr.shape}")
    return arr


def _check_mask(mask: ArrayLike | None, shape: tuple[int, int]) -> NDArray[np.bool_]:
    if mask is None:
        return np.ones(shape, dtype=bool)
    m = np.asarray(mask)
    if m.shape != shape:
        raise MapError(f"mask must have shape (ny, nx) = {shape}, got {m.shape}")
    if m.dtype != bool:
        if not (np.issubdtype(m.dtype, np.number) and np.all(np.isin(m, (0, 1)))):
            raise MapError(f"mask must be boolean (or 0/1), got dtype {m.dtype}")
    return m.astype(bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _check_smoothing(smoothing: Any, units: str) -> float:
    if not (_is_real(smoothing) and math.isfinite(float(smoothing)) and float(smoothing) >= 0):
        raise MapError(f"smoothing must be a finite number >= 0 (target RMS misfit in {units}), got {smoothing!r}")
    return float(smoothing)


def _check_fill(fill: Any) -> None:
    if fill is None or (isinstance(fill, str) and fill in _FILL_WORDS):
        return
    if _is_real(fill) and math.isfinite(float(fill)):
        return
    raise MapError(f"fill must be None, 'nearest', 'mask' or a finite number, got {fill!r}")


def _nearest_fill(
    values: NDArray[np.float64], bad: NDArray[np.bool_], sampling: tuple[float, float]
) -> NDArray[np.float64]:
    """Replace ``values[bad]`` by the value of the nearest good node (distances in metres on the median cell)."""
    from scipy import ndimage

    idx = ndimage.distance_transform_edt(bad, sampling=sampling, return_distances=False, return_indices=True)
    return values[tuple(idx)]


def _fit(
    x: NDArray[np.float64], y: NDArray[np.float64], values: NDArray[np.float64], smoothing: float, name: str
) -> BicubicTable:
    try:
        return fit_table(x, y, values, smoothing)
    except ValueError as exc:  # FITPACK refuses (e.g. storage limits with smoothing > 0)
        raise MapError(f"the smoothing spline fit of {name} failed (smoothing={smoothing:g}): {exc}") from exc


def _cells_valid(valid: NDArray[np.bool_]) -> NDArray[np.bool_]:
    return valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:]


class MagneticMap:
    """A magnetic anomaly map on a regular or rectilinear grid.

    Build with :meth:`from_grid` (node values) or :meth:`load` (a file); the
    constructor takes the same arguments as :meth:`from_grid`.

    Parameters
    ----------
    x : array_like, shape (nx,)
        Easting of the grid nodes, metres, strictly increasing, ``nx >= 4``;
        any spacing (rectilinear grids are fine) and any origin.
    y : array_like, shape (ny,)
        Northing of the grid nodes, metres, strictly increasing, ``ny >= 4``.
    values : array_like, shape (ny, nx)
        Anomaly at the nodes (nT), the heading-free baseline when a heading
        model is given.
    smoothing : float, optional
        Target RMS misfit of the spline at the nodes, in the values' units
        (nT): FITPACK's smoothing factor (the sum of squared residuals) is
        ``s = nx * ny * smoothing**2``, so the fitted spline leaves an RMS
        misfit of about ``smoothing`` (less if even the smoothest cubic
        spline on the node knots fits better). ``0`` (default) interpolates
        the nodes exactly. A value near the survey noise level smooths noise
        without erasing features; it means the same on any map scale. The
        heading-model grids are fitted with the same value.
    heading_cos, heading_sin : array_like, shape (ny, nx), optional
        Heading model: the field read at heading ``theta`` (radians, the
        vehicle's convention, counter-clockwise from east) is
        ``h + heading_cos * cos(theta) + heading_sin * sin(theta)`` (nT).
        Both or neither.
    mask : array_like of bool, shape (ny, nx), optional
        ``True`` where the node holds trustworthy data. A point is inside the
        map if it lies in (or on the edge of) a grid cell whose four nodes are
        all valid. The values of masked nodes are not used: the spline is fitted
        with each masked node set to its nearest valid node's value.
    fill : {None, "nearest", "mask"} or float, optional
        What to do with non-finite (NaN) node values at unmasked nodes.
        ``None`` (default) raises :class:`~magopt.errors.MapNaNError`;
        ``"nearest"`` copies the nearest finite node; a number puts that value;
        ``"mask"`` masks those nodes (queries there are outside the map).
        NaN at nodes already masked by ``mask`` needs no fill.
    units : str, optional
        Units of the field values, default ``"nT"``.
    attrs : mapping, optional
        Provenance and metadata, stored in files.

    Raises
    ------
    MapAxisError
        Axes not 1-D, too short, not strictly increasing, or non-finite.
    MapError
        Shape mismatch, bad smoothing or fill, a half-given heading model, or
        no valid cell.
    MapNaNError
        Non-finite values without a ``fill=`` policy.
    """

    def __init__(
        self,
        x: ArrayLike,
        y: ArrayLike,
        values: ArrayLike,
        smoothing: float = 0.0,
        *,
        heading_cos: ArrayLike | None = None,
        heading_sin: ArrayLike | None = None,
        mask: ArrayLike | None = None,
        fill: str | float | None = None,
        units: str = "nT",
        attrs: Mapping[str, Any] | None = None,
    ) -> None:
        if not (isinstance(units, str) and units.strip()):
            raise MapError(f"units must be a non-empty string such as 'nT', got {units!r}")
        xa = _check_axis(x, "x")
        ya = _check_axis(y, "y")
        shape = (ya.size, xa.size)
        s = _check_smoothing(smoothing, units)
        _check_fill(fill)
        vals = _check_grid(values, shape, "values")
        if vals is None:
            raise MapError("values are required")
        hc = _check_grid(heading_cos, shape, "heading_cos")
        hs = _check_grid(heading_sin, shape, "heading_sin")
        if (hc is None) != (hs is None):
            raise MapError("a heading model needs both heading_cos and heading_sin, got only one")
        valid = _check_mask(mask, shape)
        grids: dict[str, NDArray[np.float64]] = {"values": vals}
        if hc is not None and hs is not None:
            grids["heading_cos"] = hc
            grids["heading_sin"] = hs

        # non-finite values at unmasked nodes: the fill= policy
        bad = {k: ~np.isfinite(g) & valid for k, g in grids.items()}
        counts = {k: int(b.sum()) for k, b in bad.items() if b.any()}
        if counts:
            if fill is None:
                what = ", ".join(f"{k}: {n}" for k, n in counts.items())
                raise MapNaNError(
                    f"map has non-finite (NaN/inf) node values ({what} of {vals.size} nodes); pass "
                    "fill='nearest', fill='mask' (treat those nodes as outside the map) or fill=<number>"
                )
            if fill == "mask":
                for b in bad.values():
                    valid &= ~b
            elif fill != "nearest":
                for k in counts:
                    grids[k][bad[k]] = float(fill)  # type: ignore[arg-type]
        if not valid.any():
            raise MapError("every node of the map is masked or non-finite; nothing is inside")
        cell_valid = _cells_valid(valid)
        if not cell_valid.any():
            raise MapError("no grid cell has four valid corner nodes; nothing is inside the map")
        # the spline sees trusted data only: untrusted nodes take their nearest trusted node's value
        sampling = (float(np.median(np.diff(ya))), float(np.median(np.diff(xa))))
        for k, g in grids.items():
            good = valid & np.isfinite(g)
            if not good.all():
                if not good.any():
                    raise MapNaNError(f"{k} has no finite value at a valid node; nothing to fit")
                grids[k] = _nearest_fill(g, ~good, sampling)

        self._x = xa
        self._y = ya
        self._values = grids["values"]
        self._heading_cos = grids.get("heading_cos")
        self._heading_sin = grids.get("heading_sin")
        self._valid = valid
        self._cell_valid = cell_valid
        self._has_mask = not bool(np.all(valid))
        self._smoothing = s
        self._units = units
        self._attrs = dict(attrs or {})
        for arr in (self._x, self._y, self._valid, self._cell_valid, *grids.values()):
            arr.setflags(write=False)
        self._table = _fit(xa, ya, self._values, s, "values")
        self._head_tables: tuple[BicubicTable, BicubicTable] | None = None
        if self._heading_cos is not None and self._heading_sin is not None:
            self._head_tables = (
                _fit(xa, ya, self._heading_cos, s, "heading_cos"),
                _fit(xa, ya, self._heading_sin, s, "heading_sin"),
            )
        self._casadi_cache: dict[tuple[str, bool], Any] = {}

    # ------------------------------------------------------------------ build
    @classmethod
    def from_grid(
        cls,
        x: ArrayLike,
        y: ArrayLike,
        values: ArrayLike,
        smoothing: float = 0.0,
        **kwargs: Any,
    ) -> MagneticMap:
        """Fit a map to node values on a (rectilinear) grid.

        Parameters
        ----------
        x : array_like, shape (nx,)
            Easting of the nodes, metres, strictly increasing, ``nx >= 4``.
        y : array_like, shape (ny,)
            Northing of the nodes, metres, strictly increasing, ``ny >= 4``.
        values : array_like, shape (ny, nx)
            Anomaly at the nodes, nT.
        smoothing : float, optional
            Target RMS misfit at the nodes (nT); 0 interpolates.
        **kwargs
            ``heading_cos``, ``heading_sin``, ``mask``, ``fill``, ``units``,
            ``attrs``, as for :class:`MagneticMap`.

        Returns
        -------
        MagneticMap
            The fitted map.
        """
        return cls(x, y, values, smoothing, **kwargs)

    # ------------------------------------------------------------- properties
    @property
    def x(self) -> NDArray[np.float64]:
        """Node eastings, metres, shape ``(nx,)`` (a copy)."""
        return self._x.copy()

    @property
    def y(self) -> NDArray[np.float64]:
        """Node northings, metres, shape ``(ny,)`` (a copy)."""
        return self._y.copy()

    @property
    def values(self) -> NDArray[np.float64]:
        """Node values the spline was fitted to, shape ``(ny, nx)``, in :attr:`units` (a copy).

        Filled values at NaN nodes (``fill=``) and the nearest valid value at
        masked nodes; see :attr:`valid`.
        """
        return self._values.copy()

    @property
    def heading_cos(self) -> NDArray[np.float64] | None:
        """Heading model cosine coefficients, shape ``(ny, nx)``, in :attr:`units`, or ``None``."""
        return None if self._heading_cos is None else self._heading_cos.copy()

    @property
    def heading_sin(self) -> NDArray[np.float64] | None:
        """Heading model sine coefficients, shape ``(ny, nx)``, in :attr:`units`, or ``None``."""
        return None if self._heading_sin is None else self._heading_sin.copy()

    @property
    def has_heading_model(self) -> bool:
        """Whether the map carries a heading model."""
        return self._head_tables is not None

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Node validity mask, shape ``(ny, nx)``; cells touching a ``False`` node are outside (a copy)."""
        return self._valid.copy()

    @property
    def has_mask(self) -> bool:
        """Whether some node is masked (then :meth:`contains` checks cells, not only the bounds)."""
        return self._has_mask

    @property
    def smoothing(self) -> float:
        """Target RMS misfit of the spline at the nodes, in :attr:`units`."""
        return self._smoothing

    @property
    def units(self) -> str:
        """Units of the field values."""
        return self._units

    @property
    def attrs(self) -> dict[str, Any]:
        """Metadata and provenance (a copy)."""
        return dict(self._attrs)

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape ``(ny, nx)``."""
        return (self._y.size, self._x.size)

    @property
    def bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((xmin, xmax), (ymin, ymax))`` in metres."""
        return ((float(self._x[0]), float(self._x[-1])), (float(self._y[0]), float(self._y[-1])))

    @property
    def spacing(self) -> tuple[float, float]:
        """Median node spacing ``(dx, dy)`` in metres."""
        return (float(np.median(np.diff(self._x))), float(np.median(np.diff(self._y))))

    @property
    def extent(self) -> tuple[float, float]:
        """Width and height ``(xmax - xmin, ymax - ymin)`` in metres."""
        (x0, x1), (y0, y1) = self.bounds
        return (x1 - x0, y1 - y0)

    @property
    def table(self) -> BicubicTable:
        """The per-cell bicubic coefficient table of the anomaly spline (read-only use).

        Its knot cells are the spline's, not the grid's (an interpolating
        spline has no knot at the second and second-to-last node of each axis;
        a smoothing spline has fewer knots).
        """
        return self._table

    @property
    def heading_tables(self) -> tuple[BicubicTable, BicubicTable] | None:
        """Bicubic tables of the heading model ``(heading_cos, heading_sin)``, or ``None``."""
        return self._head_tables

    def __getstate__(self) -> dict[str, Any]:
        # CasADi functions are rebuilt on demand (smaller pickles for worker processes)
        state = self.__dict__.copy()
        state["_casadi_cache"] = {}
        return state

    def __repr__(self) -> str:
        (x0, x1), (y0, y1) = self.bounds
        ny, nx = self.shape
        return (
            f"MagneticMap({nx}x{ny} nodes, x=[{x0:g}, {x1:g}] m, y=[{y0:g}, {y1:g}] m, "
            f"smoothing={self._smoothing:g} {self._units}, heading_model={self.has_heading_model}, "
            f"masked_nodes={int((~self._valid).sum())})"
        )

    # ----------------------------------------------------------------- queries
    def contains(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether points lie inside the map (and not in a masked cell).

        Parameters
        ----------
        xy : array_like, shape (N, 2) or (2,)
            Positions in metres.

        Returns
        -------
        ndarray of bool, shape (N,)
            ``True`` inside the grid bounds (edges included) and in, or on the
            edge of, a cell whose four nodes are valid. ``False`` for NaN.
        """
        p = as_points(xy)
        (x0, x1), (y0, y1) = self.bounds
        with np.errstate(invalid="ignore"):
            inside = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
        if self._has_mask and np.any(inside):
            idx = np.flatnonzero(inside)
            px, py = p[idx, 0], p[idx, 1]
            nx2, ny2 = self._x.size - 2, self._y.size - 2
            # a point on a grid line belongs to the cells on both sides
            ixs = [np.clip(np.searchsorted(self._x, px, side=sd) - 1, 0, nx2) for sd in ("left", "right")]
            iys = [np.clip(np.searchsorted(self._y, py, side=sd) - 1, 0, ny2) for sd in ("left", "right")]
            cv = self._cell_valid
            inside[idx] = cv[iys[0], ixs[0]] | cv[iys[0], ixs[1]] | cv[iys[1], ixs[0]] | cv[iys[1], ixs[1]]
        return inside

    def _prepare(self, xy: ArrayLike, outside: str) -> tuple[NDArray[np.float64], NDArray[np.bool_] | None]:
        """Points to evaluate (inside the bounds) and which results to set to NaN (or None)."""
        if not (isinstance(outside, str) and outside in _OUTSIDE):
            raise InvalidInputError(f"outside must be one of {_OUTSIDE}, got {outside!r}")
        p = as_points(xy)
        inside = self.contains(p)
        if bool(np.all(inside)):
            return p, None
        (x0, x1), (y0, y1) = self.bounds
        finite = np.all(np.isfinite(p), axis=1)
        if outside == "raise":
            bad = np.flatnonzero(~inside)
            nonfinite = int((~finite).sum())
            what = f" ({nonfinite} of them not finite)" if nonfinite else ""
            raise OutsideMapError(
                f"{bad.size} of {p.shape[0]} point(s) lie outside the map x=[{x0:g}, {x1:g}], "
                f"y=[{y0:g}, {y1:g}] m or in masked cells{what}; first: {p[bad[0]].tolist()}. "
                "Pass outside='nan' or outside='clamp' to allow this"
            )
        q = np.empty_like(p)
        q[:, 0] = np.clip(np.nan_to_num(p[:, 0], nan=x0), x0, x1)
        q[:, 1] = np.clip(np.nan_to_num(p[:, 1], nan=y0), y0, y1)
        if outside == "clamp":
            # clamped to the bounding box; NaN points and points in masked cells give NaN
            drop = ~finite
            if self._has_mask:
                drop |= ~self.contains(q)
            return q, (drop if drop.any() else None)
        return q, ~inside

    @staticmethod
    def _eval(
        table: BicubicTable, p: NDArray[np.float64], order: int, drop: NDArray[np.bool_] | None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        v, g, h = table.evaluate(p[:, 0], p[:, 1], order)
        if drop is not None:
            v[drop] = np.nan
            if order >= 1:
                g[drop] = np.nan
            if order >= 2:
                h[drop] = np.nan
        return v, g, h

    def _heading(self, heading: ArrayLike, n: int) -> NDArray[np.float64]:
        try:
            th = np.asarray(heading, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"heading must be numeric (radians): {exc}") from exc
        if th.ndim > 1 or (th.ndim == 1 and th.shape[0] != n):
            raise InvalidInputError(f"heading must be a scalar or have shape ({n},) like the points, got {th.shape}")
        if not np.all(np.isfinite(th)):
            raise InvalidInputError("heading contains non-finite values")
        return np.broadcast_to(th, (n,))

    def value(
        self, xy: ArrayLike, heading: ArrayLike | None = None, outside: OutsidePolicy = "raise"
    ) -> NDArray[np.float64]:
        """Field at points, nT.

        Parameters
        ----------
        xy : array_like, shape (N, 2) or (2,)
            Positions in metres.
        heading : array_like, shape (N,) or scalar, optional
            Vehicle heading in radians. When given and the map has a heading
            model, the heading effect ``a cos(theta) + b sin(theta)`` is added
            (a map without a heading model ignores it).
        outside : {"raise", "nan", "clamp"}
            Points outside the map (or in masked cells): raise
            :class:`~magopt.errors.OutsideMapError` (default), return NaN, or
            clamp to the bounding box (masked cells and NaN points still give
            NaN).

        Returns
        -------
        ndarray, shape (N,)
            Field values in :attr:`units`.
        """
        p, drop = self._prepare(xy, outside)
        v = self._eval(self._table, p, 0, drop)[0]
        if heading is not None:
            th = self._heading(heading, p.shape[0])
            if self._head_tables is not None:
                a = self._eval(self._head_tables[0], p, 0, drop)[0]
                b = self._eval(self._head_tables[1], p, 0, drop)[0]
                v = v + a * np.cos(th) + b * np.sin(th)
        return v

    def gradient(self, xy: ArrayLike, outside: OutsidePolicy = "raise") -> NDArray[np.float64]:
        """Gradient of the anomaly (heading-free baseline), nT/m.

        Parameters
        ----------
        xy : array_like, shape (N, 2) or (2,)
            Positions in metres.
        outside : {"raise", "nan", "clamp"}
            Policy for points outside the map, as in :meth:`value`.

        Returns
        -------
        ndarray, shape (N, 2)
            ``[dh/dx, dh/dy]``.
        """
        p, drop = self._prepare(xy, outside)
        return self._eval(self._table, p, 1, drop)[1]

    def hessian(self, xy: ArrayLike, outside: OutsidePolicy = "raise") -> NDArray[np.float64]:
        """Hessian of the anomaly, nT/m^2.

        Parameters
        ----------
        xy : array_like, shape (N, 2) or (2,)
            Positions in metres.
        outside : {"raise", "nan", "clamp"}
            Policy for points outside the map, as in :meth:`value`.

        Returns
        -------
        ndarray, shape (N, 2, 2)
            Symmetric second derivatives ``[[h_xx, h_xy], [h_xy, h_yy]]``.
        """
        p, drop = self._prepare(xy, outside)
        return self._eval(self._table, p, 2, drop)[2]

    def derivatives(
        self, xy: ArrayLike, outside: OutsidePolicy = "raise"
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Value, gradient and Hessian of the anomaly in one pass.

        Parameters
        ----------
        xy : array_like, shape (N, 2) or (2,)
            Positions in metres.
        outside : {"raise", "nan", "clamp"}
            Policy for points outside the map, as in :meth:`value`.

        Returns
        -------
        value : ndarray, shape (N,)
            nT.
        gradient : ndarray, shape (N, 2)
            nT/m.
        hessian : ndarray, shape (N, 2, 2)
            nT/m^2.
        """
        p, drop = self._prepare(xy, outside)
        return self._eval(self._table, p, 2, drop)

    def heading_effect(self, xy: ArrayLike, outside: OutsidePolicy = "raise") -> NDArray[np.float64]:
        """Heading-model coefficients ``(a, b)`` at points, nT.

        The field read at heading ``theta`` is
        ``value(xy) + a * cos(theta) + b * sin(theta)``.

        Parameters
        ----------
        xy : array_like, shape (N, 2) or (2,)
            Positions in metres.
        outside : {"raise", "nan", "clamp"}
            Policy for points outside the map, as in :meth:`value`.

        Returns
        -------
        ndarray, shape (N, 2)
            Columns ``a`` (times ``cos theta``) and ``b`` (times ``sin theta``);
            zeros when the map has no heading model.
        """
        p, drop = self._prepare(xy, outside)
        out = np.zeros((p.shape[0], 2))
        if self._head_tables is not None:
            out[:, 0] = self._eval(self._head_tables[0], p, 0, drop)[0]
            out[:, 1] = self._eval(self._head_tables[1], p, 0, drop)[0]
        elif drop is not None:
            out[drop] = np.nan
        return out

    # ------------------------------------------------------------------ CasADi
    def casadi(self, heading: bool = False, name: str = "h") -> casadi.Function:
        """Return the same spline as a differentiable CasADi function.

        Built once (and cached) with ``casadi.Function.bspline`` from the
        fitted B-spline coefficients (fast even on large grids, unlike
        ``casadi.interpolant``); it equals the numpy face to round-off,
        derivatives included.

        **Outside the grid the CasADi B-spline returns 0 with zero gradient**
        (it knows neither the map's bounds nor its mask; the bounds themselves
        are inside): callers must keep positions inside, as the planners do
        with their map margin. The function is an MX B-spline node: it cannot
        be evaluated on ``casadi.SX`` symbols (and so not ``expand``-ed); take
        second derivatives as ``casadi.jacobian(casadi.gradient(h(p), p), p)``
        on ``MX`` symbols. Only two derivative levels work: CasADi 3.8.2
        aborts when a cubic B-spline is differentiated down to degree 0. For
        an objective that already contains the map Hessian (the observability
        Grammian) and needs IPOPT's exact Hessian, use
        :func:`magopt.guidance.objectives.casadi_field`, the same surface written
        exactly as a degree-5 B-spline.

        Parameters
        ----------
        heading : bool, optional
            If ``False`` (default) the function is ``h(p)`` with ``p`` a
            2-vector (metres). If ``True`` it is ``h(p, theta)`` (``theta`` in
            radians) including the heading model, which must exist.
        name : str, optional
            Name of the CasADi function.

        Returns
        -------
        casadi.Function
            Scalar field in :attr:`units`.

        Raises
        ------
        MapError
            ``heading=True`` on a map without a heading model.
        """
        import casadi as ca

        if not isinstance(heading, (bool, np.bool_)):
            raise InvalidInputError(f"heading must be True or False, got {heading!r}")
        if not (isinstance(name, str) and name.isidentifier()):
            raise InvalidInputError(f"name must be a valid identifier, got {name!r}")
        key = (name, bool(heading))
        if key in self._casadi_cache:
            return self._casadi_cache[key]
        if not heading:
            fn = _bspline(ca, name, self._table)
        else:
            if self._head_tables is None:
                raise MapError("this map has no heading model; call casadi(heading=False)")
            h0 = _bspline(ca, name + "_anomaly", self._table)
            a = _bspline(ca, name + "_hcos", self._head_tables[0])
            b = _bspline(ca, name + "_hsin", self._head_tables[1])
            p = ca.MX.sym("p", 2)
            th = ca.MX.sym("theta")
            fn = ca.Function(name, [p, th], [h0(p) + a(p) * ca.cos(th) + b(p) * ca.sin(th)], ["p", "theta"], ["h"])
        self._casadi_cache[key] = fn
        return fn

    # --------------------------------------------------------------------- I/O
    def _file_grids(self) -> dict[str, NDArray[np.float64]]:
        """Return the grids as written to files: NaN at masked nodes."""
        out = {"values": self._values}
        if self._heading_cos is not None and self._heading_sin is not None:
            out["heading_cos"] = self._heading_cos
            out["heading_sin"] = self._heading_sin
        if self._has_mask:
            out = {k: np.where(self._valid, g, np.nan) for k, g in out.items()}
        return out

    def to_xarray(self) -> xarray.Dataset:
        """Return the map as an ``xarray.Dataset`` in the netCDF layout of DESIGN.md.

        Returns
        -------
        xarray.Dataset
            Coordinates ``x``, ``y`` (m), variable ``anomaly`` (dims ``(y, x)``,
            NaN at masked nodes), optional ``heading_cos``, ``heading_sin`` and
            ``valid`` (int8, 1 where the node holds data); attributes
            ``units``, ``smoothing`` and the map's :attr:`attrs`.
        """
        import xarray as xr

        grids = self._file_grids()
        data: dict[str, Any] = {
            "anomaly": (("y", "x"), grids["values"], {"units": self._units, "long_name": "magnetic anomaly"})
        }
        for k in ("heading_cos", "heading_sin"):
            if k in grids:
                data[k] = (("y", "x"), grids[k], {"units": self._units, "long_name": f"heading model {k}"})
        if self._has_mask:
            data["valid"] = (("y", "x"), self._valid.astype(np.int8), {"long_name": "node holds data"})
        attrs = {str(k): _netcdf_attr(v) for k, v in self._attrs.items()}
        attrs.update({"smoothing": self._smoothing, "units": self._units, "Conventions": "magopt-map-1"})
        return xr.Dataset(
            data,
            coords={
                "x": ("x", self._x, {"units": "m", "long_name": "easting"}),
                "y": ("y", self._y, {"units": "m", "long_name": "northing"}),
            },
            attrs=attrs,
        )

    def save(self, path: str | Path) -> Path:
        """Write the map; the format follows the suffix (``.nc``, ``.csv``, ``.npz``).

        Node values, heading model, mask (masked nodes as NaN plus ``valid``),
        smoothing and units round-trip through :meth:`load` in every format;
        :attr:`attrs` round-trip through ``.nc`` and ``.npz`` (netCDF keeps
        strings and numbers; other values are written as text).

        Parameters
        ----------
        path : str or Path
            Output file. Parent folders must exist. Overwritten if present.

        Returns
        -------
        Path
            The path written.

        Raises
        ------
        MapFileError
            Unknown suffix, missing folder, or a failed write.
        """
        path = Path(path).expanduser()
        suffix = path.suffix.lower()
        if suffix not in _SUFFIXES:
            raise MapFileError(f"cannot save {path}: unknown suffix {suffix!r}; use .nc, .csv or .npz")
        if not path.parent.is_dir():
            raise MapFileError(f"cannot save {path}: folder {path.parent} does not exist")
        try:
            if suffix == ".nc":
                self.to_xarray().to_netcdf(path)
            elif suffix == ".npz":
                _save_npz(self, path)
            else:
                _save_csv(self, path)
        except OSError as exc:
            raise MapFileError(f"cannot write map file {path}: {exc}") from exc
        return path

    @classmethod
    def load(
        cls,
        path: str | Path,
        smoothing: float | None = None,
        fill: str | float | None = None,
        variable: str = "anomaly",
    ) -> MagneticMap:
        """Read a map from netCDF (``.nc``), CSV (``.csv``) or NPZ (``.npz``).

        Layouts are in the module docstring (and DESIGN.md). A strictly
        decreasing axis in a netCDF or NPZ file (north-up raster order) is
        reversed together with the data.

        Parameters
        ----------
        path : str or Path
            The file.
        smoothing : float, optional
            Override the smoothing stored in the file (nT RMS misfit).
        fill : {None, "nearest", "mask"} or float, optional
            Policy for NaN at nodes the file does not mark invalid, as for
            :class:`MagneticMap` (``None`` raises
            :class:`~magopt.errors.MapNaNError`).
        variable : str, optional
            netCDF data variable holding the anomaly, default ``"anomaly"``
            (GMT grids call it ``"z"``).

        Returns
        -------
        MagneticMap
            The map.

        Raises
        ------
        MapFileError
            Missing or unreadable file, unknown suffix, missing variable, or a
            CSV that is not a full grid.
        MapError
            Readable file with bad content (axes, NaN, shapes), as for
            :class:`MagneticMap`.
        """
        path = Path(path).expanduser()
        suffix = path.suffix.lower()
        if suffix not in _SUFFIXES:
            raise MapFileError(f"cannot read {path}: unknown suffix {suffix!r}; use .nc, .csv or .npz")
        if not path.is_file():
            raise MapFileError(f"map file {path} does not exist" + (" (it is a folder)" if path.is_dir() else ""))
        if smoothing is not None:
            _check_smoothing(smoothing, "the file's units")
        if suffix == ".nc":
            kw = _read_nc(path, variable)
        elif suffix == ".npz":
            kw = _read_npz(path)
        else:
            kw = _read_csv(path)
        if smoothing is not None:
            kw["smoothing"] = smoothing
        kw["attrs"].setdefault("source_file", str(path))
        return cls(fill=fill, **kw)


# ---------------------------------------------------------------------------- file helpers
def _netcdf_attr(v: Any) -> Any:
    """Convert to a value netCDF can store as an attribute (strings and numbers; other values as text)."""
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (str, int, float, np.integer, np.floating)):
        return v
    return json.dumps(v, default=str) if isinstance(v, (list, tuple, dict)) else str(v)


def _increasing(axis: NDArray[np.float64], grids: list[NDArray[np.float64] | None], dim: int) -> Any:
    """Reverse a strictly decreasing axis (and the grids along ``dim``); other axes pass unchanged."""
    if axis.ndim == 1 and axis.size > 1 and np.all(np.diff(axis) < 0):
        return axis[::-1], [None if g is None else np.flip(g, axis=dim) for g in grids]
    return axis, grids


def _read_nc(path: Path, variable: str) -> dict[str, Any]:
    import xarray as xr

    try:
        ds = xr.load_dataset(path)
    except Exception as exc:  # any reader failure is a file error
        raise MapFileError(f"cannot read netCDF map {path}: {type(exc).__name__}: {exc}") from exc
    for name in ("x", "y"):
        if name not in ds.variables:
            raise MapFileError(
                f"netCDF map {path} has no coordinate {name!r} (metres); it has {sorted(map(str, ds.variables))}"
            )
    if variable not in ds.data_vars:
        cands = [str(k) for k, v in ds.data_vars.items() if set(v.dims) == {"x", "y"}]
        hint = f"; pass variable={cands[0]!r}" if cands else ""
        raise MapFileError(
            f"netCDF map {path} has no variable {variable!r}; it has {sorted(map(str, ds.data_vars))}{hint}"
        )

    def grid(name: str) -> NDArray[np.float64] | None:
        if name not in ds.data_vars:
            return None
        da = ds[name]
        if set(da.dims) != {"x", "y"}:
            raise MapFileError(f"variable {name!r} in {path} must have dims (y, x), got {da.dims}")
        return np.asarray(da.transpose("y", "x").values, dtype=float)

    names = [variable, "heading_cos", "heading_sin", "valid"]
    grids = [grid(n) for n in names]
    x = np.asarray(ds["x"].values, dtype=float)
    y = np.asarray(ds["y"].values, dtype=float)
    x, grids = _increasing(x, grids, 1)
    y, grids = _increasing(y, grids, 0)
    attrs = {str(k): v for k, v in ds.attrs.items()}
    smoothing = attrs.pop("smoothing", 0.0)
    file_units = attrs.pop("units", None)
    units = ds[variable].attrs.get("units", file_units if file_units is not None else "nT")
    attrs.pop("Conventions", None)
    valid = grids[3]
    return {
        "x": x,
        "y": y,
        "values": grids[0],
        "smoothing": _file_number(smoothing, "smoothing", path),
        "heading_cos": grids[1],
        "heading_sin": grids[2],
        "mask": None if valid is None else _file_mask(valid, path),
        "units": str(units),
        "attrs": attrs,
    }


def _file_number(v: Any, name: str, path: Path) -> float:
    try:
        return float(np.asarray(v).item())
    except (TypeError, ValueError) as exc:
        raise MapFileError(f"map file {path}: {name} must be a number, got {v!r}") from exc


def _file_mask(valid: NDArray[np.float64], path: Path) -> NDArray[np.bool_]:
    v = np.asarray(valid, dtype=float)
    if not np.all(np.isin(v, (0.0, 1.0))):
        raise MapFileError(f"map file {path}: 'valid' must hold only 0 and 1")
    return v.astype(bool)


def _save_npz(m: MagneticMap, path: Path) -> None:
    grids = m._file_grids()
    extra: dict[str, Any] = {k: g for k, g in grids.items() if k != "values"}
    if m.has_mask:
        extra["valid"] = m.valid
    attrs = json.dumps(m.attrs, default=str)
    np.savez(
        path, x=m.x, y=m.y, values=grids["values"], smoothing=m.smoothing, units=m.units, attrs_json=attrs, **extra
    )


def _read_npz(path: Path) -> dict[str, Any]:
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # any reader failure is a file error
        raise MapFileError(f"cannot read NPZ map {path}: {type(exc).__name__}: {exc}") from exc
    for k in ("x", "y", "values"):
        if k not in data:
            raise MapFileError(f"NPZ map {path} has no array {k!r}; it has {sorted(data)}")
    attrs: dict[str, Any] = {}
    if "attrs_json" in data:
        try:
            loaded = json.loads(str(data["attrs_json"]))
        except ValueError as exc:
            raise MapFileError(f"NPZ map {path}: attrs_json is not valid JSON ({exc})") from exc
        if isinstance(loaded, dict):
            attrs = loaded
    grids = [data.get("values"), data.get("heading_cos"), data.get("heading_sin"), data.get("valid")]
    x = np.asarray(data["x"], dtype=float)
    y = np.asarray(data["y"], dtype=float)
    x, grids = _increasing(x, grids, 1)
    y, grids = _increasing(y, grids, 0)
    return {
        "x": x,
        "y": y,
        "values": grids[0],
        "smoothing": _file_number(data.get("smoothing", 0.0), "smoothing", path),
        "heading_cos": grids[1],
        "heading_sin": grids[2],
        "mask": None if grids[3] is None else _file_mask(grids[3], path),
        "units": str(data["units"]) if "units" in data else "nT",
        "attrs": attrs,
    }


def _save_csv(m: MagneticMap, path: Path) -> None:
    grids = m._file_grids()
    xx, yy = np.meshgrid(m.x, m.y)
    header = ["x", "y", "value"]
    cols = [xx.ravel(), yy.ravel(), grids["values"].ravel()]
    if "heading_cos" in grids:
        header += ["heading_cos", "heading_sin"]
        cols += [grids["heading_cos"].ravel(), grids["heading_sin"].ravel()]
    if m.has_mask:
        header.append("valid")
        cols.append(m.valid.ravel().astype(float))
    body = np.column_stack(cols)
    with path.open("w", newline="", encoding="utf-8") as fh:
        fh.write(f"# magopt map: x, y in m; values in {m.units}\n")
        fh.write(f"# units: {m.units}\n")
        fh.write(f"# smoothing: {m.smoothing!r}\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        # repr() is the shortest text that reads back as the same float
        w.writerows([repr(float(c)) for c in row] for row in body.tolist())


def _read_csv(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFileError(f"cannot read CSV map {path}: {type(exc).__name__}: {exc}") from exc
    if "\x00" in text:
        raise MapFileError(f"cannot read CSV map {path}: it is binary, not text")
    meta: dict[str, str] = {}
    lines = text.splitlines()
    start = 0
    while start < len(lines) and (not lines[start].strip() or lines[start].lstrip().startswith("#")):
        key, sep, val = lines[start].lstrip().lstrip("#").partition(":")
        if sep and key.strip() and " " not in key.strip():
            meta[key.strip().lower()] = val.strip()
        start += 1
    try:
        rows = list(csv.reader(io.StringIO("\n".join(lines[start:]))))
    except csv.Error as exc:
        raise MapFileError(f"cannot read CSV map {path}: {exc}") from exc
    if not rows:
        raise MapFileError(f"CSV map {path} is empty; expected a header x,y,value")
    header = [h.strip().lower() for h in rows[0]]
    for col in ("x", "y", "value"):
        if col not in header:
            raise MapFileError(f"CSV map {path} header {rows[0]} lacks column {col!r}; expected x,y,value")
    if len(set(header)) != len(header):
        raise MapFileError(f"CSV map {path} header {rows[0]} repeats a column name")
    ncol = len(header)
    body: list[list[float]] = []
    for lineno, row in enumerate(rows[1:], start=start + 2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != ncol:
            raise MapFileError(f"{path} line {lineno}: expected {ncol} fields ({','.join(header)}), got {len(row)}")
        try:
            body.append([float(c) for c in row])
        except ValueError as exc:
            raise MapFileError(f"{path} line {lineno}: non-numeric field ({exc})") from exc
    if not body:
        raise MapFileError(f"CSV map {path} has a header but no rows")
    arr = np.asarray(body)
    cx, cy = header.index("x"), header.index("y")
    if not np.all(np.isfinite(arr[:, [cx, cy]])):
        raise MapFileError(f"CSV map {path}: x and y must be finite on every line")
    xs, ix = np.unique(arr[:, cx], return_inverse=True)
    ys, iy = np.unique(arr[:, cy], return_inverse=True)
    flat = iy * xs.size + ix
    counts = np.bincount(flat, minlength=xs.size * ys.size)
    if np.any(counts != 1):
        raise MapFileError(
            f"CSV map {path} is not a full grid: {arr.shape[0]} rows on {xs.size} distinct x and {ys.size} distinct "
            f"y; {int((counts > 1).sum())} node(s) repeated and {int((counts == 0).sum())} missing "
            "(scattered survey readings are built with `magopt map build`)"
        )

    def grid(col: str) -> NDArray[np.float64] | None:
        if col not in header:
            return None
        g = np.empty((ys.size, xs.size))
        g[iy, ix] = arr[:, header.index(col)]
        return g

    valid = grid("valid")
    attrs: dict[str, Any] = {k: v for k, v in meta.items() if k not in ("units", "smoothing", "magopt map")}
    return {
        "x": xs,
        "y": ys,
        "values": grid("value"),
        "smoothing": _file_number(meta.get("smoothing", 0.0), "smoothing", path),
        "heading_cos": grid("heading_cos"),
        "heading_sin": grid("heading_sin"),
        "mask": None if valid is None else _file_mask(valid, path),
        "units": meta.get("units", "nT") or "nT",
        "attrs": attrs,
    }


def _bspline(ca: Any, name: str, table: BicubicTable) -> casadi.Function:
    # CasADi wants the coefficients with the first (x) index fastest: Fortran order of c[ix, iy]
    coeffs = np.asarray(table.c).ravel(order="F")
    return ca.Function.bspline(name, [table.tx.tolist(), table.ty.tolist()], coeffs.tolist(), [3, 3], 1, {})
