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

    from magopt.sim.closed_loop import Run

__all__ = ["bars", "covariance_traces", "entropies", "map_contours", "pyplot", "run_comparison", "save"]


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
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=dpi, bbox_inches="tight")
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
    fig.colorbar(cs, ax=ax, label=f"anomaly [{m.units}]")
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
    a2.set_yscale("log")
    a2.grid(True, alpha=0.3)
    a2.legend(fontsize=8)
    if title:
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
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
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
