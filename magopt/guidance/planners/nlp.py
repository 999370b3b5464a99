r"""Receding-horizon NLP planner: continuous yaw rates, multiple shooting, CasADi + IPOPT.

:class:`NLPPlanner` transcribes the :class:`~magopt.guidance.problem.GuidanceProblem`
(the same stage cost as :class:`~magopt.guidance.planners.dp.DPPlanner`) into a
nonlinear programme over ``H`` continuous turns and solves it with IPOPT
(CasADi's bundled build with MUMPS).

Transcription
-------------
Multiple shooting over the unicycle, in dimensionless local coordinates so
that nothing depends on the map's origin, extent or units: positions are
measured from the planning position in step lengths ``l = V dt``
(``xi = (p - p_0) / l``), the controls are the turns per step
``phi_k = omega_k dt`` (rad), and the states are ``[xi_x, xi_y, theta]``::

    xi_{k+1} = xi_k + [cos theta_k, sin theta_k],  theta_{k+1} = theta_k + phi_k,

with ``|phi_k| <= max_rate * dt``, optionally ``|phi_k - phi_{k-1}| <=
max_rate_change * dt`` (the first against the previous plan's first turn),
and the positions inside :attr:`GuidanceProblem.inner_bounds` (the map less
its margin of at least one cell). The objective is the problem's horizon cost.
The NLP is built once, at construction, with the start pose, the goal and
the local map as parameters; each :meth:`NLPPlanner.plan` only sets
parameters and the initial guess.

Two exact representations of the map (``backend``):

* ``"sx"`` (default) — the bicubic pieces of the map's spline
  (:attr:`MagneticMap.table`) in the window of cells the horizon can reach
  (a square of half-width ``H l`` around the planning position), written as
  SX polynomials selected by comparisons (:class:`LocalField`). The window's
  coefficients are NLP *parameters*, so moving to a new region only changes
  parameter values. The whole NLP is then SX and IPOPT gets its exact Hessian
  from an expanded graph. It equals the numpy face to round-off wherever the
  horizon can go (tested to 1e-9).
* ``"mx"`` — :meth:`GuidanceProblem.casadi_path_cost` on the degree-5 MX
  B-spline of :func:`magopt.guidance.objectives.casadi_field` (not expandable; kept as
  the reference and measured in ``benchmarks/dp_vs_nlp.py``).

Initial guesses (``init``)
--------------------------
* ``"shift"`` — the previous solution shifted by one step, primal *and* dual
  (IPOPT warm start). Cheap guesses (goal pursuit and constant turns) are
  screened by their exact cost: when the warm start ends worse than the best
  of them, IPOPT also solves cold from that guess, and the plan is never
  worse than it (a warm start alone got stuck in poor local optima of this
  non-convex cost, e.g. weaving at the largest turn). The first call, and
  any call after ``max_failures`` failures in a row, starts cold from the
  best guess.
* ``"dp"`` — a :class:`~magopt.guidance.planners.dp.DPPlanner` on the same problem
  (its horizon capped by ``dp_horizon``, the rest padded by goal pursuit)
  gives the seed, which IPOPT refines; the better of the two (numpy cost) is
  returned, so the plan is never worse than the DP plan.
* ``"multistart"`` — one cold solve from each constant turn of a discrete
  set; the best is kept.

Failures are part of the API
----------------------------
IPOPT's ``Solve_Succeeded`` gives status ``OPTIMAL`` and
``Solved_To_Acceptable_Level`` ``ACCEPTABLE``; anything else (infeasible,
iteration or time limit, restoration failure, invalid number, an exception in
CasADi), or a solution whose rollout fails :meth:`GuidanceProblem.inside`
(e.g. a masked cell, which the NLP cannot see), gives a plan with status
``FALLBACK`` whose controls are the cheapest of the DP seed (or the best
screened guess), the shifted previous plan and, when neither keeps the
margin, a short-horizon DP plan (``INFEASIBLE`` when that does not either:
the DP plan then turns back inside). ``plan`` never raises for a solver
failure. ``Plan.info`` records the IPOPT status and iterations. The NLP keeps
to the map's bounding box less the margin; masked cells are only caught
afterwards, by the rollout check (the plan then falls back).

Kinks at cell edges
-------------------
The cost uses the map's second derivatives, which a cubic spline has only
continuous: the cost has a kink across every cell edge, and where an
optimum sits on one IPOPT's Newton steps cycle until the iteration limit.
When that happens the planner pins the position coordinate nearest to a
cell edge onto the edge (its bounds, no rebuild) and solves again (up to
``kink_rounds`` times); on the edge the problem is smooth. Such plans have
status ``ACCEPTABLE`` and ``info["pinned"] > 0``.

Hessian: IPOPT's exact Hessian works on both backends (four derivatives of
the map exist) and is the default; L-BFGS (``IpoptOptions(hessian=
"limited-memory")``) needs two to three times the iterations and more time
(``benchmarks/dp_vs_nlp.py``).

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=5)
>>> planner = NLPPlanner(prob)
>>> plan = planner.plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.status.name, plan.omega.shape, bool(np.all(np.abs(plan.omega) <= np.deg2rad(45) + 1e-9))
('OPTIMAL', (5,), True)
"""

from __future__ import annotations

import dataclasses
import math
import re
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError, SolverError
from magopt.estimation.belief import Belief, ParticleBelief, as_belief
from magopt.guidance import objectives as obj
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.problem import GuidanceProblem

if TYPE_CHECKING:
    import casadi

    from magopt.guidance.planners.dp import DPPlanner
    from magopt.maps._bicubic import BicubicTable

__all__ = [
    "BACKENDS",
    "HESSIANS",
    "INITS",
    "SUCCESS_STATUSES",
    "DerivativeCheck",
    "IpoptOptions",
    "LocalField",
    "NLPPlanner",
    "check_derivatives",
]

