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
3. depth 3 on a 41 x 41 grid under 1 s per step (the old target; issue 15: <= 0.1 s);
4. issue 15: depth 1 on a 41 x 41 grid with 5 actions <= 1.0 ms per ``plan()``, beside an in-run
   batched numpy reference of the same expectation on a shared reading grid
   (``batched_grid_eer`` below: the same diffusion, map reads, 6-sigma cut and trapezoid rule,
   written for speed), timed interleaved with the planner in this process.

Where the time of a depth-1 plan goes (``--stages``, also printed by the full run): the
plan's compiled steps timed one by one, interleaved, best of the repetitions.

A scale table follows: depth 1-6 on a 41 x 41 grid and depth 1-3 on 81 x 81, 201 x 201 and
401 x 401 windows (the window keeps its extent in metres, so the cells shrink as it grows); a
case over the planner's default work budget (``max_work``) is reported as "over budget".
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


def batched_grid_eer(prob, planner, gb):
    """The same expectation as ``EERPlanner.expected_entropy_reduction`` (grid belief, one heading layer), batched.

    Written for speed with numpy: the diffused window, every (action, cell) read in one map call,
    one shared reading grid for all actions, each cell's 6-sigma band of nodes as one (N, K) block
    and the accumulation by ``bincount``.
    """
    veh = prob.vehicle
    dxc, dyc = gb.cell
    m = planner.arc_steps
    p = diffuse(np.asarray(gb.prob), m * veh.sigma_xy**2 / dxc**2, m * veh.sigma_xy**2 / dyc**2)[0]
    j, i = np.nonzero(p > planner.mass_floor * p.max())
    q = p[j, i] / p[j, i].sum()
    h0 = -float(np.sum(q * (np.log(q) - math.log(gb.cell_area))))
    th = float(gb.headings[0])
    om = planner.arcs  # (A, m)
    ex = np.zeros(om.shape[0])
    ey = np.zeros(om.shape[0])
    t = np.full(om.shape[0], th)
    for k in range(om.shape[1]):
        ex += veh.step_length * np.cos(t)
        ey += veh.step_length * np.sin(t)
        t = t + om[:, k] * veh.dt
    x0 = gb.x[i] + gb.offsets[0, 0]
    y0 = gb.y[j] + gb.offsets[0, 1]
    xy = np.column_stack([(x0[None, :] + ex[:, None]).ravel(), (y0[None, :] + ey[:, None]).ravel()])
    h = prob.map.value(xy, outside="nan")
    g = prob.map.gradient(xy, outside="nan")
    sg0 = prob.sigma / math.sqrt(planner.readings_on(m))
    sg = np.sqrt(sg0**2 + (g[:, 0] ** 2 * dxc**2 + g[:, 1] ** 2 * dyc**2) / 12.0)
    na, n = om.shape[0], q.size
    act = np.repeat(np.arange(na), n)
    qq = np.tile(q, na)
    ok = np.isfinite(h)
    h, sg, act, qq = h[ok], sg[ok], act[ok], qq[ok]
    dz = planner.z_step * sg0
    lo = float(h.min()) - 6.0 * float(sg.max())
    nz = math.floor((float(h.max()) + 6.0 * float(sg.max()) - lo) / dz) + 2
    t0 = np.maximum(np.ceil((h - 6.0 * sg - lo) / dz), 0).astype(np.int64)
    t1 = np.minimum(np.floor((h + 6.0 * sg - lo) / dz), nz - 1).astype(np.int64)
    kk = int((t1 - t0).max()) + 1
    idx = t0[:, None] + np.arange(kk)[None, :]  # (N, K) node of each band entry
    r = (lo + idx * dz - h[:, None]) / sg[:, None]
    lg = np.log(qq / sg)[:, None] - 0.5 * r * r
    gv = np.where(idx <= t1[:, None], np.exp(lg), 0.0)
    flat = (act[:, None] * nz + np.minimum(idx, nz - 1)).ravel()
    e = np.bincount(flat, gv.ravel(), minlength=na * nz).reshape(na, nz)
    sl = np.bincount(flat, (gv * lg).ravel(), minlength=na * nz).reshape(na, nz)
    with np.errstate(divide="ignore", invalid="ignore"):
        elog = np.where(e > 0, e * np.log(np.where(e > 0, e, 1.0)), 0.0)
    eh = math.log(gb.cell_area) - (sl - elog).sum(axis=1) / e.sum(axis=1)
    return h0 - eh


