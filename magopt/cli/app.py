"""The ``magopt`` command.

Subcommands: ``demo`` (the main job), ``run`` (one closed loop), ``map``
(``info``, ``build``, ``compare``), ``bench``, ``sweep`` and ``figures``, each in
its own module of :mod:`magopt.cli` (argparse to library calls only).
Angles on the command line are in degrees (the help says so); everything
else is SI. Bad input exits with status 2 and one line naming the problem.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from magopt.errors import MagoptError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    from magopt import __version__
    from magopt.cli import bench_cmd, demo_cmd, figures_cmd, map_cmd, run_cmd, sweep_cmd

    ap = argparse.ArgumentParser(
        prog="magopt", description="Information-aware guidance for magnetic-anomaly navigation"
    )
    ap.add_argument("--version", action="version", version=f"magopt {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    demo_cmd.add_demo_parser(sub)
    run_cmd.add_run_parser(sub)
    mp = sub.add_parser("map", help="map tools: info, build, compare")
    msub = mp.add_subparsers(dest="map_command", required=True)
    map_cmd.add_map_info_parser(msub)
    map_cmd.add_map_build_parser(msub)
    map_cmd.add_map_compare_parser(msub)
    bench_cmd.add_bench_parser(sub)
    sweep_cmd.add_sweep_parser(sub)
    figures_cmd.add_figures_parser(sub)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``magopt`` command.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0 on success, 2 on bad input or a failed operation.
    """
    ap = _parser()
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        code = int(args.func(args))
    except (MagoptError, OSError) as exc:
        print(f"magopt: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("magopt: interrupted", file=sys.stderr)
        return 130
    if args.command == "demo":
        print(f"done in {time.perf_counter() - t0:.1f} s")
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
