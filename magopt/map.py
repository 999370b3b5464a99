"""Magnetic anomaly maps: a smoothed cubic B-spline with numpy and CasADi faces.

A :class:`MagneticMap` fits one cubic smoothing spline to grid node values
(scipy's FITPACK) and exposes that *same* spline twice:

* a vectorised numpy face (:meth:`MagneticMap.value`, :meth:`~MagneticMap.gradient`,
  :meth:`~MagneticMap.hessian` on ``(N, 2)`` points), evaluated from a per-cell
  bicubic coefficient table by a compiled kernel, and
* a CasADi face (:meth:`MagneticMap.casadi`), a differentiable
  ``casadi.Function`` built with ``casadi.Function.bspline`` from the fitted
  coefficients.

Both faces agree to round-off (values, gradients and Hessians).

Conventions: ``x`` is east and ``y`` north, in metres; field values in nT (or
the units stored in :attr:`MagneticMap.units`). Grid values have shape
``(ny, nx)``: row ``j`` is ``y[j]``, column ``i`` is ``x[i]``.

Examples
--------
>>> import numpy as np
>>> import magopt as mo
>>> x = np.linspace(0.0, 3.0, 13); y = np.linspace(0.0, 2.0, 9)
>>> X, Y = np.meshgrid(x, y)
>>> m = mo.MagneticMap.from_grid(x, y, 100.0 * X + 50.0 * Y)
>>> float(m.value([[1.0, 1.0]])[0])
150.0
>>> m.gradient([[1.0, 1.0]]).round(6).tolist()
[[100.0, 50.0]]
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt._bicubic import BicubicTable, fit_spline, table_from_spline
from magopt.errors import (
    InvalidInputError,
    MapAxisError,
    MapError,
    MapFileError,
    MapNaNError,
    OutsideMapError,
)

if TYPE_CHECKING:
    import casadi
    import xarray

__all__ = ["MagneticMap", "OutsidePolicy", "as_points"]

OutsidePolicy = Literal["raise", "nan", "clamp"]
_OUTSIDE = ("raise", "nan", "clamp")
_FILL_WORDS = ("nearest", "mask")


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
    """
    arr = np.asarray(xy, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InvalidInputError(f"{name} must have shape (N, 2) or (2,), got {arr.shape}")
    return arr


def _check_axis(a: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=float)
    if arr.ndim != 1:
        raise MapAxisError(f"axis {name} must be 1-D, got shape {arr.shape}")
    if arr.size < 4:
        raise MapAxisError(f"axis {name} needs at least 4 nodes for a cubic spline, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise MapAxisError(f"axis {name} contains non-finite coordinates")
    d = np.diff(arr)
    if np.any(d == 0):
        k = int(np.flatnonzero(d == 0)[0])
        raise MapAxisError(f"axis {name} has a duplicate coordinate {arr[k]!r} at index {k + 1}")
    if np.any(d < 0):
        k = int(np.flatnonzero(d < 0)[0])
        raise MapAxisError(
            f"axis {name} must be strictly increasing; {arr[k + 1]!r} at index {k + 1} follows {arr[k]!r}"
        )
    return arr


def _check_grid(v: ArrayLike | None, shape: tuple[int, int], name: str) -> NDArray[np.float64] | None:
    if v is None:
        return None
    arr = np.asarray(v, dtype=float)
    if arr.shape != shape:
        raise MapError(f"{name} must have shape (ny, nx) = {shape}, got {arr.shape}")
    return arr


def _nearest_fill(values: NDArray[np.float64], bad: NDArray[np.bool_]) -> NDArray[np.float64]:
    from scipy import ndimage

    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return values[tuple(idx)]


class MagneticMap:
    """A magnetic anomaly map on a regular or rectilinear grid.

    Build with :meth:`from_grid` (node values) or :meth:`load` (a file); the
    constructor takes the same arguments as :meth:`from_grid`.

    Parameters
    ----------
    x : array_like, shape (nx,)
        Easting of the grid nodes, metres, strictly increasing, ``nx >= 4``.
    y : array_like, shape (ny,)
        Northing of the grid nodes, metres, strictly increasing, ``ny >= 4``.
    values : array_like, shape (ny, nx)
        Anomaly at the nodes (nT), north-facing baseline when a heading model
        is given.
    smoothing : float, optional
        Target RMS misfit of the spline at the nodes, in the values' units
        (nT). ``0`` interpolates the nodes exactly. A value near the survey
        noise level smooths noise without erasing features; it means the same
        on any map scale.
    heading_cos, heading_sin : array_like, shape (ny, nx), optional
        Heading model: the field read at heading ``theta`` (radians, the
        vehicle's convention) is ``h + heading_cos * cos(theta) +
        heading_sin * sin(theta)`` (nT). Both or neither.
    mask : array_like of bool, shape (ny, nx), optional
        ``True`` where the node holds trustworthy data. A point is inside the
        map only if all four nodes of its grid cell are valid.
    fill : {None, "nearest", "mask"} or float, optional
        What to do with NaN node values. ``None`` (default) raises
        :class:`~magopt.errors.MapNaNError`; ``"nearest"`` copies the nearest
        valid node; a float puts that value; ``"mask"`` fills with the nearest
        value for the fit *and* marks the nodes invalid, so queries there are
        outside the map.
    units : str, optional
        Units of the field values, default ``"nT"``.
    attrs : mapping, optional
        Provenance and metadata, stored in files.

    Raises
    ------
    MapAxisError
        Axes not 1-D, too short, not strictly increasing, or non-finite.
    MapError
        Shape mismatch, bad smoothing, or a half-given heading model.
    MapNaNError
        NaN values without a ``fill=`` policy.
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
        fill: None | str | float = None,
        units: str = "nT",
        attrs: Mapping[str, Any] | None = None,
    ) -> None:
        xa = _check_axis(x, "x")
        ya = _check_axis(y, "y")
        shape = (ya.size, xa.size)
        vals = _check_grid(values, shape, "values")
        assert vals is not None  # for mypy: values is required
        hc = _check_grid(heading_cos, shape, "heading_cos")
        hs = _check_grid(heading_sin, shape, "heading_sin")
        if (hc is None) != (hs is None):
            raise MapError("a heading model needs both heading_cos and heading_sin, got only one")
        if not (isinstance(smoothing, (int, float)) and math.isfinite(smoothing) and smoothing >= 0):
            raise MapError(f"smoothing must be a finite number >= 0 (RMS misfit in {units}), got {smoothing!r}")
        valid = np.ones(shape, dtype=bool)
        if mask is not None:
            m = np.asarray(mask)
            if m.shape != shape:
                raise MapError(f"mask must have shape (ny, nx) = {shape}, got {m.shape}")
            valid &= m.astype(bool)

        vals = vals.copy()
        grids = {"values": vals, "heading_cos": hc, "heading_sin": hs}
        bad_any = np.zeros(shape, dtype=bool)
        for name, g in grids.items():
            if g is not None:
                bad_any |= ~np.isfinite(g)
        # NaN at nodes the caller already masked is allowed: those nodes are outside.
        bad_unmasked = bad_any & valid
        if np.any(bad_unmasked):
            n_bad = int(bad_unmasked.sum())
            if fill is None:
                raise MapNaNError(
                    f"map values contain {n_bad} non-finite node(s) out of {vals.size}; pass "
                    "fill='nearest', fill='mask' (treat them as outside the map) or fill=<number>"
                )
        if isinstance(fill, str) and fill not in _FILL_WORDS:
            raise MapError(f"fill must be None, a number, 'nearest' or 'mask', got {fill!r}")
        if np.any(bad_any):
            if np.all(bad_any):
                raise MapNaNError("map values are all non-finite; nothing to fit")
            if fill == "mask" or fill is None:
                valid &= ~bad_any
            for name, g in list(grids.items()):
                if g is None:
                    continue
                bad = ~np.isfinite(g)
                if not np.any(bad):
                    continue
                if isinstance(fill, (int, float)) and not isinstance(fill, bool):
                    g = np.where(bad, float(fill), g)
                else:
                    g = _nearest_fill(g, bad)
                grids[name] = g
        if not np.any(valid):
            raise MapError("every node of the map is masked; nothing is inside")

        self._x = xa
        self._y = ya
        self._values = np.asarray(grids["values"])
        self._heading_cos = grids["heading_cos"]
        self._heading_sin = grids["heading_sin"]
        self._valid = valid
        self._cell_valid = valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:]
        self._has_mask = not bool(np.all(valid))
        self._smoothing = float(smoothing)
        self._units = str(units)
        self._attrs = dict(attrs or {})
        spl = fit_spline(xa, ya, self._values, self._smoothing)
        self._table = table_from_spline(spl)
        self._head_tables: tuple[BicubicTable, BicubicTable] | None = None
        if self._heading_cos is not None and self._heading_sin is not None:
            self._head_tables = (
                table_from_spline(fit_spline(xa, ya, self._heading_cos, self._smoothing)),
                table_from_spline(fit_spline(xa, ya, self._heading_sin, self._smoothing)),
            )
        self._casadi_cache: dict[str, Any] = {}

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
        """Node values (after any fill), shape ``(ny, nx)``, in :attr:`units` (a copy)."""
        return self._values.copy()

    @property
    def heading_cos(self) -> NDArray[np.float64] | None:
        """Heading model cosine coefficients, shape ``(ny, nx)``, or ``None``."""
        return None if self._heading_cos is None else self._heading_cos.copy()

    @property
    def heading_sin(self) -> NDArray[np.float64] | None:
        """Heading model sine coefficients, shape ``(ny, nx)``, or ``None``."""
        return None if self._heading_sin is None else self._heading_sin.copy()

    @property
    def has_heading_model(self) -> bool:
        """Whether the map carries a heading model."""
        return self._head_tables is not None

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Node validity mask, shape ``(ny, nx)``; ``False`` nodes are outside (a copy)."""
        return self._valid.copy()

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
        """The per-cell bicubic coefficient table of the anomaly spline (read-only use)."""
        return self._table

    def __repr__(self) -> str:
        (x0, x1), (y0, y1) = self.bounds
        ny, nx = self.shape
        return (
            f"MagneticMap({nx}x{ny} nodes, x=[{x0:g}, {x1:g}] m, y=[{y0:g}, {y1:g}] m, "
            f"smoothing={self._smoothing:g} {self._units}, heading_model={self.has_heading_model})"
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
            ``True`` inside the grid bounds (edges included) and in a valid cell.
        """
        p = as_points(xy)
        (x0, x1), (y0, y1) = self.bounds
        with np.errstate(invalid="ignore"):
            inside = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
        if self._has_mask and np.any(inside):
            idx = np.flatnonzero(inside)
            ix = np.clip(np.searchsorted(self._x, p[idx, 0], side="right") - 1, 0, self._x.size - 2)
            iy = np.clip(np.searchsorted(self._y, p[idx, 1], side="right") - 1, 0, self._y.size - 2)
            inside[idx] = self._cell_valid[iy, ix]
        return inside

    def _prepare(self, xy: ArrayLike, outside: str) -> tuple[NDArray[np.float64], NDArray[np.bool_] | None]:
        if outside not in _OUTSIDE:
            raise InvalidInputError(f"outside must be one of {_OUTSIDE}, got {outside!r}")
        p = as_points(xy)
        inside = self.contains(p)
        if bool(np.all(inside)):
            return p, None
        if outside == "raise":
            bad = np.flatnonzero(~inside)
            (x0, x1), (y0, y1) = self.bounds
            raise OutsideMapError(
                f"{bad.size} of {p.shape[0]} point(s) lie outside the map x=[{x0:g}, {x1:g}], "
                f"y=[{y0:g}, {y1:g}] m or in masked cells; first: {p[bad[0]].tolist()}. "
                "Pass outside='nan' or outside='clamp' to allow this"
            )
        (x0, x1), (y0, y1) = self.bounds
        q = np.empty_like(p)
        q[:, 0] = np.clip(np.nan_to_num(p[:, 0], nan=x0), x0, x1)
        q[:, 1] = np.clip(np.nan_to_num(p[:, 1], nan=y0), y0, y1)
        if outside == "clamp":
            # clamped to the bounding box; points in masked cells stay NaN
            return q, (self.contains(q) if self._has_mask else None)
        return q, inside

    def _eval(
        self, table: BicubicTable, xy: ArrayLike, order: int, outside: str
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        p, keep = self._prepare(xy, outside)
        v, g, h = table.evaluate(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), order)
        if keep is not None:
            drop = ~keep
            v[drop] = np.nan
            if order >= 1:
                g[drop] = np.nan
            if order >= 2:
                h[drop] = np.nan
        return v, g, h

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
            model, the heading effect ``a cos(theta) + b sin(theta)`` is added.
        outside : {"raise", "nan", "clamp"}
            Points outside the map (or in masked cells): raise
            :class:`~magopt.errors.OutsideMapError`, return NaN, or clamp to
            the bounding box (masked cells still give NaN).

        Returns
        -------
        ndarray, shape (N,)
            Field values in :attr:`units`.
        """
        v, _, _ = self._eval(self._table, xy, 0, outside)
        if heading is not None and self._head_tables is not None:
            th = np.broadcast_to(np.asarray(heading, dtype=float), v.shape)
            a, _, _ = self._eval(self._head_tables[0], xy, 0, outside)
            b, _, _ = self._eval(self._head_tables[1], xy, 0, outside)
            v = v + a * np.cos(th) + b * np.sin(th)
        return v

    def gradient(self, xy: ArrayLike, outside: OutsidePolicy = "raise") -> NDArray[np.float64]:
        """Gradient of the anomaly (north-facing baseline), nT/m.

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
        return self._eval(self._table, xy, 1, outside)[1]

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
            Symmetric second derivatives.
        """
        return self._eval(self._table, xy, 2, outside)[2]

    def derivatives(
        self, xy: ArrayLike, outside: OutsidePolicy = "raise"
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Value, gradient and Hessian in one pass.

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
        return self._eval(self._table, xy, 2, outside)

    def heading_effect(self, xy: ArrayLike, outside: OutsidePolicy = "raise") -> NDArray[np.float64]:
        """Heading-model coefficients ``(a, b)`` at points, nT.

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
        p = as_points(xy)
        if self._head_tables is None:
            self._prepare(p, outside)
            return np.zeros((p.shape[0], 2))
        a = self._eval(self._head_tables[0], p, 0, outside)[0]
        b = self._eval(self._head_tables[1], p, 0, outside)[0]
        return np.stack([a, b], axis=1)

    # ------------------------------------------------------------------ CasADi
    def casadi(self, heading: bool = False, name: str = "h") -> casadi.Function:
        """The same spline as a differentiable CasADi function.

        Built once (and cached) with ``casadi.Function.bspline`` from the
        fitted coefficients. **Outside the grid the CasADi B-spline returns 0
        with zero gradient** (it does not know the map's bounds or mask):
        callers must keep positions inside, as the planners do with their map
        margin. The function is an MX B-spline node (it cannot be evaluated on
        ``casadi.SX`` symbols); take second derivatives as
        ``casadi.jacobian(casadi.gradient(h(p), p), p)`` on ``MX`` symbols.

        Parameters
        ----------
        heading : bool, optional
            If ``False`` (default) the function is ``h(p)`` with ``p`` a
            2-vector (metres). If ``True`` it is ``h(p, theta)`` including the
            heading model (which must exist).
        name : str, optional
            Name of the CasADi function.

        Returns
        -------
        casadi.Function
            Scalar field in :attr:`units`.
        """
        import casadi as ca

        key = f"{name}:{heading}"
        if key in self._casadi_cache:
            return self._casadi_cache[key]
        anomaly = _bspline(ca, name + "_anomaly", self._table)
        if not heading:
            fn = anomaly
        else:
            if self._head_tables is None:
                raise MapError("this map has no heading model; call casadi(heading=False)")
            a = _bspline(ca, name + "_hcos", self._head_tables[0])
            b = _bspline(ca, name + "_hsin", self._head_tables[1])
            p = ca.MX.sym("p", 2)
            th = ca.MX.sym("theta")
            fn = ca.Function(name, [p, th], [anomaly(p) + a(p) * ca.cos(th) + b(p) * ca.sin(th)], ["p", "theta"], ["h"])
        self._casadi_cache[key] = fn
        return fn

    # --------------------------------------------------------------------- I/O
    def to_xarray(self) -> xarray.Dataset:
        """The map as an ``xarray.Dataset`` in the netCDF layout of DESIGN.md.

        Returns
        -------
        xarray.Dataset
            Coordinates ``x``, ``y`` (m), variable ``anomaly`` (dims ``(y, x)``),
            optional ``heading_cos``, ``heading_sin`` and ``valid``.
        """
        import xarray as xr

        data: dict[str, Any] = {
            "anomaly": (("y", "x"), self._values, {"units": self._units, "long_name": "magnetic anomaly"})
        }
        if self._heading_cos is not None and self._heading_sin is not None:
            data["heading_cos"] = (("y", "x"), self._heading_cos, {"units": self._units})
            data["heading_sin"] = (("y", "x"), self._heading_sin, {"units": self._units})
        if self._has_mask:
            data["valid"] = (("y", "x"), self._valid.astype(np.int8), {"long_name": "node holds data"})
        attrs = {k: v for k, v in self._attrs.items() if isinstance(v, (str, int, float, np.number))}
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

        Parameters
        ----------
        path : str or Path
            Output file. Parent folders must exist.

        Returns
        -------
        Path
            The path written.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".nc", ".csv", ".npz"):
            raise MapFileError(f"cannot save {path}: unknown suffix {suffix!r}; use .nc, .csv or .npz")
        if not path.parent.exists():
            raise MapFileError(f"cannot save {path}: folder {path.parent} does not exist")
        if suffix == ".nc":
            self.to_xarray().to_netcdf(path)
        elif suffix == ".npz":
            extra: dict[str, Any] = {}
            if self._heading_cos is not None:
                extra["heading_cos"] = self._heading_cos
                extra["heading_sin"] = self._heading_sin
            if self._has_mask:
                extra["valid"] = self._valid
            np.savez(
                path, x=self._x, y=self._y, values=self._values, smoothing=self._smoothing, units=self._units, **extra
            )
        else:
            xx, yy = np.meshgrid(self._x, self._y)
            cols = [xx.ravel(), yy.ravel(), self._values.ravel()]
            header = ["x", "y", "value"]
            if self._heading_cos is not None and self._heading_sin is not None:
                cols += [self._heading_cos.ravel(), self._heading_sin.ravel()]
                header += ["heading_cos", "heading_sin"]
            if self._has_mask:
                cols[2] = np.where(self._valid.ravel(), cols[2], np.nan)
            with path.open("w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(header)
                for row in zip(*cols):
                    w.writerow([repr(float(c)) for c in row])
        return path

    @classmethod
    def load(
        cls,
        path: str | Path,
        smoothing: float | None = None,
        fill: None | str | float = None,
        variable: str = "anomaly",
    ) -> MagneticMap:
        """Read a map from netCDF (``.nc``), CSV (``.csv``) or NPZ (``.npz``).

        Parameters
        ----------
        path : str or Path
            The file. Layouts are given in the README ("Map file formats").
        smoothing : float, optional
            Override the smoothing stored in the file (nT RMS misfit).
        fill : {None, "nearest", "mask"} or float, optional
            NaN policy, as for :class:`MagneticMap`. For CSV files, NaN values
            are masked by default.
        variable : str, optional
            netCDF data variable holding the anomaly, default ``"anomaly"``.

        Returns
        -------
        MagneticMap
            The map.

        Raises
        ------
        MapFileError
            Missing or unreadable file, unknown suffix, missing variable.
        """
        path = Path(path)
        if not path.exists():
            raise MapFileError(f"map file {path} does not exist")
        suffix = path.suffix.lower()
        if suffix == ".nc":
            return cls._load_nc(path, smoothing, fill, variable)
        if suffix == ".npz":
            return cls._load_npz(path, smoothing, fill)
        if suffix == ".csv":
            return cls._load_csv(path, smoothing, fill)
        raise MapFileError(f"cannot read {path}: unknown suffix {suffix!r}; use .nc, .csv or .npz")

    @classmethod
    def _load_nc(cls, path: Path, smoothing: float | None, fill: None | str | float, variable: str) -> MagneticMap:
        import xarray as xr

        try:
            ds = xr.load_dataset(path)
        except Exception as exc:  # noqa: BLE001 - any reader failure is a file error
            raise MapFileError(f"cannot read netCDF map {path}: {exc}") from exc
        for name in ("x", "y"):
            if name not in ds.coords and name not in ds.variables:
                raise MapFileError(f"netCDF map {path} has no coordinate {name!r}")
        if variable not in ds.data_vars:
            raise MapFileError(
                f"netCDF map {path} has no variable {variable!r}; it has {sorted(map(str, ds.data_vars))}"
            )

        def grid(name: str) -> NDArray[np.float64] | None:
            if name not in ds.data_vars:
                return None
            da = ds[name]
            if set(da.dims) != {"x", "y"}:
                raise MapFileError(f"variable {name!r} in {path} must have dims (y, x), got {da.dims}")
            return np.asarray(da.transpose("y", "x").values, dtype=float)

        valid = grid("valid")
        attrs = {str(k): v for k, v in ds.attrs.items()}
        s = smoothing if smoothing is not None else float(attrs.pop("smoothing", 0.0))
        units = str(ds[variable].attrs.get("units", attrs.pop("units", "nT")))
        attrs.pop("units", None)
        attrs.pop("Conventions", None)
        attrs.setdefault("source_file", str(path))
        return cls(
            np.asarray(ds["x"].values, dtype=float),
            np.asarray(ds["y"].values, dtype=float),
            grid(variable),  # type: ignore[arg-type]
            s,
            heading_cos=grid("heading_cos"),
            heading_sin=grid("heading_sin"),
            mask=None if valid is None else valid.astype(bool),
            fill=fill,
            units=units,
            attrs=attrs,
        )

    @classmethod
    def _load_npz(cls, path: Path, smoothing: float | None, fill: None | str | float) -> MagneticMap:
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except Exception as exc:  # noqa: BLE001
            raise MapFileError(f"cannot read NPZ map {path}: {exc}") from exc
        for k in ("x", "y", "values"):
            if k not in data:
                raise MapFileError(f"NPZ map {path} has no array {k!r}; it has {sorted(data)}")
        s = smoothing if smoothing is not None else float(data.get("smoothing", 0.0))
        return cls(
            data["x"],
            data["y"],
            data["values"],
            s,
            heading_cos=data.get("heading_cos"),
            heading_sin=data.get("heading_sin"),
            mask=data.get("valid"),
            fill=fill,
            units=str(data["units"]) if "units" in data else "nT",
            attrs={"source_file": str(path)},
        )

    @classmethod
    def _load_csv(cls, path: Path, smoothing: float | None, fill: None | str | float) -> MagneticMap:
        try:
            with path.open(newline="") as fh:
                rows = list(csv.reader(fh))
        except (OSError, UnicodeDecodeError) as exc:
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
        for lineno, row in enumerate(rows[1:], start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != ncol:
                raise MapFileError(f"{path} line {lineno}: expected {ncol} fields, got {len(row)}")
            try:
                body.append([float(c) for c in row])
            except ValueError as exc:
                raise MapFileError(f"{path} line {lineno}: non-numeric field ({exc})") from exc
        if not body:
            raise MapFileError(f"CSV map {path} has a header but no rows")
        arr = np.asarray(body)
        cx, cy, cv = (header.index(c) for c in ("x", "y", "value"))
        xs, ix = np.unique(arr[:, cx], return_inverse=True)
        ys, iy = np.unique(arr[:, cy], return_inverse=True)
        if xs.size * ys.size != arr.shape[0]:
            raise MapFileError(
                f"CSV map {path} is not a full grid: {arr.shape[0]} rows for {xs.size} x {ys.size} distinct "
                "coordinates (scattered survey readings are built with `magopt map build`)"
            )
        seen = np.zeros((ys.size, xs.size), dtype=bool)
        seen[iy, ix] = True
        if not np.all(seen):
            raise MapFileError(f"CSV map {path} repeats a grid node and misses another")

        def grid(col: int) -> NDArray[np.float64]:
            g = np.full((ys.size, xs.size), np.nan)
            g[iy, ix] = arr[:, col]
            return g

        hc = grid(header.index("heading_cos")) if "heading_cos" in header else None
        hs = grid(header.index("heading_sin")) if "heading_sin" in header else None
        return cls(
            xs,
            ys,
            grid(cv),
            0.0 if smoothing is None else smoothing,
            heading_cos=hc,
            heading_sin=hs,
            fill="mask" if fill is None else fill,
            attrs={"source_file": str(path)},
        )


def _bspline(ca: Any, name: str, table: BicubicTable) -> casadi.Function:
    coeffs = np.asarray(table.c).ravel(order="F")
    return ca.Function.bspline(name, [table.tx.tolist(), table.ty.tolist()], coeffs.tolist(), [3, 3], 1, {})
