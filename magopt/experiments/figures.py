"""The figure set of a sweep, drawn from its results file (``magopt figures``).

Per map of the results:

* ``paths_<map>_<planner>``: true (solid) and estimated (dashed) paths of run 0
  for every ratio, with the covariance trace beside them
  (:func:`magopt.plot.run_comparison`) — the paper's virtual-sweep and map-path figures;
* ``paths_<map>_ratio<r>``: the same for every planner at one ratio;
* ``cov_trace_<map>_<planner>`` / ``entropy_<map>_<planner>``: mean over runs
  per ratio with the 2.5-97.5 % band of the runs (:func:`magopt.plot.covariance_traces`,
  :func:`magopt.plot.entropies`);
* ``ratio_bars_cov_trace_<map>`` / ``ratio_bars_entropy_reduction_<map>``:
  mean over runs of the time-averaged covariance trace and of the entropy
  reduction over the common window, per ratio and planner, with t-based 95 %
  intervals (:func:`grouped_bars`, new here: :func:`magopt.plot.bars` draws a
  single series);
* ``summary.csv`` (one row per run) and ``paired.csv`` (paired differences
  against the first planner at each ratio, and against the first ratio for
  each planner), when every cell has at least two runs.

Called by ``magopt figures`` and ``examples/paper/figures.py``.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from magopt.errors import ExperimentError, InvalidInputError, MagoptError
from magopt.experiments.tables import write_csv

if TYPE_CHECKING:
    import xarray
    from matplotlib.figure import Figure

    from magopt.sim.run import Run

__all__ = ["grouped_bars", "write_figures"]


def _slug(text: str) -> str:
    s = Path(text).stem if ("/" in text or "\\" in text or "." in Path(text).suffix) else text
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", s).strip("_") or "x"


def grouped_bars(
    groups: Sequence[str],
    series: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    ylabel: str,
    path: str | Path | None = None,
    xlabel: str = "",
    title: str | None = None,
) -> Figure:
    """Bars per group (e.g. ratio) and series (e.g. planner), with error bars.

    Parameters
    ----------
    groups : sequence of str
        Group labels along x.
    series : mapping of str to (means, half_widths)
        One entry per series; each sequence has ``len(groups)`` values. A NaN
        half width (fewer than two runs) draws no error bar.
    ylabel : str
        Y-axis label with units.
    path : str or Path, optional
        Write the figure here (and close it).
    xlabel : str
        X-axis label.
    title : str, optional
        Axes title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    from magopt.plot import pyplot, save

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    n = max(1, len(series))
    width = 0.8 / n
    x = np.arange(len(groups))
    for i, (lab, (means, errs)) in enumerate(series.items()):
        e = np.nan_to_num(np.asarray(errs, dtype=float), nan=0.0)
        ax.bar(x + (i - (n - 1) / 2) * width, means, width, yerr=e, capsize=3, label=lab, alpha=0.85)
    ax.set_xticks(x, list(groups))
    ax.set_ylabel(ylabel)
    ax.set_xlabel(xlabel)
    ax.grid(True, axis="y", alpha=0.3)
    if len(series) > 1:
        ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return save(fig, path) if path is not None else fig


