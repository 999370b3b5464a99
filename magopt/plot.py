"""Matplotlib figures (never imported by the core modules).

Every function draws on a new figure (or the ``ax`` given), returns the
figure, and writes it when ``path`` is given. They work headless: the Agg
backend is selected when no display is configured.

Examples
--------
>>> import magopt as mo
>>> from magopt import plot
>>> fig = plot.map_contours(mo.maps.builtin("gaussian"))
>>> type(fig).__name__
'Figure'
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from magopt.maps.grid import MagneticMap

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from magopt.sim.run import Run

__all__ = [
    "bars", "covariance_traces", "entropies", "log_axis", "map_contours", "pyplot", "run_comparison", "run_figure",
    "save",
]


def pyplot() -> Any:
    """Return ``matplotlib.pyplot``, selecting the Agg backend when no display and no ``MPLBACKEND`` is set.

    Returns
    -------
    module
        ``matplotlib.pyplot``.
    """
    import matplotlib

    if not os.environ.get("DISPLAY") and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plain_number(value: float, _pos: object = None) -> str:
    """Format a tick label in plain decimal notation (``0.0185``, ``20``; ``1e-05`` only when tiny)."""
    if value == 0 or not np.isfinite(value):
        return "0" if value == 0 else ""
    return f"{value:.3g}"


def log_axis(ax: Axes, axis: str = "y") -> None:
    """Put an axis on a log scale with plain decimal tick labels (``0.02``, not ``2×10⁻²``).

    Minor ticks are labelled (at 2 and 5 times a power of ten) only when the axis spans
    less than two decades, so a narrow log axis still has readable numbers on it.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axes (after the data are drawn, so the span is known).
    axis : {"y", "x"}
        Which axis.
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    if axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y', got {axis!r}")
    (ax.set_yscale if axis == "y" else ax.set_xscale)("log")
    target = ax.yaxis if axis == "y" else ax.xaxis
    lo, hi = ax.get_ylim() if axis == "y" else ax.get_xlim()
    target.set_major_locator(LogLocator(base=10.0))
    target.set_major_formatter(FuncFormatter(_plain_number))
    if lo > 0 and hi > 0 and np.log10(hi / lo) < 2.0:
        target.set_minor_locator(LogLocator(base=10.0, subs=(2.0, 5.0)))
        target.set_minor_formatter(FuncFormatter(_plain_number))
    else:
        target.set_minor_locator(LogLocator(base=10.0, subs=tuple(np.arange(2.0, 10.0))))
        target.set_minor_formatter(NullFormatter())


def save(fig: Figure, path: str | Path | None, dpi: int = 130) -> Figure:
    """Write a figure if ``path`` is given and close it from pyplot's registry.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or Path or None
        Output file (PNG, PDF, SVG by suffix); ``None`` writes nothing.
    dpi : int
        Resolution for raster formats.

    Returns
    -------
    matplotlib.figure.Figure
        The same figure.
    """
    if path is not None:
        from magopt._atomic import atomic_path

        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fmt = p.suffix.lstrip(".").lower() or None
        with atomic_path(p) as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format=fmt)
    pyplot().close(fig)
    return fig


