"""Tests of magopt.estimation.grid_filter: exact motion, process-noise variance, Kalman and particle-filter agreement,
map support, degenerate-weight recovery, heading layers and the simulator interface."""

from __future__ import annotations

import math

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError, MagoptError, OutsideMapError
from magopt.estimation.filtering import FilterEvents
from magopt.estimation.grid_filter import GridFilter
from magopt.estimation.particle_filter import ParticleFilter
from magopt.estimation.sensor import Magnetometer


def _linear_map(a=100.0, b=50.0, lo=-3.0, hi=3.0, step=0.25) -> mo.MagneticMap:
    x = np.arange(lo, hi + 1e-9, step)
    X, Y = np.meshgrid(x, x)
    return mo.MagneticMap.from_grid(x, x, a * X + b * Y)


@pytest.fixture(scope="module")
def lab() -> mo.MagneticMap:
    return mo.maps.builtin("lab")


def test_motion_is_an_exact_shift():
    """No noise: 37 steps of 5 cm on 25 cm cells move the belief rigidly, without smearing it."""
    m = _linear_map(0.0, 0.0)
    veh = mo.Unicycle(sigma_xy=0.0, sigma_theta=0.0)
    gf = GridFilter(m, veh)
    gf.initialize([-1.0, -0.5, 0.3])
    b0 = gf.belief
    for _ in range(37):
        gf.predict(0.0)
    b1 = gf.belief
    d = 37 * veh.step_length * np.array([math.cos(0.3), math.sin(0.3)])
    np.testing.assert_allclose(b1.mean[:2] - b0.mean[:2], d, atol=1e-12)
    np.testing.assert_allclose(b1.cov, b0.cov, atol=1e-12)


def test_process_noise_adds_exactly_sigma_squared_per_step():
    m = _linear_map(0.0, 0.0)
    veh = mo.Unicycle(sigma_xy=0.01, sigma_theta=0.0)
    gf = GridFilter(m, veh)
    gf.initialize([0.0, 0.0, 0.0], cov=np.diag([0.2**2, 0.2**2, 0.0]))
    c0 = gf.belief.cov
    for _ in range(20):
        gf.predict(0.0)
    c1 = gf.belief.cov
    np.testing.assert_allclose(np.diag(c1)[:2] - np.diag(c0)[:2], 20 * 0.01**2, rtol=1e-6)
    assert gf.events.truncations == 0


def test_yaw_rate_turns_the_heading_and_heading_variance_grows():
    m = _linear_map(0.0, 0.0)
    veh = mo.Unicycle()
    gf = GridFilter(m, veh)
    gf.initialize([0.0, 0.0, 0.0])
    for _ in range(5):
        gf.predict(0.1)
    assert gf.belief.mean[2] == pytest.approx(0.5)
    assert gf.belief.cov[2, 2] == pytest.approx(math.radians(2.0) ** 2 + 5 * veh.sigma_theta**2)


def test_one_update_on_a_linear_field_matches_the_kalman_filter():
    a, b, sigma = 100.0, 50.0, 20.0
    m = _linear_map(a, b, step=0.25)
    p0 = np.diag([0.3**2, 0.2**2, 0.0])
    mu0 = np.array([0.4, -0.3])
    z = a * 0.55 + b * (-0.2) + 7.0
    gf = GridFilter(m, mo.Unicycle(), sigma=sigma, cell=0.01, shape=(301, 301))
    gf.initialize([mu0[0], mu0[1], 0.0], cov=p0)
    gf.update(z)
    hrow = np.array([[a, b]])
    s = (hrow @ p0[:2, :2] @ hrow.T).item() + sigma**2
    k = (p0[:2, :2] @ hrow.T / s).ravel()
    mu = mu0 + k * (z - (hrow @ mu0).item())
    cov = p0[:2, :2] - np.outer(k, hrow @ p0[:2, :2])
    bel = gf.belief
    np.testing.assert_allclose(bel.mean[:2], mu, atol=2e-4)
    # the histogram's covariance is that of its piecewise-uniform density: + cell^2 / 12 per axis
    np.testing.assert_allclose(bel.cov[:2, :2], cov + np.eye(2) * 0.01**2 / 12, atol=2e-5)


@pytest.mark.parametrize("heading_bins", [None, 36])
@pytest.mark.parametrize("seed", [0, 1])
def test_mean_matches_the_particle_filter_on_a_lab_run(lab, heading_bins, seed):
    """Same truth, same readings: the grid mean stays within one particle-filter standard deviation."""
    veh = mo.Unicycle()
    rng = np.random.default_rng(seed)
    x = np.array([-2.0, 0.5, 0.45])
    pf = ParticleFilter(lab, veh, n=4000, rng=seed + 100)
    pf.initialize(x)
    gf = GridFilter(lab, veh, heading_bins=heading_bins)
    gf.initialize(x)
    sen = Magnetometer(lab, sigma=100.0)
    worst = 0.0
    for _ in range(60):
        x = veh.step(x, 0.0, rng=rng)[0]
        z = sen.read(x, rng)
        for f in (pf, gf):
            f.predict(0.0)
            f.update(z)
        d = float(np.hypot(*(gf.belief.mean[:2] - pf.belief.mean[:2])))
        worst = max(worst, d / math.sqrt(pf.belief.cov_trace))
    assert worst < 1.0


