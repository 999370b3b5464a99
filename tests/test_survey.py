"""Tests of magopt.maps.survey: reading surveys, fitting maps with a heading model, comparing maps, the CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp

import magopt as mo
from magopt.errors import MagoptError, MapError, SurveyError
from magopt.maps import survey as sv
from magopt.maps.survey import Smoothing, Survey, build_map, compare, synthetic_survey

SIGMA = 5.0  # sensor noise of the synthetic lab surveys, nT


def rms(a):
    return float(np.sqrt(np.mean(np.square(a))))


def node_error(fitted, truth):
    """Fitted minus true anomaly at the fitted map's valid nodes that lie inside the true map."""
    gx, gy = np.meshgrid(fitted.x, fitted.y)
    pts = np.column_stack([gx[fitted.valid], gy[fitted.valid]])
    pts = pts[truth.contains(pts)]
    assert pts.shape[0] > 0.5 * fitted.values.size
    return fitted.value(pts) - truth.value(pts)


@pytest.fixture(scope="module")
def lab():
    return mo.maps.builtin("lab")


@pytest.fixture(scope="module")
def smooth_map():
    """A small known map with a known heading model (independent of the built-in maps)."""
    x = np.linspace(0.0, 4.0, 17)
    y = np.linspace(0.0, 3.0, 13)
    X, Y = np.meshgrid(x, y)
    return mo.MagneticMap.from_grid(
        x, y, 50.0 * np.sin(X) * np.cos(Y) + 20.0, heading_cos=10.0 + 2.0 * X, heading_sin=-5.0 + Y
    )


@pytest.fixture(scope="module")
def lab_fits(lab):
    """Huber and least-squares fits of the same lab survey, clean and with 5 % large outliers."""
    clean = synthetic_survey(lab, sigma=SIGMA, rng=3)
    dirty = synthetic_survey(lab, sigma=SIGMA, outlier_fraction=0.05, rng=3)
    return {
        "clean": clean,
        "dirty": dirty,
        ("clean", "huber"): build_map(clean),
        ("dirty", "huber"): build_map(dirty),
        ("dirty", "lsq"): build_map(dirty, loss="lsq"),
    }


# ------------------------------------------------------------------------------------------- recovery
def test_recovers_lab_anomaly_and_heading_model(lab, lab_fits):
    fit = lab_fits[("clean", "huber")]
    assert fit.map.shape == lab.shape
    np.testing.assert_allclose(fit.map.x, lab.x, atol=1e-12)
    np.testing.assert_allclose(fit.map.y, lab.y, atol=1e-12)
    # four headings per node: the anomaly is known to sigma / 2 at best; the target is 2 sigma
    assert rms(fit.map.values - lab.values) < 2.0 * SIGMA
    assert rms(fit.map.values - lab.values) < 0.7 * SIGMA
    assert fit.map.has_heading_model
    assert rms(fit.map.heading_cos - lab.heading_cos) < 0.5 * SIGMA
    assert rms(fit.map.heading_sin - lab.heading_sin) < 0.5 * SIGMA
    # the heading coefficients are recovered, not zero: the lab's b is 10..53 nT
    assert rms(lab.heading_sin) > 5 * rms(fit.map.heading_sin - lab.heading_sin)
    # robust noise scale close to the truth; few false outliers on clean data
    assert 0.8 * SIGMA < fit.noise_sigma < 1.25 * SIGMA
    assert fit.n_outliers < 0.01 * fit.n_readings
    # the fitted map predicts the readings, heading effect included
    s = lab_fits["clean"]
    pred = fit.map.value(s.positions, heading=s.heading)
    np.testing.assert_allclose(s.value - pred, fit.residuals, atol=1e-6)


def test_huber_resists_outliers_least_squares_does_not(lab, lab_fits):
    dirty = lab_fits["dirty"]
    hub = lab_fits[("dirty", "huber")]
    lsq = lab_fits[("dirty", "lsq")]
    err_h = rms(hub.map.values - lab.values)
    err_l = rms(lsq.map.values - lab.values)
    assert err_h < 2.0 * SIGMA
    assert err_l > 2.0 * SIGMA
    assert err_l > 2.0 * err_h
    # Huber flags the disturbed readings (they are 20..40 sigma) and little else
    flagged = hub.outliers
    assert np.sum(flagged & dirty.disturbed) >= 0.9 * dirty.disturbed.sum()
    assert np.sum(flagged & ~dirty.disturbed) <= 0.02 * (~dirty.disturbed).sum()
    assert hub.huber is not None and lsq.huber is None
    assert 0.8 * SIGMA < hub.noise_sigma < 1.3 * SIGMA


