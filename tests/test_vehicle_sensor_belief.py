import math

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.estimation.belief import ParticleBelief, gaussian_entropy, histogram_entropy
from magopt.estimation.vehicle import wrap_angle


def flat_map(value=50.0):
    x = np.linspace(0.0, 3.0, 13)
    y = np.linspace(0.0, 2.0, 9)
    return mo.MagneticMap.from_grid(x, y, np.full((9, 13), value))


# ------------------------------------------------------------------ vehicle
def test_unicycle_step_matches_eq1_ordering():
    veh = mo.Unicycle(speed=0.2, dt=0.5, sigma_xy=0.0, sigma_theta=0.0)
    p = np.array([1.0, 2.0, 0.3])
    out = veh.step(p, 0.4)[0]
    # translation uses this step's heading, not the new one
    assert out[0] == pytest.approx(1.0 + 0.2 * math.cos(0.3) * 0.5)
    assert out[1] == pytest.approx(2.0 + 0.2 * math.sin(0.3) * 0.5)
    assert out[2] == pytest.approx(0.3 + 0.4 * 0.5)


def test_unicycle_batch_and_rollout_agree():
    veh = mo.Unicycle()
    om = np.array([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]])
    batch = veh.rollout([0.0, 0.0, 0.0], om)
    single = veh.rollout([0.0, 0.0, 0.0], om[0])
    np.testing.assert_allclose(batch[0], single)
    assert batch.shape == (2, 4, 3)
    np.testing.assert_allclose(batch[1, -1], [3 * veh.step_length, 0.0, 0.0])


def test_unicycle_noise_statistics():
    veh = mo.Unicycle(speed=0.05, sigma_xy=0.01, sigma_theta=math.radians(1.0))
    rng = np.random.default_rng(0)
    p = np.zeros((20000, 3))
    out = veh.step(p, 0.0, rng=rng)
    np.testing.assert_allclose(out.std(axis=0), [0.01, 0.01, math.radians(1.0)], rtol=0.03)
    np.testing.assert_allclose(out.mean(axis=0), [0.05, 0.0, 0.0], atol=5e-4)


def test_unicycle_casadi_step_equals_numpy():
    ca = pytest.importorskip("casadi")
    veh = mo.Unicycle(speed=0.3, dt=0.7)
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    f = ca.Function("f", [x, u], [veh.casadi_step(x, u)])
    p = np.array([0.4, -1.0, 2.0])
    np.testing.assert_allclose(np.array(f(p, 0.25)).ravel(), veh.step(p, 0.25)[0], rtol=1e-14)


@pytest.mark.parametrize("kw", [{"speed": 0.0}, {"speed": -1.0}, {"dt": float("nan")}, {"sigma_xy": -0.1},
                                {"speed": True}])
def test_unicycle_rejects_bad_parameters(kw):
    with pytest.raises(InvalidInputError):
        mo.Unicycle(**kw)


def test_wrap_angle():
    np.testing.assert_allclose(wrap_angle([math.pi + 0.1, -math.pi - 0.1, 0.2]), [-math.pi + 0.1, math.pi - 0.1, 0.2])


# ------------------------------------------------------------------ sensor
def test_magnetometer_noise_and_heading_model():
    x = np.linspace(0.0, 3.0, 13)
    y = np.linspace(0.0, 2.0, 9)
    m = mo.MagneticMap.from_grid(x, y, np.full((9, 13), 10.0), heading_cos=np.full((9, 13), 3.0),
                                 heading_sin=np.full((9, 13), -2.0))
    mag = mo.Magnetometer(m, sigma=0.0)
    assert mag.expected([1.0, 1.0, 0.0]) == pytest.approx(13.0)
    assert mag.expected([1.0, 1.0, math.pi / 2]) == pytest.approx(8.0)
    assert mo.Magnetometer(m, sigma=0.0, use_heading=False).expected([1.0, 1.0, 0.0]) == pytest.approx(10.0)
    noisy = mo.Magnetometer(m, sigma=5.0, use_heading=False)
    rng = np.random.default_rng(1)
    z = np.array([noisy.read([1.0, 1.0, 0.0], rng) for _ in range(4000)])
    assert z.mean() == pytest.approx(10.0, abs=0.3)
    assert z.std() == pytest.approx(5.0, rel=0.05)


