"""DP planner timing against two in-run references of the same work: a compiled one and a naive one.

* **Compiled reference** (:func:`ref_search`): a plain numba iterative depth-first search over
  the same tree (same yaw rates, same horizon, the problem's own cost: the cost-to-go goal
  term with its stage weights and arrival weights, and the default ``"neg_logdet"`` metric,
  squashed), reading the map's exact bicubic cell table with its own cell lookup. Written for
  speed, not features: one track, one metric, no pruning, no masks. It is the floor a DP step
  can hope for.
* **Naive reference** (:func:`naive_plan`): the paper's recursion written the straightforward
  way, a recursive pure-Python function calling scipy's ``RectBivariateSpline`` (the map's own
  fitted spline) once per derivative per node.

Both are checked to find the optimum of ``DPPlanner(search="full")`` (cost and sequence; the
compiled one also from starts a few steps outside the goal disk, where the arrival weights matter).
``DPPlanner.plan`` is timed with a point belief (a pose), *including* its Python overhead,
interleaved with the compiled reference on the same starts in the same process: the
exhaustive search (``search="full"``, the same work as the reference) and the planner as a
user gets it (``search="auto"``, at H = 5 the exact branch and bound, checked to return the
same optimum).

Run: ``python benchmarks/dp.py [--quick] [--map lab]``. Targets (PASS/FAIL table at the end):
H = 5 with 5 actions: the exhaustive plan() <= 2x the compiled reference, the default plan()
<= 2x the reference and >= 500x the naive recursion; pruned H = 8 (5 actions) <= 5 ms per step.
A scale table (H = 3..10; full up to 5^8 leaves, pruned
at every horizon) shows how the cost grows.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numba
import numpy as np

import magopt as mo
from magopt.guidance.planners.dp import DPPlanner
from magopt.maps._bicubic import fit_spline

ACTIONS = (-45.0, -22.0, 0.0, 22.0, 45.0)


# ----------------------------------------------------------------------------- naive reference
def naive_plan(prob: mo.GuidanceProblem, spline, start, actions):
    """Recursive pure-Python DP calling scipy's spline per derivative and point (the naive reference).

    The problem's own cost for the default metric: ``sum_j gw[j] ((D_j - D_{j-1}) / l - (1 - a_j)) +
    iw[j] a_j tanh((-log(det O_G + eps) - center) / scale)`` with ``gw, iw`` the problem's stage
    weights (cost-to-go goal term) and ``a_j = clip((D_j - r) / l, 0, 1)`` the arrival weights
    (``a = 1`` without ``problem.arrival``), positions outside the inner bounds or the map infeasible.
    """
    if prob.metric != "neg_logdet" or not prob.normalize or not prob.squashed:
        raise SystemExit("the naive reference implements the default normalised neg_logdet cost only")
    nz = prob.normalization
    veh = prob.vehicle
    ell = nz.step_length
    g = prob.goal_xy
    tiny = (1e-6 * ell) ** 2
    (fx0, fx1), (fy0, fy1) = prob.inner_bounds
    eps = nz.eps
    gw, iw = prob.stage_weights()
    m = prob.map
    masked = m.cell_lookup.masked
    radius = float(prob.goal_radius) if prob.arrival else -math.inf

    def dist(x, y):
        return math.sqrt((x - g[0]) ** 2 + (y - g[1]) ** 2 + tiny)

    def stage(j, x0, y0, x, y, th):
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
        metric = -math.log(a * d - b * b + eps)
        info = math.tanh((metric - nz.info_center) / nz.info_scale)
        a_j = min(max((dist(x, y) - radius) / ell, 0.0), 1.0)
        return gw[j] * ((dist(x, y) - dist(x0, y0)) / ell - (1.0 - a_j)) + iw[j] * a_j * info

    def rec(x, y, th, depth):
        if depth == prob.horizon:
            return 0.0, []
        nx = x + veh.speed * math.cos(th) * veh.dt
        ny = y + veh.speed * math.sin(th) * veh.dt
        if not (fx0 <= nx <= fx1 and fy0 <= ny <= fy1) or (masked and not bool(m.contains(np.array([[nx, ny]]))[0])):
            return math.inf, []
        best, seq = math.inf, []
        for w in actions:
            th2 = th + w * veh.dt
            c = stage(depth, x, y, nx, ny, th2)
            rest, tail = rec(nx, ny, th2, depth + 1)
            if c + rest < best:
                best, seq = c + rest, [w, *tail]
        return best, seq

    return rec(float(start[0]), float(start[1]), float(start[2]), 0)


# -------------------------------------------------------------------------- compiled reference
@numba.njit(cache=True, nogil=True)
def _ref_cell(b, lut, inv_w, p):  # pragma: no cover - compiled
    i = lut[min(max(int((p - b[0]) * inv_w), 0), lut.shape[0] - 1)]
    if i > 0 and p < b[i]:
        i -= 1
    if i < b.shape[0] - 2 and p >= b[i + 1]:
        i += 1
    return i


@numba.njit(cache=True, nogil=True)
def ref_search(bx, by, xlut, ylut, inv_w, coef, x0, y0, th0, goal, acts, speed, dt, horizon,
               gw, iw, ell, tiny, eps, center, scale, fb, radius, out):  # pragma: no cover - compiled
    """Plain iterative depth-first search of the H-step tree; returns the best cost, ``out`` the best sequence.

    ``radius``: the goal radius (m) of the problem's arrival weights ``a = clip((d - r) / l, 0, 1)``
    (``-inf`` without arrival: ``a = 1``); a stage's cost is ``gw (G - (1 - a)) + iw a I``.

    The children of a node share their position (the unicycle moves along the current
    heading), so the map is read once per node; headings are carried as (cos, sin) and
    rotated by the precomputed action increments, so the only transcendental functions
    per child are the metric's ``log`` and the squashing ``tanh``.
    """
    H = horizon
    na = acts.shape[0]
    ca = np.empty(na)
    sa = np.empty(na)
    for a in range(na):
        ca[a] = math.cos(acts[a] * dt)
        sa[a] = math.sin(acts[a] * dt)
    xs = np.empty(H + 1)
    ys = np.empty(H + 1)
    cth = np.empty(H + 1)
    sth = np.empty(H + 1)
    ds = np.empty(H + 1)
    cum = np.empty(H + 1)
    ch = np.zeros(H + 1, dtype=np.int64)
    path = np.zeros(H, dtype=np.int64)
    dv = np.empty((H, 5))
    aw = np.empty(H)
    xs[0] = x0
    ys[0] = y0
    cth[0] = math.cos(th0)
    sth[0] = math.sin(th0)
    ds[0] = math.sqrt((x0 - goal[0]) ** 2 + (y0 - goal[1]) ** 2 + tiny)
    cum[0] = 0.0
    best = np.inf
    step = speed * dt
    k = 0
    ch[0] = -1
    while k >= 0:
        if ch[k] == -1:
            # enter the node at depth k: its children share the next position
            nx = xs[k] + step * cth[k]
            ny = ys[k] + step * sth[k]
            if not (fb[0] <= nx <= fb[1] and fb[2] <= ny <= fb[3]):
                k -= 1
                continue
            xs[k + 1] = nx
            ys[k + 1] = ny
            ds[k + 1] = math.sqrt((nx - goal[0]) ** 2 + (ny - goal[1]) ** 2 + tiny)
            aw[k] = min(max((ds[k + 1] - radius) / ell, 0.0), 1.0)
            i = _ref_cell(bx, xlut, inv_w[0], nx)
            j = _ref_cell(by, ylut, inv_w[1], ny)
            ihx = 1.0 / (bx[i + 1] - bx[i])
            ihy = 1.0 / (by[j + 1] - by[j])
            u = (nx - bx[i]) * ihx
            v = (ny - by[j]) * ihy
            q1 = ((coef[i, j, 1, 3] * v + coef[i, j, 1, 2]) * v + coef[i, j, 1, 1]) * v + coef[i, j, 1, 0]
            q2 = ((coef[i, j, 2, 3] * v + coef[i, j, 2, 2]) * v + coef[i, j, 2, 1]) * v + coef[i, j, 2, 0]
            q3 = ((coef[i, j, 3, 3] * v + coef[i, j, 3, 2]) * v + coef[i, j, 3, 1]) * v + coef[i, j, 3, 0]
            r0 = (3.0 * coef[i, j, 0, 3] * v + 2.0 * coef[i, j, 0, 2]) * v + coef[i, j, 0, 1]
            r1 = (3.0 * coef[i, j, 1, 3] * v + 2.0 * coef[i, j, 1, 2]) * v + coef[i, j, 1, 1]
            r2 = (3.0 * coef[i, j, 2, 3] * v + 2.0 * coef[i, j, 2, 2]) * v + coef[i, j, 2, 1]
            r3 = (3.0 * coef[i, j, 3, 3] * v + 2.0 * coef[i, j, 3, 2]) * v + coef[i, j, 3, 1]
            s0 = 6.0 * coef[i, j, 0, 3] * v + 2.0 * coef[i, j, 0, 2]
            s1 = 6.0 * coef[i, j, 1, 3] * v + 2.0 * coef[i, j, 1, 2]
            s2 = 6.0 * coef[i, j, 2, 3] * v + 2.0 * coef[i, j, 2, 2]
            s3 = 6.0 * coef[i, j, 3, 3] * v + 2.0 * coef[i, j, 3, 2]
            dv[k, 0] = ((3.0 * q3 * u + 2.0 * q2) * u + q1) * ihx
            dv[k, 1] = (((r3 * u + r2) * u + r1) * u + r0) * ihy
            dv[k, 2] = (6.0 * q3 * u + 2.0 * q2) * ihx * ihx
            dv[k, 3] = ((3.0 * r3 * u + 2.0 * r2) * u + r1) * ihx * ihy
            dv[k, 4] = (((s3 * u + s2) * u + s1) * u + s0) * ihy * ihy
            ch[k] = 0
        hx = dv[k, 0]
        hy = dv[k, 1]
        g0 = cum[k] + gw[k] * ((ds[k + 1] - ds[k]) / ell - (1.0 - aw[k]))
        wk = iw[k] * aw[k]
        if k + 1 == H:
            # leaves: no push
            for a in range(na):
                c = cth[k] * ca[a] - sth[k] * sa[a]
                s = sth[k] * ca[a] + cth[k] * sa[a]
                r0 = ell * (dv[k, 2] * c + dv[k, 3] * s)
                r1 = ell * (dv[k, 3] * c + dv[k, 4] * s)
                ga = hx * hx + r0 * r0
                gb = hx * hy + r0 * r1
                gd = hy * hy + r1 * r1
                cost = g0 + wk * math.tanh((-math.log(ga * gd - gb * gb + eps) - center) / scale)
                if cost < best:
                    best = cost
                    for q in range(k):
                        out[q] = path[q]
                    out[k] = a
            k -= 1
            continue
        a = ch[k]
        if a >= na:
            k -= 1
            continue
        ch[k] = a + 1
        c = cth[k] * ca[a] - sth[k] * sa[a]
        s = sth[k] * ca[a] + cth[k] * sa[a]
        r0 = ell * (dv[k, 2] * c + dv[k, 3] * s)
        r1 = ell * (dv[k, 3] * c + dv[k, 4] * s)
        ga = hx * hx + r0 * r0
        gb = hx * hy + r0 * r1
        gd = hy * hy + r1 * r1
        path[k] = a
        cum[k + 1] = g0 + wk * math.tanh((-math.log(ga * gd - gb * gb + eps) - center) / scale)
        cth[k + 1] = c
        sth[k + 1] = s
        k += 1
        ch[k] = -1
    return best


class CompiledReference:
    """Arguments of :func:`ref_search` for one problem (built once, like a planner's constants)."""

    def __init__(self, prob: mo.GuidanceProblem, actions_deg=ACTIONS):
        if prob.metric != "neg_logdet" or not prob.squashed or prob.map.cell_lookup.masked:
            raise SystemExit("the compiled reference implements the default cost on an unmasked map only")
        tab = prob.map.table
        nz = prob.normalization
        (fx0, fx1), (fy0, fy1) = prob.inner_bounds
        gw, iw = prob.stage_weights()
        self.acts = np.deg2rad(np.asarray(actions_deg, dtype=float))
        self.out = np.zeros(prob.horizon, dtype=np.int64)
        self.pre = (tab.bx, tab.by, tab.x_lut, tab.y_lut, tab.inv_w, tab.coef)
        self.post = (np.asarray(prob.goal_xy, dtype=float), self.acts, float(prob.vehicle.speed),
                     float(prob.vehicle.dt), int(prob.horizon), gw, iw, float(nz.step_length),
                     (1e-6 * float(nz.step_length)) ** 2, float(nz.eps), float(nz.info_center),
                     float(nz.info_scale), np.array([fx0, fx1, fy0, fy1]),
                     float(prob.goal_radius) if prob.arrival else -math.inf, self.out)

    def __call__(self, pose):
        return ref_search(*self.pre, float(pose[0]), float(pose[1]), float(pose[2]), *self.post)


# ---------------------------------------------------------------------------------- timings
def interleaved(planner: DPPlanner, ref: CompiledReference | None, starts: np.ndarray, reps: int):
    """Median seconds per ``plan()`` and per reference call, alternating on the same starts."""
    planner.plan(starts[0])
    if ref is not None:
        ref(starts[0])
    tp, tr = [], []
    for r in range(reps):
        s = starts[r % len(starts)]
        t0 = time.perf_counter()
        planner.plan(s)
        t1 = time.perf_counter()
        if ref is not None:
            ref(s)
        t2 = time.perf_counter()
        tp.append(t1 - t0)
        tr.append(t2 - t1)
    return statistics.median(tp), (statistics.median(tr) if ref is not None else math.nan)


def check_same(planner: DPPlanner, ref: CompiledReference, starts: np.ndarray) -> None:
    """The compiled reference finds the planner's optimum (cost and sequence)."""
    for s in starts:
        plan = planner.plan(s)
        cost = ref(s)
        om = ref.acts[ref.out]
        if not (math.isclose(cost, plan.cost, rel_tol=1e-9, abs_tol=1e-9) and np.allclose(om, plan.omega)):
            raise SystemExit(f"compiled reference disagrees with DPPlanner at {s}: {cost} vs {plan.cost}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--map", default="lab", help="built-in map name or file")
    args = ap.parse_args()
    m = mo.maps.resolve(args.map)
    goal = (2.0, 2.5) if args.map == "lab" else tuple(np.mean(m.bounds, axis=1))
    # the compiled references and the naive recursion implement the cost to go; the route's DP cost is measured
    # in the README ("The rest of the way along the best route")
    base = mo.GuidanceProblem(m, mo.Unicycle(), goal=goal, w_goal=1.0, w_obs=1.5, horizon=5, goal_term="cost_to_go")
    rng = np.random.default_rng(0)
    (x0, x1), (y0, y1) = base.inner_bounds
    starts = np.c_[rng.uniform(x0 + 0.5, x1 - 0.5, 16), rng.uniform(y0 + 0.5, y1 - 0.5, 16),
                   rng.uniform(-np.pi, np.pi, 16)]
    # starts 1-4 steps outside the goal disk, heading for it: the arrival weights matter (checks only)
    ell, rad = base.vehicle.step_length, float(base.goal_radius)  # type: ignore[arg-type]
    bear = rng.uniform(-np.pi, np.pi, 8)
    dnear = rad + rng.uniform(1.0, 4.0, 8) * ell
    near = np.c_[base.goal_xy[0] + dnear * np.cos(bear), base.goal_xy[1] + dnear * np.sin(bear), bear + np.pi]
    near = near[base.inside(near[:, :2])]
    print(f"load average before: {os.getloadavg()}")

    # H = 5, 5 actions: plan() vs the compiled reference, interleaved
    ref5 = CompiledReference(base)
    dp5 = DPPlanner(base, actions_deg=ACTIONS, search="full")
    check_same(dp5, ref5, np.vstack([starts, near]))
    reps5 = 400 if args.quick else 2000
    t_dp5, t_ref5 = interleaved(dp5, ref5, starts, reps5)
    auto5 = DPPlanner(base, actions_deg=ACTIONS)  # the default search
    check_same(auto5, ref5, np.vstack([starts, near]))
    t_auto5, t_ref5b = interleaved(auto5, ref5, starts, reps5)

    # scale table, 5 actions
    rows = []
    for h in range(3, 11):
        prob = base.with_(horizon=h)
        ref = CompiledReference(prob) if 5**h <= 5**8 else None
        for s in ("full", "pruned"):
            if s == "full" and ref is None:
                continue
            dp = DPPlanner(prob, actions_deg=ACTIONS, search=s)
            if ref is not None and h <= 7:
                check_same(dp, ref, starts[:4])
            leaves = 5**h
            reps = max(4, min(400 if args.quick else 2000, int(2e6 / (leaves if s == "full" else leaves ** 0.6))))
            reps = min(reps, 8 if h >= 9 else reps)
            tp, tr = interleaved(dp, ref if s == "full" else None, starts, reps)
            nl = statistics.median(dp.plan(st).info["leaves"] for st in starts[:8])
            rows.append((h, s, nl, tp, tr))

    # naive reference, horizon 5, 5 actions (3, 4 for scale)
    spl = fit_spline(m.x, m.y, m.values, m.smoothing)
    naive = {}
    for h in (3, 4, 5):
        prob = base.with_(horizon=h)
        acts = np.deg2rad(ACTIONS)
        reps = 2 if args.quick else 3
        ts = []
        full = DPPlanner(prob, actions_deg=ACTIONS, search="full")
        for r in range(reps):
            t0 = time.perf_counter()
            cost, seq = naive_plan(prob, spl, starts[r], acts)
            ts.append(time.perf_counter() - t0)
            plan = full.plan(starts[r])
            if not (math.isclose(cost, plan.cost, rel_tol=1e-8, abs_tol=1e-9) and np.allclose(seq, plan.omega)):
                raise SystemExit(f"naive reference disagrees with DPPlanner: {cost} vs {plan.cost}")
        naive[h] = statistics.median(ts)

    load = os.getloadavg()
    print(f"\nDP planning time per step on {args.map!r}, 5 yaw rates (median over start poses; "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; 2-core machine)\n")
    print(f"{'H':>2} {'search':>7} {'leaves/plan':>12} {'ms/plan()':>10} {'ref ms':>8} {'ratio':>6}")
    for h, s, nl, tp, tr in rows:
        rs = f"{tr * 1e3:>8.3f} {tp / tr:>6.2f}" if not math.isnan(tr) else f"{'-':>8} {'-':>6}"
        print(f"{h:>2} {s:>7} {nl:>12.0f} {tp * 1e3:>10.3f} {rs}")
    print("\nnaive recursive pure-Python + scipy spline per point (same optimum checked):")
    for h, t in naive.items():
        print(f"  H={h}: {t * 1e3:.1f} ms/step")
    t_pr8 = next(tp for h, s, _, tp, _ in rows if (h, s) == (8, "pruned"))
    ratio = t_dp5 / t_ref5
    ratio_auto = t_auto5 / t_ref5b
    speedup = naive[5] / t_auto5
    print(f"\ntargets (H5: {reps5} interleaved plans; plan() with a point belief, overhead included;"
          f" default = search={auto5.search!r} -> {auto5.effective_search!r}):")
    print(f"  {'target':<44} {'measured':>24} {'':>5}")
    print(f"  {'H5 |A|5 full plan() <= 2x compiled reference':<44} "
          f"{f'{t_dp5 * 1e3:.3f} / {t_ref5 * 1e3:.3f} ms = {ratio:.2f}x':>24} {'PASS' if ratio <= 2.0 else 'FAIL':>5}")
    print(f"  {'H5 |A|5 default plan() <= 2x compiled ref.':<44} "
          f"{f'{t_auto5 * 1e3:.3f} / {t_ref5b * 1e3:.3f} ms = {ratio_auto:.2f}x':>24} "
          f"{'PASS' if ratio_auto <= 2.0 else 'FAIL':>5}")
    print(f"  {'H5 |A|5 default plan() >= 500x naive':<44} "
          f"{f'{naive[5] * 1e3:.1f} / {t_auto5 * 1e3:.3f} ms = {speedup:.0f}x':>24} "
          f"{'PASS' if speedup >= 500 else 'FAIL':>5}")
    print(f"  ({'exhaustive plan() vs naive, for comparison':<42} {f'{naive[5] / t_dp5:.0f}x':>24})")
    print(f"  {'H8 |A|5 pruned plan() <= 5 ms':<44} {f'{t_pr8 * 1e3:.2f} ms':>24} "
          f"{'PASS' if t_pr8 <= 5e-3 else 'FAIL':>5}")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
