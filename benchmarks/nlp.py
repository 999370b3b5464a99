"""Benchmark of the warm-started NLP planner: time per plan() at H = 5, 10, 20, 30 along a closed loop.

Run by hand (2 cores are enough)::

    python benchmarks/nlp.py            # lab and gaussian, 30 steps per horizon
    python benchmarks/nlp.py --quick    # 12 steps per horizon

Setting: the built-in mission of each map (``Scenario.from_map``, W_obs = 1.5),
``NLPPlanner(init="shift")``: every plan after the first is warm-started
from the previous solution shifted by one step. The loop is noise-free:
the vehicle executes the plan's first yaw rate and the next plan starts from
the pose reached, so the warm start is the one a closed loop gives.

In the same loop, interleaved step by step on the same poses, the planner with the old
whole-reach map windows (``NLPPlanner(window_cells=None)``: stage j's window covers every
cell j steps can reach; the default since issue 15 is a trust-region window of 3 x 3 cells
around each stage's start point, its box a bound on the stage's position, recentred when a
solution leans on it) keeps its own warm start: printed are its median, the ratio, and the
paired difference of the two plans' costs (the problem's numpy cost; mean and worst of new
less old; a positive worst is a step where the two warm starts sit in different local optima).
The objective, gradient and Hessian-of-the-Lagrangian instruction counts of both NLPs are
printed for H = 20.

Also interleaved, a hand-written ``casadi.nlpsol``
of the identical NLP (``planner.nlp``, the planner's own IPOPT options)
solves from the same pose with the same shifted primal and dual start: the
bare solver cost of the work, with no cheap-guess screening, no exact-cost
check of the solution and no Python around it. Printed per horizon: median
and 90th percentile of ``plan()`` wall time, the hand-written solve's median,
their ratio, IPOPT iterations and solves per plan, and the split of a plan
into IPOPT's wall time and the rest (Python).

With ``--jit`` the H = 20 loops also time, interleaved on the same poses, the planner with
``IpoptOptions(jit=True)``: the same NLP functions compiled to native code by the system C
compiler (``-O1``) instead of CasADi's SX virtual machine, so the same iterations at a fraction
of the time. The library goes to a disk cache (``--jit-cache``, default a fresh temporary folder
so that the compile is timed); printed are the first planner's build (code generation and
compile) and a second planner's build from the cache.

Target (issue 15): H = 20 warm <= 6 ms per ``plan()`` (median over the warm
steps, both maps) in the default configuration; the jit planner is a separate row.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numpy as np

from magopt.guidance.planners.nlp import IpoptOptions, NLPPlanner
from magopt.sim import Scenario

HORIZONS = (5, 10, 20, 30)
TARGET_H20_S = 6e-3


def _shift_duals(prev, H):
    lx = prev["lam_x"]
    lxu = np.concatenate([lx[1:H], lx[H - 1 : H]])
    ms = lx[H:].reshape(3, H, order="F")
    lxs = np.concatenate([ms[:, 1:], ms[:, -1:]], axis=1).ravel(order="F")
    mg = prev["lam_g"][: 3 * H].reshape(3, H, order="F")
    lg = np.concatenate([mg[:, 1:], mg[:, -1:]], axis=1).ravel(order="F")
    return np.concatenate([lxu, lxs]), lg


def instructions(pl):
    """SX instructions of the objective, its gradient and the Hessian of the Lagrangian of a planner's NLP."""
    import casadi as ca

    nlp = pl.nlp
    x, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
    lam = ca.SX.sym("lam", g.shape[0])
    sig = ca.SX.sym("sig")
    hess = ca.triu(ca.hessian(sig * f + ca.dot(lam, g), x)[0])
    return (ca.Function("f", [x, p], [f]).n_instructions(),
            ca.Function("g", [x, p], [ca.gradient(f, x)]).n_instructions(),
            ca.Function("h", [x, p, sig, lam], [hess]).n_instructions(), int(p.numel()))


