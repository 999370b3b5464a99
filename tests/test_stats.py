import math

import numpy as np
import pytest
import xarray as xr
from scipy import stats as sps

from magopt.errors import InvalidInputError
from magopt.experiments.stats import (
    common_window,
    interval,
    mean_ci,
    paired_differences,
    paired_test,
    summary_table,
    windowed_summary,
)


# ---------------------------------------------------------------------------- mean_ci
def test_mean_ci_matches_scipy_t_interval():
    x = np.array([2.1, 3.4, 1.9, 5.0, 4.2, 3.3, 2.8])
    ci = mean_ci(x, confidence=0.95)
    lo, hi = sps.t.interval(0.95, x.size - 1, loc=x.mean(), scale=sps.sem(x))
    assert float(ci.mean) == pytest.approx(x.mean(), rel=1e-14)
    assert float(ci.low) == pytest.approx(lo, rel=1e-12)
    assert float(ci.high) == pytest.approx(hi, rel=1e-12)
    assert float(ci.std) == pytest.approx(x.std(ddof=1), rel=1e-12)
    assert int(ci.n) == x.size
    ci90 = mean_ci(x, confidence=0.9)
    assert float(ci90.half_width) < float(ci.half_width)


def test_mean_ci_axis_nan_and_small_n():
    a = np.array([[1.0, 2.0, 3.0, np.nan], [4.0, np.nan, np.nan, np.nan], [np.nan] * 4])
    ci = mean_ci(a, axis=1)
    assert ci.n.tolist() == [3, 1, 0]
    assert ci.mean[0] == pytest.approx(2.0)
    assert ci.mean[1] == 4.0 and math.isnan(ci.mean[2])
    # one value: a mean but no interval; none: nothing
    assert math.isnan(ci.half_width[1]) and math.isnan(ci.low[1]) and math.isnan(ci.half_width[2])
    # same along axis 0 of the transpose
    ct = mean_ci(a.T, axis=0)
    np.testing.assert_array_equal(ct.n, ci.n)
    np.testing.assert_allclose(ct.half_width[0], ci.half_width[0])


def test_mean_ci_covers_the_true_mean_95_percent_of_the_time():
    # t-intervals from samples of 5 cover the true mean 95 % of the time; a normal (z) interval would give ~88 %
    rng = np.random.default_rng(7)
    x = rng.normal(3.0, 2.0, size=(4000, 5))
    ci = mean_ci(x, axis=1)
    cover = np.mean((ci.low <= 3.0) & (3.0 <= ci.high))
    assert abs(cover - 0.95) < 0.012


@pytest.mark.parametrize("c", [0.0, 1.0, 1.5, -0.1, True, "0.95"])
def test_mean_ci_rejects_bad_confidence(c):
    with pytest.raises(InvalidInputError, match="confidence"):
        mean_ci([1.0, 2.0, 3.0], confidence=c)


def test_interval_on_dataarray_matches_mean_ci():
    rng = np.random.default_rng(1)
    da = xr.DataArray(rng.normal(size=(2, 3, 6)), dims=("planner", "ratio", "run"),
                      coords={"planner": ["a", "b"], "ratio": [0.0, 1.0, 2.0]}, attrs={"units": "m2"})
    out = interval(da)
    assert out["mean"].dims == ("planner", "ratio")
    ref = mean_ci(da.values, axis=-1)
    np.testing.assert_allclose(out["half_width"].values, ref.half_width)
    np.testing.assert_array_equal(out["n"].values, 6)
    assert out["mean"].attrs["units"] == "m2"
    # along another dim
    out2 = interval(da, dim="ratio")
    np.testing.assert_allclose(out2["mean"].values, da.values.mean(axis=1))
    with pytest.raises(InvalidInputError, match="seed"):
        interval(da, dim="seed")


# ---------------------------------------------------------------------------- paired tests
def test_paired_test_matches_scipy():
    rng = np.random.default_rng(3)
    b = rng.normal(1.0, 0.3, 12)
    a = b + rng.normal(-0.2, 0.1, 12)
    res = paired_test(a, b)
    t = sps.ttest_rel(a, b)
    w = sps.wilcoxon(a - b)
    assert res.n == 12
    assert res.mean_difference == pytest.approx(np.mean(a - b), rel=1e-12)
    assert res.t_statistic == pytest.approx(t.statistic, rel=1e-12)
    assert res.t_pvalue == pytest.approx(t.pvalue, rel=1e-12)
    assert res.wilcoxon_statistic == pytest.approx(w.statistic)
    assert res.wilcoxon_pvalue == pytest.approx(w.pvalue, rel=1e-12)
    ci = mean_ci(a - b)
    assert (res.low, res.high) == pytest.approx((float(ci.low), float(ci.high)))
    assert res.high < 0  # a is clearly lower


def test_paired_test_drops_incomplete_pairs():
    a = np.array([1.0, 2.0, np.nan, 4.0, 5.0])
    b = np.array([1.5, 2.5, 3.0, np.inf, 4.0])
    res = paired_test(a, b)
    ref = paired_test([1.0, 2.0, 5.0], [1.5, 2.5, 4.0])
    assert res.n == 3 and res == ref


