"""The general compiled exact search of the DP planner (depth first, optional branch and bound).

One kernel, :func:`search`, serves both searches of
:class:`~magopt.guidance.planners.dp.DPPlanner` with every option (belief
tracks, ``"fisher"``, raw costs, masked maps, ...); the default options take
the specialised variants of :mod:`magopt.guidance.planners.dp.fast`. It
uses the shared compiled pieces: the map's bicubic evaluation and cell
locator (:mod:`magopt.maps._bicubic`), the map's inside rule
(``in_valid_cell``, :meth:`MagneticMap.contains` for one point), the metric
formula (:data:`magopt.guidance.metrics.metric_kernel`) and the unicycle step
(:func:`magopt.guidance.planners.steering.unicycle_step`).

The cost is :meth:`GuidanceProblem.path_cost` averaged over the belief
tracks; with ``arrival`` every track's stages carry their own "still
travelling" weights ``a = clip((d - r) / l, 0, 1)`` (``-(1 - a) gw`` in the
goal term, ``a`` on the information term; for ``"fisher"`` the path term is
weighted by ``sum_j iw[j] a_j``). The pruning bounds treat ``a`` as in
:mod:`~magopt.guidance.planners.dp.fast`: ``a >= a_lo`` from the distance
still to go, the goal bound less ``gw (1 - a_lo)`` per remaining stage, a
per-stage information bound ``b`` as ``min(b, a_lo b)``, and the ``"fisher"``
bound's weight taken at the end of its range that keeps it a lower bound.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from magopt.guidance.metrics import (
    metric_kernel,
    single_reading_bound_kernel,
    trace_inverse_kernel,
    trace_ratio_kernel,
    trace_update_kernel,
)
from magopt.guidance.planners.steering import unicycle_step
from magopt.maps._bicubic import eval_point, in_valid_cell, locate, value_point

__all__ = ["search"]

_F = NDArray[np.float64]


@numba.njit(cache=True, nogil=True)
def search(  # pragma: no cover - compiled
    tab: tuple[Any, ...],
    fb: _F, gb: _F, lookup: tuple[Any, ...],
    starts: _F, weights: _F, actions: _F, speed: float, dt: float, horizon: int,
    goal: _F, normalize: bool, ell: float, tiny: float,
    mid: int, eps: float, delta2: float, smooth: float, order: int, center: float, scale: float,
    gw: _F, iw: _F, w_obs: float, gsuf: _F, goal_uniform: bool,
    pruned: bool, rem_info: _F, squash: bool, local_lb: _F,
    fisher: bool, sig2inv: float, pinv: float, hfac: float, g2max: float,
    arrival: bool, radius: float,
    vb: _F, vh: float, va: float, vfar: float,
    etab: tuple[Any, ...], eb: _F, elow: _F, ew: float,
    btrace: bool, bt0: _F, bq: float,
) -> tuple[NDArray[np.int64], float, float, float, int, int]:
    """Depth-first exact search over every option of the planner (compiled).

    Parameters
    ----------
    tab : tuple of ndarray
        :attr:`BicubicTable.arrays` of the map.
    fb, gb : ndarray, shape (4,)
        Inner bounds (feasible positions) and grid bounds (evaluation clamp), ``[x0, x1, y0, y1]`` m.
    lookup : tuple
        :attr:`CellLookup.arrays` of the map (the inside rule where it has masked cells).
    starts : ndarray, shape (T, 3)
        Start poses of the belief tracks, m and rad.
    weights : ndarray, shape (T,)
        Track weights (0: feasibility only).
    actions : ndarray, shape (n_a,)
        Yaw rates, rad/s.
    speed, dt : float
        Speed (m/s) and step (s).
    horizon : int
        ``H``, steps.
    goal : ndarray, shape (2,)
        Goal, m.
    normalize : bool
        Normalised (progress) or raw (squared distance) goal term.
    ell, tiny : float
        Step length (m) and distance smoothing (m^2).
    mid : int
        :func:`~magopt.guidance.metrics.metric_id` (-1 for ``"fisher"``).
    eps, delta2, smooth : float
        The metric's regularisation and constants.
    order : int
        Lie-derivative order (1 or 2).
    center, scale : float
        Standardisation of the metric (``"belief_trace"``: of its per-pose level, the
        per-pose statistics).
    gw, iw : ndarray, shape (H,)
        Weights of the goal and information terms of stage ``k + 1``
        (:meth:`GuidanceProblem.stage_weights`).
    w_obs : float
        Information weight.
    gsuf : ndarray, shape (H + 1,)
        ``sum(gw[k:])``.
    goal_uniform : bool
        Every stage after the first has the weight ``gw[H - 1]``.
    pruned : bool
        Branch and bound instead of the exhaustive tree.
    rem_info : ndarray, shape (H + 1,)
        Lower bounds of the remaining information term after depth k.
    squash : bool
        ``tanh`` of the standardised information term.
    local_lb : ndarray, shape (H + 1, ncx, ncy)
        Per-cell lower bounds of the next R stages.
    fisher : bool
        The path-accumulated ``"fisher"`` metric.
    sig2inv, pinv : float
        ``1 / sigma^2`` (1/nT^2) and ``1 / prior_std^2`` (1/m^2).
    hfac : float
        Weight of the ``"fisher"`` term per unit ``w_obs``.
    g2max : float
        Bound of one reading's information in reach (``"fisher"`` pruning), 1/m^2.
    arrival : bool
        The mission ends at the goal (:attr:`GuidanceProblem.arrival`): stage ``j``
        of a track has the "still travelling" weight ``a_j = clip((d_j - r) / l, 0, 1)``,
        its goal term is ``gw[j] (G_j - (1 - a_j))`` and its information term
        ``iw[j] a_j I_j`` (``"fisher"``: ``(sum_j iw[j] a_j) tanh(z)``).
    radius : float
        ``r``, the goal radius, m (used with ``arrival``, and by the terminal viability rule).
    vb : ndarray, shape (4,)
        Where a terminal turning circle's centre may lie, ``[x0, x1, y0, y1]`` m
        (:func:`magopt.guidance.numpy_cost.viability_constants`; infinite: no rule).
    vh, va : float
        ``l / 2`` and ``A``: the centres of the two turning circles of a terminal pose
        ``(p, u)`` are ``p + vh u -+ va n`` (``n`` the left normal), m.
    vfar : float
        ``2 R``: a terminal position this far from every side of ``fb`` is viable, m.
    etab, eb, elow, ew
        The route term (``goal_term="route"``): ``ew (E(x_H) - E(x_0))`` per track, ``E`` the
        bicubic table ``etab`` clamped to the box ``eb`` ``[x0, x1, y0, y1]`` m, ``elow``
        (2 H + 2, ncx, ncy) its lower bounds (:meth:`~magopt.guidance.route.RouteField.lower`)
        stacked on those of the rest of the way's cost (rows ``H + 1 ..``:
        :meth:`~magopt.guidance.route.RouteField.lower` weighted by ``gw[H - 1]`` and ``ew``),
        ``ew = W_obs`` (0: no route term).
    btrace : bool
        The ``"belief_trace"`` metric: each stage's term ``trace(P_j) / (trace(P_0) + 2 j bq) - 1``
        (:func:`~magopt.guidance.metrics.trace_update`, readings of variance ``1 / sig2inv``) plus
        the pose's level ``tanh((B - center) / scale)``, ``B`` the
        :func:`~magopt.guidance.metrics.single_reading_bound` and ``center, scale`` the per-pose
        statistics (``pose_median, pose_iqr``); its pruning bound every remaining reading at
        ``g2max`` in every direction, for both parts.
    bt0 : ndarray, shape (3,)
        ``P_0`` as ``[pxx, pxy, pyy]``, m^2.
    bq : float
        Position process-noise variance per step and axis, m^2.

    Viability (arrived at a stage, or a terminal turning circle inside) is checked on the mean
    track (track 0), as the feasibility.

    Returns
    -------
    tuple
        ``(best_idx, best_cost, best_goal, best_obs, nodes, leaves)``.
    """
    n_t = starts.shape[0]
    n_a = actions.shape[0]
    H = horizon
    st = np.empty((H + 1, n_t, 3))
    for t in range(n_t):
        for c in range(3):
            st[0, t, c] = starts[t, c]
    cum = np.zeros(H + 1)
    cumg = np.zeros(H + 1)
    cumo = np.zeros(H + 1)
    cs = np.empty((H, n_a))
    csg = np.empty((H, n_a))
    cso = np.empty((H, n_a))
    order_ = np.empty((H, n_a), dtype=np.int64)
    ptr = np.zeros(H, dtype=np.int64)
    pos = np.empty((H + 1, n_t, 2))
    dist = np.empty((H + 1, n_t))
    derv = np.empty((n_t, 5))
    path = np.zeros(H, dtype=np.int64)
    best_idx = np.zeros(H, dtype=np.int64)
    best = np.inf
    best_g = np.inf
    best_o = np.inf
    nodes = 0
    leaves = 0
    tol = 1e-9
    for t in range(n_t):
        dx = starts[t, 0] - goal[0]
        dy = starts[t, 1] - goal[1]
        dist[0, t] = math.sqrt(dx * dx + dy * dy + tiny)
    use_obs = w_obs > 0.0
    e0 = np.zeros(n_t)  # E at each track's start (the route term)
    if ew != 0.0:
        for t in range(n_t):
            qx = min(max(starts[t, 0], eb[0]), eb[1])
            e0[t] = value_point(*etab, qx, min(max(starts[t, 1], eb[2]), eb[3]))  # type: ignore[call-arg]
    masked = lookup[7]
    fst = np.zeros((H + 1, n_t, 3))  # accumulated reading information per track (fisher)
    bts = np.zeros((H + 1, n_t, 3))  # predicted covariance [pxx, pxy, pyy] per track (belief_trace)
    for t in range(n_t):
        bts[0, t, 0] = bt0[0]
        bts[0, t, 1] = bt0[1]
        bts[0, t, 2] = bt0[2]
    btr0 = bt0[0] + bt0[2]
    s2 = 1.0 / sig2inv
    # belief_trace pruning: a pose's level is at least the one of a reading at g2max
    levlb = (single_reading_bound_kernel(math.sqrt(g2max * s2), 0.0, pinv, sig2inv) - center) / scale
    if squash:
        levlb = math.tanh(levlb)
    levlb = min(levlb, 0.0)
    # the "still travelling" weights: r = -inf gives a = 1 everywhere (no arrival)
    rad = radius if arrival else -np.inf
    aw = np.ones(n_t)  # a of the children's shared position, per track
    sacc = np.zeros((H + 1, n_t))  # sum_j iw[j] a_j so far per track (fisher with arrival)
    isuf = np.zeros(H + 1)  # sum(iw[k:])
    for j in range(H - 1, -1, -1):
        isuf[j] = isuf[j + 1] + iw[j]
    trig = np.empty((n_t, 2))
    cos_a = np.empty(n_a)
    sin_a = np.empty(n_a)
    for a in range(n_a):
        cos_a[a] = math.cos(actions[a] * dt)
        sin_a[a] = math.sin(actions[a] * dt)

    k = 0
    expand = True
    while True:
        if expand:
            # children of the node at depth k share their positions
            feasible = True
            gsum = 0.0
            for t in range(n_t):
                th = st[k, t, 2]
                # the children share the position: it depends on this node's heading only
                px, py, _ = unicycle_step(st[k, t, 0], st[k, t, 1], th, 0.0, speed, dt)
                pos[k + 1, t, 0] = px
                pos[k + 1, t, 1] = py
                dx = px - goal[0]
                dy = py - goal[1]
                dnew = math.sqrt(dx * dx + dy * dy + tiny)
                dist[k + 1, t] = dnew
                at = min(max((dnew - rad) / ell, 0.0), 1.0)
                aw[t] = at
                sacc[k + 1, t] = sacc[k, t] + iw[k] * at
                if t == 0:
                    # inner bounds, then the map's own inside rule where it has masked cells
                    feasible = px >= fb[0] and px <= fb[1] and py >= fb[2] and py <= fb[3]
                    if feasible and masked:
                        feasible = in_valid_cell(*lookup, px, py)  # type: ignore[call-arg]
                trig[t, 0] = math.cos(th)
                trig[t, 1] = math.sin(th)
                if weights[t] > 0.0:
                    if normalize:
                        gsum += weights[t] * ((dnew - dist[k, t]) / ell - (1.0 - at))
                    else:
                        gsum += weights[t] * (dx * dx + dy * dy)
                    if use_obs:
                        qx = min(max(px, gb[0]), gb[1])
                        qy = min(max(py, gb[2]), gb[3])
                        r = eval_point(*tab, qx, qy)  # type: ignore[call-arg]
                        derv[t, 0] = r[1]
                        derv[t, 1] = r[2]
                        derv[t, 2] = r[3]
                        derv[t, 3] = r[4]
                        derv[t, 4] = r[5]
            nodes += 1
            esum = 0.0
            if ew != 0.0 and k + 1 == H:
                for t in range(n_t):
                    if weights[t] > 0.0:
                        qx = min(max(pos[k + 1, t, 0], eb[0]), eb[1])
                        qy = min(max(pos[k + 1, t, 1], eb[2]), eb[3])
                        ev = value_point(*etab, qx, qy)  # type: ignore[call-arg]
                        esum += weights[t] * ew * (ev - e0[t])
            fish_o = 0.0
            if fisher and use_obs:
                for t in range(n_t):
                    fst[k + 1, t, 0] = fst[k, t, 0] + derv[t, 0] * derv[t, 0] * sig2inv
                    fst[k + 1, t, 1] = fst[k, t, 1] + derv[t, 0] * derv[t, 1] * sig2inv
                    fst[k + 1, t, 2] = fst[k, t, 2] + derv[t, 1] * derv[t, 1] * sig2inv
                    if k + 1 == H and weights[t] > 0.0:
                        fa = fst[k + 1, t, 0] + pinv
                        fo = fst[k + 1, t, 1]
                        fd = fst[k + 1, t, 2] + pinv
                        zz = (trace_inverse_kernel(fa, fo, fd) - center) / scale
                        if squash:
                            zz = math.tanh(zz)
                        fac = sacc[k + 1, t] / w_obs if arrival else hfac
                        fish_o += weights[t] * fac * zz
            if btrace and use_obs:
                for t in range(n_t):
                    pa, pb, pd = trace_update_kernel(
                        bts[k, t, 0], bts[k, t, 1], bts[k, t, 2], derv[t, 0], derv[t, 1], bq, s2
                    )
                    bts[k + 1, t, 0] = pa
                    bts[k + 1, t, 1] = pb
                    bts[k + 1, t, 2] = pd
                    if weights[t] > 0.0:
                        gx = derv[t, 0]
                        gy = derv[t, 1]
                        one = single_reading_bound_kernel(gx, gy, pinv, sig2inv)
                        zz = (one - center) / scale
                        if squash:
                            zz = math.tanh(zz)
                        fish_o += weights[t] * aw[t] * (trace_ratio_kernel(pa, pd, btr0, bq, k + 1) + zz)
            for a in range(n_a):
                if not feasible:
                    cs[k, a] = np.inf
                    csg[k, a] = np.inf
                    cso[k, a] = np.inf
                    continue
                osum = fish_o
                if use_obs and not fisher and not btrace:
                    for t in range(n_t):
                        if weights[t] <= 0.0:
                            continue
                        gx = derv[t, 0]
                        gy = derv[t, 1]
                        ga = gx * gx
                        gbb = gx * gy
                        gd = gy * gy
                        if order >= 2:
                            c = trig[t, 0] * cos_a[a] - trig[t, 1] * sin_a[a]
                            s = trig[t, 1] * cos_a[a] + trig[t, 0] * sin_a[a]
                            r0 = ell * (derv[t, 2] * c + derv[t, 3] * s)
                            r1 = ell * (derv[t, 3] * c + derv[t, 4] * s)
                            ga += r0 * r0
                            gbb += r0 * r1
                            gd += r1 * r1
                        m = metric_kernel(ga, gbb, gd, mid, eps, delta2, smooth)
                        zz = (m - center) / scale
                        if squash:
                            zz = math.tanh(zz)
                        osum += weights[t] * (aw[t] * zz)
                csg[k, a] = gw[k] * gsum + esum
                if not use_obs:
                    cso[k, a] = 0.0
                elif fisher:
                    cso[k, a] = w_obs * osum
                else:
                    cso[k, a] = iw[k] * osum
                cs[k, a] = csg[k, a] + cso[k, a]
            if k + 1 == H:
                # leaf level: no need to order, just take the best viable child (the mean track has arrived
                # at some stage, or its terminal pose is far from every side or one of its turning circles fits)
                px = pos[k + 1, 0, 0]
                py = pos[k + 1, 0, 1]
                arrived = False
                for j in range(1, H + 1):
                    arrived = arrived or dist[j, 0] <= radius
                every = arrived or (
                    px - fb[0] >= vfar and fb[1] - px >= vfar and py - fb[2] >= vfar and fb[3] - py >= vfar
                )
                for a in range(n_a):
                    c = cs[k, a]
                    if c == np.inf:
                        continue
                    leaves += 1  # (evaluated, viable or not: the count of the specialised searches)
                    if not every:
                        hc = trig[0, 0] * cos_a[a] - trig[0, 1] * sin_a[a]
                        hs = trig[0, 1] * cos_a[a] + trig[0, 0] * sin_a[a]
                        mx = px + vh * hc
                        my = py + vh * hs
                        lx = mx - va * hs
                        ly = my + va * hc
                        rx = mx + va * hs
                        ry = my - va * hc
                        if not (
                            (lx >= vb[0] and lx <= vb[1] and ly >= vb[2] and ly <= vb[3])
                            or (rx >= vb[0] and rx <= vb[1] and ry >= vb[2] and ry <= vb[3])
                        ):
                            continue
                    newcost = cum[k] + c
                    if newcost < best:
                        best = newcost
                        best_g = cumg[k] + csg[k, a]
                        best_o = cumo[k] + cso[k, a]
                        for j in range(k):
                            best_idx[j] = path[j]
                        best_idx[k] = a
                ptr[k] = n_a
                expand = False
                if k == 0:
                    break
                k -= 1
                continue
            # visit children best first (insertion sort, |A| is small)
            for a in range(n_a):
                order_[k, a] = a
            for a in range(1, n_a):
                v = order_[k, a]
                j = a - 1
                while j >= 0 and cs[k, order_[k, j]] > cs[k, v]:
                    order_[k, j + 1] = order_[k, j]
                    j -= 1
                order_[k, j + 1] = v
            ptr[k] = 0
            expand = False

        if ptr[k] >= n_a:
            if k == 0:
                break
            k -= 1
            continue
        a = order_[k, ptr[k]]
        ptr[k] += 1
        c = cs[k, a]
        if c == np.inf:
            ptr[k] = n_a
            continue
        newcost = cum[k] + c
        if pruned:
            nrem = H - (k + 1)
            lb = 0.0
            for t in range(n_t):
                if weights[t] <= 0.0:
                    continue
                dcur = dist[k + 1, t]
                if normalize:
                    dmin = max(dcur - nrem * ell, math.sqrt(tiny))
                    lb += weights[t] * (dmin - dcur) / ell
                else:
                    for i in range(1, nrem + 1):
                        dm = max(dcur - i * ell, 0.0)
                        lb += weights[t] * dm * dm
            if goal_uniform or not normalize:
                lb = gw[H - 1] * lb
            else:
                lb = -gsuf[k + 1]
            # arrival: stage k + 1 + i has d >= d_{k+1} - i l, so a >= a_lo = clip((d_{k+1} - i l - r) / l, 0, 1)
            # and a = 1 for sure when d_{k+1} - nrem l - r >= l (always without arrival: r = -inf);
            # otherwise its goal term loses at most gw (1 - a_lo)
            for t in range(n_t):
                if weights[t] <= 0.0:
                    continue
                dcur = dist[k + 1, t]
                if dcur - nrem * ell - rad < ell:
                    for i in range(1, nrem + 1):
                        alo = min(max((dcur - i * ell - rad) / ell, 0.0), 1.0)
                        lb -= weights[t] * gw[k + i] * (1.0 - alo)
            if use_obs and not fisher and not btrace:
                # stage j > k + 1 lies within (j - k - 1) steps of the child's (shared) position:
                # local_lb[R, cell] sums the bounds of the next R stages around that cell; near the goal
                # each stage's bound b (the table's increments) enters as a I >= min(b, a_lo b)
                rr = nrem
                lloc = 0.0
                lrem = 0.0
                near = False
                for t in range(n_t):
                    if weights[t] <= 0.0:
                        continue
                    ci = locate(tab[0], tab[2], tab[4][0], tab[5][0], pos[k + 1, t, 0])
                    cj = locate(tab[1], tab[3], tab[4][1], tab[5][1], pos[k + 1, t, 1])
                    dcur = dist[k + 1, t]
                    if dcur - rr * ell - rad >= ell:
                        lloc += weights[t] * local_lb[rr, ci, cj]
                        lrem += weights[t] * rem_info[k + 1]
                    else:
                        near = True
                        for i in range(1, rr + 1):
                            alo = min(max((dcur - i * ell - rad) / ell, 0.0), 1.0)
                            pc = local_lb[i, ci, cj] - local_lb[i - 1, ci, cj]
                            ps = rem_info[k + i] - rem_info[k + i + 1]
                            lloc += weights[t] * (pc if pc < 0.0 else alo * pc)
                            lrem += weights[t] * (ps if ps < 0.0 else alo * ps)
                lb += w_obs * max(lloc, lrem if near else rem_info[k + 1])
            elif use_obs and btrace:
                # P_j >= L_j (Loewner order): L from the child's P with every remaining reading's
                # information g g^T / sigma^2 <= g2max I; each term a r >= r as r <= 0
                lbo = 0.0
                for t in range(n_t):
                    if weights[t] <= 0.0:
                        continue
                    la = bts[k + 1, t, 0]
                    lo_ = bts[k + 1, t, 1]
                    ld = bts[k + 1, t, 2]
                    for i in range(1, nrem + 1):
                        la += bq
                        ld += bq
                        det = la * ld - lo_ * lo_
                        if det <= 0.0:
                            rat = -1.0
                        else:
                            ia = ld / det + g2max
                            io = -lo_ / det
                            idd = la / det + g2max
                            det2 = ia * idd - io * io
                            la, lo_, ld = idd / det2, -io / det2, ia / det2
                            rat = min(trace_ratio_kernel(la, ld, btr0, bq, k + 1 + i), 0.0)
                        lbo += weights[t] * iw[k + i] * (rat + levlb)
                lb += lbo
            elif use_obs:
                # final information <= accumulated + r readings of at most g2max each (Loewner order)
                lbo = 0.0
                for t in range(n_t):
                    if weights[t] <= 0.0:
                        continue
                    fa = fst[k + 1, t, 0] + pinv + nrem * g2max
                    fo = fst[k + 1, t, 1]
                    fd = fst[k + 1, t, 2] + pinv + nrem * g2max
                    zz = (trace_inverse_kernel(fa, fo, fd) - center) / scale
                    if squash:
                        zz = math.tanh(zz)
                    fac = hfac
                    if arrival:
                        # the weight sum_j iw[j] a_j lies in [so far + sum iw a_lo, so far + sum iw]
                        shi = sacc[k + 1, t] + isuf[k + 1]
                        slo = shi
                        dcur = dist[k + 1, t]
                        if zz >= 0.0 and dcur - nrem * ell - rad < ell:
                            slo = sacc[k + 1, t]
                            for i in range(1, nrem + 1):
                                slo += iw[k + i] * min(max((dcur - i * ell - rad) / ell, 0.0), 1.0)
                        fac = slo / w_obs
                    lbo += weights[t] * fac * zz
                lb += w_obs * lbo
            if ew != 0.0:
                # the leaf lies within nrem steps of the child's position: elow bounds E there
                for t in range(n_t):
                    if weights[t] > 0.0:
                        qx = min(max(pos[k + 1, t, 0], eb[0]), eb[1])
                        qy = min(max(pos[k + 1, t, 1], eb[2]), eb[3])
                        ei = locate(etab[0], etab[2], etab[4][0], etab[5][0], qx)
                        ej = locate(etab[1], etab[3], etab[4][1], etab[5][1], qy)
                        rb = ew * (elow[nrem, ei, ej] - e0[t])
                        if goal_uniform:
                            # the distance and E bounded together (elow's second half), in place of both
                            dcur = dist[k + 1, t]
                            gsep = gw[H - 1] * (max(dcur - nrem * ell, math.sqrt(tiny)) - dcur) / ell
                            rb = max(rb, elow[H + 1 + nrem, ei, ej] - gw[H - 1] * dcur / ell - ew * e0[t] - gsep)
                        lb += weights[t] * rb
            if newcost + lb >= best + tol * (1.0 + abs(best)):
                # siblings share the position, hence the bound, and come in increasing cost
                ptr[k] = n_a
                continue
        path[k] = a
        for t in range(n_t):
            st[k + 1, t, 0] = pos[k + 1, t, 0]
            st[k + 1, t, 1] = pos[k + 1, t, 1]
            st[k + 1, t, 2] = st[k, t, 2] + actions[a] * dt
        cum[k + 1] = newcost
        cumg[k + 1] = cumg[k] + csg[k, a]
        cumo[k + 1] = cumo[k] + cso[k, a]
        k += 1
        expand = True
    return best_idx, best, best_g, best_o, nodes, leaves
