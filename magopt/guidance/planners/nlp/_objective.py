"""The NLP's objective on its local coordinates (SX): the formulas of :meth:`GuidanceProblem.path_cost`.

Positions are in step lengths relative to the planning pose (see
:mod:`magopt.guidance.planners.nlp`), the map around each stage is a
:class:`~magopt.guidance.planners.nlp.local_field.LocalField` whose
coefficients are NLP parameters, and the per-pose metric of the usual two
Lie-derivative rows is written out for a square observability matrix.
``tests/test_nlp.py`` holds it equal to the numpy face.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from magopt.guidance import numpy_cost, route
from magopt.guidance.metrics import (
    MIN_EIG_SMOOTH,
    casadi_metric,
    metric_id,
    single_reading_bound,
    trace_inverse,
    trace_ratio,
    trace_update,
)
from magopt.guidance.planners.nlp.local_field import LocalField
from magopt.guidance.problem import GuidanceProblem

if TYPE_CHECKING:
    import casadi

__all__ = ["sx_cost"]


def _square_metric(obs: Any, name: str, eps: float) -> Any:
    """Return a metric of ``O^T O`` for a square 2 x 2 ``O``, using ``det(O^T O) = det(O)^2``.

    The same values as :func:`magopt.guidance.metrics.casadi_metric` (identities, not
    approximations), but ``a d - b^2`` of a nearly singular Grammian loses
    digits that IPOPT's derivatives and its derivative checker need (measured:
    ``casadi_metric(O^T O)`` makes the checker flag 1-20 entries per metric at
    12 random poses on the ``gaussian`` map, this form none).
    """
    import casadi as ca

    a = obs[0, 0] ** 2 + obs[1, 0] ** 2
    d = obs[0, 1] ** 2 + obs[1, 1] ** 2
    b = obs[0, 0] * obs[0, 1] + obs[1, 0] * obs[1, 1]
    det = (obs[0, 0] * obs[1, 1] - obs[0, 1] * obs[1, 0]) ** 2
    delta2 = math.sqrt(eps)
    mid = metric_id(name)
    if mid == 0:
        return 1.0 / (det + eps)
    if mid == 1:
        return -ca.log(det + eps)
    if mid == 2:
        return (a + d + 2.0 * delta2) / (det + delta2 * (a + d) + eps)
    # lambda_min = t/2 - r with r = sqrt(((a - d)/2)^2 + b^2 + s); (t/2 - r)(t/2 + r) = det - s
    s = (MIN_EIG_SMOOTH * delta2) ** 2
    r = ca.sqrt((0.5 * (a - d)) ** 2 + b * b + s)
    lam = (det - s) / (0.5 * (a + d) + r)
    return -ca.log(lam + delta2)


def sx_cost(
    problem: GuidanceProblem, fields: Sequence[LocalField], S: Any, goal: Any, Ps: Sequence[Any], origin: Any,
    cov: Any,
) -> Any:
    """Horizon cost on NLP coordinates (SX), the formulas of :meth:`GuidanceProblem.path_cost`.

    ``fields[j - 1]`` with parameters ``Ps[j - 1]`` is the map around stage ``j``; ``origin``
    (metres) is where the NLP coordinates start, for the route term (``goal_term="route"``: the
    field of the problem's goal); ``cov`` ``[pxx, pxy, pyy]`` (m^2) the planning covariance of
    ``"belief_trace"``.
    """
    import casadi as ca

    nz = problem.normalization
    ell = nz.step_length
    n1 = int(S.shape[1])
    h = n1 - 1
    funcs: dict[tuple[int, int], casadi.Function] = {}

    def stage_function(f: LocalField) -> casadi.Function:
        fn = funcs.get(f.shape)
        if fn is not None:
            return fn
        xi = ca.SX.sym("xi", 2)
        P = ca.SX.sym("P", f.n_params)
        g_xi, H_xi = f.derivatives(xi, P)
        grad = g_xi / ell  # nT/m
        if problem.stage_additive:
            th = ca.SX.sym("theta")
            rows = [grad.T]
            if int(problem.lie_order) >= 2:
                # l * Hessian(m) * [cos, sin] with Hessian(m) = H_xi / l^2
                rows.append((ca.mtimes(H_xi, ca.vertcat(ca.cos(th), ca.sin(th))) / ell).T)
            obs = ca.vertcat(*rows)
            if len(rows) == 2:
                val = _square_metric(obs, problem.metric, nz.eps)
            else:
                val = casadi_metric(ca.mtimes(obs.T, obs), problem.metric, nz.eps)
            fn = ca.Function("metric", [xi, th, P], [val])
        elif problem.metric == "belief_trace":
            fn = ca.Function("grad", [xi, P], [grad])
        else:
            fn = ca.Function("info", [xi, P], [ca.mtimes(grad, grad.T) / float(problem.sigma) ** 2])
        funcs[f.shape] = fn
        return fn

    # the smoothed distance of every stage once (SX does not merge repeated subexpressions)
    dist = [ca.sqrt((S[0, j] - goal[0]) ** 2 + (S[1, j] - goal[1]) ** 2 + 1e-12) for j in range(n1)]
    gw, iw = problem.stage_weights(h)
    # "still travelling" weights (numpy_cost): clip((d - r) / l, 0, 1), here in step lengths
    radius = float(problem.goal_radius) / ell  # type: ignore[arg-type]
    travel = [ca.fmin(ca.fmax(d - radius, 0.0), 1.0) if problem.arrival else 1.0 for d in dist]
    cost: Any = 0
    for j in range(1, n1):
        if problem.normalize:
            gt = dist[j] - dist[j - 1]
            if problem.arrival:
                gt = gt - (1.0 - travel[j])
            cost = cost + float(gw[j - 1]) * gt
        else:
            cost = cost + float(gw[j - 1]) * ell**2 * ((S[0, j] - goal[0]) ** 2 + (S[1, j] - goal[1]) ** 2)
    if route.uses_route(problem):
        e = route.field(problem).casadi()
        cost = cost + float(problem.w_obs) * (e(origin + ell * S[0:2, h]) - e(origin))
    if problem.w_obs > 0:
        if problem.stage_additive:
            for j in range(1, n1):
                if iw[j - 1] == 0.0:
                    continue
                val = stage_function(fields[j - 1])(S[0:2, j], S[2, j], Ps[j - 1])
                term = problem.casadi_squash((val - nz.info_center) / nz.info_scale)
                cost = cost + float(iw[j - 1]) * travel[j] * term
        elif problem.metric == "belief_trace":
            q = numpy_cost.process_variance(problem)
            s2 = float(problem.sigma) ** 2
            P0 = (cov[0], cov[1], cov[2])
            for j in range(1, n1):
                gr = stage_function(fields[j - 1])(S[0:2, j], Ps[j - 1])
                P0 = trace_update(*P0, gr[0], gr[1], q, s2)
                ratio = trace_ratio(P0[0], P0[2], cov[0] + cov[2], q, j)
                one = single_reading_bound(gr[0], gr[1], 1.0 / nz.prior_std**2, 1.0 / s2)
                ratio = ratio + problem.casadi_squash((one - nz.pose_median) / nz.pose_iqr)
                cost = cost + float(iw[j - 1]) * travel[j] * ratio
        else:
            F = ca.SX.eye(2) / nz.prior_std**2
            for j in range(1, n1):
                F = F + stage_function(fields[j - 1])(S[0:2, j], Ps[j - 1])
            val = trace_inverse(F[0, 0], 0.5 * (F[0, 1] + F[1, 0]), F[1, 1])
            if problem.normalize:
                fac: Any = sum(float(iw[j - 1]) * travel[j] for j in range(1, n1))
            else:
                fac = problem.w_obs
            cost = cost + fac * problem.casadi_squash((val - nz.info_center) / nz.info_scale)
    return cost
