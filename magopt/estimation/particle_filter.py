"""Particle filter for magnetic-anomaly localisation (Thrun's mechanisation, in log space).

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
   table 4.4 (:func:`magopt.estimation.resample.systematic_resample`), whenever
   the effective sample size falls below ``resample_threshold * n``
   (``resample_threshold=1`` resamples after every update, which is Thrun's
   plain algorithm).

Weights live in log space and are renormalised with a log-sum-exp after every
update, so adding a constant to every log-weight changes nothing.

The grid is the support of the belief; masked cells are unknown field
---------------------------------------------------------------------
A particle outside the grid's bounds cannot be explained by the map; it gets
log-weight ``-inf`` as soon as it leaves (in :meth:`ParticleFilter.predict`)
and keeps it until it is resampled away. A masked cell (no survey reading was
near it) is different: the vehicle can be there (the edge of the surveyed
strip, an unsurveyed doorway), only the field is unknown. With
``off_map="prior"`` (the default) a particle in a masked cell is weighed by
the field prior :class:`~magopt.estimation.likelihood.FieldPrior`, ``N(z;
mu_f, s_f^2 + sigma^2)`` with ``mu_f``, ``s_f^2`` the mean and variance of the
map's valid node values: no tuning constant, and such a particle loses to any
particle the map explains and survives when none does, so the filter does not
collapse at masked edges. Every update that weighs particles this way is
counted (``events.off_map``, step event ``OFF_MAP``). ``off_map="impossible"``
gives masked cells log-weight ``-inf`` too (the rule before; a true vehicle in
a masked cell then kills every particle near it). The bounds stay hard because
the prior there is worse than nothing (measured: on maps built from robot logs
the field prior outside the grid let clouds slide off the map wherever the
map's error exceeded about 2.7 sigma, 0.17 m -> 1.6 m RMSE on a held-out run).

Particles are *drawn* inside the support: :meth:`~ParticleFilter.initialize`
redraws samples of its Gaussian that fall outside it (outside the bounds, and
with ``off_map="impossible"`` in masked cells), and
:meth:`~ParticleFilter.initialize_uniform` samples valid cells only.

Map uncertainty
---------------
A map built from a survey knows its field only to a standard error
``sigma_map(x)`` (:attr:`magopt.maps.grid.MagneticMap.std`, filled by
:func:`magopt.maps.survey.build_map`). With ``map_std=True`` the likelihood
variance is ``sigma^2 + sigma_map(x)^2``, ``sigma_map`` interpolated
bilinearly between the nodes (:meth:`~magopt.maps.grid.MagneticMap.value_std`):
where the map is uncertain a reading counts for less.

Degenerate weights and recovery
-------------------------------
When every log-weight is ``-inf`` (or NaN) — all particles left the map in a
predict, or a reading is impossible for every particle — the filter does not
crash and never returns a NaN estimate. It counts a *degenerate* event and
*recovers* with the rule of :mod:`magopt.estimation.filtering` (shared with the
grid filter): ``n`` new particles are drawn from
``N(mu, k (C + diag(dx^2, dy^2, theta0^2)))`` restricted to the map, ``mu`` and
``C`` the weighted mean and covariance of the *last good belief* (for a
predict, the previous particles moved by the motion model, ignoring the map;
for an update, the belief before the reading), ``k = recovery_inflation``
(default 4, i.e. twice the standard deviation) and ``(dx, dy)`` the map
spacing. If too few samples land inside the map (its centre is far outside),
the remainder is drawn uniformly over the valid map cells (a global
re-localisation, counted in ``uniform_fills``). After recovering in an update
the same reading is applied once more to the new particles; if it is still
impossible for all of them it is dropped (counted in ``dropped_readings``) and
the recovered particles keep equal weights.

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

import math
import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate
from magopt._resources import check_memory
from magopt.errors import InvalidInputError, MagoptWarning, OutsideMapError
from magopt.estimation._particle_core import ParticleFilterCore
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.filtering import PAPER_P0, EventLog, FilterEvent, FilterEvents
from magopt.estimation.likelihood import OFF_MAP_POLICIES, check_map_std
from magopt.estimation.map_sampling import MIN_ACCEPT, gaussian_in_map, in_support, uniform_in_map
from magopt.estimation.resample import effective_sample_size
from magopt.estimation.vehicle import Unicycle
from magopt.maps.grid import MagneticMap
from magopt.rng import RngLike, as_generator

__all__ = ["OFF_MAP_POLICIES", "PAPER_P0", "ParticleFilter"]

Array = NDArray[np.float64]
_NO_STD = np.zeros((0, 0))
# arguments of the step taken as they come when they are plain floats (the closed loop passes these);
# anything else goes through the full checks of magopt._validate
_FLOATS = (float, np.float64)
# issue 13: bytes per particle while a filter runs (poses, weights, resampling and proposal copies), and the
# count below which a warning says the filter cannot represent its uncertainty
_BYTES_PER_PARTICLE = 160
_FEW_PARTICLES = 10


class ParticleFilter(ParticleFilterCore):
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
    off_map : {"prior", "impossible"}
        Particles in masked cells: weighed by the field prior (default) or
        impossible (see the module notes).
    map_std : bool
        Add the map's per-node standard error to the sensor variance
        (``sigma^2 + sigma_map(x)^2``); the map must carry one
        (:attr:`~magopt.maps.grid.MagneticMap.has_std`).

    Raises
    ------
    InvalidInputError
        A parameter out of range or of the wrong type, or ``map_std=True`` on
        a map without a standard-error grid.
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
        off_map: str = "prior",
        map_std: bool = False,
    ) -> None:
        if not isinstance(map, MagneticMap):
            raise InvalidInputError(f"map must be a MagneticMap, got {type(map).__name__}")
        if not isinstance(vehicle, Unicycle):
            raise InvalidInputError(f"vehicle must be a Unicycle, got {type(vehicle).__name__}")
        self._n = _validate.integer("n", n, 1)
        # --- issue 13: refuse what cannot fit, warn on a degenerate filter
        check_memory(f"a particle filter of {self._n} particles", _BYTES_PER_PARTICLE * self._n,
                     hint="use fewer particles")
        if self._n < _FEW_PARTICLES:
            warnings.warn(
                f"a particle filter of {self._n} particle{'s' if self._n > 1 else ''} cannot represent its own "
                "uncertainty: tr(P) and the entropy are (near) zero whatever the error; use hundreds of particles",
                MagoptWarning, stacklevel=2,
            )
        # --- end issue 13
        s = _validate.positive("sigma (the magnetometer noise in nT)", sigma)
        thr = _validate.finite("resample_threshold", resample_threshold, low=0.0, high=1.0)
        use_heading = _validate.flag("use_heading", use_heading)
        k = _validate.finite("recovery_inflation", recovery_inflation, low=1.0)
        self._off_map = _validate.choice("off_map", off_map, OFF_MAP_POLICIES)
        self._std = np.ascontiguousarray(map.std, dtype=np.float64) if check_map_std(map, map_std) else _NO_STD
        self._map = map
        self._vehicle = vehicle
        self._sigma = s
        self._rng = as_generator(rng)
        self._threshold = thr
        self._use_heading = use_heading and map.has_heading_model
        self._inflation = k
        self._log_norm = math.log(s * math.sqrt(2.0 * math.pi))
        self._cell = max(map.spacing)
        std = vehicle.noise_std
        self._std_xy = float(std[0])
        self._std_th = float(std[2])
        self._dt = vehicle.dt
        self._v_dt = vehicle.speed * vehicle.dt  # the step length at the vehicle's speed, m
        self._particles: NDArray[np.float64] | None = None
        self._log_weights: NDArray[np.float64] = np.zeros(0)
        self._trig: Array | None = None  # [cos, sin] of the headings (N, 2), kept from step to step
        # (weights (N,), [mean (3), row-major cov (9)]) from the compiled resampling step
        self._moments: tuple[Array, Array] | None = None
        # a predict not applied yet (noise, heading change, distance): run with the next update's weighing in one
        # compiled loop, or on its own (_flush) before anything else reads or draws
        self._pending: tuple[Array, float, float] | None = None
        self._belief: ParticleBelief | None = None
        self._log = EventLog()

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
    def off_map(self) -> str:
        """What happens to particles in masked cells: ``"prior"`` or ``"impossible"``."""
        return self._off_map

    @property
    def uses_map_std(self) -> bool:
        """Whether the likelihood variance includes the map's standard error."""
        return self._std.size > 0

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
            if self._moments is not None:
                # the filter never changes committed arrays in place, so the belief can share them
                w, mom = self._moments
                self._belief = ParticleBelief.from_moments(
                    p, self._log_weights, w, mom[:3], mom[3:].reshape(3, 3), cell=self._cell
                )
            else:
                self._belief = ParticleBelief(p.copy(), self._log_weights.copy(), cell=self._cell)
        return self._belief

    @property
    def events(self) -> FilterEvents:
        """Event counts since the last initialisation."""
        self._flush()
        return self._log.events

    @property
    def last_event(self) -> FilterEvent:
        """Most significant event since the last :meth:`predict` (or initialisation)."""
        self._flush()
        return self._log.last

    def reseed(self, rng: RngLike) -> None:
        """Replace the filter's random generator (the simulator gives each run its own stream).

        Parameters
        ----------
        rng : numpy.random.Generator or int or None
            The new source of every random draw of the filter.
        """
        self._flush()  # a pending predict's recovery draws from the old generator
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
            inside the map (with ``off_map="prior"`` a masked cell will do).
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
        self._flush()
        mu = _validate.pose("pose", pose)
        c = PAPER_P0.copy() if cov is None else _validate.covariance("cov", cov, 3)
        if not bool(in_support(self._map, mu[None, :2], self._keep_masked)[0]):
            (x0, x1), (y0, y1) = self._map.bounds
            raise OutsideMapError(
                f"pose position {mu[:2].tolist()} is outside the map x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}] m"
                + (" (or in a masked cell; off_map='prior' allows those)" if self._off_map == "impossible" else "")
            )
        parts, missing = gaussian_in_map(self._map, mu, c, self._n, self._rng, bounds_only=self._keep_masked)
        if missing:
            raise InvalidInputError(
                f"the initial Gaussian around {mu.tolist()} with covariance diagonal {np.diag(c).tolist()} puts "
                f"less than {MIN_ACCEPT:.1%} of its samples inside the map; give a smaller cov"
            )
        self._start(parts)

    def initialize_uniform(self) -> None:
        """Spread particles uniformly over the valid map cells (global localisation).

        Positions are uniform over the union of valid cells (cells chosen with
        probability proportional to their area, so rectilinear grids are
        uniform too); headings uniform on ``[-pi, pi)``. Resets the event counts.
        """
        self._flush()
        xy = uniform_in_map(self._map, self._n, self._rng)
        th = self._rng.uniform(-math.pi, math.pi, self._n)
        self._start(np.column_stack([xy, th]))

    # ------------------------------------------------------------------ the step
    # (the hot path of every closed loop: plain-float arguments are taken without the full checks, the
    # map's kernel arguments are collected once, and each step is two compiled calls plus the resampling)
    def predict(self, omega: float, speed: float | None = None) -> None:
        """Propagate every particle one step through the motion model, with process noise.

        Starts a new step: :attr:`last_event` is reset. Particles that leave
        the map get log-weight ``-inf``; if all do, the filter recovers (see
        the module notes). The process noise is drawn here; the move itself runs
        with the next :meth:`update` (one compiled loop moves and weighs), or as
        soon as anything reads the filter, with the results of an immediate move
        (:mod:`magopt.estimation._particle_core`).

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
        if self._particles is None:
            self._require()
        if not (omega.__class__ in _FLOATS and -math.inf < omega < math.inf):
            omega = _validate.finite("omega", omega)
        if speed is None:
            v_dt = self._v_dt
        elif speed.__class__ in _FLOATS and 0.0 <= speed < math.inf:
            v_dt = speed * self._dt
        else:
            v_dt = _validate.nonneg("speed (m/s)", speed) * self._dt
        self._flush()
        self._log.new_step()
        # the draws now (the stream's order), the move with the next update's weighing (or on its own, _flush)
        self._pending = (self._rng.standard_normal((self._n, 3)), omega * self._dt, v_dt)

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
        if self._particles is None:
            self._require()
        if not (z.__class__ in _FLOATS and -math.inf < z < math.inf):
            z = _validate.finite("z (the magnetometer reading in nT)", z)
        if heading is not None:
            heading = _validate.finite("heading", heading)
        if self._pending is not None and self._kernel_data.shared_knots:
            parts, lw, floored, possible = self._move_and_weigh(z, heading)
        else:
            parts = self._require()  # (applies a pending predict on its own)
            lw, floored, possible = self._weigh(z, heading, parts, self._log_weights)
        if possible:
            self._finish(parts, lw)
        else:
            floored = self._degenerate(z, heading)
        if floored:
            self._log.count("off_map", FilterEvent.OFF_MAP)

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
        parts = self._require()
        ll = np.asarray(log_likelihood, dtype=float)
        if ll.shape != (self._n,):
            raise InvalidInputError(f"log_likelihood must have shape ({self._n},), got {ll.shape}")
        if np.any(ll == math.inf):
            raise InvalidInputError("log_likelihood contains +inf")
        with np.errstate(invalid="ignore"):
            lw = self._log_weights + ll
        lw[np.isnan(lw)] = -math.inf
        if bool(np.any(lw > -math.inf)):
            self._finish(parts, lw)
        else:
            self._degenerate(None, None)
