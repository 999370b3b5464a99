"""Terminal viability: a plan must end arrived or able to circle inside the map (every face)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.guidance import numpy_cost
from magopt.guidance.planners.dp import DPPlanner, levels
from magopt.guidance.planners.eer._paths import mean_paths, paths_feasible
from magopt.guidance.planners.nlp import NLPPlanner
from magopt.guidance.planners.nlp.options import SUCCESS_STATUSES
from magopt.sim import Scenario
from magopt.testing import test_map

ACTS = (-10.0, 0.0, 10.0)  # the hardware preset: a 1.15 m turning radius at 0.2 m/s, 1 s steps


def _hardware(horizon: int = 5, **changes: object) -> mo.GuidanceProblem:
    prob = mo.GuidanceProblem(
        mo.maps.builtin("lab"), mo.Unicycle(speed=0.2, dt=1.0), goal=(2.0, 2.5), horizon=horizon,
        turn_rate=math.radians(10.0),
    )
    return prob.with_(**changes) if changes else prob


@pytest.mark.parametrize(("rate", "dt", "speed"), [(math.radians(10.0), 1.0, 0.2), (0.7, 0.5, 1.3), (3.0, 1.0, 0.1)])
def test_turn_circle_is_the_discrete_rollouts_circle(rate: float, dt: float, speed: float) -> None:
    veh = mo.Unicycle(speed=speed, dt=dt)
    rng = np.random.default_rng(0)
    for _ in range(5):
        pose = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)])
        centres, radius = numpy_cost.turn_circles(pose, rate, dt, veh.step_length)
        assert radius == pytest.approx(veh.step_length / (2.0 * math.sin(rate * dt / 2.0)), rel=1e-12)
        n = math.ceil(2.0 * math.pi / (rate * dt)) + 3  # more than a full circle
        for side, sign in ((0, 1.0), (1, -1.0)):
            st = veh.rollout(pose, np.full(n, sign * rate))
            d = np.hypot(st[:, 0] - centres[side, 0], st[:, 1] - centres[side, 1])
            np.testing.assert_allclose(d, radius, rtol=0, atol=1e-9 * (1.0 + radius))
            # the other side's circle does not hold the path
            other = np.hypot(st[:, 0] - centres[1 - side, 0], st[:, 1] - centres[1 - side, 1])
            assert np.max(np.abs(other - radius)) > 1e-3 * radius


def test_known_viable_and_non_viable_poses() -> None:
    prob = _hardware()
    _, radius = numpy_cost.turn_circles(np.zeros(3), prob.turn_rate, 1.0, 0.2)  # type: ignore[arg-type]
    y = prob.inner_bounds[1][1] - radius
    at_wall = np.array([0.0, y, np.pi / 2])  # heading at the top wall one radius away
    along = np.array([0.0, y, 0.0])  # the same pose turned along the wall (turning right fits)
    against = np.array([0.0, y, np.pi])  # along the wall the other way (turning left fits)
    v = numpy_cost.viable(prob, np.stack([at_wall, along, against]))
    assert v.tolist() == [False, True, True]
    # arrived: inside the goal disk, heading at the wall (0.25 m away)
    at_goal = np.array([2.0, 2.45, np.pi / 2])
    assert numpy_cost.viable(prob, at_goal)
    assert not numpy_cost.viable(prob, at_goal, goal=(-2.0, 0.5))  # another goal: not arrived, not viable
    # the path rule: only the last pose counts, and path_cost passes its goal
    path = prob.vehicle.rollout(at_wall - np.array([0.0, 0.2, 0.0]), np.zeros(1))  # ends at at_wall
    assert prob.inside(path[1:, :2]).all()
    assert not prob.feasible(path[None])[0]
    assert prob.with_(turn_rate=None).feasible(path[None])[0]
    ends_at_goal = prob.vehicle.rollout(at_goal - np.array([0.0, 0.2, 0.0]), np.zeros(1))
    assert np.isfinite(prob.path_cost(ends_at_goal[None])[0][0])
    assert not np.isfinite(prob.path_cost(ends_at_goal[None], goal=(-2.0, 0.5))[0][0])
    assert prob.feasible(ends_at_goal[None])[0] and not prob.feasible(ends_at_goal[None], goal=(-2.0, 0.5))[0]
    # no turn rate: every pose is viable
    assert numpy_cost.viable(prob.with_(turn_rate=None), at_wall)


@pytest.mark.parametrize("bad", [0.0, -0.1, math.nan, math.inf, 4.0, "fast"])
def test_turn_rate_is_validated(bad: object) -> None:
    with pytest.raises(InvalidInputError, match="turn_rate"):
        _hardware(turn_rate=bad)
    assert mo.GuidanceProblem(mo.maps.builtin("lab"), goal=(2.0, 2.5)).turn_rate is None


def _starts(prob: mo.GuidanceProblem, seed: int, n: int) -> list[np.ndarray]:
    """Poses near the inner box's sides (headings at them or along them) and near the goal."""
    rng = np.random.default_rng(seed)
    (x0, x1), (y0, y1) = prob.inner_bounds
    g = prob.goal_xy
    out = []
    for i in range(n):
        if i % 3 == 2:
            b = rng.uniform(-np.pi, np.pi)
            d = float(prob.goal_radius) + rng.uniform(0.5, 4.0) * prob.vehicle.step_length
            p = np.clip(g + d * np.array([np.cos(b), np.sin(b)]), [x0 + 0.05, y0 + 0.05], [x1 - 0.05, y1 - 0.05])
            out.append(np.array([p[0], p[1], b + np.pi + rng.uniform(-1.5, 1.5)]))
            continue
        side = rng.integers(4)
        t = rng.uniform(0.1, 0.9)
        gap = rng.uniform(0.2, 1.6)
        p = [(x0 + gap, y0 + t * (y1 - y0)), (x1 - gap, y0 + t * (y1 - y0)),
             (x0 + t * (x1 - x0), y0 + gap), (x0 + t * (x1 - x0), y1 - gap)][side]
        p = np.clip(p, [x0 + 0.05, y0 + 0.05], [x1 - 0.05, y1 - 0.05])
        out.append(np.array([p[0], p[1], rng.uniform(-np.pi, np.pi)]))
    return out


