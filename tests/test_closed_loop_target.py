"""Acceptance (slow): the DP-seeded NLP is not worse than DP in closed loop (issue 11, item 2).

At ``W_obs = 1.5`` with ``goal_term="route"`` (the default), on ``lab`` and ``gaussian`` (each map's standard
:class:`~magopt.sim.scenario.Scenario`, 1000 particles) at H = 5 and 8, over 20 paired seeds:
both reach the goal in >= 95 % of runs, and the NLP's mean covariance trace over the common
window is not significantly above DP's (one-sided paired t-test, p >= 0.05). With
``goal_term="cost_to_go"`` it fails on gaussian at H = 8 (README, "DP or NLP?"). About 15 minutes of CPU.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from scipy import stats

import magopt as mo
from magopt.sim.run import Run

pytestmark = pytest.mark.slow

SEEDS = range(20)


def _one(task: tuple[str, str, int, int]) -> Run:
    name, planner, horizon, seed = task
    sc = mo.Scenario.from_map(name, horizon=horizon, w_obs=1.5, goal_term="route")
    options = {"init": "dp"} if planner == "nlp" else {}
    return sc.run(sc.planner(planner, **options), rng=seed)


@pytest.mark.parametrize("horizon", [5, 8])
@pytest.mark.parametrize("name", ["lab", "gaussian"])
def test_dp_seeded_nlp_is_not_worse_than_dp_in_closed_loop(name: str, horizon: int) -> None:
    tasks = [(name, p, horizon, s) for p in ("dp", "nlp") for s in SEEDS]
    with ProcessPoolExecutor(min(2, os.cpu_count() or 1)) as ex:
        runs = list(ex.map(_one, tasks))
    n = len(SEEDS)
    dp, nlp = runs[:n], runs[n:]
    for label, rr in (("DP", dp), ("NLP", nlp)):
        reached = np.mean([r.reached for r in rr])
        assert reached >= 0.95, f"{name} H={horizon}: {label} reached the goal in {reached:.0%} of runs"
    t_dp, t_nlp = [], []
    for a, b in zip(dp, nlp, strict=True):
        window = min(a.steps, b.steps)
        t_dp.append(a.summary(window=window)["mean_cov_trace"])
        t_nlp.append(b.summary(window=window)["mean_cov_trace"])
    p = float(stats.ttest_rel(t_nlp, t_dp, alternative="greater").pvalue)
    assert p >= 0.05, (
        f"{name} H={horizon}: NLP mean trace {np.mean(t_nlp):.5f} above DP's {np.mean(t_dp):.5f}, one-sided p = {p:.3g}"
    )
