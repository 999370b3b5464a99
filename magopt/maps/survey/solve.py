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
from magopt.maps.survey.operators import _Factor, _Grid, _Problem
from magopt.maps.survey.readings import Survey

__all__ = [
    "HUBER_K",
    "MAD_TO_SIGMA",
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
_SOLVERS = ("OSQP", "CLARABEL", "SCS")


# ---------------------------------------------------------------------------- solves
def _robust_sigma(r: NDArray[np.float64], p_eff: float) -> float:
    """Robust noise scale ``1.4826 MAD(r) / sqrt(1 - p_eff / N)`` of residuals ``r`` (N,), their units."""
    n = r.size
    mad = float(np.median(np.abs(r - np.median(r))))
    dof = max(1.0 - p_eff / n, 1.0 / n)
    return MAD_TO_SIGMA * mad / math.sqrt(dof)


def _hat_trace(lu: _Factor, gram: sp.spmatrix, nz: int, gen: np.random.Generator) -> float:
    """Hutchinson estimate of ``tr(S^-1 G)`` (Rademacher probes)."""
    u = gen.choice([-1.0, 1.0], size=(nz, TRACE_PROBES))
    y = lu.solve(np.asarray(gram @ u))
    return float(np.mean(np.sum(u * y, axis=0)))


def _pilot_sigma(
    prob: _Problem, v: NDArray[np.float64], weights: Sequence[float], robust: bool, gen: np.random.Generator
) -> float:
    """Robust noise scale from a least-squares fit by a sparse direct solve (nT, like ``v``).

    With ``robust``, one iteratively-reweighted step towards the Huber fit
    follows (weights ``min(1, 1.345 s / |r|)``), so that gross outliers, which
    least squares smears over their neighbours, do not inflate the scale.
    """
    n = v.size
    lmat = prob.penalty_matrix(weights, n)
    ltl = lmat.T @ lmat
    w = np.ones(n)
    sigma = 0.0
    for _ in range(2 if robust else 1):
        gram = (prob.a.T @ sp.diags(w) @ prob.a).tocsr()
        lu = prob.factor(gram + ltl)
        z = lu.solve(np.asarray(prob.a.T @ (w * v)).ravel())
        r = v - prob.a @ z
        sigma = _robust_sigma(r, _hat_trace(lu, gram, prob.a.shape[1], gen))
        if not sigma > 0:
            break
        w = np.minimum(1.0, HUBER_K * sigma / np.maximum(np.abs(r), 1e-300))
    return sigma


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
    import cvxpy as cp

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
    lu: _Factor,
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
