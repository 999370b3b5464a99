"""The specialised one-track DP search (``dp/fast.py``) against the general kernel and the metric formula."""

from __future__ import annotations

import numpy as np
import pytest

import magopt as mo
from magopt.guidance import metrics
from magopt.guidance.planners.dp import DPPlanner, fast, levels
from magopt.testing import default_problem, test_map

GRAMMIAN = ["neg_logdet", "inv_det", "trace_inv", "min_eig"]


@pytest.mark.parametrize("metric", GRAMMIAN)
def test_order_key_ranks_as_the_metric(metric: str) -> None:
    # the fast search picks the best leaf by the key: the metric must decrease strictly with it
    rng = np.random.default_rng(3)
    eps = 0.7
    mid = metrics.metric_id(metric)
    delta2, smooth = metrics.metric_constants(eps)
    rows = []
    for _ in range(300):
        o = rng.normal(size=(2, 2)) * rng.uniform(0.01, 10.0)
        g = o.T @ o
        rows.append((g[0, 0], g[0, 1], g[1, 1]))
    rows.append((3.0, 0.0, 3.0))
    rows.append((0.0, 0.0, 0.0))
    key = np.array([metrics.metric_order_kernel(a, b, d, mid, eps, delta2, smooth) for a, b, d in rows])
    val = np.array([metrics.metric_kernel(a, b, d, mid, eps, delta2, smooth) for a, b, d in rows])
    order = np.argsort(key)
    assert np.all(np.diff(val[order]) <= 0.0)
    strict = np.diff(key[order]) > 1e-9 * np.abs(key[order][1:])
    assert np.all(np.diff(val[order])[strict] < 0.0)


def _generic(dp: DPPlanner, s: np.ndarray) -> tuple[np.ndarray, float, int, int]:
    prob = dp.problem
    idx, best, _, _, nodes, leaves = dp._solve_kernel(
        prob, s[None], np.ones(1), prob.goal_xy, pruned=dp.effective_search == "pruned"
    )
    return dp.actions[idx], best, nodes, leaves


@pytest.mark.parametrize("metric", GRAMMIAN)
@pytest.mark.parametrize("search", ["full", "full-depth-first", "pruned"])
@pytest.mark.parametrize("goal_term", ["cost_to_go", "discounted"])
def test_fast_search_equals_the_general_kernel(
    metric: str, search: str, goal_term: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    prob = default_problem(horizon=5).with_(metric=metric, goal_term=goal_term)
    if search == "full-depth-first":  # the exhaustive variant of trees too large to search level by level
        monkeypatch.setattr(levels, "LEVEL_NODES", 0)
        search = "full"
    dp = DPPlanner(prob, search=search)
    rng = np.random.default_rng(11)
    (x0, x1), (y0, y1) = prob.inner_bounds
    starts = [np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-np.pi, np.pi)]) for _ in range(6)]
    _check_fast_equals_generic(dp, starts, search)


def _near_goal(prob: mo.GuidanceProblem, n: int, seed: int) -> list[np.ndarray]:
    """``n`` poses 1-5 step lengths outside the goal disk, headings within 70 deg of the goal."""
    rng = np.random.default_rng(seed)
    ell, r = prob.vehicle.step_length, float(prob.goal_radius)
    g = prob.goal_xy
    out = []
    for _ in range(n):
        d = r + rng.uniform(1.0, 5.0) * ell
        b = rng.uniform(-np.pi, np.pi)
        out.append(np.array([g[0] + d * np.cos(b), g[1] + d * np.sin(b), b + np.pi + rng.uniform(-1.2, 1.2)]))
    return out


@pytest.mark.parametrize("metric", [*GRAMMIAN, "goal_only"])
@pytest.mark.parametrize("search", ["full", "full-depth-first", "pruned"])
@pytest.mark.parametrize("goal", [(2.0, 1.5), (-2.0, 1.6)])
def test_fast_search_equals_the_general_kernel_near_the_goal(
    metric: str, search: str, goal: tuple[float, float], monkeypatch: pytest.MonkeyPatch
) -> None:
    # the arrival weights a (stages inside the goal disk: a = 0, on its rim 0 < a < 1) in every variant
    prob = default_problem(horizon=5).with_(goal=goal)
    prob = prob.with_(w_obs=0.0) if metric == "goal_only" else prob.with_(metric=metric)
    assert prob.arrival
    if search == "full-depth-first":
        monkeypatch.setattr(levels, "LEVEL_NODES", 0)
        search = "full"
    dp = DPPlanner(prob, search=search)
    _check_fast_equals_generic(dp, _near_goal(prob, 6, 17), search)


