"""metric="belief_trace": the predicted covariance along a path, its faces and its planners.

Known answers: the update is the Kalman filter's (information form against the Sherman-Morrison
form, and python-control's steady-state Riccati solution for a fixed reading); every face (numpy,
CasADi MX with numeric or symbolic ``P_0``, the NLP's SX objective, the compiled DP search) gives
the same cost; exhaustive enumeration is the DP's ground truth; the DP-seeded NLP never scores worse
than its seed.
"""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.estimation.belief import ParticleBelief
from magopt.guidance import metrics, numpy_cost

H = 4


def _problem(name: str, horizon: int = H) -> mo.GuidanceProblem:
    if name == "rough":
        from _rough import rough_map, rough_mission

        start, goal = rough_mission()
        sc = mo.Scenario.from_map(rough_map(), start=start, goal=goal, horizon=horizon, metric="belief_trace")
    else:
        sc = mo.Scenario.from_map(name, horizon=horizon, metric="belief_trace")
    return sc.planner("goal").problem


def _beliefs(prob: mo.GuidanceProblem, n: int, seed: int) -> list[ParticleBelief]:
    """Particle beliefs around random poses of the feasible box, of differing size and shape."""
    g = np.random.default_rng(seed)
    (xa, xb), (ya, yb) = prob.inner_bounds
    ell = prob.vehicle.step_length
    out = []
    while len(out) < n:
        pose = np.array([g.uniform(xa, xb), g.uniform(ya, yb), g.uniform(-np.pi, np.pi)])
        if not bool(prob.inside(pose[None, :2])[0]):
            continue
        std = ell * g.uniform(0.5, 8.0, 2)
        out.append(ParticleBelief(pose + g.normal(0.0, [std[0], std[1], 0.05], (400, 3))))
    return out


# ------------------------------------------------------------------------------------- the formula


def test_update_is_the_kalman_filter_update() -> None:
    g = np.random.default_rng(0)
    for _ in range(20):
        A = g.normal(size=(2, 2))
        P = A @ A.T + 0.1 * np.eye(2)
        grad = g.normal(scale=50.0, size=2)
        q, s2 = float(g.uniform(0, 0.1)), float(g.uniform(10, 1e4))
        a, b, d = metrics.trace_update(P[0, 0], P[0, 1], P[1, 1], grad[0], grad[1], q, s2)
        Pm = P + q * np.eye(2)
        ref = np.linalg.inv(np.linalg.inv(Pm) + np.outer(grad, grad) / s2)
        np.testing.assert_allclose([[a, b], [b, d]], ref, rtol=1e-10, atol=1e-14)


def test_a_fixed_reading_converges_to_the_riccati_solution() -> None:
    # the same reading along x each step is the linear-Gaussian system x+ = x + w, y = g x + v in x
    # (its updated variance converges to the steady state of the filter's Riccati equation) while the
    # unobserved y is a random walk (its variance grows by q a step)
    control = pytest.importorskip("control")
    g, q, s2, n = 30.0, 0.01, 100.0, 2000
    a, b, d = 1.0, 0.0, 1.0
    for _ in range(n):
        a, b, d = metrics.trace_update(a, b, d, g, 0.0, q, s2)
    X, _, _ = control.dare(np.eye(1), np.array([[g]]), q * np.eye(1), np.array([[s2]]))  # predicted P-
    assert a == pytest.approx(1.0 / (1.0 / float(X[0, 0]) + g * g / s2), rel=1e-9)
    assert b == 0.0
    assert d == pytest.approx(1.0 + n * q, rel=1e-12)


def test_terms_lie_in_minus_one_zero_and_have_diminishing_returns() -> None:
    g = np.random.default_rng(1)
    grad = g.normal(scale=30.0, size=(50, 6, 2))
    r = metrics.belief_trace_ratios(grad, np.diag([0.3, 0.1]), 1e-4, 100.0)
    assert np.all(r <= 0.0) and np.all(r >= -1.0)
    # no reading, no information: the trace is the prediction's
    assert np.all(metrics.belief_trace_ratios(np.zeros((3, 4, 2)), np.eye(2), 0.01, 100.0) == 0.0)
    # the same feature read twice: the second reading cuts less than the first
    same = np.tile(np.array([40.0, 0.0]), (1, 3, 1))
    r = metrics.belief_trace_ratios(same, np.eye(2), 0.0, 100.0)[0]
    cuts = -np.diff(np.concatenate([[0.0], r]))
    assert cuts[0] > cuts[1] > cuts[2] > 0.0
    # a reading is worth more to an uncertain belief than to a tight one
    one = np.array([[[40.0, 10.0]]])
    assert metrics.belief_trace_ratios(one, np.eye(2), 0.0, 100.0)[0, 0] < metrics.belief_trace_ratios(
        one, 1e-4 * np.eye(2), 0.0, 100.0
    )[0, 0]


