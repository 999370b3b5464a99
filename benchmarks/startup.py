"""Cold start vs warm start of ``magopt run``: the cost of compiling the numba kernels.

Runs ``magopt run --steps 20 --planner dp`` in fresh interpreters with an empty
``NUMBA_CACHE_DIR`` (cold: every kernel compiles) and then again with the filled cache
(warm: kernels load from disk), several times each, and prints the medians, the ratio and
PASS/FAIL against the target (cold at most 2.5 x warm). Also checks that the cold run
printed the "compiling kernels (first run only)" notice and the warm run did not.
``--kernels`` adds one more cold run that lists the compile seconds of every kernel
(numba's ``numba:compile`` events; "own" excludes the kernels compiled inside it).

Run: python benchmarks/startup.py [--repeat 3] [--steps 20] [--kernels]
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


def _once(cache: Path, steps: int) -> tuple[float, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), MPLBACKEND="Agg")
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "magopt.cli.app", *_cmd(steps)], env=env, capture_output=True,
                          text=True, check=True)
    return time.perf_counter() - t0, proc.stderr


def _kernels(steps: int) -> None:
    with tempfile.TemporaryDirectory(prefix="magopt-numba-") as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d, MPLBACKEND="Agg")
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _PROFILE, *_cmd(steps)], env=env, capture_output=True,
                              text=True, check=True)
        wall = time.perf_counter() - t0
    rows = [line.split(maxsplit=3)[1:] for line in proc.stderr.splitlines() if line.startswith("KERNEL ")]
    total = sum(float(own) for own, _incl, _name in rows)
    print(f"\nper-kernel compile seconds of one cold run (wall {wall:.2f} s, "
          f"compiling {total:.2f} s):\n")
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
    args = ap.parse_args(argv)
    cold, warm, notice_cold, notice_warm = [], [], True, False
    loads = [os.getloadavg()[0]]
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="magopt-numba-") as d:
            t, err = _once(Path(d), args.steps)
            cold.append(t)
            notice_cold &= "compiling kernels" in err
            t, err = _once(Path(d), args.steps)
            warm.append(t)
            notice_warm |= "compiling kernels" in err
        loads.append(os.getloadavg()[0])
    c, w = statistics.median(cold), statistics.median(warm)
    load = os.getloadavg()
    print(f"load average: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (1-min during the runs: "
          f"{', '.join(f'{v:.2f}' for v in loads)}; {os.cpu_count()} CPUs)")
    print("| run | median wall time [s] | all [s] |")
    print("|---|---|---|")
    print(f"| cold (empty NUMBA_CACHE_DIR) | {c:.2f} | {', '.join(f'{v:.2f}' for v in cold)} |")
    print(f"| warm (cache filled) | {w:.2f} | {', '.join(f'{v:.2f}' for v in warm)} |")
    ratio = c / w
    print(f"{'PASS' if ratio <= TARGET else 'FAIL'}  cold / warm = {ratio:.1f}x (target <= {TARGET}x)")
    print(f"{'PASS' if notice_cold and not notice_warm else 'FAIL'}  compile notice on the cold run only")
    if args.kernels:
        _kernels(args.steps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