def test_noise_free_survey_at_nodes_reproduces_the_map(smooth_map):
    s = synthetic_survey(smooth_map, sigma=0.0, rng=0)
    fit = build_map(s, cell=0.25)
    np.testing.assert_allclose(fit.map.values, smooth_map.values, atol=1e-2)
    np.testing.assert_allclose(fit.map.heading_cos, smooth_map.heading_cos, atol=1e-2)
    assert fit.noise_sigma < 1e-2
    assert fit.n_outliers == 0


def test_osqp_and_clarabel_agree(lab, lab_fits):
    dirty = lab_fits["dirty"]
    hub = lab_fits[("dirty", "huber")]
    other = build_map(dirty, solver="CLARABEL", huber=hub.huber, stderr=False)
    np.testing.assert_allclose(other.map.values, hub.map.values, atol=1e-2 * SIGMA)
    np.testing.assert_allclose(other.map.heading_sin, hub.map.heading_sin, atol=1e-2 * SIGMA)


def test_least_squares_matches_sparse_normal_equations(smooth_map):
    # cross-method: the cvxpy fit against a direct solve of the same least-squares problem
    s = synthetic_survey(smooth_map, sigma=1.0, headings_deg=(0, 120, 240), jitter=0.05, rng=2)
    sm = Smoothing(1e-2, 0.5, 0.5)
    fit = build_map(s, cell=0.25, loss="lsq", smoothing=sm, stderr=False, mask_radius=math.inf)
    grid, _ = sv.operators.make_grid(s, 0.25, None)
    prob = sv.operators.build_problem(grid, s, "cubic", True)
    a = prob.a
    lmat = prob.penalty_matrix(sm.as_tuple(), len(s))
    v = s.value - np.median(s.value)
    z = sp.linalg.spsolve((a.T @ a + lmat.T @ lmat).tocsc(), a.T @ v)
    k = grid.k
    np.testing.assert_allclose(fit.map.values.ravel(), z[:k] + np.median(s.value), atol=2e-3)
    np.testing.assert_allclose(fit.map.heading_cos.ravel(), z[k : 2 * k], atol=2e-3)
    np.testing.assert_allclose(fit.map.heading_sin.ravel(), z[2 * k :], atol=2e-3)


def _huber_problem(smooth_map, n_out=20, seed=2):
    s = synthetic_survey(smooth_map, sigma=1.0, headings_deg=(0, 120, 240), jitter=0.05, rng=seed)
    grid, _ = sv.operators.make_grid(s, 0.25, None)
    prob = sv.operators.build_problem(grid, s, "cubic", True)
    lmat = prob.penalty_matrix(Smoothing(1e-2, 0.5, 0.5).as_tuple(), len(s))
    v = s.value - np.median(s.value)
    v[np.random.default_rng(seed).choice(v.size, n_out, replace=False)] += 1e4  # gross outliers
    ref, _, _ = sv.solve.local_reference(s.x, s.y, v)
    return prob, lmat, v, v - ref


@pytest.mark.parametrize("direct", [True, False])
@pytest.mark.parametrize("threshold", [1.345, None])
def test_scipy_fit_equals_the_cvxpy_fit(smooth_map, monkeypatch, direct, threshold):
    # cross-method: magopt's conjugate-gradient Huber fit against Clarabel (interior point) on the same problem,
    # with the direct preconditioner and with the overlapping tiles (forced small so there are several)
    from magopt.maps.survey import huber

    monkeypatch.setattr(huber, "TILE_NODES", 5)
    prob, lmat, v, r0 = _huber_problem(smooth_map)
    z, iters, status = huber.huber_fit(prob, v, lmat, threshold, r0, direct=direct)
    zc, _ = sv.solve._cvx_fit(prob.a, v, lmat, threshold, "CLARABEL")
    assert status == "optimal" and (iters > 0 or (threshold is None and direct))  # lsq: the first step is exact

    def objective(zz):
        r = v - prob.a @ zz
        ar = np.abs(r)
        data = r * r if threshold is None else np.where(ar <= threshold, r * r, 2 * threshold * ar - threshold**2)
        return float(np.sum(data) + np.sum((lmat @ zz) ** 2))

    assert objective(z) <= objective(zc) * (1 + 1e-9)
    np.testing.assert_allclose(z, zc, atol=1e-3 * max(1.0, float(np.max(np.abs(zc)))))


