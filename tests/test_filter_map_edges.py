"""Map edges and map uncertainty in the filters: the field prior in masked cells, sigma^2 + sigma_map^2, replay."""

from __future__ import annotations

import math

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError, OutsideMapError
from magopt.estimation.filtering import FilterEvent
from magopt.estimation.grid_filter import GridFilter
from magopt.estimation.likelihood import FieldPrior
from magopt.estimation.particle_filter import ParticleFilter
from magopt.estimation.resample import normalize_log_weights
from magopt.sim.replay import NavLog, corridor_world, replay, synthetic_log


def _strip_map(std: np.ndarray | None = None) -> mo.MagneticMap:
    """A wavy 6 m x 4 m map with a masked strip x in (2.25, 3.0) m (an unsurveyed band)."""
    x = np.linspace(0.0, 6.0, 25)
    y = np.linspace(0.0, 4.0, 17)
    X, Y = np.meshgrid(x, y)
    valid = np.ones((17, 25), dtype=bool)
    valid[:, 10:13] = False
    v = 300.0 * np.sin(1.3 * X) * np.cos(0.9 * Y) + 40.0 * X
    return mo.MagneticMap.from_grid(x, y, v, mask=valid, std=std)


def test_field_prior_is_the_moments_of_the_valid_nodes() -> None:
    m = _strip_map()
    fp = FieldPrior.of(m)
    v = m.values[m.valid]
    assert fp.mean == pytest.approx(float(v.mean())) and fp.var == pytest.approx(float(v.var()))
    s2 = fp.var + 50.0**2
    want = -0.5 * (123.0 - fp.mean) ** 2 / s2 - 0.5 * math.log(2 * math.pi * s2)
    assert fp.log_likelihood(123.0, 50.0) == pytest.approx(want)
    assert fp.log_likelihood(1e300, 50.0) == -math.inf
    x = np.linspace(0.0, 2.0, 5)
    hm = mo.MagneticMap.from_grid(x, x, np.zeros((5, 5)), heading_cos=np.full((5, 5), 3.0),
                                  heading_sin=np.full((5, 5), 4.0))  # fmt: skip
    assert FieldPrior.of(hm, use_heading=True).var == pytest.approx(12.5)  # (3^2 + 4^2) / 2 over headings
    assert FieldPrior.of(hm).var == 0.0


def test_particles_in_masked_cells_are_weighed_by_the_field_prior() -> None:
    m = _strip_map()
    veh = mo.Unicycle(speed=0.1, sigma_xy=0.8, sigma_theta=0.1)
    pf = ParticleFilter(m, veh, n=4000, sigma=50.0, rng=2, resample_threshold=0.0)
    assert pf.off_map == "prior"
    pf.initialize_uniform()
    pf.predict(0.0)
    p = pf.particles
    (x0, x1), (y0, y1) = m.bounds
    in_bounds = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
    valid = m.contains(p[:, :2])
    masked = in_bounds & ~valid
    assert masked.sum() > 100 and (~in_bounds).sum() > 100
    np.testing.assert_array_equal(np.isfinite(pf.log_weights), in_bounds)  # masked cells survive the predict
    prior = pf.log_weights
    pf.update(120.0)
    ll = np.full(p.shape[0], -np.inf)
    ll[valid] = -0.5 * ((120.0 - m.value(p[valid, :2])) / 50.0) ** 2 - math.log(50.0 * math.sqrt(2 * math.pi))
    ll[masked] = pf.field_prior.log_likelihood(120.0, 50.0)
    np.testing.assert_allclose(pf.log_weights, normalize_log_weights(prior + ll), atol=1e-9)
    assert pf.events.off_map == 1 and pf.last_event is FilterEvent.OFF_MAP
    pf.predict(0.0)
    assert pf.last_event is FilterEvent.NONE