def test_magnetometer_rate_and_validation():
    m = flat_map()
    mag = mo.Magnetometer(m, every=3, fast_every=1)
    assert [mag.due(k) for k in range(4)] == [True, False, False, True]
    assert mag.due(1, high_information=True)
    with pytest.raises(InvalidInputError):
        mo.Magnetometer(m, every=0)
    with pytest.raises(InvalidInputError):
        mo.Magnetometer(m, sigma=-1.0)
    with pytest.raises(mo.errors.OutsideMapError):
        mo.Magnetometer(m).read([10.0, 0.0, 0.0], rng=0)


def test_magnetometer_same_seed_same_reading():
    mag = mo.Magnetometer(flat_map(), sigma=100.0)
    assert mag.read([1, 1, 0], rng=5) == mag.read([1, 1, 0], rng=5)
    assert mag.read([1, 1, 0], rng=5) != mag.read([1, 1, 0], rng=6)


# ------------------------------------------------------------------ belief
def test_particle_belief_weighted_moments_and_circular_mean():
    rng = np.random.default_rng(0)
    p = np.c_[rng.normal(1.0, 0.5, 5000), rng.normal(-2.0, 0.2, 5000), wrap_angle(rng.normal(math.pi, 0.1, 5000))]
    b = ParticleBelief(p)
    assert b.mean[0] == pytest.approx(1.0, abs=0.03)
    assert abs(wrap_angle(b.mean[2] - math.pi)) < 0.01  # no averaging artefact across +-pi
    assert b.cov[2, 2] == pytest.approx(0.01, rel=0.1)
    assert b.cov_trace == pytest.approx(0.25 + 0.04, rel=0.1)


def test_log_weights_shift_invariance():
    rng = np.random.default_rng(2)
    p = rng.normal(size=(300, 3))
    lw = rng.normal(size=300)
    a, b = ParticleBelief(p, lw), ParticleBelief(p, lw + 1234.5)
    np.testing.assert_allclose(a.weights, b.weights)
    np.testing.assert_allclose(a.mean, b.mean)
    np.testing.assert_allclose(a.cov, b.cov)


def test_belief_rejects_bad_input():
    with pytest.raises(InvalidInputError):
        ParticleBelief(np.zeros((3, 2)))
    with pytest.raises(InvalidInputError):
        ParticleBelief(np.zeros((3, 3)), np.array([0.0, np.nan, 0.0]))
    with pytest.raises(InvalidInputError):
        ParticleBelief(np.zeros((2, 3)), np.array([-np.inf, -np.inf]))


def test_entropy_estimators():
    # a uniform belief over a 4 m x 2 m rectangle has entropy log(8)
    rng = np.random.default_rng(3)
    p = np.c_[rng.uniform(0, 4, 200000), rng.uniform(0, 2, 200000), np.zeros(200000)]
    b = ParticleBelief(p, cell=0.25)
    assert b.entropy == pytest.approx(math.log(8.0), abs=0.01)
    # Gaussian closed form
    c = np.diag([0.04, 0.09])
    assert gaussian_entropy(c) == pytest.approx(math.log(2 * math.pi * math.e * 0.2 * 0.3))
    g = rng.multivariate_normal([0, 0], c, size=200000)
    assert histogram_entropy(g, np.full(len(g), 1 / len(g)), 0.02) == pytest.approx(gaussian_entropy(c), abs=0.02)
    assert ParticleBelief(np.c_[g, np.zeros(len(g))]).entropy == pytest.approx(gaussian_entropy(c), abs=0.01)


def test_most_probable_position():
    p = np.array([[0.1, 0.1, 0], [0.12, 0.1, 0], [0.13, 0.12, 0], [3.0, 3.0, 0.0]])
    b = ParticleBelief(p, np.log([0.2, 0.2, 0.2, 0.4]), cell=0.5)
    np.testing.assert_allclose(b.most_probable, [0.35 / 3, 0.32 / 3])
    assert ParticleBelief(p, np.log([0.2, 0.2, 0.2, 0.4])).most_probable.tolist() == [3.0, 3.0]
