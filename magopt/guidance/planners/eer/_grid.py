"""Compiled steps of a grid belief node: the arc's diffusion, the unit selection and the crop.

:func:`diffuse_units` is what :class:`~magopt.guidance.planners.eer._nodes.GridNode` did with
``scipy.ndimage.convolve1d`` (twice), a threshold, ``np.nonzero`` over a transposed view and a
gather, in one pass without temporaries. The convolution repeats ``correlate1d``'s own
arithmetic (``mode="constant"``, ``cval=0``; the symmetric-kernel sum ``w_0 x_0 + sum_j w_j
(x_{-j} + x_j)`` in scipy's order), so the diffused masses are scipy's to the last bit
(``tests/test_eer_kernels.py``). :func:`occupied_box` is the node's crop to its occupied cells and
:func:`gather_units` a node's units from the reads of the whole window (shared in a look-ahead);
:func:`posterior_weights` and :func:`scatter_cells` a child's masses after a reading.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from magopt import _aot

__all__ = ["diffuse_units", "gather_units", "kernel_symmetric", "occupied_box", "posterior_weights", "scatter_cells"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]

_EPS = float(np.finfo(np.float64).eps)


def kernel_symmetric(ker: NDArray[np.float64]) -> bool:
    """Return whether scipy's ``correlate1d`` takes its symmetric branch for ``ker`` (odd size, |w_j - w_-j| <= eps).

    Parameters
    ----------
    ker : ndarray, shape (K,)
        Convolution weights.

    Returns
    -------
    bool
        ``True`` for an odd-length kernel symmetric to ``DBL_EPSILON``.
    """
    k = ker.size
    if k % 2 == 0:
        return False
    r = k // 2
    return bool(np.all(np.abs(ker[r + 1:] - ker[:r][::-1]) <= _EPS))


@numba.njit(cache=True, nogil=True)
def _convolve(p: _F, wx: _F, wy: _F) -> _F:  # pragma: no cover - compiled
    # correlate1d's arithmetic per output for a symmetric kernel (mode constant, cval 0):
    # ``x_c w_0 + sum_{j=-r}^{-1} (x_{c+j} + x_{c-j}) w_{-j}``, taps in that order; the taps loop
    # outside and the outputs inside keeps each output's order (scipy's bits) and vectorises
    nl, ny, nx = p.shape
    cur = p
    for axis in range(2):
        w = wx if axis == 0 else wy
        if w.shape[0] <= 1:
            continue
        r = w.shape[0] // 2
        out = np.empty((nl, ny, nx))
        step = 1 if axis == 0 else nx  # neighbours along x or y in the flat layout
        size = nx if axis == 0 else ny
        src = cur.ravel()
        dst = out.ravel()
        for k in range(nl):
            for j in range(ny):
                base = (k * ny + j) * nx
                pos = j if axis == 1 else 0  # this row's index along y (axis 1)
                for c in range(nx):
                    dst[base + c] = src[base + c] * w[r]
                for jj in range(r, 0, -1):  # the farthest taps first, as scipy
                    wj = w[r + jj]
                    for c in range(nx):
                        t = c if axis == 0 else pos  # index along the axis
                        lo = src[base + c - jj * step] if t - jj >= 0 else 0.0
                        hi = src[base + c + jj * step] if t + jj < size else 0.0
                        dst[base + c] += (lo + hi) * wj
        cur = out
    if cur is p:  # no diffusion: a copy, as the caller owns what it gets
        return p.copy()
    return cur


@numba.njit(cache=True, nogil=True)
def diffuse_units(  # pragma: no cover - compiled
    p: _F, wx: _F, wy: _F, floor: float
) -> tuple[_F, _I, _I, _I, _F]:
    """Diffuse the layers ``p`` (L, ny, nx) by the kernels and select the cells above ``floor`` x the heaviest.

    Parameters
    ----------
    p : ndarray, shape (L, ny, nx)
        Masses (C order).
    wx, wy : ndarray
        Symmetric kernels (:func:`kernel_symmetric`) along x (the last axis) and y; size 1 is no
        diffusion (the caller diffuses with another kernel itself and passes ``[1.0]``).
    floor : float
        Relative mass floor.

    Returns
    -------
    pc : ndarray, shape (L, ny, nx)
        The diffused masses.
    j, i, k : ndarray of int64, shape (N,)
        Row, column and layer of the selected units, sorted by cell, then layer.
    mass : ndarray, shape (N,)
        Their masses (the caller normalises them with numpy's own sum).
    """
    pc = _convolve(p, wx, wy)
    nl, ny, nx = pc.shape
    flat = pc.ravel()
    mx = -math.inf
    for t in range(flat.shape[0]):
        mx = max(mx, flat[t])
    thr = floor * mx
    cnt = 0
    for t in range(flat.shape[0]):
        cnt += flat[t] > thr
    jj = np.empty(cnt, np.int64)
    ii = np.empty(cnt, np.int64)
    kk = np.empty(cnt, np.int64)
    mass = np.empty(cnt)
    n = 0
    for j in range(ny):
        for i in range(nx):
            for k in range(nl):
                v = flat[(k * ny + j) * nx + i]
                if v > thr:
                    jj[n] = j
                    ii[n] = i
                    kk[n] = k
                    mass[n] = v
                    n += 1
    return pc, jj, ii, kk, mass


@numba.njit(cache=True, nogil=True)
def occupied_box(p: _F, pad: int) -> tuple[int, int, int, int]:  # pragma: no cover - compiled
    """Rows ``j0:j1`` and columns ``i0:i1`` of the cells with mass in any layer, widened by ``pad`` (clipped).

    Parameters
    ----------
    p : ndarray, shape (L, ny, nx)
        Masses.
    pad : int
        Cells added on each side.

    Returns
    -------
    j0, j1, i0, i1 : int
        The crop (the whole window when no cell has mass).
    """
    nl, ny, nx = p.shape
    j0, j1, i0, i1 = ny, -1, nx, -1
    for k in range(nl):
        for j in range(ny):
            for i in range(nx):
                if p[k, j, i] != 0.0:
                    j0 = min(j0, j)
                    j1 = max(j1, j)
                    i0 = min(i0, i)
                    i1 = max(i1, i)
    if j1 < 0:
        return 0, ny, 0, nx
    return max(j0 - pad, 0), min(j1 + pad + 1, ny), max(i0 - pad, 0), min(i1 + pad + 1, nx)


@numba.njit(cache=True, nogil=True)
def gather_units(  # pragma: no cover - compiled
    full: _F, jj: _I, ii: _I, kk: _I, oj: int, oi: int, nx: int, nl: int
) -> _F:
    """Gather the columns of a window's reads ``full`` (A, ny nx L) of units at ``(jj + oj, ii + oi)``, layer ``kk``.

    Parameters
    ----------
    full : ndarray, shape (A, M)
        Reads of every cell of the window, in (row, column, layer) order.
    jj, ii, kk : ndarray of int64, shape (N,)
        The units' rows and columns in a crop of the window, and layers.
    oj, oi : int
        Where the crop starts in the window.
    nx, nl : int
        The window's columns and layers.

    Returns
    -------
    ndarray, shape (A, N)
        ``full[:, ((jj + oj) * nx + ii + oi) * nl + kk]``.
    """
    na = full.shape[0]
    n = jj.shape[0]
    out = np.empty((na, n))
    for t in range(n):
        c = ((jj[t] + oj) * nx + ii[t] + oi) * nl + kk[t]
        for a in range(na):
            out[a, t] = full[a, c]
    return out


@numba.njit(cache=True, nogil=True)
def posterior_weights(  # pragma: no cover - compiled
    mass: _F, h: _F, sig: _F, sigma: float, z: float
) -> _F:
    """Return the units' unnormalised posterior weights ``mass N(z; h, s^2)`` after reading ``z``.

    :meth:`~magopt.guidance.planners.eer._nodes.Pred.likelihood` of one arc in one pass
    (``s = sig``, or ``sigma`` when ``sig`` is empty; non-finite weights, off the map, are zero).

    Parameters
    ----------
    mass : ndarray, shape (N,)
        Prior masses of the units (whole cells).
    h, sig : ndarray, shape (N,) and (N,) or (0,)
        Predicted readings and likelihood widths of the arc, nT.
    sigma : float
        Reading noise, nT (the width without ``sig``).
    z : float
        The reading, nT.

    Returns
    -------
    ndarray, shape (N,)
        The weights.
    """
    n = mass.shape[0]
    w = np.empty(n)
    per_unit = sig.shape[0] == n
    for t in range(n):
        sg = sig[t] if per_unit else sigma
        r = (z - h[t]) / sg
        v = mass[t] * math.exp(-0.5 * r * r) / sg
        w[t] = v if math.isfinite(v) else 0.0
    return w


@numba.njit(cache=True, nogil=True)
def scatter_cells(shape: tuple[int, int, int], w: _F, jj: _I, ii: _I, kk: _I) -> _F:  # pragma: no cover
    """Put unit weights ``w`` (normalised) back on the cells ``(kk, jj, ii)`` of an ``(L, ny, nx)`` node.

    Parameters
    ----------
    shape : (int, int, int)
        ``(L, ny, nx)``.
    w : ndarray, shape (N,)
        Weights; those below ``1e-300`` are dropped.
    jj, ii, kk : ndarray of int64, shape (N,)
        The units' rows, columns and layers.

    Returns
    -------
    ndarray, shape (L, ny, nx)
        The masses.
    """
    out = np.zeros(shape)
    for t in range(w.shape[0]):
        v = w[t]
        out[kk[t], jj[t], ii[t]] = v if v >= 1e-300 else 0.0
    return out


_aot.export(occupied_box, "eer_occupied_box", (_aot.array("float64", 3, readonly=True), numba.int64))
_aot.export(diffuse_units, "eer_diffuse_units", (
    _aot.array("float64", 3), _aot.array("float64", 1), _aot.array("float64", 1), numba.float64))
