"""Drawing poses on a map: a Gaussian restricted to the map, and uniform over its valid cells.

The map is the support of every belief (a position outside it, or in a masked
cell, cannot be explained by the map), so samples are drawn inside it:
:func:`gaussian_in_map` redraws the samples of a Gaussian that fall outside,
:func:`uniform_in_map` picks valid cells with probability proportional to their
area (uniform on rectilinear grids too).

Examples
--------
>>> import numpy as np
>>> import magopt as mo
>>> m = mo.maps.builtin("lab")
>>> g = np.random.default_rng(0)
>>> bool(np.all(m.contains(uniform_in_map(m, 100, g))))
True
>>> s, missing = gaussian_in_map(m, np.array([0.0, 1.0, 0.0]), np.diag([0.1, 0.1, 0.01]), 50, g)
>>> s.shape, missing
((50, 3), 0)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from magopt.estimation.vehicle import wrap_angle
from magopt.maps.grid import MagneticMap

__all__ = ["MIN_ACCEPT", "gaussian_in_map", "in_support", "uniform_in_map"]

_ROUNDS = 20  # redraw rounds
#: Below this fraction of a Gaussian's samples inside the map, drawing gives up on the rest.
MIN_ACCEPT = 1e-3


def gaussian_in_map(
    m: MagneticMap,
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    n: int,
    rng: np.random.Generator,
    *,
    bounds_only: bool = False,
) -> tuple[NDArray[np.float64], int]:
    """Draw poses from ``N(mean, cov)`` inside the map, redrawing those outside.

    Parameters
    ----------
    m : MagneticMap
        The map (its :meth:`~magopt.maps.grid.MagneticMap.contains` is the support).
    mean : ndarray, shape (3,)
        Mean ``[x, y, theta]``, m and rad.
    cov : ndarray, shape (3, 3)
        Symmetric positive semi-definite covariance, m^2 and rad^2.
    n : int
        Number of samples wanted.
    rng : numpy.random.Generator
        Source of the draws.
    bounds_only : bool
        The support is the grid's bounds (masked cells included) instead of
        the valid cells.

    Returns
    -------
    samples : ndarray, shape (n - missing, 3)
        Poses inside the map, headings wrapped to ``[-pi, pi)``.
    missing : int
        How many could not be drawn: after 20 rounds, or once about ``1000 n``
        draws were made (fewer than :data:`MIN_ACCEPT` of them land inside).
    """
    lam, vec = np.linalg.eigh(cov)
    root = vec * np.sqrt(np.clip(lam, 0.0, None))
    chunks: list[NDArray[np.float64]] = []
    have = 0
    accept = 1.0
    drawn = 0
    for _ in range(_ROUNDS):
        need = n - have
        if need <= 0:
            break
        k = min(math.ceil(1.2 * need / max(accept, MIN_ACCEPT)) + 8, 1000 * n)
        s = mean + rng.standard_normal((k, 3)) @ root.T
        ok = s[in_support(m, s[:, :2], bounds_only)]
        drawn += k
        accept = max(ok.shape[0], 1) / k
        chunks.append(ok[:need])
        have += min(ok.shape[0], need)
        if have < n and drawn > 1000 * n:
            break
    out = np.concatenate(chunks) if chunks else np.zeros((0, 3))
    out[:, 2] = wrap_angle(out[:, 2])
    return out, n - out.shape[0]


def in_support(m: MagneticMap, xy: NDArray[np.float64], bounds_only: bool) -> NDArray[np.bool_]:
    """Return whether positions are in a belief's support on the map.

    Parameters
    ----------
    m : MagneticMap
        The map.
    xy : ndarray, shape (N, 2)
        Positions, metres.
    bounds_only : bool
        The support is the grid's bounds, masked cells included (a filter's
        ``off_map="prior"``); otherwise the valid cells (:meth:`~magopt.maps.grid.MagneticMap.contains`).

    Returns
    -------
    ndarray of bool, shape (N,)
        In the support.
    """
    if not bounds_only:
        return m.contains(xy)
    (x0, x1), (y0, y1) = m.bounds
    return np.asarray((xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1))


def uniform_in_map(m: MagneticMap, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """Draw positions uniformly over the map's valid cells.

    Parameters
    ----------
    m : MagneticMap
        The map; cells are :attr:`~magopt.maps.grid.MagneticMap.cell_valid`.
    n : int
        Number of positions.
    rng : numpy.random.Generator
        Source of the draws.

    Returns
    -------
    ndarray, shape (n, 2)
        Positions ``(x, y)``, metres.
    """
    x = m.x
    y = m.y
    area = np.diff(y)[:, None] * np.diff(x)[None, :] * m.cell_valid
    cdf = np.cumsum(area.ravel())
    cdf /= cdf[-1]
    k = np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), cdf.size - 1)
    iy, ix = np.divmod(k, x.size - 1)
    uv = rng.random((n, 2))
    return np.column_stack([x[ix] + uv[:, 0] * (x[ix + 1] - x[ix]), y[iy] + uv[:, 1] * (y[iy + 1] - y[iy])])
