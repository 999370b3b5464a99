"""A look-ahead that ends at the goal: near it, any planner plans only the steps that are left.

A receding horizon longer than the way to the goal plans stages beyond it. The cost does
not reward them (the mission ends at the goal: arrived stages carry no information term,
:meth:`~magopt.guidance.problem.GuidanceProblem.arrival`), but every one of them must still
keep the map margin, and with terminal viability the last pose must be able to circle
inside the map. A goal close to the map edge then makes every long plan infeasible just
before arrival, and the fallback turns the vehicle away (measured on the paper's hardware
mission, goal 0.25 m from the inner edge: at H = 8, 11 of 20 runs left the map at
``W_obs = 0``).

:class:`GoalLimitedPlanner` wraps a planner: when the belief mean is fewer than ``H`` steps
from the goal disk it plans with the same planner on :func:`shortened` (the steps left, the
full horizon's normalisation) and pads the plan back to ``H`` steps with its last yaw rate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from magopt import _validate
from magopt.errors import InvalidInputError
from magopt.estimation.belief import Belief, as_belief
from magopt.guidance.planners.base import Plan, Planner
from magopt.guidance.problem import GuidanceProblem

__all__ = ["GoalLimitedPlanner", "shortened", "steps_left"]


def shortened(problem: GuidanceProblem, horizon: int) -> GuidanceProblem:
    """Return a copy of the problem with a shorter horizon that shares its normalisation.

    The last look-ahead of a mission that ends at the goal: with the
    :attr:`~magopt.guidance.problem.GuidanceProblem.normalization` of the full
    horizon, the costs of the shorter plans keep the meaning they have in the full
    one (as :meth:`~magopt.guidance.problem.GuidanceProblem.with_weights` does for
    other weights).

    Parameters
    ----------
    problem : GuidanceProblem
        The full problem.
    horizon : int
        Steps, ``1 <= horizon <= problem.horizon``.

    Returns
    -------
    GuidanceProblem
        The new problem.

    Raises
    ------
    InvalidInputError
        If ``horizon`` is not an integer in that range.
    """
    h = _validate.integer("horizon", horizon, 1)
    if h > int(problem.horizon):
        raise InvalidInputError(f"horizon must be at most the problem's {problem.horizon} steps, got {h}")
    out = problem.with_(horizon=h)
    out.__dict__["normalization"] = problem.normalization  # a cached_property: its value lives in __dict__
    return out


def steps_left(problem: GuidanceProblem, pose: ArrayLike, goal: ArrayLike | None = None) -> int:
    """Return the steps of a look-ahead that ends at the goal: ``min(H, max(1, ceil((d - r) / (V dt))))``.

    Parameters
    ----------
    problem : GuidanceProblem
        The problem (horizon ``H``, goal radius ``r`` in metres, vehicle step ``V dt`` in metres).
    pose : array_like, shape (3,) or (2,)
        The planning position, metres (a heading is ignored).
    goal : array_like, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    int
        The number of steps, ``1 <= steps <= H``; ``d`` is the distance to the goal.

    Examples
    --------
    >>> import magopt as mo
    >>> from magopt.testing import test_map
    >>> prob = mo.GuidanceProblem(test_map(), mo.Unicycle(speed=0.1), goal=(2.0, 1.5), horizon=8)
    >>> steps_left(prob, [2.0, 1.0, 0.0]), steps_left(prob, [0.0, 1.5, 0.0])
    (3, 8)
    """
    xy = np.asarray(pose, dtype=float).reshape(-1)[:2]
    d = float(problem.distance_to_goal(xy, goal))
    step = float(problem.vehicle.speed) * float(problem.vehicle.dt)
    left = math.ceil(max(d - float(problem.goal_radius), 0.0) / step - 1e-9)  # type: ignore[arg-type]
    return int(min(int(problem.horizon), max(1, left)))


class GoalLimitedPlanner(Planner):
    """Plan as ``planner`` does, but never past the goal.

    Parameters
    ----------
    planner : Planner
        The planner on the full problem (its :attr:`problem` is this one's).
    make : callable
        ``make(problem) -> Planner``: the same planner on another problem; called
        once per shorter horizon that is needed, with :func:`shortened`.

    Notes
    -----
    Other attributes (``actions``, ``reading_every``, ...) are the wrapped planner's.
    A plan made on ``h < H`` steps is padded to ``H`` steps with its last yaw rate
    (stages after arrival: the closed loop applies only the first control), its
    ``states`` rolled out over them; its ``cost`` and ``terms`` are those of the
    ``h`` steps, and ``info["planned_steps"]`` is ``h``.
    """

    def __init__(self, planner: Planner, make: Callable[[GuidanceProblem], Planner]) -> None:
        self.planner = planner
        self.problem = planner.problem
        self.make = make
        self._short: dict[int, Planner] = {}

    @property
    def name(self) -> str:
        """The wrapped planner's name."""
        return self.planner.name

    def __getattr__(self, attr: str) -> Any:
        # the wrapped planner's settings (``actions``, ``reading_every``, ...) read through the wrapper
        if attr in ("planner", "problem", "make", "_short") or attr.startswith("__"):
            raise AttributeError(attr)
        return getattr(self.planner, attr)

    def reset(self) -> None:
        """Forget the warm-start state of every planner (call between independent runs)."""
        self.planner.reset()
        for p in self._short.values():
            p.reset()

    def plan(self, belief: Belief | ArrayLike, goal: ArrayLike | None = None) -> Plan:
        """Plan from the belief, on the steps left to the goal when they are fewer than ``H``.

        Parameters
        ----------
        belief : Belief or array_like, shape (3,)
            The current belief or a pose ``[x, y, theta]`` (m, m, rad).
        goal : array_like, shape (2,), optional
            Goal override, metres.

        Returns
        -------
        Plan
            ``omega`` (H,) rad/s and ``states`` (H + 1, 3), see the notes.
        """
        if isinstance(belief, (np.ndarray, list, tuple)):
            pose = np.asarray(belief, dtype=float).reshape(-1)
        else:
            pose = np.asarray(as_belief(belief).mean, dtype=float).reshape(-1)
        H = int(self.problem.horizon)
        h = steps_left(self.problem, pose, goal)
        if h == H:
            return self.planner.plan(belief, goal)
        if h not in self._short:
            self._short[h] = self.make(shortened(self.problem, h))
        short = self._short[h].plan(belief, goal)
        omega = np.concatenate([short.omega, np.full(H - h, short.omega[-1])])
        states = self.problem.vehicle.rollout(short.states[0], omega[None, :])[0]
        return Plan(
            omega=omega, states=states, cost=short.cost, status=short.status, terms=short.terms,
            solve_time=short.solve_time, info={**short.info, "planned_steps": h}, dt=short.dt,
            high_information=short.high_information,
        )