def test_particles_beyond_the_grid_stay_impossible() -> None:
    m = _strip_map()
    pf = ParticleFilter(m, mo.Unicycle(speed=0.05), n=500, sigma=50.0, rng=4)
    pf.initialize([5.8, 2.0, 0.0], cov=np.diag([0.3**2, 0.01**2, 0.0]))
    pf.predict(0.0, speed=0.3)  # part of the cloud crosses x = 6
    out = pf.particles[:, 0] > 6.0
    assert out.sum() > 50 and not np.any(np.isfinite(pf.log_weights[out]))
    pf.predict(0.0, speed=3.0)  # all of it leaves the grid
    assert pf.last_event is FilterEvent.RECOVERED and pf.events.degenerate == 1
    assert np.all(m.contains(pf.particles[:, :2]))


def test_impossible_policy_and_starting_in_a_masked_cell() -> None:
    m = _strip_map()
    veh = mo.Unicycle(speed=0.1, sigma_xy=0.8, sigma_theta=0.1)
    pf = ParticleFilter(m, veh, n=2000, sigma=50.0, rng=2, off_map="impossible")
    pf.initialize_uniform()
    pf.predict(0.0)
    pf.update(120.0)
    assert pf.events.off_map == 0
    assert np.all(m.contains(pf.particles[np.isfinite(pf.log_weights), :2]))
    with pytest.raises(OutsideMapError, match="masked"):
        pf.initialize([2.6, 2.0, 0.0])
    for f in (ParticleFilter(m, veh, n=500, sigma=50.0, rng=1), GridFilter(m, veh, sigma=50.0)):
        f.initialize([2.6, 2.0, 0.0], cov=np.diag([0.2**2, 0.2**2, 0.0]))  # an unsurveyed start is allowed
        assert abs(f.belief.mean[0] - 2.6) < 0.1
    with pytest.raises(InvalidInputError, match="off_map"):
        ParticleFilter(m, veh, off_map="floor")
    with pytest.raises(InvalidInputError, match="off_map"):
        GridFilter(m, veh, off_map=None)  # type: ignore[arg-type]


def test_map_std_adds_the_map_error_to_the_variance() -> None:
    x = np.linspace(0.0, 6.0, 25)
    y = np.linspace(0.0, 4.0, 17)
    X, _ = np.meshgrid(x, y)
    std = 10.0 + 20.0 * X  # nT, growing eastward
    m = _strip_map(std=np.where(_strip_map().valid, std, np.nan))
    veh = mo.Unicycle()
    pf = ParticleFilter(m, veh, n=3000, sigma=30.0, rng=4, resample_threshold=0.0, map_std=True)
    assert pf.uses_map_std
    pf.initialize_uniform()
    p = pf.particles
    pf.update(42.0)
    var = 30.0**2 + m.value_std(p[:, :2]) ** 2
    ll = -0.5 * (42.0 - m.value(p[:, :2])) ** 2 / var - 0.5 * np.log(2 * np.pi * var)
    np.testing.assert_allclose(pf.log_weights, normalize_log_weights(ll), atol=1e-9)
    # the grid filter's cells: the same variance on top of the in-cell term
    gf = GridFilter(m, veh, sigma=30.0, map_std=True, cell_likelihood=False, off_map="impossible")
    gf.initialize([4.5, 2.0, 0.0], cov=np.diag([0.5**2, 0.5**2, 0.0]))
    b = gf.belief
    k, j, i = np.nonzero(b.prob > 0)
    xy = np.column_stack([b.x[i], b.y[j]])
    gf.update(42.0)
    var = 30.0**2 + m.value_std(xy) ** 2
    w = b.prob[k, j, i] * np.exp(-0.5 * (42.0 - m.value(xy)) ** 2 / var) / np.sqrt(var)
    np.testing.assert_allclose(gf.belief.prob[k, j, i], w / w.sum(), rtol=1e-6, atol=1e-10)  # mass_floor 1e-12