def test_cells_outside_the_map_have_zero_probability(lab):
    gf = GridFilter(lab, mo.Unicycle())
    (x0, _), _ = lab.bounds
    gf.initialize([x0 + 0.05, 1.0, math.pi], cov=np.diag([0.3**2, 0.3**2, 0.0]))
    for _ in range(3):
        gf.predict(0.0)
        bel = gf.belief
        k, j, i = np.nonzero(bel.prob > 0)
        xy = np.column_stack([bel.x[i] + bel.offsets[k, 0], bel.y[j] + bel.offsets[k, 1]])
        assert np.all(lab.contains(xy))
        assert bel.mean[0] >= x0


def test_leaving_the_map_is_a_counted_recovery_not_a_crash(lab):
    gf = GridFilter(lab, mo.Unicycle(speed=0.5, sigma_xy=0.0))
    (x0, _), _ = lab.bounds
    gf.initialize([x0 + 0.3, 1.0, math.pi], cov=np.diag([0.01**2, 0.01**2, 0.0]))
    events = []
    for _ in range(3):
        gf.predict(0.0)
        events.append(gf.last_event.name)
    ev = gf.events
    assert ev.degenerate >= 1 and ev.recovered == ev.degenerate
    assert events.count("RECOVERED") == ev.recovered
    mean = gf.belief.mean
    assert np.all(np.isfinite(mean)) and bool(lab.contains(mean[None, :2])[0])


def test_extreme_reading_stays_finite(lab):
    """Log-space weights: a reading 1e12 nT away from every cell still gives a finite belief (no underflow)."""
    gf = GridFilter(lab, mo.Unicycle())
    gf.initialize([0.0, 1.0, 0.0])
    gf.update(1e12)
    assert np.all(np.isfinite(gf.belief.mean)) and math.isfinite(gf.belief.entropy)
    assert gf.events.degenerate == 0
    assert gf.events.as_dict()["dropped_readings"] == 0


def test_heading_layers_spread_position_like_heading_noise(lab):
    veh = mo.Unicycle(sigma_xy=0.0)
    one = GridFilter(lab, veh)
    many = GridFilter(lab, veh, heading_bins=72)
    for f in (one, many):
        f.initialize([-2.0, 0.5, 0.0], cov=np.diag([0.05**2, 0.05**2, math.radians(5.0) ** 2]))
        for _ in range(40):
            f.predict(0.0)
    # 2 m at +-5 deg of heading spread: about 0.17 m of cross-track spread that one layer cannot represent
    assert many.belief.cov[1, 1] > one.belief.cov[1, 1] + 0.01
    assert many.belief.mean[2] == pytest.approx(0.0, abs=1e-6)


def test_uniform_initialisation_needs_heading_layers(lab):
    with pytest.raises(InvalidInputError):
        GridFilter(lab, mo.Unicycle()).initialize_uniform()
    gf = GridFilter(lab, mo.Unicycle(), heading_bins=8)
    gf.initialize_uniform()
    ex, ey = lab.extent
    assert gf.belief.entropy == pytest.approx(math.log(ex * ey), abs=1e-9)
    with pytest.raises(InvalidInputError):
        GridFilter(lab, mo.Unicycle(), heading_bins=8, shape=(5, 5)).initialize_uniform()


def test_simulator_drives_a_grid_filter(lab):
    from magopt.guidance.planners.eer import EERPlanner

    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5))
    run = mo.simulate(prob, EERPlanner(prob), GridFilter(lab, prob.vehicle), start=(-2.0, 0.5, 0.0), steps=15, rng=0)
    assert run.steps == 15
    assert np.all(np.isfinite(run.entropy)) and np.all(np.isfinite(run.estimate))
    assert set(FilterEvents().as_dict()) <= set(run.filter_events)
    again = mo.simulate(prob, EERPlanner(prob), GridFilter(lab, prob.vehicle), start=(-2.0, 0.5, 0.0), steps=15, rng=0)
    np.testing.assert_array_equal(run.estimate, again.estimate)


def test_interface_errors(lab):
    gf = GridFilter(lab, mo.Unicycle())
    with pytest.raises(MagoptError):
        gf.predict(0.0)
    with pytest.raises(MagoptError):
        _ = gf.belief
    with pytest.raises(OutsideMapError):
        gf.initialize([10.0, 0.0, 0.0])
    gf.initialize([0.0, 1.0, 0.0])
    with pytest.raises(InvalidInputError):
        gf.update(math.nan)
    with pytest.raises(InvalidInputError):
        gf.predict(math.inf)
    with pytest.raises(InvalidInputError):
        gf.predict(0.0, speed=-1.0)
    gf.reseed(3)


@pytest.mark.parametrize(
    "kw",
    [
        {"sigma": 0.0},
        {"cell": -0.1},
        {"shape": (0, 5)},
        {"heading_bins": 1},
        {"recovery_inflation": 0.5},
        {"mass_floor": 0.5},
        {"use_heading": 1},
        {"cell_likelihood": "no"},
    ],
)
def test_bad_parameters_raise(lab, kw):
    with pytest.raises(InvalidInputError):
        GridFilter(lab, mo.Unicycle(), **kw)
