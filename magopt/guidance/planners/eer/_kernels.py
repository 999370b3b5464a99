"""Compiled kernels of the EER planner: the map read of a moved belief and the quadrature's closing sums.

:func:`read_units` evaluates, in one pass over the units of every arc, what
``MagneticMap.value(xy, heading, outside="nan")`` and ``MagneticMap.gradient``
followed by :func:`~magopt.estimation.likelihood.cell_reading_std` compute
(the same inside rule as :func:`~magopt.maps._cells.in_valid_cell` and the map's own compiled
cell polynomials, :func:`~magopt.maps._bicubic.cell_derivatives` and
:func:`~magopt.maps._bicubic.cell_value`), so
the planner's numbers are those of the map's numpy face (to round-off; equal in practice),
without a Python call, a temporary ``(A N, 2)`` point array or a second cell
search per unit. :func:`entropy_sums` is the close of the quadrature: the
evidence total and ``sum_t (s_t - e_t log e_t)`` of each action. The mean paths and their
scores are in :mod:`magopt.guidance.planners.eer._paths`.
"""

from __future__ import annotations

import math
import weakref
from typing import TYPE_CHECKING, Any, cast

import numba
import numpy as np
from numpy.typing import NDArray

from magopt import _aot
from magopt.maps import _bicubic, _cells
from magopt.maps._bicubic import BicubicTable
from magopt.maps._cells import CellLookup

if TYPE_CHECKING:  # annotations only: this module imports with numpy and numba alone (magopt._aot)
    from magopt.maps.grid import MagneticMap

__all__ = ["entropy_sums", "map_arrays", "read_grid", "read_units"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]
_B = NDArray[np.bool_]

# The map's own cell code (maps._cells, maps._bicubic), inlined into the read loops below: a compiled
# call that passes arrays costs ~30 ns of reference counting, ten times the lookup itself (measured).
# The same Python functions, so the same arithmetic; the loops keep the map kernels' FMA contraction.
_FMA = {"contract"}
_locate_lut = numba.njit(cache=True, nogil=True, inline="always")(_cells.locate_lut.py_func)
_locate_search = numba.njit(cache=True, nogil=True, inline="always")(_cells.locate_search.py_func)
cell_derivatives = numba.njit(cache=True, nogil=True, inline="always")(_bicubic.cell_derivatives.py_func)
cell_value = numba.njit(cache=True, nogil=True, inline="always")(_bicubic.cell_value.py_func)


@numba.njit(cache=True, nogil=True)
def _width(s2: float, gx: float, gy: float, cx2: float, cy2: float) -> float:  # pragma: no cover - compiled
    # the cell-averaged likelihood width, outside the loops' FMA contraction (numpy's arithmetic)
    return math.sqrt(s2 + (gx**2 * cx2 + gy**2 * cy2) / 12.0)


@numba.njit(cache=True, nogil=True)
def _with_heading(v: float, va: float, c: float, vb: float, s: float) -> float:  # pragma: no cover - compiled
    # the anomaly plus the heading model, outside the loops' FMA contraction (the map face's arithmetic)
    return v + va * c + vb * s


@numba.njit(cache=True, nogil=True, inline="always")
def locate(b: _F, lut: _I, inv_w: float, capped: int, p: float) -> int:  # pragma: no cover - compiled
    # maps._cells.locate, its two branches inlined
    if capped:
        return _locate_search(b, p)  # type: ignore[no-any-return]
    return _locate_lut(b, lut, inv_w, p)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True, inline="always")
def _value_at(  # pragma: no cover - compiled
    bx: _F, by: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, coef: _F, x: float, y: float
) -> float:
    i = locate(bx, x_lut, inv_w[0], capped[0], x)
    j = locate(by, y_lut, inv_w[1], capped[1], y)
    ihx = 1.0 / (bx[i + 1] - bx[i])
    ihy = 1.0 / (by[j + 1] - by[j])
    return cell_value(coef, i, j, (x - bx[i]) * ihx, (y - by[j]) * ihy)