def test_tiles_approximate_the_inverse_locally(smooth_map, monkeypatch):
    from magopt.maps.survey import huber

    monkeypatch.setattr(huber, "TILE_NODES", 6)
    prob, lmat, _, _ = _huber_problem(smooth_map)
    ltl = (lmat.T @ lmat).tocsr()
    w = np.ones(prob.a.shape[0])
    exact, gram = huber.weighted_factor(prob, ltl, w, direct=True)
    tiles, gram_free = huber.weighted_factor(prob, ltl, w, direct=False)
    b = np.random.default_rng(0).normal(size=prob.a.shape[1])
    np.testing.assert_allclose(gram_free @ b, gram @ b, rtol=1e-12, atol=1e-9)
    x, xt = exact.solve(b), tiles.solve(b)
    assert rms(xt - x) < 0.2 * rms(x)  # restricted additive Schwarz: close, not exact
    assert float(b @ tiles.precondition(b)) > 0


def test_scattered_readings_without_heading(smooth_map):
    rng = np.random.default_rng(4)
    pos = np.column_stack([rng.uniform(0, 4, 1500), rng.uniform(0, 3, 1500)])
    s = synthetic_survey(smooth_map, nodes=pos, headings_deg=None, sigma=0.5, rng=5)
    assert not s.has_heading
    fit = build_map(s, cell=0.25, stderr=False)
    assert not fit.map.has_heading_model
    assert rms(node_error(fit.map, smooth_map)) < 2 * 0.5


def test_mixed_headings_fit_heading_from_those_that_have_one(smooth_map):
    # a heading-tagged survey plus readings from a sensor without heading (and without heading effect)
    tagged = synthetic_survey(smooth_map, sigma=0.5, rng=6)
    rng = np.random.default_rng(7)
    pos = np.column_stack([rng.uniform(0, 4, 400), rng.uniform(0, 3, 400)])
    plain = synthetic_survey(smooth_map, nodes=pos, headings_deg=None, sigma=0.5, rng=8)
    mixed = Survey(
        np.concatenate([tagged.x, plain.x]),
        np.concatenate([tagged.y, plain.y]),
        np.concatenate([tagged.value, plain.value]),
        heading=np.concatenate([tagged.heading, np.full(len(plain), np.nan)]),
    )
    fit = build_map(mixed, cell=0.25, stderr=False)
    assert fit.map.has_heading_model
    assert rms(fit.map.heading_cos - smooth_map.heading_cos) < 0.5
    assert rms(fit.map.heading_sin - smooth_map.heading_sin) < 0.5
    assert rms(fit.map.values - smooth_map.values) < 0.5
    # readings without heading are predicted without the heading effect (10..18 nT here); off the nodes the
    # map's spline and the fit's cubic convolution differ slightly
    known = mixed.heading_known
    assert known.sum() == len(tagged)
    pred = fit.map.value(mixed.positions[~known])
    np.testing.assert_allclose(mixed.value[~known] - pred, fit.residuals[~known], atol=0.5)
    assert rms(fit.residuals[~known]) < 1.0
    # heading_model=False ignores the headings
    assert not build_map(tagged, cell=0.25, stderr=False, heading_model=False).map.has_heading_model


# ------------------------------------------------------------------------------------ standard errors
def test_stderr_known_answer_for_four_headings(smooth_map):
    # readings at every node at 0/90/180/270 deg and (almost) no smoothing: m is the mean of four
    # readings (sigma / 2) and a, b are half-differences of two (sigma / sqrt 2)
    s = synthetic_survey(smooth_map, sigma=2.0, rng=7)
    fit = build_map(s, cell=0.25, loss="lsq", smoothing=Smoothing(1e-8, 1e-8, 1e-8))
    se = fit.stderr / fit.noise_sigma
    np.testing.assert_allclose(se, 0.5, rtol=1e-3)
    np.testing.assert_allclose(fit.heading_stderr / fit.noise_sigma, 1 / math.sqrt(2), rtol=1e-3)


