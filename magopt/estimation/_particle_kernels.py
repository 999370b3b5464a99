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
the next step (two scalar trig calls per particle per step), and
:func:`finish_update` ends an update in one compiled pass
(:func:`magopt.estimation.resample.resample_step_kernel`: normalise, resample,
the belief's moments). They hold no map
rule of their own: the inside-the-map test is :func:`magopt.maps._bicubic.in_valid_cell`
(:meth:`~magopt.maps.grid.MagneticMap.contains` for one point) and the field is
the map's bicubic table, located with :func:`magopt.maps._bicubic.locate` and
evaluated with :func:`~magopt.maps._bicubic.cell_value`. Private to
:mod:`magopt.estimation.particle_filter`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from magopt.estimation.resample import resample_step_kernel
from magopt.maps._bicubic import cell_value, in_valid_cell
from magopt.maps._cells import locate, locate_lut, locate_search
from magopt.maps.grid import MagneticMap

__all__ = ["KernelData", "finish_update", "heading_trig", "predict_kernel", "weigh_kernel"]

Moments = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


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


def finish_update(
    parts: NDArray[np.float64], trig: NDArray[np.float64], lw: NDArray[np.float64], threshold: float,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], Moments, bool]:
    """Normalise, resample when the ESS is low, and the belief's moments (:func:`resample_step_kernel`).

    Parameters
    ----------
    parts : ndarray, shape (N, 3)
        Particles.
    trig : ndarray, shape (N, 2)
        ``[cos, sin]`` of their headings.
    lw : ndarray, shape (N,)
        Log-weights, at least one finite.
    threshold : float
        The filter's resampling threshold (fraction of ``N``).
    rng : numpy.random.Generator
        The filter's generator: one uniform draw, only when resampling (as before the fused kernel).

    Returns
    -------
    parts, log_weights, trig : ndarray
        The particles (resampled or not), normalised log-weights, heading ``[cos, sin]``.
    moments : tuple of ndarray
        Normalised weights ``(N,)``, mean pose ``(3,)``, covariance ``(3, 3)``.
    resampled : bool
        Whether the particles were resampled.
    """
    n = lw.shape[0]
    p_out = np.empty((n, 3))
    trig_out = np.empty((n, 2))
    lw_out = np.empty(n)
    w = np.empty(n)
    mom = np.empty(12)
    # the offset is drawn only when it is used (-1: not drawn; the kernel returns 2 when it is due)
    u = float(rng.random()) if threshold >= 1.0 else -1.0
    done = resample_step_kernel(parts, trig, lw, u, threshold, p_out, trig_out, lw_out, w, mom)
    if done == 2:
        done = resample_step_kernel(parts, trig, lw, float(rng.random()), threshold, p_out, trig_out, lw_out, w, mom)
    if done:
        parts, trig = p_out, trig_out
    return parts, lw_out, trig, (w, mom[:3], mom[3:].reshape(3, 3)), bool(done)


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
def predict_kernel(  # pragma: no cover - compiled
    p: NDArray[np.float64],
    trig_in: NDArray[np.float64],
    noise: NDArray[np.float64],
    std_xy: float,
    std_th: float,
    om_dt: float,
    v_dt: float,
    cells: tuple[Any, ...],
    lw_in: NDArray[np.float64],
    out: NDArray[np.float64],
    trig_out: NDArray[np.float64],
    lw_out: NDArray[np.float64],
    keep_masked: bool,
) -> int:
    """One noisy unicycle step of every particle; ``-inf`` log-weight for those outside the map.

    Outside means outside the grid's bounds, or (unless ``keep_masked``) in a masked cell.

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
    cells : tuple
        :attr:`KernelData.cells`.
    lw_in : ndarray, shape (N,)
        Log-weights before the step.
    out : ndarray, shape (N, 3)
        Output particles.
    trig_out : ndarray, shape (N, 2)
        Output ``[cos, sin]`` of the new headings (for the heading model and the next step).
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
    x_lo, x_hi, y_lo, y_hi = xg[0], xg[-1], yg[0], yg[-1]
    check_mask = masked and not keep_masked
    have_trig = trig_in.shape[0] > 0
    alive = 0
    two_pi = 2.0 * np.pi
    for k in range(p.shape[0]):
        if have_trig:
            c = trig_in[k, 0]
            s = trig_in[k, 1]
        else:
            c = np.cos(p[k, 2])
            s = np.sin(p[k, 2])
        x = p[k, 0] + v_dt * c + noise[k, 0] * std_xy
        y = p[k, 1] + v_dt * s + noise[k, 1] * std_xy
        t = p[k, 2] + om_dt + noise[k, 2] * std_th
        if t < -np.pi or t >= np.pi:
            t = (t + np.pi) % two_pi - np.pi
        out[k, 0] = x
        out[k, 1] = y
        out[k, 2] = t
        trig_out[k, 0] = np.cos(t)
        trig_out[k, 1] = np.sin(t)
        # MagneticMap.contains: the bounds inline (the common early-out), the mask rule only on masked maps
        ok = lw_in[k] > -np.inf and x >= x_lo and x <= x_hi and y >= y_lo and y <= y_hi
        if ok and check_mask:
            ok = in_valid_cell(xg, yg, xl, yl, iw, cp, cv, masked, x, y)
        if ok:
            lw_out[k] = lw_in[k]
            alive += 1
        else:
            lw_out[k] = -np.inf
    return alive


def weigh_kernel(
    p: NDArray[np.float64],
    lw_in: NDArray[np.float64],
    z: float,
    inv_sigma: float,
    log_norm: float,
    cells: tuple[Any, ...],
    tab_a: tuple[Any, ...],
    tab_c: tuple[Any, ...],
    tab_s: tuple[Any, ...],
    shared: bool,
    mode: int,
    trig: NDArray[np.float64],
    lw_out: NDArray[np.float64],
    floor_ll: float,
    std: NDArray[np.float64],
    prior_var: float,
) -> tuple[int, int]:
    """Prior log-weights plus the Gaussian log-likelihood of one reading at every particle.

    ``lw_out = lw_in - (z - h)^2 / (2 sigma^2) - log_norm`` with ``h`` the anomaly,
    plus the heading model ``hc cos + hs sin`` (mode 1: at each particle's
    heading, ``trig[k]``; mode 2: at one heading, ``trig[0]``; mode 0: none).
    With a map standard-error grid ``std`` (not empty) the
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
    trig : ndarray, shape (N, 2) or (1, 2)
        ``[cos, sin]`` of the particle headings (mode 1) or of the one heading (modes 0, 2).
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
    floored : int
        Number of possible particles weighed by ``floor_ll`` (in masked cells).
    possible : int
        Number of particles with a log-weight above ``-inf`` after the reading.
    """
    # one compiled loop for every option set (one compile per run; measured: 4 constant-switch
    # variants ran the weigh 9 % faster but cost 1-1.5 s more to compile on a cold start); the
    # switches are loop invariants, so their branches are predicted
    lut = bool(tab_a[5][0] == 0 and tab_a[5][1] == 0)
    floored, possible = _weigh_loop(p, lw_in, z, inv_sigma, log_norm, cells, tab_a, tab_c, tab_s, shared, mode, trig,
                                    lw_out, floor_ll, std, prior_var, lut, std.shape[0] > 0)  # fmt: skip
    return int(floored), int(possible)


@numba.njit(cache=True, nogil=True)
def _weigh_loop(  # pragma: no cover - compiled
    p: NDArray[np.float64],
    lw_in: NDArray[np.float64],
    z: float,
    inv_sigma: float,
    log_norm: float,
    cells: tuple[Any, ...],
    tab_a: tuple[Any, ...],
    tab_c: tuple[Any, ...],
    tab_s: tuple[Any, ...],
    shared: bool,
    mode: int,
    trig: NDArray[np.float64],
    lw_out: NDArray[np.float64],
    floor_ll: float,
    std: NDArray[np.float64],
    prior_var: float,
    lut_only: bool,
    use_std: bool,
) -> tuple[int, int]:
    # weigh_kernel's loop; lut_only: no binary-search branch; use_std: the map's standard error
    xg, yg, xl, yl, iw, cp, cv, masked = cells
    abx, aby, axl, ayl, aiw, acp, acoef = tab_a
    cbx, cby, cxl, cyl, ciw, ccp, ccoef = tab_c
    sbx, sby, sxl, syl, siw, scp, scoef = tab_s
    # loop invariants as scalars (loads from argument arrays may alias lw_out and stay in the loop)
    cap_x, cap_y, iw_x, iw_y = acp[0], acp[1], aiw[0], aiw[1]
    x_lo, x_hi, y_lo, y_hi = xg[0], xg[-1], yg[0], yg[-1]
    sig2 = 1.0 / (inv_sigma * inv_sigma)
    half_log_2pi = 0.5 * np.log(2.0 * np.pi)
    floored = 0
    possible = 0
    for k in range(p.shape[0]):
        px = p[k, 0]
        py = p[k, 1]
        if not lw_in[k] > -np.inf:
            lw_out[k] = -np.inf
            continue
        if not (px >= x_lo and px <= x_hi and py >= y_lo and py <= y_hi):
            lw_out[k] = -np.inf
            continue
        if masked and not in_valid_cell(xg, yg, xl, yl, iw, cp, cv, masked, px, py):
            lw_out[k] = lw_in[k] + floor_ll
            floored += 1
            possible += lw_out[k] > -np.inf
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
            else:  # the heading tables' own cells (locate and cell_value, as value_point; one compile less)
                ic = locate(cbx, cxl, ciw[0], ccp[0], px)
                jc = locate(cby, cyl, ciw[1], ccp[1], py)
                hc = cell_value(ccoef, ic, jc, (px - cbx[ic]) / (cbx[ic + 1] - cbx[ic]),
                                (py - cby[jc]) / (cby[jc + 1] - cby[jc]))
                i_s = locate(sbx, sxl, siw[0], scp[0], px)
                js = locate(sby, syl, siw[1], scp[1], py)
                hs = cell_value(scoef, i_s, js, (px - sbx[i_s]) / (sbx[i_s + 1] - sbx[i_s]),
                                (py - sby[js]) / (sby[js + 1] - sby[js]))
            h += hc * trig[q, 0] + hs * trig[q, 1]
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
        if val > -np.inf:
            lw_out[k] = val
            possible += 1
        else:
            lw_out[k] = -np.inf  # NaN (or overflow) -> impossible
    return floored, possible
