r"""The final fit of a survey without cvxpy: sparse reweighted normal equations and preconditioned conjugate gradients.

Part of :mod:`magopt.maps.survey`. :func:`huber_fit` minimises

.. math::

    J(z) = \sum_i \rho_k(v_i - a_i^T z) + \|L z\|^2

(Huber loss of threshold ``k``, or the square): convex and piecewise
quadratic. It takes one reweighted least-squares step from robust starting
residuals (weights ``w_i = min(1, k / |r_i|)``, Huber 1981, sec. 7.8: a gross
outlier's pull is capped however large it is), then runs nonlinear conjugate
gradients (Polak-Ribiere+, exact line searches) preconditioned by the
reweighted normal-equation matrix ``S = A^T diag(w) A + L^T L``. As the
active set of the loss settles, ``J`` is one quadratic and the iteration is
linear conjugate gradients on it; the stopping test is the preconditioned
gradient (the size of a further reweighted step) at every node.

The preconditioner is the sparse LU of ``S`` (nested-dissection order) up to
:data:`DIRECT_MAX_UNKNOWNS` unknowns. Above, it would not fit in memory (a
1e6-reading survey: 3e5 unknowns; the factor's fill grows as ``K log K``
and its time as ``K^1.5``), so it is additive Schwarz on overlapping tiles
of the grid: each tile's block of ``S`` factored directly, overlaps of the
coupling reach, each field's block on its own (the heading fields couple
weakly to the anomaly when the headings are spread). The data term couples
only nearby nodes, so the iteration count grows slowly with the grid. The
same tiles, restricted to their cores, give an approximate inverse for the
diagnostics (hat trace and standard errors), which are local sums anyway.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from magopt.errors import SolverError
from magopt.maps.survey.operators import _nested_dissection, _Problem

__all__ = ["DIRECT_MAX_UNKNOWNS", "FIT_MAX_ITER", "FIT_TOL", "TILE_NODES", "huber_fit", "weighted_factor"]

DIRECT_MAX_UNKNOWNS = 60_000  # above: tiled PCG (the direct factor's fill grows as K log K, its time as K^1.5)
TILE_NODES = 24  # tile side of the preconditioner, nodes (plus the coupling reach on each side); not tuned
FIT_TOL = 1e-5  # stop when the reweighted least-squares step is below this at every node (noise units)
FIT_MAX_ITER = 2000  # conjugate-gradient iterations
LINE_SEARCH_ITERS = 30
TILE_COUPLED = False  # one tile for all fields of its nodes: measured 99 vs 92 iterations at 1e5 readings, 2.3x time
LINE_SEARCH_RTOL = 1e-8  # relative slope at the accepted step


class _Gram:
    """Matrix-free ``A^T diag(w) A`` (multiplies vectors and column blocks)."""

    def __init__(self, a: sp.csr_matrix, w: NDArray[np.float64]) -> None:
        self.a, self.at, self.w = a, a.T.tocsr(), w

    def __matmul__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        ax = self.a @ x
        return np.asarray(self.at @ (self.w[:, None] * ax if ax.ndim == 2 else self.w * ax))


def _columns(m: sp.csr_matrix, pos: NDArray[np.int64], n: int, rows: NDArray[np.int64] | None = None) -> sp.csr_matrix:
    """Return the columns of ``m`` with ``pos >= 0``, renumbered to ``pos`` (costs its nonzeros, not its width).

    ``rows`` is the row of each stored entry of ``m``, if already known.
    """
    c = pos[m.indices]
    keep = c >= 0
    if rows is None:
        rows = np.repeat(np.arange(m.shape[0]), np.diff(m.indptr))
    return sp.csr_matrix((m.data[keep], (rows[keep], c[keep])), shape=(m.shape[0], n))


class _Tiles:
    """Overlapping-tile approximate inverse of ``A^T diag(w) A + L^T L`` (additive Schwarz).

    ``solve`` is the restricted form (each tile writes its core only): an
    approximate inverse whose diagonal blocks are exact up to coupling beyond
    the overlap; ``precondition`` adds the full tile solutions (symmetric,
    for conjugate gradients).
    """

    def __init__(self, prob: _Problem, a: sp.csr_matrix, ltl: sp.csr_matrix, w: NDArray[np.float64]) -> None:
        from scipy.sparse.linalg import splu

        nx, ny, k, nf = prob.nx, prob.ny, prob.k, prob.fields
        ov = max(prob.reach, 2)
        t = TILE_NODES
        a, ltl = sp.csr_matrix(a), sp.csr_matrix(ltl)
        # each reading's lowest node (its stencil spans reach nodes up and right of it), bucketed by tile
        lowest = np.minimum.reduceat(a.indices % k, a.indptr[:-1]) if a.nnz else np.zeros(0, dtype=np.int64)
        lj, li = np.divmod(lowest, nx)
        tx = -(-nx // t)
        bucket = (lj // t) * tx + li // t
        order = np.argsort(bucket, kind="stable")
        starts = np.searchsorted(bucket[order], np.arange(tx * (-(-ny // t)) + 1))
        pos = np.full(a.shape[1], -1, dtype=np.int64)
        self._tiles: list[tuple[NDArray[np.int64], NDArray[np.bool_], Any]] = []
        for j0 in range(0, ny, t):
            for i0 in range(0, nx, t):
                ia, ib = max(i0 - ov, 0), min(i0 + t + ov, nx)
                ja, jb = max(j0 - ov, 0), min(j0 + t + ov, ny)
                jj, ii = np.mgrid[ja:jb, ia:ib]
                core = ((ii >= i0) & (ii < i0 + t) & (jj >= j0) & (jj < j0 + t)).ravel()
                nodes = (jj * nx + ii).ravel()
                # readings whose stencil can touch the tile: lowest node within reach below/left of it
                near = [
                    order[starts[bj * tx + bi] : starts[bj * tx + bi + 1]]
                    for bj in range(max(ja - ov, 0) // t, (jb - 1) // t + 1)
                    for bi in range(max(ia - ov, 0) // t, (ib - 1) // t + 1)
                ]
                rows = np.concatenate(near) if near else np.zeros(0, dtype=np.int64)
                rows = rows[(li[rows] >= ia - ov) & (li[rows] < ib) & (lj[rows] >= ja - ov) & (lj[rows] < jb)]
                a_rows, w_rows = a[rows], sp.diags(w[rows])
                entry_rows = np.repeat(np.arange(rows.size), np.diff(a_rows.indptr))
                groups = [list(range(nf))] if TILE_COUPLED else [[f] for f in range(nf)]
                for fields in groups:
                    local = _nested_dissection(ib - ia, jb - ja, ov, len(fields))  # unknown order inside the tile
                    idx = np.concatenate([nodes + f * k for f in fields])[local]
                    pos[idx] = np.arange(idx.size)
                    sub = _columns(a_rows, pos, idx.size, entry_rows)
                    block = (sub.T @ w_rows @ sub + _columns(ltl[idx], pos, idx.size)).tocsc()
                    pos[idx] = -1
                    try:
                        lu = splu(block, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
                    except RuntimeError as exc:
                        raise SolverError(f"a tile of the survey normal equations is singular ({exc})") from exc
                    self._tiles.append((idx, np.tile(core, len(fields))[local], lu))
        self.n = prob.a.shape[1]

    def precondition(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Additive-Schwarz preconditioner ``sum_t R_t^T S_t^-1 R_t x`` (symmetric positive definite)."""
        out = np.zeros(self.n)
        for idx, _, lu in self._tiles:
            out[idx] += lu.solve(np.ascontiguousarray(x[idx]))
        return out

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """Approximate ``S^-1 b`` (restricted additive Schwarz), for a vector or column by column."""
        b = np.asarray(b, dtype=float)
        if b.ndim == 2:
            return np.column_stack([self.solve(b[:, j]) for j in range(b.shape[1])])
        out = np.zeros(self.n)
        for idx, core, lu in self._tiles:
            out[idx[core]] = lu.solve(np.ascontiguousarray(b[idx]))[core]
        return out


