"""Compiled mean paths of the EER planner: the mean pose rolled out along a prefix and every arc, scored.

:func:`mean_paths` rolls the mean pose out and scores the paths (the problem's margin and goal
term, arrived stages included) in one pass; :func:`paths_feasible` is the margin test alone.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, cast

import numba
import numpy as np
from numpy.typing import NDArray

from magopt.guidance.normalization import distance_smoothing
from magopt.maps._cells import in_valid_cell
from magopt.maps.grid import MagneticMap

if TYPE_CHECKING:
    from magopt.guidance.problem import GuidanceProblem

__all__ = ["mean_paths", "paths_feasible"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]
_B = NDArray[np.bool_]


@numba.njit(cache=True, nogil=True, inline="always")
def _path_inside(  # pragma: no cover - compiled
    st: _F, b: int, x0: float, x1: float, y0: float, y1: float,
    x: _F, y: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, cell_valid: _B, masked: bool,
) -> bool:
    for t in range(1, st.shape[1]):
        px = st[b, t, 0]
        py = st[b, t, 1]
        if not (px >= x0 and px <= x1 and py >= y0 and py <= y1) or not in_valid_cell(
            x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked, px, py
        ):
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _paths_feasible(  # pragma: no cover - compiled
    st: _F, x0: float, x1: float, y0: float, y1: float,
    x: _F, y: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, cell_valid: _B, masked: bool,
) -> _B:
    out = np.empty(st.shape[0], np.bool_)
    for b in range(st.shape[0]):
        out[b] = _path_inside(st, b, x0, x1, y0, y1, x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked)
    return out


def paths_feasible(m: MagneticMap, inner: tuple[tuple[float, float], tuple[float, float]], paths: _F) -> _B:
    """:meth:`~magopt.guidance.problem.GuidanceProblem.feasible` of paths, compiled.

    Every position after the start inside the margin's bounds ``inner`` and
    :func:`~magopt.maps._cells.in_valid_cell` (``MagneticMap.contains`` for one point).

    Parameters
    ----------
    m : MagneticMap
        The map.
    inner : ((float, float), (float, float))
        :attr:`~magopt.guidance.problem.GuidanceProblem.inner_bounds`, metres.
    paths : ndarray, shape (B, n + 1, 3)
        Paths (m, m, rad).

    Returns
    -------
    ndarray of bool, shape (B,)
        ``True`` where feasible.
    """
    (x0, x1), (y0, y1) = inner
    st = np.ascontiguousarray(paths, dtype=np.float64)
    return cast(NDArray[np.bool_], _paths_feasible(st, float(x0), float(x1), float(y0), float(y1),
                                                   *m.cell_lookup.arrays))


@numba.njit(cache=True, nogil=True)
def _mean_paths(  # pragma: no cover - compiled
    pose: _F, prefix: _F, om: _F, speed: float, dt: float, goal: _F, gw: _F, normalize: bool, ell: float,
    smooth: float, arrival: bool, radius: float, x0: float, x1: float, y0: float, y1: float,
    x: _F, y: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, cell_valid: _B, masked: bool,
) -> tuple[_F, _B, _F]:
    na, m = om.shape
    k = prefix.shape[0]
    n = k + m
    st = np.empty((na, n + 1, 3))
    feas = np.empty(na, np.bool_)
    cost = np.empty(na)
    for a in range(na):
        # Unicycle.rollout: running sums, the translation on the heading before the turn
        px, py, th = pose[0], pose[1], pose[2]
        st[a, 0, 0], st[a, 0, 1], st[a, 0, 2] = px, py, th
        for j in range(n):
            w = prefix[j] if j < k else om[a, j - k]
            px = px + speed * math.cos(th) * dt
            py = py + speed * math.sin(th) * dt
            th = th + w * dt
            st[a, j + 1, 0], st[a, j + 1, 1], st[a, j + 1, 2] = px, py, th
        feas[a] = _path_inside(st, a, x0, x1, y0, y1, x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked)
        # numpy_cost.goal_cost: sum_j gw[j] G_j (the smoothed distance's decrease per step length, or raw),
        # less gw[j] (1 - a_j) for the stages inside the goal disk (arrival_weight)
        acc = 0.0
        if normalize:
            ex = st[a, 0, 0] - goal[0]
            ey = st[a, 0, 1] - goal[1]
            dprev = math.sqrt(ex * ex + ey * ey + smooth)
            for j in range(n):
                ex = st[a, j + 1, 0] - goal[0]
                ey = st[a, j + 1, 1] - goal[1]
                d = math.sqrt(ex * ex + ey * ey + smooth)
                g = (d - dprev) / ell
                if arrival:
                    g -= 1.0 - min(max((d - radius) / ell, 0.0), 1.0)
                acc += g * gw[j]
                dprev = d
            cost[a] = acc
        else:
            for j in range(n):
                ex = st[a, j + 1, 0] - goal[0]
                ey = st[a, j + 1, 1] - goal[1]
                acc += (ex * ex + ey * ey) * gw[j]
            cost[a] = acc
    return st, feas, cost


def mean_paths(
    problem: GuidanceProblem, pose: _F, prefix: _F, omega: _F, goal: _F, goal_w: _F
) -> tuple[_F, _B, _F]:
    """Return the mean-pose paths of ``prefix`` then each arc, their margin and goal terms (one compiled pass).

    The arithmetic of :meth:`Unicycle.rollout <magopt.estimation.vehicle.Unicycle.rollout>`,
    :meth:`GuidanceProblem.feasible <magopt.guidance.problem.GuidanceProblem.feasible>` (exactly) and
    :meth:`GuidanceProblem.goal_cost <magopt.guidance.problem.GuidanceProblem.goal_cost>` (the compiled
    ``cos``/``sin`` and the sums in order: equal to round-off, ``tests/test_eer_kernels.py``), as DP's
    compiled search scores its paths.

    Parameters
    ----------
    problem : GuidanceProblem
        Vehicle, map, margin and the goal term's normalisation.
    pose : ndarray, shape (3,)
        Start pose (m, m, rad).
    prefix : ndarray, shape (k,)
        Yaw rates before the arcs, rad/s.
    omega : ndarray, shape (A, m)
        Yaw rates of the arcs, rad/s.
    goal : ndarray, shape (2,)
        Goal, metres.
    goal_w : ndarray, shape (k + m,)
        The problem's goal stage weights of ``k + m`` stages (:meth:`GuidanceProblem.stage_weights`).

    Returns
    -------
    paths : ndarray, shape (A, k + m + 1, 3)
        The paths (m, m, rad).
    feasible : ndarray of bool, shape (A,)
        Whether each keeps the margin.
    goal_cost : ndarray, shape (A,)
        The weighted goal terms.
    """
    veh = problem.vehicle
    (x0, x1), (y0, y1) = problem.inner_bounds
    ell = float(problem.normalization.step_length)
    st, feas, cost = _mean_paths(
        np.ascontiguousarray(pose, dtype=np.float64), np.ascontiguousarray(prefix, dtype=np.float64),
        np.ascontiguousarray(omega, dtype=np.float64), float(veh.speed), float(veh.dt),
        np.ascontiguousarray(goal, dtype=np.float64), np.ascontiguousarray(goal_w, dtype=np.float64),
        bool(problem.normalize), ell, float(distance_smoothing(ell)), bool(problem.arrival),
        float(problem.goal_radius), float(x0), float(x1), float(y0), float(y1),  # type: ignore[arg-type]
        *problem.map.cell_lookup.arrays,
    )
    return st, feas, cost
