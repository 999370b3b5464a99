"""Candidate plans of the NLP planner, scored by the problem's own (numpy) cost, several per call.

Every plan the NLP planner may return -- IPOPT's solution, the DP seed, the
cheap screened guesses, the shifted previous plan -- is a :class:`Candidate`:
yaw rates, their noise-free rollout and their exact cost under
:meth:`~magopt.guidance.problem.GuidanceProblem.path_cost`. :func:`costed`
scores a batch in one rollout and one cost call: the cost's fixed overhead
(tens of small numpy operations, ~0.2 ms) is paid once per batch, which is
why a warm plan scores its solution and the guesses that guard it together.

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=3)
>>> a, b = costed(prob, np.array([-2.0, 0.5, 0.0]), np.array([[0.0] * 3, [0.5] * 3]), prob.goal_xy, "guess")
>>> a.states.shape, a.feasible, a.source
((4, 3), True, 'guess')
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError
from magopt.estimation.belief import Belief, ParticleBelief, as_belief
from magopt.guidance import numpy_cost
from magopt.guidance.problem import GuidanceProblem

__all__ = ["Candidate", "cheapest", "costed", "planning_state"]


@dataclass(frozen=True)
class Candidate:
    """A plan the NLP planner may return, with its exact cost.

    Parameters
    ----------
    omega : ndarray, shape (H,)
        Yaw rates, rad/s.
    states : ndarray, shape (H + 1, 3)
        Their noise-free rollout, m and rad.
    cost : float
        Horizon cost under the problem's numpy face (``inf`` if infeasible).
    terms : mapping of str to float
        Weighted ``"goal"`` and ``"obs"`` terms.
    source : str
        Where it came from (``"nlp"``, ``"dp_seed"``, ``"guess"``, ``"shift"``, ``"dp"``).
    """

    omega: NDArray[np.float64]
    states: NDArray[np.float64]
    cost: float
    terms: Mapping[str, float]
    source: str

    @property
    def feasible(self) -> bool:
        """Whether the cost is finite (the path keeps the margin and, with a turn rate, is viable)."""
        return math.isfinite(self.cost)


def costed(
    problem: GuidanceProblem, pose: NDArray[np.float64], omegas: NDArray[np.float64],
    goal: NDArray[np.float64], sources: str | list[str], cov: NDArray[np.float64] | None = None,
) -> list[Candidate]:
    """Roll out and score several yaw-rate sequences in one call.

    Parameters
    ----------
    problem : GuidanceProblem
        The problem whose cost scores them.
    pose : ndarray, shape (3,)
        Planning pose ``[x, y, theta]``, m and rad.
    omegas : ndarray, shape (K, H)
        Yaw rates, rad/s, one sequence per row.
    goal : ndarray, shape (2,)
        Goal, metres.
    sources : str or list of str
        The candidates' source, one for all or one per row.
    cov : ndarray, shape (2, 2), optional
        The planning covariance of ``"belief_trace"``, m^2 (:meth:`GuidanceProblem.path_cost`).

    Returns
    -------
    list of Candidate
        In the order of the rows.
    """
    om = np.asarray(omegas, dtype=float)
    states = problem.vehicle.rollout(pose, om)
    cost, terms = problem.path_cost(states, goal, cov=cov)
    names = [sources] * om.shape[0] if isinstance(sources, str) else sources
    return [Candidate(om[k], states[k], float(cost[k]), {n: float(v[k]) for n, v in terms.items()}, names[k])
            for k in range(om.shape[0])]


def cheapest(candidates: list[Candidate]) -> Candidate:
    """Return the candidate of least cost (the first one when none is feasible).

    Parameters
    ----------
    candidates : list of Candidate
        At least one.

    Returns
    -------
    Candidate
        The cheapest; ties go to the earlier one.
    """
    costs = np.array([c.cost for c in candidates])
    return candidates[int(np.argmin(costs)) if np.any(np.isfinite(costs)) else 0]


def planning_state(
    problem: GuidanceProblem, belief: Belief | ArrayLike
) -> tuple[NDArray[np.float64], Belief | None, NDArray[np.float64] | None]:
    """Return the planning pose, and for ``"belief_trace"`` the belief and its covariance ``P_0``.

    Parameters
    ----------
    problem : GuidanceProblem
        The problem planned.
    belief : Belief or array_like, shape (3,)
        A belief (its mean is the pose) or a pose ``[x, y, theta]`` (m, m, rad).

    Returns
    -------
    pose : ndarray, shape (3,)
        Finite.
    belief : Belief or None
        The belief, with ``metric="belief_trace"`` (else ``None``).
    cov : ndarray, shape (2, 2) or None
        Its position covariance, m^2 (:func:`~magopt.guidance.numpy_cost.planning_cov`), or ``None``.

    Raises
    ------
    InvalidInputError
        If the pose is not three finite numbers.
    """
    # (isinstance on the runtime-checkable Belief protocol is slow: common types first)
    if isinstance(belief, (np.ndarray, list, tuple)):
        pose = np.asarray(belief, dtype=float).reshape(-1)
        bel = None
    else:
        bel = belief if isinstance(belief, ParticleBelief) else as_belief(belief)  # type: ignore[arg-type]
        pose = np.asarray(bel.mean, dtype=float).reshape(-1)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise InvalidInputError(f"belief must be a Belief or a finite pose [x, y, theta], got {belief!r}")
    if problem.metric != "belief_trace" or bel is None:
        return pose, None, None
    return pose, bel, numpy_cost.planning_cov(problem, bel)
