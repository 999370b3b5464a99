"""Solves of a survey fit: robust noise scale, sparse direct pilot fits, the cvxpy problem and standard errors.

Part of :mod:`magopt.maps.survey` (the steps are listed in its docstring).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from magopt.errors import SolverError
from magopt.maps.survey.operators import _Grid, _Problem
from magopt.maps.survey.readings import Survey

__all__ = [
    "HUBER_K",
    "LOCAL_K",
    "MAD_TO_SIGMA",
    "PILOT_ITERS",
    "PILOT_READINGS",
    "PROBE_STRIDE",
    "SIGMA_FLOOR",
    "TRACE_PROBES",
]

HUBER_K = 1.345  # Huber threshold in robust sigmas (95 % efficiency at the Gaussian)
MAD_TO_SIGMA = 1.482602218505602  # 1 / Phi^-1(3/4)
PROBE_STRIDE = 5  # node colouring stride of the standard-error probes
TRACE_PROBES = 16
SIGMA_FLOOR = 1e-4  # working noise scale >= this fraction of the readings' spread
PILOT_READINGS = 20_000  # the pilot noise-scale fit runs on a window of about this many readings
PILOT_ITERS = 8  # reweighting steps of the robust pilot
LOCAL_K = 8  # neighbours of a reading's local reference
_SOLVERS = ("SCIPY", "OSQP", "CLARABEL", "SCS")


# ---------------------------------------------------------------------------- solves
def _robust_sigma(r: NDArray[np.float64], p_eff: float) -> float:
    """Robust noise scale ``1.4826 MAD(r) / sqrt(1 - p_eff / N)`` of residuals ``r`` (N,), their units."""
    n = r.size
    mad = float(np.median(np.abs(r - np.median(r))))
    dof = max(1.0 - p_eff / n, 1.0 / n)
    return MAD_TO_SIGMA * mad / math.sqrt(dof)


def _hat_trace(lu: Any, gram: Any, nz: int, gen: np.random.Generator) -> float:
    """Hutchinson estimate of ``tr(S^-1 G)`` (Rademacher probes; ``lu.solve`` and ``gram @`` take column blocks)."""
    u = gen.choice([-1.0, 1.0], size=(nz, TRACE_PROBES))
    y = lu.solve(np.asarray(gram @ u))
    return float(np.mean(np.sum(u * y, axis=0)))


def local_reference(
    px: NDArray[np.float64], py: NDArray[np.float64], v: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Robust local reference and spread of every reading and a robust starting noise scale, from neighbours only.

    The reference of reading ``i`` is the median of the values of its
    :data:`LOCAL_K` nearest other readings; the scale is ``1.4826 MAD / sqrt(2)``
    of the differences between each reading and its nearest neighbour. Both
    are medians, so any number of gross outliers below half the readings
    leaves them bounded (no least-squares fit is involved).

    Parameters
    ----------
    px, py : ndarray, shape (N,)
        Positions, metres.
    v : ndarray, shape (N,)
        Values, nT.

    Returns
    -------
    ref : ndarray, shape (N,)
        Local reference values, nT.
    spread : ndarray, shape (N,)
        Median absolute difference of the neighbours from ``ref``, nT (the
        local variation of the field and noise).
    scale : float
        Starting noise scale, nT (an upper estimate: field changes between
        neighbours add to it).
    """
    from scipy.spatial import cKDTree

    n = v.size
    k = min(LOCAL_K + 1, n)
    _, idx = cKDTree(np.column_stack([px, py])).query(np.column_stack([px, py]), k=k)
    nb = v[idx[:, 1:]]
    ref = np.median(nb, axis=1)
    spread = np.median(np.abs(nb - ref[:, None]), axis=1)
    d = v - v[idx[:, 1]]
    scale = MAD_TO_SIGMA * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0)
    return np.asarray(ref, dtype=float), np.asarray(spread, dtype=float), scale


