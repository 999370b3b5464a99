"""Beliefs over the vehicle pose: the protocol and weighted particles (grids: :mod:`~magopt.estimation.grid_belief`).

Particle weights live in log space; normalised weights are derived on demand
with a log-sum-exp, so adding a constant to every log-weight changes nothing.

Conventions
-----------
* ``mean`` is the weighted mean ``[x, y, theta]``, with the circular mean for theta.
* ``cov`` is the weighted covariance ``(3, 3)``; heading residuals are wrapped
  to ``[-pi, pi)`` around the circular mean.
* ``cov_trace`` is the trace of the **position** block ``cov[:2, :2]``, m^2
  (the paper's "trace of the particles sample covariance").
* ``entropy`` is the differential entropy of the position marginal in nats
  (units of log m^2). With a histogram cell size it is the histogram estimate
  ``-sum p_i log(p_i / A)`` over cells of area ``A`` (a uniform belief over a
  region of area ``S`` gives ``log S``); without one it is the entropy of the
  Gaussian with the same position covariance.

Examples
--------
>>> import numpy as np
>>> from magopt.estimation.belief import ParticleBelief
>>> b = ParticleBelief(np.array([[0.0, 0.0, 0.1], [2.0, 0.0, -0.1]]))
>>> b.mean.round(6).tolist()
[1.0, 0.0, 0.0]
>>> round(b.cov_trace, 6)
1.0
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from magopt.errors import InvalidInputError
from magopt.estimation.vehicle import as_poses, wrap_angle

__all__ = ["Belief", "ParticleBelief", "as_belief", "gaussian_entropy", "histogram_entropy"]


@runtime_checkable
class Belief(Protocol):
    """What a planner may ask of a belief (particles or grid)."""

    @property
    def mean(self) -> NDArray[np.float64]:
        """Mean pose ``[x, y, theta]``, shape ``(3,)``."""
        ...

    @property
    def cov(self) -> NDArray[np.float64]:
        """Pose covariance, shape ``(3, 3)``."""
        ...

    @property
    def cov_trace(self) -> float:
        """Trace of the position covariance, m^2."""
        ...

    @property
    def entropy(self) -> float:
        """Differential entropy of the position marginal, nats."""
        ...


def gaussian_entropy(cov_xy: ArrayLike) -> float:
    """Entropy of a 2-D Gaussian with covariance ``cov_xy``, nats.

    Parameters
    ----------
    cov_xy : array_like, shape (2, 2)
        Position covariance, m^2.

    Returns
    -------
    float
        ``0.5 * log((2 pi e)^2 det(cov_xy))``; ``-inf`` for a singular covariance.

    Examples
    --------
    >>> round(gaussian_entropy([[1.0, 0.0], [0.0, 1.0]]), 4)
    2.8379
    """
    c = np.asarray(cov_xy, dtype=float)
    det = float(np.linalg.det(c))
    if det <= 0:
        return -math.inf
    return 0.5 * math.log((2.0 * math.pi * math.e) ** 2 * det)


def histogram_entropy(xy: ArrayLike, weights: ArrayLike, cell: float) -> float:
    """Histogram estimate of the differential entropy of weighted 2-D points, nats.

    Parameters
    ----------
    xy : array_like, shape (N, 2)
        Positions, metres.
    weights : array_like, shape (N,)
        Normalised weights (sum to 1).
    cell : float
        Square cell side, metres (> 0).

    Returns
    -------
    float
        ``-sum_i p_i log(p_i / cell**2)`` over occupied cells.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0.1, 0.1], [1.1, 0.1], [0.1, 1.1], [1.1, 1.1]])
    >>> bool(abs(histogram_entropy(pts, np.full(4, 0.25), 1.0) - np.log(4.0)) < 1e-12)
    True
    """
    p = np.asarray(xy, dtype=float)
    w = np.asarray(weights, dtype=float)
    if not (cell > 0 and math.isfinite(cell)):
        raise InvalidInputError(f"cell must be a positive length in metres, got {cell!r}")
    ij = np.floor(p / cell).astype(np.int64)
    _, inv = np.unique(ij, axis=0, return_inverse=True)
    mass = np.bincount(inv.ravel(), weights=w)
    mass = mass[mass > 0]
    return float(-np.sum(mass * np.log(mass / (cell * cell))))


class ParticleBelief:
    """A weighted particle set over poses.

    Parameters
    ----------
    particles : array_like, shape (N, 3)
        ``[x, y, theta]`` per particle, metres and radians.
    log_weights : array_like, shape (N,), optional
        Unnormalised log-weights; ``None`` means equal weights. Entries may be
        ``-inf`` (impossible particles) but not all of them, and not NaN.
    cell : float, optional
        Histogram cell side (metres) for :attr:`entropy` and
        :attr:`most_probable`; ``None`` uses the Gaussian-fit entropy and the
        highest-weight particle. Filters set it to the map spacing.

    Raises
    ------
    InvalidInputError
        Wrong shapes, NaN log-weights, or no particle with finite weight.
    """

    def __init__(self, particles: ArrayLike, log_weights: ArrayLike | None = None, cell: float | None = None) -> None:
        p = as_poses(particles, "particles")
        if p.shape[0] < 1:
            raise InvalidInputError("a ParticleBelief needs at least one particle")
        if log_weights is None:
            lw = np.zeros(p.shape[0])
        else:
            lw = np.asarray(log_weights, dtype=float)
            if lw.shape != (p.shape[0],):
                raise InvalidInputError(f"log_weights must have shape ({p.shape[0]},), got {lw.shape}")
            if np.any(np.isnan(lw)):
                raise InvalidInputError(f"log_weights contain {int(np.isnan(lw).sum())} NaN value(s)")
            if not np.any(np.isfinite(lw)):
                raise InvalidInputError("every log-weight is -inf: the belief is empty")
        if cell is not None and not (cell > 0 and math.isfinite(cell)):
            raise InvalidInputError(f"cell must be None or a positive length in metres, got {cell!r}")
        self._particles = p
        self._log_weights = lw
        self._cell = cell
        self._w: NDArray[np.float64] | None = None
        self._mean: NDArray[np.float64] | None = None
        self._cov: NDArray[np.float64] | None = None
        self._entropy: float | None = None

    @classmethod
    def from_moments(
        cls,
        particles: NDArray[np.float64],
        log_weights: NDArray[np.float64],
        weights: NDArray[np.float64],
        mean: NDArray[np.float64],
        cov: NDArray[np.float64],
        cell: float | None = None,
    ) -> ParticleBelief:
        """Make a belief whose normalised weights and moments a filter has already computed (no checks, no copies).

        For filters on their hot path (the particle filter computes them in its compiled
        resampling step); the arrays must not be changed afterwards.

        Parameters
        ----------
        particles : ndarray, shape (N, 3)
            The particles, float64.
        log_weights : ndarray, shape (N,)
            Their log-weights.
        weights : ndarray, shape (N,)
            ``exp(log_weights)`` normalised to sum to 1.
        mean : ndarray, shape (3,)
            The weighted mean pose (circular mean heading), as :attr:`mean`.
        cov : ndarray, shape (3, 3)
            The weighted pose covariance (heading residuals wrapped), as :attr:`cov`.
        cell : float, optional
            Histogram cell side for the entropy, metres.

        Returns
        -------
        ParticleBelief
            The belief, its weights and moments set.
        """
        b = cls.__new__(cls)
        b._particles = particles
        b._log_weights = log_weights
        b._cell = cell
        b._w = weights
        b._mean = mean
        b._cov = cov
        b._entropy = None
        return b

    @classmethod
    def point(cls, pose: ArrayLike) -> ParticleBelief:
        """Make a belief that is certain of one pose.

        Parameters
        ----------
        pose : array_like, shape (3,)
            ``[x, y, theta]``.

        Returns
        -------
        ParticleBelief
            A single particle.
        """
        return cls(as_poses(pose, "pose")[:1])

    @property
    def particles(self) -> NDArray[np.float64]:
        """The particles ``(N, 3)`` (read-only view)."""
        v = self._particles.view()
        v.flags.writeable = False
        return v

    @property
    def log_weights(self) -> NDArray[np.float64]:
        """Unnormalised log-weights ``(N,)`` (read-only view)."""
        v = self._log_weights.view()
        v.flags.writeable = False
        return v

    @property
    def n(self) -> int:
        """Number of particles."""
        return int(self._particles.shape[0])

    @property
    def cell(self) -> float | None:
        """Histogram cell side for entropy, metres, or ``None``."""
        return self._cell

    @property
    def weights(self) -> NDArray[np.float64]:
        """Normalised weights ``(N,)`` summing to 1."""
        if self._w is None:
            self._w = np.exp(self._log_weights - logsumexp(self._log_weights))
        return self._w

    @property
    def ess(self) -> float:
        """Effective sample size ``1 / sum w_i^2``."""
        w = self.weights
        return float(1.0 / np.sum(w * w))

    @property
    def mean(self) -> NDArray[np.float64]:
        """Weighted mean pose ``(3,)``; circular mean for theta."""
        if self._mean is None:
            w = self.weights
            p = self._particles
            th = math.atan2(float(w @ np.sin(p[:, 2])), float(w @ np.cos(p[:, 2])))
            self._mean = np.array([float(w @ p[:, 0]), float(w @ p[:, 1]), th])
        return self._mean.copy()

    @property
    def cov(self) -> NDArray[np.float64]:
        """Weighted pose covariance ``(3, 3)``; heading residuals wrapped."""
        if self._cov is None:
            w = self.weights
            mu = self.mean
            d = self._particles - mu
            d[:, 2] = wrap_angle(d[:, 2])
            self._cov = (d * w[:, None]).T @ d
        return self._cov.copy()

    @property
    def cov_trace(self) -> float:
        """Trace of the position covariance, m^2."""
        c = self._cov if self._cov is not None else self.cov  # (no copy of a computed covariance)
        return float(c[0, 0] + c[1, 1])

    @property
    def entropy(self) -> float:
        """Differential entropy of the position marginal, nats (see module notes)."""
        if self._entropy is None:
            if self._cell is None:
                self._entropy = gaussian_entropy(self.cov[:2, :2])
            else:
                self._entropy = histogram_entropy(self._particles[:, :2], self.weights, self._cell)
        return self._entropy

    @property
    def most_probable(self) -> NDArray[np.float64]:
        """Most probable position ``(2,)``, metres.

        The centre of mass of the heaviest histogram cell when :attr:`cell` is
        set, else the position of the heaviest particle.
        """
        w = self.weights
        xy = self._particles[:, :2]
        if self._cell is None:
            return xy[int(np.argmax(w))].copy()
        ij = np.floor(xy / self._cell).astype(np.int64)
        _, inv = np.unique(ij, axis=0, return_inverse=True)
        inv = inv.ravel()
        mass = np.bincount(inv, weights=w)
        k = int(np.argmax(mass))
        sel = inv == k
        return (w[sel] @ xy[sel]) / mass[k]


def as_belief(belief: Belief | ArrayLike) -> Belief:
    """Accept a belief, or a bare pose ``(3,)`` which becomes a point belief.

    Parameters
    ----------
    belief : Belief or array_like, shape (3,)
        A belief object, or a pose ``[x, y, theta]``.

    Returns
    -------
    Belief
        The belief.
    """
    if isinstance(belief, ParticleBelief):
        return belief
    if isinstance(belief, np.ndarray | list | tuple):
        return ParticleBelief.point(np.asarray(belief, dtype=float))
    # any implementation of the protocol (GridBelief included): checked on the
    # class, because ``isinstance(obj, Belief)`` on Python < 3.12 evaluates every
    # property of the object (a grid belief's entropy is not free)
    if all(hasattr(type(belief), a) for a in _BELIEF_ATTRS):
        return belief  # type: ignore[return-value]
    return ParticleBelief.point(np.asarray(belief, dtype=float))


_BELIEF_ATTRS = ("mean", "cov", "cov_trace", "entropy")
