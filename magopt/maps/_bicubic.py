"""Per-cell bicubic evaluation of a fitted tensor-product cubic B-spline.

A cubic B-spline is a bicubic polynomial inside every knot cell. We convert the
spline once into a table of 16 polynomial coefficients per cell, in local
coordinates normalised to ``[0, 1]`` across the cell (so the table is equally
well conditioned on a 25 cm lab grid and a 500 m airborne grid with a far-away
origin), and evaluate value, gradient and Hessian with a compiled kernel.

Cells are located by :mod:`magopt.maps._cells` (the one cell-locate code:
:func:`locate`, the lookup tables, :class:`CellLookup` and
:func:`in_valid_cell`, the inside rule of ``MagneticMap.contains``); this
module re-exports those names so compiled callers need one import.

This module is private; :class:`magopt.maps.grid.MagneticMap` is its public face.
The compiled scalars :func:`eval_point` and :func:`value_point` can be called
from other numba kernels with the arrays of :attr:`BicubicTable.arrays`, and
:func:`in_valid_cell` with those of :attr:`CellLookup.arrays`. See
``docs/architecture.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numpy.typing import NDArray

from magopt import _aot
from magopt.maps._cells import (
    CellLookup,
    in_valid_cell,
    locate,
    locate_cells,
    locate_lut,
    locate_search,
    lookup,
)

if TYPE_CHECKING:
    from scipy.interpolate import RectBivariateSpline

# The polynomial kernels may fuse a multiply and an add (one rounding instead of two: an FMA is
# as accurate or better); no other fast-math licence, so NaN, inf and signed zeros behave as in
# numpy. Measured on the lab map at 1e5 points: v+g+H 30 -> 20 ns per point.
_FMA = {"contract"}

_ARRAYS = ("bx", "by", "coef", "tx", "ty", "c", "x_lut", "y_lut", "inv_w", "capped")
_INT_ARRAYS = ("x_lut", "y_lut", "capped")

__all__ = [
    "BicubicTable",
    "CellLookup",
    "cell_derivatives",
    "cell_value",
    "eval_point",
    "fit_spline",
    "fit_table",
    "in_valid_cell",
    "locate",
    "locate_cells",
    "table_from_spline",
    "value_point",
]


@dataclass(frozen=True)
class BicubicTable:
    """Piecewise bicubic representation of a 2-D cubic spline.

    Parameters
    ----------
    bx, by : ndarray, shape (ncx + 1,), (ncy + 1,)
        Cell break points along x and y (the distinct knots), metres.
    coef : ndarray, shape (ncx, ncy, 4, 4)
        ``coef[i, j, a, b]`` multiplies ``u**a * v**b`` where
        ``u = (x - bx[i]) / (bx[i+1] - bx[i])`` and likewise ``v``.
    tx, ty : ndarray
        Full knot vectors of the B-spline (with repeated end knots).
    c : ndarray, shape (len(tx) - 4, len(ty) - 4)
        B-spline coefficients, x index first (``offset`` included).
    offset : float, optional
        The constant taken out of the node values before the fit and added
        back to ``coef[..., 0, 0]`` (and to ``c``): a constant map is then
        exactly constant, and a total-field map (tens of thousands of nT)
        keeps full relative accuracy in its derivatives.

    Attributes
    ----------
    arrays : tuple of ndarray
        ``(bx, by, x_lut, y_lut, inv_w, capped, coef)``, the arguments of
        :func:`eval_point` before the point (``inv_w`` is ``[1/wx, 1/wy]``,
        the inverse lookup-bin widths, 1/m; ``capped[k]`` is 1 where axis
        ``k`` is binary-searched because a lookup table fine enough for its
        narrowest cell would be too large).
    """

    bx: NDArray[np.float64]
    by: NDArray[np.float64]
    coef: NDArray[np.float64]
    tx: NDArray[np.float64]
    ty: NDArray[np.float64]
    c: NDArray[np.float64]
    offset: float = 0.0
    x_lut: NDArray[np.int64] = field(init=False, repr=False)
    y_lut: NDArray[np.int64] = field(init=False, repr=False)
    inv_w: NDArray[np.float64] = field(init=False, repr=False)
    capped: NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        iwx, lx, cx = lookup(self.bx)
        iwy, ly, cy = lookup(self.by)
        object.__setattr__(self, "x_lut", lx)
        object.__setattr__(self, "y_lut", ly)
        object.__setattr__(self, "inv_w", np.array([iwx, iwy]))
        object.__setattr__(self, "capped", np.array([int(cx), int(cy)], dtype=np.int64))
        self._freeze()

    def _freeze(self) -> None:
        # contiguous and read-only, like CellLookup's arrays: numba then compiles the shared
        # kernels (locate, ...) once for both (a read-only array is a different numba type)
        for name in _ARRAYS:
            arr = np.ascontiguousarray(getattr(self, name), dtype=np.int64 if name in _INT_ARRAYS else np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # unpickled arrays come back writable (a sweep's worker processes): freeze them again, so
        # every process compiles (and finds in the cache) the same kernel signatures
        for name, val in state.items():
            object.__setattr__(self, name, val)
        self._freeze()

    @property
    def arrays(
        self,
    ) -> tuple[
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.int64],
        NDArray[np.int64],
        NDArray[np.float64],
        NDArray[np.int64],
        NDArray[np.float64],
    ]:
        """Arguments of :func:`eval_point` before the point: ``(bx, by, x_lut, y_lut, inv_w, capped, coef)``."""
        return (self.bx, self.by, self.x_lut, self.y_lut, self.inv_w, self.capped, self.coef)

    def evaluate(
        self, px: NDArray[np.float64], py: NDArray[np.float64], order: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Evaluate the spline at points (already inside the break points).

        Points outside ``[bx[0], bx[-1]] x [by[0], by[-1]]`` get the
        polynomial of the nearest edge cell extrapolated; callers clamp first.

        Parameters
        ----------
        px, py : ndarray, shape (N,)
            Coordinates in metres (any stride).
        order : int
            0 for values only, 1 to add gradients, 2 to add Hessians.

        Returns
        -------
        value : ndarray, shape (N,)
            Spline values.
        grad : ndarray, shape (N, 2)
            ``[d/dx, d/dy]``; of shape ``(0, 2)`` if ``order < 1``.
        hess : ndarray, shape (N, 2, 2)
            Second derivatives; of shape ``(0, 2, 2)`` if ``order < 2``.
        """
        # contiguous float64 columns and an int order: one compiled signature per run
        px = np.ascontiguousarray(px, dtype=np.float64)
        py = np.ascontiguousarray(py, dtype=np.float64)
        n = px.shape[0]
        value = np.empty(n)
        grad = np.empty((n if order >= 1 else 0, 2))
        hess = np.empty((n if order >= 2 else 0, 2, 2))
        _kernel(*self.arrays, px, py, int(order), value, grad, hess)
        return value, grad, hess


