"""Tests of the EER planner (magopt.guidance.planners.eer) and of GridBelief (magopt.estimation.grid_belief)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.grid_belief import GridBelief, diffuse, discrete_gaussian
from magopt.guidance.planners.base import Plan, PlanStatus
from magopt.guidance.planners.eer import EERPlanner, arc_omegas, expected_posterior_entropy

G = 2000.0  # nT/m on the steep side of the step map


# ------------------------------------------------------------------------------------------ fixtures
def _step_map(heading: bool = False) -> mo.MagneticMap:
    """Flat for x < 0, a smooth ramp to a 2000 nT/m slope for x > 0 (softplus)."""
    x = np.arange(-3.0, 3.0001, 0.25)
    y = np.arange(-2.0, 2.0001, 0.25)
    X, _ = np.meshgrid(x, y)
    s = 0.1
    v = G * s * np.logaddexp(0.0, X / s)
    kw = {}
    if heading:
        kw = {"heading_cos": 40.0 + 0 * X, "heading_sin": -25.0 + 0 * X}
    return mo.MagneticMap.from_grid(x, y, v, **kw)


@pytest.fixture(scope="module")
def step_map() -> mo.MagneticMap:
    return _step_map()


@pytest.fixture(scope="module")
def lab() -> mo.MagneticMap:
    return mo.maps.builtin("lab")


def _gauss_particles(mean, sd, n=2000, seed=0, sd_theta=0.02) -> ParticleBelief:
    rng = np.random.default_rng(seed)
    p = np.column_stack(
        [rng.normal(mean[0], sd, n), rng.normal(mean[1], sd, n), rng.normal(mean[2], sd_theta, n)]
    )
    return ParticleBelief(p, cell=0.25)


def _problem(m, goal=(2.5, 0.0), **kw) -> mo.GuidanceProblem:
    return mo.GuidanceProblem(m, mo.Unicycle(), goal=goal, **kw)


# ------------------------------------------------------------------------------------------ GridBelief
@pytest.mark.parametrize("cell", [0.25, (0.5, 0.2), 500.0])
def test_uniform_grid_entropy_is_log_area(cell):
    b = GridBelief(np.ones((7, 9)), origin=(-1e5, 3.0), cell=cell)
    dx, dy = (cell, cell) if np.isscalar(cell) else cell
    assert b.entropy == pytest.approx(math.log(7 * 9 * dx * dy), rel=0, abs=1e-12)


def test_uniform_entropy_with_layers_counts_position_only():
    p = np.ones((4, 5, 6))
    b = GridBelief(p, (0.0, 0.0), 0.25, heading=[0.0, 0.5, 1.0, 1.5])
    assert b.entropy == pytest.approx(math.log(30 * 0.0625))
    assert b.n_layers == 4


def test_single_cell_entropy_and_moments():
    p = np.zeros((5, 5))
    p[2, 3] = 1.0
    b = GridBelief(p, (0.0, 0.0), 0.25, heading=0.3, heading_var=0.01)
    assert b.entropy == pytest.approx(math.log(0.0625))
    np.testing.assert_allclose(b.mean, [0.875, 0.625, 0.3])
    np.testing.assert_allclose(np.diag(b.cov), [0.0625 / 12, 0.0625 / 12, 0.01])
    np.testing.assert_allclose(b.most_probable, [0.875, 0.625])


def test_offsets_move_the_mean_exactly():
    p = np.random.default_rng(1).random((2, 6, 6))
    a = GridBelief(p, (0.0, 0.0), 0.25, heading=[0.0, 0.1])
    b = GridBelief(p, (0.0, 0.0), 0.25, heading=[0.0, 0.1], offsets=[[0.03, -0.02], [0.03, -0.02]])
    np.testing.assert_allclose(b.mean[:2] - a.mean[:2], [0.03, -0.02], atol=1e-12)
    np.testing.assert_allclose(b.cov, a.cov, atol=1e-12)
    assert b.entropy == pytest.approx(a.entropy)


def test_from_particles_matches_particle_histogram_entropy_and_mean():
    pb = _gauss_particles((1.0, -0.5, 0.2), 0.3, n=5000)
    gb = GridBelief.from_particles(pb, 0.25, (41, 41))
    assert gb.lost_mass == pytest.approx(0.0, abs=1e-12)
    assert gb.entropy == pytest.approx(pb.entropy, abs=1e-9)
    # binning moves each particle by less than half a cell
    assert np.all(np.abs(gb.mean[:2] - pb.mean[:2]) < 0.125)
    assert gb.mean[2] == pytest.approx(pb.mean[2], abs=1e-12)


def test_from_particles_heading_layers_keep_heading_moments():
    pb = _gauss_particles((0.0, 0.0, 1.0), 0.2, sd_theta=0.1)
    gb = GridBelief.from_particles(pb, 0.25, heading_bins=7)
    assert gb.n_layers == 7
    # layer headings are the arithmetic means of residuals: equal to the circular moments to O(sd^4)
    assert gb.mean[2] == pytest.approx(pb.mean[2], abs=1e-5)
    assert gb.cov[2, 2] == pytest.approx(pb.cov[2, 2], rel=1e-4)


def test_from_particles_drops_outside_window_and_reports_it():
    pb = _gauss_particles((0.0, 0.0, 0.0), 1.0, n=4000)
    gb = GridBelief.from_particles(pb, 0.25, (9, 9))
    x0, y0 = gb.origin
    xy = pb.particles[:, :2]
    inside = (xy[:, 0] >= x0) & (xy[:, 0] < x0 + 9 * 0.25) & (xy[:, 1] >= y0) & (xy[:, 1] < y0 + 9 * 0.25)
    assert gb.lost_mass == pytest.approx(1.0 - inside.mean(), abs=1e-12)
    assert float(gb.prob.sum()) == pytest.approx(1.0)
    with pytest.raises(InvalidInputError):
        GridBelief.from_particles(pb, 0.25, (3, 3), center=(100.0, 100.0))


def test_gaussian_grid_has_the_requested_covariance():
    c = np.diag([0.3**2, 0.2**2, 0.01])
    b = GridBelief.gaussian([0.1, 0.2, 0.0], c, (-3.0, -3.0), 0.05, (120, 120))
    np.testing.assert_allclose(b.mean[:2], [0.1, 0.2], atol=1e-6)
    # piecewise-uniform convention: cell-integrated masses at centres + dx^2/12 per axis
    np.testing.assert_allclose(np.diag(b.cov)[:2], np.diag(c)[:2] + 2 * 0.05**2 / 12, rtol=2e-3)
    corr = np.array([[0.09, 0.03, 0.0], [0.03, 0.04, 0.0], [0.0, 0.0, 0.0]])
    bc = GridBelief.gaussian([0.0, 0.0, 0.0], corr, (-3.0, -3.0), 0.05, (120, 120))
    assert bc.cov[0, 1] == pytest.approx(0.03, rel=1e-2)


def test_grid_belief_rejects_bad_input():
    with pytest.raises(InvalidInputError):
        GridBelief(np.zeros((3, 3)), (0, 0), 0.25)
    with pytest.raises(InvalidInputError):
        GridBelief(-np.ones((3, 3)), (0, 0), 0.25)
    with pytest.raises(InvalidInputError):
        GridBelief(np.ones((3, 3)), (0, 0), 0.0)
    with pytest.raises(InvalidInputError):
        GridBelief(np.ones((2, 3, 3)), (0, 0), 0.25, heading=0.0)
    with pytest.raises(InvalidInputError):
        GridBelief(np.ones((3, 3)), (0, math.nan), 0.25)


def test_discrete_gaussian_has_exact_variance_and_composes():
    for t in (1e-4, 0.0016, 0.3, 4.0):
        k = discrete_gaussian(t)
        n = np.arange(k.size) - k.size // 2
        assert k.sum() == pytest.approx(1.0)
        assert float(np.sum(k * n * n)) == pytest.approx(t, rel=1e-9)
    a = np.convolve(discrete_gaussian(0.2), discrete_gaussian(0.5))
    b = discrete_gaussian(0.7)
    m = min(a.size, b.size)
    mid_a = a[(a.size - m) // 2 : (a.size + m) // 2]
    mid_b = b[(b.size - m) // 2 : (b.size + m) // 2]
    np.testing.assert_allclose(mid_a, mid_b, atol=1e-12)


def test_diffuse_adds_variance():
    p = np.zeros((1, 31, 31))
    p[0, 15, 15] = 1.0
    q = diffuse(p, 0.5, 2.0)
    b = GridBelief(q, (0.0, 0.0), 1.0)
    np.testing.assert_allclose(np.diag(b.cov)[:2], [0.5 + 1 / 12, 2.0 + 1 / 12], rtol=1e-9)


# ------------------------------------------------------------------------------------------ quadrature
def _mc_expected_entropy(h, q, sigma, area, labels, n, rng):
    nl = int(labels.max()) + 1
    onehot = np.zeros((q.size, nl))
    onehot[np.arange(q.size), labels] = 1.0
    j = rng.choice(q.size, n, p=q)
    z = h[j] + sigma * rng.standard_normal(n)
    out = []
    for c in range(0, n, 40000):
        zz = z[c : c + 40000, None]
        w = q * np.exp(-0.5 * ((zz - h) / sigma) ** 2)
        w /= w.sum(axis=1, keepdims=True)
        m = w @ onehot
        with np.errstate(divide="ignore", invalid="ignore"):
            out.append(-np.sum(np.where(m > 0, m * np.log(m / area), 0.0), axis=1))
    hs = np.concatenate(out)
    return float(hs.mean()), float(hs.std() / math.sqrt(n))


@pytest.mark.parametrize("pooled", [False, True])
def test_quadrature_matches_brute_force_monte_carlo(pooled):
    rng = np.random.default_rng(3)
    n = 40
    q = rng.dirichlet(np.ones(n))
    h = rng.uniform(0.0, 400.0, n)
    labels = rng.integers(0, 25, n) if pooled else np.arange(n)
    quad = float(expected_posterior_entropy(h, q, 100.0, 0.0625, labels)[0])
    mc, se = _mc_expected_entropy(h, q, 100.0, 0.0625, labels, 200_000, rng)
    # stated tolerance: 4 Monte-Carlo standard errors (the quadrature itself is ~1e-8 accurate)
    assert abs(quad - mc) < 4 * se + 1e-5


def test_quadrature_converges_in_z_step():
    rng = np.random.default_rng(4)
    q = rng.dirichlet(np.ones(60))
    h = rng.normal(0.0, 300.0, 60)
    ref = float(expected_posterior_entropy(h, q, 50.0, 1.0, z_step=0.05)[0])
    assert float(expected_posterior_entropy(h, q, 50.0, 1.0, z_step=0.5)[0]) == pytest.approx(ref, abs=1e-6)
    assert float(expected_posterior_entropy(h, q, 50.0, 1.0, z_step=1.0)[0]) == pytest.approx(ref, abs=1e-3)


def test_quadrature_limits_and_outside_units():
    q = np.full(4, 0.25)
    # identical readings: no information, posterior = prior
    assert expected_posterior_entropy(np.full(4, 7.0), q, 10.0, 2.0)[0] == pytest.approx(math.log(8.0), abs=1e-12)
    # far-apart readings: the reading identifies the cell
    assert expected_posterior_entropy([0.0, 1e3, 2e3, 3e3], q, 10.0, 2.0)[0] == pytest.approx(math.log(2.0), abs=1e-9)
    # a unit outside the map (NaN) is conditioned away
    e = expected_posterior_entropy([0.0, 0.0, 0.0, math.nan], q, 10.0, 1.0)[0]
    assert e == pytest.approx(math.log(3.0), abs=1e-12)
    assert math.isnan(expected_posterior_entropy([math.nan] * 4, q, 10.0, 1.0)[0])


def test_quadrature_scale_free():
    """Entropy *reductions* do not depend on the length unit: cells x 1000 shifts H by log(1e6)."""
    rng = np.random.default_rng(5)
    q = rng.dirichlet(np.ones(30))
    h = rng.uniform(0, 500, 30)
    a = float(expected_posterior_entropy(h, q, 100.0, 0.0625)[0])
    b = float(expected_posterior_entropy(h, q, 100.0, 0.0625e6)[0])
    assert b - a == pytest.approx(math.log(1e6), abs=1e-9)


# ------------------------------------------------------------------------------------------ EER of actions
@pytest.mark.parametrize("mode", ["grid", "particles"])
def test_eer_flat_region_is_zero_and_gradient_is_negative(step_map, mode):
    prob = _problem(step_map)
    pl = EERPlanner(prob, belief=mode)
    # reductions H - E[H]: the E[H] - H is ~0 on flat ground and clearly negative on the slope
    flat = pl.expected_entropy_reduction(_gauss_particles((-2.0, 0.0, 0.0), 0.3))
    steep = pl.expected_entropy_reduction(_gauss_particles((1.5, 0.0, 0.0), 0.3))
    # the reading's information only: the arc's process noise (common to every action) is not counted
    assert np.all(np.abs(flat) < 1e-3)  # the softplus is not exactly flat there (4e-5 nats)
    assert np.all(steep > 0.5)


def test_eer_prefers_the_action_that_reaches_the_gradient(step_map):
    """Heading north along the edge of the ramp: turning right (east, onto the slope) is most informative."""
    prob = _problem(step_map, goal=(-0.25, 1.75), w_obs=1.0)
    pl = EERPlanner(prob)
    bel = _gauss_particles((-0.4, 0.0, math.pi / 2), 0.3)
    eer = pl.expected_entropy_reduction(bel)
    assert int(np.argmax(eer)) == 0  # -40 deg/s: turns to the east
    assert eer[0] > eer[-1] + 0.05
    # and the cost follows: with information weighted enough, the planner turns onto the slope (the
    # information term is standardised against the whole map, where the slope offers ~2 nats)
    assert math.degrees(EERPlanner(prob.with_(w_obs=3.0)).plan(bel).first) < 0
    assert math.degrees(EERPlanner(prob.with_(w_obs=0.0)).plan(bel).first) >= 0  # the goal is due north


def test_literal_one_step_cannot_tell_actions_apart(step_map):
    """The dynamics ordering: x_{k+1} uses theta_k, so a one-step arc reads the same place for every yaw rate."""
    prob = _problem(step_map)
    pl = EERPlanner(prob.with_(horizon=1), arc="hold", belief="particles")
    eer = pl.expected_entropy_reduction(_gauss_particles((0.3, 0.0, 0.0), 0.3))
    assert np.ptp(eer) < 1e-12
    pl5 = EERPlanner(prob.with_(horizon=5), arc="hold", belief="particles")
    assert np.ptp(pl5.expected_entropy_reduction(_gauss_particles((0.3, 0.0, 0.0), 0.3))) > 1e-3


def _reference_eer(prob, pl, belief):
    """Loop over actions and cells: rollout each cell centre, read the map point by point, fine z quadrature.

    Each cell's likelihood is the cell-averaged one: N(z; h(c), sigma^2 / readings + g^T diag(d^2) g / 12).
    """
    gb = GridBelief.from_particles(belief, pl.cell, pl.window)
    veh = prob.vehicle
    p = diffuse(np.asarray(gb.prob), *(pl.arc_steps * veh.sigma_xy**2 / c**2 for c in gb.cell))[0]
    sig = prob.sigma / math.sqrt(pl.readings_on(pl.arc_steps))
    marg = p.ravel()  # the belief moved and diffused along the arc, before the reading
    marg = marg[marg > 1e-9 * marg.max()]
    marg = marg / marg.sum()
    h0 = float(-np.sum(marg * np.log(marg / gb.cell_area)))
    th = float(gb.headings[0])
    out = []
    for om in pl.arcs:
        cells, hs, ss = [], [], []
        for j, i in zip(*np.nonzero(p > 1e-9 * p.max()), strict=True):
            end = veh.rollout([gb.x[i], gb.y[j], th], om)[-1]
            v = prob.map.value(end[None, :2], heading=end[2], outside="nan")[0]
            if np.isfinite(v):
                g = prob.map.gradient(end[None, :2])[0]
                cells.append(p[j, i])
                hs.append(v)
                ss.append(math.sqrt(sig**2 + (g[0] ** 2 * gb.cell[0] ** 2 + g[1] ** 2 * gb.cell[1] ** 2) / 12))
        q = np.asarray(cells) / np.sum(cells)
        hs = np.asarray(hs)
        ss = np.asarray(ss)
        z = np.arange(hs.min() - 7 * ss.max(), hs.max() + 7 * ss.max(), sig / 8)
        lik = np.exp(-0.5 * ((z[:, None] - hs[None, :]) / ss) ** 2) / ss
        post = q * lik
        ev = post.sum(axis=1)
        post /= ev[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            hz = -np.sum(np.where(post > 0, post * np.log(post / gb.cell_area), 0.0), axis=1)
        out.append(h0 - float(np.sum(ev * hz) / np.sum(ev)))
    return np.asarray(out)


def test_grid_eer_matches_a_loop_reference_on_lab(lab):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5))
    pl = EERPlanner(prob)
    bel = _gauss_particles((0.2, 1.5, 0.4), 0.25, n=3000)
    ours = pl.expected_entropy_reduction(bel)
    ref = _reference_eer(prob, pl, bel)
    np.testing.assert_allclose(ours, ref, atol=2e-4)


@pytest.mark.parametrize("where", [(0.2, 1.5, 0.4, 0.3), (0.7, 0.7, 0.0, 0.15), (-1.5, 0.5, 0.0, 0.3)])
def test_grid_and_particle_modes_agree(lab, where):
    """Two discretisations of one expectation; the grid's cell-averaged likelihood is what makes them agree."""
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5))
    bel = _gauss_particles(where[:3], where[3], n=20_000)
    g = EERPlanner(prob, belief="grid").expected_entropy_reduction(bel)
    assert np.all(g > 0)
    p = EERPlanner(prob, belief="particles").expected_entropy_reduction(bel)
    fine = EERPlanner(prob, belief="grid", subcells=5).expected_entropy_reduction(bel)
    # the grid also spreads the belief by the arc's process noise (the particles move rigidly), so its
    # reading reveals a little more where the field is steep (up to +0.08 nats on the table)
    np.testing.assert_allclose(g, p, atol=0.1)
    np.testing.assert_allclose(g, fine, atol=0.04)