def test_paired_test_degenerate_cases_are_exact():
    same = paired_test([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert (same.mean_difference, same.t_statistic, same.t_pvalue, same.wilcoxon_pvalue) == (0.0, 0.0, 1.0, 1.0)
    shift = paired_test([2.0, 3.0, 4.0], [1.0, 2.0, 3.0])
    assert shift.t_statistic == math.inf and shift.t_pvalue == 0.0
    assert shift.low == shift.high == 1.0


def test_paired_test_rejects_bad_input():
    with pytest.raises(InvalidInputError, match="same length"):
        paired_test([1.0, 2.0], [1.0, 2.0, 3.0])
    with pytest.raises(InvalidInputError, match="at least 2"):
        paired_test([1.0, np.nan], [2.0, 3.0])


def test_paired_differences_table():
    rng = np.random.default_rng(5)
    vals = rng.normal(size=(1, 3, 2, 8))
    da = xr.DataArray(vals, dims=("map", "planner", "ratio", "run"),
                      coords={"map": ["lab"], "planner": ["goal", "dp", "eer"], "ratio": [0.0, 1.5]})
    tab = paired_differences(da, dim="planner", as_frame=False)
    assert tab["planner"] == ["dp", "eer", "dp", "eer"]
    assert tab["ratio"] == [0.0, 0.0, 1.5, 1.5]
    assert set(tab["baseline"]) == {"goal"} and set(tab["map"]) == {"lab"}
    ref = paired_test(vals[0, 2, 1], vals[0, 0, 1])
    assert tab["mean_difference"][3] == pytest.approx(ref.mean_difference)
    assert tab["wilcoxon_pvalue"][3] == pytest.approx(ref.wilcoxon_pvalue)
    # along ratios, against a chosen baseline
    tr = paired_differences(da, dim="ratio", baseline=1.5, as_frame=False)
    assert tr["ratio"] == [0.0, 0.0, 0.0] and tr["planner"] == ["goal", "dp", "eer"]
    assert tr["t_statistic"][1] == pytest.approx(paired_test(vals[0, 1, 0], vals[0, 1, 1]).t_statistic)
    frame = paired_differences(da, dim="planner")
    assert list(frame["planner"]) == tab["planner"]
    with pytest.raises(InvalidInputError, match="baseline"):
        paired_differences(da, dim="planner", baseline="nlp")
    with pytest.raises(InvalidInputError, match="run"):
        paired_differences(da.isel(run=0), dim="planner")


# ---------------------------------------------------------------------------- windows and tables
def _results(steps):
    """A small results Dataset with padded series: steps has shape (planner=2, run=len)."""
    steps = np.asarray(steps)
    n_time = int(steps.max()) + 1
    p, n = steps.shape
    t = np.arange(n_time, dtype=float)
    tr = np.full((1, p, 1, n, n_time), np.nan)
    ent = np.full_like(tr, np.nan)
    err = np.full_like(tr, np.nan)
    for i in range(p):
        for j in range(n):
            k = steps[i, j] + 1
            tr[0, i, 0, j, :k] = (1.0 + i + j) / (1.0 + t[:k])
            ent[0, i, 0, j, :k] = 3.0 - 0.1 * (i + 1) * t[:k]
            err[0, i, 0, j, :k] = 0.5
    dims = ("map", "planner", "ratio", "run", "time")
    return xr.Dataset(
        {
            "cov_trace": (dims, tr), "entropy": (dims, ent), "error": (dims, err),
            "steps": (dims[:4], steps[None, :, None, :].astype(np.int32)),
            "reached": (dims[:4], np.ones((1, p, 1, n), dtype=np.int8)),
            "termination": (dims[:4], np.zeros((1, p, 1, n), dtype=np.int8)),
            "rmse": (dims[:4], np.full((1, p, 1, n), 0.5)),
        },
        coords={"map": ["m"], "planner": ["a", "b"][:p], "ratio": [1.0], "run": np.arange(n), "time": t},
    )


def test_common_window_and_windowed_summary():
    ds = _results([[3, 5, 4], [6, 4, 5]])
    assert common_window(ds) == 3
    ws = windowed_summary(ds)
    assert ws.attrs["window"] == 3
    t = np.arange(4.0)
    # planner b, run 2: cov_trace (1 + 1 + 2) / (1 + t)
    assert float(ws["mean_cov_trace"].sel(planner="b").isel(map=0, ratio=0, run=2)) == pytest.approx(
        np.mean(4.0 / (1.0 + t)))
    assert float(ws["entropy_reduction"].sel(planner="b").isel(map=0, ratio=0, run=0)) == pytest.approx(0.6)
    assert np.allclose(ws["rmse"].values, 0.5)
    assert not np.isnan(ws["mean_cov_trace"].values).any()
    ws1 = windowed_summary(ds, window=1)
    assert float(ws1["entropy_reduction"].sel(planner="a").isel(map=0, ratio=0, run=0)) == pytest.approx(0.1)
    with pytest.raises(InvalidInputError, match="shortest run"):
        windowed_summary(ds, window=4)
    with pytest.raises(InvalidInputError, match="window"):
        windowed_summary(ds, window=-1)
    with pytest.raises(InvalidInputError, match="steps"):
        common_window(ds.drop_vars("steps"))


def test_summary_table_dict_and_frame():
    ds = _results([[3, 5], [6, 4]])
    tab = summary_table(ds, as_frame=False)
    assert isinstance(tab, dict)
    assert len(tab["run"]) == 4
    assert tab["planner"] == ["a", "a", "b", "b"] and tab["run"] == [0, 1, 0, 1]
    assert tab["steps"] == [3, 5, 6, 4]
    assert tab["reached"] == [True] * 4 and tab["termination"] == ["goal"] * 4
    assert tab["window"] == [3] * 4
    assert tab["window_rmse"] == pytest.approx([0.5] * 4)
    pd = pytest.importorskip("pandas")
    frame = summary_table(ds)
    assert isinstance(frame, pd.DataFrame) and len(frame) == 4
    assert list(frame["window_mean_cov_trace"]) == pytest.approx(tab["window_mean_cov_trace"])
    with pytest.raises(InvalidInputError, match="dimension"):
        summary_table(ds.isel(map=0))
