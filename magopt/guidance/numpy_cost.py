"""The numpy face of the guidance cost, vectorised over batches of poses and paths.

The :class:`~magopt.guidance.problem.GuidanceProblem` methods
:meth:`~GuidanceProblem.stage_terms` and :meth:`~GuidanceProblem.path_cost`
call these functions; :mod:`magopt.guidance.casadi_cost` is the CasADi face
of the same cost.

Cost
----
For a predicted path ``x_0 .. x_H`` (``x_0`` the planning state), the cost is
the paper's sum of stage costs over ``j = 1 .. H`` with per-stage weights
(:func:`stage_weights`)::

    J = sum_j goal_w[j] G_j + sum_j info_w[j] I_j

With ``normalize=True`` (the default) the terms are made dimensionless so the
weights mean the same on any map, speed and noise level:

* ``G_j = D(x_j) - D(x_{j-1})`` with ``D = distance to the goal / l``
  (:meth:`GuidanceProblem.cost_to_go`, ``l = V dt``): the progress per step,
  in ``[-1, 1]``; ``-1`` is a step straight at the goal. (The paper's
  ``dist^2``, even divided by the start-goal distance, barely differs between
  candidate sequences over a short horizon, so any ``W_obs > 0`` lets the
  information term win and the vehicle loiters.)
* ``I_j = tanh((m(x_j) - median) / IQR)`` — the information metric (see
  :mod:`magopt.guidance.objectives`) centred by its median and divided by its
  interquartile range over a fixed lattice of the map (48 x 48 positions x 8
  headings at most, computed once per problem, :attr:`GuidanceProblem.normalization`),
  then squashed into ``(-1, 1)`` like the goal term (``squash=False`` keeps
  the linear standardised value). For ``"fisher"``, whose value belongs to
  the whole path, the single term is ``sum_j info_w[j] a_j * tanh((m(path) -
  median) / IQR)`` with the statistics taken over straight ``H``-step paths
  (``a_j = 1`` unless the mission arrives, below). For ``"belief_trace"`` the
  term of stage ``j`` is ``I_j = trace(P_j) / trace(P_0 + j Q) - 1`` in ``[-1, 0]``,
  ``P_j`` the position covariance predicted along the path from the planning
  belief's (:func:`planning_cov`) with the vehicle's process noise ``Q`` and one
  linearised reading per stage (:func:`magopt.guidance.metrics.trace_update`):
  scale-free as it stands (no lattice statistics, no ``tanh``), it has
  diminishing returns (a second pass over a feature teaches less than the first)
  and it knows the timing (a reading early lowers every later stage's trace).
  To it is added the pose's squashed :meth:`GuidanceProblem.information_level`
  (the single-reading bound, :func:`magopt.guidance.metrics.single_reading_bound`,
  standardised over the map), the price ``goal_term="route"`` puts on each step of
  the rest of the way: ``I_j = tanh(level(x_j)) + trace(P_j) / trace(P_0 + j Q) - 1``
  in ``(-2, 1)``. Without it the horizon was priced blind where readings are weak:
  on the real grid window of the README the covariance terms of a horizon's
  candidates spread 100 times less than the route's term, so only the horizon's
  end steered, and the longer the horizon the more the path cut across flat ground
  on its way there.

``info_w[j] = W_obs``. The goal weights depend on ``goal_term``:

* ``"cost_to_go"``: ``goal_w = W_goal + W_obs``. The mission's
  information cost is the sum over *all* its steps of ``1 + I_j >= 0`` (the
  term shifted to be 0 at the most informative level), and a step not made
  within the horizon must be made later. The horizon cost is therefore the
  horizon's terms plus the cost of the rest of the way, ``D(x_H)`` steps at
  ``W_goal`` each and at the map's median information (``1 + tanh(0) = 1``,
  :data:`TO_GO_INFORMATION`) — which, up to constants common to every
  candidate, is the formula above. Without it (``"progress"``) the rest of
  the way is implicitly priced at the *most* informative level, the
  progress sum telescopes to ``D(x_H) - D(x_0)`` whenever the vehicle
  arrives, and long horizons postpone arrival: measured on ``lab`` (paper
  settings, 8 paired seeds, DP H = 8, ``W_obs = 1.5``) 17 % of runs reached
  the goal with ``"progress"``, 0 % with ``"discounted"`` (0.9), 100 % with
  ``"cost_to_go"``.
* ``"route"`` (default): as ``"cost_to_go"``, and the rest of the way is
  priced at the information of the best route from ``x_H`` to the goal
  instead of the median: the goal term gains ``W_obs (E(x_H) - E(x_0))`` with
  the field ``E`` of :mod:`magopt.guidance.route` (:func:`goal_cost`). It is
  the default because it beat ``"cost_to_go"`` on every map measured, for DP,
  the NLP and EER (README, "Horizons with goal_term='route'").

  The mission ends at the goal, and a horizon that reaches the goal disk
  must not be scored as if it went on: with ``"cost_to_go"`` a stage ``j``
  inside the disk (:attr:`GuidanceProblem.goal_radius`) has ended the mission,
  so its information term is dropped and it counts as a full step of progress.
  With the "still travelling" weight ``a_j = clip((d(x_j) - r) / l, 0, 1)``
  (:func:`magopt.guidance.normalization.arrival_weight`; ``d`` the distance to
  the goal, ``r`` the goal radius)::

      J = sum_j goal_w[j] (G_j - (1 - a_j)) + sum_j info_w[j] a_j I_j

  which is the formula above wherever the horizon stays a step outside the
  disk. Without it, once the goal is within the horizon the vehicle is free
  to spend the remaining stages anywhere (the progress sum only sees where
  the horizon ends) and the information term makes it circle an informative
  spot before arriving, one more replanning at a time: measured on
  ``gaussian`` (DP-seeded NLP, H = 20, 20 paired seeds, ``W_obs = 1.5``) the
  vehicle orbited the goal and 5 of 20 runs hit the step limit. An arrived
  stage is worth ``goal_w = W_goal + W_obs``, at least ``W_goal`` more than
  any stage spent circling (``goal_w G + info_w I >= -W_obs``).
* ``"progress"``: ``goal_w = W_goal`` (magopt before issue 11).
* ``"discounted"``: ``goal_w = W_goal discount^(j - 1)``.

``stages="paper"`` zeroes the weights of stage 1 (the sum
``j = k + 1 .. k + p - 1`` of the paper's equation as printed).

Why this default: see :mod:`magopt.guidance.normalization` (measured on the ``lab`` map).

With ``normalize=False`` the terms are the paper's raw ones, ``goal_w = W_goal``:
``G_j = d_j^2`` (m^2) and ``I_j = m(x_j)`` (``m(path)`` once for ``"fisher"``),
and the determinant regularisation defaults to ``1e-9`` of its median so that
``"inv_det"`` is the paper's ``1/det O_G``.

Sequences with a predicted position outside :meth:`GuidanceProblem.inside`
are infeasible: the numpy face gives them an infinite cost. The CasADi face
cannot see the map edge (its B-spline is 0 outside the grid): NLP
transcriptions add the bounds of :attr:`GuidanceProblem.inner_bounds` as
constraints.

Terminal viability
------------------
With :attr:`GuidanceProblem.turn_rate` a path is feasible only if it has
arrived (a predicted position ``x_j``, ``j = 1 .. H``, in the goal disk,
``d(x_j) <= goal_radius`` with the smoothed distance of
:func:`magopt.guidance.normalization.distance`: the mission ends there, what
follows is never flown) or its last pose ``x_H`` can turn at ``+turn_rate`` or
``-turn_rate`` forever inside :attr:`GuidanceProblem.inner_bounds` (the box;
masked cells stay the per-position rule). Arrival anywhere, not only at
``x_H``, keeps the rule recursively feasible: the plan of the next step can
continue the shifted plan (a path through the disk keeps its arrived stage
until the vehicle is there; a viable last pose continues on its circle). Turning at ``omega`` from ``x_H``,
the discrete unicycle (:meth:`Unicycle.rollout`: a step ``l`` along the
heading, then a turn by ``phi = omega dt``) visits the vertices of a regular
polygon on the circle of radius ``R = l / (2 sin(phi / 2))`` whose centre is
``p_H + (l / 2) u(theta_H) + sign(omega) A n(theta_H)``, ``A = l / (2 tan(phi / 2))``
(``u`` the heading, ``n`` its left normal): the first chord starts at ``p_H``
along ``theta_H`` and the centre lies on its bisector. The pose is viable when
one of the two circles lies in the box (:func:`turn_circles`, :func:`viable`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError
from magopt.estimation.vehicle import as_poses
from magopt.guidance import metrics, route
from magopt.guidance import normalization as norm

if TYPE_CHECKING:
    from magopt.guidance.problem import GuidanceProblem

__all__ = [
    "TO_GO_INFORMATION",
    "goal_cost",
    "path_cost",
    "planning_cov",
    "process_variance",
    "stage_terms",
    "stage_weights",
    "travelling",
    "turn_circles",
    "viability_constants",
    "viable",
    "viable_paths",
]

#: Information term per step assumed for the rest of the way by ``goal_term="cost_to_go"``:
#: the shifted term ``1 + I`` at the map's median metric (``I = tanh(0) = 0``).
TO_GO_INFORMATION = 1.0


def stage_weights(problem: GuidanceProblem, h: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the weights of the goal and information terms of stages ``j = 1 .. h``.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation (weights, ``goal_term``, ``discount``, ``stages``).
    h : int
        Number of stages.

    Returns
    -------
    goal_w, info_w : ndarray, shape (h,)
        ``cost = sum_j goal_w[j] G_j + sum_j info_w[j] I_j`` (dimensionless
        with ``normalize``). ``"cost_to_go"``: ``goal_w = W_goal + W_obs``
        (see the module notes); ``"progress"``: ``W_goal``; ``"discounted"``:
        ``W_goal discount^(j - 1)``; ``info_w = W_obs``. ``stages="paper"``
        zeroes stage 1.
    """
    gw = np.full(h, float(problem.w_goal))
    if problem.normalize:
        if problem.goal_term in ("cost_to_go", "route"):
            gw = gw + float(problem.w_obs) * TO_GO_INFORMATION
        elif problem.goal_term == "discounted":
            gw = gw * float(problem.discount) ** np.arange(h)
    iw = np.full(h, float(problem.w_obs))
    if problem.stages == "paper":
        gw[0] = 0.0
        iw[0] = 0.0
    return gw, iw


