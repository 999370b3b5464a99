"""GuidanceProblem: validation, cost API (numpy vs CasADi), normalisation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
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


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("normalize", [True, False])
def test_casadi_equals_numpy(prob: mo.GuidanceProblem, metric: str, normalize: bool) -> None:
    p = prob.with_(metric=metric, normalize=normalize)
    rng = np.random.default_rng(3)
    om = rng.choice(ACTIONS, size=(12, p.horizon))
    x0 = np.array([-0.9, 0.3, 0.4])
    goal = np.array([1.5, 1.0])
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
    f = ca.Function("s", [P, X], [prob.casadi_stage_cost(P, X)])
    total = sum(float(f(states[j - 1], states[j])) for j in range(1, states.shape[0]))
    gt, it = prob.stage_terms(states[:-1], states[1:])
    cost, _ = prob.path_cost(states[None])
    assert total == pytest.approx(float(cost[0]), rel=1e-10)
    assert float(np.sum(prob.w_goal * gt + prob.w_obs * it)) == pytest.approx(float(cost[0]), rel=1e-12)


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


def test_normalization_is_scale_free() -> None:
    """The same field on a map 1000x larger (and a vehicle 1000x faster) gives the same normalised cost."""
    x = np.linspace(-3.0, 3.0, 25)
    y = np.linspace(-2.5, 2.5, 21)
    v = gaussian_source(x, y, amplitude=3000.0, center=(0.4, -0.2), width=1.0)
    small = mo.GuidanceProblem(mo.MagneticMap.from_grid(x, y, v), mo.Unicycle(speed=0.05), goal=(2.0, 1.5))
    big = mo.GuidanceProblem(
        mo.MagneticMap.from_grid(1000 * x + 5e5, 1000 * y - 2e6, v / 20.0),
        mo.Unicycle(speed=50.0, sigma_xy=10.0),
        goal=(2000.0 + 5e5, 1500.0 - 2e6),
        sigma=5.0,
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
