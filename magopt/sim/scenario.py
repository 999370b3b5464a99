"""A mission as one value: map, start, goal, weights, vehicle, filter and run settings.

:class:`Scenario` is the one way the command line, sweeps, the DP-vs-NLP
benchmark and the demo build a closed-loop mission. Settings left at ``None``
take the map-scaled defaults, so a mission means the same on any map:

* start and goal: the built-in maps' standard missions (:data:`MISSIONS`;
  ``lab`` is the paper's hardware run from (-2, 0.5) to (2, 2.5)); on any
  other map from 15 % to 85 % of the diagonal, heading toward the goal
  (:func:`default_mission`);
* speed: one fifth of a map cell per step (0.05 m/s on the 0.25 m lab grid),
  position noise one fifth of the step;
* initial filter spread: 0.4 cells in x and y (the paper's 0.1 m on the lab), 2 degrees in heading;
* steps: three times the straight-line steps to the goal, plus 10;
* magnetometer: a reading every step (``sensor_rate=None``), no adaptive rate.

Presets
-------
:data:`PRESETS` holds named missions; :meth:`Scenario.preset` builds one
(keywords override its settings). ``"hardware"`` is the paper's hardware
experiment (its section IV-B): the lab map, 0.2 m/s, three yaw rates -10, 0,
+10 deg/s, the magnetometer read at 0.25 Hz and at 0.5 Hz where the planner
flags high information (:attr:`~magopt.guidance.planners.base.Plan.high_information`:
the adaptive rate), start (-2, 0.5) heading east, goal (2, 2.5), 1000
particles, the paper's ``P0 = diag(0.1^2, 0.1^2, (2 deg)^2)``, 100 nT noise,
``W_goal = 1``, ``W_obs = 1.5`` and 1 s steps (0.2 m per step, so a reading
every 4 steps, every 2 where informative). The paper gives no horizon for this
run: the preset looks 12 steps ahead (the 1.15 m turning circle,
``2 / (omega dt)`` steps), with terminal viability and plans that stop at
the goal. The paper does
not give the robot's odometry noise (its motion capture supplied the pose
increments); the preset keeps the package's default of one fifth of a step
(4 cm per step), the paper's simulation ratio (1 cm per 5 cm step).

Everything is SI (metres, seconds, radians); the only angle in degrees is
``actions_deg``, handed unchanged to the planners' keyword of that name.

Examples
--------
>>> from magopt.sim import Scenario
>>> sc = Scenario.from_map("lab", w_obs=1.5, particles=200, steps=20)
>>> sc.start_pose.tolist(), sc.goal_xy.tolist(), sc.vehicle.speed
([-2.0, 0.5, 0.0], [2.0, 2.5], 0.05)
>>> run = sc.run("goal")
>>> run.steps, run.meta["w_obs"]
(20, 1.5)
>>> hw = Scenario.preset("hardware")
>>> hw.vehicle.speed, hw.actions_deg, hw.magnetometer().every, hw.magnetometer().fast_every
(0.2, (-10.0, 0.0, 10.0), 4, 2)
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magopt import _validate as v
from magopt.errors import InvalidInputError
from magopt.estimation.filtering import Filter
from magopt.estimation.particle_filter import ParticleFilter
from magopt.estimation.sensor import Magnetometer
from magopt.estimation.vehicle import Unicycle
from magopt.guidance.planners import GoalLimitedPlanner, make_planner, rate_options
from magopt.guidance.planners.base import Planner
from magopt.guidance.planners.dp.planner import DEFAULT_ACTIONS_DEG
from magopt.guidance.problem import GuidanceProblem
from magopt.maps.catalog import names as builtin_names
from magopt.maps.catalog import resolve
from magopt.maps.grid import MagneticMap
from magopt.rng import RngLike
from magopt.sim.closed_loop import simulate
from magopt.sim.run import Run

__all__ = ["MISSIONS", "PRESETS", "Scenario", "default_mission", "map_scale", "sensor_steps", "turn_rate"]

#: Start pose ``(x, y, theta)`` (m, m, rad) and goal ``(x, y)`` (m) of the built-in maps' standard missions.
MISSIONS: dict[str, tuple[tuple[float, float, float], tuple[float, float]]] = {
    # the paper's hardware run: from near (-2, 0.5) to (2, 2.5)
    "lab": ((-2.0, 0.5, 0.0), (2.0, 2.5)),
    # the paper's virtual scenario: past a single source at the origin
    "gaussian": ((-4.0, -4.0, math.radians(45.0)), (4.0, 4.0)),
}

#: Named missions (:meth:`Scenario.preset`): ``map`` (a built-in name or a map file) and :class:`Scenario` fields.
PRESETS: MappingProxyType[str, MappingProxyType[str, Any]] = MappingProxyType({
    # the paper's hardware run (section IV-B): Turtlebot 3 on the lab map, adaptive magnetometer rate
    "hardware": MappingProxyType({
        "map": "lab",
        "start": (-2.0, 0.5, 0.0),
        "goal": (2.0, 2.5),
        "speed": 0.2,
        "dt": 1.0,
        "actions_deg": (-10.0, 0.0, 10.0),
        "sensor_rate": 0.25,
        "sensor_rate_high": 0.5,
        "particles": 1000,
        "p0_std": (0.1, 0.1, math.radians(2.0)),
        "sigma": 100.0,
        "w_goal": 1.0,
        "w_obs": 1.5,
        # the paper gives no horizon for this run; a vehicle that turns at 10 deg/s needs its look-ahead to span
        # the turning circle, 2 / (omega dt) = 11.5 -> 12 steps, with viable plan ends and plans that stop at the
        # goal (0.25 m from the inner edge); at the simulation section's H = 5 it left the map in 4 of 20 runs
        "horizon": 12,
        "viability": True,
        "stop_at_goal": True,
    }),
})

#: The paper's lab grid spacing, m: the unit of :func:`map_scale`.
_LAB_SPACING = 0.25


def map_scale(m: MagneticMap) -> float:
    """Map scale relative to the paper's 0.25 m lab grid.

    Parameters
    ----------
    m : MagneticMap
        The map.

    Returns
    -------
    float
        ``max(m.spacing) / 0.25`` (1.0 on the lab map).
    """
    return max(m.spacing) / _LAB_SPACING


def default_mission(m: MagneticMap, name: str | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Default start pose and goal for a map.

    Built-in maps have a standard mission (:data:`MISSIONS`); any other map
    goes from 15 % to 85 % of its extent along the diagonal, heading toward the goal.

    Parameters
    ----------
    m : MagneticMap
        The map.
    name : str, optional
        Built-in name, if any.

    Returns
    -------
    start : ndarray, shape (3,)
        ``[x, y, theta]`` in metres and radians.
    goal : ndarray, shape (2,)
        Metres.
    """
    if name in MISSIONS:
        start, goal = MISSIONS[name]
        return np.array(start, dtype=float), np.array(goal, dtype=float)
    (x0, x1), (y0, y1) = m.bounds
    s = np.array([x0 + 0.15 * (x1 - x0), y0 + 0.15 * (y1 - y0)])
    g = np.array([x0 + 0.85 * (x1 - x0), y0 + 0.85 * (y1 - y0)])
    th = math.atan2(g[1] - s[1], g[0] - s[0])
    return np.array([s[0], s[1], th]), g


