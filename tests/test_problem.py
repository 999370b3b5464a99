"""GuidanceProblem: validation, cost API (numpy vs CasADi), normalisation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.guidance import route
from magopt.guidance.objectives import METRICS
from magopt.maps.sources import gaussian_source

ACTIONS = np.deg2rad([-45.0, -22.0, 0.0, 22.0, 45.0])


@pytest.fixture(scope="module")
def gmap() -> mo.MagneticMap:
    x = np.linspace(-3.0, 3.0, 25)
    y = np.linspace(-2.5, 2.5, 21)
    return mo.MagneticMap.from_grid(x, y, gaussian_source(x, y, amplitude=3000.0, center=(0.4, -0.2), width=1.0))


@pytest.fixture(scope="module")
def prob(gmap: mo.MagneticMap) -> mo.GuidanceProblem:
    return mo.GuidanceProblem(gmap, mo.Unicycle(), goal=(2.0, 1.5), w_goal=1.0, w_obs=1.5, horizon=4)


def _casadi_costs(p: mo.GuidanceProblem, x0: np.ndarray, om: np.ndarray, goal: np.ndarray) -> np.ndarray:
    X0 = ca.MX.sym("x0", 3)
    W = ca.MX.sym("w", om.shape[1])
    G = ca.MX.sym("g", 2)
    cost, terms = p.casadi_horizon_cost(X0, W, G)
    f = ca.Function("f", [X0, W, G], [cost, terms["goal"], terms["obs"]])
    out = f.map(om.shape[0])(np.tile(x0[:, None], (1, om.shape[0])), om.T, np.tile(goal[:, None], (1, om.shape[0])))
    return np.vstack([np.asarray(o).ravel() for o in out])


@pytest.mark.parametrize("goal_term", ["route", "cost_to_go"])
@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("normalize", [True, False])
def test_casadi_equals_numpy(prob: mo.GuidanceProblem, metric: str, normalize: bool, goal_term: str) -> None:
    p = prob.with_(metric=metric, normalize=normalize, goal_term=goal_term)
    rng = np.random.default_rng(3)
    om = rng.choice(ACTIONS, size=(12, p.horizon))
    x0 = np.array([-0.9, 0.3, 0.4])
    # a symbolic goal takes the problem's route field (casadi_cost.path_cost): with the route, the problem's goal
    goal = p.goal_xy if p.goal_term == "route" else np.array([1.5, 1.0])
    cost, terms = p.horizon_cost(x0, om, goal)
    assert np.all(np.isfinite(cost))
    ref = _casadi_costs(p, x0, om, goal)
    scale = max(1.0, float(np.max(np.abs(cost))))
    np.testing.assert_allclose(ref[0], cost, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(ref[1], terms["goal"], rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(ref[2], terms["obs"], rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(terms["goal"] + terms["obs"], cost, rtol=1e-12)


def test_stage_cost_sums_to_path_cost(prob: mo.GuidanceProblem) -> None:
    states = prob.vehicle.rollout([-0.5, -0.5, 0.2], ACTIONS[[0, 4, 2, 1]])
    P = ca.MX.sym("prev", 3)
    X = ca.MX.sym("x", 3)
    total = sum(
        float(ca.Function("s", [P, X], [prob.casadi_stage_cost(P, X, j=j)])(states[j - 1], states[j]))
        for j in range(1, states.shape[0])
    )
    gt, it = prob.stage_terms(states[:-1], states[1:])
    gw, iw = prob.stage_weights(states.shape[0] - 1)
    cost, _ = prob.path_cost(states[None])
    # the stages, and the route term that belongs to the path's two ends (goal_term="route")
    ends = float(route.path_term(prob, states[None])[0])
    assert ends != 0.0
    assert total + ends == pytest.approx(float(cost[0]), rel=1e-10)
    assert float(np.sum(gw * gt + iw * it)) + ends == pytest.approx(float(cost[0]), rel=1e-12)


def test_casadi_cost_derivatives_match_finite_differences(prob: mo.GuidanceProblem) -> None:
    W = ca.MX.sym("w", prob.horizon)
    x0 = np.array([-0.8, 0.1, 0.3])
    cost, _ = prob.casadi_horizon_cost(x0, W)
    f = ca.Function("f", [W], [cost, ca.gradient(cost, W), ca.hessian(cost, W)[0]])
    w0 = np.array([0.1, -0.2, 0.3, 0.05])
    _, g, H = (np.asarray(v) for v in f(w0))
    h = 1e-6
    fd = np.array([(prob.horizon_cost(x0, w0 + h * e)[0][0] - prob.horizon_cost(x0, w0 - h * e)[0][0]) / (2 * h)
                   for e in np.eye(prob.horizon)])
    np.testing.assert_allclose(g.ravel(), fd, rtol=1e-5, atol=1e-7)
    gf = ca.Function("g", [W], [ca.gradient(cost, W)])
    fdh = np.column_stack([(np.asarray(gf(w0 + h * e)) - np.asarray(gf(w0 - h * e))).ravel() / (2 * h)
                           for e in np.eye(prob.horizon)])
    np.testing.assert_allclose(H, fdh, rtol=1e-4, atol=1e-6)


def test_goal_term_is_progress_per_metre(prob: mo.GuidanceProblem) -> None:
    p = prob.with_(w_obs=0.0)
    x0 = np.array([0.0, 0.0, np.arctan2(1.5, 2.0)])  # facing the goal
    cost, _ = p.horizon_cost(x0, np.zeros(p.horizon))
    assert cost[0] == pytest.approx(-p.horizon, rel=1e-9)  # straight at the goal: -1 per step
    away = x0.copy()
    away[2] += np.pi
    assert p.horizon_cost(away, np.zeros(p.horizon))[0][0] == pytest.approx(p.horizon, rel=1e-6)


def test_infeasible_sequences_cost_inf(prob: mo.GuidanceProblem) -> None:
    (_, x1), _ = prob.inner_bounds
    start = np.array([x1 - 0.01, 0.0, 0.0])  # heading out of the map
    cost, terms = prob.horizon_cost(start, np.zeros((1, prob.horizon)))
    assert np.isinf(cost[0]) and np.isinf(terms["obs"][0]) and np.isfinite(terms["goal"][0])


def test_normalization_deterministic_and_plain_floats(gmap: mo.MagneticMap) -> None:
    a = mo.GuidanceProblem(gmap, goal=(1.0, 1.0)).normalization
    b = mo.GuidanceProblem(gmap, goal=(-1.0, 0.0), w_obs=0.3).normalization
    assert a == b
    assert all(type(v) in (float, int) for v in vars(a).values())
    assert a.info_scale > 0 and a.eps > 0


@pytest.mark.parametrize("goal_term", ["cost_to_go", "progress", "discounted"])
@pytest.mark.parametrize("stages", ["all", "paper"])
def test_normalization_is_scale_free(goal_term: str, stages: str) -> None:
    """The same field on a map 1000x larger (and a vehicle 1000x faster) gives the same normalised cost."""
    x = np.linspace(-3.0, 3.0, 25)
    y = np.linspace(-2.5, 2.5, 21)
    v = gaussian_source(x, y, amplitude=3000.0, center=(0.4, -0.2), width=1.0)
    small = mo.GuidanceProblem(mo.MagneticMap.from_grid(x, y, v), mo.Unicycle(speed=0.05), goal=(2.0, 1.5),
                               goal_term=goal_term, stages=stages)
    big = mo.GuidanceProblem(
        mo.MagneticMap.from_grid(1000 * x + 5e5, 1000 * y - 2e6, v / 20.0),
        mo.Unicycle(speed=50.0, sigma_xy=10.0),
        goal=(2000.0 + 5e5, 1500.0 - 2e6),
        sigma=5.0,
        goal_term=goal_term,
        stages=stages,
    )
    om = np.random.default_rng(0).choice(ACTIONS, size=(20, 5))
    c1, _ = small.horizon_cost([-0.9, 0.3, 0.4], om)
    c2, _ = big.horizon_cost([-900.0 + 5e5, 300.0 - 2e6, 0.4], om)
    np.testing.assert_allclose(c1, c2, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"metric": "det"}, "inv_det, neg_logdet, trace_inv, min_eig, fisher"),
        ({"w_obs": -1.0}, "w_obs"),
        ({"w_goal": float("nan")}, "w_goal"),
        ({"horizon": 0}, "horizon"),
        ({"lie_order": 3}, r"lie_order must be one of \(1, 2\)"),
        ({"goal": (50.0, 0.0)}, "outside the map"),
        ({"prior_std": 0.0}, "prior_std"),
        ({"regularization": -1.0}, "regularization"),
    ],
)
def test_validation_errors(gmap: mo.MagneticMap, changes: dict, match: str) -> None:
    kw = {"goal": (1.0, 1.0)}
    kw.update(changes)
    with pytest.raises(InvalidInputError, match=match):
        mo.GuidanceProblem(gmap, **kw)


def test_fisher_not_stage_additive(prob: mo.GuidanceProblem) -> None:
    p = prob.with_(metric="fisher")
    with pytest.raises(InvalidInputError, match="path_cost"):
        p.stage_terms(np.zeros((1, 3)), np.zeros((1, 3)))


# ----------------------------------------------------------------------------- goal term and stages


def test_goal_terms_and_stage_weights(prob: mo.GuidanceProblem) -> None:
    om = np.random.default_rng(3).choice(ACTIONS, size=(12, prob.horizon))
    states = prob.vehicle.rollout(np.array([-0.9, 0.3, 0.4]), om)
    d = prob.cost_to_go(states[:, :, :2])
    assert d.shape == (12, prob.horizon + 1)
    np.testing.assert_allclose(d * prob.vehicle.step_length, prob.distance_to_goal(states[:, :, :2]), rtol=1e-9)
    dd = np.diff(d, axis=1)
    H = prob.horizon
    cases = {
        "cost_to_go": np.full(H, prob.w_goal + prob.w_obs),  # progress plus the rest of the way at the median
        "progress": np.full(H, prob.w_goal),
        "discounted": prob.w_goal * 0.5 ** np.arange(H),
    }
    for term, gw in cases.items():
        p = prob.with_(goal_term=term, discount=0.5)
        cost, terms = p.path_cost(states)
        np.testing.assert_allclose(p.goal_cost(states), terms["goal"], rtol=1e-12)
        np.testing.assert_allclose(terms["goal"], dd @ gw, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(p.stage_weights()[0], gw)
        np.testing.assert_allclose(p.stage_weights()[1], np.full(H, prob.w_obs))
        # the CasADi face is the same cost
        for b in range(3):
            c, ct = p.casadi_path_cost(ca.DM(states[b].T))
            assert float(c) == pytest.approx(float(cost[b]), rel=1e-10)
            assert float(ct["goal"]) == pytest.approx(float(terms["goal"][b]), rel=1e-10)
    # W_obs = 0: every goal term is progress toward the goal alone
    np.testing.assert_allclose(prob.with_(w_obs=0.0).goal_cost(states),
                               prob.with_(w_obs=0.0, goal_term="progress").goal_cost(states), rtol=1e-12)
    # the cost to go makes postponing arrival cost information: its goal weight grows with W_obs
    assert prob.with_(w_obs=3.0).stage_weights()[0][0] == pytest.approx(prob.w_goal + 3.0)


def test_paper_stage_range_drops_the_first_stage(prob: mo.GuidanceProblem) -> None:
    om = np.random.default_rng(4).choice(ACTIONS, size=(6, prob.horizon))
    states = prob.vehicle.rollout(np.array([-0.9, 0.3, 0.4]), om)
    paper = prob.with_(stages="paper")
    full, _ = prob.path_cost(states)
    c, _ = paper.path_cost(states)
    gt, it = prob.stage_terms(states[:, 0].reshape(-1, 3), states[:, 1].reshape(-1, 3))
    gw, iw = prob.stage_weights()
    np.testing.assert_allclose(c, full - gw[0] * gt - iw[0] * it, rtol=1e-9, atol=1e-12)
    assert paper.stage_weights()[0][0] == 0.0 and paper.stage_weights()[1][0] == 0.0
    with pytest.raises(InvalidInputError, match="horizon >= 2"):
        prob.with_(stages="paper", horizon=1)


def test_raw_mode_is_the_papers_inverse_determinant(prob: mo.GuidanceProblem) -> None:
    raw = prob.with_(normalize=False, metric="inv_det")
    assert raw.relative_regularization == 1e-9 and prob.relative_regularization == 1e-3
    poses = np.array([[-0.9, 0.3, 0.4], [0.5, -0.5, 1.0], [1.2, 0.8, -2.0]])
    g, h = raw._derivatives(poses[:, :2])
    from magopt.guidance import objectives as obj

    rows = obj.rows_from_derivatives(g, h, poses[:, 2], raw.vehicle.step_length, 2)
    det = np.linalg.det(obj.grammian(rows))
    # 1 / (det + eps) is 1 / det to the digits the paper's formula has
    np.testing.assert_allclose(raw.metric_values(poses), 1.0 / det, rtol=1e-6)
    states = raw.vehicle.rollout(poses[0], np.zeros((1, raw.horizon)))
    _, terms = raw.path_cost(states)
    d2 = np.sum((states[0, 1:, :2] - raw.goal_xy) ** 2, axis=1)
    assert float(terms["goal"][0]) == pytest.approx(raw.w_goal * float(np.sum(d2)), rel=1e-12)
    info = raw.w_obs * float(np.sum(raw.metric_values(states[0, 1:])))
    assert float(terms["obs"][0]) == pytest.approx(info, rel=1e-9)


@pytest.mark.parametrize(("changes", "match"), [
    ({"goal_term": "terminal"}, "'cost_to_go', 'route', 'progress', 'discounted'"),
    ({"stages": "first"}, "'all', 'paper'"),
    ({"discount": 1.5}, r"\(0, 1\]"),
    ({"discount": 0.0}, "discount"),
])
def test_goal_term_options_are_validated(prob: mo.GuidanceProblem, changes: dict, match: str) -> None:
    with pytest.raises(InvalidInputError, match=match):
        prob.with_(**changes)


def test_goal_overrides_are_checked_whatever_their_type(prob: mo.GuidanceProblem) -> None:
    """A goal given as a float64 array takes the short way through the check, and is still checked."""
    g = np.array([0.5, -0.25])
    assert prob.goal_for(g) is g
    np.testing.assert_array_equal(prob.goal_for([0.5, -0.25]), g)
    for bad in (np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.array([1.0, 2.0, 3.0]), "ab"):
        with pytest.raises(InvalidInputError, match="goal must be two finite numbers"):
            prob.goal_for(bad)


def test_inside_on_a_masked_map_checks_the_cells(prob: mo.GuidanceProblem) -> None:
    """Within the inner bounds, a masked map still rules out positions in masked cells (unmasked: bounds only)."""
    m0 = prob.map
    valid = np.ones((m0.y.size, m0.x.size), dtype=bool)
    valid[: m0.y.size // 2, : m0.x.size // 2] = False
    masked = prob.with_(map=mo.MagneticMap(m0.x, m0.y, m0.values, mask=valid))
    (xa, xb), (ya, yb) = prob.inner_bounds
    pts = np.array([[xa + 0.1 * (xb - xa), ya + 0.1 * (yb - ya)], [xb - 0.1 * (xb - xa), yb - 0.1 * (yb - ya)]])
    assert prob.inside(pts).tolist() == [True, True]
    assert masked.inside(pts).tolist() == [False, True]
    np.testing.assert_array_equal(masked.inside(pts), masked.map.contains(pts) & prob.inside(pts))
