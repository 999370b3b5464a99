"""Guidance online: a :class:`Navigator` fed timestamped odometry and (maybe) a reading, returning a command.

:func:`~magopt.sim.closed_loop.simulate` owns its clock and its truth. On a robot the
clock, the odometry and the magnetometer belong to the platform: messages arrive at
irregular times, and a reading may be missing (a dropped message, a sensor at a lower
rate). :class:`Navigator` holds the problem, the planner and the filter and does one
guidance cycle per call of :meth:`Navigator.step`:

1. **predict** the filter over the time since the previous call with the odometry
   (forward speed and yaw rate measured over that interval). The filter's motion model
   has a fixed step ``vehicle.dt``; an interval ``Δt`` is split into
   ``n = max(1, round(Δt / dt))`` sub-steps of the filter, each moving ``speed Δt / n``
   and turning ``omega Δt / n``, so distance and heading change are exact for any ``Δt``
   and the process noise is that of ``n`` nominal steps;
2. **update** it with the reading if there is one (``None`` or NaN: no update);
3. **plan** from the belief and return the first yaw rate as a :class:`Command`
   (speed and yaw rate to hold until the next call), or a stop once the belief mean is
   within the goal radius.

No ROS (or any middleware) dependency: docs/ros2_node.md sketches a ROS 2 node around it,
and examples/online_loop.py replays a logged CSV through it.

Examples
--------
>>> import magopt as mo
>>> m = mo.maps.builtin("lab")
>>> prob = mo.GuidanceProblem(m, mo.Unicycle(speed=0.05, dt=1.0), goal=(2.0, 2.5), horizon=3)
>>> nav = Navigator(prob, mo.GoalPlanner(prob), mo.ParticleFilter(m, prob.vehicle, n=200),
...                 start=(-2.0, 0.5, 0.0), rng=0)
>>> c0 = nav.step(None, 310.0, t=0.0)              # the first call only fixes the clock (and fuses the reading)
>>> c1 = nav.step((0.05, c0.omega), None, t=1.3)   # 1.3 s later, no reading this time
>>> round(c1.dt, 6), c1.fused, c1.reached
(1.3, False, False)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate
from magopt.errors import InvalidInputError
from magopt.estimation.filtering import Filter
from magopt.estimation.vehicle import as_poses
from magopt.guidance.planners.base import Plan, Planner
from magopt.guidance.problem import GuidanceProblem
from magopt.rng import RngLike, as_generator

__all__ = ["Command", "Navigator", "Odometry"]


@dataclass(frozen=True)
class Odometry:
    """Motion measured by the platform over the interval since the previous :meth:`Navigator.step`.

    Parameters
    ----------
    speed : float
        Mean forward speed over the interval, m/s (>= 0).
    omega : float
        Mean yaw rate over the interval, rad/s (counter-clockwise positive).
    """

    speed: float
    omega: float

    def __post_init__(self) -> None:
        _validate.nonneg("odometry speed (m/s)", self.speed)
        _validate.finite("odometry omega (rad/s)", self.omega)


@dataclass(frozen=True)
class Command:
    """What to do until the next :meth:`Navigator.step`.

    Parameters
    ----------
    t : float
        Time of the step, s (the caller's clock).
    dt : float
        Time since the previous step, s (0 on the first).
    speed : float
        Forward speed to command, m/s (0 once the goal is reached).
    omega : float
        Yaw rate to command, rad/s (the first control of the plan).
    reached : bool
        Whether the belief mean is within the goal radius (the mission is over).
    fused : bool
        Whether a reading was fused in this step.
    estimate : ndarray, shape (3,)
        Belief mean ``[x, y, theta]`` after the update, m and rad.
    cov_trace : float
        Trace of the belief's position covariance, m^2.
    plan : Plan or None
        The plan the command comes from (``None`` once the goal is reached).
    plan_time : float
        Wall time of the planning call, s.
    """

    t: float
    dt: float
    speed: float
    omega: float
    reached: bool
    fused: bool
    estimate: NDArray[np.float64]
    cov_trace: float
    plan: Plan | None = field(default=None, repr=False)
    plan_time: float = 0.0


def _as_odometry(odometry: Odometry | ArrayLike | None) -> Odometry | None:
    if odometry is None or isinstance(odometry, Odometry):
        return odometry
    arr = np.asarray(odometry, dtype=float).ravel()
    if arr.shape != (2,):
        raise InvalidInputError(f"odometry must be an Odometry or (speed m/s, omega rad/s), got {odometry!r}")
    return Odometry(float(arr[0]), float(arr[1]))


class Navigator:
    """Information-aware guidance, one cycle per message: odometry and a reading in, a command out.

    Parameters
    ----------
    problem : GuidanceProblem
        Map, vehicle (its ``speed`` is the commanded speed, its ``dt`` the filter's step),
        goal, goal radius and weights.
    planner : Planner
        Asked ``planner.plan(belief)`` every step.
    filter : Filter
        A particle or grid filter; initialised here around ``start`` with covariance ``p0``.
    start : array_like, shape (3,)
        Initial pose estimate ``[x, y, theta]``, m and rad (inside the map).
    p0 : array_like, shape (3, 3), optional
        Initial covariance, m^2 and rad^2; default the filter's (the paper's P0).
    rng : numpy.random.Generator or int or None
        Seeds the filter and the planner (independent streams).
    """

    def __init__(
        self, problem: GuidanceProblem, planner: Planner, filter: Filter, start: ArrayLike,
        p0: ArrayLike | None = None, rng: RngLike = None,
    ) -> None:
        if not isinstance(problem, GuidanceProblem):
            raise InvalidInputError(f"problem must be a GuidanceProblem, got {type(problem).__name__}")
        if not isinstance(planner, Planner):
            raise InvalidInputError(f"planner must be a magopt Planner, got {type(planner).__name__}")
        for name in ("initialize", "predict", "update", "reseed"):
            if not callable(getattr(type(filter), name, None)):
                raise InvalidInputError(f"filter must implement the Filter protocol (no {name!r}): "
                                        f"{type(filter).__name__}")
        pose = as_poses(start, "start")[0]
        if not bool(problem.map.contains(pose[None, :2])[0]):
            (x0, x1), (y0, y1) = problem.map.bounds
            raise InvalidInputError(f"start {pose[:2].tolist()} is outside the map x=[{x0:g}, {x1:g}], "
                                    f"y=[{y0:g}, {y1:g}] m")
        gen = as_generator(rng)
        s_filter, s_planner = np.random.SeedSequence(int(gen.integers(0, 2**63 - 1))).spawn(2)
        self.problem = problem
        self.planner = planner
        self.filter = filter
        filter.reseed(np.random.default_rng(s_filter))
        reseed_planner = getattr(planner, "reseed", None)
        if callable(reseed_planner):
            reseed_planner(np.random.default_rng(s_planner))
        planner.reset()
        filter.initialize(pose, cov=p0)
        self._t: float | None = None
        self._reached = False

    @property
    def t(self) -> float | None:
        """Time of the last step, s (``None`` before the first)."""
        return self._t

    @property
    def reached(self) -> bool:
        """Whether the goal was reached (the belief mean within the goal radius)."""
        return self._reached

    def step(self, odometry: Odometry | ArrayLike | None, reading: float | None, t: float) -> Command:
        """Predict with the odometry since the last call, fuse the reading (if any), plan, command.

        Parameters
        ----------
        odometry : Odometry or (speed, omega) or None
            Mean forward speed (m/s) and yaw rate (rad/s) over the interval since the
            previous call; ignored on the first call (which only starts the clock).
            ``None`` after the first call means "not moving" (speed and yaw rate 0).
        reading : float or None
            Magnetometer reading at time ``t``, nT; ``None`` or NaN when there is none.
        t : float
            Timestamp, s, on any clock; strictly increasing from call to call
            (intervals may vary).

        Returns
        -------
        Command
            Speed and yaw rate to hold until the next call, and the belief.

        Raises
        ------
        InvalidInputError
            A timestamp that is not finite or does not increase, bad odometry.
        """
        _validate.finite("t (s)", t)
        t = float(t)
        odo = _as_odometry(odometry)
        veh = self.problem.vehicle
        if self._t is None:
            dt = 0.0
        else:
            dt = t - self._t
            if not dt > 0.0:
                raise InvalidInputError(f"timestamps must increase: t = {t!r} s after {self._t!r} s")
            speed, omega = (0.0, 0.0) if odo is None else (odo.speed, odo.omega)
            n = max(1, round(dt / veh.dt))
            scale = dt / (n * veh.dt)
            for _ in range(n):
                self.filter.predict(omega * scale, speed=speed * scale)
        self._t = t
        fused = reading is not None and math.isfinite(float(reading))
        if fused:
            self.filter.update(float(reading))  # type: ignore[arg-type]
        bel = self.filter.belief
        mean = np.asarray(bel.mean, dtype=float)
        if float(np.hypot(*(mean[:2] - self.problem.goal_xy))) <= float(self.problem.goal_radius):  # type: ignore[arg-type]
            self._reached = True
        if self._reached:
            return Command(t=t, dt=dt, speed=0.0, omega=0.0, reached=True, fused=fused, estimate=mean,
                           cov_trace=float(bel.cov_trace))
        t0 = time.perf_counter()
        plan = self.planner.plan(bel)
        took = time.perf_counter() - t0
        return Command(t=t, dt=dt, speed=float(veh.speed), omega=float(plan.first), reached=False, fused=fused,
                       estimate=mean, cov_trace=float(bel.cov_trace), plan=plan, plan_time=took)

    def __repr__(self) -> str:
        return f"Navigator(planner={self.planner.name!r}, t={self._t!r}, reached={self._reached})"
