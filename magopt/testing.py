"""The contracts every planner and every filter must pass: :func:`check_planner`, :func:`check_filter`.

A planner developer calls ``check_planner(make)`` with a factory
``make(problem) -> Planner``; the checks build their own small problems (a
Gaussian anomaly on a 6 m x 5 m grid, the same grid all flat, the goal under
the vehicle, a start at the map edge) so any planner can be checked without a
data file. Each check is a :class:`CheckResult`; :class:`PlannerReport`
collects them and :meth:`PlannerReport.raise_if_failed` raises with every
failure listed.

Examples
--------
>>> from magopt.guidance.planners.goal import GoalPlanner
>>> from magopt.testing import check_planner
>>> report = check_planner(lambda p: GoalPlanner(p))
>>> report.ok
True

A filter developer calls ``check_filter(make)`` with a factory
``make(map, vehicle, seed) -> Filter`` (see :func:`check_filter`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magopt.errors import InvalidInputError, MagoptError, OutsideMapError, PlannerError
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.filtering import Filter, FilterEvent, FilterEvents
from magopt.estimation.vehicle import Unicycle
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.problem import GuidanceProblem
from magopt.maps.grid import MagneticMap
from magopt.maps.sources import gaussian_source
from magopt.rng import as_generator

__all__ = [
    "CheckResult",
    "FilterReport",
    "PlannerReport",
    "check_filter",
    "check_planner",
    "default_problem",
    "flat_map",
    "test_map",
]

PlannerFactory = Callable[[GuidanceProblem], Planner]
FilterFactory = Callable[[MagneticMap, Unicycle, int], Filter]


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one contract check.

    Parameters
    ----------
    name : str
        Check name.
    passed : bool
        Whether it passed.
    message : str
        What was found (empty when it passed).
    """

    name: str
    passed: bool
    message: str = ""


class _Report:
    """What every contract report offers over its ``results``."""

    results: tuple[CheckResult, ...]

    @property
    def ok(self) -> bool:
        """Whether every check passed."""
        return all(r.passed for r in self.results)

    @property
    def failures(self) -> tuple[CheckResult, ...]:
        """The failed checks."""
        return tuple(r for r in self.results if not r.passed)

    def _failed(self) -> str:
        return "; ".join(f"{r.name}: {r.message}" for r in self.failures)


@dataclass(frozen=True)
class PlannerReport(_Report):
    """All contract checks of one planner.

    Parameters
    ----------
    planner : str
        Planner name.
    results : tuple of CheckResult
        One per check.
    """

    planner: str
    results: tuple[CheckResult, ...]

    def raise_if_failed(self) -> None:
        """Raise :class:`~magopt.errors.PlannerError` listing every failed check.

        Raises
        ------
        PlannerError
            If any check failed.
        """
        if not self.ok:
            raise PlannerError(f"planner {self.planner!r} fails the contract: {self._failed()}")


@dataclass(frozen=True)
class FilterReport(_Report):
    """All contract checks of one filter.

    Parameters
    ----------
    filter : str
        Filter class name.
    results : tuple of CheckResult
        One per check.
    """

    filter: str
    results: tuple[CheckResult, ...]

    def raise_if_failed(self) -> None:
        """Raise :class:`~magopt.errors.MagoptError` listing every failed check.

        Raises
        ------
        MagoptError
            If any check failed.
        """
        if not self.ok:
            raise MagoptError(f"filter {self.filter!r} fails the contract: {self._failed()}")


def _run(results: list[CheckResult], check: str, fn: Callable[[], list[str]]) -> None:
    """Run one check, recording an exception as a failure."""
    try:
        errs = fn()
    except Exception as exc:
        errs = [f"raised {type(exc).__name__}: {exc}"]
    results.append(CheckResult(check, not errs, "; ".join(errs)))


