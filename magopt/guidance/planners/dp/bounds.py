"""Rigorous per-cell bounds of the map derivatives and the metric, for the DP's branch and bound.

The bicubic piece of every spline cell is bounded through its Bernstein
coefficients (the convex-hull property), which gives upper bounds of
``|h_x|, |h_y|, |h_xx|, |h_xy|, |h_yy|`` per cell and from them a lower bound
of each Grammian metric (:func:`cell_metric_lower_bounds`) and an upper bound
of one reading's information (:func:`cell_gradient_bounds`). They bound the
information term of a stage before its "still travelling" weight ``a`` (the
mission ends at the goal); the searches fold ``a`` in
(:mod:`~magopt.guidance.planners.dp.fast`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from magopt.guidance import metrics

if TYPE_CHECKING:
    from magopt.guidance.problem import GuidanceProblem

__all__ = ["cell_gradient_bounds", "cell_metric_lower_bounds"]


_BINOM = np.array([[math.comb(i, k) for k in range(4)] for i in range(4)], dtype=float)
# power basis (degree 3, t in [0, 1]) -> Bernstein basis: b_i = sum_{k<=i} C(i,k)/C(3,k) a_k
_P2B = np.array([[_BINOM[i, k] / math.comb(3, k) if k <= i else 0.0 for k in range(4)] for i in range(4)])


def _abs_max(coef: NDArray[np.float64]) -> NDArray[np.float64]:
    """Upper bound of |p(u, v)| on [0, 1]^2 per cell from power coefficients ``(..., 4, 4)``."""
    bern = np.einsum("ia,...ab,jb->...ij", _P2B, coef, _P2B)
    return np.max(np.abs(bern), axis=(-2, -1))


def _derivative_coef(coef: NDArray[np.float64], du: int, dv: int) -> NDArray[np.float64]:
    out = coef
    for _ in range(du):
        nxt = np.zeros_like(out)
        nxt[..., :3, :] = out[..., 1:, :] * np.arange(1, 4)[:, None]
        out = nxt
    for _ in range(dv):
        nxt = np.zeros_like(out)
        nxt[..., :, :3] = out[..., :, 1:] * np.arange(1, 4)[None, :]
        out = nxt
    return out


def cell_metric_lower_bounds(problem: GuidanceProblem) -> NDArray[np.float64]:
    """Rigorous lower bound of the problem's per-pose metric in every cell of the map's spline.

    Over a cell and all headings: with upper bounds ``|h_x|, |h_y|, |h_xx|,
    |h_xy|, |h_yy|`` from the Bernstein coefficients of each bicubic piece,
    ``det O_G <= l^2 (A^2 + B^2)`` with ``A = |h_x||h_xy| + |h_y||h_xx|`` and
    ``B = |h_x||h_yy| + |h_y||h_xy|``, and ``trace O_G <= |grad h|^2 + l^2 |H|_F^2``;
    each metric is monotone in these (see the module notes).

    Parameters
    ----------
    problem : GuidanceProblem
        A problem with a Grammian metric.

    Returns
    -------
    ndarray, shape (ncx, ncy)
        Lower bounds of the raw metric per spline cell (cells of ``map.table``).
    """
    mid = metrics.metric_id(problem.metric)
    tab = problem.map.table
    coef = np.asarray(tab.coef)
    hx = np.diff(tab.bx)[:, None]
    hy = np.diff(tab.by)[None, :]
    gx = _abs_max(_derivative_coef(coef, 1, 0)) / hx
    gy = _abs_max(_derivative_coef(coef, 0, 1)) / hy
    hxx = _abs_max(_derivative_coef(coef, 2, 0)) / hx**2
    hxy = _abs_max(_derivative_coef(coef, 1, 1)) / (hx * hy)
    hyy = _abs_max(_derivative_coef(coef, 0, 2)) / hy**2
    ell = problem.vehicle.step_length
    eps = problem.normalization.eps
    d2 = math.sqrt(eps)
    if int(problem.lie_order) >= 2:
        a = gx * hxy + gy * hxx
        b = gx * hyy + gy * hxy
        dmax = ell**2 * (a * a + b * b)
        tmax = gx**2 + gy**2 + ell**2 * (hxx**2 + 2 * hxy**2 + hyy**2)
    else:
        dmax = np.zeros_like(gx)
        tmax = gx**2 + gy**2
    # slack for round-off in the kernel's evaluation of the same quantities
    dmax = dmax * (1 + 1e-9)
    tmax = tmax * (1 + 1e-9)
    if mid == 0:
        lb = 1.0 / (dmax + eps)
    elif mid == 1:
        lb = -np.log(dmax + eps)
    elif mid == 2:
        lb = 2.0 / np.sqrt(dmax + d2 * tmax + eps)
    else:
        lb = -np.log(np.minimum(np.sqrt(dmax), 0.5 * tmax) + d2)
    return lb - 1e-12 * np.abs(lb)


def cell_gradient_bounds(problem: GuidanceProblem) -> NDArray[np.float64]:
    """Upper bound of ``|grad h|^2 / sigma^2`` (one reading's information, 1/m^2) in every spline cell.

    Parameters
    ----------
    problem : GuidanceProblem
        The problem (its map and noise).

    Returns
    -------
    ndarray, shape (ncx, ncy)
        Bounds per cell of ``map.table``.
    """
    tab = problem.map.table
    coef = np.asarray(tab.coef)
    gx = _abs_max(_derivative_coef(coef, 1, 0)) / np.diff(tab.bx)[:, None]
    gy = _abs_max(_derivative_coef(coef, 0, 1)) / np.diff(tab.by)[None, :]
    return (gx**2 + gy**2) * (1 + 1e-9) / float(problem.sigma) ** 2
