"""Options and result of a survey fit: :class:`Smoothing`, :class:`CVScore`, :class:`SurveyFit`.

Part of :mod:`magopt.maps.survey` (the weights' meaning is in its docstring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from magopt.errors import InvalidInputError
from magopt.maps.grid import MagneticMap
from magopt.maps.survey.error import MapErrorModel

__all__ = ["CVScore", "HoldoutError", "Smoothing", "SurveyFit"]


# ---------------------------------------------------------------------------- fit options and result
@dataclass(frozen=True)
class Smoothing:
    """Smoothing weights of the anomaly ``m`` and the heading coefficients ``a``, ``b``.

    Dimensionless and scale-free (see the module notes): each weights the mean
    squared second difference of node values per node, in noise units,
    against the mean loss per reading.

    Parameters
    ----------
    m : float
        Weight on the anomaly, ``>= 0``.
    a : float
        Weight on the cosine heading coefficient, ``>= 0``.
    b : float
        Weight on the sine heading coefficient, ``>= 0``.

    Examples
    --------
    >>> Smoothing(m=1e-3, a=0.1, b=0.1).scaled(10.0)
    Smoothing(m=0.01, a=1.0, b=1.0)
    """

    m: float = 1e-4
    a: float = 0.3
    b: float = 0.3

    def __post_init__(self) -> None:
        for name in ("m", "a", "b"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InvalidInputError(f"smoothing weight {name} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))

    def scaled(self, factor: float) -> Smoothing:
        """All three weights times ``factor``.

        Parameters
        ----------
        factor : float
            Multiplier, ``>= 0``.

        Returns
        -------
        Smoothing
            The scaled weights.
        """
        return Smoothing(self.m * factor, self.a * factor, self.b * factor)

    def as_tuple(self) -> tuple[float, float, float]:
        """Return the weights as a tuple.

        Returns
        -------
        tuple of float
            ``(m, a, b)``.
        """
        return (self.m, self.a, self.b)


@dataclass(frozen=True)
class CVScore:
    """Cross-validation score of one set of smoothing weights.

    Parameters
    ----------
    smoothing : Smoothing
        The weights tried.
    score : float
        Mean held-out loss per reading, in noise units (Huber or squared, as
        the fit); lower is better.
    spread : float
        Standard error of ``score`` over the folds.
    """

    smoothing: Smoothing
    score: float
    spread: float


@dataclass(frozen=True)
class HoldoutError:
    """Expected error of the map on readings of a new path: cross-validation over held-out path segments or blocks.

    Parameters
    ----------
    rms : float
        RMS of the held-out residuals (reading minus the prediction of a fit
        that did not see it), nT; includes the sensor noise and outliers.
    robust_rms : float
        ``1.4826 MAD`` of the held-out residuals, nT (insensitive to outliers).
    score : float
        Mean held-out loss per reading, noise units (what the weights were chosen by).
    folds : int
        Number of folds.
    kind : str
        What was held out (``"path segments of L m"`` or ``"spatial blocks of L m"``).
    n_readings : int
        Readings scored (the cross-validation window on large surveys).
    """

    rms: float
    robust_rms: float
    score: float
    folds: int
    kind: str
    n_readings: int


@dataclass(frozen=True, eq=False)
class SurveyFit:
    """Result of :func:`build_map`.

    Parameters
    ----------
    map : MagneticMap
        The fitted map (anomaly ``m`` and, if fitted, heading model ``a``,
        ``b``); nodes without data within ``mask_radius`` are masked
        (outside). Provenance is in ``map.attrs``.
    residuals : ndarray, shape (N,)
        Reading minus the fit's model of it (node values interpolated as
        ``interpolation`` says, heading effect included), nT. At nodes this
        equals reading minus ``map.value``; between nodes the map's spline
        differs from the fit's interpolation by a small higher-order term.
    outliers : ndarray of bool, shape (N,)
        Readings in Huber's linear zone and beyond ``outlier_threshold``.
    noise_sigma : float
        Robust noise scale of the residuals, ``1.4826 MAD / sqrt(1 - p/N)``, nT.
    residual_rms : float
        RMS of all residuals, nT.
    inlier_rms : float
        RMS of the residuals of readings not flagged as outliers, nT.
    huber : float or None
        Huber threshold used, nT; ``None`` for a least-squares fit.
    outlier_threshold : float
        Residual magnitude above which a reading is flagged, nT.
    smoothing : Smoothing
        Weights used.
    cv_scores : tuple of CVScore or None
        Cross-validation scores when ``smoothing="cv"``.
    stderr : ndarray, shape (ny, nx), or None
        Per-node standard error of ``m`` from noise propagation, nT
        (excludes smoothing bias: ``map.std`` adds it, see ``error_model``);
        ``None`` when not computed.
    heading_stderr : ndarray, shape (2, ny, nx), or None
        Standard errors of ``a`` and ``b``, nT.
    effective_parameters : float
        Trace of the fit's hat matrix (degrees of freedom used).
    cell : float
        Grid cell size, metres.
    mask_radius : float
        Masking radius, metres.
    n_readings : int
        Readings used (inside the extent).
    n_dropped : int
        Readings outside a given extent, not used.
    solver : str
        cvxpy solver name.
    status : str
        Solver status of the final fit.
    solve_count : int
        Number of cvxpy solves (final fit, refit and cross-validation).
    timings : tuple of (str, float)
        Wall time of each stage, seconds.
    holdout : HoldoutError or None
        Expected error on held-out paths with the weights used (``None`` when
        ``holdout=False`` and no cross-validation ran).
    error_model : MapErrorModel or None
        Smoothing-bias standard error versus the distance to the nearest
        reading, measured by the cross-validation
        (:mod:`magopt.maps.survey.error`); with ``std_bias=True`` the map's
        standard errors are ``sqrt(stderr^2 + b(d)^2)`` (``map.std``).
        ``None`` without cross-validation or standard errors.
    """

    map: MagneticMap
    residuals: NDArray[np.float64]
    outliers: NDArray[np.bool_]
    noise_sigma: float
    residual_rms: float
    inlier_rms: float
    huber: float | None
    outlier_threshold: float
    smoothing: Smoothing
    cv_scores: tuple[CVScore, ...] | None
    stderr: NDArray[np.float64] | None
    heading_stderr: NDArray[np.float64] | None
    effective_parameters: float
    cell: float
    mask_radius: float
    n_readings: int
    n_dropped: int
    solver: str
    status: str
    solve_count: int
    timings: tuple[tuple[str, float], ...] = field(default=())
    holdout: HoldoutError | None = None
    error_model: MapErrorModel | None = None

    @property
    def n_outliers(self) -> int:
        """Number of readings flagged as outliers."""
        return int(self.outliers.sum())

    @property
    def build_time(self) -> float:
        """Total wall time of :func:`build_map`, seconds."""
        return float(sum(t for _, t in self.timings))

    def summary(self) -> str:
        """Human-readable fit diagnostics (several lines).

        Returns
        -------
        str
            _Grid, weights, noise, residuals, outliers, mask, solver, timings.
        """
        ny, nx = self.map.shape
        (x0, x1), (y0, y1) = self.map.bounds
        valid = self.map.valid
        u = self.map.units
        lines = [
            f"readings:   {self.n_readings}"
            + (f" ({self.n_dropped} outside the extent dropped)" if self.n_dropped else ""),
            f"grid:       {nx} x {ny} nodes, cell {self.cell:g} m, x=[{x0:g}, {x1:g}] m, y=[{y0:g}, {y1:g}] m",
            f"heading:    {'a, b fitted' if self.map.has_heading_model else 'none (anomaly only)'}",
            f"smoothing:  m={self.smoothing.m:g} a={self.smoothing.a:g} b={self.smoothing.b:g}"
            + (" (cross-validated)" if self.cv_scores else ""),
            "loss:       " + (f"Huber, threshold {self.huber:.4g} {u}" if self.huber is not None else "least squares"),
            f"noise:      robust sigma {self.noise_sigma:.4g} {u} "
            f"(effective parameters {self.effective_parameters:.0f})",
            f"residuals:  RMS {self.residual_rms:.4g} {u} (all), {self.inlier_rms:.4g} {u} (inliers)",
            f"outliers:   {self.n_outliers} ({100.0 * self.n_outliers / max(self.n_readings, 1):.2f} %) "
            f"beyond {self.outlier_threshold:.4g} {u}",
            f"mask:       {int((~valid).sum())} of {valid.size} nodes outside (no reading within "
            f"{self.mask_radius:g} m)",
        ]
        if self.stderr is not None:
            se = self.stderr[valid]
            lines.append(f"std error:  m median {np.median(se):.3g} {u}, max {np.max(se):.3g} {u} (valid nodes)")
        if self.error_model is not None:
            e = self.error_model
            lines.append(
                f"map bias:   {e.bias_std[0]:.3g}-{e.bias_std[-1]:.3g} {u} at {e.distance[0]:.3g}-"
                f"{e.distance[-1]:.3g} m from a reading (cross-validated"
                + ("; in map.std)" if self.map.attrs.get("std_includes") else "; not in map.std)")
            )
        if self.holdout is not None:
            h = self.holdout
            lines.append(
                f"held out:   RMS {h.rms:.4g} {u}, robust {h.robust_rms:.4g} {u} (expected error on a new path: "
                f"{h.folds}-fold cross-validation over {h.kind}, {h.n_readings} readings)"
            )
        lines.append(f"solver:     {self.solver} ({self.status}), {self.solve_count} solve(s)")
        lines.append(
            "time:       " + ", ".join(f"{k} {v:.2f} s" for k, v in self.timings) + f" (total {self.build_time:.2f} s)"
        )
        return "\n".join(lines)