def map_contours(
    m: MagneticMap, ax: Axes | None = None, levels: int = 30, path: str | Path | None = None, title: str | None = None
) -> Figure:
    """Draw filled contours of a map's anomaly with the gradient magnitude as thin lines.

    Parameters
    ----------
    m : MagneticMap
        The map.
    ax : matplotlib.axes.Axes, optional
        Draw here instead of a new figure.
    levels : int
        Number of contour levels.
    path : str or Path, optional
        Write the figure here.
    title : str, optional
        Axes title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    plt = pyplot()
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 5))
    else:
        fig = ax.figure
    (x0, x1), (y0, y1) = m.bounds
    nx = min(300, max(60, 4 * m.shape[1]))
    ny = min(300, max(60, 4 * m.shape[0]))
    gx, gy = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny))
    pts = np.c_[gx.ravel(), gy.ravel()]
    v = m.value(pts, outside="nan").reshape(gy.shape)
    cs = ax.contourf(gx, gy, v, levels=levels, cmap="viridis")
    # the label sits left of the colorbar's ticks' far side only if it has room: keep it short,
    # pad it off the axes, and let the caller's layout engine reserve its width
    cb = fig.colorbar(cs, ax=ax, pad=0.02, fraction=0.05)
    cb.set_label(f"anomaly [{m.units}]", labelpad=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    if title:
        ax.set_title(title)
    if path is not None:
        save(fig, path)
    return fig


def run_comparison(
    m: MagneticMap,
    runs: Sequence[Run],
    labels: Sequence[str],
    path: str | Path | None = None,
    title: str | None = None,
) -> Figure:
    """Paths over the map (true solid, estimated dashed) and covariance trace over time.

    Parameters
    ----------
    m : MagneticMap
        The map drawn underneath.
    runs : sequence of Run
        Runs to compare.
    labels : sequence of str
        One label per run.
    path : str or Path, optional
        Write the figure here.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 4.8), gridspec_kw={"width_ratios": [1.4, 1]}, layout="constrained")
    map_contours(m, ax=a1)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (run, lab) in enumerate(zip(runs, labels, strict=True)):
        c = colors[i % len(colors)]
        a1.plot(run.truth[:, 0], run.truth[:, 1], "-", color=c, lw=2, label=f"{lab} (true)")
        a1.plot(run.estimate[:, 0], run.estimate[:, 1], "--", color=c, lw=1, label=f"{lab} (estimate)")
        t = np.arange(run.cov_trace.size) * run.dt
        a2.plot(t, run.cov_trace, color=c, label=lab)
    if runs:
        r0 = runs[0]
        a1.plot(*r0.truth[0, :2], "ko", ms=6)
        a1.add_patch(plt.Circle(tuple(r0.goal), r0.goal_radius, fill=False, ls=":", color="w", lw=2))
        a1.plot(*r0.goal, "w*", ms=12)
    a1.legend(fontsize=7, loc="best")
    a2.set_xlabel("time [s]")
    a2.set_ylabel("trace of position covariance [m$^2$]")
    log_axis(a2)
    a2.grid(True, which="both", alpha=0.3)
    a2.legend(fontsize=8)
    fig.get_layout_engine().set(wspace=0.06)  # type: ignore[union-attr, call-arg]
    if title:
        fig.suptitle(title)
    return save(fig, path) if path is not None else fig


