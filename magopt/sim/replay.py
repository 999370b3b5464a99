"""Replaying a logged run through a filter, and synthetic logs and corridor floors to test filters on.

A *log* (:class:`NavLog`) is what a robot records on a run: per step the
odometry (distance travelled and heading change, as a speed and a yaw rate
over the step ``dt``) and, after the step, one scalar magnetometer reading
(``NaN`` where there is none), plus, when known, the reference track. The
odometry is the unicycle of :class:`~magopt.estimation.vehicle.Unicycle`: the
position moves ``v dt`` along the heading held during the step, then the
heading turns by ``omega dt``. :func:`replay` runs any
:class:`~magopt.estimation.filtering.Filter` over a log (``predict`` with the
odometry, ``update`` with the reading) and scores it against the track.

:func:`synthetic_log` makes a log along waypoints on a known field, with the
traits of a real one: readings with sensor noise and gaps, and odometry
with multiplicative noise (5 % by default). :func:`corridor_world` makes a
floor with the traits of indoor maps: narrow corridors between masked rooms,
sharp steel-like disturbances near the walls, and unsurveyed (masked)
stretches of corridor that a run crosses.

Examples
--------
>>> import numpy as np
>>> import magopt as mo
>>> w = corridor_world(rng=0)
>>> log = synthetic_log(w.truth, w.route, sigma=50.0, rng=1)
>>> log.steps == log.truth.shape[0] - 1
True
>>> pf = mo.ParticleFilter(w.map, log.vehicle(), n=300, sigma=50.0, rng=2)
>>> r = replay(pf, log, cov=np.diag([0.1**2, 0.1**2, 0.05**2]))
>>> r.errors.shape == (log.steps + 1,)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate
from magopt.errors import InvalidInputError
from magopt.estimation.filtering import Filter, FilterEvents
from magopt.estimation.vehicle import Unicycle, wrap_angle
from magopt.maps.grid import MagneticMap
from magopt.maps.sources import gaussian_source
from magopt.maps.survey import Survey
from magopt.rng import RngLike, as_generator

__all__ = ["CorridorWorld", "NavLog", "Replay", "corridor_survey", "corridor_world", "replay", "synthetic_log"]


@dataclass(frozen=True, eq=False)
class NavLog:
    """A logged run: odometry per step and a reading after each step.

    Parameters
    ----------
    speed : ndarray, shape (T,)
        Odometry speed over each step, m/s (``>= 0``).
    omega : ndarray, shape (T,)
        Odometry yaw rate over each step, rad/s.
    z : ndarray, shape (T,)
        Magnetometer reading after each step, nT; ``NaN``: no reading.
    dt : float
        Step duration, s.
    start : ndarray, shape (3,)
        Initial pose estimate ``[x, y, theta]``, m and rad.
    truth : ndarray, shape (T + 1, 3), optional
        Reference track (poses before the first step and after each), m and rad.
    step_length : float
        Median distance per step, m (for a filter's process noise).
    """

    speed: NDArray[np.float64]
    omega: NDArray[np.float64]
    z: NDArray[np.float64]
    dt: float
    start: NDArray[np.float64]
    truth: NDArray[np.float64] | None = None
    step_length: float = field(init=False)

    def __post_init__(self) -> None:
        sp = np.asarray(self.speed, dtype=float)
        om = np.asarray(self.omega, dtype=float)
        z = np.asarray(self.z, dtype=float)
        dt = _validate.positive("dt (s)", self.dt)
        if sp.ndim != 1 or om.shape != sp.shape or z.shape != sp.shape:
            raise InvalidInputError(f"speed, omega and z must be (T,) arrays, got {sp.shape}, {om.shape}, {z.shape}")
        if not (np.all(np.isfinite(sp)) and np.all(sp >= 0) and np.all(np.isfinite(om))):
            raise InvalidInputError("speed must be finite and >= 0 (m/s) and omega finite (rad/s)")
        start = _validate.pose("start", self.start)
        truth = None
        if self.truth is not None:
            truth = np.asarray(self.truth, dtype=float)
            if truth.shape != (sp.size + 1, 3):
                raise InvalidInputError(f"truth must have shape ({sp.size + 1}, 3), got {truth.shape}")
        for name, val in (("speed", sp), ("omega", om), ("z", z), ("dt", dt), ("start", start), ("truth", truth)):
            if isinstance(val, np.ndarray):
                val.setflags(write=False)
            object.__setattr__(self, name, val)
        object.__setattr__(self, "step_length", float(np.median(sp) * dt) if sp.size else 0.0)

    @property
    def steps(self) -> int:
        """Number of steps ``T``."""
        return int(self.speed.size)

    def vehicle(self, odometry_noise: float = 0.05, sigma_theta: float = math.radians(1.0)) -> Unicycle:
        """Return a motion model for this log: ``sigma_xy = odometry_noise * step_length`` per step.

        Parameters
        ----------
        odometry_noise : float
            Relative odometry error per step (0.05: 5 %).
        sigma_theta : float
            Heading noise per step, rad.

        Returns
        -------
        Unicycle
            Speed ``step_length / dt``, the log's ``dt`` and that process noise.
        """
        rel = _validate.positive("odometry_noise", odometry_noise)
        return Unicycle(
            speed=self.step_length / self.dt, dt=self.dt, sigma_xy=rel * self.step_length, sigma_theta=sigma_theta
        )


@dataclass(frozen=True, eq=False)
class Replay:
    """A filter's run over a log.

    Parameters
    ----------
    estimates : ndarray, shape (T + 1, 3)
        Belief mean after initialisation and after each step, m and rad.
    errors : ndarray, shape (T + 1,)
        Position error against the track, m (NaN without a track).
    events : FilterEvents
        The filter's event counts at the end.
    """

    estimates: NDArray[np.float64]
    errors: NDArray[np.float64]
    events: FilterEvents

    @property
    def rmse(self) -> float:
        """Root-mean-square position error over the steps (after initialisation), m."""
        return float(np.sqrt(np.mean(self.errors[1:] ** 2)))

    @property
    def final_error(self) -> float:
        """Position error at the end, m."""
        return float(self.errors[-1])


def replay(filter: Filter, log: NavLog, cov: ArrayLike | None = None) -> Replay:
    """Run a filter over a log: ``initialize(log.start, cov)``, then per step ``predict`` and ``update``.

    Parameters
    ----------
    filter : Filter
        Any filter (its map and motion model are its own).
    log : NavLog
        The run.
    cov : array_like, shape (3, 3), optional
        Initial covariance, m^2 and rad^2 (default the filter's).

    Returns
    -------
    Replay
        Estimates, errors against ``log.truth`` and the events.
    """
    if not isinstance(log, NavLog):
        raise InvalidInputError(f"log must be a NavLog, got {type(log).__name__}")
    filter.initialize(log.start, cov)
    est = np.empty((log.steps + 1, 3))
    est[0] = filter.belief.mean
    for k in range(log.steps):
        filter.predict(float(log.omega[k]), speed=float(log.speed[k]))
        zk = float(log.z[k])
        if math.isfinite(zk):
            filter.update(zk)
        est[k + 1] = filter.belief.mean
    if log.truth is None:
        err = np.full(log.steps + 1, np.nan)
    else:
        err = np.hypot(est[:, 0] - log.truth[:, 0], est[:, 1] - log.truth[:, 1])
    return Replay(est, err, filter.events)


def synthetic_log(
    field: MagneticMap,
    waypoints: ArrayLike,
    *,
    step: float | None = None,
    dt: float = 1.0,
    sigma: float = 100.0,
    odometry_noise: float = 0.05,
    gap_fraction: float = 0.0,
    rng: RngLike = None,
) -> NavLog:
    """Simulate a logged run along waypoints on a known field.

    The track follows the polyline through ``waypoints`` at a constant step;
    each reading is the field after the step plus ``N(0, sigma^2)``; the
    odometry is the track's with multiplicative noise: distance ``d (1 +
    e eps)``, turn ``dtheta (1 + e eps')``, ``e = odometry_noise``.

    Parameters
    ----------
    field : MagneticMap
        The true field (the track must stay where it is defined).
    waypoints : array_like, shape (K, 2)
        Route, metres (``K >= 2``).
    step : float, optional
        Distance per step, m; default a fifth of the field's larger spacing.
    dt : float
        Step duration, s.
    sigma : float
        Reading noise standard deviation, nT.
    odometry_noise : float
        Relative odometry noise (0.05: the 5 % of wheel odometry).
    gap_fraction : float
        Fraction of readings dropped in runs of about 20 steps (logging gaps), in ``[0, 1)``.
    rng : numpy.random.Generator or int or None
        Randomness.

    Returns
    -------
    NavLog
        The log, with ``truth`` and ``start`` the true start pose.
    """
    wp = np.asarray(waypoints, dtype=float)
    if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 2 or not np.all(np.isfinite(wp)):
        raise InvalidInputError(f"waypoints must be a finite (K >= 2, 2) array (m), got shape {wp.shape}")
    ds = _validate.positive("step (m)", max(field.spacing) / 5.0 if step is None else step)
    dt = _validate.positive("dt (s)", dt)
    sigma = _validate.nonneg("sigma (nT)", sigma)
    e = _validate.nonneg("odometry_noise", odometry_noise)
    gaps = _validate.finite("gap_fraction", gap_fraction, low=0.0, high=0.99)
    gen = as_generator(rng)
    seg = np.hypot(*np.diff(wp, axis=0).T)
    arc = np.r_[0.0, np.cumsum(seg)]
    s = np.arange(0.0, arc[-1], ds)
    xy = np.column_stack([np.interp(s, arc, wp[:, 0]), np.interp(s, arc, wp[:, 1])])
    d = np.diff(xy, axis=0)
    th = np.arctan2(d[:, 1], d[:, 0])
    th = np.r_[th, th[-1]]
    truth = np.column_stack([xy, th])
    dist = np.hypot(d[:, 0], d[:, 1])
    turn = wrap_angle(np.diff(th))
    n = dist.size
    z = field.value(xy[1:], outside="nan") + sigma * gen.standard_normal(n)
    if gaps > 0:
        drop = np.zeros(n, dtype=bool)
        while drop.mean() < gaps:
            a = int(gen.integers(0, n))
            drop[a : a + 20] = True
        z[drop] = np.nan
    speed = dist * (1.0 + e * gen.standard_normal(n)) / dt
    omega = turn * (1.0 + e * gen.standard_normal(n)) / dt
    return NavLog(np.abs(speed), omega, z, dt, truth[0], truth)


@dataclass(frozen=True, eq=False)
class CorridorWorld:
    """An indoor floor: the field everywhere, the map a survey would give, a route through it.

    Parameters
    ----------
    truth : MagneticMap
        The field on the whole floor (no mask), nT.
    map : MagneticMap
        The same field with rooms masked (corridors only) and unsurveyed
        stretches of corridor masked (``gap_nodes`` of them).
    route : ndarray, shape (K, 2)
        Waypoints of a loop along the corridors, m (it crosses the gaps).
    gap_nodes : int
        Corridor nodes masked as unsurveyed.
    """

    truth: MagneticMap
    map: MagneticMap
    route: NDArray[np.float64]
    gap_nodes: int

    def lane(self, offset: float) -> NDArray[np.float64]:
        """Return the route's loop moved inward by ``offset``.

        Parameters
        ----------
        offset : float
            Distance, m (negative: outward).

        Returns
        -------
        ndarray, shape (5, 2)
            Waypoints of the closed loop, m.
        """
        (ax, ay), (bx, _), (_, by) = self.route[0], self.route[1], self.route[2]
        o = float(offset)
        return np.array([(ax + o, ay + o), (bx - o, ay + o), (bx - o, by - o), (ax + o, by - o), (ax + o, ay + o)])


def corridor_world(
    cell: float = 0.1,
    size: tuple[float, float] = (12.0, 8.0),
    width: float = 1.2,
    gaps: int = 4,
    gap_length: float = 1.0,
    sharp_width: tuple[float, float] = (0.1, 0.3),
    rng: RngLike = None,
) -> CorridorWorld:
    """Build a corridor floor with the traits of indoor magnetic maps.

    A rectangular ring corridor of ``width`` around a block of rooms, with one
    cross corridor; the field is a smooth background (a few broad sources of
    hundreds of nT) plus sharp steel-like disturbances (narrow sources of
    1–5 µT, widths ``sharp_width``, default 0.1–0.3 m) in the corridors; rooms are masked, and ``gaps``
    stretches of corridor ``gap_length`` long (unsurveyed) are masked too.

    Parameters
    ----------
    cell : float
        Grid spacing, m.
    size : (float, float)
        Floor ``(width, height)``, m.
    width : float
        Corridor width, m.
    gaps : int
        Masked stretches of corridor along the route.
    gap_length : float
        Their length along the corridor, m (each covers the corridor's width).
    sharp_width : (float, float)
        Range of the disturbances' widths (Gaussian standard deviations), m.
    rng : numpy.random.Generator or int or None
        Randomness (source positions, amplitudes, gap places).

    Returns
    -------
    CorridorWorld
        Field, map and route.
    """
    c = _validate.positive("cell (m)", cell)
    wx, wy = (_validate.positive("size", v) for v in size)
    w = _validate.positive("width (m)", width)
    ng = _validate.integer("gaps", gaps, 0)
    gl = _validate.positive("gap_length (m)", gap_length)
    if not 4 * w < min(wx, wy):
        raise InvalidInputError(f"width {w:g} m leaves no rooms on a {wx:g} x {wy:g} m floor")
    gen = as_generator(rng)
    x = np.arange(0.0, wx + 1e-9 * c, c)
    y = np.arange(0.0, wy + 1e-9 * c, c)
    X, Y = np.meshgrid(x, y)
    v = np.zeros_like(X)
    for _ in range(6):  # smooth background, hundreds of nT over metres
        v += gaussian_source(x, y, gen.uniform(-600.0, 600.0), gen.uniform([0, 0], [wx, wy]), gen.uniform(1.5, 3.0))
    # corridors: a ring at distance m from the outer wall, and a cross corridor at mid-width
    m0 = w / 2.0
    ring = [(m0 + w / 2, m0 + w / 2), (wx - m0 - w / 2, m0 + w / 2), (wx - m0 - w / 2, wy - m0 - w / 2),
            (m0 + w / 2, wy - m0 - w / 2)]  # fmt: skip
    cx = wx / 2.0

    def in_corridor(px: NDArray[np.float64], py: NDArray[np.float64]) -> NDArray[np.bool_]:
        (ax, ay), (bx, _), (_, by) = ring[0], ring[1], ring[2]
        h = w / 2.0
        ring_x = (np.abs(py - ay) <= h) | (np.abs(py - by) <= h)
        ring_y = (np.abs(px - ax) <= h) | (np.abs(px - bx) <= h)
        inside = (px >= ax - h) & (px <= bx + h) & (py >= ay - h) & (py <= by + h)
        cross = (np.abs(px - cx) <= h) & (py >= ay) & (py <= by)
        return np.asarray(inside & (ring_x | ring_y | cross))

    corr = in_corridor(X, Y)
    # sharp disturbances near the corridor walls (steel doors, radiators, pillars)
    walls = np.column_stack([X[corr], Y[corr]])
    for p in walls[gen.choice(walls.shape[0], size=40, replace=False)]:
        amp = gen.choice([-1.0, 1.0]) * gen.uniform(1000.0, 5000.0)
        v += gaussian_source(x, y, amp, p, gen.uniform(*(_validate.positive("sharp_width", u) for u in sharp_width)))
    route = np.array([*ring, ring[0]])
    # unsurveyed stretches along the route: masked corridor nodes
    seg = np.hypot(*np.diff(route, axis=0).T)
    arc = np.r_[0.0, np.cumsum(seg)]
    gap = np.zeros_like(corr)
    h = max(gl, w) / 2.0 + c  # a square across the whole corridor
    for s0 in gen.uniform(0.05, 0.95, ng) * arc[-1]:
        px, py = np.interp(s0, arc, route[:, 0]), np.interp(s0, arc, route[:, 1])
        gap |= corr & (np.abs(X - px) <= h) & (np.abs(Y - py) <= h)
    valid = corr & ~gap
    truth = MagneticMap.from_grid(x, y, v, attrs={"source": "magopt.sim.replay.corridor_world"})
    masked = MagneticMap.from_grid(x, y, v, mask=valid, attrs={"source": "magopt.sim.replay.corridor_world"})
    return CorridorWorld(truth, masked, route, int((corr & gap).sum()))


def corridor_survey(
    world: CorridorWorld,
    offsets: tuple[float, ...] = (-0.4, 0.0, 0.4),
    spacing: float = 0.05,
    sigma: float = 30.0,
    outlier_fraction: float = 0.005,
    gaps: int = 8,
    rng: RngLike = None,
) -> Survey:
    """Simulate a robot survey of a corridor floor: passes along lanes, with real-log traits.

    One pass per lane (:meth:`CorridorWorld.lane`), a reading every
    ``spacing`` metres; the noise is heavy-tailed (Student t with 3 degrees of
    freedom, scaled by ``sigma``), a fraction of readings gets a 5 µT spike,
    and ``gaps`` runs of 30 readings are missing.

    Parameters
    ----------
    world : CorridorWorld
        The floor (its ``truth`` gives the readings).
    offsets : tuple of float
        Lane offsets from the route, m.
    spacing : float
        Distance between readings, m.
    sigma : float
        Noise scale, nT.
    outlier_fraction : float
        Fraction of spiked readings.
    gaps : int
        Missing runs.
    rng : numpy.random.Generator or int or None
        Randomness.

    Returns
    -------
    Survey
        Readings with ``line`` the lane index.
    """
    gen = as_generator(rng)
    pts, lines = [], []
    for k, off in enumerate(offsets):
        ring = world.lane(off)
        arc = np.r_[0.0, np.cumsum(np.hypot(*np.diff(ring, axis=0).T))]
        s = np.arange(0.0, arc[-1], _validate.positive("spacing (m)", spacing))
        pts.append(np.column_stack([np.interp(s, arc, ring[:, 0]), np.interp(s, arc, ring[:, 1])]))
        lines.append(np.full(s.size, k))
    xy = np.concatenate(pts)
    line = np.concatenate(lines)
    v = world.truth.value(xy) + _validate.nonneg("sigma (nT)", sigma) * gen.standard_t(3, xy.shape[0])
    spike = gen.random(xy.shape[0]) < _validate.finite("outlier_fraction", outlier_fraction, low=0.0, high=0.5)
    v[spike] += gen.choice([-1.0, 1.0], int(spike.sum())) * 5000.0
    keep = np.ones(xy.shape[0], dtype=bool)
    for a in gen.integers(0, xy.shape[0], _validate.integer("gaps", gaps, 0)):
        keep[a : a + 30] = False
    return Survey(xy[keep, 0], xy[keep, 1], v[keep], source="magopt.sim.replay.corridor_survey", line=line[keep])
