"""Planners: each is a transcription of a :class:`~magopt.guidance.problem.GuidanceProblem`.

* :class:`~magopt.guidance.planners.goal.GoalPlanner` — turn toward the goal (baseline).
* :class:`~magopt.guidance.planners.dp.DPPlanner` — discrete yaw rates, exact receding-horizon DP.
* :class:`~magopt.guidance.planners.nlp.NLPPlanner` — continuous yaw rates, CasADi + IPOPT.
* :class:`~magopt.guidance.planners.eer.EERPlanner` — expected entropy reduction look-ahead.
"""

from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.planners.goal import GoalPlanner

__all__ = ["PLANNER_NAMES", "GoalPlanner", "Plan", "PlanStatus", "Planner", "build_planner"]


#: Planner names accepted by :func:`build_planner` and the ``magopt`` command.
PLANNER_NAMES: tuple[str, ...] = ("goal", "dp", "nlp", "eer")


def build_planner(name: str, problem, actions_deg=None, **options) -> Planner:  # type: ignore[no-untyped-def]
    """Build a planner by name (used by the CLI and by sweeps).

    Parameters
    ----------
    name : str
        One of :data:`PLANNER_NAMES`.
    problem : GuidanceProblem
        The problem to transcribe.
    actions_deg : sequence of float, optional
        Discrete yaw rates in deg/s for ``dp`` and ``eer`` (their defaults otherwise);
        for ``goal`` and ``nlp`` the largest magnitude sets the yaw-rate bound.
    **options
        Further keyword arguments of the planner's constructor.

    Returns
    -------
    Planner
        The planner.
    """
    from magopt.errors import InvalidInputError

    if name not in PLANNER_NAMES:
        raise InvalidInputError(f"unknown planner {name!r}; available: {', '.join(PLANNER_NAMES)}")
    if name == "goal":
        if actions_deg is not None:
            options.setdefault("max_rate_deg", max(abs(float(a)) for a in actions_deg))
        return GoalPlanner(problem, **options)
    if name == "dp":
        from magopt.guidance.planners.dp import DPPlanner

        if actions_deg is not None:
            options["actions_deg"] = list(actions_deg)
        return DPPlanner(problem, **options)
    if name == "nlp":
        from magopt.guidance.planners.nlp import NLPPlanner

        if actions_deg is not None:
            options.setdefault("max_rate_deg", max(abs(float(a)) for a in actions_deg))
        return NLPPlanner(problem, **options)
    from magopt.guidance.planners.eer import EERPlanner

    if actions_deg is not None:
        options["actions_deg"] = list(actions_deg)
    return EERPlanner(problem, **options)