def test_a_zero_std_grid_changes_nothing_and_a_missing_one_is_an_error() -> None:
    base = _strip_map()
    zero = _strip_map(std=np.zeros((17, 25)))
    veh = mo.Unicycle()
    a = ParticleFilter(base, veh, n=500, sigma=30.0, rng=7)
    b = ParticleFilter(zero, veh, n=500, sigma=30.0, rng=7, map_std=True)
    for f in (a, b):
        f.initialize([1.0, 2.0, 0.3])
        for k in range(5):
            f.predict(0.1)
            f.update(100.0 + 10.0 * k)
    np.testing.assert_allclose(a.log_weights, b.log_weights, atol=1e-9)
    np.testing.assert_allclose(a.particles, b.particles)
    for make in (lambda: ParticleFilter(base, veh, map_std=True), lambda: GridFilter(base, veh, map_std=True)):
        with pytest.raises(InvalidInputError, match="has_std"):
            make()


def test_a_grid_filter_keeps_and_counts_mass_in_masked_cells() -> None:
    m = _strip_map()
    veh = mo.Unicycle(speed=0.05, sigma_xy=0.05)
    for mode, expect in (("prior", True), ("impossible", False)):
        gf = GridFilter(m, veh, sigma=50.0, off_map=mode)
        gf.initialize([2.0, 2.0, 0.0], cov=np.diag([0.4**2, 0.4**2, 0.0]))
        gf.predict(0.0)
        gf.update(float(m.value(np.array([[2.05, 2.0]]))[0]))
        b = gf.belief
        k, j, i = np.nonzero(b.prob > 0)
        xy = np.column_stack([b.x[i] + b.offsets[k, 0], b.y[j] + b.offsets[k, 1]])
        assert bool(np.any(~m.contains(xy))) is expect
        assert (gf.events.off_map == 1) is expect


@pytest.mark.parametrize("mode", ["prior", "impossible"])
def test_a_run_across_unsurveyed_corridor_stretches(mode: str) -> None:
    """On a corridor floor whose run crosses masked stretches, the field prior keeps the filter on track."""
    w = corridor_world(size=(8.0, 6.0), gaps=2, rng=3)
    log = synthetic_log(w.truth, w.route, step=0.05, sigma=250.0, rng=1)
    assert (~w.map.contains(log.truth[:, :2])).sum() > 20  # type: ignore[index]
    pf = ParticleFilter(w.map, log.vehicle(), n=500, sigma=250.0, rng=6, off_map=mode)
    r = replay(pf, log, cov=np.diag([0.1**2, 0.1**2, 0.05**2]))
    if mode == "prior":
        assert r.events.degenerate == 0 and r.events.off_map > 20
        assert r.rmse < 0.3  # 0.08 m; 0.07-0.7 m over five seeds
    else:  # every particle near the truth dies in a masked stretch, again and again
        assert r.events.degenerate >= 5 and r.rmse > 1.0  # 3 m over five seeds


def test_synthetic_log_and_replay_shapes_and_checks() -> None:
    w = corridor_world(size=(8.0, 6.0), gaps=1, rng=0)
    log = synthetic_log(w.truth, w.route, step=0.05, sigma=10.0, odometry_noise=0.0, gap_fraction=0.1, rng=2)
    assert log.truth is not None and log.truth.shape == (log.steps + 1, 3)
    assert 0.05 < np.isnan(log.z).mean() < 0.5
    # noise-free odometry replays the track exactly through the unicycle
    veh = mo.Unicycle(speed=1.0, dt=log.dt)
    pose = log.truth[0].copy()
    for k in range(log.steps):
        pose = veh.step(pose[None], float(log.omega[k]), speed=float(log.speed[k]))[0]
    np.testing.assert_allclose(pose[:2], log.truth[-1, :2], atol=1e-6)
    with pytest.raises(InvalidInputError, match="waypoints"):
        synthetic_log(w.truth, [[0.0, 0.0]])
    with pytest.raises(InvalidInputError, match="speed"):
        NavLog(np.array([-1.0]), np.zeros(1), np.zeros(1), 1.0, np.zeros(3))
    with pytest.raises(InvalidInputError, match="NavLog"):
        replay(ParticleFilter(w.map, veh, n=10), "log")  # type: ignore[arg-type]
