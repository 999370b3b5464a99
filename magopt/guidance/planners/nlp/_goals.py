"""Goal overrides of an NLP whose goal term carries the route field: one NLP per goal.

With ``goal_term="route"`` the field ``E`` of the goal is part of the NLP's objective (a CasADi
interpolant of its nodes), so the goal cannot be a parameter as with the cost to go. A plan
for another goal is made by an :class:`~magopt.guidance.planners.nlp.planner.NLPPlanner` with
the same options on ``problem.with_(goal=goal)``, built on first use (the field and the NLP:
a fraction of a second on ``lab``) and kept for the planner's last :data:`magopt.guidance.route.CACHE_GOALS` goals,
each with its own warm start.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from magopt.guidance import route

if TYPE_CHECKING:
    from magopt.guidance.planners.nlp.planner import NLPPlanner

__all__ = ["other_goal", "planner_for_goal"]


def other_goal(planner: NLPPlanner, goal: NDArray[np.float64]) -> bool:
    """Whether ``goal`` needs an NLP of its own: the route term is on and the goal is not the problem's.

    Parameters
    ----------
    planner : NLPPlanner
        The planner asked to plan.
    goal : ndarray, shape (2,)
        The goal, metres.

    Returns
    -------
    bool
        ``True`` when :func:`planner_for_goal` must plan instead.
    """
    g0 = planner.problem.goal_xy
    return route.uses_route(planner.problem) and not (goal[0] == g0[0] and goal[1] == g0[1])


def planner_for_goal(planner: NLPPlanner, goal: NDArray[np.float64]) -> NLPPlanner:
    """Return the planner's twin for ``goal``: the same options on ``problem.with_(goal=goal)``, cached.

    Parameters
    ----------
    planner : NLPPlanner
        The planner asked to plan.
    goal : ndarray, shape (2,)
        The goal, metres.

    Returns
    -------
    NLPPlanner
        Built on first use; the planner keeps its last :data:`~magopt.guidance.route.CACHE_GOALS`.
    """
    cache: dict[tuple[float, float], NLPPlanner] = planner.__dict__.setdefault("_goal_planners", {})
    key = (float(goal[0]), float(goal[1]))
    twin = cache.get(key)
    if twin is None:
        p = planner
        twin = type(p)(
            p.problem.with_(goal=key), init=p.init, max_rate_deg=p.max_rate_deg,
            max_rate_change_deg=p.max_rate_change_deg, backend=p.backend, ipopt=p.ipopt,
            dp_actions_deg=p.dp_actions_deg, dp_horizon=p.dp_horizon, multistart_actions_deg=p.multistart_actions_deg,
            max_failures=p.max_failures, kink_rounds=p.kink_rounds, kink_reach=p.kink_reach,
            high_info_level=p.high_info_level, window_cells=p.window_cells, window_rounds=p.window_rounds,
            kink_iter=p.kink_iter,
        )
        if len(cache) >= route.CACHE_GOALS:
            cache.pop(next(iter(cache)))
        cache[key] = twin
    return twin
