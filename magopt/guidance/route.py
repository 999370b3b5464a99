"""The information along the rest of the way: the cost-to-go field of ``goal_term="route"``.

With ``goal_term="cost_to_go"`` every step after the horizon is priced at the
map's median information (``1 + I = 1`` per step of the distance left). Beyond
a short horizon that is blind: on ``gaussian`` at H = 8 (0.4 m of look-ahead on
a 10 m map) the planner cannot see which side of the central peak the rest of
the way is informative on. ``"route"`` prices the rest of the way at the
information of the best route from the horizon's end to the goal disk.

The field is a shortest-path value over a coarse lattice of the problem's
feasible region (:data:`ROUTE_NODES` nodes along its longer side, 16
neighbours per node, edges between feasible nodes only, so the route goes
around masked cells). An edge of length ``L`` costs what the stages of the
horizon cost per step, ``(L / l) (W_goal + W_obs (1 + I))`` with ``I`` the
squashed, standardised metric at the edge's midpoint, heading along the edge
(``l = V dt``; with ``squash=False`` ``I`` is clipped at -1, so no edge costs
less than ``W_goal L / l``; for ``metric="belief_trace"``, whose covariance terms
belong to a path and a belief, ``I`` is the squashed per-pose level
:meth:`~magopt.guidance.problem.GuidanceProblem.information_level`, the part of its
stage term that a pose alone decides).
Solved twice from the goal disk with scipy's Dijkstra, with that
``I`` (``V_I``) and with ``I = 0`` (``V_0``, the lattice's own distance), the field
is::

    E(x) = (V_I(x) - V_0(x)) / W_obs          (dimensionless, steps of I)

so the lattice's direction bias cancels, ``E = 0`` wherever the map sits at
its median, and ``W_goal D(x) / l + W_obs (D(x) / l + E(x))`` is the mission's
cost from ``x``. A path's goal term gains ``W_obs (E(x_H) - E(x_0))``
(:func:`magopt.guidance.numpy_cost.goal_cost`).

The node values are interpolated by the map's own cubic spline
(:class:`~magopt.maps.grid.MagneticMap`, FITPACK, interpolating): the numpy
face and the compiled DP read its bicubic table, the CasADi face is
``casadi.interpolant(..., "bspline")`` of the same nodes, which is the same
spline (equal to 1e-11). For the DP's branch and bound, :meth:`RouteField.lower`
bounds it from below around each cell (Bernstein coefficients of the cell's
bicubic on sub-cells: the convex hull property), and with weights the rest
of the way's cost, the distance and ``E`` together.

Examples
--------
>>> import magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(speed=0.05), goal=(2.0, 2.5),
...                           goal_term="route")
>>> f = field(prob)
>>> f.values.shape[0] == ROUTE_NODES, abs(float(f(prob.goal_xy[None, :])[0])) < 0.01
(True, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError

if TYPE_CHECKING:
    import casadi

    from magopt.guidance.problem import GuidanceProblem
    from magopt.maps.grid import MagneticMap

__all__ = [
    "CACHE_GOALS", "ROUTE_NODES", "SUBCELLS", "RouteField", "build", "field", "path_term",
    "uses_route",
]

#: Lattice nodes along the longer side of the feasible region (the other side in proportion, at least 8).
ROUTE_NODES: int = 129
#: Fields kept per problem (one per goal; a new goal beyond this drops the oldest).
CACHE_GOALS: int = 4
# lattice neighbours (one of each +- pair: the graph is undirected): 16-connected, at most 2.7 % longer
# than the Euclidean distance in any direction (the bias cancels in V_I - V_0)
_STEPS = ((1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1))


#: Sub-cells per axis of the bounds of :meth:`RouteField.lower` (Bernstein coefficients on each).
SUBCELLS: int = 4
# power basis -> Bernstein basis of a cubic on [0, 1]: b_k = sum_{a <= k} C(k, a) / C(3, a) p_a
_BERNSTEIN = np.array([[math.comb(k, a) / math.comb(3, a) if a <= k else 0.0 for a in range(4)] for k in range(4)])


def _restrict(lo: float, width: float) -> NDArray[np.float64]:
    """Return the (4, 4) map from the power coefficients of a cubic ``p(u)`` to those of ``p(lo + width s)``."""
    return np.array([[math.comb(a, m) * lo ** (a - m) * width**m if m <= a else 0.0 for a in range(4)]
                     for m in range(4)])


@dataclass(frozen=True, eq=False)
class RouteField:
    """The route field ``E`` of one problem and goal (see the module notes).

    Parameters
    ----------
    goal : ndarray, shape (2,)
        The goal, metres.
    x, y : ndarray, shape (nx,), (ny,)
        Lattice nodes, metres (the problem's inner bounds).
    values : ndarray, shape (nx, ny)
        ``E`` at the nodes (dimensionless, steps of ``I``); 0 at nodes no
        route reaches.
    spline : MagneticMap
        The interpolating cubic spline of ``values`` (its bicubic table is the numpy and compiled face).
    """

    goal: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    values: NDArray[np.float64]
    spline: MagneticMap

    @property
    def bounds(self) -> NDArray[np.float64]:
        """``[x0, x1, y0, y1]``: the lattice's box, where positions are clamped, metres."""
        return np.array([self.x[0], self.x[-1], self.y[0], self.y[-1]])

    def lower(
        self, steps: int, step_length: float, w_to_go: float = 0.0, w_route: float = 1.0
    ) -> NDArray[np.float64]:
        """Lower bounds of ``C(p) = w_to_go |p - g| / l + w_route E(p)`` near each cell of the spline's table.

        The default weights bound ``E`` itself; ``w_to_go = W_goal + W_obs``
        and ``w_route = W_obs`` bound the rest of the way's cost, which is
        tighter than bounding its two terms apart (no path both heads
        straight for the goal and takes the route's lowest ``E`` within
        reach). On a cell, ``|p - g|`` is at least the goal's distance to the
        cell's rectangle, and the spline, a bicubic there, at least the
        Bernstein coefficients of :meth:`_cell_min`; a minimum filter widens
        that to every point within ``r`` steps.

        Parameters
        ----------
        steps : int
            Largest ``r``.
        step_length : float
            ``l``, metres.
        w_to_go, w_route : float
            The weights of the distance (per step) and of ``E`` (>= 0).

        Returns
        -------
        ndarray, shape (steps + 1, ncx, ncy)
            ``out[r, i, j] <= C(p)`` for every ``p`` within ``r l`` of cell ``(i, j)``
            (cells of :attr:`spline`'s ``table.bx``, ``table.by``).
        """
        base = w_route * self._cell_min()
        if w_to_go != 0.0:
            t = self.spline.table
            bx, by = np.asarray(t.bx), np.asarray(t.by)
            gx, gy = float(self.goal[0]), float(self.goal[1])
            dx = np.maximum(np.maximum(bx[:-1] - gx, gx - bx[1:]), 0.0)
            dy = np.maximum(np.maximum(by[:-1] - gy, gy - by[1:]), 0.0)
            base = base + w_to_go * np.hypot(dx[:, None], dy[None, :]) / step_length
        return self._widen(base, steps, step_length)

    def _cell_min(self) -> NDArray[np.float64]:
        """Lower bounds of ``E`` on each cell: Bernstein coefficients of the cell's bicubic on sub-cells.

        On ``[0, 1]`` a cubic lies within the convex hull of its Bernstein
        coefficients, and the hull closes in on it as the interval shrinks
        (the gap falls with the square of its width): each cell is split into
        :data:`SUBCELLS` x :data:`SUBCELLS` parts and the smallest coefficient
        over the parts is the cell's bound.
        """
        out = self.__dict__.get("_cell_bounds")
        if out is None:
            coef = np.asarray(self.spline.table.coef)  # (ncx, ncy, 4, 4), power basis on [0, 1]^2
            out = np.full(coef.shape[:2], np.inf)
            for lo in np.arange(SUBCELLS) / SUBCELLS:
                tx = _BERNSTEIN @ _restrict(lo, 1.0 / SUBCELLS)
                for lo_y in np.arange(SUBCELLS) / SUBCELLS:
                    ty = _BERNSTEIN @ _restrict(lo_y, 1.0 / SUBCELLS)
                    b = np.einsum("ka,ijab,lb->ijkl", tx, coef, ty, optimize=True)
                    out = np.minimum(out, b.min(axis=(2, 3)))
            object.__setattr__(self, "_cell_bounds", out)  # a cache, as _casadi: not a field
        return np.asarray(out)

    def _widen(self, cell: NDArray[np.float64], steps: int, step_length: float) -> NDArray[np.float64]:
        """``out[r]``: the minimum of ``cell`` over every cell within ``r`` steps."""
        from scipy.ndimage import minimum_filter

        t = self.spline.table
        wx, wy = float(np.min(np.diff(t.bx))), float(np.min(np.diff(t.by)))
        out = np.empty((steps + 1, *cell.shape))
        for r in range(steps + 1):
            kx, ky = math.ceil(r * step_length / wx), math.ceil(r * step_length / wy)
            out[r] = minimum_filter(cell, size=(2 * kx + 1, 2 * ky + 1), mode="nearest")
        return out

    def __call__(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Evaluate ``E`` (numpy face), positions clamped to the lattice.

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Positions, metres.

        Returns
        -------
        ndarray, shape (...)
            Dimensionless.
        """
        p = np.asarray(xy, dtype=float)
        if p.shape[-1:] != (2,):
            raise InvalidInputError(f"xy must have shape (..., 2), got {p.shape}")
        q = p.reshape(-1, 2)
        # clamped into the lattice's box, which is the spline's: its table directly (no outside checks to make)
        qx = np.minimum(np.maximum(q[:, 0], self.x[0]), self.x[-1])
        qy = np.minimum(np.maximum(q[:, 1], self.y[0]), self.y[-1])
        return np.asarray(self.spline.table.evaluate(qx, qy, 0)[0], dtype=float).reshape(p.shape[:-1])

    def casadi(self) -> casadi.Function:
        """Return ``E(p)`` as a CasADi function of a 2-vector (SX and MX), the same spline as the numpy face.

        Returns
        -------
        casadi.Function
            Built once and cached.
        """
        fn = self.__dict__.get("_casadi")
        if fn is None:
            import casadi as ca

            fn = ca.interpolant("route", "bspline", [self.x.tolist(), self.y.tolist()],
                                self.values.ravel(order="F").tolist())
            object.__setattr__(self, "_casadi", fn)  # a cache: not a field of the frozen dataclass
        return fn


def build(problem: GuidanceProblem, goal: ArrayLike | None = None) -> RouteField:
    """Compute the route field of a problem (see the module notes); :func:`field` caches it.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation (normalised, with ``w_obs > 0``).
    goal : array_like, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    RouteField
        The field.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    from magopt.maps.grid import MagneticMap

    if not problem.normalize or float(problem.w_obs) <= 0.0:
        raise InvalidInputError("the route field needs normalize=True and w_obs > 0")
    g = problem.goal_for(goal)
    (x0, x1), (y0, y1) = problem.inner_bounds
    long_side = max(x1 - x0, y1 - y0)
    nx = max(8, round((ROUTE_NODES - 1) * (x1 - x0) / long_side) + 1)
    ny = max(8, round((ROUTE_NODES - 1) * (y1 - y0) / long_side) + 1)
    xs = np.linspace(x0, x1, nx)
    ys = np.linspace(y0, y1, ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    ok = problem.inside(np.column_stack([X.ravel(), Y.ravel()])).reshape(nx, ny)
    nz = problem.normalization
    ell = nz.step_length
    wg, wo = float(problem.w_goal), float(problem.w_obs)
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, lens, infos = [], [], [], []
    for di, dj in _STEPS:
        sa = (slice(0, nx - di), slice(max(0, -dj), ny - max(0, dj)))
        sb = (slice(di, nx), slice(max(0, dj), ny - max(0, -dj)))
        keep = ok[sa] & ok[sb]
        xa, ya, xb, yb = X[sa][keep], Y[sa][keep], X[sb][keep], Y[sb][keep]
        mid = np.column_stack([0.5 * (xa + xb), 0.5 * (ya + yb), np.arctan2(yb - ya, xb - xa)])
        keep_mid = problem.inside(mid[:, :2])
        if problem.metric == "belief_trace":  # a path metric without lattice statistics: the per-pose level
            z = problem.information_level(mid[keep_mid])
        else:
            z = (problem.metric_values(mid[keep_mid]) - nz.info_center) / nz.info_scale
        rows.append(idx[sa][keep][keep_mid])
        cols.append(idx[sb][keep][keep_mid])
        lens.append(np.hypot(xb - xa, yb - ya)[keep_mid] / ell)
        # 1 + I >= 0 is the premise of the cost to go (squashed I lies in (-1, 1)): clipped for squash=False
        infos.append(np.maximum(problem.squash_term(z), -1.0))
    r, c, length, info = (np.concatenate(v) for v in (rows, cols, lens, infos))
    n = nx * ny
    d = np.hypot(X - g[0], Y - g[1]).ravel()
    src = np.flatnonzero((d <= float(problem.goal_radius)) & ok.ravel())  # type: ignore[arg-type]
    if src.size == 0:
        src = np.array([int(np.argmin(np.where(ok.ravel(), d, np.inf)))])
    values = []
    # (a floor keeps zero-cost edges, W_goal = 0 at I = -1, edges for scipy)
    for cost in (length * np.maximum(wg + wo * (1.0 + info), 1e-9), length * (wg + wo)):
        graph = coo_matrix((cost, (r, c)), shape=(n, n)).tocsr()
        values.append(dijkstra(graph, directed=False, indices=src, min_only=True))
    reached = np.isfinite(values[0]) & np.isfinite(values[1])
    flat = np.zeros(n)
    flat[reached] = (values[0][reached] - values[1][reached]) / wo
    e = flat.reshape(nx, ny)
    spline = MagneticMap(xs, ys, e.T, units="1")
    return RouteField(goal=g, x=xs, y=ys, values=e, spline=spline)


def field(problem: GuidanceProblem, goal: ArrayLike | None = None) -> RouteField:
    """Return the problem's route field for a goal, computed once per problem and goal.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    goal : array_like, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    RouteField
        The field (cached on the problem: its last :data:`CACHE_GOALS` goals).
    """
    g = problem.goal_for(goal)
    key = (float(g[0]), float(g[1]))
    # a frozen dataclass still has an instance __dict__ (as cached_property uses): the cache lives there,
    # so it goes with the problem (with_weights and with_ copies start empty: the field depends on weights)
    cache: dict[tuple[float, float], RouteField] = problem.__dict__.setdefault("_route_fields", {})
    hit = cache.get(key)
    if hit is None:
        hit = build(problem, g)
        if len(cache) >= CACHE_GOALS:
            cache.pop(next(iter(cache)))
        cache[key] = hit
    return hit


def path_term(
    problem: GuidanceProblem, states: NDArray[np.float64], goal: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Return ``W_obs (E(x_n) - E(x_0))`` of paths ``(B, n + 1, 3)``, 0 unless the problem uses the route term.

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.
    states : ndarray, shape (B, n + 1, 3)
        Paths, metres and radians.
    goal : array_like, shape (2,), optional
        Goal override, metres.

    Returns
    -------
    ndarray, shape (B,)
        Dimensionless.
    """
    if not uses_route(problem):
        return np.zeros(states.shape[0])
    e = field(problem, goal)(states[:, [-1, 0], :2])  # (B, 2): both ends in one call
    return float(problem.w_obs) * (e[:, 0] - e[:, 1])


def uses_route(problem: GuidanceProblem) -> bool:
    """Whether the problem's goal term carries the route field (``goal_term="route"``, normalised, ``w_obs > 0``).

    Parameters
    ----------
    problem : GuidanceProblem
        The formulation.

    Returns
    -------
    bool
        ``True`` when :func:`path_term` is not zero.
    """
    return bool(problem.normalize and problem.goal_term == "route" and float(problem.w_obs) > 0.0 and math.isfinite(
        float(problem.w_obs)))
