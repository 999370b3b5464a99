"""Cost normalisation: the constants and the functions that make the two cost terms dimensionless.

With ``normalize=True`` (the default of :class:`~magopt.guidance.problem.GuidanceProblem`)
the goal term of a stage is the change of the distance to the goal per metre
travelled, in ``[-1, 1]`` (:func:`progress`), and the information term the
metric centred by its median and divided by its interquartile range over a
fixed lattice of the map, then bounded by ``tanh`` (:func:`squash`). The
statistics are computed once per problem (:func:`cost_normalization`) and
stored as plain floats in :class:`CostNormalization`, shared by the numpy and
CasADi faces. The cost itself is described in :mod:`magopt.guidance.problem`.

Why this default (measured on the built-in ``lab`` map, paper settings, 5-step
horizon, paired seeds): with the paper's ``1/det`` even divided by its median,
or with the linear standardised ``-log det``, the information term is
unbounded in informative spots and the vehicle circles there (with the linear
``-log det`` at ``W_obs = 1.5`` only 60 % of 20 runs reached the goal); the
``tanh`` bound lets one full swing of information be worth at most about one
step of progress per unit weight, and at ``W_obs = 1.5`` gave a 24 % lower
mean covariance trace over a common window than ``W_obs = 0`` with the goal
reached in 98 % of 50 runs (with the goal term then in use, ``"progress"``).
Longer horizons made circling pay again with that goal term; the default
``goal_term="cost_to_go"`` prices the rest of the way and ends the mission at
the goal disk (:func:`arrival_weight`), and arrives at every horizon measured
(DP up to 8 steps, the NLP up to 30, every built-in map;
:mod:`magopt.guidance.numpy_cost`).

Examples
--------
>>> import numpy as np
>>> progress(np.array([1.05]), np.array([1.0]), 0.05).round(6).tolist()
[-1.0]
>>> squash(np.array([0.0, 100.0]), True).tolist()
[0.0, 1.0]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magopt.estimation.vehicle import Unicycle
from magopt.guidance import objectives as obj
from magopt.maps.grid import MagneticMap

__all__ = [
    "CostNormalization",
    "arrival_weight",
    "casadi_arrival_weight",
    "casadi_distance",
    "casadi_squash",
    "clamped_derivatives",
    "cost_normalization",
    "distance",
    "distance_smoothing",
    "progress",
    "squash",
]


@dataclass(frozen=True)
class CostNormalization:
    """The constants that make the two cost terms dimensionless (plain floats).

    Parameters
    ----------
    step_length : float
        ``l = V dt``, metres; the goal term is divided by it.
    info_center : float
        Median of the metric over the map lattice (0 when not normalised, and for the
        scale-free ``"belief_trace"``).
    info_scale : float
        Interquartile range of the metric over the lattice (1 when not normalised, or ``"belief_trace"``).
    eps : float
        Grammian determinant regularisation, (nT/m)^4 (:func:`magopt.guidance.metrics.regularization`),
        computed even when not normalising.
    prior_std : float
        Prior position standard deviation of the ``"fisher"`` metric, metres.
    samples : int
        Lattice samples behind ``info_center`` and ``info_scale``.
    pose_median, pose_iqr : float
        Median and IQR of the per-pose metric over the lattice, always
        computed (see :meth:`GuidanceProblem.information_level`).
    """

    step_length: float
    info_center: float
    info_scale: float
    eps: float
    prior_std: float
    samples: int
    pose_median: float
    pose_iqr: float


def clamped_derivatives(m: MagneticMap, xy: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradient and Hessian of the map at positions clamped to its bounding box.

    Masks are ignored: feasibility is decided separately
    (:meth:`GuidanceProblem.inside`).

    Parameters
    ----------
    m : MagneticMap
        The map.
    xy : ndarray, shape (N, 2)
        Positions, metres.

    Returns
    -------
    grad : ndarray, shape (N, 2)
        nT/m.
    hess : ndarray, shape (N, 2, 2)
        nT/m^2.
    """
    (x0, x1), (y0, y1) = m.bounds
    # (np.minimum/np.maximum: np.clip's Python layers cost more than the clamp on these short arrays)
    px = np.ascontiguousarray(np.minimum(np.maximum(xy[:, 0], x0), x1))
    py = np.ascontiguousarray(np.minimum(np.maximum(xy[:, 1], y0), y1))
    _, g, h = m.table.evaluate(px, py, 2)
    return g, h