def test_stderr_matches_monte_carlo(smooth_map):
    rng = np.random.default_rng(8)
    pos = np.column_stack([rng.uniform(0, 4, 300), rng.uniform(0, 3, 300)])
    sm = Smoothing(1e-2, 1.0, 1.0)
    values, ses = [], []
    for k in range(24):
        s = synthetic_survey(smooth_map, nodes=pos, headings_deg=(0, 120, 240), sigma=2.0, rng=100 + k)
        f = build_map(s, cell=0.25, loss="lsq", smoothing=sm, mask_radius=math.inf, holdout=False)
        values.append(f.map.values)
        ses.append(f.stderr)
    ratio = np.median(np.mean(ses, axis=0) / np.std(values, axis=0, ddof=1))
    assert 0.85 < ratio < 1.15


# --------------------------------------------------------------------------------------------- mask
def test_cells_without_readings_are_outside(smooth_map):
    s = synthetic_survey(smooth_map, sigma=0.5, rng=9)
    hole = (s.x > 1.4) & (s.x < 2.6) & (s.y > 1.0) & (s.y < 2.0)
    fit = build_map(s.subset(~hole), cell=0.25, stderr=False, mask_radius=0.3)
    m = fit.map
    assert not m.contains([[2.0, 1.5]])[0]
    assert m.contains([[0.5, 0.5], [3.5, 2.5]]).all()
    with pytest.raises(mo.errors.OutsideMapError):
        m.value([[2.0, 1.5]])
    assert np.isnan(m.value([[2.0, 1.5]], outside="nan")[0])
    assert np.isnan(m.value([[2.0, 1.5]], heading=[0.3], outside="nan")[0])
    # the masked nodes are those farther than the radius from every reading
    gx, gy = np.meshgrid(m.x, m.y)
    far = (gx > 1.5 + 0.3) & (gx < 2.5 - 0.3) & (gy > 1.0 + 0.3) & (gy < 2.0 - 0.3)
    assert not m.valid[far].any()
    assert m.valid[~((gx > 1.4) & (gx < 2.6) & (gy > 1.0) & (gy < 2.0))].all()
    # and the saved file keeps them outside
    assert m.attrs["n_masked_nodes"] == int((~m.valid).sum())
    # the default radius (1.5 cells for a survey at every node) masks the hole too
    default = build_map(s.subset(~hole), cell=0.25, stderr=False)
    assert default.mask_radius == pytest.approx(0.375)
    assert not default.map.contains([[2.0, 1.5]])[0]


def test_extent_crops_the_survey(smooth_map):
    s = synthetic_survey(smooth_map, sigma=0.5, rng=22)
    fit = build_map(s, cell=0.25, extent=((1.0, 3.0), (0.5, 2.5)), stderr=False)
    assert fit.map.bounds == ((1.0, 3.0), (0.5, 2.5))
    inside = (s.x >= 1.0) & (s.x <= 3.0) & (s.y >= 0.5) & (s.y <= 2.5)
    assert fit.n_readings == int(inside.sum()) and fit.n_dropped == len(s) - fit.n_readings
    assert rms(node_error(fit.map, smooth_map)) < 0.5


def test_default_mask_radius_bridges_survey_lines(smooth_map):
    # survey lines 1 m apart, readings every 0.1 m along them, cell 0.25 m: the gaps between lines are
    # regular, not holes, and stay inside the map
    xs = np.arange(0.0, 4.0001, 0.1)
    lines = [np.column_stack([xs, np.full(xs.size, yl)]) for yl in (0.0, 1.0, 2.0, 3.0)]
    s = synthetic_survey(smooth_map, nodes=np.vstack(lines), headings_deg=None, sigma=0.1, rng=10)
    fit = build_map(s, cell=0.25, stderr=False)
    assert fit.mask_radius >= 0.5
    assert fit.map.contains([[2.0, 0.5], [1.0, 2.5]]).all()


