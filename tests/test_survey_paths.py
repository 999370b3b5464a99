"""Tests of trajectory-aware survey fitting: paths in a log, leak-free folds, the robust pilot, spikes, map std."""

from __future__ import annotations

import numpy as np
import pytest

import magopt as mo
from magopt.errors import MapError, SurveyError
from magopt.maps.survey import Smoothing, Survey, build_map, corridor_log, indoor_field, synthetic_survey
from magopt.maps.survey.paths import cv_folds, path_info


def rms(a):
    return float(np.sqrt(np.mean(np.square(a))))


@pytest.fixture(scope="module")
def small_field():
    """A 4 m x 3 m indoor-like field: 45 uT with sharp disturbances."""
    return indoor_field(width=4.0, height=3.0, cell=0.05, sources=6, rng=3)


@pytest.fixture(scope="module")
def log(small_field):
    return corridor_log(small_field, runs=5, step=0.02, rng=4)


def _spike_survey(spike):
    gen = np.random.default_rng(0)
    x, y = gen.uniform(0, 5, 400), gen.uniform(0, 4, 400)
    v = 100 * np.sin(x) + 50 * y + gen.normal(0, 5, 400)
    if spike is None:
        return Survey(x, y, v)
    return Survey(np.append(x, 2.5), np.append(y, 2.0), np.append(v, spike))


# ------------------------------------------------------------------------------------------ robustness
@pytest.mark.parametrize("spike", [1e3, -1e6, 1e12, 1e100])
def test_one_spike_of_any_size_moves_the_map_less_than_three_sigmas(spike):
    clean = build_map(_spike_survey(None), cell=0.5, stderr=False, holdout=False, smoothing=Smoothing(1e-2, 1, 1))
    dirty = build_map(_spike_survey(spike), cell=0.5, stderr=False, holdout=False, smoothing=Smoothing(1e-2, 1, 1))
    assert np.max(np.abs(dirty.map.values - clean.map.values)) < 3 * 5.0
    # the noise scale comes from a robust pilot: the spike does not inflate it
    assert abs(dirty.noise_sigma / clean.noise_sigma - 1) < 0.1
    assert 3.5 < clean.noise_sigma < 6.5
    assert dirty.outliers[-1] and dirty.n_outliers <= clean.n_outliers + 1


def test_one_spike_with_default_smoothing():
    clean = build_map(_spike_survey(None), cell=0.5, stderr=False)
    dirty = build_map(_spike_survey(1e12), cell=0.5, stderr=False)
    assert np.max(np.abs(dirty.map.values - clean.map.values)) < 3 * 5.0
    gx, gy = np.meshgrid(dirty.map.x, dirty.map.y)
    truth = 100 * np.sin(gx) + 50 * gy
    assert np.max(np.abs(dirty.map.values - truth)[dirty.map.valid]) < 30.0


def test_value_beyond_float_range_is_a_survey_error():
    with pytest.raises(SurveyError, match=r"reading 400 .* not a field reading"):
        build_map(_spike_survey(1e252), cell=0.5)


# ------------------------------------------------------------------------------------------ paths
def test_path_info_of_a_log(log):
    info = path_info(log)
    assert info.source == "line" and info.along_paths
    assert info.d_along == pytest.approx(0.02, rel=0.05)
    # five runs spread over a 0.3 m band, crossing each other: readings of other runs are about a step away
    assert 0.005 < info.d_across < 0.3
    assert info.block >= 25 * info.d_along
    # time alone finds the same runs (60 s between them); the reading order alone as well
    t_only = Survey(log.x, log.y, log.value, time=log.time)
    assert path_info(t_only).source == "time" and path_info(t_only).along_paths
    plain = Survey(log.x, log.y, log.value)
    assert path_info(plain).source == "order" and path_info(plain).along_paths
    # shuffled readings without line or time carry no path order: spatial blocks
    perm = np.random.default_rng(0).permutation(len(log))
    assert path_info(plain.subset(perm)).source == "none"


def test_a_survey_at_nodes_is_not_a_trajectory(small_field):
    coarse = mo.MagneticMap.from_grid(small_field.x[::5], small_field.y[::5], small_field.values[::5, ::5])
    s = synthetic_survey(coarse, sigma=5.0, rng=1)
    info = path_info(s)
    assert not info.along_paths
    fit = build_map(s, stderr=False, holdout=False)
    assert fit.map.attrs["smoothing_chosen_by"] == "default (survey at lattice nodes)"
    assert fit.cell == pytest.approx(0.25)


def test_folds_do_not_leak_along_a_path(log):
    from scipy.spatial import cKDTree

    info = path_info(log)
    gen = np.random.default_rng(0)
    folds, kind = cv_folds(log, info, 5, gen)
    assert "path segments" in kind
    random = gen.permutation(len(log)) % 5
    # distance along its own run from a held-out reading to the nearest training reading of that run
    for name, f, lo, hi in (("blocked", folds, 5 * info.d_along, np.inf), ("random", random, 0, 1.5 * info.d_along)):
        gaps = []
        for run in range(5):
            on = log.line == run
            for k in range(5):
                held, train = on & (f == k), on & (f != k)
                if held.any() and train.any():
                    gaps.append(np.median(cKDTree(log.positions[train]).query(log.positions[held])[0]))
        assert lo <= np.median(gaps) <= hi, name