@numba.njit(cache=True, nogil=True, inline="always")
def _valid_cell(  # pragma: no cover - compiled
    x: _F, y: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, cell_valid: _B, px: float, py: float
) -> bool:
    # the mask half of in_valid_cell (the caller checked the bounds): a point on a grid line
    # belongs to the cells on both sides
    i = locate(x, x_lut, inv_w[0], capped[0], px)
    j = locate(y, y_lut, inv_w[1], capped[1], py)
    i2 = i - 1 if (i > 0 and px == x[i]) else i
    j2 = j - 1 if (j > 0 and py == y[j]) else j
    return cell_valid[j, i] or cell_valid[j, i2] or cell_valid[j2, i] or cell_valid[j2, i2]


@numba.njit(cache=True, nogil=True, fastmath=_FMA)
def _read_plain(  # pragma: no cover - compiled
    bx: _F, by: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, coef: _F,
    lx: _F, ly: _F, lx_lut: _I, ly_lut: _I, l_inv_w: _F, l_capped: _I, cell_valid: _B, masked: bool,
    px0: _F, py0: _F, dx: _F, dy: _F, sigma: float, cdx: float, cdy: float, want_sig: bool, h: _F, sig: _F,
) -> None:
    na, n = dx.shape
    lx0 = lx[0]
    lx1 = lx[-1]
    ly0 = ly[0]
    ly1 = ly[-1]
    s2 = sigma**2
    cx2 = cdx**2
    cy2 = cdy**2
    for a in range(na):
        for k in range(n):
            x = px0[k] + dx[a, k]
            y = py0[k] + dy[a, k]
            if not (x >= lx0 and x <= lx1 and y >= ly0 and y <= ly1) or (
                masked and not _valid_cell(lx, ly, lx_lut, ly_lut, l_inv_w, l_capped, cell_valid, x, y)
            ):
                h[a, k] = np.nan
                sig[a, k] = np.nan
                continue
            i = locate(bx, x_lut, inv_w[0], capped[0], x)
            j = locate(by, y_lut, inv_w[1], capped[1], y)
            ihx = 1.0 / (bx[i + 1] - bx[i])
            ihy = 1.0 / (by[j + 1] - by[j])
            v, gx, gy, _, _, _ = cell_derivatives(coef, i, j, (x - bx[i]) * ihx, (y - by[j]) * ihy, ihx, ihy)
            h[a, k] = v
            if want_sig:
                sig[a, k] = _width(s2, gx, gy, cx2, cy2)


@numba.njit(cache=True, nogil=True, fastmath=_FMA)
def _read_heading(  # pragma: no cover - compiled
    bx: _F, by: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, coef: _F,
    ax: _F, ay: _F, ax_lut: _I, ay_lut: _I, a_inv_w: _F, a_capped: _I, ca: _F,
    qx: _F, qy: _F, qx_lut: _I, qy_lut: _I, q_inv_w: _F, q_capped: _I, cb: _F,
    lx: _F, ly: _F, lx_lut: _I, ly_lut: _I, l_inv_w: _F, l_capped: _I, cell_valid: _B, masked: bool,
    px0: _F, py0: _F, dx: _F, dy: _F, cth: _F, sth: _F, sigma: float, cdx: float, cdy: float, want_sig: bool,
    h: _F, sig: _F,
) -> None:
    # each table with its own knots (a smoothing fit may place them differently); cth, sth (A, N): the
    # heading's cosine and sine by numpy (the map face's own cos/sin, to the last bit)
    na, n = dx.shape
    lx0 = lx[0]
    lx1 = lx[-1]
    ly0 = ly[0]
    ly1 = ly[-1]
    s2 = sigma**2
    cx2 = cdx**2
    cy2 = cdy**2
    for a in range(na):
        for k in range(n):
            x = px0[k] + dx[a, k]
            y = py0[k] + dy[a, k]
            if not (x >= lx0 and x <= lx1 and y >= ly0 and y <= ly1) or (
                masked and not _valid_cell(lx, ly, lx_lut, ly_lut, l_inv_w, l_capped, cell_valid, x, y)
            ):
                h[a, k] = np.nan
                sig[a, k] = np.nan
                continue
            i = locate(bx, x_lut, inv_w[0], capped[0], x)
            j = locate(by, y_lut, inv_w[1], capped[1], y)
            ihx = 1.0 / (bx[i + 1] - bx[i])
            ihy = 1.0 / (by[j + 1] - by[j])
            v, gx, gy, _, _, _ = cell_derivatives(coef, i, j, (x - bx[i]) * ihx, (y - by[j]) * ihy, ihx, ihy)
            va = _value_at(ax, ay, ax_lut, ay_lut, a_inv_w, a_capped, ca, x, y)
            vb = _value_at(qx, qy, qx_lut, qy_lut, q_inv_w, q_capped, cb, x, y)
            h[a, k] = _with_heading(v, va, cth[a, k], vb, sth[a, k])
            if want_sig:
                sig[a, k] = _width(s2, gx, gy, cx2, cy2)


