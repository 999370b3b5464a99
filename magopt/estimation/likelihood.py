"""The measurement model of a cell: the reading taken anywhere in a grid cell.

A grid belief puts its mass on cells, but the reading comes from a point
somewhere in the cell. With the map linearised over the cell, ``h(c + d) ~
h(c) + g . d`` for an offset ``d`` uniform over a ``dx x dy`` cell, and the
reading ``z = h + N(0, sigma^2)`` has variance

    ``s^2 = sigma^2 + g^T diag(dx^2, dy^2) g / 12``

(a uniform offset over a side ``L`` has variance ``L^2 / 12``). Both the grid
filter's update and the EER planner's predicted posterior weight cells with
``N(z; h(c), s^2)``; :func:`cell_reading_std` is that one formula.

Examples
--------
>>> import numpy as np
>>> float(cell_reading_std(100.0, np.array([0.0, 0.0]), (0.25, 0.25)))
100.0
>>> round(float(cell_reading_std(0.0, np.array([1200.0, 0.0]), (0.25, 0.25))), 6)  # 300 nT across the cell
86.60254
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["cell_reading_std"]


def cell_reading_std(sigma: float, gradient: NDArray[np.float64], cell: Sequence[float]) -> NDArray[np.float64]:
    """Return the standard deviation of a reading taken anywhere in a cell (the map linearised over it).

    Parameters
    ----------
    sigma : float
        Magnetometer noise standard deviation, nT.
    gradient : ndarray, shape (..., 2)
        Map gradient ``[dh/dx, dh/dy]`` at the cell centres, nT/m (NaN propagates).
    cell : (float, float)
        Cell sides ``(dx, dy)``, metres.

    Returns
    -------
    ndarray, shape (...)
        ``sqrt(sigma^2 + (g_x^2 dx^2 + g_y^2 dy^2) / 12)``, nT.
    """
    g = np.asarray(gradient, dtype=float)
    dx, dy = float(cell[0]), float(cell[1])
    var = (g[..., 0] ** 2 * dx**2 + g[..., 1] ** 2 * dy**2) / 12.0
    return np.sqrt(sigma**2 + var)