# ----------------------------------------------------------------------------------------- compare
def test_compare_self_and_scaled(lab):
    c = compare(lab, lab)
    assert c.mean_abs_diff == 0.0 and c.mean_rel_diff == 0.0 and c.rms_diff == 0.0
    assert c.n_points == lab.values.size
    scaled = mo.MagneticMap.from_grid(lab.x, lab.y, 1.03 * lab.values)
    c = compare(lab, scaled)
    assert c.mean_rel_diff == pytest.approx(0.03, rel=1e-9)
    assert c.mean_abs_diff == pytest.approx(0.03 * np.mean(np.abs(lab.values)), rel=1e-9)
    assert c.rms_diff == pytest.approx(0.03 * rms(lab.values), rel=1e-9)
    np.testing.assert_allclose(c.difference, 0.03 * lab.values, atol=1e-9)
    assert c.heading_rms_diff is None  # the scaled copy has no heading model


def test_compare_common_extent_and_mask(lab):
    x, y = lab.x, lab.y
    sub = mo.MagneticMap.from_grid(x[4:], y[2:], lab.values[2:, 4:] + 10.0)
    c = compare(lab, sub)
    assert c.x[0] == pytest.approx(x[4]) and c.y[0] == pytest.approx(y[2])
    assert c.bias == pytest.approx(10.0, abs=1e-9)
    assert c.n_points == (x.size - 4) * (y.size - 2)
    far = mo.MagneticMap.from_grid(x + 100.0, y, lab.values)
    with pytest.raises(MapError, match="do not overlap"):
        compare(lab, far)


def test_survey_repeatability_figure(lab):
    # two independent surveys of the same lab agree to a small fraction of the anomaly
    a = build_map(synthetic_survey(lab, sigma=SIGMA, rng=11), stderr=False).map
    b = build_map(synthetic_survey(lab, sigma=SIGMA, rng=12), stderr=False).map
    c = compare(a, b)
    assert 0.0 < c.mean_rel_diff < 0.03
    assert c.rms_diff < 2.0 * SIGMA
    assert c.heading_rms_diff is not None and c.heading_rms_diff < SIGMA


# ------------------------------------------------------------------------------------- cross-validation
def test_cross_validation_picks_smoothing_for_noisy_scattered_data(smooth_map):
    # one reading per position, noisy: cv must prefer more smoothing than the near-interpolating default
    rng = np.random.default_rng(13)
    pos = np.column_stack([rng.uniform(0, 4, 600), rng.uniform(0, 3, 600)])
    s = synthetic_survey(smooth_map, nodes=pos, headings_deg=None, sigma=8.0, rng=14)
    fit = build_map(s, cell=0.25, smoothing="cv", cv_grid=(1.0, 1e2, 1e4), cv_folds=3, stderr=False)
    assert fit.cv_scores is not None and len(fit.cv_scores) == 3
    best = min(fit.cv_scores, key=lambda c: c.score)
    assert fit.smoothing == best.smoothing
    assert fit.smoothing.m > Smoothing().m
    fixed = build_map(s, cell=0.25, smoothing=Smoothing(), stderr=False)
    assert rms(node_error(fit.map, smooth_map)) < 0.7 * rms(node_error(fixed.map, smooth_map))
    # scattered readings: the default ("auto") cross-validates too
    default = build_map(s, cell=0.25, stderr=False)
    assert default.cv_scores is not None and default.map.attrs["smoothing_chosen_by"] == "cross-validation"
    assert fit.map.attrs["smoothing_chosen_by"] == "cross-validation"


# ---------------------------------------------------------------------------------- scale invariance
def test_same_weights_same_fit_at_any_scale(smooth_map):
    # the lab survey, stretched from 0.25 m to 500 m cells and with values x1000: the fit is the same
    s = synthetic_survey(smooth_map, sigma=0.5, outlier_fraction=0.03, rng=15)
    f1 = build_map(s, cell=0.25, stderr=False)
    k = 2000.0
    big = Survey(s.x * k - 3e5, s.y * k + 7e6, 1000.0 * s.value + 5e4, heading=s.heading)
    f2 = build_map(big, cell=0.25 * k, stderr=False)
    np.testing.assert_allclose((f2.map.values - 5e4) / 1000.0, f1.map.values, atol=2e-3)
    np.testing.assert_allclose(f2.map.heading_cos / 1000.0, f1.map.heading_cos, atol=2e-3)
    assert f2.noise_sigma == pytest.approx(1000.0 * f1.noise_sigma, rel=1e-3)
    np.testing.assert_array_equal(f1.outliers, f2.outliers)
    np.testing.assert_array_equal(f1.map.valid, f2.map.valid)


