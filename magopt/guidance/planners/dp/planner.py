"""The :class:`DPPlanner` (see :mod:`magopt.guidance.planners.dp` for the method)."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate
from magopt.errors import InvalidInputError, WorkBudgetError
from magopt.estimation.belief import Belief, ParticleBelief, as_belief
from magopt.guidance import metrics, numpy_cost, route
from magopt.guidance.normalization import distance_smoothing
from magopt.guidance.planners import steering
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.planners.dp import fast, levels
from magopt.guidance.planners.dp.bounds import cell_gradient_bounds, cell_metric_lower_bounds
from magopt.guidance.planners.dp.kernel import search as _search
from magopt.guidance.problem import GuidanceProblem
from magopt.rng import RngLike, as_generator

__all__ = ["BELIEF_MODES", "DEFAULT_ACTIONS_DEG", "DEFAULT_MAX_LEAVES", "SEARCHES", "DPPlanner"]

#: The default yaw rates of :class:`DPPlanner`, deg/s (the paper's).
DEFAULT_ACTIONS_DEG: tuple[float, ...] = (-45.0, -22.0, 0.0, 22.0, 45.0)
#: Allowed ``search`` values.
SEARCHES: tuple[str, ...] = ("auto", "full", "pruned")
#: Allowed ``belief_mode`` values.
BELIEF_MODES: tuple[str, ...] = ("mean", "expected")

#: ``search="auto"``: leaves up to which the exhaustive search is used. Measured (``plan()`` of both on 24
#: random states of the three built-in maps, a rough masked map and a real survey window, four W_obs, four
#: Grammian metrics, 3/5/7 yaw rates): planning from the mean with a Grammian metric, branch and bound is
#: as fast at 5^4 leaves (0.8-1.1x) and faster beyond (0.1-0.8x at 5^5); with ``"fisher"`` or
#: ``belief_mode="expected"`` its bound costs more than it saves up to 5^5 (1.1-1.4x) and pays from 5^6.
_AUTO_FULL_LEAVES = 5**4
_AUTO_FULL_LEAVES_HEAVY = 5**6
#: The kernel's ``P_0`` argument when the metric is not ``"belief_trace"`` (unused there).
_NO_P0 = np.zeros(3)
# --- issue 13: work budget
#: Default work budget of a plan: sequences (leaves x tracks) a search may have to evaluate in the worst case.
#: 5^10: measured 3.3 s for an exhaustive and 0.6 s for a pruned search at H = 10 on 5 yaw rates (lab map,
#: 2 cores at load average 15, i.e. about 7x oversubscribed).
DEFAULT_MAX_LEAVES = 5**10
# --- end issue 13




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
    max_leaves : float
        Work budget of one plan: the worst-case number of yaw-rate sequences
        (``|A|^H`` times the belief tracks, twice with ``hybrid_gain``). Beyond it the
        constructor raises :class:`~magopt.errors.WorkBudgetError` with the estimate
        and the options, before any search (default ``5**10``).

    Notes
    -----
    ``Plan.terms`` holds the weighted ``"goal"`` and ``"obs"`` terms (summing
    to ``cost``; with :attr:`GuidanceProblem.arrival` the goal term includes the
    arrived stages' ``-gw (1 - a)`` and the information term is ``a``-weighted,
    as :meth:`GuidanceProblem.path_cost`); ``Plan.info`` holds ``dt``, ``nodes`` (expanded),
    ``leaves`` (complete sequences evaluated), ``search``, ``belief_mode``,
    ``info_active`` (hybrid), ``high_information``, ``information_level``
    (the standardised metric at the next pose) and ``goal_distance`` (m).
    """

    def __init__(
        self,
        problem: GuidanceProblem,
        actions_deg: Sequence[float] = DEFAULT_ACTIONS_DEG,
        search: str = "auto",
        belief_mode: str = "mean",
        samples: int = 16,
        hybrid_cov_trace: float | None = None,
        hybrid_gain: float | None = None,
        high_info_level: float = -0.5,
        rng: RngLike = None,
        max_leaves: float = DEFAULT_MAX_LEAVES,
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
        self.search = _validate.choice("search", search, SEARCHES)
        self.belief_mode = _validate.choice("belief_mode", belief_mode, BELIEF_MODES)
        self.samples = _validate.integer("samples", samples, minimum=1)
        self.hybrid_cov_trace = _validate.nonneg("hybrid_cov_trace", hybrid_cov_trace, allow_none=True)
        self.hybrid_gain = _validate.nonneg("hybrid_gain", hybrid_gain, allow_none=True)
        self.high_info_level = _validate.finite("high_info_level", high_info_level)
        self._rng = as_generator(rng)
        self.max_leaves = _validate.positive("max_leaves", max_leaves)  # issue 13: refuse before searching
        self._check_budget()
        self._cell_lb: NDArray[np.float64] | None = None
        self._cell_g2: NDArray[np.float64] | None = None
        self._static: tuple[Any, ...] | None = None
        self._zeros = np.zeros(problem.horizon + 1)
        self._no_local = np.full((problem.horizon + 1, 1, 1), -np.inf)
        self._local: NDArray[np.float64] | None = None
        self._w0: GuidanceProblem | None = None
        self._fast: dict[int, tuple[Any, ...]] = {}
        self._routes: dict[tuple[float, float], tuple[Any, ...]] = {}
        self._no_route: tuple[Any, ...] | None = None
        self._belief: Belief | None = None  # the belief being planned from ("belief_trace": its covariance is P_0)

    # ------------------------------------------------------------------ options
    @property
    def effective_search(self) -> str:
        """The search actually used: ``"full"`` or ``"pruned"``."""
        if self.search == "auto":
            heavy = self.belief_mode == "expected" or not self.problem.stage_additive
            limit = _AUTO_FULL_LEAVES_HEAVY if heavy else _AUTO_FULL_LEAVES
            return "full" if self.actions.size ** self.problem.horizon <= limit else "pruned"
        return self.search

    # --- issue 13: work budget
    @property
    def work_estimate(self) -> float:
        """Worst-case sequences one plan evaluates: ``|A|^H`` times the tracks (``1 + samples`` for ``"expected"``)."""
        tracks = 1 if self.belief_mode == "mean" else 1 + self.samples
        return float(self.actions.size) ** self.problem.horizon * tracks * (2 if self.hybrid_gain is not None else 1)

    def _check_budget(self) -> None:
        work = self.work_estimate
        if work <= self.max_leaves:
            return
        n_a, H = self.actions.size, self.problem.horizon
        per_sequence = work / float(n_a) ** H  # belief tracks (x2 with the hybrid gain test)
        h_max = H if n_a == 1 else max(1, math.floor(math.log(self.max_leaves / per_sequence) / math.log(n_a)))
        raise WorkBudgetError(
            f"DPPlanner: horizon {H} with {n_a} yaw rates is {n_a}^{H} = {float(n_a) ** H:.3g} sequences"
            f"{'' if work == float(n_a) ** H else f' ({work:.3g} with tracks)'} per plan in the worst case, over "
            f"the work budget max_leaves={self.max_leaves:.3g} (search={self.search!r}: the pruned search is exact "
            "and cannot promise fewer); options: a horizon <= "
            f"{h_max}, the NLP planner (planner 'nlp', grows gently with the horizon), fewer yaw rates, or a larger "
            "max_leaves"
        )
    # --- end issue 13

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
            self._cell_g2 = cell_gradient_bounds(prob)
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
        tab = prob.map.table
        reach = np.arange(1, H + 1) * prob.vehicle.step_length
        lo = starts[:, :2].min(axis=0)
        hi = starts[:, :2].max(axis=0)
        # the boxes of every stage at once (the cells of _box, vectorised over the reach)
        ncx, ncy = tab.bx.size - 2, tab.by.size - 2
        i0 = np.searchsorted(tab.bx, lo[0] - reach, side="right").tolist()
        i1 = np.searchsorted(tab.bx, hi[0] + reach, side="right").tolist()
        j0 = np.searchsorted(tab.by, lo[1] - reach, side="right").tolist()
        j1 = np.searchsorted(tab.by, hi[1] + reach, side="right").tolist()
        lb = self._cell_lb
        mmin = np.array([
            lb[
                min(max(i0[j] - 1, 0), ncx) : min(max(i1[j] - 1, 0), ncx) + 1,
                min(max(j0[j] - 1, 0), ncy) : min(max(j1[j] - 1, 0), ncy) + 1,
            ].min()
            for j in range(H)
        ])
        z = (mmin - nz.info_center) / nz.info_scale
        per = np.tanh(z) if prob.squashed else z  # per[j - 1]: bound of stage j's normalised term
        rem = np.zeros(H + 1)
        rem[:H] = np.cumsum(per[::-1])[::-1]
        return rem

    def _route_args(self, prob: GuidanceProblem, goal: NDArray[np.float64]) -> tuple[Any, ...]:
        """Return the kernels' route-term arguments ``(etab, eb, elow, ew)`` for a goal (``ew = 0``: none)."""
        if not route.uses_route(prob):
            if self._no_route is None:  # (built once: this runs every plan)
                self._no_route = (tuple(prob.map.table.arrays), np.zeros(4), self._no_local, 0.0)
            return self._no_route
        key = (float(goal[0]), float(goal[1]))
        hit = self._routes.get(key)
        if hit is None:
            f = route.field(prob, goal)
            H, ell = int(prob.horizon), float(prob.vehicle.step_length)
            # rows 0 .. H bound E, rows H + 1 .. 2H + 1 the rest of the way's cost (distance and E together)
            low = np.ascontiguousarray(np.concatenate([
                f.lower(H, ell), f.lower(H, ell, float(prob.stage_weights()[0][-1]), float(prob.w_obs))]))
            hit = (tuple(f.spline.table.arrays), f.bounds, low, float(prob.w_obs))
            if len(self._routes) >= route.CACHE_GOALS:
                self._routes.pop(next(iter(self._routes)))
            self._routes[key] = hit
        return hit

    def _solve_kernel(
        self, prob: GuidanceProblem, starts: NDArray[np.float64], w: NDArray[np.float64], goal: NDArray[np.float64],
        pruned: bool,
    ) -> tuple[NDArray[np.int64], float, float, float, int, int]:
        if self._static is None:
            m = prob.map
            (fx0, fx1), (fy0, fy1) = prob.inner_bounds
            (gx0, gx1), (gy0, gy1) = m.bounds
            self._static = (
                tuple(m.table.arrays),
                np.array([fx0, fx1, fy0, fy1]),
                np.array([gx0, gx1, gy0, gy1]),
                tuple(m.cell_lookup.arrays),
            )
        nz = prob.normalization
        btrace = prob.metric == "belief_trace"
        fisher = prob.metric == "fisher"
        mid = -1 if not prob.stage_additive else metrics.metric_id(prob.metric)
        use_local = pruned and prob.w_obs > 0 and prob.stage_additive
        rem = self._rem_info(starts) if use_local else self._zeros
        local = self._local_lb() if use_local else self._no_local
        g2max = self._g2max(starts) if (pruned and prob.w_obs > 0 and not prob.stage_additive) else 0.0
        if btrace:
            c = numpy_cost.planning_cov(prob, self._belief)
            bt0, bq = np.array([c[0, 0], c[0, 1], c[1, 1]]), numpy_cost.process_variance(prob)
        else:
            bt0, bq = _NO_P0, 0.0
        delta2, smooth = metrics.metric_constants(float(nz.eps))
        gw, iw = prob.stage_weights()
        gsuf = np.ascontiguousarray(np.concatenate([np.cumsum(gw[::-1])[::-1], [0.0]]))
        hfac = float(np.sum(iw)) / max(float(prob.w_obs), 1e-300) if prob.normalize else 1.0
        res = _search(  # type: ignore[call-arg]
            *self._static,
            np.ascontiguousarray(starts, dtype=float), np.ascontiguousarray(w, dtype=float),
            self.actions, float(prob.vehicle.speed), float(prob.vehicle.dt), int(prob.horizon),
            np.ascontiguousarray(goal, dtype=float), bool(prob.normalize), float(nz.step_length),
            float(distance_smoothing(nz.step_length)),
            mid, float(nz.eps), delta2, smooth,
            int(prob.lie_order), float(nz.pose_median if btrace else nz.info_center),
            float(nz.pose_iqr if btrace else nz.info_scale), gw, iw, float(prob.w_obs), gsuf,
            bool(np.all(gw[1:] == gw[-1])),
            bool(pruned), rem, bool(prob.squashed), local,
            bool(fisher), 1.0 / float(prob.sigma) ** 2, 1.0 / float(nz.prior_std) ** 2,
            hfac, float(g2max), bool(prob.arrival), float(prob.goal_radius),  # type: ignore[arg-type]
            *numpy_cost.viability_constants(prob),
            *self._route_args(prob, goal),
            bool(btrace), bt0, bq,
        )
        idx, best, bg, bo, nodes, leaves = res
        return np.asarray(idx), float(best), float(bg), float(bo), int(nodes), int(leaves)

    def _fast_args(self, prob: GuidanceProblem) -> tuple[Any, ...] | None:
        """Constant arguments and work arrays of the specialised one-track search (:mod:`.fast`), or None.

        Built once per planner and problem (:attr:`problem` and its pure-goal twin) for the
        default options: ``normalize``, an unmasked map and either ``w_obs = 0`` or a Grammian
        metric with ``squash`` and ``lie_order=2``.
        """
        key = 0 if prob is self.problem else (1 if prob is self._w0 else -1)
        if key < 0:
            return None
        if key not in self._fast:
            goal_only = float(prob.w_obs) == 0.0
            ok = prob.normalize and not prob.map.cell_lookup.masked and (
                goal_only or (prob.stage_additive and prob.squashed and int(prob.lie_order) == 2)
            )
            if not ok:
                self._fast[key] = ()
                return None
            pruned = self.effective_search == "pruned"
            mid = fast.GOAL_ONLY if goal_only else metrics.metric_id(prob.metric)
            m = prob.map
            (fx0, fx1), (fy0, fy1) = prob.inner_bounds
            (gx0, gx1), (gy0, gy1) = m.bounds
            nz = prob.normalization
            veh = prob.vehicle
            dt = float(veh.dt)
            H = int(prob.horizon)
            n_a = self.actions.size
            delta2, smooth = metrics.metric_constants(float(nz.eps))
            gw, iw = prob.stage_weights()
            gsuf = np.ascontiguousarray(np.concatenate([np.cumsum(gw[::-1])[::-1], [0.0]]))
            pre = (
                tuple(m.table.arrays),
                np.array([fx0, fx1, fy0, fy1]),
                np.array([gx0, gx1, gy0, gy1]),
            )
            mid_args = (
                np.cos(self.actions * dt), np.sin(self.actions * dt), self.actions,
                float(veh.speed), dt, float(nz.step_length), float(distance_smoothing(nz.step_length)),
                float(nz.eps), delta2, smooth, float(nz.info_center), float(nz.info_scale),
                np.ascontiguousarray(gw, dtype=float), np.ascontiguousarray(iw, dtype=float), gsuf,
                bool(np.all(gw[1:] == gw[-1])), float(prob.w_obs),
                bool(prob.arrival), float(prob.goal_radius),  # type: ignore[arg-type]
                *numpy_cost.viability_constants(prob),
            )
            if not route.uses_route(prob):
                mid_args = (*mid_args, *self._route_args(prob, prob.goal_xy))
            out_idx = np.zeros(H, dtype=np.int64)
            out_states = np.zeros((H + 1, 3))
            tail: tuple[Any, ...]
            fn: Any
            if not pruned and n_a ** (H - 1) <= levels.LEVEL_NODES:
                fn = levels.LEVELS[mid]
                lvl = np.zeros((2, fast.NODE_COLUMNS, n_a ** (H - 1)))
                tail = (lvl, np.zeros(n_a), out_idx, out_states)
            else:
                work = (
                    np.zeros((H + 1, fast.NODE_COLUMNS)),
                    np.zeros((H, n_a, 5)),
                    np.zeros((H, n_a), dtype=np.int64),
                    np.zeros(H, dtype=np.int64),
                    np.zeros(H, dtype=np.int64),
                    out_idx,
                    out_states,
                )
                local = self._local_lb() if pruned and not goal_only else self._no_local
                fn = (fast.PRUNED if pruned else fast.FULL)[mid]
                tail = (local, work)
            self._fast[key] = (fn, pre, mid_args, tail, out_idx, out_states)
        return self._fast[key] or None

    def _solve(
        self, prob: GuidanceProblem, starts: NDArray[np.float64], w: NDArray[np.float64], goal: NDArray[np.float64]
    ) -> tuple[NDArray[np.int64], float, float, float, int, int, NDArray[np.float64] | None, float]:
        """Best sequence (indices), cost, terms, nodes, leaves, predicted states (or None) and first metric (or nan)."""
        fa = self._fast_args(prob) if starts.shape[0] == 1 else None
        if fa is not None:
            fn, pre, mid_args, tail, out_idx, out_states = fa
            ew0 = not route.uses_route(prob)  # no route term: its placeholder arguments are in mid_args already
            pose = np.ascontiguousarray(starts[0])
            par = mid_args if ew0 else (*mid_args, *self._route_args(prob, goal))
            best, bg, bo, nodes, leaves, m1 = fn(*pre, pose, goal, par, *tail)
            if math.isfinite(best):
                return out_idx.copy(), float(best), float(bg), float(bo), int(nodes), int(leaves), out_states.copy(), m1
            return out_idx.copy(), math.inf, math.inf, math.inf, int(nodes), int(leaves), None, math.nan
        search = self.effective_search
        res = self._solve_kernel(prob, starts, w, goal, pruned=(search == "pruned"))
        return (*res, None, math.nan)

    def _goal_problem(self) -> GuidanceProblem:
        if self._w0 is None:
            # the same map statistics (they do not depend on the weights)
            self._w0 = self.problem.with_weights(w_obs=0.0)
        return self._w0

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
            if pose.shape != (3,) or not (math.isfinite(pose[0]) and math.isfinite(pose[1]) and math.isfinite(pose[2])):
                raise InvalidInputError(f"belief must be a Belief or a finite pose [x, y, theta], got {belief!r}")
            bel = as_belief(pose) if self.belief_mode == "expected" else None
        self._belief = bel if prob.metric == "belief_trace" else None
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
        idx, best, bg, bo, nodes, leaves, states, m1 = self._solve(solve_prob, starts, w, g)
        if info_active and self.hybrid_gain is not None and math.isfinite(best):
            gp = self._goal_problem()
            gidx, gbest, _, _, gn, gl, _, _ = self._solve(gp, starts, w, g)
            nodes += gn
            leaves += gl
            if math.isfinite(gbest):
                # information term (normalised sum) of the goal plan under the full problem
                om_goal = self.actions[gidx]
                gg, go = self._weighted_terms(prob, starts, w, om_goal, g)
                gain = (go - bo) / max(prob.w_obs, 1e-300)
                if gain < self.hybrid_gain:
                    info_active = False
                    idx, best, bg, bo = gidx, gg + go, gg, go
                    states, m1 = None, math.nan
        veh = prob.vehicle
        if math.isfinite(best):
            omega = self.actions[idx]
            status = PlanStatus.OPTIMAL
            cost, terms = best, {"goal": bg, "obs": bo}
        else:
            omega = steering.turn_back(prob, mean, self.actions, prob.horizon)
            status = PlanStatus.INFEASIBLE
            cost, terms = math.inf, {}
            states = None
        if states is None:
            states = veh.rollout(mean, omega)
        d0 = math.hypot(float(mean[0] - g[0]), float(mean[1] - g[1]))
        if d0 <= float(prob.goal_radius):  # type: ignore[arg-type]
            status = PlanStatus.GOAL_REACHED
        if math.isnan(m1):
            level = float(prob.information_level(states[1:2])[0])
        else:
            nz = prob.normalization
            level = (float(m1) - float(nz.pose_median)) / float(nz.pose_iqr)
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

    def _weighted_terms(
        self, prob: GuidanceProblem, starts: NDArray[np.float64], w: NDArray[np.float64], om: NDArray[np.float64],
        goal: NDArray[np.float64],
    ) -> tuple[float, float]:
        """Weighted goal and information terms of one sequence under ``prob``, averaged over the tracks."""
        tg = to = 0.0
        for t in range(starts.shape[0]):
            if w[t] <= 0:
                continue
            _, terms = prob.path_cost(
                prob.vehicle.rollout(starts[t], om)[None], goal, check_feasible=False, cov=self._belief
            )
            tg += w[t] * float(terms["goal"][0])
            to += w[t] * float(terms["obs"][0])
        return tg, to

    def __repr__(self) -> str:
        return (
            f"DPPlanner(actions_deg={list(self.actions_deg)}, search={self.search!r}, "
            f"belief_mode={self.belief_mode!r}, horizon={self.problem.horizon})"
        )

