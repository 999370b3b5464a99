"""The DP search specialised for the common case: one track, the normalised cost, an unmasked map.

:func:`magopt.guidance.planners.dp.kernel.search` serves every option of
:class:`~magopt.guidance.planners.dp.DPPlanner`; the functions here serve the
default ones (planning from the belief mean, ``normalize=True``, a map without
masked cells, and either ``w_obs = 0`` or a per-pose Grammian metric with
``squash=True`` and ``lie_order=2``) with the option branches out of the hot
loop. One explicit top-level function per metric and search
(:data:`~magopt.guidance.planners.dp.levels.LEVELS`, :data:`FULL` and
:data:`PRUNED`, indexed by :func:`~magopt.guidance.metrics.metric_id`, then
:data:`GOAL_ONLY`) calls a shared body with literal flags
(``numba.literally``): numba prunes the other branches before typing and
compiles, and caches on disk, only the variant a run uses (a default
``magopt run --planner dp`` compiles ``_levels_neg_logdet`` alone). The
exhaustive search runs level by level (:mod:`~magopt.guidance.planners.dp.levels`)
up to ``levels.LEVEL_NODES`` leaf parents and depth first (``_body`` here)
beyond; the branch and bound is depth first, children best first.

Where the time goes (lab map, H = 5, 5 yaw rates: 781 nodes, 3,905 children).
Before: 0.63 ms per ``plan()`` on a quiet machine, of which about 0.2 ms Python
(``information_level`` 40-55 us, ``Unicycle.rollout`` 20-35 us, ``Plan``
checks 7-14 us, argument assembly and ``stage_weights`` per call) and 0.4 ms in
the general kernel, where a call of ``eval_point`` per node cost more than
the rest of the search (the seven-array call, 290 -> 160 us when inlined by
hand), and the metric's ``log`` and the squashing ``tanh`` per child most of
the rest. So:

* the children of a node share their position (the unicycle moves along the
  current heading): the map is read once per node (``locate`` and
  ``cell_derivatives`` called directly), and the goal term and the pruning
  bound are computed once per node;
* headings are carried as ``(cos, sin)`` and rotated by the precomputed action
  increments, so no trigonometric function is called in the search;
* at the leaf level the siblings' costs differ only by the metric, a
  decreasing function of :func:`~magopt.guidance.metrics.metric_order_kernel`:
  the best leaf is picked by the key and only its metric is evaluated (625
  instead of 3,125 ``log``/``tanh`` pairs at H = 5);
* the caller passes preallocated work arrays (no allocation per plan, and no
  ``np.empty`` to compile), and the kernel returns the predicted states of the
  best sequence and the metric at its first pose, so ``plan()`` needs no
  rollout and no numpy metric evaluation;
* the pruned search bounds the information still to come from the per-cell
  bound table ``local`` at the child's and at the start's cell (no per-plan
  Python bound, which cost 70-650 us).

The cost is the problem's (:mod:`magopt.guidance.numpy_cost`): with
:attr:`~magopt.guidance.problem.GuidanceProblem.arrival` (the default
``goal_term="cost_to_go"``) the mission ends at the goal, and stage ``j`` has
the "still travelling" weight ``a_j = clip((d_j - r) / l, 0, 1)`` (``d`` the
smoothed distance to the goal, ``r`` the goal radius)::

    J = sum_j gw[j] (G_j - (1 - a_j)) + sum_j iw[j] a_j I_j

``a`` depends on the position only, so siblings share it like the goal term:
it is computed once per node, ``-(1 - a) gw`` goes into the goal term and
``a`` into the information weight of the children, and the best leaf is
still the one with the largest key (all leaves tie when ``a = 0``: the first
is taken, as in the general kernel). Without arrival the radius is replaced
by ``-inf`` (``a = 1``), so the loop has no flag branch; the multiply costs
nothing measurable (interleaved with the kernels before the change: 0.98-1.02x).

The branch-and-bound bounds assumed ``a = 1``. A stage ``i`` steps after a
child at distance ``d'`` has ``d >= d' - i l`` (the smoothed distance is
1-Lipschitz, one step moves ``l``), so ``a >= a_lo = clip((d' - i l - r) / l,
0, 1)`` and ``a = 1`` for sure when ``d' - (H - k) l - r >= l``: then the
bound is the one before. Otherwise (a horizon within reach of the goal disk)
each remaining stage adds ``-gw (1 - a_lo)`` to the goal bound and its
information bound ``b`` (the increments of ``local``) enters as
``min(b, a_lo b) <= a I``.

Terminal viability (:attr:`~magopt.guidance.problem.GuidanceProblem.turn_rate`,
:func:`magopt.guidance.numpy_cost.viable_paths`): a leaf is kept only if the path has
arrived (column ``_AR``: a stage in the goal disk) or its last pose can turn for ever
inside the box. The last heading is the leaf's own, so the best-key pick at the leaf
level skips the non-viable siblings (one test per leaf parent, "far from every side",
passes all of them away from the walls); the bounds are unchanged (they bound a
superset), so the branch and bound stays exact. ``par`` carries the rule as constants
(:func:`~magopt.guidance.numpy_cost.viability_constants`) that pass every leaf without
a turn rate: no flag branch.

The result is the exact optimum of the same cost as the general kernel
(``tests/test_dp_kernels.py`` compares both, and the cross-face tests compare
the planner with the numpy face and brute force, near the goal and far from it).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from magopt import _aot
from magopt.guidance.metrics import metric_id, metric_kernel, metric_order_kernel
from magopt.guidance.planners.steering import write_rollout
from magopt.maps._bicubic import AOT_TABLE, cell_derivatives, locate, value_point

__all__ = ["FULL", "GOAL_ONLY", "NODE_COLUMNS", "PRUNED", "Result"]

_F = NDArray[np.float64]
_I = NDArray[np.int64]
#: What a search returns: ``(best, best_goal, best_obs, nodes, leaves, metric_first)``.
Result = tuple[float, float, float, int, int, float]
#: The ``mid`` of the variants without an information term (``w_obs = 0``: no map reads).
GOAL_ONLY = 4
# columns of the per-depth node array
# (_AR: 1 when a stage after the start lies in the goal disk: the mission has ended, the path is viable)
_X, _Y, _C, _S, _D, _CUM, _CG, _CO, _LB, _AR = range(10)
#: Columns of the ``node`` work array, shape ``(H + 1, NODE_COLUMNS)``.
NODE_COLUMNS = 10


@numba.njit(cache=True, nogil=True)
def _body(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...], mid: int, pruned: bool,
) -> Result:
    # one specialisation per metric and search: the other branches are pruned before typing
    numba.literally(mid)
    numba.literally(pruned)
    (ca, sa, acts, speed, dt, ell, tiny, eps, delta2, smooth, center, scale, gw, iw, gsuf, goal_uniform, w_obs,
     arrival, radius, vb, vh, va, vfar, etab, eb, elow, ew) = par
    # the route term (goal_term="route"): ew (E(x_H) - E(x_0)), E read at the leaf parents' shared position
    e0 = 0.0
    if ew != 0.0:
        e0 = value_point(*etab, min(max(pose[0], eb[0]), eb[1]), min(max(pose[1], eb[2]), eb[3]))  # type: ignore[call-arg]
    vx0 = vb[0]
    vx1 = vb[1]
    vy0 = vb[2]
    vy1 = vb[3]
    # the "still travelling" weight a = clip((d - r) / l, 0, 1) of a stage; r = -inf gives a = 1 everywhere
    # (no arrival), so the loop below has no flag branch
    rad = radius if arrival else -np.inf
    node, child, iord, ptr, path, out_idx, out_states = work
    # unpack the tuples once: an element taken in the loop costs a reference count each time
    bx, by, x_lut, y_lut, inv_w, capped, coef = tab
    iwx = inv_w[0]
    iwy = inv_w[1]
    cpx = capped[0]
    cpy = capped[1]
    fx0 = fb[0]
    fx1 = fb[1]
    fy0 = fb[2]
    fy1 = fb[3]
    gx0 = gb[0]
    gx1 = gb[1]
    gy0 = gb[2]
    gy1 = gb[3]
    H = out_idx.shape[0]
    n_a = ca.shape[0]
    node[0, _X] = pose[0]
    node[0, _Y] = pose[1]
    node[0, _C] = math.cos(pose[2])
    node[0, _S] = math.sin(pose[2])
    dx = pose[0] - goal[0]
    dy = pose[1] - goal[1]
    node[0, _D] = math.sqrt(dx * dx + dy * dy + tiny)
    node[0, _CUM] = 0.0
    node[0, _CG] = 0.0
    node[0, _CO] = 0.0
    node[0, _AR] = 0.0
    best = np.inf
    best_g = np.inf
    best_o = np.inf
    m_first = np.nan
    nodes = 0
    leaves = 0
    tol = 1e-9
    sqrt_tiny = math.sqrt(tiny)
    c0i = 0
    c0j = 0
    if pruned and mid != GOAL_ONLY:
        # stage j lies within j steps of the start: local[H] - local[k] at the start's cell bounds stages k+1..H
        c0i = locate(bx, x_lut, iwx, cpx, pose[0])
        c0j = locate(by, y_lut, iwy, cpy, pose[1])
    k = 0
    expand = True
    while True:
        if expand:
            expand = False
            px = node[k, _X] + speed * node[k, _C] * dt
            py = node[k, _Y] + speed * node[k, _S] * dt
            nodes += 1
            feasible = px >= fx0 and px <= fx1 and py >= fy0 and py <= fy1
            if not feasible:
                if k == 0:
                    break
                k -= 1
                continue
            dx = px - goal[0]
            dy = py - goal[1]
            dnew = math.sqrt(dx * dx + dy * dy + tiny)
            # the siblings share the position, hence a: fold -(1 - a) gw into the goal term, a into the weight
            aw = min(max((dnew - rad) / ell, 0.0), 1.0)
            gterm = gw[k] * ((dnew - node[k, _D]) / ell - (1.0 - aw))
            if ew != 0.0 and k + 1 == H:
                qe = value_point(*etab, min(max(px, eb[0]), eb[1]), min(max(py, eb[2]), eb[3]))  # type: ignore[call-arg]
                gterm += ew * (qe - e0)
            wk = iw[k] * aw
            # the map's cell polynomial at the position clamped to the grid (indexed, not via eval_point:
            # the call with seven arrays cost more than the polynomial)
            if mid != GOAL_ONLY:
                qx = min(max(px, gx0), gx1)
                qy = min(max(py, gy0), gy1)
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
            ck = node[k, _C]
            sk = node[k, _S]
            if k + 1 == H:
                # leaf level: the siblings share the goal term; the best viable one has the largest order
                # key (inside the goal disk, a = 0, they tie: the first, as the general kernel)
                kbest = -np.inf
                abest = -1
                # terminal viability: arrived (here or before), or far from every side (any heading), else
                # per child
                every = node[k, _AR] > 0.0 or dnew <= radius or (
                    px - fx0 >= vfar and fx1 - px >= vfar and py - fy0 >= vfar and fy1 - py >= vfar
                )
                keyed = mid != GOAL_ONLY and wk > 0.0
                for a in range(n_a):
                    c = ck * ca[a] - sk * sa[a]
                    s = sk * ca[a] + ck * sa[a]
                    if not every:
                        mx = px + vh * c
                        my = py + vh * s
                        lx = mx - va * s
                        ly = my + va * c
                        rx = mx + va * s
                        ry = my - va * c
                        if not (
                            (lx >= vx0 and lx <= vx1 and ly >= vy0 and ly <= vy1)
                            or (rx >= vx0 and rx <= vx1 and ry >= vy0 and ry <= vy1)
                        ):
                            continue
                    if not keyed:
                        abest = a
                        break
                    r0 = ell * (hxx * c + hxy * s)
                    r1 = ell * (hxy * c + hyy * s)
                    key = metric_order_kernel(
                        ga0 + r0 * r0, gb0 + r0 * r1, gd0 + r1 * r1, mid, eps, delta2, smooth
                    )
                    if key > kbest or abest < 0:
                        kbest = key
                        abest = a
                leaves += n_a
                if abest < 0:
                    # no viable child
                    if k == 0:
                        break
                    k -= 1
                    continue
                c = ck * ca[abest] - sk * sa[abest]
                s = sk * ca[abest] + ck * sa[abest]
                r0 = ell * (hxx * c + hxy * s)
                r1 = ell * (hxy * c + hyy * s)
                if mid != GOAL_ONLY:
                    m = metric_kernel(ga0 + r0 * r0, gb0 + r0 * r1, gd0 + r1 * r1, mid, eps, delta2, smooth)
                    obs = wk * math.tanh((m - center) / scale)
                else:
                    m = np.nan
                    obs = 0.0
                newcost = node[k, _CUM] + gterm + obs
                if newcost < best:
                    best = newcost
                    best_g = node[k, _CG] + gterm
                    best_o = node[k, _CO] + obs
                    for j in range(k):
                        out_idx[j] = path[j]
                    out_idx[k] = abest
                    if k == 0:
                        m_first = m
                if k == 0:
                    break
                k -= 1
                continue
            # inner node: every child's cost (and its heading), then visit them
            node[k + 1, _X] = px
            node[k + 1, _Y] = py
            node[k + 1, _D] = dnew
            node[k + 1, _CG] = node[k, _CG] + gterm
            node[k + 1, _AR] = 1.0 if (node[k, _AR] > 0.0 or dnew <= radius) else 0.0
            for a in range(n_a):
                c = ck * ca[a] - sk * sa[a]
                s = sk * ca[a] + ck * sa[a]
                r0 = ell * (hxx * c + hxy * s)
                r1 = ell * (hxy * c + hyy * s)
                if mid != GOAL_ONLY:
                    m = metric_kernel(ga0 + r0 * r0, gb0 + r0 * r1, gd0 + r1 * r1, mid, eps, delta2, smooth)
                    obs = wk * math.tanh((m - center) / scale)
                else:
                    m = np.nan
                    obs = 0.0
                child[k, a, 0] = gterm + obs
                child[k, a, 1] = obs
                child[k, a, 2] = c
                child[k, a, 3] = s
                child[k, a, 4] = m
                iord[k, a] = a
            if pruned:
                # best first (insertion sort, |A| is small) and one bound for all siblings
                for a in range(1, n_a):
                    v = iord[k, a]
                    j = a - 1
                    while j >= 0 and child[k, iord[k, j], 0] > child[k, v, 0]:
                        iord[k, j + 1] = iord[k, j]
                        j -= 1
                    iord[k, j + 1] = v
                rr = H - (k + 1)
                if goal_uniform:
                    gsep = gw[H - 1] * (max(dnew - rr * ell, sqrt_tiny) - dnew) / ell
                    lb = gsep
                else:
                    lb = -gsuf[k + 1]
                ci = 0
                cj = 0
                if mid != GOAL_ONLY:
                    ci = locate(bx, x_lut, iwx, cpx, px)
                    cj = locate(by, y_lut, iwy, cpy, py)
                if dnew - rr * ell - rad >= ell:
                    # every remaining stage is a step outside the goal disk (d >= dnew - i l): a = 1
                    if mid != GOAL_ONLY:
                        lb += w_obs * max(local[rr, ci, cj], local[H, c0i, c0j] - local[k + 1, c0i, c0j])
                else:
                    # stage i steps on has a >= a_lo = clip((dnew - i l - r) / l, 0, 1): its goal term
                    # loses at most gw (1 - a_lo), its information a I >= min(b, a_lo b) for a bound b of I
                    oc = 0.0
                    os_ = 0.0
                    for i in range(1, rr + 1):
                        alo = min(max((dnew - i * ell - rad) / ell, 0.0), 1.0)
                        lb -= gw[k + i] * (1.0 - alo)
                        if mid != GOAL_ONLY:
                            pc = local[i, ci, cj] - local[i - 1, ci, cj]
                            ps = local[k + 1 + i, c0i, c0j] - local[k + i, c0i, c0j]
                            oc += pc if pc < 0.0 else alo * pc
                            os_ += ps if ps < 0.0 else alo * ps
                    if mid != GOAL_ONLY:
                        lb += w_obs * max(oc, os_)
                if ew != 0.0:
                    # the leaf lies within rr steps of this position: elow bounds E there from below
                    ei = locate(etab[0], etab[2], etab[4][0], etab[5][0], min(max(px, eb[0]), eb[1]))
                    ej = locate(etab[1], etab[3], etab[4][1], etab[5][1], min(max(py, eb[2]), eb[3]))
                    rb = ew * (elow[rr, ei, ej] - e0)
                    if goal_uniform:
                        # the distance and E bounded together (elow's second half), in place of gsep + rb
                        rb = max(rb, elow[H + 1 + rr, ei, ej] - gw[H - 1] * dnew / ell - ew * e0 - gsep)
                    lb += rb
                node[k + 1, _LB] = lb
            ptr[k] = 0

        if ptr[k] >= n_a:
            if k == 0:
                break
            k -= 1
            continue
        a = iord[k, ptr[k]]
        ptr[k] += 1
        newcost = node[k, _CUM] + child[k, a, 0]
        if pruned:
            if newcost + node[k + 1, _LB] >= best + tol * (1.0 + abs(best)):
                # siblings share the bound and come in increasing cost
                ptr[k] = n_a
                continue
        path[k] = a
        node[k + 1, _C] = child[k, a, 2]
        node[k + 1, _S] = child[k, a, 3]
        node[k + 1, _CUM] = newcost
        node[k + 1, _CO] = node[k, _CO] + child[k, a, 1]
        k += 1
        expand = True
    if best < np.inf:
        if H > 1:
            m_first = child[0, out_idx[0], 4]
        write_rollout(pose, acts, out_idx, speed, dt, out_states)  # the predicted states of the best sequence
    return best, best_g, best_o, nodes, leaves, m_first



# One explicit top-level function per variant (numba caches each on its own; a factory's closures
# would share one cache entry). Arguments (see ``DPPlanner._fast_args``):
#   tab         BicubicTable.arrays of the map
#   fb, gb      inner bounds (feasible positions) and grid bounds (evaluation clamp), [x0, x1, y0, y1] m
#   pose, goal  start [x, y, theta] (m, rad) and goal [x, y] (m)
#   par         (ca, sa, acts, speed, dt, ell, tiny, eps, delta2, smooth, center, scale, gw, iw, gsuf,
#               goal_uniform, w_obs, arrival, radius, vb, vh, va, vfar, etab, eb, elow, ew): cos and sin of
#               omega dt and the yaw rates omega (n_a,), speed m/s, step s, step length m, distance
#               smoothing m^2, the metric's regularisation and its constants, its standardisation, the stage
#               weights (H,),
#               sum(gw[k:]) (H + 1,), whether gw[1:] are all gw[-1], the information weight (> 0),
#               whether the mission ends at the goal (GuidanceProblem.arrival) and the goal radius m, and
#               the terminal viability rule (numpy_cost.viability_constants: centre box (4,), h, A, far m),
#               and the route term (DPPlanner._route_args): the field's table, its box [x0, x1, y0, y1] m,
#               its lower bounds (H + 1, ncx, ncy) (RouteField.lower) stacked on those of the rest of the
#               way's cost (rows H + 1 .., RouteField.lower with weights), and W_obs (0: no route term)
#   local       pruning bounds: per-cell lower bounds of the next R stages (H + 1, ncx, ncy), from the
#               child's cell and from the start's (ignored by the full search)
#   work        (node, child, iord, ptr, path, out_idx, out_states): work arrays (H + 1, NODE_COLUMNS),
#               (H, n_a, 5), (H, n_a) int, (H,) int, (H,) int; out_idx (H,) int receives the best
#               sequence, out_states (H + 1, 3) its predicted states
# Returns Result: the weighted cost and terms (inf if nothing is feasible), nodes expanded, leaves
# evaluated, and the raw metric at the first predicted pose of the best sequence.


@numba.njit(cache=True, nogil=True)
def _full_inv_det(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Exhaustive search with the ``"inv_det"`` metric (arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 0, False)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _full_neg_logdet(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Exhaustive search with the ``"neg_logdet"`` metric (arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 1, False)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _full_trace_inv(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Exhaustive search with the ``"trace_inv"`` metric (arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 2, False)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _full_min_eig(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Exhaustive search with the ``"min_eig"`` metric (arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 3, False)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _pruned_inv_det(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Branch-and-bound search with the ``"inv_det"`` metric (arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 0, True)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _pruned_neg_logdet(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Branch-and-bound search with the ``"neg_logdet"`` metric (arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 1, True)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _pruned_trace_inv(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Branch-and-bound search with the ``"trace_inv"`` metric (arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 2, True)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _pruned_min_eig(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Branch-and-bound search with the ``"min_eig"`` metric (arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 3, True)  # type: ignore[no-any-return]




@numba.njit(cache=True, nogil=True)
def _full_goal(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Exhaustive search without an information term (``w_obs = 0``; arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 4, False)  # type: ignore[no-any-return]


@numba.njit(cache=True, nogil=True)
def _pruned_goal(  # pragma: no cover - compiled
    tab: tuple[Any, ...], fb: _F, gb: _F, pose: _F, goal: _F, par: tuple[Any, ...], local: _F,
    work: tuple[Any, ...],
) -> Result:
    """Branch-and-bound search without an information term (``w_obs = 0``; arguments: see above)."""
    return _body(tab, fb, gb, pose, goal, par, local, work, 4, True)  # type: ignore[no-any-return]


#: Exhaustive searches by :func:`~magopt.guidance.metrics.metric_id`, then :data:`GOAL_ONLY` (arguments: above).
FULL = (_full_inv_det, _full_neg_logdet, _full_trace_inv, _full_min_eig, _full_goal)
#: Branch-and-bound searches by :func:`~magopt.guidance.metrics.metric_id`, then :data:`GOAL_ONLY`.
PRUNED = (_pruned_inv_det, _pruned_neg_logdet, _pruned_trace_inv, _pruned_min_eig, _pruned_goal)

_F1, _F2, _F3 = (_aot.array("float64", n) for n in (1, 2, 3))
_I1, _I2 = _aot.array("int64", 1), _aot.array("int64", 2)
_f8, _b1 = numba.float64, numba.boolean
#: the argument types of every search (tab, fb, gb, pose, goal, par, local, work; see above), compiled ahead of time
_AOT_ARGS = (
    numba.types.Tuple(AOT_TABLE), _F1, _F1, _F1, _F1,
    numba.types.Tuple((_F1, _F1, _F1, *(_f8,) * 9, _F1, _F1, _F1, _b1, _f8, _b1, _f8, _F1, _f8, _f8, _f8,
                       numba.types.Tuple(AOT_TABLE), _F1, _F3, _f8)),
    _F3, numba.types.Tuple((_F2, _F3, _I2, _I1, _I1, _I1, _F2)),
)
# each search is _body(*args, metric id, pruned), compiled into the extension once per export (about 4 s of
# build each): the default metric and the goal-only search, both ways; the other metrics compile on first use
for _mid in (metric_id("neg_logdet"), GOAL_ONLY):
    _aot.export(FULL[_mid], f"dp{FULL[_mid].py_func.__name__}", _AOT_ARGS, via=(_body, (_mid, False)))
    _aot.export(PRUNED[_mid], f"dp{PRUNED[_mid].py_func.__name__}", _AOT_ARGS, via=(_body, (_mid, True)))
