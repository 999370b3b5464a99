"""The one-line "compiling kernels (first run only)" notice of the ``magopt`` command.

The kernels of a default run are compiled ahead of time at install (:mod:`magopt._aot`); the
others are compiled on their first call and cached on disk (``cache=True``
on every kernel: next to the installed package when its folder is writable, otherwise in
numba's user-wide cache folder, or under ``NUMBA_CACHE_DIR`` when that is set). A cached
kernel is loaded, not compiled; numba fires its ``numba:compile`` event only on a cache
miss. :func:`compile_notice` listens for that event while a command runs and prints one
line on stderr the first time a magopt kernel compiles, so a slow first run says why.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any, TextIO

from numba.core import event

__all__ = ["MESSAGE", "CompileNotice", "compile_notice"]

#: The notice, printed once per process at the first compile of a magopt kernel.
MESSAGE = "magopt: compiling kernels (first run only: they are cached for the next runs)"


class CompileNotice(event.Listener):
    """A numba event listener that writes :data:`MESSAGE` once, at the first compile of a magopt kernel.

    Parameters
    ----------
    stream : file-like, optional
        Where to write (default ``sys.stderr`` at the time of the event).
    prefix : str
        Only dispatchers whose Python function's module starts with this count.
    """

    def __init__(self, stream: TextIO | None = None, prefix: str = "magopt") -> None:
        self.stream = stream
        self.prefix = prefix
        self.shown = False

    def on_start(self, event: Any) -> None:
        """Handle the start of a compile: print the notice if it is the first magopt kernel.

        Parameters
        ----------
        event : numba.core.event.Event
            The event; ``event.data["dispatcher"]`` is the function being compiled.
        """
        if self.shown:
            return
        data = event.data if isinstance(event.data, dict) else {}
        disp = data["dispatcher"] if "dispatcher" in data else None
        module = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
        if not module.startswith(self.prefix):
            return
        self.shown = True
        print(MESSAGE, file=self.stream if self.stream is not None else sys.stderr, flush=True)

    def on_end(self, event: Any) -> None:
        """Ignore the end of a compile.

        Parameters
        ----------
        event : numba.core.event.Event
            The event.
        """


@contextlib.contextmanager
def compile_notice(stream: TextIO | None = None) -> Iterator[CompileNotice]:
    """Print :data:`MESSAGE` once if a magopt kernel compiles inside the ``with`` block.

    Parameters
    ----------
    stream : file-like, optional
        Where the notice goes (default stderr).

    Yields
    ------
    CompileNotice
        The listener (``.shown`` says whether the notice was printed).
    """
    listener = CompileNotice(stream)
    event.register("numba:compile", listener)
    try:
        yield listener
    finally:
        event.unregister("numba:compile", listener)
