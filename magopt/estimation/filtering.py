r"""What every filter shares: the :class:`Filter` protocol, its events and the recovery rule.

A *filter* keeps a belief over the pose ``[x, y, theta]`` on a magnetic map and
moves it through one step of the closed loop: :meth:`Filter.predict` with the
applied yaw rate, then :meth:`Filter.update` with a scalar magnetometer reading.
:class:`~magopt.estimation.particle_filter.ParticleFilter` and
:class:`~magopt.estimation.grid_filter.GridFilter` both satisfy the protocol;
:func:`magopt.testing.check_filter` is the contract a new filter must pass.

Events
------
What happened to the belief in a step is one :class:`FilterEvent`, the most
significant of the step, ordered ``NONE < OFF_MAP < RESAMPLED < TRUNCATED < RECOVERED``;
the counts since the last initialisation are one :class:`FilterEvents` (a field
a filter never produces stays 0). A filter keeps both in an :class:`EventLog`.

Recovery from degenerate weights
--------------------------------
When no probability is left (every particle or cell left the map, or a reading
is impossible everywhere) a filter counts a *degenerate* event and *recovers*:
it re-spreads the belief as the Gaussian

.. math::

    \mathcal{N}\big(\mu,\; k\,(C + \mathrm{diag}(\Delta x^2, \Delta y^2, \theta_0^2))\big)

around the mean ``mu`` and covariance ``C`` of the last good belief, with
``k`` the filter's ``recovery_inflation``, ``(dx, dy)`` its cell (so the floor
means one cell on any map scale) and ``theta0 = 2 deg`` (:func:`recovery_covariance`),
restricted to the map; when that Gaussian puts too little mass inside the map
the rest is filled uniformly over the valid map (``uniform_fills``).

Examples
--------
>>> FilterEvent.RESAMPLED < FilterEvent.TRUNCATED < FilterEvent.RECOVERED
True
>>> log = EventLog()
>>> log.count("truncations", FilterEvent.TRUNCATED)
>>> log.last.name, log.events.truncations
('TRUNCATED', 1)
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.estimation.belief import Belief
from magopt.rng import RngLike

__all__ = [
    "PAPER_P0",
    "RECOVERY_THETA0",
    "EventLog",
    "Filter",
    "FilterEvent",
    "FilterEvents",
    "recovery_covariance",
]

#: The paper's initial covariance ``diag(0.1^2, 0.1^2, deg2rad(2)^2)`` (m^2, m^2, rad^2), the
#: default of every filter's ``initialize``. It is sized for the paper's lab map; pass ``cov=``
#: on maps of another scale.
PAPER_P0: NDArray[np.float64] = np.diag([0.1**2, 0.1**2, math.radians(2.0) ** 2])
PAPER_P0.flags.writeable = False

#: Heading floor of the recovery covariance, rad (the heading standard deviation of the paper's P0).
RECOVERY_THETA0 = math.radians(2.0)


class FilterEvent(enum.IntEnum):
    """The most significant thing that happened to a filter in a step.

    Ordered by significance: ``NONE < OFF_MAP < RESAMPLED < TRUNCATED < RECOVERED``.
    ``OFF_MAP``: part of the belief lay in masked cells and was weighed by the
    field prior (:class:`~magopt.estimation.likelihood.FieldPrior`) instead of
    the map; ``RESAMPLED``: the particles were resampled; ``TRUNCATED``: probability
    mass diffused out of a grid filter's window; ``RECOVERED``: the weights were
    degenerate and the belief was re-spread (see the module notes).
    """

    NONE = 0
    OFF_MAP = 1
    RESAMPLED = 2
    TRUNCATED = 3
    RECOVERED = 4


@dataclass(frozen=True)
class FilterEvents:
    """Counts of filter events since the last initialisation.

    A count a filter cannot produce stays 0 (a grid filter never resamples, a
    particle filter never truncates), so tables of both line up.

    Parameters
    ----------
    resampled : int
        Resampling steps.
    degenerate : int
        Predict or update calls after which no probability was left (every
        log-weight ``-inf``, or no mass).
    recovered : int
        Recoveries (re-spreading around the last good estimate); both filters
        recover from every degenerate event.
    uniform_fills : int
        Recoveries that filled (part of) the belief uniformly over the valid
        map because the inflated Gaussian put too little mass inside it.
    dropped_readings : int
        Readings that stayed impossible everywhere even after recovery.
    truncations : int
        Steps in which more than ``1e-9`` of the mass left a grid filter's window.
    off_map : int
        Updates in which part of the belief (particles, or cells with mass)
        lay in masked cells and was weighed by the field prior instead of the
        map (``off_map="prior"``, the default); with ``off_map="impossible"``
        that probability is discarded instead and this stays 0.
    """

    resampled: int = 0
    degenerate: int = 0
    recovered: int = 0
    uniform_fills: int = 0
    dropped_readings: int = 0
    truncations: int = 0
    off_map: int = 0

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
        return {k: int(v) for k, v in dataclasses.asdict(self).items()}


_COUNTS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(FilterEvents))


class EventLog:
    """A filter's running event counts and the most significant event of the current step.

    Examples
    --------
    >>> log = EventLog()
    >>> log.count("resampled", FilterEvent.RESAMPLED)
    >>> log.events == FilterEvents(resampled=1), log.last is FilterEvent.RESAMPLED
    (True, True)
    >>> log.new_step(); log.last
    <FilterEvent.NONE: 0>
    """

    def __init__(self) -> None:
        self._counts: dict[str, int] = dict.fromkeys(_COUNTS, 0)
        self.last: FilterEvent = FilterEvent.NONE

    def reset(self) -> None:
        """Zero every count and the step's event (a new initialisation)."""
        self._counts = dict.fromkeys(_COUNTS, 0)
        self.last = FilterEvent.NONE

    def new_step(self) -> None:
        """Start a step: the step's event goes back to ``NONE`` (the counts stay)."""
        self.last = FilterEvent.NONE

    def mark(self, event: FilterEvent) -> None:
        """Raise the step's event to ``event`` if that is more significant.

        Parameters
        ----------
        event : FilterEvent
            What happened.
        """
        if event > self.last:
            self.last = event

    def count(self, name: str, event: FilterEvent | None = None) -> None:
        """Add one to a count, and mark ``event`` for the step when given.

        Parameters
        ----------
        name : str
            A field of :class:`FilterEvents` (e.g. ``"degenerate"``).
        event : FilterEvent, optional
            The step's event to mark with it.
        """
        self._counts[name] += 1
        if event is not None:
            self.mark(event)

    @property
    def events(self) -> FilterEvents:
        """The counts so far, frozen."""
        return FilterEvents(**self._counts)


