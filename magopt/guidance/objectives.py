"""Observability and information objectives, vectorised (numpy/numba) and symbolic (CasADi).

This module holds the *expressions* of the paper's observability-based
guidance; :class:`magopt.guidance.problem.GuidanceProblem` combines them into a cost
with weights and normalisation, and the planners transcribe that cost.

Observability matrix
--------------------
The vehicle is the unicycle of eq. (1), ``f = [V cos(theta), V sin(theta), omega]``,
and the measurement the scalar anomaly ``h(x, y)`` (the heading-free baseline map; the
heading model is a nuisance, not information). Following the paper, the rows
of the nonlinear observability matrix are the gradients, with respect to the
*position* states only, of the Lie derivatives ``L_f^k h``:

* row 0: ``dL_f^0 h = [h_x, h_y]``,
* row 1: ``dL_f^1 h = V [h_xx c + h_xy s, h_xy c + h_yy s]`` with ``c = cos(theta)``,
  ``s = sin(theta)`` (``omega`` drops out because ``h`` does not depend on ``theta``).

Row ``k`` is multiplied by ``dt**k`` so that every row is in nT/m and the
Grammian ``O_G = O^T O`` (2 x 2) in nT^2/m^2 whatever the time step; with
the paper's ``dt = 1 s`` the rows are exactly the paper's. ``lie_order`` is
the number of rows: 2 (the paper's zeroth and first order) or 1 (the
gradient only: ``O_G`` is then singular and only the regularisation keeps the
metrics finite). Higher orders need third derivatives of the map, which
CasADi 3.8's B-spline cannot provide (it aborts when differentiated past
degree 1), so they are not offered.

Metrics
-------
The metrics of the Grammian and their regularisation are in :mod:`magopt.guidance.metrics`
(one formula with a numpy, a CasADi and a compiled face); this module re-exports them.

The regularisation ``eps`` (:func:`regularization`) is ``1e-3`` times the
median Grammian determinant over the map (with a tiny noise-based floor when
that median is 0): the determinant spans ten or more orders of magnitude
across a map, and below ``eps`` the metrics stop distinguishing, so flat
regions all count as "no information" and every metric is finite even on an
all-flat map.

Both faces evaluate the same formulas: the numpy face on the map's bicubic
table, the CasADi face on an exact degree-5 re-expression of the same spline
(:func:`casadi_field`), equal to round-off and differentiable four times.

Examples
--------
>>> import numpy as np, magopt as mo
>>> x = np.linspace(-3, 3, 25); y = np.linspace(-3, 3, 25)
>>> X, Y = np.meshgrid(x, y)
>>> m = mo.MagneticMap.from_grid(x, y, 1000.0 * np.exp(-(X**2 + Y**2) / 2))
>>> rows = lie_rows(m, [[1.0, 0.0, 1.5]], speed=0.05, dt=1.0)
>>> rows.shape
(1, 2, 2)
>>> G = grammian(rows)
>>> bool(metric_value(G, "neg_logdet", eps=1.0)[0] < 0)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError
from magopt.estimation.vehicle import as_poses
from magopt.guidance.metrics import (
    GRAMMIAN_METRICS,
    METRICS,
    MIN_EIG_SMOOTH,
    casadi_metric,
    check_metric,
    fisher_metric,
    metric_id,
    metric_value,
    regularization,
)
from magopt.maps.grid import MagneticMap

if TYPE_CHECKING:
    import casadi

__all__ = [
    "GRAMMIAN_METRICS",
    "LIE_ORDERS",
    "METRICS",
    "MIN_EIG_SMOOTH",
    "InfoStatistics",
    "casadi_field",
    "casadi_grammian_function",
    "casadi_information_function",
    "casadi_metric",
    "check_metric",
    "fisher_metric",
    "grammian",
    "info_statistics",
    "information_matrices",
    "lattice",
    "lie_rows",
    "metric_id",
    "metric_value",
    "regularization",
    "robust_statistics",
    "rows_from_derivatives",
]

#: Supported numbers of Lie-derivative rows.
LIE_ORDERS: tuple[int, ...] = (1, 2)


def _check_order(order: int) -> int:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or int(order) not in LIE_ORDERS:
        raise InvalidInputError(f"lie_order must be one of {LIE_ORDERS}, got {order!r}")
    return int(order)


# --------------------------------------------------------------------------- numpy face


def rows_from_derivatives(
    grad: ArrayLike, hess: ArrayLike, theta: ArrayLike, step_length: float, order: int = 2
) -> NDArray[np.float64]:
    """Observability rows from map derivatives (the formulas of the module notes).

    Parameters
    ----------
    grad : array_like, shape (N, 2)
        ``[h_x, h_y]``, nT/m.
    hess : array_like, shape (N, 2, 2)
        Hessian of ``h``, nT/m^2.
    theta : array_like, shape (N,)
        Headings, rad.
    step_length : float
        ``V dt``, metres.
    order : int
        Number of rows, one of :data:`LIE_ORDERS`.

    Returns
    -------
    ndarray, shape (N, order, 2)
        ``O`` per pose, nT/m.
    """
    order = _check_order(order)
    g = np.asarray(grad, dtype=float)
    h = np.asarray(hess, dtype=float)
    th = np.asarray(theta, dtype=float)
    rows = np.empty((g.shape[0], order, 2))
    rows[:, 0, :] = g
    if order >= 2:
        ell = float(step_length)
        c = np.cos(th)
        s = np.sin(th)
        rows[:, 1, 0] = ell * (h[:, 0, 0] * c + h[:, 0, 1] * s)
        rows[:, 1, 1] = ell * (h[:, 0, 1] * c + h[:, 1, 1] * s)
    return rows


def lie_rows(
    m: MagneticMap,
    poses: ArrayLike,
    speed: float,
    dt: float,
    order: int = 2,
    outside: str = "raise",
) -> NDArray[np.float64]:
    """Rows of the nonlinear observability matrix at poses (numpy face).

    Parameters
    ----------
    m : MagneticMap
        The map (its anomaly ``h``).
    poses : array_like, shape (N, 3)
        ``[x, y, theta]``, metres and radians.
    speed : float
        Forward speed ``V``, m/s.
    dt : float
        Time step, s; row ``k`` is scaled by ``dt**k``.
    order : int
        Number of rows, one of :data:`LIE_ORDERS`.
    outside : {"raise", "nan", "clamp"}
        Policy for poses outside the map (see :meth:`MagneticMap.value`).

    Returns
    -------
    ndarray, shape (N, order, 2)
        ``O`` per pose, nT/m.

    Examples
    --------
    On the linear field ``h = 3 x + 4 y`` the Hessian is zero, so only row 0 is non-zero:

    >>> import numpy as np, magopt as mo
    >>> x = np.linspace(0, 3, 7); y = np.linspace(0, 3, 7); X, Y = np.meshgrid(x, y)
    >>> m = mo.MagneticMap.from_grid(x, y, 3 * X + 4 * Y)
    >>> (lie_rows(m, [[1.0, 1.0, 0.3]], speed=1.0, dt=1.0).round(9) + 0.0).tolist()
    [[[3.0, 4.0], [0.0, 0.0]]]
    """
    p = as_poses(poses)
    _, g, h = m.derivatives(p[:, :2], outside=outside)  # type: ignore[arg-type]
    return rows_from_derivatives(g, h, p[:, 2], float(speed) * float(dt), order)


def grammian(rows: ArrayLike) -> NDArray[np.float64]:
    """Observability Grammian ``O^T O`` of stacked rows.

    Parameters
    ----------
    rows : array_like, shape (..., k, 2)
        Observability matrices.

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``O_G``, nT^2/m^2.
    """
    o = np.asarray(rows, dtype=float)
    return np.einsum("...ki,...kj->...ij", o, o)


def information_matrices(m: MagneticMap, xy: ArrayLike, sigma: float, outside: str = "raise") -> NDArray[np.float64]:
    """Fisher information of one scalar reading per position, ``grad h grad h^T / sigma^2``.

    Parameters
    ----------
    m : MagneticMap
        The map.
    xy : array_like, shape (N, 2)
        Positions, metres.
    sigma : float
        Noise standard deviation, nT.
    outside : {"raise", "nan", "clamp"}
        Policy for points outside the map.

    Returns
    -------
    ndarray, shape (N, 2, 2)
        Information matrices, 1/m^2.
    """
    g = m.gradient(xy, outside=outside)  # type: ignore[arg-type]
    return np.einsum("ni,nj->nij", g, g) / float(sigma) ** 2


@dataclass(frozen=True)
class InfoStatistics:
    """Regularisation and robust location/spread of an information metric over a map.

    Parameters
    ----------
    eps : float
        Grammian determinant regularisation, (nT/m)^4 (:func:`regularization`).
    det_median : float
        Median Grammian determinant over the lattice, (nT/m)^4.
    center : float
        Median of the metric over the lattice.
    scale : float
        Its interquartile range (wider quantile ranges, then 1, when that is 0).
    samples : int
        Number of lattice samples used.
    """

    eps: float
    det_median: float
    center: float
    scale: float
    samples: int


def robust_statistics(values: ArrayLike) -> tuple[float, float]:
    """Median and interquartile range of the finite values.

    When the IQR is 0 the 10-90 %, 1-99 % and full ranges are tried, then 1.

    Parameters
    ----------
    values : array_like
        Samples.

    Returns
    -------
    center, scale : float
        Median and spread (> 0).

    Examples
    --------
    >>> robust_statistics([0.0, 1.0, 2.0, 3.0, 4.0])
    (2.0, 2.0)
    """
    values = np.asarray(values, dtype=float)
    v = values[np.isfinite(values)]
    if v.size == 0:
        return 0.0, 1.0
    center = float(np.median(v))
    for lo, hi in ((25.0, 75.0), (10.0, 90.0), (1.0, 99.0), (0.0, 100.0)):
        q = np.percentile(v, [lo, hi])
        spread = float(q[1] - q[0])
        if spread > 1e-12 * max(1.0, abs(center)):
            return center, spread
    return center, 1.0


def lattice(
    bounds: tuple[tuple[float, float], tuple[float, float]], spacing: tuple[float, float], max_per_axis: int = 48
) -> NDArray[np.float64]:
    """Return a fixed lattice of poses over a rectangle: positions x 8 headings.

    Parameters
    ----------
    bounds : ((xmin, xmax), (ymin, ymax))
        Rectangle, metres.
    spacing : (dx, dy)
        Map spacing, metres; the lattice is no finer than the map.
    max_per_axis : int
        Cap on the number of positions per axis.

    Returns
    -------
    ndarray, shape (N, 3)
        Poses ``[x, y, theta]``; headings ``k pi / 4``.
    """
    (x0, x1), (y0, y1) = bounds
    nx = int(min(max_per_axis, max(2, math.floor((x1 - x0) / spacing[0]) + 1)))
    ny = int(min(max_per_axis, max(2, math.floor((y1 - y0) / spacing[1]) + 1)))
    xs = np.linspace(x0, x1, nx)
    ys = np.linspace(y0, y1, ny)
    th = np.arange(8) * (np.pi / 4.0)
    X, Y, T = np.meshgrid(xs, ys, th, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), T.ravel()], axis=1)


def info_statistics(
    m: MagneticMap,
    metric: str,
    *,
    speed: float,
    dt: float,
    order: int,
    sigma: float,
    prior_std: float,
    horizon: int,
    bounds: tuple[tuple[float, float], tuple[float, float]],
    relative_eps: float = 1e-3,
) -> InfoStatistics:
    """Regularisation, median and interquartile range of a metric over a fixed lattice of the map.

    Deterministic: the lattice is :func:`lattice` over ``bounds`` (at most
    48 x 48 positions x 8 headings), restricted to valid map cells. For
    ``"fisher"`` the metric is that of the straight ``horizon``-step path from
    each lattice pose (paths leaving ``bounds`` are dropped).

    Parameters
    ----------
    m : MagneticMap
        The map.
    metric : str
        One of :data:`METRICS`.
    speed, dt : float
        Vehicle speed (m/s) and step (s).
    order : int
        Lie order.
    sigma : float
        Noise, nT.
    prior_std : float
        Prior position std for ``"fisher"``, metres.
    horizon : int
        Steps, for ``"fisher"``.
    bounds : ((xmin, xmax), (ymin, ymax))
        Where to sample, metres (the map less its margin).
    relative_eps : float
        ``relative`` of :func:`regularization`.

    Returns
    -------
    InfoStatistics
        Plain floats, used identically by the numpy and CasADi faces.
    """
    check_metric(metric)
    ell = float(speed) * float(dt)
    cell = max(m.spacing)
    poses = lattice(bounds, m.spacing)
    poses = poses[m.contains(poses[:, :2])]
    if poses.shape[0] == 0:
        eps = regularization(0.0, sigma, ell, cell, relative_eps)
        return InfoStatistics(eps, 0.0, 0.0, 1.0, 0)
    G = grammian(lie_rows(m, poses, speed, dt, order))
    det = np.maximum(G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] * G[:, 1, 0], 0.0)
    det_median = float(np.median(det))
    eps = regularization(det_median, sigma, ell, cell, relative_eps)
    if metric != "fisher":
        vals = metric_value(G, metric, eps)
        c, s = robust_statistics(vals)
        return InfoStatistics(eps, det_median, c, s, int(vals.size))
    k = np.arange(1, int(horizon) + 1)
    px = poses[:, None, 0] + ell * k[None, :] * np.cos(poses[:, None, 2])
    py = poses[:, None, 1] + ell * k[None, :] * np.sin(poses[:, None, 2])
    (x0, x1), (y0, y1) = bounds
    ok = np.all((px >= x0) & (px <= x1) & (py >= y0) & (py <= y1), axis=1)
    pts = np.stack([px[ok], py[ok]], axis=-1)
    if pts.shape[0] > 0:
        inside = m.contains(pts.reshape(-1, 2)).reshape(pts.shape[:2])
        pts = pts[np.all(inside, axis=1)]
    if pts.shape[0] == 0:
        return InfoStatistics(eps, det_median, 0.0, 1.0, 0)
    info = information_matrices(m, pts.reshape(-1, 2), sigma).reshape(pts.shape[0], pts.shape[1], 2, 2)
    vals = fisher_metric(info.sum(axis=1), prior_std)
    c, s = robust_statistics(vals)
    return InfoStatistics(eps, det_median, c, s, int(vals.size))


# --------------------------------------------------------------------------- CasADi face


def _quintic(b: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Degree-5 knot vector (C^2 at the interior breaks) and its Greville abscissae."""
    t = np.concatenate([np.full(6, b[0]), np.repeat(b[1:-1], 3), np.full(6, b[-1])])
    n = t.size - 6
    grev = np.array([t[i + 1 : i + 6].mean() for i in range(n)])
    return t, grev


