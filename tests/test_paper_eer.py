"""Acceptance of the EER planner: information pays on every built-in map and on a rough synthetic map (slow).

Over 20 paired seeds (the same truth and sensor noise for both settings) the EER planner at
the paper's weights (W_obs = 1.5, W_goal = 1) must reduce the belief's entropy more than the
same planner at W_obs = 0: the entropy reduction ``H(0) - H(t)`` averaged over the common
window (the first steps every run of the pair has, as the covariance-trace comparisons of
DP use), paired t-test p < 0.05 with a positive mean difference, and the goal reached in
>= 95 % of the W_obs = 1.5 runs. Every map runs the same settings: the Scenario defaults
(speed one fifth of a cell per step, P0 0.4 cells, 1000 particles) and a 15-step look-ahead
(three cells of travel on any map; ``problem.horizon`` is the EER planner's look-ahead). The
end-of-run reduction ``H(0) - H(end)`` and the mean trace are printed (``pytest -m slow -s``)
and recorded, not asserted: the end-of-run value is one sample of the belief near the goal.

The rough map has the traits of real grids at robot scale: forty sources of widths from one
to six cells and amplitudes of hundreds of nT (features sharper than the lab's, broader
than one cell) and a masked no-data corner. The same experiment on a real aeromagnetic grid
window is reported in the README (the grid is not shipped).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import magopt as mo
from magopt.experiments.stats import paired_test
from magopt.guidance.planners.eer import EERPlanner

RUNS = 20
HORIZON = 15


def rough_map(seed: int = 7) -> mo.MagneticMap:
    """A 10 m x 7 m map on 0.25 m cells: 40 sources of 1-6 cells width, a masked no-data corner."""
    rng = np.random.default_rng(seed)
    cell, nx, ny = 0.25, 41, 29
    x = np.arange(nx) * cell - (nx - 1) * cell / 2
    y = np.arange(ny) * cell - (ny - 1) * cell / 2
    X, Y = np.meshgrid(x, y)
    v = np.zeros_like(X)
    for _ in range(40):
        cx, cy = rng.uniform(x[0], x[-1]), rng.uniform(y[0], y[-1])
        w = rng.choice([0.25, 0.4, 0.8, 1.5])
        v += rng.normal(0.0, 600.0) * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2.0 * w * w))
    v[(X > x[-1] - 1.5) & (Y < y[0] + 1.2)] = np.nan
    return mo.MagneticMap.from_grid(x, y, v, fill="mask")


def _run(task: tuple[str, float, int]) -> tuple[np.ndarray, np.ndarray, bool, float]:
    name, w_obs, seed = task
    source = rough_map() if name == "rough" else name
    sc = mo.Scenario.from_map(source, w_obs=w_obs, horizon=HORIZON)
    run = sc.run(EERPlanner(sc.problem()), rng=seed)
    return run.entropy, run.cov_trace, bool(run.reached), float(run.summary()["entropy_reduction"])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["lab", "gaussian", "rough", "field"])
def test_eer_information_pays_over_goal_seeking(name, record_property):
    with ProcessPoolExecutor(2) as ex:
        out = {w: list(ex.map(_run, [(name, w, s) for s in range(RUNS)], chunksize=2)) for w in (0.0, 1.5)}
    t_common = min(e.size for w in out for e, _, _, _ in out[w])
    window = {w: np.array([e[0] - np.mean(e[:t_common]) for e, _, _, _ in out[w]]) for w in out}
    end = {w: np.array([r for _, _, _, r in out[w]]) for w in out}
    trace = {w: np.array([np.mean(c[:t_common]) for _, c, _, _ in out[w]]) for w in out}
    reached = {w: np.mean([r for _, _, r, _ in out[w]]) for w in out}
    t = paired_test(window[1.5], window[0.0])
    te = paired_test(end[1.5], end[0.0])
    tt = paired_test(trace[1.5], trace[0.0])
    print(
        f"\n{name}, {t.n} paired seeds, H = {HORIZON}, common window {t_common - 1} steps: mean entropy reduction "
        f"{window[0.0].mean():+.3f} -> {window[1.5].mean():+.3f} nats, difference {t.mean_difference:+.3f} "
        f"[{t.low:+.3f}, {t.high:+.3f}], p = {t.t_pvalue:.2g}; end of run {te.mean_difference:+.3f} "
        f"(p = {te.t_pvalue:.2g}); mean trace {trace[0.0].mean():.4f} -> {trace[1.5].mean():.4f} m^2 "
        f"(p = {tt.t_pvalue:.2g}); reached {reached[0.0]:.0%} / {reached[1.5]:.0%}"
    )
    record_property("window_reduction_difference_nats", t.mean_difference)
    record_property("window_reduction_p", t.t_pvalue)
    record_property("end_reduction_difference_nats", te.mean_difference)
    assert t.mean_difference > 0
    assert t.t_pvalue < 0.05
    assert reached[1.5] >= 0.95