def test_cell_centre_likelihood_overstates_information_on_steep_ground(lab):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5))
    bel = _gauss_particles((0.7, 0.7, 0.0), 0.15, n=20_000)  # the table: 1000-4500 nT/m
    centre = EERPlanner(prob, cell_likelihood=False).expected_entropy_reduction(bel)
    p = EERPlanner(prob, belief="particles").expected_entropy_reduction(bel)
    assert np.all(centre > p + 0.5)


# ------------------------------------------------------------------------------------------ the plan
def _check_plan(prob, pl, plan, pose):
    assert isinstance(plan, Plan)
    h = prob.horizon
    assert plan.omega.shape == (h,)
    assert sum(plan.info["arc_lengths"]) == h  # the look-ahead is the problem's horizon
    assert plan.states.shape == (h + 1, 3)
    np.testing.assert_allclose(plan.states[0, :2], np.asarray(pose)[:2])
    roll = prob.vehicle.rollout(np.asarray(pose, dtype=float), plan.omega)
    np.testing.assert_allclose(plan.states[:, :2], roll[:, :2], atol=1e-12)
    assert any(math.isclose(plan.first, a, abs_tol=1e-12) for a in pl.actions)
    assert np.all(np.isfinite(plan.omega))
    assert math.isfinite(plan.cost)


