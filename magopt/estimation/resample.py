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

from magopt import _validate
from magopt.errors import InvalidInputError
from magopt.rng import as_generator

__all__ = [
    "effective_sample_size",
    "logsumexp",
    "normalize_kernel",
    "normalize_log_weights",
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
def normalize_kernel(lw, w):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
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
def systematic_kernel(w, u, idx):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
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
