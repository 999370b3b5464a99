"""The exhaustive one-track DP search level by level (the default variant of :mod:`.fast`).

The same tree, cost, arithmetic, visiting order and ties as the depth-first
``_body`` of :mod:`magopt.guidance.planners.dp.fast` with ``pruned=False`` (see
its notes: shared positions, rotated headings, the arrival weight ``a`` of the
shared position, the best leaf by the metric's order key), without the stack
bookkeeping: two levels of nodes in one work array, node ``q``'s children at
``q n_a + a`` (so the best sequence is the base-``n_a`` digits of its leaf
parent), about 10 % faster. Trees with more than :data:`LEVEL_NODES` leaf
parents use the depth-first search (work arrays of two levels would not fit
in cache, or in memory).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from magopt.guidance.metrics import metric_kernel, metric_order_kernel
from magopt.guidance.planners.dp.fast import _AR, _C, _CG, _CO, _CUM, _D, _F, _I, _S, _X, _Y, GOAL_ONLY, Result
from magopt.guidance.planners.steering import write_rollout
from magopt.maps._bicubic import cell_derivatives, locate, value_point

__all__ = ["LEVELS", "LEVEL_NODES"]

#: Largest ``n_a^(H - 1)`` searched level by level (two levels of work arrays, 14 MB at 5^7).
LEVEL_NODES = 5**7

# Arguments as for the variants of .fast (tab, fb, gb, pose, goal, par), then
#   lvl, first        two levels of nodes (2, NODE_COLUMNS, n_a^(H - 1)) and the metrics of the first level (n_a,)
#   out_idx, out_states  receive the best sequence (H,) int and its predicted states (H + 1, 3)
@numba.njit(cache=True, nogil=True)
def _level_body(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], lvl: _F, first: _F,
    out_idx: _I, out_states: _F, mid: int,
) -> Result:
    # the exhaustive tree level by level (same arithmetic, same order and ties as _body's full search);
    # lvl (2, NODE_COLUMNS, n_a^(H - 1)) holds two levels, a node q's children are q * n_a + a
    numba.literally(mid)
    (ca, sa, acts, speed, dt, ell, tiny, eps, delta2, smooth, center, scale, gw, iw, _, _, _, arrival, radius,
     vb, vh, va, vfar, etab, eb, _, ew) = par
    e0 = 0.0  # the route term (fast._body): ew (E(x_H) - E(x_0)) at the leaf parents
    if ew != 0.0:
        e0 = value_point(*etab, min(max(pose[0], eb[0]), eb[1]), min(max(pose[1], eb[2]), eb[3]))  # type: ignore[call-arg]
    rad = radius if arrival else -np.inf  # r = -inf: a = 1 everywhere (no arrival), no flag in the loop
    bx, by, x_lut, y_lut, inv_w, capped, coef = tab
    iwx = inv_w[0]
    iwy = inv_w[1]
    cpx = capped[0]
    cpy = capped[1]
    H = out_idx.shape[0]
    n_a = ca.shape[0]
    lvl[0, _X, 0] = pose[0]
    lvl[0, _Y, 0] = pose[1]
    lvl[0, _C, 0] = math.cos(pose[2])
    lvl[0, _S, 0] = math.sin(pose[2])
    lvl[0, _D, 0] = math.sqrt((pose[0] - goal[0]) ** 2 + (pose[1] - goal[1]) ** 2 + tiny)
    lvl[0, _CUM, 0] = 0.0
    lvl[0, _CG, 0] = 0.0
    lvl[0, _CO, 0] = 0.0
    lvl[0, _AR, 0] = 0.0
    best = np.inf
    best_g = np.inf
    best_o = np.inf
    m_first = np.nan
    best_p = -1
    best_a = 0
    nodes = 0
    leaves = 0
    n = 1
    cur = 0
    for k in range(H):
        nxt = 1 - cur
        inner = k + 1 < H
        for p in range(n):
            cum = lvl[cur, _CUM, p]
            px = lvl[cur, _X, p] + speed * lvl[cur, _C, p] * dt
            py = lvl[cur, _Y, p] + speed * lvl[cur, _S, p] * dt
            alive = cum < np.inf
            feasible = alive and px >= fb[0] and px <= fb[1] and py >= fb[2] and py <= fb[3]
            nodes += alive
            if not feasible:
                if inner:
                    for a in range(n_a):
                        lvl[nxt, _CUM, p * n_a + a] = np.inf
                continue
            dx = px - goal[0]
            dy = py - goal[1]
            dnew = math.sqrt(dx * dx + dy * dy + tiny)
            # the "still travelling" weight a of the children's shared position (fast._body)
            aw = min(max((dnew - rad) / ell, 0.0), 1.0)
            gterm = gw[k] * ((dnew - lvl[cur, _D, p]) / ell - (1.0 - aw))
            if ew != 0.0 and not inner:
                qe = value_point(*etab, min(max(px, eb[0]), eb[1]), min(max(py, eb[2]), eb[3]))  # type: ignore[call-arg]
                gterm += ew * (qe - e0)
            wk = iw[k] * aw
            if mid != GOAL_ONLY:
                qx = min(max(px, gb[0]), gb[1])
                qy = min(max(py, gb[2]), gb[3])
                ci = locate(bx, x_lut, iwx, cpx, qx)
                cj = locate(by, y_lut, iwy, cpy, qy)
                ihx = 1.0 / (bx[ci + 1] - bx[ci])
                ihy = 1.0 / (by[cj + 1] - by[cj])
                r = cell_derivatives(coef, ci, cj, (qx - bx[ci]) * ihx, (qy - by[cj]) * ihy, ihx, ihy)
                hx = r[1]
                hy = r[2]
                hxx = r[3]
                hxy = r[4]
                hyy = r[5]
            else:
                hx = hy = hxx = hxy = hyy = 0.0
            ga0 = hx * hx
            gb0 = hx * hy
            gd0 = hy * hy
            ck = lvl[cur, _C, p]
            sk = lvl[cur, _S, p]
            abest = -1
            kbest = -np.inf
            # terminal viability of the leaves (fast._body): arrived (here or before), far from every side,
            # else per child
            arrived = lvl[cur, _AR, p] > 0.0 or dnew <= radius
            every = inner or arrived or (
                px - fb[0] >= vfar and fb[1] - px >= vfar and py - fb[2] >= vfar and fb[3] - py >= vfar
            )
            keyed = mid != GOAL_ONLY and wk > 0.0
            for a in range(n_a):
                c = ck * ca[a] - sk * sa[a]
                s = sk * ca[a] + ck * sa[a]
                m = np.nan
                obs = 0.0
                if not every:
                    mx = px + vh * c
                    my = py + vh * s
                    lx = mx - va * s
                    ly = my + va * c
                    rx = mx + va * s
                    ry = my - va * c
                    if not (
                        (lx >= vb[0] and lx <= vb[1] and ly >= vb[2] and ly <= vb[3])
                        or (rx >= vb[0] and rx <= vb[1] and ry >= vb[2] and ry <= vb[3])
                    ):
                        continue
                if not inner and not keyed:
                    # (inside the goal disk the leaves tie: the first viable, as the general kernel)
                    abest = a
                    break
                if mid != GOAL_ONLY:
                    r0 = ell * (hxx * c + hxy * s)
                    r1 = ell * (hxy * c + hyy * s)
                    if inner:
                        m = metric_kernel(ga0 + r0 * r0, gb0 + r0 * r1, gd0 + r1 * r1, mid, eps, delta2, smooth)
                        obs = wk * math.tanh((m - center) / scale)
                    else:
                        key = metric_order_kernel(ga0 + r0 * r0, gb0 + r0 * r1, gd0 + r1 * r1, mid, eps, delta2, smooth)
                        if key > kbest or abest < 0:
                            kbest = key
                            abest = a
                if inner:
                    q = p * n_a + a
                    lvl[nxt, _X, q] = px
                    lvl[nxt, _Y, q] = py
                    lvl[nxt, _D, q] = dnew
                    lvl[nxt, _C, q] = c
                    lvl[nxt, _S, q] = s
                    lvl[nxt, _CUM, q] = cum + (gterm + obs)
                    lvl[nxt, _CG, q] = lvl[cur, _CG, p] + gterm
                    lvl[nxt, _CO, q] = lvl[cur, _CO, p] + obs
                    lvl[nxt, _AR, q] = 1.0 if arrived else 0.0
                    if k == 0:
                        first[a] = m
            if inner:
                continue
            # leaf level: the best viable sibling by the order key, its metric once
            leaves += n_a
            if abest < 0:
                continue
            m = np.nan
            obs = 0.0
            if mid != GOAL_ONLY:
                c = ck * ca[abest] - sk * sa[abest]
                s = sk * ca[abest] + ck * sa[abest]
                r0 = ell * (hxx * c + hxy * s)
                r1 = ell * (hxy * c + hyy * s)
                m = metric_kernel(ga0 + r0 * r0, gb0 + r0 * r1, gd0 + r1 * r1, mid, eps, delta2, smooth)
                obs = wk * math.tanh((m - center) / scale)
            newcost = cum + gterm + obs
            if newcost < best:
                best = newcost
                best_g = lvl[cur, _CG, p] + gterm
                best_o = lvl[cur, _CO, p] + obs
                best_p = p
                best_a = abest
                if k == 0:
                    m_first = m
        if inner:
            n *= n_a
        cur = nxt
    if best_p >= 0:
        out_idx[H - 1] = best_a
        q = best_p
        for j in range(H - 2, -1, -1):
            out_idx[j] = q % n_a
            q //= n_a
        if H > 1:
            m_first = first[out_idx[0]]
        write_rollout(pose, acts, out_idx, speed, dt, out_states)
    return best, best_g, best_o, nodes, leaves, m_first


@numba.njit(cache=True, nogil=True)
def _levels_inv_det(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], lvl: _F, first: _F,
    out_idx: _I, out_states: _F,
) -> Result:
    """Exhaustive search level by level, the ``"inv_det"`` metric (arguments: see above)."""
    return _level_body(tab, fb, gb, pose, goal, par, lvl, first, out_idx, out_states, 0)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _levels_neg_logdet(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], lvl: _F, first: _F,
    out_idx: _I, out_states: _F,
) -> Result:
    """Exhaustive search level by level, the ``"neg_logdet"`` metric (arguments: see above)."""
    return _level_body(tab, fb, gb, pose, goal, par, lvl, first, out_idx, out_states, 1)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _levels_trace_inv(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], lvl: _F, first: _F,
    out_idx: _I, out_states: _F,
) -> Result:
    """Exhaustive search level by level, the ``"trace_inv"`` metric (arguments: see above)."""
    return _level_body(tab, fb, gb, pose, goal, par, lvl, first, out_idx, out_states, 2)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _levels_min_eig(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], lvl: _F, first: _F,
    out_idx: _I, out_states: _F,
) -> Result:
    """Exhaustive search level by level, the ``"min_eig"`` metric (arguments: see above)."""
    return _level_body(tab, fb, gb, pose, goal, par, lvl, first, out_idx, out_states, 3)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _levels_goal(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], lvl: _F, first: _F,
    out_idx: _I, out_states: _F,
) -> Result:
    """Exhaustive search level by level, no information term (arguments: see above)."""
    return _level_body(tab, fb, gb, pose, goal, par, lvl, first, out_idx, out_states, 4)  # type: ignore[no-any-return]



#: Exhaustive searches level by level by :func:`~magopt.guidance.metrics.metric_id`, then ``GOAL_ONLY``.
LEVELS = (_levels_inv_det, _levels_neg_logdet, _levels_trace_inv, _levels_min_eig, _levels_goal)
