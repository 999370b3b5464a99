"""The ``magopt`` command.

Subcommands: ``demo`` (the main job), ``run`` (one closed loop), ``map``
(``info``, ``build``, ``compare``), ``bench``, ``sweep`` and ``figures``, each in
its own module of :mod:`magopt.cli` (argparse to library calls only).
Angles on the command line are in degrees (the help says so); everything
else is SI. Errors print one line naming the problem; the exit status is 2 for bad
usage or input, 1 for a runtime failure and 130 when interrupted (:func:`exit_code`).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

from magopt.cli._exit import exit_code
from magopt.cli._notice import compile_notice
from magopt.errors import MagoptError, MagoptWarning

__all__ = ["exit_code", "main"]

_PKG = str(Path(__file__).resolve().parents[1])


def _parser() -> argparse.ArgumentParser:
    from magopt import __version__, _aot
    from magopt.cli import bench_cmd, demo_cmd, figures_cmd, map_cmd, plot_cmd, run_cmd, sweep_cmd

    ap = argparse.ArgumentParser(
        prog="magopt", description="Information-aware guidance for magnetic-anomaly navigation"
    )
    ap.add_argument("--version", action="version",
                    version=f"magopt {__version__} (ahead-of-time kernels: {_aot.status()})")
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
    plot_cmd.add_plot_parser(sub)
    return ap


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, MemoryError):
        return "out of memory" + (f": {exc}" if str(exc) else "") + "; use fewer particles, runs or a smaller map"
    if isinstance(exc, OSError) and not isinstance(exc, MagoptError) and exc.strerror:
        where = f": {exc.filename}" if exc.filename else ""
        return f"{exc.strerror}{where}"
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: TextIO | None = None, line: str | None = None) -> None:
    if issubclass(category, MagoptWarning) or filename.startswith(_PKG):
        print(f"magopt: warning: {message}", file=sys.stderr)
    else:
        print(warnings.formatwarning(message, category, filename, lineno, line), end="", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``magopt`` command.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: ``0`` success; ``2`` bad usage or input (argparse errors, values
        a check refused, an unreadable input file, a search beyond its work budget);
        ``1`` a runtime failure (a failed run, an output file that could not be
        written: the old file is kept); ``130`` interrupted by Ctrl-C (finished sweep
        runs are kept in ``OUT.parts/``; nothing is written as if complete).
    """
    ap = _parser()
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        with compile_notice(), warnings.catch_warnings():  # numba notice; magopt's warnings as one line each
            warnings.showwarning = _show_warning
            code = int(args.func(args))
    except KeyboardInterrupt:
        print("magopt: interrupted", file=sys.stderr)
        return 130
    except (MagoptError, OSError, MemoryError) as exc:
        print(f"magopt: error: {_one_line(exc)}", file=sys.stderr)
        return exit_code(exc)
    if args.command == "demo":
        print(f"done in {time.perf_counter() - t0:.1f} s")
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