def fit_spline(
    x: NDArray[np.float64], y: NDArray[np.float64], values: NDArray[np.float64], smoothing: float
) -> RectBivariateSpline:
    """Fit scipy's cubic smoothing spline to grid values.

    Parameters
    ----------
    x : ndarray, shape (nx,)
        Node eastings, metres.
    y : ndarray, shape (ny,)
        Node northings, metres.
    values : ndarray, shape (ny, nx)
        Node values.
    smoothing : float
        Target RMS misfit at the nodes, in the values' units. FITPACK's ``s``
        is the sum of squared residuals, so ``s = nx * ny * smoothing**2``.

    Returns
    -------
    scipy.interpolate.RectBivariateSpline
        The fitted spline (``s = 0`` interpolates the nodes).
    """
    from scipy.interpolate import RectBivariateSpline

    s = float(values.size) * float(smoothing) ** 2
    return RectBivariateSpline(x, y, values.T, kx=3, ky=3, s=s)


def fit_table(
    x: NDArray[np.float64], y: NDArray[np.float64], values: NDArray[np.float64], smoothing: float
) -> BicubicTable:
    """Fit the smoothing spline to grid values and tabulate it.

    The median of the values is taken out before the fit and added back
    exactly (see :attr:`BicubicTable.offset`).

    Parameters
    ----------
    x : ndarray, shape (nx,)
        Node eastings, metres.
    y : ndarray, shape (ny,)
        Node northings, metres.
    values : ndarray, shape (ny, nx)
        Finite node values.
    smoothing : float
        Target RMS misfit at the nodes (values' units), as in :func:`fit_spline`.

    Returns
    -------
    BicubicTable
        The fitted spline.
    """
    offset = float(np.median(values))
    return table_from_spline(fit_spline(x, y, values - offset, smoothing), offset)