# --------------------------------------------------------------------------------- provenance and I/O
def test_provenance_and_netcdf_roundtrip(smooth_map, tmp_path):
    s = synthetic_survey(smooth_map, sigma=0.5, outlier_fraction=0.02, rng=16)
    fit = build_map(s, cell=0.25, stderr=False)
    path = fit.map.save(tmp_path / "fit.nc")
    back = mo.MagneticMap.load(path)
    attrs = back.attrs
    for key in ("n_readings", "cell_m", "smoothing_m", "smoothing_a", "smoothing_b", "huber_nT", "solver",
                "residual_rms_nT", "noise_sigma_nT", "n_outliers", "magopt_version", "history"):  # fmt: skip
        assert key in attrs, key
    assert attrs["n_readings"] == len(s)
    assert attrs["n_outliers"] == fit.n_outliers
    assert back.has_heading_model
    np.testing.assert_allclose(back.values, fit.map.values)
    assert "readings:" in fit.summary() and "outliers:" in fit.summary()


def test_build_is_reproducible(smooth_map):
    s = synthetic_survey(smooth_map, sigma=0.5, rng=17)
    a = build_map(s, cell=0.25)
    b = build_map(s, cell=0.25)
    np.testing.assert_array_equal(a.map.values, b.map.values)
    assert a.noise_sigma == b.noise_sigma


def test_csv_roundtrip(smooth_map, tmp_path):
    s = synthetic_survey(smooth_map, sigma=0.5, rng=18)
    h = s.heading.copy()
    h[5] = np.nan
    s = Survey(s.x, s.y, s.value, heading=h)
    back = Survey.read_csv(s.write_csv(tmp_path / "s.csv"))
    np.testing.assert_array_equal(back.x, s.x)
    np.testing.assert_array_equal(back.value, s.value)
    np.testing.assert_allclose(back.heading, s.heading, atol=1e-12)
    assert np.isnan(back.heading[5])
    plain = Survey(s.x, s.y, s.value)
    assert not Survey.read_csv(plain.write_csv(tmp_path / "p.csv")).has_heading


# ------------------------------------------------------------------------------------- bad input
def _write(tmp_path, text, name="s.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("x,y,value\n0,0,1\n1,0\n", r"line 3: expected 3 fields"),
        ("x,y,heading_deg,value\n0,0,0,1\n1,0,abc,2\n", r"line 3: field 'heading_deg' = 'abc' is not a number"),
        ("x,y,value\n0,0,1\n\n1,0,nan\n", r"line 4: field 'value' = 'nan' is not finite"),
        ("x,y,value\n0,0,1\n1,0,inf\n", r"line 3: field 'value' = 'inf' is not finite"),
        ("x,y,value\n0,,1\n", r"line 2: field 'y' is empty"),
        ("x,y,y,value\n0,0,0,1\n", r"line 1: header repeats column 'y'"),
        ("x,y,value\n0,0,1\nx,y,value\n1,1,2\n", r"line 3: the header is repeated"),
        ("x,y,heading,value\n0,0,0,1\n", r"unknown column.*heading_deg"),
        ("x,value\n0,1\n", r"lacks column\(s\) \['y'\]"),
        ("", r"is empty"),
        ("x,y,value\n", r"no readings"),
    ],
)
def test_malformed_csv_names_the_problem(tmp_path, text, match):
    with pytest.raises(SurveyError, match=match):
        Survey.read_csv(_write(tmp_path, text))


def test_missing_survey_file(tmp_path):
    with pytest.raises(SurveyError, match="does not exist"):
        Survey.read_csv(tmp_path / "nope.csv")


def test_too_few_or_degenerate_readings():
    with pytest.raises(SurveyError, match="at least 10"):
        build_map(Survey([0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 2.0, 3.0]), cell=0.1)
    with pytest.raises(SurveyError, match="one point"):
        build_map(Survey(np.ones(50), np.ones(50), np.arange(50.0)))
    with pytest.raises(SurveyError, match="one line"):
        t = np.linspace(0, 1, 50)
        build_map(Survey(t, 2 * t, np.arange(50.0)), cell=0.1)
    rng = np.random.default_rng(0)
    s = Survey(rng.uniform(0, 1, 40), rng.uniform(0, 1, 40), rng.normal(size=40))
    with pytest.raises(SurveyError, match="at least 4 nodes"):
        build_map(s, cell=0.5)