def run_figure(
    run: Run, m: MagneticMap | None = None, path: str | Path | None = None, title: str | None = None
) -> Figure:
    """One run on one figure: the path over the map, the trace of P and the entropy over time.

    Parameters
    ----------
    run : Run
        The record (e.g. :func:`magopt.load_run` of a ``magopt run --out`` file).
    m : MagneticMap, optional
        The map drawn under the path; without it the path is drawn on blank axes.
    path : str or Path, optional
        Write the figure here (PNG, PDF or SVG by suffix).
    title : str, optional
        Figure title; default the planner, map and seed of ``run.meta``.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    plt = pyplot()
    fig = plt.figure(figsize=(13, 5.2), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=[1.45, 1])
    a_map = fig.add_subplot(grid[:, 0])
    a_tr = fig.add_subplot(grid[0, 1])
    a_h = fig.add_subplot(grid[1, 1], sharex=a_tr)
    if m is not None:
        map_contours(m, ax=a_map)
    else:
        a_map.set_aspect("equal")
        a_map.set_xlabel("x (east) [m]")
        a_map.set_ylabel("y (north) [m]")
    a_map.plot(run.truth[:, 0], run.truth[:, 1], "-", color="tab:orange", lw=2, label="true path")
    a_map.plot(run.estimate[:, 0], run.estimate[:, 1], "--", color="w" if m is not None else "k", lw=1,
               label="belief mean")
    a_map.plot(*run.truth[0, :2], "ko", ms=6, label="start")
    a_map.add_patch(plt.Circle(tuple(run.goal), run.goal_radius, fill=False, ls=":", color="tab:red", lw=2))
    a_map.plot(*run.goal, "*", color="tab:red", ms=12, label="goal")
    a_map.legend(fontsize=7, loc="best")
    t = np.arange(run.cov_trace.size) * run.dt
    a_tr.plot(t, run.cov_trace, color="tab:blue")
    a_tr.set_ylabel("trace of P [m$^2$]")
    if np.all(run.cov_trace > 0):
        log_axis(a_tr)
    a_tr.grid(True, which="both", alpha=0.3)
    a_tr.tick_params(labelbottom=False)
    a_h.plot(t, run.entropy, color="tab:green")
    a_h.set_ylabel("position entropy [nat]")
    a_h.set_xlabel("time [s]")
    a_h.grid(True, alpha=0.3)
    if title is None:
        meta = run.meta
        parts = [Path(str(meta[k])).name if k == "map" else (f"seed {meta[k]}" if k == "seed" else str(meta[k]))
                 for k in ("planner", "map", "seed") if k in meta]
        title = ", ".join(parts) + f": {run.steps} steps, {run.termination}"
    fig.suptitle(title)
    return save(fig, path) if path is not None else fig

def _series(
    runs_by_label: dict[str, Sequence[Run]], attr: str, ylabel: str, path: str | Path | None, log: bool
) -> Figure:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for lab, runs in runs_by_label.items():
        n = min(getattr(r, attr).size for r in runs)
        arr = np.stack([getattr(r, attr)[:n] for r in runs])
        t = np.arange(n) * runs[0].dt
        mu = arr.mean(axis=0)
        line = ax.plot(t, mu, label=f"{lab} (n={len(runs)})")[0]
        if len(runs) > 1:
            lo, hi = np.percentile(arr, [2.5, 97.5], axis=0)
            ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    if log:
        log_axis(ax)
    ax.grid(True, which="both" if log else "major", alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path) if path is not None else fig


def covariance_traces(runs_by_label: dict[str, Sequence[Run]], path: str | Path | None = None) -> Figure:
    """Mean covariance trace over time with a 95 % band, per group of runs.

    Parameters
    ----------
    runs_by_label : dict of str to sequence of Run
        Groups to compare (e.g. planners); series are cut to the shortest run.
    path : str or Path, optional
        Write the figure here.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    return _series(runs_by_label, "cov_trace", "trace of position covariance [m$^2$]", path, log=True)


def entropies(runs_by_label: dict[str, Sequence[Run]], path: str | Path | None = None) -> Figure:
    """Mean belief entropy over time with a 95 % band, per group of runs.

    Parameters
    ----------
    runs_by_label : dict of str to sequence of Run
        Groups to compare; series are cut to the shortest run.
    path : str or Path, optional
        Write the figure here.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    return _series(runs_by_label, "entropy", "position entropy [nat]", path, log=False)


def bars(
    labels: Sequence[str],
    means: Sequence[float],
    errors: Sequence[float],
    ylabel: str,
    path: str | Path | None = None,
    xlabel: str = "",
    title: str | None = None,
) -> Figure:
    """Draw a bar chart with error bars (e.g. mean trace per weight ratio).

    Parameters
    ----------
    labels : sequence of str
        Bar labels.
    means : sequence of float
        Bar heights.
    errors : sequence of float
        Error-bar half widths (e.g. std or a 95 % interval half width).
    ylabel : str
        Y-axis label with units.
    path : str or Path, optional
        Write the figure here.
    xlabel : str
        X-axis label.
    title : str, optional
        Axes title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.bar(np.arange(len(labels)), means, yerr=errors, capsize=4, color="tab:blue", alpha=0.8)
    ax.set_xticks(np.arange(len(labels)), list(labels))
    ax.set_ylabel(ylabel)
    ax.set_xlabel(xlabel)
    ax.grid(True, axis="y", alpha=0.3)
    if title:
        ax.set_title(title)
    return save(fig, path) if path is not None else fig