def test_a_grid_survey_holds_out_whole_nodes_and_lanes_on_a_lattice_do_not(small_field):
    from magopt.maps.survey.paths import filled_lattice

    coarse = mo.MagneticMap.from_grid(small_field.x[::5], small_field.y[::5], small_field.values[::5, ::5])
    grid_s = synthetic_survey(coarse, sigma=5.0, rng=1)  # four headings per node
    folds, kind = cv_folds(grid_s, path_info(grid_s), 5, np.random.default_rng(0))
    assert kind == "survey nodes"
    _, node = np.unique(grid_s.positions, axis=0, return_inverse=True)
    node = np.asarray(node).ravel()
    assert all(np.unique(folds[node == j]).size == 1 for j in range(node.max() + 1))  # headings do not leak
    assert filled_lattice(grid_s.positions, 0.25)
    # two lanes on the same 0.25 m lattice: a lattice, but not one covering an area
    x = np.arange(0.0, 4.01, 0.25)
    lanes = np.concatenate([np.column_stack([x, np.full_like(x, y)]) for y in (0.5, 2.0)])
    lane_s = Survey(lanes[:, 0], lanes[:, 1], small_field.value(lanes))
    info = path_info(lane_s)
    assert info.lattice and not filled_lattice(lane_s.positions, info.d_along)
    assert cv_folds(lane_s, info, 2, np.random.default_rng(0))[1] != "survey nodes"


def test_error_model_grows_with_distance_and_is_opt_in(log):
    from magopt.maps.survey.error import fit_error_model

    gen = np.random.default_rng(0)
    d = gen.uniform(0.0, 1.0, 4000)
    r = gen.normal(0.0, np.sqrt(5.0**2 + (100.0 * d) ** 2))
    r[:40] = 1e6  # outliers do not inflate it
    model = fit_error_model(d, r, 5.0)
    assert model is not None and np.all(np.diff(model.bias_std) >= 0)
    np.testing.assert_allclose(model(np.array([0.5, 0.85])), [50.0, 85.0], rtol=0.25)
    assert fit_error_model(d[:10], r[:10], 5.0) is None
    part = log.subset(log.line < 3)
    plain = build_map(part, smoothing=Smoothing(1e-2, 1, 1))
    assert plain.error_model is not None and "not in map.std" in plain.summary()
    np.testing.assert_array_equal(plain.map.std[plain.map.valid], plain.stderr[plain.map.valid])
    biased = build_map(part, smoothing=Smoothing(1e-2, 1, 1), std_bias=True)
    v = biased.map.valid
    assert np.all(biased.map.std[v] >= biased.stderr[v]) and np.any(biased.map.std[v] > 1.5 * biased.stderr[v])
    assert "smoothing bias" in biased.map.attrs["std_includes"]


def test_default_cell_of_a_log_follows_the_path_spacing(log):
    info = path_info(log)
    fit = build_map(log, stderr=False, holdout=False, smoothing=Smoothing(1e-2, 1, 1))
    assert fit.cell == pytest.approx(float(f"{max(0.5 * info.d_across, 2 * info.d_along):.2g}"))
    assert fit.cell >= 1.9 * info.d_along
    # the node rule of a survey at nodes would give a cell of about one reading step
    assert fit.cell > 1.5 * float(np.median(np.hypot(np.diff(log.x), np.diff(log.y))))


def test_holdout_error_predicts_the_error_on_a_new_run(small_field, log):
    train = log.subset(log.line < 4)
    test = log.subset(log.line == 4)
    fit = build_map(train, stderr=False, smoothing=Smoothing(0.1, 300.0, 300.0))
    assert fit.holdout is not None and "path segments" in fit.holdout.kind
    pred = fit.map.value(test.positions, outside="nan")
    ok = np.isfinite(pred)
    actual = 1.4826 * np.median(np.abs(pred[ok] - test.value[ok] - np.median(pred[ok] - test.value[ok])))
    assert 0.5 < fit.holdout.robust_rms / actual < 2.0


@pytest.mark.slow
def test_cv_is_never_worse_than_the_default_on_held_out_data(small_field):
    """Several surveys (a log, scattered readings, readings at nodes): cv within 2 % of the default or better.

    At lattice nodes with 2 % outliers this failed while cross-validation held out blocks of nodes (it chose
    the heaviest weight: RMS 747 vs 399 nT between the nodes); it holds out whole nodes now.
    """
    coarse = mo.MagneticMap.from_grid(small_field.x[::5], small_field.y[::5], small_field.values[::5, ::5])
    gen = np.random.default_rng(5)
    pos = np.column_stack([gen.uniform(0, 4, 1200), gen.uniform(0, 3, 1200)])
    logs = [corridor_log(small_field, runs=5, step=0.02, rng=10 + k) for k in range(2)]
    surveys = [(lg.subset(lg.line < 4), lg.subset(lg.line == 4).positions) for lg in logs] + [
        (synthetic_survey(small_field, nodes=pos, headings_deg=None, sigma=40.0, rng=6), pos[::7] + 0.03),
        (synthetic_survey(coarse, headings_deg=None, sigma=40.0, outlier_fraction=0.02, rng=7), pos[::7]),
    ]
    for train, q in surveys:
        truth = small_field.value(q, outside="clamp")
        errs = {}
        for name, sm in (("default", "auto"), ("cv", "cv")):
            m = build_map(train, smoothing=sm, stderr=False, holdout=False).map
            p = m.value(q, outside="nan")
            errs[name] = p - truth
        ok = np.isfinite(errs["default"]) & np.isfinite(errs["cv"])
        assert ok.mean() > 0.8
        assert rms(errs["cv"][ok]) <= 1.02 * rms(errs["default"][ok])


