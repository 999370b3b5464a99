"""The contract every planner must pass: :func:`check_planner`.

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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from magopt.errors import InvalidInputError, PlannerError
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.vehicle import Unicycle
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.problem import GuidanceProblem
from magopt.maps.grid import MagneticMap
from magopt.maps.sources import gaussian_source
from magopt.rng import as_generator

__all__ = ["CheckResult", "PlannerReport", "check_planner", "default_problem", "flat_map", "test_map"]

PlannerFactory = Callable[[GuidanceProblem], Planner]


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


@dataclass(frozen=True)
class PlannerReport:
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

    @property
    def ok(self) -> bool:
        """Whether every check passed."""
        return all(r.passed for r in self.results)

    @property
    def failures(self) -> tuple[CheckResult, ...]:
        """The failed checks."""
        return tuple(r for r in self.results if not r.passed)

    def raise_if_failed(self) -> None:
        """Raise :class:`~magopt.errors.PlannerError` listing every failed check.

        Raises
        ------
        PlannerError
            If any check failed.
        """
        if not self.ok:
            lines = "; ".join(f"{r.name}: {r.message}" for r in self.failures)
            raise PlannerError(f"planner {self.planner!r} fails the contract: {lines}")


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
        try:
            errs = fn()
        except Exception as exc:
            errs = [f"raised {type(exc).__name__}: {exc}"]
        results.append(CheckResult(check, not errs, "; ".join(errs)))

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
