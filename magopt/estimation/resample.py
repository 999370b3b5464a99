"""Particle weights: normalising log-weights, the effective sample size, systematic resampling.

Small pure functions (and their compiled kernels, used by
:class:`~magopt.estimation.particle_filter.ParticleFilter` on its hot path).
Weights live in log space; ``-inf`` marks an impossible particle.

Examples
--------
>>> import numpy as np
>>> lw = normalize_log_weights([0.0, 0.0, -np.inf])
>>> effective_sample_size(lw), systematic_resample(np.exp(lw), rng=0).tolist()
(2.0, [0, 1, 1])
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _aot, _validate
from magopt.errors import InvalidInputError
from magopt.rng import as_generator

__all__ = [
    "effective_sample_size",
    "logsumexp",
    "normalize_kernel",
    "normalize_log_weights",
    "resample_step_kernel",
    "systematic_kernel",
    "systematic_resample",
]


def normalize_log_weights(log_weights: ArrayLike) -> NDArray[np.float64]:
    """Normalise log-weights so that their exponentials sum to one.

    Parameters
    ----------
    log_weights : array_like, shape (N,)
        Unnormalised log-weights; ``-inf`` entries (impossible particles) are
        allowed, NaN is not.

    Returns
    -------
    ndarray, shape (N,)
        ``log_weights - logsumexp(log_weights)``.

    Raises
    ------
    InvalidInputError
        Wrong shape, NaN or ``+inf`` entries, or every entry ``-inf``.

    Examples
    --------
    >>> np.exp(normalize_log_weights([0.0, 0.0, -np.inf])).tolist()
    [0.5, 0.5, 0.0]
    """
    lw = _check_log_weights(log_weights)
    if float(np.max(lw)) == -math.inf:
        raise InvalidInputError("every log-weight is -inf; there is nothing to normalise")
    return lw - logsumexp(lw)


def effective_sample_size(log_weights: ArrayLike) -> float:
    """Effective sample size ``1 / sum(w_i^2)`` of normalised weights, from log-weights.

    Parameters
    ----------
    log_weights : array_like, shape (N,)
        Unnormalised log-weights; ``-inf`` entries allowed, NaN not.

    Returns
    -------
    float
        Between 1 and ``N``; ``0.0`` when every log-weight is ``-inf``.

    Examples
    --------
    >>> effective_sample_size([0.0, 0.0, 0.0, 0.0])
    4.0
    >>> effective_sample_size([0.0, -np.inf])
    1.0
    """
    lw = _check_log_weights(log_weights)
    mx = float(np.max(lw))
    if mx == -math.inf:
        return 0.0
    s = np.exp(lw - mx)
    tot = float(np.sum(s))
    return float(tot * tot / float(np.sum(s * s)))


def systematic_resample(
    weights: ArrayLike, rng: np.random.Generator | int | None, n: int | None = None
) -> NDArray[np.int64]:
    """Systematic (low-variance) resampling indices.

    One uniform offset ``u ~ U[0, 1)`` places ``n`` equally spaced pointers
    ``(u + k) / n`` on the cumulative weights (Thrun et al. 2005, table 4.4);
    particle ``i`` is copied once per pointer in its interval, i.e.
    ``floor(n w_i)`` or ``ceil(n w_i)`` times.

    Parameters
    ----------
    weights : array_like, shape (N,)
        Non-negative weights, not necessarily normalised, with a positive sum.
    rng : numpy.random.Generator or int or None
        Source of the single uniform draw.
    n : int, optional
        Number of indices to draw, default ``N``.

    Returns
    -------
    ndarray of int64, shape (n,)
        Indices into ``weights``, non-decreasing.

    Raises
    ------
    InvalidInputError
        Weights not 1-D, empty, negative, non-finite, or summing to zero; bad ``n``.

    Examples
    --------
    >>> systematic_resample([0.0, 0.5, 0.0, 0.5], rng=0).tolist()
    [1, 1, 3, 3]
    """
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size < 1:
        raise InvalidInputError(f"weights must be a non-empty 1-D array, got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise InvalidInputError("weights must be finite and >= 0")
    if not float(np.sum(w)) > 0:
        raise InvalidInputError("weights sum to zero; there is nothing to resample")
    m = w.size if n is None else _validate.integer("n", n, 1)
    idx = np.empty(m, dtype=np.int64)
    systematic_kernel(np.ascontiguousarray(w, dtype=np.float64), float(as_generator(rng).random()), idx)
    return idx


def logsumexp(lw: NDArray[np.float64]) -> float:
    """``log(sum(exp(lw)))`` without overflow, for log-weights with a finite entry.

    Parameters
    ----------
    lw : ndarray, shape (N,)
        Log-weights (``-inf`` allowed, at least one finite).

    Returns
    -------
    float
        The log of the total weight.

    Examples
    --------
    >>> logsumexp(np.log([1.0, 3.0]))
    1.3862943611198906
    """
    mx = float(np.max(lw))
    return mx + math.log(float(np.sum(np.exp(lw - mx))))


def _check_log_weights(log_weights: ArrayLike) -> NDArray[np.float64]:
    lw = np.asarray(log_weights, dtype=float)
    if lw.ndim != 1 or lw.size < 1:
        raise InvalidInputError(f"log_weights must be a non-empty 1-D array, got shape {lw.shape}")
    if np.any(np.isnan(lw)):
        raise InvalidInputError(f"log_weights contain {int(np.isnan(lw).sum())} NaN value(s)")
    if np.any(lw == math.inf):
        raise InvalidInputError("log_weights contain +inf")
    return lw


@numba.njit(cache=True, nogil=True)
def normalize_kernel(lw: NDArray[np.float64], w: NDArray[np.float64]) -> tuple[float, float]:  # pragma: no cover
    """Normalised weights of log-weights, in place; compiled.

    Parameters
    ----------
    lw : ndarray, shape (N,)
        Log-weights with at least one finite entry.
    w : ndarray, shape (N,)
        Output: ``exp(lw - logsumexp(lw))``.

    Returns
    -------
    (float, float)
        ``logsumexp(lw)`` and the effective sample size ``1 / sum(w^2)``.
    """
    mx = -np.inf
    for k in range(lw.shape[0]):
        if lw[k] > mx:
            mx = lw[k]
    tot = 0.0
    for k in range(lw.shape[0]):
        s = np.exp(lw[k] - mx)
        w[k] = s
        tot += s
    ss = 0.0
    for k in range(lw.shape[0]):
        w[k] /= tot
        ss += w[k] * w[k]
    return mx + np.log(tot), 1.0 / ss


@numba.njit(cache=True, nogil=True)
def systematic_kernel(  # pragma: no cover - compiled
    w: NDArray[np.float64], u: float, idx: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Systematic resampling indices into ``idx``; compiled (see :func:`systematic_resample`).

    Parameters
    ----------
    w : ndarray, shape (N,)
        Non-negative weights with a positive sum.
    u : float
        The uniform offset in ``[0, 1)``.
    idx : ndarray of int64, shape (n,)
        Output indices; never a zero-weight particle.

    Returns
    -------
    ndarray of int64, shape (n,)
        ``idx``.
    """
    # pointers (u + k) / n * sum(w); particle j takes those in [C_{j-1}, C_j)
    nw = w.shape[0]
    n = idx.shape[0]
    total = 0.0
    last = 0
    for j in range(nw):
        total += w[j]
        if w[j] > 0.0:
            last = j
    j = 0
    c = w[0]
    for k in range(n):
        pos = (u + k) / n * total
        while c <= pos and j < last:
            j += 1
            c += w[j]
        idx[k] = j
    return idx