def _single_reading_statistics(
    m: MagneticMap, bounds: tuple[tuple[float, float], tuple[float, float]], sigma: float, prior: float
) -> tuple[float, float]:
    """Median and IQR over the lattice of the Cramér-Rao bound after one reading (the per-pose ``"fisher"``)."""
    poses = obj.lattice(bounds, m.spacing)
    poses = poses[m.contains(poses[:, :2])]
    if poses.shape[0] == 0:
        return 0.0, 1.0
    g, _ = clamped_derivatives(m, poses[:, :2])
    vals = obj.fisher_metric(np.einsum("ni,nj->nij", g, g) / float(sigma) ** 2, prior)
    return obj.robust_statistics(vals)


def cost_normalization(
    m: MagneticMap,
    vehicle: Unicycle,
    metric: str,
    *,
    lie_order: int,
    sigma: float,
    prior_std: float,
    horizon: int,
    bounds: tuple[tuple[float, float], tuple[float, float]],
    regularization: float,
    normalize: bool,
) -> CostNormalization:
    """Compute the normalisation constants of a problem (deterministic; no dependence on weights or goal).

    Parameters
    ----------
    m : MagneticMap
        The map.
    vehicle : Unicycle
        Speed and step.
    metric : str
        One of :data:`magopt.guidance.metrics.METRICS`.
    lie_order : int
        Number of Lie-derivative rows.
    sigma : float
        Magnetometer noise, nT.
    prior_std : float
        Prior position std of ``"fisher"``, metres.
    horizon : int
        Steps (the straight paths of ``"fisher"``).
    bounds : ((xmin, xmax), (ymin, ymax))
        Where to sample, metres (the map less its margin).
    regularization : float
        ``relative`` of :func:`magopt.guidance.metrics.regularization`.
    normalize : bool
        ``False`` keeps ``info_center = 0`` and ``info_scale = 1`` (raw terms).

    Returns
    -------
    CostNormalization
        The constants.
    """
    # "belief_trace" is scale-free as it stands (terms in [-1, 0]): only eps and the per-pose statistics
    st = obj.info_statistics(
        m, "neg_logdet" if metric == "belief_trace" else metric, speed=vehicle.speed, dt=vehicle.dt,
        order=int(lie_order), sigma=float(sigma),
        prior_std=float(prior_std), horizon=int(horizon), bounds=bounds, relative_eps=float(regularization),
    )
    ell = vehicle.step_length
    if metric in ("fisher", "belief_trace"):
        pm, pi = _single_reading_statistics(m, bounds, sigma, float(prior_std))
    else:
        pm, pi = st.center, st.scale
    if not normalize or metric == "belief_trace":
        return CostNormalization(ell, 0.0, 1.0, st.eps, float(prior_std), 0, pm, pi)
    return CostNormalization(ell, st.center, st.scale, st.eps, float(prior_std), st.samples, pm, pi)


def distance_smoothing(step_length: float) -> float:
    """Return the squared length added under the distance's square root, ``(1e-6 l)^2`` in m^2.

    It keeps the goal term differentiable at the goal (CasADi) and is used by
    every face (numpy, CasADi, the compiled DP) so that they agree.

    Parameters
    ----------
    step_length : float
        ``l = V dt``, metres.

    Returns
    -------
    float
        m^2.
    """
    return (1e-6 * float(step_length)) ** 2