def interleaved(fns, reps, medians=None):
    """Best-of-``reps`` seconds per call of each function, the calls interleaved (a loaded machine hits all alike).

    ``medians``, a dict, receives the median seconds per call of each function as well.
    """
    for fn in fns.values():
        fn()  # warm (numba compile, caches)
    times = {k: [] for k in fns}
    for _ in range(reps):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    if medians is not None:
        medians.update({k: statistics.median(v) for k, v in times.items()})
    return {k: min(v) for k, v in times.items()}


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
    ap.add_argument("--stages", action="store_true", help="only the depth-1 stage table")
    args = ap.parse_args(argv)
    reps = 3 if args.quick else 7
    prob = setting()
    cell = max(prob.map.spacing)
    if args.stages:
        stage_table(prob, 100 if args.quick else 400)
        return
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
    # the batched numpy reference, interleaved with the planner (plan() and the bare expectation)
    bat = batched_grid_eer(prob, pl41, bel41)
    agree_b = float(np.max(np.abs(bat - ours)))
    med_ = {}
    tb_ = interleaved({
        "plan": lambda: pl41.plan(bel41),
        "eer": lambda: pl41.expected_entropy_reduction(bel41),
        "batched": lambda: batched_grid_eer(prob, pl41, bel41),
    }, 60 if args.quick else 200, med_)
    pl3 = EERPlanner(prob.with_(horizon=15), belief="grid", depth=3, window=41, max_work=1e12)
    med3 = {}
    t3_best = interleaved({"d3": lambda: pl3.plan(bel41)}, 3 if args.quick else 7, med3)["d3"]

    print()
    print(f"load average (1, 5, 15 min) at the end of the timings: {os.getloadavg()}")
    print(f"{'belief':32s} {'depth':>5s} {'ms / step':>11s}")
    for label, depth, t in rows:
        print(f"{label:32s} {depth:5d} {t * 1e3:11.2f}")
    print()
    print(f"loop reference (41x41, depth 1): {ref_t * 1e3:.1f} ms; max |EER difference| = {agree:.2e} nats")
    print(f"batched numpy reference (41x41, depth 1, best of interleaved calls): {tb_['batched'] * 1e3:.3f} ms; "
          f"max |EER difference| = {agree_b:.2e} nats")
    print(f"  plan() {tb_['plan'] * 1e3:.3f} ms ({tb_['plan'] / tb_['batched']:.2f}x the reference), "
          f"expected_entropy_reduction() {tb_['eer'] * 1e3:.3f} ms ({tb_['eer'] / tb_['batched']:.2f}x)")
    print(f"  medians of the same calls: plan() {med_['plan'] * 1e3:.3f} ms, expected_entropy_reduction() "
          f"{med_['eer'] * 1e3:.3f} ms, reference {med_['batched'] * 1e3:.3f} ms; depth 3 plan() best "
          f"{t3_best * 1e3:.1f} ms, median {med3['d3'] * 1e3:.1f} ms")
    tb = median_time(lambda: GridBelief.from_particles(broad_particles(1000, 41, cell, seed=2), cell, (41, 41)), reps)
    print(f"binning 1000 particles to a 41x41 grid: {tb * 1e3:.2f} ms")
    print()
    stage_table(prob, 100 if args.quick else 400)
    print()
    scale_table(prob, args.quick)
    print()
    tp = results[("particles", 1000, None, 1)]
    t3 = results[("grid", 41, None, 3)]
    t1b = tb_["plan"]
    targets = [
        ("depth 1, 41x41, 5 actions >= 50x faster than the loop reference", ref_t / t1b, 50.0, "x"),
        ("particles 1000, depth 1 >= 50x faster than 0.78 s (published)", PUBLISHED_1000_S / tp, 50.0, "x"),
        ("depth 3, 41x41 < 1 s per step", t3, 1.0, "s"),
        ("issue 15: depth 1, 41x41, 5 actions <= 1.0 ms per plan() (best)", t1b, 1.0e-3, "s="),
        ("issue 15: depth 3, 41x41 <= 0.1 s per plan() (best)", t3_best, 0.1, "s="),
    ]
    print(f"load average (1, 5, 15 min): {os.getloadavg()}")
    print(f"{'target':68s} {'measured':>10s}  result")
    for name, val, goal, unit in targets:
        ok = val >= goal if unit == "x" else (val <= goal if unit == "s=" else val < goal)
        shown = f"{val:.1f}x" if unit == "x" else (f"{val * 1e3:.3f} ms" if val < 0.1 else f"{val:.3f} s")
        print(f"{name:68s} {shown:>10s}  {'PASS' if ok else 'FAIL'}")
    if agree > 1e-3:
        print(f"WARNING: the reference and the planner disagree by {agree:.2e} nats")
    if agree_b > 1e-9:
        print(f"WARNING: the batched reference and the planner disagree by {agree_b:.2e} nats")


