"""Plans that end at the goal: GoalLimitedPlanner, shortened, Scenario(stop_at_goal=...)."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.guidance.planners import GoalLimitedPlanner
from magopt.guidance.planners.dp import DPPlanner
from magopt.guidance.planners.goal_limited import shortened, steps_left
from magopt.sim import Scenario
from magopt.testing import check_planner, default_problem, test_map


def _problem(horizon: int = 6) -> mo.GuidanceProblem:
    return mo.GuidanceProblem(test_map(), mo.Unicycle(speed=0.1), goal=(2.0, 1.5), horizon=horizon)


def _limited(prob: mo.GuidanceProblem) -> GoalLimitedPlanner:
    return GoalLimitedPlanner(DPPlanner(prob), make=DPPlanner)


def test_shortened_shares_the_normalisation_and_checks_the_horizon():
    prob = _problem(6)
    short = shortened(prob, 3)
    assert short.horizon == 3 and short.normalization is prob.normalization
    assert short.goal_xy.tolist() == prob.goal_xy.tolist() and short.w_obs == prob.w_obs
    for bad in (0, 7, 2.5):
        with pytest.raises(InvalidInputError, match="horizon"):
            shortened(prob, bad)  # type: ignore[arg-type]


def test_steps_left_counts_the_steps_to_the_goal_disk():
    prob = _problem(6)  # steps of 0.1 m, goal radius 0.25 m
    assert steps_left(prob, [2.0, 1.0, 0.0]) == 3  # 0.5 m away: 0.25 m to the disk
    assert steps_left(prob, [2.0, 1.5, 0.0]) == 1  # inside the disk: one step still
    assert steps_left(prob, [-2.0, 1.5, 0.0]) == 6  # far: the whole horizon
    assert steps_left(prob, [2.0, 1.0, 0.0], goal=(2.0, 0.0)) == 6  # a goal override


def test_far_from_the_goal_it_is_the_wrapped_planner():
    prob = _problem(6)
    pose = np.array([-1.5, 0.0, 0.3])
    a, b = _limited(prob).plan(pose), DPPlanner(prob).plan(pose)
    np.testing.assert_array_equal(a.omega, b.omega)
    assert a.cost == b.cost and "planned_steps" not in a.info


def test_near_the_goal_it_plans_the_steps_left_and_pads_them():
    prob = _problem(6)
    pose = np.array([1.6, 1.2, 0.4])  # 0.5 m from the goal: 3 steps to the disk
    h = steps_left(prob, pose)
    assert h == 3
    plan = _limited(prob).plan(pose)
    short = DPPlanner(shortened(prob, h)).plan(pose)
    assert plan.info["planned_steps"] == h and plan.omega.shape == (6,) and plan.states.shape == (7, 3)
    np.testing.assert_array_equal(plan.omega[:h], short.omega)
    np.testing.assert_array_equal(plan.omega[h:], short.omega[-1])  # padded with the last rate
    np.testing.assert_allclose(plan.states, prob.vehicle.rollout(pose, plan.omega[None, :])[0])
    assert plan.cost == short.cost


def test_the_look_ahead_past_the_goal_no_longer_makes_the_plan_infeasible():
    # the hardware vehicle (10 deg/s at 0.2 m/s: a 1.15 m turning radius) heading at a goal 0.35 m inside the
    # margin: every 8-step plan must carry on past the goal to the edge; planning the 2 steps left arrives
    prob = mo.GuidanceProblem(test_map(), mo.Unicycle(speed=0.2), goal=(2.4, 0.0), horizon=8)
    pose = np.array([1.75, 0.0, 0.0])
    acts = (-10.0, 0.0, 10.0)
    full = DPPlanner(prob, actions_deg=acts).plan(pose)
    limited = GoalLimitedPlanner(DPPlanner(prob, actions_deg=acts), make=lambda p: DPPlanner(p, actions_deg=acts))
    limited = limited.plan(pose)
    assert full.status == mo.PlanStatus.INFEASIBLE
    assert limited.status.success and limited.info["planned_steps"] == 2
    assert np.all(prob.inside(limited.states[:3, :2]))  # the planned stages keep the margin
    assert float(prob.distance_to_goal(limited.states[2, :2])) < float(prob.distance_to_goal(pose[:2])) - 0.35


def test_goal_limited_planner_passes_the_contract():
    check_planner(lambda p: _limited(p), default_problem(), raise_on_failure=True)


def test_it_reads_the_wrapped_planners_settings_and_resets_them():
    prob = _problem(6)
    pl = _limited(prob)
    assert pl.name == "dp" and np.allclose(pl.actions, DPPlanner(prob).actions)
    pl.plan(np.array([1.6, 1.2, 0.4]))
    pl.reset()
    with pytest.raises(AttributeError):
        _ = pl.no_such_setting


def test_stop_at_goal_in_the_scenario_the_command_line_and_sweeps():
    from magopt.cli._args import scenario_from_args
    from magopt.cli.run_cmd import add_run_parser
    from magopt.cli.sweep_cmd import add_sweep_parser, config_from_args
    from magopt.experiments.config import SweepConfig

    assert not isinstance(Scenario.from_map("lab").planner("dp"), GoalLimitedPlanner)
    assert isinstance(Scenario.from_map("lab", stop_at_goal=True).planner("nlp"), GoalLimitedPlanner)
    with pytest.raises(InvalidInputError, match="stop_at_goal"):
        Scenario.from_map("lab", stop_at_goal=1)
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command", required=True)
    add_run_parser(sub)
    add_sweep_parser(sub)
    assert scenario_from_args(ap.parse_args(["run", "--stop-at-goal"])).stop_at_goal
    assert not scenario_from_args(ap.parse_args(["run"])).stop_at_goal
    assert scenario_from_args(ap.parse_args(["run", "--preset", "hardware"])).stop_at_goal  # the preset's
    cfg = config_from_args(ap.parse_args(["sweep", "--stop-at-goal", "--runs", "2"]))
    assert cfg.stop_at_goal and cfg.scenario("lab", 1.5).stop_at_goal
    assert "stop_at_goal" not in SweepConfig().to_dict()
    assert SweepConfig.from_json(SweepConfig(stop_at_goal=True).to_json()).stop_at_goal is True


def test_a_short_closed_loop_with_plans_that_stop_at_the_goal():
    sc = Scenario.from_map("lab", stop_at_goal=True, horizon=8, particles=200)
    run = sc.run("dp", rng=1)
    assert run.summary()["reached"]
    assert math.isfinite(run.summary()["rmse"])
