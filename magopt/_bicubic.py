"""Per-cell bicubic evaluation of a fitted tensor-product cubic B-spline.

A cubic B-spline is a bicubic polynomial inside every knot cell. We convert the
spline once into a table of 16 polynomial coefficients per cell, in local
coordinates normalised to ``[0, 1]`` across the cell (so the table is equally
well conditioned on a 25 cm lab grid and a 500 m airborne grid with a far-away
origin), and evaluate value, gradient and Hessian with a compiled kernel.

Cells are located in O(1) for any rectilinear knot layout: a uniform lookup
table of bins no wider than the narrowest cell gives the cell at each bin's
start, and one comparison step finishes the search (the same index a binary
search gives: ``b[i] <= p < b[i + 1]``, the last cell closed).

This module is private; :class:`magopt.map.MagneticMap` is its public face.
The compiled scalar :func:`eval_point` can be called from other numba kernels
with the arrays of :attr:`BicubicTable.arrays`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from scipy.interpolate import RectBivariateSpline

__all__ = ["BicubicTable", "eval_point", "fit_spline", "locate", "table_from_spline"]

# Sample points inside a cell (normalised coordinate) used to recover the
# polynomial from spline values. Values are continuous across knots, so any
# four distinct points recover the cubic exactly; interior points keep the
# Vandermonde matrix well conditioned.
_T = np.array([0.125, 0.375, 0.625, 0.875])
_VINV = np.linalg.inv(np.vander(_T, 4, increasing=True))

# The lookup table has at most this many bins per cell (more only helps grids
# whose narrowest cell is far narrower than the average; those then take a few
# more comparison steps, and stay correct).
_MAX_BINS_PER_CELL = 16


def _lookup(b: NDArray[np.float64]) -> tuple[float, NDArray[np.int64]]:
    """Bin width inverse and cell index at each bin start for break points ``b``."""
    ncell = b.size - 1
    extent = float(b[-1] - b[0])
    wmin = float(np.min(np.diff(b)))
    nbins = int(min(math.ceil(extent / wmin * (1.0 + 1e-9)), _MAX_BINS_PER_CELL * ncell + 64))
    nbins = max(nbins, 1)
    starts = b[0] + extent * (np.arange(nbins) / nbins)
    lut = np.clip(np.searchsorted(b, starts, side="right") - 1, 0, ncell - 1).astype(np.int64)
    return nbins / extent, lut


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
        B-spline coefficients, x index first.

    Attributes
    ----------
    arrays : tuple of ndarray
        ``(bx, by, x_lut, y_lut, inv_w, coef)``, the arguments of
        :func:`eval_point` before the point (``inv_w`` is ``[1/wx, 1/wy]``,
        the inverse lookup-bin widths, 1/m).
    """

    bx: NDArray[np.float64]
    by: NDArray[np.float64]
    coef: NDArray[np.float64]
    tx: NDArray[np.float64]
    ty: NDArray[np.float64]
    c: NDArray[np.float64]
    x_lut: NDArray[np.int64] = field(init=False, repr=False)
    y_lut: NDArray[np.int64] = field(init=False, repr=False)
    inv_w: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        iwx, lx = _lookup(self.bx)
        iwy, ly = _lookup(self.by)
        object.__setattr__(self, "x_lut", lx)
        object.__setattr__(self, "y_lut", ly)
        object.__setattr__(self, "inv_w", np.array([iwx, iwy]))

    @property
    def arrays(
        self,
    ) -> tuple[
        NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64],
        NDArray[np.float64],
    ]:
        """Arguments of :func:`eval_point` before the point: ``(bx, by, x_lut, y_lut, inv_w, coef)``."""
        return (self.bx, self.by, self.x_lut, self.y_lut, self.inv_w, self.coef)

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
        _eval_kernel(self.bx, self.by, self.x_lut, self.y_lut, self.inv_w, self.coef, px, py, order, value, grad, hess)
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


def table_from_spline(spline: RectBivariateSpline) -> BicubicTable:
    """Convert a fitted ``RectBivariateSpline`` into a :class:`BicubicTable`.

    Parameters
    ----------
    spline : scipy.interpolate.RectBivariateSpline
        A cubic spline (``kx = ky = 3``).

    Returns
    -------
    BicubicTable
        The same spline, one bicubic polynomial per knot cell.
    """
    tx, ty, cflat = spline.tck
    tx = np.asarray(tx, dtype=float)
    ty = np.asarray(ty, dtype=float)
    ncx_coef = len(tx) - 4
    ncy_coef = len(ty) - 4
    c = np.asarray(cflat, dtype=float).reshape(ncx_coef, ncy_coef)
    bx = np.unique(tx)
    by = np.unique(ty)
    hx = np.diff(bx)
    hy = np.diff(by)
    sx = (bx[:-1, None] + hx[:, None] * _T[None, :]).ravel()
    sy = (by[:-1, None] + hy[:, None] * _T[None, :]).ravel()
    f = spline(sx, sy, grid=True).reshape(len(hx), 4, len(hy), 4)
    coef = np.einsum("ap,bq,ipjq->ijab", _VINV, _VINV, f, optimize=True)
    return BicubicTable(bx=bx, by=by, coef=np.ascontiguousarray(coef), tx=tx, ty=ty, c=c)