@pytest.mark.parametrize("mode", ["grid", "particles"])
@pytest.mark.parametrize("depth", [1, 2])
def test_plan_contract(lab, mode, depth):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), w_obs=1.5)
    pl = EERPlanner(prob, belief=mode, depth=depth)
    bel = _gauss_particles((-1.0, 1.0, 0.3), 0.2, n=800)
    plan = pl.plan(bel)
    _check_plan(prob, pl, plan, bel.mean)
    assert plan.status is PlanStatus.OPTIMAL
    assert set(plan.terms) == {"obs", "goal"}
    assert plan.terms["obs"] + plan.terms["goal"] == pytest.approx(plan.cost)
    again = EERPlanner(prob, belief=mode, depth=depth).plan(bel)
    np.testing.assert_array_equal(plan.omega, again.omega)  # deterministic
    assert np.all(prob.inside(plan.states[: pl.arc_steps + 1, :2]))


def test_plan_from_pose_and_from_grid_filter_belief(lab):
    from magopt.estimation.grid_filter import GridFilter

    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5))
    pl = EERPlanner(prob)
    _check_plan(prob, pl, pl.plan(np.array([-2.0, 0.5, 0.0])), [-2.0, 0.5, 0.0])
    gf = GridFilter(lab, prob.vehicle)
    gf.initialize([-2.0, 0.5, 0.0])
    for _ in range(3):
        gf.predict(0.0)
        gf.update(float(lab.value([[-1.9, 0.5]])[0]))
    for mode in ("grid", "particles"):
        p = EERPlanner(prob, belief=mode).plan(gf.belief)
        _check_plan(prob, pl, p, gf.belief.mean)