#: Allowed ``init`` values of :class:`NLPPlanner`.
INITS: tuple[str, ...] = ("shift", "dp", "multistart")
#: Allowed ``backend`` values of :class:`NLPPlanner`.
BACKENDS: tuple[str, ...] = ("sx", "mx")
#: Allowed :attr:`IpoptOptions.hessian` values (IPOPT's ``hessian_approximation``).
HESSIANS: tuple[str, ...] = ("exact", "limited-memory")
#: IPOPT return statuses that count as a solve.
SUCCESS_STATUSES: tuple[str, ...] = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

_DEFAULT_TURNS = (-1.0, -22.0 / 45.0, 0.0, 22.0 / 45.0, 1.0)  # paper's DP set relative to its largest turn


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise InvalidInputError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value


def _positive(name: str, value: object, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"{name} must be a positive number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InvalidInputError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < minimum:
        raise InvalidInputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------- options


@dataclass(frozen=True)
class IpoptOptions:
    """IPOPT settings of an :class:`NLPPlanner` (one typed field instead of an option dict).

    Parameters
    ----------
    hessian : str
        ``"exact"`` (IPOPT's exact Hessian of the Lagrangian, the default) or
        ``"limited-memory"`` (L-BFGS), see :data:`HESSIANS`.
    tol : float
        Convergence tolerance (IPOPT ``tol``) on the scaled KKT error (> 0);
        the NLP is dimensionless (positions in step lengths, turns in rad).
    acceptable_tol : float
        Tolerance of ``Solved_To_Acceptable_Level`` (> 0).
    acceptable_iter : int
        Iterations at the acceptable level before IPOPT stops there (>= 0;
        0 disables).
    max_iter : int
        Iteration limit per solve (>= 0); reaching it is a failure (fallback plan).
    max_wall_time : float or None
        Wall-time limit per solve, seconds; ``None`` for none. A limit makes
        results depend on the machine's speed.
    print_level : int
        IPOPT ``print_level`` 0..12 (0: silent; the IPOPT banner is always suppressed).
    warm_mu_init : float
        Initial barrier parameter of warm-started solves (> 0).
    warm_bound_push : float
        How far IPOPT may push a warm-start point and its multipliers from the
        bounds (``warm_start_bound_push`` and friends, > 0).
    linear_solver : str
        IPOPT ``linear_solver``; ``"mumps"`` is bundled with CasADi.
    extra : mapping of str to str, int or float
        Escape hatch: raw IPOPT options (names without the ``ipopt.`` prefix),
        applied last, e.g. ``{"mu_strategy": "monotone"}``.

    Examples
    --------
    >>> IpoptOptions(hessian="limited-memory", max_iter=50).casadi_options()["ipopt.max_iter"]
    50
    """

    hessian: str = "exact"
    tol: float = 1e-8
    acceptable_tol: float = 1e-6
    acceptable_iter: int = 10
    max_iter: int = 40
    max_wall_time: float | None = None
    print_level: int = 0
    warm_mu_init: float = 1e-6
    warm_bound_push: float = 1e-9
    linear_solver: str = "mumps"
    extra: Mapping[str, str | int | float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _choice("hessian", self.hessian, HESSIANS)
        _positive("tol", self.tol)
        _positive("acceptable_tol", self.acceptable_tol)
        _count("acceptable_iter", self.acceptable_iter, 0)
        _count("max_iter", self.max_iter, 0)
        _positive("max_wall_time", self.max_wall_time, allow_none=True)
        pl = _count("print_level", self.print_level, 0)
        if pl > 12:
            raise InvalidInputError(f"print_level must be in 0..12, got {self.print_level!r}")
        _positive("warm_mu_init", self.warm_mu_init)
        _positive("warm_bound_push", self.warm_bound_push)
        if not isinstance(self.linear_solver, str) or not self.linear_solver:
            raise InvalidInputError(f"linear_solver must be an IPOPT linear solver name, got {self.linear_solver!r}")
        if not isinstance(self.extra, Mapping):
            raise InvalidInputError(f"extra must be a mapping of IPOPT option names to values, got {self.extra!r}")
        clean: dict[str, str | int | float] = {}
        for k, v in self.extra.items():
            if not isinstance(k, str) or not k or k.startswith("ipopt."):
                raise InvalidInputError(f"extra option names must be IPOPT names without 'ipopt.', got {k!r}")
            if isinstance(v, bool) or not isinstance(v, (str, int, float, np.integer, np.floating)):
                raise InvalidInputError(f"extra option {k!r} must be a str, int or float, got {v!r}")
            clean[k] = v.item() if isinstance(v, (np.integer, np.floating)) else v
        object.__setattr__(self, "extra", clean)

    def __hash__(self) -> int:
        return hash((self.hessian, self.tol, self.acceptable_tol, self.acceptable_iter, self.max_iter,
                     self.max_wall_time, self.print_level, self.warm_mu_init, self.warm_bound_push,
                     self.linear_solver, tuple(sorted((k, str(v)) for k, v in self.extra.items()))))

    def casadi_options(self, warm: bool = False) -> dict[str, Any]:
        """Return the ``casadi.nlpsol`` option dictionary.

        Parameters
        ----------
        warm : bool
            Add IPOPT's warm-start options (primal and dual start point).

        Returns
        -------
        dict
            Options for ``casadi.nlpsol(..., "ipopt", nlp, options)``; no
            banner, no timing printout, no exception on a failed solve.
        """
        o: dict[str, Any] = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt.sb": "yes",
            "ipopt.print_level": int(self.print_level),
            "ipopt.tol": float(self.tol),
            "ipopt.acceptable_tol": float(self.acceptable_tol),
            "ipopt.acceptable_iter": int(self.acceptable_iter),
            "ipopt.max_iter": int(self.max_iter),
            "ipopt.hessian_approximation": self.hessian,
            "ipopt.linear_solver": self.linear_solver,
        }
        if self.max_wall_time is not None:
            o["ipopt.max_wall_time"] = float(self.max_wall_time)
        if warm:
            push = float(self.warm_bound_push)
            o.update({
                "ipopt.warm_start_init_point": "yes",
                "ipopt.mu_init": float(self.warm_mu_init),
                "ipopt.warm_start_bound_push": push,
                "ipopt.warm_start_bound_frac": push,
                "ipopt.warm_start_slack_bound_push": push,
                "ipopt.warm_start_slack_bound_frac": push,
                "ipopt.warm_start_mult_bound_push": push,
            })
        for k, v in self.extra.items():
            o["ipopt." + k] = v
        return o


# --------------------------------------------------------------------------- local map


def _window_cells(b: NDArray[np.float64], width: float) -> int:
    """Most cells of the break points ``b`` that an interval of length ``width`` can touch."""
    n = b.size - 1
    # a start in cell i lies below b[i+1]: its end lies below b[i+1] + width, in a cell <= ends[i]
    ends = np.searchsorted(b, b[1:] + width, side="left") - 1
    need = int(np.max(np.clip(ends, 0, n - 1) - np.arange(n))) + 1
    return int(min(n, max(1, need)))


def _cell(b: NDArray[np.float64], v: float) -> int:
    return min(max(int(np.searchsorted(b, v, side="right")) - 1, 0), b.size - 2)


def _indicators(x: Any, b: Any, n: int) -> Any:
    """Cell indicators of ``x`` among ``n`` cells with breaks ``b`` (end cells extend to +-inf)."""
    import casadi as ca

    if n == 1:
        return ca.SX.ones(1)
    s = [x >= b[i] for i in range(1, n)]
    ind = [1 - s[0]] + [s[i - 1] - s[i] for i in range(1, n - 1)] + [s[n - 2]]
    return ca.vertcat(*ind)


class LocalField:
    """The map's bicubic spline over a window of cells, as SX polynomials with parametric coefficients.

    The window holds the fewest cells (``nx`` by ``ny``) that cover any square
    of half-width ``reach`` of the map. In the NLP's coordinates ``xi`` (metres
    from an origin, divided by a length scale) the field is
    ``h = sum_ab C_ab u^a v^b`` with ``u = (xi_x - bx_i) / wx_i`` in the cell
    ``i`` that holds ``xi_x`` (likewise ``v``), the cell picked by comparisons
    and the coefficients a parameter vector (:meth:`parameters`). Inside the
    window it *is* the numpy face's table (same formula, same coefficients);
    outside it extrapolates the window's edge cells.

    Parameters
    ----------
    table : BicubicTable
        The map's table (:attr:`MagneticMap.table`).
    reach : float
        Half-width of the squares to cover, metres.

    Examples
    --------
    >>> import magopt as mo
    >>> f = LocalField(mo.maps.builtin("lab").table, reach=0.25)
    >>> f.shape, f.n_params
    ((3, 3), 158)
    """

    def __init__(self, table: BicubicTable, reach: float) -> None:
        self._bx = np.asarray(table.bx, dtype=float)
        self._by = np.asarray(table.by, dtype=float)
        self._coef = np.asarray(table.coef, dtype=float)
        r = float(reach)
        if not (math.isfinite(r) and r >= 0):
            raise InvalidInputError(f"reach must be a length >= 0 in metres, got {reach!r}")
        self.reach = r
        self.nx = _window_cells(self._bx, 2.0 * r)
        self.ny = _window_cells(self._by, 2.0 * r)
        self._blocks: dict[tuple[int, int, float], NDArray[np.float64]] = {}

    @property
    def shape(self) -> tuple[int, int]:
        """Window size in cells ``(nx, ny)``."""
        return (self.nx, self.ny)

    @property
    def n_params(self) -> int:
        """Length of the parameter vector."""
        return 2 * self.nx + 1 + 2 * self.ny + 1 + 16 * self.nx * self.ny

    def window(self, center: ArrayLike) -> tuple[int, int]:
        """First cell ``(i0, j0)`` of the window covering the square of half-width :attr:`reach` at ``center``.

        Parameters
        ----------
        center : array_like, shape (2,)
            Position, metres.

        Returns
        -------
        tuple of int
            Cell indices into the map's table.
        """
        c = np.asarray(center, dtype=float)
        i0 = min(_cell(self._bx, float(c[0]) - self.reach), self._bx.size - 1 - self.nx)
        j0 = min(_cell(self._by, float(c[1]) - self.reach), self._by.size - 1 - self.ny)
        return int(i0), int(j0)

    def parameters(self, center: ArrayLike, origin: ArrayLike, scale: float) -> NDArray[np.float64]:
        """Parameter vector of the window around ``center`` in coordinates ``(p - origin) / scale``.

        Parameters
        ----------
        center : array_like, shape (2,)
            Where the window is centred, metres.
        origin : array_like, shape (2,)
            Origin of the NLP coordinates, metres.
        scale : float
            Length unit of the NLP coordinates, metres (> 0).

        Returns
        -------
        ndarray, shape (n_params,)
            Break points and inverse widths per axis, then the coefficients.
        """
        i0, j0 = self.window(center)
        o = np.asarray(origin, dtype=float)
        s = float(scale)
        nx, ny = self.nx, self.ny
        key = (i0, j0, s)
        template = self._blocks.get(key)
        if template is None:
            # everything but the break points, which move with the origin
            bx = self._bx[i0 : i0 + nx + 1]
            by = self._by[j0 : j0 + ny + 1]
            c = self._coef[i0 : i0 + nx, j0 : j0 + ny].reshape(nx, 16 * ny)
            template = np.concatenate([bx, s / np.diff(bx), by, s / np.diff(by), c.ravel(order="F")])
            self._blocks[key] = template
        out = template.copy()
        out[: nx + 1] = (out[: nx + 1] - o[0]) / s
        k = 2 * nx + 1
        out[k : k + ny + 1] = (out[k : k + ny + 1] - o[1]) / s
        return out

    def symbolic(self, xi: Any, P: Any) -> Any:
        """Return the field at ``xi`` as an SX expression of the parameters ``P``.

        Parameters
        ----------
        xi : casadi.SX, shape (2, 1)
            Position in NLP coordinates.
        P : casadi.SX, shape (n_params, 1)
            Parameters (:meth:`parameters`).

        Returns
        -------
        casadi.SX
            Scalar field value, nT.
        """
        import casadi as ca

        nx, ny = self.nx, self.ny
        o = 0
        bx = P[o : o + nx + 1]
        o += nx + 1
        iwx = P[o : o + nx]
        o += nx
        by = P[o : o + ny + 1]
        o += ny + 1
        iwy = P[o : o + ny]
        o += ny
        C = ca.reshape(P[o : o + 16 * nx * ny], nx, 16 * ny)
        ix = _indicators(xi[0], bx, nx)
        iy = _indicators(xi[1], by, ny)
        u = ca.dot(ix, (xi[0] - bx[0:nx]) * iwx)
        v = ca.dot(iy, (xi[1] - by[0:ny]) * iwy)
        row = ca.mtimes(ix.T, C)  # (1, 16 ny): entries j*16 + a*4 + b
        c = ca.mtimes(ca.reshape(row, 16, ny), iy)  # (16, 1): entries a*4 + b
        val = 0
        for a in range(3, -1, -1):
            inner = ((c[4 * a + 3] * v + c[4 * a + 2]) * v + c[4 * a + 1]) * v + c[4 * a]
            val = val * u + inner
        return val


# --------------------------------------------------------------------------- the NLP


def _square_metric(obs: Any, name: str, eps: float) -> Any:
    """Return a metric of ``O^T O`` for a square 2 x 2 ``O``, using ``det(O^T O) = det(O)^2``.

    The same values as :func:`magopt.guidance.objectives.casadi_metric` (identities, not
    approximations), but ``a d - b^2`` of a nearly singular Grammian loses
    digits that IPOPT's derivatives and its derivative checker need.
    """
    import casadi as ca

    a = obs[0, 0] ** 2 + obs[1, 0] ** 2
    d = obs[0, 1] ** 2 + obs[1, 1] ** 2
    b = obs[0, 0] * obs[0, 1] + obs[1, 0] * obs[1, 1]
    det = (obs[0, 0] * obs[1, 1] - obs[0, 1] * obs[1, 0]) ** 2
    delta2 = math.sqrt(eps)
    mid = obj.metric_id(name)
    if mid == 0:
        return 1.0 / (det + eps)
    if mid == 1:
        return -ca.log(det + eps)
    if mid == 2:
        return (a + d + 2.0 * delta2) / (det + delta2 * (a + d) + eps)
    # lambda_min = t/2 - r with r = sqrt(((a - d)/2)^2 + b^2 + s); (t/2 - r)(t/2 + r) = det - s
    s = (obj._MIN_EIG_SMOOTH * delta2) ** 2
    r = ca.sqrt((0.5 * (a - d)) ** 2 + b * b + s)
    lam = (det - s) / (0.5 * (a + d) + r)
    return -ca.log(lam + delta2)


def _sx_cost(problem: GuidanceProblem, fields: Sequence[LocalField], S: Any, goal: Any, Ps: Sequence[Any]) -> Any:
    """Horizon cost on NLP coordinates (SX), the formulas of :meth:`GuidanceProblem.path_cost`.

    ``fields[j - 1]`` with parameters ``Ps[j - 1]`` is the map around stage ``j``.
    """
    import casadi as ca

    nz = problem.normalization
    ell = nz.step_length
    n1 = int(S.shape[1])
    h = n1 - 1
    funcs: dict[tuple[int, int], casadi.Function] = {}

    def stage_function(f: LocalField) -> casadi.Function:
        fn = funcs.get(f.shape)
        if fn is not None:
            return fn
        xi = ca.SX.sym("xi", 2)
        P = ca.SX.sym("P", f.n_params)
        g_xi = ca.gradient(f.symbolic(xi, P), xi)
        grad = g_xi / ell  # nT/m
        if problem.stage_additive:
            th = ca.SX.sym("theta")
            rows = [grad.T]
            if int(problem.lie_order) >= 2:
                H_xi = ca.jacobian(g_xi, xi)
                # l * Hessian(m) * [cos, sin] with Hessian(m) = H_xi / l^2
                rows.append((ca.mtimes(H_xi, ca.vertcat(ca.cos(th), ca.sin(th))) / ell).T)
            obs = ca.vertcat(*rows)
            if len(rows) == 2:
                val = _square_metric(obs, problem.metric, nz.eps)
            else:
                val = obj.casadi_metric(ca.mtimes(obs.T, obs), problem.metric, nz.eps)
            fn = ca.Function("metric", [xi, th, P], [val])
        else:
            fn = ca.Function("info", [xi, P], [ca.mtimes(grad, grad.T) / float(problem.sigma) ** 2])
        funcs[f.shape] = fn
        return fn

    def dist(j: int) -> Any:
        return ca.sqrt((S[0, j] - goal[0]) ** 2 + (S[1, j] - goal[1]) ** 2 + 1e-12)

    if problem.normalize:
        goal_sum = dist(h) - dist(0)
    else:
        goal_sum = 0
        for j in range(1, n1):
            goal_sum = goal_sum + ell**2 * ((S[0, j] - goal[0]) ** 2 + (S[1, j] - goal[1]) ** 2)
    cost = problem.w_goal * goal_sum
    if problem.w_obs > 0:
        if problem.stage_additive:
            info_sum = 0
            for j in range(1, n1):
                val = stage_function(fields[j - 1])(S[0:2, j], S[2, j], Ps[j - 1])
                info_sum = info_sum + problem._casadi_squash((val - nz.info_center) / nz.info_scale)
        else:
            F = ca.SX.eye(2) / nz.prior_std**2
            for j in range(1, n1):
                F = F + stage_function(fields[j - 1])(S[0:2, j], Ps[j - 1])
            a, b, d = F[0, 0], 0.5 * (F[0, 1] + F[1, 0]), F[1, 1]
            val = (a + d) / (a * d - b * b)
            info_sum = (h if problem.normalize else 1.0) * problem._casadi_squash(
                (val - nz.info_center) / nz.info_scale
            )
        cost = cost + problem.w_obs * info_sum
    return cost


@dataclass(frozen=True)
class _Solve:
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
        return self.status in SUCCESS_STATUSES and bool(np.all(np.isfinite(self.w)))


@dataclass(frozen=True)
class _Context:
    """Numeric data of one planning call."""

    p: NDArray[np.float64]
    lbx: NDArray[np.float64]
    ubx: NDArray[np.float64]
    lbg: NDArray[np.float64]
    ubg: NDArray[np.float64]


class _Transcription:
    """The multiple-shooting NLP of a problem (symbolic, built once) and its IPOPT solvers."""

    def __init__(
        self, problem: GuidanceProblem, backend: str, phi_max: float, dphi_max: float | None, ipopt: IpoptOptions
    ) -> None:
        import casadi as ca

        self.problem = problem
        self.backend = backend
        self.phi_max = phi_max
        self.dphi_max = dphi_max
        self.ipopt = ipopt
        H = int(problem.horizon)
        self.H = H
        ell = problem.vehicle.step_length
        self.ell = ell
        sym: Any = ca.SX if backend == "sx" else ca.MX
        phi = sym.sym("phi", H)
        Xi = sym.sym("X", 3, H)
        head = sym.sym("p", 6)  # origin x, origin y (m), theta0 (rad), goal (NLP coords), previous turn (rad)
        # stage j's window covers every position j steps can reach (a constraint violation of 1e-8
        # past the window's edge changes the C^2 spline's value by (1e-8)^3 times its third-derivative jump)
        self.fields: list[LocalField] = (
            [LocalField(problem.map.table, j * ell) for j in range(1, H + 1)]
            if backend == "sx"
            else []
        )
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
            cost = _sx_cost(problem, self.fields, S, goal, Ps)
        else:
            S_abs = ca.vertcat(head[0] + ell * S[0, :], head[1] + ell * S[1, :], S[2, :])
            cost, _ = problem.casadi_path_cost(S_abs, head[0:2] + ell * goal)
        g = [ca.vertcat(*dyn)]
        if dphi_max is not None:
            g.append(phi[0] - head[5])
            if H > 1:
                g.append(phi[1:] - phi[:-1])
        self.n_dyn = 3 * H
        self.nlp = {"x": ca.vertcat(phi, ca.vec(Xi)), "p": params, "f": cost, "g": ca.vertcat(*g)}
        self.n_g = int(self.nlp["g"].numel())
        tab = problem.map.table
        self._breaks = (np.asarray(tab.bx, dtype=float), np.asarray(tab.by, dtype=float))
        # bound templates: turns, then [x, y, theta] per stage (positions set per call, heading free)
        self._lbx = np.concatenate([np.full(H, -phi_max), np.full(3 * H, -np.inf)])
        self._ubx = np.concatenate([np.full(H, phi_max), np.full(3 * H, np.inf)])
        self._solvers: dict[bool, casadi.Function] = {}
        self.solver(False)

    def solver(self, warm: bool) -> casadi.Function:
        """Return the IPOPT solver (cold or warm-start options), built on first use."""
        s = self._solvers.get(warm)
        if s is None:
            import casadi as ca

            s = ca.nlpsol("nlp_warm" if warm else "nlp", "ipopt", self.nlp, self.ipopt.casadi_options(warm))
            self._solvers[warm] = s
        return s

    def context(self, pose: NDArray[np.float64], goal: NDArray[np.float64], phi_prev: float | None) -> _Context:
        prob = self.problem
        H = self.H
        ell = self.ell
        o = pose[:2]
        head = np.array([o[0], o[1], pose[2], (goal[0] - o[0]) / ell, (goal[1] - o[1]) / ell,
                         0.0 if phi_prev is None else phi_prev])
        p = np.concatenate([head, *[f.parameters(o, o, ell) for f in self.fields]])
        (xa, xb), (ya, yb) = prob.inner_bounds
        lo = np.array([(xa - o[0]) / ell, (ya - o[1]) / ell])
        hi = np.array([(xb - o[0]) / ell, (yb - o[1]) / ell])
        # stay clear of the bounds by more than IPOPT's bound relaxation and the constraint tolerance
        lo = lo + 1e-6 * np.maximum(1.0, np.abs(lo))
        hi = hi - 1e-6 * np.maximum(1.0, np.abs(hi))
        lbx = self._lbx.copy()
        ubx = self._ubx.copy()
        lbx[H::3], lbx[H + 1 :: 3] = lo[0], lo[1]
        ubx[H::3], ubx[H + 1 :: 3] = hi[0], hi[1]
        lbg = np.zeros(self.n_g)
        ubg = np.zeros(self.n_g)
        if self.dphi_max is not None:
            lbg[self.n_dyn :] = -self.dphi_max
            ubg[self.n_dyn :] = self.dphi_max
            if phi_prev is None:
                lbg[self.n_dyn] = -np.inf
                ubg[self.n_dyn] = np.inf
        return _Context(p, lbx, ubx, lbg, ubg)

    def guess(self, pose: NDArray[np.float64], phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """Primal point from turns: the states rolled out from the planning pose."""
        th = pose[2] + np.concatenate([[0.0], np.cumsum(phi)])
        xs = np.cumsum(np.cos(th[:-1]))
        ys = np.cumsum(np.sin(th[:-1]))
        X = np.stack([xs, ys, th[1:]], axis=0)
        return np.concatenate([phi, X.ravel(order="F")])

    def shift(self, s: _Solve) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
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
            lam_g = np.concatenate([lam_g, sh(s.lam_g[self.n_dyn :])])
        return phi, lam_x, lam_g

    def pin_kink(
        self, ctx: _Context, pose: NDArray[np.float64], w: NDArray[np.float64], reach: float
    ) -> _Context | None:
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
            k = np.clip(np.searchsorted(b, pos), 1, b.size - 1)
            left = b[k - 1]
            right = b[k]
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
        return _Context(ctx.p, lbx, ubx, ctx.lbg, ctx.ubg)

    def solve(
        self, ctx: _Context, w0: NDArray[np.float64], lam_x0: NDArray[np.float64] | None = None,
        lam_g0: NDArray[np.float64] | None = None,
    ) -> _Solve:
        warm = lam_x0 is not None and lam_g0 is not None
        solver = self.solver(warm)
        args: dict[str, Any] = {"x0": w0, "p": ctx.p, "lbx": ctx.lbx, "ubx": ctx.ubx, "lbg": ctx.lbg, "ubg": ctx.ubg}
        if warm:
            args["lam_x0"] = lam_x0
            args["lam_g0"] = lam_g0
        t0 = time.perf_counter()
        try:
            sol = solver(**args)
            stats = solver.stats()
            status = str(stats.get("return_status", "unknown"))
            iters = int(stats.get("iter_count", 0))
            w = np.asarray(sol["x"], dtype=float).ravel()
            lam_x = np.asarray(sol["lam_x"], dtype=float).ravel()
            lam_g = np.asarray(sol["lam_g"], dtype=float).ravel()
            f = float(sol["f"])
        except Exception as exc:  # a solver failure is a status, never an exception
            status = f"Exception: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            iters = 0
            w = np.full(w0.size, np.nan)
            lam_x = np.zeros(w0.size)
            lam_g = np.zeros(self.n_g)
            f = math.nan
        wall = time.perf_counter() - t0
        return _Solve(w[: self.H].copy(), w, lam_x, lam_g, status, iters, f, wall)


# --------------------------------------------------------------------------- planner


@dataclass(frozen=True)
class _Candidate:
    omega: NDArray[np.float64]
    states: NDArray[np.float64]
    cost: float
    terms: Mapping[str, float]
    source: str

    @property
    def feasible(self) -> bool:
        return math.isfinite(self.cost)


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
        with goal pursuit. ``None``: the problem's horizon, at most 6 (DP cost
        grows as ``|A|^H``). With ``dp_horizon >= horizon`` the ``"dp"`` plan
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

    Notes
    -----
    ``Plan.cost`` and ``Plan.terms`` are the numpy horizon cost of the
    returned yaw rates (the cost the DP planner reports), ``Plan.states`` their
    noise-free rollout. ``Plan.info`` holds ``dt``, ``init``, ``backend``,
    ``hessian``, ``source`` (``"nlp"``; ``"dp_seed"`` or ``"guess"`` when the
    start was better than IPOPT's solution or served as fallback; ``"shift"``
    or ``"dp"`` for the other fallbacks), ``pinned`` (coordinates pinned on cell edges),
    ``ipopt_status`` (of the best or last solve), ``iterations`` (summed over
    the solves of the call), ``solves``, ``solver_time`` (s), ``warm``,
    ``failures`` (failed calls in a row), ``nlp_cost`` (the NLP's cost of its
    own solution, or NaN), ``goal_distance`` (m), ``information_level`` and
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
    ) -> None:
        if not isinstance(problem, GuidanceProblem):
            raise InvalidInputError(f"problem must be a GuidanceProblem, got {type(problem).__name__}")
        self.problem = problem
        self.init = _choice("init", init, INITS)
        self.backend = _choice("backend", backend, BACKENDS)
        dt = problem.vehicle.dt
        rate = _positive("max_rate_deg", max_rate_deg, allow_none=True)
        self.max_rate_deg = 45.0 / dt if rate is None else rate
        self.max_rate_change_deg = _positive("max_rate_change_deg", max_rate_change_deg, allow_none=True)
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
            self.dp_horizon = min(int(problem.horizon), 6)
        else:
            self.dp_horizon = min(_count("dp_horizon", dp_horizon, 1), int(problem.horizon))
        self.max_failures = _count("max_failures", max_failures, 1)
        self.kink_rounds = _count("kink_rounds", kink_rounds, 0)
        r = _positive("kink_reach", kink_reach)
        if r is None or r >= 0.5:
            raise InvalidInputError(f"kink_reach must be in (0, 0.5) cell widths, got {kink_reach!r}")
        self.kink_reach = r
        if isinstance(high_info_level, bool) or not isinstance(high_info_level, (int, float)) or not math.isfinite(
            high_info_level
        ):
            raise InvalidInputError(f"high_info_level must be a finite number, got {high_info_level!r}")
        self.high_info_level = float(high_info_level)
        rad = math.radians(self.max_rate_deg)
        drad = None if self.max_rate_change_deg is None else math.radians(self.max_rate_change_deg)
        self._tr = _Transcription(
            problem, self.backend, rad * dt, None if drad is None else drad * dt, self.ipopt
        )
        self._dp: DPPlanner | None = None
        self._pad_problem: GuidanceProblem | None = None
        self._warm: _Solve | None = None
        self._last: NDArray[np.float64] | None = None
        self._failures = 0

    def _actions(self, name: str, actions: Sequence[float] | None) -> tuple[float, ...]:
        if actions is None:
            return tuple(self.max_rate_deg * t for t in _DEFAULT_TURNS)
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
        self, pose: ArrayLike, omega: ArrayLike, goal: ArrayLike | None = None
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

        Returns
        -------
        dict
            Keyword arguments of the ``casadi.nlpsol`` function built on :attr:`nlp`.
        """
        x = np.asarray(pose, dtype=float).reshape(3)
        g = self.problem.goal_for(goal)
        ctx = self._tr.context(x, g, None)
        phi = np.asarray(omega, dtype=float).reshape(self._tr.H) * self.problem.vehicle.dt
        return {"x0": self._tr.guess(x, phi), "p": ctx.p, "lbx": ctx.lbx, "ubx": ctx.ubx, "lbg": ctx.lbg,
                "ubg": ctx.ubg}

    # ------------------------------------------------------------------ helpers
    def _rollout(self, pose: NDArray[np.float64], omega: NDArray[np.float64]) -> NDArray[np.float64]:
        """States along yaw rates ``(H,)`` or a batch ``(B, H)``: the arithmetic of ``Unicycle.step``.

        Cumulative sums add the same terms in the same order as stepping, so the
        states equal :meth:`Unicycle.rollout`'s.
        """
        veh = self.problem.vehicle
        om = np.atleast_2d(omega)
        b, h = om.shape
        th = np.empty((b, h + 1))
        th[:, 0] = pose[2]
        th[:, 1:] = om * veh.dt
        th = np.cumsum(th, axis=1)
        out = np.empty((b, h + 1, 3))
        for c, fn in ((0, np.cos), (1, np.sin)):
            inc = np.empty((b, h + 1))
            inc[:, 0] = pose[c]
            inc[:, 1:] = veh.speed * fn(th[:, :-1]) * veh.dt
            out[:, :, c] = np.cumsum(inc, axis=1)
        out[:, :, 2] = th
        return out[0] if np.ndim(omega) == 1 else out

    def _candidate(
        self, pose: NDArray[np.float64], omega: NDArray[np.float64], goal: NDArray[np.float64], source: str
    ) -> _Candidate:
        states = self._rollout(pose, omega)
        cost, terms = self.problem.path_cost(states[None], goal)
        return _Candidate(omega, states, float(cost[0]), {k: float(v[0]) for k, v in terms.items()}, source)

    def _pursuit(self, pose: NDArray[np.float64], n: int, goal: NDArray[np.float64]) -> NDArray[np.float64]:
        """Yaw rates of ``n`` steps of saturated goal pursuit (toward the map centre near the edge)."""
        prob = self.problem
        veh = prob.vehicle
        rmax = math.radians(self.max_rate_deg)
        (bx0, bx1), (by0, by1) = prob.map.bounds
        (ix0, ix1), (iy0, iy1) = prob.inner_bounds
        cx, cy = 0.5 * (bx0 + bx1), 0.5 * (by0 + by1)
        gx, gy = float(goal[0]), float(goal[1])
        look = 2.0 * veh.step_length
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        om = np.empty(n)
        for k in range(n):
            # (a guess only: the bounding box less the margin, masks ignored)
            ax, ay = x + look * math.cos(th), y + look * math.sin(th)
            tx, ty = (gx, gy) if (ix0 <= ax <= ix1 and iy0 <= ay <= iy1) else (cx, cy)
            err = (math.atan2(ty - y, tx - x) - th + math.pi) % (2.0 * math.pi) - math.pi
            w = min(max(err / veh.dt, -rmax), rmax)
            om[k] = w
            x += veh.speed * math.cos(th) * veh.dt
            y += veh.speed * math.sin(th) * veh.dt
            th += w * veh.dt
        return om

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
        plan = dp.plan(pose, goal=goal)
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

    def _shifted_last(self, pose: NDArray[np.float64], goal: NDArray[np.float64]) -> _Candidate | None:
        if self._last is None:
            return None
        om = np.concatenate([self._last[1:], self._last[-1:]])
        return self._candidate(pose, om, goal, "shift")

    def _solve(
        self, ctx: _Context, pose: NDArray[np.float64], w0: NDArray[np.float64],
        lam_x0: NDArray[np.float64] | None, lam_g0: NDArray[np.float64] | None,
    ) -> tuple[_Solve, int, int, float]:
        """One IPOPT solve; if it cycles at a kink, pin coordinates onto cell edges and solve again."""
        tr = self._tr
        s = tr.solve(ctx, w0, lam_x0, lam_g0)
        iters, wall = s.iterations, s.wall
        c = ctx
        pinned = 0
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
        if pinned and s.success:
            # the pins are not bounds of the next problem: forget their multipliers
            lam_x = np.where((c.lbx == c.ubx) & (ctx.lbx != ctx.ubx), 0.0, s.lam_x)
            s = dataclasses.replace(s, lam_x=lam_x)
        return s, pinned, iters, wall

    def _starts(
        self, pose: NDArray[np.float64], goal: NDArray[np.float64]
    ) -> tuple[list[tuple[NDArray[np.float64], Any, Any]], _Candidate | None, Plan | None, _Candidate | None]:
        """Return the starts ``(turns, lam_x0, lam_g0)``, the seed, the DP plan and a backup start.

        The seed is what the plan falls back to when IPOPT does worse (the DP
        plan, or the best cheap guess); the backup is solved from (cold) when
        the warm start ends worse than it.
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
        states = self._rollout(pose, om)
        costs, terms = self.problem.path_cost(states, goal)
        k = int(np.argmin(costs)) if np.any(np.isfinite(costs)) else 0
        guess = _Candidate(om[k], states[k], float(costs[k]), {n: float(v[k]) for n, v in terms.items()}, "guess")
        if self._warm is None:
            return [(om[k] * dt, None, None)], guess, None, None
        return [tr.shift(self._warm)], guess, None, guess

    def _fallback(
        self, pose: NDArray[np.float64], goal: NDArray[np.float64], seed: _Candidate | None, have_dp: bool
    ) -> tuple[_Candidate, PlanStatus]:
        """Pick the cheapest of the DP seed, the shifted previous plan and (if needed) a DP plan."""
        pool = [c for c in (seed, self._shifted_last(pose, goal)) if c is not None]
        dp_cand: _Candidate | None = seed if have_dp else None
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
            Goal override, metres (a parameter of the NLP: no rebuild).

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
        # (isinstance on the runtime-checkable Belief protocol is slow: common types first)
        if isinstance(belief, (np.ndarray, list, tuple)):
            pose = np.asarray(belief, dtype=float).reshape(-1)
        elif isinstance(belief, ParticleBelief):
            pose = np.asarray(belief.mean, dtype=float).reshape(-1)
        else:
            pose = np.asarray(as_belief(belief).mean, dtype=float).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise InvalidInputError(f"belief must be a Belief or a finite pose [x, y, theta], got {belief!r}")
        tr = self._tr
        phi_prev = None if self._last is None else float(self._last[0] * veh.dt)
        ctx = tr.context(pose, g, phi_prev)

        starts, seed, dp_plan, backup = self._starts(pose, g)
        warm = starts[0][1] is not None
        best: _Candidate | None = None
        best_solve: _Solve | None = None
        last: _Solve | None = None
        iters = 0
        solver_time = 0.0
        best_pinned = 0
        n_solves = 0
        pending = list(starts)
        while pending:
            phi0, lam_x0, lam_g0 = pending.pop(0)
            s, pinned, n_it, wall = self._solve(ctx, pose, tr.guess(pose, phi0), lam_x0, lam_g0)
            n_solves += 1
            last = s
            iters += n_it
            solver_time += wall
            if s.success:
                cand = self._candidate(pose, s.phi / veh.dt, g, "nlp")
                if cand.feasible and (best is None or cand.cost < best.cost):
                    best, best_solve, best_pinned = cand, s, pinned
            if not pending and backup is not None and (best is None or best.cost > backup.cost):
                # the warm start ended worse than a cheap guess: solve cold from that guess too
                pending.append((backup.omega * veh.dt, None, None))
                backup = None
        report = best_solve if best_solve is not None else last
        ipopt_status = "not solved" if report is None else report.status
        nlp_cost = report.objective if (report is not None and report.success) else math.nan

        if best is not None and best_solve is not None:
            self._failures = 0
            self._warm = best_solve
            optimal = best_solve.status == SUCCESS_STATUSES[0] and best_pinned == 0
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
                "failures": self._failures,
                "nlp_cost": nlp_cost,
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


