"""Acceptance of the EER planner on the lab map (slow: about 10 minutes on 2 cores).

Over 50 paired seeds (the same truth and sensor noise for both planners) the EER
planner with the paper's weights (W_obs = 1.5, W_goal = 1, depth 1) must end with a larger
total entropy reduction ``H(start) - H(end)`` than the same planner with W_obs = 0 (paired
t-test, two-sided p < 0.05, positive mean difference) and reach the goal in >= 95 % of
runs. The depth-3 planner runs on the same seeds; its comparison with depth 1 is printed
(``pytest -m slow -s``) and recorded, not asserted. The same experiment, with figures, is
``examples/paper/lab_eer.py``.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import magopt as mo
from magopt.estimation.particle_filter import ParticleFilter
from magopt.experiments.stats import paired_test
from magopt.guidance.planners.eer import EERPlanner
from magopt.sim.closed_loop import simulate

SEEDS = range(50)


def _run(task: tuple[float, int, int]) -> tuple[float, bool, int]:
    w_obs, depth, seed = task
    prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), w_goal=1.0, w_obs=w_obs)
    pf = ParticleFilter(prob.map, prob.vehicle, n=1000, sigma=100.0)
    run = simulate(prob, EERPlanner(prob, depth=depth), pf, start=(-2.0, 0.5, 0.0), steps=400, rng=seed)
    s = run.summary()
    return float(s["entropy_reduction"]), bool(s["reached"]), int(s["steps"])


def _runs(w_obs: float, depth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with ProcessPoolExecutor(2) as ex:
        out = list(ex.map(_run, [(w_obs, depth, s) for s in SEEDS], chunksize=5))
    er, reached, steps = (np.array(v) for v in zip(*out, strict=True))
    return er, reached, steps


@pytest.mark.slow
def test_eer_gains_entropy_reduction_over_goal_seeking_on_lab(record_property):
    e0, reach0, steps0 = _runs(0.0, 1)
    e1, reach1, steps1 = _runs(1.5, 1)
    t = paired_test(e1, e0)
    print(
        f"\nlab, {t.n} paired seeds: entropy reduction W_obs=0 {e0.mean():+.3f}, EER {e1.mean():+.3f} nats; "
        f"difference {t.mean_difference:+.3f} [{t.low:+.3f}, {t.high:+.3f}], paired t p={t.t_pvalue:.2g}, "
        f"Wilcoxon p={t.wilcoxon_pvalue:.2g}; reached {reach0.mean():.0%} / {reach1.mean():.0%}; "
        f"steps {steps0.mean():.1f} / {steps1.mean():.1f}"
    )
    record_property("eer_minus_w0_nats", t.mean_difference)
    record_property("eer_p_ttest", t.t_pvalue)
    assert t.mean_difference > 0
    assert t.t_pvalue < 0.05
    assert reach1.mean() >= 0.95

    e3, reach3, steps3 = _runs(1.5, 3)
    t3 = paired_test(e3, e1)
    t30 = paired_test(e3, e0)
    print(
        f"depth 3 vs depth 1 (same seeds): {e3.mean():+.3f} vs {e1.mean():+.3f} nats, difference "
        f"{t3.mean_difference:+.3f} [{t3.low:+.3f}, {t3.high:+.3f}], paired t p={t3.t_pvalue:.2g}; "
        f"depth 3 vs W_obs=0: {t30.mean_difference:+.3f}, p={t30.t_pvalue:.2g}; reached {reach3.mean():.0%}; "
        f"steps {steps3.mean():.1f}"
    )
    record_property("depth3_minus_depth1_nats", t3.mean_difference)
    record_property("depth3_p_ttest", t3.t_pvalue)
    assert np.all(np.isfinite(e3))