def sensor_steps(name: str, rate: float | None, dt: float) -> int | None:
    """Return the steps between magnetometer readings at ``rate`` Hz with steps of ``dt`` s.

    Parameters
    ----------
    name : str
        Argument name for the message.
    rate : float or None
        Reading rate, Hz (> 0); ``None`` passes through.
    dt : float
        Step length, s (> 0).

    Returns
    -------
    int or None
        ``1 / (rate dt)``, which must be a whole number of steps >= 1.

    Raises
    ------
    InvalidInputError
        When the rate is not positive or is not one reading every whole number of steps.

    Examples
    --------
    >>> sensor_steps("sensor_rate", 0.25, 1.0), sensor_steps("sensor_rate", None, 1.0)
    (4, None)
    """
    if rate is None:
        return None
    r = v.positive(f"{name} (Hz)", rate)
    period = 1.0 / (r * float(dt))
    k = round(period)
    if k < 1 or abs(period - k) > 1e-6 * period:
        allowed = ", ".join(f"{1.0 / (j * dt):.4g}" for j in (1, 2, 3, 4, 5))
        raise InvalidInputError(
            f"{name} = {rate!r} Hz is not one reading every whole number of {dt:g} s steps "
            f"(1 / (rate dt) = {period:.4g}); allowed: 1 / (k dt) Hz for k = 1, 2, ..., i.e. {allowed}, ..."
        )
    return int(k)