def test_map(spacing: float = 0.25) -> MagneticMap:
    """The contract's test map: a 3000 nT Gaussian anomaly on x in [-3, 3], y in [-2.5, 2.5] m.

    Parameters
    ----------
    spacing : float
        Grid spacing, metres.

    Returns
    -------
    MagneticMap
        The map (no heading model).
    """
    x = np.arange(-3.0, 3.0 + 1e-9, spacing)
    y = np.arange(-2.5, 2.5 + 1e-9, spacing)
    return MagneticMap.from_grid(x, y, gaussian_source(x, y, amplitude=3000.0, center=(0.3, -0.4), width=1.0))


test_map.__test__ = False  # type: ignore[attr-defined]  # not a pytest test


def flat_map(like: MagneticMap, value: float = 50.0) -> MagneticMap:
    """Build a constant field on the grid of another map.

    Parameters
    ----------
    like : MagneticMap
        Map whose axes are copied.
    value : float
        The constant, nT.

    Returns
    -------
    MagneticMap
        All gradients zero: no information anywhere.
    """
    return MagneticMap.from_grid(like.x, like.y, np.full(like.shape, float(value)))


def default_problem(horizon: int = 5) -> GuidanceProblem:
    """Build the contract's default problem on :func:`test_map` (paper weights, 100 nT).

    Parameters
    ----------
    horizon : int
        Planning horizon, steps.

    Returns
    -------
    GuidanceProblem
        Goal (2.0, 1.5) m, ``w_goal = 1``, ``w_obs = 1.5``.
    """
    return GuidanceProblem(test_map(), Unicycle(), goal=(2.0, 1.5), w_goal=1.0, w_obs=1.5, horizon=horizon)


def _belief(pose: np.ndarray, seed: int, n: int = 200) -> ParticleBelief:
    g = as_generator(seed)
    parts = pose + g.standard_normal((n, 3)) * np.array([0.05, 0.05, math.radians(2.0)])
    return ParticleBelief(parts)


def _validate(plan: object, prob: GuidanceProblem, start: np.ndarray, name: str) -> list[str]:
    errs: list[str] = []
    if not isinstance(plan, Plan):
        return [f"{name}: plan() returned {type(plan).__name__}, not a Plan"]
    H = plan.omega.size
    if plan.states.shape != (H + 1, 3):
        errs.append(f"{name}: states shape {plan.states.shape} != ({H + 1}, 3)")
        return errs
    if not np.all(np.isfinite(plan.states)):
        errs.append(f"{name}: states contain non-finite values")
    if not (isinstance(plan.cost, float) and not math.isnan(plan.cost)):
        errs.append(f"{name}: cost is {plan.cost!r} (must be a float, never NaN)")
    for k, v in plan.terms.items():
        if math.isnan(v):
            errs.append(f"{name}: term {k!r} is NaN")
    if plan.status.success and not math.isfinite(plan.cost):
        errs.append(f"{name}: status {plan.status.name} with a non-finite cost {plan.cost}")
    if not (isinstance(plan.solve_time, float) and plan.solve_time >= 0):
        errs.append(f"{name}: solve_time {plan.solve_time!r} must be seconds >= 0")
    veh = prob.vehicle
    if np.any(np.abs(plan.omega) > math.pi / veh.dt):
        errs.append(
            f"{name}: |omega| up to {float(np.max(np.abs(plan.omega))):g} exceeds pi/dt rad/s "
            "(degrees instead of rad/s?)"
        )
    if not np.allclose(plan.states[0, :2], start[:2], atol=1e-6 + 3 * veh.step_length):
        errs.append(f"{name}: states[0] {plan.states[0].tolist()} is not the planning state {start.tolist()}")
    if np.all(np.isfinite(plan.states)):
        pred = veh.rollout(plan.states[0], plan.omega)
        if not np.allclose(pred[:, :2], plan.states[:, :2], atol=1e-6 * max(1.0, veh.step_length * H)):
            errs.append(f"{name}: states do not follow the unicycle under omega (units or model mismatch)")
    return errs


