"""The CasADi face of the guidance cost (what NLP transcriptions minimise).

Each function mirrors a numpy method of :class:`~magopt.guidance.problem.GuidanceProblem`
(:meth:`~GuidanceProblem.stage_terms`, :meth:`~GuidanceProblem.path_cost`,
:meth:`~GuidanceProblem.horizon_cost`) and equals it to round-off; the problem's
``casadi_*`` methods call them. The map enters through the problem's
differentiable field (:meth:`GuidanceProblem.casadi_field`), which is 0 outside
the grid: transcriptions add :attr:`GuidanceProblem.inner_bounds` as constraints.

Examples
--------
>>> import casadi as ca, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), goal=(2.0, 2.5), horizon=2)
>>> cost, terms = horizon_cost(prob, [-2.0, 0.5, 0.0], ca.MX.sym("w", 2))
>>> sorted(terms)
['goal', 'obs']
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from magopt._validate import position
from magopt.errors import InvalidInputError
from magopt.guidance import metrics, numpy_cost, route
from magopt.guidance import normalization as norm

if TYPE_CHECKING:
    import casadi

    from magopt.guidance.problem import GuidanceProblem

__all__ = ["horizon_cost", "path_cost", "stage_cost", "stage_terms"]


def _goal(problem: GuidanceProblem, goal: Any) -> Any:
    """Return the goal as a CasADi value: the problem's, a symbol, or a validated position."""
    import casadi as ca

    if goal is None:
        return ca.DM(problem.goal_xy)
    if isinstance(goal, (ca.MX, ca.SX, ca.DM)):
        return goal
    return ca.DM(position("goal", goal))


def stage_terms(
    problem: GuidanceProblem, pose_prev: Any, pose: Any, goal: Any = None
) -> tuple[casadi.MX, casadi.MX]:
    """Return the unweighted goal and information terms of one stage (CasADi face of ``stage_terms``).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    pose_prev : casadi.MX, shape (3, 1)
        Pose before the step.
    pose : casadi.MX, shape (3, 1)
        Pose after the step.
    goal : casadi.MX or array_like, shape (2,), optional
        Goal (a parameter symbol is fine); default the problem's.

    Returns
    -------
    goal_term, info_term : casadi.MX
        Scalars.
    """
    if not problem.stage_additive:
        raise InvalidInputError(f"metric {problem.metric!r} is accumulated over the path; use casadi_path_cost")
    g = _goal(problem, goal)
    nz = problem.normalization
    if problem.normalize:
        ell = nz.step_length
        gt = norm.progress(norm.casadi_distance(pose_prev, g, ell), norm.casadi_distance(pose, g, ell), ell)
    else:
        gt = (pose[0] - g[0]) ** 2 + (pose[1] - g[1]) ** 2
    _, _, val = problem.casadi_observability()(pose)
    it = norm.casadi_squash((val - nz.info_center) / nz.info_scale, problem.squashed)
    return gt, it


def stage_cost(problem: GuidanceProblem, pose_prev: Any, pose: Any, goal: Any = None, j: int = 1) -> casadi.MX:
    """Return the weighted cost ``goal_w[j] (G - (1 - a)) + info_w[j] a I`` of stage ``j`` (CasADi).

    ``a`` is the stage's "still travelling" weight (1 unless :attr:`GuidanceProblem.arrival`,
    see :mod:`magopt.guidance.numpy_cost`).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    pose_prev : casadi.MX, shape (3, 1)
        Pose before the step.
    pose : casadi.MX, shape (3, 1)
        Pose after the step.
    goal : casadi.MX or array_like, shape (2,), optional
        Goal; default the problem's.
    j : int
        Stage index, ``1 .. H`` (:meth:`GuidanceProblem.stage_weights`).

    Returns
    -------
    casadi.MX
        Scalar; summed over ``j = 1 .. H`` it equals :meth:`GuidanceProblem.path_cost` to round-off
        (with ``goal_term="route"``: less the path's route term, which belongs to its two ends).
    """
    gt, it = stage_terms(problem, pose_prev, pose, goal)
    gw, iw = problem.stage_weights(max(int(j), int(problem.horizon)))
    a = _travelling(problem, pose, _goal(problem, goal))
    if a is not None:
        gt = gt - (1.0 - a)
        it = a * it
    if problem.w_obs == 0:
        return float(gw[j - 1]) * gt
    return float(gw[j - 1]) * gt + float(iw[j - 1]) * it