def test_stage_term_is_the_pose_level_plus_the_covariance_share() -> None:
    # I_j = tanh((B(g_j) - pose median) / pose IQR) + trace(P_j) / trace(P_0 + j Q) - 1, B the
    # single-reading bound: the first part is the route's price of the step (information_level)
    from magopt.guidance.normalization import clamped_derivatives

    prob = _problem("rough", horizon=6)
    nz = prob.normalization
    bel = _beliefs(prob, 1, 4)[0]
    om = np.random.default_rng(5).uniform(-0.4, 0.4, (12, prob.horizon))
    st = prob.vehicle.rollout(bel.mean, om)
    _, terms = prob.path_cost(st, cov=bel.cov, check_feasible=False)
    gr, _ = clamped_derivatives(prob.map, st[:, 1:, :2].reshape(-1, 2))
    s2 = float(prob.sigma) ** 2
    ratios = metrics.belief_trace_ratios(gr.reshape(12, 6, 2), bel.cov[:2, :2], numpy_cost.process_variance(prob), s2)
    bound = metrics.single_reading_bound(gr[:, 0], gr[:, 1], 1.0 / nz.prior_std**2, 1.0 / s2)
    level = np.tanh((bound - nz.pose_median) / nz.pose_iqr).reshape(12, 6)
    route_price = np.tanh(prob.information_level(st[:, 1:].reshape(-1, 3))).reshape(12, 6)
    np.testing.assert_allclose(level, route_price, rtol=1e-12)
    _, iw = prob.stage_weights(6)
    expect = (numpy_cost.travelling(prob, st) * (ratios + level)) @ iw
    np.testing.assert_allclose(terms["obs"], expect, rtol=1e-12)
    assert np.ptp(level) > 0.1  # the rough map's poses differ: the level is not a constant offset


def test_planning_cov_checks_its_input() -> None:
    prob = _problem("lab")
    prior = float(prob.normalization.prior_std) ** 2 * np.eye(2)
    np.testing.assert_array_equal(numpy_cost.planning_cov(prob), prior)
    np.testing.assert_array_equal(numpy_cost.planning_cov(prob, np.zeros((3, 3))), prior)  # a point belief
    np.testing.assert_array_equal(numpy_cost.planning_cov(prob, ParticleBelief.point([0.0, 1.0, 0.0])), prior)
    c = np.array([[0.04, 0.01, 0.5], [0.01, 0.02, 0.0], [0.5, 0.0, 3.0]])
    np.testing.assert_array_equal(numpy_cost.planning_cov(prob, c), c[:2, :2])
    with pytest.raises(InvalidInputError, match="finite"):
        numpy_cost.planning_cov(prob, np.array([[np.nan, 0.0], [0.0, 1.0]]))
    with pytest.raises(InvalidInputError, match=r"\(2, 2\) or \(3, 3\)"):
        numpy_cost.planning_cov(prob, np.ones(3))
    with pytest.raises(InvalidInputError, match="accumulated over the path"):
        prob.stage_terms(np.zeros((1, 3)), np.zeros((1, 3)))


def test_the_cost_reads_the_belief() -> None:
    prob = _problem("gaussian", horizon=6)
    bel = _beliefs(prob, 1, 3)[0]
    om = np.random.default_rng(2).uniform(-0.5, 0.5, (30, prob.horizon))
    st = prob.vehicle.rollout(bel.mean, om)
    _, tight = prob.path_cost(st, cov=1e-6 * np.eye(2))
    _, wide = prob.path_cost(st, cov=bel.cov)
    _, wider = prob.path_cost(st, cov=100.0 * bel.cov)
    assert np.all(wide["obs"] < tight["obs"]) and np.all(wider["obs"] < wide["obs"])
    np.testing.assert_array_equal(wide["goal"], tight["goal"])  # the goal term is the other metrics'


# ------------------------------------------------------------------------------------- the faces


@pytest.mark.parametrize("name", ["gaussian", "lab", "rough"])
def test_casadi_face_equals_numpy(name: str) -> None:
    prob = _problem(name, horizon=5)
    X = ca.MX.sym("X", 3, prob.horizon + 1)
    P = ca.MX.sym("P", 3)
    sym, _ = prob.casadi_path_cost(X, cov=P)
    f = ca.Function("f", [X, P], [sym])
    g = np.random.default_rng(4)
    for bel in _beliefs(prob, 4, 5):
        om = g.uniform(-0.6, 0.6, (3, prob.horizon))
        st = prob.vehicle.rollout(bel.mean, om)
        ref, _ = prob.path_cost(st, cov=bel.cov, check_feasible=False)
        c = bel.cov
        for k in range(3):
            num, _ = prob.casadi_path_cost(ca.DM(st[k].T), cov=c)
            assert float(ca.evalf(num)) == pytest.approx(ref[k], rel=1e-10, abs=1e-10)
            assert float(f(st[k].T, [c[0, 0], c[0, 1], c[1, 1]])) == pytest.approx(ref[k], rel=1e-10, abs=1e-10)