def irls(
    prob: _Problem,
    a: sp.csr_matrix,
    v: NDArray[np.float64],
    lmat: sp.csr_matrix,
    threshold: float | None,
    r0: NDArray[np.float64],
    iters: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Huber fit by iteratively reweighted least squares (sparse direct solves), from starting residuals ``r0``.

    Minimises ``sum rho(A z - v) + ||L z||^2`` with the Huber loss of
    threshold ``threshold`` (in the units of ``v``; ``None`` for least
    squares, one solve). Each step solves the weighted normal equations with
    weights ``min(1, threshold / |r|)``; the Huber objective is convex, so the
    steps decrease it towards its minimum (Huber 1981, sec. 7.8). A gross
    outlier enters with weight ``threshold / |r|``, so its pull is capped at
    the threshold however large it is.

    Returns
    -------
    z : ndarray, shape (F*K,)
        Node values.
    w : ndarray, shape (N,)
        The final weights.
    """
    ltl = (lmat.T @ lmat).tocsr()
    r = r0
    z = np.zeros(a.shape[1])
    w = np.ones(v.size)
    for _ in range(1 if threshold is None else iters):
        if threshold is not None:
            w = np.minimum(1.0, threshold / np.maximum(np.abs(r), 1e-300))
        gram = (a.T @ sp.diags(w) @ a).tocsr()
        z = prob.factor(gram + ltl).solve(np.asarray(a.T @ (w * v)).ravel())
        r = v - a @ z
    return z, w


def _pilot_sigma(
    prob: _Problem,
    v: NDArray[np.float64],
    weights: Sequence[float],
    robust: bool,
    ref: NDArray[np.float64],
    scale0: float,
    floor: float,
    gen: np.random.Generator,
) -> tuple[float, NDArray[np.float64]]:
    """Robust noise scale from a robust pilot fit (nT, like ``v``), never from least squares.

    The pilot is the Huber fit by :func:`irls` started from the residuals
    against the local reference (:func:`local_reference`), its threshold
    ``1.345 s`` re-estimated from the MAD of the residuals at every step;
    the scale is ``1.4826 MAD / sqrt(1 - p/N)`` of its final residuals. With
    ``robust=False`` (a least-squares fit was asked for) one least-squares
    solve gives the residuals instead.

    Returns
    -------
    sigma : float
        The noise scale, nT.
    pred : ndarray, shape (N,)
        The pilot's model of the readings, nT.
    """
    n = v.size
    lmat = prob.penalty_matrix(weights, n)
    sigma = max(scale0, floor)
    r = v - ref
    z = np.zeros(prob.a.shape[1])
    w = np.ones(n)
    for _ in range(PILOT_ITERS if robust else 1):
        z, w = irls(prob, prob.a, v, lmat, HUBER_K * sigma if robust else None, r, 1)
        r = v - prob.a @ z
        sigma = max(_robust_sigma(r, 0.0), floor)
    gram = (prob.a.T @ sp.diags(w) @ prob.a).tocsr()
    lu = prob.factor(gram + lmat.T @ lmat)
    sigma = max(_robust_sigma(r, _hat_trace(lu, gram, prob.a.shape[1], gen)), floor)
    return sigma, np.asarray(prob.a @ z, dtype=float)


def _pilot_window(grid: _Grid, s: Survey) -> tuple[_Grid, NDArray[np.bool_]]:
    """Choose a sub-grid around the survey's median position holding about :data:`PILOT_READINGS` readings.

    The pilot only estimates the noise scale, so on large surveys it runs on
    a window; this keeps its cost bounded (the final fit, on all readings,
    re-estimates the scale and refits if it moved).
    """
    n = len(s)
    if n <= PILOT_READINGS:
        return grid, np.ones(n, dtype=bool)
    ci = int(np.clip(np.searchsorted(grid.x, np.median(s.x)), 0, grid.nx - 1))
    cj = int(np.clip(np.searchsorted(grid.y, np.median(s.y)), 0, grid.ny - 1))
    half = 2
    while True:
        i0, i1 = max(ci - half, 0), min(ci + half + 1, grid.nx)
        j0, j1 = max(cj - half, 0), min(cj + half + 1, grid.ny)
        x0, x1, y0, y1 = grid.x[i0], grid.x[i1 - 1], grid.y[j0], grid.y[j1 - 1]
        keep = (s.x >= x0) & (s.x <= x1) & (s.y >= y0) & (s.y <= y1)
        whole = i0 == 0 and j0 == 0 and i1 == grid.nx and j1 == grid.ny
        if whole:
            return grid, np.ones(n, dtype=bool)
        if int(keep.sum()) >= PILOT_READINGS and i1 - i0 >= 4 and j1 - j0 >= 4:
            return _Grid(grid.x[i0:i1], grid.y[j0:j1], grid.cell), keep
        half = int(half * 1.25) + 1


def _solver_options(solver: str) -> dict[str, Any]:
    if solver == "OSQP":
        from importlib.metadata import PackageNotFoundError, version

        try:
            major = int(version("osqp").split(".")[0])
        except (PackageNotFoundError, ValueError):
            major = 1
        polish = "polishing" if major >= 1 else "polish"  # renamed in OSQP 1.0
        return {"eps_abs": 1e-5, "eps_rel": 1e-5, polish: False, "max_iter": 50_000}
    if solver == "SCS":
        return {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iters": 50_000}
    return {}


def _cvx_fit(
    a: sp.csr_matrix,
    v: NDArray[np.float64],
    lmat: sp.csr_matrix,
    huber: float | None,
    solver: str,
) -> tuple[NDArray[np.float64], str]:
    """Solve ``min sum rho(A z - v) + ||L z||^2`` with cvxpy (noise-scaled units)."""
    try:  # 14A: cvxpy is the optional extra `survey`
        import cvxpy as cp
    except ImportError as exc:
        raise ImportError(
            f"solver={solver!r} needs cvxpy: pip install 'magopt[survey]' (the default solver 'SCIPY' does not)"
        ) from exc

    z = cp.Variable(a.shape[1])
    r = a @ z - v
    data = cp.sum(cp.huber(r, huber)) if huber is not None else cp.sum_squares(r)  # type: ignore[arg-type]
    problem = cp.Problem(cp.Minimize(data + cp.sum_squares(lmat @ z)))
    try:
        problem.solve(solver=solver, **_solver_options(solver))
    except cp.error.SolverError as exc:
        raise SolverError(f"cvxpy solver {solver} failed on the survey fit: {exc}") from exc
    if problem.status not in ("optimal", "optimal_inaccurate") or z.value is None:
        raise SolverError(f"cvxpy solver {solver} returned status {problem.status!r} for the survey fit")
    return np.asarray(z.value, dtype=float), str(problem.status)


def _node_stderr(
    lu: Any,
    prob: _Problem,
    psi2: NDArray[np.float64],
    grid: _Grid,
) -> NDArray[np.float64]:
    """Estimate standard errors: sqrt of the diagonal of the sandwich covariance ``S^-1 G S^-1``.

    ``lu`` factors ``S = A^T diag(omega) A + L^T L`` (the objective's
    curvature at the solution) and ``G = A^T diag(psi2) A`` is the variance of
    its gradient. The diagonal is estimated by coloured probing: nodes are
    coloured by ``(i mod d, j mod d, field)`` and one probe sums the unit
    vectors of a colour, so each node's estimate is contaminated only by its
    covariances with nodes at least ``d`` cells away (exact when the fit is
    local, as with readings at nodes and light smoothing).
    """
    a = prob.a
    g = (a.T @ sp.diags(psi2) @ a).tocsr()
    d = PROBE_STRIDE
    jj, ii = np.divmod(np.arange(grid.k), grid.nx)
    ncol = d * d
    colour = np.concatenate([(jj % d) * d + (ii % d) + f * ncol for f in range(prob.fields)])
    nz = a.shape[1]
    diag = np.empty(nz)
    batch = 25
    for start in range(0, prob.fields * ncol, batch):
        stop = min(start + batch, prob.fields * ncol)
        rows = np.flatnonzero((colour >= start) & (colour < stop))
        cols = colour[rows] - start
        e = np.zeros((nz, stop - start))
        e[rows, cols] = 1.0
        zc = lu.solve(np.asarray(g @ lu.solve(e)))
        diag[rows] = zc[rows, cols]
    return np.sqrt(np.maximum(diag, 0.0))
