"""Cold start vs warm start of ``magopt run``: the cost of compiling the numba kernels.

Runs ``magopt run --steps 20 --planner dp`` in fresh interpreters with an empty
``NUMBA_CACHE_DIR`` (cold: every kernel compiles) and then again with the filled cache
(warm: kernels load from disk), several times each, and prints the medians, the ratio and
PASS/FAIL against the target (cold at most 2.5 x warm). Also checks that the cold run
printed the "compiling kernels (first run only)" notice and the warm run did not.

Run: python benchmarks/startup.py [--repeat 3] [--steps 20]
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


def _once(cache: Path, steps: int) -> tuple[float, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "magopt.cli.app", "run", "--steps", str(steps), "--planner", "dp",
           "--particles", "1000"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, proc.stderr


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="cold and warm runs each (default 3)")
    ap.add_argument("--steps", type=int, default=20, help="closed-loop steps per run (default 20)")
    args = ap.parse_args(argv)
    cold, warm, notice_cold, notice_warm = [], [], True, False
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="magopt-numba-") as d:
            t, err = _once(Path(d), args.steps)
            cold.append(t)
            notice_cold &= "compiling kernels" in err
            t, err = _once(Path(d), args.steps)
            warm.append(t)
            notice_warm |= "compiling kernels" in err
    c, w = statistics.median(cold), statistics.median(warm)
    load = os.getloadavg()
    print(f"load average: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (2-core machine shared with other jobs)")
    print("| run | median wall time [s] | all [s] |")
    print("|---|---|---|")
    print(f"| cold (empty NUMBA_CACHE_DIR) | {c:.2f} | {', '.join(f'{v:.2f}' for v in cold)} |")
    print(f"| warm (cache filled) | {w:.2f} | {', '.join(f'{v:.2f}' for v in warm)} |")
    ratio = c / w
    print(f"{'PASS' if ratio <= TARGET else 'FAIL'}  cold / warm = {ratio:.1f}x (target <= {TARGET}x)")
    print(f"{'PASS' if notice_cold and not notice_warm else 'FAIL'}  compile notice on the cold run only")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