def table_from_spline(spline: RectBivariateSpline, offset: float = 0.0) -> BicubicTable:
    """Convert a fitted ``RectBivariateSpline`` into a :class:`BicubicTable`.

    The polynomial of each cell is its Taylor expansion at the cell's lower-left
    corner. Derivatives up to second order in each direction come from
    FITPACK's de Boor differencing of the B-spline coefficients (accurate
    relative to each derivative, whatever the cell size); third-order terms
    are differences of the (continuous, cell-wise linear) second derivatives
    across the cell. Sampling values and solving for the coefficients instead
    would lose ``|h| / (|h''| dx^2)`` in relative accuracy on fine grids.

    Parameters
    ----------
    spline : scipy.interpolate.RectBivariateSpline
        A cubic spline (``kx = ky = 3``).
    offset : float, optional
        A constant added to the spline.

    Returns
    -------
    BicubicTable
        ``offset + spline``, one bicubic polynomial per knot cell.
    """
    tx, ty, cflat = spline.tck
    tx = np.asarray(tx, dtype=float)
    ty = np.asarray(ty, dtype=float)
    c = np.asarray(cflat, dtype=float).reshape(len(tx) - 4, len(ty) - 4)
    bx = np.unique(tx)
    by = np.unique(ty)
    hx = np.diff(bx)[:, None]
    hy = np.diff(by)[None, :]
    # d[a][b] = d^(a+b) f / dx^a dy^b at every break point, shape (ncx + 1, ncy + 1)
    d = [[spline(bx, by, dx=a, dy=b, grid=True) for b in range(3)] for a in range(3)]
    ncx, ncy = bx.size - 1, by.size - 1
    coef = np.empty((ncx, ncy, 4, 4))
    fact = (1.0, 1.0, 2.0)
    for a in range(3):
        for b in range(3):
            coef[:, :, a, b] = d[a][b][:-1, :-1] * hx**a * hy**b / (fact[a] * fact[b])
        # third order in y: f_{a3} = (f_{a2}(y_{j+1}) - f_{a2}(y_j)) / dy
        coef[:, :, a, 3] = (d[a][2][:-1, 1:] - d[a][2][:-1, :-1]) * hx**a * hy**2 / (fact[a] * 6.0)
    for b in range(3):
        coef[:, :, 3, b] = (d[2][b][1:, :-1] - d[2][b][:-1, :-1]) * hx**2 * hy**b / (6.0 * fact[b])
    d22 = d[2][2]
    coef[:, :, 3, 3] = (d22[1:, 1:] - d22[1:, :-1] - d22[:-1, 1:] + d22[:-1, :-1]) * hx**2 * hy**2 / 36.0
    coef[:, :, 0, 0] += offset
    # B-splines sum to one, so adding offset to every coefficient adds it to the spline
    return BicubicTable(bx=bx, by=by, coef=coef, tx=tx, ty=ty, c=c + offset, offset=float(offset))