def run_loop(map_name, horizon, steps, jit=False, jit_cache=None):
    """Time warm plan() (new and old windows) and a hand-written nlpsol along one noise-free closed loop."""
    import casadi as ca

    sc = Scenario.from_map(map_name, w_obs=1.5, horizon=horizon)
    prob = sc.problem()
    pl = NLPPlanner(prob, init="shift")
    old = NLPPlanner(prob, init="shift", window_cells=None)
    veh = prob.vehicle
    H = int(prob.horizon)
    warm = ca.nlpsol("hand_warm", "ipopt", pl.nlp, pl.ipopt.casadi_options(warm=True))
    cold = ca.nlpsol("hand_cold", "ipopt", pl.nlp, pl.ipopt.casadi_options(warm=False))
    jitted, t_jit_build, t_jit_cached = None, math.nan, math.nan
    if jit:  # the same planner with its NLP functions compiled (IpoptOptions(jit=True)), then again from the cache
        import tempfile

        own = jit_cache is None
        folder = jit_cache or tempfile.mkdtemp(prefix="magopt-nlp-bench-")
        opts = IpoptOptions(jit=True, jit_cache=folder)
        b0 = time.perf_counter()
        jitted = NLPPlanner(prob, init="shift", ipopt=opts)
        t_jit_build = time.perf_counter() - b0
        b0 = time.perf_counter()
        NLPPlanner(prob, init="shift", ipopt=opts)
        t_jit_cached = time.perf_counter() - b0
        if own:  # the loaded library stays mapped; the folder goes
            import shutil

            shutil.rmtree(folder, ignore_errors=True)
    t_jit = []
    pose = sc.start_pose
    t_plan, t_hand, t_ipopt, it_plan, it_hand, solves, cost_gap = [], [], [], [], [], [], []
    t_old, it_old, rounds, dcost = [], [], [], []
    prev = None
    for k in range(steps):
        t0 = time.perf_counter()
        plan = pl.plan(pose)
        t1 = time.perf_counter()
        po = old.plan(pose)
        t2 = time.perf_counter()
        if prev is None:
            args = pl.nlp_arguments(pose, np.zeros(H))
            s0 = time.perf_counter()
            sol = cold(**args)
            s1 = time.perf_counter()
            stats = cold.stats()
        else:
            phi = prev["x"][:H]
            args = pl.nlp_arguments(pose, np.concatenate([phi[1:], phi[-1:]]) / veh.dt)
            lx0, lg0 = _shift_duals(prev, H)
            s0 = time.perf_counter()
            sol = warm(**args, lam_x0=lx0, lam_g0=lg0)
            s1 = time.perf_counter()
            stats = warm.stats()
        prev = {key: np.asarray(sol[key], dtype=float).ravel() for key in ("x", "lam_x", "lam_g")}
        if jitted is not None:
            j0 = time.perf_counter()
            pj = jitted.plan(pose)
            if k > 0 and pj.info.get("warm"):
                t_jit.append(time.perf_counter() - j0)
        if np.isfinite(plan.cost) and np.isfinite(po.cost):
            dcost.append(plan.cost - po.cost)
        if k > 0 and po.info.get("warm"):
            t_old.append(t2 - t1)
            it_old.append(int(po.info["iterations"]))
        if k > 0 and plan.info.get("warm"):
            t_plan.append(t1 - t0)
            rounds.append(int(plan.info["window_rounds"]))
            t_hand.append(s1 - s0)
            t_ipopt.append(float(plan.info["solver_time"]))
            it_plan.append(int(plan.info["iterations"]))
            it_hand.append(int(stats["iter_count"]))
            solves.append(int(plan.info["solves"]))
            # the plan's own cost against the hand-written solution's, both under the problem's numpy cost
            om_h = prev["x"][:H] / veh.dt
            st_h = veh.rollout(pose, om_h)
            c_h = float(prob.path_cost(st_h[None])[0][0])
            if np.isfinite(c_h) and np.isfinite(plan.cost):
                cost_gap.append(plan.cost - c_h)
        pose = veh.step(pose, plan.first)[0]
        if float(np.hypot(*(pose[:2] - prob.goal_xy))) <= float(prob.goal_radius):
            break
    if not t_plan:
        return None
    med = statistics.median
    return {
        "n": len(t_plan),
        "plan_ms": 1e3 * med(t_plan),
        "plan_p90_ms": 1e3 * float(np.percentile(t_plan, 90)),
        "hand_ms": 1e3 * med(t_hand),
        "ipopt_ms": 1e3 * med(t_ipopt),
        "python_ms": 1e3 * med([a - b for a, b in zip(t_plan, t_ipopt, strict=True)]),
        "iters": med(it_plan),
        "hand_iters": med(it_hand),
        "solves": float(np.mean(solves)),
        "cost_gap": float(np.max(cost_gap)) if cost_gap else float("nan"),
        "ms_per_iter": 1e3 * med([t / max(i, 1) for t, i in zip(t_ipopt, it_plan, strict=True)]),
        "jit_ms": 1e3 * med(t_jit) if t_jit else math.nan,
        "jit_build_s": t_jit_build,
        "jit_cached_s": t_jit_cached,
        "old_ms": 1e3 * med(t_old) if t_old else math.nan,
        "old_iters": float(np.mean(it_old)) if it_old else math.nan,
        "new_iters_mean": float(np.mean(it_plan)),
        "rounds": float(np.mean(rounds)),
        "max_rounds": int(np.max(rounds)),
        "dcost_mean": float(np.mean(dcost)) if dcost else math.nan,
        "dcost_worst": float(np.max(dcost)) if dcost else math.nan,
        "instructions": instructions(pl) if H == 20 else None,
        "old_instructions": instructions(old) if H == 20 else None,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps per horizon")
    ap.add_argument("--maps", nargs="+", default=["lab", "gaussian"])
    ap.add_argument("--jit", action="store_true", help="also time the planner with IpoptOptions(jit=True) at H = 20")
    ap.add_argument("--jit-cache", default=None, help="compile cache folder of --jit (default: a fresh temporary one)")
    ap.add_argument("--steps", type=int, default=None, help="closed-loop steps per horizon (30; --quick: 12)")
    ap.add_argument("--horizons", type=int, nargs="+", default=list(HORIZONS))
    args = ap.parse_args(argv)
    steps = args.steps or (12 if args.quick else 30)
    rows = []
    for name in args.maps:
        for h in args.horizons:
            r = run_loop(name, h, steps, jit=args.jit and h == 20, jit_cache=args.jit_cache)
            rows.append((name, h, r))
    print(f"load average (1, 5, 15 min) at the end of the timings: {os.getloadavg()}")
    hdr = (f"{'map':9s} {'H':>3s} {'warm':>5s} {'plan ms':>8s} {'p90 ms':>8s} {'nlpsol ms':>10s} {'ratio':>6s} "
           f"{'ipopt ms':>9s} {'python ms':>10s} {'iters':>6s} {'ms/iter':>8s} {'hand it':>8s} {'solves':>7s} "
           f"{'max dcost':>10s}")
    print(hdr)
    for name, h, r in rows:
        if r is None:
            print(f"{name:9s} {h:3d}   (no warm step)")
            continue
        print(f"{name:9s} {h:3d} {r['n']:5d} {r['plan_ms']:8.2f} {r['plan_p90_ms']:8.2f} {r['hand_ms']:10.2f} "
              f"{r['plan_ms'] / r['hand_ms']:6.2f} {r['ipopt_ms']:9.2f} {r['python_ms']:10.2f} {r['iters']:6.1f} "
              f"{r['ms_per_iter']:8.2f} {r['hand_iters']:8.1f} {r['solves']:7.2f} {r['cost_gap']:10.2e}")
        if math.isfinite(r["jit_ms"]):
            print(f"{'':9s} {'':3s} the same plan() with IpoptOptions(jit=True): {r['jit_ms']:.2f} ms median "
                  f"({r['plan_ms'] / r['jit_ms']:.1f}x faster), planner built (code generated, compiled) in "
                  f"{r['jit_build_s']:.1f} s, a second one from the cache in {r['jit_cached_s']:.2f} s")
    print()
    print("trust-region windows (default, 3 x 3 cells) vs the old whole-reach windows (window_cells=None),")
    print("interleaved on the same poses, each planner with its own warm start:")
    print(f"{'map':9s} {'H':>3s} {'new ms':>8s} {'old ms':>8s} {'new/old':>8s} {'it new':>7s} {'it old':>7s} "
          f"{'rounds':>7s} {'max rd':>7s} {'dcost mean':>11s} {'dcost worst':>12s}")
    for name, h, r in rows:
        if r is None:
            continue
        print(f"{name:9s} {h:3d} {r['plan_ms']:8.2f} {r['old_ms']:8.2f} {r['plan_ms'] / r['old_ms']:8.2f} "
              f"{r['new_iters_mean']:7.1f} {r['old_iters']:7.1f} {r['rounds']:7.2f} {r['max_rounds']:7d} "
              f"{r['dcost_mean']:11.2e} {r['dcost_worst']:12.2e}")
    for name, h, r in rows:
        if r is not None and r["instructions"] is not None:
            (f, g, hs, n_p), (fo, go, ho, n_po) = r["instructions"], r["old_instructions"]
            print(f"{name} H = {h} SX instructions new (old): objective {f} ({fo}), gradient {g} ({go}), "
                  f"Hessian of the Lagrangian {hs} ({ho}); parameters {n_p} ({n_po})")
    print("it: mean IPOPT iterations per warm plan; rounds: mean window re-solves per warm plan;")
    print("dcost: plan cost of the new planner less the old one's at the same pose (numpy cost, every step)")
    print()
    print("ratio: plan() / hand-written nlpsol (median, same poses); ipopt ms: the planner's IPOPT wall time;")
    print("python ms: plan() less it (guess screening, exact cost of the solution, parameters);")
    print("max dcost: largest plan cost less the hand-written solution's cost at the same pose (problem cost; the")
    print("two loops keep their own warm starts, so a positive value is a different local optimum, not an error)")
    print()
    print(f"{'target':60s} {'measured':>10s}  result")
    for name, h, r in rows:
        if h != 20 or r is None:
            continue
        ok = r["plan_ms"] <= TARGET_H20_S * 1e3
        print(f"{'issue 15: NLP H = 20 warm <= 6 ms per plan(), ' + name:60s} {r['plan_ms']:8.2f} ms  "
              f"{'PASS' if ok else 'FAIL'}")
        if math.isfinite(r["jit_ms"]):
            ok = r["jit_ms"] <= TARGET_H20_S * 1e3
            print(f"{'  the same with IpoptOptions(jit=True), ' + name:60s} {r['jit_ms']:8.2f} ms  "
                  f"{'PASS' if ok else 'FAIL'}")


if __name__ == "__main__":
    main()
