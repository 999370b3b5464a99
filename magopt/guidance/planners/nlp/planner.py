"""The NLP planner: IPOPT on the problem's horizon cost, with warm starts, screened guesses and fallbacks.

See :mod:`magopt.guidance.planners.nlp` for the transcription, the initial
guesses, the fallbacks and the kinks at cell edges.

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=3)
>>> NLPPlanner(prob).plan(np.array([-2.0, 0.5, 0.0])).status.success
True
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate as v
from magopt.errors import InvalidInputError
from magopt.estimation.belief import Belief
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.planners.nlp._candidates import Candidate, cheapest, costed, planning_state
from magopt.guidance.planners.nlp._goals import other_goal, planner_for_goal
from magopt.guidance.planners.nlp._transcription import Context, Solve, Transcription
from magopt.guidance.planners.nlp._viability import continued
from magopt.guidance.planners.nlp.options import (
    BACKENDS,
    DEFAULT_TURNS,
    DEFAULT_WINDOW_CELLS,
    INITS,
    SUCCESS_STATUSES,
    IpoptOptions,
)
from magopt.guidance.planners.steering import pursuit
from magopt.guidance.problem import GuidanceProblem

if TYPE_CHECKING:
    from magopt.guidance.planners.dp import DPPlanner

__all__ = ["NLPPlanner"]


class NLPPlanner(Planner):
    """Continuous yaw rates by multiple shooting and IPOPT, on the problem's horizon cost.

    Parameters
    ----------
    problem : GuidanceProblem
        The problem (same cost as :class:`~magopt.guidance.planners.dp.DPPlanner`).
    init : str
        Initial guess, one of :data:`INITS`: ``"shift"`` (previous solution
        shifted, primal and dual warm start, guarded by cheap screened
        guesses; the default), ``"dp"`` (DP-seeded) or ``"multistart"``
        (see the module notes).
    max_rate_deg : float or None
        Largest yaw rate ``|omega|``, degrees per second (> 0). ``None``: 45
        degrees per step, i.e. ``45 / dt`` deg/s (the paper's largest DP
        action at its ``dt = 1 s``). :func:`~magopt.guidance.planners.build_planner`
        passes the largest ``|action|`` of ``--actions``.
    max_rate_change_deg : float or None
        Largest change of the yaw rate between consecutive steps, deg/s per
        step (> 0), also against the first control of the previous plan
        (assumed applied); ``None`` for no bound.
    backend : str
        Map representation, one of :data:`BACKENDS` (see the module notes):
        ``"sx"`` (exact local polynomials, expanded, fast; the default) or
        ``"mx"`` (the MX B-spline).
    ipopt : IpoptOptions or None
        Solver settings; ``None`` for the defaults (exact Hessian, silent).
    dp_actions_deg : sequence of float or None
        Yaw rates (deg/s) of the DP seed and of the DP fallback, within
        ``max_rate_deg``; ``None``: the paper's set ``[-45, -22, 0, 22, 45]``
        scaled to ``max_rate_deg``.
    dp_horizon : int or None
        Horizon of the DP seed and fallback (>= 1); steps beyond it are padded
        with goal pursuit. ``None``: the problem's horizon, at most 8 (the
        branch and bound of the DP is practical to 8 steps; its cost grows as
        ``|A|^H``). With ``dp_horizon >= horizon`` the ``"dp"`` plan
        is never worse than the DP plan.
    multistart_actions_deg : sequence of float or None
        Constant yaw rates (deg/s) of the ``"multistart"`` guesses; ``None``:
        as ``dp_actions_deg``.
    max_failures : int
        Drop the warm start after this many failed solves in a row (>= 1).
    kink_rounds : int
        When IPOPT hits its iteration limit (it cycles where the optimum sits
        on a cell edge of the map's spline, across which the cost has a kink),
        pin the position coordinate nearest to an edge onto it and solve again,
        up to this many times (>= 0; 0 disables). A solve that needed pins has
        status ``ACCEPTABLE``.
    kink_reach : float
        Only coordinates within this fraction of a cell width of an edge are
        pinned (in (0, 0.5)).
    high_info_level : float
        ``Plan.high_information`` is ``True`` when the standardised metric
        at the next pose is at most this (as in ``DPPlanner``; read by the
        simulator's adaptive magnetometer rate).
    window_cells : int, None or "auto"
        Backend ``"sx"``: each stage's map window is this many cells per
        axis, centred on the stage's position in the solve's start, and its
        box bounds that position (trust-region windows; >= 1). ``None``: the
        window covers everything the stage can reach (no window bounds; a
        larger, slower NLP). ``"auto"`` (default):
        :data:`~magopt.guidance.planners.nlp.options.DEFAULT_WINDOW_CELLS`
        for ``"shift"`` and ``"dp"``, ``None`` for ``"multistart"`` (its
        constant-turn starts lie far from the optimum). See the module notes.
    window_rounds : int
        When a solution sits on a window's bound (not a map bound), recentre
        that stage's window on it and re-solve warm, up to this many times
        per solve (>= 0). A plan whose solution still leans on a window
        bound has status ``ACCEPTABLE`` and ``info["window_active"]``.
    kink_iter : int
        A warm solve still going after this many iterations (they take 6-8)
        is taken to cycle at a kink and is pinned then, instead of at
        IPOPT's ``max_iter`` (>= 1; when no coordinate is near a cell edge the
        solve goes on to ``max_iter``).

    Notes
    -----
    ``Plan.cost`` and ``Plan.terms`` are the numpy horizon cost of the
    returned yaw rates (the cost the DP planner reports), ``Plan.states`` their
    noise-free rollout. ``Plan.info`` holds ``dt``, ``init``, ``backend``,
    ``hessian``, ``source`` (``"nlp"``; ``"dp_seed"`` or ``"guess"`` when the
    start was better than IPOPT's solution or served as fallback; ``"shift"``
    or ``"dp"`` for the other fallbacks), ``pinned`` (coordinates pinned on
    cell edges), ``window_rounds`` (re-solves after recentring windows,
    summed over the call's solves), ``window_active`` (the solution still
    leans on a window bound),
    ``ipopt_status`` (of the best or last solve), ``iterations`` (summed over
    the solves of the call), ``solves``, ``solver_time`` (s), ``warm``,
    ``failures`` (failed calls in a row), ``nlp_cost`` (the NLP's cost of its
    own solution, or NaN), ``seed_cost`` (the numpy cost of the DP seed or the
    best screened guess, NaN for ``"multistart"``; the plan's cost is never
    above it), ``goal_distance`` (m), ``information_level`` and
    ``high_information``.
    """

    def __init__(
        self,
        problem: GuidanceProblem,
        init: str = "shift",
        max_rate_deg: float | None = None,
        max_rate_change_deg: float | None = None,
        backend: str = "sx",
        ipopt: IpoptOptions | None = None,
        dp_actions_deg: Sequence[float] | None = None,
        dp_horizon: int | None = None,
        multistart_actions_deg: Sequence[float] | None = None,
        max_failures: int = 2,
        kink_rounds: int = 4,
        kink_reach: float = 0.1,
        high_info_level: float = -0.5,
        window_cells: int | str | None = "auto",
        window_rounds: int = 8,
        kink_iter: int = 15,
    ) -> None:
        if not isinstance(problem, GuidanceProblem):
            raise InvalidInputError(f"problem must be a GuidanceProblem, got {type(problem).__name__}")
        self.problem = problem
        self.init = v.choice("init", init, INITS)
        self.backend = v.choice("backend", backend, BACKENDS)
        dt = problem.vehicle.dt
        rate = v.positive("max_rate_deg", max_rate_deg, allow_none=True)
        self.max_rate_deg = 45.0 / dt if rate is None else rate
        self.max_rate_change_deg = v.positive("max_rate_change_deg", max_rate_change_deg, allow_none=True)
        if ipopt is None:
            ipopt = IpoptOptions()
        if not isinstance(ipopt, IpoptOptions):
            raise InvalidInputError(f"ipopt must be an IpoptOptions, got {type(ipopt).__name__}")
        self.ipopt = ipopt
        self.dp_actions_deg = self._actions("dp_actions_deg", dp_actions_deg)
        self.multistart_actions_deg = (
            self.dp_actions_deg
            if multistart_actions_deg is None
            else self._actions("multistart_actions_deg", multistart_actions_deg)
        )
        if dp_horizon is None:
            self.dp_horizon = min(int(problem.horizon), 8)
        else:
            self.dp_horizon = min(v.integer("dp_horizon", dp_horizon, 1), int(problem.horizon))
        self.max_failures = v.integer("max_failures", max_failures, 1)
        self.kink_rounds = v.integer("kink_rounds", kink_rounds, 0)
        r = v.positive("kink_reach", kink_reach)
        if r >= 0.5:
            raise InvalidInputError(f"kink_reach must be in (0, 0.5) cell widths, got {kink_reach!r}")
        self.kink_reach = r
        self.high_info_level = v.finite("high_info_level", high_info_level)
        if isinstance(window_cells, str) and window_cells == "auto":
            # multistart's constant-turn starts lie far from the optimum: there the windows' path (rounds
            # of recentring) ends in worse local optima than IPOPT's long steps over the whole reach
            self.window_cells: int | None = None if self.init == "multistart" else DEFAULT_WINDOW_CELLS
        elif window_cells is None:
            self.window_cells = None
        else:
            self.window_cells = v.integer("window_cells", window_cells, 1)
        self.window_rounds = v.integer("window_rounds", window_rounds, 0)
        self.kink_iter = v.integer("kink_iter", kink_iter, 1)
        rad = math.radians(self.max_rate_deg)
        drad = None if self.max_rate_change_deg is None else math.radians(self.max_rate_change_deg)
        self._tr = Transcription(
            problem, self.backend, rad * dt, None if drad is None else drad * dt, self.ipopt, self.window_cells
        )
        self._dp: DPPlanner | None = None
        self._pad_problem: GuidanceProblem | None = None
        self._warm: Solve | None = None
        self._last: NDArray[np.float64] | None = None
        self._failures = 0
        self._belief: Belief | None = None  # "belief_trace": the belief being planned from, and its P_0
        self._cov: NDArray[np.float64] | None = None

    def _actions(self, name: str, actions: Sequence[float] | None) -> tuple[float, ...]:
        if actions is None:
            return tuple(self.max_rate_deg * t for t in DEFAULT_TURNS)
        try:
            acts = [float(a) for a in actions]
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"{name} must be a sequence of yaw rates in deg/s, got {actions!r}") from exc
        if not acts or not all(math.isfinite(a) for a in acts) or len(set(acts)) != len(acts):
            raise InvalidInputError(f"{name} must hold distinct finite yaw rates in deg/s, got {actions!r}")
        bad = [a for a in acts if abs(a) > self.max_rate_deg * (1 + 1e-12)]
        if bad:
            raise InvalidInputError(f"{name} {bad} exceed max_rate_deg = {self.max_rate_deg:g} deg/s")
        return tuple(acts)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the warm start, the previous plan and the failure count."""
        self._warm = None
        self._last = None
        self._failures = 0

    @property
    def hessian(self) -> str:
        """IPOPT's Hessian: ``"exact"`` or ``"limited-memory"``."""
        return self.ipopt.hessian

    @property
    def nlp(self) -> dict[str, Any]:
        """The symbolic NLP ``{"x", "p", "f", "g"}`` (CasADi SX or MX), e.g. for a hand-written ``nlpsol``."""
        return dict(self._tr.nlp)

    def nlp_arguments(
        self, pose: ArrayLike, omega: ArrayLike, goal: ArrayLike | None = None, cov: ArrayLike | None = None
    ) -> dict[str, NDArray[np.float64]]:
        """Numeric solver arguments (``x0``, ``p``, bounds) of the NLP from ``pose`` with guess ``omega``.

        Parameters
        ----------
        pose : array_like, shape (3,)
            Planning state ``[x, y, theta]``, m and rad.
        omega : array_like, shape (H,)
            Yaw rates of the initial guess, rad/s.
        goal : array_like, shape (2,), optional
            Goal, metres; default the problem's.
        cov : array_like, shape (2, 2), optional
            ``"belief_trace"``'s planning covariance, m^2 (default ``prior_std^2 I``).

        Returns
        -------
        dict
            Keyword arguments of the ``casadi.nlpsol`` function built on :attr:`nlp`
            (with trust-region windows, their windows are centred on the guess's
            rollout and their boxes are in ``lbx`` / ``ubx``; one such solve does
            not recentre them).
        """
        x = np.asarray(pose, dtype=float).reshape(3)
        g = self.problem.goal_for(goal)
        phi = np.asarray(omega, dtype=float).reshape(self._tr.H) * self.problem.vehicle.dt
        w0 = self._tr.guess(x, phi)
        ctx = self._tr.context(x, g, None, w0, None if cov is None else np.asarray(cov, dtype=float))
        return {"x0": w0, "p": ctx.p, "lbx": ctx.lbx, "ubx": ctx.ubx, "lbg": ctx.lbg, "ubg": ctx.ubg}

    # ------------------------------------------------------------------ helpers
    def _candidate(
        self, pose: NDArray[np.float64], omega: NDArray[np.float64], goal: NDArray[np.float64], source: str
    ) -> Candidate:
        return costed(self.problem, pose, omega[None], goal, source, self._cov)[0]

    def _pursuit(self, pose: NDArray[np.float64], n: int, goal: NDArray[np.float64]) -> NDArray[np.float64]:
        """Yaw rates of ``n`` steps of saturated goal pursuit (a guess: the box less the margin, masks ignored)."""
        return pursuit(self.problem, pose, n, goal, math.radians(self.max_rate_deg), respect_mask=False)[0]

    def _dp_planner(self) -> DPPlanner:
        if self._dp is None:
            from magopt.guidance.planners.dp import DPPlanner

            prob = self.problem
            if self.dp_horizon < int(prob.horizon):
                prob = prob.with_(horizon=self.dp_horizon)
            self._dp = DPPlanner(prob, actions_deg=self.dp_actions_deg)
        return self._dp

    def _dp_plan(self, pose: NDArray[np.float64], goal: NDArray[np.float64]) -> tuple[NDArray[np.float64], Plan]:
        """DP yaw rates over ``dp_horizon`` padded with goal pursuit to the horizon, and the DP plan."""
        dp = self._dp_planner()
        plan = dp.plan(pose if self._belief is None else self._belief, goal=goal)
        H = int(self.problem.horizon)
        om = plan.omega
        if om.size < H:
            om = np.concatenate([om, self._pursuit(plan.states[-1], H - om.size, goal)])
        return om, plan

    def _admissible(self, omega: NDArray[np.float64]) -> bool:
        """Whether yaw rates satisfy the NLP's bounds (rate, and rate change against the previous plan)."""
        tol = 1e-9
        rmax = math.radians(self.max_rate_deg)
        if np.any(np.abs(omega) > rmax * (1 + tol) + tol):
            return False
        if self.max_rate_change_deg is None:
            return True
        seq = omega if self._last is None else np.concatenate([self._last[:1], omega])
        dmax = math.radians(self.max_rate_change_deg)
        return bool(np.all(np.abs(np.diff(seq)) <= dmax * (1 + tol) + tol))

    def _shifted_last(self, pose: NDArray[np.float64], goal: NDArray[np.float64]) -> Candidate | None:
        if self._last is None:
            return None
        om = continued(self.problem, pose, self._last[1:], self._last[-1], goal, math.radians(self.max_rate_deg))
        return self._candidate(pose, om, goal, "shift")

    def _solve_pinned(
        self, ctx: Context, pose: NDArray[np.float64], w0: NDArray[np.float64],
        lam_x0: NDArray[np.float64] | None, lam_g0: NDArray[np.float64] | None,
    ) -> tuple[Solve, Context, int, int, float]:
        """One IPOPT solve; if it cycles at a kink, pin coordinates onto cell edges and solve again.

        A warm solve that is still going after ``kink_iter`` iterations (they
        take 6-8) is taken to cycle: a coordinate is pinned then, or, when no
        coordinate is near a cell edge, the solve continues warm from where
        it stopped with the rest of the iteration limit.
        """
        tr = self._tr
        limit = int(self.ipopt.max_iter)
        early = lam_x0 is not None and self.kink_rounds > 0 and self.kink_iter < limit
        s = tr.solve(ctx, w0, lam_x0, lam_g0, max_iter=self.kink_iter if early else None)
        iters, wall = s.iterations, s.wall
        c = ctx
        pinned = 0
        if early and s.status == "Maximum_Iterations_Exceeded" and bool(np.all(np.isfinite(s.w))):
            if tr.pin_kink(c, pose, s.w, self.kink_reach) is None:
                rest = tr.solve(c, s.w, s.lam_x, s.lam_g, max_iter=limit - self.kink_iter)
                iters += rest.iterations
                wall += rest.wall
                s = rest
        while (
            s.status == "Maximum_Iterations_Exceeded" and pinned < self.kink_rounds and bool(np.all(np.isfinite(s.w)))
        ):
            nxt = tr.pin_kink(c, pose, s.w, self.kink_reach)
            if nxt is None:
                break
            c = nxt
            pinned += 1
            s = tr.solve(c, np.clip(s.w, c.lbx, c.ubx))
            iters += s.iterations
            wall += s.wall
        return s, c, pinned, iters, wall

    def _solve(
        self, ctx: Context, pose: NDArray[np.float64], w0: NDArray[np.float64],
        lam_x0: NDArray[np.float64] | None, lam_g0: NDArray[np.float64] | None,
    ) -> tuple[Solve, int, int, float, int, bool]:
        """Solve, pinning kinks, and recentre trust-region windows whose bounds are active (warm re-solves).

        Returns the solve, the pinned coordinates, the iterations and IPOPT
        wall time summed over the solves, the window rounds (re-solves after a
        recentring) and whether a window bound is still active at the end.
        """
        tr = self._tr
        s, c, pinned, iters, wall = self._solve_pinned(ctx, pose, w0, lam_x0, lam_g0)
        rounds = 0
        active = tr.window_active(c, s.w) if s.success else np.zeros((tr.H, 2), dtype=bool)
        while s.success and bool(np.any(active)) and rounds < self.window_rounds:
            # the solution leans on a window's edge, not on the map's bound: the window moves there, and
            # IPOPT continues warm from the solution (feasible for the new bounds) with the stale bounds'
            # multipliers dropped
            c_new, changed = tr.recentre(c, pose, s.w, active)
            lam_x = s.lam_x.copy()
            lam_x[changed] = 0.0
            s_new, c_new, p_new, n_it, n_wall = self._solve_pinned(c_new, pose, s.w, lam_x, s.lam_g)
            rounds += 1
            iters += n_it
            wall += n_wall
            if not s_new.success:
                break  # keep the last solve that succeeded (a feasible point of the unwindowed problem)
            s, c, pinned = s_new, c_new, pinned + p_new
            active = tr.window_active(c, s.w)
        still = bool(s.success and np.any(active))
        if s.success:
            # neither pins nor window bounds are bounds of the next problem: forget their multipliers
            stale = (c.lbx == c.ubx) & (ctx.lbx != ctx.ubx)
            if still:
                H = tr.H
                stale[H::3][active[:, 0]] = True
                stale[H + 1 :: 3][active[:, 1]] = True
            if np.any(stale):
                s = dataclasses.replace(s, lam_x=np.where(stale, 0.0, s.lam_x))
        return s, pinned, iters, wall, rounds, still

    def _starts(
        self, pose: NDArray[np.float64], goal: NDArray[np.float64]
    ) -> tuple[list[tuple[NDArray[np.float64], Any, Any]], Candidate | None, Plan | None, NDArray[np.float64] | None]:
        """Return the starts ``(turns, lam_x0, lam_g0)``, the seed, the DP plan and the guesses of a warm start.

        The seed is what the plan falls back to when IPOPT does worse (the DP
        plan, or the best cheap guess). A warm start is guarded by the cheap
        guesses (yaw rates, one per row; ``None`` otherwise), scored with the
        warm solve's solution in one cost call (:meth:`_guarded`): the best is
        the seed and the backup, solved from (cold) when the warm start ends worse.
        """
        tr = self._tr
        dt = self.problem.vehicle.dt
        if self.init == "dp":
            om, dp_plan = self._dp_plan(pose, goal)
            seed = self._candidate(pose, om, goal, "dp_seed")
            return [(np.clip(om * dt, -tr.phi_max, tr.phi_max), None, None)], seed, dp_plan, None
        if self.init == "multistart":
            guesses = [(np.full(tr.H, math.radians(a) * dt), None, None) for a in self.multistart_actions_deg]
            return guesses, None, None, None
        # shift: the cheap guesses (goal pursuit, constant turns), screened by their exact cost
        om = np.stack([self._pursuit(pose, tr.H, goal)]
                      + [np.full(tr.H, math.radians(a)) for a in self.multistart_actions_deg])
        if self._warm is None:
            guess = cheapest(costed(self.problem, pose, om, goal, "guess", self._cov))
            return [(guess.omega * dt, None, None)], guess, None, None
        phi, lam_x, lam_g = tr.shift(self._warm)
        phi = continued(self.problem, pose, phi[:-1] / dt, float(phi[-1]) / dt, goal, tr.phi_max / dt) * dt
        return [(phi, lam_x, lam_g)], None, None, om

    def _guarded(
        self, pose: NDArray[np.float64], goal: NDArray[np.float64], s: Solve, guesses: NDArray[np.float64]
    ) -> tuple[Candidate | None, Candidate]:
        """Score a warm solve's solution (if it succeeded) and the guesses guarding it in one cost call."""
        om = guesses if not s.success else np.concatenate([s.phi[None] / self.problem.vehicle.dt, guesses])
        sources = ["nlp"] * int(s.success) + ["guess"] * guesses.shape[0]
        cands = costed(self.problem, pose, om, goal, sources, self._cov)
        return (cands[0] if s.success else None), cheapest(cands[int(s.success):])

    def _fallback(
        self, pose: NDArray[np.float64], goal: NDArray[np.float64], seed: Candidate | None, have_dp: bool
    ) -> tuple[Candidate, PlanStatus]:
        """Pick the cheapest of the DP seed, the shifted previous plan and (if needed) a DP plan."""
        pool = [c for c in (seed, self._shifted_last(pose, goal)) if c is not None]
        dp_cand: Candidate | None = seed if have_dp else None
        if not have_dp and not any(c.feasible for c in pool):
            om, _ = self._dp_plan(pose, goal)
            dp_cand = self._candidate(pose, om, goal, "dp")
            pool.append(dp_cand)
        feasible = [c for c in pool if c.feasible]
        if feasible:
            # within the rate bounds if possible (a fallback is for safety first)
            ok = [c for c in feasible if self._admissible(c.omega)] or feasible
            return min(ok, key=lambda c: c.cost), PlanStatus.FALLBACK
        # nothing keeps the margin: the DP plan turns back inside
        return (dp_cand if dp_cand is not None else pool[-1]), PlanStatus.INFEASIBLE

    # --------------------------------------------------------------------- plan
    def plan(self, belief: Belief | ArrayLike, goal: ArrayLike | None = None) -> Plan:
        """Plan ``problem.horizon`` continuous yaw rates from the belief mean.

        Parameters
        ----------
        belief : Belief or array_like, shape (3,)
            Current belief or pose ``[x, y, theta]`` (m, m, rad).
        goal : array_like, shape (2,), optional
            Goal override, metres: a parameter of the NLP, or with ``goal_term="route"``
            (whose field is part of the NLP) an NLP of its own, built on first use (``_goals``).

        Returns
        -------
        Plan
            ``omega`` (H,) rad/s, ``states`` (H + 1, 3); status ``OPTIMAL`` or
            ``ACCEPTABLE`` (IPOPT solved), ``FALLBACK`` (IPOPT failed; the
            controls come from a fallback), ``INFEASIBLE`` (no candidate keeps
            the margin; turning back inside) or ``GOAL_REACHED``. Never raises
            for a solver failure.
        """
        t0 = time.perf_counter()
        prob = self.problem
        veh = prob.vehicle
        g = prob.goal_for(goal)
        if other_goal(self, g):  # the route's field is part of the NLP: another goal plans with an NLP of its own
            return planner_for_goal(self, g).plan(belief)
        pose, self._belief, self._cov = planning_state(prob, belief)
        tr = self._tr
        phi_prev = None if self._last is None else float(self._last[0] * veh.dt)
        # per start when windowed (windows around it) or with terminal viability (the side it favours)
        ctx = None if (tr.windowed or prob.turn_rate is not None) else tr.context(pose, g, phi_prev, None, self._cov)

        starts, seed, dp_plan, guesses = self._starts(pose, g)
        backup: Candidate | None = None  # with a warm start: the best guess, known after the first solve
        warm = starts[0][1] is not None
        best: Candidate | None = None
        best_solve: Solve | None = None
        last: Solve | None = None
        iters = 0
        solver_time = 0.0
        best_pinned = 0
        best_active = False
        n_solves = 0
        n_rounds = 0
        pending = list(starts)
        while pending:
            phi0, lam_x0, lam_g0 = pending.pop(0)
            w0 = tr.guess(pose, phi0)
            c0 = ctx if ctx is not None else tr.context(pose, g, phi_prev, w0, self._cov)  # windows around this start
            s, pinned, n_it, wall, rounds, still = self._solve(c0, pose, w0, lam_x0, lam_g0)
            n_solves += 1
            n_rounds += rounds
            last = s
            iters += n_it
            solver_time += wall
            cand = None
            if guesses is not None:  # the warm solve: its solution and the guesses guarding it, scored together
                cand, seed = self._guarded(pose, g, s, guesses)
                backup, guesses = seed, None
            elif s.success:
                cand = self._candidate(pose, s.phi / veh.dt, g, "nlp")
            if cand is not None and cand.feasible and (best is None or cand.cost < best.cost):
                best, best_solve, best_pinned, best_active = cand, s, pinned, still
            if not pending and backup is not None and (
                best is None or best.cost > backup.cost + 1e-9 * (1.0 + abs(backup.cost))
            ):
                # the warm start ended worse than a cheap guess: solve cold from that guess too (not on a
                # round-off tie: a warm solve that ends on the guess, e.g. a straight run through a
                # symmetric field, ends there again from it)
                pending.append((backup.omega * veh.dt, None, None))
                backup = None
        report = best_solve if best_solve is not None else last
        ipopt_status = "not solved" if report is None else report.status
        nlp_cost = report.objective if (report is not None and report.success) else math.nan

        if best is not None and best_solve is not None:
            self._failures = 0
            self._warm = best_solve
            optimal = best_solve.status == SUCCESS_STATUSES[0] and best_pinned == 0 and not best_active
            status = PlanStatus.OPTIMAL if optimal else PlanStatus.ACCEPTABLE
            if seed is not None and seed.feasible and seed.cost < best.cost and self._admissible(seed.omega):
                best = seed  # IPOPT found a worse local optimum than its own start: keep the start
            chosen = best
        else:
            self._failures += 1
            if self._failures >= self.max_failures:
                self._warm = None
            chosen, status = self._fallback(pose, g, seed, dp_plan is not None)

        self._last = chosen.omega.copy()
        d0 = float(np.hypot(*(pose[:2] - g)))
        if d0 <= float(prob.goal_radius):  # type: ignore[arg-type]
            status = PlanStatus.GOAL_REACHED
        level = float(prob.information_level(chosen.states[1:2])[0])
        cost = chosen.cost
        return Plan(
            omega=chosen.omega,
            states=chosen.states,
            cost=cost,
            status=status,
            terms=dict(chosen.terms) if math.isfinite(cost) else {},
            solve_time=time.perf_counter() - t0,
            info={
                "init": self.init,
                "backend": self.backend,
                "hessian": self.ipopt.hessian,
                "source": chosen.source,
                "ipopt_status": ipopt_status,
                "iterations": iters,
                "solves": n_solves,
                "solver_time": solver_time,
                "warm": warm,
                "pinned": best_pinned,
                "window_rounds": n_rounds,
                "window_active": best_active,
                "failures": self._failures,
                "nlp_cost": nlp_cost,
                "seed_cost": math.nan if seed is None else seed.cost,
                "goal_distance": d0,
                "information_level": level,
            },
            dt=veh.dt,
            high_information=bool(level <= self.high_info_level),
        )

    def __repr__(self) -> str:
        return (
            f"NLPPlanner(init={self.init!r}, backend={self.backend!r}, hessian={self.ipopt.hessian!r}, "
            f"max_rate_deg={self.max_rate_deg:g}, horizon={self.problem.horizon})"
        )
