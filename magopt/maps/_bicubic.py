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
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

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

__all__ = [
    "BicubicTable",
    "CellLookup",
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
        px = np.asarray(px, dtype=np.float64)
        py = np.asarray(py, dtype=np.float64)
        n = px.shape[0]
        value = np.empty(n)
        grad = np.empty((n if order >= 1 else 0, 2))
        hess = np.empty((n if order >= 2 else 0, 2, 2))
        if self.capped.any():
            _kernel_any(*self.arrays, px, py, order, value, grad, hess)
        else:
            _kernel_lut(
                self.bx, self.by, self.x_lut, self.y_lut, self.inv_w, self.coef, px, py, order, value, grad, hess
            )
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


@numba.njit(cache=True, nogil=True, inline="always")
def _cell(c, u, v, ihx, ihy):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    # value, d/dx, d/dy, d2/dx2, d2/dxdy, d2/dy2 of the cell polynomial c[a, b] u^a v^b
    q0 = ((c[0, 3] * v + c[0, 2]) * v + c[0, 1]) * v + c[0, 0]
    q1 = ((c[1, 3] * v + c[1, 2]) * v + c[1, 1]) * v + c[1, 0]
    q2 = ((c[2, 3] * v + c[2, 2]) * v + c[2, 1]) * v + c[2, 0]
    q3 = ((c[3, 3] * v + c[3, 2]) * v + c[3, 1]) * v + c[3, 0]
    r0 = (3.0 * c[0, 3] * v + 2.0 * c[0, 2]) * v + c[0, 1]
    r1 = (3.0 * c[1, 3] * v + 2.0 * c[1, 2]) * v + c[1, 1]
    r2 = (3.0 * c[2, 3] * v + 2.0 * c[2, 2]) * v + c[2, 1]
    r3 = (3.0 * c[3, 3] * v + 2.0 * c[3, 2]) * v + c[3, 1]
    s0 = 6.0 * c[0, 3] * v + 2.0 * c[0, 2]
    s1 = 6.0 * c[1, 3] * v + 2.0 * c[1, 2]
    s2 = 6.0 * c[2, 3] * v + 2.0 * c[2, 2]
    s3 = 6.0 * c[3, 3] * v + 2.0 * c[3, 2]
    h = ((q3 * u + q2) * u + q1) * u + q0
    hx = ((3.0 * q3 * u + 2.0 * q2) * u + q1) * ihx
    hy = (((r3 * u + r2) * u + r1) * u + r0) * ihy
    hxx = (6.0 * q3 * u + 2.0 * q2) * ihx * ihx
    hxy = ((3.0 * r3 * u + 2.0 * r2) * u + r1) * ihx * ihy
    hyy = (((s3 * u + s2) * u + s1) * u + s0) * ihy * ihy
    return h, hx, hy, hxx, hxy, hyy


@numba.njit(cache=True, nogil=True)
def eval_point(bx, by, x_lut, y_lut, inv_w, capped, coef, px, py):  # type: ignore[no-untyped-def]  # pragma: no cover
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
    return _cell(coef[i, j], (px - bx[i]) * ihx, (py - by[j]) * ihy, ihx, ihy)


@numba.njit(cache=True, nogil=True, inline="always")
def cell_value(coef, i, j, u, v):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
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
def value_point(bx, by, x_lut, y_lut, inv_w, capped, coef, px, py):  # type: ignore[no-untyped-def]  # pragma: no cover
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


@numba.njit(cache=True, nogil=True, inline="always")
def _store(coef, i, j, u, v, ihx, ihy, order, k, value, grad, hess):  # type: ignore[no-untyped-def]  # pragma: no cover
    if order == 0:  # values only: skip the derivative terms
        value[k] = cell_value(coef, i, j, u, v)
        return
    h, hx, hy, hxx, hxy, hyy = _cell(coef[i, j], u, v, ihx, ihy)
    value[k] = h
    grad[k, 0] = hx
    grad[k, 1] = hy
    if order >= 2:
        hess[k, 0, 0] = hxx
        hess[k, 0, 1] = hxy
        hess[k, 1, 0] = hxy
        hess[k, 1, 1] = hyy


@numba.njit(cache=True, nogil=True)
def _kernel_lut(bx, by, x_lut, y_lut, inv_w, coef, px, py, order, value, grad, hess):  # type: ignore[no-untyped-def]  # pragma: no cover
    # both axes use their lookup table (kept free of the binary-search branch: ~4x faster)
    iwx = inv_w[0]
    iwy = inv_w[1]
    for k in range(px.shape[0]):
        x = px[k]
        y = py[k]
        i = locate_lut(bx, x_lut, iwx, x)
        j = locate_lut(by, y_lut, iwy, y)
        ihx = 1.0 / (bx[i + 1] - bx[i])
        ihy = 1.0 / (by[j + 1] - by[j])
        _store(coef, i, j, (x - bx[i]) * ihx, (y - by[j]) * ihy, ihx, ihy, order, k, value, grad, hess)


@numba.njit(cache=True, nogil=True)
def _kernel_any(bx, by, x_lut, y_lut, inv_w, capped, coef, px, py, order, value, grad, hess):  # type: ignore[no-untyped-def]  # pragma: no cover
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
        _store(coef, i, j, (x - bx[i]) * ihx, (y - by[j]) * ihy, ihx, ihy, order, k, value, grad, hess)

