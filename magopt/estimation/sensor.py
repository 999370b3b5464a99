"""Scalar magnetometer: map + heading model + Gaussian noise, read every k steps.

The simulator's *truth* sensor and the filter's *model* are separate
:class:`Magnetometer` objects, so mismodelling (a different map, noise level or
a missing heading model) can be studied.

Examples
--------
>>> import numpy as np, magopt as mo
>>> x = np.linspace(0, 3, 13); y = np.linspace(0, 2, 9)
>>> m = mo.MagneticMap.from_grid(x, y, np.full((9, 13), 50.0))
>>> mag = mo.Magnetometer(m, sigma=0.0)
>>> float(mag.read([1.0, 1.0, 0.0], rng=0))
50.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from magopt import _validate
from magopt.errors import InvalidInputError
from magopt.maps.grid import MagneticMap
from magopt.rng import as_generator

__all__ = ["Magnetometer"]


@dataclass(frozen=True)
class Magnetometer:
    """A scalar magnetometer reading a map.

    Parameters
    ----------
    map : MagneticMap
        The field the sensor reads.
    sigma : float
        Standard deviation of the additive Gaussian noise, nT (paper: 100).
    every : int
        Sample interval in steps: the sensor reads at steps ``0, every, 2*every, ...``.
    use_heading : bool
        Add the map's heading model (if any) at the vehicle heading.
    fast_every : int or None
        Adaptive rate (the paper's hardware run): where the caller flags high
        information content, the sensor reads every ``fast_every`` steps
        instead. ``None`` disables it.
    """

    map: MagneticMap
    sigma: float = 100.0
    every: int = 1
    use_heading: bool = True
    fast_every: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.map, MagneticMap):
            raise InvalidInputError(f"map must be a MagneticMap, got {type(self.map).__name__}")
        _validate.nonneg("sigma (nT)", self.sigma)
        _validate.integer("every (steps)", self.every, 1)
        _validate.integer("fast_every (steps)", self.fast_every, 1, allow_none=True)

    def due(self, step: int, high_information: bool = False) -> bool:
        """Whether a reading is taken at ``step``.

        Parameters
        ----------
        step : int
            Step index (0 is the start).
        high_information : bool
            With :attr:`fast_every` set, read at the faster rate.

        Returns
        -------
        bool
            ``True`` when the sensor reads at this step.
        """
        k = self.fast_every if (high_information and self.fast_every is not None) else self.every
        return step % k == 0

    def expected(self, pose: ArrayLike) -> float:
        """Noise-free reading at a pose, nT.

        Parameters
        ----------
        pose : array_like, shape (3,)
            ``[x, y, theta]``.

        Returns
        -------
        float
            The field, including the heading effect when :attr:`use_heading`.
        """
        p = np.asarray(pose, dtype=float)
        heading = p[2] if self.use_heading else None
        return float(self.map.value(p[None, :2], heading=heading, outside="raise")[0])

    def read(self, pose: ArrayLike, rng: np.random.Generator | int | None = None) -> float:
        """One noisy reading at a pose, nT.

        Parameters
        ----------
        pose : array_like, shape (3,)
            ``[x, y, theta]`` in metres and radians; must be inside the map.
        rng : numpy.random.Generator or int or None
            Source of the noise.

        Returns
        -------
        float
            ``expected(pose) + N(0, sigma^2)``.
        """
        g = as_generator(rng)
        return self.expected(pose) + float(self.sigma) * float(g.standard_normal())
