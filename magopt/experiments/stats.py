"""Statistics of sweep results: 95 % intervals, paired comparisons, windowed figures, tidy tables.

All functions take plain arrays or the ``xarray.Dataset`` written by
:func:`magopt.experiments.runner.sweep` (dims ``map, planner, ratio, run, time``).

* :func:`mean_ci` / :func:`interval` — mean with a Student-t confidence interval.
* :func:`paired_test` / :func:`paired_differences` — differences between two
  settings on common seeds (the sweep's paired design: run ``i`` uses the same
  seed for every planner and ratio), with a paired t-test and a Wilcoxon
  signed-rank test (:mod:`scipy.stats`).
* :func:`common_window` / :func:`windowed_summary` — time averages over the
  first ``N`` steps that every run has, so runs of different lengths compare fairly.
* :func:`summary_table` — one row per run (a pandas DataFrame when pandas is
  importable, else a dict of columns).

Missing values (the NaN padding past a run's end, or runs that were not
made) are left out; every result says how many values it used (``n``), and
interval bounds are NaN exactly where ``n < 2``.

Examples
--------
>>> from magopt.experiments.stats import mean_ci, paired_test
>>> ci = mean_ci([1.0, 2.0, 3.0, 4.0, 5.0])
>>> float(ci.mean), round(float(ci.half_width), 3), int(ci.n)
(3.0, 1.963, 5)
>>> t = paired_test([1.0, 2.0, 3.0, 4.0], [1.5, 2.1, 3.7, 4.2])
>>> round(t.mean_difference, 3), t.n
(-0.375, 4)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError

if TYPE_CHECKING:
    import xarray

__all__ = [
    "MeanCI",
    "PairedTest",
    "common_window",
    "interval",
    "mean_ci",
    "paired_differences",
    "paired_test",
    "summary_table",
    "windowed_summary",
]


def _confidence(c: float) -> float:
    if isinstance(c, bool) or not isinstance(c, (int, float, np.floating)) or not 0.0 < float(c) < 1.0:
        raise InvalidInputError(f"confidence must be a number in (0, 1), e.g. 0.95, got {c!r}")
    return float(c)


@dataclass(frozen=True)
class MeanCI:
    """Mean with a two-sided Student-t confidence interval, elementwise.

    Parameters
    ----------
    mean : ndarray
        Mean of the finite values (NaN where ``n == 0``).
    low, high : ndarray
        Interval bounds ``mean -/+ half_width`` (NaN where ``n < 2``).
    half_width : ndarray
        ``t_{(1+c)/2, n-1} * std / sqrt(n)`` (NaN where ``n < 2``).
    std : ndarray
        Sample standard deviation (``ddof=1``; NaN where ``n < 2``).
    n : ndarray of int
        Number of finite values used.
    confidence : float
        Confidence level ``c``.
    """

    mean: NDArray[np.float64]
    low: NDArray[np.float64]
    high: NDArray[np.float64]
    half_width: NDArray[np.float64]
    std: NDArray[np.float64]
    n: NDArray[np.int64]
    confidence: float


def mean_ci(x: ArrayLike, axis: int = -1, confidence: float = 0.95) -> MeanCI:
    """Mean and t-based confidence interval along one axis, ignoring non-finite values.

    Parameters
    ----------
    x : array_like
        Samples; NaN and infinite entries are left out (and not counted).
    axis : int
        Axis of the samples.
    confidence : float
        Two-sided confidence level in (0, 1).

    Returns
    -------
    MeanCI
        Arrays of ``x``'s shape without ``axis`` (0-d for 1-D input).
    """
    c = _confidence(confidence)
    a = np.moveaxis(np.asarray(x, dtype=float), axis, -1)
    ok = np.isfinite(a)
    n = ok.sum(axis=-1)
    vals = np.where(ok, a, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, vals.sum(axis=-1) / np.maximum(n, 1), np.nan)
        dev = np.where(ok, a - mean[..., None], 0.0)
        var = np.where(n > 1, (dev * dev).sum(axis=-1) / np.maximum(n - 1, 1), np.nan)
        std = np.sqrt(var)
        from scipy.stats import t as student_t

        tcrit = np.where(n > 1, student_t.ppf(0.5 + c / 2.0, np.maximum(n - 1, 1)), np.nan)
        half = tcrit * std / np.sqrt(np.maximum(n, 1))
    return MeanCI(
        mean=np.asarray(mean), low=np.asarray(mean - half), high=np.asarray(mean + half),
        half_width=np.asarray(half), std=np.asarray(std), n=np.asarray(n, dtype=np.int64), confidence=c,
    )


def interval(values: xarray.DataArray, dim: str = "run", confidence: float = 0.95) -> xarray.Dataset:
    """Mean with a t-based confidence interval of a DataArray along one dimension.

    Parameters
    ----------
    values : xarray.DataArray
        E.g. a per-run summary of a sweep, dims ``(map, planner, ratio, run)``.
    dim : str
        Dimension of the samples.
    confidence : float
        Two-sided confidence level in (0, 1).

    Returns
    -------
    xarray.Dataset
        ``mean``, ``low``, ``high``, ``half_width``, ``std`` and ``n`` over the
        remaining dimensions (units of ``values`` kept in attrs).
    """
    import xarray as xr

    if not isinstance(values, xr.DataArray):
        raise InvalidInputError(f"values must be an xarray.DataArray, got {type(values).__name__}")
    if dim not in values.dims:
        raise InvalidInputError(f"dimension {dim!r} not in {values.dims}")
    v = values.transpose(..., dim)
    ci = mean_ci(v.values, axis=-1, confidence=confidence)
    dims = v.dims[:-1]
    coords = {k: c for k, c in v.coords.items() if dim not in c.dims}
    attrs = dict(values.attrs)
    out = {
        name: xr.DataArray(getattr(ci, name), dims=dims, coords=coords, attrs=attrs)
        for name in ("mean", "low", "high", "half_width", "std")
    }
    out["n"] = xr.DataArray(ci.n, dims=dims, coords=coords)
    return xr.Dataset(out, attrs={"confidence": ci.confidence, "samples_dim": dim})


@dataclass(frozen=True)
class PairedTest:
    """Comparison of two settings on common seeds (differences ``a - b``).

    Parameters
    ----------
    n : int
        Number of pairs with both values finite.
    mean_difference : float
        Mean of ``a - b``.
    low, high : float
        t-based confidence interval of the mean difference.
    std : float
        Sample standard deviation of the differences.
    t_statistic, t_pvalue : float
        Paired t-test (``scipy.stats.ttest_rel``), two-sided.
    wilcoxon_statistic, wilcoxon_pvalue : float
        Wilcoxon signed-rank test (``scipy.stats.wilcoxon``), two-sided; zero
        differences are dropped (``zero_method="wilcox"``).
    confidence : float
        Confidence level of the interval.
    """

    n: int
    mean_difference: float
    low: float
    high: float
    std: float
    t_statistic: float
    t_pvalue: float
    wilcoxon_statistic: float
    wilcoxon_pvalue: float
    confidence: float


def paired_test(a: ArrayLike, b: ArrayLike, confidence: float = 0.95) -> PairedTest:
    """Paired t-test, Wilcoxon signed-rank test and interval of ``a - b``.

    Pairs where either value is not finite are left out. When every
    difference is equal the tests are degenerate and are reported exactly:
    all zero gives statistics 0 and p-values 1; a constant non-zero
    difference gives ``t = +/-inf``, ``p_t = 0``.

    Parameters
    ----------
    a, b : array_like, shape (n,)
        Paired samples (same seed at the same index).
    confidence : float
        Two-sided confidence level in (0, 1).

    Returns
    -------
    PairedTest
        The comparison.

    Raises
    ------
    InvalidInputError
        Shapes differ, or fewer than 2 finite pairs.
    """
    from scipy import stats as sps

    x = np.asarray(a, dtype=float).reshape(-1)
    y = np.asarray(b, dtype=float).reshape(-1)
    if x.shape != y.shape:
        raise InvalidInputError(f"paired samples must have the same length, got {x.size} and {y.size}")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 2:
        raise InvalidInputError(f"a paired test needs at least 2 common seeds with finite values, got {x.size}")
    d = x - y
    ci = mean_ci(d, confidence=confidence)
    mean, std = float(ci.mean), float(ci.std)
    if std == 0.0:
        t_stat = 0.0 if mean == 0.0 else math.copysign(math.inf, mean)
        t_p = 1.0 if mean == 0.0 else 0.0
    else:
        res = sps.ttest_rel(x, y)
        t_stat, t_p = float(res.statistic), float(res.pvalue)
    if np.all(d == 0.0):
        w_stat, w_p = 0.0, 1.0
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", category=UserWarning)
            wres = sps.wilcoxon(d, zero_method="wilcox")
        w_stat, w_p = float(wres.statistic), float(wres.pvalue)
    return PairedTest(
        n=int(x.size), mean_difference=mean, low=float(ci.low), high=float(ci.high), std=std,
        t_statistic=t_stat, t_pvalue=t_p, wilcoxon_statistic=w_stat, wilcoxon_pvalue=w_p,
        confidence=ci.confidence,
    )


def _table(columns: Mapping[str, Sequence[Any]], as_frame: bool | None) -> Any:
    if as_frame is False:
        return {k: list(v) for k, v in columns.items()}
    try:
        import pandas as pd
    except ModuleNotFoundError:
        if as_frame:
            raise InvalidInputError("as_frame=True needs pandas, which is not installed") from None
        return {k: list(v) for k, v in columns.items()}
    return pd.DataFrame({k: list(v) for k, v in columns.items()})


def paired_differences(
    values: xarray.DataArray,
    dim: str = "planner",
    baseline: Any = None,
    confidence: float = 0.95,
    as_frame: bool | None = None,
) -> Any:
    """Paired comparisons of every setting along ``dim`` against a baseline, on common seeds.

    For each combination of the other (non-``run``) coordinates and each
    label of ``dim`` other than ``baseline``, :func:`paired_test` compares
    ``values[label] - values[baseline]`` over the ``run`` dimension.

    Parameters
    ----------
    values : xarray.DataArray
        A per-run figure with a ``run`` dimension, e.g.
        ``windowed_summary(ds)["mean_cov_trace"]``.
    dim : str
        Dimension whose labels are compared (``"planner"`` or ``"ratio"``).
    baseline : optional
        Label of ``dim`` to compare against; default its first label.
    confidence : float
        Two-sided confidence level in (0, 1).
    as_frame : bool, optional
        ``True``: a pandas DataFrame; ``False``: a dict of columns; ``None``:
        a DataFrame when pandas is importable.

    Returns
    -------
    pandas.DataFrame or dict of str to list
        One row per comparison: the other coordinates, ``dim`` (the label),
        ``baseline``, and the fields of :class:`PairedTest`.
    """
    import xarray as xr

    if not isinstance(values, xr.DataArray):
        raise InvalidInputError(f"values must be an xarray.DataArray, got {type(values).__name__}")
    if "run" not in values.dims or dim not in values.dims:
        raise InvalidInputError(f"values need the dims 'run' and {dim!r}, got {values.dims}")
    labels = list(values[dim].values)
    base = labels[0] if baseline is None else baseline
    if base not in labels:
        raise InvalidInputError(f"baseline {base!r} is not a {dim} of the results; available: {labels}")
    others = [str(d) for d in values.dims if d not in (dim, "run")]
    v = values.transpose(*others, dim, "run")
    cols: dict[str, list[Any]] = {d: [] for d in others}
    cols.update({dim: [], "baseline": []})
    fields = ("n", "mean_difference", "low", "high", "std", "t_statistic", "t_pvalue",
              "wilcoxon_statistic", "wilcoxon_pvalue")
    cols.update({f: [] for f in fields})
    bi = labels.index(base)
    for idx in np.ndindex(*[v.sizes[d] for d in others]):
        block = v.values[idx]
        for li, lab in enumerate(labels):
            if li == bi:
                continue
            res = paired_test(block[li], block[bi], confidence=confidence)
            for d, i in zip(others, idx, strict=True):
                cols[d].append(_py(v[d].values[i]))
            cols[dim].append(_py(lab))
            cols["baseline"].append(_py(base))
            for f in fields:
                cols[f].append(getattr(res, f))
    return _table(cols, as_frame)


def _py(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def common_window(ds: xarray.Dataset) -> int:
    """Return the number of steps every run of the results has (the fair averaging window).

    Parameters
    ----------
    ds : xarray.Dataset
        Sweep results (or a selection of them) with the per-run ``steps`` variable.

    Returns
    -------
    int
        ``min(steps)``; time series are compared over samples ``0 .. window``.
    """
    if "steps" not in ds:
        raise InvalidInputError("results have no 'steps' variable; is this a magopt sweep file?")
    return int(ds["steps"].min())


def windowed_summary(ds: xarray.Dataset, window: int | None = None) -> xarray.Dataset:
    """Per-run figures over the first ``window + 1`` samples (``Run.summary(window)``).

    Parameters
    ----------
    ds : xarray.Dataset
        Sweep results.
    window : int, optional
        Steps to average over; default :func:`common_window`. Must not exceed
        it (a shorter run has no data there).

    Returns
    -------
    xarray.Dataset
        Per run: ``mean_cov_trace`` (m^2), ``rmse`` (m), ``mean_entropy``
        (nat) and ``entropy_reduction`` (``H[0] - H[window]``, nat); the
        window in ``attrs["window"]``.
    """
    import xarray as xr

    common = common_window(ds)
    w = common if window is None else window
    if isinstance(w, bool) or not isinstance(w, (int, np.integer)) or w < 0:
        raise InvalidInputError(f"window must be an integer >= 0 (steps), got {window!r}")
    if w > common:
        raise InvalidInputError(
            f"window {w} exceeds the shortest run ({common} steps); use window <= {common}"
        )
    sl = {"time": slice(0, int(w) + 1)}
    tr = ds["cov_trace"].isel(sl)
    err = ds["error"].isel(sl)
    ent = ds["entropy"].isel(sl)
    out = xr.Dataset(
        {
            "mean_cov_trace": tr.mean("time").assign_attrs(units="m2"),
            "rmse": ((err * err).mean("time") ** 0.5).assign_attrs(units="m"),
            "mean_entropy": ent.mean("time").assign_attrs(units="nat"),
            "entropy_reduction": (ent.isel(time=0) - ent.isel(time=int(w))).assign_attrs(units="nat"),
        },
        attrs={"window": int(w)},
    )
    return out.drop_vars([c for c in ("time", "step") if c in out.coords])


def summary_table(ds: xarray.Dataset, window: int | None = None, as_frame: bool | None = None) -> Any:
    """Return a tidy table of the results: one row per run.

    Parameters
    ----------
    ds : xarray.Dataset
        Sweep results.
    window : int, optional
        Window of the ``window_*`` columns (default :func:`common_window`).
    as_frame : bool, optional
        ``True``: a pandas DataFrame; ``False``: a dict of columns; ``None``:
        a DataFrame when pandas is importable.

    Returns
    -------
    pandas.DataFrame or dict of str to list
        Columns ``map, planner, ratio, run``, every per-run summary of the
        sweep (``reached`` as bool, ``termination`` as text), and
        ``window_mean_cov_trace``, ``window_rmse``, ``window_entropy_reduction``, ``window``.
    """
    from magopt.experiments.records import TERMINATIONS

    dims = ("map", "planner", "ratio", "run")
    for d in dims:
        if d not in ds.dims:
            raise InvalidInputError(f"results lack the dimension {d!r}; is this a magopt sweep file?")
    ws = windowed_summary(ds, window)
    shape = tuple(ds.sizes[d] for d in dims)
    idx = [a.reshape(-1) for a in np.meshgrid(*[np.arange(s) for s in shape], indexing="ij")]
    cols: dict[str, Any] = {d: [_py(x) for x in ds[d].values[i]] for d, i in zip(dims, idx, strict=True)}
    for name, var in ds.data_vars.items():
        if var.dims != dims:
            continue
        vals = var.transpose(*dims).values.reshape(-1)
        if name == "reached":
            cols[str(name)] = [bool(v) for v in vals]
        elif name == "termination":
            cols[str(name)] = [TERMINATIONS[int(v)] for v in vals]
        else:
            cols[str(name)] = [_py(v) for v in vals]
    for name in ("mean_cov_trace", "rmse", "entropy_reduction"):
        cols[f"window_{name}"] = [float(v) for v in ws[name].transpose(*dims).values.reshape(-1)]
    cols["window"] = [ws.attrs["window"]] * len(cols["run"])
    return _table(cols, as_frame)
