"""The mission ends at the goal: stages inside the goal disk (issue 11, long horizons that arrive).

With ``goal_term="cost_to_go"`` (and "route", which adds its term) a stage whose position lies inside the goal disk
drops its information term and counts as a full step of progress, linearly over the last step
length outside the disk (``normalization.arrival_weight``). Every face of the cost must say so:
numpy (the reference), CasADi, the NLP's SX transcription and the EER planner's compiled goal
term; the DP kernels are checked in ``tests/test_dp_kernels.py``.
"""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest

import magopt as mo
from magopt.guidance import normalization as norm
from magopt.guidance.objectives import METRICS
from magopt.guidance.planners.eer._paths import mean_paths
from magopt.guidance.planners.nlp import NLPPlanner
from magopt.maps.sources import gaussian_source

ACTIONS = np.deg2rad([-45.0, -22.0, 0.0, 22.0, 45.0])
GOAL = np.array([1.0, 0.5])


@pytest.fixture(scope="module")
def gmap() -> mo.MagneticMap:
    x = np.linspace(-3.0, 3.0, 25)
    y = np.linspace(-2.5, 2.5, 21)
    return mo.MagneticMap.from_grid(x, y, gaussian_source(x, y, amplitude=3000.0, center=(0.6, 0.2), width=0.8))


@pytest.fixture(scope="module")
def prob(gmap: mo.MagneticMap) -> mo.GuidanceProblem:
    # 0.05 m steps, goal radius 0.25 m (5 steps): the horizon reaches into the disk
    return mo.GuidanceProblem(gmap, mo.Unicycle(), goal=GOAL, w_goal=1.0, w_obs=1.5, horizon=6,
                              goal_term="cost_to_go")  # the formulas below; "route" adds its own term


def _near_goal_paths(prob: mo.GuidanceProblem, n: int = 40, seed: int = 0) -> np.ndarray:
    """Paths ``(n, H + 1, 3)`` starting 0-8 step lengths outside the goal disk, random headings and turns."""
    rng = np.random.default_rng(seed)
    ell = prob.vehicle.step_length
    r = float(prob.goal_radius)  # type: ignore[arg-type]
    ang = rng.uniform(-np.pi, np.pi, n)
    rad = r + ell * rng.uniform(0.0, 8.0, n)
    start = np.column_stack([GOAL[0] + rad * np.cos(ang), GOAL[1] + rad * np.sin(ang),
                             ang + np.pi + rng.uniform(-1.0, 1.0, n)])
    om = rng.choice(ACTIONS, size=(n, prob.horizon))
    return np.stack([prob.vehicle.rollout(start[i], om[i]) for i in range(n)])


def test_arrival_weight_is_one_outside_zero_inside_linear_between(prob: mo.GuidanceProblem) -> None:
    ell = prob.vehicle.step_length
    r = float(prob.goal_radius)  # type: ignore[arg-type]
    d = np.array([0.0, r - 1e-9, r, r + 0.25 * ell, r + ell, r + 3 * ell])
    np.testing.assert_allclose(norm.arrival_weight(d, r, ell), [0.0, 0.0, 0.0, 0.25, 1.0, 1.0], atol=1e-12)
    D = ca.SX.sym("d")
    f = ca.Function("a", [D], [norm.casadi_arrival_weight(D, r, ell)])
    np.testing.assert_allclose([float(f(v)) for v in d], norm.arrival_weight(d, r, ell), atol=1e-15)
    assert prob.arrival
    assert not prob.with_(goal_term="progress").arrival
    assert not prob.with_(goal_term="discounted").arrival
    assert not prob.with_(normalize=False).arrival


def test_stages_in_the_disk_are_full_progress_without_information(prob: mo.GuidanceProblem) -> None:
    # circling tightly at the goal: every stage is inside the disk
    pose = np.array([GOAL[0] + 0.01, GOAL[1], np.pi / 2])
    states = prob.vehicle.rollout(pose, np.full(prob.horizon, ACTIONS[-1]))[None]
    assert np.all(prob.distance_to_goal(states[0, 1:, :2]) < float(prob.goal_radius))  # type: ignore[arg-type]
    cost, terms = prob.path_cost(states)
    gw, _ = prob.stage_weights()
    d = prob.cost_to_go(states[0, :, :2])
    assert terms["obs"][0] == 0.0
    assert cost[0] == terms["goal"][0]
    assert terms["goal"][0] == pytest.approx(float(gw @ (np.diff(d) - 1.0)), rel=1e-12)
    # the same circle one step length outside the disk's edge keeps every term of the old cost
    far = prob.with_(goal=(GOAL[0] + 1.0, GOAL[1]))
    c_far, t_far = far.path_cost(states)
    old = far.with_(goal_term="progress", w_goal=far.w_goal + far.w_obs)  # the same weights, no arrival
    c_old, t_old = old.path_cost(states)
    assert c_far[0] == pytest.approx(float(c_old[0]), rel=1e-12)
    assert t_far["obs"][0] == pytest.approx(float(t_old["obs"][0]), rel=1e-12)


