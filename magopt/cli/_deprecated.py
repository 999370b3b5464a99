"""Old flag spellings of the ``magopt`` command, accepted for one release with a note on stderr.

magopt 0.2 drops them. The vocabulary they give way to: ``--out`` for a command's main
output, ``--json`` for summaries, ``--runs`` for counts, ``--seed`` for seed values.

Examples
--------
>>> import argparse, contextlib, io
>>> p = argparse.ArgumentParser()
>>> _ = p.add_argument("--runs", type=int, default=3)
>>> deprecated_alias(p, "--seeds", "--runs", type=int)
>>> err = io.StringIO()
>>> with contextlib.redirect_stderr(err):
...     args = p.parse_args(["--seeds", "5"])
>>> args.runs, "deprecated" in err.getvalue()
(5, True)
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["REMOVED_IN", "deprecated_alias"]

#: The release that removes the old spellings.
REMOVED_IN = "0.2"


class _DeprecatedAlias(argparse.Action):
    """Store into the new flag's destination and say on stderr which spelling to use."""

    def __init__(self, option_strings: Sequence[str], dest: str, new: str = "", **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
        option_string: str | None = None,
    ) -> None:
        print(f"{parser.prog}: note: {option_string} is deprecated and will be removed in magopt {REMOVED_IN}; "
              f"use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def deprecated_alias(
    parser: argparse.ArgumentParser, old: str, new: str, *, type: Callable[[str], Any] | None = None,
    metavar: str | None = None,
) -> None:
    """Accept ``old`` as a hidden spelling of the flag ``new`` of ``parser`` (same destination).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The parser that already has ``new``.
    old : str
        The old spelling, e.g. ``"--seeds"``.
    new : str
        The flag it maps to, e.g. ``"--runs"``.
    type : callable, optional
        The value type (as for ``add_argument``).
    metavar : str, optional
        Shown in messages.
    """
    dest = new.lstrip("-").replace("-", "_")
    extra: dict[str, Any] = {} if type is None else {"type": type}
    parser.add_argument(old, dest=dest, action=_DeprecatedAlias, new=new, metavar=metavar,
                        default=argparse.SUPPRESS, help=argparse.SUPPRESS, **extra)
