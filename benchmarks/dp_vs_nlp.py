"""DP vs NLP benchmark (the same as ``magopt bench``).

Run by hand::

    python benchmarks/dp_vs_nlp.py [--quick] [--out DIR] [--seeds N]

Horizons 3, 5, 8, 10, 15, 20 on the ``gaussian`` and ``lab`` maps: DP (full, pruned) against the
NLP planner (shift, DP-seeded, multistart) — solve time per step, planned cost, IPOPT iterations
and failures, and closed-loop figures over paired seeds; a Markdown/CSV table, a figure of solve
time against horizon and PASS/FAIL per target. The logic lives in :mod:`magopt.experiments.bench` so the
installed ``magopt bench`` command runs the same code.
"""

from __future__ import annotations

import sys

from magopt.cli.bench_cmd import main

if __name__ == "__main__":
    sys.exit(main())
