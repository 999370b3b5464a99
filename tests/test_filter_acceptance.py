"""Acceptance (slow): the particle filter on a map BUILT from a synthetic robot survey vs on the true field.

Issue 12, item 5 (filter part): on a corridor floor surveyed along four lanes (readings every 5 cm,
heavy-tailed noise, spikes, gaps), the map from :func:`magopt.maps.survey.build_map`
(``smoothing="cv"``; the default weight flattens this floor's sharp features) localises
held-out runs (odometry with 5 % noise) with an RMSE within 1.2x that of the same filter on the
true field (given the built map's mask, so only the field values differ). Also items 3-4:
the map's standard error in the likelihood does not hurt, and on the masked corridor floor the
field prior keeps the filter from collapsing where ``off_map="impossible"`` does.
``benchmarks/filter_accuracy.py`` prints the full tables.
"""

from __future__ import annotations

import numpy as np
import pytest

import magopt as mo
from magopt.maps import survey
from magopt.sim.replay import corridor_survey, corridor_world, replay, synthetic_log

pytestmark = pytest.mark.slow

COV = np.diag([0.1**2, 0.1**2, 0.05**2])
RUNS = 6


def _mean_rmse(m: mo.MagneticMap, logs: list, sigma: float, **kw: object) -> tuple[float, int]:
    out, degenerate = [], 0
    for k, log in enumerate(logs):
        r = replay(mo.ParticleFilter(m, log.vehicle(), n=1000, sigma=sigma, rng=100 + k, **kw), log, cov=COV)
        out.append(r.rmse)
        degenerate += r.events.degenerate
    return float(np.mean(out)), degenerate


def test_pf_on_a_built_map_is_within_1_2x_of_the_true_map() -> None:
    world = corridor_world(sharp_width=(0.3, 0.6), rng=0)
    s = corridor_survey(world, offsets=(-0.45, -0.15, 0.15, 0.45), rng=1)
    fit = survey.build_map(s, cell=0.1, extent=world.truth.bounds, smoothing="cv")
    m = fit.map
    assert m.has_std
    truth = mo.MagneticMap.from_grid(m.x, m.y, world.truth.values, mask=m.valid)
    logs = [synthetic_log(world.truth, world.lane(0.0), sigma=100.0, rng=50 + k) for k in range(RUNS)]
    ref, _ = _mean_rmse(truth, logs, 100.0)
    built, deg = _mean_rmse(m, logs, 100.0, map_std=True)
    plain, _ = _mean_rmse(m, logs, 100.0)
    assert ref < 0.15  # the reference itself localises
    assert built <= 1.2 * ref, (built, ref, plain)
    assert deg == 0
    assert built <= 1.05 * plain  # the map's standard error does not hurt


def test_field_prior_survives_masked_corridor_stretches() -> None:
    world = corridor_world(rng=0)
    logs = [synthetic_log(world.truth, world.route, sigma=250.0, rng=k) for k in range(RUNS)]
    prior, deg_prior = _mean_rmse(world.map, logs, 250.0)
    impossible, deg_imp = _mean_rmse(world.map, logs, 250.0, off_map="impossible")
    assert impossible > 1.0 and deg_imp >= 10 * RUNS  # before: lost on every run
    assert prior < 0.25 * impossible and deg_prior <= RUNS
