"""Acceptance (slow): the paper's observability-based DP guidance on the lab map.

Over paired seeds (the same seed drives truth, sensor and filter noise in both arms), the
mean covariance trace over a common window of steps must be lower with W_obs = 1.5 than with
W_obs = 0 (paired t-test, p < 0.05) and the goal must be reached in >= 95 % of runs with both.
Paper settings: 1000 particles, P0, 100 nT, actions [-45, -22, 0, 22, 45] deg/s, W_goal = 1.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import magopt as mo
from magopt.estimation.particle_filter import ParticleFilter
from magopt.guidance.planners.dp import DPPlanner
from magopt.sim.closed_loop import simulate

pytestmark = pytest.mark.slow


def _arm(w_obs: float, horizon: int, seeds: range, **dp_options) -> list:
    prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), w_goal=1.0, w_obs=w_obs,
                              horizon=horizon, sigma=100.0)
    runs = []
    for s in seeds:
        pf = ParticleFilter(prob.map, prob.vehicle, n=1000, sigma=100.0)
        runs.append(simulate(prob, DPPlanner(prob, **dp_options), pf, start=(-2.0, 0.5, 0.0), steps=300, rng=s))
    return runs


def _compare(a: list, b: list) -> tuple[np.ndarray, np.ndarray, float]:
    T = min(r.steps for r in a + b)
    ta = np.array([r.summary(window=T)["mean_cov_trace"] for r in a])
    tb = np.array([r.summary(window=T)["mean_cov_trace"] for r in b])
    return ta, tb, float(stats.ttest_rel(tb, ta).pvalue)


def test_lab_dp_h5_paper_settings_lower_trace_and_goal_reached() -> None:
    seeds = range(50)
    a = _arm(0.0, 5, seeds)
    b = _arm(1.5, 5, seeds)
    ta, tb, p = _compare(a, b)
    assert tb.mean() < ta.mean() and p < 0.05, (ta.mean(), tb.mean(), p)
    assert np.mean([r.reached for r in a]) >= 0.95
    assert np.mean([r.reached for r in b]) >= 0.95


def test_lab_dp_h8_pruned_with_hybrid_rule() -> None:
    """A longer horizon (pruned DP) with the hybrid rule keeps the goal and gains more information."""
    seeds = range(100, 130)
    a = _arm(0.0, 8, seeds, search="pruned")
    b = _arm(1.5, 8, seeds, search="pruned", hybrid_cov_trace=0.01)
    ta, tb, p = _compare(a, b)
    assert tb.mean() < ta.mean() and p < 0.05, (ta.mean(), tb.mean(), p)
    assert np.mean([r.reached for r in a]) >= 0.95
    assert np.mean([r.reached for r in b]) >= 0.95