def test_an_arrived_stage_beats_any_stage_that_makes_no_progress(prob: mo.GuidanceProblem) -> None:
    gw, iw = prob.stage_weights()
    # a stage with G = 0 costs at least -info_w (I > -1); an arrived one costs -goal_w = -(W_goal + W_obs)
    assert -gw[0] <= -iw[0] - prob.w_goal + 1e-12


@pytest.mark.parametrize("metric", METRICS)
def test_casadi_equals_numpy_near_the_goal(prob: mo.GuidanceProblem, metric: str) -> None:
    p = prob.with_(metric=metric)
    states = _near_goal_paths(p)
    a = norm.arrival_weight(p.distance_to_goal(states[:, 1:, :2]), float(p.goal_radius), p.vehicle.step_length)  # type: ignore[arg-type]
    assert np.any(a == 0.0) and np.any((a > 0.0) & (a < 1.0)) and np.any(a == 1.0)  # all three regimes
    cost, terms = p.path_cost(states, check_feasible=False)
    for b in range(states.shape[0]):
        c, ct = p.casadi_path_cost(ca.DM(states[b].T))
        assert float(c) == pytest.approx(float(cost[b]), rel=1e-10, abs=1e-12)
        assert float(ct["goal"]) == pytest.approx(float(terms["goal"][b]), rel=1e-10, abs=1e-12)
        assert float(ct["obs"]) == pytest.approx(float(terms["obs"][b]), rel=1e-10, abs=1e-12)
    if p.stage_additive:
        P = ca.MX.sym("prev", 3)  # the map's B-spline is MX only
        X = ca.MX.sym("x", 3)
        stage = [ca.Function("s", [P, X], [p.casadi_stage_cost(P, X, j=j)]) for j in range(1, p.horizon + 1)]
        for b in range(5):
            total = sum(float(stage[j - 1](states[b, j - 1], states[b, j])) for j in range(1, p.horizon + 1))
            assert total == pytest.approx(float(cost[b]), rel=1e-10, abs=1e-12)


@pytest.mark.parametrize("metric", METRICS)
def test_nlp_objective_equals_numpy_near_the_goal(prob: mo.GuidanceProblem, metric: str) -> None:
    p = prob.with_(metric=metric, horizon=4)
    pl = NLPPlanner(p)
    f = ca.Function("f", [pl.nlp["x"], pl.nlp["p"]], [pl.nlp["f"]])
    rng = np.random.default_rng(5)
    states = _near_goal_paths(p, n=12, seed=2)
    for st in states:
        om = rng.uniform(-np.pi / 4, np.pi / 4, p.horizon)
        ref = float(p.horizon_cost(st[0], om)[0][0])
        args = pl.nlp_arguments(st[0], om)
        assert float(f(args["x0"], args["p"])) == pytest.approx(ref, rel=1e-9, abs=1e-9)


def test_eer_goal_term_equals_numpy_near_the_goal(prob: mo.GuidanceProblem) -> None:
    states = _near_goal_paths(prob, n=30, seed=3)
    gw, _ = prob.stage_weights()
    for st in states[:10]:
        om = np.array([[w] for w in ACTIONS])
        prefix = np.diff(st[:, 2])[: prob.horizon - 1] / prob.vehicle.dt
        paths, _, goal_cost = mean_paths(prob, st[0], prefix, om, GOAL, gw)
        np.testing.assert_allclose(goal_cost, prob.goal_cost(paths), rtol=1e-10, atol=1e-12)


def test_the_optimum_from_near_the_goal_arrives_and_stays(prob: mo.GuidanceProblem) -> None:
    # brute force over all 3^9 sequences from 12 poses just outside a 2-step disk next to the informative
    # bump: under the old cost (progress alone, the same weights) the horizon may leave the disk to read
    # the bump as long as it is back at the end; under the new one the optimum stays in
    p = prob.with_(horizon=9, goal_radius=0.1)
    r = 0.1
    ell = p.vehicle.step_length
    acts = np.deg2rad([-45.0, 0.0, 45.0])
    seqs = np.array(list(itertools.product(acts, repeat=p.horizon)))
    old = p.with_(goal_term="progress", w_goal=p.w_goal + p.w_obs)
    new_in, old_in = [], []
    for off in (0.5, 2.0):
        for ang in np.linspace(0.0, 2.0 * np.pi, 6, endpoint=False):
            start = np.array([GOAL[0] + (r + off * ell) * np.cos(ang), GOAL[1] + (r + off * ell) * np.sin(ang),
                              ang + np.pi / 2])
            states = p.vehicle.rollout(start, seqs)
            inside = p.distance_to_goal(states[:, 1:, :2]) <= r
            new_in.append(int(inside[int(np.argmin(p.path_cost(states)[0]))].sum()))
            old_in.append(int(inside[int(np.argmin(old.path_cost(states)[0]))].sum()))
    new_arr, old_arr = np.array(new_in), np.array(old_in)
    assert np.mean(new_arr >= old_arr) >= 0.8
    # measured: 4.4 against 2.75 stages of 9 in the disk on average, at least as many in 11 of 12
    assert new_arr.mean() >= old_arr.mean() + 1.0
