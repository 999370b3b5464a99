"""The NLP of a guidance problem: multiple shooting in local coordinates, and its IPOPT solves.

:class:`Transcription` builds the symbolic NLP once (start pose, goal and
local map as parameters; see :mod:`magopt.guidance.planners.nlp` for the
coordinates) and runs IPOPT on it; :class:`Context` holds one call's
numbers, :class:`Solve` one solve's result.

Examples
--------
>>> import magopt as mo
>>> from magopt.guidance.planners.nlp.options import IpoptOptions
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=3)
>>> tr = Transcription(prob, "sx", 0.785, None, IpoptOptions())
>>> tr.H, tr.n_g
(3, 9)
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from magopt._signals import honour_interrupts
from magopt.guidance import numpy_cost
from magopt.guidance.planners.nlp._call import BufferedCall
from magopt.guidance.planners.nlp._compiled import compiled_library
from magopt.guidance.planners.nlp._objective import sx_cost
from magopt.guidance.planners.nlp.local_field import LocalField
from magopt.guidance.planners.nlp.options import SUCCESS_STATUSES, IpoptOptions
from magopt.guidance.problem import GuidanceProblem
from magopt.maps._bicubic import locate_cells

if TYPE_CHECKING:
    import casadi

__all__ = ["Context", "Solve", "Transcription", "sx_cost"]  # sx_cost: re-exported from _objective

#: Entries of the NLP parameter vector before the map windows (origin, heading, goal, previous turn, P_0).
_HEAD = 9



@dataclass(frozen=True)
class Solve:
    """One IPOPT solve."""

    phi: NDArray[np.float64]
    w: NDArray[np.float64]
    lam_x: NDArray[np.float64]
    lam_g: NDArray[np.float64]
    status: str
    iterations: int
    objective: float
    wall: float

    @property
    def success(self) -> bool:
        """Whether IPOPT reported a solve and the point is finite."""
        return self.status in SUCCESS_STATUSES and bool(np.all(np.isfinite(self.w)))


@dataclass(frozen=True)
class Context:
    """Numeric data of one solve: parameters, bounds and (trust-region windows) the stages' window bounds.

    ``win_lo`` and ``win_hi`` (shape (H, 2), NLP coordinates) hold the
    bounds of each stage's position that come from its window (``-inf`` /
    ``inf`` where the map's inner bound is the tighter one, or with the
    whole-reach windows); ``first`` (shape (H, 2)) the trust-region windows' first cells (-1 for a
    stage with a whole-reach window).
    """

    p: NDArray[np.float64]
    lbx: NDArray[np.float64]
    ubx: NDArray[np.float64]
    lbg: NDArray[np.float64]
    ubg: NDArray[np.float64]
    win_lo: NDArray[np.float64] | None = None
    win_hi: NDArray[np.float64] | None = None
    first: NDArray[np.int64] | None = None


class Transcription:
    """The multiple-shooting NLP of a problem (symbolic, built once) and its IPOPT solvers."""

    def __init__(
        self, problem: GuidanceProblem, backend: str, phi_max: float, dphi_max: float | None, ipopt: IpoptOptions,
        window: int | None = None,
    ) -> None:
        import casadi as ca

        self.problem = problem
        self._prior = numpy_cost.planning_cov(problem)
        self.backend = backend
        self.phi_max = phi_max
        self.dphi_max = dphi_max
        self.ipopt = ipopt
        # trust-region windows (backend "sx"): `window` cells per axis around each stage's start point
        self.window = window if backend == "sx" else None
        H = int(problem.horizon)
        self.H = H
        ell = problem.vehicle.step_length
        self.ell = ell
        sym: Any = ca.SX if backend == "sx" else ca.MX
        phi = sym.sym("phi", H)
        Xi = sym.sym("X", 3, H)
        # origin x, origin y (m), theta0 (rad), goal (NLP coords), previous turn (rad), P_0 [pxx, pxy, pyy] (m^2)
        head = sym.sym("p", _HEAD)
        # stage j's window: `window` cells per axis around its start point, its box a bound on the stage's
        # position (trust-region windows), or every position j steps can reach (window None). A bound
        # violation of 1e-8 past a window's edge changes the C^2 spline's value by (1e-8)^3 times its
        # third-derivative jump.
        # A stage whose whole reach fits in `window` cells per axis keeps its whole-reach window (exact
        # wherever it can go, no bound): at short horizons the NLP is the whole-reach one.
        self.fields: list[LocalField] = []
        if backend == "sx":
            self.fields = [LocalField(problem.map.table, j * ell) for j in range(1, H + 1)]
        self._trust = np.zeros(H, dtype=bool)
        if backend == "sx" and self.window is not None:
            trust = LocalField(problem.map.table, cells=self.window)
            for j, f in enumerate(self.fields):
                if max(f.nx, f.ny) > self.window:
                    self.fields[j] = trust
                    self._trust[j] = True
            if not np.any(self._trust):
                self.window = None  # every stage's reach fits: no window bounds at all
        self._trust_rows = np.flatnonzero(self._trust)
        self._reach_rows = np.flatnonzero(~self._trust) if self.fields else np.zeros(0, dtype=np.int64)
        sizes = np.array([f.n_params for f in self.fields], dtype=np.int64)
        self._offsets = _HEAD + np.concatenate([[0], np.cumsum(sizes)[:-1]]) if sizes.size else sizes
        Ps = [sym.sym(f"field{j + 1}", f.n_params) for j, f in enumerate(self.fields)]
        params = ca.vertcat(head, *Ps)
        x0 = ca.vertcat(0, 0, head[2])
        cols = [x0]
        dyn = []
        prev = x0
        for k in range(H):
            nxt = ca.vertcat(prev[0] + ca.cos(prev[2]), prev[1] + ca.sin(prev[2]), prev[2] + phi[k])
            dyn.append(Xi[:, k] - nxt)
            prev = Xi[:, k]
            cols.append(prev)
        S = ca.horzcat(*cols)
        goal = head[3:5]
        if backend == "sx":
            cost = sx_cost(problem, self.fields, S, goal, Ps, head[0:2], head[6:9])
        else:
            S_abs = ca.vertcat(head[0] + ell * S[0, :], head[1] + ell * S[1, :], S[2, :])
            cost, _ = problem.casadi_path_cost(S_abs, head[0:2] + ell * goal, head[6:9])
        g = [ca.vertcat(*dyn)]
        if dphi_max is not None:
            g.append(phi[0] - head[5])
            if H > 1:
                g.append(phi[1:] - phi[:-1])
        self.n_dyn = 3 * H
        # terminal viability (GuidanceProblem.turn_rate): the centres of the two turning circles of the last
        # pose, in NLP coordinates; :meth:`context` bounds the side its start favours and relaxes the other
        self.n_via = int(sum(int(gi.numel()) for gi in g))
        self._via: tuple[float, float] | None = None
        if problem.turn_rate is not None:
            _, across, radius = numpy_cost._circle_offsets(float(problem.turn_rate), float(problem.vehicle.dt), ell)
            self._via = (across / ell, radius / ell)
            xe, ye, te = Xi[0, H - 1], Xi[1, H - 1], Xi[2, H - 1]
            ce, se = ca.cos(te), ca.sin(te)
            a_ = self._via[0]
            g.append(ca.vertcat(xe + 0.5 * ce - a_ * se, ye + 0.5 * se + a_ * ce,
                                xe + 0.5 * ce + a_ * se, ye + 0.5 * se - a_ * ce))
        self.nlp = {"x": ca.vertcat(phi, ca.vec(Xi)), "p": params, "f": cost, "g": ca.vertcat(*g)}
        self.n_g = int(self.nlp["g"].numel())
        tab = problem.map.table
        self._breaks = (np.asarray(tab.bx, dtype=float), np.asarray(tab.by, dtype=float))
        self._reaches = np.array([f.reach for f in self.fields], dtype=float)[self._reach_rows]
        # the whole-reach windows' parameters as one block: they are the first stages (the reach grows with
        # the stage), and their break points (moved to the origin per call) sit at fixed slots of it
        if not np.array_equal(self._reach_rows, np.arange(self._reach_rows.size)):
            raise RuntimeError(f"whole-reach stages {self._reach_rows} do not come first")  # the reach grows with j
        slots: tuple[list[NDArray[np.int64]], list[NDArray[np.int64]]] = ([], [])
        off = 0
        for row in self._reach_rows:
            f = self.fields[int(row)]
            slots[0].append(off + np.arange(f.nx + 1))
            slots[1].append(off + 2 * f.nx + 1 + np.arange(f.ny + 1))
            off += int(f.n_params)
        self._reach_slots = tuple(np.concatenate(s) if s else np.zeros(0, dtype=np.int64) for s in slots)
        self._reach_templates: dict[tuple[int, ...], NDArray[np.float64]] = {}
        # bound templates: turns, then [x, y, theta] per stage (positions set per call, heading free)
        self._lbx = np.concatenate([np.full(H, -phi_max), np.full(3 * H, -np.inf)])
        self._ubx = np.concatenate([np.full(H, phi_max), np.full(3 * H, np.inf)])
        self._solvers: dict[tuple[bool, int | None], casadi.Function] = {}
        self._calls: dict[tuple[bool, int | None], BufferedCall] = {}
        self._library: Path | None = None
        self.jit_compiled = False
        self.jit_seconds = math.nan
        self.solver(False)
        if ipopt.jit:  # load both now (one compiled library): no stall at the first warm start
            self.solver(True)

    def solver(self, warm: bool, max_iter: int | None = None) -> casadi.Function:
        """Return the IPOPT solver (cold or warm-start options, optionally another iteration limit), built on first use.

        With ``IpoptOptions(jit=True)`` all load the NLP's compiled library
        (:func:`~magopt.guidance.planners.nlp._compiled.compiled_library`).
        """
        key = (warm, max_iter)
        s = self._solvers.get(key)
        if s is None:
            import casadi as ca

            name = ("nlp_warm" if warm else "nlp") + ("" if max_iter is None else f"_{max_iter}")
            opts = self.ipopt.casadi_options(warm)
            if max_iter is not None:
                opts["ipopt.max_iter"] = int(max_iter)
            if self.ipopt.jit:
                s = ca.nlpsol(name, "ipopt", str(self.library()), opts)
            else:
                s = ca.nlpsol(name, "ipopt", self.nlp, opts)
            self._solvers[key] = s
        return s

    def library(self) -> Path:
        """Return the compiled library of the NLP's functions (compiled, or found in the cache, on first use).

        Sets :attr:`jit_compiled` (whether this call compiled it) and
        :attr:`jit_seconds` (code generation and compile or cache look-up, s).
        """
        if self._library is None:
            import casadi as ca

            t0 = time.perf_counter()
            plain = ca.nlpsol("nlp_codegen", "ipopt", self.nlp, self.ipopt.casadi_options(False))
            self._library, self.jit_compiled = compiled_library(plain, self.ipopt.jit_flags, self.ipopt.jit_cache)
            self.jit_seconds = time.perf_counter() - t0
        return self._library

    @property
    def windowed(self) -> bool:
        """Whether the stages use trust-region windows (bounded, recentred) rather than whole-reach ones."""
        return self.window is not None

    def context(
        self, pose: NDArray[np.float64], goal: NDArray[np.float64], phi_prev: float | None,
        w0: NDArray[np.float64] | None = None, cov: NDArray[np.float64] | None = None,
    ) -> Context:
        """Parameters and bounds of the NLP for one solve.

        Parameters
        ----------
        pose : ndarray, shape (3,)
            Planning pose ``[x, y, theta]``, m and rad (the origin of the NLP coordinates).
        goal : ndarray, shape (2,)
            Goal, metres.
        phi_prev : float or None
            First turn of the previous plan, rad (bounds the first rate change), or ``None``.
        w0 : ndarray, shape (4 H,), optional
            The solve's primal start (:meth:`guess`): with trust-region
            windows, stage ``j``'s window is centred on its position there
            (default: the straight run from ``pose``).
        cov : ndarray, shape (2, 2), optional
            The planning covariance of ``"belief_trace"``, m^2 (default ``prior_std^2 I``).

        Returns
        -------
        Context
            Parameter vector and the variable and constraint bounds.
        """
        H = self.H
        ell = self.ell
        o = pose[:2]
        c = numpy_cost.planning_cov(self.problem, cov) if cov is not None else self._prior
        head = np.array([o[0], o[1], pose[2], (goal[0] - o[0]) / ell, (goal[1] - o[1]) / ell,
                         0.0 if phi_prev is None else phi_prev, c[0, 0], c[0, 1], c[1, 1]])
        lo, hi = self._inner(o)
        lbx = self._lbx.copy()
        ubx = self._ubx.copy()
        lbx[H::3], lbx[H + 1 :: 3] = lo[0], lo[1]
        ubx[H::3], ubx[H + 1 :: 3] = hi[0], hi[1]
        win_lo = win_hi = first = None
        blocks = [self._reach_parameters(o)]
        if self.windowed:
            if w0 is None:
                w0 = self.guess(pose, np.zeros(H))
            rows = self._trust_rows
            X = w0[H:].reshape(3, H, order="F")
            f = self.fields[rows[0]]
            # a start that leaves the map's inner bounds: its windows around the nearest inner point
            (xa, xb), (ya, yb) = self.problem.inner_bounds
            centres = np.clip(o[None, :] + ell * X[:2, rows].T, [xa, ya], [xb, yb])
            i0, j0 = f.centred(centres)
            first = np.full((H, 2), -1, dtype=np.int64)
            first[rows, 0], first[rows, 1] = i0, j0
            blocks.append(f.parameters_many(first[rows], o, ell).ravel())  # the windowed stages come last
            win_lo = np.full((H, 2), -np.inf)
            win_hi = np.full((H, 2), np.inf)
            win_lo[rows], win_hi[rows] = self._window_bounds(first, o, lo, hi, lbx, ubx, rows)
        p = np.concatenate([head, *blocks])
        lbg = np.zeros(self.n_g)
        ubg = np.zeros(self.n_g)
        if self.dphi_max is not None:
            lbg[self.n_dyn : self.n_via] = -self.dphi_max
            ubg[self.n_dyn : self.n_via] = self.dphi_max
            if phi_prev is None:
                lbg[self.n_dyn] = -np.inf
                ubg[self.n_dyn] = np.inf
        self._viability_bounds(lbg, ubg, pose, goal, lo, hi, w0)
        return Context(p, lbx, ubx, lbg, ubg, win_lo, win_hi, first)

    def _reach_parameters(self, o: NDArray[np.float64]) -> NDArray[np.float64]:
        """Parameters of the whole-reach windows from origin ``o`` (m), one block (templates cached per cells)."""
        rows = self._reach_rows
        if rows.size == 0:
            return np.zeros(0)
        # one cell search per axis (each field's window() then keeps its window inside the map)
        ci = locate_cells(self._breaks[0], o[0] - self._reaches).tolist()
        cj = locate_cells(self._breaks[1], o[1] - self._reaches).tolist()
        key = (*ci, *cj)
        t = self._reach_templates.get(key)
        if t is None:
            t = np.concatenate([self.fields[k].template(self.fields[k].window(o, (ci[n], cj[n])), self.ell)
                                for n, k in enumerate(rows)])
            if len(self._reach_templates) >= 256:
                self._reach_templates.pop(next(iter(self._reach_templates)))
            self._reach_templates[key] = t
        out = t.copy()
        sx, sy = self._reach_slots
        out[sx] = (out[sx] - o[0]) / self.ell
        out[sy] = (out[sy] - o[1]) / self.ell
        return out

    def _viability_bounds(
        self, lbg: NDArray[np.float64], ubg: NDArray[np.float64], pose: NDArray[np.float64],
        goal: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
        w0: NDArray[np.float64] | None,
    ) -> None:
        """Bound the turning-circle centre of the side the start ``w0`` favours (in place; the other side free).

        The start's last pose picks the side whose circle has the larger slack in the box
        (:func:`magopt.guidance.numpy_cost.turn_circles`); both sides stay free when the start's
        path has arrived (a stage in the goal disk: the mission may end there) or no circle fits
        the box. A solution that ends neither arrived nor viable is then infeasible under
        :meth:`GuidanceProblem.path_cost`
        and loses to the planner's seed.
        """
        if self._via is None:
            return
        H = self.H
        ell = self.ell
        r = self._via[1]
        blo = lo + r
        bhi = hi - r
        n = self.n_via
        lbg[n:] = -np.inf
        ubg[n:] = np.inf
        if w0 is None:
            w0 = self.guess(pose, np.zeros(H))
        X = w0[H:].reshape(3, H, order="F")
        d = np.hypot(pose[0] + ell * X[0] - goal[0], pose[1] + ell * X[1] - goal[1])
        if np.any(d <= float(self.problem.goal_radius)) or np.any(blo > bhi):  # type: ignore[arg-type]
            return
        a_ = self._via[0]
        c, s_ = math.cos(X[2, H - 1]), math.sin(X[2, H - 1])
        mx, my = X[0, H - 1] + 0.5 * c, X[1, H - 1] + 0.5 * s_
        slack = []
        for sign in (1.0, -1.0):
            cx, cy = mx - sign * a_ * s_, my + sign * a_ * c
            slack.append(min(cx - blo[0], bhi[0] - cx, cy - blo[1], bhi[1] - cy))
        k = n if slack[0] >= slack[1] else n + 2
        lbg[k : k + 2] = blo
        ubg[k : k + 2] = bhi

    def _inner(self, o: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the problem's inner bounds in NLP coordinates from origin ``o``: ``(lo, hi)``, shape (2,) each."""
        (xa, xb), (ya, yb) = self.problem.inner_bounds
        lo = np.array([(xa - o[0]) / self.ell, (ya - o[1]) / self.ell])
        hi = np.array([(xb - o[0]) / self.ell, (yb - o[1]) / self.ell])
        # stay clear of the bounds by more than IPOPT's bound relaxation and the constraint tolerance
        return lo + 1e-6 * np.maximum(1.0, np.abs(lo)), hi - 1e-6 * np.maximum(1.0, np.abs(hi))

    def _window_bounds(
        self, first: NDArray[np.int64], o: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
        lbx: NDArray[np.float64], ubx: NDArray[np.float64], rows: NDArray[np.int64] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Intersect the position bounds of stages ``rows`` (default all) with their windows' boxes (in place).

        Returns the window bounds ``(win_lo, win_hi)``, shape (len(rows), 2):
        the window's edge where it is tighter than the inner bound ``lo`` /
        ``hi``, else -inf / inf. Pinned coordinates (``lbx == ubx``) keep their pin.
        """
        H = self.H
        if rows is None:
            rows = self._trust_rows
        f = self.fields[int(self._trust_rows[0])]
        box = (f.box(first[rows, 0], first[rows, 1]) - np.repeat(o, 2)[None, :]) / self.ell
        w_lo = np.where(box[:, 0::2] > lo[None, :], box[:, 0::2], -np.inf)
        w_hi = np.where(box[:, 1::2] < hi[None, :], box[:, 1::2], np.inf)
        for ax in (0, 1):
            idx = H + 3 * rows + ax
            free = lbx[idx] != ubx[idx]
            lbx[idx[free]] = np.maximum(lo[ax], w_lo[free, ax])
            ubx[idx[free]] = np.minimum(hi[ax], w_hi[free, ax])
        return w_lo, w_hi

    def window_active(self, ctx: Context, w: NDArray[np.float64], tol: float = 1e-6) -> NDArray[np.bool_]:
        """Which stages' positions in ``w`` sit on a bound of their window (not on a map bound, not pinned).

        Parameters
        ----------
        ctx : Context
            The solve's context.
        w : ndarray, shape (4 H,)
            A primal point (a solution).
        tol : float
            Distance to a window edge that counts as on it, step lengths.

        Returns
        -------
        ndarray of bool, shape (H, 2)
            Per stage and axis; all False without trust-region windows.
        """
        H = self.H
        if ctx.win_lo is None or ctx.win_hi is None:
            return np.zeros((H, 2), dtype=bool)
        X = w[H:].reshape(3, H, order="F")[:2].T
        pos = np.stack([H + 3 * np.arange(H), H + 3 * np.arange(H) + 1], axis=1)
        free = ctx.lbx[pos] != ctx.ubx[pos]
        on = (X - ctx.win_lo <= tol) | (ctx.win_hi - X <= tol)
        return on & free

    def recentre(
        self, ctx: Context, pose: NDArray[np.float64], w: NDArray[np.float64], active: NDArray[np.bool_]
    ) -> tuple[Context, NDArray[np.int64]]:
        """Recentre the windows of the stages with an ``active`` window bound on their positions in ``w``.

        Parameters
        ----------
        ctx : Context
            The solve's context (trust-region windows).
        pose : ndarray, shape (3,)
            Planning pose (the origin of the NLP coordinates).
        w : ndarray, shape (4 H,)
            The solution.
        active : ndarray of bool, shape (H, 2)
            :meth:`window_active` of ``w``.

        Returns
        -------
        Context
            The new context (other stages, pins and constraints unchanged).
        ndarray of int
            Indices into the primal vector of the coordinates whose bounds changed
            (their bound multipliers are stale).
        """
        if ctx.first is None or ctx.win_lo is None or ctx.win_hi is None:
            raise ValueError("recentre needs a context with trust-region windows (Transcription(window=k))")
        H = self.H
        ell = self.ell
        o = pose[:2]
        rows = np.flatnonzero(np.any(active, axis=1) & self._trust)
        X = w[H:].reshape(3, H, order="F")
        f = self.fields[int(self._trust_rows[0])]
        i0, j0 = f.centred(o[None, :] + ell * X[:2, rows].T)
        first = ctx.first.copy()
        first[rows, 0], first[rows, 1] = i0, j0
        p = ctx.p.copy()
        n = f.n_params
        for k, b in zip(rows, f.parameters_many(first[rows], o, ell), strict=True):
            p[self._offsets[k] : self._offsets[k] + n] = b
        lo, hi = self._inner(o)
        lbx = ctx.lbx.copy()
        ubx = ctx.ubx.copy()
        w_lo, w_hi = self._window_bounds(first, o, lo, hi, lbx, ubx, rows)
        win_lo = ctx.win_lo.copy()
        win_hi = ctx.win_hi.copy()
        win_lo[rows], win_hi[rows] = w_lo, w_hi
        changed = np.concatenate([H + 3 * rows, H + 3 * rows + 1])
        return Context(p, lbx, ubx, ctx.lbg, ctx.ubg, win_lo, win_hi, first), changed

    def guess(self, pose: NDArray[np.float64], phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """Primal point from turns: the states rolled out from the planning pose."""
        th = pose[2] + np.concatenate([[0.0], np.cumsum(phi)])
        xs = np.cumsum(np.cos(th[:-1]))
        ys = np.cumsum(np.sin(th[:-1]))
        X = np.stack([xs, ys, th[1:]], axis=0)
        return np.concatenate([phi, X.ravel(order="F")])

    def shift(self, s: Solve) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Shift a solution's turns and multipliers by one step (the last one repeated)."""
        H = self.H

        def sh(a: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.concatenate([a[1:], a[-1:]]) if a.size > 1 else a.copy()

        def sh_cols(a: NDArray[np.float64], rows: int) -> NDArray[np.float64]:
            m = a.reshape(rows, -1, order="F")
            return np.concatenate([m[:, 1:], m[:, -1:]], axis=1).ravel(order="F")

        phi = sh(s.phi)
        lam_x = np.concatenate([sh(s.lam_x[:H]), sh_cols(s.lam_x[H:], 3)])
        lam_g = sh_cols(s.lam_g[: self.n_dyn], 3)
        if self.dphi_max is not None:
            lam_g = np.concatenate([lam_g, sh(s.lam_g[self.n_dyn : self.n_via])])
        if self._via is not None:
            lam_g = np.concatenate([lam_g, np.zeros(4)])  # the side may change: no multipliers
        return phi, lam_x, lam_g

    def pin_kink(
        self, ctx: Context, pose: NDArray[np.float64], w: NDArray[np.float64], reach: float
    ) -> Context | None:
        """Pin the position coordinate of ``w`` closest to a cell edge (within ``reach`` cells) onto it.

        The cost has a kink across every cell edge of the map's spline (its
        second derivatives are only continuous), and a Newton method cycles
        when the optimum sits on one; on the edge the problem is smooth again.
        Returns the context with that coordinate's bounds set to the edge, or
        ``None`` when no free coordinate is that close.
        """
        H = self.H
        X = w[H:].reshape(3, H, order="F")
        best: tuple[float, int, float] | None = None
        for ax in (0, 1):
            b = self._breaks[ax]
            pos = pose[ax] + self.ell * X[ax]
            k = locate_cells(b, pos)
            left = b[k]
            right = b[k + 1]
            near = np.where(pos - left < right - pos, left, right)
            rel = np.abs(pos - near) / (right - left)
            for j in range(H):
                idx = H + 3 * j + ax
                val = (near[j] - pose[ax]) / self.ell
                if ctx.lbx[idx] == ctx.ubx[idx] or not (ctx.lbx[idx] < val < ctx.ubx[idx]):
                    continue
                if rel[j] <= reach and (best is None or rel[j] < best[0]):
                    best = (float(rel[j]), idx, float(val))
        if best is None:
            return None
        lbx = ctx.lbx.copy()
        ubx = ctx.ubx.copy()
        lbx[best[1]] = ubx[best[1]] = best[2]
        return dataclasses.replace(ctx, lbx=lbx, ubx=ubx)

    def solve(
        self, ctx: Context, w0: NDArray[np.float64], lam_x0: NDArray[np.float64] | None = None,
        lam_g0: NDArray[np.float64] | None = None, max_iter: int | None = None,
    ) -> Solve:
        """Solve from the primal point ``w0`` (warm with multipliers ``lam_x0``, ``lam_g0``); never raises.

        Parameters
        ----------
        ctx : Context
            Parameters and bounds.
        w0 : ndarray, shape (4 H,)
            Primal start: turns (rad), then ``[xi_x, xi_y, theta]`` per stage.
        lam_x0, lam_g0 : ndarray, optional
            Bound and constraint multipliers of a warm start.
        max_iter : int, optional
            Iteration limit of this solve (default :attr:`IpoptOptions.max_iter`).

        Returns
        -------
        Solve
            The solution (NaN with an ``"Exception: ..."`` status when CasADi raised).
        """
        warm = lam_x0 is not None and lam_g0 is not None
        solver = self.solver(warm, max_iter)
        args: dict[str, Any] = {"x0": w0, "p": ctx.p, "lbx": ctx.lbx, "ubx": ctx.ubx, "lbg": ctx.lbg, "ubg": ctx.ubg}
        if warm:
            args["lam_x0"] = lam_x0
            args["lam_g0"] = lam_g0
        t0 = time.perf_counter()
        try:
            call = self._calls.get((warm, max_iter))
            if call is None:  # fixed numpy arrays in and out: no DM conversions per solve
                call = self._calls[(warm, max_iter)] = BufferedCall(solver)
            with honour_interrupts():  # issue 13: CasADi swallows Ctrl-C inside IPOPT; raise it again
                sol = call(**args)
            stats = call.stats()
            status = str(stats.get("return_status", "unknown"))
            if status == "User_Requested_Stop":  # no callback of ours stops IPOPT: only an interrupt does
                raise KeyboardInterrupt
            iters = int(stats.get("iter_count", 0))
            w, lam_x, lam_g = sol["x"], sol["lam_x"], sol["lam_g"]
            f = float(sol["f"][0])
        except Exception as exc:  # a solver failure is a status, never an exception
            status = f"Exception: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            iters = 0
            w = np.full(w0.size, np.nan)
            lam_x = np.zeros(w0.size)
            lam_g = np.zeros(self.n_g)
            f = math.nan
        wall = time.perf_counter() - t0
        return Solve(w[: self.H].copy(), w, lam_x, lam_g, status, iters, f, wall)

