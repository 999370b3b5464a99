import math

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.estimation.belief import as_belief
from magopt.guidance.planners.base import Plan, Planner, PlanStatus


class ConstantPlanner(Planner):
    """Test double: always the same yaw rate, with a chosen status."""

    def __init__(self, problem, omega=0.0, status=PlanStatus.OPTIMAL, draws=False):
        self.problem = problem
        self.omega = omega
        self.status = status
        self.draws = draws
        self.rng = np.random.default_rng(0)

    def reseed(self, rng):
        self.rng = rng

    def plan(self, belief, goal=None):
        if self.draws:  # consume planner randomness; must not change the truth
            self.rng.standard_normal(1000)
        pose = as_belief(belief).mean
        states = self.problem.vehicle.rollout(pose, np.full(2, self.omega))
        return Plan(omega=np.full(2, self.omega), states=states, cost=0.0, status=self.status)


@pytest.fixture(scope="module")
def lab():
    return mo.maps.builtin("lab")


def _prob(m, **kw):
    return mo.GuidanceProblem(m, mo.Unicycle(), goal=(2.0, 2.5), horizon=3, **kw)


def _run(m, planner=None, seed=0, steps=120, n=300, **kw):
    prob = _prob(m)
    planner = planner or mo.GoalPlanner(prob)
    pf = mo.ParticleFilter(m, prob.vehicle, n=n)
    return mo.simulate(prob, planner, pf, start=(-2.0, 0.5, 0.0), steps=steps, rng=seed, **kw)


def test_goal_planner_reaches_goal_and_records_arrays(lab):
    run = _run(lab)
    assert run.reached and run.termination == "goal"
    t = run.steps
    assert run.truth.shape == (t + 1, 3) and run.estimate.shape == (t + 1, 3)
    assert run.omega.shape == (t,) and run.plan_time.shape == (t,) and len(run.status) == t
    assert run.cov_trace.shape == run.entropy.shape == run.error.shape == (t + 1,)
    assert np.all(np.isfinite(run.cov_trace)) and np.all(run.cov_trace > 0)
    assert run.measured.all()
    s = run.summary()
    for key in ("mean_cov_trace", "rmse", "final_goal_distance", "reached", "steps", "mean_plan_time_s",
                "entropy_reduction", "filter_events", "planner_failures"):
        assert key in s
    assert s["rmse"] == pytest.approx(math.sqrt(np.mean(run.error**2)))
    # straight-ish path: about the start-goal distance
    assert 4.4 < s["path_length"] < 5.5


def test_same_seed_same_run_different_seed_differs(lab):
    a, b, c = _run(lab, seed=3, steps=40), _run(lab, seed=3, steps=40), _run(lab, seed=4, steps=40)
    np.testing.assert_array_equal(a.truth, b.truth)
    np.testing.assert_array_equal(a.estimate, b.estimate)
    assert not np.array_equal(a.truth, c.truth)


def test_planner_randomness_does_not_change_the_truth(lab):
    p1 = ConstantPlanner(_prob(lab), omega=0.1, draws=False)
    p2 = ConstantPlanner(_prob(lab), omega=0.1, draws=True)
    a = _run(lab, planner=p1, steps=30)
    b = _run(lab, planner=p2, steps=30)
    np.testing.assert_array_equal(a.truth, b.truth)


def test_leaving_the_map_ends_the_run_and_failures_are_counted(lab):
    planner = ConstantPlanner(_prob(lab), omega=0.0, status=PlanStatus.FALLBACK)
    prob = _prob(lab)
    pf = mo.ParticleFilter(lab, prob.vehicle, n=200)
    run = mo.simulate(prob, planner, pf, start=(2.5, -0.5, -math.pi / 2), steps=100, rng=0)
    assert run.termination == "left_map" and not run.reached
    assert run.summary()["planner_failures"] == run.steps
    assert np.all(np.isfinite(run.estimate))


def test_sensor_rate_and_window(lab):
    prob = _prob(lab)
    pf = mo.ParticleFilter(lab, prob.vehicle, n=200)
    run = mo.simulate(prob, mo.GoalPlanner(prob), pf, start=(-2.0, 0.5, 0.0), steps=20, rng=1,
                      sensor=mo.Magnetometer(lab, sigma=100.0, every=4))
    assert run.measured[:9].tolist() == [True, False, False, False, True, False, False, False, True]
    assert np.isnan(run.z[1]) and np.isfinite(run.z[4])
    w = run.summary(window=5)
    assert w["mean_cov_trace"] == pytest.approx(float(np.mean(run.cov_trace[:6])))


def test_to_xarray_roundtrips_netcdf(lab, tmp_path):
    xr = pytest.importorskip("xarray")
    run = _run(lab, steps=15)
    ds = run.to_xarray()
    path = tmp_path / "run.nc"
    ds.to_netcdf(path)
    back = xr.load_dataset(path)
    np.testing.assert_allclose(np.c_[back["x"].values, back["y"].values, back["theta"].values], run.truth)
    np.testing.assert_allclose(back["cov_trace"].values, run.cov_trace)
    assert list(back["status"].values) == list(run.status)
    assert back.attrs["rmse"] == pytest.approx(run.summary()["rmse"])


def test_bad_inputs(lab):
    prob = _prob(lab)
    pf = mo.ParticleFilter(lab, prob.vehicle, n=50)
    with pytest.raises(InvalidInputError, match="outside the map"):
        mo.simulate(prob, mo.GoalPlanner(prob), pf, start=(10.0, 0.0, 0.0), steps=5, rng=0)
    with pytest.raises(InvalidInputError, match="steps"):
        mo.simulate(prob, mo.GoalPlanner(prob), pf, start=(-2.0, 0.5, 0.0), steps=0, rng=0)
    with pytest.raises(InvalidInputError, match="planner"):
        mo.simulate(prob, object(), pf, start=(-2.0, 0.5, 0.0), steps=5, rng=0)


def test_goal_planner_turns_back_at_the_edge(lab):
    prob = _prob(lab)
    plan = mo.GoalPlanner(prob).plan(np.array([2.7, 1.0, 0.0]))  # heading east into the edge
    assert plan.info["turned_back"]
    assert plan.first > 0 or plan.first < 0
    assert plan.states.shape == (prob.horizon + 1, 3)
    reached = mo.GoalPlanner(prob).plan(np.array([2.0, 2.5, 0.0]))
    assert reached.status is PlanStatus.GOAL_REACHED