def test_headings_that_cannot_determine_the_model(smooth_map):
    s = synthetic_survey(smooth_map, headings_deg=(0.0, 180.0), sigma=0.5, rng=19)
    with pytest.raises(SurveyError, match="heading_model=False"):
        build_map(s, cell=0.25)
    assert not build_map(s, cell=0.25, heading_model=False, stderr=False).map.has_heading_model


def test_bad_options(smooth_map):
    s = synthetic_survey(smooth_map, sigma=0.5, rng=20)
    with pytest.raises(MagoptError, match="loss"):
        build_map(s, loss="l1")
    with pytest.raises(MagoptError, match="solver"):
        build_map(s, solver="MOSEK")
    with pytest.raises(MagoptError, match="smoothing"):
        build_map(s, smoothing=-1.0)
    with pytest.raises(MagoptError, match="huber"):
        build_map(s, huber=0.0)
    with pytest.raises(MagoptError, match="cell"):
        build_map(s, cell=float("nan"))
    with pytest.raises(SurveyError, match="not finite at reading 1"):
        Survey([0.0, np.nan], [0.0, 0.0], [1.0, 2.0])


# ------------------------------------------------------------------------------------------- synthetic
def test_synthetic_survey_reads_the_map(smooth_map):
    s = synthetic_survey(smooth_map, sigma=0.0, rng=0)
    assert len(s) == 4 * smooth_map.values.size
    np.testing.assert_allclose(s.value, smooth_map.value(s.positions, heading=s.heading), atol=1e-9)
    d = synthetic_survey(smooth_map, sigma=1.0, outlier_fraction=0.1, rng=0)
    assert d.disturbed.sum() == round(0.1 * len(d))
    big = np.abs(d.value - smooth_map.value(d.positions, heading=d.heading))
    assert big[d.disturbed].min() >= 20.0 - 5.0
    again = synthetic_survey(smooth_map, sigma=1.0, outlier_fraction=0.1, rng=0)
    np.testing.assert_array_equal(d.value, again.value)


# -------------------------------------------------------------------------------------------------- CLI
def _run(argv):
    # through the real `magopt` command: `magopt map <argv>`
    from magopt.cli.app import main

    return main(["map", *argv])


def test_cli_build_and_compare(smooth_map, tmp_path, capsys):
    s = synthetic_survey(smooth_map, sigma=0.5, outlier_fraction=0.02, rng=21)
    csv_path = s.write_csv(tmp_path / "survey.csv")
    out = tmp_path / "map.nc"
    assert _run(["build", str(csv_path), "-o", str(out), "--cell", "0.25", "--no-stderr"]) == 0
    text = capsys.readouterr().out
    assert "outliers:" in text and "noise:" in text
    built = mo.MagneticMap.load(out)
    assert built.has_heading_model and built.attrs["survey_source"] == str(csv_path)
    smooth_map.save(tmp_path / "truth.nc")
    assert _run(["compare", str(tmp_path / "truth.nc"), str(out), "--diff", str(tmp_path / "d.nc")]) == 0
    text = capsys.readouterr().out
    assert "mean relative diff" in text and (tmp_path / "d.nc").exists()


@pytest.mark.parametrize(
    ("argv_tail", "content", "match"),
    [
        ([], "x,y,value\n0,0,1\n1,0\n", "line 3"),
        ([], None, "does not exist"),
        (["--cell", "-1"], "x,y,value\n0,0,1\n", "--cell"),
        ([], "x,y,value\n0,0,1\n1,1,2\n0,1,3\n", "at least 10"),
        (["--smoothing", "abc"], "x,y,value\n0,0,1\n", "--smoothing"),
    ],
)
def test_cli_bad_input_exit_2_one_line(tmp_path, capsys, argv_tail, content, match):
    csv_path = tmp_path / "s.csv"
    if content is not None:
        csv_path.write_text(content)
    code = _run(["build", str(csv_path), "-o", str(tmp_path / "m.nc"), *argv_tail])
    err = capsys.readouterr().err
    assert code == 2
    assert match in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


def test_cli_compare_bad_input(tmp_path, capsys):
    assert _run(["compare", str(tmp_path / "a.nc"), "lab"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "a.nc" in err
