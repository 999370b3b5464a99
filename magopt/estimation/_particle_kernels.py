"""Compiled kernels of the particle filter: the noisy unicycle step and the Gaussian map likelihood.

The likelihood has two options, both decided once per filter: a particle in a
masked cell (within the grid's bounds) gets a given log-likelihood ``floor_ll``
(the field prior of :class:`magopt.estimation.likelihood.FieldPrior`, or
``-inf`` for "impossible"), and the map's per-node standard error
(:attr:`magopt.maps.grid.MagneticMap.std`, interpolated bilinearly on the node
grid as :meth:`~magopt.maps.grid.MagneticMap.value_std` does) can be added to
the sensor variance. One compiled loop serves every option set (the switches
are loop invariants; one compile per run instead of one per variant).

Both run once per particle per step, so they are numba loops; the predict step
also keeps the cosines and sines of the new headings for the heading model and
the next step (two scalar trig calls per particle per step), and the filter
ends an update in one compiled pass
(:func:`magopt.estimation.resample.resample_step_kernel`: normalise, resample,
the belief's moments). They hold no map
rule of their own: the inside-the-map test is :func:`magopt.maps._bicubic.in_valid_cell`
(:meth:`~magopt.maps.grid.MagneticMap.contains` for one point) and the field is
the map's bicubic table, located with :func:`magopt.maps._bicubic.locate` and
evaluated with :func:`~magopt.maps._bicubic.cell_value`. Private to
:mod:`magopt.estimation.particle_filter`.

Arguments are flat (arrays and scalars, no tuples) and the map's part of them is
collected once per filter (:meth:`KernelData.predict_args`,
:meth:`KernelData.weigh_args`): numba's dispatch of a tuple of arrays costs about
twice that of the same arrays passed one by one (measured: the weigh kernel's
dispatch 3.4-5.8 us with 29 arrays in 5 tuples, ~2 us flat), and the step runs
thousands of times per mission.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numpy.typing import NDArray

from magopt import _aot
from magopt.maps._bicubic import cell_value, in_valid_cell, value_point
from magopt.maps._cells import locate, locate_lut, locate_search

if TYPE_CHECKING:
    from magopt.maps.grid import MagneticMap

__all__ = ["KernelData", "heading_trig", "move_weigh_kernel", "predict_kernel"]

# no per-particle heading values: the heading tables share the anomaly table's cells
_NO_HEADS = np.zeros((0, 2))


def heading_trig(parts: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[cos, sin]`` of the particle headings.

    Parameters
    ----------
    parts : ndarray, shape (N, 3)
        Particles ``[x, y, theta]``.

    Returns
    -------
    ndarray, shape (N, 2)
        C-contiguous.
    """
    th = parts[:, 2]
    return np.ascontiguousarray(np.column_stack([np.cos(th), np.sin(th)]))


