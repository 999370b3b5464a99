"""Locating points in the cells of an axis pair: the one cell-locate code of magopt.

Cells are located in O(1) on regular and moderately rectilinear axes: a
uniform lookup table of bins at most half the narrowest cell wide gives the
cell at each bin's start, and one branch-free comparison step each way
finishes the search (the same index a binary search gives:
``b[i] <= p < b[i + 1]``, the last cell closed). Axes whose narrowest cell is
more than ~16 times narrower than the average are binary-searched.

Used on the knots of a spline (:class:`magopt.maps._bicubic.BicubicTable`) and
on the node grid of a map with its valid-cell mask (:class:`CellLookup`,
``MagneticMap.cell_lookup``): the compiled :func:`in_valid_cell` is the one
inside-the-map rule of :meth:`magopt.maps.grid.MagneticMap.contains`.
:func:`locate_cells` is the vectorised numpy locator for Python callers.
Compiled callers in other wings import these from here or from
:mod:`magopt.maps._bicubic`, which re-exports them (see ``docs/architecture.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["CellLookup", "in_valid_cell", "locate", "locate_cells", "locate_lut", "locate_search", "lookup"]

# The lookup table has at most this many bins per cell. Grids whose narrowest
# cell is far narrower than the average (or at the limit of float resolution)
# use a binary search instead, and stay correct.
_MAX_BINS_PER_CELL = 32


def lookup(b: NDArray[np.float64]) -> tuple[float, NDArray[np.int64], bool]:
    """Build the lookup table of an axis for :func:`locate`.

    Bins are at most half the narrowest cell wide, so a bin and its rounding
    neighbourhood hold at most one break point: the cell of any point in a bin
    is the bin's cell, the one before or the one after.

    Parameters
    ----------
    b : ndarray, shape (ncell + 1,)
        Strictly increasing break points, metres.

    Returns
    -------
    inv_w : float
        Inverse bin width, 1/m.
    lut : ndarray of int64, shape (nbins,)
        Cell index at each bin start.
    capped : bool
        Whether to binary-search instead (the table would be too large).
    """
    ncell = b.size - 1
    extent = float(b[-1] - b[0])
    wmin = float(np.min(np.diff(b)))
    wanted = math.ceil(2.0 * extent / wmin) + 1
    tiny = wmin < 1e-12 * max(abs(float(b[0])), abs(float(b[-1])), extent)
    capped = wanted > _MAX_BINS_PER_CELL * ncell + 64 or tiny
    nbins = 1 if capped else wanted
    starts = b[0] + extent * (np.arange(nbins) / nbins)
    return nbins / extent, locate_cells(b, starts), capped


def locate_cells(breaks: ArrayLike, values: ArrayLike) -> NDArray[np.int64]:
    """Cell index of each value: ``i`` with ``b[i] <= v < b[i + 1]`` (last cell closed; clipped).

    The vectorised numpy twin of the compiled :func:`locate`, for Python callers.

    Parameters
    ----------
    breaks : array_like, shape (ncell + 1,)
        Strictly increasing break points (knots or grid nodes), metres.
    values : array_like, shape (...)
        Coordinates, metres. Values below ``b[0]`` get cell 0, values at or
        above ``b[-1]`` (and NaN, which sorts last) the last cell.

    Returns
    -------
    ndarray of int64, shape like ``values``
        Cell indices in ``[0, ncell - 1]``.

    Examples
    --------
    >>> locate_cells([0.0, 1.0, 2.0, 3.0], [-1.0, 0.0, 0.5, 1.0, 3.0, 9.0]).tolist()
    [0, 0, 0, 1, 2, 2]
    """
    b = np.asarray(breaks, dtype=np.float64)
    i = np.asarray(np.searchsorted(b, np.asarray(values, dtype=np.float64), side="right"), dtype=np.int64) - 1
    # (np.clip with Python-int bounds costs ~10 us a call on small arrays; this is its hot path)
    return np.minimum(np.maximum(i, 0), b.size - 2)


@numba.njit(cache=True, nogil=True)
def locate_lut(  # pragma: no cover - compiled
    b: NDArray[np.float64], lut: NDArray[np.int64], inv_w: float, p: float
) -> int:
    """:func:`locate` with the lookup table (compiled; no binary-search branch, for hot loops).

    Parameters
    ----------
    b : ndarray, shape (ncell + 1,)
        Strictly increasing break points.
    lut : ndarray of int64, shape (nbins,)
        Cell at the start of each lookup bin.
    inv_w : float
        Inverse bin width, 1/m.
    p : float
        Coordinate, metres.

    Returns
    -------
    int
        Cell index in ``[0, ncell - 1]``.
    """
    # (conditional expressions and np.intp rather than min, max and int: each of those builtins
    # is one more function for numba to compile on a cold start)
    last = b.shape[0] - 2
    nbins = lut.shape[0]
    t = (p - b[0]) * inv_w
    k = np.intp(t) if t > 0.0 else 0
    k = k if k < nbins - 1 else nbins - 1
    i = lut[k]
    # one branch-free step each way finishes the search (see _lookup)
    i -= p < b[i]
    i = i if i > 0 else 0
    i += p >= b[i + 1]
    return i if i < last else last


@numba.njit(cache=True, nogil=True)
def locate_search(b: NDArray[np.float64], p: float) -> int:  # pragma: no cover - compiled
    """:func:`locate` by binary search (compiled).

    Parameters
    ----------
    b : ndarray, shape (ncell + 1,)
        Strictly increasing break points.
    p : float
        Coordinate, metres.

    Returns
    -------
    int
        Cell index in ``[0, ncell - 1]``.
    """
    lo = 0
    hi = b.shape[0] - 2
    while lo < hi:
        mid = (lo + hi + 1) >> 1
        if b[mid] <= p:
            lo = mid
        else:
            hi = mid - 1
    return lo


@numba.njit(cache=True, nogil=True)
def locate(  # pragma: no cover - compiled
    b: NDArray[np.float64], lut: NDArray[np.int64], inv_w: float, capped: int, p: float
) -> int:
    """Cell index ``i`` with ``b[i] <= p < b[i + 1]`` (last cell closed; clipped to the cells).

    Parameters
    ----------
    b : ndarray, shape (ncell + 1,)
        Strictly increasing break points.
    lut : ndarray of int64, shape (nbins,)
        Cell at the start of each lookup bin (:attr:`BicubicTable.x_lut`).
    inv_w : float
        Inverse bin width, 1/m.
    capped : int
        Non-zero to binary-search instead (the lookup table would be too
        large for this grid).
    p : float
        Coordinate, metres.

    Returns
    -------
    int
        Cell index in ``[0, ncell - 1]``.
    """
    if capped:
        return locate_search(b, p)
    return locate_lut(b, lut, inv_w, p)


# ---------------------------------------------------------------------------- node-grid cells and the mask
@dataclass(frozen=True)
class CellLookup:
    """Cell locator of a map's node grid with its valid-cell mask (the inside rule of ``contains``).

    A point is inside when it lies in the node bounds (edges included) and in,
    or on the edge of, a cell whose four corner nodes are valid: a point on a
    grid line belongs to the cells on both sides. This is
    :meth:`magopt.maps.grid.MagneticMap.contains` for one point, compiled as
    :func:`in_valid_cell`.

    Parameters
    ----------
    x : ndarray, shape (nx,)
        Node eastings, metres, strictly increasing.
    y : ndarray, shape (ny,)
        Node northings, metres, strictly increasing.
    cell_valid : ndarray of bool, shape (ny - 1, nx - 1)
        ``True`` where the cell's four corner nodes are valid (row ``j`` is
        the cell between ``y[j]`` and ``y[j + 1]``).

    Attributes
    ----------
    masked : bool
        Whether some cell is invalid (otherwise only the bounds are checked).
    arrays : tuple
        ``(x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked)``, the
        arguments of :func:`in_valid_cell` before the point.
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    cell_valid: NDArray[np.bool_]
    masked: bool = field(init=False)
    x_lut: NDArray[np.int64] = field(init=False, repr=False)
    y_lut: NDArray[np.int64] = field(init=False, repr=False)
    inv_w: NDArray[np.float64] = field(init=False, repr=False)
    capped: NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        x = np.ascontiguousarray(self.x, dtype=np.float64)
        y = np.ascontiguousarray(self.y, dtype=np.float64)
        cv = np.ascontiguousarray(self.cell_valid, dtype=np.bool_)
        if cv.shape != (y.size - 1, x.size - 1):
            raise ValueError(f"cell_valid must have shape {(y.size - 1, x.size - 1)}, got {cv.shape}")
        iwx, lx, cx = lookup(x)
        iwy, ly, cy = lookup(y)
        for name, val in (
            ("x", x), ("y", y), ("cell_valid", cv), ("masked", not bool(cv.all())), ("x_lut", lx), ("y_lut", ly),
            ("inv_w", np.array([iwx, iwy])), ("capped", np.array([int(cx), int(cy)], dtype=np.int64)),
        ):
            if isinstance(val, np.ndarray):
                val.setflags(write=False)
            object.__setattr__(self, name, val)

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
        NDArray[np.bool_],
        bool,
    ]:
        """Arguments of :func:`in_valid_cell` before the point.

        ``(x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked)``.
        """
        return (self.x, self.y, self.x_lut, self.y_lut, self.inv_w, self.capped, self.cell_valid, self.masked)

    def contains(self, px: ArrayLike, py: ArrayLike) -> NDArray[np.bool_]:
        """:func:`in_valid_cell` at many points.

        Parameters
        ----------
        px, py : array_like, shape (N,)
            Coordinates, metres.

        Returns
        -------
        ndarray of bool, shape (N,)
            Whether each point is inside (``False`` for NaN).
        """
        px = np.ascontiguousarray(px, dtype=np.float64)
        py = np.ascontiguousarray(py, dtype=np.float64)
        out = np.empty(px.shape[0], dtype=np.bool_)
        _contains_kernel(*self.arrays, px, py, out)
        return out


