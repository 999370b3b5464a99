"""Tests of the particle filter: against a Kalman filter, resampling, recovery, inputs."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import magopt as mo
from magopt.errors import InvalidInputError, MagoptError, OutsideMapError
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.filtering import PAPER_P0, FilterEvent, FilterEvents
from magopt.estimation.particle_filter import ParticleFilter
from magopt.estimation.resample import effective_sample_size, normalize_log_weights, systematic_resample
from magopt.estimation.vehicle import wrap_angle


# ------------------------------------------------------------------------------------------ fixtures
def _wavy_map(heading: bool = False, mask: np.ndarray | None = None) -> mo.MagneticMap:
    x = np.linspace(0.0, 6.0, 25)
    y = np.linspace(0.0, 4.0, 17)
    X, Y = np.meshgrid(x, y)
    v = 300.0 * np.sin(1.3 * X) * np.cos(0.9 * Y) + 40.0 * X
    kw = {}
    if heading:
        kw = {"heading_cos": 30.0 + 5.0 * X, "heading_sin": -20.0 + 3.0 * Y}
    return mo.MagneticMap.from_grid(x, y, v, mask=mask, **kw)


@pytest.fixture(scope="module")
def wavy() -> mo.MagneticMap:
    return _wavy_map()


@pytest.fixture(scope="module")
def wavy_heading() -> mo.MagneticMap:
    return _wavy_map(heading=True)


def _estimates(m: mo.MagneticMap, seed: int, steps: int = 8) -> np.ndarray:
    pf = ParticleFilter(m, mo.Unicycle(speed=0.1), n=300, sigma=20.0, rng=seed)
    pf.initialize([2.0, 2.0, 0.3])
    out = []
    for k in range(steps):
        pf.predict(0.05 * (-1) ** k)
        pf.update(100.0 + 10.0 * k)
        out.append(pf.belief.mean)
    return np.array(out)


# ---------------------------------------------------------------------------- Kalman cross-check
def test_linear_gaussian_matches_kalman_filter() -> None:
    """Linear field, Gaussian noise, known heading: the PF posterior is the KF posterior.

    The state is the position (heading fixed at 0: sigma_theta = 0 and a zero heading
    variance in the prior), motion x += V dt, process noise Q = sigma_xy^2 I, reading
    z = a x + b y + N(0, sigma^2): the KF is exact. The PF mean and covariance agree
    within Monte-Carlo error. With N particles the i.i.d. standard errors are
    sqrt(P_ii / N) for a mean and sqrt((P_ii P_jj + P_ij^2) / N) for a covariance entry;
    weighting and resampling lower the effective sample size (over 40 seeds the observed
    errors were 1.3-1.8 of those SEs, max 5.5), so the tolerance is 4 SE at N_eff = N / 4,
    i.e. 8 i.i.d. SEs (about 0.6 % of the posterior standard deviation for the mean).
    """
    a, b = 40.0, -25.0  # nT/m
    x = np.arange(-4.0, 8.01, 0.5)
    y = np.arange(-4.0, 4.01, 0.5)
    X, Y = np.meshgrid(x, y)
    m = mo.MagneticMap.from_grid(x, y, a * X + b * Y, smoothing=0.0)
    probe = np.array([[0.3, -1.2], [5.1, 2.7]])
    np.testing.assert_allclose(m.value(probe), a * probe[:, 0] + b * probe[:, 1], atol=1e-9)

    speed, sxy, sigma, steps, n = 0.5, 0.05, 5.0, 6, 20000
    veh = mo.Unicycle(speed=speed, dt=1.0, sigma_xy=sxy, sigma_theta=0.0)
    g = np.random.default_rng(123)
    truth = g.normal(0.0, 0.1, 2)
    zs = []
    for _ in range(steps):
        truth = truth + np.array([speed, 0.0]) + g.normal(0.0, sxy, 2)
        zs.append(float(a * truth[0] + b * truth[1] + g.normal(0.0, sigma)))

    hvec = np.array([a, b])
    mu = np.zeros(2)
    P = 0.1**2 * np.eye(2)
    for z in zs:
        mu = mu + np.array([speed, 0.0])
        P = P + sxy**2 * np.eye(2)
        s = hvec @ P @ hvec + sigma**2
        gain = P @ hvec / s
        mu = mu + gain * (z - hvec @ mu)
        P = P - np.outer(gain, hvec @ P)

    pf = ParticleFilter(m, veh, n=n, sigma=sigma, rng=7)
    pf.initialize([0.0, 0.0, 0.0], cov=np.diag([0.1**2, 0.1**2, 0.0]))
    for z in zs:
        pf.predict(0.0)
        pf.update(z)
    bel = pf.belief
    n_eff = n / 4
    se_mean = np.sqrt(np.diag(P) / n_eff)
    np.testing.assert_array_less(np.abs(bel.mean[:2] - mu), 4.0 * se_mean)
    assert bel.mean[2] == 0.0 and np.all(pf.particles[:, 2] == 0.0)
    d = np.diag(P)
    se_cov = np.sqrt((np.outer(d, d) + P**2) / n_eff)
    np.testing.assert_array_less(np.abs(bel.cov[:2, :2] - P), 4.0 * se_cov)
    # the posterior really is informative: it differs from the prior by much more than the tolerance
    prior = 0.1**2 * np.eye(2) + steps * sxy**2 * np.eye(2)
    assert np.abs(prior - P).max() > 5 * (4.0 * se_cov).max()


# ---------------------------------------------------------------------------- log-weight invariance
def test_constant_log_weight_shift_changes_nothing(wavy: mo.MagneticMap) -> None:
    ll = np.random.default_rng(3).normal(0.0, 2.0, 400)
    for threshold in (0.0, 1.0):  # never resample / always resample
        pfs = []
        for shift in (0.0, 1234.5):
            pf = ParticleFilter(wavy, mo.Unicycle(), n=400, sigma=50.0, rng=11, resample_threshold=threshold)
            pf.initialize([3.0, 2.0, 0.0], cov=np.diag([0.3, 0.3, 0.1]))
            pf.reweight(ll + shift)
            pfs.append(pf)
        a, b = pfs
        np.testing.assert_array_equal(a.particles, b.particles)  # same resampling indices
        np.testing.assert_allclose(a.log_weights, b.log_weights, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.belief.mean, b.belief.mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.belief.cov, b.belief.cov, rtol=0, atol=1e-12)
    assert a.events.resampled == 1  # threshold 1.0 did resample


def test_pure_functions_are_shift_invariant() -> None:
    lw = np.random.default_rng(0).normal(0.0, 3.0, 200)
    lw[::17] = -np.inf
    np.testing.assert_allclose(normalize_log_weights(lw + 500.0), normalize_log_weights(lw), atol=1e-12)
    assert math.isclose(effective_sample_size(lw + 500.0), effective_sample_size(lw), rel_tol=1e-12)
    w = np.exp(normalize_log_weights(lw))
    np.testing.assert_array_equal(systematic_resample(w * 37.0, rng=5), systematic_resample(w, rng=5))
    assert float(np.exp(normalize_log_weights(lw)).sum()) == pytest.approx(1.0, abs=1e-12)


def test_effective_sample_size_known_values() -> None:
    assert effective_sample_size(np.zeros(10)) == pytest.approx(10.0)
    assert effective_sample_size([0.0, -np.inf, -np.inf]) == pytest.approx(1.0)
    # weights 3/4, 1/4: ESS = 1 / (9/16 + 1/16) = 1.6
    assert effective_sample_size(np.log([3.0, 1.0])) == pytest.approx(1.6)
    assert effective_sample_size([-np.inf, -np.inf]) == 0.0
    with pytest.raises(InvalidInputError, match="NaN"):
        effective_sample_size([0.0, np.nan])
    with pytest.raises(InvalidInputError, match="-inf"):
        normalize_log_weights([-np.inf, -np.inf])


# ---------------------------------------------------------------------------- systematic resampling
@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(min_value=0.0, max_value=1.0, allow_nan=False), min_size=1, max_size=60).filter(
        lambda w: sum(w) > 1e-6
    ),
    st.integers(min_value=0, max_value=2**32 - 1),
)
def test_systematic_resampling_copies_floor_or_ceil(weights: list[float], seed: int) -> None:
    w = np.asarray(weights)
    n = w.size
    idx = systematic_resample(w, rng=seed)
    assert idx.shape == (n,) and idx.dtype == np.int64
    assert np.all(np.diff(idx) >= 0)
    counts = np.bincount(idx, minlength=n)
    expect = n * w / w.sum()
    slack = 1e-9  # round-off when n w_i is (nearly) an integer
    assert np.all(counts >= np.floor(expect - slack))
    assert np.all(counts <= np.ceil(expect + slack))
    assert np.all(counts[w == 0] == 0)


def test_systematic_resample_rejects_bad_weights() -> None:
    with pytest.raises(InvalidInputError, match="sum to zero"):
        systematic_resample([0.0, 0.0], rng=0)
    with pytest.raises(InvalidInputError, match=">= 0"):
        systematic_resample([0.5, -0.1], rng=0)
    with pytest.raises(InvalidInputError, match="1-D"):
        systematic_resample(np.ones((2, 2)), rng=0)


# ---------------------------------------------------------------------------- model consistency
def test_predict_is_the_unicycle_step_with_its_noise(wavy: mo.MagneticMap) -> None:
    veh = mo.Unicycle(speed=0.2, dt=0.5, sigma_xy=0.03, sigma_theta=0.02)
    g = np.random.default_rng(42)
    pf = ParticleFilter(wavy, veh, n=500, sigma=50.0, rng=g)
    pf.initialize([3.0, 2.0, 3.1], cov=np.diag([0.2, 0.2, 0.05]))
    before = pf.particles
    twin = copy.deepcopy(g)
    pf.predict(0.4, speed=0.3)
    expect = veh.step(before, 0.4, speed=0.3, rng=twin)
    expect[:, 2] = wrap_angle(expect[:, 2])
    np.testing.assert_allclose(pf.particles, expect, rtol=0, atol=1e-12)
    assert np.all(pf.particles[:, 2] >= -np.pi) and np.all(pf.particles[:, 2] < np.pi)


@pytest.mark.parametrize("heading", [None, 0.7])
@pytest.mark.parametrize("use_heading", [True, False])
def test_update_weights_are_the_gaussian_map_likelihood(
    wavy_heading: mo.MagneticMap, heading: float | None, use_heading: bool
) -> None:
    m = wavy_heading
    pf = ParticleFilter(m, mo.Unicycle(), n=600, sigma=40.0, rng=1, resample_threshold=0.0, use_heading=use_heading)
    pf.initialize([3.0, 2.0, 1.0], cov=np.diag([0.5, 0.5, 1.0]))
    p = pf.particles
    pf.update(150.0, heading=heading)
    th = None if not use_heading else (p[:, 2] if heading is None else heading)
    h = m.value(p[:, :2], heading=th)
    expect = normalize_log_weights(-0.5 * ((150.0 - h) / 40.0) ** 2)
    np.testing.assert_allclose(pf.log_weights, expect, rtol=0, atol=1e-9)
    assert pf.uses_heading is use_heading
    np.testing.assert_array_equal(pf.particles, p)  # no resampling at threshold 0


def test_update_on_a_rectilinear_smoothed_map_with_distinct_heading_knots() -> None:
    # non-uniform axes (cell lookup) and a smoothing spline whose three surfaces have different knots
    x = np.cumsum(np.r_[0.0, np.linspace(0.1, 0.5, 20)])
    y = np.cumsum(np.r_[0.0, np.linspace(0.4, 0.1, 15)])
    X, Y = np.meshgrid(x, y)
    g = np.random.default_rng(0)
    v = 300.0 * np.sin(1.3 * X) * np.cos(0.9 * Y) + g.normal(0.0, 5.0, X.shape)
    hc = 30.0 + 20.0 * np.cos(2.0 * X) + g.normal(0.0, 5.0, X.shape)
    hs = -20.0 + 10.0 * Y**2 + g.normal(0.0, 5.0, X.shape)
    m = mo.MagneticMap.from_grid(x, y, v, smoothing=5.0, heading_cos=hc, heading_sin=hs)
    tables = (m.table, *m.heading_tables)
    assert len({t.bx.size for t in tables}) > 1  # the knots really differ
    pf = ParticleFilter(m, mo.Unicycle(), n=3000, sigma=30.0, rng=4, resample_threshold=0.0)
    pf.initialize_uniform()
    p = pf.particles
    pf.update(42.0)
    h = m.value(p[:, :2], heading=p[:, 2])
    np.testing.assert_allclose(pf.log_weights, normalize_log_weights(-0.5 * ((42.0 - h) / 30.0) ** 2), atol=1e-9)


def test_rectilinear_mask_matches_contains() -> None:
    x = np.cumsum(np.r_[0.0, np.linspace(0.1, 0.5, 20)])
    y = np.cumsum(np.r_[0.0, np.linspace(0.4, 0.1, 15)])
    X, Y = np.meshgrid(x, y)
    mask = (X - 3.0) ** 2 + (Y - 2.0) ** 2 > 0.8**2  # a masked hole in the middle
    m = mo.MagneticMap.from_grid(x, y, 10.0 * X + 5.0 * Y, mask=mask)
    veh = mo.Unicycle(speed=0.1, sigma_xy=0.5, sigma_theta=0.1)
    pf = ParticleFilter(m, veh, n=5000, sigma=50.0, rng=12, off_map="impossible")
    pf.initialize_uniform()
    assert np.all(m.contains(pf.particles[:, :2]))
    pf.predict(0.0)
    inside = m.contains(pf.particles[:, :2])
    assert 0 < inside.sum() < inside.size
    np.testing.assert_array_equal(np.isfinite(pf.log_weights), inside)


def test_particles_outside_the_map_or_in_masked_cells_get_minus_inf() -> None:
    mask = np.ones((17, 25), dtype=bool)
    mask[:, 10:13] = False  # a masked strip x in (2.25, 3.0)
    m = _wavy_map(mask=mask)
    veh = mo.Unicycle(speed=0.1, sigma_xy=0.8, sigma_theta=0.1)
    pf = ParticleFilter(m, veh, n=4000, sigma=50.0, rng=2, off_map="impossible")
    pf.initialize_uniform()
    assert np.all(m.contains(pf.particles[:, :2]))
    pf.predict(0.0)
    inside = m.contains(pf.particles[:, :2])
    assert 0 < inside.sum() < inside.size
    np.testing.assert_array_equal(np.isfinite(pf.log_weights), inside)
    pf.update(120.0)
    assert np.all(m.contains(pf.particles[:, :2])[np.isfinite(pf.log_weights)])
    assert np.isfinite(pf.belief.mean).all()


# ---------------------------------------------------------------------------- degenerate weights
def test_all_particles_leave_the_map_recovers_inside(wavy: mo.MagneticMap) -> None:
    pf = ParticleFilter(wavy, mo.Unicycle(speed=0.05), n=500, sigma=50.0, rng=4)
    pf.initialize([5.9, 2.0, 0.0], cov=np.diag([0.01**2, 0.01**2, 0.0]))
    pf.predict(0.0, speed=0.3)  # everyone crosses x = 6 by ~0.2 m
    assert pf.last_event is FilterEvent.RECOVERED
    ev = pf.events
    assert (ev.degenerate, ev.recovered, ev.uniform_fills) == (1, 1, 0)
    assert np.all(wavy.contains(pf.particles[:, :2]))
    assert np.all(np.isfinite(pf.log_weights))
    mean = pf.belief.mean
    assert np.all(np.isfinite(mean))
    # re-spread around the last (motion-propagated) estimate: near the right edge, wider than before
    assert 5.0 < mean[0] < 6.0 and abs(mean[1] - 2.0) < 0.3
    assert pf.belief.cov_trace > 10 * 2 * 0.01**2
    pf.predict(0.0)  # a new step starts clean
    assert pf.last_event is FilterEvent.NONE


def test_far_jump_out_of_the_map_falls_back_to_uniform(wavy: mo.MagneticMap) -> None:
    pf = ParticleFilter(wavy, mo.Unicycle(), n=500, sigma=50.0, rng=4)
    pf.initialize([3.0, 2.0, 0.0])
    pf.predict(0.0, speed=1000.0)
    ev = pf.events
    assert ev.degenerate == 1 and ev.uniform_fills == 1
    assert np.all(wavy.contains(pf.particles[:, :2]))
    assert np.all(np.isfinite(pf.belief.mean)) and np.isfinite(pf.belief.entropy)


def test_impossible_reading_is_counted_and_dropped(wavy: mo.MagneticMap) -> None:
    pf = ParticleFilter(wavy, mo.Unicycle(), n=500, sigma=50.0, rng=5)
    pf.initialize([3.0, 2.0, 0.0])
    pf.predict(0.0)
    before = pf.belief.mean
    pf.update(1e300)  # finite but its squared residual overflows: log-likelihood -inf for every particle
    ev = pf.events
    assert (ev.degenerate, ev.recovered, ev.dropped_readings) == (1, 1, 1)
    assert pf.last_event is FilterEvent.RECOVERED
    assert np.all(wavy.contains(pf.particles[:, :2]))
    assert np.all(np.isfinite(pf.belief.mean))
    assert np.linalg.norm(pf.belief.mean[:2] - before[:2]) < 0.5


def test_all_nan_or_minus_inf_likelihood_recovers(wavy: mo.MagneticMap) -> None:
    for bad in (-np.inf, np.nan):
        pf = ParticleFilter(wavy, mo.Unicycle(), n=200, sigma=50.0, rng=6)
        pf.initialize([3.0, 2.0, 0.0])
        pf.reweight(np.full(200, bad))
        assert pf.events.degenerate == 1 and pf.events.dropped_readings == 1
        assert np.all(np.isfinite(pf.belief.mean)) and np.all(np.isfinite(pf.log_weights))


def test_resampling_is_reported(wavy: mo.MagneticMap) -> None:
    pf = ParticleFilter(wavy, mo.Unicycle(), n=300, sigma=50.0, rng=8, resample_threshold=1.0)
    pf.initialize([3.0, 2.0, 0.0])
    pf.predict(0.0)
    assert pf.last_event is FilterEvent.NONE
    pf.update(50.0)
    assert pf.last_event is FilterEvent.RESAMPLED
    assert pf.events == FilterEvents(resampled=1)
    np.testing.assert_allclose(pf.log_weights, -math.log(300))


# ---------------------------------------------------------------------------- readings and inputs
@pytest.mark.parametrize("z", [np.nan, np.inf, -np.inf, "100", None])
def test_bad_reading_raises(wavy: mo.MagneticMap, z: object) -> None:
    pf = ParticleFilter(wavy, mo.Unicycle(), n=50, sigma=50.0, rng=0)
    pf.initialize([3.0, 2.0, 0.0])
    with pytest.raises(InvalidInputError, match="z"):
        pf.update(z)  # type: ignore[arg-type]
    assert pf.events == FilterEvents()


def test_same_seed_same_estimates_different_seed_different(wavy: mo.MagneticMap) -> None:
    a = _estimates(wavy, 1)
    np.testing.assert_array_equal(a, _estimates(wavy, 1))
    assert np.abs(a - _estimates(wavy, 2)).max() > 1e-6
    assert np.all(np.isfinite(a))


def test_initialize_uniform_covers_the_map(wavy: mo.MagneticMap) -> None:
    n = 20000
    pf = ParticleFilter(wavy, mo.Unicycle(), n=n, sigma=50.0, rng=3)
    pf.initialize_uniform()
    p = pf.particles
    assert np.all(wavy.contains(p[:, :2]))
    (x0, x1), (y0, y1) = wavy.bounds
    se = np.array([x1 - x0, y1 - y0]) / math.sqrt(12 * n)
    np.testing.assert_array_less(np.abs(p[:, :2].mean(axis=0) - [(x0 + x1) / 2, (y0 + y1) / 2]), 5 * se)
    np.testing.assert_allclose(p[:, :2].var(axis=0), [(x1 - x0) ** 2 / 12, (y1 - y0) ** 2 / 12], rtol=0.05)
    assert abs(np.mean(np.exp(1j * p[:, 2]))) < 5 / math.sqrt(n)  # headings uniform
    # histogram entropy of a uniform belief over area S is log S
    assert pf.belief.entropy == pytest.approx(math.log((x1 - x0) * (y1 - y0)), abs=0.05)


def test_initialize_uniform_respects_the_mask() -> None:
    mask = np.ones((17, 25), dtype=bool)
    mask[:9, :13] = False
    m = _wavy_map(mask=mask)
    pf = ParticleFilter(m, mo.Unicycle(), n=5000, sigma=50.0, rng=3)
    pf.initialize_uniform()
    assert np.all(m.contains(pf.particles[:, :2]))


def test_initialize_gaussian_default_p0_and_truncation(wavy: mo.MagneticMap) -> None:
    pf = ParticleFilter(wavy, mo.Unicycle(), n=20000, sigma=50.0, rng=9)
    pf.initialize([3.0, 2.0, 0.5])
    np.testing.assert_allclose(pf.belief.mean, [3.0, 2.0, 0.5], atol=0.005)
    d = np.diag(PAPER_P0)
    se_cov = np.sqrt((np.outer(d, d) + PAPER_P0**2) / 20000)  # i.i.d. sampling error of each entry
    np.testing.assert_array_less(np.abs(pf.belief.cov - PAPER_P0), 5 * se_cov)
    # near a corner, samples outside are redrawn: all inside, equal weights
    pf.initialize([0.02, 0.02, 0.0], cov=np.diag([0.3, 0.3, 0.1]))
    assert np.all(wavy.contains(pf.particles[:, :2]))
    np.testing.assert_allclose(pf.log_weights, -math.log(20000))
    with pytest.raises(OutsideMapError, match="outside"):
        pf.initialize([7.0, 2.0, 0.0])


def test_belief_is_the_weighted_particle_set(wavy: mo.MagneticMap) -> None:
    pf = ParticleFilter(wavy, mo.Unicycle(), n=300, sigma=50.0, rng=10, resample_threshold=0.0)
    pf.initialize([3.0, 2.0, 0.0], cov=np.diag([0.2, 0.2, 0.1]))
    pf.update(80.0)
    bel = pf.belief
    assert isinstance(bel, ParticleBelief) and bel.cell == max(wavy.spacing)
    w = np.exp(pf.log_weights)
    np.testing.assert_allclose(bel.mean[:2], w @ pf.particles[:, :2])
    assert bel.cov_trace == pytest.approx(np.trace(bel.cov[:2, :2]))
    assert pf.ess == pytest.approx(1.0 / np.sum(w * w))


def test_use_before_initialize_raises(wavy: mo.MagneticMap) -> None:
    pf = ParticleFilter(wavy, mo.Unicycle(), n=10, sigma=50.0)
    assert not pf.initialized
    for call in (lambda: pf.predict(0.0), lambda: pf.update(1.0), lambda: pf.belief):
        with pytest.raises(MagoptError, match="initialize"):
            call()


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"n": 0}, "n must"),
        ({"n": 2.5}, "n must"),
        ({"n": True}, "n must"),
        ({"sigma": 0.0}, "sigma"),
        ({"sigma": -3.0}, "sigma"),
        ({"sigma": float("nan")}, "sigma"),
        ({"resample_threshold": 1.5}, "resample_threshold"),
        ({"recovery_inflation": 0.5}, "recovery_inflation"),
        ({"use_heading": "yes"}, "use_heading"),
        ({"rng": -1}, "rng"),
    ],
)
def test_bad_constructor_inputs(wavy: mo.MagneticMap, kwargs: dict, word: str) -> None:
    args = {"n": 10, "sigma": 50.0} | kwargs
    with pytest.raises(InvalidInputError, match=word) as err:
        ParticleFilter(wavy, mo.Unicycle(), **args)
    bad = next(iter(kwargs.values()))
    assert repr(bad) in str(err.value) or str(bad) in str(err.value)


def test_bad_map_vehicle_pose_cov_and_controls(wavy: mo.MagneticMap) -> None:
    with pytest.raises(InvalidInputError, match="map"):
        ParticleFilter("lab", mo.Unicycle())  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="vehicle"):
        ParticleFilter(wavy, None)  # type: ignore[arg-type]
    pf = ParticleFilter(wavy, mo.Unicycle(), n=10, sigma=50.0, rng=0)
    for pose in ([1.0, 2.0], [[1.0, 2.0, 0.0]], [1.0, np.nan, 0.0]):
        with pytest.raises(InvalidInputError, match="pose"):
            pf.initialize(pose)
    with pytest.raises(InvalidInputError, match=r"\(3, 3\)"):
        pf.initialize([3.0, 2.0, 0.0], cov=np.eye(2))
    with pytest.raises(InvalidInputError, match="semi-definite"):
        pf.initialize([3.0, 2.0, 0.0], cov=np.diag([0.1, -0.1, 0.1]))
    with pytest.raises(InvalidInputError, match="symmetric"):
        pf.initialize([3.0, 2.0, 0.0], cov=[[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    pf.initialize([3.0, 2.0, 0.0])
    with pytest.raises(InvalidInputError, match="omega"):
        pf.predict(np.nan)
    with pytest.raises(InvalidInputError, match="speed"):
        pf.predict(0.0, speed=-1.0)
    with pytest.raises(InvalidInputError, match="heading"):
        pf.update(10.0, heading=np.inf)
    with pytest.raises(InvalidInputError, match=r"shape \(10,\)"):
        pf.reweight(np.zeros(3))


# ------------------------------------------------------------------ the compiled end of an update
@pytest.mark.parametrize("threshold", [0.0, 0.5, 1.0])
def test_resample_step_kernel_is_normalise_resample_and_the_belief_moments(threshold: float) -> None:
    from magopt.estimation.resample import resample_step_kernel

    rng = np.random.default_rng(5)
    n = 400
    p = np.column_stack([rng.normal(1.0, 0.3, n), rng.normal(-2.0, 0.2, n), rng.uniform(-np.pi, np.pi, n)])
    trig = np.ascontiguousarray(np.column_stack([np.cos(p[:, 2]), np.sin(p[:, 2])]))
    lw = rng.normal(0.0, 2.0, n)
    lw[::7] = -np.inf
    u = 0.37
    p_out, t_out, lw_out, w, mom = np.empty((n, 3)), np.empty((n, 2)), np.empty(n), np.empty(n), np.empty(12)
    done = resample_step_kernel(p, trig, lw, u, threshold, p_out, t_out, lw_out, w, mom)
    want_lw = normalize_log_weights(lw)
    due = threshold >= 1.0 or effective_sample_size(lw) < threshold * n
    assert done == int(due)
    if due:
        idx = np.empty(n, dtype=np.int64)
        from magopt.estimation.resample import systematic_kernel

        systematic_kernel(np.exp(want_lw), u, idx)
        np.testing.assert_array_equal(p_out, p[idx])
        np.testing.assert_array_equal(t_out, trig[idx])
        np.testing.assert_array_equal(lw_out, np.full(n, -math.log(n)))
        ref = ParticleBelief(p[idx])
    else:
        np.testing.assert_allclose(lw_out, want_lw, rtol=0, atol=1e-12)
        ref = ParticleBelief(p, lw)
    np.testing.assert_allclose(w, ref.weights, rtol=0, atol=1e-15)
    np.testing.assert_allclose(mom[:3], ref.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mom[3:].reshape(3, 3), ref.cov, rtol=0, atol=1e-12)
    # an offset not drawn yet (-1): nothing is written when resampling is due
    if due:
        assert resample_step_kernel(p, trig, lw, -1.0, threshold, p_out, t_out, lw_out, w, mom) == 2


@pytest.mark.parametrize("threshold", [0.5, 1.0])
def test_filter_belief_moments_are_the_belief_of_its_particles(wavy_heading: mo.MagneticMap, threshold: float) -> None:
    pf = ParticleFilter(wavy_heading, mo.Unicycle(), n=800, sigma=40.0, rng=3, resample_threshold=threshold)
    pf.initialize([3.0, 2.0, 0.5], cov=np.diag([0.3, 0.3, 0.5]))
    for k in range(6):
        pf.predict(0.1)
        pf.update(150.0 + 10.0 * k)
        b = pf.belief
        fresh = ParticleBelief(pf.particles, pf.log_weights, cell=b.cell)
        np.testing.assert_allclose(b.mean, fresh.mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.cov, fresh.cov, rtol=0, atol=1e-12)
        assert b.cov_trace == pytest.approx(fresh.cov_trace, rel=1e-12)
        assert b.entropy == pytest.approx(fresh.entropy, rel=1e-12)
        np.testing.assert_allclose(b.weights, fresh.weights, rtol=0, atol=1e-15)
    # predict without an update between: the kept heading cosines and sines follow the particles
    pf.predict(0.3)
    pf.predict(-0.2)
    th = pf.particles[:, 2]
    np.testing.assert_allclose(pf._trig, np.column_stack([np.cos(th), np.sin(th)]), rtol=0, atol=1e-15)


# ------------------------------------------------------------------ the fused move-and-weigh step
def _fused_vs_separate_map(kind: str) -> mo.MagneticMap:
    if kind == "plain":
        return _wavy_map()
    mask = np.ones((17, 25), dtype=bool)
    mask[:, 10:13] = False  # a masked strip x in (2.25, 3.0)
    x = np.linspace(0.0, 6.0, 25)
    y = np.linspace(0.0, 4.0, 17)
    X, Y = np.meshgrid(x, y)
    std = np.where(mask, 5.0 + 3.0 * X, np.nan)
    return mo.MagneticMap.from_grid(x, y, 300.0 * np.sin(1.3 * X) * np.cos(0.9 * Y) + 40.0 * X, mask=mask, std=std,
                                    heading_cos=30.0 + 5.0 * X, heading_sin=-20.0 + 3.0 * Y)


@pytest.mark.parametrize("kind", ["plain", "masked_heading_std"])
@pytest.mark.parametrize("off_map", ["prior", "impossible"])
@pytest.mark.parametrize("threshold", [0.5, 1.0])
def test_an_update_right_after_a_predict_gives_the_numbers_of_the_two_steps_apart(
    kind: str, off_map: str, threshold: float
) -> None:
    # the update after a predict moves and weighs in one compiled loop; reading the filter between the two
    # applies the predict on its own first: both must give the same particles, weights, events and draws,
    # also when particles leave the map (or enter masked cells), all leave (recovery) or the reading is
    # impossible for all
    m = _fused_vs_separate_map(kind)
    veh = mo.Unicycle(speed=0.05, sigma_xy=0.02, sigma_theta=0.05)
    map_std = kind != "plain"
    fused, apart = (ParticleFilter(m, veh, n=500, sigma=30.0, rng=9, resample_threshold=threshold, off_map=off_map,
                                   map_std=map_std) for _ in range(2))  # fmt: skip
    for f in (fused, apart):
        f.initialize([2.2, 2.0, 0.4], cov=np.diag([0.01, 0.01, 0.1]))  # at the edge of the masked strip
    for k in range(16):
        speed = 1e4 if k == 5 else (None if k % 3 else 0.04)  # step 5: every particle leaves the map
        z = 1e200 if k == 9 else 100.0 + 40.0 * math.sin(0.3 * k)  # step 9: impossible for every particle
        heading = 0.7 if k % 4 == 1 else None
        for f in (fused, apart):
            f.predict(0.2 * math.sin(k), speed=speed)
        before = apart.last_event  # reads the filter: the predict runs on its own
        fused.update(z, heading=heading)
        apart.update(z, heading=heading)
        # the same particles and log-weights to round-off (with particles gone, the fused loop weighs the move's
        # log-weights without renormalising them; a recovery then starts from round-off-equal moments)
        np.testing.assert_allclose(fused.particles, apart.particles, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fused.log_weights, apart.log_weights, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fused.belief.mean, apart.belief.mean, rtol=0, atol=1e-12)
        assert fused.last_event == apart.last_event >= before
    assert fused.events == apart.events
    assert fused.events.degenerate >= 2 and fused.events.dropped_readings >= 1
    np.testing.assert_array_equal(fused._rng.random(3), apart._rng.random(3))  # the same draws were taken