@numba.njit(cache=True, nogil=True, fastmath=_FMA)
def cell_derivatives(  # pragma: no cover - compiled
    c: NDArray[np.float64], i: int, j: int, u: float, v: float, ihx: float, ihy: float
) -> tuple[float, float, float, float, float, float]:
    """Value, gradient and Hessian of one cell polynomial (compiled; :func:`cell_value` with derivatives).

    Parameters
    ----------
    c : ndarray, shape (ncx, ncy, 4, 4)
        ``BicubicTable.coef`` (indexed here, not sliced by the caller: a ``c[i, j]`` view
        built per point costs more than the polynomial).
    i, j : int
        The cell (from :func:`locate` on each axis).
    u, v : float
        Local coordinates in the cell (see :func:`cell_value`).
    ihx, ihy : float
        Inverse cell widths ``1 / (bx[i + 1] - bx[i])`` and ``1 / (by[j + 1] - by[j])``, 1/m.

    Returns
    -------
    tuple of float
        ``(h, hx, hy, hxx, hxy, hyy)``: derivatives in metres.
    """
    q0 = ((c[i, j, 0, 3] * v + c[i, j, 0, 2]) * v + c[i, j, 0, 1]) * v + c[i, j, 0, 0]
    q1 = ((c[i, j, 1, 3] * v + c[i, j, 1, 2]) * v + c[i, j, 1, 1]) * v + c[i, j, 1, 0]
    q2 = ((c[i, j, 2, 3] * v + c[i, j, 2, 2]) * v + c[i, j, 2, 1]) * v + c[i, j, 2, 0]
    q3 = ((c[i, j, 3, 3] * v + c[i, j, 3, 2]) * v + c[i, j, 3, 1]) * v + c[i, j, 3, 0]
    r0 = (3.0 * c[i, j, 0, 3] * v + 2.0 * c[i, j, 0, 2]) * v + c[i, j, 0, 1]
    r1 = (3.0 * c[i, j, 1, 3] * v + 2.0 * c[i, j, 1, 2]) * v + c[i, j, 1, 1]
    r2 = (3.0 * c[i, j, 2, 3] * v + 2.0 * c[i, j, 2, 2]) * v + c[i, j, 2, 1]
    r3 = (3.0 * c[i, j, 3, 3] * v + 2.0 * c[i, j, 3, 2]) * v + c[i, j, 3, 1]
    s0 = 6.0 * c[i, j, 0, 3] * v + 2.0 * c[i, j, 0, 2]
    s1 = 6.0 * c[i, j, 1, 3] * v + 2.0 * c[i, j, 1, 2]
    s2 = 6.0 * c[i, j, 2, 3] * v + 2.0 * c[i, j, 2, 2]
    s3 = 6.0 * c[i, j, 3, 3] * v + 2.0 * c[i, j, 3, 2]
    h = ((q3 * u + q2) * u + q1) * u + q0
    hx = ((3.0 * q3 * u + 2.0 * q2) * u + q1) * ihx
    hy = (((r3 * u + r2) * u + r1) * u + r0) * ihy
    hxx = (6.0 * q3 * u + 2.0 * q2) * ihx * ihx
    hxy = ((3.0 * r3 * u + 2.0 * r2) * u + r1) * ihx * ihy
    hyy = (((s3 * u + s2) * u + s1) * u + s0) * ihy * ihy
    return h, hx, hy, hxx, hxy, hyy


@numba.njit(cache=True, nogil=True)
def eval_point(  # pragma: no cover - compiled
    bx: NDArray[np.float64],
    by: NDArray[np.float64],
    x_lut: NDArray[np.int64],
    y_lut: NDArray[np.int64],
    inv_w: NDArray[np.float64],
    capped: NDArray[np.int64],
    coef: NDArray[np.float64],
    px: float,
    py: float,
) -> tuple[float, float, float, float, float, float]:
    """Value, gradient and Hessian of a :class:`BicubicTable` at one point (compiled).

    Parameters
    ----------
    bx, by, x_lut, y_lut, inv_w, capped, coef : ndarray
        :attr:`BicubicTable.arrays`.
    px, py : float
        The point, metres (inside the break points; outside, the edge cell's
        polynomial is extrapolated).

    Returns
    -------
    tuple of float
        ``(h, hx, hy, hxx, hxy, hyy)``.
    """
    i = locate(bx, x_lut, inv_w[0], capped[0], px)
    j = locate(by, y_lut, inv_w[1], capped[1], py)
    ihx = 1.0 / (bx[i + 1] - bx[i])
    ihy = 1.0 / (by[j + 1] - by[j])
    return cell_derivatives(coef, i, j, (px - bx[i]) * ihx, (py - by[j]) * ihy, ihx, ihy)


@numba.njit(cache=True, nogil=True, fastmath=_FMA)
def cell_value(coef: NDArray[np.float64], i: int, j: int, u: float, v: float) -> float:  # pragma: no cover
    """Value of one cell polynomial ``sum coef[i, j, a, b] u**a v**b`` (compiled; no derivatives).

    The cell is indexed here rather than sliced by the caller: a ``coef[i, j]``
    view built in a hot loop costs more than the polynomial.

    Parameters
    ----------
    coef : ndarray, shape (ncx, ncy, 4, 4)
        ``BicubicTable.coef``.
    i, j : int
        The cell (from :func:`locate` on each axis).
    u, v : float
        Local coordinates in the cell, ``(x - bx[i]) / (bx[i + 1] - bx[i])``
        and likewise ``v`` (in ``[0, 1]`` inside the cell).

    Returns
    -------
    float
        The polynomial's value.
    """
    q0 = ((coef[i, j, 0, 3] * v + coef[i, j, 0, 2]) * v + coef[i, j, 0, 1]) * v + coef[i, j, 0, 0]
    q1 = ((coef[i, j, 1, 3] * v + coef[i, j, 1, 2]) * v + coef[i, j, 1, 1]) * v + coef[i, j, 1, 0]
    q2 = ((coef[i, j, 2, 3] * v + coef[i, j, 2, 2]) * v + coef[i, j, 2, 1]) * v + coef[i, j, 2, 0]
    q3 = ((coef[i, j, 3, 3] * v + coef[i, j, 3, 2]) * v + coef[i, j, 3, 1]) * v + coef[i, j, 3, 0]
    return ((q3 * u + q2) * u + q1) * u + q0


