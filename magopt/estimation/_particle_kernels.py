"""Compiled kernels of the particle filter: the noisy unicycle step and the Gaussian map likelihood.

The likelihood has two options, both decided once per filter: a particle in a
masked cell (within the grid's bounds) gets a given log-likelihood ``floor_ll``
(the field prior of :class:`magopt.estimation.likelihood.FieldPrior`, or
``-inf`` for "impossible"), and the map's per-node standard error
(:attr:`magopt.maps.grid.MagneticMap.std`, interpolated bilinearly on the node
grid as :meth:`~magopt.maps.grid.MagneticMap.value_std` does) can be added to
the sensor variance. The loop is compiled once per combination of options so
the default (no map error) pays nothing for the other.

Both run once per particle per step, so they are numba loops. They hold no map
rule of their own: the inside-the-map test is :func:`magopt.maps._bicubic.in_valid_cell`
(:meth:`~magopt.maps.grid.MagneticMap.contains` for one point) and the field is
the map's bicubic table, located with :func:`magopt.maps._bicubic.locate` and
evaluated with :func:`~magopt.maps._bicubic.cell_value` /
:func:`~magopt.maps._bicubic.value_point`. Private to
:mod:`magopt.estimation.particle_filter`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from magopt.maps._bicubic import cell_value, in_valid_cell, value_point
from magopt.maps._cells import locate, locate_lut, locate_search
from magopt.maps.grid import MagneticMap

__all__ = ["KernelData", "predict_kernel", "weigh_kernel"]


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


@numba.njit(cache=True, nogil=True)
def predict_kernel(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    p, cth, sth, noise, std_xy, std_th, om_dt, v_dt, cells, lw_in, out, lw_out, keep_masked
):
    """One noisy unicycle step of every particle; ``-inf`` log-weight for those outside the map.

    Outside means outside the grid's bounds, or (unless ``keep_masked``) in a masked cell.

    The step of :meth:`magopt.estimation.vehicle.Unicycle.step` with noise
    ``noise * [std_xy, std_xy, std_th]``, heading wrapped to ``[-pi, pi)``.

    Parameters
    ----------
    p : ndarray, shape (N, 3)
        Particles ``[x, y, theta]``, m and rad.
    cth, sth : ndarray, shape (N,)
        Cosine and sine of the headings (numpy's SIMD trig beats scalar calls in the loop).
    noise : ndarray, shape (N, 3)
        Standard normal draws.
    std_xy, std_th : float
        Process noise per step, m and rad.
    om_dt, v_dt : float
        Heading change (rad) and distance (m) of the step.
    cells : tuple
        :attr:`KernelData.cells`.
    lw_in : ndarray, shape (N,)
        Log-weights before the step.
    out : ndarray, shape (N, 3)
        Output particles.
    lw_out : ndarray, shape (N,)
        Output log-weights (``lw_in``, or ``-inf`` outside the map or already impossible).
    keep_masked : bool
        Keep particles in masked cells (they are weighed by the field prior in the update).

    Returns
    -------
    int
        Number of particles still possible.
    """
    xg, yg, xl, yl, iw, cp, cv, masked = cells  # unpacked once: tuples inside the loop cost refcounting
    alive = 0
    two_pi = 2.0 * np.pi
    for k in range(p.shape[0]):
        x = p[k, 0] + v_dt * cth[k] + noise[k, 0] * std_xy
        y = p[k, 1] + v_dt * sth[k] + noise[k, 1] * std_xy
        t = p[k, 2] + om_dt + noise[k, 2] * std_th
        if t < -np.pi or t >= np.pi:
            t = (t + np.pi) % two_pi - np.pi
        out[k, 0] = x
        out[k, 1] = y
        out[k, 2] = t
        # MagneticMap.contains: the bounds inline (the common early-out), the mask rule only on masked maps
        # (a call taking many arrays costs more than the arithmetic, even when it returns at once)
        ok = lw_in[k] > -np.inf and x >= xg[0] and x <= xg[-1] and y >= yg[0] and y <= yg[-1]
        if ok and masked and not keep_masked:
            ok = in_valid_cell(xg, yg, xl, yl, iw, cp, cv, masked, x, y)
        if ok:
            lw_out[k] = lw_in[k]
            alive += 1
        else:
            lw_out[k] = -np.inf
    return alive


def weigh_kernel(  # type: ignore[no-untyped-def]
    p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth, lw_out, floor_ll, std,
    prior_var,
):
    """Prior log-weights plus the Gaussian log-likelihood of one reading at every particle.

    ``lw_out = lw_in - (z - h)^2 / (2 sigma^2) - log_norm`` with ``h`` the anomaly,
    plus the heading model ``hc cos + hs sin`` (mode 1: at each particle's
    heading, ``cth[k], sth[k]``; mode 2: at one heading, ``cth[0], sth[0]``;
    mode 0: none). With a map standard-error grid ``std`` (not empty) the
    variance is ``sigma^2 + s(x)^2``, ``s`` the bilinear interpolation of
    ``std`` on the node grid (``prior_var`` where that is NaN).
    ``lw_in + floor_ll`` in masked cells within the grid's bounds; ``-inf``
    outside the bounds, for impossible particles, and where the result is NaN.

    Parameters
    ----------
    p : ndarray, shape (N, 3)
        Particles, m and rad.
    lw_in : ndarray, shape (N,)
        Prior log-weights.
    z : float
        The reading, nT.
    inv_sigma, log_norm : float
        ``1 / sigma`` (1/nT) and ``log(sigma sqrt(2 pi))``.
    cells : tuple
        :attr:`KernelData.cells`.
    tab_a, tab_c, tab_s : tuple
        Table arrays of the anomaly and the heading cosine and sine (``tab_a``
        three times in mode 0).
    shared : bool
        :attr:`KernelData.shared_knots`.
    mode : int
        0, 1 or 2 (see above).
    cth, sth : ndarray
        Heading cosines and sines.
    lw_out : ndarray, shape (N,)
        Output log-weights.
    floor_ll : float
        Log-likelihood of the reading in a masked cell (``-inf``: impossible).
    std : ndarray, shape (ny, nx) or (0, 0)
        Per-node map standard error, nT; empty for none.
    prior_var : float
        Variance used where ``std`` is NaN (the field prior's), nT^2.

    Returns
    -------
    int
        Number of possible particles weighed by ``floor_ll`` (in masked cells).
    """
    # one compiled loop per option set, each compiled on first use only (a cold start pays for
    # the variant it runs): free of the binary-search branch when neither axis needs it (the
    # common case; the branch alone costs ~20 % of the step), and of the map error
    lut = bool(tab_a[5][0] == 0 and tab_a[5][1] == 0)
    kernel = _WEIGH[(lut, std.shape[0] > 0)]
    return kernel(p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth, lw_out,
                  floor_ll, std, prior_var)  # fmt: skip


# The four compiled weigh loops (the switches are constants in each; see weigh_kernel).
@numba.njit(cache=True, nogil=True)
def _weigh_lut(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth, lw_out, floor_ll, std,
    prior_var,
):
    return _weigh_loop(p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth,
                       lw_out, floor_ll, std, prior_var, True, False)  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _weigh_any(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth, lw_out, floor_ll, std,
    prior_var,
):
    return _weigh_loop(p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth,
                       lw_out, floor_ll, std, prior_var, False, False)  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _weigh_lut_std(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth, lw_out, floor_ll, std,
    prior_var,
):
    return _weigh_loop(p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth,
                       lw_out, floor_ll, std, prior_var, True, True)  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _weigh_any_std(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth, lw_out, floor_ll, std,
    prior_var,
):
    return _weigh_loop(p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth,
                       lw_out, floor_ll, std, prior_var, False, True)  # fmt: skip



@numba.njit(cache=True, nogil=True, inline="always")
def _weigh_loop(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, cth, sth, lw_out, floor_ll, std,
    prior_var, lut_only, use_std,
):
    xg, yg, xl, yl, iw, cp, cv, masked = cells
    abx, aby, axl, ayl, aiw, acp, acoef = tab_a
    cbx, cby, cxl, cyl, ciw, ccp, ccoef = tab_c
    sbx, sby, sxl, syl, siw, scp, scoef = tab_s
    # loop invariants as scalars (loads from argument arrays may alias lw_out and stay in the loop)
    cap_x, cap_y, iw_x, iw_y = acp[0], acp[1], aiw[0], aiw[1]
    sig2 = 1.0 / (inv_sigma * inv_sigma)
    half_log_2pi = 0.5 * np.log(2.0 * np.pi)
    floored = 0
    for k in range(p.shape[0]):
        px = p[k, 0]
        py = p[k, 1]
        if not lw_in[k] > -np.inf:
            lw_out[k] = -np.inf
            continue
        if not (px >= xg[0] and px <= xg[-1] and py >= yg[0] and py <= yg[-1]):
            lw_out[k] = -np.inf
            continue
        if masked and not in_valid_cell(xg, yg, xl, yl, iw, cp, cv, masked, px, py):
            lw_out[k] = lw_in[k] + floor_ll
            floored += 1
            continue
        if lut_only:
            i = locate_lut(abx, axl, iw_x, px)
            j = locate_lut(aby, ayl, iw_y, py)
        else:
            i = locate_search(abx, px) if cap_x else locate_lut(abx, axl, iw_x, px)
            j = locate_search(aby, py) if cap_y else locate_lut(aby, ayl, iw_y, py)
        u = (px - abx[i]) / (abx[i + 1] - abx[i])
        v = (py - aby[j]) / (aby[j + 1] - aby[j])
        h = cell_value(acoef, i, j, u, v)
        if mode > 0:
            q = k if mode == 1 else 0
            if shared:
                hc = cell_value(ccoef, i, j, u, v)
                hs = cell_value(scoef, i, j, u, v)
            else:
                hc = value_point(cbx, cby, cxl, cyl, ciw, ccp, ccoef, px, py)
                hs = value_point(sbx, sby, sxl, syl, siw, scp, scoef, px, py)
            h += hc * cth[q] + hs * sth[q]
        if use_std:
            # bilinear interpolation of the node standard errors on the node grid (MagneticMap.value_std)
            a = locate(xg, xl, iw[0], cp[0], px)
            b = locate(yg, yl, iw[1], cp[1], py)
            s = (px - xg[a]) / (xg[a + 1] - xg[a])
            t = (py - yg[b]) / (yg[b + 1] - yg[b])
            sd = (1.0 - t) * ((1.0 - s) * std[b, a] + s * std[b, a + 1]) + t * (
                (1.0 - s) * std[b + 1, a] + s * std[b + 1, a + 1]
            )
            var = sig2 + (sd * sd if sd == sd else prior_var)
            val = lw_in[k] - 0.5 * (z - h) * (z - h) / var - 0.5 * np.log(var) - half_log_2pi
        else:
            r = (z - h) * inv_sigma
            val = lw_in[k] - 0.5 * r * r - log_norm
        lw_out[k] = val if val > -np.inf else -np.inf  # NaN (or overflow) -> impossible
    return floored



#: The compiled weigh loops by (lookup tables on both axes, map standard error used).
_WEIGH = {
    (True, False): _weigh_lut, (False, False): _weigh_any, (True, True): _weigh_lut_std, (False, True): _weigh_any_std,
}
