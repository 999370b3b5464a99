"""The numpy face of the guidance cost, vectorised over batches of poses and paths.

The :class:`~magopt.guidance.problem.GuidanceProblem` methods
:meth:`~GuidanceProblem.stage_terms` and :meth:`~GuidanceProblem.path_cost`
call these functions; :mod:`magopt.guidance.casadi_cost` is the CasADi face
of the same cost.

Cost
----
For a predicted path ``x_0 .. x_H`` (``x_0`` the planning state), the cost is
the paper's sum of stage costs over ``j = 1 .. H``::

    J = W_goal * sum_j G_j + W_obs * sum_j I_j

With ``normalize=True`` (the default) the terms are made dimensionless so the
weights mean the same on any map, speed and noise level:

* ``G_j = (d_j - d_{j-1}) / l`` — the change of the distance to the goal per
  metre travelled (``l = V dt``), in ``[-1, 1]``; ``-1`` is a step straight at
  the goal. Its sum telescopes to ``(d_H - d_0) / l``. (The paper's
  ``dist^2``, even divided by the start-goal distance, barely differs between
  candidate sequences over a short horizon, so any ``W_obs > 0`` lets the
  information term win and the vehicle loiters.)
* ``I_j = tanh((m(x_j) - median) / IQR)`` — the information metric (see
  :mod:`magopt.guidance.objectives`) centred by its median and divided by its
  interquartile range over a fixed lattice of the map (48 x 48 positions x 8
  headings at most, computed once per problem, :attr:`GuidanceProblem.normalization`),
  then squashed into ``(-1, 1)`` like the goal term (``squash=False`` keeps
  the linear standardised value). For ``"fisher"``, whose value belongs to
  the whole path, the single term is ``H * tanh((m(path) - median) / IQR)``
  with the statistics taken over straight ``H``-step paths.

Why this default: see :mod:`magopt.guidance.normalization` (measured on the ``lab`` map).

With ``normalize=False`` the terms are the paper's raw ones:
``G_j = d_j^2`` (m^2) and ``I_j = m(x_j)`` (``m(path)`` once for ``"fisher"``).

Sequences with a predicted position outside :meth:`GuidanceProblem.inside`
are infeasible: the numpy face gives them an infinite cost. The CasADi face
cannot see the map edge (its B-spline is 0 outside the grid): NLP
transcriptions add the bounds of :attr:`GuidanceProblem.inner_bounds` as
constraints.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError
from magopt.estimation.vehicle import as_poses
from magopt.guidance import metrics
from magopt.guidance import normalization as norm

if TYPE_CHECKING:
    from magopt.guidance.problem import GuidanceProblem

__all__ = ["path_cost", "stage_terms"]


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
        raise InvalidInputError("metric 'fisher' is accumulated over the path; use path_cost / casadi_path_cost")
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
    problem: GuidanceProblem, states: ArrayLike, goal: ArrayLike | None = None, check_feasible: bool = True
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
    g = problem.goal_for(goal)
    b, n1, _ = st.shape
    h = n1 - 1
    nz = problem.normalization
    if problem.normalize:
        d = norm.distance(st[:, :, :2], g, nz.step_length)
        goal_sum = np.sum(np.diff(d, axis=1), axis=1) / nz.step_length
    else:
        goal_sum = np.sum(np.sum((st[:, 1:, :2] - g) ** 2, axis=2), axis=1)
    ok = problem.feasible(st) if check_feasible else np.ones(b, dtype=bool)
    if problem.w_obs > 0:
        stage = st[:, 1:, :].reshape(-1, 3)
        if problem.stage_additive:
            vals = problem.metric_values(stage).reshape(b, h)
            info_sum = np.sum(problem.squash_term((vals - nz.info_center) / nz.info_scale), axis=1)
        else:
            gr, _ = norm.clamped_derivatives(problem.map, stage[:, :2])
            info = np.einsum("ni,nj->nij", gr, gr) / float(problem.sigma) ** 2
            val = metrics.fisher_metric(info.reshape(b, h, 2, 2).sum(axis=1), nz.prior_std)
            z = (val - nz.info_center) / nz.info_scale
            info_sum = (h if problem.normalize else 1.0) * problem.squash_term(z)
        obs = problem.w_obs * info_sum
    else:
        obs = np.zeros(b)
    goal_t = problem.w_goal * goal_sum
    obs = np.where(ok, obs, np.inf)
    cost = np.where(ok, goal_t + obs, np.inf)
    return cost, {"goal": goal_t, "obs": obs}
