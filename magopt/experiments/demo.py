"""``magopt demo``: the planners side by side on the built-in lab map.

The demo runs the paper's lab mission (from (-2, 0.5) to (2, 2.5), 1000
particles, 100 nT noise, P0 = diag(0.1², 0.1², (2°)²), horizon 5,
``W_goal = 1``, ``W_obs = 1.5``) for each planner over a few paired seeds,
prints a comparison table (means over seeds), and writes figures and a CSV
table into the output folder.
"""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from magopt._atomic import atomic_open

__all__ = ["DEMO_PLANNERS", "run_demo"]

#: Planners compared by the demo, in table order.
DEMO_PLANNERS: tuple[str, ...] = ("goal", "dp", "nlp", "eer")


def run_demo(out: Path, seeds: int = 3, quick: bool = False) -> int:
    """Run the demo and write its outputs.

    Parameters
    ----------
    out : Path
        Output folder (created).
    seeds : int
        Number of paired seeds per planner (>= 1).
    quick : bool
        Use 300 particles and one seed (a smoke run).

    Returns
    -------
    int
        Exit status 0.
    """
    from magopt import plot
    from magopt.errors import InvalidInputError
    from magopt.experiments.tables import run_table
    from magopt.sim.scenario import Scenario

    if seeds < 1:
        raise InvalidInputError(f"--seeds must be >= 1, got {seeds}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n_particles = 300 if quick else 1000
    n_seeds = 1 if quick else int(seeds)
    # the paper's lab mission: 5 cm steps with 1 cm position noise, P0 = diag(0.1², 0.1², (2°)²), 250 steps at most
    base = Scenario.from_map("lab", speed=0.05, sigma_xy=0.01, p0_std=(0.1, 0.1, math.radians(2.0)),
                             particles=n_particles, steps=250, w_goal=1.0, w_obs=1.5, horizon=5, sigma=100.0)
    m = base.map
    names = list(DEMO_PLANNERS)
    print(
        f"magopt demo: lab map {m.shape[1]}x{m.shape[0]} nodes, planners {', '.join(names)}, "
        f"{n_seeds} paired seed(s), {n_particles} particles"
    )
    from tqdm.auto import tqdm

    runs: dict[str, list[Any]] = {}
    with tqdm(total=len(names) * n_seeds, desc="demo runs") as bar:
        for name in names:
            sc = replace(base, w_obs=0.0) if name == "goal" else base
            planner = sc.planner(name)
            runs[name] = []
            for s in range(n_seeds):
                runs[name].append(sc.run(planner, rng=1000 + s))
                bar.update(1)
    # time averages over the first steps every run has, so a longer run does not look better
    window = min(r.steps for rs in runs.values() for r in rs)
    windowed = {name: [r.summary(window=window) for r in runs[name]] for name in names}
    rows: list[tuple[str, dict[str, Any]]] = []
    for name in names:
        summaries = windowed[name]
        mean: dict[str, Any] = {
            k: float(np.mean([sm[k] for sm in summaries])) for k in summaries[0] if k not in ("termination", "reached")
        }
        mean["reached"] = f"{sum(sm['reached'] for sm in summaries)}/{len(summaries)}"
        mean["steps"] = round(mean["steps"])
        mean["planner_failures"] = int(sum(sm["planner_failures"] for sm in summaries))
        rows.append((name, mean))
    print(f"means over {n_seeds} seed(s); time series averaged over the first {window} steps of every run")
    print("\n".join(run_table(rows)))
    with atomic_open(out / "summary.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        keys = list(rows[0][1])
        w.writerow(["planner", *keys])
        for name, sm in rows:
            w.writerow([name, *[sm[k] for k in keys]])
    plot.run_comparison(m, [runs[n][0] for n in names], names, path=out / "paths_lab.png",
                        title="lab map, seed 1000: true (solid) and estimated (dashed) paths")
    plot.covariance_traces({n: runs[n] for n in names}, path=out / "cov_trace.png")
    plot.entropies({n: runs[n] for n in names}, path=out / "entropy.png")
    plot.bars(
        names,
        [float(np.mean([sm["mean_cov_trace"] for sm in windowed[n]])) for n in names],
        [float(np.std([sm["mean_cov_trace"] for sm in windowed[n]])) for n in names],
        ylabel=f"mean trace of position covariance, first {window} steps [m$^2$]",
        path=out / "mean_trace_bars.png",
        title="lab map, W_obs = 1.5 (goal: W_obs = 0), mean ± std over seeds",
    )
    written = ("summary.csv", "paths_lab.png", "cov_trace.png", "entropy.png", "mean_trace_bars.png")
    print("wrote " + ", ".join(str(out / f) for f in written))
    return 0