@numba.njit(cache=True, nogil=True)
def resample_step_kernel(  # pragma: no cover - compiled
    p: NDArray[np.float64],
    trig: NDArray[np.float64],
    lw: NDArray[np.float64],
    u: float,
    threshold: float,
    p_out: NDArray[np.float64],
    trig_out: NDArray[np.float64],
    lw_out: NDArray[np.float64],
    w: NDArray[np.float64],
    moments: NDArray[np.float64],
) -> int:
    """Finish a particle-filter update, compiled: normalise, resample when needed, moments.

    Normalises the log-weights (:func:`normalize_kernel`); when ``threshold >= 1`` or the
    effective sample size is below ``threshold * N`` resamples systematically
    (:func:`systematic_kernel`, copying particles and their heading cosines and sines);
    then computes the weighted mean pose (circular mean heading) and covariance (heading
    residuals wrapped to ``[-pi, pi)``) of the resulting particles, as
    :class:`magopt.estimation.belief.ParticleBelief` does.

    Parameters
    ----------
    p : ndarray, shape (N, 3)
        Particles ``[x, y, theta]``, m and rad.
    trig : ndarray, shape (N, 2)
        ``[cos, sin]`` of their headings.
    lw : ndarray, shape (N,)
        Log-weights with at least one finite entry.
    u : float
        The uniform offset of the systematic resampler, in ``[0, 1)``; negative when not
        drawn yet (then, if resampling is due, nothing is written and 2 is returned, so a
        caller draws the offset only when it is used).
    threshold : float
        Resample when the effective sample size is below ``threshold * N`` (always when ``>= 1``).
    p_out, trig_out : ndarray, shape (N, 3), (N, 2)
        Output: the resampled particles and their ``[cos, sin]`` (untouched without resampling).
    lw_out : ndarray, shape (N,)
        Output: normalised log-weights (``-log N`` after resampling).
    w : ndarray, shape (N,)
        Output: normalised weights.
    moments : ndarray, shape (12,)
        Output: the mean pose (3 entries) and the row-major 3 x 3 covariance.

    Returns
    -------
    int
        1 if the particles were resampled (then ``p_out``, ``trig_out`` hold them), 0 if
        not, 2 if resampling is due but ``u`` was negative (call again with an offset).
    """
    n = lw.shape[0]
    # normalize_kernel, written out (one compiled function less on a cold start), with the resampler's
    # total and last positive weight in the same pass (the sums of systematic_kernel, in the same order)
    mx = -np.inf
    for k in range(n):
        if lw[k] > mx:
            mx = lw[k]
    tot = 0.0
    for k in range(n):
        e = np.exp(lw[k] - mx)
        w[k] = e
        tot += e
    s2 = 0.0
    total = 0.0
    last = 0
    for k in range(n):
        wk = w[k] / tot
        w[k] = wk
        s2 += wk * wk
        total += wk
        if wk > 0.0:
            last = k
    log_tot = mx + np.log(tot)
    ess = 1.0 / s2
    resampled = threshold >= 1.0 or ess < threshold * n
    if resampled and u < 0.0:
        return 2
    mx = 0.0
    my = 0.0
    sc = 0.0
    ss = 0.0
    if resampled:
        # systematic pointers (u + k) / n on the cumulative normalised weights (see systematic_kernel),
        # the copies' equal weights and the sums of their mean in the same pass
        flat = -np.log(n)
        wf = 1.0 / n
        j = 0
        c = w[0]
        for k in range(n):
            pos = (u + k) / n * total
            while c <= pos and j < last:
                j += 1
                c += w[j]
            p_out[k, 0] = p[j, 0]
            p_out[k, 1] = p[j, 1]
            p_out[k, 2] = p[j, 2]
            trig_out[k, 0] = trig[j, 0]
            trig_out[k, 1] = trig[j, 1]
            lw_out[k] = flat
            mx += wf * p[j, 0]
            my += wf * p[j, 1]
            sc += wf * trig[j, 0]
            ss += wf * trig[j, 1]
        for k in range(n):  # after the pointers: they read the weights
            w[k] = wf
        q = p_out
    else:
        for k in range(n):
            lw_out[k] = lw[k] - log_tot
            mx += w[k] * p[k, 0]
            my += w[k] * p[k, 1]
            sc += w[k] * trig[k, 0]
            ss += w[k] * trig[k, 1]
        q = p
    mt = np.arctan2(ss, sc)
    two_pi = 2.0 * np.pi
    cxx = cxy = cxt = cyy = cyt = ctt = 0.0
    for k in range(n):
        dx = q[k, 0] - mx
        dy = q[k, 1] - my
        dt = q[k, 2] - mt
        if dt < -np.pi or dt >= np.pi:
            dt = (dt + np.pi) % two_pi - np.pi
        wk = w[k]
        cxx += wk * dx * dx
        cxy += wk * dx * dy
        cxt += wk * dx * dt
        cyy += wk * dy * dy
        cyt += wk * dy * dt
        ctt += wk * dt * dt
    moments[0] = mx
    moments[1] = my
    moments[2] = mt
    moments[3] = cxx
    moments[4] = cxy
    moments[5] = cxt
    moments[6] = cxy
    moments[7] = cyy
    moments[8] = cyt
    moments[9] = cxt
    moments[10] = cyt
    moments[11] = ctt
    return 1 if resampled else 0


_aot.export(resample_step_kernel, "resample_step_kernel", (
    _aot.array("float64", 2), _aot.array("float64", 2), _aot.array("float64", 1), numba.float64, numba.float64,
    _aot.array("float64", 2), _aot.array("float64", 2), _aot.array("float64", 1), _aot.array("float64", 1),
    _aot.array("float64", 1),
))