def test_pure_goal_seeking_heads_for_the_goal(lab):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), w_obs=0.0)
    pl = EERPlanner(prob)
    for heading, expected in ((0.0, 20.0), (math.pi / 2, -40.0), (-math.pi / 2, 40.0)):
        plan = pl.plan(np.array([-2.0, 0.5, heading]))
        assert math.degrees(plan.first) == pytest.approx(expected)
        assert plan.terms["obs"] == 0.0


def test_goal_override_and_goal_reached(lab):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), w_obs=0.0)
    pl = EERPlanner(prob)
    down = pl.plan(np.array([0.0, 1.0, 0.0]), goal=(0.0, -0.5))
    assert down.first < 0
    assert pl.plan(np.array([2.0, 2.45, 0.0])).status is PlanStatus.GOAL_REACHED


def test_raw_paper_cost_option(lab):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), w_obs=1.5, normalize=False)
    pl = EERPlanner(prob)
    pose = np.array([-2.0, 0.5, 0.0])
    plan = pl.plan(pose)
    # the problem's raw goal term of the planned path, and the paper's W_obs (1/2)^EER
    assert plan.terms["goal"] == pytest.approx(float(prob.goal_cost(plan.states[None])[0]), rel=1e-12)
    eer = np.asarray(plan.info["eer"])
    cost = np.asarray(plan.info["cost"])
    assert plan.terms["obs"] == pytest.approx(1.5 * 0.5 ** eer[int(np.argmin(cost))])