@numba.njit(cache=True, nogil=True)
def in_valid_cell(  # pragma: no cover - compiled
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    x_lut: NDArray[np.int64],
    y_lut: NDArray[np.int64],
    inv_w: NDArray[np.float64],
    capped: NDArray[np.int64],
    cell_valid: NDArray[np.bool_],
    masked: bool,
    px: float,
    py: float,
) -> bool:
    """Whether a point is inside the map: ``MagneticMap.contains`` for one point (compiled).

    Parameters
    ----------
    x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked
        :attr:`CellLookup.arrays`.
    px, py : float
        The point, metres.

    Returns
    -------
    bool
        ``True`` in the node bounds (edges included) and in, or on the edge
        of, a valid cell (on a grid line either neighbouring cell will do);
        ``False`` for NaN.
    """
    if not (px >= x[0] and px <= x[-1] and py >= y[0] and py <= y[-1]):
        return False
    if not masked:
        return True
    i = locate(x, x_lut, inv_w[0], capped[0], px)
    j = locate(y, y_lut, inv_w[1], capped[1], py)
    if cell_valid[j, i]:
        return True
    # on a grid line the cell below / to the left counts too
    i2 = i - 1 if (i > 0 and px == x[i]) else i
    j2 = j - 1 if (j > 0 and py == y[j]) else j
    return bool(cell_valid[j, i2] or cell_valid[j2, i] or cell_valid[j2, i2])


@numba.njit(cache=True, nogil=True)
def _contains_kernel(  # pragma: no cover - compiled
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    x_lut: NDArray[np.int64],
    y_lut: NDArray[np.int64],
    inv_w: NDArray[np.float64],
    capped: NDArray[np.int64],
    cell_valid: NDArray[np.bool_],
    masked: bool,
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    out: NDArray[np.bool_],
) -> None:
    for k in range(px.shape[0]):
        out[k] = in_valid_cell(x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked, px[k], py[k])
