"""Closed-loop simulation: truth -> sensor -> filter -> planner, receding horizon.

:func:`simulate` drives a true unicycle with process noise, reads a simulated
magnetometer, updates a filter, and asks a planner for a plan from the
filter's belief at every step, applying the first control. It stops when the
belief mean is within the goal radius (the vehicle's own arrival test) or
after ``steps`` steps, and returns a :class:`Run`.

Randomness: one ``rng`` seeds the whole run. It is split with
``numpy.random.SeedSequence.spawn`` into independent streams for the truth's
process noise, the sensor noise, the filter and the planner, so the same seed
gives the same run whatever the planner draws.

Examples
--------
>>> import magopt as mo
>>> m = mo.maps.builtin("lab")
>>> prob = mo.GuidanceProblem(m, mo.Unicycle(), goal=(2.0, 2.5), horizon=3)
>>> run = mo.simulate(prob, mo.GoalPlanner(prob), mo.ParticleFilter(m, prob.vehicle, n=200),
...                   start=(-2.0, 0.5, 0.0), steps=20, rng=0)
>>> run.truth.shape, run.omega.shape
((21, 3), (20,))
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError
from magopt.estimation.filtering import Filter
from magopt.estimation.sensor import Magnetometer
from magopt.estimation.vehicle import as_poses, wrap_angle
from magopt.guidance.planners.base import Planner, PlanStatus
from magopt.guidance.problem import GuidanceProblem
from magopt.rng import RngLike

if TYPE_CHECKING:
    import xarray

__all__ = ["Run", "simulate"]


@dataclass(frozen=True)
class Run:
    """The record of one closed-loop run.

    ``T`` is the number of steps taken; arrays indexed by time have ``T + 1``
    entries (the start included), per-step control arrays have ``T``.

    Parameters
    ----------
    truth : ndarray, shape (T + 1, 3)
        True poses, m and rad.
    estimate : ndarray, shape (T + 1, 3)
        Belief means.
    cov_trace : ndarray, shape (T + 1,)
        Trace of the position covariance of the belief, m^2.
    entropy : ndarray, shape (T + 1,)
        Belief position entropy, nats.
    error : ndarray, shape (T + 1,)
        Position error ``|estimate - truth|``, m.
    omega : ndarray, shape (T,)
        Applied yaw rates, rad/s.
    plan_time : ndarray, shape (T,)
        Wall time of each planning call, s.
    status : tuple of str, length T
        :class:`~magopt.guidance.planners.base.PlanStatus` value of each plan.
    filter_event : tuple of str, length T
        The filter's most significant event in each step: the lower-case name of a
        :class:`~magopt.estimation.filtering.FilterEvent` (``"none"``,
        ``"resampled"``, ``"truncated"``, ``"recovered"``).
    measured : ndarray of bool, shape (T + 1,)
        Whether a magnetometer reading was fused at that time.
    z : ndarray, shape (T + 1,)
        The readings, nT (NaN where none).
    goal : ndarray, shape (2,)
        Goal, m.
    goal_radius : float
        Arrival radius, m.
    reached : bool
        Whether the belief mean came within the goal radius.
    termination : str
        ``"goal"``, ``"steps"`` or ``"left_map"`` (the true vehicle left the map).
    filter_events : mapping of str to int
        Counts of filter events (e.g. resamplings, recoveries from degenerate weights).
    dt : float
        Step length, s.
    meta : mapping
        Planner name and problem settings.
    """

    truth: NDArray[np.float64]
    estimate: NDArray[np.float64]
    cov_trace: NDArray[np.float64]
    entropy: NDArray[np.float64]
    error: NDArray[np.float64]
    omega: NDArray[np.float64]
    plan_time: NDArray[np.float64]
    status: tuple[str, ...]
    filter_event: tuple[str, ...]
    measured: NDArray[np.bool_]
    z: NDArray[np.float64]
    goal: NDArray[np.float64]
    goal_radius: float
    reached: bool
    termination: str
    filter_events: Mapping[str, int] = field(default_factory=dict)
    dt: float = 1.0
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of steps taken ``T``."""
        return int(self.omega.size)

    @property
    def planner_failures(self) -> int:
        """Plans whose status is not a success (fallbacks, infeasible, failed)."""
        return sum(1 for s in self.status if not PlanStatus(s).success)

    def summary(self, window: int | None = None) -> dict[str, Any]:
        """Scalar figures of the run.

        Parameters
        ----------
        window : int, optional
            Average time series over the first ``window + 1`` samples only
            (clipped to the run), so runs of different lengths compare fairly.

        Returns
        -------
        dict
            ``mean_cov_trace`` (m^2), ``rmse`` (m), ``final_goal_distance``
            (true, m), ``reached``, ``steps``, ``mean_plan_time_s``,
            ``entropy_reduction`` (``H[0] - H[end]``, nats: positive means the
            belief gained information), ``filter_events`` (number of
            degenerate-weight events the filter recovered from),
            ``planner_failures``, ``path_length`` (m), ``control_effort``
            (``sum |omega| dt``, rad), ``termination``.
        """
        n = self.cov_trace.size if window is None else min(int(window) + 1, self.cov_trace.size)
        if n < 1:
            raise InvalidInputError(f"window must be >= 0, got {window!r}")
        err = self.error[:n]
        ent = self.entropy[:n]
        return {
            "mean_cov_trace": float(np.mean(self.cov_trace[:n])),
            "rmse": float(np.sqrt(np.mean(err * err))),
            "final_goal_distance": float(np.hypot(*(self.truth[-1, :2] - self.goal))),
            "reached": bool(self.reached),
            "steps": self.steps,
            "mean_plan_time_s": float(np.mean(self.plan_time)) if self.plan_time.size else 0.0,
            "entropy_reduction": float(ent[0] - ent[-1]),
            "filter_events": int(self.filter_events.get("degenerate", 0)),
            "planner_failures": self.planner_failures,
            "path_length": float(np.sum(np.hypot(*np.diff(self.truth[:, :2], axis=0).T))),
            "control_effort": float(np.sum(np.abs(self.omega)) * self.dt),
            "termination": self.termination,
        }

    def to_xarray(self) -> xarray.Dataset:
        """Return the run as an ``xarray.Dataset`` (dims ``time``, ``step``, ``state``), netCDF-ready.

        Returns
        -------
        xarray.Dataset
            Arrays with units in attrs; scalar summary figures in ``attrs``.
        """
        import xarray as xr

        t = np.arange(self.truth.shape[0]) * self.dt
        ts = np.arange(self.steps) * self.dt
        summ = self.summary()
        attrs: dict[str, Any] = {k: (int(v) if isinstance(v, bool) else v) for k, v in summ.items()}
        attrs.update({f"filter_events_{k}": int(v) for k, v in self.filter_events.items()})
        attrs.update({k: v for k, v in self.meta.items() if isinstance(v, (str, int, float))})
        attrs["goal_x"], attrs["goal_y"] = (float(self.goal[0]), float(self.goal[1]))
        attrs["goal_radius"] = float(self.goal_radius)
        return xr.Dataset(
            {
                "truth": (("time", "state"), self.truth, {"units": "m, m, rad"}),
                "estimate": (("time", "state"), self.estimate, {"units": "m, m, rad"}),
                "cov_trace": (("time",), self.cov_trace, {"units": "m2"}),
                "entropy": (("time",), self.entropy, {"units": "nat"}),
                "error": (("time",), self.error, {"units": "m"}),
                "measured": (("time",), self.measured.astype(np.int8)),
                "z": (("time",), self.z, {"units": "nT"}),
                "omega": (("step",), self.omega, {"units": "rad/s"}),
                "plan_time": (("step",), self.plan_time, {"units": "s"}),
                "status": (("step",), np.asarray(self.status, dtype=str)),
                "filter_event": (("step",), np.asarray(self.filter_event, dtype=str)),
            },
            coords={"time": ("time", t, {"units": "s"}), "step": ("step", ts, {"units": "s"}),
                    "state": ("state", ["x", "y", "theta"])},
            attrs=attrs,
        )