@pytest.mark.parametrize("mode", ["grid", "particles"])
def test_cost_is_on_the_scale_of_dp_and_nlp(lab, mode):
    """The goal term is the problem's; at W_obs = 0 the plan's cost is exactly the problem's horizon cost."""
    bel = _gauss_particles((-1.0, 1.0, 0.3), 0.15, n=800)
    for h in (3, 5, 8):
        p0 = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), w_obs=0.0, horizon=h)
        plan = EERPlanner(p0, belief=mode).plan(bel)
        ref, terms = p0.horizon_cost(bel.mean, plan.omega)
        assert plan.cost == pytest.approx(float(ref[0]), rel=1e-12)
        assert plan.terms["goal"] == pytest.approx(float(terms["goal"][0]), rel=1e-12)
        p1 = p0.with_weights(w_obs=1.5)
        plan1 = EERPlanner(p1, belief=mode).plan(bel)
        _, t1 = p1.horizon_cost(bel.mean, plan1.omega)
        assert plan1.terms["goal"] == pytest.approx(float(t1["goal"][0]), rel=1e-12)
        # the information term: W_obs * sum of h stage values in (-1, 1), like DP's
        assert abs(plan1.terms["obs"]) < 1.5 * h
        z = np.asarray(plan1.info["z"])
        assert np.all(np.isfinite(z))