# --------------------------------------------------------------------------- derivative check


@dataclass(frozen=True)
class DerivativeCheck:
    """Result of IPOPT's derivative checker on a planner's NLP.

    Parameters
    ----------
    errors : int
        Entries the checker flagged (0: none).
    order : str
        ``"first-order"`` or ``"second-order"``.
    output : str
        IPOPT's output of the check.
    """

    errors: int
    order: str
    output: str

    @property
    def ok(self) -> bool:
        """Whether no error was reported."""
        return self.errors == 0


def check_derivatives(
    planner: NLPPlanner,
    belief: Belief | ArrayLike,
    goal: ArrayLike | None = None,
    order: str = "second-order",
    tol: float = 1e-3,
    perturbation: float = 1e-7,
) -> DerivativeCheck:
    """Run IPOPT's derivative checker (finite differences) on a planner's NLP.

    The check runs at the goal-pursuit guess from the belief mean, with the
    planner's transcription and options plus ``derivative_test``; nothing is
    printed (IPOPT writes to a temporary file that is read back).

    Parameters
    ----------
    planner : NLPPlanner
        The planner.
    belief : Belief or array_like, shape (3,)
        Where to check.
    goal : array_like, shape (2,), optional
        Goal override, metres.
    order : str
        ``"first-order"`` (gradient and Jacobian) or ``"second-order"`` (also
        the Hessian; needs ``hessian="exact"``).
    tol : float
        Relative tolerance of the checker (``derivative_test_tol``).
    perturbation : float
        Relative finite-difference step (``derivative_test_perturbation``).

    Notes
    -----
    IPOPT's own defaults (``tol = 1e-4``, ``perturbation = 1e-8``) flag
    correct entries below about 1e-4: forward differences of an objective of
    size 10 carry a round-off of about 1e-7. The defaults here (1e-3, 1e-7)
    still flag any real mistake, which gives errors of order one.

    Returns
    -------
    DerivativeCheck
        The number of flagged entries and IPOPT's text.
    """
    import casadi as ca

    if not isinstance(planner, NLPPlanner):
        raise InvalidInputError(f"planner must be an NLPPlanner, got {type(planner).__name__}")
    _choice("order", order, ("first-order", "second-order"))
    if order == "second-order" and planner.ipopt.hessian != "exact":
        raise InvalidInputError("a second-order derivative check needs IpoptOptions(hessian='exact')")
    _positive("tol", tol)
    _positive("perturbation", perturbation)
    pose = np.asarray(as_belief(belief).mean, dtype=float).reshape(3)
    g = planner.problem.goal_for(goal)
    om = planner._pursuit(pose, planner.problem.horizon, g)
    args = planner.nlp_arguments(pose, om, g)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ipopt.out"
        opts = planner.ipopt.casadi_options(False)
        opts.update({
            "ipopt.derivative_test": order,
            "ipopt.derivative_test_tol": float(tol),
            "ipopt.derivative_test_perturbation": float(perturbation),
            "ipopt.max_iter": 0,
            "ipopt.output_file": str(out),
            "ipopt.file_print_level": 5,
        })
        solver = ca.nlpsol("derivative_check", "ipopt", planner.nlp, opts)
        solver(**args)
        text = out.read_text() if out.exists() else ""
    m = re.search(r"Derivative checker detected (\d+) error", text)
    if m:
        errors = int(m.group(1))
    elif "No errors detected by derivative checker" in text:
        errors = 0
    else:
        errors = -1
    if errors < 0:
        raise SolverError("IPOPT's derivative checker produced no verdict; output:\n" + text[-2000:])
    return DerivativeCheck(errors, order, text)
