"""The measurement model of a cell: the reading taken anywhere in a grid cell.

A grid belief puts its mass on cells, but the reading comes from a point
somewhere in the cell. With the map linearised over the cell, ``h(c + d) ~
h(c) + g . d`` for an offset ``d`` uniform over a ``dx x dy`` cell, and the
reading ``z = h + N(0, sigma^2)`` has variance

    ``s^2 = sigma^2 + g^T diag(dx^2, dy^2) g / 12``

(a uniform offset over a side ``L`` has variance ``L^2 / 12``). Both the grid
filter's update and the EER planner's predicted posterior weight cells with
``N(z; h(c), s^2)``; :func:`cell_reading_std` is that one formula.

Where the map knows nothing (a masked cell: no survey reading near it) the
field is not zero, it is unknown. :class:`FieldPrior` is the likelihood of a
reading there: the field at an unknown place, drawn from the map's own
distribution of values, moment-matched by a Gaussian ``N(mu_f, s_f^2)`` (mean
and variance of the valid node values, plus the mean power of the heading
model when it is used), so ``z ~ N(mu_f, s_f^2 + sigma^2)``. It is the limit
of the map-uncertainty model ``sigma^2 + sigma_map^2(x)`` when the map's error
is as large as the field's own spread, and it has no tuning constant: an
off-map hypothesis explains a reading as well as a random place on the map,
so it loses to hypotheses the map explains and wins only when none does.

Examples
--------
>>> import numpy as np
>>> float(cell_reading_std(100.0, np.array([0.0, 0.0]), (0.25, 0.25)))
100.0
>>> round(float(cell_reading_std(0.0, np.array([1200.0, 0.0]), (0.25, 0.25))), 6)  # 300 nT across the cell
86.60254
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magopt import _validate
from magopt.errors import InvalidInputError
from magopt.maps.grid import MagneticMap

__all__ = ["OFF_MAP_POLICIES", "FieldPrior", "cell_reading_std", "check_map_std", "reading_log_likelihood"]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
#: What a filter's ``off_map`` does with probability in masked cells: weigh it by the
#: :class:`FieldPrior`, or make it impossible.
OFF_MAP_POLICIES = ("prior", "impossible")


def check_map_std(m: MagneticMap, map_std: object) -> bool:
    """Check a filter's ``map_std`` switch against its map.

    Parameters
    ----------
    m : MagneticMap
        The filter's map.
    map_std : bool
        Whether to add the map's standard error to the likelihood variance.

    Returns
    -------
    bool
        The switch.

    Raises
    ------
    InvalidInputError
        Not a bool, or ``True`` for a map without a standard-error grid.
    """
    on = _validate.flag("map_std", map_std)
    if on and not m.has_std:
        raise InvalidInputError(
            "map_std=True needs a map with a standard-error grid (map.has_std is False): build it with "
            "magopt.maps.survey.build_map or pass std= to MagneticMap"
        )
    return on


@dataclass(frozen=True)
class FieldPrior:
    """The field at a place the map does not know: ``N(mean, var)``, nT and nT^2.

    The likelihood filters give a belief's probability in a masked cell (see
    the module notes).

    Parameters
    ----------
    mean : float
        Mean of the map's valid node values, nT.
    var : float
        Their variance (plus the mean power ``(a^2 + b^2) / 2`` of the heading
        model over all headings, when it is used), nT^2, ``>= 0``.

    Examples
    --------
    >>> import numpy as np
    >>> import magopt as mo
    >>> x = np.linspace(0.0, 4.0, 5); y = np.linspace(0.0, 3.0, 4)
    >>> fp = FieldPrior.of(mo.MagneticMap.from_grid(x, y, np.tile(10.0 * x, (4, 1))))
    >>> fp.mean, fp.var
    (20.0, 200.0)
    >>> round(fp.log_likelihood(20.0, 10.0), 4)  # N(20; 20, 200 + 100)
    -3.7708
    """

    mean: float
    var: float

    @classmethod
    def of(cls, m: MagneticMap, use_heading: bool = False) -> FieldPrior:
        """Return the prior of a map's field (from its valid nodes).

        Parameters
        ----------
        m : MagneticMap
            The map.
        use_heading : bool
            Add the heading model's mean power (when the map has one).

        Returns
        -------
        FieldPrior
            Mean and variance, nT and nT^2.
        """
        valid = m.valid
        v = np.asarray(m.values)[valid]
        var = float(np.var(v))
        hc, hs = m.heading_cos, m.heading_sin
        if use_heading and hc is not None and hs is not None:
            var += float(np.mean(0.5 * (np.asarray(hc)[valid] ** 2 + np.asarray(hs)[valid] ** 2)))
        return cls(float(np.mean(v)), var)

    def log_likelihood(self, z: float, sigma: float) -> float:
        """``log N(z; mean, var + sigma^2)`` of a reading where the map knows nothing.

        Parameters
        ----------
        z : float
            The reading, nT.
        sigma : float
            Magnetometer noise standard deviation, nT.

        Returns
        -------
        float
            The log-density, log(1/nT).
        """
        s2 = self.var + sigma * sigma
        r = (z - self.mean) / math.sqrt(s2)
        if not abs(r) < 1e150:  # the square would overflow: impossible
            return -math.inf
        return -0.5 * r * r - 0.5 * math.log(s2) - _HALF_LOG_2PI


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


def reading_log_likelihood(
    m: MagneticMap,
    xy: NDArray[np.float64],
    z: float,
    sigma: float,
    *,
    heading: NDArray[np.float64] | float | None = None,
    cell: Sequence[float] | None = None,
    map_std: bool = False,
    prior: FieldPrior | None = None,
) -> tuple[NDArray[np.float64], int]:
    """Return ``log N(z; h(x), s^2)`` of one reading at positions, and how many are off the map.

    The variance ``s^2`` is ``sigma^2``, plus the cell term of
    :func:`cell_reading_std` when ``cell`` is given, plus the map's standard
    error ``value_std(x)^2`` with ``map_std`` (the prior's variance where that
    is unknown). Positions in masked cells get ``prior.log_likelihood(z,
    sigma)``, or ``-inf`` without a prior.

    Parameters
    ----------
    m : MagneticMap
        The map.
    xy : ndarray, shape (N, 2)
        Positions, metres.
    z : float
        The reading, nT.
    sigma : float
        Magnetometer noise standard deviation, nT.
    heading : ndarray, shape (N,), or float, optional
        Heading(s) for the map's heading model, rad; ``None`` ignores it.
    cell : (float, float), optional
        Cell sides ``(dx, dy)``, metres, for the reading anywhere in the cell.
    map_std : bool
        Add the map's standard error (the map must have one).
    prior : FieldPrior, optional
        The likelihood of masked positions; ``None``: impossible.

    Returns
    -------
    ll : ndarray, shape (N,)
        Log-likelihoods, log(1/nT); ``-inf`` where impossible.
    masked : int
        Positions off the map weighed by the prior (0 without one).
    """
    h = m.value(xy, heading=heading, outside="nan")
    sg = np.full(h.shape, float(sigma))
    if cell is not None:
        sg = cell_reading_std(sigma, m.gradient(xy, outside="nan"), cell)
    if map_std:
        sd = m.value_std(xy, outside="nan")
        fallback = prior.var if prior is not None else FieldPrior.of(m).var
        sg = np.sqrt(sg * sg + np.where(np.isnan(sd), fallback, sd * sd))
    r = (z - h) / sg
    with np.errstate(invalid="ignore", over="ignore"):
        ll = -0.5 * r * r - np.log(sg) - _HALF_LOG_2PI
    ll[~np.isfinite(ll)] = -math.inf
    if prior is None:
        return ll, 0
    off = np.isnan(h)
    ll[off] = prior.log_likelihood(z, sigma)
    return ll, int(np.count_nonzero(off))