def test_weights_mean_the_same_on_a_scaled_map():
    """The same map and mission scaled x2000 (0.25 m cells -> 500 m cells): same choices, same costs."""
    base = _step_map()
    k = 2000.0
    big = mo.MagneticMap.from_grid(base.x * k, base.y * k, base.values)
    vs = mo.Unicycle()
    vb = mo.Unicycle(speed=vs.speed * k, sigma_xy=vs.sigma_xy * k)
    ps = mo.GuidanceProblem(base, vs, goal=(2.0, 1.0), w_obs=1.5)
    pb = mo.GuidanceProblem(big, vb, goal=(2.0 * k, 1.0 * k), w_obs=1.5)
    bel_s = _gauss_particles((-0.4, 0.0, 0.5), 0.3)
    bel_b = ParticleBelief(bel_s.particles * np.array([k, k, 1.0]), cell=0.25 * k)
    for mode, depth in (("grid", 1), ("particles", 1), ("grid", 2)):
        a = EERPlanner(ps, belief=mode, depth=depth).plan(bel_s)
        b = EERPlanner(pb, belief=mode, depth=depth).plan(bel_b)
        np.testing.assert_allclose(a.omega, b.omega)
        np.testing.assert_allclose(a.info["cost"], b.info["cost"], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(a.info["eer"], b.info["eer"], atol=1e-6)


def test_depth_two_matches_enumeration_on_a_flat_map():
    """No information anywhere: expectimax reduces to enumerating 2-arc sequences by the problem's goal term."""
    x = np.arange(-3.0, 3.0001, 0.25)
    y = np.arange(-2.0, 2.0001, 0.25)
    flat = mo.MagneticMap.from_grid(x, y, np.zeros((y.size, x.size)))
    prob = mo.GuidanceProblem(flat, mo.Unicycle(), goal=(1.0, 1.5), w_obs=1.0, horizon=10)
    pl = EERPlanner(prob, depth=2, beam=5)
    assert pl.arc_lengths == (5, 5)
    pose = np.array([0.1, -0.1, 2.5])
    plan = pl.plan(pose)
    first, second = pl.arc_sequences
    seqs = np.array([np.concatenate([first[a], second[b]]) for a, b in itertools.product(range(5), repeat=2)])
    cost = prob.goal_cost(prob.vehicle.rollout(pose, seqs))
    np.testing.assert_allclose(plan.omega, seqs[int(np.argmin(cost))])
    assert plan.cost == pytest.approx(float(np.min(cost)), abs=1e-9)


def test_infeasible_turns_back_inside(lab):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5))
    pl = EERPlanner(prob)
    (x0, _), _ = lab.bounds
    plan = pl.plan(np.array([x0 + 0.27, 1.0, math.pi]))  # at the margin, facing out
    assert plan.status is PlanStatus.INFEASIBLE
    assert plan.cost == math.inf
    assert abs(math.degrees(plan.first)) == pytest.approx(40.0)


