"""The information metrics of the observability Grammian: one formula, three faces.

All metrics are *costs* (smaller is better). With ``O_G = [[a, b], [b, d]]``,
``det = a d - b^2``, a regularisation ``eps`` (nT/m)^4 and ``delta2 = sqrt(eps)``
(nT/m)^2:

* ``"inv_det"`` — the paper's ``1 / (det + eps)``;
* ``"neg_logdet"`` — ``-log(det + eps)`` (D-optimal; the default);
* ``"trace_inv"`` — ``trace((O_G + delta2 I)^-1)`` (A-optimal);
* ``"min_eig"`` — ``-log(lambda_min(O_G) + delta2)`` (E-optimal), with the
  square root in ``lambda_min`` smoothed by ``(MIN_EIG_SMOOTH delta2)^2`` so it
  is differentiable at isotropic points;
* ``"fisher"`` — accumulated over a path (see :func:`fisher_metric`): the
  Cramér-Rao bound ``trace(F^-1)``, m^2.
* ``"belief_trace"`` — the predicted position covariance along a path, from
  the planning belief's covariance (:func:`trace_update`, :func:`belief_trace_ratios`):
  each stage's share ``trace(P_j) / trace(P_0 + j Q) - 1`` in ``[-1, 0]``, added to
  the standardised per-pose level of :func:`single_reading_bound` (the route's price
  of the step, :mod:`magopt.guidance.numpy_cost`).

The formula is written once (:func:`_grammian_metric`, with the free names
``log`` and ``sqrt``) and bound to numpy's functions (:func:`metric_value`),
to CasADi's (:func:`casadi_metric`) and, compiled by numba, to :mod:`math`'s
(:data:`metric_kernel`, for compiled callers such as the DP search). The trace
of a 2 x 2 inverse (``"trace_inv"`` and ``"fisher"``) is the plain arithmetic
:func:`trace_inverse`, valid for all three.

Examples
--------
>>> import numpy as np
>>> G = np.array([[4.0, 1.0], [1.0, 2.0]])
>>> float(metric_value(G, "inv_det", eps=1.0))
0.125
>>> delta2, smooth = metric_constants(1.0)
>>> metric_kernel(4.0, 1.0, 2.0, metric_id("inv_det"), 1.0, delta2, smooth)
0.125
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate
from magopt.errors import InvalidInputError

if TYPE_CHECKING:
    import casadi

__all__ = [
    "GRAMMIAN_METRICS",
    "METRICS",
    "MIN_EIG_SMOOTH",
    "belief_trace_ratios",
    "casadi_metric",
    "check_metric",
    "fisher_metric",
    "metric_constants",
    "metric_id",
    "metric_kernel",
    "metric_order_kernel",
    "metric_value",
    "regularization",
    "single_reading_bound",
    "single_reading_bound_kernel",
    "trace_inverse",
    "trace_inverse_kernel",
    "trace_ratio",
    "trace_ratio_kernel",
    "trace_update",
    "trace_update_kernel",
]

#: Names of the information metrics (see the module notes).
METRICS: tuple[str, ...] = ("inv_det", "neg_logdet", "trace_inv", "min_eig", "fisher", "belief_trace")
#: Metrics of the per-pose observability Grammian (stage-additive over a horizon).
GRAMMIAN_METRICS: tuple[str, ...] = ("inv_det", "neg_logdet", "trace_inv", "min_eig")
#: Relative smoothing of the square root in ``"min_eig"``: ``(MIN_EIG_SMOOTH * sqrt(eps))^2`` is added under it.
MIN_EIG_SMOOTH: float = 1e-6


def check_metric(name: str) -> str:
    """Validate a metric name.

    Parameters
    ----------
    name : str
        Candidate name.

    Returns
    -------
    str
        The name.

    Raises
    ------
    InvalidInputError
        If the name is not one of :data:`METRICS`; the message lists them.
    """
    if not isinstance(name, str) or name not in METRICS:
        raise InvalidInputError(f"unknown metric {name!r}; allowed: {', '.join(METRICS)}")
    return name


def metric_id(name: str) -> int:
    """Index of a Grammian metric in :data:`GRAMMIAN_METRICS` (used by compiled kernels).

    Parameters
    ----------
    name : str
        One of :data:`GRAMMIAN_METRICS`.

    Returns
    -------
    int
        Its index.
    """
    check_metric(name)
    if name not in GRAMMIAN_METRICS:
        raise InvalidInputError(f"metric {name!r} is not a per-pose Grammian metric; those are {GRAMMIAN_METRICS}")
    return GRAMMIAN_METRICS.index(name)


def metric_constants(eps: float) -> tuple[float, float]:
    """Return the derived constants of the formula: ``delta2 = sqrt(eps)`` and the ``"min_eig"`` smoothing.

    Parameters
    ----------
    eps : float
        Determinant regularisation, (nT/m)^4 (> 0).

    Returns
    -------
    delta2 : float
        ``sqrt(eps)``, (nT/m)^2.
    smooth : float
        ``(MIN_EIG_SMOOTH * delta2)^2``, (nT/m)^4.
    """
    delta2 = math.sqrt(eps)
    return delta2, (MIN_EIG_SMOOTH * delta2) ** 2


def regularization(
    det_median: float, sigma: float, step_length: float, cell: float, relative: float = 1e-3
) -> float:
    """Return the determinant regularisation ``eps`` of the Grammian metrics, (nT/m)^4.

    ``eps = max(relative * det_median, 1e-12 * sigma^4 l^2 / L^6)``: a fixed
    fraction of the median Grammian determinant over the map (so it means the
    same on any map: determinants ``relative`` times below the typical one
    count as no information), with a floor for maps whose median determinant
    is 0 (e.g. all flat). The floor is ``1e-12`` times the determinant of a
    field that changes by one noise standard deviation per map cell
    (gradient ``sigma / L``, curvature ``sigma / L^2``, ``l`` the step length).

    Parameters
    ----------
    det_median : float
        Median of ``det(O_G)`` over the map lattice, (nT/m)^4 (>= 0).
    sigma : float
        Magnetometer noise, nT (> 0).
    step_length : float
        Distance per step ``V dt``, metres (> 0).
    cell : float
        Map spacing, metres (> 0).
    relative : float
        Fraction of the median (> 0).

    Returns
    -------
    float
        ``eps`` (> 0).

    Examples
    --------
    >>> regularization(2.0e6, 100.0, 0.05, 0.25)
    2000.0
    >>> regularization(0.0, 100.0, 0.05, 0.25) == 1e-12 * 100.0**4 * 0.05**2 / 0.25**6
    True
    """
    for name, v in (("sigma", sigma), ("step_length", step_length), ("cell", cell), ("relative", relative)):
        _validate.positive(name, v)
    _validate.nonneg("det_median", det_median)
    floor = 1e-12 * float(sigma) ** 4 * float(step_length) ** 2 / float(cell) ** 6
    return max(float(relative) * float(det_median), floor)


# --------------------------------------------------------------------------- the formula


def trace_inverse(a: Any, b: Any, d: Any) -> Any:
    """Trace of the inverse of the symmetric 2 x 2 matrix ``[[a, b], [b, d]]``.

    Plain arithmetic, so the same function serves numpy arrays, CasADi
    expressions and (compiled as :data:`trace_inverse_kernel`) scalars.

    Parameters
    ----------
    a, b, d : float, ndarray or casadi expression
        The entries.

    Returns
    -------
    same type as the inputs
        ``(a + d) / (a d - b^2)``.

    Examples
    --------
    >>> trace_inverse(2.0, 0.0, 4.0)
    0.75
    """
    return (a + d) / (a * d - b * b)


#: :func:`trace_inverse` compiled by numba (inlined into compiled callers).
trace_inverse_kernel = numba.njit(cache=True, nogil=True, inline="always")(trace_inverse)


def _grammian_metric(a: Any, b: Any, d: Any, mid: int, eps: float, delta2: float, smooth: float) -> Any:
    """Metric ``mid`` (index in :data:`GRAMMIAN_METRICS`) of the Grammian ``[[a, b], [b, d]]``.

    The single definition of the formulas of the module notes. ``log`` and
    ``sqrt`` are free names: each face binds them (numpy, CasADi or
    :mod:`math` under numba); ``delta2`` and ``smooth`` are
    :func:`metric_constants` of ``eps``.
    """
    if mid == 0:
        return 1.0 / (a * d - b * b + eps)
    if mid == 1:
        return -log(a * d - b * b + eps)  # type: ignore[name-defined]  # noqa: F821 - bound per face
    if mid == 2:
        return trace_inverse(a + delta2, b, d + delta2)
    hm = 0.5 * (a - d)
    lam = 0.5 * (a + d) - sqrt(hm * hm + b * b + smooth)  # type: ignore[name-defined]  # noqa: F821
    return -log(lam + delta2)  # type: ignore[name-defined]  # noqa: F821


def _bind(fn: Callable[..., Any], **names: Any) -> Callable[..., Any]:
    """Return ``fn`` with some of its global names bound to other objects (the same code object)."""
    env = dict(fn.__globals__)
    env.update(names)
    out = types.FunctionType(fn.__code__, env, fn.__name__, fn.__defaults__, fn.__closure__)
    out.__doc__ = fn.__doc__
    return out


_numpy_metric = _bind(_grammian_metric, log=np.log, sqrt=np.sqrt)
#: The metric formula compiled by numba, ``metric_kernel(a, b, d, mid, eps, delta2, smooth) -> float``
#: (scalars; ``mid`` from :func:`metric_id`, ``delta2, smooth`` from :func:`metric_constants`).
metric_kernel = numba.njit(cache=True, nogil=True, inline="always")(
    _bind(_grammian_metric, log=math.log, sqrt=math.sqrt, trace_inverse=trace_inverse_kernel)
)


@numba.njit(cache=True, nogil=True, inline="always")
def metric_order_kernel(  # pragma: no cover - compiled
    a: float, b: float, d: float, mid: int, eps: float, delta2: float, smooth: float
) -> float:
    """Order key of Grammian metric ``mid``: the metric is a strictly decreasing function of it (compiled).

    Comparing candidates by this key ranks them as :data:`metric_kernel` does, without its
    transcendental function: ``det + eps`` for ``"inv_det"`` (``1 / key``) and
    ``"neg_logdet"`` (``-log key``), ``lambda_min + delta2`` for ``"min_eig"``
    (``-log key``, the smoothed ``lambda_min`` of the formula), minus the metric for
    ``"trace_inv"`` (no transcendental function to spare). A compiled search can pick the
    best of sibling leaves by the key and evaluate the metric once. ``tests/test_objectives.py``
    holds the key and the formula in the same order.

    Parameters
    ----------
    a, b, d : float
        The Grammian ``[[a, b], [b, d]]``, (nT/m)^2.
    mid : int
        :func:`metric_id` of the metric.
    eps, delta2, smooth : float
        The regularisation and :func:`metric_constants` of it.

    Returns
    -------
    float
        The key (larger is more informative).
    """
    if mid == 0 or mid == 1:
        return a * d - b * b + eps
    if mid == 2:
        return -trace_inverse_kernel(a + delta2, b, d + delta2)  # type: ignore[no-any-return]
    hm = 0.5 * (a - d)
    return 0.5 * (a + d) - math.sqrt(hm * hm + b * b + smooth) + delta2


def metric_value(G: ArrayLike, name: str, eps: float) -> NDArray[np.float64]:
    """Evaluate a Grammian metric (a cost, smaller is better) for a batch of Grammians.

    Parameters
    ----------
    G : array_like, shape (..., 2, 2)
        Grammians, nT^2/m^2.
    name : str
        One of :data:`GRAMMIAN_METRICS`.
    eps : float
        Determinant regularisation, (nT/m)^4 (> 0); ``sqrt(eps)`` regularises
        the eigenvalue metrics.

    Returns
    -------
    ndarray, shape (...)
        Metric values (finite for every positive ``eps``).
    """
    mid = metric_id(name)
    _validate.positive("eps", eps)
    g = np.asarray(G, dtype=float)
    b = 0.5 * (g[..., 0, 1] + g[..., 1, 0])
    return _numpy_metric(g[..., 0, 0], b, g[..., 1, 1], mid, eps, *metric_constants(eps))  # type: ignore[no-any-return]


def casadi_metric(G: Any, name: str, eps: float) -> casadi.MX:
    """Build a Grammian metric as a CasADi expression (the formulas of :func:`metric_value`).

    Parameters
    ----------
    G : casadi.MX or casadi.SX, shape (2, 2)
        Grammian.
    name : str
        One of :data:`GRAMMIAN_METRICS`.
    eps : float
        Determinant regularisation, (nT/m)^4.

    Returns
    -------
    casadi expression
        Scalar metric.
    """
    import casadi as ca

    mid = metric_id(name)
    b = 0.5 * (G[0, 1] + G[1, 0])
    face = _bind(_grammian_metric, log=ca.log, sqrt=ca.sqrt)
    return face(G[0, 0], b, G[1, 1], mid, eps, *metric_constants(eps))


def fisher_metric(F: ArrayLike, prior_std: float) -> NDArray[np.float64]:
    """Cramér-Rao bound trace ``trace((I / prior_std^2 + F)^-1)``, m^2.

    Parameters
    ----------
    F : array_like, shape (..., 2, 2)
        Accumulated measurement information, 1/m^2.
    prior_std : float
        Prior position standard deviation, metres (> 0).

    Returns
    -------
    ndarray, shape (...)
        The bound, at most ``2 prior_std^2``.

    Examples
    --------
    >>> float(fisher_metric(np.zeros((2, 2)), 0.5))
    0.5
    """
    f = np.asarray(F, dtype=float)
    p = 1.0 / float(prior_std) ** 2
    b = 0.5 * (f[..., 0, 1] + f[..., 1, 0])
    return trace_inverse(f[..., 0, 0] + p, b, f[..., 1, 1] + p)  # type: ignore[no-any-return]


def trace_update(a: Any, b: Any, d: Any, gx: Any, gy: Any, q: float, s2: float) -> tuple[Any, Any, Any]:
    """One stage of the ``"belief_trace"`` covariance: a process-noise step, then one reading.

    ``P^- = P + q I``, then the linearised reading update (Sherman-Morrison form of
    ``((P^-)^-1 + g g^T / s2)^-1``): ``P^+ = P^- - P^- g g^T P^- / (s2 + g^T P^- g)``.
    Plain arithmetic, so numpy arrays, CasADi expressions and compiled callers
    (:data:`trace_update_kernel`) share it.

    Parameters
    ----------
    a, b, d : float, ndarray or casadi expression
        ``P = [[a, b], [b, d]]``, the position covariance before the stage, m^2.
    gx, gy : float, ndarray or casadi expression
        The map's gradient at the stage's position, nT/m.
    q : float
        Position process-noise variance per step and axis, m^2.
    s2 : float
        Reading noise variance, nT^2 (> 0).

    Returns
    -------
    tuple
        ``(a, b, d)`` of ``P^+``, m^2.

    Examples
    --------
    >>> [round(float(v), 6) for v in trace_update(1.0, 0.0, 1.0, 10.0, 0.0, 0.0, 100.0)]
    [0.5, 0.0, 1.0]
    """
    a = a + q
    d = d + q
    u1 = a * gx + b * gy
    u2 = b * gx + d * gy
    den = s2 + gx * u1 + gy * u2
    return a - u1 * u1 / den, b - u1 * u2 / den, d - u2 * u2 / den


#: :func:`trace_update` compiled by numba (inlined into compiled callers).
trace_update_kernel = numba.njit(cache=True, nogil=True, inline="always")(trace_update)


def trace_ratio(a: Any, d: Any, t0: Any, q: float, j: int) -> Any:
    """Stage ``j``'s ``"belief_trace"`` term ``(a + d) / (t0 + 2 j q) - 1`` (plain arithmetic, every face).

    Parameters
    ----------
    a, d : float, ndarray or casadi expression
        Diagonal of ``P_j``, m^2.
    t0 : float or casadi expression
        ``trace(P_0)``, m^2.
    q : float
        Position process-noise variance per step and axis, m^2.
    j : int
        Stage, ``1 .. H``.

    Returns
    -------
    float, ndarray or casadi expression
        In ``[-1, 0]``.

    Examples
    --------
    >>> trace_ratio(0.5, 1.0, 2.0, 0.0, 1)
    -0.25
    """
    return (a + d) / (t0 + 2.0 * q * j) - 1.0


#: :func:`trace_ratio` compiled by numba (inlined into compiled callers).
trace_ratio_kernel = numba.njit(cache=True, nogil=True, inline="always")(trace_ratio)


def single_reading_bound(gx: Any, gy: Any, pinv: float, sig2inv: float) -> Any:
    """Cramér-Rao bound ``trace((I / prior_std^2 + g g^T / sigma^2)^-1)`` after one reading, m^2 (every face).

    The per-pose metric of the path metrics (:meth:`GuidanceProblem.metric_values`
    for ``"fisher"`` and ``"belief_trace"``): standardised over the map it is the
    :meth:`~GuidanceProblem.information_level` that the route prices a step at
    and that ``"belief_trace"`` adds to each stage's covariance term. Plain
    arithmetic, so numpy, CasADi and compiled callers
    (:data:`single_reading_bound_kernel`) share it.

    Parameters
    ----------
    gx, gy : float, ndarray or casadi expression
        The map's gradient, nT/m.
    pinv : float
        ``1 / prior_std^2``, 1/m^2.
    sig2inv : float
        ``1 / sigma^2``, 1/nT^2.

    Returns
    -------
    float, ndarray or casadi expression
        The bound, m^2.

    Examples
    --------
    >>> single_reading_bound(10.0, 0.0, 1.0, 0.01)
    1.5
    """
    return trace_inverse(pinv + gx * gx * sig2inv, gx * gy * sig2inv, pinv + gy * gy * sig2inv)


#: :func:`single_reading_bound` compiled by numba (inlined into compiled callers).
single_reading_bound_kernel = numba.njit(cache=True, nogil=True, inline="always")(
    _bind(single_reading_bound, trace_inverse=trace_inverse_kernel)
)


def belief_trace_ratios(grad: ArrayLike, cov: ArrayLike, q: float, s2: float) -> NDArray[np.float64]:
    """Stage terms of ``"belief_trace"``: ``trace(P_j) / trace(P_0 + j q I) - 1`` along paths.

    ``P_j`` follows :func:`trace_update` from ``P_0 = cov``; the denominator is
    the trace the same stages reach without a reading, so each term lies in
    ``[-1, 0]`` (``0``: the reading taught nothing; ``-1``: the position is known)
    whatever the map's units, the belief's size or the stage.

    Parameters
    ----------
    grad : array_like, shape (B, H, 2)
        The map's gradient at stages ``1 .. H`` of each path, nT/m.
    cov : array_like, shape (2, 2)
        The planning belief's position covariance ``P_0``, m^2 (positive definite,
        or ``q > 0``).
    q : float
        Position process-noise variance per step and axis, m^2.
    s2 : float
        Reading noise variance, nT^2 (> 0).

    Returns
    -------
    ndarray, shape (B, H)
        The terms.

    Examples
    --------
    >>> r = belief_trace_ratios(np.array([[[10.0, 0.0], [0.0, 0.0]]]), np.eye(2), 0.0, 100.0)
    >>> np.round(r, 6).tolist()
    [[-0.25, -0.25]]
    """
    g = np.asarray(grad, dtype=float)
    c = np.asarray(cov, dtype=float)
    a = np.full(g.shape[0], c[0, 0])
    b = np.full(g.shape[0], 0.5 * (c[0, 1] + c[1, 0]))
    d = np.full(g.shape[0], c[1, 1])
    out = np.empty(g.shape[:2])
    t0 = float(c[0, 0] + c[1, 1])
    for j in range(g.shape[1]):
        a, b, d = trace_update(a, b, d, g[:, j, 0], g[:, j, 1], float(q), float(s2))
        out[:, j] = trace_ratio(a, d, t0, float(q), j + 1)
    return out
