"""Goal-seeking baseline: turn toward the goal (what ``W_obs = 0`` means).

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5))
>>> plan = mo.GoalPlanner(prob).plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.omega.shape, bool(plan.first > 0)
((5,), True)
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import ArrayLike

from magopt import _validate
from magopt.errors import InvalidInputError
from magopt.estimation.belief import Belief, as_belief
from magopt.guidance.planners import steering
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.problem import GuidanceProblem

__all__ = ["GoalPlanner"]


class GoalPlanner(Planner):
    """Pure pursuit of the goal with a saturated yaw rate.

    At each predicted step the yaw rate is the heading error to the goal
    divided by ``dt``, clipped to ``±max_rate``. When the position two steps
    ahead would leave the map margin the planner steers toward the map centre
    instead (:func:`~magopt.guidance.planners.steering.pursuit`).

    Parameters
    ----------
    problem : GuidanceProblem
        The problem (its map, vehicle, goal, horizon and margin are used; the
        weights are ignored).
    max_rate_deg : float
        Largest yaw rate, degrees per second (> 0). Default 45, the paper's
        largest DP action.
    """

    def __init__(self, problem: GuidanceProblem, max_rate_deg: float = 45.0) -> None:
        if not isinstance(problem, GuidanceProblem):
            raise InvalidInputError(f"problem must be a GuidanceProblem, got {type(problem).__name__}")
        self.problem = problem
        self.max_rate_deg = float(_validate.positive("max_rate_deg (deg/s)", max_rate_deg))

    def plan(self, belief: Belief | ArrayLike, goal: ArrayLike | None = None) -> Plan:
        """Plan ``problem.horizon`` steps of goal pursuit from the belief mean.

        Parameters
        ----------
        belief : Belief or array_like, shape (3,)
            Current belief or pose ``[x, y, theta]`` (m, m, rad).
        goal : array_like, shape (2,), optional
            Goal override, metres.

        Returns
        -------
        Plan
            ``omega`` (H,) in rad/s, predicted ``states`` (H + 1, 3); cost is
            the predicted final distance to the goal (m).
        """
        t0 = time.perf_counter()
        prob = self.problem
        g = prob.goal_for(goal)
        pose = as_belief(belief).mean
        veh = prob.vehicle
        omega, turned_back = steering.pursuit(prob, pose, prob.horizon, g, math.radians(self.max_rate_deg))
        states = veh.rollout(pose, omega)
        dist = float(np.hypot(*(states[-1, :2] - g)))
        d0 = float(np.hypot(*(pose[:2] - g)))
        if d0 <= float(prob.goal_radius):  # type: ignore[arg-type]
            status = PlanStatus.GOAL_REACHED
        else:
            status = PlanStatus.OPTIMAL
        return Plan(
            omega=omega,
            states=states,
            cost=dist,
            status=status,
            terms={"goal": dist},
            solve_time=time.perf_counter() - t0,
            info={"turned_back": turned_back},
            dt=veh.dt,
        )