@pytest.mark.parametrize("mode", ["grid", "particles"])
def test_high_information_near_a_strong_anomaly_not_in_a_flat_corner(lab, mode):
    # the steepest and the flattest point of a lattice over the lab map (1 m inside its edges)
    X, Y = np.meshgrid(np.linspace(-2.0, 2.0, 30), np.linspace(0.0, 2.0, 20))
    xy = np.column_stack([X.ravel(), Y.ravel()])
    g = np.hypot(*lab.gradient(xy).T)
    steep, flat = xy[int(np.argmax(g))], xy[int(np.argmin(g))]
    assert g.max() > 1000.0 and g.min() < 50.0  # nT/m: a strong anomaly and flat ground
    pl = EERPlanner(mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5)), belief=mode)
    hot = pl.plan(_gauss_particles([*steep, 0.0], 0.1, n=1000))
    cold = pl.plan(_gauss_particles([*flat, 0.0], 0.1, n=1000))
    assert hot.high_information is True and cold.high_information is False
    # the rule (DP's and the NLP's): the best arc's standardised information at most -0.5
    assert min(hot.info["z"]) <= -0.5 < min(cold.info["z"])
    assert max(hot.info["eer"]) > max(cold.info["eer"])
    # a stricter threshold turns it off; no planner-specific side channel in info
    strict = EERPlanner(pl.problem, belief=mode, high_info_level=-1e6)
    strict = strict.plan(_gauss_particles([*steep, 0.0], 0.1, n=1000))
    assert strict.high_information is False and "high_information" not in hot.info


def test_arcs_and_names(lab):
    np.testing.assert_allclose(arc_omegas([0.1, -0.2], 3, "turn"), [[0.1, 0, 0], [-0.2, 0, 0]])
    np.testing.assert_allclose(arc_omegas([0.1], 2, "hold"), [[0.1, 0.1]])
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5))
    assert EERPlanner(prob).arc_steps == 5  # one 0.25 m cell at 5 cm per step
    assert EERPlanner(prob).name == "eer" and EERPlanner(prob, depth=3).name == "eer3"


@pytest.mark.parametrize(
    "kw",
    [
        {"actions_deg": []},
        {"actions_deg": [0.0, math.nan]},
        {"belief": "histogram"},
        {"depth": 0},
        {"arc": "spin"},
        {"depth": 6},
        {"window": (0, 3)},
        {"z_step": 0.0},
        {"z_step": 3.0},
        {"branches": 0},
        {"heading_bins": 0},
        {"cell": -1.0},
        {"reading_every": 0},
        {"use_heading": "yes"},
        {"subcells": 0},
        {"cell_likelihood": 1},
        {"high_info_level": math.nan},
    ],
)
def test_bad_parameters_raise(lab, kw):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5))
    with pytest.raises(InvalidInputError):
        EERPlanner(prob, **kw)


@pytest.mark.parametrize(
    "kw", [{}, {"belief": "particles"}, {"depth": 2}, {"belief": "particles", "depth": 3}, {"arc": "hold"}]
)
def test_check_planner_contract(kw):
    from magopt.testing import check_planner

    report = check_planner(lambda p: EERPlanner(p, **kw))
    assert report.ok, [f"{r.name}: {r.message}" for r in report.failures]


def test_plan_horizon_follows_the_problem(lab):
    for h in (1, 5, 12):
        prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), horizon=h)
        pl = EERPlanner(prob, depth=min(2, h))
        plan = pl.plan(np.array([-1.0, 1.0, 0.0]))
        assert plan.omega.shape == (h,) and plan.states.shape == (h + 1, 3)
        assert sum(pl.arc_lengths) == h and max(pl.arc_lengths) - min(pl.arc_lengths) <= 1


# ------------------------------------------------------------------------------ compiled map reads (issue 15)
def _masked_heading_map(smoothing: float = 0.0) -> mo.MagneticMap:
    x = np.arange(0.0, 4.0001, 0.25)
    y = np.arange(0.0, 3.0001, 0.25)
    X, Y = np.meshgrid(x, y)
    v = 300.0 * np.sin(1.3 * X) * np.cos(0.9 * Y) + 40.0 * X
    mask = np.ones_like(v, dtype=bool)
    mask[5:8, 9:12] = False  # a masked patch: its cells read NaN, a point on its edge still inside
    return mo.MagneticMap.from_grid(x, y, v, heading_cos=20.0 + 5.0 * X, heading_sin=-12.0 + 3.0 * Y, mask=mask,
                                    smoothing=smoothing)