def _check_fast_equals_generic(dp: DPPlanner, starts: list[np.ndarray], search: str) -> None:
    """The specialised search of ``dp`` finds the general kernel's optimum and the numpy face's cost and terms."""
    prob = dp.problem
    for s in starts:
        plan = dp.plan(s)
        fn = dp._fast[0 if prob.w_obs > 0 else 1][0]  # w_obs = 0 plans with the pure-goal twin
        assert fn in (levels.LEVELS if search == "full" and levels.LEVEL_NODES else fast.FULL + fast.PRUNED)
        om, best, nodes, leaves = _generic(dp, s)
        if not np.isfinite(best):
            assert plan.status.name == "INFEASIBLE"
            continue
        assert plan.cost == pytest.approx(best, rel=1e-11, abs=1e-11)
        np.testing.assert_allclose(plan.omega, om)
        if search == "full":
            assert (plan.info["nodes"], plan.info["leaves"]) == (nodes, leaves)
        else:
            assert plan.info["leaves"] <= 5**5
        np.testing.assert_allclose(plan.states, prob.vehicle.rollout(s, plan.omega), rtol=0, atol=1e-12)
        c, terms = prob.path_cost(plan.states[None])
        assert plan.cost == pytest.approx(float(c[0]), rel=1e-10, abs=1e-10)
        assert plan.terms["obs"] == pytest.approx(float(terms["obs"][0]), rel=1e-10, abs=1e-10)
        assert plan.terms["goal"] == pytest.approx(float(terms["goal"][0]), rel=1e-10, abs=1e-10)
        level = float(prob.information_level(plan.states[1:2])[0])
        assert plan.info["information_level"] == pytest.approx(level, rel=1e-9, abs=1e-12)


def test_horizon_one_and_the_first_level() -> None:
    prob = default_problem(horizon=1)
    dp = DPPlanner(prob, search="full")
    s = np.array([-1.0, 0.5, 0.2])
    plan = dp.plan(s)
    om, best, _, _ = _generic(dp, s)
    assert plan.cost == pytest.approx(best, rel=1e-12)
    np.testing.assert_allclose(plan.omega, om)
    assert plan.info["information_level"] == pytest.approx(
        float(prob.information_level(plan.states[1:2])[0]), rel=1e-9, abs=1e-12
    )


@pytest.mark.parametrize(
    "change",
    [{"metric": "fisher"}, {"normalize": False}, {"squash": False}, {"lie_order": 1}],
)
def test_other_options_take_the_general_kernel(change: dict) -> None:
    prob = default_problem(horizon=3).with_(**change)
    dp = DPPlanner(prob, search="full")
    dp.plan(np.array([-1.0, 0.5, 0.2]))
    assert dp._fast_args(prob) is None


@pytest.mark.parametrize("search", ["full", "pruned"])
def test_pure_goal_search_equals_the_general_kernel(search: str) -> None:
    # w_obs = 0, and the hybrid rule's pure-goal plan, take the variant without map reads
    for prob in (default_problem(horizon=5).with_(w_obs=0.0), default_problem(horizon=5).with_(metric="fisher")):
        dp = DPPlanner(prob, search=search, hybrid_gain=0.0 if prob.w_obs > 0 else None)
        rng = np.random.default_rng(5)
        (x0, x1), (y0, y1) = prob.inner_bounds
        for _ in range(5):
            s = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-np.pi, np.pi)])
            plan = dp.plan(s)
            gp = dp._goal_problem()
            assert dp._fast_args(gp) is not None
            pruned = search == "pruned"
            idx, best, _, _, nodes, leaves = dp._solve_kernel(gp, s[None], np.ones(1), gp.goal_xy, pruned=pruned)
            fidx, fbest, _, _, fnodes, fleaves, _, _ = dp._solve(gp, s[None], np.ones(1), gp.goal_xy)
            assert fbest == pytest.approx(best, rel=1e-12, abs=1e-12)
            np.testing.assert_array_equal(fidx, idx)
            assert (fnodes, fleaves) == (nodes, leaves)
            if prob.w_obs == 0 and np.isfinite(best):
                assert plan.cost == pytest.approx(best, rel=1e-12, abs=1e-12)
                np.testing.assert_allclose(plan.omega, dp.actions[idx])


def test_masked_map_takes_the_general_kernel_and_stays_inside() -> None:
    m0 = test_map()
    valid = np.ones((m0.y.size, m0.x.size), dtype=bool)
    valid[: m0.y.size // 2, m0.x.size // 2 :] = False
    m = mo.MagneticMap(m0.x, m0.y, m0.values, mask=valid)
    prob = default_problem(horizon=4).with_(map=m)
    dp = DPPlanner(prob, search="full")
    plan = dp.plan(np.array([-1.5, 0.8, 0.0]))
    assert dp._fast_args(prob) is None
    assert np.all(m.contains(plan.states[1:, :2]))
