"""Shared steering rules of the planners: pure pursuit, turning back into the map, the compiled step.

The noise-free Python rollout is :meth:`magopt.estimation.vehicle.Unicycle.rollout`
(the one Python copy); :func:`unicycle_step` is the one compiled copy of the
same step, for numba kernels. The planners turn back toward the centre of the
map's bounding box (:func:`map_centre`) when their path would leave the map
margin, each with the rule that fits its action set:

* continuous yaw rates (goal pursuit, the NLP's guesses): :func:`pursuit`;
* a discrete action set, step by step (DP): :func:`turn_back`;
* a set of candidate sequences (EER's arcs): :func:`nearest_to_centre`.

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), goal=(2.0, 2.5), horizon=3)
>>> omega, turned = pursuit(prob, np.array([-2.0, 0.5, 0.0]), 3, prob.goal_xy, np.radians(45.0))
>>> omega.shape, bool(omega[0] > 0), turned
((3,), True, False)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.estimation.vehicle import wrap_angle

if TYPE_CHECKING:
    from magopt.guidance.problem import GuidanceProblem

__all__ = ["heading_error", "map_centre", "nearest_to_centre", "pursuit", "turn_back", "unicycle_step", "write_rollout"]


@numba.njit(cache=True, nogil=True, inline="always")
def unicycle_step(  # pragma: no cover - compiled
    x: float, y: float, theta: float, omega: float, speed: float, dt: float
) -> tuple[float, float, float]:
    """One noise-free unicycle step (compiled; the arithmetic of :meth:`Unicycle.step`).

    Parameters
    ----------
    x, y, theta : float
        Pose, metres and radians.
    omega : float
        Yaw rate, rad/s.
    speed, dt : float
        Forward speed (m/s) and step (s).

    Returns
    -------
    x, y, theta : float
        The next pose (the translation uses the current heading).
    """
    return x + speed * math.cos(theta) * dt, y + speed * math.sin(theta) * dt, theta + omega * dt


@numba.njit(cache=True, nogil=True)
def write_rollout(  # pragma: no cover - compiled
    pose: NDArray[np.float64], omegas: NDArray[np.float64], idx: NDArray[np.int64], speed: float, dt: float,
    out: NDArray[np.float64],
) -> None:
    """Write the noise-free poses of a yaw-rate sequence (compiled; the arithmetic of :meth:`Unicycle.rollout`).

    Parameters
    ----------
    pose : ndarray, shape (3,)
        Start pose ``[x, y, theta]``, metres and radians.
    omegas : ndarray, shape (n_a,)
        The yaw rates of the action set, rad/s.
    idx : ndarray of int, shape (H,)
        The sequence, as indices into ``omegas``.
    speed, dt : float
        Forward speed (m/s) and step (s).
    out : ndarray, shape (H + 1, 3)
        Receives the start pose and the ``H`` poses after it.
    """
    x, y, th = pose[0], pose[1], pose[2]
    out[0, 0], out[0, 1], out[0, 2] = x, y, th
    for j in range(idx.shape[0]):
        x, y, th = unicycle_step(x, y, th, omegas[idx[j]], speed, dt)
        out[j + 1, 0], out[j + 1, 1], out[j + 1, 2] = x, y, th


def map_centre(problem: GuidanceProblem) -> NDArray[np.float64]:
    """Return the centre of the map's bounding box, metres.

    Parameters
    ----------
    problem : GuidanceProblem
        The problem (its map).

    Returns
    -------
    ndarray, shape (2,)
        ``[x, y]``.
    """
    (x0, x1), (y0, y1) = problem.map.bounds
    return np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0])


def heading_error(pose: ArrayLike, target: ArrayLike) -> float:
    """Return the angle from the heading to the bearing of a target, wrapped to ``[-pi, pi)``.

    Parameters
    ----------
    pose : array_like, shape (3,)
        ``[x, y, theta]``, metres and radians.
    target : array_like, shape (2,)
        Target position, metres.

    Returns
    -------
    float
        Radians; positive means turn left (counter-clockwise).

    Examples
    --------
    >>> round(heading_error([0.0, 0.0, 0.0], [0.0, 1.0]), 6)
    1.570796
    """
    p = np.asarray(pose, dtype=float)
    t = np.asarray(target, dtype=float)
    return float(wrap_angle(math.atan2(t[1] - p[1], t[0] - p[0]) - p[2]))


def pursuit(
    problem: GuidanceProblem,
    pose: ArrayLike,
    steps: int,
    goal: ArrayLike,
    max_rate: float,
    *,
    look: float | None = None,
    respect_mask: bool = True,
) -> tuple[NDArray[np.float64], bool]:
    """Saturated pure pursuit of the goal, turning toward the map centre near the edge.

    At each step the yaw rate is the heading error to the target divided by
    ``dt``, clipped to ``±max_rate``; the target is the goal, or
    :func:`map_centre` when the point ``look`` metres straight ahead leaves
    the map margin.

    Parameters
    ----------
    problem : GuidanceProblem
        Map, vehicle and margin.
    pose : array_like, shape (3,)
        Start pose ``[x, y, theta]``.
    steps : int
        Number of yaw rates.
    goal : array_like, shape (2,)
        Goal, metres.
    max_rate : float
        Largest yaw rate, rad/s (> 0).
    look : float, optional
        Look-ahead distance, metres; default two step lengths.
    respect_mask : bool
        Judge the look-ahead point with :meth:`GuidanceProblem.inside` (masked
        cells included, default); ``False`` uses only the box
        :attr:`GuidanceProblem.inner_bounds` (a cheap guess).

    Returns
    -------
    omega : ndarray, shape (steps,)
        Yaw rates, rad/s.
    turned_back : bool
        Whether any step steered toward the centre.
    """
    veh = problem.vehicle
    ahead = 2.0 * veh.step_length if look is None else float(look)
    cx, cy = (float(c) for c in map_centre(problem))
    gx, gy = (float(c) for c in np.asarray(goal, dtype=float)[:2])
    (ix0, ix1), (iy0, iy1) = problem.inner_bounds
    x, y, th = (float(c) for c in np.asarray(pose, dtype=float)[:3])
    om = np.empty(int(steps))
    turned = False
    for k in range(om.size):
        ax, ay = x + ahead * math.cos(th), y + ahead * math.sin(th)
        if respect_mask:
            ok = bool(problem.inside(np.array([[ax, ay]]))[0])
        else:
            ok = ix0 <= ax <= ix1 and iy0 <= ay <= iy1
        tx, ty = (gx, gy) if ok else (cx, cy)
        turned = turned or not ok
        err = (math.atan2(ty - y, tx - x) - th + math.pi) % (2.0 * math.pi) - math.pi
        w = min(max(err / veh.dt, -max_rate), max_rate)
        om[k] = w
        x += veh.speed * math.cos(th) * veh.dt
        y += veh.speed * math.sin(th) * veh.dt
        th += w * veh.dt
    return om, turned


def turn_back(problem: GuidanceProblem, pose: ArrayLike, actions: ArrayLike, steps: int) -> NDArray[np.float64]:
    """Turn toward the map centre with a discrete action set, one greedy step at a time.

    Each step takes the action whose heading after the step points closest at
    :func:`map_centre`.

    Parameters
    ----------
    problem : GuidanceProblem
        Map and vehicle.
    pose : array_like, shape (3,)
        Start pose.
    actions : array_like, shape (A,)
        Yaw rates, rad/s.
    steps : int
        Number of steps.

    Returns
    -------
    ndarray, shape (steps,)
        Yaw rates drawn from ``actions``, rad/s.
    """
    centre = map_centre(problem)
    veh = problem.vehicle
    acts = np.asarray(actions, dtype=float)
    s = np.asarray(pose, dtype=float).reshape(3).copy()
    om = np.empty(int(steps))
    for k in range(om.size):
        heads = wrap_angle(heading_error(s, centre) - acts * veh.dt)
        om[k] = acts[int(np.argmin(np.abs(heads)))]
        s = veh.step(s, om[k])[0]
    return om


def nearest_to_centre(problem: GuidanceProblem, pose: ArrayLike, candidates: Sequence[ArrayLike]) -> int:
    """Return the index of the yaw-rate sequence whose noise-free rollout ends closest to the map centre.

    Parameters
    ----------
    problem : GuidanceProblem
        Map and vehicle.
    pose : array_like, shape (3,)
        Start pose.
    candidates : sequence of array_like, shape (H_i,)
        Yaw-rate sequences, rad/s.

    Returns
    -------
    int
        Index into ``candidates``.
    """
    c = map_centre(problem)
    veh = problem.vehicle
    ends = np.array([veh.rollout(pose, om)[-1, :2] for om in candidates])
    return int(np.argmin(np.hypot(*(ends - c).T)))