def _brute(prob: mo.GuidanceProblem, acts: tuple[float, ...], pose: np.ndarray) -> tuple[float, np.ndarray]:
    seqs = np.radians(np.array(list(itertools.product(acts, repeat=int(prob.horizon)))))
    cost, _ = prob.path_cost(prob.vehicle.rollout(pose, seqs))
    return float(np.min(cost)), cost


@pytest.mark.parametrize("metric", ["neg_logdet", "inv_det", "trace_inv", "min_eig", "fisher", "goal_only"])
@pytest.mark.parametrize("search", ["full", "full-depth-first", "pruned"])
def test_dp_with_viability_is_brute_force(metric: str, search: str, monkeypatch: pytest.MonkeyPatch) -> None:
    prob = _hardware()
    prob = prob.with_(w_obs=0.0) if metric == "goal_only" else prob.with_(metric=metric)
    if search == "full-depth-first":  # the exhaustive depth-first variant of the specialised search
        monkeypatch.setattr(levels, "LEVEL_NODES", 0)
        search = "full"
    dp = DPPlanner(prob, actions_deg=ACTS, search=search)
    free = prob.with_(turn_rate=None)
    changed = infeasible = 0
    for pose in _starts(prob, 3, 18):
        best, _ = _brute(prob, ACTS, pose)
        plan = dp.plan(pose)
        if not np.isfinite(best):
            infeasible += 1
            assert plan.status.name == "INFEASIBLE" and not np.isfinite(plan.cost)
            continue
        assert plan.cost == pytest.approx(best, rel=1e-10, abs=1e-10)
        assert prob.feasible(plan.states[None])[0]
        changed += _brute(free, ACTS, pose)[0] < best - 1e-9
    assert changed >= 2 and infeasible >= 1  # the rule mattered here