def simulate(
    problem: GuidanceProblem,
    planner: Planner,
    filter: Filter,
    start: ArrayLike,
    steps: int = 200,
    rng: RngLike = None,
    sensor: Magnetometer | None = None,
    p0: ArrayLike | None = None,
    initial_estimate: ArrayLike | None = None,
    progress: bool = False,
) -> Run:
    """Run one closed loop and record it.

    Parameters
    ----------
    problem : GuidanceProblem
        Map, vehicle, goal and goal radius (the planner holds its own copy).
    planner : Planner
        Asked ``planner.plan(filter.belief)`` at every step; ``omega[0]`` is applied.
    filter : Filter
        A :class:`~magopt.estimation.particle_filter.ParticleFilter` or grid filter; it is
        (re)initialised here around ``initial_estimate`` with covariance ``p0``.
    start : array_like, shape (3,)
        True start pose ``[x, y, theta]`` (m, m, rad); must be inside the map.
    steps : int
        Maximum number of steps (>= 1).
    rng : numpy.random.Generator or int or None
        Seed of the whole run (split into truth, sensor, filter and planner streams).
    sensor : Magnetometer, optional
        The *truth* sensor; default reads ``problem.map`` with noise ``problem.sigma``
        every step. The filter keeps its own measurement model.
    p0 : array_like, shape (3, 3), optional
        Initial filter covariance; default the filter's (the paper's P0).
    initial_estimate : array_like, shape (3,), optional
        Where the filter starts; default the true start (as in the paper).
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    Run
        The record; a planner failure never aborts the run (see ``Run.status``).
    """
    if not isinstance(problem, GuidanceProblem):
        raise InvalidInputError(f"problem must be a GuidanceProblem, got {type(problem).__name__}")
    if not isinstance(planner, Planner):
        raise InvalidInputError(f"planner must be a magopt Planner, got {type(planner).__name__}")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InvalidInputError(f"steps must be an integer >= 1, got {steps!r}")
    x = as_poses(start, "start")[0].copy()
    if not bool(problem.map.contains(x[None, :2])[0]):
        (x0, x1), (y0, y1) = problem.map.bounds
        raise InvalidInputError(f"start {x[:2].tolist()} is outside the map x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}] m")
    est0 = x if initial_estimate is None else as_poses(initial_estimate, "initial_estimate")[0]
    if isinstance(rng, np.random.SeedSequence):
        seq = rng
    elif isinstance(rng, np.random.Generator):
        seq = np.random.SeedSequence(int(rng.integers(0, 2**63 - 1)))
    elif rng is None or (isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0):
        seq = np.random.SeedSequence(None if rng is None else int(rng))
    else:
        raise InvalidInputError(f"rng must be a Generator, a SeedSequence, an int seed >= 0 or None, got {rng!r}")
    s_truth, s_sensor, s_filter, s_planner = seq.spawn(4)
    truth_rng = np.random.default_rng(s_truth)
    sensor_rng = np.random.default_rng(s_sensor)
    sensor = sensor if sensor is not None else Magnetometer(problem.map, sigma=problem.sigma)
    veh = problem.vehicle
    goal = problem.goal_xy
    radius = float(problem.goal_radius)  # type: ignore[arg-type]

    filter.reseed(np.random.default_rng(s_filter))
    reseed_planner = getattr(planner, "reseed", None)
    if callable(reseed_planner):
        reseed_planner(np.random.default_rng(s_planner))
    planner.reset()
    filter.initialize(est0, cov=p0)

    truths = [x.copy()]
    measured = [False]
    zs = [math.nan]
    if sensor.due(0):
        z = sensor.read(x, sensor_rng)
        filter.update(z)
        measured[0], zs[0] = True, z
    bel = filter.belief
    ests, traces, ents = [bel.mean], [bel.cov_trace], [bel.entropy]
    omegas: list[float] = []
    times: list[float] = []
    statuses: list[str] = []
    fevents: list[str] = []
    reached = False
    termination = "steps"
    high_info = False

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=int(steps), desc=f"simulate {planner.name}", leave=False)
    try:
        for k in range(int(steps)):
            if float(np.hypot(*(bel.mean[:2] - goal))) <= radius:
                reached = True
                termination = "goal"
                break
            t0 = time.perf_counter()
            plan = planner.plan(bel)
            times.append(time.perf_counter() - t0)
            statuses.append(plan.status.value)
            high_info = bool(plan.high_information)
            om = plan.first
            omegas.append(om)
            x = veh.step(x, om, rng=truth_rng)[0]
            x[2] = float(wrap_angle(x[2]))
            truths.append(x.copy())
            filter.predict(om)
            inside = bool(problem.map.contains(x[None, :2])[0])
            if inside and sensor.due(k + 1, high_info):
                z = sensor.read(x, sensor_rng)
                filter.update(z)
                measured.append(True)
                zs.append(z)
            else:
                measured.append(False)
                zs.append(math.nan)
            fevents.append(filter.last_event.name.lower())
            bel = filter.belief
            ests.append(bel.mean)
            traces.append(bel.cov_trace)
            ents.append(bel.entropy)
            if bar is not None:
                bar.update(1)
            if not inside:
                termination = "left_map"
                break
        else:
            if float(np.hypot(*(bel.mean[:2] - goal))) <= radius:
                reached = True
                termination = "goal"
    finally:
        if bar is not None:
            bar.close()

    truth_arr = np.asarray(truths)
    est_arr = np.asarray(ests)
    ev = {str(k): int(v) for k, v in filter.events.as_dict().items()}
    return Run(
        truth=truth_arr,
        estimate=est_arr,
        cov_trace=np.asarray(traces, dtype=float),
        entropy=np.asarray(ents, dtype=float),
        error=np.hypot(*(est_arr[:, :2] - truth_arr[:, :2]).T),
        omega=np.asarray(omegas, dtype=float),
        plan_time=np.asarray(times, dtype=float),
        status=tuple(statuses),
        filter_event=tuple(fevents),
        measured=np.asarray(measured, dtype=bool),
        z=np.asarray(zs, dtype=float),
        goal=goal.copy(),
        goal_radius=radius,
        reached=reached,
        termination=termination,
        filter_events=ev,
        dt=veh.dt,
        meta={
            "planner": planner.name,
            "w_goal": problem.w_goal,
            "w_obs": problem.w_obs,
            "horizon": problem.horizon,
            "metric": problem.metric,
            "sigma": problem.sigma,
        },
    )
