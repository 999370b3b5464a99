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

The module holds the map's core and its numpy face; node checks and the fill
policy are in :mod:`magopt.maps._nodes`, the compiled cell kernels in
:mod:`magopt.maps._bicubic`, the CasADi face in :mod:`magopt.maps.casadi_face`
and the file formats in :mod:`magopt.maps.io` (see ``docs/architecture.md``).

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

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate as v
from magopt.errors import InvalidInputError, MapError, OutsideMapError
from magopt.maps import _nodes
from magopt.maps import io as _io
from magopt.maps import readers as _readers
from magopt.maps._bicubic import BicubicTable, CellLookup
from magopt.maps._nodes import as_points
from magopt.maps._std import StdFace, check_std
from magopt.maps.casadi_face import field_function

if TYPE_CHECKING:
    import casadi

__all__ = ["MagneticMap", "OutsidePolicy", "as_points"]

OutsidePolicy = Literal["raise", "nan", "clamp"]
_OUTSIDE = ("raise", "nan", "clamp")


class MagneticMap(StdFace):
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
    std : array_like, shape (ny, nx), optional
        Standard error of each node value (nT, NaN at masked nodes), e.g. from
        :func:`~magopt.maps.survey.build_map`; read with :meth:`value_std`.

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
        std: ArrayLike | None = None,
    ) -> None:
        nodes = _nodes.prepare(x, y, values, smoothing, heading_cos, heading_sin, mask, fill, units)
        xa, ya, grids, valid, s = nodes.x, nodes.y, nodes.grids, nodes.valid, nodes.smoothing
        cell_valid = nodes.cell_valid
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
        self._std = check_std(std, valid.shape, valid)
        for arr in (self._x, self._y, self._valid, self._cell_valid, *grids.values()):
            arr.setflags(write=False)
        self._table = _nodes.fit(xa, ya, self._values, s, "values")
        self._head_tables: tuple[BicubicTable, BicubicTable] | None = None
        if self._heading_cos is not None and self._heading_sin is not None:
            self._head_tables = (
                _nodes.fit(xa, ya, self._heading_cos, s, "heading_cos"),
                _nodes.fit(xa, ya, self._heading_sin, s, "heading_sin"),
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
            ``attrs``, ``std``, as for :class:`MagneticMap`.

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
    def cell_valid(self) -> NDArray[np.bool_]:
        """Valid-cell mask, shape ``(ny - 1, nx - 1)``: ``True`` where a cell's four corner nodes are valid.

        Row ``j``, column ``i`` is the cell ``[x[i], x[i+1]] x [y[j], y[j+1]]``.
        The array is read-only (not a copy).
        """
        return self._cell_valid

    @property
    def cell_lookup(self) -> CellLookup:
        """Compiled-kernel locator of the node cells with :attr:`cell_valid` (built once, cached).

        ``in_valid_cell(*m.cell_lookup.arrays, px, py)`` (from
        :mod:`magopt.maps._bicubic`) is :meth:`contains` for one point.
        """
        lookup = self.__dict__.get("_cell_lookup")
        if lookup is None:
            lookup = CellLookup(self._x, self._y, self._cell_valid)
            self.__dict__["_cell_lookup"] = lookup
        return lookup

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
        state.pop("_cell_lookup", None)  # rebuilt on demand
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
        if self._has_mask:
            return self.cell_lookup.contains(p[:, 0], p[:, 1])
        (x0, x1), (y0, y1) = self.bounds
        with np.errstate(invalid="ignore"):
            return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)

    def _prepare(self, xy: ArrayLike, outside: str) -> tuple[NDArray[np.float64], NDArray[np.bool_] | None]:
        """Points to evaluate (inside the bounds) and which results to set to NaN (or None)."""
        v.choice("outside", outside, _OUTSIDE)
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
        heading = v.flag("heading", heading)
        if not (isinstance(name, str) and name.isidentifier()):
            raise InvalidInputError(f"name must be a valid identifier, got {name!r}")
        key = (name, heading)
        if key in self._casadi_cache:
            return self._casadi_cache[key]
        if heading and self._head_tables is None:
            raise MapError("this map has no heading model; call casadi(heading=False)")
        fn = field_function(self._table, self._head_tables if heading else None, name)
        self._casadi_cache[key] = fn
        return fn

    # --------------------------------------------------------------------- I/O (magopt.maps.io)
    to_xarray = _io.to_xarray
    save = _io.save
    load = classmethod(_io.load)
    from_xarray = classmethod(_readers.from_xarray)  # 14A: xarray grids (magopt.maps.readers)