def goal_cost(problem: GuidanceProblem, states: ArrayLike, goal: ArrayLike | None = None) -> NDArray[np.float64]:
    """Return the weighted goal term of paths ``(B, n + 1, 3)`` (:meth:`GuidanceProblem.goal_cost`).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    states : array_like, shape (B, n + 1, 3)
        Paths, ``x_0`` the planning state; any ``n >= 1``.
    goal : array_like, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    ndarray, shape (B,)
        ``sum_j goal_w[j] G_j`` (:func:`stage_weights`), with the arrived
        stages' ``- goal_w[j] (1 - a_j)`` when :attr:`GuidanceProblem.arrival`
        and the route term ``W_obs (E(x_n) - E(x_0))`` with ``goal_term="route"``
        (:func:`magopt.guidance.route.path_term`); never infinite.
    """
    st = np.asarray(states, dtype=float)
    if st.ndim != 3 or st.shape[2] != 3 or st.shape[1] < 2:
        raise InvalidInputError(f"states must have shape (B, n + 1, 3) with n >= 1, got {st.shape}")
    g = problem.goal_for(goal)
    gw, _ = stage_weights(problem, st.shape[1] - 1)
    if not problem.normalize:
        return _goal_part(problem, st, g, gw, None, None)
    d = norm.distance(st[:, :, :2], g, problem.normalization.step_length)
    return _goal_part(problem, st, g, gw, d, _arrival(problem, d) if problem.arrival else None)


