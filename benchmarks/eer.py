"""Benchmark of the EER planner: time per planning step, grid and particle beliefs, depth 1-3.

Run by hand (2 cores are enough)::

    python benchmarks/eer.py            # full table
    python benchmarks/eer.py --quick    # fewer repetitions

Setting: the built-in ``field`` map (2 m cells), a vehicle scaled like the
paper's (0.4 m per step, 8 cm position noise per step, so an arc is 5 steps
of one cell), the paper's five yaw rates, and a broad Gaussian belief whose
+-3 sd fills the grid window (so every cell of the 41 x 41 or 81 x 81 window
is computed). Times are medians of repeated calls.

Targets (measured side by side in this run):

1. depth 1 on a 41 x 41 grid with 5 actions at least 50x faster than a
   straightforward loop over actions and cells computing the same
   expectation (``reference_grid_eer`` below: per-cell motion and map reads,
   numpy over the z nodes only);
2. particle-based depth 1 with 1000 particles at least 50x faster than the
   0.78 s per step that a public particle-based EER guidance implementation
   reports for 1000 particles (i.e. under 15.6 ms);
3. depth 3 on a 41 x 41 grid under 1 s per step.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numpy as np
from tqdm import tqdm

import magopt as mo
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.grid_belief import GridBelief, diffuse
from magopt.guidance.planners.eer import EERPlanner

PUBLISHED_1000_S = 0.78  # s per step, a public particle-based EER implementation, 1000 particles


def setting():
    m = mo.maps.builtin("field")
    veh = mo.Unicycle(speed=0.4, sigma_xy=0.08)
    prob = mo.GuidanceProblem(m, veh, goal=(150.0, 100.0), w_obs=1.5)
    return prob


def broad_particles(n, window, cell, seed=0):
    rng = np.random.default_rng(seed)
    sd = window * cell / 6.0
    p = np.column_stack([rng.normal(0.0, sd, n), rng.normal(0.0, sd, n), rng.normal(0.3, 0.05, n)])
    return ParticleBelief(p, cell=cell)


def reference_grid_eer(prob, planner, gb):
    """Straightforward loops over actions and cells (same model and quadrature rule as the planner)."""
    veh = prob.vehicle
    dx, dy = gb.cell
    p = diffuse(np.asarray(gb.prob), planner.arc_steps * veh.sigma_xy**2 / dx**2,
                planner.arc_steps * veh.sigma_xy**2 / dy**2)[0]
    sig0 = prob.sigma / math.sqrt(planner.readings_on(planner.arc_steps))
    # the reading's information: from the belief moved and diffused along the arc (before the reading)
    marg = p[p > 1e-9 * p.max()]
    marg = marg / marg.sum()
    h0 = -float(np.sum(marg * np.log(marg / gb.cell_area)))
    th = float(gb.headings[0])
    out = []
    for om in planner.arcs:
        cells, hs, ss = [], [], []
        for j in range(p.shape[0]):
            for i in range(p.shape[1]):
                if p[j, i] <= 1e-9 * marg.max():
                    continue
                x, y, t = gb.x[i], gb.y[j], th
                for w in om:  # the arc, step by step
                    x, y, t = x + veh.step_length * math.cos(t), y + veh.step_length * math.sin(t), t + w * veh.dt
                pt = np.array([[x, y]])
                v = prob.map.value(pt, outside="nan")[0]
                if not math.isfinite(v):
                    continue
                g = prob.map.gradient(pt)[0]
                cells.append(p[j, i])
                hs.append(v)
                ss.append(math.sqrt(sig0**2 + (g[0] ** 2 * dx**2 + g[1] ** 2 * dy**2) / 12.0))
        q = np.asarray(cells) / sum(cells)
        hs = np.asarray(hs)
        ss = np.asarray(ss)
        z = np.arange(hs.min() - 6 * ss.max(), hs.max() + 6 * ss.max(), planner.z_step * sig0)
        ev = np.zeros(z.size)
        slog = np.zeros(z.size)
        for qi, hi, si in zip(q, hs, ss, strict=True):  # one cell at a time, numpy over z
            u = qi / si * np.exp(-0.5 * ((z - hi) / si) ** 2)
            ev += u
            with np.errstate(divide="ignore"):
                slog += np.where(u > 0, u * np.log(np.where(u > 0, u, 1.0)), 0.0)
        ok = ev > 0
        eh = math.log(gb.cell_area) - float(np.sum(slog[ok] - ev[ok] * np.log(ev[ok]))) / float(ev.sum())
        out.append(h0 - eh)
    return np.asarray(out)


def median_time(fn, reps):
    fn()  # warm (numba compile, caches)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = ap.parse_args(argv)
    reps = 3 if args.quick else 7
    prob = setting()
    cell = max(prob.map.spacing)
    rows = []
    cases = []
    for window in (41, 81):
        for hb in (None, 8):
            for depth in (1, 2, 3):
                cases.append(("grid", window, hb, depth))
    for n in (500, 1000):
        for depth in (1, 2, 3):
            cases.append(("particles", n, None, depth))
    # grid beliefs are given binned (as a GridFilter gives them); binning 1000 particles costs ~0.1 ms
    parts = {w: broad_particles(20_000, w, cell) for w in (41, 81)}
    grids = {
        (w, hb): GridBelief.from_particles(parts[w], cell, (w, w), heading_bins=hb)
        for w in (41, 81)
        for hb in (None, 8)
    }
    results = {}
    for mode, size, hb, depth in tqdm(cases, desc="EER benchmark"):
        if mode == "grid":
            bel = grids[(size, hb)]
            # depth d: d arcs of 5 steps (the problem's horizon is the look-ahead)
            pl = EERPlanner(prob.with_(horizon=5 * depth), belief="grid", depth=depth, window=size, max_work=1e12)
            label = f"grid {size}x{size}" + (f", {hb} heading bins" if hb else "")
        else:
            bel = broad_particles(size, 41, cell, seed=1)
            pl = EERPlanner(prob.with_(horizon=5 * depth), belief="particles", depth=depth)
            label = f"particles {size}"
        r = reps if depth < 3 or (mode == "grid" and size == 41 and hb is None) else max(1, reps // 3)
        t = median_time(lambda pl=pl, bel=bel: pl.plan(bel), r)
        results[(mode, size, hb, depth)] = t
        rows.append((label, depth, t))

    # the loop reference, same run, and a check that it computes the same numbers
    pl41 = EERPlanner(prob, belief="grid", window=41)
    bel41 = grids[(41, None)]
    ref_t = median_time(lambda: reference_grid_eer(prob, pl41, bel41), 1 if args.quick else 3)
    ref = reference_grid_eer(prob, pl41, bel41)
    ours = pl41.expected_entropy_reduction(bel41)
    agree = float(np.max(np.abs(ref - ours)))

    print()
    print(f"load average (1, 5, 15 min) at the end of the timings: {os.getloadavg()}")
    print(f"{'belief':32s} {'depth':>5s} {'ms / step':>11s}")
    for label, depth, t in rows:
        print(f"{label:32s} {depth:5d} {t * 1e3:11.2f}")
    print()
    print(f"loop reference (41x41, depth 1): {ref_t * 1e3:.1f} ms; max |EER difference| = {agree:.2e} nats")
    tb = median_time(lambda: GridBelief.from_particles(broad_particles(1000, 41, cell, seed=2), cell, (41, 41)), reps)
    print(f"binning 1000 particles to a 41x41 grid: {tb * 1e3:.2f} ms")
    print()
    t1 = results[("grid", 41, None, 1)]
    tp = results[("particles", 1000, None, 1)]
    t3 = results[("grid", 41, None, 3)]
    targets = [
        ("depth 1, 41x41, 5 actions >= 50x faster than the loop reference", ref_t / t1, 50.0, "x"),
        ("particles 1000, depth 1 >= 50x faster than 0.78 s (published)", PUBLISHED_1000_S / tp, 50.0, "x"),
        ("depth 3, 41x41 < 1 s per step", t3, 1.0, "s"),
    ]
    print(f"{'target':68s} {'measured':>10s}  result")
    for name, val, goal, unit in targets:
        ok = val >= goal if unit == "x" else val < goal
        shown = f"{val:.1f}x" if unit == "x" else f"{val:.3f} s"
        print(f"{name:68s} {shown:>10s}  {'PASS' if ok else 'FAIL'}")
    if agree > 1e-3:
        print(f"WARNING: the reference and the planner disagree by {agree:.2e} nats")


if __name__ == "__main__":
    main()
