"""Receding-horizon dynamic programming over a discrete yaw-rate set (the paper's DP planner).

:class:`DPPlanner` returns the exact minimum of the problem's horizon cost
(:meth:`magopt.guidance.problem.GuidanceProblem.path_cost`) over all ``|A|^H`` yaw-rate
sequences drawn from the action set ``A`` — the paper's DP recursion
``J*(x_k) = min_w [J(f(x_k, w)) + J*_{k+1}(x_{k+1})]`` evaluated on the full
tree (no two sequences reach the same state, so the recursion *is* the tree).

Searches (all exact):

* ``"full"`` — every sequence, depth first in a compiled kernel. The unicycle
  moves along its *current* heading, so the ``|A|`` children of a node share
  their position: the map is evaluated once per node, the metric once per child.
* ``"pruned"`` — branch and bound with an admissible bound: children are
  visited best first, and a subtree is skipped when its cost so far plus a
  lower bound on the rest cannot beat the best complete sequence. The bound
  is exact for the goal term (the distance can shrink by at most one step
  length per step) and, for the information term, the smallest value the
  metric can take anywhere within reach of the node for each remaining stage,
  from rigorous per-cell bounds of the map derivatives (Bernstein
  coefficients of the bicubic pieces). It returns the same optimum as
  ``"full"``. Pruning is strong when the goal term dominates and weak where
  the information term is large and flat (the vehicle circling an informative
  spot), where it can approach the full tree.
* ``"auto"`` (default) — ``"full"`` up to 5^6 leaves, else ``"pruned"``.

The ``"fisher"`` metric, whose value belongs to the whole path, is carried
along the tree as accumulated information per node; its pruning bound adds, for
every remaining reading, the largest ``|grad h|^2 / sigma^2`` in the reachable
region (the bound is monotone in information).

Belief modes: ``"mean"`` (the paper) plans from the belief mean;
``"expected"`` minimises the cost averaged over ``samples`` poses drawn from
the particle belief by weight (with this planner's ``rng``); feasibility is
judged on the path from the mean, the samples' positions are clamped to the
grid for evaluation.

Hybrid rule (the paper's "switch it off when not worth it"): the summed
information term rewards *being* in informative places, so at longer horizons
the vehicle can find it worth circling there. Measured on ``lab`` (paper
settings, 30 paired seeds, ``W_obs = 1.5`` vs 0): the trace reduction grows
with the horizon, 14 % (H=3), 25 % (H=5), 38 % (H=8), but at H=8 only 20 %
of runs reached the goal; with ``hybrid_cov_trace=0.01`` (m^2, half the
paper's P0 trace) the reductions were 14 / 24 / 35 % with every run reaching
the goal.

Infeasible sequences (a predicted position outside
:meth:`~magopt.guidance.problem.GuidanceProblem.inside`) are discarded; if none is
feasible the plan has status ``INFEASIBLE`` and turns toward the centre of
the map at the largest yaw rate available.

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=5)
>>> plan = DPPlanner(prob).plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.omega.shape, plan.states.shape, plan.status.name
((5,), (6, 3), 'OPTIMAL')
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError
from magopt.estimation.belief import Belief, ParticleBelief, as_belief
from magopt.estimation.vehicle import wrap_angle
from magopt.guidance import objectives as obj
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.problem import GuidanceProblem
from magopt.maps._bicubic import eval_point
from magopt.rng import RngLike, as_generator

__all__ = ["BELIEF_MODES", "SEARCHES", "DPPlanner", "cell_metric_lower_bounds"]

#: Allowed ``search`` values.
SEARCHES: tuple[str, ...] = ("auto", "full", "pruned")
#: Allowed ``belief_mode`` values.
BELIEF_MODES: tuple[str, ...] = ("mean", "expected")

_AUTO_FULL_LEAVES = 5**6


# --------------------------------------------------------------------------- cell bounds

_BINOM = np.array([[math.comb(i, k) for k in range(4)] for i in range(4)], dtype=float)
# power basis (degree 3, t in [0, 1]) -> Bernstein basis: b_i = sum_{k<=i} C(i,k)/C(3,k) a_k
_P2B = np.array([[_BINOM[i, k] / math.comb(3, k) if k <= i else 0.0 for k in range(4)] for i in range(4)])


def _abs_max(coef: NDArray[np.float64]) -> NDArray[np.float64]:
    """Upper bound of |p(u, v)| on [0, 1]^2 per cell from power coefficients ``(..., 4, 4)``."""
    bern = np.einsum("ia,...ab,jb->...ij", _P2B, coef, _P2B)
    return np.max(np.abs(bern), axis=(-2, -1))


def _derivative_coef(coef: NDArray[np.float64], du: int, dv: int) -> NDArray[np.float64]:
    out = coef
    for _ in range(du):
        nxt = np.zeros_like(out)
        nxt[..., :3, :] = out[..., 1:, :] * np.arange(1, 4)[:, None]
        out = nxt
    for _ in range(dv):
        nxt = np.zeros_like(out)
        nxt[..., :, :3] = out[..., :, 1:] * np.arange(1, 4)[None, :]
        out = nxt
    return out


def cell_metric_lower_bounds(problem: GuidanceProblem) -> NDArray[np.float64]:
    """Rigorous lower bound of the problem's per-pose metric in every cell of the map's spline.

    Over a cell and all headings: with upper bounds ``|h_x|, |h_y|, |h_xx|,
    |h_xy|, |h_yy|`` from the Bernstein coefficients of each bicubic piece,
    ``det O_G <= l^2 (A^2 + B^2)`` with ``A = |h_x||h_xy| + |h_y||h_xx|`` and
    ``B = |h_x||h_yy| + |h_y||h_xy|``, and ``trace O_G <= |grad h|^2 + l^2 |H|_F^2``;
    each metric is monotone in these (see the module notes).

    Parameters
    ----------
    problem : GuidanceProblem
        A problem with a Grammian metric.

    Returns
    -------
    ndarray, shape (ncx, ncy)
        Lower bounds of the raw metric per spline cell (cells of ``map.table``).
    """
    mid = obj.metric_id(problem.metric)
    tab = problem.map.table
    coef = np.asarray(tab.coef)
    hx = np.diff(tab.bx)[:, None]
    hy = np.diff(tab.by)[None, :]
    gx = _abs_max(_derivative_coef(coef, 1, 0)) / hx
    gy = _abs_max(_derivative_coef(coef, 0, 1)) / hy
    hxx = _abs_max(_derivative_coef(coef, 2, 0)) / hx**2
    hxy = _abs_max(_derivative_coef(coef, 1, 1)) / (hx * hy)
    hyy = _abs_max(_derivative_coef(coef, 0, 2)) / hy**2
    ell = problem.vehicle.step_length
    eps = problem.normalization.eps
    d2 = math.sqrt(eps)
    if int(problem.lie_order) >= 2:
        a = gx * hxy + gy * hxx
        b = gx * hyy + gy * hxy
        dmax = ell**2 * (a * a + b * b)
        tmax = gx**2 + gy**2 + ell**2 * (hxx**2 + 2 * hxy**2 + hyy**2)
    else:
        dmax = np.zeros_like(gx)
        tmax = gx**2 + gy**2
    # slack for round-off in the kernel's evaluation of the same quantities
    dmax = dmax * (1 + 1e-9)
    tmax = tmax * (1 + 1e-9)
    if mid == 0:
        lb = 1.0 / (dmax + eps)
    elif mid == 1:
        lb = -np.log(dmax + eps)
    elif mid == 2:
        lb = 2.0 / np.sqrt(dmax + d2 * tmax + eps)
    else:
        lb = -np.log(np.minimum(np.sqrt(dmax), 0.5 * tmax) + d2)
    return lb - 1e-12 * np.abs(lb)


# --------------------------------------------------------------------------- compiled search


@numba.njit(cache=True, nogil=True, inline="always")
def _metric(a, b, d, mid, eps, delta2, smooth):  # type: ignore[no-untyped-def]  # pragma: no cover
    if mid == 0:
        return 1.0 / (a * d - b * b + eps)
    if mid == 1:
        return -math.log(a * d - b * b + eps)
    if mid == 2:
        aa = a + delta2
        dd = d + delta2
        return (aa + dd) / (aa * dd - b * b)
    hm = 0.5 * (a - d)
    lam = 0.5 * (a + d) - math.sqrt(hm * hm + b * b + smooth)
    return -math.log(lam + delta2)


@numba.njit(cache=True, nogil=True, inline="always")
def _cell(b, p):  # type: ignore[no-untyped-def]  # pragma: no cover
    # index i with b[i] <= p < b[i + 1], clipped to [0, len(b) - 2]
    lo = 0
    hi = b.shape[0] - 1
    if p <= b[0]:
        return 0
    if p >= b[hi]:
        return hi - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if b[mid] <= p:
            lo = mid
        else:
            hi = mid
    return lo


@numba.njit(cache=True, nogil=True)
def _inside(px, py, fb, xg, yg, cell_ok, has_mask):  # type: ignore[no-untyped-def]  # pragma: no cover
    if not (px >= fb[0] and px <= fb[1] and py >= fb[2] and py <= fb[3]):
        return False
    if not has_mask:
        return True
    # cell of the node grid (last cell closed)
    lo = 0
    hi = xg.shape[0] - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xg[mid] <= px:
            lo = mid
        else:
            hi = mid
    i = lo
    lo = 0
    hi = yg.shape[0] - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if yg[mid] <= py:
            lo = mid
        else:
            hi = mid
    return cell_ok[lo, i] != 0


@numba.njit(cache=True, nogil=True)
def _search(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    tab,
    fb, gb, xg, yg, cell_ok, has_mask,
    starts, weights, actions, speed, dt, horizon,
    goal, normalize, ell, tiny,
    mid, eps, delta2, smooth, order, center, scale, w_goal, w_obs,
    pruned, rem_info, squash, local_lb, lbx, lby,
    fisher, sig2inv, pinv, hfac, g2max,
):
    """Depth-first exact search; returns (best_idx, best_cost, best_goal, best_obs, nodes, leaves)."""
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
    fst = np.zeros((H + 1, n_t, 3))  # accumulated reading information per track (fisher)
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
                px = st[k, t, 0] + speed * math.cos(th) * dt
                py = st[k, t, 1] + speed * math.sin(th) * dt
                pos[k + 1, t, 0] = px
                pos[k + 1, t, 1] = py
                dx = px - goal[0]
                dy = py - goal[1]
                dnew = math.sqrt(dx * dx + dy * dy + tiny)
                dist[k + 1, t] = dnew
                if t == 0:
                    feasible = _inside(px, py, fb, xg, yg, cell_ok, has_mask)
                trig[t, 0] = math.cos(th)
                trig[t, 1] = math.sin(th)
                if weights[t] > 0.0:
                    if normalize:
                        gsum += weights[t] * (dnew - dist[k, t]) / ell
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
                        zz = ((fa + fd) / (fa * fd - fo * fo) - center) / scale
                        if squash:
                            zz = math.tanh(zz)
                        fish_o += weights[t] * hfac * zz
            for a in range(n_a):
                if not feasible:
                    cs[k, a] = np.inf
                    csg[k, a] = np.inf
                    cso[k, a] = np.inf
                    continue
                osum = fish_o
                if use_obs and not fisher:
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
                        m = _metric(ga, gbb, gd, mid, eps, delta2, smooth)
                        zz = (m - center) / scale
                        if squash:
                            zz = math.tanh(zz)
                        osum += weights[t] * zz
                csg[k, a] = w_goal * gsum
                cso[k, a] = w_obs * osum if use_obs else 0.0
                cs[k, a] = csg[k, a] + cso[k, a]
            if k + 1 == H:
                # leaf level: no need to order, just take the best child
                for a in range(n_a):
                    c = cs[k, a]
                    if c == np.inf:
                        continue
                    leaves += 1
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
            r = H - (k + 1)
            lb = 0.0
            for t in range(n_t):
                if weights[t] <= 0.0:
                    continue
                dcur = dist[k + 1, t]
                if normalize:
                    dmin = max(dcur - r * ell, math.sqrt(tiny))
                    lb += weights[t] * (dmin - dcur) / ell
                else:
                    for i in range(1, r + 1):
                        dm = max(dcur - i * ell, 0.0)
                        lb += weights[t] * dm * dm
            lb = w_goal * lb
            if use_obs and not fisher:
                # stage j > k + 1 lies within (j - k - 1) steps of the child's (shared) position:
                # local_lb[R, cell] sums the bounds of the next R stages around that cell
                rr = H - (k + 1)
                lloc = 0.0
                for t in range(n_t):
                    if weights[t] <= 0.0:
                        continue
                    ci = _cell(lbx, pos[k + 1, t, 0])
                    cj = _cell(lby, pos[k + 1, t, 1])
                    lloc += weights[t] * local_lb[rr, ci, cj]
                lb += w_obs * max(lloc, rem_info[k + 1])
            elif use_obs:
                # final information <= accumulated + r readings of at most g2max each (Loewner order)
                lbo = 0.0
                for t in range(n_t):
                    if weights[t] <= 0.0:
                        continue
                    fa = fst[k + 1, t, 0] + pinv + r * g2max
                    fo = fst[k + 1, t, 1]
                    fd = fst[k + 1, t, 2] + pinv + r * g2max
                    zz = ((fa + fd) / (fa * fd - fo * fo) - center) / scale
                    if squash:
                        zz = math.tanh(zz)
                    lbo += weights[t] * hfac * zz
                lb += w_obs * lbo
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


# --------------------------------------------------------------------------- planner


def _check_choice(name: str, value: object, allowed: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise InvalidInputError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def _opt_positive(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not (
        math.isfinite(value) and value >= 0
    ):
        raise InvalidInputError(f"{name} must be None or a finite number >= 0, got {value!r}")
    return float(value)


class DPPlanner(Planner):
    """Exact receding-horizon DP over a discrete yaw-rate set.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation (map, vehicle, goal, weights, horizon, metric).
    actions_deg : sequence of float
        Yaw rates in deg/s (paper: ``[-45, -22, 0, 22, 45]``); distinct, finite.
    search : {"auto", "full", "pruned"}
        Exhaustive tree or exact branch and bound (see the module notes).
    belief_mode : {"mean", "expected"}
        Plan from the belief mean (paper) or minimise the cost averaged over
        ``samples`` poses drawn from the particle belief.
    samples : int
        Number of belief samples ``K`` for ``"expected"`` (>= 1).
    hybrid_cov_trace : float or None
        Hybrid rule (the paper's "switch it off when not worth it"): when the
        belief's position covariance trace (m^2) is below this, the
        information term is switched off for this step.
    hybrid_gain : float or None
        Hybrid rule: when the information plan's predicted information term
        (normalised, summed over the horizon) is better than the pure-goal
        plan's by less than this, the pure-goal plan is used.
    high_info_level : float
        ``Plan.high_information`` is ``True`` when the standardised metric
        (:meth:`GuidanceProblem.information_level`) at the next pose is at most
        this (default -0.5: well inside the map's more informative half); the
        simulator passes it to :meth:`Magnetometer.due` for the adaptive rate.
    rng : numpy.random.Generator or int or None
        Source of the belief samples (``"expected"`` only); see :meth:`reseed`.

    Notes
    -----
    ``Plan.terms`` holds the weighted ``"goal"`` and ``"obs"`` terms (summing
    to ``cost``); ``Plan.info`` holds ``dt``, ``nodes`` (expanded),
    ``leaves`` (complete sequences evaluated), ``search``, ``belief_mode``,
    ``info_active`` (hybrid), ``high_information``, ``information_level``
    (the standardised metric at the next pose) and ``goal_distance`` (m).
    """

    def __init__(
        self,
        problem: GuidanceProblem,
        actions_deg: Sequence[float] = (-45.0, -22.0, 0.0, 22.0, 45.0),
        search: str = "auto",
        belief_mode: str = "mean",
        samples: int = 16,
        hybrid_cov_trace: float | None = None,
        hybrid_gain: float | None = None,
        high_info_level: float = -0.5,
        rng: RngLike = None,
    ) -> None:
        if not isinstance(problem, GuidanceProblem):
            raise InvalidInputError(f"problem must be a GuidanceProblem, got {type(problem).__name__}")
        try:
            acts = np.asarray([float(a) for a in actions_deg], dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"actions_deg must be a sequence of numbers (deg/s), got {actions_deg!r}") from exc
        if acts.size < 1 or not np.all(np.isfinite(acts)):
            raise InvalidInputError(f"actions_deg must hold at least one finite yaw rate, got {actions_deg!r}")
        if np.unique(acts).size != acts.size:
            raise InvalidInputError(f"actions_deg must be distinct, got {actions_deg!r}")
        self.problem = problem
        self.actions_deg = tuple(float(a) for a in acts)
        self.actions = np.ascontiguousarray(np.deg2rad(acts))
        self.search = _check_choice("search", search, SEARCHES)
        self.belief_mode = _check_choice("belief_mode", belief_mode, BELIEF_MODES)
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
            raise InvalidInputError(f"samples must be an integer >= 1, got {samples!r}")
        self.samples = int(samples)
        self.hybrid_cov_trace = _opt_positive("hybrid_cov_trace", hybrid_cov_trace)
        self.hybrid_gain = _opt_positive("hybrid_gain", hybrid_gain)
        if isinstance(high_info_level, bool) or not isinstance(high_info_level, (int, float)) or not math.isfinite(
            high_info_level
        ):
            raise InvalidInputError(f"high_info_level must be a finite number, got {high_info_level!r}")
        self.high_info_level = float(high_info_level)
        self._rng = as_generator(rng)
        self._cell_lb: NDArray[np.float64] | None = None
        self._cell_g2: NDArray[np.float64] | None = None
        self._static: tuple[Any, ...] | None = None
        self._zeros = np.zeros(problem.horizon + 1)
        self._no_local = np.full((problem.horizon + 1, 1, 1), -np.inf)
        self._local: NDArray[np.float64] | None = None
        self._w0: GuidanceProblem | None = None

    # ------------------------------------------------------------------ options
    @property
    def effective_search(self) -> str:
        """The search actually used: ``"full"`` or ``"pruned"``."""
        if self.search == "auto":
            return "full" if self.actions.size ** self.problem.horizon <= _AUTO_FULL_LEAVES else "pruned"
        return self.search

    def reseed(self, rng: RngLike) -> None:
        """Replace the generator of the belief samples.

        Parameters
        ----------
        rng : numpy.random.Generator or int or None
            New source of randomness.
        """
        self._rng = as_generator(rng)

    # ------------------------------------------------------------------ helpers
    def _tracks(self, belief: Belief) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        mean = np.asarray(belief.mean, dtype=float)
        if self.belief_mode == "mean":
            return mean[None, :], np.ones(1)
        if not isinstance(belief, ParticleBelief):
            raise InvalidInputError(
                f"belief_mode='expected' needs a ParticleBelief to sample from, got {type(belief).__name__}"
            )
        idx = self._rng.choice(belief.n, size=self.samples, replace=True, p=belief.weights)
        starts = np.vstack([mean[None, :], belief.particles[idx]])
        w = np.concatenate([[0.0], np.full(self.samples, 1.0 / self.samples)])
        return starts, w

    def _g2max(self, starts: NDArray[np.float64]) -> float:
        """Upper bound of ``|grad h|^2 / sigma^2`` over the region reachable within the horizon, 1/m^2."""
        prob = self.problem
        if self._cell_g2 is None:
            tab = prob.map.table
            coef = np.asarray(tab.coef)
            gx = _abs_max(_derivative_coef(coef, 1, 0)) / np.diff(tab.bx)[:, None]
            gy = _abs_max(_derivative_coef(coef, 0, 1)) / np.diff(tab.by)[None, :]
            self._cell_g2 = (gx**2 + gy**2) * (1 + 1e-9) / float(prob.sigma) ** 2
        i0, i1, j0, j1 = self._box(starts, prob.horizon * prob.vehicle.step_length)
        return float(np.max(self._cell_g2[i0 : i1 + 1, j0 : j1 + 1]))

    def _box(self, starts: NDArray[np.float64], r: float) -> tuple[int, int, int, int]:
        tab = self.problem.map.table
        lo = starts[:, :2].min(axis=0)
        hi = starts[:, :2].max(axis=0)
        ncx = tab.bx.size - 1
        ncy = tab.by.size - 1
        i0 = int(np.clip(np.searchsorted(tab.bx, lo[0] - r, side="right") - 1, 0, ncx - 1))
        i1 = int(np.clip(np.searchsorted(tab.bx, hi[0] + r, side="right") - 1, 0, ncx - 1))
        j0 = int(np.clip(np.searchsorted(tab.by, lo[1] - r, side="right") - 1, 0, ncy - 1))
        j1 = int(np.clip(np.searchsorted(tab.by, hi[1] + r, side="right") - 1, 0, ncy - 1))
        return i0, i1, j0, j1

    def _local_lb(self) -> NDArray[np.float64]:
        """``L[R, i, j]``: lower bound of the next ``R`` normalised stage terms from anywhere in cell ``(i, j)``."""
        if self._local is None:
            from scipy.ndimage import minimum_filter

            prob = self.problem
            if self._cell_lb is None:
                self._cell_lb = cell_metric_lower_bounds(prob)
            tab = prob.map.table
            nz = prob.normalization
            H = prob.horizon
            ell = prob.vehicle.step_length
            wmin = float(min(np.min(np.diff(tab.bx)), np.min(np.diff(tab.by))))
            out = np.zeros((H + 1, *self._cell_lb.shape))
            for r in range(1, H + 1):
                half = math.ceil(r * ell / wmin * (1 + 1e-9))  # cell offsets reachable within r steps
                mf = minimum_filter(self._cell_lb, size=2 * half + 1, mode="nearest")
                z = (mf - nz.info_center) / nz.info_scale
                out[r] = out[r - 1] + (np.tanh(z) if prob.squashed else z)
            self._local = np.ascontiguousarray(out)
        return self._local

    def _rem_info(self, starts: NDArray[np.float64]) -> NDArray[np.float64]:
        """Lower bounds of the remaining information term after depth k, shape (H + 1,)."""
        prob = self.problem
        if self._cell_lb is None:
            self._cell_lb = cell_metric_lower_bounds(prob)
        nz = prob.normalization
        H = prob.horizon
        ell = prob.vehicle.step_length
        per = np.zeros(H + 1)  # per[j]: bound of stage j's normalised term
        for j in range(1, H + 1):
            i0, i1, j0, j1 = self._box(starts, j * ell)
            mmin = float(np.min(self._cell_lb[i0 : i1 + 1, j0 : j1 + 1]))
            z = (mmin - nz.info_center) / nz.info_scale
            per[j] = math.tanh(z) if prob.squashed else z
        rem = np.zeros(H + 1)
        for k in range(H - 1, -1, -1):
            rem[k] = rem[k + 1] + per[k + 1]
        return rem

    def _solve_kernel(
        self, prob: GuidanceProblem, starts: NDArray[np.float64], w: NDArray[np.float64], goal: NDArray[np.float64],
        pruned: bool,
    ) -> tuple[NDArray[np.int64], float, float, float, int, int]:
        if self._static is None:
            m = prob.map
            (fx0, fx1), (fy0, fy1) = prob.inner_bounds
            (gx0, gx1), (gy0, gy1) = m.bounds
            valid = m.valid
            has_mask = not bool(np.all(valid))
            cell_ok = (valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:]).astype(np.uint8)
            self._static = (
                tuple(m.table.arrays),
                np.array([fx0, fx1, fy0, fy1]),
                np.array([gx0, gx1, gy0, gy1]),
                m.x,
                m.y,
                cell_ok,
                has_mask,
            )
        nz = prob.normalization
        fisher = not prob.stage_additive
        mid = -1 if fisher else obj.metric_id(prob.metric)
        use_local = pruned and prob.w_obs > 0 and not fisher
        rem = self._rem_info(starts) if use_local else self._zeros
        local = self._local_lb() if use_local else self._no_local
        g2max = self._g2max(starts) if (pruned and prob.w_obs > 0 and fisher) else 0.0
        sq = math.sqrt(nz.eps)
        res = _search(  # type: ignore[call-arg]
            *self._static,
            np.ascontiguousarray(starts, dtype=float), np.ascontiguousarray(w, dtype=float),
            self.actions, float(prob.vehicle.speed), float(prob.vehicle.dt), int(prob.horizon),
            np.ascontiguousarray(goal, dtype=float), bool(prob.normalize), float(nz.step_length),
            float((1e-6 * nz.step_length) ** 2),
            mid, float(nz.eps), sq, float((obj._MIN_EIG_SMOOTH * sq) ** 2),
            int(prob.lie_order), float(nz.info_center), float(nz.info_scale), float(prob.w_goal), float(prob.w_obs),
            bool(pruned), rem, bool(prob.squashed), local, prob.map.table.bx, prob.map.table.by,
            bool(fisher), 1.0 / float(prob.sigma) ** 2, 1.0 / float(nz.prior_std) ** 2,
            float(prob.horizon if prob.normalize else 1.0), float(g2max),
        )
        idx, best, bg, bo, nodes, leaves = res
        return np.asarray(idx), float(best), float(bg), float(bo), int(nodes), int(leaves)

    def _solve(
        self, prob: GuidanceProblem, starts: NDArray[np.float64], w: NDArray[np.float64], goal: NDArray[np.float64]
    ) -> tuple[NDArray[np.int64], float, float, float, int, int]:
        search = self.effective_search
        return self._solve_kernel(prob, starts, w, goal, pruned=(search == "pruned"))

    def _goal_problem(self) -> GuidanceProblem:
        if self._w0 is None:
            self._w0 = self.problem.with_(w_obs=0.0)
            # the same map statistics (they do not depend on the weights)
            self._w0.__dict__["normalization"] = self.problem.normalization
        return self._w0

    def _turn_back(self, pose: NDArray[np.float64]) -> NDArray[np.float64]:
        prob = self.problem
        (x0, x1), (y0, y1) = prob.map.bounds
        centre = np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0])
        veh = prob.vehicle
        s = pose.copy()
        om = np.empty(prob.horizon)
        for k in range(prob.horizon):
            err = float(wrap_angle(math.atan2(centre[1] - s[1], centre[0] - s[0]) - s[2]))
            heads = wrap_angle(err - self.actions * veh.dt)
            om[k] = self.actions[int(np.argmin(np.abs(heads)))]
            s = veh.step(s, om[k])[0]
        return om

    # --------------------------------------------------------------------- plan
    def plan(self, belief: Belief | ArrayLike, goal: ArrayLike | None = None) -> Plan:
        """Plan ``problem.horizon`` yaw rates from the belief.

        Parameters
        ----------
        belief : Belief or array_like, shape (3,)
            Current belief or pose ``[x, y, theta]`` (m, m, rad).
        goal : array_like, shape (2,), optional
            Goal override, metres.

        Returns
        -------
        Plan
            ``omega`` (H,) rad/s, ``states`` (H + 1, 3) predicted from the
            mean; status ``OPTIMAL``, ``GOAL_REACHED`` (mean within the goal
            radius; still a valid plan) or ``INFEASIBLE`` (turning back inside).
        """
        t0 = time.perf_counter()
        prob = self.problem
        g = prob.goal_for(goal)
        bel = None if isinstance(belief, (np.ndarray, list, tuple)) else belief
        if bel is not None and not isinstance(bel, Belief):
            bel = None
        if bel is None:
            pose = np.asarray(belief, dtype=float).reshape(-1)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                raise InvalidInputError(f"belief must be a Belief or a finite pose [x, y, theta], got {belief!r}")
            bel = as_belief(pose) if self.belief_mode == "expected" else None
        starts, w = self._tracks(bel) if bel is not None else (pose[None, :], np.ones(1))
        mean = starts[0]
        info_active = prob.w_obs > 0
        if (
            info_active
            and self.hybrid_cov_trace is not None
            and (bel is None or float(bel.cov_trace) < self.hybrid_cov_trace)
        ):
            info_active = False
        solve_prob = prob if info_active else self._goal_problem()
        idx, best, bg, bo, nodes, leaves = self._solve(solve_prob, starts, w, g)
        if info_active and self.hybrid_gain is not None and math.isfinite(best):
            gp = self._goal_problem()
            gidx, gbest, gbg, _, gn, gl = self._solve(gp, starts, w, g)
            nodes += gn
            leaves += gl
            if math.isfinite(gbest):
                # information term (normalised sum) of the goal plan under the full problem
                om_goal = self.actions[gidx]
                go = self._weighted_obs(prob, starts, w, om_goal, g)
                gain = (go - bo) / max(prob.w_obs, 1e-300)
                if gain < self.hybrid_gain:
                    info_active = False
                    idx, best, bg, bo = gidx, gbg + go, gbg, go
        veh = prob.vehicle
        if math.isfinite(best):
            omega = self.actions[idx]
            status = PlanStatus.OPTIMAL
            cost, terms = best, {"goal": bg, "obs": bo}
        else:
            omega = self._turn_back(mean)
            status = PlanStatus.INFEASIBLE
            cost, terms = math.inf, {}
        states = np.empty((omega.size + 1, 3))
        states[0] = mean
        v, dt = veh.speed, veh.dt
        for k in range(omega.size):  # the unicycle step, as Unicycle.step (no noise)
            x, y, th = states[k]
            states[k + 1] = (x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th + omega[k] * dt)
        d0 = float(np.hypot(*(mean[:2] - g)))
        if d0 <= float(prob.goal_radius):  # type: ignore[arg-type]
            status = PlanStatus.GOAL_REACHED
        level = float(prob.information_level(states[1:2])[0])
        return Plan(
            omega=omega,
            states=states,
            cost=cost,
            status=status,
            terms=terms,
            solve_time=time.perf_counter() - t0,
            info={
                "nodes": nodes,
                "leaves": leaves,
                "search": self.effective_search,
                "belief_mode": self.belief_mode,
                "info_active": bool(info_active),
                "information_level": level,
                "goal_distance": d0,
            },
            dt=veh.dt,
            high_information=bool(level <= self.high_info_level),
        )

    def _weighted_obs(
        self, prob: GuidanceProblem, starts: NDArray[np.float64], w: NDArray[np.float64], om: NDArray[np.float64],
        goal: NDArray[np.float64],
    ) -> float:
        total = 0.0
        for t in range(starts.shape[0]):
            if w[t] <= 0:
                continue
            _, terms = prob.path_cost(prob.vehicle.rollout(starts[t], om)[None], goal, check_feasible=False)
            total += w[t] * float(terms["obs"][0])
        return total

    def __repr__(self) -> str:
        return (
            f"DPPlanner(actions_deg={list(self.actions_deg)}, search={self.search!r}, "
            f"belief_mode={self.belief_mode!r}, horizon={self.problem.horizon})"
        )