@pytest.mark.parametrize("smoothing", [0.0, 50.0])
def test_compiled_reads_equal_the_map_face(smoothing):
    from magopt.estimation.likelihood import cell_reading_std
    from magopt.guidance.planners.eer._kernels import read_grid, read_units

    m = _masked_heading_map(smoothing)
    assert m.has_mask and m.has_heading_model
    rng = np.random.default_rng(3)
    # a grid belief's cells (two layers with their own offsets and headings), some off the map, some on grid lines
    xc = np.arange(-0.5, 4.6, 0.25)
    yc = np.arange(-0.25, 3.3, 0.25)
    offsets = np.array([[0.0, 0.0], [0.03, -0.11]])
    headings = np.array([0.3, -2.0])
    ddx = np.array([[0.25, 0.0], [0.1, -0.2], [0.0, 0.05]])
    ddy = np.array([[0.0, 0.25], [0.2, 0.1], [-0.3, 0.0]])
    turn = np.array([0.2, 0.0, -0.2])
    j, i, k = np.meshgrid(np.arange(yc.size), np.arange(xc.size), np.arange(2), indexing="ij")
    j, i, k = j.ravel(), i.ravel(), k.ravel()
    pos0 = np.column_stack([xc[i] + offsets[k, 0], yc[j] + offsets[k, 1]])
    dx, dy = ddx[:, k], ddy[:, k]
    xy = np.column_stack([(pos0[None, :, 0] + dx).ravel(), (pos0[None, :, 1] + dy).ravel()])
    th = (headings[k][None, :] + turn[:, None]).ravel()
    want_h = m.value(xy, heading=th, outside="nan").reshape(dx.shape)
    want_s = cell_reading_std(40.0, m.gradient(xy, outside="nan").reshape(*dx.shape, 2), (0.25, 0.2))
    assert np.isnan(want_h).any() and np.isfinite(want_h).any()
    h1, s1 = read_units(m, pos0, dx, dy, head0=headings[k], turn=turn, sigma=40.0, cell=(0.25, 0.2))
    h2, s2 = read_grid(m, xc, yc, offsets, headings, ddx, ddy, (j, i, k), turn=turn, sigma=40.0, cell=(0.25, 0.2))
    for h, s in ((h1, s1), (h2, s2)):  # the map's own compiled cell polynomials: equal to round-off (NaN alike)
        np.testing.assert_allclose(h, want_h, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(s, want_s, rtol=1e-13, atol=1e-12)
    # without the heading model and without widths
    h3, s3 = read_grid(m, xc, yc, offsets, headings, ddx, ddy, (j, i, k), sigma=40.0)
    np.testing.assert_allclose(h3, m.value(xy, outside="nan").reshape(dx.shape), rtol=1e-13, atol=1e-12)
    assert s3 is None
    # random points through the scattered read
    p = rng.uniform(-0.5, 4.5, (500, 2))
    d = rng.normal(0.0, 0.2, (2, 500))
    hr, _ = read_units(m, p, d, d[::-1])
    xy2 = np.column_stack([(p[None, :, 0] + d).ravel(), (p[None, :, 1] + d[::-1]).ravel()])
    np.testing.assert_allclose(hr, m.value(xy2, outside="nan").reshape(d.shape), rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("heading_bins", [None, 4])
def test_eer_is_the_same_on_a_masked_heading_map_for_grid_and_subcell_reads(heading_bins):
    # the tensor read (whole cells) against the per-unit read (subcells=1 vs the same cells split in one)
    m = _masked_heading_map()
    prob = mo.GuidanceProblem(m, mo.Unicycle(), goal=(3.5, 2.5), w_obs=1.5)
    bel = _gauss_particles((1.9, 1.4, 0.4), 0.35, n=4000, seed=5, sd_theta=0.3)
    pl = EERPlanner(prob, belief="grid", window=21, heading_bins=heading_bins)
    gb = GridBelief.from_particles(bel, 0.25, (21, 21), heading_bins=heading_bins)
    eer = pl.expected_entropy_reduction(gb)
    assert np.all(np.isfinite(eer)) and np.all(eer > 0)
    # the same cells read one unit at a time (read_units) give the same EER to round-off
    from magopt.guidance.planners.eer import _nodes

    node = pl._node(gb)
    setup = pl._setup(node, prob.goal_xy, gb)
    pred = node.predict(setup)
    jj, ii, kk = pred.extra["j"], pred.extra["i"], pred.extra["k"]
    pos0 = np.column_stack([node.xc[ii] + node.offsets[kk, 0], node.yc[jj] + node.offsets[kk, 1]])
    ddx, ddy = setup.arcs.displacement(node.headings)
    h, sig = setup.read(pos0, node.headings[kk], ddx[:, kk], ddy[:, kk], cell=node.cell)
    np.testing.assert_array_equal(h, pred.h)
    np.testing.assert_array_equal(sig, pred.sig)
    assert isinstance(node, _nodes.GridNode)
