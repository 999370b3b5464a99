"""Benchmark: held-out-path accuracy of magopt's survey fit against honest baselines.

A robot log (``magopt.maps.survey.corridor_log``: runs along a ladder of corridors, drop-outs,
Student-t noise with 3 degrees of freedom, 1 % disturbances of 20-60 noise scales) is simulated over
two fields: a synthetic indoor field (``indoor_field``: a 45 uT field with sharp steel-like anomalies
of several uT) and a real one, the 100 x 100 test map of MagNav.jl (test/test_data/test_data_map.mat)
laid on 0.25 m cells, keeping its nT values (pass its path with ``--real``; it is not shipped). The
last run is held out; every method maps the other runs and predicts the held-out run. Methods:

* magopt ``build_map`` with its defaults (``smoothing="auto"``: cross-validated over held-out path
  segments on a log) and with ``smoothing="cv"``; the old fixed default ``Smoothing()`` for reference;
* binned mean at the same cell + linear interpolation of the bin centres (scipy);
* ``scipy.interpolate.griddata`` linear and cubic on all readings;
* a Gaussian process (scikit-learn, Matern 3/2 + white noise, hyperparameters by maximum
  likelihood) on the binned means: the sparse approximation is the binning (at most 1000 bins).

Reported: RMS of prediction minus the true field along the held-out run (``rms_true``), and RMS and
robust RMS (1.4826 MAD) of prediction minus the held-out readings (``rms_read``, ``mad_read``), over
held-out readings every method predicts, as the mean over ``--seeds`` simulated logs (default 5;
seed ``k`` draws the field and the log) with the spread (standard deviation over seeds) after ``+-``.
PASS when magopt's mean ``rms_true`` (default and cv) is at least 10 % below every baseline's; the
per-seed wins (seeds on which it is 10 % below the best baseline of that seed) are printed too. Run:

    python benchmarks/survey_accuracy.py --real /tmp/realdata/test_data_map.mat     # 5 seeds
    python benchmarks/survey_accuracy.py --seeds 1                                  # synthetic only
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

import magopt as mo
from magopt.maps.survey import Smoothing, Survey, build_map, corridor_log, indoor_field

Predictor = Callable[[Survey, NDArray[np.float64], float], NDArray[np.float64]]


def binned(s: Survey, cell: float, stat: str = "mean") -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Bin centres (M, 2) and bin means (M,) of the readings on a grid of ``cell``."""
    ix = np.floor((s.x - s.x.min()) / cell).astype(np.int64)
    iy = np.floor((s.y - s.y.min()) / cell).astype(np.int64)
    key = iy * (ix.max() + 1) + ix
    uk, inv = np.unique(key, return_inverse=True)
    cnt = np.bincount(inv)
    mean = np.bincount(inv, weights=s.value) / cnt
    cx = s.x.min() + (uk % (ix.max() + 1) + 0.5) * cell
    cy = s.y.min() + (uk // (ix.max() + 1) + 0.5) * cell
    return np.column_stack([cx, cy]), mean


def pred_binned_linear(s: Survey, q: NDArray[np.float64], cell: float) -> NDArray[np.float64]:
    from scipy.interpolate import LinearNDInterpolator

    c, m = binned(s, cell)
    return np.asarray(LinearNDInterpolator(c, m)(q), dtype=float)


def pred_griddata(method: str) -> Predictor:
    def f(s: Survey, q: NDArray[np.float64], cell: float) -> NDArray[np.float64]:
        from scipy.interpolate import griddata

        return np.asarray(griddata(s.positions, s.value, q, method=method), dtype=float)

    return f


def pred_gp(s: Survey, q: NDArray[np.float64], cell: float) -> NDArray[np.float64]:
    try:
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
    except ImportError as exc:  # pragma: no cover
        raise SystemExit("the GP baseline needs the 'bench' extra: pip install 'magopt[bench]'") from exc
    c, m = binned(s, cell)
    while c.shape[0] > 1000:  # the sparse approximation: coarser bins
        cell *= 1.25
        c, m = binned(s, cell)
    mu, sd = float(np.mean(m)), float(np.std(m))
    kern = ConstantKernel(1.0) * Matern(length_scale=5 * cell, nu=1.5) + WhiteKernel(0.05)
    gp = GaussianProcessRegressor(kern, normalize_y=False, n_restarts_optimizer=0, random_state=0)
    gp.fit(c, (m - mu) / sd)
    return np.asarray(gp.predict(q) * sd + mu, dtype=float)


def pred_magopt(**kw: object) -> Predictor:
    def f(s: Survey, q: NDArray[np.float64], cell: float) -> NDArray[np.float64]:
        fit = build_map(s, stderr=False, holdout=False, **kw)  # type: ignore[arg-type]
        f.last = fit  # type: ignore[attr-defined]
        return np.asarray(fit.map.value(q, outside="nan"), dtype=float)

    return f


def real_map(path: str) -> mo.MagneticMap:
    import scipy.io

    d = scipy.io.loadmat(path, simplify_cells=True)["map_data"]
    vals = np.asarray(d["map"], dtype=float)
    ny, nx = vals.shape
    return mo.MagneticMap.from_grid(0.25 * np.arange(nx), 0.25 * np.arange(ny), vals)


def run(truth: mo.MagneticMap, seed: int) -> dict[str, dict[str, float]]:
    log = corridor_log(truth, runs=5, rng=seed)
    train = log.subset(log.line < 4)
    test = log.subset(log.line == 4)
    q = test.positions
    true_q = truth.value(q, outside="clamp")
    methods: dict[str, Predictor] = {
        "magopt default": pred_magopt(),
        "magopt cv": pred_magopt(smoothing="cv"),
        "magopt Smoothing() (old default)": pred_magopt(smoothing=Smoothing()),
        "binned mean + linear": pred_binned_linear,
        "griddata linear": pred_griddata("linear"),
        "griddata cubic": pred_griddata("cubic"),
        "GP (binned, Matern 3/2)": pred_gp,
    }
    cell = float("nan")
    preds, secs = {}, {}
    for name, f in methods.items():
        t0 = time.perf_counter()
        preds[name] = f(train, q, cell if np.isfinite(cell) else 0.1)
        secs[name] = time.perf_counter() - t0
        if name == "magopt default":
            cell = f.last.cell  # type: ignore[attr-defined]  # baselines bin on magopt's default cell
    ok = np.all([np.isfinite(p) for p in preds.values()], axis=0)
    out = {}
    for name, p in preds.items():
        e_true = p[ok] - true_q[ok]
        e_read = p[ok] - test.value[ok]
        out[name] = {
            "rms_true": float(np.sqrt(np.mean(e_true**2))),
            "rms_read": float(np.sqrt(np.mean(e_read**2))),
            "mad_read": float(1.4826 * np.median(np.abs(e_read - np.median(e_read)))),
            "coverage": float(np.mean(np.isfinite(p))),
            "time_s": secs[name],
        }
    out["_meta"] = {
        "n_train": float(len(train)),
        "n_test": float(len(test)),
        "scored": float(ok.mean()),
        "cell": cell,
        "noise": log.sigma,
    }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="simulated logs per field (mean +- spread over them)")
    ap.add_argument("--real", default=None, help="path of MagNav.jl's test_data_map.mat (measurement only)")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit(f"--seeds must be >= 1, got {args.seeds}")
    fields: dict[str, Callable[[int], mo.MagneticMap]] = {
        "indoor (synthetic)": lambda seed: indoor_field(rng=1000 + seed),
    }
    if args.real:
        if not Path(args.real).is_file():
            raise SystemExit(f"--real {args.real}: no such file")
        real = real_map(args.real)
        fields["real grid (MagNav.jl test map at 0.25 m)"] = lambda seed: real
    ok_all = True
    for fname, make in fields.items():
        rows: dict[str, list[dict[str, float]]] = {}
        for seed in tqdm(range(args.seeds), desc=fname, unit="seed"):
            for name, r in run(make(seed), seed).items():
                rows.setdefault(name, []).append(r)
        metas = rows.pop("_meta")
        meta = {k: float(np.mean([r[k] for r in metas])) for k in ("n_train", "n_test", "scored", "cell", "noise")}
        print(
            f"\n## {fname}: {args.seeds} seed(s), {meta['n_train']:.0f} training readings (4 runs), "
            f"{meta['n_test']:.0f} held-out (1 run), {100 * meta['scored']:.1f} % scored, cell {meta['cell']:.3g} m, "
            f"t3 noise scale {meta['noise']:.3g} nT"
        )
        cols = ["rms_true", "rms_read", "mad_read", "coverage", "time_s"]
        print("| method | " + " | ".join(cols) + " |")
        print("|---|" + "---|" * len(cols))
        mean = {n: {c: float(np.mean([r[c] for r in rs])) for c in cols} for n, rs in rows.items()}
        spread = {
            n: {c: float(np.std([r[c] for r in rs], ddof=1)) if len(rs) > 1 else 0.0 for c in cols}
            for n, rs in rows.items()
        }
        for n, m in mean.items():
            print(f"| {n} | " + " | ".join(f"{m[c]:.4g} +- {spread[n][c]:.2g}" for c in cols) + " |")
        baselines = [n for n in mean if not n.startswith("magopt")]
        base = min(mean[n]["rms_true"] for n in baselines)
        for n in ("magopt default", "magopt cv"):
            gain = 1.0 - mean[n]["rms_true"] / base
            per_seed = [
                1.0 - rows[n][i]["rms_true"] / min(rows[b][i]["rms_true"] for b in baselines) for i in range(args.seeds)
            ]
            wins = sum(g >= 0.10 for g in per_seed)
            ok = gain >= 0.10
            ok_all &= ok
            seeds_txt = f"{100 * np.mean(per_seed):.1f} +- {100 * np.std(per_seed):.1f} %"
            print(
                f"{n}: {100 * gain:.1f} % below the best baseline's mean rms_true (target >= 10 %): "
                f"{'PASS' if ok else 'FAIL'}; per seed {seeds_txt}, "
                f">= 10 % on {wins} of {args.seeds} seeds"
            )
    print(f"\nload average (1, 5, 15 min): {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