def distance(xy: NDArray[np.float64], goal: NDArray[np.float64], step_length: float) -> NDArray[np.float64]:
    """Smoothed distance to the goal, ``sqrt(|p - g|^2 + distance_smoothing(l))``, metres.

    Parameters
    ----------
    xy : ndarray, shape (..., 2)
        Positions, metres.
    goal : ndarray, shape (2,)
        Goal, metres.
    step_length : float
        ``l``, metres.

    Returns
    -------
    ndarray, shape (...)
        Distances, metres.
    """
    dx = xy[..., 0] - goal[0]
    dy = xy[..., 1] - goal[1]
    return np.sqrt(dx * dx + dy * dy + distance_smoothing(step_length))


def casadi_distance(p: Any, goal: Any, step_length: float) -> Any:
    """CasADi face of :func:`distance` for one position.

    Parameters
    ----------
    p : casadi expression, shape (>= 2, 1)
        Position (first two entries), metres.
    goal : casadi expression or DM, shape (2,)
        Goal, metres.
    step_length : float
        ``l``, metres.

    Returns
    -------
    casadi expression
        Scalar distance, metres.
    """
    import casadi as ca

    return ca.sqrt((p[0] - goal[0]) ** 2 + (p[1] - goal[1]) ** 2 + distance_smoothing(step_length))


def arrival_weight(d: NDArray[np.float64], radius: float, step_length: float) -> NDArray[np.float64]:
    """Return the "still travelling" weight of a stage from its distance to the goal.

    ``a = clip((d - radius) / l, 0, 1)``: 1 at least one step length outside the
    goal disk, 0 inside it, linear in between. With ``goal_term="cost_to_go"``
    a stage inside the disk is past the end of the mission: its information
    term is weighted by ``a`` and it counts as a full step of progress
    (:mod:`magopt.guidance.numpy_cost`).

    Parameters
    ----------
    d : ndarray
        Distances to the goal (:func:`distance`), metres.
    radius : float
        Goal radius, metres.
    step_length : float
        ``l``, metres.

    Returns
    -------
    ndarray
        Same shape as ``d``, in ``[0, 1]``.

    Examples
    --------
    >>> arrival_weight(np.array([0.1, 0.3, 0.5]), 0.25, 0.1).round(6).tolist()
    [0.0, 0.5, 1.0]
    """
    return np.minimum(np.maximum((d - float(radius)) / float(step_length), 0.0), 1.0)


def casadi_arrival_weight(d: Any, radius: float, step_length: float) -> Any:
    """CasADi face of :func:`arrival_weight` (``fmin``/``fmax``, piecewise linear).

    Parameters
    ----------
    d : casadi expression
        Distance to the goal, metres.
    radius : float
        Goal radius, metres.
    step_length : float
        ``l``, metres.

    Returns
    -------
    casadi expression
        In ``[0, 1]``.
    """
    import casadi as ca

    return ca.fmin(ca.fmax((d - float(radius)) / float(step_length), 0.0), 1.0)


def progress(d_prev: Any, d_next: Any, step_length: float) -> Any:
    """Normalised goal term of a stage: the change of distance per metre travelled, ``(d' - d) / l``.

    Parameters
    ----------
    d_prev, d_next : ndarray or casadi expression
        Distances to the goal before and after the step, metres.
    step_length : float
        ``l``, metres.

    Returns
    -------
    same type as the inputs
        In ``[-1, 1]`` for a unicycle step; ``-1`` is a step straight at the goal.
    """
    return (d_next - d_prev) / step_length


def squash(z: NDArray[np.float64], on: bool) -> NDArray[np.float64]:
    """Bound the standardised information term: ``tanh(z)`` when ``on``, else ``z``.

    Parameters
    ----------
    z : ndarray
        ``(metric - median) / IQR``.
    on : bool
        :attr:`GuidanceProblem.squashed`.

    Returns
    -------
    ndarray
        Same shape.
    """
    return np.tanh(z) if on else z


def casadi_squash(z: Any, on: bool) -> Any:
    """CasADi face of :func:`squash`.

    Parameters
    ----------
    z : casadi expression
        Standardised information term.
    on : bool
        :attr:`GuidanceProblem.squashed`.

    Returns
    -------
    casadi expression
        ``tanh(z)`` or ``z``.
    """
    import casadi as ca

    return ca.tanh(z) if on else z