def _travelling(problem: GuidanceProblem, pose: Any, g: Any) -> Any:
    """Return the "still travelling" weight of a stage ending at ``pose`` (CasADi); ``None`` without arrival."""
    if not problem.arrival:
        return None
    ell = problem.normalization.step_length
    return norm.casadi_arrival_weight(norm.casadi_distance(pose, g, ell), float(problem.goal_radius), ell)  # type: ignore[arg-type]


def path_cost(problem: GuidanceProblem, states: Any, goal: Any = None, cov: Any = None) -> tuple[Any, dict[str, Any]]:
    """Return the cost of a symbolic path (CasADi face of :meth:`GuidanceProblem.path_cost`), any metric.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    states : casadi.MX, shape (3, H + 1)
        Poses ``x_0 .. x_H`` as columns (e.g. multiple-shooting variables).
    goal : casadi.MX or array_like, shape (2,), optional
        Goal; default the problem's. With ``goal_term="route"`` the route
        field is the numeric goal's, or the problem's goal's for a symbolic one.
    cov : casadi.MX or array_like, shape (3,) or (2, 2), optional
        ``"belief_trace"``: the planning position covariance, m^2 (``[pxx, pxy, pyy]``
        when symbolic); default :func:`~magopt.guidance.numpy_cost.planning_cov` of ``None``.

    Returns
    -------
    cost : casadi.MX
        Scalar.
    terms : dict
        Weighted ``"goal"`` and ``"obs"`` (scalars).
    """
    import casadi as ca

    n1 = int(states.shape[1])
    if int(states.shape[0]) != 3 or n1 < 2:
        raise InvalidInputError(f"states must be a (3, H + 1) CasADi matrix with H >= 1, got {states.shape}")
    g = _goal(problem, goal)
    h = n1 - 1
    nz = problem.normalization
    gw, iw = problem.stage_weights(h)
    goal_t: Any = 0
    obs_t: Any = 0
    if problem.stage_additive:
        for j in range(1, n1):
            gt, it = stage_terms(problem, states[:, j - 1], states[:, j], g)
            a = _travelling(problem, states[:, j], g)
            if a is not None:
                gt = gt - (1.0 - a)
                it = a * it
            goal_t = goal_t + float(gw[j - 1]) * gt
            obs_t = obs_t + float(iw[j - 1]) * it
    else:
        p = 1.0 / nz.prior_std**2
        F = ca.DM.eye(2) * p
        fac: Any = 0.0 if problem.normalize else problem.w_obs
        btrace = problem.metric == "belief_trace"
        trace_state: tuple[Any, Any, Any] = (0.0, 0.0, 0.0)
        if btrace:
            trace_state, t0 = _trace_start(problem, cov)
            q = numpy_cost.process_variance(problem)
            s2 = float(problem.sigma) ** 2
            gradient = _gradient_function(problem)
        a = None
        for j in range(1, n1):
            if problem.normalize:
                ell = nz.step_length
                gt = norm.progress(
                    norm.casadi_distance(states[:, j - 1], g, ell), norm.casadi_distance(states[:, j], g, ell), ell
                )
                a = _travelling(problem, states[:, j], g)
                if a is not None:
                    gt = gt - (1.0 - a)
                fac = fac + float(iw[j - 1]) * (1.0 if a is None else a)
                goal_t = goal_t + float(gw[j - 1]) * gt
            else:
                goal_t = goal_t + float(gw[j - 1]) * ((states[0, j] - g[0]) ** 2 + (states[1, j] - g[1]) ** 2)
            if btrace:
                gx, gy = gradient(states[0:2, j])
                trace_state = metrics.trace_update(*trace_state, gx, gy, q, s2)
                r = metrics.trace_ratio(trace_state[0], trace_state[2], t0, q, j)
                one = metrics.single_reading_bound(gx, gy, 1.0 / nz.prior_std**2, 1.0 / s2)
                r = r + norm.casadi_squash((one - nz.pose_median) / nz.pose_iqr, problem.squashed)
                obs_t = obs_t + float(iw[j - 1]) * (1.0 if a is None else a) * r
            else:
                F = F + problem.casadi_information()(states[0:2, j])
        if not btrace:
            val = metrics.trace_inverse(F[0, 0], 0.5 * (F[0, 1] + F[1, 0]), F[1, 1])
            z = (val - nz.info_center) / nz.info_scale
            obs_t = fac * norm.casadi_squash(z, problem.squashed)
    if route.uses_route(problem):
        # the field belongs to a numeric goal: a symbolic one is taken to be the problem's
        e = route.field(problem, None if isinstance(goal, (ca.MX, ca.SX)) else goal).casadi()
        goal_t = goal_t + float(problem.w_obs) * (e(states[0:2, n1 - 1]) - e(states[0:2, 0]))
    if problem.w_obs == 0:
        obs_t = ca.MX(0)
    return goal_t + obs_t, {"goal": goal_t, "obs": obs_t}