def _use_direct(prob: _Problem, direct: bool | None) -> bool:
    return prob.a.shape[1] <= DIRECT_MAX_UNKNOWNS if direct is None else bool(direct)


def weighted_factor(
    prob: _Problem, ltl: sp.csr_matrix, w: NDArray[np.float64], direct: bool | None = None
) -> tuple[Any, Any]:
    """Factor (or approximately invert) ``A^T diag(w) A + L^T L`` and return it with the gram ``A^T diag(w) A``.

    Parameters
    ----------
    prob : _Problem
        The fit's operators (design ``A``, shape (N, F*K)).
    ltl : scipy.sparse.csr_matrix, shape (F*K, F*K)
        The penalty ``L^T L``.
    w : ndarray, shape (N,)
        Reading weights, ``>= 0``.
    direct : bool, optional
        Sparse direct factor (exact) or overlapping tiles (approximate
        inverse); default by size (:data:`DIRECT_MAX_UNKNOWNS`).

    Returns
    -------
    factor : object with ``solve(b)``
        ``S^-1 b`` (exact, or the tiles' restricted approximation).
    gram : sparse matrix or matrix-free operator
        ``A^T diag(w) A`` (supports ``gram @ u``).
    """
    a = prob.a
    if _use_direct(prob, direct):
        gram = (a.T @ sp.diags(w) @ a).tocsr()
        return prob.factor(gram + ltl), gram
    return _Tiles(prob, a, ltl, w), _Gram(a, w)


