"""Build a map from a simulated survey of the built-in lab, as the paper's robot would have taken it.

The robot stops at every node of the lab's 25 cm grid and reads the scalar magnetometer facing
east, north, west and south; the sensor is noisy and a few readings are hit by large disturbances.
``magopt.maps.survey.build_map`` fits the anomaly and the sinusoidal heading model (robust Huber loss),
and ``compare`` says how well the fitted map agrees with the truth (the paper's repeated surveys
agreed to 3 % on average). A second, independent survey gives the repeatability figure.

Writes to --out: ``survey.csv`` (the simulated readings), ``lab_fitted.nc`` (the map) and
``build_map_from_survey.png`` (true vs fitted vs difference, for the anomaly and the heading model).

Run:  MPLBACKEND=Agg python examples/build_map_from_survey.py --out out/
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import magopt as mo
from magopt.maps.survey import Survey, build_map, compare, synthetic_survey


def panel(ax, m, grid, title, cmap="viridis", vlim=None):
    dx, dy = m.spacing
    extent = (m.x[0] - dx / 2, m.x[-1] + dx / 2, m.y[0] - dy / 2, m.y[-1] + dy / 2)  # pixels centred on nodes
    kw = {"origin": "lower", "extent": extent, "cmap": cmap, "aspect": "equal"}
    if vlim is not None:
        kw.update(vmin=vlim[0], vmax=vlim[1])
    im = ax.imshow(grid, **kw)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    plt.colorbar(im, ax=ax, shrink=0.8, label="nT")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out", help="output folder")
    ap.add_argument("--sigma", type=float, default=5.0, help="sensor noise, nT")
    ap.add_argument("--outliers", type=float, default=0.05, help="fraction of disturbed readings")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    lab = mo.maps.builtin("lab")
    survey = synthetic_survey(lab, sigma=args.sigma, outlier_fraction=args.outliers, rng=args.seed)
    csv_path = survey.write_csv(out / "survey.csv")
    print(f"simulated {len(survey)} readings of the lab ({int(survey.disturbed.sum())} disturbed) -> {csv_path}")

    readings = Survey.read_csv(csv_path)  # what a user would do with their own file
    fit = build_map(readings)
    lsq = build_map(readings, loss="lsq", stderr=False)
    print("\n== Huber fit ==")
    print(fit.summary())
    caught = int(np.sum(fit.outliers & survey.disturbed))
    print(f"disturbed readings flagged: {caught} of {int(survey.disturbed.sum())}")
    if fit.holdout is not None:  # cross-validation over held-out blocks: the error to expect off the survey
        print(f"expected error at unsurveyed positions: RMS {fit.holdout.rms:.1f} nT ({fit.holdout.kind})")
    centre_se = float(fit.map.value_std([[0.0, 1.5]], outside="nan")[0])
    print(f"map standard error at the lab centre: {centre_se:.1f} nT")
    fit.map.save(out / "lab_fitted.nc")  # the standard errors travel with the map (netCDF anomaly_std)

    truth_vs_fit = compare(lab, fit.map)
    print("\n== compare(lab, fitted map) ==")
    print(truth_vs_fit.summary())
    print("\n== compare(lab, least-squares map): outliers leak into plain least squares ==")
    print(compare(lab, lsq.map).summary())

    second = build_map(synthetic_survey(lab, sigma=args.sigma, outlier_fraction=args.outliers, rng=args.seed + 1))
    print("\n== compare(survey 1, survey 2): repeatability ==")
    print(compare(fit.map, second.map).summary())

    fig, axes = plt.subplots(3, 3, figsize=(14, 10), constrained_layout=True)
    rows = [
        ("anomaly m", lab.values, fit.map.values),
        ("heading coefficient a (cos)", lab.heading_cos, fit.map.heading_cos),
        ("heading coefficient b (sin)", lab.heading_sin, fit.map.heading_sin),
    ]
    for ax_row, (name, true_grid, fit_grid) in zip(axes, rows, strict=True):
        lo, hi = float(np.min(true_grid)), float(np.max(true_grid))
        panel(ax_row[0], lab, true_grid, f"true {name}", vlim=(lo, hi))
        panel(ax_row[1], fit.map, fit_grid, f"fitted {name}", vlim=(lo, hi))
        diff = fit_grid - true_grid
        d = float(np.max(np.abs(diff)))
        rms = float(np.sqrt(np.mean(diff**2)))
        panel(ax_row[2], fit.map, diff, f"fitted - true (RMS {rms:.2f} nT)", cmap="RdBu_r", vlim=(-d, d))
    fig.suptitle(
        f"lab survey: {len(survey)} readings, noise {args.sigma:g} nT, {100 * args.outliers:g} % disturbed; "
        f"Huber fit, mean relative difference {100 * truth_vs_fit.mean_rel_diff:.2f} %"
    )
    png = out / "build_map_from_survey.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    print(f"\nwrote {png} and {out / 'lab_fitted.nc'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
