"""Compiled mean paths of the EER planner: the mean pose rolled out along a prefix and every arc, scored.

:func:`mean_paths` rolls the mean pose out and scores the paths (the problem's margin and goal
term, arrived stages included) in one pass; :func:`paths_feasible` is the feasibility test alone
(the margin, the map's masks and the terminal viability of :func:`magopt.guidance.numpy_cost.viable`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, cast

import numba
import numpy as np
from numpy.typing import NDArray

from magopt import _aot
from magopt.maps._cells import in_valid_cell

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
    via: _F, goal: _F, smooth: float, radius: float,
) -> bool:
    n = st.shape[1]
    arrived = False
    for t in range(1, n):
        px = st[b, t, 0]
        py = st[b, t, 1]
        if not (px >= x0 and px <= x1 and py >= y0 and py <= y1) or not in_valid_cell(
            x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked, px, py
        ):
            return False
        ex = px - goal[0]
        ey = py - goal[1]
        arrived = arrived or math.sqrt(ex * ex + ey * ey + smooth) <= radius
    # terminal viability (numpy_cost.viable_paths; via = viability_constants: box, h, A, far): arrived at a stage,
    # or the last position far from every side, or a turning circle's centre in the box (without a turn rate
    # far = -inf passes every path)
    px = st[b, n - 1, 0]
    py = st[b, n - 1, 1]
    if arrived or (px - x0 >= via[6] and x1 - px >= via[6] and py - y0 >= via[6] and y1 - py >= via[6]):
        return True
    c = math.cos(st[b, n - 1, 2])
    s = math.sin(st[b, n - 1, 2])
    mx = px + via[4] * c
    my = py + via[4] * s
    for sign in (1.0, -1.0):
        cx = mx - sign * via[5] * s
        cy = my + sign * via[5] * c
        if cx >= via[0] and cx <= via[1] and cy >= via[2] and cy <= via[3]:
            return True
    return False


def _via(problem: GuidanceProblem) -> _F:
    """:func:`~magopt.guidance.numpy_cost.viability_constants` as one array ``[box (4), h, A, far]``."""
    from magopt.guidance.numpy_cost import viability_constants  # here: the module needs numpy and numba only

    box, h, across, far = viability_constants(problem)
    return np.array([*box.tolist(), h, across, far])


@numba.njit(cache=True, nogil=True)
def _paths_feasible(  # pragma: no cover - compiled
    st: _F, x0: float, x1: float, y0: float, y1: float,
    x: _F, y: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, cell_valid: _B, masked: bool,
    via: _F, goal: _F, smooth: float, radius: float,
) -> _B:
    out = np.empty(st.shape[0], np.bool_)
    for b in range(st.shape[0]):
        out[b] = _path_inside(st, b, x0, x1, y0, y1, x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked,
                              via, goal, smooth, radius)
    return out


def paths_feasible(problem: GuidanceProblem, paths: _F, goal: _F | None = None) -> _B:
    """:meth:`~magopt.guidance.problem.GuidanceProblem.feasible` of paths, compiled.

    Every position after the start inside the margin's bounds
    (:attr:`~magopt.guidance.problem.GuidanceProblem.inner_bounds`) and
    :func:`~magopt.maps._cells.in_valid_cell` (``MagneticMap.contains`` for one point),
    and the last pose viable (:func:`~magopt.guidance.numpy_cost.viable`).

    Parameters
    ----------
    problem : GuidanceProblem
        The map, margin, goal radius and turn rate.
    paths : ndarray, shape (B, n + 1, 3)
        Paths (m, m, rad).
    goal : ndarray, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    ndarray of bool, shape (B,)
        ``True`` where feasible.
    """
    from magopt.guidance.normalization import distance_smoothing  # here: the module needs numpy and numba only

    (x0, x1), (y0, y1) = problem.inner_bounds
    st = np.ascontiguousarray(paths, dtype=np.float64)
    ell = float(problem.normalization.step_length)
    return cast(NDArray[np.bool_], _paths_feasible(
        st, float(x0), float(x1), float(y0), float(y1), *problem.map.cell_lookup.arrays, _via(problem),
        np.ascontiguousarray(problem.goal_for(goal)), float(distance_smoothing(ell)),
        float(problem.goal_radius),  # type: ignore[arg-type]
    ))


@numba.njit(cache=True, nogil=True)
def _mean_paths(  # pragma: no cover - compiled
    pose: _F, prefix: _F, om: _F, speed: float, dt: float, goal: _F, gw: _F, normalize: bool, ell: float,
    smooth: float, arrival: bool, radius: float, x0: float, x1: float, y0: float, y1: float,
    x: _F, y: _F, x_lut: _I, y_lut: _I, inv_w: _F, capped: _I, cell_valid: _B, masked: bool, via: _F,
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
        feas[a] = _path_inside(st, a, x0, x1, y0, y1, x, y, x_lut, y_lut, inv_w, capped, cell_valid, masked,
                               via, goal, smooth, radius)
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
        Whether each is feasible (the margin, and a viable last pose).
    goal_cost : ndarray, shape (A,)
        The weighted goal terms (with ``goal_term="route"`` the route term added after the compiled pass).
    """
    from magopt.guidance import route  # here: the module needs numpy and numba only
    from magopt.guidance.normalization import distance_smoothing

    veh = problem.vehicle
    (x0, x1), (y0, y1) = problem.inner_bounds
    ell = float(problem.normalization.step_length)
    st, feas, cost = _mean_paths(
        np.ascontiguousarray(pose, dtype=np.float64), np.ascontiguousarray(prefix, dtype=np.float64),
        np.ascontiguousarray(omega, dtype=np.float64), float(veh.speed), float(veh.dt),
        np.ascontiguousarray(goal, dtype=np.float64), np.ascontiguousarray(goal_w, dtype=np.float64),
        bool(problem.normalize), ell, float(distance_smoothing(ell)), bool(problem.arrival),
        float(problem.goal_radius), float(x0), float(x1), float(y0), float(y1),  # type: ignore[arg-type]
        *problem.map.cell_lookup.arrays, _via(problem),
    )
    if route.uses_route(problem):  # goal_term="route": the path's route term (numpy_cost.goal_cost)
        cost = cost + route.path_term(problem, st, goal)
    return st, feas, cost


_F1, _f8, _b1 = _aot.array("float64", 1), numba.float64, numba.boolean
_aot.export(_mean_paths, "eer_mean_paths", (
    _F1, _F1, _aot.array("float64", 2), _f8, _f8, _F1, _F1, _b1, _f8, _f8, _b1, *(_f8,) * 5,
    _aot.array("float64", 1, readonly=True), _aot.array("float64", 1, readonly=True),
    _aot.array("int64", 1, readonly=True), _aot.array("int64", 1, readonly=True),
    _aot.array("float64", 1, readonly=True), _aot.array("int64", 1, readonly=True),
    _aot.array("bool", 2, readonly=True), _b1, _F1,
))
