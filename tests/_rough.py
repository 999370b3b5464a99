"""A rough synthetic map with the traits of real survey grids (shared by the guidance tests).

Real grids broke what shone on smooth synthetic maps, so this one has: several
length scales (a random field with a steep spectrum), a sharp contact (a 400 nT
step along a line), heavy-tailed node noise (Student t, 3 degrees of freedom),
masked patches at the edges (no survey there), a rectangular extent and an
origin far from zero. Values span about +-1 uT on 0.25 m cells.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

import magopt as mo

#: The map's origin (south-west node), metres: far from zero, as survey grids are.
ORIGIN = (3.2e5, 4.1e6)


def rough_map(seed: int = 0, spacing: float = 0.25) -> mo.MagneticMap:
    """Build the rough map: 10 m x 7 m, cells of ``spacing`` metres, masked edge patches."""
    g = np.random.default_rng(seed)
    x = np.arange(0.0, 10.0 + 1e-9, spacing)
    y = np.arange(0.0, 7.0 + 1e-9, spacing)
    X, Y = np.meshgrid(x, y)
    f = np.zeros_like(X)
    for width, amp in ((0.6, 1.0), (1.5, 2.0), (4.0, 3.0)):  # metres, relative amplitude
        f += amp * gaussian_filter(g.standard_normal(X.shape), 0.5 * width / spacing)
    f = 1000.0 * f / np.max(np.abs(f))
    f += 400.0 * (X - 5.0 > 1.3 * (Y - 3.5) + 0.7)  # a sharp contact
    f += 30.0 * g.standard_t(3, X.shape)  # heavy-tailed noise, nT
    mask = np.ones(X.shape, dtype=bool)
    mask[:3, :4] = False  # no survey in two corners
    mask[-2:, -6:] = False
    return mo.MagneticMap.from_grid(x + ORIGIN[0], y + ORIGIN[1], f, mask=mask)


def rough_mission() -> tuple[tuple[float, float, float], tuple[float, float]]:
    """Start pose and goal on :func:`rough_map` (15 % and 85 % of the diagonal), m, m, rad."""
    return (ORIGIN[0] + 1.5, ORIGIN[1] + 1.05, 0.0), (ORIGIN[0] + 8.5, ORIGIN[1] + 5.95)
