"""Building a map from a survey: :func:`build_map` (paths, pilot, threshold, cross-validation, fit, mask, result).

Part of :mod:`magopt.maps.survey` (the formulation is in its docstring).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from magopt import _validate
from magopt.errors import InvalidInputError, SurveyError
from magopt.maps.grid import MagneticMap
from magopt.maps.survey.error import MapErrorModel, fit_error_model, nearest_distance, nearest_other_fold
from magopt.maps.survey.fit import CVScore, HoldoutError, Smoothing, SurveyFit
from magopt.maps.survey.huber import huber_fit, weighted_factor
from magopt.maps.survey.operators import (
    Interpolation,
    _check_heading_spread,
    _Grid,
    _Problem,
    build_problem,
    extent_inside,
    make_grid,
)
from magopt.maps.survey.paths import PathInfo, filled_lattice, path_info
from magopt.maps.survey.paths import cv_folds as assign_folds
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
    irls,
    local_reference,
)
from magopt.rng import RngLike, as_generator

__all__ = ["CLIP_K", "CV_ITERS", "DEFAULT_CV_GRID", "MAX_ABS_VALUE", "OUTLIER_K", "REFIT_TOL", "Loss", "build_map"]

OUTLIER_K = 3.0  # readings beyond this many robust sigmas (and in Huber's linear zone) are flagged
REFIT_TOL = 0.25  # refit once if the noise scale moved by more than this fraction
DEFAULT_CV_GRID = (1e-2, 1e-1, 1.0, 10.0, 1e2, 1e3, 1e4)  # times Smoothing(): m from 1e-6 to 1
CV_ITERS = 1  # reweighted solves per cross-validation fit (weights from the pilot: a weighted least-squares surrogate)
CLIP_K = 1000.0  # readings beyond this many (threshold + local spread) of their local reference are pulled in
MAX_ABS_VALUE = 1e150  # nT; beyond this a value's square overflows float64: not a reading

Loss = Literal["huber", "lsq"]


def _loss(r: NDArray[np.float64], huber: float | None) -> NDArray[np.float64]:
    if huber is None:
        return r * r
    ar = np.abs(r)
    return np.where(ar <= huber, r * r, 2.0 * huber * ar - huber * huber)


def _cross_validate(
    prob: _Problem,
    v: NDArray[np.float64],
    r0: NDArray[np.float64],
    candidates: Sequence[Smoothing],
    folds: NDArray[np.int64],
    k: int,
    threshold: float | None,
    sigma: float,
) -> tuple[tuple[CVScore, ...], list[NDArray[np.float64]]]:
    """Held-out scores of each candidate: fit on k-1 folds (Huber IRLS from the pilot's residuals ``r0``), predict one.

    ``v`` and ``threshold`` are in nT; scores are in noise units (``sigma``).
    Returns the scores and, per candidate, the held-out residuals (nT) of every reading.
    """
    scores, residuals = [], []
    for sm in candidates:
        r_out = np.empty(v.size)
        per_fold = []
        for f in range(k):
            train = folds != f
            lmat = prob.penalty_matrix(sm.as_tuple(), int(train.sum()))
            z, _ = irls(prob, prob.a[train], v[train], lmat, threshold, r0[train], CV_ITERS)
            r_out[~train] = v[~train] - prob.a[~train] @ z
            thr_s = None if threshold is None else threshold / sigma
            per_fold.append(float(np.mean(_loss(r_out[~train] / sigma, thr_s))))
        arr = np.asarray(per_fold)
        scores.append(CVScore(sm, float(arr.mean()), float(arr.std(ddof=1) / math.sqrt(k))))
        residuals.append(r_out)
    return tuple(scores), residuals


def _mask(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64], radius: float) -> NDArray[np.bool_]:
    from scipy.spatial import cKDTree

    if math.isinf(radius):
        return np.ones((grid.ny, grid.nx), dtype=bool)
    gx, gy = np.meshgrid(grid.x, grid.y)
    tree = cKDTree(np.unique(np.column_stack([px, py]), axis=0))
    dist, _ = tree.query(np.column_stack([gx.ravel(), gy.ravel()]), k=1)
    return (dist <= radius * (1 + 1e-9)).reshape(grid.ny, grid.nx)


def _default_mask_radius(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64], info: PathInfo) -> float:
    """Return ``max(1.5 cell, 3 * median node-to-nearest-reading distance)``, and on paths at least ``0.75 d_across``.

    It covers the regular gaps between survey lines (and between the paths
    of a robot log) while masking holes.
    """
    from scipy.spatial import cKDTree

    gx, gy = np.meshgrid(grid.x, grid.y)
    tree = cKDTree(np.unique(np.column_stack([px, py]), axis=0))
    dist, _ = tree.query(np.column_stack([gx.ravel(), gy.ravel()]), k=1)
    radius = max(1.5 * grid.cell, 3.0 * float(np.median(dist)))
    return float(max(radius, 0.75 * info.d_across) if info.along_paths else radius)


def _trajectory_cell(info: PathInfo) -> float:
    """Default cell of a survey along paths: half the across-path spacing, at least two along-path steps."""
    return float(f"{max(0.5 * info.d_across, 2.0 * info.d_along):.2g}")


# ---------------------------------------------------------------------------- build
def _magopt_version() -> str:
    try:
        from importlib.metadata import version

        return version("magopt")
    except Exception:  # metadata missing in a bare checkout
        return "unknown"


def _as_smoothing(smoothing: float | Smoothing | str | Sequence[float]) -> Smoothing | str:
    """Return a :class:`Smoothing`, or the word ``"cv"`` or ``"auto"``."""
    if isinstance(smoothing, Smoothing):
        return smoothing
    if isinstance(smoothing, str):
        word = smoothing.strip().lower()
        if word in ("cv", "auto"):
            return word
        try:
            return _as_smoothing(float(smoothing))
        except ValueError:
            raise InvalidInputError(
                f"smoothing must be a number >= 0, a Smoothing, (m, a, b), 'cv' or 'auto', got {smoothing!r}"
            ) from None
    if isinstance(smoothing, (int, float)) and not isinstance(smoothing, bool):
        return Smoothing(float(smoothing), float(smoothing), float(smoothing))
    if isinstance(smoothing, Sequence) and len(smoothing) == 3:
        return Smoothing(*(float(s) for s in smoothing))
    raise InvalidInputError(
        f"smoothing must be a number >= 0, a Smoothing, (m, a, b), 'cv' or 'auto', got {smoothing!r}"
    )


def build_map(
    survey: Survey,
    cell: float | None = None,
    *,
    extent: tuple[tuple[float, float], tuple[float, float]] | None = None,
    smoothing: float | Smoothing | Sequence[float] | str = "auto",
    loss: Loss = "huber",
    huber: float | None = None,
    mask_radius: float | None = None,
    heading_model: bool | None = None,
    interpolation: Interpolation = "cubic",
    solver: str = "SCIPY",
    cv_folds: int = 5,
    cv_grid: Sequence[float] = DEFAULT_CV_GRID,
    holdout: bool = True,
    stderr: bool = True,
    std_bias: bool = False,
    rng: RngLike = 0,
) -> SurveyFit:
    """Fit a :class:`~magopt.maps.grid.MagneticMap` (and heading model) to scattered survey readings.

    See the module documentation for the model, the objective and why its
    weights are scale-free, and :mod:`magopt.maps.survey.paths` for how
    paths are found in a log.

    Parameters
    ----------
    survey : Survey
        The readings (at least :data:`MIN_READINGS`, spread in 2-D).
    cell : float, optional
        Grid cell size, metres. Default, for a survey along paths (a robot
        log: across-path spacing over 3 along-path steps): half the
        across-path spacing, at least two along-path steps; otherwise the
        larger of the median distance between neighbouring distinct reading
        positions and the side of the survey's bounding-box area per
        position (the node spacing of a survey taken at grid nodes); to 2
        significant digits.
    extent : ((xmin, xmax), (ymin, ymax)), optional
        Area to map, metres; readings outside are dropped. Default: the
        readings' bounding box. Nodes start at ``(xmin, ymin)`` and cover the
        extent.
    smoothing : float or Smoothing or (m, a, b) or "cv" or "auto", optional
        Smoothing weights (dimensionless): a number applies to all three
        fields; ``"cv"`` chooses a multiple (``cv_grid``) of ``Smoothing()``
        by cross-validation over held-out path segments or spatial blocks;
        ``"auto"`` (default) is ``"cv"`` for a survey along paths or at
        scattered positions and ``Smoothing()`` for a survey at the nodes of
        a lattice covering an area (most nodes have 3-4 read neighbours; lanes
        of a log that happen to sit on a lattice are cross-validated):
        ``m=1e-4`` barely smooths the anomaly, as readings at nodes resolve
        sharp features; ``a=b=0.3``: the heading coefficients
        vary slowly, and smoothing them exposes outliers when a node has
        only a few headings).
    loss : {"huber", "lsq"}, optional
        Data loss: robust Huber (default) or least squares.
    huber : float, optional
        Huber threshold, nT. Default ``1.345`` times the robust noise scale of
        the robust pilot fit.
    mask_radius : float, optional
        Nodes farther than this (metres) from every reading are masked:
        outside the returned map. Default ``max(1.5 cell, 3 median
        node-to-reading distance)``, and on paths at least 0.75 across-path
        spacings; ``math.inf`` disables masking.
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
    solver : {"SCIPY", "OSQP", "CLARABEL", "SCS"}, optional
        Solver of the final fit. ``"SCIPY"`` (default, no cvxpy needed):
        :func:`~magopt.maps.survey.huber.huber_fit`, preconditioned
        nonlinear conjugate gradients on the sparse reweighted normal
        equations, about linear in the readings (``benchmarks/survey.py``:
        4-5x faster than OSQP at 1e4-1e5 readings). The others solve the same problem with cvxpy
        (OSQP, Clarabel or SCS; the optional extra ``survey``): slower on
        large surveys (OSQP grows as readings^1.4), kept as a cross-check.
    cv_folds : int, optional
        Folds of the cross-validation (held-out units: path segments or
        spatial blocks of two across-path spacings).
    cv_grid : sequence of float, optional
        Multipliers of ``Smoothing()`` tried by the cross-validation.
    holdout : bool, optional
        Estimate the error of predicting readings on held-out paths with the
        weights used (``fit.holdout``; done anyway by the cross-validation).
    stderr : bool, optional
        Compute per-node standard errors (two sparse solves per probe
        colour; about as costly as the fit on large grids); they are stored
        in the map (``fit.map.std``, ``fit.map.value_std``).
    std_bias : bool, optional
        Add the smoothing bias measured by the cross-validation (versus the
        distance to the nearest reading, ``fit.error_model``) to the map's
        standard errors: ``map.std = sqrt(stderr^2 + b(d)^2)``. Off by
        default: on the cross-validated lane survey of the filter acceptance
        test it made the particle filter with ``map_std=True`` 8x worse
        (RMSE 0.50 vs 0.062 m): the model, measured on held-out path
        blocks (predicted from one side), overstated the error between
        lanes (predicted from both sides) about fivefold. The model is measured either way (with ``stderr``).
    rng : numpy.random.Generator or int or None, optional
        Randomness of the fold assignment and trace probes; the default seed
        makes builds reproducible.

    Returns
    -------
    SurveyFit
        The map, residuals, outliers, noise scale, standard errors, held-out
        error and diagnostics; provenance is in ``fit.map.attrs``.

    Raises
    ------
    SurveyError
        Too few readings, readings at one point or on one line, a value
        beyond :data:`MAX_ABS_VALUE`, a grid with fewer than 4 nodes per
        axis, headings that cannot determine a heading model, or bad options.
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
    big = np.abs(survey.value) > MAX_ABS_VALUE
    if np.any(big):
        k = int(np.flatnonzero(big)[0])
        raise SurveyError(
            f"survey value {float(survey.value[k])!r} nT at reading {k} is beyond +-{MAX_ABS_VALUE:g} nT (its square "
            "overflows float64): not a field reading; remove it"
        )
    gen = as_generator(rng)

    # 0. paths, grid, problem
    inside = extent_inside(survey, extent)
    s = survey.subset(inside) if not np.all(inside) else survey
    info = path_info(s)
    grid, inside = make_grid(s, _trajectory_cell(info) if cell is None and info.along_paths else cell, extent)
    s = s.subset(inside) if not np.all(inside) else s
    fit_heading = s.has_heading if heading_model is None else bool(heading_model)
    if fit_heading:
        if s.heading is None:
            raise SurveyError("heading_model=True needs readings with headings; this survey has none")
        _check_heading_spread(s.heading)
    n = len(s)
    prob = build_problem(grid, s, interpolation, fit_heading)
    a, fields = prob.a, prob.fields
    offset = float(np.median(s.value))
    v_raw = s.value - offset
    timings.append(("setup", time.perf_counter() - t_start))

    # 1. robust pilot -> noise scale (never least squares); gross outliers pulled in (exact for the Huber fit)
    t0 = time.perf_counter()
    mode = sm_given if isinstance(sm_given, str) else "given"
    if mode == "auto":
        # the node default only for a survey at the nodes of a lattice covering an area, not lanes that sit on one
        mode = "given" if info.lattice and filled_lattice(s.positions, info.d_along) else "cv"
    base = sm_given if isinstance(sm_given, Smoothing) else Smoothing()
    ref, spread, scale0 = local_reference(s.x, s.y, v_raw)
    floor = SIGMA_FLOOR * max(float(np.std(np.clip(v_raw, *np.percentile(v_raw, [1, 99])))), 1e-300)
    pilot_grid, pilot_keep = _pilot_window(grid, s)
    pilot_prob = (
        prob if pilot_grid is grid else build_problem(pilot_grid, s.subset(pilot_keep), interpolation, fit_heading)
    )
    robust = loss == "huber"
    sigma, pilot_pred = _pilot_sigma(
        pilot_prob, v_raw[pilot_keep], base.as_tuple(), robust, ref[pilot_keep], scale0, floor, gen
    )

    def threshold(sig: float) -> float | None:
        if loss == "lsq":
            return None
        return huber if huber is not None else HUBER_K * sig

    v_nt = v_raw
    if robust:
        bound = CLIP_K * (float(threshold(sigma)) + spread)  # type: ignore[arg-type]
        v_nt = np.clip(v_raw, ref - bound, ref + bound)
    timings.append(("pilot", time.perf_counter() - t0))

    # 2. cross-validation of the smoothing weights (or of the given ones: the held-out error)
    solves = 0
    cv_scores: tuple[CVScore, ...] | None = None
    held: HoldoutError | None = None
    chosen = base
    folds: NDArray[np.int64] | None = None
    d_held: NDArray[np.float64] | None = None
    r_best = np.zeros(0)
    if mode == "cv" or holdout:
        t0 = time.perf_counter()
        sub = s.subset(pilot_keep) if pilot_grid is not grid else s
        try:
            folds, kind = assign_folds(
                sub, path_info(sub) if sub is not s else info, int(cv_folds), gen, min_block=4.0 * grid.cell
            )
        except SurveyError:
            if mode == "cv":
                raise
            folds = None  # too small to hold anything out: no held-out estimate
    if folds is not None:
        cands = [base.scaled(f) for f in factors] if mode == "cv" else [base]
        scores, res = _cross_validate(
            pilot_prob,
            v_nt[pilot_keep],
            v_nt[pilot_keep] - pilot_pred,
            cands,
            folds,
            int(cv_folds),
            threshold(sigma),
            sigma,
        )
        best = int(np.argmin([c.score for c in scores]))
        chosen = scores[best].smoothing
        if mode == "cv":
            cv_scores = scores
        r_best = res[best]
        d_held = nearest_other_fold(sub.positions, folds)  # what each held-out reading's fit saw
        held = HoldoutError(
            rms=float(np.sqrt(np.mean(r_best**2))),
            robust_rms=_robust_sigma(r_best, 0.0),
            score=scores[best].score,
            folds=int(cv_folds),
            kind=kind,
            n_readings=int(r_best.size),
        )
        timings.append(("cross-validation", time.perf_counter() - t0))

    # 3. the final fit on all readings (in units of the noise scale), refit once if the noise scale moved
    t0 = time.perf_counter()
    lmat = prob.penalty_matrix(chosen.as_tuple(), n)
    ltl = (lmat.T @ lmat).tocsr()
    sigma_fit = sigma
    start = v_nt - (pilot_pred if pilot_grid is grid else ref)  # robust starting residuals, nT
    for attempt in range(2):
        thr = threshold(sigma_fit)
        thr_s = None if thr is None else thr / sigma_fit
        if solver_name == "SCIPY":
            z, iters, status = huber_fit(prob, v_nt / sigma_fit, lmat, thr_s, start / sigma_fit)
            status = f"{status}, {iters} iterations"
        else:
            z, status = _cvx_fit(a, v_nt / sigma_fit, lmat, thr_s, solver_name)
        solves += 1
        r = v_nt / sigma_fit - a @ z
        start = r * sigma_fit
        omega = np.ones(n) if thr_s is None else (np.abs(r) <= thr_s).astype(float)
        lu, h_in = weighted_factor(prob, ltl, omega)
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
    residuals = v_raw - a @ zs
    k = grid.k
    m_nodes = zs[:k] + offset
    shape = (grid.ny, grid.nx)
    hc = zs[k : 2 * k].reshape(shape) if fields == 3 else None
    hs = zs[2 * k :].reshape(shape) if fields == 3 else None
    flag_thr = OUTLIER_K * sigma if thr is None else max(thr, OUTLIER_K * sigma)
    outliers = np.abs(residuals) > flag_thr if flag_thr > 0 else np.zeros(n, dtype=bool)
    se_m = se_h = map_se = None
    error_model: MapErrorModel | None = None
    if stderr:
        # variance of the loss gradient per reading (Huber 1981, sec. 7.6): the noise variance for least
        # squares; the mean squared clipped residual, corrected for the fitted degrees of freedom, for Huber
        if thr_s is None:
            psi2 = np.full(n, (sigma / sigma_fit) ** 2)
        else:
            psi2 = np.full(n, float(np.mean(np.clip(r, -thr_s, thr_s) ** 2)) / max(1.0 - p_eff / n, 1.0 / n))
        se = _node_stderr(lu, prob, psi2, grid) * sigma_fit
        se_m = se[:k].reshape(shape)
        if d_held is not None:  # add the smoothing bias measured by the cross-validation
            error_model = fit_error_model(d_held, r_best, float(sigma_est))
        if error_model is not None and std_bias:
            gxy = np.column_stack([c.ravel() for c in np.meshgrid(grid.x, grid.y)])
            b = error_model(nearest_distance(gxy, np.unique(s.positions, axis=0))).reshape(shape)
            map_se = np.sqrt(se_m**2 + b**2)
        if fields == 3:
            se_h = np.stack([se[k : 2 * k].reshape(shape), se[2 * k :].reshape(shape)])
    radius = _default_mask_radius(grid, s.x, s.y, info) if mask_radius is None else float(mask_radius)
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
        "smoothing_chosen_by": "cross-validation"
        if cv_scores
        else ("user" if isinstance(sm_given, Smoothing) else "default (survey at lattice nodes)"),
        "paths": info.source,
        "path_spacing_along_m": float(info.d_along),
        "path_spacing_across_m": float(info.d_across),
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
    if held is not None:
        attrs.update(cv_folds=held.folds, cv_kind=held.kind, cv_rms_nT=held.rms, cv_robust_rms_nT=held.robust_rms)
    if map_se is not None and error_model is not None and std_bias:
        attrs.update(
            std_includes="noise propagation and smoothing bias (cross-validated vs distance to the nearest reading)",
            std_bias_max_nT=float(error_model.bias_std[-1]),
        )
    fitted = MagneticMap.from_grid(
        grid.x,
        grid.y,
        m_nodes.reshape(shape),
        smoothing=0.0,
        heading_cos=hc,
        heading_sin=hs,
        mask=valid,
        attrs=attrs,
        std=se_m if map_se is None else map_se,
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
        holdout=held,
        error_model=error_model,
    )