def check_planner(
    planner: PlannerFactory | Planner,
    problem: GuidanceProblem | None = None,
    *,
    seed: int = 0,
    raise_on_failure: bool = False,
) -> PlannerReport:
    """Check a planner against the contract every magopt planner must pass.

    Checks: a valid :class:`~magopt.guidance.planners.base.Plan` of the right shapes
    and units (``omega`` (H,) in rad/s, ``states`` (H + 1, 3) starting at the
    belief mean and following the unicycle, float cost, never NaN); the
    predicted positions keep the map margin from a start inside; the same
    seed gives the same plan; a belief at the goal gives ``GOAL_REACHED``
    with a valid plan; a start at the map edge heading out gives a valid plan
    whose predicted positions stay in the map (or an ``INFEASIBLE`` plan that
    turns back); an all-flat map gives a finite plan (no NaN; the information
    term stays finite thanks to its regularisation).

    Parameters
    ----------
    planner : callable or Planner
        A factory ``make(problem) -> Planner`` (preferred: the checks build
        their own problems), or a planner instance (its problem is used, and
        the derived problems get ``type(planner)(problem)``).
    problem : GuidanceProblem, optional
        Base problem; default :func:`default_problem`.
    seed : int
        Seed of the beliefs and of the planners' ``reseed`` (if they have one).
    raise_on_failure : bool
        Raise :class:`~magopt.errors.PlannerError` if any check fails.

    Returns
    -------
    PlannerReport
        The results.
    """
    if isinstance(planner, Planner):
        inst = planner
        base = planner.problem if problem is None else problem

        def make(p: GuidanceProblem) -> Planner:
            if p is inst.problem:
                return inst
            return type(inst)(p)  # type: ignore[call-arg]

    elif callable(planner):
        make = planner  # type: ignore[assignment]
        base = default_problem() if problem is None else problem
    else:
        raise InvalidInputError(f"planner must be a Planner or a factory make(problem) -> Planner, got {planner!r}")
    if not isinstance(base, GuidanceProblem):
        raise InvalidInputError(f"problem must be a GuidanceProblem, got {type(base).__name__}")

    def build(p: GuidanceProblem) -> Planner:
        pl = make(p)
        if not isinstance(pl, Planner):
            raise InvalidInputError(f"the factory returned {type(pl).__name__}, not a Planner")
        reseed = getattr(pl, "reseed", None)
        if callable(reseed):
            reseed(seed)
        pl.reset()
        return pl

    results: list[CheckResult] = []
    name = "?"

    def run(check: str, fn: Callable[[], list[str]]) -> None:
        _run(results, check, fn)

    (x0, x1), (y0, y1) = base.inner_bounds
    g = base.goal_xy
    # a start inside, a cell or more from the edge, facing roughly away from the goal
    cx = x0 + 0.15 * (x1 - x0)
    cy = y0 + 0.5 * (y1 - y0)
    start = np.array([cx, cy, math.atan2(g[1] - cy, g[0] - cx) + 0.5])

    def valid_inside() -> list[str]:
        nonlocal name
        pl = build(base)
        name = pl.name
        bel = _belief(start, seed)
        plan = pl.plan(bel)
        errs = _validate(plan, base, bel.mean, "inside start")
        if plan.omega.size != base.horizon:
            errs.append(f"omega has {plan.omega.size} steps, the problem's horizon is {base.horizon}")
        if not errs and not bool(np.all(base.map.contains(plan.states[1:, :2]))):
            errs.append("predicted positions leave the map")
        if not errs and plan.status.success and not bool(np.all(base.inside(plan.states[1:, :2]))):
            errs.append("predicted positions leave the map margin although the plan reports success")
        if not errs and plan.status in (PlanStatus.INFEASIBLE, PlanStatus.FAILED, PlanStatus.GOAL_REACHED):
            errs.append(f"status {plan.status.name} for an easy start well inside, away from the goal")
        return errs

    def deterministic() -> list[str]:
        bel = _belief(start, seed)
        a = build(base).plan(bel)
        b = build(base).plan(bel)
        if not (np.array_equal(a.omega, b.omega) and np.array_equal(a.states, b.states)):
            return ["two planners built alike, given the same seed and belief, planned differently"]
        return []

    def goal_reached() -> list[str]:
        at = np.array([g[0], g[1], 0.3])
        pl = build(base)
        plan = pl.plan(ParticleBelief.point(at))
        errs = _validate(plan, base, at, "at goal")
        if plan.status is not PlanStatus.GOAL_REACHED:
            errs.append(f"status {plan.status.name} with the belief mean on the goal (expected GOAL_REACHED)")
        return errs

    def edge_start() -> list[str]:
        # on the margin line at mid-height, heading straight out of the map
        e = np.array([x1, 0.5 * (y0 + y1), 0.0])
        pl = build(base)
        plan = pl.plan(ParticleBelief.point(e))
        errs = _validate(plan, base, e, "edge start")
        if errs:
            return errs
        if not bool(np.all(base.map.contains(plan.states[:, :2]))):
            errs.append("from the edge the predicted positions leave the map")
        return errs

    def flat() -> list[str]:
        fp = base.with_(map=flat_map(base.map))
        pl = build(fp)
        bel = _belief(start, seed)
        plan = pl.plan(bel)
        errs = _validate(plan, fp, bel.mean, "flat map")
        if not errs and not math.isfinite(plan.cost):
            errs.append(f"cost {plan.cost} on the flat map (the information term must stay finite)")
        for k, v in plan.terms.items():
            if not math.isfinite(v):
                errs.append(f"term {k!r} = {v} on the flat map")
        return errs

    run("valid_plan_inside", valid_inside)
    run("deterministic", deterministic)
    run("goal_reached", goal_reached)
    run("edge_start", edge_start)
    run("flat_map", flat)
    report = PlannerReport(name, tuple(results))
    if raise_on_failure:
        report.raise_if_failed()
    return report


