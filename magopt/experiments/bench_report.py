"""The DP-vs-NLP benchmark's analysis and outputs: crossover horizons, PASS/FAIL targets, tables, figure.

:func:`magopt.experiments.bench.run_bench` measures; this module turns its
rows (one per map, horizon and method) into ``dp_vs_nlp.md``, ``dp_vs_nlp.csv``
and ``dp_vs_nlp_time.png``.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from magopt._atomic import atomic_open, atomic_path, write_text

if TYPE_CHECKING:
    from magopt.experiments.bench import BenchConfig

__all__ = ["CLOSED_COLUMNS", "OPEN_COLUMNS", "crossover", "figure", "targets", "write_outputs"]


def crossover(rows: Sequence[dict[str, Any]], map_name: str) -> float:
    """Return the horizon where nlp-shift's median time falls below dp-full's (log-linear interpolation).

    Parameters
    ----------
    rows : sequence of dict
        Benchmark rows (``map``, ``horizon``, ``method``, ``open_median_ms``).
    map_name : str
        The map.

    Returns
    -------
    float
        The horizon, steps; NaN when the curves do not cross.
    """
    def series(method: str) -> dict[int, float]:
        return {r["horizon"]: r["open_median_ms"] for r in rows
                if r["map"] == map_name and r["method"] == method and math.isfinite(r.get("open_median_ms", math.nan))}

    dp, nlp = series("dp-full"), series("nlp-shift")
    hs = sorted(set(dp) & set(nlp))
    for a, b in itertools.pairwise(hs):
        da = math.log(dp[a]) - math.log(nlp[a])
        db = math.log(dp[b]) - math.log(nlp[b])
        if da < 0 <= db:
            return a + (b - a) * (-da) / (db - da)
    if hs and math.log(dp[hs[0]]) >= math.log(nlp[hs[0]]):
        return float(hs[0])
    return math.nan


def targets(
    rows: Sequence[dict[str, Any]], hand: dict[str, float] | None, cfg: BenchConfig
) -> list[tuple[str, bool, str]]:
    """Evaluate the benchmark's three targets (module notes of :mod:`magopt.experiments.bench`).

    Parameters
    ----------
    rows : sequence of dict
        Benchmark rows (closed-loop rows carry the per-seed ``_traces``).
    hand : dict or None
        The hand-written ``nlpsol`` comparison (target 1), if it ran.
    cfg : BenchConfig
        The benchmark's configuration.

    Returns
    -------
    list of (str, bool, str)
        Target name, whether it passed, and the measured figures.
    """
    from magopt.experiments.stats import paired_test

    out: list[tuple[str, bool, str]] = []
    if hand is not None:
        ok = hand["ratio"] <= 1.5
        out.append((
            "warm NLP (h=10) within 1.5x of a hand-written nlpsol solve", ok,
            f"planner {hand['planner_ms']:.2f} ms vs nlpsol {hand['hand_ms']:.2f} ms per step "
            f"(ratio {hand['ratio']:.2f}; iterations {hand['planner_iters']:.0f} vs {hand['hand_iters']:.0f})",
        ))
    parts, oks = [], []
    for m in cfg.maps:
        n20 = [r for r in rows if r["map"] == m and r["method"] == "nlp-shift" and r["horizon"] == 20]
        d8 = [r for r in rows if r["map"] == m and r["method"] == "dp-full" and r["horizon"] == 8]
        if n20 and d8 and math.isfinite(n20[0]["open_median_ms"]) and math.isfinite(d8[0]["open_median_ms"]):
            a, b = n20[0]["open_median_ms"], d8[0]["open_median_ms"]
            oks.append(a < b)
            parts.append(f"{m}: {a:.1f} ms vs {b:.1f} ms ({b / a:.1f}x)")
    if parts:
        out.append(("NLP at h=20 cheaper per step than exhaustive DP at h=8", all(oks), "; ".join(parts)))
    parts, oks = [], []
    for m in cfg.maps:
        for h in cfg.closed_loop_horizons:
            dp = [r for r in rows if r["map"] == m and r["horizon"] == h and r["method"] in ("dp-full", "dp-pruned")
                  and "_traces" in r]
            nl = [r for r in rows if r["map"] == m and r["horizon"] == h and r["method"] == "nlp-dp" and "_traces" in r]
            if not dp or not nl or len(nl[0]["_traces"]) < 2:
                continue
            t = paired_test(nl[0]["_traces"], dp[0]["_traces"])
            # one-sided p of "NLP worse" from the two-sided paired t-test
            p_worse = t.t_pvalue / 2 if t.mean_difference > 0 else 1 - t.t_pvalue / 2
            ok = t.mean_difference <= 0 or p_worse >= 0.05
            oks.append(ok)
            parts.append(f"{m} h={h}: {nl[0]['mean_cov_trace']:.4g} vs {dp[0]['mean_cov_trace']:.4g} m^2 "
                         f"(diff {t.mean_difference:+.2g}, p(worse)={p_worse:.2f}, n={t.n})")
    if parts:
        out.append(("DP-seeded NLP closed-loop mean tr(P) no worse than DP", all(oks), "; ".join(parts)))
    return out


# ------------------------------------------------------------------------------- outputs


OPEN_COLUMNS = (
    ("open_median_ms", "median [ms]", "{:.2f}"), ("open_p95_ms", "p95 [ms]", "{:.2f}"),
    ("planned_cost", "planned cost", "{:.3f}"), ("iterations", "IPOPT iters", "{:.1f}"),
    ("open_failure_rate", "fail rate", "{:.0%}"),
)
CLOSED_COLUMNS = (
    ("seeds", "seeds", "{:d}"), ("mean_cov_trace", "mean tr(P) [m^2]", "{:.4g}"),
    ("cov_trace_ci", "+-95%", "{:.2g}"), ("rmse", "RMSE [m]", "{:.3f}"), ("reached", "reached", "{:.0%}"),
    ("path_length", "path [m]", "{:.2f}"), ("control_effort", "effort [rad]", "{:.1f}"),
    ("closed_failure_rate", "fail rate", "{:.1%}"), ("closed_median_ms", "median [ms]", "{:.2f}"),
    ("closed_p95_ms", "p95 [ms]", "{:.2f}"),
)


def _cell(fmt: str, v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(int(v) if fmt == "{:d}" else v)


def _markdown_table(rows: Sequence[dict[str, Any]], cols: Sequence[tuple[str, str, str]], need: str) -> list[str]:
    head = ["map", "h", "method"] + [c[1] for c in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        if not math.isfinite(float(r.get(need, math.nan))):
            continue
        lines.append("| " + " | ".join([r["map"], str(r["horizon"]), r["method"]]
                                        + [_cell(f, r.get(k)) for k, _, f in cols]) + " |")
    return lines


def write_outputs(
    rows: Sequence[dict[str, Any]], targets: Sequence[tuple[str, bool, str]], crossover: dict[str, float],
    hand: dict[str, float] | None, cfg: BenchConfig, out: Path, seconds: float, figure: Path | None,
) -> list[Path]:
    """Write ``dp_vs_nlp.csv`` and ``dp_vs_nlp.md`` (tables, crossover and targets).

    Parameters
    ----------
    rows : sequence of dict
        Benchmark rows, in table order.
    targets : sequence of (str, bool, str)
        Output of :func:`targets`.
    crossover : dict of str to float
        Per map, output of :func:`crossover`.
    hand : dict or None
        The hand-written ``nlpsol`` comparison.
    cfg : BenchConfig
        The configuration.
    out : Path
        Output folder (created).
    seconds : float
        Wall time of the benchmark, s.
    figure : Path or None
        The figure to link from the Markdown file.

    Returns
    -------
    list of Path
        The Markdown and CSV files.
    """
    out.mkdir(parents=True, exist_ok=True)
    keys = ["map", "horizon", "method"] + [k for k, _, _ in OPEN_COLUMNS] + [k for k, _, _ in CLOSED_COLUMNS]
    csv_path = out / "dp_vs_nlp.csv"
    with atomic_open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for r in rows:
            w.writerow([r.get(k, "") if not (isinstance(r.get(k), float) and math.isnan(r[k])) else "" for k in keys])
    lines = [
        "# DP vs NLP benchmark",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; "
        f"load average at the end {os.getloadavg()[0]:.1f}; wall time {seconds:.0f} s.",
        f"Config: maps {', '.join(cfg.maps)}; horizons {list(cfg.horizons)}; {cfg.open_loop_states} open-loop poses; "
        f"closed loop at horizons {list(cfg.closed_loop_horizons)} over {cfg.seeds} paired seeds, "
        f"{cfg.particles} particles.",
        "",
        "## Open loop (same poses for every method)",
        "",
        *_markdown_table(rows, OPEN_COLUMNS, "open_median_ms"),
        "",
        "Planned cost: the problem's horizon cost of each plan from the same pose, mean over the poses (lower is "
        "better). Fail rate: plans whose status is not a success (fallback, infeasible).",
        "",
    ]
    if cfg.seeds > 0:
        lines += [
            "## Closed loop (particle filter, paired seeds)",
            "",
            *_markdown_table(rows, CLOSED_COLUMNS, "mean_cov_trace"),
            "",
            "mean tr(P) and RMSE over the common window of each map (the steps every run on it has); path length, "
            "control effort (sum |omega| dt) and goal reached over the whole run.",
            "",
        ]
    lines += ["## Crossover", ""]
    for m, h in crossover.items():
        txt = f"NLP (shift) cheaper per step than exhaustive DP from horizon ~{h:.1f}" if math.isfinite(h) else (
            "no crossover in the measured horizons")
        lines.append(f"- {m}: {txt}")
    if figure is not None:
        lines += ["", f"![solve time vs horizon]({figure.name})"]
    lines += ["", "## Targets", ""]
    for name, ok, detail in targets:
        lines.append(f"- **{'PASS' if ok else 'FAIL'}** {name}: {detail}")
    md = out / "dp_vs_nlp.md"
    write_text(md, "\n".join(lines) + "\n")
    return [md, csv_path]


_STYLE = {
    "dp-full": ("tab:red", "o", "-"), "dp-pruned": ("tab:orange", "s", "-"), "nlp-shift": ("tab:blue", "o", "--"),
    "nlp-dp": ("tab:purple", "^", "--"), "nlp-multistart": ("tab:green", "v", "--"),
    "nlp-shift-mx": ("tab:gray", "x", ":"), "nlp-shift-lbfgs": ("tab:brown", "+", ":"),
}


def figure(rows: Sequence[dict[str, Any]], cfg: BenchConfig, crossover: dict[str, float], path: Path) -> Path:
    """Draw the solve time per step against the horizon (log scale), one panel per map.

    Parameters
    ----------
    rows : sequence of dict
        Benchmark rows.
    cfg : BenchConfig
        The configuration (maps and methods).
    crossover : dict of str to float
        Per map, the crossover horizon to mark.
    path : Path
        The image file.

    Returns
    -------
    Path
        ``path``.
    """
    from magopt.plot import log_axis, pyplot

    plt = pyplot()

    fig, axes = plt.subplots(1, len(cfg.maps), figsize=(5.2 * len(cfg.maps), 4.2), sharey=True, squeeze=False)
    for ax, m in zip(axes[0], cfg.maps, strict=True):
        for method in cfg.methods:
            pts = sorted((r["horizon"], r["open_median_ms"], r["open_p95_ms"]) for r in rows
                         if r["map"] == m and r["method"] == method
                         and math.isfinite(r.get("open_median_ms", math.nan)))
            if not pts:
                continue
            h, med, p95 = (np.array(v) for v in zip(*pts, strict=True))
            color, marker, ls = _STYLE[method]
            ax.errorbar(h, med, yerr=[np.zeros_like(med), np.maximum(p95 - med, 0)], color=color, marker=marker,
                        ls=ls, capsize=2, label=method)
        xh = crossover.get(m, math.nan)
        if math.isfinite(xh):
            ax.axvline(xh, color="k", lw=0.8, ls="-.")
            ax.annotate(f"NLP < exhaustive DP\nfrom h ~ {xh:.1f}", (xh, 0.95), xycoords=("data", "axes fraction"),
                        xytext=(4, -4), textcoords="offset points", va="top", fontsize=8)
        horizons = sorted({int(r["horizon"]) for r in rows if r["map"] == m})
        if horizons:
            ax.set_xticks(horizons)  # whole steps only (no 2.5, 7.5)
        log_axis(ax)
        ax.set_xlabel("horizon H [steps]")
        ax.set_title(f"{m} map")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("solve time per step [ms] (median, bar to p95)")
    axes[0][-1].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format=path.suffix.lstrip(".").lower() or None)
    plt.close(fig)
    return path