@dataclass(frozen=True)
class KernelData:
    """A map's arrays as the kernels take them.

    Parameters
    ----------
    cells : tuple
        :attr:`magopt.maps._bicubic.CellLookup.arrays` of the map (node cells and their mask).
    tables : tuple of tuple
        :attr:`magopt.maps._bicubic.BicubicTable.arrays` of the anomaly table,
        then (with the heading model) of its cosine and sine tables.
    shared_knots : bool
        Whether every table has the anomaly table's break points (then a cell
        located once serves all three).
    """

    cells: tuple[Any, ...]
    tables: tuple[tuple[Any, ...], ...]
    shared_knots: bool
    fgeo: NDArray[np.float64] = field(init=False, repr=False)
    igeo: NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # the node grid's and the anomaly table's axes and lookup tables packed in two read-only arrays
        # (unpacked by _unpack in the kernels: views of the same numba types as the unpacked arrays)
        xg, yg, xl, yl, iw, cp, _cv, _masked = self.cells
        bx, by, bxl, byl, biw, bcp, _coef = self.tables[0]
        sizes = [a.size for a in (xg, yg, bx, by, xl, yl, bxl, byl)]
        fgeo = np.concatenate([iw, biw, xg, yg, bx, by]).astype(np.float64)
        igeo = np.concatenate([np.array(sizes), cp, bcp, xl, yl, bxl, byl]).astype(np.int64)
        for name, arr in (("fgeo", fgeo), ("igeo", igeo)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def of(cls, m: MagneticMap, use_heading: bool) -> KernelData:
        """Collect the arrays of a map.

        Parameters
        ----------
        m : MagneticMap
            The map.
        use_heading : bool
            Include the heading-model tables (the map must have them).

        Returns
        -------
        KernelData
            The kernels' view of ``m``.
        """
        heads = m.heading_tables if use_heading else None
        tables = (m.table,) if heads is None else (m.table, *heads)
        return cls(
            cells=m.cell_lookup.arrays,
            tables=tuple(t.arrays for t in tables),
            shared_knots=all(np.array_equal(t.bx, m.table.bx) and np.array_equal(t.by, m.table.by) for t in tables),
        )

    @property
    def heading(self) -> bool:
        """Whether the heading-model tables are included."""
        return len(self.tables) > 1

    @property
    def masked(self) -> bool:
        """Whether the map has masked cells."""
        return bool(self.cells[7])

    def predict_args(self, keep_masked: bool) -> tuple[Any, ...]:
        """Collect the map's arguments of :func:`predict_kernel` (after ``lw_out``).

        Parameters
        ----------
        keep_masked : bool
            Keep particles in masked cells (the filter's ``off_map="prior"``).

        Returns
        -------
        tuple
            ``(check_mask, fgeo, igeo, cell_valid)``.
        """
        return (bool(self.cells[7] and not keep_masked), self.fgeo, self.igeo, self.cells[6])

    def weigh_args(
        self, inv_sigma: float, log_norm: float, std: NDArray[np.float64], prior_var: float
    ) -> tuple[Any, ...]:
        """Collect the filter's constant arguments of :func:`move_weigh_kernel` (after ``heads``).

        Parameters
        ----------
        inv_sigma, log_norm : float
            ``1 / sigma`` (1/nT) and ``log(sigma sqrt(2 pi))``.
        std : ndarray, shape (ny, nx) or (0, 0)
            Per-node map standard error, nT; empty for none.
        prior_var : float
            Variance used where ``std`` is NaN (the field prior's), nT^2.

        Returns
        -------
        tuple
            ``(inv_sigma, log_norm, std, prior_var, masked, fgeo, igeo, cell_valid, coef, coef_cos, coef_sin)``;
            the anomaly's coefficients stand in for the heading ones without a heading model
            or when the heading tables have knots of their own (see :meth:`heading_values`).
        """
        coef = self.tables[0][6]
        heads = self.heading and self.shared_knots
        ccoef = self.tables[1][6] if heads else coef
        scoef = self.tables[2][6] if heads else coef
        return (float(inv_sigma), float(log_norm), std, float(prior_var), bool(self.cells[7]), self.fgeo, self.igeo,
                self.cells[6], coef, ccoef, scoef)  # fmt: skip

    def heading_values(self, parts: NDArray[np.float64]) -> NDArray[np.float64]:
        """Evaluate the heading-model coefficients at the particles, when the heading tables have knots of their own.

        Parameters
        ----------
        parts : ndarray, shape (N, 3)
            Particles, m and rad.

        Returns
        -------
        ndarray, shape (N, 2) or (0, 2)
            ``[h_cos, h_sin]`` at each particle (each table located in its own cells, as
            :func:`magopt.maps._bicubic.value_point`), or empty when the tables share the anomaly
            table's cells or there is no heading model (then :func:`move_weigh_kernel` evaluates them
            in the anomaly's cell, or not at all).
        """
        if not self.heading or self.shared_knots:
            return _NO_HEADS
        out = np.empty((parts.shape[0], 2))
        _heading_values_kernel(parts, out, *self.tables[1], *self.tables[2])
        return out


@numba.njit(cache=True, nogil=True)
def _heading_values_kernel(  # pragma: no cover - compiled
    p: NDArray[np.float64],
    out: NDArray[np.float64],
    cbx: NDArray[np.float64], cby: NDArray[np.float64], cxl: NDArray[np.int64], cyl: NDArray[np.int64],
    ciw: NDArray[np.float64], ccp: NDArray[np.int64], ccoef: NDArray[np.float64],
    sbx: NDArray[np.float64], sby: NDArray[np.float64], sxl: NDArray[np.int64], syl: NDArray[np.int64],
    siw: NDArray[np.float64], scp: NDArray[np.int64], scoef: NDArray[np.float64],
) -> None:
    # KernelData.heading_values: each heading table at the particles, in its own cells
    for k in range(p.shape[0]):
        out[k, 0] = value_point(cbx, cby, cxl, cyl, ciw, ccp, ccoef, p[k, 0], p[k, 1])
        out[k, 1] = value_point(sbx, sby, sxl, syl, siw, scp, scoef, p[k, 0], p[k, 1])


@numba.njit(cache=True, nogil=True, inline="always")
def _unpack(fgeo: NDArray[np.float64], igeo: NDArray[np.int64]) -> tuple[Any, ...]:  # pragma: no cover - compiled
    # KernelData's packs back to (x, y, x_lut, y_lut, inv_w, capped) of the node grid and
    # (bx, by, bx_lut, by_lut, b_inv_w, b_capped) of the anomaly table (views)
    nx, ny, nbx, nby, nxl, nyl, nbxl, nbyl = igeo[0], igeo[1], igeo[2], igeo[3], igeo[4], igeo[5], igeo[6], igeo[7]
    o = 4
    xg = fgeo[o:o + nx]
    o += nx
    yg = fgeo[o:o + ny]
    o += ny
    bx = fgeo[o:o + nbx]
    o += nbx
    by = fgeo[o:o + nby]
    o = 12
    xl = igeo[o:o + nxl]
    o += nxl
    yl = igeo[o:o + nyl]
    o += nyl
    bxl = igeo[o:o + nbxl]
    o += nbxl
    byl = igeo[o:o + nbyl]
    return xg, yg, xl, yl, fgeo[0:2], igeo[8:10], bx, by, bxl, byl, fgeo[2:4], igeo[10:12]


@numba.njit(cache=True, nogil=True, inline="always")
def _move(  # pragma: no cover - compiled
    p: NDArray[np.float64], c: float, s: float, noise: NDArray[np.float64], k: int,
    std_xy: float, std_th: float, om_dt: float, v_dt: float,
) -> tuple[float, float, float]:
    # one particle's noisy unicycle step (Unicycle.step), heading wrapped to [-pi, pi); c, s: cos and sin of its heading
    x = p[k, 0] + v_dt * c + noise[k, 0] * std_xy
    y = p[k, 1] + v_dt * s + noise[k, 1] * std_xy
    t = p[k, 2] + om_dt + noise[k, 2] * std_th
    if t < -np.pi or t >= np.pi:
        t = (t + np.pi) % (2.0 * np.pi) - np.pi
    return x, y, t


@numba.njit(cache=True, nogil=True)
def predict_kernel(  # pragma: no cover - compiled
    p: NDArray[np.float64],
    trig_in: NDArray[np.float64],
    noise: NDArray[np.float64],
    std_xy: float,
    std_th: float,
    om_dt: float,
    v_dt: float,
    lw_in: NDArray[np.float64],
    out: NDArray[np.float64],
    trig_out: NDArray[np.float64],
    lw_out: NDArray[np.float64],
    check_mask: bool,
    fgeo: NDArray[np.float64],
    igeo: NDArray[np.int64],
    cv: NDArray[np.bool_],
) -> int:
    """One noisy unicycle step of every particle; ``-inf`` log-weight for those outside the map.

    Outside means outside the grid's bounds, or (with ``check_mask``) in a masked cell.

    The step of :meth:`magopt.estimation.vehicle.Unicycle.step` with noise
    ``noise * [std_xy, std_xy, std_th]``, heading wrapped to ``[-pi, pi)``.

    Parameters
    ----------
    p : ndarray, shape (N, 3)
        Particles ``[x, y, theta]``, m and rad.
    trig_in : ndarray, shape (N, 2) or (0, 2)
        ``[cos, sin]`` of the headings of ``p`` (kept from the previous step), or empty to
        compute them here.
    noise : ndarray, shape (N, 3)
        Standard normal draws.
    std_xy, std_th : float
        Process noise per step, m and rad.
    om_dt, v_dt : float
        Heading change (rad) and distance (m) of the step.
    lw_in : ndarray, shape (N,)
        Log-weights before the step.
    out : ndarray, shape (N, 3)
        Output particles.
    trig_out : ndarray, shape (N, 2)
        Output ``[cos, sin]`` of the new headings (for the heading model and the next step).
    lw_out : ndarray, shape (N,)
        Output log-weights (``lw_in``, or ``-inf`` outside the map or already impossible).
    check_mask : bool
        Give particles in masked cells ``-inf`` too (a masked map with ``off_map="impossible"``;
        otherwise they are weighed by the field prior in the update).
    fgeo, igeo, cv
        :attr:`KernelData.fgeo`, :attr:`KernelData.igeo` and the valid-cell mask
        (:meth:`KernelData.predict_args`).

    Returns
    -------
    int
        Number of particles still possible.
    """
    xg, yg, xl, yl, iw, cp, _bx, _by, _bxl, _byl, _biw, _bcp = _unpack(fgeo, igeo)
    x_lo, x_hi, y_lo, y_hi = xg[0], xg[-1], yg[0], yg[-1]
    have_trig = trig_in.shape[0] > 0
    alive = 0
    for k in range(p.shape[0]):
        if have_trig:
            x, y, t = _move(p, trig_in[k, 0], trig_in[k, 1], noise, k, std_xy, std_th, om_dt, v_dt)
        else:
            x, y, t = _move(p, np.cos(p[k, 2]), np.sin(p[k, 2]), noise, k, std_xy, std_th, om_dt, v_dt)
        out[k, 0] = x
        out[k, 1] = y
        out[k, 2] = t
        trig_out[k, 0] = np.cos(t)
        trig_out[k, 1] = np.sin(t)
        # MagneticMap.contains: the bounds inline (the common early-out), the mask rule only on masked maps
        ok = lw_in[k] > -np.inf and x >= x_lo and x <= x_hi and y >= y_lo and y <= y_hi
        if ok and check_mask:
            ok = in_valid_cell(xg, yg, xl, yl, iw, cp, cv, check_mask, x, y)
        if ok:
            lw_out[k] = lw_in[k]
            alive += 1
        else:
            lw_out[k] = -np.inf
    return alive


@numba.njit(cache=True, nogil=True)
def move_weigh_kernel(  # pragma: no cover - compiled
    move: bool,
    p: NDArray[np.float64],
    trig_in: NDArray[np.float64],
    noise: NDArray[np.float64],
    std_xy: float,
    std_th: float,
    om_dt: float,
    v_dt: float,
    lw_in: NDArray[np.float64],
    out: NDArray[np.float64],
    trig_out: NDArray[np.float64],
    lw_pred: NDArray[np.float64],
    check_mask: bool,
    lw_out: NDArray[np.float64],
    z: float,
    floor_ll: float,
    mode: int,
    trig_fixed: NDArray[np.float64],
    heads: NDArray[np.float64],
    inv_sigma: float,
    log_norm: float,
    std: NDArray[np.float64],
    prior_var: float,
    masked: bool,
    fgeo: NDArray[np.float64],
    igeo: NDArray[np.int64],
    cv: NDArray[np.bool_],
    coef: NDArray[np.float64],
    ccoef: NDArray[np.float64],
    scoef: NDArray[np.float64],
) -> tuple[int, int, int]:
    """Prior log-weights plus the Gaussian log-likelihood of one reading at every particle, after a move or not.

    With ``move``, every particle first takes the step of :func:`predict_kernel` (the same
    numbers: ``out``, ``trig_out`` and the log-weights after the move ``lw_pred``), in the same
    loop, and is weighed with ``lw_pred`` as its prior (not renormalised when some particles left
    the map: the weights then differ from the two steps apart by a constant). Without ``move``,
    ``p`` are the particles and ``lw_in`` their log-weights; ``noise``, ``out``, ``trig_out``,
    ``lw_pred`` are not used.

    ``lw_out = lw_in - (z - h)^2 / (2 sigma^2) - log_norm`` with ``h`` the anomaly,
    plus the heading model ``hc cos + hs sin`` (mode 1: at each particle's heading,
    ``trig_in[k]`` or the moved heading; mode 2: at one heading, ``trig_fixed[0]``; mode 0:
    none). ``hc, hs`` are the heading tables ``ccoef, scoef`` in the anomaly's cell, or
    ``heads[k]`` when given (tables with knots of their own, :meth:`KernelData.heading_values`;
    not with ``move``). With a map standard-error grid ``std`` (not empty) the variance is
    ``sigma^2 + s(x)^2``, ``s`` the bilinear interpolation of ``std`` on the node grid
    (``prior_var`` where that is NaN). ``lw_in + floor_ll`` in masked cells within the grid's
    bounds; ``-inf`` outside the bounds, for impossible particles, and where the result is NaN.

    Parameters
    ----------
    move : bool
        Move the particles first.
    p, trig_in, noise, std_xy, std_th, om_dt, v_dt, lw_in, out, trig_out
        As for :func:`predict_kernel` (``trig_in``: ``[cos, sin]`` of the headings of ``p``,
        not empty when moving or in mode 1).
    lw_pred : ndarray, shape (N,)
        Output with ``move``: the log-weights after the move (:func:`predict_kernel`'s ``lw_out``).
    check_mask : bool
        As for :func:`predict_kernel`.
    lw_out : ndarray, shape (N,)
        Output log-weights.
    z : float
        The reading, nT.
    floor_ll : float
        Log-likelihood of the reading in a masked cell (``-inf``: impossible).
    mode : int
        0, 1 or 2 (see above).
    trig_fixed : ndarray, shape (1, 2)
        ``[cos, sin]`` of the one heading of mode 2.
    heads : ndarray, shape (N, 2) or (0, 2)
        Heading-model coefficients at the particles, or empty to evaluate ``ccoef, scoef``.
    inv_sigma, log_norm : float
        ``1 / sigma`` (1/nT) and ``log(sigma sqrt(2 pi))``.
    std : ndarray, shape (ny, nx) or (0, 0)
        Per-node map standard error, nT; empty for none.
    prior_var : float
        Variance used where ``std`` is NaN (the field prior's), nT^2.
    masked, fgeo, igeo, cv, coef, ccoef, scoef
        :meth:`KernelData.weigh_args`: whether the map has masked cells, the packed axes and
        lookup tables, the valid-cell mask, the anomaly's coefficients and the heading cosine
        and sine tables' on the anomaly's cells (``coef`` when unused).

    Returns
    -------
    alive : int
        Number of particles possible after the move (``N`` without ``move``).
    floored : int
        Number of possible particles weighed by ``floor_ll`` (in masked cells).
    possible : int
        Number of particles with a log-weight above ``-inf`` after the reading.
    """
    # one compiled loop for every option set (one compile per run; measured: 4 constant-switch
    # variants ran the weigh 9 % faster but cost 1-1.5 s more to compile on a cold start); the
    # switches are loop invariants, so their branches are predicted. Loop invariants as scalars
    # (loads from argument arrays may alias lw_out and stay in the loop).
    xg, yg, xl, yl, iw, cp, bx, by, bxl, byl, biw, bcp = _unpack(fgeo, igeo)
    cap_x, cap_y, iw_x, iw_y = bcp[0], bcp[1], biw[0], biw[1]
    lut_only = cap_x == 0 and cap_y == 0  # no binary-search branch
    use_std = std.shape[0] > 0
    own_heads = heads.shape[0] > 0
    x_lo, x_hi, y_lo, y_hi = xg[0], xg[-1], yg[0], yg[-1]
    tc_fixed, ts_fixed = trig_fixed[0, 0], trig_fixed[0, 1]
    sig2 = 1.0 / (inv_sigma * inv_sigma)
    half_log_2pi = 0.5 * np.log(2.0 * np.pi)
    alive = 0
    floored = 0
    possible = 0
    for k in range(p.shape[0]):
        prior = lw_in[k]
        if move:  # predict_kernel's step, written out again: as a shared inline helper the loop ran 2x slower
            x, y, t = _move(p, trig_in[k, 0], trig_in[k, 1], noise, k, std_xy, std_th, om_dt, v_dt)
            c = np.cos(t)
            s = np.sin(t)
            out[k, 0] = x
            out[k, 1] = y
            out[k, 2] = t
            trig_out[k, 0] = c
            trig_out[k, 1] = s
            ok = prior > -np.inf and x >= x_lo and x <= x_hi and y >= y_lo and y <= y_hi
            if ok and check_mask:
                ok = in_valid_cell(xg, yg, xl, yl, iw, cp, cv, check_mask, x, y)
            if not ok:
                lw_pred[k] = -np.inf
                lw_out[k] = -np.inf
                continue
            lw_pred[k] = prior
            alive += 1
        else:
            x = p[k, 0]
            y = p[k, 1]
            if not (prior > -np.inf and x >= x_lo and x <= x_hi and y >= y_lo and y <= y_hi):
                lw_out[k] = -np.inf
                continue
            alive += 1
            c = trig_in[k, 0] if mode == 1 else 0.0
            s = trig_in[k, 1] if mode == 1 else 0.0
        if masked and not in_valid_cell(xg, yg, xl, yl, iw, cp, cv, masked, x, y):
            val = prior + floor_ll
            floored += 1
        else:
            if lut_only:
                i = locate_lut(bx, bxl, iw_x, x)
                j = locate_lut(by, byl, iw_y, y)
            else:
                i = locate_search(bx, x) if cap_x else locate_lut(bx, bxl, iw_x, x)
                j = locate_search(by, y) if cap_y else locate_lut(by, byl, iw_y, y)
            u = (x - bx[i]) / (bx[i + 1] - bx[i])
            v = (y - by[j]) / (by[j + 1] - by[j])
            h = cell_value(coef, i, j, u, v)
            if mode > 0:
                tc = c if mode == 1 else tc_fixed
                ts = s if mode == 1 else ts_fixed
                if own_heads:
                    hc = heads[k, 0]
                    hs = heads[k, 1]
                else:
                    hc = cell_value(ccoef, i, j, u, v)
                    hs = cell_value(scoef, i, j, u, v)
                h += hc * tc + hs * ts
            if use_std:
                # bilinear interpolation of the node standard errors on the node grid (MagneticMap.value_std)
                a = locate(xg, xl, iw[0], cp[0], x)
                b = locate(yg, yl, iw[1], cp[1], y)
                su = (x - xg[a]) / (xg[a + 1] - xg[a])
                sv = (y - yg[b]) / (yg[b + 1] - yg[b])
                sd = (1.0 - sv) * ((1.0 - su) * std[b, a] + su * std[b, a + 1]) + sv * (
                    (1.0 - su) * std[b + 1, a] + su * std[b + 1, a + 1]
                )
                var = sig2 + (sd * sd if sd == sd else prior_var)
                val = prior - 0.5 * (z - h) * (z - h) / var - 0.5 * np.log(var) - half_log_2pi
            else:
                r = (z - h) * inv_sigma
                val = prior - 0.5 * r * r - log_norm
            if not val > -np.inf:
                val = -np.inf  # NaN (or overflow) -> impossible
        lw_out[k] = val
        possible += val > -np.inf
    return alive, floored, possible


_F1, _F2 = _aot.array("float64", 1), _aot.array("float64", 2)
_aot.export(move_weigh_kernel, "move_weigh_kernel", (
    numba.boolean, _F2, _F2, _F2, numba.float64, numba.float64, numba.float64, numba.float64, _F1, _F2, _F2, _F1,
    numba.boolean, _F1, numba.float64, numba.float64, numba.int64, _F2, _F2, numba.float64, numba.float64, _F2,
    numba.float64, numba.boolean, _aot.array("float64", 1, readonly=True), _aot.array("int64", 1, readonly=True),
    _aot.array("bool", 2, readonly=True), _aot.array("float64", 4, readonly=True),
    _aot.array("float64", 4, readonly=True), _aot.array("float64", 4, readonly=True),
))
_aot.export(predict_kernel, "predict_kernel", (  # the steps without a reading (a magnetometer rate below 1 per step)
    _F2, _F2, _F2, numba.float64, numba.float64, numba.float64, numba.float64, _F1, _F2, _F2, _F1, numba.boolean,
    _aot.array("float64", 1, readonly=True), _aot.array("int64", 1, readonly=True),
    _aot.array("bool", 2, readonly=True),
))