def _trace_start(problem: GuidanceProblem, cov: Any) -> tuple[tuple[Any, Any, Any], Any]:
    """``(pxx, pxy, pyy)`` of the planning covariance and its trace (numeric or symbolic)."""
    import casadi as ca

    if isinstance(cov, (ca.MX, ca.SX)):
        if int(cov.numel()) != 3:
            raise InvalidInputError(f"a symbolic cov must hold [pxx, pxy, pyy] (3 entries), got {cov.shape}")
        sym: Any = cov
        return (sym[0], sym[1], sym[2]), sym[0] + sym[2]
    c = numpy_cost.planning_cov(problem, cov)
    return (float(c[0, 0]), float(c[0, 1]), float(c[1, 1])), float(c[0, 0] + c[1, 1])


def _gradient_function(problem: GuidanceProblem) -> Callable[[Any], tuple[Any, Any]]:
    """``p (2,) -> (dh/dx, dh/dy)`` of the problem's CasADi field, nT/m."""
    import casadi as ca

    p = ca.MX.sym("p", 2)
    fn = ca.Function("grad_h", [p], [ca.gradient(problem.casadi_field()(p), p)])

    def grad(x: Any) -> tuple[Any, Any]:
        g = fn(x)
        return g[0], g[1]

    return grad


def horizon_cost(problem: GuidanceProblem, x0: Any, omegas: Any, goal: Any = None) -> tuple[Any, dict[str, Any]]:
    """Return the cost of a symbolic yaw-rate sequence from a start pose (single shooting).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    x0 : casadi.MX or array_like, shape (3,)
        Start pose.
    omegas : casadi.MX, shape (H,)
        Yaw rates, rad/s.
    goal : casadi.MX or array_like, shape (2,), optional
        Goal; default the problem's.

    Returns
    -------
    cost : casadi.MX
        Scalar, equal to :meth:`GuidanceProblem.horizon_cost` to round-off.
    terms : dict
        Weighted ``"goal"`` and ``"obs"``.
    """
    import casadi as ca

    x = x0 if isinstance(x0, (ca.MX, ca.SX)) else ca.DM(np.asarray(x0, dtype=float).reshape(3))
    cols: list[Any] = [x]
    for k in range(int(omegas.numel())):
        x = problem.vehicle.casadi_step(x, omegas[k])
        cols.append(x)
    return path_cost(problem, ca.horzcat(*cols), goal)