def _belief_errors(f: Filter, where: str) -> list[str]:
    """Shapes, units and finiteness of a filter's belief."""
    b = f.belief
    mean, cov = np.asarray(b.mean), np.asarray(b.cov)
    errs: list[str] = []
    if mean.shape != (3,) or cov.shape != (3, 3):
        return [f"{where}: belief mean {mean.shape} / cov {cov.shape}, expected (3,) / (3, 3)"]
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov)) and math.isfinite(float(b.entropy))):
        errs.append(f"{where}: non-finite belief (mean {mean.tolist()})")
    elif not -math.pi <= float(mean[2]) < math.pi + 1e-12:
        errs.append(f"{where}: mean heading {float(mean[2]):g} not wrapped to [-pi, pi) rad")
    elif not math.isclose(float(b.cov_trace), float(np.trace(cov[:2, :2])), rel_tol=1e-6, abs_tol=1e-12):
        errs.append(f"{where}: cov_trace {float(b.cov_trace):g} is not the position trace of cov (m^2)")
    ev = f.events
    if not isinstance(ev, FilterEvents) or not isinstance(f.last_event, FilterEvent):
        errs.append(f"{where}: events / last_event are {type(ev).__name__} / {type(f.last_event).__name__}")
    return errs


def check_filter(
    make: FilterFactory, map: MagneticMap | None = None, *, seed: int = 0, raise_on_failure: bool = False
) -> FilterReport:
    """Check a filter against the contract every magopt filter must pass.

    Checks: it is a :class:`~magopt.estimation.filtering.Filter`; before
    ``initialize`` the step and the belief raise
    :class:`~magopt.errors.MagoptError`; ``initialize(pose)`` gives a belief of
    the right shapes and units (mean (3,) near the pose, cov (3, 3) near the
    paper's P0 in m^2 and rad^2, heading wrapped, ``cov_trace`` the position
    trace) and zero events; ``predict`` moves the mean by the step
    (``speed * dt`` along the heading, the heading by ``omega * dt``: rad/s);
    the same seed gives the same numbers and ``reseed`` restarts the stream;
    bad input raises :class:`~magopt.errors.InvalidInputError` and changes
    nothing; degenerate weights (everything driven off the map, an impossible
    reading) are recovered from, counted, and leave a finite belief inside the
    map; ``initialize`` resets the counts.

    Parameters
    ----------
    make : callable
        ``make(map, vehicle, seed) -> Filter`` (the filter's magnetometer noise
        100 nT, the paper's).
    map : MagneticMap, optional
        The map; default :func:`test_map`.
    seed : int
        Seed given to the factory.
    raise_on_failure : bool
        Raise :class:`~magopt.errors.MagoptError` if any check fails.

    Returns
    -------
    FilterReport
        The results.

    Examples
    --------
    >>> from magopt.estimation.grid_filter import GridFilter
    >>> check_filter(lambda m, v, s: GridFilter(m, v, rng=s)).ok
    True
    """
    m = test_map() if map is None else map
    if not isinstance(m, MagneticMap):
        raise InvalidInputError(f"map must be a MagneticMap, got {type(m).__name__}")
    veh = Unicycle()
    (x0, x1), (y0, y1) = m.bounds
    pose = np.array([x0 + 0.4 * (x1 - x0), y0 + 0.45 * (y1 - y0), 0.3])
    z0 = float(m.value(pose[None, :2])[0])
    results: list[CheckResult] = []
    name = "?"

    def build(s: int = seed, start: bool = True) -> Filter:
        nonlocal name
        f = make(m, veh, s)
        name = type(f).__name__
        if start:
            f.initialize(pose)
        return f

    def steps(f: Filter, n: int = 6) -> NDArray[np.float64]:
        out = []
        for k in range(n):
            f.predict(0.1 * (-1) ** k)
            f.update(z0 + 30.0 * k)
            out.append(np.r_[f.belief.mean, np.ravel(f.belief.cov)])
        return np.array(out)

    def protocol() -> list[str]:
        f = build(start=False)
        # on the class: an instance's properties raise before initialize
        lack = [a for a in dir(Filter) if not a.startswith("_") and not hasattr(type(f), a)]
        errs = [f"{name} lacks {', '.join(lack)} of the Filter protocol"] if lack else []
        for what, call in (("predict", lambda: f.predict(0.0)), ("update", lambda: f.update(z0)),
                           ("belief", lambda: f.belief)):  # fmt: skip
            try:
                call()
                errs.append(f"{what} before initialize did not raise")
            except MagoptError:
                pass
        return errs

    def initialized() -> list[str]:
        f = build()
        errs = _belief_errors(f, "after initialize")
        if errs:
            return errs
        b = f.belief
        if np.linalg.norm(np.asarray(b.mean[:2]) - pose[:2]) > 0.05:
            errs.append(f"mean {np.asarray(b.mean).tolist()} is not near the pose {pose.tolist()}")
        hi = 2.0 * 0.02 + max(m.spacing) ** 2 / 3.0  # a grid adds up to a cell's variance per axis
        if not 0.5 * 0.02 < float(b.cov_trace) < hi:
            errs.append(f"cov_trace {float(b.cov_trace):g} m^2, expected about the paper's P0 0.02 m^2")
        if f.events != FilterEvents() or f.last_event is not FilterEvent.NONE:
            errs.append(f"events {f.events} / {f.last_event!r} after initialize, expected none")
        return errs

    def moves() -> list[str]:
        f = build()
        before = np.asarray(f.belief.mean).copy()
        f.predict(0.2)
        errs = _belief_errors(f, "after predict")
        after = np.asarray(f.belief.mean)
        step = after[:2] - before[:2]
        want = veh.step_length * np.array([math.cos(pose[2]), math.sin(pose[2])])
        if not errs and np.linalg.norm(step - want) > 0.3 * veh.step_length:
            errs.append(f"predict moved the mean by {step.tolist()} m, expected about {want.tolist()} m")
        turn = float((after[2] - before[2] + math.pi) % (2 * math.pi) - math.pi)
        if not errs and abs(turn - 0.2 * veh.dt) > 0.02:
            errs.append(f"predict(0.2 rad/s) turned the mean heading by {turn:g} rad, expected {0.2 * veh.dt:g}")
        return errs

    def reproducible() -> list[str]:
        errs = []
        if not np.array_equal(steps(build()), steps(build())):
            errs.append("two filters built with the same seed gave different numbers")
        a, b = build(seed + 1), build(seed + 2)
        a.reseed(seed + 3)
        b.reseed(seed + 3)
        a.initialize(pose)
        b.initialize(pose)
        if not np.array_equal(steps(a), steps(b)):
            errs.append("after reseed with the same seed two filters gave different numbers")
        return errs

    def bad_input() -> list[str]:
        f = build()
        before = np.r_[f.belief.mean, np.ravel(f.belief.cov)]
        errs = []
        bad = {
            "update(nan)": lambda: f.update(math.nan), "update(inf)": lambda: f.update(math.inf),
            "update(z, heading=nan)": lambda: f.update(z0, heading=math.nan),
            "predict(nan)": lambda: f.predict(math.nan), "predict(0, speed=-1)": lambda: f.predict(0.0, speed=-1.0),
            "initialize([x, y])": lambda: f.initialize(pose[:2]),
            "initialize(pose, cov (2, 2))": lambda: f.initialize(pose, np.eye(2)),
        }  # fmt: skip
        for what, call in bad.items():
            try:
                call()
                errs.append(f"{what} did not raise")
            except InvalidInputError:
                pass
        try:
            f.initialize(np.array([x1 + 10.0 * (x1 - x0), pose[1], 0.0]))
            errs.append("initialize outside the map did not raise")
        except OutsideMapError:
            pass
        if not np.array_equal(before, np.r_[f.belief.mean, np.ravel(f.belief.cov)]) or f.events != FilterEvents():
            errs.append("a rejected call changed the belief or the events")
        return errs

    def degenerate() -> list[str]:
        f = build()
        f.predict(0.0, speed=1000.0 * max(x1 - x0, y1 - y0))  # everything leaves the map
        errs = _belief_errors(f, "after leaving the map")
        ev = f.events
        if f.last_event is not FilterEvent.RECOVERED or (ev.degenerate, ev.recovered) != (1, 1):
            errs.append(f"leaving the map: {f.last_event!r}, {ev}; expected RECOVERED with one degenerate event")
        if not bool(m.contains(np.asarray(f.belief.mean)[None, :2])[0]):
            errs.append("the recovered belief's mean is outside the map")
        f.predict(0.0)
        if f.last_event is FilterEvent.RECOVERED:
            errs.append("last_event stayed RECOVERED in the next step")
        with np.errstate(all="ignore"):
            f.update(1e300)  # finite, impossible everywhere
        ev = f.events
        if (ev.degenerate, ev.dropped_readings) != (2, 1) or f.last_event is not FilterEvent.RECOVERED:
            errs.append(f"an impossible reading: {f.last_event!r}, {ev}; expected RECOVERED and a dropped reading")
        errs += _belief_errors(f, "after an impossible reading")
        f.initialize(pose)
        if f.events != FilterEvents():
            errs.append(f"initialize did not reset the events: {f.events}")
        return errs

    checks = {"protocol": protocol, "initialize": initialized, "predict_moves": moves,
              "reproducible": reproducible, "bad_input": bad_input, "degenerate": degenerate}  # fmt: skip
    for check, fn in checks.items():
        _run(results, check, fn)
    report = FilterReport(name, tuple(results))
    if raise_on_failure:
        report.raise_if_failed()
    return report
