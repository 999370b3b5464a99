"""The particle filter's state and its compiled step, behind :class:`~magopt.estimation.particle_filter.ParticleFilter`.

The public filter (:mod:`magopt.estimation.particle_filter`: the algorithm, the map support,
recovery) validates its arguments; this base holds what a step runs: the map's kernel arguments
(collected once per filter), the pending predict, the compiled calls and the commit of their
results.

The step's hot path: :meth:`~magopt.estimation.particle_filter.ParticleFilter.predict` only draws
the process noise and keeps it (``_pending``); the next
:meth:`~magopt.estimation.particle_filter.ParticleFilter.update` moves and weighs the particles in
one compiled loop (:func:`~magopt.estimation._particle_kernels.move_weigh_kernel`) and ends with one
compiled normalise / resample / moments pass
(:func:`~magopt.estimation.resample.resample_step_kernel`). Anything else that reads the particles,
the events or draws from the generator first applies a pending predict on its own
(:meth:`ParticleFilterCore._flush`), so every draw of the stream and every result is the one of a
predict applied at once: the same numbers when every particle stays possible in the move; when some
leave the map, the log-weights differ by round-off only (the fused loop weighs the move's
log-weights without renormalising them, the final normalisation does; measured differences
~1e-14); when all leave, the filter recovers and weighs the new particles, as apart.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magopt.errors import MagoptError
from magopt.estimation import _particle_kernels as pk
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.filtering import EventLog, FilterEvent, recovery_covariance
from magopt.estimation.likelihood import FieldPrior
from magopt.estimation.map_sampling import gaussian_in_map, uniform_in_map
from magopt.estimation.resample import logsumexp, resample_step_kernel
from magopt.maps.grid import MagneticMap

__all__ = ["ParticleFilterCore"]

Array = NDArray[np.float64]
_NO_HEADING = np.zeros((1, 2))
_NO_TRIG = np.zeros((0, 2))
_E1, _E3 = np.zeros(0), np.zeros((0, 3))  # outputs of a move the weighing alone does not write


class ParticleFilterCore:
    """State and compiled step of a particle filter.

    The base of :class:`~magopt.estimation.particle_filter.ParticleFilter`, whose constructor
    sets every attribute.
    """

    _map: MagneticMap
    _n: int
    _sigma: float
    _log_norm: float
    _std: Array
    _off_map: str
    _use_heading: bool
    _threshold: float
    _inflation: float
    _rng: np.random.Generator
    _std_xy: float
    _std_th: float
    _dt: float
    _v_dt: float
    _particles: Array | None
    _log_weights: Array
    _trig: Array | None
    _moments: tuple[Array, Array] | None
    _pending: tuple[Array, float, float] | None
    _belief: ParticleBelief | None
    _log: EventLog

    @functools.cached_property
    def field_prior(self) -> FieldPrior:
        """The field prior weighing particles in masked cells (mean nT, variance nT^2)."""
        return FieldPrior.of(self._map, self._use_heading)

    # ------------------------------------------------------------------ internals
    @functools.cached_property
    def _kernel_data(self) -> pk.KernelData:
        """The map's arrays for the compiled kernels (collected on first use)."""
        return pk.KernelData.of(self._map, self._use_heading)

    @functools.cached_property
    def _predict_args(self) -> tuple[Any, ...]:
        """The map's arguments of :func:`~magopt.estimation._particle_kernels.predict_kernel`."""
        return self._kernel_data.predict_args(self._keep_masked)

    @functools.cached_property
    def _weigh_args(self) -> tuple[Any, ...]:
        """The filter's constant arguments of :func:`~magopt.estimation._particle_kernels.weigh_kernel`."""
        return self._kernel_data.weigh_args(1.0 / self._sigma, self._log_norm, self._std, self.field_prior.var)

    @functools.cached_property
    def _mode(self) -> int:
        """The heading mode of the weighing without a given heading: 0 no heading model, 1 each particle's heading."""
        return 1 if self._kernel_data.heading else 0

    @functools.cached_property
    def _needs_floor(self) -> bool:
        """Whether the update weighs particles in masked cells by the field prior (masked map, ``off_map="prior"``)."""
        return self._keep_masked and self._kernel_data.masked

    @property
    def _keep_masked(self) -> bool:
        return self._off_map == "prior"

    def _require(self) -> NDArray[np.float64]:
        if self._particles is None:
            raise MagoptError(
                "the particle filter has no particles yet; call initialize(pose) or initialize_uniform() first"
            )
        if self._pending is not None:
            self._flush()
        return self._particles

    def _flush(self) -> None:
        """Apply a pending predict on its own (:func:`~magopt.estimation._particle_kernels.predict_kernel`)."""
        if self._pending is None:
            return
        noise, om_dt, v_dt = self._pending
        self._pending = None
        p = self._particles
        if p is None:  # pragma: no cover - a predict needs particles
            raise MagoptError("internal: a pending predict without particles")
        n = self._n
        new = np.empty((n, 3))
        trig = np.empty((n, 2))
        lw = np.empty(n)
        trig_in = self._trig
        alive = pk.predict_kernel(
            p, _NO_TRIG if trig_in is None else trig_in, noise, self._std_xy, self._std_th, om_dt, v_dt,
            self._log_weights, new, trig, lw, *self._predict_args,
        )  # fmt: skip
        self._moved(new, lw, trig, alive)

    def _moved(self, new: Array, lw: Array, trig: Array, alive: int) -> None:
        """Commit moved particles: renormalise when some left the map, recover when all did."""
        if alive == self._n:
            self._commit(new, lw, trig)
        elif alive > 0:
            self._commit(new, lw - logsumexp(lw), trig)
        else:
            # every particle left the map: recover around the motion-propagated estimate
            self._log.count("degenerate")
            good = ParticleBelief(new, self._log_weights)
            self._commit(self._recover(good.mean, good.cov), np.full(self._n, -math.log(self._n)))

    def _move_and_weigh(self, z: float, heading: float | None) -> tuple[Array, Array, int, int]:
        """Apply the pending predict and weigh reading ``z`` in one compiled loop.

        Returns the particles, their log-weights with the reading (up to a constant), how many
        were in masked cells and how many are possible (as :meth:`_flush` then :meth:`_weigh`).
        """
        if self._pending is None or self._particles is None:  # pragma: no cover - update checks
            raise MagoptError("internal: no pending predict to apply")
        noise, om_dt, v_dt = self._pending
        self._pending = None
        p = self._particles
        n = self._n
        trig_in = self._trig if self._trig is not None else pk.heading_trig(p)
        new = np.empty((n, 3))
        trig = np.empty((n, 2))
        lw_pred = np.empty(n)
        out = np.empty(n)
        mode = self._mode if heading is None or not self._mode else 2
        fixed = _NO_HEADING if heading is None else np.array([[math.cos(heading), math.sin(heading)]])
        floor = self.field_prior.log_likelihood(z, self._sigma) if self._needs_floor else -math.inf
        alive, floored, possible = pk.move_weigh_kernel(
            True, p, trig_in, noise, self._std_xy, self._std_th, om_dt, v_dt, self._log_weights, new, trig, lw_pred,
            self._predict_args[0], out, z, floor, mode, fixed, pk._NO_HEADS, *self._weigh_args,
        )  # fmt: skip
        if alive == 0:  # every particle left the map: recover, weigh the new particles
            self._moved(new, lw_pred, trig, alive)
            parts = self._require()
            return (parts, *self._weigh(z, heading, parts, self._log_weights))
        # with some particles gone, lw_pred is not renormalised (out is the renormalised weighing plus a
        # constant, which _finish normalises away; a belief before the reading normalises its own weights)
        self._commit(new, lw_pred, trig)
        return new, out, floored, possible

    def _start(self, parts: NDArray[np.float64]) -> None:
        self._log.reset()
        self._commit(parts, np.full(self._n, -math.log(self._n)))

    def _commit(
        self, parts: Array, lw: Array, trig: Array | None = None, moments: tuple[Array, Array] | None = None
    ) -> None:
        self._particles = parts
        self._log_weights = lw
        self._trig = trig
        self._moments = moments
        self._belief = None

    def _trig_of(self, parts: Array) -> Array:
        """``[cos, sin]`` of the headings of ``parts`` (N, 2): kept ones for the committed particles."""
        return self._trig if parts is self._particles and self._trig is not None else pk.heading_trig(parts)

    def _weigh(self, z: float, heading: float | None, parts: Array, prior: Array) -> tuple[Array, int, int]:
        """Weigh ``parts`` by reading ``z``: prior plus log-likelihood, the counts in masked cells and possible."""
        kd = self._kernel_data
        mode = self._mode if heading is None or not self._mode else 2
        trig = self._trig_of(parts) if mode == 1 else _NO_TRIG
        fixed = _NO_HEADING if heading is None else np.array([[math.cos(heading), math.sin(heading)]])
        out = np.empty(self._n)
        # the floor only matters in masked cells (the kernel never reads it on a map without them)
        floor = self.field_prior.log_likelihood(z, self._sigma) if self._needs_floor else -math.inf
        heads = pk._NO_HEADS if kd.shared_knots else kd.heading_values(parts)
        _, floored, possible = pk.move_weigh_kernel(
            False, parts, trig, _E3, 0.0, 0.0, 0.0, 0.0, prior, _E3, _NO_TRIG, _E1, False, out, z, floor,
            mode, fixed, heads, *self._weigh_args,
        )  # fmt: skip
        return out, floored, possible

    def _finish(self, parts: Array, lw: Array) -> None:
        """Commit new log-weights (at least one finite).

        Normalise, resample when the ESS is low, and the belief's moments, in one compiled pass
        (:func:`~magopt.estimation.resample.resample_step_kernel`).
        """
        n = self._n
        trig = self._trig if parts is self._particles and self._trig is not None else pk.heading_trig(parts)
        p_out = np.empty((n, 3))
        trig_out = np.empty((n, 2))
        lw_out = np.empty(n)
        w = np.empty(n)
        mom = np.empty(12)
        thr = self._threshold
        # the offset is drawn only when it is used (-1: not drawn; the kernel returns 2 when it is due)
        done = resample_step_kernel(parts, trig, lw, self._rng.random() if thr >= 1.0 else -1.0, thr, p_out,
                                    trig_out, lw_out, w, mom)  # fmt: skip
        if done == 2:
            done = resample_step_kernel(parts, trig, lw, self._rng.random(), thr, p_out, trig_out, lw_out, w, mom)
        if done:
            parts, trig = p_out, trig_out
            self._log.count("resampled", FilterEvent.RESAMPLED)
        # _commit, written out (the hot path)
        self._particles = parts
        self._log_weights = lw_out
        self._trig = trig
        self._moments = (w, mom)
        self._belief = None

    def _degenerate(self, z: float | None, heading: float | None) -> int:
        """Every weight impossible after a reading: recover, apply reading ``z`` once more (``None``: drop it).

        Returns the number of recovered particles the reading weighed in masked cells.
        """
        self._log.count("degenerate")
        good = ParticleBelief(self._require(), self._log_weights)
        parts = self._recover(good.mean, good.cov)
        flat = np.full(self._n, -math.log(self._n))
        lw, floored, possible = (flat, 0, 0) if z is None else self._weigh(z, heading, parts, flat)
        if not possible:
            self._log.count("dropped_readings")
            lw = flat
        self._finish(parts, lw)
        return floored

    def _recover(self, mean: NDArray[np.float64], cov: NDArray[np.float64]) -> NDArray[np.float64]:
        """Re-spread the particles around the last good estimate (the shared recovery rule)."""
        c = recovery_covariance(cov, self._map.spacing, self._inflation)
        parts, missing = gaussian_in_map(self._map, mean, c, self._n, self._rng)  # re-localise on valid cells
        if missing:
            self._log.count("uniform_fills")
            xy = uniform_in_map(self._map, missing, self._rng)
            parts = np.concatenate([parts, np.column_stack([xy, self._rng.uniform(-math.pi, math.pi, missing)])])
        self._log.count("recovered", FilterEvent.RECOVERED)
        return parts
