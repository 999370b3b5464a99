"""Random-number plumbing: every random draw in magopt goes through a ``numpy.random.Generator``.

Examples
--------
>>> from magopt.rng import as_generator
>>> float(as_generator(0).random()) == float(as_generator(0).random())
True
"""

from __future__ import annotations

import numpy as np

from magopt.errors import InvalidInputError

__all__ = ["RngLike", "as_generator"]

RngLike = np.random.Generator | int | np.random.SeedSequence | None


def as_generator(rng: RngLike) -> np.random.Generator:
    """Return a ``numpy.random.Generator`` for ``rng``.

    Parameters
    ----------
    rng : numpy.random.Generator or int or numpy.random.SeedSequence or None
        A generator is returned as is (shared state); an int or seed sequence
        seeds a new PCG64 generator; ``None`` draws fresh OS entropy.

    Returns
    -------
    numpy.random.Generator
        The generator.
    """
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, np.random.SeedSequence):
        return np.random.default_rng(rng)
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        if rng < 0:
            raise InvalidInputError(f"rng seed must be >= 0, got {rng}")
        return np.random.default_rng(int(rng))
    raise InvalidInputError(f"rng must be a numpy Generator, an int seed, a SeedSequence or None, got {rng!r}")
