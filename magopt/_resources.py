"""Resource checks before big allocations: refuse what cannot fit instead of a MemoryError half-way.

Examples
--------
>>> from magopt._resources import check_memory
>>> check_memory("a tiny array", 1000)
>>> check_memory("a particle filter of 10^15 particles", 10**17)
Traceback (most recent call last):
    ...
magopt.errors.InvalidInputError: a particle filter of 10^15 particles needs about 1e+08 GB of memory but ...
"""

from __future__ import annotations

import os

from magopt.errors import InvalidInputError

__all__ = ["available_memory", "check_memory"]


def available_memory() -> int | None:
    """Bytes of memory a new allocation can use now (``MemAvailable``), or ``None`` when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - platform without sysconf
        return None


def check_memory(what: str, nbytes: float, *, hint: str = "") -> None:
    """Raise before allocating ``nbytes`` when they exceed the memory available now.

    Parameters
    ----------
    what : str
        What would be allocated, for the message (e.g. ``"a particle filter of 10^9 particles"``).
    nbytes : float
        Estimated bytes, including working copies.
    hint : str
        What to do instead, appended to the message.

    Raises
    ------
    InvalidInputError
        ``nbytes`` exceeds the available memory (``MemAvailable`` on Linux).
    """
    avail = available_memory()
    if avail is None or nbytes <= avail:
        return
    raise InvalidInputError(
        f"{what} needs about {nbytes / 1e9:.3g} GB of memory but only {avail / 1e9:.3g} GB are available"
        + (f"; {hint}" if hint else "")
    )
