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

from magopt import _validate as v
from magopt.errors import InvalidInputError

__all__ = ["RCUT", "ZGrid", "expected_posterior_entropy", "hist_entropy", "label_starts", "quadrature", "strata"]

#: Likelihood cut, in sigmas.
RCUT = 6.0
_MAX_Z = 200_000  # most z nodes of one quadrature grid


@numba.njit(cache=True)
def _zsums(h, q, sig, starts, z0, dz, rcut, e, s, buf):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Accumulate, per z node, the evidence ``e_t = sum_l S_lt`` and ``s_t = sum_l S_lt log S_lt``.

    ``S_lt = sum_{i in label l} (q_i / sig_i) exp(-(z_t - h_i)^2 / (2 sig_i^2))``; units sorted by
    label with boundaries ``starts``; ``h`` and ``sig`` of shape (A, N), ``e``, ``s`` (A, nz).
    Along the uniform z nodes the Gaussian is advanced by the exact recurrence
    ``g_{k+1} = g_k c_k, c_{k+1} = c_k exp(-d^2)`` (``d = dz / sig``): two products per node
    instead of an ``exp``.
    """
    na = h.shape[0]
    nz = e.shape[1]
    nl = starts.size - 1
    for a in range(na):
        for lab in range(nl):
            i0 = starts[lab]
            i1 = starts[lab + 1]
            single = i1 - i0 == 1
            lo = nz
            hi_t = -1
            for i in range(i0, i1):
                qi = q[i]
                hi = h[a, i]
                si = sig[a, i]
                if qi <= 0.0 or not (hi == hi) or not (si > 0.0):
                    continue
                inv = 1.0 / si
                wd = rcut * si
                t0 = max(math.ceil((hi - wd - z0) / dz), 0)
                t1 = min(math.floor((hi + wd - z0) / dz), nz - 1)
                if t1 < t0:
                    continue
                d = dz * inv
                r = (z0 + t0 * dz - hi) * inv
                g = qi * inv * math.exp(-0.5 * r * r)
                c = math.exp(-r * d - 0.5 * d * d)
                dec = math.exp(-d * d)
                if single:
                    lq = math.log(qi * inv)
                    for t in range(t0, t1 + 1):
                        e[a, t] += g
                        s[a, t] += g * (lq - 0.5 * r * r)
                        g *= c
                        c *= dec
                        r += d
                else:
                    lo = min(lo, t0)
                    hi_t = max(hi_t, t1)
                    for t in range(t0, t1 + 1):
                        buf[t] += g
                        g *= c
                        c *= dec
            if not single:
                for t in range(lo, hi_t + 1):
                    sv = buf[t]
                    if sv > 0.0:
                        e[a, t] += sv
                        s[a, t] += sv * math.log(sv)
                    buf[t] = 0.0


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
    sg = np.full(h.shape, sigma) if sig is None else sig
    live = q > 0
    hv = h[:, live]
    ok = np.isfinite(hv)
    if not np.any(ok):
        return ZGrid(0.0, 1.0, np.zeros((na, 1)), np.full(na, math.nan))
    pad = RCUT * float(np.max(sg[:, live][ok]))
    lo = float(hv[ok].min()) - pad
    hi = float(hv[ok].max()) + pad
    dz = max(z_step * sigma, (hi - lo) / _MAX_Z)
    nz = math.floor((hi - lo) / dz) + 2
    e = np.zeros((na, nz))
    s = np.zeros((na, nz))
    buf = np.zeros(nz)
    _zsums(np.ascontiguousarray(h), np.ascontiguousarray(q), np.ascontiguousarray(sg), starts, lo, dz, RCUT, e, s, buf)
    tot = e.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        elog = np.where(e > 0, e * np.log(np.where(e > 0, e, 1.0)), 0.0)
        eh = math.log(area) - (s - elog).sum(axis=1) / tot
    eh[~(tot > 0)] = math.nan
    return ZGrid(lo, dz, e, eh)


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
    m = np.add.reduceat(mass, starts[:-1]) if mass.size else mass
    m = m[m > 0]
    tot = float(m.sum())
    m = m / tot
    return float(-np.sum(m * (np.log(m) - math.log(area))))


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