def test_casadi_derivatives_match_finite_differences() -> None:
    prob = _problem("gaussian", horizon=5)
    bel = _beliefs(prob, 1, 6)[0]
    X = ca.MX.sym("X", 3, prob.horizon + 1)
    c = bel.cov
    cost, _ = prob.casadi_path_cost(X, cov=c)
    grad = ca.Function("g", [X], [ca.gradient(cost, X)])
    st = prob.vehicle.rollout(bel.mean, np.linspace(-0.3, 0.4, prob.horizon))
    an = np.asarray(grad(st.T))
    h = 1e-6
    for j in range(1, prob.horizon + 1):
        for i in range(2):
            up, dn = st.copy(), st.copy()
            up[j, i] += h
            dn[j, i] -= h
            fd = (prob.path_cost(up[None], cov=c)[0][0] - prob.path_cost(dn[None], cov=c)[0][0]) / (2 * h)
            assert an[i, j] == pytest.approx(fd, rel=1e-5, abs=1e-5)


@pytest.mark.parametrize("backend", ["sx", "mx"])
def test_nlp_objective_equals_numpy_with_the_belief(backend: str) -> None:
    prob = _problem("lab", horizon=6)
    pl = mo.NLPPlanner(prob, backend=backend)
    nlp = pl.nlp
    f = ca.Function("f", [nlp["x"], nlp["p"]], [nlp["f"]])
    g = np.random.default_rng(7)
    for bel in _beliefs(prob, 4, 8):
        om = g.uniform(-0.6, 0.6, prob.horizon)
        ref = float(prob.path_cost(prob.vehicle.rollout(bel.mean, om)[None], cov=bel.cov)[0][0])
        a = pl.nlp_arguments(bel.mean, om, cov=bel.cov)
        assert float(f(a["x0"], a["p"])) == pytest.approx(ref, rel=1e-9, abs=1e-9)


# ------------------------------------------------------------------------------------- the planners


@pytest.mark.parametrize("name", ["gaussian", "lab", "rough"])
def test_dp_is_the_exhaustive_optimum(name: str) -> None:
    prob = _problem(name)
    full = mo.DPPlanner(prob, search="full")
    pruned = mo.DPPlanner(prob, search="pruned")
    om = np.array(list(itertools.product(full.actions, repeat=prob.horizon)))
    for bel in _beliefs(prob, 5, 9):
        cost, _ = prob.path_cost(prob.vehicle.rollout(bel.mean, om), cov=bel.cov)
        if not np.any(np.isfinite(cost)):
            continue
        best = float(np.min(cost))
        pf, pp = full.plan(bel), pruned.plan(bel)
        assert pf.cost == pytest.approx(best, rel=1e-12, abs=1e-12)
        assert pp.cost == pytest.approx(best, rel=1e-12, abs=1e-12)
        assert float(prob.path_cost(pf.states[None], cov=bel.cov)[0][0]) == pytest.approx(best, abs=1e-12)
        assert pp.info["leaves"] <= pf.info["leaves"]


@pytest.mark.parametrize("name", ["gaussian", "lab", "field", "rough"])
def test_dp_seeded_nlp_is_never_worse_than_its_seed(name: str) -> None:
    prob = _problem(name, horizon=8)
    nlp = mo.NLPPlanner(prob, init="dp")
    for bel in _beliefs(prob, 6, 10):
        plan = nlp.plan(bel)
        if not math.isfinite(plan.info["seed_cost"]):
            continue
        assert plan.cost <= plan.info["seed_cost"] + 1e-9 * (1.0 + abs(plan.info["seed_cost"]))
        # the plan's cost is the problem's own cost of its path from this belief
        assert float(prob.path_cost(plan.states[None], cov=bel.cov)[0][0]) == pytest.approx(plan.cost, abs=1e-9)


def test_closed_loop_with_belief_trace_arrives() -> None:
    sc = mo.Scenario.from_map("lab", horizon=5, metric="belief_trace")
    for planner in ("dp", "nlp"):
        run = sc.run(sc.planner(planner), rng=0)
        assert run.reached, planner


@pytest.mark.parametrize(
    "make",
    [lambda p: mo.DPPlanner(p.with_(metric="belief_trace")),
     lambda p: mo.NLPPlanner(p.with_(metric="belief_trace"), init="dp")],
    ids=["dp", "nlp"],
)
def test_planners_pass_the_contract_with_belief_trace(make: object) -> None:
    from magopt.testing import check_planner

    report = check_planner(make)  # type: ignore[arg-type]
    assert report.ok, report.failures
