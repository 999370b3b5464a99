"""Benchmark: build time of magopt.maps.survey.build_map versus the number of readings.

Readings are simulated the way a survey robot takes them: stops scattered uniformly over a square,
four headings per stop (0, 90, 180, 270 deg), Gaussian noise and 2 % large disturbances, from a known
smooth field with a heading model. The square grows with the number of readings so that the density
stays fixed (about 10 readings per 0.25 m cell, i.e. 1e5 readings on ~100 x 100 cells): a sparse
formulation should cost about linearly in the readings; a dense one would go as their square or cube.

Prints one row per size (time of each stage, recovery error) and the log-log slope of time versus
readings (least-squares fit over the sizes). Run:

    python benchmarks/survey.py            # 1e3, 1e4, 1e5 readings
    python benchmarks/survey.py --sizes 1000000 --no-stderr   # the 1e6-reading target (< 2 min)
    python benchmarks/survey.py --quick    # 1e3, 3e3, 1e4
    python benchmarks/survey.py --sizes 10000,100000 --no-stderr --reference OSQP   # interleaved vs cvxpy
    python benchmarks/survey.py --sizes 1000,10000 --no-stderr --solver CLARABEL --interpolation bilinear

The default solver is magopt's own (``SCIPY``: preconditioned conjugate gradients on the sparse
reweighted normal equations); ``--reference OSQP`` also fits every size with the cvxpy solver right
after it (interleaved, same survey) and prints the time ratio and the largest node difference.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Any

import numpy as np
from tqdm import tqdm

import magopt as mo
from magopt.maps.survey import build_map, synthetic_survey

CELL_M = 0.25
READINGS_PER_CELL = 10.0
HEADINGS_DEG = (0.0, 90.0, 180.0, 270.0)
SIGMA_NT = 2.0
OUTLIER_FRACTION = 0.02
TARGET_1E6_S = 120.0  # a 1e6-reading survey fit in under 2 minutes (issue 12)


def truth_map(side: float) -> mo.MagneticMap:
    """A smooth field (wavelengths 4.7-6 m, well resolved by 0.25 m cells) with a slowly varying heading
    model, on a grid twice as fine as the fit's."""
    n = math.ceil(side / (CELL_M / 2)) + 1
    x = np.linspace(0.0, side, n)
    X, Y = np.meshgrid(x, x)
    m = 300.0 * np.sin(2 * np.pi * X / 6.0) * np.cos(2 * np.pi * Y / 5.0) + 80.0 * np.sin(2 * np.pi * (X + Y) / 4.7)
    a = 25.0 + 5.0 * np.sin(2 * np.pi * X / max(side, 1.0))
    b = -15.0 + 5.0 * np.cos(2 * np.pi * Y / max(side, 1.0))
    return mo.MagneticMap.from_grid(x, x, m, heading_cos=a, heading_sin=b)


