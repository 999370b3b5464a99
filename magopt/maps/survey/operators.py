"""Grid and sparse operators of a survey fit: the node grid, interpolation (Keys cubic or bilinear) and differences.

Builds the design matrices of the readings and the second-difference
(thin-plate) penalty of :mod:`magopt.maps.survey`; no solving here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from magopt import _validate
from magopt.errors import SolverError, SurveyError
from magopt.maps.survey.readings import Survey

__all__ = [
    "MAX_NODES",
    "MIN_READINGS",
    "RIDGE",
    "Interpolation",
    "build_problem",
    "extent_inside",
    "make_grid",
]

MIN_READINGS = 10
"""Fewest readings :func:`build_map` accepts."""

MAX_NODES = 4_000_000
"""Largest grid (nodes per field) :func:`build_map` builds."""


RIDGE = 1e-6  # relative ridge on all node values: keeps the problem strictly convex


Interpolation = Literal["cubic", "bilinear"]


# ---------------------------------------------------------------------------- grid and operators
@dataclass(frozen=True, eq=False)
class _Grid:
    """The regular node grid of a fit: node axes ``x`` (nx,), ``y`` (ny,) and the cell size, metres."""

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    cell: float

    @property
    def nx(self) -> int:
        """Nodes along x."""
        return int(self.x.size)

    @property
    def ny(self) -> int:
        """Nodes along y."""
        return int(self.y.size)

    @property
    def k(self) -> int:
        """Nodes per field, ``nx * ny``."""
        return self.nx * self.ny


def _default_cell(px: NDArray[np.float64], py: NDArray[np.float64]) -> float:
    """Choose a cell size from the data.

    The larger of the median nearest-neighbour distance between distinct
    positions and the side of the bounding-box area per distinct position, to
    2 significant digits.
    """
    from scipy.spatial import cKDTree

    pts = np.unique(np.column_stack([px, py]), axis=0)
    d, _ = cKDTree(pts).query(pts, k=2)
    d_nn = float(np.median(d[:, 1]))
    area = float(np.ptp(pts[:, 0]) * np.ptp(pts[:, 1]))
    d_area = math.sqrt(area / pts.shape[0]) if area > 0 else 0.0
    c = max(d_nn, d_area)
    if not c > 0:
        raise SurveyError("cannot choose a cell size: all readings lie at one point")
    return float(f"{c:.2g}")


def _axis(lo: float, hi: float, cell: float, name: str) -> NDArray[np.float64]:
    n = math.ceil((hi - lo) / cell - 1e-9) + 1
    if n < 4:
        raise SurveyError(
            f"the {name} extent [{lo:g}, {hi:g}] m spans {n} node(s) at cell {cell:g} m; a map needs at least "
            f"4 nodes per axis: choose cell <= {(hi - lo) / 3:.3g} m"
        )
    return np.asarray(lo + cell * np.arange(n), dtype=np.float64)


def make_grid(
    survey: Survey,
    cell: float | None,
    extent: tuple[tuple[float, float], tuple[float, float]] | None,
) -> tuple[_Grid, NDArray[np.bool_]]:
    """Choose the node grid of a fit and the readings inside it.

    Parameters
    ----------
    survey : Survey
        The readings.
    cell : float or None
        Node spacing, metres; ``None`` chooses one from the data.
    extent : ((xmin, xmax), (ymin, ymax)) or None
        Grid extent, metres; ``None`` covers the readings.

    Returns
    -------
    grid : _Grid
        The node grid.
    inside : ndarray of bool, shape (N,)
        Readings inside the grid.
    """
    (x0, x1), (y0, y1) = survey.bounds if extent is None else _extent_box(extent)
    inside = extent_inside(survey, extent)
    px, py = survey.x[inside], survey.y[inside]
    _check_geometry(px, py)
    if cell is None:
        cell = _default_cell(px, py)
    else:
        cell = _validate.nonneg("cell", cell, error=SurveyError)
        if cell <= 0:
            raise SurveyError(f"cell must be a finite number > 0 (m), got {cell!r}")
    gx = _axis(x0, x1, cell, "x")
    gy = _axis(y0, y1, cell, "y")
    if gx.size * gy.size > MAX_NODES:
        raise SurveyError(
            f"a {gx.size} x {gy.size} grid at cell {cell:g} m exceeds {MAX_NODES} nodes; choose a larger cell"
        )
    return _Grid(gx, gy, float(cell)), inside


def _extent_box(extent: Any) -> tuple[tuple[float, float], tuple[float, float]]:
    try:
        (x0, x1), (y0, y1) = (
            (float(extent[0][0]), float(extent[0][1])),
            (float(extent[1][0]), float(extent[1][1])),
        )
    except (TypeError, ValueError, IndexError):
        raise SurveyError(f"extent must be ((xmin, xmax), (ymin, ymax)) in metres, got {extent!r}") from None
    if not all(map(math.isfinite, (x0, x1, y0, y1))) or x1 <= x0 or y1 <= y0:
        raise SurveyError(f"extent must be finite with xmin < xmax and ymin < ymax, got {extent!r}")
    return (x0, x1), (y0, y1)


def extent_inside(survey: Survey, extent: tuple[tuple[float, float], tuple[float, float]] | None) -> NDArray[np.bool_]:
    """Select the readings inside an extent ``((xmin, xmax), (ymin, ymax))`` (all for ``None``).

    Parameters
    ----------
    survey : Survey
        The readings.
    extent : ((xmin, xmax), (ymin, ymax)) or None
        Area, metres.

    Returns
    -------
    ndarray of bool, shape (N,)
        Readings inside (edges included).

    Raises
    ------
    SurveyError
        A malformed extent, or fewer than :data:`MIN_READINGS` readings inside.
    """
    if extent is None:
        return np.ones(len(survey), dtype=bool)
    (x0, x1), (y0, y1) = _extent_box(extent)
    inside = (survey.x >= x0) & (survey.x <= x1) & (survey.y >= y0) & (survey.y <= y1)
    if int(inside.sum()) < MIN_READINGS:
        raise SurveyError(
            f"only {int(inside.sum())} of {len(survey)} readings lie inside the extent {extent!r}; "
            f"at least {MIN_READINGS} are needed"
        )
    return inside


def _check_geometry(px: NDArray[np.float64], py: NDArray[np.float64]) -> None:
    n = px.size
    if n < MIN_READINGS:
        raise SurveyError(f"the survey has {n} reading(s); at least {MIN_READINGS} are needed to build a map")
    pts = np.column_stack([px, py])
    c = pts - pts.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[0] == 0:
        raise SurveyError(f"all {n} readings lie at one point {pts[0].tolist()}; a map needs readings spread in 2-D")
    if sv[1] <= 1e-9 * sv[0]:
        raise SurveyError(f"all {n} readings lie on one line; a map needs readings spread in 2-D")


def _bilinear(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64]) -> sp.csr_matrix:
    """Sparse (N, K) bilinear interpolation weights from node values (row-major ``j * nx + i``) to readings."""
    n = px.size
    u = (px - grid.x[0]) / grid.cell
    v = (py - grid.y[0]) / grid.cell
    ix = np.clip(np.floor(u).astype(np.int64), 0, grid.nx - 2)
    iy = np.clip(np.floor(v).astype(np.int64), 0, grid.ny - 2)
    fx = np.clip(u - ix, 0.0, 1.0)
    fy = np.clip(v - iy, 0.0, 1.0)
    base = iy * grid.nx + ix
    cols = np.stack([base, base + 1, base + grid.nx, base + grid.nx + 1], axis=1).ravel()
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1).ravel()
    rows = np.repeat(np.arange(n), 4)
    return sp.csr_matrix((w, (rows, cols)), shape=(n, grid.k))


def _keys_weights(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Keys (1981) cubic-convolution weights (a = -1/2) of nodes ``i-1, i, i+1, i+2`` at fraction ``t``."""
    t2, t3 = t * t, t * t * t
    return np.stack(
        [-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0, -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2],
        axis=1,
    )