def recovery_covariance(cov: ArrayLike, cell: Sequence[float], inflation: float) -> NDArray[np.float64]:
    """Return the covariance a filter re-spreads its belief with after degenerate weights.

    ``k (sym(C) + diag(dx^2, dy^2, theta0^2))`` with ``theta0`` =
    :data:`RECOVERY_THETA0` (see the module notes).

    Parameters
    ----------
    cov : array_like, shape (3, 3)
        Covariance of the last good belief (m^2, rad^2).
    cell : (float, float)
        Floor cell sides ``(dx, dy)``, metres (the map spacing or the grid cell).
    inflation : float
        The factor ``k >= 1`` (the filter's ``recovery_inflation``).

    Returns
    -------
    ndarray, shape (3, 3)
        The inflated, symmetric covariance, m^2 and rad^2.

    Examples
    --------
    >>> float(recovery_covariance(np.zeros((3, 3)), (0.25, 0.25), 4.0)[0, 0])
    0.25
    """
    c = np.asarray(cov, dtype=float)
    dx, dy = float(cell[0]), float(cell[1])
    floor = np.diag([dx * dx, dy * dy, RECOVERY_THETA0 * RECOVERY_THETA0])
    return float(inflation) * (0.5 * (c + c.T) + floor)


@runtime_checkable
class Filter(Protocol):
    """What the closed loop (:func:`magopt.sim.closed_loop.simulate`) needs of a filter.

    Units: poses ``[x, y, theta]`` in m and rad, yaw rates in rad/s, speeds in
    m/s, readings in nT. Bad arguments raise
    :class:`~magopt.errors.InvalidInputError`; using a filter before
    :meth:`initialize` raises :class:`~magopt.errors.MagoptError`.
    :func:`magopt.testing.check_filter` checks an implementation.
    """

    def initialize(self, pose: ArrayLike, cov: ArrayLike | None = None) -> None:
        """Spread the belief around a pose; resets the event counts.

        Parameters
        ----------
        pose : array_like, shape (3,)
            Mean pose ``[x, y, theta]``, m and rad.
        cov : array_like, shape (3, 3), optional
            Covariance (m^2, rad^2); the paper's :data:`PAPER_P0` when ``None``.
        """
        ...

    def predict(self, omega: float, speed: float | None = None) -> None:
        """Propagate the belief one step; starts a new step for :attr:`last_event`.

        Parameters
        ----------
        omega : float
            Applied yaw rate, rad/s.
        speed : float, optional
            Forward speed override, m/s (>= 0).
        """
        ...

    def update(self, z: float, heading: float | None = None) -> None:
        """Fuse one reading.

        Parameters
        ----------
        z : float
            Magnetometer reading, nT (finite).
        heading : float, optional
            Heading for the heading model, rad; per particle/cell when ``None``.
        """
        ...

    def reseed(self, rng: RngLike) -> None:
        """Replace the filter's random generator.

        Parameters
        ----------
        rng : numpy.random.Generator or int or None
            The new source of randomness.
        """
        ...

    @property
    def belief(self) -> Belief:
        """The current belief (its ``mean`` (3,), ``cov`` (3, 3), ``cov_trace`` m^2, ``entropy`` nats)."""
        ...

    @property
    def events(self) -> FilterEvents:
        """Event counts since initialisation; ``events.as_dict()`` gives ``{name: count}``."""
        ...

    @property
    def last_event(self) -> FilterEvent:
        """The most significant event of the current step (its ``name`` is recorded per step)."""
        ...
