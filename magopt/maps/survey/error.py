"""The map's error away from the readings, calibrated by cross-validation: :class:`MapErrorModel`.

Part of :mod:`magopt.maps.survey`. The standard errors of the fit
(:func:`~magopt.maps.survey.solve._node_stderr`) propagate the noise only; a
smoothed map also errs by its smoothing bias, which grows with the distance
to the nearest reading (between the lanes of a robot log it is tens to
hundreds of nT while the propagated noise is ~0). The cross-validation
already predicts every reading from a fit that did not see it, at a known
distance ``d`` from the nearest reading that fit saw; so the bias variance
is measured, per map, as a function of that distance:

* the held-out readings are split into :data:`ERROR_BINS` bins of equal count
  by ``d``;
* in each bin the variance of the held-out residuals is estimated robustly,
  ``(1.4826 MAD)^2`` (outliers and heavy-tailed noise do not inflate it),
  and the noise variance ``sigma^2`` is subtracted (floored at 0);
* the excess is made non-decreasing in ``d`` (a running maximum: farther
  from the data the map cannot be better known) and interpolated linearly
  in ``d`` between the bins' median distances (constant outside).

The map's standard error at a node is then ``sqrt(stderr^2 + b(d)^2)`` with
``d`` the node's distance to the nearest reading of the survey. Nothing is
tuned to a map: the curve is the measured one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["ERROR_BINS", "MapErrorModel", "fit_error_model", "nearest_distance", "nearest_other_fold"]

ERROR_BINS = 8
MAD_TO_SIGMA = 1.482602218505602


@dataclass(frozen=True, eq=False)
class MapErrorModel:
    """Smoothing-bias standard error of a built map versus the distance to the nearest reading.

    Parameters
    ----------
    distance : ndarray, shape (B,)
        Median distance of each bin's held-out readings to the nearest
        reading their fit saw, metres, increasing.
    bias_std : ndarray, shape (B,)
        Bias standard error at those distances, nT, non-decreasing.
    noise_sigma : float
        Noise scale subtracted, nT.
    n_readings : int
        Held-out readings it was measured on.
    """

    distance: NDArray[np.float64]
    bias_std: NDArray[np.float64]
    noise_sigma: float
    n_readings: int

    def __call__(self, d: NDArray[np.float64]) -> NDArray[np.float64]:
        """Bias standard error at distances ``d`` (metres, any shape), nT.

        Parameters
        ----------
        d : ndarray
            Distances to the nearest reading, metres.

        Returns
        -------
        ndarray
            ``b(d)``, nT, same shape as ``d``.
        """
        b2 = np.interp(np.asarray(d, dtype=float), self.distance, self.bias_std**2)
        return np.asarray(np.sqrt(b2), dtype=float)


def nearest_distance(points: NDArray[np.float64], to: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance from each of ``points`` (M, 2) to the nearest of ``to`` (N, 2), metres; shape (M,).

    Parameters
    ----------
    points : ndarray, shape (M, 2)
        Query positions, metres.
    to : ndarray, shape (N, 2)
        Reading positions, metres.

    Returns
    -------
    ndarray, shape (M,)
        Distances, metres.
    """
    from scipy.spatial import cKDTree

    d, _ = cKDTree(to).query(points, k=1)
    return np.asarray(d, dtype=float)


def nearest_other_fold(positions: NDArray[np.float64], folds: NDArray[np.int64]) -> NDArray[np.float64]:
    """Distance from each reading to the nearest reading of another fold (what its held-out fit saw), metres.

    Parameters
    ----------
    positions : ndarray, shape (N, 2)
        Reading positions, metres.
    folds : ndarray of int, shape (N,)
        Fold of each reading.

    Returns
    -------
    ndarray, shape (N,)
        Distances, metres.
    """
    d = np.empty(positions.shape[0])
    for f in np.unique(folds):
        held = folds == f
        d[held] = nearest_distance(positions[held], positions[~held])
    return d


def fit_error_model(
    d: NDArray[np.float64], r: NDArray[np.float64], noise_sigma: float, bins: int = ERROR_BINS
) -> MapErrorModel | None:
    """Measure the bias standard error versus distance from held-out residuals (see the module notes).

    Parameters
    ----------
    d : ndarray, shape (N,)
        Distance of each held-out reading to the nearest reading its fit saw, metres.
    r : ndarray, shape (N,)
        Held-out residuals (reading minus prediction), nT.
    noise_sigma : float
        Robust noise scale of the readings, nT.
    bins : int, optional
        Number of equal-count distance bins.

    Returns
    -------
    MapErrorModel or None
        ``None`` with fewer than ``2 * bins`` finite residuals.
    """
    ok = np.isfinite(d) & np.isfinite(r)
    d, r = d[ok], r[ok]
    if d.size < 2 * bins:
        return None
    order = np.argsort(d, kind="stable")
    dist, excess = [], []
    for part in np.array_split(order, bins):
        rb = r[part]
        var = (MAD_TO_SIGMA * float(np.median(np.abs(rb - np.median(rb))))) ** 2
        dist.append(float(np.median(d[part])))
        excess.append(max(var - noise_sigma**2, 0.0))
    dist_a = np.maximum.accumulate(np.asarray(dist))
    b2 = np.maximum.accumulate(np.asarray(excess))
    return MapErrorModel(dist_a, np.sqrt(b2), float(noise_sigma), int(d.size))