@numba.njit(cache=True, nogil=True)
def value_point(  # pragma: no cover - compiled
    bx: NDArray[np.float64],
    by: NDArray[np.float64],
    x_lut: NDArray[np.int64],
    y_lut: NDArray[np.int64],
    inv_w: NDArray[np.float64],
    capped: NDArray[np.int64],
    coef: NDArray[np.float64],
    px: float,
    py: float,
) -> float:
    """Value of a :class:`BicubicTable` at one point (compiled; :func:`eval_point` without derivatives).

    Parameters
    ----------
    bx, by, x_lut, y_lut, inv_w, capped, coef : ndarray
        :attr:`BicubicTable.arrays`.
    px, py : float
        The point, metres (inside the break points; outside, the edge cell's
        polynomial is extrapolated).

    Returns
    -------
    float
        The spline's value.
    """
    i = locate(bx, x_lut, inv_w[0], capped[0], px)
    j = locate(by, y_lut, inv_w[1], capped[1], py)
    return cell_value(coef, i, j, (px - bx[i]) / (bx[i + 1] - bx[i]), (py - by[j]) / (by[j + 1] - by[j]))


@numba.njit(cache=True, nogil=True, fastmath=_FMA)
def _kernel(  # pragma: no cover - compiled
    bx: NDArray[np.float64],
    by: NDArray[np.float64],
    x_lut: NDArray[np.int64],
    y_lut: NDArray[np.int64],
    inv_w: NDArray[np.float64],
    capped: NDArray[np.int64],
    coef: NDArray[np.float64],
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    order: int,
    value: NDArray[np.float64],
    grad: NDArray[np.float64],
    hess: NDArray[np.float64],
) -> None:
    # One compiled loop for every order and both cell searches (one compile per run): the
    # switches are loop invariants, so their branches are predicted; the lookup-table search
    # is branch-free (the binary search only on axes whose cells are too unequal for a table)
    iwx = inv_w[0]
    iwy = inv_w[1]
    cx = capped[0]
    cy = capped[1]
    for k in range(px.shape[0]):
        x = px[k]
        y = py[k]
        i = locate_search(bx, x) if cx else locate_lut(bx, x_lut, iwx, x)
        j = locate_search(by, y) if cy else locate_lut(by, y_lut, iwy, y)
        ihx = 1.0 / (bx[i + 1] - bx[i])
        ihy = 1.0 / (by[j + 1] - by[j])
        u = (x - bx[i]) * ihx
        v = (y - by[j]) * ihy
        if order == 0:  # values only: skip the derivative terms
            value[k] = cell_value(coef, i, j, u, v)
            continue
        h, hx, hy, hxx, hxy, hyy = cell_derivatives(coef, i, j, u, v, ihx, ihy)
        value[k] = h
        grad[k, 0] = hx
        grad[k, 1] = hy
        if order >= 2:
            hess[k, 0, 0] = hxx
            hess[k, 0, 1] = hxy
            hess[k, 1, 0] = hxy
            hess[k, 1, 1] = hyy


#: numba types of a table's :attr:`BicubicTable.arrays` (frozen), for ahead-of-time signatures.
AOT_TABLE = (
    _aot.array("float64", 1, readonly=True), _aot.array("float64", 1, readonly=True),
    _aot.array("int64", 1, readonly=True), _aot.array("int64", 1, readonly=True),
    _aot.array("float64", 1, readonly=True), _aot.array("int64", 1, readonly=True),
    _aot.array("float64", 4, readonly=True),
)
_aot.export(_kernel, "bicubic_kernel", (
    *AOT_TABLE, _aot.array("float64", 1), _aot.array("float64", 1), numba.int64,
    _aot.array("float64", 1), _aot.array("float64", 2), _aot.array("float64", 3),
))
