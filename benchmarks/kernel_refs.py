"""Compiled references for ``benchmarks/kernels.py``: the same work as magopt's kernels, written for speed.

Plain numba loops over the same data (the map's bicubic cell table, numpy's ``Generator`` for
the random draws), without magopt's features (argument checks, masks, recovery, events,
options): the floor a performance engineer would write by hand. Benchmark code only.

- :func:`ref_vgh`: value, gradient and Hessian at many points, one loop (the same lookup-table
  cell search and polynomial; FMA contraction allowed, as in magopt's kernel).
- :func:`ref_pf_step`: one bootstrap particle-filter step in one loop: propagate the noisy
  unicycle, bicubic lookup (with the heading model when given), Gaussian log-likelihood,
  normalise, systematic resampling (every step), mean pose and trace of the position
  covariance. The heading cosines and sines are carried with the particles (two scalar trig
  calls per particle per step).
- :func:`ref_pf_step_parallel`: the same with ``prange`` over the particles for the
  propagate / weigh and moment loops (resampling stays serial).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange
from numpy.typing import NDArray

__all__ = ["ref_pf_step", "ref_pf_step_parallel", "ref_vgh"]


@numba.njit(cache=True, nogil=True, inline="always", fastmath={"contract"})
def _poly(c: NDArray[np.float64], i: int, j: int, u: float, v: float) -> float:  # pragma: no cover
    q0 = ((c[i, j, 0, 3] * v + c[i, j, 0, 2]) * v + c[i, j, 0, 1]) * v + c[i, j, 0, 0]
    q1 = ((c[i, j, 1, 3] * v + c[i, j, 1, 2]) * v + c[i, j, 1, 1]) * v + c[i, j, 1, 0]
    q2 = ((c[i, j, 2, 3] * v + c[i, j, 2, 2]) * v + c[i, j, 2, 1]) * v + c[i, j, 2, 0]
    q3 = ((c[i, j, 3, 3] * v + c[i, j, 3, 2]) * v + c[i, j, 3, 1]) * v + c[i, j, 3, 0]
    return ((q3 * u + q2) * u + q1) * u + q0


@numba.njit(cache=True, nogil=True, inline="always")
def _cell(b: NDArray[np.float64], lut: NDArray[np.int64], iw: float, x: float) -> int:  # pragma: no cover
    last = b.shape[0] - 2
    i = lut[min(max(int((x - b[0]) * iw), 0), lut.shape[0] - 1)]
    i = max(i - (x < b[i]), 0)
    return min(i + (x >= b[i + 1]), last)


@numba.njit(cache=True, nogil=True, fastmath={"contract"})
def ref_vgh(  # pragma: no cover - compiled
    bx: NDArray[np.float64], by: NDArray[np.float64], xl: NDArray[np.int64], yl: NDArray[np.int64],
    iwx: float, iwy: float, c: NDArray[np.float64], px: NDArray[np.float64], py: NDArray[np.float64],
    val: NDArray[np.float64], grad: NDArray[np.float64], hess: NDArray[np.float64],
) -> None:
    """Value, gradient and Hessian of the cell table at points (inside the knots)."""
    for k in range(px.shape[0]):
        x = px[k]
        y = py[k]
        i = _cell(bx, xl, iwx, x)
        j = _cell(by, yl, iwy, y)
        ihx = 1.0 / (bx[i + 1] - bx[i])
        ihy = 1.0 / (by[j + 1] - by[j])
        u = (x - bx[i]) * ihx
        v = (y - by[j]) * ihy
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
        val[k] = ((q3 * u + q2) * u + q1) * u + q0
        grad[k, 0] = ((3.0 * q3 * u + 2.0 * q2) * u + q1) * ihx
        grad[k, 1] = (((r3 * u + r2) * u + r1) * u + r0) * ihy
        hxy = ((3.0 * r3 * u + 2.0 * r2) * u + r1) * ihx * ihy
        hess[k, 0, 0] = (6.0 * q3 * u + 2.0 * q2) * ihx * ihx
        hess[k, 0, 1] = hxy
        hess[k, 1, 0] = hxy
        hess[k, 1, 1] = (((s3 * u + s2) * u + s1) * u + s0) * ihy * ihy


@numba.njit(cache=True, nogil=True, fastmath={"contract"})
def ref_pf_step(  # pragma: no cover - compiled
    p: NDArray[np.float64], cs: NDArray[np.float64], noise: NDArray[np.float64], u: float,
    om_dt: float, v_dt: float, sxy: float, sth: float, z: float, inv_sig: float,
    bx: NDArray[np.float64], by: NDArray[np.float64], xl: NDArray[np.int64], yl: NDArray[np.int64],
    iwx: float, iwy: float, coef: NDArray[np.float64], ccoef: NDArray[np.float64], scoef: NDArray[np.float64],
    heading: bool, q: NDArray[np.float64], qcs: NDArray[np.float64], lw: NDArray[np.float64],
    out: NDArray[np.float64], out_cs: NDArray[np.float64], mean: NDArray[np.float64],
) -> float:
    """One PF step (see the module notes); returns the trace of the position covariance."""
    n = p.shape[0]
    x0, x1, y0, y1 = bx[0], bx[-1], by[0], by[-1]
    mx = -np.inf
    for k in range(n):
        x = p[k, 0] + v_dt * cs[k, 0] + sxy * noise[k, 0]
        y = p[k, 1] + v_dt * cs[k, 1] + sxy * noise[k, 1]
        t = p[k, 2] + om_dt + sth * noise[k, 2]
        if t < -math.pi or t >= math.pi:
            t = (t + math.pi) % (2.0 * math.pi) - math.pi
        c = math.cos(t)
        s = math.sin(t)
        q[k, 0] = x
        q[k, 1] = y
        q[k, 2] = t
        qcs[k, 0] = c
        qcs[k, 1] = s
        if x >= x0 and x <= x1 and y >= y0 and y <= y1:
            i = _cell(bx, xl, iwx, x)
            j = _cell(by, yl, iwy, y)
            uu = (x - bx[i]) / (bx[i + 1] - bx[i])
            vv = (y - by[j]) / (by[j + 1] - by[j])
            h = _poly(coef, i, j, uu, vv)
            if heading:
                h += _poly(ccoef, i, j, uu, vv) * c + _poly(scoef, i, j, uu, vv) * s
            r = (z - h) * inv_sig
            val = -0.5 * r * r
        else:
            val = -np.inf
        lw[k] = val
        mx = max(mx, val)
    tot = 0.0
    for k in range(n):
        e = math.exp(lw[k] - mx)
        lw[k] = e
        tot += e
    # systematic resampling: pointers (u + k) / n * tot on the cumulative weights
    j = 0
    cum = lw[0]
    step = tot / n
    for k in range(n):
        pos = (u + k) * step
        while cum <= pos and j < n - 1:
            j += 1
            cum += lw[j]
        out[k, 0] = q[j, 0]
        out[k, 1] = q[j, 1]
        out[k, 2] = q[j, 2]
        out_cs[k, 0] = qcs[j, 0]
        out_cs[k, 1] = qcs[j, 1]
    sx = sy = sc = ss = 0.0
    for k in range(n):
        sx += out[k, 0]
        sy += out[k, 1]
        sc += out_cs[k, 0]
        ss += out_cs[k, 1]
    mean[0] = sx / n
    mean[1] = sy / n
    mean[2] = math.atan2(ss, sc)
    vx = vy = 0.0
    for k in range(n):
        dx = out[k, 0] - mean[0]
        dy = out[k, 1] - mean[1]
        vx += dx * dx
        vy += dy * dy
    return (vx + vy) / n


@numba.njit(cache=True, nogil=True, parallel=True, fastmath={"contract"})
def ref_pf_step_parallel(  # pragma: no cover - compiled
    p: NDArray[np.float64], cs: NDArray[np.float64], noise: NDArray[np.float64], u: float,
    om_dt: float, v_dt: float, sxy: float, sth: float, z: float, inv_sig: float,
    bx: NDArray[np.float64], by: NDArray[np.float64], xl: NDArray[np.int64], yl: NDArray[np.int64],
    iwx: float, iwy: float, coef: NDArray[np.float64], ccoef: NDArray[np.float64], scoef: NDArray[np.float64],
    heading: bool, q: NDArray[np.float64], qcs: NDArray[np.float64], lw: NDArray[np.float64],
    out: NDArray[np.float64], out_cs: NDArray[np.float64], mean: NDArray[np.float64],
) -> float:
    """:func:`ref_pf_step` with ``prange`` loops (numba's threads on every core)."""
    n = p.shape[0]
    x0, x1, y0, y1 = bx[0], bx[-1], by[0], by[-1]
    for k in prange(n):
        x = p[k, 0] + v_dt * cs[k, 0] + sxy * noise[k, 0]
        y = p[k, 1] + v_dt * cs[k, 1] + sxy * noise[k, 1]
        t = p[k, 2] + om_dt + sth * noise[k, 2]
        if t < -math.pi or t >= math.pi:
            t = (t + math.pi) % (2.0 * math.pi) - math.pi
        c = math.cos(t)
        s = math.sin(t)
        q[k, 0] = x
        q[k, 1] = y
        q[k, 2] = t
        qcs[k, 0] = c
        qcs[k, 1] = s
        if x >= x0 and x <= x1 and y >= y0 and y <= y1:
            i = _cell(bx, xl, iwx, x)
            j = _cell(by, yl, iwy, y)
            uu = (x - bx[i]) / (bx[i + 1] - bx[i])
            vv = (y - by[j]) / (by[j + 1] - by[j])
            h = _poly(coef, i, j, uu, vv)
            if heading:
                h += _poly(ccoef, i, j, uu, vv) * c + _poly(scoef, i, j, uu, vv) * s
            r = (z - h) * inv_sig
            lw[k] = -0.5 * r * r
        else:
            lw[k] = -np.inf
    mx = -np.inf
    for k in prange(n):
        mx = max(mx, lw[k])
    tot = 0.0
    for k in prange(n):
        e = math.exp(lw[k] - mx)
        lw[k] = e
        tot += e
    j = 0
    cum = lw[0]
    step = tot / n
    for k in range(n):
        pos = (u + k) * step
        while cum <= pos and j < n - 1:
            j += 1
            cum += lw[j]
        out[k, 0] = q[j, 0]
        out[k, 1] = q[j, 1]
        out[k, 2] = q[j, 2]
        out_cs[k, 0] = qcs[j, 0]
        out_cs[k, 1] = qcs[j, 1]
    sx = sy = sc = ss = 0.0
    for k in prange(n):
        sx += out[k, 0]
        sy += out[k, 1]
        sc += out_cs[k, 0]
        ss += out_cs[k, 1]
    m0 = sx / n
    m1 = sy / n
    mean[0] = m0
    mean[1] = m1
    mean[2] = math.atan2(ss, sc)
    vv2 = 0.0
    for k in prange(n):
        dx = out[k, 0] - m0
        dy = out[k, 1] - m1
        vv2 += dx * dx + dy * dy
    return vv2 / n