def read_units(
    m: MagneticMap,
    pos0: NDArray[np.float64],
    dx: NDArray[np.float64],
    dy: NDArray[np.float64],
    *,
    head0: NDArray[np.float64] | None = None,
    turn: NDArray[np.float64] | None = None,
    sigma: float = 1.0,
    cell: tuple[float, float] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Predicted readings (and cell-averaged likelihood widths) of units moved along every arc.

    Parameters
    ----------
    m : MagneticMap
        The map.
    pos0 : ndarray, shape (N, 2)
        Unit positions before the motion, metres.
    dx, dy : ndarray, shape (A, N)
        Displacement of each unit along each arc, metres.
    head0 : ndarray, shape (N,), optional
        Unit headings before the motion, rad; with ``turn``, the heading model
        is read at ``head0 + turn[a]`` (ignored when the map has none).
    turn : ndarray, shape (A,), optional
        Heading change of each arc, rad.
    sigma : float
        Reading noise, nT (the floor of the widths).
    cell : (float, float), optional
        Cell sides ``(dx, dy)``, metres: return the widths
        ``sqrt(sigma^2 + (g_x^2 dx^2 + g_y^2 dy^2) / 12)`` of the reading
        anywhere in the cell (``g`` the gradient at the arc end); ``None``
        returns no widths.

    Returns
    -------
    h : ndarray, shape (A, N)
        ``m.value(pos0 + d, heading, outside="nan")``, nT (NaN outside the map).
    sig : ndarray, shape (A, N) or None
        The widths, nT (NaN outside), or ``None`` without ``cell``.
    """
    dx = np.ascontiguousarray(dx, dtype=np.float64)
    dy = np.ascontiguousarray(dy, dtype=np.float64)
    px0 = np.ascontiguousarray(pos0[:, 0], dtype=np.float64)
    py0 = np.ascontiguousarray(pos0[:, 1], dtype=np.float64)
    h = np.empty(dx.shape)
    sig = np.empty(dx.shape)
    want = cell is not None
    cdx, cdy = (float(cell[0]), float(cell[1])) if cell is not None else (0.0, 0.0)
    tab, look, heads, _ = map_arrays(m)
    if head0 is not None and turn is not None and heads is not None:
        th = np.asarray(head0, dtype=np.float64)[None, :] + np.asarray(turn, dtype=np.float64)[:, None]
        # (cast: mypy cannot match the star-unpacked table tuples against the kernel signature)
        cast(Any, _read_heading)(*tab.arrays, *heads[0].arrays, *heads[1].arrays, *look.arrays, px0, py0, dx, dy,
                      np.cos(th), np.sin(th), float(sigma), cdx, cdy, want, h, sig)
    else:
        cast(Any, _read_plain)(*tab.arrays, *look.arrays, px0, py0, dx, dy, float(sigma), cdx, cdy, want, h, sig)
    return h, (sig if want else None)


@numba.njit(cache=True, nogil=True, inline="always")
def _axis_tables(  # pragma: no cover - compiled
    b: _F, lut: _I, iw: float, cap: int, nb: _F, nlut: _I, niw: float, ncap: int, coords: _F, off: float,
    shift: float, cell: _I, par: _F, ih: _F, ok: _B, ncell: _I, nline: _I, masked: bool,
) -> None:
    # one axis of a moved grid layer: for every cell centre ``(coords[i] + off) + shift`` (the same
    # operations, in the same order, as the scattered read), its knot cell, local coordinate,
    # inverse cell width, whether it is in the node bounds, and (on a masked map) its node cell
    # and the one on the other side of a grid line it lies on
    lo = nb[0]
    hi = nb[-1]
    for i in range(coords.shape[0]):
        x = (coords[i] + off) + shift
        c = locate(b, lut, iw, cap, x)
        w = 1.0 / (b[c + 1] - b[c])
        cell[i] = c
        ih[i] = w
        par[i] = (x - b[c]) * w
        ok[i] = x >= lo and x <= hi
        if not masked:
            continue
        nc = locate(nb, nlut, niw, ncap, x)
        ncell[i] = nc
        nline[i] = nc - 1 if (nc > 0 and x == nb[nc]) else nc


@numba.njit(cache=True, nogil=True, fastmath=_FMA)
def _grid_read(  # pragma: no cover - compiled
    bx: _F, by: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, coef: _F, ca: _F, cb: _F, heading: bool,
    lx: _F, ly: _F, lx_lut: _I, ly_lut: _I, l_inv_w: _F, l_capped: _I, cell_valid: _B, masked: bool,
    xc: _F, yc: _F, off: _F, cth: _F, sth: _F, ddx: _F, ddy: _F, jj: _I, ii: _I, kk: _I,
    sigma: float, cdx: float, cdy: float, want_sig: bool, h: _F, sig: _F,
) -> None:
    na = ddx.shape[0]
    nl = off.shape[0]
    nx = xc.shape[0]
    ny = yc.shape[0]
    ci = np.empty((nl, nx), np.int64)
    cu = np.empty((nl, nx))
    chx = np.empty((nl, nx))
    cok = np.empty((nl, nx), np.bool_)
    cn = np.empty((nl, nx), np.int64)
    cn2 = np.empty((nl, nx), np.int64)
    rj = np.empty((nl, ny), np.int64)
    rv = np.empty((nl, ny))
    rhy = np.empty((nl, ny))
    rok = np.empty((nl, ny), np.bool_)
    rn = np.empty((nl, ny), np.int64)
    rn2 = np.empty((nl, ny), np.int64)
    s2 = sigma**2
    cx2 = cdx**2
    cy2 = cdy**2
    for a in range(na):
        for k in range(nl):
            _axis_tables(bx, x_lut, inv_w[0], capped[0], lx, lx_lut, l_inv_w[0], l_capped[0], xc, off[k, 0],
                         ddx[a, k], ci[k], cu[k], chx[k], cok[k], cn[k], cn2[k], masked)
            _axis_tables(by, y_lut, inv_w[1], capped[1], ly, ly_lut, l_inv_w[1], l_capped[1], yc, off[k, 1],
                         ddy[a, k], rj[k], rv[k], rhy[k], rok[k], rn[k], rn2[k], masked)
        for n in range(jj.shape[0]):
            k = kk[n]
            i = ii[n]
            j = jj[n]
            inside = cok[k, i] and rok[k, j]
            if inside and masked:
                i1 = cn[k, i]
                i2 = cn2[k, i]
                j1 = rn[k, j]
                j2 = rn2[k, j]
                inside = cell_valid[j1, i1] or cell_valid[j1, i2] or cell_valid[j2, i1] or cell_valid[j2, i2]
            if not inside:
                h[a, n] = np.nan
                sig[a, n] = np.nan
                continue
            c = ci[k, i]
            r = rj[k, j]
            u = cu[k, i]
            v = rv[k, j]
            val, gx, gy, _, _, _ = cell_derivatives(coef, c, r, u, v, chx[k, i], rhy[k, j])
            if heading:  # cth, sth (A, L): cos and sin of the layer's heading after the arc, by numpy
                val = _with_heading(val, cell_value(ca, c, r, u, v), cth[a, k], cell_value(cb, c, r, u, v), sth[a, k])
            h[a, n] = val
            if want_sig:
                sig[a, n] = _width(s2, gx, gy, cx2, cy2)


# per map object (by id, checked through a weak reference: the cache never keeps a map alive)
_MapArrays = tuple[BicubicTable, CellLookup, "tuple[BicubicTable, BicubicTable] | None", bool]
_MAP_ARRAYS: dict[int, tuple[weakref.ref[MagneticMap], _MapArrays]] = {}


def map_arrays(m: MagneticMap) -> _MapArrays:
    """Return the compiled kernels' view of a map, computed once per map object.

    Parameters
    ----------
    m : MagneticMap
        The map (read-only use).

    Returns
    -------
    tuple
        ``(table, cell_lookup, heading_tables, same_knots)``: the anomaly's
        :class:`~magopt.maps._bicubic.BicubicTable`, the inside test's arrays, the heading
        tables (or ``None``) and whether they share the anomaly table's knots.
    """
    hit = _MAP_ARRAYS.get(id(m))
    if hit is not None and hit[0]() is m:
        return hit[1]
    tab = m.table
    heads = m.heading_tables
    same = heads is not None and all(np.array_equal(t.bx, tab.bx) and np.array_equal(t.by, tab.by) for t in heads)
    out: _MapArrays = (tab, m.cell_lookup, heads, bool(same))
    if len(_MAP_ARRAYS) > 16:
        _MAP_ARRAYS.clear()
    _MAP_ARRAYS[id(m)] = (weakref.ref(m), out)
    return out


def read_grid(
    m: MagneticMap,
    xc: NDArray[np.float64],
    yc: NDArray[np.float64],
    offsets: NDArray[np.float64],
    headings: NDArray[np.float64],
    ddx: NDArray[np.float64],
    ddy: NDArray[np.float64],
    units: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]],
    *,
    turn: NDArray[np.float64] | None = None,
    sigma: float = 1.0,
    cell: tuple[float, float] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """:func:`read_units` for the cells of a grid belief, by axis: each cell column and row is located once.

    Unit ``n`` is the cell ``(j, i) = (units[0][n], units[1][n])`` of layer ``k = units[2][n]``,
    read after arc ``a`` at ``((xc[i] + offsets[k, 0]) + ddx[a, k], (yc[j] + offsets[k, 1]) + ddy[a, k])``
    (the same operations as :func:`read_units` on ``pos0 = (xc[i] + offsets[k, 0], ...)`` and
    ``dx = ddx[:, k]``, so the same numbers); a layer's moved cell centres form a
    tensor grid, so the knot cells, local coordinates and inside tests are per column and per row.

    Parameters
    ----------
    m : MagneticMap
        The map.
    xc, yc : ndarray, shape (nx,), (ny,)
        Cell centres of the belief's window, metres.
    offsets : ndarray, shape (L, 2)
        Offset of each layer, metres.
    headings : ndarray, shape (L,)
        Heading of each layer, rad.
    ddx, ddy : ndarray, shape (A, L)
        Displacement of each layer along each arc, metres.
    units : (ndarray, ndarray, ndarray) of int64, each shape (N,)
        Row ``j``, column ``i`` and layer ``k`` of each unit.
    turn : ndarray, shape (A,), optional
        Heading change of each arc, rad: read the map's heading model at
        ``headings[k] + turn[a]`` (ignored when the map has none).
    sigma : float
        Reading noise, nT.
    cell : (float, float), optional
        Cell sides for the widths, metres (as in :func:`read_units`); ``None``: no widths.

    Returns
    -------
    h : ndarray, shape (A, N)
        Readings, nT (NaN outside the map).
    sig : ndarray, shape (A, N) or None
        The widths, nT, or ``None`` without ``cell``.
    """
    jj, ii, kk = units
    tab, look, heads, same = map_arrays(m)
    use_heads = turn is not None and heads is not None
    if use_heads and not same:  # the heading tables on other knots (a smoothing fit): read each unit on its own
        pos0 = np.column_stack([xc[ii] + offsets[kk, 0], yc[jj] + offsets[kk, 1]])
        return read_units(m, pos0, ddx[:, kk], ddy[:, kk], head0=headings[kk], turn=turn, sigma=sigma, cell=cell)
    na = ddx.shape[0]
    h = np.empty((na, jj.shape[0]))
    sig = np.empty((na, jj.shape[0]))
    want = cell is not None
    cdx, cdy = (float(cell[0]), float(cell[1])) if cell is not None else (0.0, 0.0)
    ca, cb = (heads[0].coef, heads[1].coef) if (use_heads and heads is not None) else (tab.coef, tab.coef)
    if use_heads and turn is not None:
        th = np.asarray(headings, dtype=np.float64)[None, :] + np.asarray(turn, dtype=np.float64)[:, None]
        cth, sth = np.cos(th), np.sin(th)
    else:
        cth = sth = np.zeros((na, offsets.shape[0]))
    cast(Any, _grid_read)(*tab.arrays, ca, cb, use_heads, *look.arrays,
               np.ascontiguousarray(xc, dtype=np.float64), np.ascontiguousarray(yc, dtype=np.float64),
               np.ascontiguousarray(offsets, dtype=np.float64), cth, sth,
               np.ascontiguousarray(ddx, dtype=np.float64), np.ascontiguousarray(ddy, dtype=np.float64),
               jj, ii, kk, float(sigma), cdx, cdy, want, h, sig)
    return h, (sig if want else None)


@numba.njit(cache=True, nogil=True)
def entropy_sums(e: _F, sacc: _F) -> tuple[_F, _F]:  # pragma: no cover - compiled
    """Per action, the evidence total and ``sacc - sum_t e_t log e_t`` over the nodes with ``e_t > 0``.

    Parameters
    ----------
    e : ndarray, shape (A, nz)
        Evidence per node (the quadrature's accumulator).
    sacc : ndarray, shape (A,)
        ``sum_t sum_l S_lt log S_lt`` per action.

    Returns
    -------
    tot, acc : ndarray, shape (A,)
        ``sum_t e_t`` and ``sacc - sum_t e_t log e_t``.
    """
    na, nz = e.shape
    tot = np.zeros(na)
    acc = np.zeros(na)
    for a in range(na):
        ta = 0.0
        sa = 0.0
        for t in range(nz):
            et = e[a, t]
            ta += et
            if et > 0.0:
                sa += et * math.log(et)
        tot[a] = ta
        acc[a] = sacc[a] - sa
    return tot, acc


_RF1, _RI1 = _aot.array("float64", 1, readonly=True), _aot.array("int64", 1, readonly=True)
_F1, _F2, _I1 = _aot.array("float64", 1), _aot.array("float64", 2), _aot.array("int64", 1)
_aot.export(_grid_read, "eer_grid_read", (
    *_bicubic.AOT_TABLE, _aot.array("float64", 4, readonly=True), _aot.array("float64", 4, readonly=True),
    numba.boolean, _RF1, _RF1, _RI1, _RI1, _RF1, _RI1, _aot.array("bool", 2, readonly=True), numba.boolean,
    _F1, _F1, _F2, _F2, _F2, _F2, _F2, _I1, _I1, _I1, numba.float64, numba.float64, numba.float64, numba.boolean,
    _F2, _F2,
))
