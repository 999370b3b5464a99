"""Sweep throughput: runs per second on 1 and 2 local worker processes, and the Dask path's overhead.

Runs the same sweep (lab map, one planner, paired seeds) through

* ``workers=0``  — in this process (the serial reference),
* ``workers=1``  — a pool of one worker process,
* ``workers=2``  — a pool of two worker processes,
* a Dask ``LocalCluster`` of two single-threaded worker processes (started
  before the clock, as a user's cluster would be),

and prints a table: wall time (including pool start-up and the workers' first
imports), runs per second, the *marginal* rate (from the difference between a
``--runs`` sweep and a 2-run sweep, i.e. without start-up), speed-up over one
worker and parallel efficiency. The target is a speed-up of at least 1.7x with
two workers on runs longer than a second. Every executor must return the same
numbers (checked).

Usage::

    python benchmarks/sweep.py                 # ~1.4 s runs (6000 particles), 12 runs per executor
    python benchmarks/sweep.py --particles 1000 --runs 20   # paper-sized filter, short runs
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import time

import psutil
import xarray as xr
from tqdm.auto import tqdm

from magopt.experiments import SweepConfig, sweep

NONDETERMINISTIC = ["plan_time", "mean_plan_time_s"]


def _cpu_seconds() -> float:
    """CPU time of this process and all its descendants, alive or finished (user + system)."""
    me = psutil.Process()
    total = 0.0
    for p in [me, *me.children(recursive=True)]:
        try:
            t = p.cpu_times()
        except psutil.Error:
            continue
        total += t.user + t.system + t.children_user + t.children_system
    return total


def _timed(cfg: SweepConfig, **kw) -> tuple[float, float, xr.Dataset]:
    c0 = _cpu_seconds()
    t0 = time.perf_counter()
    ds = sweep(cfg, progress=False, **kw)
    return time.perf_counter() - t0, _cpu_seconds() - c0, ds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12, help="runs per timed sweep (default 12)")
    ap.add_argument("--particles", type=int, default=6000, help="particles (default 6000: runs of ~1.4 s)")
    ap.add_argument("--planner", default="dp" if importlib.util.find_spec("magopt.guidance.planners.dp") else "goal")
    ap.add_argument("--map", default="lab")
    args = ap.parse_args()

    def cfg(runs: int) -> SweepConfig:
        return SweepConfig(maps=(args.map,), planners=(args.planner,), ratios=(1.5,), runs=runs,
                           particles=args.particles, seed=3)

    big, small = cfg(args.runs), cfg(2)
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before (other processes take "
          f"cores from the workers); sweep: map {args.map}, planner {args.planner}, {args.particles} particles, "
          f"{args.runs} runs (marginal rate from a 2-run sweep)")
    sweep(small, workers=0, progress=False)  # warm this process (imports, numba caches)

    from dask.distributed import Client, LocalCluster

    rows = []
    ref = None
    steps = []
    with tqdm(total=8, desc="benchmark sweeps") as bar:
        for label, kw in (("in-process (workers=0)", {"workers": 0}), ("processes, 1 worker", {"workers": 1}),
                          ("processes, 2 workers", {"workers": 2})):
            t_small, c_small, _ = _timed(small, **kw)
            bar.update(1)
            t_big, c_big, ds = _timed(big, **kw)
            bar.update(1)
            rows.append((label, t_big, t_small, c_big, c_small))
            ref = ds if ref is None else ref
            xr.testing.assert_equal(ds.drop_vars(NONDETERMINISTIC), ref.drop_vars(NONDETERMINISTIC))
            steps.append(float(ds["steps"].mean()))
        t0 = time.perf_counter()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc, \
                Client(lc) as client:
            t_cluster = time.perf_counter() - t0
            t_small, c_small, _ = _timed(small, client=client)
            bar.update(1)
            t_big, c_big, ds = _timed(big, client=client)
            bar.update(1)
        xr.testing.assert_equal(ds.drop_vars(NONDETERMINISTIC), ref.drop_vars(NONDETERMINISTIC))
        rows.append(("dask LocalCluster, 2 workers", t_big, t_small, c_big, c_small))

    n = args.runs
    serial_run = rows[0][1] / n
    print(f"\nmean run: {steps[0]:.0f} steps, {serial_run:.2f} s in-process; all executors gave identical results\n")
    one_wall = rows[1][1]
    one_marg = (rows[1][1] - rows[1][2]) / (n - 2)
    head = ("executor", "wall [s]", "runs/s", "marginal runs/s", "speed-up vs 1 worker (wall / marginal)",
            "efficiency (marginal)", "CPU [s] total", "CPU [s/run] marginal")
    body = []
    for label, t_big, t_small, c_big, c_small in rows:
        marg = (t_big - t_small) / (n - 2)
        workers = 2 if "2" in label else 1
        body.append((
            label, f"{t_big:.2f}", f"{n / t_big:.2f}", f"{1.0 / marg:.2f}",
            f"{one_wall / t_big:.2f}x / {one_marg / marg:.2f}x", f"{one_marg / marg / workers:.0%}",
            f"{c_big:.1f}", f"{(c_big - c_small) / (n - 2):.2f}",
        ))
    widths = [max(len(r[i]) for r in (head, *body)) for i in range(len(head))]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in body:
        print("| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |")
    p2, dk = rows[2], rows[3]
    marg_p2 = (p2[1] - p2[2]) / (n - 2)
    marg_dk = (dk[1] - dk[2]) / (n - 2)
    print(f"\nDask vs local processes (2 workers each): wall {dk[1] / p2[1] - 1:+.0%}, "
          f"marginal per run {marg_dk / marg_p2 - 1:+.0%}, i.e. {1e3 * (marg_dk - marg_p2):+.0f} ms per run; "
          f"cluster start-up (not in the wall times) {t_cluster:.1f} s")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print("CPU columns: user+system seconds of this process and all worker processes; equal CPU per run across "
          "executors means the parallel paths add no work, so wall-time speed-up is limited only by free cores")
    print(f"target: speed-up >= 1.7x with 2 workers on runs > 1 s: {one_marg / marg_p2:.2f}x marginal, "
          f"{one_wall / p2[1]:.2f}x wall")


if __name__ == "__main__":
    main()
