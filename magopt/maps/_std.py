"""The map's optional per-node standard-error grid (nT) and its numpy accessor.

:class:`magopt.maps.grid.MagneticMap` carries a grid ``std`` of shape
``(ny, nx)``: the standard error of each node value of the anomaly (for a map
built from a survey, the noise propagated through the fit by
:func:`magopt.maps.survey.build_map`; smoothing bias is not included). The
mixin :class:`StdFace` gives the map :attr:`~StdFace.std`,
:attr:`~StdFace.has_std` and :meth:`~StdFace.value_std`, which interpolates the
grid bilinearly (so it stays ``>= 0`` and never overshoots between nodes). The
grid is written to files as the netCDF variable ``anomaly_std``, the NPZ array
``std`` and the map-CSV column ``value_std`` (see :mod:`magopt.maps.io`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import MapError

if TYPE_CHECKING:
    from magopt.maps.grid import OutsidePolicy

__all__ = ["StdFace", "check_std", "interpolate_std"]


def check_std(std: ArrayLike | None, shape: tuple[int, int], valid: NDArray[np.bool_]) -> NDArray[np.float64] | None:
    """Check a standard-error grid: shape ``(ny, nx)``, finite and ``>= 0`` at valid nodes.

    Parameters
    ----------
    std : array_like, shape (ny, nx), or None
        Standard errors of the node values, nT; NaN allowed at masked nodes.
    shape : tuple of int
        ``(ny, nx)`` of the map.
    valid : ndarray of bool, shape (ny, nx)
        The map's node mask.

    Returns
    -------
    ndarray, shape (ny, nx), or None
        A read-only float copy, NaN at masked nodes.

    Raises
    ------
    MapError
        Wrong shape, not numeric, or a negative or non-finite value at a valid node.
    """
    if std is None:
        return None
    try:
        arr = np.array(std, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MapError(f"std must be a numeric (ny, nx) grid of standard errors (nT): {exc}") from exc
    if arr.shape != shape:
        raise MapError(f"std must have shape (ny, nx) = {shape} like the values, got {arr.shape}")
    bad = valid & ~(np.isfinite(arr) & (arr >= 0))
    if np.any(bad):
        j, i = (int(k[0]) for k in np.nonzero(bad))
        raise MapError(
            f"std must be finite and >= 0 (nT) at every valid node; node (row {j}, column {i}) holds {arr[j, i]!r}"
        )
    arr = np.where(valid, arr, np.nan)
    arr.setflags(write=False)
    return arr


def interpolate_std(
    x: NDArray[np.float64], y: NDArray[np.float64], std: NDArray[np.float64], p: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Bilinear interpolation of a node grid at points inside the grid's bounds.

    Parameters
    ----------
    x, y : ndarray, shape (nx,), (ny,)
        Node axes, metres (strictly increasing; rectilinear is fine).
    std : ndarray, shape (ny, nx)
        Node values, nT (NaN at masked nodes: NaN wherever such a node has a weight > 0).
    p : ndarray, shape (N, 2)
        Points within ``[x0, x1] x [y0, y1]``, metres.

    Returns
    -------
    ndarray, shape (N,)
        Interpolated values, nT.
    """
    i = np.clip(np.searchsorted(x, p[:, 0], side="right") - 1, 0, x.size - 2)
    j = np.clip(np.searchsorted(y, p[:, 1], side="right") - 1, 0, y.size - 2)
    tx = np.clip((p[:, 0] - x[i]) / (x[i + 1] - x[i]), 0.0, 1.0)
    ty = np.clip((p[:, 1] - y[j]) / (y[j + 1] - y[j]), 0.0, 1.0)
    corners = (
        (j, i, (1 - ty) * (1 - tx)),
        (j, i + 1, (1 - ty) * tx),
        (j + 1, i, ty * (1 - tx)),
        (j + 1, i + 1, ty * tx),
    )
    out = np.zeros(p.shape[0])
    missing = np.zeros(p.shape[0], dtype=bool)
    for jj, ii, w in corners:
        c = std[jj, ii]
        bad = np.isnan(c)
        missing |= bad & (w > 0)  # a masked corner with weight: no value; with weight 0 (on a grid line): ignored
        out += w * np.where(bad, 0.0, c)
    out[missing] = np.nan
    return out


class StdFace:
    """The standard-error face of :class:`~magopt.maps.grid.MagneticMap` (a mixin; the map sets ``_std``)."""

    _std: NDArray[np.float64] | None
    _x: NDArray[np.float64]
    _y: NDArray[np.float64]

    def _prepare(self, xy: ArrayLike, outside: str) -> tuple[NDArray[np.float64], NDArray[np.bool_] | None]:
        raise NotImplementedError  # provided by MagneticMap

    @property
    def std(self) -> NDArray[np.float64] | None:
        """Per-node standard error of the anomaly, nT, shape ``(ny, nx)`` (NaN at masked nodes), or ``None``."""
        return None if self._std is None else self._std.copy()

    @property
    def has_std(self) -> bool:
        """Whether the map carries a standard-error grid."""
        return self._std is not None

    def value_std(self, xy: ArrayLike, outside: OutsidePolicy = "raise") -> NDArray[np.float64]:
        """Return the standard error of the map's anomaly at points, nT (bilinear in the node standard errors).

        This is the map's own uncertainty (noise propagated through the fit);
        a filter's reading likelihood can use ``sigma_sensor**2 +
        value_std(x)**2``. It excludes the smoothing bias of the fit.

        Parameters
        ----------
        xy : array_like, shape (N, 2) or (2,)
            Positions in metres.
        outside : {"raise", "nan", "clamp"}
            Points outside the map or in masked cells, as for
            :meth:`~magopt.maps.grid.MagneticMap.value`.

        Returns
        -------
        ndarray, shape (N,)
            Standard errors ``>= 0`` in the map's units (NaN where ``outside`` says).

        Raises
        ------
        MapError
            The map has no standard-error grid (``has_std`` is ``False``;
            build it with :func:`magopt.maps.survey.build_map` or pass ``std=``).
        OutsideMapError
            A point outside the map with ``outside="raise"``.
        """
        if self._std is None:
            raise MapError(
                "this map carries no standard-error grid (has_std is False): build it from a survey with "
                "magopt.maps.survey.build_map(..., stderr=True) or pass std= to MagneticMap"
            )
        p, drop = self._prepare(xy, outside)
        out = interpolate_std(self._x, self._y, self._std, p)
        if drop is not None:
            out[drop] = np.nan
        return out
