"""Acceptance (slow): long horizons arrive, and the information benefit does not shrink with the horizon.

Issue 11 item 1. On every built-in map and on a rough synthetic map with the traits of real
grids (:mod:`_rough`), at ``W_obs = 1.5`` against ``W_obs = 0`` and without the hybrid switch,
over 20 paired seeds (the same seed drives truth, sensor and filter noise in both arms):

* DP at H = 3, 5, 8 and the DP-seeded NLP at H = 5, 10, 20, 30 reach the goal in >= 95 % of runs;
* the information benefit — the relative cut of the mean covariance trace against ``W_obs = 0``
  over the common window, per seed — at each longer horizon is not significantly below the one at
  the shortest horizon (one-sided paired t-test, p >= 0.05).

Missions are each map's standard :class:`~magopt.sim.scenario.Scenario` (map-scaled defaults,
1000 particles), with ``goal_term="route"`` (the default) and ``"cost_to_go"`` (the earlier
default), and with the route and ``metric="belief_trace"`` (the predicted covariance along the
plan). These are hours of CPU in all (the field map runs ~900 steps a closed loop).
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
W_OBS = 1.5
HORIZONS = {"dp": (3, 5, 8), "nlp": (5, 10, 20, 30)}


def _scenario(name: str, horizon: int, w_obs: float, goal_term: str, metric: str) -> mo.Scenario:
    kw = {"horizon": horizon, "w_obs": w_obs, "goal_term": goal_term, "metric": metric}
    if name == "rough":
        from _rough import rough_map, rough_mission

        start, goal = rough_mission()
        return mo.Scenario.from_map(rough_map(), start=start, goal=goal, **kw)
    return mo.Scenario.from_map(name, **kw)


def _one(task: tuple[str, str, int, float, int, str, str]) -> Run:
    name, planner, horizon, w_obs, seed, goal_term, metric = task
    sc = _scenario(name, horizon, w_obs, goal_term, metric)
    options = {"init": "dp"} if planner == "nlp" else {}
    return sc.run(sc.planner(planner, **options), rng=seed)


def _runs(tasks: list[tuple[str, str, int, float, int, str, str]]) -> list[Run]:
    workers = min(2, os.cpu_count() or 1)
    with ProcessPoolExecutor(workers) as ex:
        return list(ex.map(_one, tasks))


# measured on 2026-12-15 (README, "Horizons with goal_term='route'"): with the route the NLP's benefit
# falls by one to seven points from H = 5, significantly on these two maps (strict: a fix must say so).
# DP at H = 10 shows the same fall on the real window (README, "The shrink belongs to the horizon"):
# the cost's long horizons, not the NLP, lose the benefit. With metric="belief_trace" (README, "An
# accumulated information term") the NLP's benefit does not fall on any map, nor on the real window;
# DP's on the rough map is 2 points lower at H = 5 than at H = 3 (p = 0.032) and highest at H = 8:
# not a fall with the horizon, but the strict test fails, so it is recorded here
_SHRINKS = pytest.mark.xfail(strict=True, reason="the benefit at a longer horizon is a few points below the shortest's")
_KNOWN = {
    ("route", "neg_logdet", "nlp", "gaussian"),
    ("route", "neg_logdet", "nlp", "field"),
    ("route", "belief_trace", "dp", "rough"),
}
COSTS = (("cost_to_go", "neg_logdet"), ("route", "neg_logdet"), ("route", "belief_trace"))
CASES = [
    pytest.param(name, planner, goal_term, metric,
                 marks=_SHRINKS if (goal_term, metric, planner, name) in _KNOWN else ())
    for goal_term, metric in COSTS
    for planner in ("dp", "nlp")
    for name in ("gaussian", "lab", "field", "rough")
]


@pytest.mark.parametrize(("name", "planner", "goal_term", "metric"), CASES)
def test_long_horizons_arrive_and_keep_the_information_benefit(
    name: str, planner: str, goal_term: str, metric: str
) -> None:
    horizons = HORIZONS[planner]
    tasks = [(name, planner, h, w, s, goal_term, metric) for h in horizons for w in (0.0, W_OBS) for s in SEEDS]
    runs = _runs(tasks)
    n = len(SEEDS)
    benefit = {}
    for i, h in enumerate(horizons):
        base = runs[2 * i * n : (2 * i + 1) * n]
        info = runs[(2 * i + 1) * n : (2 * i + 2) * n]
        reached = np.mean([r.reached for r in info])
        assert reached >= 0.95, f"{name} {planner} H={h}: goal reached in {reached:.0%} of runs at W_obs = {W_OBS}"
        T = min(r.steps for r in base + info)
        t0 = np.array([r.summary(window=T)["mean_cov_trace"] for r in base])
        t1 = np.array([r.summary(window=T)["mean_cov_trace"] for r in info])
        benefit[h] = 1.0 - t1 / t0
    first = benefit[horizons[0]]
    for h in horizons[1:]:
        p = float(stats.ttest_rel(benefit[h], first, alternative="less").pvalue)
        assert p >= 0.05, (
            f"{name} {planner} {goal_term} {metric}: the benefit shrinks from {first.mean():+.1%} (H={horizons[0]}) "
            f"to {benefit[h].mean():+.1%} (H={h}), one-sided p = {p:.3g}"
        )
