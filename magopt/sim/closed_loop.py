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
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from magopt.errors import InvalidInputError
from magopt.estimation.filtering import Filter
from magopt.estimation.sensor import Magnetometer
from magopt.estimation.vehicle import as_poses, wrap_angle
from magopt.guidance.planners.base import Planner
from magopt.guidance.problem import GuidanceProblem
from magopt.rng import RngLike
from magopt.sim.run import Run

if TYPE_CHECKING:
    pass

__all__ = ["simulate"]


def _map_label(problem: GuidanceProblem, map_name: str | None) -> str:
    if map_name is not None:
        if not isinstance(map_name, str) or not map_name:
            raise InvalidInputError(f"map_name must be a non-empty string or None, got {map_name!r}")
        return map_name
    attrs = problem.map.attrs
    return str(attrs["source_file"]) if "source_file" in attrs else "unnamed"


def _seed_label(rng: object, seq: np.random.SeedSequence) -> int | str:
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return int(rng)
    label = str(seq.entropy)
    return label if not seq.spawn_key else f"{label} spawn_key {list(seq.spawn_key)}"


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
    map_name: str | None = None,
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
    map_name : str, optional
        How the map is named in ``Run.meta["map"]`` (and run files): a built-in name or
        a file; default the file the map was read from, else ``"unnamed"``.

    Returns
    -------
    Run
        The record; a planner failure never aborts the run (see ``Run.status``).
        ``meta["seed"]`` reproduces it: the int seed given, else the entropy of the
        seed sequence actually used (a string, with its spawn key when it has one).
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
            "map": _map_label(problem, map_name),
            "seed": _seed_label(rng, seq),
            "planner": planner.name,
            "w_goal": problem.w_goal,
            "w_obs": problem.w_obs,
            "horizon": problem.horizon,
            "metric": problem.metric,
            "sigma": problem.sigma,
        },
    )
