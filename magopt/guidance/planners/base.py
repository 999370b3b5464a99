"""The ``Planner`` interface and the typed ``Plan`` result every planner returns.

A planner is a *transcription* of a :class:`~magopt.guidance.problem.GuidanceProblem`:
the DP tree, the NLP and the EER look-ahead all read the same problem and
return the same :class:`Plan`. A planner has one abstract method,
:meth:`Planner.plan`; the closed loop applies ``plan.omega[0]`` and replans
(receding horizon).

Examples
--------
>>> import numpy as np
>>> from magopt.guidance.planners.base import Plan, PlanStatus
>>> p = Plan(omega=np.zeros(2), states=np.zeros((3, 3)), cost=0.0, status=PlanStatus.OPTIMAL)
>>> p.success, p.horizon
(True, 2)
"""

from __future__ import annotations

import abc
import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt._validate import positive
from magopt.errors import InvalidInputError

if TYPE_CHECKING:
    from magopt.estimation.belief import Belief
    from magopt.guidance.problem import GuidanceProblem

__all__ = ["Plan", "PlanStatus", "Planner"]


class PlanStatus(enum.Enum):
    """Outcome of one planning call.

    ``OPTIMAL`` and ``ACCEPTABLE`` are successes; ``FALLBACK`` means the
    method failed and the controls come from a fallback (still safe to
    apply); ``INFEASIBLE`` means no candidate kept the vehicle inside the map
    margin and the plan turns back inside; ``GOAL_REACHED`` means the belief
    mean is already within the goal radius; ``FAILED`` means no usable plan.
    """

    OPTIMAL = "optimal"
    ACCEPTABLE = "acceptable"
    FALLBACK = "fallback"
    INFEASIBLE = "infeasible"
    GOAL_REACHED = "goal_reached"
    FAILED = "failed"

    @property
    def success(self) -> bool:
        """Whether the method itself solved the problem."""
        return self in (PlanStatus.OPTIMAL, PlanStatus.ACCEPTABLE, PlanStatus.GOAL_REACHED)


@dataclass(frozen=True)
class Plan:
    """A planned yaw-rate sequence and what it is predicted to do.

    Parameters
    ----------
    omega : ndarray, shape (H,)
        Yaw rates, rad/s; the closed loop applies ``omega[0]``.
    states : ndarray, shape (H + 1, 3)
        Predicted poses ``[x, y, theta]`` from the planning state, metres and radians.
    cost : float
        Objective value of the plan (the planner's own cost, see ``terms``).
    status : PlanStatus
        Outcome.
    terms : mapping of str to float, optional
        The cost split into named, weighted terms (e.g. ``"goal"``, ``"obs"``).
    solve_time : float, optional
        Wall time of the call, seconds.
    info : mapping, optional
        Method-specific extras (iterations, nodes expanded, ...); nothing in it
        is read by the simulator.
    dt : float, optional
        Step length of the plan, seconds (default 1 s); :meth:`sample` uses it.
    high_information : bool or None, optional
        Whether the planner judges the field at the planning state informative
        (the sensor's fast rate is used when it is ``True``; see
        :meth:`~magopt.estimation.sensor.Magnetometer.due`); ``None`` when the
        planner does not measure information (the goal planner).
    """

    omega: NDArray[np.float64]
    states: NDArray[np.float64]
    cost: float
    status: PlanStatus
    terms: Mapping[str, float] = field(default_factory=dict)
    solve_time: float = 0.0
    info: Mapping[str, Any] = field(default_factory=dict)
    dt: float = 1.0
    high_information: bool | None = None

    def __post_init__(self) -> None:
        om = np.asarray(self.omega, dtype=float).reshape(-1)
        st = np.asarray(self.states, dtype=float)
        if om.size < 1:
            raise InvalidInputError("a Plan needs at least one control (omega of shape (H,), H >= 1)")
        if st.shape != (om.size + 1, 3):
            raise InvalidInputError(f"states must have shape (H + 1, 3) = ({om.size + 1}, 3), got {st.shape}")
        if not np.all(np.isfinite(om)):
            raise InvalidInputError("plan omega contains non-finite values")
        if not isinstance(self.status, PlanStatus):
            raise InvalidInputError(f"status must be a PlanStatus, got {self.status!r}")
        object.__setattr__(self, "omega", om)
        object.__setattr__(self, "states", st)
        object.__setattr__(self, "cost", float(self.cost))
        object.__setattr__(self, "terms", {str(k): float(v) for k, v in self.terms.items()})
        object.__setattr__(self, "info", dict(self.info))
        object.__setattr__(self, "dt", positive("dt (s)", self.dt))
        if self.high_information is not None:
            object.__setattr__(self, "high_information", bool(self.high_information))

    @property
    def success(self) -> bool:
        """Whether the planner's own method produced this plan (see :class:`PlanStatus`)."""
        return self.status.success

    @property
    def horizon(self) -> int:
        """Number of planned steps ``H``."""
        return int(self.omega.size)

    @property
    def inputs(self) -> NDArray[np.float64]:
        """Alias of :attr:`omega` (python-control's name for the controls)."""
        return self.omega

    @property
    def first(self) -> float:
        """The control the closed loop applies, rad/s."""
        return float(self.omega[0])

    def sample(self, t: ArrayLike) -> NDArray[np.float64]:
        """Predicted pose at times ``t`` (seconds from the planning state), linearly interpolated.

        Parameters
        ----------
        t : array_like, shape (M,)
            Times in seconds from the planning state (steps of :attr:`dt`).

        Returns
        -------
        ndarray, shape (M, 3)
            Interpolated poses.
        """
        tt = np.atleast_1d(np.asarray(t, dtype=float)) / self.dt
        k = np.arange(self.states.shape[0], dtype=float)
        return np.stack([np.interp(tt, k, self.states[:, i]) for i in range(3)], axis=1)


class Planner(abc.ABC):
    """Interface of every planner: one abstract method, :meth:`plan`.

    Constructors only store and validate parameters; anything expensive to
    build (an NLP, a tree) is built lazily or in the constructor without
    touching the outside world. Planners keep only warm-start state between
    calls; :meth:`reset` clears it.
    """

    problem: GuidanceProblem

    @abc.abstractmethod
    def plan(self, belief: Belief | ArrayLike, goal: ArrayLike | None = None) -> Plan:
        """Plan from a belief.

        Parameters
        ----------
        belief : Belief or array_like, shape (3,)
            The current belief (its mean is the planning state unless the
            planner says otherwise) or a bare pose ``[x, y, theta]``.
        goal : array_like, shape (2,), optional
            Override the problem's goal for this call, metres.

        Returns
        -------
        Plan
            The plan; never raises for a numerical failure (see ``status``).
        """

    def reset(self) -> None:
        """Forget warm-start state (call between independent runs)."""
        return None

    @property
    def name(self) -> str:
        """Short name used in tables."""
        return type(self).__name__.removesuffix("Planner").lower() or type(self).__name__