def _axis_cubic(u: NDArray[np.float64], n: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Per-axis node indices and weights, shape (N, 6).

    Keys weights, with the ghost nodes beyond either end replaced by Keys'
    boundary extrapolation ``f[-1] = 3 f[0] - 3 f[1] + f[2]`` (so 6 slots,
    some zero).
    """
    i = np.clip(np.floor(u).astype(np.int64), 0, n - 2)
    t = np.clip(u - i, 0.0, 1.0)
    w4 = _keys_weights(t)
    idx = np.stack([i - 1, i, i + 1, i + 2], axis=1)
    extra_idx = np.zeros((u.size, 2), dtype=np.int64)
    extra_w = np.zeros((u.size, 2))
    lo = idx[:, 0] < 0  # ghost f[-1]: 3 f0 - 3 f1 + f2
    if np.any(lo):
        g = w4[lo, 0].copy()
        w4[lo, 0] = 0.0
        idx[lo, 0] = 0
        w4[lo, 1] += 3.0 * g
        w4[lo, 2] -= 3.0 * g
        extra_idx[lo, 0] = 2
        extra_w[lo, 0] = g
    hi = idx[:, 3] > n - 1  # ghost f[n]: 3 f[n-1] - 3 f[n-2] + f[n-3]
    if np.any(hi):
        g = w4[hi, 3].copy()
        w4[hi, 3] = 0.0
        idx[hi, 3] = n - 1
        w4[hi, 2] += 3.0 * g
        w4[hi, 1] -= 3.0 * g
        extra_idx[hi, 1] = n - 3
        extra_w[hi, 1] = g
    return np.concatenate([idx, extra_idx], axis=1), np.concatenate([w4, extra_w], axis=1)


def _cubic(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64]) -> sp.csr_matrix:
    """Sparse (N, K) cubic-convolution interpolation weights from node values to readings.

    16 nodes per reading inside, a few more next to the edges; exact for
    quadratics, interpolating at the nodes.
    """
    n = px.size
    ix, wx = _axis_cubic((px - grid.x[0]) / grid.cell, grid.nx)
    iy, wy = _axis_cubic((py - grid.y[0]) / grid.cell, grid.ny)
    cols = (iy[:, :, None] * grid.nx + ix[:, None, :]).reshape(n, -1)
    w = (wy[:, :, None] * wx[:, None, :]).reshape(n, -1)
    keep = w != 0.0
    rows = np.broadcast_to(np.arange(n)[:, None], w.shape)
    m = sp.csr_matrix((w[keep], (rows[keep], cols[keep])), shape=(n, grid.k))
    m.sum_duplicates()
    return m


def _second_differences(nx: int, ny: int) -> sp.csr_matrix:
    """Stacked ``[d_xx; d_yy; sqrt(2) d_xy]`` of node values (row-major), shape (R, nx * ny)."""

    def d2(n: int) -> sp.spmatrix:
        return sp.diags([np.ones(n - 2), -2.0 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2], shape=(n - 2, n))

    def d1(n: int) -> sp.spmatrix:
        return sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))

    dxx = sp.kron(sp.identity(ny), d2(nx))
    dyy = sp.kron(d2(ny), sp.identity(nx))
    dxy = math.sqrt(2.0) * sp.kron(d1(ny), d1(nx))
    return sp.vstack([dxx, dyy, dxy]).tocsr()


@dataclass(frozen=True, eq=False)
class _Problem:
    """The linear-algebra pieces of a fit, in noise-scaled units."""

    a: sp.csr_matrix  # (N, F*K) design matrix
    d: sp.csr_matrix  # (R, K) second differences
    nx: int
    ny: int
    fields: int  # 1 (m) or 3 (m, a, b)
    reach: int  # largest index distance between two nodes coupled by the normal equations

    @property
    def k(self) -> int:
        """Nodes per field."""
        return self.nx * self.ny

    def factor(self, s: sp.spmatrix) -> _Factor:
        """Factor a symmetric positive definite (F*K, F*K) matrix in nested-dissection order."""
        return _Factor(s, _nested_dissection(self.nx, self.ny, max(self.reach, 2), self.fields))

    def penalty_matrix(self, weights: Sequence[float], n: int) -> sp.csr_matrix:
        """Rows ``L`` with ``||L z||^2 = n/K sum_f lambda_f ||D z_f||^2 + ridge``; shape (F*(R+K), F*K)."""
        scale = n / self.k
        blocks = []
        ident = sp.identity(self.k, format="csr")
        for f in range(self.fields):
            blocks.append(sp.vstack([math.sqrt(scale * weights[f]) * self.d, math.sqrt(scale * RIDGE) * ident]))
        return sp.block_diag(blocks, format="csr")


def build_problem(grid: _Grid, s: Survey, interpolation: str, fit_heading: bool) -> _Problem:
    """Assemble the design matrix of the readings and the second differences of the node values.

    Parameters
    ----------
    grid : _Grid
        The node grid.
    s : Survey
        Readings inside the grid.
    interpolation : {"cubic", "bilinear"}
        Node-to-reading interpolation.
    fit_heading : bool
        Fit the heading model ``a``, ``b`` too (three fields instead of one).

    Returns
    -------
    _Problem
        The linear-algebra pieces (design ``(N, F*K)``, differences ``(R, K)``).
    """
    if interpolation == "cubic":
        w, reach = _cubic(grid, s.x, s.y), 3
    else:
        w, reach = _bilinear(grid, s.x, s.y), 1
    a, fields = _design(w, s.heading, fit_heading)
    return _Problem(a, _second_differences(grid.nx, grid.ny), grid.nx, grid.ny, fields, reach)


def _design(w: sp.csr_matrix, heading: NDArray[np.float64] | None, fit_heading: bool) -> tuple[sp.csr_matrix, int]:
    if not fit_heading or heading is None:
        return w, 1
    known = np.isfinite(heading)
    c = np.where(known, np.cos(np.where(known, heading, 0.0)), 0.0)
    s = np.where(known, np.sin(np.where(known, heading, 0.0)), 0.0)
    return sp.hstack([w, sp.diags(c) @ w, sp.diags(s) @ w], format="csr"), 3


def _check_heading_spread(heading: NDArray[np.float64]) -> None:
    """Raise :class:`~magopt.errors.SurveyError` unless the headings (rad, NaN unknown) determine ``a``, ``b``."""
    h = heading[np.isfinite(heading)]
    basis = np.column_stack([np.ones(h.size), np.cos(h), np.sin(h)])
    gram = basis.T @ basis / max(h.size, 1)
    lo = float(np.linalg.eigvalsh(gram)[0])
    if lo < 1e-2:
        distinct = np.unique(np.round(np.rad2deg(np.mod(h, 2 * np.pi)), 3))
        shown = ", ".join(f"{d:g}" for d in distinct[:6]) + (", ..." if distinct.size > 6 else "")
        raise SurveyError(
            f"the survey headings ({shown} deg) do not determine a heading model a cos(theta) + b sin(theta): "
            "read at least 3 well-spread headings, or pass heading_model=False to fit the anomaly only"
        )


def _nested_dissection(nx: int, ny: int, width: int, fields: int) -> NDArray[np.int64]:
    """Nested-dissection order of the unknowns of a regular grid (fields of a node kept together).

    The grid is split recursively across its longer side by a separator
    ``width`` nodes wide (at least the coupling reach of the matrix, so the two
    halves do not interact), halves first and separator last: the fill of a
    sparse Cholesky factor of a 2-D grid then grows as ``K log K``
    (George, SIAM J. Numer. Anal. 10, 1973), which SuperLU's minimum-degree
    orderings did not reach here (measured 1.5-2x more time).
    """
    order: list[NDArray[np.int64]] = []
    stack = [(0, nx, 0, ny, False)]
    while stack:
        i0, i1, j0, j1, emit = stack.pop()
        w, h = i1 - i0, j1 - j0
        if emit or w * h <= 16 or (w <= 2 * width + 1 and h <= 2 * width + 1):
            jj, ii = np.mgrid[j0:j1, i0:i1]
            order.append((jj * nx + ii).ravel())
            continue
        # pushed in reverse: first half, second half, then the separator
        if w >= h:
            m = i0 + (w - width) // 2
            stack += [(m, m + width, j0, j1, True), (m + width, i1, j0, j1, False), (i0, m, j0, j1, False)]
        else:
            m = j0 + (h - width) // 2
            stack += [(i0, i1, m, m + width, True), (i0, i1, m + width, j1, False), (i0, i1, j0, m, False)]
    nodes = np.concatenate(order)
    k = nx * ny
    return (nodes[:, None] + k * np.arange(fields)[None, :]).ravel()


class _Factor:
    """Sparse LU (no pivoting: the matrix is symmetric positive definite) in a given order."""

    def __init__(self, s: sp.spmatrix, perm: NDArray[np.int64]) -> None:
        from scipy.sparse.linalg import splu

        csr = sp.csr_matrix(s)
        self._perm = perm
        try:
            self._lu = splu(
                sp.csc_matrix(csr[perm][:, perm]),
                permc_spec="NATURAL",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError as exc:  # singular: the ridge prevents it, but say so if it happens
            raise SolverError(f"the survey normal equations are singular ({exc})") from exc

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """``S^-1 b`` for a vector, or column by column for a matrix (SuperLU's multi-column solve is slower)."""
        b = np.asarray(b, dtype=float)
        out = np.empty_like(b)
        if b.ndim == 1:
            out[self._perm] = self._lu.solve(np.ascontiguousarray(b[self._perm]))
            return out
        for j in range(b.shape[1]):
            out[self._perm, j] = self._lu.solve(np.ascontiguousarray(b[self._perm, j]))
        return out
