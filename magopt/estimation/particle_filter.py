r"""Particle filter for magnetic-anomaly localisation (Thrun's mechanisation, in log space).

One filter step follows the particle filter of Thrun, Burgard and Fox,
*Probabilistic Robotics* (2005), table 4.3, as the paper does:

1. **predict** — every particle is propagated through the unicycle model
   (:meth:`magopt.estimation.vehicle.Unicycle.step`) with its own draw of the process
   noise ``vehicle.noise_std`` (``[sigma_xy, sigma_xy, sigma_theta]`` per step);
2. **update** — each particle is weighted by the likelihood of the scalar
   reading ``z`` (nT) under a Gaussian sensor model,
   ``log p(z | x_i) = -0.5 ((z - h(x_i)) / sigma)^2 - log(sigma sqrt(2 pi))``,
   where ``h`` is the map (plus its heading model at the particle heading when
   the map has one and ``use_heading`` is set);
3. **resample** — with the low-variance (systematic) sampler of Thrun's
   table 4.4, whenever the effective sample size falls below
   ``resample_threshold * n`` (``resample_threshold=1`` resamples after every
   update, which is Thrun's plain algorithm).

Weights live in log space and are renormalised with a log-sum-exp after every
update, so adding a constant to every log-weight changes nothing.

The map is the support of the belief
------------------------------------
A particle outside the map (:meth:`magopt.maps.grid.MagneticMap.contains` is
``False``: outside the grid or in a masked cell) cannot be explained by the
map; it gets log-weight ``-inf`` as soon as it leaves (in :meth:`ParticleFilter.predict`)
and keeps it until it is resampled away. Particles are *drawn* inside the map:
:meth:`~ParticleFilter.initialize` redraws samples of its Gaussian that fall
outside (so the prior is the Gaussian truncated to the map), and
:meth:`~ParticleFilter.initialize_uniform` samples valid cells only.

Degenerate weights and recovery
-------------------------------
When every log-weight is ``-inf`` (or NaN) — all particles left the map in a
predict, or a reading is impossible for every particle — the filter does not
crash and never returns a NaN estimate. It counts a *degenerate* event and
*recovers*: ``n`` new particles are drawn from the Gaussian

.. math::

    \mathcal{N}\big(\mu,\; k\,(C + \mathrm{diag}(\Delta x^2, \Delta y^2, \theta_0^2))\big)

restricted to the map (samples outside are redrawn), where ``mu`` and ``C``
are the weighted mean and covariance of the *last good belief* (for a predict,
the previous particles moved by the motion model, ignoring the map; for an
update, the belief before the reading), ``k = recovery_inflation`` (default 4,
i.e. twice the standard deviation), ``(dx, dy)`` the map spacing (so the
floor means one cell on any map scale) and ``theta0 = 2 deg`` (the heading
standard deviation of the paper's ``P0``). If too few samples of that
Gaussian land inside the map (its centre is far outside), the remainder is
drawn uniformly over the valid map cells (a global re-localisation, counted in
:attr:`FilterEvents.uniform_fills`). After recovering in an update the same
reading is applied once more to the new particles; if it is still impossible
for all of them it is dropped (counted in :attr:`FilterEvents.dropped_readings`)
and the recovered particles keep equal weights.

Events are counted in :attr:`ParticleFilter.events`; the most significant
event of the current step (since the last :meth:`~ParticleFilter.predict`) is
:attr:`ParticleFilter.last_event`, for a simulator to record per step.

Readings must be finite: a NaN or infinite ``z`` raises
:class:`~magopt.errors.InvalidInputError` (a missing reading is expressed by not
calling :meth:`~ParticleFilter.update`).

Examples
--------
>>> import numpy as np
>>> import magopt as mo
>>> from magopt.estimation.particle_filter import ParticleFilter
>>> x = np.linspace(0.0, 4.0, 17); y = np.linspace(0.0, 4.0, 17)
>>> X, Y = np.meshgrid(x, y)
>>> m = mo.MagneticMap.from_grid(x, y, 100.0 * X + 50.0 * Y)
>>> pf = ParticleFilter(m, mo.Unicycle(), n=500, sigma=10.0, rng=0)
>>> pf.initialize([1.0, 2.0, 0.0])
>>> pf.predict(0.0)
>>> pf.update(205.0)
>>> pf.belief.mean.shape, pf.last_event
((3,), <FilterEvent.NONE: 0>)
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError, MagoptError, OutsideMapError
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.vehicle import Unicycle, as_poses, wrap_angle
from magopt.maps.grid import MagneticMap
from magopt.rng import RngLike, as_generator

__all__ = [
    "PAPER_P0",
    "FilterEvent",
    "FilterEvents",
    "ParticleFilter",
    "effective_sample_size",
    "normalize_log_weights",
    "systematic_resample",
]

#: The paper's initial covariance ``diag(0.1^2, 0.1^2, deg2rad(2)^2)`` (m^2, m^2, rad^2).
#: It is sized for the paper's lab map; pass ``cov=`` on maps of another scale.
PAPER_P0: NDArray[np.float64] = np.diag([0.1**2, 0.1**2, math.radians(2.0) ** 2])
PAPER_P0.flags.writeable = False

_NO_HEADING = np.zeros(1)
_THETA0 = math.radians(2.0)  # heading floor of the recovery covariance (the paper's P0 heading std)
_INIT_ROUNDS = 20  # redraw rounds when sampling a Gaussian restricted to the map
_MIN_ACCEPT = 1e-3  # below this fraction of Gaussian mass inside the map, initialize() refuses


# ---------------------------------------------------------------------------- pure functions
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
    mx = float(np.max(lw))
    if mx == -math.inf:
        raise InvalidInputError("every log-weight is -inf; there is nothing to normalise")
    return lw - (mx + math.log(float(np.sum(np.exp(lw - mx)))))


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
    m = w.size if n is None else _count(n, "n")
    return _systematic(w, float(as_generator(rng).random()), m)


def _systematic(w: NDArray[np.float64], u: float, n: int) -> NDArray[np.int64]:
    idx = np.empty(n, dtype=np.int64)
    _systematic_kernel(np.ascontiguousarray(w, dtype=np.float64), u, idx)
    return idx


def _check_log_weights(log_weights: ArrayLike) -> NDArray[np.float64]:
    lw = np.asarray(log_weights, dtype=float)
    if lw.ndim != 1 or lw.size < 1:
        raise InvalidInputError(f"log_weights must be a non-empty 1-D array, got shape {lw.shape}")
    if np.any(np.isnan(lw)):
        raise InvalidInputError(f"log_weights contain {int(np.isnan(lw).sum())} NaN value(s)")
    if np.any(lw == math.inf):
        raise InvalidInputError("log_weights contain +inf")
    return lw


# ---------------------------------------------------------------------------- validation helpers
def _count(v: object, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise InvalidInputError(f"{name} must be an integer >= 1, got {v!r}")
    return int(v)


def _real(v: object, name: str) -> float:
    if isinstance(v, (bool, str, bytes)):
        raise InvalidInputError(f"{name} must be a finite number, got {v!r}")
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a finite number, got {v!r}") from None
    if arr.shape != ():
        raise InvalidInputError(f"{name} must be a scalar, got shape {arr.shape}")
    f = float(arr)
    if not math.isfinite(f):
        raise InvalidInputError(f"{name} must be a finite number, got {v!r}")
    return f


# ---------------------------------------------------------------------------- events
class FilterEvent(enum.IntEnum):
    """The most significant thing that happened to the filter in a step.

    Ordered by significance: ``NONE < RESAMPLED < RECOVERED``.
    """

    NONE = 0
    RESAMPLED = 1
    RECOVERED = 2


@dataclass(frozen=True)
class FilterEvents:
    """Counts of filter events since :meth:`ParticleFilter.initialize`.

    Parameters
    ----------
    resampled : int
        Resampling steps.
    degenerate : int
        Predict or update calls after which every log-weight was ``-inf`` or NaN.
    recovered : int
        Recoveries (re-spreading around the last good estimate); this filter
        recovers from every degenerate event, so ``recovered == degenerate``.
    uniform_fills : int
        Recoveries that drew some particles uniformly over the map because the
        inflated Gaussian put too little mass inside it.
    dropped_readings : int
        Readings that stayed impossible for every particle even after recovery.
    """

    resampled: int = 0
    degenerate: int = 0
    recovered: int = 0
    uniform_fills: int = 0
    dropped_readings: int = 0

    def as_dict(self) -> dict[str, int]:
        """Return the counts by name.

        Returns
        -------
        dict of str to int
            ``{"resampled": ..., "degenerate": ..., ...}``.

        Examples
        --------
        >>> FilterEvents(resampled=3).as_dict()["resampled"]
        3
        """
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------- the filter
class ParticleFilter:
    """Bootstrap particle filter on a magnetic map, weights in log space.

    See the module notes for the algorithm, the map support and the recovery
    policy. The constructor only validates and stores; particles are created
    by :meth:`initialize` or :meth:`initialize_uniform`.

    Parameters
    ----------
    map : MagneticMap
        The prior anomaly map (the filter's measurement model).
    vehicle : Unicycle
        Motion model; ``vehicle.noise_std`` is the process noise per step.
    n : int
        Number of particles (>= 1). Paper: 1000.
    sigma : float
        Standard deviation of the magnetometer noise, nT (> 0). Paper: 100.
    rng : numpy.random.Generator or int or None
        Source of every random draw of the filter; the same seed gives the
        same run.
    resample_threshold : float
        Resample when the effective sample size is below
        ``resample_threshold * n``; in ``[0, 1]``. ``1`` resamples after every
        update, ``0`` never.
    use_heading : bool
        Include the map's heading model (when it has one) in the predicted
        reading, at each particle's heading or at the heading given to
        :meth:`update`.
    recovery_inflation : float
        Factor ``k >= 1`` on the recovery covariance (see the module notes).

    Raises
    ------
    InvalidInputError
        A parameter out of range or of the wrong type.
    """

    def __init__(
        self,
        map: MagneticMap,
        vehicle: Unicycle,
        n: int = 1000,
        sigma: float = 100.0,
        rng: RngLike = None,
        resample_threshold: float = 0.5,
        use_heading: bool = True,
        recovery_inflation: float = 4.0,
    ) -> None:
        if not isinstance(map, MagneticMap):
            raise InvalidInputError(f"map must be a MagneticMap, got {type(map).__name__}")
        if not isinstance(vehicle, Unicycle):
            raise InvalidInputError(f"vehicle must be a Unicycle, got {type(vehicle).__name__}")
        self._n = _count(n, "n")
        s = _real(sigma, "sigma")
        if not s > 0:
            raise InvalidInputError(f"sigma must be a finite magnetometer noise > 0 nT, got {sigma!r}")
        thr = _real(resample_threshold, "resample_threshold")
        if not 0.0 <= thr <= 1.0:
            raise InvalidInputError(f"resample_threshold must be in [0, 1], got {resample_threshold!r}")
        if not isinstance(use_heading, (bool, np.bool_)):
            raise InvalidInputError(f"use_heading must be True or False, got {use_heading!r}")
        k = _real(recovery_inflation, "recovery_inflation")
        if k < 1.0:
            raise InvalidInputError(f"recovery_inflation must be >= 1, got {recovery_inflation!r}")
        self._map = map
        self._vehicle = vehicle
        self._sigma = s
        self._rng = as_generator(rng)
        self._threshold = thr
        self._use_heading = bool(use_heading) and map.has_heading_model
        self._inflation = k
        self._log_norm = math.log(s * math.sqrt(2.0 * math.pi))
        dx, dy = map.spacing
        self._floor = np.diag([dx * dx, dy * dy, _THETA0 * _THETA0])
        self._cell = max(map.spacing)
        std = vehicle.noise_std
        self._std_xy = float(std[0])
        self._std_th = float(std[2])
        self._particles: NDArray[np.float64] | None = None
        self._log_weights: NDArray[np.float64] = np.zeros(0)
        self._belief: ParticleBelief | None = None
        self._reset_events()

    # ------------------------------------------------------------------ properties
    @property
    def map(self) -> MagneticMap:
        """The filter's map."""
        return self._map

    @property
    def vehicle(self) -> Unicycle:
        """The filter's motion model."""
        return self._vehicle

    @property
    def n(self) -> int:
        """Number of particles."""
        return self._n

    @property
    def sigma(self) -> float:
        """Magnetometer noise standard deviation, nT."""
        return self._sigma

    @property
    def resample_threshold(self) -> float:
        """Resample when ESS < ``resample_threshold * n``."""
        return self._threshold

    @property
    def recovery_inflation(self) -> float:
        """Factor on the recovery covariance."""
        return self._inflation

    @property
    def uses_heading(self) -> bool:
        """Whether predicted readings include the map's heading model."""
        return self._use_heading

    @property
    def initialized(self) -> bool:
        """Whether particles exist (after :meth:`initialize` or :meth:`initialize_uniform`)."""
        return self._particles is not None

    @property
    def particles(self) -> NDArray[np.float64]:
        """Particles ``(n, 3)`` as ``[x, y, theta]`` (a copy)."""
        return self._require().copy()

    @property
    def log_weights(self) -> NDArray[np.float64]:
        """Normalised log-weights ``(n,)`` (a copy); ``-inf`` for particles outside the map."""
        self._require()
        return self._log_weights.copy()

    @property
    def ess(self) -> float:
        """Effective sample size of the current weights."""
        self._require()
        return effective_sample_size(self._log_weights)

    @property
    def belief(self) -> ParticleBelief:
        """The current belief, with histogram cell ``max(map.spacing)`` for its entropy.

        Returns
        -------
        ParticleBelief
            Its ``mean``, ``cov``, ``cov_trace`` and ``entropy`` are the
            filter's estimate (weighted mean with circular heading mean,
            weighted covariance, position-covariance trace in m^2, histogram
            entropy in nats).
        """
        p = self._require()
        if self._belief is None:
            self._belief = ParticleBelief(p.copy(), self._log_weights.copy(), cell=self._cell)
        return self._belief

    @property
    def events(self) -> FilterEvents:
        """Event counts since the last initialisation."""
        return FilterEvents(
            resampled=self._n_resampled,
            degenerate=self._n_degenerate,
            recovered=self._n_recovered,
            uniform_fills=self._n_uniform,
            dropped_readings=self._n_dropped,
        )

    @property
    def last_event(self) -> FilterEvent:
        """Most significant event since the last :meth:`predict` (or initialisation)."""
        return self._last_event

    def reseed(self, rng: RngLike) -> None:
        """Replace the filter's random generator (the simulator gives each run its own stream).

        Parameters
        ----------
        rng : numpy.random.Generator or int or None
            The new source of every random draw of the filter.
        """
        self._rng = as_generator(rng)

    # ------------------------------------------------------------------ initialisation
    def initialize(self, pose: ArrayLike, cov: ArrayLike | None = None) -> None:
        """Draw particles from a Gaussian around a pose, restricted to the map.

        Samples falling outside the map are redrawn, so all ``n`` particles
        start inside with equal weights (the prior is the Gaussian truncated
        to the map). Resets the event counts.

        Parameters
        ----------
        pose : array_like, shape (3,)
            Mean ``[x, y, theta]``, metres and radians; the position must be
            inside the map.
        cov : array_like, shape (3, 3), optional
            Symmetric positive semi-definite covariance (m^2, rad^2); ``None``
            is the paper's :data:`PAPER_P0` ``= diag(0.1^2, 0.1^2, (2 deg)^2)``.
            Zero variances are allowed (e.g. a known heading).

        Raises
        ------
        InvalidInputError
            Wrong shapes, non-finite values, a covariance that is not
            symmetric positive semi-definite, or a Gaussian with less than
            0.1 % of its mass inside the map.
        OutsideMapError
            The pose's position is outside the map.
        """
        mu = _as_pose(pose, "pose")
        c = PAPER_P0.copy() if cov is None else _as_cov(cov)
        if not bool(self._map.contains(mu[None, :2])[0]):
            (x0, x1), (y0, y1) = self._map.bounds
            raise OutsideMapError(
                f"pose position {mu[:2].tolist()} is outside the map x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}] m "
                "(or in a masked cell)"
            )
        parts, missing = self._gaussian_inside(mu, c, self._n)
        if missing:
            raise InvalidInputError(
                f"the initial Gaussian around {mu.tolist()} with covariance diagonal {np.diag(c).tolist()} puts "
                f"less than {_MIN_ACCEPT:.1%} of its samples inside the map; give a smaller cov"
            )
        self._start(parts)

    def initialize_uniform(self) -> None:
        """Spread particles uniformly over the valid map cells (global localisation).

        Positions are uniform over the union of valid cells (cells chosen with
        probability proportional to their area, so rectilinear grids are
        uniform too); headings uniform on ``[-pi, pi)``. Resets the event counts.
        """
        xy = self._uniform_xy(self._n)
        th = self._rng.uniform(-math.pi, math.pi, self._n)
        self._start(np.column_stack([xy, th]))

    # ------------------------------------------------------------------ the step
    def predict(self, omega: float, speed: float | None = None) -> None:
        """Propagate every particle one step through the motion model, with process noise.

        Starts a new step: :attr:`last_event` is reset. Particles that leave
        the map get log-weight ``-inf``; if all do, the filter recovers (see
        the module notes).

        Parameters
        ----------
        omega : float
            Commanded yaw rate, rad/s.
        speed : float, optional
            Forward speed for this step, m/s (>= 0), e.g. from odometry;
            default ``vehicle.speed``.

        Raises
        ------
        MagoptError
            The filter has not been initialised.
        InvalidInputError
            Non-finite ``omega`` or a bad ``speed``.
        """
        p = self._require()
        om = _real(omega, "omega")
        v = None
        if speed is not None:
            v = _real(speed, "speed")
            if v < 0:
                raise InvalidInputError(f"speed must be >= 0 m/s, got {speed!r}")
        self._last_event = FilterEvent.NONE
        veh = self._vehicle
        noise = self._rng.standard_normal((self._n, 3))
        new = np.empty_like(p)
        lw = np.empty(self._n)
        th = p[:, 2]
        grid = self._kernel_data.grid
        alive = _predict_kernel(
            p, np.cos(th), np.sin(th), noise, self._std_xy, self._std_th, om * veh.dt,
            (veh.speed if v is None else v) * veh.dt, grid.arrays, grid.has_mask, self._log_weights, new, lw,
        )  # fmt: skip
        if alive == self._n:
            self._commit(new, lw)
        elif alive > 0:
            self._commit(new, lw - _logsumexp(lw))
        else:
            # every particle left the map: recover around the motion-propagated estimate
            self._n_degenerate += 1
            good = ParticleBelief(new, self._log_weights)
            self._commit(self._recover(good.mean, good.cov), np.full(self._n, -math.log(self._n)))

    def update(self, z: float, heading: float | None = None) -> None:
        """Weight the particles by one scalar magnetometer reading; resample when needed.

        Parameters
        ----------
        z : float
            The reading, nT; must be finite.
        heading : float, optional
            Heading (rad) at which to evaluate the map's heading model for
            every particle (e.g. from a compass); default each particle's own
            heading. Ignored when the map has no heading model or
            ``use_heading`` is ``False``.

        Raises
        ------
        MagoptError
            The filter has not been initialised.
        InvalidInputError
            ``z`` is NaN or infinite, or ``heading`` is not a finite number.
        """
        self._require()
        zf = _real(z, "z (the magnetometer reading in nT)")
        hd = None if heading is None else _real(heading, "heading")

        def weigh(parts: NDArray[np.float64], prior: NDArray[np.float64]) -> NDArray[np.float64]:
            return self._weigh(zf, hd, parts, prior)

        parts = self._require()
        self._apply(weigh(parts, self._log_weights), weigh)

    def reweight(self, log_likelihood: ArrayLike) -> None:
        """Add a per-particle log-likelihood to the log-weights; resample when needed.

        The generic measurement step (:meth:`update` is this with the
        Gaussian magnetometer model). NaN entries count as impossible
        (``-inf``). If every weight becomes impossible, the filter recovers
        and the likelihood is dropped.

        Parameters
        ----------
        log_likelihood : array_like, shape (n,)
            ``log p(z | x_i)`` for each particle; ``+inf`` is not allowed.

        Raises
        ------
        MagoptError
            The filter has not been initialised.
        InvalidInputError
            Wrong shape or a ``+inf`` entry.
        """
        self._require()
        ll = np.asarray(log_likelihood, dtype=float)
        if ll.shape != (self._n,):
            raise InvalidInputError(f"log_likelihood must have shape ({self._n},), got {ll.shape}")
        if np.any(ll == math.inf):
            raise InvalidInputError("log_likelihood contains +inf")
        with np.errstate(invalid="ignore"):
            lw = self._log_weights + ll
        lw[np.isnan(lw)] = -math.inf
        self._apply(lw, None)

    # ------------------------------------------------------------------ internals
    @functools.cached_property
    def _kernel_data(self) -> _KernelData:
        """Lookup structures of the map for the compiled kernels (built on first use)."""
        m = self._map
        valid = m.valid
        cell_ok = valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:]
        heads = m.heading_tables if self._use_heading else None
        tables = (m.table,) if heads is None else (m.table, *heads)
        return _KernelData(
            grid=_Grid.of(m.x, m.y, cell_ok, not bool(np.all(valid))),
            tables=tuple(_Grid.of(t.bx, t.by, t.coef) for t in tables),
            shared_knots=all(np.array_equal(t.bx, m.table.bx) and np.array_equal(t.by, m.table.by) for t in tables),
        )

    def _require(self) -> NDArray[np.float64]:
        if self._particles is None:
            raise MagoptError(
                "the particle filter has no particles yet; call initialize(pose) or initialize_uniform() first"
            )
        return self._particles

    def _reset_events(self) -> None:
        self._n_resampled = 0
        self._n_degenerate = 0
        self._n_recovered = 0
        self._n_uniform = 0
        self._n_dropped = 0
        self._last_event = FilterEvent.NONE

    def _start(self, parts: NDArray[np.float64]) -> None:
        self._reset_events()
        self._commit(parts, np.full(self._n, -math.log(self._n)))

    def _commit(self, parts: NDArray[np.float64], log_weights: NDArray[np.float64]) -> None:
        self._particles = parts
        self._log_weights = log_weights
        self._belief = None

    def _mark(self, event: FilterEvent) -> None:
        if event > self._last_event:
            self._last_event = event

    def _weigh(
        self, z: float, heading: float | None, parts: NDArray[np.float64], prior: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Prior log-weights plus the Gaussian log-likelihood of reading ``z`` (``-inf`` outside the map)."""
        kd = self._kernel_data
        a = kd.tables[0]
        if len(kd.tables) == 1:
            mode, c, s, cth, sth = 0, a, a, _NO_HEADING, _NO_HEADING
        elif heading is None:
            mode, (c, s) = 1, kd.tables[1:]
            cth, sth = np.cos(parts[:, 2]), np.sin(parts[:, 2])
        else:
            mode, (c, s) = 2, kd.tables[1:]
            cth, sth = np.array([math.cos(heading)]), np.array([math.sin(heading)])
        out = np.empty(self._n)
        _weigh_kernel(
            parts, prior, z, 1.0 / self._sigma, self._log_norm, kd.grid.arrays, kd.grid.has_mask,
            a.arrays, c.arrays, s.arrays, kd.shared_knots, mode, cth, sth, out,
        )  # fmt: skip
        return out

    def _apply(
        self,
        lw: NDArray[np.float64],
        retry: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]] | None,
    ) -> None:
        """Commit new log-weights (recovering if all are ``-inf``) and resample when the ESS is low."""
        parts = self._require()
        if not bool(np.any(lw > -math.inf)):
            self._n_degenerate += 1
            good = ParticleBelief(parts, self._log_weights)
            parts = self._recover(good.mean, good.cov)
            flat = np.full(self._n, -math.log(self._n))
            lw = flat if retry is None else retry(parts, flat)
            if retry is None or not bool(np.any(lw > -math.inf)):
                self._n_dropped += 1
                lw = flat
        w = np.empty(self._n)
        log_tot, ess = _normalize_kernel(lw, w)
        if self._threshold >= 1.0 or ess < self._threshold * self._n:
            idx = np.empty(self._n, dtype=np.int64)
            _systematic_kernel(w, float(self._rng.random()), idx)
            self._n_resampled += 1
            self._mark(FilterEvent.RESAMPLED)
            self._commit(parts[idx], np.full(self._n, -math.log(self._n)))
        else:
            self._commit(parts, lw - log_tot)

    def _recover(self, mean: NDArray[np.float64], cov: NDArray[np.float64]) -> NDArray[np.float64]:
        c = self._inflation * (0.5 * (cov + cov.T) + self._floor)
        parts, missing = self._gaussian_inside(mean, c, self._n)
        if missing:
            self._n_uniform += 1
            fill = np.column_stack([self._uniform_xy(missing), self._rng.uniform(-math.pi, math.pi, missing)])
            parts = np.concatenate([parts, fill])
        self._n_recovered += 1
        self._mark(FilterEvent.RECOVERED)
        return parts

    def _gaussian_inside(
        self, mean: NDArray[np.float64], cov: NDArray[np.float64], n: int
    ) -> tuple[NDArray[np.float64], int]:
        """Draw N(mean, cov) samples inside the map, redrawing those outside; return (samples, n missing)."""
        lam, vec = np.linalg.eigh(cov)
        root = vec * np.sqrt(np.clip(lam, 0.0, None))
        chunks: list[NDArray[np.float64]] = []
        have = 0
        accept = 1.0
        drawn = 0
        for _ in range(_INIT_ROUNDS):
            need = n - have
            if need <= 0:
                break
            m = min(math.ceil(1.2 * need / max(accept, _MIN_ACCEPT)) + 8, 1000 * n)
            s = mean + self._rng.standard_normal((m, 3)) @ root.T
            ok = s[self._map.contains(s[:, :2])]
            drawn += m
            accept = max(ok.shape[0], 1) / m
            chunks.append(ok[:need])
            have += min(ok.shape[0], need)
            if have < n and drawn > 1000 * n:
                break
        out = np.concatenate(chunks) if chunks else np.zeros((0, 3))
        out[:, 2] = wrap_angle(out[:, 2])
        return out, n - out.shape[0]

    def _uniform_xy(self, n: int) -> NDArray[np.float64]:
        x = self._map.x
        y = self._map.y
        v = self._map.valid
        cell_ok = v[:-1, :-1] & v[1:, :-1] & v[:-1, 1:] & v[1:, 1:]
        area = np.diff(y)[:, None] * np.diff(x)[None, :] * cell_ok
        cdf = np.cumsum(area.ravel())
        cdf /= cdf[-1]
        k = np.minimum(np.searchsorted(cdf, self._rng.random(n), side="right"), cdf.size - 1)
        iy, ix = np.divmod(k, x.size - 1)
        uv = self._rng.random((n, 2))
        return np.column_stack([x[ix] + uv[:, 0] * (x[ix + 1] - x[ix]), y[iy] + uv[:, 1] * (y[iy + 1] - y[iy])])


@dataclass(frozen=True)
class _Grid:
    """A rectilinear cell grid prepared for the kernels: break points, O(1) cell lookup, payload.

    ``arrays`` is ``(bx, by, hint_x, hint_y, geo, payload)``: ``hint_*[k]`` is the cell holding
    the start of bucket ``k`` of ``4 * len(b)`` equal buckets over the axis, and ``geo`` is
    ``[bx[0], buckets per metre along x, by[0], buckets per metre along y]``. The payload is the
    cell-validity mask ``(ncy, ncx)`` of the node grid or the bicubic coefficients of a table.
    """

    arrays: tuple[NDArray[Any], ...]
    has_mask: bool = False

    @classmethod
    def of(
        cls, bx: NDArray[np.float64], by: NDArray[np.float64], payload: NDArray[Any], has_mask: bool = False
    ) -> _Grid:
        hx, gx = _hint(bx)
        hy, gy = _hint(by)
        geo = np.array([bx[0], gx, by[0], gy])
        arrs = (np.ascontiguousarray(bx, dtype=float), np.ascontiguousarray(by, dtype=float), hx, hy, geo)
        return cls((*arrs, np.ascontiguousarray(payload)), has_mask)


@dataclass(frozen=True)
class _KernelData:
    grid: _Grid  # node grid with the cell-validity mask
    tables: tuple[_Grid, ...]  # anomaly (+ heading cos, sin) bicubic tables
    shared_knots: bool  # all tables have the anomaly table's knots


def _hint(b: NDArray[np.float64]) -> tuple[NDArray[np.int64], float]:
    m = 4 * b.size
    per_m = m / float(b[-1] - b[0])
    starts = b[0] + np.arange(m + 1) / per_m
    hint = np.clip(np.searchsorted(b, starts, side="right") - 1, 0, b.size - 2)
    return hint.astype(np.int64), per_m


# ---------------------------------------------------------------------------- compiled kernels
@numba.njit(cache=True, nogil=True)
def _locate(b, hint, b0, per_m, p):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    # i with b[i] <= p < b[i + 1], clipped to [0, len(b) - 2]; O(1) on any rectilinear axis
    k = int((p - b0) * per_m) if p > b0 else 0
    if k >= hint.shape[0]:
        k = hint.shape[0] - 1
    i = hint[k]
    last = b.shape[0] - 2
    while i < last and b[i + 1] <= p:
        i += 1
    while i > 0 and b[i] > p:
        i -= 1
    return i


@numba.njit(cache=True, nogil=True)
def _valid_cell(xg, yg, hx, hy, geo, cell_ok, px, py):  # type: ignore[no-untyped-def]  # pragma: no cover
    # the mask part of MagneticMap.contains, for a point already inside the node bounds
    return cell_ok[_locate(yg, hy, geo[2], geo[3], py), _locate(xg, hx, geo[0], geo[1], px)]


@numba.njit(cache=True, nogil=True)
def _bicubic(bx, by, hx, hy, geo, coef, px, py):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    i = _locate(bx, hx, geo[0], geo[1], px)
    j = _locate(by, hy, geo[2], geo[3], py)
    u = (px - bx[i]) / (bx[i + 1] - bx[i])
    v = (py - by[j]) / (by[j + 1] - by[j])
    return _poly(coef, i, j, u, v)


@numba.njit(cache=True, nogil=True)
def _poly(coef, i, j, u, v):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    c = coef[i, j]
    q0 = ((c[0, 3] * v + c[0, 2]) * v + c[0, 1]) * v + c[0, 0]
    q1 = ((c[1, 3] * v + c[1, 2]) * v + c[1, 1]) * v + c[1, 0]
    q2 = ((c[2, 3] * v + c[2, 2]) * v + c[2, 1]) * v + c[2, 0]
    q3 = ((c[3, 3] * v + c[3, 2]) * v + c[3, 1]) * v + c[3, 0]
    return ((q3 * u + q2) * u + q1) * u + q0


@numba.njit(cache=True, nogil=True)
def _predict_kernel(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    p, cth, sth, noise, std_xy, std_th, om_dt, v_dt, grid, has_mask, lw_in, out, lw_out
):
    # the unicycle step of magopt.estimation.vehicle.Unicycle.step with noise * [std_xy, std_xy, std_th], heading
    # wrapped; cth, sth = cos, sin of the headings (numpy's SIMD trig beats scalar calls in the loop)
    xg, yg, hx, hy, geo, cell_ok = grid  # unpacked once: tuples inside the loop cost refcounting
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
        # inside the node bounds (edges included) and in a valid cell: MagneticMap.contains
        ok = lw_in[k] > -np.inf and x >= xg[0] and x <= xg[-1] and y >= yg[0] and y <= yg[-1]
        if ok and has_mask:
            ok = _valid_cell(xg, yg, hx, hy, geo, cell_ok, x, y)
        if ok:
            lw_out[k] = lw_in[k]
            alive += 1
        else:
            lw_out[k] = -np.inf
    return alive


@numba.njit(cache=True, nogil=True)
def _weigh_kernel(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    p, lw_in, z, inv_sigma, log_norm, grid, has_mask, tab_a, tab_c, tab_s, shared, mode, cth, sth, lw_out
):
    # lw_out = lw_in + log N(z; h(x), sigma^2); h = anomaly (+ heading model: mode 1 at the particle
    # headings, cos/sin in cth[k], sth[k]; mode 2 at one given heading, cth[0], sth[0]);
    # shared: the three tables have the same knots
    xg, yg, ghx, ghy, ggeo, cell_ok = grid
    abx, aby, ahx, ahy, ageo, acoef = tab_a
    cbx, cby, chx, chy, cgeo, ccoef = tab_c
    sbx, sby, shx, shy, sgeo, scoef = tab_s
    for k in range(p.shape[0]):
        px = p[k, 0]
        py = p[k, 1]
        ok = lw_in[k] > -np.inf and px >= xg[0] and px <= xg[-1] and py >= yg[0] and py <= yg[-1]
        if ok and has_mask:
            ok = _valid_cell(xg, yg, ghx, ghy, ggeo, cell_ok, px, py)
        if not ok:
            lw_out[k] = -np.inf
            continue
        # (helpers taking many arrays are not inlined and cost more than the arithmetic: locate here)
        i = _locate(abx, ahx, ageo[0], ageo[1], px)
        j = _locate(aby, ahy, ageo[2], ageo[3], py)
        u = (px - abx[i]) / (abx[i + 1] - abx[i])
        v = (py - aby[j]) / (aby[j + 1] - aby[j])
        h = _poly(acoef, i, j, u, v)
        if mode > 0:
            q = k if mode == 1 else 0
            if shared:
                hc = _poly(ccoef, i, j, u, v)
                hs = _poly(scoef, i, j, u, v)
            else:
                hc = _bicubic(cbx, cby, chx, chy, cgeo, ccoef, px, py)
                hs = _bicubic(sbx, sby, shx, shy, sgeo, scoef, px, py)
            h += hc * cth[q] + hs * sth[q]
        r = (z - h) * inv_sigma
        val = lw_in[k] - 0.5 * r * r - log_norm
        lw_out[k] = val if val > -np.inf else -np.inf  # NaN (or overflow) -> impossible


@numba.njit(cache=True, nogil=True)
def _normalize_kernel(lw, w):  # type: ignore[no-untyped-def]  # pragma: no cover
    # w = normalised weights; returns (logsumexp(lw), 1 / sum w^2); lw must have a finite entry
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
def _systematic_kernel(w, u, idx):  # type: ignore[no-untyped-def]  # pragma: no cover
    # pointers (u + k) / n * sum(w); particle j takes those in [C_{j-1}, C_j); never a zero-weight particle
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


def _logsumexp(lw: NDArray[np.float64]) -> float:
    mx = float(np.max(lw))
    return mx + math.log(float(np.sum(np.exp(lw - mx))))


def _as_pose(pose: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(pose, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be [x, y, theta] (shape (3,)), got {pose!r}") from None
    if arr.shape != (3,):
        raise InvalidInputError(f"{name} must have shape (3,) as [x, y, theta], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite, got {arr.tolist()}")
    return as_poses(arr, name)[0].copy()


def _as_cov(cov: ArrayLike) -> NDArray[np.float64]:
    c = np.asarray(cov, dtype=float)
    if c.shape != (3, 3):
        raise InvalidInputError(f"cov must have shape (3, 3) (m^2, rad^2), got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise InvalidInputError("cov must be finite")
    scale = max(float(np.max(np.abs(c))), 1e-300)
    if not np.allclose(c, c.T, rtol=1e-9, atol=1e-12 * scale):
        raise InvalidInputError(f"cov must be symmetric, got {c.tolist()}")
    lam = np.linalg.eigvalsh(0.5 * (c + c.T))
    if float(lam[0]) < -1e-9 * scale:
        raise InvalidInputError(f"cov must be positive semi-definite; its smallest eigenvalue is {float(lam[0]):g}")
    return 0.5 * (c + c.T)