def write_figures(ds: xarray.Dataset, out: str | os.PathLike[str], fmt: str = "png") -> list[Path]:
    """Write the figure set and summary tables of sweep results (what ``magopt figures`` does).

    Per map: paths over the map per planner (ratios compared) and per ratio
    (planners compared), covariance trace and entropy over time per planner
    (mean over runs with the 2.5-97.5 % band), ratio bars of the time-averaged
    covariance trace and of the entropy reduction over the common window (95 %
    t-intervals); and ``summary.csv`` (one row per run) and ``paired.csv``
    (paired tests against the first planner and the first ratio) when there are
    at least two runs. Headless (Agg backend without a display).

    Parameters
    ----------
    ds : xarray.Dataset
        Results of :func:`magopt.experiments.runner.sweep` (or
        :func:`magopt.experiments.results.open_results`).
    out : str or PathLike
        Output folder (created).
    fmt : str
        Image format: ``png``, ``pdf`` or ``svg``.

    Returns
    -------
    list of Path
        Files written.
    """
    from magopt import maps, plot
    from magopt.experiments.results import runs_from_dataset
    from magopt.experiments.stats import interval, paired_differences, summary_table, windowed_summary

    if fmt not in ("png", "pdf", "svg"):
        raise InvalidInputError(f"fmt must be png, pdf or svg, got {fmt!r}")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExperimentError(f"cannot create the figures folder {out}: {exc.strerror or exc}") from exc
    plot.pyplot()
    written: list[Path] = []
    planners = [str(p) for p in ds["planner"].values]
    ratios = [float(r) for r in ds["ratio"].values]
    rlab = [f"{r:g}" for r in ratios]
    n_runs = int(ds.sizes["run"])
    used: set[str] = set()
    for mi, mlabel in enumerate(str(m) for m in ds["map"].values):
        mp = _load_map(maps, mlabel, str(ds["map_source"].values[mi]) if "map_source" in ds else mlabel)
        ms = _slug(mlabel)
        if ms in used:  # two map files with the same name in different folders
            ms = f"{ms}-{mi}"
        used.add(ms)
        sub = ds.sel(map=mlabel)
        runs = {(p, r): runs_from_dataset(ds, p, r, map=mlabel) for p in planners for r in ratios}
        for p in planners:
            path = out / f"paths_{ms}_{_slug(p)}.{fmt}"
            plot.run_comparison(mp, [runs[(p, r)][0] for r in ratios], [f"W_obs/W_goal={x}" for x in rlab],
                                path=path, title=f"{mlabel}, {p}: run 0 for each ratio")
            written.append(path)
            groups: dict[str, Sequence[Run]] = {f"ratio {x}": runs[(p, r)] for r, x in zip(ratios, rlab, strict=True)}
            path = out / f"cov_trace_{ms}_{_slug(p)}.{fmt}"
            fig = plot.covariance_traces(groups)
            fig.axes[0].set_title(f"{mlabel}, {p}: mean over {n_runs} runs, 2.5-97.5 % band")
            plot.save(fig, path)
            written.append(path)
            path = out / f"entropy_{ms}_{_slug(p)}.{fmt}"
            fig = plot.entropies(groups)
            fig.axes[0].set_title(f"{mlabel}, {p}: mean over {n_runs} runs, 2.5-97.5 % band")
            plot.save(fig, path)
            written.append(path)
        if len(planners) > 1:
            for r, x in zip(ratios, rlab, strict=True):
                path = out / f"paths_{ms}_ratio{x}.{fmt}"
                plot.run_comparison(mp, [runs[(p, r)][0] for p in planners], planners, path=path,
                                    title=f"{mlabel}, W_obs/W_goal = {x}: run 0 of each planner")
                written.append(path)
        ws = windowed_summary(sub)
        window = ws.attrs["window"]
        for var, ylabel, name in (
            ("mean_cov_trace", "time-averaged trace of position covariance [m$^2$]", "cov_trace"),
            ("entropy_reduction", "entropy reduction $H_0 - H_w$ [nat]", "entropy_reduction"),
        ):
            ci = interval(ws[var])
            series = {
                p: ([float(v) for v in ci["mean"].sel(planner=p).values],
                    [float(v) for v in ci["half_width"].sel(planner=p).values])
                for p in planners
            }
            path = out / f"ratio_bars_{name}_{ms}.{fmt}"
            grouped_bars(rlab, series, ylabel, path=path, xlabel="W_obs / W_goal",
                         title=f"{mlabel}: first {window} steps, mean of {n_runs} runs, 95 % interval")
            written.append(path)
    table = summary_table(ds, as_frame=False) if len(ds["map"]) == 1 else _concat_tables(ds)
    path = out / "summary.csv"
    write_csv(table, path)
    written.append(path)
    if n_runs >= 2:
        rows = _paired_rows(ds, planners, ratios, paired_differences, windowed_summary)
        if rows:
            path = out / "paired.csv"
            write_csv(rows, path)
            written.append(path)
    return written


def _load_map(maps: Any, label: str, source: str) -> Any:
    errors = []
    for where in dict.fromkeys((label, source)):
        try:
            return maps.resolve(where)
        except MagoptError as exc:
            errors.append(str(exc))
    raise ExperimentError(f"the map {label!r} of the results cannot be loaded for the figures: {'; '.join(errors)}")


def _concat_tables(ds: xarray.Dataset) -> dict[str, list[Any]]:
    from magopt.experiments.stats import summary_table

    cols: dict[str, list[Any]] = {}
    for m in ds["map"].values:
        t = summary_table(ds.sel(map=[m]), as_frame=False)
        for k, v in t.items():
            cols.setdefault(k, []).extend(v)
    return cols


def _paired_rows(ds: xarray.Dataset, planners: list[str], ratios: list[float], paired: Any,
                 windowed: Any) -> dict[str, list[Any]]:
    cols: dict[str, list[Any]] = {}

    def add(table: Mapping[str, Sequence[Any]], metric: str, dim: str) -> None:
        n = len(next(iter(table.values()))) if table else 0
        extra = {"metric": [metric] * n, "compared": [dim] * n}
        for k in ("map", "planner", "ratio", "baseline", "n", "mean_difference", "low", "high", "t_pvalue",
                  "wilcoxon_pvalue"):
            cols.setdefault(k, []).extend(table.get(k, [math.nan] * n))
        for k, v in extra.items():
            cols.setdefault(k, []).extend(v)

    for m in ds["map"].values:
        ws = windowed(ds.sel(map=[m]))
        for metric in ("mean_cov_trace", "entropy_reduction"):
            if len(planners) > 1:
                add(paired(ws[metric], dim="planner", as_frame=False), metric, "planner")
            if len(ratios) > 1:
                add(paired(ws[metric], dim="ratio", as_frame=False), metric, "ratio")
    return cols