@numba.njit(cache=True, nogil=True, inline="always")
def locate(b: NDArray[np.float64], lut: NDArray[np.int64], inv_w: float, p: float) -> int:  # pragma: no cover
    """Cell index ``i`` with ``b[i] <= p < b[i + 1]`` (last cell closed; clipped to the cells).

    Parameters
    ----------
    b : ndarray, shape (ncell + 1,)
        Strictly increasing break points.
    lut : ndarray of int64, shape (nbins,)
        Cell at the start of each lookup bin (:attr:`BicubicTable.x_lut`).
    inv_w : float
        Inverse bin width, 1/m.
    p : float
        Coordinate, metres.

    Returns
    -------
    int
        Cell index in ``[0, ncell - 1]``.
    """
    nbins = lut.shape[0]
    t = (p - b[0]) * inv_w
    if t >= 0.0:
        k = int(t) if t < nbins else nbins - 1
    else:
        k = 0
    i = lut[k]
    last = b.shape[0] - 2
    while i < last and p >= b[i + 1]:
        i += 1
    while i > 0 and p < b[i]:
        i -= 1
    return i


@numba.njit(cache=True, nogil=True)
def eval_point(bx, by, x_lut, y_lut, inv_w, coef, px, py):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Value, gradient and Hessian of a :class:`BicubicTable` at one point (compiled).

    Parameters
    ----------
    bx, by, x_lut, y_lut, inv_w, coef : ndarray
        :attr:`BicubicTable.arrays`.
    px, py : float
        The point, metres.

    Returns
    -------
    tuple of float
        ``(h, hx, hy, hxx, hxy, hyy)``.
    """
    i = locate(bx, x_lut, inv_w[0], px)
    j = locate(by, y_lut, inv_w[1], py)
    ihx = 1.0 / (bx[i + 1] - bx[i])
    ihy = 1.0 / (by[j + 1] - by[j])
    u = (px - bx[i]) * ihx
    v = (py - by[j]) * ihy
    c = coef[i, j]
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
    hu = (3.0 * q3 * u + 2.0 * q2) * u + q1
    hv = ((r3 * u + r2) * u + r1) * u + r0
    huu = 6.0 * q3 * u + 2.0 * q2
    huv = (3.0 * r3 * u + 2.0 * r2) * u + r1
    hvv = ((s3 * u + s2) * u + s1) * u + s0
    return h, hu * ihx, hv * ihy, huu * ihx * ihx, huv * ihx * ihy, hvv * ihy * ihy


@numba.njit(cache=True, nogil=True)
def _eval_kernel(bx, by, x_lut, y_lut, inv_w, coef, px, py, order, value, grad, hess):  # type: ignore[no-untyped-def]  # pragma: no cover
    n = px.shape[0]
    iwx = inv_w[0]
    iwy = inv_w[1]
    for k in range(n):
        x = px[k]
        y = py[k]
        i = locate(bx, x_lut, iwx, x)
        j = locate(by, y_lut, iwy, y)
        ihx = 1.0 / (bx[i + 1] - bx[i])
        ihy = 1.0 / (by[j + 1] - by[j])
        u = (x - bx[i]) * ihx
        v = (y - by[j]) * ihy
        c = coef[i, j]
        # Horner in v for each power of u (q), then in u.
        q0 = ((c[0, 3] * v + c[0, 2]) * v + c[0, 1]) * v + c[0, 0]
        q1 = ((c[1, 3] * v + c[1, 2]) * v + c[1, 1]) * v + c[1, 0]
        q2 = ((c[2, 3] * v + c[2, 2]) * v + c[2, 1]) * v + c[2, 0]
        q3 = ((c[3, 3] * v + c[3, 2]) * v + c[3, 1]) * v + c[3, 0]
        value[k] = ((q3 * u + q2) * u + q1) * u + q0
        if order >= 1:
            r0 = (3.0 * c[0, 3] * v + 2.0 * c[0, 2]) * v + c[0, 1]
            r1 = (3.0 * c[1, 3] * v + 2.0 * c[1, 2]) * v + c[1, 1]
            r2 = (3.0 * c[2, 3] * v + 2.0 * c[2, 2]) * v + c[2, 1]
            r3 = (3.0 * c[3, 3] * v + 2.0 * c[3, 2]) * v + c[3, 1]
            grad[k, 0] = ((3.0 * q3 * u + 2.0 * q2) * u + q1) * ihx
            grad[k, 1] = (((r3 * u + r2) * u + r1) * u + r0) * ihy
            if order >= 2:
                s0 = 6.0 * c[0, 3] * v + 2.0 * c[0, 2]
                s1 = 6.0 * c[1, 3] * v + 2.0 * c[1, 2]
                s2 = 6.0 * c[2, 3] * v + 2.0 * c[2, 2]
                s3 = 6.0 * c[3, 3] * v + 2.0 * c[3, 2]
                hxy = ((3.0 * r3 * u + 2.0 * r2) * u + r1) * ihx * ihy
                hess[k, 0, 0] = (6.0 * q3 * u + 2.0 * q2) * ihx * ihx
                hess[k, 0, 1] = hxy
                hess[k, 1, 0] = hxy
                hess[k, 1, 1] = (((s3 * u + s2) * u + s1) * u + s0) * ihy * ihy