def test_default_on_a_log_cross_validates_and_beats_the_node_weights(small_field, log):
    train, test = log.subset(log.line < 4), log.subset(log.line == 4)
    truth = small_field.value(test.positions)
    auto = build_map(train, stderr=False, holdout=False, cv_grid=(1e-2, 1.0, 1e2, 1e4))
    fixed = build_map(train, stderr=False, holdout=False, smoothing=Smoothing())
    assert auto.cv_scores is not None and auto.smoothing != Smoothing()
    e_auto = auto.map.value(test.positions, outside="nan") - truth
    e_fixed = fixed.map.value(test.positions, outside="nan") - truth
    ok = np.isfinite(e_auto) & np.isfinite(e_fixed)
    assert rms(e_auto[ok]) < 0.5 * rms(e_fixed[ok])


# ------------------------------------------------------------------------------------------ map std
def test_build_map_stores_its_standard_errors_in_the_map(tmp_path, log):
    fit = build_map(log.subset(log.line < 2), stderr=True, holdout=False, smoothing=Smoothing(1e-2, 1, 1))
    m = fit.map
    assert m.has_std
    np.testing.assert_array_equal(m.std[m.valid], fit.stderr[m.valid])
    gx, gy = np.meshgrid(m.x, m.y)
    nodes = np.column_stack([gx[m.valid], gy[m.valid]])
    inside = m.contains(nodes)
    np.testing.assert_allclose(m.value_std(nodes[inside]), fit.stderr[m.valid][inside], rtol=1e-12)
    q = log.positions[:50]
    assert np.all(m.value_std(q, outside="nan")[np.isfinite(m.value(q, outside="nan"))] > 0)
    for suffix in (".nc", ".npz", ".csv"):
        back = mo.MagneticMap.load(m.save(tmp_path / f"m{suffix}"))
        np.testing.assert_allclose(back.std[m.valid], m.std[m.valid], rtol=1e-12)
    with pytest.raises(MapError, match="has_std"):
        mo.MagneticMap.from_grid(m.x, m.y, np.zeros(m.shape)).value_std([[m.x[1], m.y[1]]])
    with pytest.raises(MapError, match=r">= 0"):
        mo.MagneticMap.from_grid(m.x, m.y, np.zeros(m.shape), std=-np.ones(m.shape))


# ------------------------------------------------------------------------------------------ CSV
def test_csv_with_line_and_time_and_headerless(tmp_path, log):
    part = log.subset(np.arange(0, len(log), 50))
    back = Survey.read_csv(part.write_csv(tmp_path / "log.csv"))
    np.testing.assert_array_equal(back.line, part.line)
    np.testing.assert_array_equal(back.time, part.time)
    np.testing.assert_array_equal(back.value, part.value)
    p = tmp_path / "plain.csv"
    rows = zip(part.x.tolist(), part.y.tolist(), part.value.tolist(), strict=True)
    p.write_text("".join(f"{x!r},{y!r},{v!r}\n" for x, y, v in rows))
    plain = Survey.read_csv(p)
    np.testing.assert_array_equal(plain.value, part.value)
    assert plain.line is None and not plain.has_heading
    (tmp_path / "t.csv").write_text("x,y,value,track\n0,0,1,0\n1,0,2,0.5\n")
    with pytest.raises(SurveyError, match="integer path ids"):
        Survey.read_csv(tmp_path / "t.csv")
    (tmp_path / "h.csv").write_text("0,0,1\n1,0,x\n")
    with pytest.raises(SurveyError, match=r"line 2: field 'value' = 'x' is not a number"):
        Survey.read_csv(tmp_path / "h.csv")
    (tmp_path / "w.csv").write_text("0,0,1,2,3\n")
    with pytest.raises(SurveyError, match="without a header must have 3 columns"):
        Survey.read_csv(tmp_path / "w.csv")


def test_cli_build_prints_the_expected_error(tmp_path, capsys, log):
    from magopt.cli import main

    path = log.subset(np.arange(0, len(log), 3)).write_csv(tmp_path / "log.csv")
    argv = ["map", "build", str(path), "-o", str(tmp_path / "m.nc"), "--no-stderr", "--smoothing", "0.1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "expected error on a new path: RMS" in out and "path segments" in out
    assert mo.MagneticMap.load(tmp_path / "m.nc").attrs["cv_rms_nT"] > 0
