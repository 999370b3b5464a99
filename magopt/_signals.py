"""Ctrl-C through native solvers: an interrupt that a C++ library swallowed is raised again.

CasADi checks Python's signals while IPOPT iterates; on Ctrl-C it throws its own
``KeyboardInterruptException`` inside IPOPT, prints a warning and returns a
failed solve (``NonIpopt_Exception_Thrown`` or ``User_Requested_Stop``) -- the
``KeyboardInterrupt`` itself is lost, so a caller would carry on with a fallback
plan. :func:`honour_interrupts` wraps such a call: it records every SIGINT that
arrives while the block runs (still calling the previous handler, so pure-Python
code is interrupted as usual) and raises ``KeyboardInterrupt`` when the block
ends if one arrived, whatever the library returned (also when it raised an
error of its own instead, e.g. a ``SystemError`` from a C call that ran the
handler).

It acts only in the main thread with Python's own SIGINT handler installed
(elsewhere signals are not delivered to Python, and the block runs unchanged).

Examples
--------
>>> from magopt._signals import honour_interrupts
>>> with honour_interrupts():
...     x = 1 + 1
>>> x
2
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

__all__ = ["honour_interrupts"]


@contextlib.contextmanager
def honour_interrupts() -> Iterator[None]:
    """Raise ``KeyboardInterrupt`` after the block if SIGINT arrived during it.

    Yields
    ------
    None

    Raises
    ------
    KeyboardInterrupt
        A SIGINT arrived while the block ran (also when a native library swallowed
        the interrupt and returned normally).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):  # SIG_IGN / SIG_DFL / set from C: leave it alone
        yield
        return
    hits: list[int] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        hits.append(signum)
        previous(signum, frame)  # type: ignore[operator]

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    except Exception as exc:
        # a library that turned the interrupt into its own error (e.g. SystemError "returned a result with an
        # exception set" from a C call that ran the handler): the interrupt wins
        if hits:
            raise KeyboardInterrupt from exc
        raise
    finally:
        signal.signal(signal.SIGINT, previous)
    if hits:
        raise KeyboardInterrupt
