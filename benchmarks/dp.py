"""DP planner timing: horizons 1..8, 3/5/7 actions, full vs pruned, against a naive recursive reference.

The naive reference is the paper's recursion written the straightforward way: a recursive
pure-Python function over the tree that calls scipy's ``RectBivariateSpline`` (the map's own
fitted spline) once per derivative per node. It computes the same normalised cost and is
checked to find the same optimum.

Run: ``python benchmarks/dp.py [--quick] [--map lab]``. Prints a table; targets (same run):
horizon 5 with 5 actions >= 100x faster than the naive reference and < 0.5 ms per step;
pruned horizon 8 (5 actions) < 20 ms per step.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from tqdm import tqdm

import magopt as mo
from magopt.guidance.planners.dp import DPPlanner
from magopt.maps._bicubic import fit_spline


def naive_plan(prob: mo.GuidanceProblem, spline, start, actions):
    """Recursive pure-Python DP calling scipy's spline per point (the reference)."""
    nz = prob.normalization
    veh = prob.vehicle
    ell = veh.step_length
    g = prob.goal_xy
    tiny = (1e-6 * ell) ** 2
    (fx0, fx1), (fy0, fy1) = prob.inner_bounds
    eps = nz.eps

    def dist(x, y):
        return math.sqrt((x - g[0]) ** 2 + (y - g[1]) ** 2 + tiny)

    def stage(x0, y0, x, y, th):
        hx = float(spline.ev(x, y, dx=1))
        hy = float(spline.ev(x, y, dy=1))
        hxx = float(spline.ev(x, y, dx=2))
        hxy = float(spline.ev(x, y, dx=1, dy=1))
        hyy = float(spline.ev(x, y, dy=2))
        c, s = math.cos(th), math.sin(th)
        r0 = ell * (hxx * c + hxy * s)
        r1 = ell * (hxy * c + hyy * s)
        a = hx * hx + r0 * r0
        b = hx * hy + r0 * r1
        d = hy * hy + r1 * r1
        m = -math.log(a * d - b * b + eps)
        info = math.tanh((m - nz.info_center) / nz.info_scale)
        return prob.w_goal * (dist(x, y) - dist(x0, y0)) / ell + prob.w_obs * info

    def rec(x, y, th, depth):
        if depth == prob.horizon:
            return 0.0, []
        nx = x + veh.speed * math.cos(th) * veh.dt
        ny = y + veh.speed * math.sin(th) * veh.dt
        if not (fx0 <= nx <= fx1 and fy0 <= ny <= fy1):
            return math.inf, []
        best, seq = math.inf, []
        for w in actions:
            th2 = th + w * veh.dt
            c = stage(x, y, nx, ny, th2)
            rest, tail = rec(nx, ny, th2, depth + 1)
            if c + rest < best:
                best, seq = c + rest, [w, *tail]
        return best, seq

    return rec(float(start[0]), float(start[1]), float(start[2]), 0)


def time_plans(planner: DPPlanner, starts: np.ndarray, reps: int) -> float:
    planner.plan(starts[0])  # compile / warm
    times = []
    for r in range(reps):
        s = starts[r % len(starts)]
        t0 = time.perf_counter()
        planner.plan(s)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--map", default="lab", help="built-in map name or file")
    args = ap.parse_args()
    m = mo.maps.resolve(args.map)
    base = mo.GuidanceProblem(m, mo.Unicycle(), goal=(2.0, 2.5) if args.map == "lab" else tuple(
        np.mean(m.bounds, axis=1)), w_goal=1.0, w_obs=1.5, horizon=5)
    rng = np.random.default_rng(0)
    (x0, x1), (y0, y1) = base.inner_bounds
    starts = np.c_[rng.uniform(x0 + 0.5, x1 - 0.5, 16), rng.uniform(y0 + 0.5, y1 - 0.5, 16),
                   rng.uniform(-np.pi, np.pi, 16)]
    action_sets = {
        3: (-45.0, 0.0, 45.0),
        5: (-45.0, -22.0, 0.0, 22.0, 45.0),
        7: (-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0),
    }
    rows = []
    configs = [(h, na, s) for na in (3, 5, 7) for h in range(1, 9) for s in ("full", "pruned")]
    for h, na, s in tqdm(configs, desc="dp configs"):
        if s == "full" and na ** h > 7**7:
            rows.append((h, na, s, math.nan, math.nan))
            continue
        prob = base.with_(horizon=h)
        dp = DPPlanner(prob, actions_deg=action_sets[na], search=s)
        leaves = na**h
        reps = 5 if leaves > 1e5 else (20 if args.quick else 100)
        t = time_plans(dp, starts, reps)
        nl = statistics.median(dp.plan(st).info["leaves"] for st in starts[:8])
        rows.append((h, na, s, t, nl))

    # naive reference, horizon 5, 5 actions (and 3 for scale)
    spl = fit_spline(m.x, m.y, m.values, m.smoothing)
    naive = {}
    for h, na in tqdm([(3, 5), (4, 5), (5, 5)], desc="naive reference"):
        prob = base.with_(horizon=h)
        acts = np.deg2rad(action_sets[na])
        reps = 2 if args.quick else 3
        ts = []
        for r in range(reps):
            t0 = time.perf_counter()
            cost, seq = naive_plan(prob, spl, starts[r], acts)
            ts.append(time.perf_counter() - t0)
            plan = DPPlanner(prob, actions_deg=action_sets[na], search="full").plan(starts[r])
            if not (math.isclose(cost, plan.cost, rel_tol=1e-8, abs_tol=1e-9) and np.allclose(seq, plan.omega)):
                raise SystemExit(f"naive reference disagrees with DPPlanner: {cost} vs {plan.cost}")
        naive[(h, na)] = statistics.median(ts)

    print(f"\nDP planning time per step on {args.map!r} (median over start poses; 2-core machine)\n")
    print(f"{'H':>2} {'|A|':>3} {'search':>7} {'leaves/plan':>12} {'ms/step':>10}")
    for h, na, s, t, nl in rows:
        if math.isnan(t):
            print(f"{h:>2} {na:>3} {s:>7} {'-':>12} {'(skipped)':>10}")
        else:
            print(f"{h:>2} {na:>3} {s:>7} {nl:>12.0f} {t * 1e3:>10.3f}")
    print("\nnaive recursive pure-Python + scipy spline per point (same optimum checked):")
    for (h, na), t in naive.items():
        print(f"  H={h} |A|={na}: {t * 1e3:.1f} ms/step")
    t_full5 = next(t for h, na, s, t, _ in rows if (h, na, s) == (5, 5, "full"))
    t_pr8 = next(t for h, na, s, t, _ in rows if (h, na, s) == (8, 5, "pruned"))
    speedup = naive[(5, 5)] / t_full5
    print("\ntargets:")
    print(f"  H5 |A|5 full: {t_full5 * 1e3:.3f} ms/step (< 0.5 ms: {'PASS' if t_full5 < 5e-4 else 'FAIL'}); "
          f"{speedup:.0f}x faster than naive (>= 100x: {'PASS' if speedup >= 100 else 'FAIL'})")
    print(f"  H8 |A|5 pruned: {t_pr8 * 1e3:.2f} ms/step (< 20 ms: {'PASS' if t_pr8 < 0.02 else 'FAIL'})")


if __name__ == "__main__":
    main()
