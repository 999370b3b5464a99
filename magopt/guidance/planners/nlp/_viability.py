"""Terminal viability helpers of the NLP planner (see :mod:`magopt.guidance.numpy_cost`, "Terminal viability").

The transcription bounds the turning-circle centre of one side
(:meth:`~magopt.guidance.planners.nlp._transcription.Transcription.context`);
:func:`continued` extends a shifted plan so that it stays viable.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from magopt.guidance.problem import GuidanceProblem

__all__ = ["continued"]


def continued(
    problem: GuidanceProblem, pose: NDArray[np.float64], head: NDArray[np.float64], last: float,
    goal: NDArray[np.float64], max_rate: float,
) -> NDArray[np.float64]:
    """Return yaw rates ``head`` plus one more: ``last`` repeated, or (terminal viability) the turn that keeps a circle.

    A shifted plan whose last pose was viable stays viable when its new last
    step continues on that pose's turning circle, at ``+turn_rate`` or
    ``-turn_rate`` (within the rate bound): the cheapest of the three under
    :meth:`GuidanceProblem.path_cost` from ``pose``.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation (its ``turn_rate``; ``None``: ``last`` repeated).
    pose : ndarray, shape (3,)
        Planning pose (m, m, rad).
    head : ndarray, shape (H - 1,)
        The shifted plan's yaw rates, rad/s.
    last : float
        The repeated last yaw rate, rad/s.
    goal : ndarray, shape (2,)
        Goal, metres.
    max_rate : float
        The planner's yaw-rate bound, rad/s.

    Returns
    -------
    ndarray, shape (H,)
        Yaw rates, rad/s.
    """
    om = np.concatenate([head, [last]])
    if problem.turn_rate is None:
        return om
    t = min(float(problem.turn_rate), max_rate)
    cands = np.repeat(om[None], 3, axis=0)
    cands[1, -1], cands[2, -1] = t, -t
    cost, _ = problem.path_cost(problem.vehicle.rollout(pose, cands), goal)
    return cands[int(np.argmin(cost))] if np.any(np.isfinite(cost)) else om
