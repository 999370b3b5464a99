"""The EER quadrature: expected posterior entropy after one scalar reading, by a compiled kernel.

The predictive density of the reading is a Gaussian mixture over the
predicted cells (particles); every action's posteriors share one uniform
grid of ``z`` nodes and the expectation is the trapezoid rule on it (see
:mod:`magopt.guidance.planners.eer`, "Quadrature over the predicted reading").

Examples
--------
>>> import numpy as np
>>> bool(np.isclose(expected_posterior_entropy(np.zeros(2), [0.5, 0.5], 100.0, 1.0)[0], np.log(2.0)))
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _aot
from magopt import _validate as v
from magopt.errors import InvalidInputError
from magopt.guidance.planners.eer._kernels import entropy_sums

__all__ = ["RCUT", "ZGrid", "expected_posterior_entropy", "hist_entropy", "label_starts", "quadrature", "strata"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]

#: Likelihood cut, in sigmas.
RCUT = 6.0
_MAX_Z = 200_000  # most z nodes of one quadrature grid


@numba.njit(cache=True, nogil=True)
def _unit_args(  # pragma: no cover - compiled
    h: _F, q: _F, sig: _F, dz_min: float, rcut: float, max_z: int
) -> tuple[float, float, int, _I, _I, _F, _F, int]:
    """First pass of :func:`_zsums`: the node grid, then each unit's node range and exponential arguments.

    The grid (:func:`_zrange`): from the smallest finite reading less ``rcut`` times the widest
    width to the largest plus as much, spacing ``max(dz_min, extent / max_z)``; ``nz = 0`` when
    no live unit has a finite reading. For unit ``i`` of action ``a`` (live, inside, with a node in
    range): ``t0s, t1s`` its first and last node (``t1s < t0s`` marks a unit to skip), ``xs[0] =
    -r^2 / 2`` (``r`` the standardised distance of node ``t0``), ``xs[1] = -r d - d^2 / 2``, ``xs[2]
    = -d^2`` (``d = dz / sig``) and ``qs = q / sig``; ``cap`` the units' nodes in all. The
    exponentials and the log are then taken in one vectorised call each.

    Returns ``(z0, dz, nz, t0s, t1s, xs, qs, cap)``.
    """
    na, n = h.shape
    lo, hi, smax = _zrange(h, q, sig)
    t0s = np.empty((na, n), dtype=np.int64)
    t1s = np.empty((na, n), dtype=np.int64)
    xs = np.empty((3, na, n))
    qs = np.empty((na, n))
    if not smax > 0:
        return 0.0, 1.0, 0, t0s, t1s, xs, qs, 0
    pad = rcut * smax
    lo -= pad
    hi += pad
    dz = max(dz_min, (hi - lo) / max_z)
    nz = math.floor((hi - lo) / dz) + 2
    z0 = lo
    cap = 0
    for a in range(na):
        for i in range(n):
            qi = q[i]
            hv = h[a, i]
            si = sig[a, i]
            t0s[a, i] = 0
            t1s[a, i] = -1
            xs[0, a, i] = 0.0
            xs[1, a, i] = 0.0
            xs[2, a, i] = 0.0
            qs[a, i] = 1.0
            if qi <= 0.0 or not (hv == hv) or not (si > 0.0):
                continue
            inv = 1.0 / si
            wd = rcut * si
            t0 = max(math.ceil((hv - wd - z0) / dz), 0)
            t1 = min(math.floor((hv + wd - z0) / dz), nz - 1)
            if t1 < t0:
                continue
            d = dz * inv
            r = (z0 + t0 * dz - hv) * inv
            t0s[a, i] = t0
            t1s[a, i] = t1
            xs[0, a, i] = -0.5 * r * r
            xs[1, a, i] = -r * d - 0.5 * d * d
            xs[2, a, i] = -d * d
            qs[a, i] = qi * inv
            cap += t1 - t0 + 1
    return z0, dz, nz, t0s, t1s, xs, qs, cap


@numba.njit(cache=True, nogil=True, fastmath={"contract"})
def _zsums_pass(  # pragma: no cover - compiled
    h: _F, starts: _I, nz: int, cap: int, t0s: _I, t1s: _I, ex: _F, xs: _F, qs: _F, lq: _F,
) -> tuple[_F, _F, _F, _I]:
    """Second pass of :func:`_zsums`: advance each unit's Gaussian along its nodes and accumulate.

    ``e[a, t] += S_lt`` per node; ``sacc[a] += sum_t S_lt log S_lt`` (only its sum over the nodes
    enters the entropy, so it stays in a register). For a one-unit label ``log S_t`` follows
    its own exact recurrence ``L_{t+1} = L_t + l_t``, ``l_{t+1} = l_t - d^2`` (``l_t = log c_t``);
    even and odd nodes run as two interleaved chains. A pooled label's node values ``S_lt > 0``
    are written to ``pv`` (action ``a``'s up to ``pend[a]``; at most ``cap`` in all) for one
    vectorised ``S log S``. Returns ``(e, sacc, pv, pend)``.
    """
    na = h.shape[0]
    nl = starts.size - 1
    e = np.zeros((na, nz))
    sacc = np.zeros(na)
    pooled = nl < h.shape[1]
    buf = np.zeros(nz if pooled else 0)
    pv = np.empty(cap if pooled else 0)
    pend = np.zeros(na, dtype=np.int64)
    np_ = 0
    for a in range(na):
        acc = 0.0
        for lab in range(nl):
            i0 = starts[lab]
            i1 = starts[lab + 1]
            single = i1 - i0 == 1
            lo = e.shape[1]
            hi_t = -1
            for i in range(i0, i1):
                t0 = t0s[a, i]
                t1 = t1s[a, i]
                if t1 < t0:
                    continue
                g = qs[a, i] * ex[0, a, i]
                c = ex[1, a, i]
                dec = ex[2, a, i]
                if single:
                    lc = xs[1, a, i]  # log c
                    d2 = xs[2, a, i]  # -d^2
                    lg = lq[a, i] + xs[0, a, i]  # log g
                    # even and odd chains: g_{t+2} = g_t C_t, C_{t+2} = C_t dec^4, and their logs
                    g1 = g * c
                    lg1 = lg + lc
                    c0 = c * c * dec
                    c1 = c0 * dec * dec
                    l0 = 2.0 * lc + d2
                    l1 = l0 + 2.0 * d2
                    d4 = dec * dec * dec * dec
                    dl = 4.0 * d2
                    t = t0
                    while t < t1:
                        e[a, t] += g
                        e[a, t + 1] += g1
                        acc += g * lg + g1 * lg1
                        g *= c0
                        c0 *= d4
                        lg += l0
                        l0 += dl
                        g1 *= c1
                        c1 *= d4
                        lg1 += l1
                        l1 += dl
                        t += 2
                    if t == t1:
                        e[a, t] += g
                        acc += g * lg
                else:
                    lo = min(lo, t0)
                    hi_t = max(hi_t, t1)
                    g1 = g * c
                    c0 = c * c * dec
                    c1 = c0 * dec * dec
                    d4 = dec * dec * dec * dec
                    t = t0
                    while t < t1:
                        buf[t] += g
                        buf[t + 1] += g1
                        g *= c0
                        c0 *= d4
                        g1 *= c1
                        c1 *= d4
                        t += 2
                    if t == t1:
                        buf[t] += g
            if not single:
                for t in range(lo, hi_t + 1):
                    sv = buf[t]
                    if sv > 0.0:
                        e[a, t] += sv
                        pv[np_] = sv
                        np_ += 1
                    buf[t] = 0.0
        sacc[a] += acc
        pend[a] = np_
    return e, sacc, pv, pend


def _zsums(
    h: NDArray[np.float64],
    q: NDArray[np.float64],
    sig: NDArray[np.float64],
    starts: NDArray[np.int64],
    dz_min: float,
    rcut: float,
) -> tuple[float, float, NDArray[np.float64], NDArray[np.float64]] | None:
    """Return the node grid, the evidence ``e_t = sum_l S_lt`` per node and ``sacc = sum_t sum_l S_lt log S_lt``.

    ``S_lt = sum_{i in label l} (q_i / sig_i) exp(-(z_t - h_i)^2 / (2 sig_i^2))``; units sorted by
    label with boundaries ``starts``; ``h`` and ``sig`` of shape (A, N), each unit's Gaussian cut
    at ``rcut`` sigmas, nodes spaced ``dz_min`` (or wider, at most ``_MAX_Z`` of them). Along the
    uniform z nodes the Gaussian is advanced by the exact recurrence ``g_{k+1} = g_k c_k, c_{k+1}
    = c_k exp(-d^2)`` (``d = dz / sig``): two products per node instead of an ``exp``. The three
    exponentials and the log each unit still needs are taken by numpy's vectorised ``exp``/``log``
    between the two compiled passes: with about 24 nodes per unit they were a third of the time
    as scalar calls. Returns ``(z0, dz, e (A, nz), sacc (A,))``, or ``None`` when no live unit
    has a finite reading.
    """
    z0, dz, nz, t0s, t1s, xs, qs, cap = _unit_args(h, q, sig, dz_min, rcut, _MAX_Z)
    if nz == 0:
        return None
    na, n = h.shape
    ex = np.exp(xs)
    lq = np.log(qs)
    e, sacc, pv, pend = _zsums_pass(h, starts, nz, cap, t0s, t1s, ex, xs, qs, lq)
    if starts.size - 1 < n:  # pooled labels
        done = 0
        for a in range(na):
            v = pv[done:pend[a]]
            sacc[a] += float(np.sum(v * np.log(v)))  # not np.dot: BLAS threads stall on a busy machine
            done = int(pend[a])
    return z0, dz, e, sacc


@numba.njit(cache=True, nogil=True)
def _close(e: _F, sacc: _F, log_area: float) -> _F:  # pragma: no cover - compiled
    """Return the expected posterior entropy per action, ``log(area) - acc / tot`` (NaN where ``tot <= 0``)."""
    tot, acc = entropy_sums(e, sacc)
    eh = np.empty(tot.shape[0])
    for a in range(tot.shape[0]):
        eh[a] = log_area - acc[a] / tot[a] if tot[a] > 0.0 else math.nan
    return eh


@numba.njit(cache=True, nogil=True)
def _zrange(h: _F, q: _F, sg: _F) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Smallest and largest finite reading and the widest width over the live units (``q > 0``).

    Returns ``(lo, hi, smax)``; ``smax = -1`` when no live unit has a finite reading.
    """
    lo = math.inf
    hi = -math.inf
    smax = -1.0
    na, n = h.shape
    for a in range(na):
        for i in range(n):
            hv = h[a, i]
            if q[i] > 0.0 and math.isfinite(hv):
                lo = min(lo, hv)
                hi = max(hi, hv)
                smax = max(smax, sg[a, i])
    return lo, hi, smax


@dataclass(frozen=True)
class ZGrid:
    """The quadrature grid of the predicted reading and its result.

    Parameters
    ----------
    z0, dz : float
        First node and node spacing, nT.
    e : ndarray, shape (A, nz)
        Evidence (unnormalised predictive density) per action and node.
    eh : ndarray, shape (A,)
        Expected posterior entropy per action, nats (NaN: every unit outside the map).
    """

    z0: float
    dz: float
    e: NDArray[np.float64]  # (A, nz) evidence (unnormalised)
    eh: NDArray[np.float64]  # (A,) expected posterior entropy, nats

    def z(self) -> NDArray[np.float64]:
        """Return the nodes, nT, shape ``(nz,)``."""
        return self.z0 + self.dz * np.arange(self.e.shape[1], dtype=np.float64)


def quadrature(
    h: NDArray[np.float64],
    q: NDArray[np.float64],
    starts: NDArray[np.int64],
    sigma: float,
    area: float,
    z_step: float,
    sig: NDArray[np.float64] | None = None,
) -> ZGrid:
    """Compute the expected posterior entropy per action on a shared z grid (see the package notes).

    Parameters
    ----------
    h : ndarray, shape (A, N)
        Predicted noise-free reading per action and unit, nT (NaN outside the map).
    q : ndarray, shape (N,)
        Normalised prior mass of the units, sorted by histogram label.
    starts : ndarray of int64, shape (L + 1,)
        Label boundaries (:func:`label_starts`).
    sigma : float
        Reading noise, nT (> 0); sets the node spacing ``z_step * sigma``.
    area : float
        Histogram cell area, m^2.
    z_step : float
        Node spacing in units of ``sigma``.
    sig : ndarray, shape (A, N), optional
        Per-unit likelihood widths (>= sigma) of the cell-averaged likelihood, nT.

    Returns
    -------
    ZGrid
        The grid, the evidence and the expected posterior entropies.
    """
    na = h.shape[0]
    h = np.ascontiguousarray(h, dtype=np.float64)
    q = np.ascontiguousarray(q, dtype=np.float64)
    sg = np.full(h.shape, float(sigma)) if sig is None else np.ascontiguousarray(sig, dtype=np.float64)
    out = _zsums(h, q, sg, starts, z_step * sigma, RCUT)
    if out is None:
        return ZGrid(0.0, 1.0, np.zeros((na, 1)), np.full(na, math.nan))
    lo, dz, e, sacc = out
    return ZGrid(lo, dz, e, _close(e, sacc, math.log(area)))


def label_starts(labels: NDArray[np.int64]) -> NDArray[np.int64]:
    """Return the boundaries of runs of equal values in sorted ``labels``.

    Parameters
    ----------
    labels : ndarray of int64, shape (N,)
        Sorted labels.

    Returns
    -------
    ndarray of int64, shape (L + 1,)
        Start of each run, then ``N``.
    """
    if labels.size == 0:
        return np.zeros(1, dtype=np.int64)
    cut = np.flatnonzero(np.diff(labels)) + 1
    out: NDArray[np.int64] = np.concatenate([[0], cut, [labels.size]]).astype(np.int64)
    return out


def hist_entropy(mass: NDArray[np.float64], starts: NDArray[np.int64], area: float) -> float:
    """Return the histogram entropy of units pooled by label, nats.

    Parameters
    ----------
    mass : ndarray, shape (N,)
        Mass of each unit, sorted by label.
    starts : ndarray of int64, shape (L + 1,)
        Label boundaries (:func:`label_starts`).
    area : float
        Cell area, m^2.

    Returns
    -------
    float
        ``-sum p log(p / area)`` over the labels.
    """
    if mass.size == 0:
        return 0.0
    return float(_hist_entropy(np.ascontiguousarray(mass, dtype=np.float64), starts, math.log(area)))


@numba.njit(cache=True, nogil=True)
def _hist_entropy(mass: _F, starts: _I, log_area: float) -> float:  # pragma: no cover - compiled
    tot = 0.0
    for i in range(mass.shape[0]):
        tot += mass[i]
    acc = 0.0
    for lab in range(starts.shape[0] - 1):
        m = 0.0
        for i in range(starts[lab], starts[lab + 1]):
            m += mass[i]
        if m > 0.0:
            m /= tot
            acc -= m * (math.log(m) - log_area)
    return acc


def expected_posterior_entropy(
    h: ArrayLike,
    mass: ArrayLike,
    sigma: float,
    cell_area: float,
    labels: ArrayLike | None = None,
    z_step: float = 0.5,
) -> NDArray[np.float64]:
    """Compute the expected histogram entropy after one scalar reading, ``E_z[H(bel | z)]``, in nats.

    Parameters
    ----------
    h : array_like, shape (N,) or (A, N)
        Predicted noise-free reading of each unit (cell or particle), nT, for
        ``A`` candidate motions; NaN marks a unit outside the map (zero likelihood).
    mass : array_like, shape (N,)
        Prior probability of each unit (normalised here).
    sigma : float
        Reading noise standard deviation, nT (> 0).
    cell_area : float
        Area of a histogram cell, m^2.
    labels : array_like of int, shape (N,), optional
        Histogram cell of each unit (units sharing a label are pooled); default
        every unit its own cell.
    z_step : float
        Quadrature node spacing in units of ``sigma`` (> 0; see the module notes).

    Returns
    -------
    ndarray, shape (A,)
        Expected posterior entropy per motion (NaN when every unit is outside the map).

    Examples
    --------
    >>> import numpy as np
    >>> flat = expected_posterior_entropy(np.zeros(4), np.full(4, 0.25), 100.0, 1.0)
    >>> bool(np.isclose(flat[0], np.log(4.0)))
    True
    >>> steep = expected_posterior_entropy([0.0, 1e4, 2e4, 3e4], np.full(4, 0.25), 100.0, 1.0)
    >>> bool(abs(steep[0]) < 1e-6)
    True
    """
    hh = np.atleast_2d(np.asarray(h, dtype=float))
    q = np.asarray(mass, dtype=float).reshape(-1)
    if hh.shape[1] != q.size:
        raise InvalidInputError(f"h must have N = {q.size} columns like mass, got shape {hh.shape}")
    if not np.all(np.isfinite(q)) or np.any(q < 0) or not q.sum() > 0:
        raise InvalidInputError("mass must be finite, >= 0 and not all zero")
    sigma = v.positive("sigma (nT)", sigma)
    cell_area = v.positive("cell_area (m^2)", cell_area)
    z_step = v.finite("z_step (units of sigma)", z_step, low=0.0, strict=True, high=2.0)
    lab = np.arange(q.size) if labels is None else np.asarray(labels).reshape(-1).astype(np.int64)
    if lab.shape != q.shape:
        raise InvalidInputError(f"labels must have shape ({q.size},), got {lab.shape}")
    order = np.argsort(lab, kind="stable")
    q = q[order] / q.sum()
    return quadrature(hh[:, order], q, label_starts(lab[order]), float(sigma), float(cell_area), z_step).eh



def strata(zg: ZGrid, a: int, k: int) -> list[tuple[float, float]]:
    """Return ``k`` representative readings of action ``a`` and their weights.

    The readings are the conditional means of ``k`` equal-probability strata
    of the predicted-reading distribution (a stratified quadrature of ``E_z``).

    Parameters
    ----------
    zg : ZGrid
        The quadrature of the node.
    a : int
        Action index.
    k : int
        Number of strata.

    Returns
    -------
    list of (float, float)
        ``(z, weight)`` pairs, nT and probability (empty strata left out).
    """
    e = zg.e[a]
    tot = float(e.sum())
    if not tot > 0:
        return []
    z = zg.z()
    c = (np.cumsum(e) - 0.5 * e) / tot
    idx = np.minimum((c * k).astype(np.int64), k - 1)
    m = np.bincount(idx, weights=e, minlength=k)
    mz = np.bincount(idx, weights=e * z, minlength=k)
    return [(float(mz[i] / m[i]), float(m[i] / tot)) for i in range(k) if m[i] > 0]


_F1, _F2, _F3 = (_aot.array("float64", n) for n in (1, 2, 3))
_I1, _I2 = _aot.array("int64", 1), _aot.array("int64", 2)
_aot.export(_unit_args, "eer_unit_args", (_F2, _F1, _F2, numba.float64, numba.float64, numba.int64))
_aot.export(_zsums_pass, "eer_zsums_pass", (_F2, _I1, numba.int64, numba.int64, _I2, _I2, _F3, _F3, _F2, _F2))
_aot.export(_close, "eer_close", (_F2, _F1, numba.float64))
_aot.export(_hist_entropy, "eer_hist_entropy", (_F1, _I1, numba.float64))