def stage_table(prob, reps):
    """Where a depth-1 plan() on 41 x 41 cells goes: each step timed alone, interleaved, best of ``reps``."""
    from magopt.guidance.planners.eer import _grid as quad_grid
    from magopt.guidance.planners.eer import quadrature as quad

    cell = max(prob.map.spacing)
    gb = GridBelief.from_particles(broad_particles(20_000, 41, cell), cell, (41, 41))
    pl = EERPlanner(prob, belief="grid", window=41)
    node = pl._node(gb)
    setup = pl._setup(node, prob.goal_xy, gb)
    pred = node.predict(setup)
    kx, ky = setup.kernels
    ddx, ddy = setup.arcs.displacement(node.headings)
    units = (pred.extra["j"], pred.extra["i"], pred.extra["k"])
    h, q, sg = pred.h, pred.mass, pred.sig
    args = quad._unit_args(h, q, sg, setup.z_step * setup.sigma, quad.RCUT, quad._MAX_Z)
    _, _, nz, t0s, t1s, xs, qs, cap = args
    ex, lq = np.exp(xs), np.log(qs)

    def fresh_paths():
        setup._path_cache.clear()
        setup.mean_paths(np.zeros(0))

    steps = {
        "plan() (all of it)": lambda: pl.plan(gb),
        "root node (crop) + setup (map statistics)": lambda: pl._setup(pl._node(gb), prob.goal_xy, gb),
        "diffusion + unit selection (compiled)": lambda: quad_grid.diffuse_units(node.p, kx, ky, 1e-9),
        "map reads: value, gradient, widths (compiled)": lambda: setup.read_grid(
            node.xc, node.yc, node.offsets, node.headings, ddx, ddy, units, node.cell),
        "quadrature: node ranges and exp arguments (compiled)": lambda: quad._unit_args(
            h, q, sg, setup.z_step * setup.sigma, quad.RCUT, quad._MAX_Z),
        "quadrature: exp and log (numpy, vectorised)": lambda: (np.exp(xs), np.log(qs)),
        "quadrature: Gaussian recurrences over the z nodes (compiled)": lambda: quad._zsums_pass(
            h, pred.starts, nz, cap, t0s, t1s, ex, xs, qs, lq),
        "prior entropy (compiled)": lambda: quad.hist_entropy(pred.mass, pred.starts, setup.area),
        "mean paths: rollout, margin, goal term": fresh_paths,
    }
    best = interleaved(steps, reps)
    total = best["plan() (all of it)"]
    print(f"where a depth-1 plan() goes (41x41 cells, {h.shape[1]} units x {h.shape[0]} arcs, {nz} z nodes, "
          f"{float(np.mean(np.maximum(t1s - t0s + 1, 0))):.1f} nodes per unit; best of {reps} interleaved calls; "
          f"load average {os.getloadavg()})")
    for k, t in best.items():
        print(f"  {k:62s} {t * 1e6:8.1f} us {100 * t / total:5.1f} %")
    rest = total - sum(t for k, t in best.items() if k != "plan() (all of it)")
    print(f"  {'the rest: Python between the steps, Plan, dispatch':62s} {rest * 1e6:8.1f} us "
          f"{100 * rest / total:5.1f} %")


def scale_table(prob, quick):
    """ms per plan() by grid window and depth; beyond the planner's default work budget: "over budget"."""
    extent = 41 * max(prob.map.spacing)  # the window's side in metres, kept as it grows
    depths = range(1, 7)
    windows = (41, 81, 201, 401)
    print(f"scale: ms per plan(), field map, broad belief filling a {extent:.0f} m window, 5 actions, "
          f"5 steps per arc; load average {os.getloadavg()}")
    print(f"{'window':>10s} {'cell m':>7s}" + "".join(f"{'depth ' + str(d):>13s}" for d in depths))
    for w in windows:
        cell = extent / w
        parts = broad_particles(max(20_000, 4 * w * w), w, cell, seed=3)
        gb = GridBelief.from_particles(parts, cell, (w, w))
        row = f"{w:>4d}x{w:<5d} {cell:7.3f}"
        for d in depths:
            pl = EERPlanner(prob.with_(horizon=5 * d), belief="grid", depth=d, window=w, cell=cell, max_work=1e14)
            work = pl.work_estimate(w * w)
            if work > 2e7:  # the default max_work
                row += f"{'over budget':>13s}"
                continue
            reps = 1 if work > 2e6 else (5 if quick else 11)
            t = interleaved({"p": lambda pl=pl, gb=gb: pl.plan(gb)}, reps)["p"]
            row += f"{t * 1e3:13.2f}"
        print(row)


if __name__ == "__main__":
    main()