def _banded_collocation_solve(
    pts: NDArray[np.float64], t: NDArray[np.float64], rhs: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Solve ``A c = rhs`` with ``A`` the degree-5 collocation matrix (banded)."""
    from scipy.interpolate import BSpline
    from scipy.linalg import solve_banded

    A = BSpline.design_matrix(pts, t, 5).tocoo()
    n = pts.size
    off = A.col - A.row
    lo = int(max(0, -off.min()))
    up = int(max(0, off.max()))
    ab = np.zeros((lo + up + 1, n))
    ab[up + A.row - A.col, A.col] = A.data
    return solve_banded((lo, up), ab, rhs)


def casadi_field(m: MagneticMap, name: str = "h5") -> casadi.Function:
    """Build the map's anomaly as a CasADi B-spline that can be differentiated four times.

    CasADi 3.8's B-spline aborts when differentiated down to degree 0, so the
    cubic spline of :meth:`MagneticMap.casadi` allows only two symbolic
    derivatives — not enough for a cost built on Hessians (the observability
    rows) and then differentiated by an NLP solver. This function re-expresses
    the *same* piecewise bicubic exactly as a degree-5 B-spline (interior knots
    of multiplicity 3 keep its C^2 continuity) by interpolation at the
    Greville abscissae, so values and derivatives equal the numpy face to
    round-off. Like every CasADi B-spline it is **0 outside the grid**.

    Parameters
    ----------
    m : MagneticMap
        The map.
    name : str
        Function name.

    Returns
    -------
    casadi.Function
        ``h(p)`` with ``p`` a 2-vector (metres), MX-only (not callable on SX).
    """
    import casadi as ca

    tab = m.table
    tx, gx = _quintic(np.asarray(tab.bx))
    ty, gy = _quintic(np.asarray(tab.by))
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    f, _, _ = tab.evaluate(np.ascontiguousarray(X.ravel()), np.ascontiguousarray(Y.ravel()), 0)
    F = f.reshape(gx.size, gy.size)
    c = _banded_collocation_solve(gx, tx, F)
    c = _banded_collocation_solve(gy, ty, c.T).T
    return ca.Function.bspline(name, [tx.tolist(), ty.tolist()], c.ravel(order="F").tolist(), [5, 5], 1, {})


def casadi_grammian_function(
    h: casadi.Function, speed: float, dt: float, order: int, metric: str, eps: float
) -> casadi.Function:
    """CasADi function ``pose -> (O, O_G, metric)`` on the map function ``h``.

    Parameters
    ----------
    h : casadi.Function
        ``h(p)`` on a 2-vector, e.g. :func:`casadi_field` (use it: the cost
        then stays differentiable twice more).
    speed, dt : float
        Vehicle speed (m/s) and step (s).
    order : int
        Lie order, one of :data:`LIE_ORDERS`.
    metric : str
        One of :data:`GRAMMIAN_METRICS`.
    eps : float
        Determinant regularisation, (nT/m)^4.

    Returns
    -------
    casadi.Function
        Input ``pose`` (3,); outputs ``O`` (order, 2), ``G`` (2, 2) and
        ``metric`` (scalar).
    """
    import casadi as ca

    order = _check_order(order)
    p = ca.MX.sym("p", 2)
    th = ca.MX.sym("theta")
    hv = h(p)
    g = ca.gradient(hv, p)
    rows = [g.T]
    if order >= 2:
        H = ca.jacobian(g, p)
        u = ca.vertcat(ca.cos(th), ca.sin(th))
        rows.append((float(speed) * float(dt)) * ca.mtimes(H, u).T)
    obs = ca.vertcat(*rows)
    G = ca.mtimes(obs.T, obs)
    val = casadi_metric(G, metric, eps)
    inner = ca.Function("obs_inner", [p, th], [obs, G, val])
    pose = ca.MX.sym("pose", 3)
    o2, g2, v2 = inner(pose[0:2], pose[2])
    return ca.Function("observability", [pose], [o2, g2, v2], ["pose"], ["O", "G", "metric"])


def casadi_information_function(h: casadi.Function, sigma: float) -> casadi.Function:
    """CasADi function ``p -> grad h grad h^T / sigma^2`` (one reading's information, 1/m^2).

    Parameters
    ----------
    h : casadi.Function
        ``h(p)`` on a 2-vector.
    sigma : float
        Noise, nT.

    Returns
    -------
    casadi.Function
        Input ``p`` (2,), output ``F`` (2, 2).
    """
    import casadi as ca

    p = ca.MX.sym("p", 2)
    g = ca.gradient(h(p), p)
    return ca.Function("information", [p], [ca.mtimes(g, g.T) / float(sigma) ** 2], ["p"], ["F"])