def _arrival(problem: GuidanceProblem, d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return the arrival weights ``a_j`` of stages ``1 .. n`` from distances ``d`` (B, n + 1), metres."""
    return norm.arrival_weight(d[:, 1:], float(problem.goal_radius), problem.normalization.step_length)  # type: ignore[arg-type]


def _goal_part(
    problem: GuidanceProblem, st: NDArray[np.float64], g: NDArray[np.float64], gw: NDArray[np.float64],
    d: NDArray[np.float64] | None, a: NDArray[np.float64] | None,
) -> NDArray[np.float64]:
    """:func:`goal_cost` from checked paths, goal and weights, the distances ``d`` and arrival weights ``a``.

    ``d`` (B, n + 1) is ``None`` without ``normalize`` (the paper's squared distances), ``a`` (B, n)
    without :attr:`GuidanceProblem.arrival`.
    """
    if d is not None:
        G = np.diff(d, axis=1) / problem.normalization.step_length
        if a is not None:
            G = G - (1.0 - a)
        out = G @ gw
        if route.uses_route(problem):
            out = out + route.path_term(problem, st, g)
        return np.asarray(out)
    return np.asarray(np.sum((st[:, 1:, :2] - g) ** 2, axis=2) @ gw)


def travelling(
    problem: GuidanceProblem, states: NDArray[np.float64], goal: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Return the "still travelling" weights ``a_j`` of the stages of paths ``(B, n + 1, 3)``.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    states : ndarray, shape (B, n + 1, 3)
        Paths, ``x_0`` the planning state.
    goal : array_like, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    ndarray, shape (B, n)
        :func:`magopt.guidance.normalization.arrival_weight` of ``x_1 .. x_n``
        when :attr:`GuidanceProblem.arrival`, else ones.
    """
    st = np.asarray(states, dtype=float)
    if not problem.arrival:
        return np.ones(st.shape[:2], dtype=float)[:, 1:]
    return _arrival(problem, norm.distance(st[:, :, :2], problem.goal_for(goal), problem.normalization.step_length))


def stage_terms(
    problem: GuidanceProblem, pose_prev: ArrayLike, pose: ArrayLike, goal: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the unweighted goal and information terms of one stage (:meth:`GuidanceProblem.stage_terms`).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    pose_prev, pose : array_like, shape (N, 3)
        Poses before and after the step.
    goal : array_like, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    goal_term, info_term : ndarray, shape (N,)
        ``G`` and ``I``.
    """
    if not problem.stage_additive:
        raise InvalidInputError(
            f"metric {problem.metric!r} is accumulated over the path; use path_cost / casadi_path_cost"
        )
    g = problem.goal_for(goal)
    prev = as_poses(pose_prev, "pose_prev")
    cur = as_poses(pose, "pose")
    nz = problem.normalization
    if problem.normalize:
        ell = nz.step_length
        gt = norm.progress(norm.distance(prev[:, :2], g, ell), norm.distance(cur[:, :2], g, ell), ell)
    else:
        gt = np.sum((cur[:, :2] - g) ** 2, axis=1)
    it = problem.squash_term((problem.metric_values(cur) - nz.info_center) / nz.info_scale)
    return gt, it


def path_cost(
    problem: GuidanceProblem, states: ArrayLike, goal: ArrayLike | None = None, check_feasible: bool = True,
    cov: Any = None,
) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
    """Return the cost of predicted paths ``(B, H + 1, 3)`` (:meth:`GuidanceProblem.path_cost`).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    states : array_like, shape (B, H + 1, 3)
        Paths, ``x_0`` the planning state.
    goal : array_like, shape (2,), optional
        Goal override, metres.
    check_feasible : bool
        Give infeasible paths an infinite cost.
    cov : Belief or array_like, shape (2, 2) or (3, 3), optional
        Planning position covariance of ``"belief_trace"``, m^2 (:func:`planning_cov`).

    Returns
    -------
    cost : ndarray, shape (B,)
        The cost.
    terms : dict of str to ndarray, shape (B,)
        Weighted ``"goal"`` and ``"obs"``.
    """
    st = np.asarray(states, dtype=float)
    if st.ndim != 3 or st.shape[2] != 3 or st.shape[1] < 2:
        raise InvalidInputError(f"states must have shape (B, H + 1, 3) with H >= 1, got {st.shape}")
    b, n1, _ = st.shape
    h = n1 - 1
    nz = problem.normalization
    g = problem.goal_for(goal)
    gw, iw = stage_weights(problem, h)
    # the distances and arrival weights once, for the goal term and the information term
    d = norm.distance(st[:, :, :2], g, nz.step_length) if problem.normalize else None
    arrived = _arrival(problem, d) if d is not None and problem.arrival else None  # (arrival implies normalize)
    goal_t = _goal_part(problem, st, g, gw, d, arrived)
    ok = problem.feasible(st, g) if check_feasible else np.ones(b, dtype=bool)
    if problem.w_obs > 0:
        stage = st[:, 1:, :].reshape(-1, 3)
        a = np.ones((b, h)) if arrived is None else arrived
        if problem.stage_additive:
            vals = problem.metric_values(stage).reshape(b, h)
            obs = (a * problem.squash_term((vals - nz.info_center) / nz.info_scale)) @ iw
        elif problem.metric == "belief_trace":
            gr, _ = norm.clamped_derivatives(problem.map, stage[:, :2])
            s2 = float(problem.sigma) ** 2
            c0, q = planning_cov(problem, cov), process_variance(problem)
            ratios = metrics.belief_trace_ratios(gr.reshape(b, h, 2), c0, q, s2)
            # the pose's level (problem.information_level) from the same gradients
            one = metrics.single_reading_bound(gr[:, 0], gr[:, 1], 1.0 / nz.prior_std**2, 1.0 / s2)
            lev = problem.squash_term((one - nz.pose_median) / nz.pose_iqr).reshape(b, h)
            obs = (a * (ratios + lev)) @ iw
        else:
            gr, _ = norm.clamped_derivatives(problem.map, stage[:, :2])
            info = np.einsum("ni,nj->nij", gr, gr) / float(problem.sigma) ** 2
            val = metrics.fisher_metric(info.reshape(b, h, 2, 2).sum(axis=1), nz.prior_std)
            z = (val - nz.info_center) / nz.info_scale
            obs = ((a @ iw) if problem.normalize else problem.w_obs) * problem.squash_term(z)
    else:
        obs = np.zeros(b)
    obs = np.where(ok, obs, np.inf)
    cost = np.where(ok, goal_t + obs, np.inf)
    return cost, {"goal": goal_t, "obs": obs}


def process_variance(problem: GuidanceProblem) -> float:
    """Position process-noise variance per step and axis of ``"belief_trace"``, m^2 (the vehicle's ``sigma_xy^2``).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.

    Returns
    -------
    float
        ``q``.
    """
    return float(problem.vehicle.noise_std[0]) ** 2


def planning_cov(problem: GuidanceProblem, cov: Any = None) -> NDArray[np.float64]:
    """Return the planning position covariance of ``"belief_trace"``, m^2.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation (its ``prior_std``).
    cov : Belief or array_like, shape (2, 2) or (3, 3), optional
        A belief (its ``cov``) or a covariance (the position block is used). ``None``,
        or a covariance whose trace is not positive (a point belief), gives
        ``prior_std^2 I``.

    Returns
    -------
    ndarray, shape (2, 2)
        Symmetric, finite.

    Raises
    ------
    InvalidInputError
        If ``cov`` is not finite or has a wrong shape.
    """
    prior = float(problem.normalization.prior_std) ** 2 * np.eye(2)
    if cov is None:
        return prior
    c = np.asarray(getattr(cov, "cov", cov), dtype=float)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] not in (2, 3):
        raise InvalidInputError(f"cov must be a (2, 2) or (3, 3) covariance (m^2), got shape {c.shape}")
    c = c[:2, :2]
    if not np.all(np.isfinite(c)):
        raise InvalidInputError(f"cov must be finite, got {c.tolist()}")
    if c[0, 0] + c[1, 1] <= 0.0:
        return prior
    return 0.5 * (c + c.T)


def turn_circles(
    poses: ArrayLike, turn_rate: float, dt: float, step_length: float
) -> tuple[NDArray[np.float64], float]:
    """Circles of the discrete unicycle turning for ever at ``+turn_rate`` and ``-turn_rate`` from poses.

    Parameters
    ----------
    poses : array_like, shape (..., 3)
        Start poses ``[x, y, theta]`` (m, m, rad).
    turn_rate : float
        Yaw rate magnitude, rad/s (> 0, ``turn_rate * dt <= pi``).
    dt : float
        Step, s.
    step_length : float
        ``l = V dt``, metres.

    Returns
    -------
    centres : ndarray, shape (..., 2, 2)
        ``centres[..., 0, :]`` the centre turning left (``+turn_rate``),
        ``centres[..., 1, :]`` turning right, metres.
    radius : float
        ``R = l / (2 sin(turn_rate dt / 2))``, metres; every later position lies on the circle.
    """
    p = np.asarray(poses, dtype=float)
    h, across, radius = _circle_offsets(turn_rate, dt, step_length)
    c = np.cos(p[..., 2])
    s = np.sin(p[..., 2])
    mx = p[..., 0] + h * c
    my = p[..., 1] + h * s
    out = np.empty((*p.shape[:-1], 2, 2))
    out[..., 0, 0] = mx - across * s
    out[..., 0, 1] = my + across * c
    out[..., 1, 0] = mx + across * s
    out[..., 1, 1] = my - across * c
    return out, radius


def _circle_offsets(turn_rate: float, dt: float, step_length: float) -> tuple[float, float, float]:
    """``(l / 2, A, R)`` of :func:`turn_circles`, metres."""
    half = 0.5 * float(turn_rate) * float(dt)
    h = 0.5 * float(step_length)
    return h, h * math.cos(half) / math.sin(half), h / math.sin(half)


def viable(problem: GuidanceProblem, poses: ArrayLike, goal: ArrayLike | None = None) -> NDArray[np.bool_]:
    """Whether last poses of paths can end the mission or turn for ever inside the box (module notes).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation; without :attr:`~GuidanceProblem.turn_rate` every pose is viable.
    poses : array_like, shape (..., 3)
        Terminal poses ``x_H`` (m, m, rad).
    goal : array_like, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    ndarray of bool, shape (...)
        ``True`` where arrived (``d <= goal_radius``) or a turning circle lies in :attr:`~GuidanceProblem.inner_bounds`.
    """
    p = np.asarray(poses, dtype=float)
    if problem.turn_rate is None:
        return np.ones(p.shape[:-1], dtype=bool)
    ell = float(problem.vehicle.step_length)
    centres, radius = turn_circles(p, float(problem.turn_rate), float(problem.vehicle.dt), ell)
    (x0, x1), (y0, y1) = problem.inner_bounds
    cx = centres[..., 0]
    cy = centres[..., 1]
    inside = (cx >= x0 + radius) & (cx <= x1 - radius) & (cy >= y0 + radius) & (cy <= y1 - radius)
    arrived = norm.distance(p[..., :2], problem.goal_for(goal), ell) <= float(problem.goal_radius)  # type: ignore[arg-type]
    return np.asarray(arrived | np.any(inside, axis=-1))


def viable_paths(problem: GuidanceProblem, states: ArrayLike, goal: ArrayLike | None = None) -> NDArray[np.bool_]:
    """Whether paths have arrived (a position after the start in the goal disk) or end :func:`viable`.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation; without :attr:`~GuidanceProblem.turn_rate` every path passes.
    states : array_like, shape (..., H + 1, 3)
        Paths ``x_0 .. x_H`` (m, m, rad); ``x_0`` is not checked.
    goal : array_like, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    ndarray of bool, shape (...)
        The terminal viability rule of the module notes.
    """
    st = np.asarray(states, dtype=float)
    ok = viable(problem, st[..., -1, :], goal)
    if problem.turn_rate is None or st.shape[-2] < 3:
        return ok
    d = norm.distance(st[..., 1:-1, :2], problem.goal_for(goal), float(problem.vehicle.step_length))
    return np.asarray(ok | np.any(d <= float(problem.goal_radius), axis=-1))  # type: ignore[arg-type]


def viability_constants(problem: GuidanceProblem) -> tuple[NDArray[np.float64], float, float, float]:
    """Return the terminal viability rule as constants of the compiled searches.

    A terminal pose ``(px, py, cos, sin)`` at smoothed distance ``d`` is viable when
    ``d <= goal_radius``, or when ``px, py`` keep ``far`` from every side of the inner
    box, or when a centre ``(px + h cos -+ A sin, py + h sin +- A cos)`` lies in ``box``.
    Without :attr:`~GuidanceProblem.turn_rate` the box is infinite, ``far = -inf`` and
    ``h = A = 0``, so the same arithmetic passes every pose (no flag branch).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.

    Returns
    -------
    box : ndarray, shape (4,)
        ``[x0 + R, x1 - R, y0 + R, y1 - R]``: where a circle's centre may lie, metres.
    h, across : float
        ``l / 2`` and ``A`` of :func:`turn_circles`, metres.
    far : float
        ``2 R``: a position this far from each side is viable at any heading, metres.
    """
    if problem.turn_rate is None:
        return np.array([-np.inf, np.inf, -np.inf, np.inf]), 0.0, 0.0, -np.inf
    h, across, radius = _circle_offsets(
        float(problem.turn_rate), float(problem.vehicle.dt), float(problem.vehicle.step_length)
    )
    (x0, x1), (y0, y1) = problem.inner_bounds
    return np.array([x0 + radius, x1 - radius, y0 + radius, y1 - radius]), h, across, 2.0 * radius
