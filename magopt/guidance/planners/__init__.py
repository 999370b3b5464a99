"""Planners: each is a transcription of a :class:`~magopt.guidance.problem.GuidanceProblem`.

* :class:`~magopt.guidance.planners.goal.GoalPlanner` — turn toward the goal (baseline).
* :class:`~magopt.guidance.planners.dp.DPPlanner` — discrete yaw rates, exact receding-horizon DP.
* :class:`~magopt.guidance.planners.nlp.NLPPlanner` — continuous yaw rates, CasADi + IPOPT.
* :class:`~magopt.guidance.planners.eer.EERPlanner` — expected entropy reduction look-ahead.

By name: :data:`PLANNERS` and :func:`make_planner` (:mod:`magopt.guidance.planners.registry`).
Shared steering rules (pursuit, turning back): :mod:`magopt.guidance.planners.steering`.
A look-ahead that ends at the goal, around any of them:
:class:`~magopt.guidance.planners.goal_limited.GoalLimitedPlanner`.
"""

from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.planners.goal import GoalPlanner
from magopt.guidance.planners.goal_limited import GoalLimitedPlanner
from magopt.guidance.planners.registry import PLANNER_NAMES, PLANNERS, build_planner, make_planner, rate_options

__all__ = [
    "PLANNERS",
    "PLANNER_NAMES",
    "GoalLimitedPlanner",
    "GoalPlanner",
    "Plan",
    "PlanStatus",
    "Planner",
    "build_planner",
    "make_planner",
    "rate_options",
]
