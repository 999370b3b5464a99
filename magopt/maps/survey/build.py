"""Building a map from a survey: :func:`build_map` (pilot, threshold, cross-validation, fit, mask, result).

Part of :mod:`magopt.maps.survey` (the formulation is in its docstring).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from magopt import _validate
from magopt.errors import InvalidInputError, SurveyError
from magopt.maps.grid import MagneticMap
from magopt.maps.survey.fit import CVScore, Smoothing, SurveyFit
from magopt.maps.survey.operators import Interpolation, _check_heading_spread, _Grid, _Problem, build_problem, make_grid
from magopt.maps.survey.readings import Survey, _readonly
from magopt.maps.survey.solve import (
    _SOLVERS,
    HUBER_K,
    SIGMA_FLOOR,
    _cvx_fit,
    _hat_trace,
    _node_stderr,
    _pilot_sigma,
    _pilot_window,
    _robust_sigma,
)
from magopt.rng import RngLike, as_generator

__all__ = ["DEFAULT_CV_GRID", "OUTLIER_K", "REFIT_TOL", "Loss", "build_map"]

OUTLIER_K = 3.0  # readings beyond this many robust sigmas (and in Huber's linear zone) are flagged
REFIT_TOL = 0.25  # refit once if the noise scale moved by more than this fraction
DEFAULT_CV_GRID = (1e-2, 1e-1, 1.0, 10.0, 100.0)

Loss = Literal["huber", "lsq"]


def _loss(r: NDArray[np.float64], huber: float | None) -> NDArray[np.float64]:
    if huber is None:
        return r * r
    ar = np.abs(r)
    return np.where(ar <= huber, r * r, 2.0 * huber * ar - huber * huber)


def _folds(
    px: NDArray[np.float64], py: NDArray[np.float64], k: int, cell: float, gen: np.random.Generator
) -> NDArray[np.int64]:
    """Fold index per reading; readings at the same position share a fold."""
    key = np.round(np.column_stack([px, py]) / (1e-6 * cell)).astype(np.int64)
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = np.asarray(group).ravel()
    ngroups = int(group.max()) + 1
    if ngroups < k:
        raise SurveyError(f"cross-validation needs at least {k} distinct positions, the survey has {ngroups}")
    fold_of_group = gen.permutation(ngroups) % k
    return fold_of_group[group]


def _cross_validate(
    prob: _Problem,
    v: NDArray[np.float64],
    base: Smoothing,
    grid_factors: Sequence[float],
    folds: NDArray[np.int64],
    k: int,
    huber: float | None,
    solver: str,
) -> tuple[CVScore, ...]:
    scores = []
    for factor in grid_factors:
        sm = base.scaled(factor)
        per_fold = []
        for f in range(k):
            train = folds != f
            a_tr = prob.a[train]
            lmat = prob.penalty_matrix(sm.as_tuple(), int(train.sum()))
            z, _ = _cvx_fit(a_tr, v[train], lmat, huber, solver)
            r = v[~train] - prob.a[~train] @ z
            per_fold.append(float(np.mean(_loss(r, huber))))
        arr = np.asarray(per_fold)
        scores.append(CVScore(sm, float(arr.mean()), float(arr.std(ddof=1) / math.sqrt(k)) if k > 1 else 0.0))
    return tuple(scores)


def _mask(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64], radius: float) -> NDArray[np.bool_]:
    from scipy.spatial import cKDTree

    if math.isinf(radius):
        return np.ones((grid.ny, grid.nx), dtype=bool)
    gx, gy = np.meshgrid(grid.x, grid.y)
    tree = cKDTree(np.unique(np.column_stack([px, py]), axis=0))
    dist, _ = tree.query(np.column_stack([gx.ravel(), gy.ravel()]), k=1)
    return (dist <= radius * (1 + 1e-9)).reshape(grid.ny, grid.nx)


def _default_mask_radius(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64]) -> float:
    """Return ``max(1.5 cell, 3 * median node-to-nearest-reading distance)``.

    It covers the regular gaps between survey lines while masking holes.
    """
    from scipy.spatial import cKDTree

    gx, gy = np.meshgrid(grid.x, grid.y)
    tree = cKDTree(np.unique(np.column_stack([px, py]), axis=0))
    dist, _ = tree.query(np.column_stack([gx.ravel(), gy.ravel()]), k=1)
    return float(max(1.5 * grid.cell, 3.0 * float(np.median(dist))))


# ---------------------------------------------------------------------------- build
def _magopt_version() -> str:
    try:
        from importlib.metadata import version

        return version("magopt")
    except Exception:  # metadata missing in a bare checkout
        return "unknown"


def _as_smoothing(smoothing: float | Smoothing | str | Sequence[float]) -> Smoothing | None:
    if isinstance(smoothing, Smoothing):
        return smoothing
    if isinstance(smoothing, str):
        if smoothing.strip().lower() == "cv":
            return None
        try:
            return _as_smoothing(float(smoothing))
        except ValueError:
            raise InvalidInputError(
                f"smoothing must be a number >= 0, a Smoothing, (m, a, b) or 'cv', got {smoothing!r}"
            ) from None
    if isinstance(smoothing, (int, float)) and not isinstance(smoothing, bool):
        return Smoothing(float(smoothing), float(smoothing), float(smoothing))
    if isinstance(smoothing, Sequence) and len(smoothing) == 3:
        return Smoothing(*(float(s) for s in smoothing))
    raise InvalidInputError(f"smoothing must be a number >= 0, a Smoothing, (m, a, b) or 'cv', got {smoothing!r}")


def build_map(
    survey: Survey,
    cell: float | None = None,
    *,
    extent: tuple[tuple[float, float], tuple[float, float]] | None = None,
    smoothing: float | Smoothing | Sequence[float] | str = Smoothing(),  # noqa: B008
    loss: Loss = "huber",
    huber: float | None = None,
    mask_radius: float | None = None,
    heading_model: bool | None = None,
    interpolation: Interpolation = "cubic",
    solver: str = "OSQP",
    cv_folds: int = 5,
    cv_grid: Sequence[float] = DEFAULT_CV_GRID,
    stderr: bool = True,
    rng: RngLike = 0,
) -> SurveyFit:
    """Fit a :class:`~magopt.maps.grid.MagneticMap` (and heading model) to scattered survey readings.

    See the module documentation for the model, the objective and why its
    weights are scale-free.

    Parameters
    ----------
    survey : Survey
        The readings (at least :data:`MIN_READINGS`, spread in 2-D).
    cell : float, optional
        Grid cell size, metres. Default: the larger of the median distance
        between neighbouring distinct reading positions and the side of the
        survey's bounding-box area per position, to 2 significant digits (the
        node spacing of a survey taken at grid nodes).
    extent : ((xmin, xmax), (ymin, ymax)), optional
        Area to map, metres; readings outside are dropped. Default: the
        readings' bounding box. Nodes start at ``(xmin, ymin)`` and cover the
        extent.
    smoothing : float or Smoothing or (m, a, b) or "cv", optional
        Smoothing weights (dimensionless): a number applies to all three
        fields; ``"cv"`` chooses a multiple of the default weights by k-fold
        cross-validation. Default ``Smoothing()``: ``m=1e-4`` (barely
        smooths the anomaly: surveys at nodes resolve sharp features) and
        ``a=b=0.3`` (the heading coefficients vary slowly, and smoothing them
        gives the redundancy that exposes outliers when a node has only a
        few headings).
    loss : {"huber", "lsq"}, optional
        Data loss: robust Huber (default) or least squares.
    huber : float, optional
        Huber threshold, nT. Default ``1.345`` times the robust noise scale of
        a pilot least-squares fit.
    mask_radius : float, optional
        Nodes farther than this (metres) from every reading are masked:
        outside the returned map. Default ``max(1.5 cell, 3 median
        node-to-reading distance)``; ``math.inf`` disables masking.
    heading_model : bool, optional
        Fit the heading coefficients ``a``, ``b``. Default: when the survey
        has headings. ``True`` without headings is an error.
    interpolation : {"cubic", "bilinear"}, optional
        How node values give the field at a reading: Keys cubic convolution
        (default; 16 nodes per reading, third-order accurate, consistent
        with the cubic spline of the returned map) or bilinear (4 nodes,
        second-order: between nodes it errs by about ``cell^2 / 8`` times the
        field's curvature, which for scattered readings shows as a bias of
        the node values). Readings exactly at nodes see one node either way.
    solver : {"OSQP", "CLARABEL", "SCS"}, optional
        cvxpy solver (all ship with cvxpy). OSQP is the fastest measured on
        this problem; Clarabel (interior point) is more accurate and slower.
    cv_folds : int, optional
        Folds of the cross-validation (readings at one position stay together).
    cv_grid : sequence of float, optional
        Multipliers of the default weights tried by the cross-validation.
    stderr : bool, optional
        Compute per-node standard errors (two sparse solves per probe
        colour; about as costly as the fit on large grids).
    rng : numpy.random.Generator or int or None, optional
        Randomness of the fold assignment and trace probes; the default seed
        makes builds reproducible.

    Returns
    -------
    SurveyFit
        The map, residuals, outliers, noise scale, standard errors and
        diagnostics; provenance is in ``fit.map.attrs``.

    Raises
    ------
    SurveyError
        Too few readings, readings at one point or on one line, a grid with
        fewer than 4 nodes per axis, headings that cannot determine a heading
        model, or bad options.
    SolverError
        The convex solver failed.
    """
    t_start = time.perf_counter()
    timings: list[tuple[str, float]] = []
    if not isinstance(survey, Survey):
        raise SurveyError(f"survey must be a Survey, got {type(survey).__name__}")
    if loss not in ("huber", "lsq"):
        raise InvalidInputError(f"loss must be 'huber' or 'lsq', got {loss!r}")
    if interpolation not in ("cubic", "bilinear"):
        raise InvalidInputError(f"interpolation must be 'cubic' or 'bilinear', got {interpolation!r}")
    solver_name = str(solver).upper()
    if solver_name not in _SOLVERS:
        raise InvalidInputError(f"solver must be one of {_SOLVERS}, got {solver!r}")
    sm_given = _as_smoothing(smoothing)
    if huber is not None:
        if loss == "lsq":
            raise InvalidInputError("huber= is a threshold of the Huber loss; it cannot be combined with loss='lsq'")
        huber = _validate.nonneg("huber", huber, error=SurveyError)
        if huber <= 0:
            raise SurveyError(f"huber must be a threshold > 0 (nT), got {huber!r}")
    if mask_radius is not None:
        mask_radius = _validate.nonneg("mask_radius", mask_radius, allow_inf=True, error=SurveyError)
    if not isinstance(cv_folds, (int, np.integer)) or isinstance(cv_folds, bool) or cv_folds < 2:
        raise InvalidInputError(f"cv_folds must be an integer >= 2, got {cv_folds!r}")
    factors = [float(f) for f in cv_grid]
    if not factors or any(not (math.isfinite(f) and f >= 0) for f in factors):
        raise InvalidInputError(f"cv_grid must be a non-empty sequence of numbers >= 0, got {cv_grid!r}")
    gen = as_generator(rng)

    grid, inside = make_grid(survey, cell, extent)
    s = survey.subset(inside) if not np.all(inside) else survey
    fit_heading = s.has_heading if heading_model is None else bool(heading_model)
    if fit_heading:
        if s.heading is None:
            raise SurveyError("heading_model=True needs readings with headings; this survey has none")
        _check_heading_spread(s.heading)
    n = len(s)
    prob = build_problem(grid, s, interpolation, fit_heading)
    a, fields = prob.a, prob.fields
    offset = float(np.median(s.value))
    v_nt = s.value - offset
    timings.append(("setup", time.perf_counter() - t_start))

    # 1. pilot least squares -> robust noise scale
    t0 = time.perf_counter()
    base = sm_given if sm_given is not None else Smoothing()
    pilot_grid, pilot_keep = _pilot_window(grid, s)
    if pilot_grid is grid:
        sigma = _pilot_sigma(prob, v_nt, base.as_tuple(), loss == "huber", gen)
    else:
        pilot_prob = build_problem(pilot_grid, s.subset(pilot_keep), interpolation, fit_heading)
        sigma = _pilot_sigma(pilot_prob, v_nt[pilot_keep], base.as_tuple(), loss == "huber", gen)
    # floor of the working noise scale: noise-free (synthetic) data would otherwise give 0
    floor = SIGMA_FLOOR * max(float(np.std(v_nt)), 1e-300)
    sigma = max(sigma, floor)
    timings.append(("pilot", time.perf_counter() - t0))

    def threshold(sig: float) -> float | None:
        if loss == "lsq":
            return None
        return huber if huber is not None else HUBER_K * sig

    # 2. cross-validation of the smoothing weights
    solves = 0
    cv_scores: tuple[CVScore, ...] | None = None
    if sm_given is None:
        t0 = time.perf_counter()
        folds = _folds(s.x, s.y, int(cv_folds), grid.cell, gen)
        m_thr = threshold(sigma)
        cv_thr = None if m_thr is None else m_thr / sigma
        cv_scores = _cross_validate(prob, v_nt / sigma, base, factors, folds, int(cv_folds), cv_thr, solver_name)
        solves += len(factors) * int(cv_folds)
        chosen = min(cv_scores, key=lambda c: c.score).smoothing
        timings.append(("cross-validation", time.perf_counter() - t0))
    else:
        chosen = sm_given

    # 3. the cvxpy fit (in units of the noise scale), refit once if the noise scale moved
    t0 = time.perf_counter()
    lmat = prob.penalty_matrix(chosen.as_tuple(), n)
    sigma_fit = sigma
    for attempt in range(2):
        thr = threshold(sigma_fit)
        thr_s = None if thr is None else thr / sigma_fit
        z, status = _cvx_fit(a, v_nt / sigma_fit, lmat, thr_s, solver_name)
        solves += 1
        r = v_nt / sigma_fit - a @ z
        omega = np.ones(n) if thr_s is None else (np.abs(r) <= thr_s).astype(float)
        h_in = (a.T @ sp.diags(omega) @ a).tocsr()
        lu = prob.factor(h_in + lmat.T @ lmat)
        p_eff = _hat_trace(lu, h_in, a.shape[1], gen)
        sigma_est = sigma_fit * _robust_sigma(r, p_eff)  # ~0 for noise-free data
        sigma = max(sigma_est, floor)
        if attempt == 0 and loss == "huber" and huber is None and abs(sigma / sigma_fit - 1.0) > REFIT_TOL:
            sigma_fit = sigma
            continue
        break
    timings.append(("fit", time.perf_counter() - t0))

    # 4. diagnostics
    t0 = time.perf_counter()
    zs = z * sigma_fit
    residuals = r * sigma_fit
    k = grid.k
    m_nodes = zs[:k] + offset
    shape = (grid.ny, grid.nx)
    hc = zs[k : 2 * k].reshape(shape) if fields == 3 else None
    hs = zs[2 * k :].reshape(shape) if fields == 3 else None
    flag_thr = OUTLIER_K * sigma if thr is None else max(thr, OUTLIER_K * sigma)
    outliers = np.abs(residuals) > flag_thr if flag_thr > 0 else np.zeros(n, dtype=bool)
    se_m = se_h = None
    if stderr:
        # variance of the loss gradient per reading (Huber 1981, sec. 7.6): the noise variance for least
        # squares; the mean squared clipped residual, corrected for the fitted degrees of freedom, for Huber
        if thr_s is None:
            psi2 = np.full(n, (sigma / sigma_fit) ** 2)
        else:
            psi2 = np.full(n, float(np.mean(np.clip(r, -thr_s, thr_s) ** 2)) / max(1.0 - p_eff / n, 1.0 / n))
        se = _node_stderr(lu, prob, psi2, grid) * sigma_fit
        se_m = se[:k].reshape(shape)
        if fields == 3:
            se_h = np.stack([se[k : 2 * k].reshape(shape), se[2 * k :].reshape(shape)])
    radius = _default_mask_radius(grid, s.x, s.y) if mask_radius is None else float(mask_radius)
    valid = _mask(grid, s.x, s.y, radius)
    cell_ok = valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:]
    if not np.any(cell_ok):
        raise SurveyError(
            f"with mask_radius={radius:g} m no grid cell has data at all four corners; "
            "increase mask_radius or the cell size"
        )
    inl = ~outliers
    rms_all = float(np.sqrt(np.mean(residuals**2)))
    rms_in = float(np.sqrt(np.mean(residuals[inl] ** 2))) if np.any(inl) else math.nan
    attrs: dict[str, Any] = {
        "title": "magopt map built from survey readings",
        "history": f"magopt.maps.survey.build_map, {datetime.now(timezone.utc).isoformat(timespec='seconds')}",
        "magopt_version": _magopt_version(),
        "survey_source": s.source or "arrays",
        "n_readings": int(n),
        "n_readings_with_heading": int(s.heading_known.sum()),
        "cell_m": float(grid.cell),
        "interpolation": interpolation,
        "heading_model": int(fields == 3),
        "smoothing_m": chosen.m,
        "smoothing_a": chosen.a,
        "smoothing_b": chosen.b,
        "smoothing_chosen_by": "cross-validation" if cv_scores else "user",
        "loss": "huber" if thr is not None else "least_squares",
        "solver": solver_name,
        "solver_status": status,
        "noise_sigma_nT": float(sigma_est),
        "residual_rms_nT": rms_all,
        "inlier_rms_nT": rms_in,
        "n_outliers": int(outliers.sum()),
        "outlier_threshold_nT": float(flag_thr),
        "mask_radius_m": float(radius) if math.isfinite(radius) else "inf",
        "n_masked_nodes": int((~valid).sum()),
    }
    if thr is not None:
        attrs["huber_nT"] = float(thr)
    if cv_scores:
        attrs["cv_folds"] = int(cv_folds)
    fitted = MagneticMap.from_grid(
        grid.x, grid.y, m_nodes.reshape(shape), smoothing=0.0, heading_cos=hc, heading_sin=hs, mask=valid, attrs=attrs
    )
    timings.append(("diagnostics", time.perf_counter() - t0))
    return SurveyFit(
        map=fitted,
        residuals=_readonly(residuals),
        outliers=_readonly(outliers),
        noise_sigma=float(sigma_est),
        residual_rms=rms_all,
        inlier_rms=rms_in,
        huber=None if thr is None else float(thr),
        outlier_threshold=float(flag_thr),
        smoothing=chosen,
        cv_scores=cv_scores,
        stderr=None if se_m is None else _readonly(se_m),
        heading_stderr=None if se_h is None else _readonly(se_h),
        effective_parameters=float(p_eff),
        cell=float(grid.cell),
        mask_radius=float(radius),
        n_readings=int(n),
        n_dropped=int(len(survey) - n),
        solver=solver_name,
        status=status,
        solve_count=solves,
        timings=tuple(timings),
    )