def run_size(
    n_readings: int, stderr: bool, solver: str, interpolation: str, rng: int, reference: str | None = None
) -> dict[str, Any]:
    side = CELL_M * math.sqrt(n_readings / READINGS_PER_CELL)
    truth = truth_map(side)
    gen = np.random.default_rng(rng)
    stops = gen.uniform(0.0, side, size=(n_readings // len(HEADINGS_DEG), 2))
    survey = synthetic_survey(
        truth, nodes=stops, headings_deg=HEADINGS_DEG, sigma=SIGMA_NT, outlier_fraction=OUTLIER_FRACTION, rng=gen
    )
    t0 = time.perf_counter()
    fit = build_map(survey, cell=CELL_M, stderr=stderr, solver=solver, interpolation=interpolation)
    total = time.perf_counter() - t0
    fitted = fit.map
    ref: dict[str, Any] = {}
    if reference:
        t0 = time.perf_counter()
        other = build_map(survey, cell=CELL_M, stderr=stderr, solver=reference, interpolation=interpolation)
        ref = {
            "ref_total_s": time.perf_counter() - t0,
            "ref_fit_s": dict(other.timings).get("fit", 0.0),
            "max_diff_nT": float(np.max(np.abs(other.map.values - fitted.values))),
        }
    gx, gy = np.meshgrid(fitted.x, fitted.y)
    pts = np.column_stack([gx[fitted.valid], gy[fitted.valid]])
    pts = pts[truth.contains(pts)]
    err = fitted.value(pts, outside="nan") - truth.value(pts)  # at the valid nodes inside the truth's grid
    stages = dict(fit.timings)
    ny, nx = fitted.shape
    return {
        "readings": float(len(survey)),
        "nodes": float(nx * ny),
        "total_s": total,
        "pilot_s": stages.get("pilot", 0.0),
        "fit_s": stages.get("fit", 0.0),
        "diag_s": stages.get("diagnostics", 0.0),
        "rms_err_nT": float(np.sqrt(np.nanmean(err**2))),
        "status": fit.status,
        "sigma_hat_nT": fit.noise_sigma,
        "outliers": float(fit.n_outliers),
        "solves": float(fit.solve_count),
        **ref,
    }


def _fmt(col: str, value: Any) -> str:
    if isinstance(value, str):
        return value
    return f"{value:.0f}" if col in ("readings", "nodes", "outliers") else f"{value:.3g}"


def slope(xs: list[float], ys: list[float]) -> float:
    lx, ly = np.log10(xs), np.log10(ys)
    return float(np.polyfit(lx, ly, 1)[0])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1000,10000,100000", help="comma-separated reading counts")
    ap.add_argument("--quick", action="store_true", help="sizes 1000,3000,10000")
    ap.add_argument("--no-stderr", action="store_true", help="skip the per-node standard errors")
    ap.add_argument("--solver", default="SCIPY", help="SCIPY (magopt's own), or a cvxpy solver: OSQP, CLARABEL, SCS")
    ap.add_argument("--reference", default=None, help="also fit with this solver (interleaved) and compare")
    ap.add_argument("--interpolation", default="cubic", choices=["cubic", "bilinear"], help="data model")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    sizes = [1000, 3000, 10000] if args.quick else [int(float(s)) for s in args.sizes.split(",")]
    build_map(synthetic_survey(truth_map(2.0), sigma=1.0, rng=0), cell=CELL_M, stderr=False)  # warm-up imports
    rows = []
    for n in tqdm(sizes, desc="survey build", unit="size"):
        rows.append(
            run_size(
                n,
                not args.no_stderr,
                args.solver.upper(),
                args.interpolation,
                args.seed,
                args.reference.upper() if args.reference else None,
            )
        )
    cols = [
        "readings",
        "nodes",
        "total_s",
        "pilot_s",
        "fit_s",
        "diag_s",
        "rms_err_nT",
        "sigma_hat_nT",
        "outliers",
        "status",
    ]
    if args.reference:
        cols[-1:-1] = ["ref_total_s", "ref_fit_s", "max_diff_nT"]
    print(
        f"# survey.build_map, cell {CELL_M} m, {READINGS_PER_CELL:g} readings per cell, noise {SIGMA_NT} nT, "
        f"{100 * OUTLIER_FRACTION:g} % outliers, solver {args.solver.upper()}, stderr {not args.no_stderr}, "
        f"interpolation {args.interpolation}"
    )
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(_fmt(c, r[c]) for c in cols) + " |")
    if len(rows) >= 2:
        xs = [r["readings"] for r in rows]
        print(f"log-log slope of total time vs readings: {slope(xs, [r['total_s'] for r in rows]):.2f}")
        print(f"log-log slope of fit time vs readings:   {slope(xs, [r['fit_s'] for r in rows]):.2f}")
    if args.reference:
        for r in rows:
            print(
                f"{r['readings']:.0f} readings: fit {r['fit_s']:.3g} s vs {args.reference.upper()} "
                f"{r['ref_fit_s']:.3g} s ({r['ref_fit_s'] / r['fit_s']:.1f}x), total {r['total_s']:.3g} vs "
                f"{r['ref_total_s']:.3g} s, largest node difference {r['max_diff_nT']:.2g} nT"
            )
    for r in rows:
        if r["readings"] >= 9e5:
            ok = r["total_s"] < TARGET_1E6_S
            print(
                f"{r['readings']:.0f} readings in {r['total_s']:.1f} s (target < {TARGET_1E6_S:.0f} s): "
                f"{'PASS' if ok else 'FAIL'}"
            )
    print(f"load average (1, 5, 15 min): {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
