"""Window arithmetic of the grid filter: heading-layer masses and the re-centring shift.

Small pure functions of :class:`~magopt.estimation.grid_filter.GridFilter`'s
window (masses ``(K, ny, nx)`` on cells of side ``(dx, dy)``, per-layer
sub-cell offsets), kept apart so the filter module reads as the algorithm.

Examples
--------
>>> import numpy as np
>>> heading_layer_masses(0.0, 4).tolist()
[1.0, 0.0, 0.0, 0.0]
>>> p = np.zeros((1, 9, 9)); p[0, 8, 8] = 1.0
>>> recentre_shift(p, np.zeros((1, 2)), (1.0, 1.0))
(4, 4)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from magopt.estimation.vehicle import wrap_angle

__all__ = ["heading_layer_masses", "recentre_shift"]


def heading_layer_masses(sd: float, layers: int) -> NDArray[np.float64]:
    """Mass of a zero-mean Gaussian heading in each of ``layers`` equal sectors of the circle.

    Layer ``k`` is centred on ``2 pi k / layers`` (rad); the Gaussian is
    wrapped once each way.

    Parameters
    ----------
    sd : float
        Heading standard deviation, rad (``0``: all mass in layer 0).
    layers : int
        Number of layers ``K >= 2``.

    Returns
    -------
    ndarray, shape (K,)
        Masses summing to about 1.
    """
    hm = np.zeros(layers)
    if sd == 0:
        hm[0] = 1.0
        return hm
    dth = 2.0 * math.pi / layers
    r = wrap_angle(dth * np.arange(layers))
    for wrap in (-2 * math.pi, 0.0, 2 * math.pi):
        a = (r + wrap - dth / 2) / (sd * math.sqrt(2.0))
        b = (r + wrap + dth / 2) / (sd * math.sqrt(2.0))
        hm += 0.5 * (erf(b) - erf(a))
    return hm


def recentre_shift(p: NDArray[np.float64], off: NDArray[np.float64], cell: Sequence[float]) -> tuple[int, int]:
    """Whole cells ``(si, sj)`` that bring the belief's mean back to the window centre.

    Parameters
    ----------
    p : ndarray, shape (K, ny, nx)
        Masses (any positive total).
    off : ndarray, shape (K, 2)
        Per-layer sub-cell offsets, metres.
    cell : (float, float)
        Cell sides, metres.

    Returns
    -------
    (int, int)
        Shift of the window along x and y in cells; ``(0, 0)`` when the mean
        is within one cell of the centre (or there is no mass).
    """
    tot = float(p.sum())
    if not tot > 0:
        return 0, 0
    _, ny, nx = p.shape
    lm = p.sum(axis=(1, 2))
    mi = float(np.sum(p.sum(axis=1) @ (np.arange(nx) + 0.5))) / tot + float(lm @ off[:, 0]) / (tot * cell[0])
    mj = float(np.sum(p.sum(axis=2) @ (np.arange(ny) + 0.5))) / tot + float(lm @ off[:, 1]) / (tot * cell[1])
    si = round(mi - nx / 2.0)
    sj = round(mj - ny / 2.0)
    if abs(si) <= 1 and abs(sj) <= 1:
        return 0, 0
    return si, sj