def _floats(name: str, value: Any, n: int, *, low: float | None = None) -> tuple[float, ...] | None:
    arr = v.vector(name, value, n, low=low, allow_none=True)
    return None if arr is None else tuple(float(x) for x in arr)


def turn_rate(actions_deg: tuple[float, ...] | None, dt: float) -> float | None:
    """Return the turn rate of a scenario's problem: the largest yaw-rate magnitude, rad/s.

    Parameters
    ----------
    actions_deg : tuple of float or None
        The scenario's yaw rates, deg/s; ``None``: the DP planner's default
        (:data:`~magopt.guidance.planners.dp.planner.DEFAULT_ACTIONS_DEG`).
    dt : float
        Step, s (> 0).

    Returns
    -------
    float or None
        ``max |actions|`` in rad/s, capped at ``pi / dt`` (half a turn per step);
        ``None`` when every rate is 0 (no terminal viability check).
    """
    acts = DEFAULT_ACTIONS_DEG if actions_deg is None else actions_deg
    rate = math.radians(max(abs(float(a)) for a in acts))
    if rate <= 0.0:
        return None
    return min(rate, math.pi / float(dt))


@dataclass(frozen=True)
class Scenario:
    """One closed-loop mission (validated, frozen; SI units).

    Build it with :meth:`from_map` (a built-in name, a map file or a
    :class:`~magopt.maps.grid.MagneticMap`), then ask it for the
    :meth:`problem`, a :meth:`planner` or a :meth:`particle_filter`, or
    :meth:`run` a closed loop. ``None`` means the map-scaled default (module notes).

    Parameters
    ----------
    map : MagneticMap
        The prior map (also the truth the simulated magnetometer reads).
    map_name : str, optional
        The map's built-in name (selects its standard mission), if any.
    start : tuple of 3 float, optional
        True start pose ``(x, y, theta)``, m, m, rad; must be inside the map.
    goal : tuple of 2 float, optional
        Goal ``(x, y)``, m.
    w_goal, w_obs : float
        Weights of the goal and information terms (>= 0).
    horizon : int
        Planning horizon, steps (>= 1).
    metric : str
        Information metric (:data:`magopt.guidance.problem.METRICS`).
    sigma : float
        Magnetometer noise standard deviation, nT (> 0), of the truth sensor and the filter.
    speed : float, optional
        Vehicle speed, m/s (> 0).
    dt : float
        Step length, s (> 0).
    sigma_xy : float, optional
        Position process noise per step, m (>= 0).
    sigma_theta : float
        Heading process noise per step, rad (>= 0); default 1 degree.
    p0_std : tuple of 3 float, optional
        Initial filter standard deviations ``(sx, sy, stheta)``, m, m, rad (>= 0).
    particles : int
        Particle-filter size (>= 1).
    steps : int, optional
        Maximum steps of a run (>= 1).
    seed : int
        Seed of :meth:`run` when no ``rng`` is given (>= 0).
    actions_deg : tuple of float, optional
        Discrete yaw rates, deg/s, of the planners built by :meth:`planner`
        (for ``goal`` and ``nlp`` the largest magnitude bounds the rate). With
        ``viability``, their largest magnitude (default: that of the DP planner's
        :data:`~magopt.guidance.planners.dp.planner.DEFAULT_ACTIONS_DEG`, 45 deg/s)
        is also the problem's :attr:`~magopt.guidance.problem.GuidanceProblem.turn_rate`.
    sensor_rate : float, optional
        Magnetometer reading rate, Hz; one reading every ``1 / (sensor_rate dt)``
        steps, which must be a whole number (default ``None``: every step).
    sensor_rate_high : float, optional
        The faster rate, Hz, used after a plan flags high information
        (:attr:`~magopt.guidance.planners.base.Plan.high_information`: the
        adaptive rate); ``>= sensor_rate``. Default ``None``: no adaptive rate.
    viability : bool
        Terminal viability (default off): every plan must end arrived or able
        to circle at the largest yaw rate inside the map
        (:attr:`~magopt.guidance.problem.GuidanceProblem.turn_rate`, set by
        :func:`turn_rate`, at most ``pi / dt``; none if every rate is 0). It
        needs a look-ahead that spans the turning circle (``H >= 2 / (omega
        dt)``) and plans that end at the goal (``stop_at_goal``): alone, at
        the paper's H = 5 on the ``"hardware"`` mission (1.15 m turning
        radius), it cut arrivals from 80 % to 50 % of 20 paired seeds at
        ``W_obs = 1.5``. Off by default; the ``"hardware"`` preset turns it on
        with both.
    stop_at_goal : bool
        Plans end at the goal (default off): :meth:`planner` wraps the planner
        in a :class:`~magopt.guidance.planners.goal_limited.GoalLimitedPlanner`,
        which near the goal plans only the steps left to it, so stages beyond
        the goal need not keep the map margin (needed where a long look-ahead
        meets a goal near the map edge).
    goal_term : str
        The problem's goal term (:attr:`~magopt.guidance.problem.GuidanceProblem.goal_term`;
        default ``"route"``, which prices the rest of the way along the best route; ``"cost_to_go"`` at the
        map's median information).
    """

    map: MagneticMap
    map_name: str | None = None
    start: tuple[float, float, float] | None = None
    goal: tuple[float, float] | None = None
    w_goal: float = 1.0
    w_obs: float = 1.5
    horizon: int = 5
    metric: str = "neg_logdet"
    sigma: float = 100.0
    speed: float | None = None
    dt: float = 1.0
    sigma_xy: float | None = None
    sigma_theta: float = math.radians(1.0)
    p0_std: tuple[float, float, float] | None = None
    particles: int = 1000
    steps: int | None = None
    seed: int = 0
    actions_deg: tuple[float, ...] | None = None
    sensor_rate: float | None = None
    sensor_rate_high: float | None = None
    viability: bool = False
    stop_at_goal: bool = False
    goal_term: str = "route"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.map, MagneticMap):
            raise InvalidInputError(f"map must be a MagneticMap (see Scenario.from_map), got {type(self.map).__name__}")
        if self.map_name is not None and not isinstance(self.map_name, str):
            raise InvalidInputError(f"map_name must be a string or None, got {self.map_name!r}")
        set_(self, "start", _floats("start (x, y in m, theta in rad)", self.start, 3))
        set_(self, "goal", _floats("goal (x, y in m)", self.goal, 2))
        set_(self, "speed", v.positive("speed (m/s)", self.speed, allow_none=True))
        set_(self, "sigma_xy", v.nonneg("sigma_xy (m)", self.sigma_xy, allow_none=True))
        set_(self, "p0_std", _floats("p0_std (m, m, rad)", self.p0_std, 3, low=0.0))
        set_(self, "particles", v.integer("particles", self.particles, 1))
        v.flag("viability", self.viability)
        v.flag("stop_at_goal", self.stop_at_goal)
        set_(self, "steps", v.integer("steps", self.steps, 1, allow_none=True))
        set_(self, "seed", v.integer("seed", self.seed, 0))
        if self.actions_deg is not None:
            acts = tuple(v.finite("actions_deg", a) for a in np.asarray(self.actions_deg, dtype=object).reshape(-1))
            if not acts:
                raise InvalidInputError("actions_deg must hold at least one yaw rate (deg/s)")
            set_(self, "actions_deg", acts)
        every = sensor_steps("sensor_rate", self.sensor_rate, v.positive("dt (s)", self.dt))
        fast = sensor_steps("sensor_rate_high", self.sensor_rate_high, self.dt)
        if fast is not None and fast > (1 if every is None else every):
            raise InvalidInputError(
                f"sensor_rate_high = {self.sensor_rate_high!r} Hz must be at least sensor_rate = "
                f"{1.0 / self.dt if self.sensor_rate is None else self.sensor_rate!r} Hz (it is the faster rate)"
            )
        set_(self, "_sensor_steps", (1 if every is None else every, fast))
        # the vehicle and the problem check their own settings (weights, horizon, metric, sigma, dt, ...)
        start, goal = default_mission(self.map, self.map_name)
        if self.start is not None:
            start = np.array(self.start, dtype=float)
        if self.goal is not None:
            goal = np.array(self.goal, dtype=float)
        speed = 0.05 * self.scale if self.speed is None else self.speed
        sigma_xy = 0.2 * speed * self.dt if self.sigma_xy is None else self.sigma_xy
        veh = Unicycle(speed=speed, dt=self.dt, sigma_xy=sigma_xy, sigma_theta=self.sigma_theta)
        prob = GuidanceProblem(
            self.map, veh, goal=goal, w_goal=self.w_goal, w_obs=self.w_obs, horizon=self.horizon,
            metric=self.metric, sigma=self.sigma, goal_term=self.goal_term,
            turn_rate=turn_rate(self.actions_deg, self.dt) if self.viability else None,
        )
        if not bool(self.map.contains(start[None, :2])[0]):
            (x0, x1), (y0, y1) = self.map.bounds
            if x0 <= start[0] <= x1 and y0 <= start[1] <= y1:  # issue 13: inside the bounds, so in a hole
                raise InvalidInputError(
                    f"start {start[:2].tolist()} is in a masked (no-data) region of the map: pick a start in a "
                    "valid cell"
                )
            raise InvalidInputError(f"start {start[:2].tolist()} is outside the map {self.map.bounds}")
        set_(self, "_start_pose", start)
        set_(self, "_problem", prob)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_map(cls, source: str | os.PathLike[str] | MagneticMap, **settings: Any) -> Scenario:
        """Build a scenario on a built-in map, a map file or a map.

        Parameters
        ----------
        source : str or PathLike or MagneticMap
            A built-in name (:func:`magopt.maps.names`; its standard mission is
            the default), a map file (``.nc``, ``.csv``, ``.npz``), or a map.
        **settings
            Further fields of :class:`Scenario`.

        Returns
        -------
        Scenario
            The scenario.
        """
        if isinstance(source, MagneticMap):
            return cls(source, **settings)
        name = source if isinstance(source, str) and source in builtin_names() else None
        return cls(resolve(source if isinstance(source, str) else Path(source)), map_name=name, **settings)

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> Scenario:
        """Build a named mission of :data:`PRESETS` (e.g. ``"hardware"``, the paper's hardware run).

        Parameters
        ----------
        name : str
            A key of :data:`PRESETS`.
        **overrides
            Fields of :class:`Scenario` (and ``map``: a built-in name, a map file
            or a map) replacing the preset's.

        Returns
        -------
        Scenario
            The mission.
        """
        v.choice("preset", name, tuple(PRESETS))
        settings = {**PRESETS[name], **overrides}
        return cls.from_map(settings.pop("map"), **settings)

    # ------------------------------------------------------------------ resolved settings
    @property
    def scale(self) -> float:
        """Map scale relative to the paper's 0.25 m lab grid (:func:`map_scale`)."""
        return map_scale(self.map)

    @property
    def start_pose(self) -> NDArray[np.float64]:
        """True start pose ``[x, y, theta]``, shape (3,), m, m, rad (a copy)."""
        return np.array(self._start_pose)  # type: ignore[attr-defined]

    @property
    def goal_xy(self) -> NDArray[np.float64]:
        """Goal, shape (2,), m (a copy)."""
        return self.problem().goal_xy.copy()

    @property
    def vehicle(self) -> Unicycle:
        """The vehicle model (speed, step, process noise)."""
        return self.problem().vehicle

    @property
    def p0(self) -> NDArray[np.float64]:
        """Initial filter covariance ``diag(sx², sy², stheta²)``, shape (3, 3)."""
        if self.p0_std is not None:
            sx, sy, sth = self.p0_std
        else:
            sx = sy = 0.1 * self.scale
            sth = math.radians(2.0)
        return np.diag([sx**2, sy**2, sth**2])

    @property
    def max_steps(self) -> int:
        """Maximum steps of a run: ``steps``, else :meth:`step_budget` (factor 3)."""
        return self.step_budget() if self.steps is None else int(self.steps)

    def step_budget(self, factor: float = 3.0) -> int:
        """Return a step budget relative to the straight line from start to goal.

        Parameters
        ----------
        factor : float
            Multiple of the straight-line steps (> 0).

        Returns
        -------
        int
            ``int(factor * ceil(distance / step_length)) + 10``.
        """
        factor = v.positive("factor", factor)
        dist = float(np.hypot(*(self.goal_xy - self._start_pose[:2])))  # type: ignore[attr-defined]
        return int(factor * math.ceil(dist / self.vehicle.step_length)) + 10

    # ------------------------------------------------------------------ the pieces
    def problem(self) -> GuidanceProblem:
        """Return the guidance problem (built and checked once, with the scenario).

        Returns
        -------
        GuidanceProblem
            Map, vehicle, goal, weights, horizon, metric and sigma of the scenario.
        """
        return self._problem  # type: ignore[attr-defined,no-any-return]

    def planner(self, name: str, **options: Any) -> Planner:
        """Build a planner by name on :meth:`problem`.

        Parameters
        ----------
        name : str
            One of :data:`magopt.guidance.planners.PLANNER_NAMES`.
        **options
            Keyword arguments of the planner's constructor; an ``actions_deg``
            option replaces the scenario's ``actions_deg`` (which sets
            ``actions_deg`` of ``dp`` and ``eer`` and, unless given,
            ``max_rate_deg`` of ``goal`` and ``nlp``: the largest magnitude); ``eer``
            gets ``reading_every`` from ``sensor_rate`` unless given.

        Returns
        -------
        Planner
            The planner.
        """
        actions = options.pop("actions_deg", self.actions_deg)
        if name == "eer" and "reading_every" not in options:  # the EER planner expects the scenario's slow rate
            options["reading_every"] = self._sensor_steps[0]  # type: ignore[attr-defined]
        kwargs = {**rate_options(name, actions), **options}
        planner = make_planner(name, self.problem(), **kwargs)
        if not self.stop_at_goal:
            return planner
        return GoalLimitedPlanner(planner, make=functools.partial(make_planner, name, **kwargs))

    def magnetometer(self) -> Magnetometer:
        """Build the truth magnetometer: the scenario's map and noise, read at ``sensor_rate``.

        The adaptive rate is on when ``sensor_rate_high`` is set.

        Returns
        -------
        Magnetometer
            ``every`` and ``fast_every`` in steps (:func:`sensor_steps`).
        """
        every, fast = self._sensor_steps  # type: ignore[attr-defined]
        return Magnetometer(self.map, sigma=self.sigma, every=every, fast_every=fast)

    def particle_filter(self) -> ParticleFilter:
        """Build a particle filter of ``particles`` particles with the scenario's map, vehicle and sigma.

        Returns
        -------
        ParticleFilter
            The filter (:meth:`run` initialises it around the start with :attr:`p0`).
        """
        prob = self.problem()
        return ParticleFilter(prob.map, prob.vehicle, n=self.particles, sigma=prob.sigma)

    def run(
        self, planner: Planner | str, rng: RngLike | np.random.SeedSequence = None, *,
        filter: Filter | None = None, progress: bool = False,
    ) -> Run:
        """Run one closed loop of the scenario.

        Parameters
        ----------
        planner : Planner or str
            A planner (built on :meth:`problem`), or a name for :meth:`planner`.
        rng : numpy.random.Generator or SeedSequence or int, optional
            Seed of the run; default ``seed``.
        filter : Filter, optional
            The filter; default :meth:`particle_filter`.
        progress : bool
            Show a tqdm progress bar.

        Returns
        -------
        Run
            The record (:func:`magopt.sim.closed_loop.simulate`), from :attr:`start_pose`
            with covariance :attr:`p0` for at most :attr:`max_steps` steps.
        """
        pl = self.planner(planner) if isinstance(planner, str) else planner
        flt = self.particle_filter() if filter is None else filter
        return simulate(
            self.problem(), pl, flt, start=self.start_pose, steps=self.max_steps,
            rng=self.seed if rng is None else rng, p0=self.p0, progress=progress, sensor=self.magnetometer(),
            map_name=self.map_name,
        )
