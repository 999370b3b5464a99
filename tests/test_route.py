"""The route cost to go (``goal_term="route"``): the field, its faces, and every planner on it."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from _rough import rough_map, rough_mission

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.guidance import route
from magopt.guidance.planners.dp import DPPlanner
from magopt.guidance.planners.nlp import NLPPlanner


def _problem(name: str = "lab", horizon: int = 5, **kw: object) -> mo.GuidanceProblem:
    if name == "rough":
        start, goal = rough_mission()
        sc = mo.Scenario.from_map(rough_map(), start=start, goal=goal, horizon=horizon, goal_term="route")
    else:
        sc = mo.Scenario.from_map(name, horizon=horizon, goal_term="route")
    return sc.problem().with_(**kw) if kw else sc.problem()


def _states(prob: mo.GuidanceProblem, n: int, seed: int, near: bool = False) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    (x0, x1), (y0, y1) = prob.inner_bounds
    out = []
    while len(out) < n:
        if near and len(out) < n // 2:
            g = prob.goal_xy
            p = np.array([g[0] + rng.uniform(-1, 1) * 8 * prob.vehicle.step_length,
                          g[1] + rng.uniform(-1, 1) * 8 * prob.vehicle.step_length, rng.uniform(-np.pi, np.pi)])
        else:
            p = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-np.pi, np.pi)])
        if bool(prob.inside(p[None, :2])[0]):
            out.append(p)
    return out


def test_field_is_zero_at_the_goal_and_its_faces_agree() -> None:
    prob = _problem("gaussian")
    f = route.field(prob)
    assert f.values.shape[0] == route.ROUTE_NODES
    assert np.all(np.isfinite(f.values))
    X, Y = np.meshgrid(f.x, f.y, indexing="ij")
    inside = np.hypot(X - prob.goal_xy[0], Y - prob.goal_xy[1]) <= prob.goal_radius
    assert inside.any() and np.all(f.values[inside] == 0.0)  # the route's sources
    assert abs(float(f(prob.goal_xy[None, :])[0])) < 1e-2
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(f.x[0], f.x[-1], 500), rng.uniform(f.y[0], f.y[-1], 500)])
    np.testing.assert_allclose(np.asarray(f.casadi()(p.T)).ravel(), f(p), atol=1e-8)
    # the route is an upper bound of nothing in particular, but it never prices the way above its worst
    # (every step at I = +1, at most 2 steps of I per step) nor below its best
    assert float(f.values.min()) > -1.1 * np.hypot(np.ptp(f.x), np.ptp(f.y)) / prob.vehicle.step_length
    assert route.field(prob) is f  # cached per problem and goal
    assert route.field(prob.with_weights(w_obs=1.0)) is not f  # the field depends on the weights


def test_field_takes_the_informative_side_of_the_gaussian_peak() -> None:
    # the straight line from the start crosses the peak, whose top is flat (no gradient): the route field
    # prices the start's way well below the straight line's cost
    prob = _problem("gaussian")
    f = route.field(prob)
    start = mo.Scenario.from_map("gaussian").start_pose[:2]
    n = 400
    line = start + np.linspace(0.0, 1.0, n)[:, None] * (prob.goal_xy - start)
    head = np.arctan2(*(prob.goal_xy - start)[::-1])
    nz = prob.normalization
    z = (prob.metric_values(np.column_stack([line, np.full(n, head)])) - nz.info_center) / nz.info_scale
    straight = float(np.mean(prob.squash_term(z))) * np.hypot(*(prob.goal_xy - start)) / prob.vehicle.step_length
    assert float(f(start[None, :])[0]) < straight - 5.0


def test_lower_bounds_hold_within_reach() -> None:
    prob = _problem("rough")
    f = route.field(prob)
    ell = prob.vehicle.step_length
    low = f.lower(4, ell)
    t = f.spline.table
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(f.x[0], f.x[-1], 4000), rng.uniform(f.y[0], f.y[-1], 4000)])
    ci = np.clip(np.searchsorted(t.bx, p[:, 0], side="right") - 1, 0, t.bx.size - 2)
    cj = np.clip(np.searchsorted(t.by, p[:, 1], side="right") - 1, 0, t.by.size - 2)
    for r in range(5):
        ang = rng.uniform(0, 2 * np.pi, p.shape[0])
        q = p + (r * ell * rng.uniform(0, 1, p.shape[0]))[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        q = np.clip(q, [f.x[0], f.y[0]], [f.x[-1], f.y[-1]])
        assert np.all(f(q) >= low[r, ci, cj] - 1e-9)
        # the rest of the way's cost C = w |q - g| / l + W_obs E(q), bounded as a whole
        w = prob.w_goal + prob.w_obs
        to_go = w * np.hypot(*(q - prob.goal_xy).T) / ell + prob.w_obs * f(q)
        both = f.lower(4, ell, w, prob.w_obs)
        assert np.all(to_go >= both[r, ci, cj] - 1e-9)
        if r == 4:  # a few steps out it is tighter than the two terms bounded apart (the DP takes the larger)
            apart = w * np.maximum(np.hypot(*(p - prob.goal_xy).T) - r * ell, 0.0) / ell + prob.w_obs * low[r, ci, cj]
            assert np.mean(both[r, ci, cj]) > np.mean(apart)


def test_masked_cells_are_left_out_of_the_route() -> None:
    prob = _problem("rough")
    f = route.field(prob)
    X, Y = np.meshgrid(f.x, f.y, indexing="ij")
    out = ~prob.inside(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)
    assert out.any()
    assert np.all(f.values[out] == 0.0)  # no route reaches them (no edge touches an infeasible node)
    assert np.all(np.isfinite(f.values))


def test_path_cost_is_the_cost_to_go_plus_the_route_term() -> None:
    prob = _problem("lab")
    base = prob.with_(goal_term="cost_to_go")
    f = route.field(prob)
    rng = np.random.default_rng(1)
    om = rng.uniform(-0.7, 0.7, (16, 5))
    pose = np.array([-2.0, 0.5, 0.4])
    states = prob.vehicle.rollout(pose, om)
    c, terms = prob.path_cost(states)
    c0, terms0 = base.path_cost(states)
    extra = prob.w_obs * (f(states[:, -1, :2]) - f(states[:, 0, :2]))
    np.testing.assert_allclose(c, c0 + extra, atol=1e-10)
    np.testing.assert_allclose(terms["goal"], terms0["goal"] + extra, atol=1e-10)
    np.testing.assert_allclose(terms["obs"], terms0["obs"], atol=1e-12)
    # at W_obs = 0 the route term vanishes: the same costs as the cost to go
    z = prob.with_weights(w_obs=0.0)
    np.testing.assert_allclose(z.path_cost(states)[0], base.with_weights(w_obs=0.0).path_cost(states)[0])


def test_casadi_face_equals_the_numpy_face() -> None:
    import casadi as ca

    prob = _problem("gaussian", horizon=4)
    rng = np.random.default_rng(2)
    for _ in range(5):
        pose = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)])
        om = rng.uniform(-0.7, 0.7, 4)
        c, _ = prob.casadi_horizon_cost(ca.DM(pose), ca.DM(om))
        np.testing.assert_allclose(float(c), prob.horizon_cost(pose, om)[0][0], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(("name", "horizon", "change"), [
    ("gaussian", 3, {}), ("lab", 5, {}), ("gaussian", 5, {}),  # levels, pruned
    ("lab", 4, {"squash": False}),  # the general kernel
    ("rough", 4, {}),  # a masked map: the general kernel
])
def test_dp_equals_brute_force(name: str, horizon: int, change: dict) -> None:
    prob = _problem(name, horizon=horizon, **change)
    dps = [DPPlanner(prob, search="full"), DPPlanner(prob, search="pruned")]
    seqs = np.array(list(itertools.product(dps[0].actions, repeat=horizon)))
    checked = 0
    for pose in _states(prob, 10, 7, near=True):
        c, _ = prob.horizon_cost(pose, seqs)
        if not np.any(np.isfinite(c)) or float(np.hypot(*(pose[:2] - prob.goal_xy))) <= prob.goal_radius:
            continue
        for dp in dps:
            plan = dp.plan(pose)
            assert plan.cost == pytest.approx(float(np.min(c)), rel=1e-9, abs=1e-9)
            assert prob.horizon_cost(pose, plan.omega)[0][0] == pytest.approx(plan.cost, rel=1e-9, abs=1e-9)
        checked += 1
    assert checked >= 6


def test_dp_with_a_goal_override_uses_that_goals_field() -> None:
    prob = _problem("lab", horizon=3)
    dp = DPPlanner(prob, search="full")
    goal = np.array([0.5, 2.0])
    pose = np.array([-1.0, 0.5, 0.3])
    seqs = np.array(list(itertools.product(dp.actions, repeat=3)))
    c, _ = prob.horizon_cost(pose, seqs, goal=goal)
    assert dp.plan(pose, goal=goal).cost == pytest.approx(float(np.min(c)), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("name", ["lab", "gaussian", "rough"])
def test_dp_seeded_nlp_is_never_worse_than_its_seed(name: str) -> None:
    prob = _problem(name, horizon=5)
    nlp = NLPPlanner(prob, init="dp")
    dp = DPPlanner(prob)
    for pose in _states(prob, 5, 11, near=True):
        if float(np.hypot(*(pose[:2] - prob.goal_xy))) <= prob.goal_radius:
            continue
        a, b = nlp.plan(pose), dp.plan(pose)
        if not np.isfinite(b.cost):
            continue
        assert a.cost <= b.cost + 1e-9
        assert prob.horizon_cost(pose, a.omega)[0][0] == pytest.approx(a.cost, rel=1e-7, abs=1e-7)


def test_nlp_plans_another_goal_with_an_nlp_of_its_own() -> None:
    # the route's field is part of the NLP: a goal override plans as a planner built for that goal would
    prob = _problem("lab", horizon=5)
    nlp = NLPPlanner(prob, init="dp")
    pose, goal = np.array([-2.0, 0.5, 0.0]), np.array([0.0, 1.5])
    a = nlp.plan(pose, goal=goal)
    b = NLPPlanner(prob.with_(goal=tuple(goal)), init="dp").plan(pose)
    np.testing.assert_array_equal(a.omega, b.omega)
    assert a.cost == b.cost and a.success
    assert a.cost == pytest.approx(float(prob.horizon_cost(pose, a.omega, goal=goal)[0][0]), rel=1e-9)
    twin = nlp.__dict__["_goal_planners"][(0.0, 1.5)]
    assert nlp.plan(pose, goal=goal).omega.tolist() == twin._last.tolist()  # the same twin, kept warm
    assert nlp.plan(pose).success and nlp._last is not None  # the problem's own goal: the planner itself
    for k in range(route.CACHE_GOALS + 1):
        nlp.plan(pose, goal=(0.5 * k, 1.0))
    assert len(nlp.__dict__["_goal_planners"]) == route.CACHE_GOALS


def test_eer_goal_term_is_the_problems() -> None:
    prob = _problem("lab", horizon=5)
    eer = mo.EERPlanner(prob)
    pose = np.array([-2.0, 0.5, 0.3])
    pts = pose + np.random.default_rng(0).standard_normal((300, 3)) * [0.1, 0.1, 0.03]
    plan = eer.plan(mo.ParticleBelief(pts))
    states = prob.vehicle.rollout(plan.states[0], plan.omega[None, :])
    assert plan.terms["goal"] == pytest.approx(float(prob.goal_cost(states)[0]), rel=1e-9, abs=1e-9)


def test_closed_loop_arrives_on_lab() -> None:
    sc = mo.Scenario.from_map("lab", goal_term="route", particles=300)
    run = sc.run(sc.planner("dp"), rng=0)
    assert run.reached
    with pytest.raises(InvalidInputError, match="goal_term"):
        mo.Scenario.from_map("lab", goal_term="rout")


def test_command_line_sweep_and_bench_take_the_goal_term() -> None:
    from magopt.cli._args import scenario_from_args, with_preset
    from magopt.cli.app import _parser
    from magopt.experiments.bench import BenchConfig
    from magopt.experiments.config import SweepConfig

    args = _parser().parse_args(["run", "--map", "lab", "--goal-term", "cost_to_go"])
    assert scenario_from_args(with_preset(args)).problem().goal_term == "cost_to_go"
    args = _parser().parse_args(["run", "--map", "lab"])
    assert scenario_from_args(with_preset(args)).problem().goal_term == "route"  # the default
    assert mo.GuidanceProblem(mo.maps.builtin("lab")).goal_term == "route"
    with pytest.raises(SystemExit):
        _parser().parse_args(["run", "--goal-term", "nowhere"])
    cfg = SweepConfig()
    assert cfg.goal_term == "route" and cfg.scenario("lab", 1.5).problem().goal_term == "route"
    assert cfg.to_dict()["goal_term"] == "route"
    # a later field: left out at the value results files without it were made with, and read back as it
    old = SweepConfig(goal_term="cost_to_go")
    assert "goal_term" not in old.to_dict()
    text = old.to_json()
    assert SweepConfig.from_json(text).goal_term == "cost_to_go"
    assert SweepConfig.from_json(text).fingerprint == old.fingerprint != cfg.fingerprint
    with pytest.raises(InvalidInputError, match="goal_term"):
        SweepConfig(goal_term="nowhere")
    with pytest.raises(InvalidInputError, match="goal_term"):
        BenchConfig(goal_term="nowhere")
