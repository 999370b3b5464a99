"""DPPlanner: exact against brute force, pruned == full, options, and the planner contract."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.guidance.planners.base import PlanStatus
from magopt.guidance.planners.dp import DPPlanner, cell_metric_lower_bounds
from magopt.guidance.planners.goal import GoalPlanner
from magopt.testing import check_planner, default_problem

ACT_DEG = (-45.0, -22.0, 0.0, 22.0, 45.0)


@pytest.fixture(scope="module")
def base() -> mo.GuidanceProblem:
    return default_problem(horizon=4)


def _brute(prob: mo.GuidanceProblem, starts: np.ndarray, w: np.ndarray, acts_deg=ACT_DEG):
    acts = np.deg2rad(acts_deg)
    seqs = np.array(list(itertools.product(acts, repeat=prob.horizon)))
    ok = prob.feasible(prob.vehicle.rollout(starts[0], seqs))
    total = np.zeros(len(seqs))
    for s, wt in zip(starts, w, strict=True):
        if wt > 0:
            c, _ = prob.path_cost(prob.vehicle.rollout(s, seqs), check_feasible=False)
            total += wt * c
    total = np.where(ok, total, np.inf)
    b = int(np.argmin(total))
    return seqs[b], total[b], np.sort(total)


STARTS = [(-2.0, -1.0, 0.3), (0.5, 0.8, -2.0), (-1.0, 1.5, 1.0), (1.2, -1.5, 2.8)]


@pytest.mark.parametrize("metric", ["neg_logdet", "inv_det", "trace_inv", "min_eig", "fisher"])
@pytest.mark.parametrize("normalize", [True, False])
@pytest.mark.parametrize("search", ["full", "pruned"])
def test_dp_equals_brute_force(base: mo.GuidanceProblem, metric: str, normalize: bool, search: str) -> None:
    prob = base.with_(metric=metric, normalize=normalize)
    dp = DPPlanner(prob, search=search)
    for start in STARTS:
        s = np.array(start)
        om, best, srt = _brute(prob, s[None], np.ones(1))
        plan = dp.plan(s)
        assert plan.cost == pytest.approx(best, rel=1e-10, abs=1e-10)
        if srt[1] - srt[0] > 1e-9 * (1 + abs(best)):  # unique optimum
            np.testing.assert_allclose(plan.omega, om)
        assert plan.terms["goal"] + plan.terms["obs"] == pytest.approx(plan.cost, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(plan.states, prob.vehicle.rollout(s, plan.omega))


@pytest.mark.parametrize("w_obs", [0.0, 0.5, 1.5, 4.0])
@pytest.mark.parametrize("metric", ["neg_logdet", "inv_det", "trace_inv", "min_eig", "fisher"])
def test_pruned_equals_full(base: mo.GuidanceProblem, w_obs: float, metric: str) -> None:
    prob = base.with_(horizon=6, w_obs=w_obs, metric=metric)
    full = DPPlanner(prob, search="full")
    pruned = DPPlanner(prob, search="pruned")
    rng = np.random.default_rng(7)
    (x0, x1), (y0, y1) = prob.inner_bounds
    for _ in range(4):
        s = np.array([rng.uniform(x0 + 0.3, x1 - 0.3), rng.uniform(y0 + 0.3, y1 - 0.3), rng.uniform(-np.pi, np.pi)])
        a, b = full.plan(s), pruned.plan(s)
        assert b.cost == pytest.approx(a.cost, rel=1e-10, abs=1e-10)
        assert b.info["leaves"] <= a.info["leaves"]


def test_pruning_prunes_when_goal_dominates(base: mo.GuidanceProblem) -> None:
    prob = base.with_(horizon=7, w_obs=0.0)
    plan = DPPlanner(prob, search="pruned").plan(np.array([-2.0, -1.0, 0.0]))
    assert plan.info["leaves"] < 5**7 / 10


def test_cell_bounds_are_lower_bounds(base: mo.GuidanceProblem) -> None:
    for metric in ["neg_logdet", "inv_det", "trace_inv", "min_eig"]:
        prob = base.with_(metric=metric)
        lb = cell_metric_lower_bounds(prob)
        tab = prob.map.table
        rng = np.random.default_rng(1)
        n = 4000
        i = rng.integers(0, lb.shape[0], n)
        j = rng.integers(0, lb.shape[1], n)
        px = tab.bx[i] + rng.random(n) * np.diff(tab.bx)[i]
        py = tab.by[j] + rng.random(n) * np.diff(tab.by)[j]
        vals = prob.metric_values(np.c_[px, py, rng.uniform(-np.pi, np.pi, n)])
        assert np.all(vals >= lb[i, j]), metric


def test_expected_mode_equals_brute_force_on_the_same_samples(base: mo.GuidanceProblem) -> None:
    rng = np.random.default_rng(3)
    parts = np.array([-1.0, 0.5, 0.4]) + rng.standard_normal((300, 3)) * [0.1, 0.1, 0.05]
    bel = mo.ParticleBelief(parts, log_weights=rng.normal(size=300))
    dp = DPPlanner(base, belief_mode="expected", samples=6, rng=11)
    plan = dp.plan(bel)
    idx = np.random.default_rng(11).choice(bel.n, size=6, replace=True, p=bel.weights)
    starts = np.vstack([bel.mean[None], parts[idx]])
    w = np.r_[0.0, np.full(6, 1 / 6)]
    _, best, _ = _brute(base, starts, w)
    assert plan.cost == pytest.approx(best, rel=1e-10)
    # the same seed gives the same plan; pruned gives the same optimum
    again = DPPlanner(base, belief_mode="expected", samples=6, rng=11).plan(bel)
    np.testing.assert_array_equal(plan.omega, again.omega)
    pr = DPPlanner(base, belief_mode="expected", samples=6, rng=11, search="pruned").plan(bel)
    assert pr.cost == pytest.approx(plan.cost, rel=1e-10)


def test_expected_mode_needs_particles(base: mo.GuidanceProblem) -> None:
    class GaussBelief:
        mean = np.array([0.0, 0.0, 0.0])
        cov = np.eye(3) * 0.01
        cov_trace = 0.02
        entropy = 0.0

    with pytest.raises(InvalidInputError, match="ParticleBelief"):
        DPPlanner(base, belief_mode="expected").plan(GaussBelief())


def test_infeasible_turns_back(base: mo.GuidanceProblem) -> None:
    (_, x1), _ = base.inner_bounds
    start = np.array([x1, 0.0, 0.0])  # on the margin, heading straight out
    plan = DPPlanner(base).plan(start)
    assert plan.status is PlanStatus.INFEASIBLE
    assert plan.omega[0] != 0.0 and np.all(base.map.contains(plan.states[:, :2]))


def test_goal_reached_status(base: mo.GuidanceProblem) -> None:
    plan = DPPlanner(base).plan(np.r_[base.goal_xy, 0.0])
    assert plan.status is PlanStatus.GOAL_REACHED and plan.omega.shape == (base.horizon,)


def test_hybrid_rules(base: mo.GuidanceProblem) -> None:
    s = np.array([-1.0, 0.8, -0.3])
    goal_only = DPPlanner(base.with_(w_obs=0.0)).plan(s)
    sharp = mo.ParticleBelief(s + np.zeros((5, 3)) + np.linspace(-1e-3, 1e-3, 5)[:, None])
    off = DPPlanner(base, hybrid_cov_trace=0.01).plan(sharp)
    assert off.info["info_active"] is False
    np.testing.assert_allclose(off.omega, goal_only.omega)
    on = DPPlanner(base, hybrid_cov_trace=1e-12).plan(sharp)
    assert on.info["info_active"] is True
    # a gain threshold no plan can beat falls back to the goal plan, scored under the full cost
    g = DPPlanner(base, hybrid_gain=1e9).plan(s)
    assert g.info["info_active"] is False
    np.testing.assert_allclose(g.omega, goal_only.omega)
    c, _ = base.horizon_cost(s, g.omega)
    assert g.cost == pytest.approx(float(c[0]), rel=1e-10)


def test_high_information_flag(base: mo.GuidanceProblem) -> None:
    dp = DPPlanner(base)
    near = dp.plan(np.array([1.0, 0.4, 0.0]))  # about one width from the anomaly centre: strong gradients
    far = dp.plan(np.array([-2.6, 2.0, 0.0]))  # a corner: flat
    assert near.info["information_level"] < far.info["information_level"]
    assert near.high_information and not far.high_information


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"actions_deg": []}, "at least one"),
        ({"actions_deg": [0, 0]}, "distinct"),
        ({"actions_deg": ["a"]}, "numbers"),
        ({"search": "greedy"}, "'auto', 'full', 'pruned'"),
        ({"belief_mode": "median"}, "'mean', 'expected'"),
        ({"samples": 0}, "samples"),
        ({"hybrid_gain": -1.0}, "hybrid_gain"),
    ],
)
def test_validation(base: mo.GuidanceProblem, kwargs: dict, match: str) -> None:
    with pytest.raises(InvalidInputError, match=match):
        DPPlanner(base, **kwargs)


@pytest.mark.parametrize(
    "make",
    [
        lambda p: GoalPlanner(p),
        lambda p: DPPlanner(p),
        lambda p: DPPlanner(p, search="pruned"),
        lambda p: DPPlanner(p, belief_mode="expected", samples=4),
        lambda p: DPPlanner(p.with_(metric="fisher")),
        lambda p: DPPlanner(p.with_(metric="inv_det", normalize=False)),
    ],
    ids=["goal", "dp", "dp-pruned", "dp-expected", "dp-fisher", "dp-raw-invdet"],
)
def test_check_planner(make) -> None:
    report = check_planner(make)
    assert report.ok, report.failures


def test_check_planner_catches_a_bad_planner() -> None:
    class Degrees(GoalPlanner):
        def plan(self, belief, goal=None):
            p = super().plan(belief, goal)
            return mo.Plan(omega=np.rad2deg(p.omega), states=p.states, cost=p.cost, status=p.status)

    report = check_planner(lambda p: Degrees(p))
    assert not report.ok
    assert any("rad/s" in r.message or "unicycle" in r.message for r in report.failures)
    with pytest.raises(mo.errors.PlannerError, match="contract"):
        report.raise_if_failed()


def test_check_planner_accepts_an_instance() -> None:
    report = check_planner(DPPlanner(default_problem(horizon=3), search="pruned"))
    assert report.ok, report.failures
    assert [r.name for r in report.results] == [
        "valid_plan_inside", "deterministic", "goal_reached", "edge_start", "flat_map"
    ]


def test_pure_goal_problem_shares_the_normalization(base: mo.GuidanceProblem) -> None:
    w0 = base.with_weights(w_obs=0.0)
    assert w0.w_obs == 0.0 and w0.w_goal == base.w_goal
    assert w0.normalization is base.normalization
    assert DPPlanner(base)._goal_problem().normalization is base.normalization


def test_registry_builds_every_planner_with_its_own_options(base: mo.GuidanceProblem) -> None:
    from magopt.guidance.planners import PLANNER_NAMES, PLANNERS, build_planner, make_planner, rate_options

    assert PLANNER_NAMES == ("goal", "dp", "nlp", "eer") == tuple(PLANNERS)
    assert make_planner("dp", base, actions_deg=[-30, 0, 30]).actions_deg == (-30.0, 0.0, 30.0)
    assert make_planner("goal", base, max_rate_deg=20.0).max_rate_deg == 20.0
    assert rate_options("goal", [-30, 10]) == {"max_rate_deg": 30.0}
    assert rate_options("eer", [-30, 10]) == {"actions_deg": [-30, 10]}
    assert rate_options("dp", None) == {}
    assert build_planner("goal", base, actions_deg=[-10, 10]).max_rate_deg == 10.0
    with pytest.raises(InvalidInputError, match="actions_deg"):
        make_planner("dp", base, max_rate_deg=10.0)
    with pytest.raises(InvalidInputError, match="unknown planner"):
        make_planner("astar", base)


def test_steering_helpers(base: mo.GuidanceProblem) -> None:
    from magopt.guidance.planners import steering

    pose = np.array([0.3, -0.2, 0.4])
    x, y, th = steering.unicycle_step(pose[0], pose[1], pose[2], 0.1, base.vehicle.speed, base.vehicle.dt)
    np.testing.assert_allclose([x, y, th], base.vehicle.step(pose, 0.1)[0], rtol=0, atol=1e-15)
    acts = np.radians([-45.0, 0.0, 45.0])
    om = steering.turn_back(base, pose, acts, 4)
    assert om.shape == (4,) and set(om.tolist()) <= set(acts.tolist())
    c = steering.map_centre(base)
    ends = [np.full(3, a) for a in acts]
    k = steering.nearest_to_centre(base, pose, ends)
    d = [np.hypot(*(base.vehicle.rollout(pose, e)[-1, :2] - c)) for e in ends]
    assert k == int(np.argmin(d))
    omega, turned = steering.pursuit(base, pose, 5, base.goal_xy, np.radians(45.0))
    assert omega.shape == (5,) and np.all(np.abs(omega) <= np.radians(45.0) + 1e-12) and not turned


# ---------------------------------------------------------------- the mission ends at the goal (arrival)
def _near_goal(prob: mo.GuidanceProblem, n: int, seed: int, steps: tuple[float, float] = (2.0, 6.0)) -> np.ndarray:
    """``n`` poses ``steps`` step lengths outside the goal disk, random bearings, headings within 70 deg of the goal."""
    rng = np.random.default_rng(seed)
    ell, r = prob.vehicle.step_length, float(prob.goal_radius)
    d = r + rng.uniform(*steps, n) * ell
    b = rng.uniform(-np.pi, np.pi, n)
    g = prob.goal_xy
    return np.c_[g[0] + d * np.cos(b), g[1] + d * np.sin(b), b + np.pi + rng.uniform(-1.2, 1.2, n)]


def _arrival_matters(prob: mo.GuidanceProblem, s: np.ndarray) -> bool:
    """Some sequence from ``s`` has a stage with ``a < 1`` (the goal disk is within the horizon's reach)."""
    from magopt.guidance.numpy_cost import travelling

    seqs = np.array(list(itertools.product(np.deg2rad(ACT_DEG), repeat=prob.horizon)))
    return bool(np.min(travelling(prob, prob.vehicle.rollout(s, seqs))) < 1.0)


@pytest.mark.parametrize("metric", ["neg_logdet", "inv_det", "trace_inv", "min_eig", "fisher"])
@pytest.mark.parametrize("search", ["full", "pruned"])
@pytest.mark.parametrize("stages", ["all", "paper"])
def test_dp_equals_brute_force_near_the_goal(base: mo.GuidanceProblem, metric: str, search: str, stages: str) -> None:
    # starts 1-4.5 steps outside the disk with H = 4: stages inside it (a = 0) and at its rim (0 < a < 1)
    prob = base.with_(metric=metric, stages=stages)
    assert prob.arrival
    dp = DPPlanner(prob, search=search)
    starts = _near_goal(prob, 6, 21, steps=(1.0, 4.5))
    assert sum(_arrival_matters(prob, s) for s in starts) >= 5
    for s in starts:
        om, best, srt = _brute(prob, s[None], np.ones(1))
        plan = dp.plan(s)
        assert plan.cost == pytest.approx(best, rel=1e-10, abs=1e-10)
        if srt[1] - srt[0] > 1e-9 * (1 + abs(best)):  # unique optimum
            np.testing.assert_allclose(plan.omega, om)
        _, terms = prob.path_cost(plan.states[None])
        assert plan.terms["goal"] == pytest.approx(float(terms["goal"][0]), rel=1e-10, abs=1e-10)
        assert plan.terms["obs"] == pytest.approx(float(terms["obs"][0]), rel=1e-10, abs=1e-10)


@pytest.mark.parametrize("goal", [(2.0, 1.5), (-2.0, 1.6)])
@pytest.mark.parametrize("w_obs", [0.0, 1.5, 4.0])
@pytest.mark.parametrize("metric", ["neg_logdet", "inv_det", "trace_inv", "min_eig", "fisher"])
def test_pruned_equals_full_near_the_goal(
    base: mo.GuidanceProblem, w_obs: float, metric: str, goal: tuple[float, float]
) -> None:
    # H = 6 from 2-6 steps out: the per-stage bounds of the branch and bound see a < 1 ahead. At the
    # flat corner (-2, 1.6) the information bounds are positive, so they must shrink with a_lo too
    prob = base.with_(horizon=6, w_obs=w_obs, metric=metric, goal=goal)
    full = DPPlanner(prob, search="full")
    pruned = DPPlanner(prob, search="pruned")
    for s in _near_goal(prob, 8, 4):
        a, b = full.plan(s), pruned.plan(s)
        assert b.cost == pytest.approx(a.cost, rel=1e-10, abs=1e-10)
        assert b.info["leaves"] <= a.info["leaves"]
        c, _ = prob.path_cost(b.states[None])
        assert b.cost == pytest.approx(float(c[0]), rel=1e-10, abs=1e-10)


@pytest.mark.parametrize("metric", ["neg_logdet", "inv_det", "trace_inv", "min_eig", "fisher"])
def test_expected_mode_near_the_goal_equals_brute_force(base: mo.GuidanceProblem, metric: str) -> None:
    # every track has its own a; the samples straddle the rim of the disk
    prob = base.with_(metric=metric)
    rng = np.random.default_rng(8)
    mean = _near_goal(prob, 1, 9, steps=(1.5, 2.5))[0]
    parts = mean + rng.standard_normal((300, 3)) * [0.05, 0.05, 0.1]
    bel = mo.ParticleBelief(parts, log_weights=rng.normal(size=300))
    idx = np.random.default_rng(11).choice(bel.n, size=6, replace=True, p=bel.weights)
    starts = np.vstack([bel.mean[None], parts[idx]])
    w = np.r_[0.0, np.full(6, 1 / 6)]
    _, best, _ = _brute(prob, starts, w)
    for search in ("full", "pruned"):
        plan = DPPlanner(prob, belief_mode="expected", samples=6, rng=11, search=search).plan(bel)
        assert plan.cost == pytest.approx(best, rel=1e-10, abs=1e-10), search


@pytest.mark.parametrize("metric", ["neg_logdet", "inv_det", "trace_inv", "min_eig", "fisher"])
@pytest.mark.parametrize("search", ["full", "pruned"])
def test_masked_map_near_the_goal_equals_brute_force(base: mo.GuidanceProblem, metric: str, search: str) -> None:
    # the general kernel (masked cells) with a masked block across the goal disk: some sequences
    # through the disk run into it
    m0 = base.map
    valid = np.ones((m0.y.size, m0.x.size), dtype=bool)
    valid[np.ix_((m0.y > 1.0) & (m0.y < 2.0), m0.x > 2.15)] = False
    prob = base.with_(map=mo.MagneticMap(m0.x, m0.y, m0.values, mask=valid), metric=metric)
    dp = DPPlanner(prob, search=search)
    assert dp._fast_args(prob) is None
    cut = 0
    for s in _near_goal(prob, 8, 13, steps=(1.0, 4.0)):
        if not prob.map.contains(s[None, :2])[0]:
            continue
        om, best, srt = _brute(prob, s[None], np.ones(1))
        plan = dp.plan(s)
        if not np.isfinite(best):
            assert plan.status is PlanStatus.INFEASIBLE
            continue
        cut += bool(np.isinf(srt[-1]))
        assert plan.cost == pytest.approx(best, rel=1e-10, abs=1e-10)
        if srt[1] - srt[0] > 1e-9 * (1 + abs(best)):
            np.testing.assert_allclose(plan.omega, om)
        assert np.all(prob.map.contains(plan.states[1:, :2]))
    assert cut >= 2


@pytest.mark.parametrize("goal", [(2.0, 1.5), (0.8, 0.2), (0.3, 0.6)])
def test_plan_enters_the_goal_disk_when_it_can(base: mo.GuidanceProblem, goal: tuple[float, float]) -> None:
    # W_obs = 1.5 near the anomaly (0.3, -0.4): from 3 steps out the plan reaches the disk within the
    # horizon, and its goal term carries the arrived stages' full steps of progress
    prob = base.with_(goal=goal, horizon=6)
    dp = DPPlanner(prob)
    ell, r = prob.vehicle.step_length, float(prob.goal_radius)
    for b in np.linspace(-np.pi, np.pi, 6, endpoint=False):
        s = np.array([goal[0] + (r + 3 * ell) * np.cos(b), goal[1] + (r + 3 * ell) * np.sin(b), b + np.pi + 0.5])
        plan = dp.plan(s)
        d = np.hypot(*(plan.states[:, :2] - np.asarray(goal)).T)
        assert np.any(d <= r), (goal, b)
        gw, _ = prob.stage_weights()
        progress = float(np.diff(np.sqrt(d**2 + (1e-6 * ell) ** 2)) @ gw) / ell
        assert plan.terms["goal"] < progress - gw[0]  # at least one stage inside: - gw (1 - a) <= - gw