def _line_search(r: NDArray[np.float64], q: NDArray[np.float64], k: float | None, c1: float, c2: float) -> float:
    """Exact minimiser ``t`` of ``phi(t) = sum rho(r - t q) + c1 t + c2 t^2`` (convex, piecewise quadratic).

    Safeguarded Newton on ``phi'`` (piecewise linear, increasing): bracketed by
    bisection, so it cannot cycle; converges in a few steps as the active set
    of the Huber loss settles.
    """
    q2 = q * q

    def slope_curv(t: float) -> tuple[float, float]:
        rt = q * (-t)
        rt += r
        if k is None:
            return -2.0 * float(np.dot(rt, q)) + c1 + 2.0 * c2 * t, 2.0 * float(q2.sum()) + 2.0 * c2
        inside = np.abs(rt) <= k
        np.clip(rt, -k, k, out=rt)
        f = -2.0 * float(np.dot(rt, q)) + c1 + 2.0 * c2 * t
        return f, 2.0 * float(np.sum(q2, where=inside)) + 2.0 * c2

    lo, hi = 0.0, math.inf
    f0, h = slope_curv(0.0)
    if f0 >= 0.0:
        return 0.0
    t = -f0 / max(h, 1e-300)
    for _ in range(LINE_SEARCH_ITERS):
        f, h = slope_curv(t)
        if abs(f) <= LINE_SEARCH_RTOL * abs(f0):
            break
        if f < 0.0:
            lo = t
        else:
            hi = t
        tn = t - f / max(h, 1e-300)
        if not lo < tn < hi:
            tn = 2.0 * t if math.isinf(hi) else 0.5 * (lo + hi)
        t = tn
    return t


def huber_fit(
    prob: _Problem,
    v: NDArray[np.float64],
    lmat: sp.csr_matrix,
    threshold: float | None,
    r0: NDArray[np.float64],
    *,
    tol: float = FIT_TOL,
    max_iter: int = FIT_MAX_ITER,
    direct: bool | None = None,
) -> tuple[NDArray[np.float64], int, str]:
    """Minimise ``J(z) = sum rho(v - A z) + ||L z||^2`` to convergence, from residuals ``r0`` (no cvxpy).

    One reweighted least-squares step from the starting residuals (weights
    ``min(1, k / |r0|)``: a gross outlier's pull is capped however large it
    is), then preconditioned nonlinear conjugate gradients (Polak-Ribiere+)
    with exact line searches on the convex, piecewise-quadratic ``J``; the
    preconditioner is the reweighted normal-equation matrix
    ``A^T diag(w) A + L^T L`` at the starting weights (its sparse LU, or the
    overlapping tiles above :data:`DIRECT_MAX_UNKNOWNS` unknowns). Stops when
    the preconditioned gradient (the reweighted-least-squares step) is below
    ``tol`` at every node.

    Parameters
    ----------
    prob : _Problem
        The fit's operators (design ``A``, shape (N, F*K)).
    v : ndarray, shape (N,)
        Readings, noise units.
    lmat : scipy.sparse.csr_matrix, shape (R, F*K)
        Penalty rows ``L``.
    threshold : float or None
        Huber threshold, noise units; ``None`` for least squares.
    r0 : ndarray, shape (N,)
        Starting residuals (from a robust reference), noise units.
    tol : float, optional
        Convergence tolerance on the node values, noise units.
    max_iter : int, optional
        Most conjugate-gradient iterations.
    direct : bool, optional
        Preconditioner: sparse LU (exact for least squares) or overlapping
        tiles; default by size (:data:`DIRECT_MAX_UNKNOWNS`).

    Returns
    -------
    z : ndarray, shape (F*K,)
        Node values, noise units.
    iterations : int
        Conjugate-gradient iterations done.
    status : str
        ``"optimal"``, or ``"max_iter"`` when ``tol`` was not reached.

    Raises
    ------
    SolverError
        Singular normal equations.
    """
    a = prob.a
    at = a.T.tocsr()
    ltl = (lmat.T @ lmat).tocsr()
    k = threshold
    w = np.ones(r0.size) if k is None else np.minimum(1.0, k / np.maximum(np.abs(r0), 1e-300))
    precondition: Callable[[NDArray[np.float64]], NDArray[np.float64]]
    if _use_direct(prob, direct):
        precondition = prob.factor((at @ sp.diags(w) @ a).tocsr() + ltl).solve
    else:
        precondition = _Tiles(prob, a, ltl, w).precondition

    def half_gradient(r: NDArray[np.float64], lz: NDArray[np.float64]) -> NDArray[np.float64]:
        psi = r if k is None else np.clip(r, -k, k)
        return np.asarray(lz - at @ psi).ravel()

    z = precondition(np.asarray(at @ (w * v)).ravel())  # the reweighted least-squares step
    r = v - a @ z
    lz = ltl @ z
    g = half_gradient(r, lz)
    s = precondition(g)
    d = -s
    gs = float(g @ s)
    for it in range(1, max_iter + 1):
        if float(np.max(np.abs(s))) <= tol:
            return z, it - 1, "optimal"
        q = a @ d
        ld = ltl @ d
        t = _line_search(r, q, k, 2.0 * float(lz @ d), float(d @ ld))
        z = z + t * d
        r = r - t * q
        lz = lz + t * ld
        g_new = half_gradient(r, lz)
        s_new = precondition(g_new)
        beta = max(0.0, float(g_new @ (s_new - s)) / gs) if gs > 0 else 0.0
        d = -s_new + beta * d
        g, s = g_new, s_new
        gs = float(g @ s)
    return z, max_iter, "optimal" if float(np.max(np.abs(s))) <= tol else "max_iter"