@pytest.mark.parametrize("search", ["full", "pruned"])
def test_dp_with_viability_near_the_goal_and_on_a_masked_map(search: str) -> None:
    m0 = test_map()
    valid = np.ones((m0.y.size, m0.x.size), dtype=bool)
    valid[: m0.y.size // 3, m0.x.size // 2 :] = False
    masked = mo.MagneticMap(m0.x, m0.y, m0.values, mask=valid)
    acts = (-45.0, -22.0, 0.0, 22.0, 45.0)
    for m in (masked, m0):
        prob = mo.GuidanceProblem(m, mo.Unicycle(speed=0.1, dt=1.0), goal=(2.0, 1.5), horizon=4,
                                  turn_rate=math.radians(22.0))
        dp = DPPlanner(prob, actions_deg=acts, search=search)
        assert (dp._fast_args(prob) is None) == (m is masked)
        for pose in _starts(prob, 8, 12):
            if not m.contains(pose[None, :2])[0]:
                continue
            best, _ = _brute(prob, acts, pose)
            plan = dp.plan(pose)
            if np.isfinite(best):
                assert plan.cost == pytest.approx(best, rel=1e-10, abs=1e-10)
                assert prob.feasible(plan.states[None])[0]
            else:
                assert plan.status.name == "INFEASIBLE"


@pytest.mark.parametrize("init", ["shift", "dp"])
def test_nlp_plans_are_feasible(init: str) -> None:
    prob = _hardware()
    nlp = NLPPlanner(prob, init=init, max_rate_deg=10.0, dp_actions_deg=ACTS)
    solved = 0
    for pose in _starts(prob, 5, 12):
        nlp.reset()
        plan = nlp.plan(pose)
        if plan.status.name == "INFEASIBLE":
            assert _brute(prob, ACTS, pose)[0] == np.inf  # nothing on the DP's grid either
            continue
        assert prob.feasible(plan.states[None])[0], (pose, plan.status, plan.info["source"])
        assert np.isfinite(plan.cost)
        solved += plan.info["source"] == "nlp"
    assert solved >= 3


def test_nlp_closed_loop_stays_feasible() -> None:
    prob = _hardware()
    nlp = NLPPlanner(prob, max_rate_deg=10.0, dp_actions_deg=ACTS)
    pose = np.array([1.2, 1.9, 0.6])  # heading north-east at the goal, 0.85 m below the top edge
    for _ in range(12):
        plan = nlp.plan(pose)
        if plan.status.name == "GOAL_REACHED":  # (the mission ends: the closed loop stops here)
            break
        assert prob.feasible(plan.states[None])[0]
        pose = plan.states[1]
    assert plan.status.name == "GOAL_REACHED"


def test_eer_mean_paths_feasibility_is_numpys() -> None:
    prob = _hardware()
    rng = np.random.default_rng(2)
    omega = np.radians(np.array(list(itertools.product(ACTS, repeat=2))))
    n_viable = n_not = 0
    for pose in _starts(prob, 9, 15):
        prefix = np.radians(rng.choice(ACTS, size=int(rng.integers(0, 3))))
        gw = prob.stage_weights(prefix.size + 2)[0]
        for goal in (prob.goal_xy, np.array([-1.0, 1.0])):
            paths, feas, _ = mean_paths(prob, pose, prefix, omega, goal, gw)
            want = prob.feasible(paths, goal)
            np.testing.assert_array_equal(feas, want)
            np.testing.assert_array_equal(paths_feasible(prob, paths, goal), want)
            inside = np.all(prob.inside(paths[:, 1:, :2]), axis=-1)
            n_viable += int(np.sum(want))
            n_not += int(np.sum(inside & ~want))
    assert n_viable > 0 and n_not > 0


def test_scenario_sets_the_turn_rate() -> None:
    assert Scenario.from_map("lab").problem().turn_rate is None  # off by default
    assert Scenario.preset("hardware", viability=False).problem().turn_rate is None
    assert Scenario.preset("hardware").problem().turn_rate == pytest.approx(math.radians(10.0))  # the preset's
    on = {"viability": True}
    assert Scenario.preset("hardware", **on).problem().turn_rate == pytest.approx(math.radians(10.0))
    assert Scenario.from_map("lab", **on).problem().turn_rate == pytest.approx(math.radians(45.0))
    assert Scenario.from_map("lab", actions_deg=(-30.0, 5.0), **on).problem().turn_rate == pytest.approx(
        math.radians(30.0))
    assert Scenario.from_map("lab", actions_deg=(0.0,), **on).problem().turn_rate is None
    assert Scenario.from_map("lab", dt=5.0, **on).problem().turn_rate == pytest.approx(math.pi / 5.0)
    with pytest.raises(InvalidInputError, match="viability"):
        Scenario.from_map("lab", viability="yes")


def test_a_non_viable_nlp_solution_loses_to_the_seed(monkeypatch: pytest.MonkeyPatch) -> None:
    # without its viability constraint IPOPT ends at non-viable paths near the walls: the planner must not
    # return them (path_cost says inf) but the feasible DP seed
    from magopt.guidance.planners.nlp._transcription import Transcription

    def free(self, lbg, ubg, *args):  # type: ignore[no-untyped-def]
        lbg[self.n_via :] = -np.inf
        ubg[self.n_via :] = np.inf

    monkeypatch.setattr(Transcription, "_viability_bounds", free)
    prob = _hardware()
    nlp = NLPPlanner(prob, init="dp", max_rate_deg=10.0, dp_actions_deg=ACTS)
    kept_seed = 0
    for pose in _starts(prob, 5, 15):
        nlp.reset()
        plan = nlp.plan(pose)
        if plan.status.name == "INFEASIBLE":
            continue
        assert prob.feasible(plan.states[None])[0]
        # IPOPT solved, its solution was refused (infinite path cost): the feasible seed is the plan
        kept_seed += plan.status.name == "FALLBACK" and plan.info["ipopt_status"] in SUCCESS_STATUSES
    assert kept_seed >= 1


def test_viability_on_the_command_line_and_in_sweeps():
    import argparse

    from magopt.cli._args import scenario_from_args
    from magopt.cli.run_cmd import add_run_parser
    from magopt.cli.sweep_cmd import add_sweep_parser, config_from_args
    from magopt.experiments.config import SweepConfig

    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command", required=True)
    add_run_parser(sub)
    add_sweep_parser(sub)
    assert scenario_from_args(ap.parse_args(["run"])).problem().turn_rate is None
    on = scenario_from_args(ap.parse_args(["run", "--viability", "--actions=-20,0,20"]))
    assert on.problem().turn_rate == pytest.approx(math.radians(20.0))
    cfg = config_from_args(ap.parse_args(["sweep", "--viability", "--ratios", "0,1.5", "--runs", "2"]))
    assert cfg.viability is True
    assert cfg.scenario("lab", 1.5).problem().turn_rate == pytest.approx(math.radians(45.0))
    assert config_from_args(ap.parse_args(["sweep", "--runs", "2"])).scenario("lab", 1.5).problem().turn_rate is None
    # off (the default) stays out of the fingerprint, so results written before the field existed resume
    assert "viability" not in SweepConfig().to_dict()
    assert SweepConfig.from_json(SweepConfig(viability=True).to_json()).viability is True
    with pytest.raises(InvalidInputError, match="viability"):
        SweepConfig(viability=1)  # type: ignore[arg-type]
