"""Cold start vs warm start of ``magopt run``: the cost of compiling the numba kernels.

Runs ``magopt run --steps 20 --planner dp`` in fresh interpreters with an empty
``NUMBA_CACHE_DIR`` (cold: nothing cached) and then again with the filled cache (warm),
several times each, and prints the medians, the ratio and PASS/FAIL against the target
(cold at most 2.5 x warm). The installed package runs its ahead-of-time kernels
(``magopt._aot``; its status is printed), so a cold run compiles only what they do not
cover. A third row runs cold with ``MAGOPT_AOT=0``, where every kernel compiles just in
time, for comparison; it must print the "compiling kernels (first run only)" notice, which
the warm run must not. ``--kernels`` adds one more cold run that lists the compile seconds
of every kernel (numba's ``numba:compile`` events; "own" excludes the kernels compiled
inside it); ``--jit`` makes that run with ``MAGOPT_AOT=0``.

Run: python benchmarks/startup.py [--repeat 3] [--steps 20] [--kernels [--jit]]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET = 2.5

_PROFILE = r"""
import sys, time
from numba.core import event
stack, rows = [], {}
class L(event.Listener):
    def on_start(self, ev):
        d = ev.data["dispatcher"]
        stack.append([f"{d.py_func.__module__}.{d.py_func.__qualname__}", time.perf_counter(), 0.0])
    def on_end(self, ev):
        name, t0, inner = stack.pop()
        dt = time.perf_counter() - t0
        if stack:
            stack[-1][2] += dt
        r = rows.setdefault(name, [0.0, 0.0])
        r[0] += dt - inner
        r[1] += dt
event.register("numba:compile", L())
from magopt.cli.app import main
main(sys.argv[1:])
for name, (own, incl) in sorted(rows.items(), key=lambda kv: -kv[1][0]):
    print(f"KERNEL {own:.3f} {incl:.3f} {name}", file=sys.stderr)
"""


def _cmd(steps: int) -> list[str]:
    return ["run", "--steps", str(steps), "--planner", "dp", "--particles", "1000"]


def _once(cache: Path, steps: int, aot: str = "1") -> tuple[float, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), MPLBACKEND="Agg", MAGOPT_AOT=aot)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "magopt.cli.app", *_cmd(steps)], env=env, capture_output=True,
                          text=True, check=True)
    return time.perf_counter() - t0, proc.stderr


def _kernels(steps: int, aot: str) -> None:
    with tempfile.TemporaryDirectory(prefix="magopt-numba-") as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d, MPLBACKEND="Agg", MAGOPT_AOT=aot)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _PROFILE, *_cmd(steps)], env=env, capture_output=True,
                              text=True, check=True)
        wall = time.perf_counter() - t0
    rows = [line.split(maxsplit=3)[1:] for line in proc.stderr.splitlines() if line.startswith("KERNEL ")]
    total = sum(float(own) for own, _incl, _name in rows)
    print(f"\nper-kernel compile seconds of one cold run{' with MAGOPT_AOT=0' if aot == '0' else ''} "
          f"(wall {wall:.2f} s, compiling {total:.2f} s):\n")
    print("| kernel | own [s] | with the kernels it compiled [s] |")
    print("|---|---:|---:|")
    for own, incl, name in rows:
        if float(incl) >= 0.05:
            print(f"| `{name}` | {float(own):.2f} | {float(incl):.2f} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="cold and warm runs each (default 3)")
    ap.add_argument("--steps", type=int, default=20, help="closed-loop steps per run (default 20)")
    ap.add_argument("--kernels", action="store_true", help="also list the compile seconds of every kernel")
    ap.add_argument("--jit", action="store_true", help="make the --kernels run with MAGOPT_AOT=0")
    args = ap.parse_args(argv)
    status = subprocess.run([sys.executable, "-c", "import magopt, magopt._aot as a; print(a.status())"],
                            capture_output=True, text=True, check=True).stdout.strip()
    print(f"ahead-of-time kernels: {status}")
    cold, warm, jit, notice_jit, notice_warm = [], [], [], True, False
    loads = [os.getloadavg()[0]]
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="magopt-numba-") as d:
            t, err = _once(Path(d), args.steps)
            cold.append(t)
            t, err = _once(Path(d), args.steps)
            warm.append(t)
            notice_warm |= "compiling kernels" in err
        with tempfile.TemporaryDirectory(prefix="magopt-numba-") as d:
            t, err = _once(Path(d), args.steps, aot="0")
            jit.append(t)
            notice_jit &= "compiling kernels" in err
        loads.append(os.getloadavg()[0])
    c, w, j = statistics.median(cold), statistics.median(warm), statistics.median(jit)
    load = os.getloadavg()
    print(f"load average: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (1-min during the runs: "
          f"{', '.join(f'{v:.2f}' for v in loads)}; {os.cpu_count()} CPUs)")
    print("| run | median wall time [s] | all [s] |")
    print("|---|---|---|")
    print(f"| cold (empty NUMBA_CACHE_DIR) | {c:.2f} | {', '.join(f'{v:.2f}' for v in cold)} |")
    print(f"| warm (cache filled) | {w:.2f} | {', '.join(f'{v:.2f}' for v in warm)} |")
    print(f"| cold, MAGOPT_AOT=0 (every kernel compiles) | {j:.2f} | {', '.join(f'{v:.2f}' for v in jit)} |")
    ratio = c / w
    print(f"{'PASS' if ratio <= TARGET else 'FAIL'}  cold / warm = {ratio:.2f}x (target <= {TARGET}x; "
          f"{j / w:.1f}x with MAGOPT_AOT=0)")
    print(f"{'PASS' if notice_jit and not notice_warm else 'FAIL'}  compile notice when kernels compile, "
          "not on the warm run")
    if args.kernels:
        _kernels(args.steps, "0" if args.jit else "1")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
