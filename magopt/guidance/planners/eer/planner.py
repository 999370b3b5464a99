"""The EER planner: minimise ``goal_cost + W_obs * sum of standardised EER terms`` over the horizon.

See :mod:`magopt.guidance.planners.eer` for the arcs, beliefs, quadrature,
the cost (the problem's goal term, the standardised information term), the
multi-step search and the high-information rule.

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5))
>>> plan = EERPlanner(prob).plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.omega.shape, isinstance(plan.high_information, bool)
((5,), True)
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate as v
from magopt.errors import InvalidInputError, WorkBudgetError
from magopt.estimation.belief import Belief, ParticleBelief, as_belief
from magopt.estimation.grid_belief import GridBelief, as_cell, discrete_gaussian
from magopt.estimation.vehicle import wrap_angle
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.planners.eer._grid import kernel_symmetric
from magopt.guidance.planners.eer._model import (
    Setup,
    info_statistics,
    lattice_gradients,
    lattice_squares,
    split_horizon,
)
from magopt.guidance.planners.eer._nodes import GridNode, Node, node_from_belief
from magopt.guidance.planners.eer.arcs import ARC_KINDS, Arcs, arc_omegas, make_arcs
from magopt.guidance.planners.eer.quadrature import hist_entropy, quadrature
from magopt.guidance.planners.eer.search import search
from magopt.guidance.planners.steering import nearest_to_centre
from magopt.guidance.problem import GuidanceProblem

__all__ = ["BELIEF_MODES", "EERPlanner"]

#: Per-level arcs, diffusion kernels (x, y), reading noise (nT), summed information stage weights,
#: whether each kernel is symmetric (scipy's branch, :func:`~magopt.guidance.planners.eer._grid.kernel_symmetric`)
#: and the goal stage weights of the path from the root to the level's end.
_Consts = tuple[list[Arcs], list[tuple[NDArray[np.float64], NDArray[np.float64]]], list[float], list[float],
                list[tuple[bool, bool]], list[NDArray[np.float64]]]

#: Allowed ``belief`` values of :class:`EERPlanner`.
BELIEF_MODES: tuple[str, ...] = ("grid", "particles")


class EERPlanner(Planner):
    """Expected-entropy-reduction look-ahead on grid or particle beliefs, a transcription of the problem.

    The look-ahead is ``problem.horizon`` steps, split into ``depth`` arcs
    (decision points of the expectimax); the cost is the problem's goal term
    plus ``W_obs`` times the standardised information term, on the scale of
    DP's and the NLP's cost (see the module notes).

    Parameters
    ----------
    problem : GuidanceProblem
        Map, vehicle, goal, weights (``w_obs``, ``w_goal``), ``horizon`` (the
        look-ahead, steps), ``sigma`` (nT), margin and ``normalize``.
    actions_deg : sequence of float
        Candidate yaw rates, deg/s. Paper: ``[-40, -20, 0, 20, 40]``.
    belief : {"grid", "particles"}
        The belief representation the expectation is computed on.
    depth : int
        Arcs the horizon is split into (``1 <= depth <= horizon``; lengths
        differ by at most one step, :func:`~magopt.guidance.planners.eer._model.split_horizon`);
        1 is the paper's one-decision policy. The work grows as
        ``(A * beam * branches)^(depth - 1)`` nodes, not with the horizon.
    arc : {"turn", "hold"}
        Rotate-then-translate (default) or hold the yaw rate over the arc.
    cell : float, optional
        Histogram cell side, metres; default the larger map spacing (the
        cell the particle filter's entropy uses). A grid belief passed to
        :meth:`plan` keeps its own cells.
    window : int or (int, int)
        Cells of the window a particle belief is binned onto, ``(ny, nx)``
        (default 41 x 41, about 10 m at 0.25 m cells).
    heading_bins : int, optional
        Heading layers when binning a particle belief (``None``: one layer).
    z_step : float
        Quadrature node spacing in units of ``sigma`` (0 < z_step <= 2).
    branches : int
        Readings per expanded action in the look-ahead (``depth > 1``).
    beam : int
        Actions expanded at inner nodes (the best by their one-arc score).
    root_beam : int, optional
        Actions expanded at the root; default all.
    use_heading : bool
        Include the map's heading model (if any) in the predicted readings.
    mass_floor : float
        Grid cells lighter than ``mass_floor`` times the heaviest are skipped.
    reading_every : int
        Steps between the magnetometer readings the planner assumes (1: every
        step, the simulator's default). An arc of ``m`` steps carries
        ``max(1, m // reading_every)`` readings, modelled as one reading at
        the arc's end with noise ``sigma / sqrt(readings)``.
    subcells : int
        Grid mode: read the map at ``subcells x subcells`` points spread over
        each cell (a brute-force cell average; 1 is the cell centre).
    cell_likelihood : bool
        Grid mode: use the likelihood of a reading taken anywhere in the
        (sub)cell, the map linearised over it: variance ``sigma^2 / readings +
        g^T diag(dx^2, dy^2) g / 12`` with ``g`` the map gradient. Without it
        each cell is read at its centre, which overstates what a reading
        reveals where the map changes by more than ``sigma`` across a cell
        (0.5-0.9 nats too much on the lab map's table, measured against the
        particle computation).
    high_info_level : float
        ``Plan.high_information`` is ``True`` when the best feasible arc's
        standardised EER ``(median - EER) / IQR`` is at most this level (the
        same rule and default as DP's and the NLP's standardised metric).
        Read by the simulator's adaptive magnetometer rate.
    max_work : float
        Work budget of one plan: belief nodes x arcs x belief elements (cells times
        ``subcells**2``, or particles), estimated before any search
        (:meth:`work_estimate`); beyond it :class:`~magopt.errors.WorkBudgetError`
        names the estimate and the options (default ``2e7``, a few seconds).

    Raises
    ------
    InvalidInputError
        A parameter out of range.
    """

    def __init__(
        self,
        problem: GuidanceProblem,
        actions_deg: Sequence[float] = (-40.0, -20.0, 0.0, 20.0, 40.0),
        belief: Literal["grid", "particles"] = "grid",
        depth: int = 1,
        arc: Literal["turn", "hold"] = "turn",
        cell: float | None = None,
        window: int | tuple[int, int] = 41,
        heading_bins: int | None = None,
        z_step: float = 0.5,
        branches: int = 3,
        beam: int = 2,
        root_beam: int | None = None,
        use_heading: bool = True,
        mass_floor: float = 1e-9,
        reading_every: int = 1,
        subcells: int = 1,
        cell_likelihood: bool = True,
        high_info_level: float = -0.5,
        max_work: float = 2e7,
    ) -> None:
        if not isinstance(problem, GuidanceProblem):
            raise InvalidInputError(f"problem must be a GuidanceProblem, got {type(problem).__name__}")
        try:
            acts = np.asarray(actions_deg, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            msg = f"actions_deg must be a sequence of yaw rates in deg/s, got {actions_deg!r}"
            raise InvalidInputError(msg) from None
        if acts.size < 1 or not np.all(np.isfinite(acts)):
            raise InvalidInputError(f"actions_deg must be a non-empty sequence of finite deg/s, got {actions_deg!r}")
        v.choice("belief", belief, BELIEF_MODES)
        v.choice("arc", arc, ARC_KINDS)
        self.problem = problem
        self.actions_deg = tuple(float(a) for a in acts)
        self.belief = belief
        h = int(problem.horizon)
        self.depth = v.integer("depth (arcs in the horizon)", depth, 1)
        if self.depth > h:
            raise InvalidInputError(
                f"depth must be at most the problem's horizon ({h} steps: one arc per decision, at least "
                f"one step each), got {depth!r}; raise problem.horizon for a deeper look-ahead"
            )
        self.cell = max(problem.map.spacing) if cell is None else as_cell(cell, "cell")[0]
        if cell is not None and as_cell(cell)[0] != as_cell(cell)[1]:
            raise InvalidInputError("cell must be one side length (square cells)")
        self.arc = arc
        win = (window, window) if isinstance(window, (int, np.integer)) and not isinstance(window, bool) else window
        try:
            wy, wx = win  # type: ignore[misc]
        except (TypeError, ValueError):
            msg = f"window must be an int or a pair (ny, nx) of cell counts, got {window!r}"
            raise InvalidInputError(msg) from None
        self.window = (v.integer("window[0]", wy, 1), v.integer("window[1]", wx, 1))
        self.heading_bins = v.integer("heading_bins", heading_bins, 1, allow_none=True)
        self.z_step = v.finite("z_step (units of sigma)", z_step, low=0.0, strict=True, high=2.0)
        self.branches = v.integer("branches", branches, 1)
        self.beam = v.integer("beam", beam, 1)
        self.root_beam = v.integer("root_beam", root_beam, 1, allow_none=True)
        self.use_heading = v.flag("use_heading", use_heading)
        self.mass_floor = v.finite("mass_floor", mass_floor, low=0.0)
        if self.mass_floor >= 1:
            raise InvalidInputError(f"mass_floor must be in [0, 1), got {mass_floor!r}")
        self.subcells = v.integer("subcells", subcells, 1)
        self.cell_likelihood = v.flag("cell_likelihood", cell_likelihood)
        self.reading_every = v.integer("reading_every (steps)", reading_every, 1)
        self.high_info_level = v.finite("high_info_level", high_info_level)
        self.arc_lengths = split_horizon(h, self.depth)
        self._omegas = [arc_omegas(np.radians(acts), m, arc) for m in self.arc_lengths]
        self._grads: NDArray[np.float64] | None = None
        self._grad_squares: NDArray[np.float64] | None = None
        self._const_cache: dict[tuple[int, float, float], tuple[GuidanceProblem, _Consts]] = {}
        # --- issue 13: work budget, checked before any search
        self.max_work = v.positive("max_work", max_work)
        if belief == "grid":
            self._check_budget(self.window[0] * self.window[1] * (self.heading_bins or 1))
        # --- end issue 13

    # --- issue 13: work budget
    def _nodes_for(self, depth: int) -> int:
        n_a = len(self.actions_deg)
        first = min(self.root_beam or n_a, n_a) * self.branches
        inner = min(self.beam, n_a) * self.branches
        total, level = 1, 1
        for d in range(1, depth):
            level = first if d == 1 else level * inner
            total += level
        return total

    @property
    def search_nodes(self) -> int:
        """Belief nodes one plan expands at most: the root, then ``branches`` readings per expanded action."""
        return self._nodes_for(self.depth)

    def work_estimate(self, belief_size: int) -> float:
        """Work of one plan: belief nodes x arcs x belief elements (cells x sub-cells, or particles).

        Parameters
        ----------
        belief_size : int
            Elements of the belief searched: grid cells (x heading layers) or particles.

        Returns
        -------
        float
            The estimate compared with ``max_work``.
        """
        sub = self.subcells**2 if self.belief == "grid" else 1
        return float(self.search_nodes) * len(self.actions_deg) * belief_size * sub

    def _check_budget(self, belief_size: int) -> None:
        work = self.work_estimate(belief_size)
        if work <= self.max_work:
            return
        per_node = work / self.search_nodes
        d_max = max((d for d in range(1, self.depth) if self._nodes_for(d) * per_node <= self.max_work), default=0)
        raise WorkBudgetError(
            f"EERPlanner: depth {self.depth} expands up to {self.search_nodes} belief nodes x "
            f"{len(self.actions_deg)} arcs x {belief_size} belief elements = {work:.3g} per plan, over the work "
            f"budget max_work={self.max_work:.3g}; options: "
            + (f"depth <= {d_max}, " if d_max else "")
            + "a smaller beam/branches/root_beam, a smaller window (grid belief) or fewer particles, or a larger "
            "max_work"
        )
    # --- end issue 13

    # ----------------------------------------------------------------- helpers
    @property
    def actions(self) -> NDArray[np.float64]:
        """Candidate yaw rates, rad/s, shape ``(A,)``."""
        return np.radians(np.asarray(self.actions_deg))

    @property
    def arc_steps(self) -> int:
        """Steps of the first arc (the whole horizon at ``depth=1``)."""
        return self.arc_lengths[0]

    @property
    def arcs(self) -> NDArray[np.float64]:
        """Yaw-rate sequences of the first level's arcs, rad/s, shape ``(A, arc_steps)``."""
        return self._omegas[0].copy()

    @property
    def arc_sequences(self) -> tuple[NDArray[np.float64], ...]:
        """Yaw-rate sequences of every level's arcs, rad/s: one ``(A, m_l)`` array per level (copies)."""
        return tuple(o.copy() for o in self._omegas)

    @property
    def name(self) -> str:
        """Short name used in tables."""
        return "eer" if self.depth == 1 else f"eer{self.depth}"

    def readings_on(self, steps: int) -> int:
        """Return the readings the planner assumes on an arc.

        Parameters
        ----------
        steps : int
            Arc length, steps.

        Returns
        -------
        int
            ``max(1, steps // reading_every)``.
        """
        return max(1, int(steps) // self.reading_every)

    def _node(self, belief: Belief) -> Node:
        return node_from_belief(belief, self.belief, self.cell, self.window, self.heading_bins)

    def _lattice(self) -> NDArray[np.float64]:
        if self._grads is None:
            self._grads = lattice_gradients(self.problem)
            self._grad_squares = lattice_squares(self._grads)
        return self._grads

    def _constants(self, dxc: float, dyc: float) -> _Consts:
        """Per-level arcs, diffusion kernels (cells ``dxc`` x ``dyc``), reading noise and stage weights, cached."""
        prob = self.problem
        key = (id(prob), float(dxc), float(dyc))
        hit = self._const_cache.get(key)
        if hit is not None and hit[0] is prob:
            return hit[1]
        veh = prob.vehicle
        _, info_w = prob.stage_weights(int(prob.horizon))
        arcs, kernels, sigmas, weights = [], [], [], []
        done = 0
        for om, m in zip(self._omegas, self.arc_lengths, strict=True):
            arcs.append(make_arcs(om, veh.step_length, veh.dt))
            if dxc > 0:
                kernels.append((discrete_gaussian(m * veh.sigma_xy**2 / dxc**2),
                                discrete_gaussian(m * veh.sigma_xy**2 / dyc**2)))
            else:
                kernels.append((discrete_gaussian(0.0), discrete_gaussian(0.0)))
            sigmas.append(float(prob.sigma) / math.sqrt(self.readings_on(m)))
            weights.append(float(np.sum(info_w[done:done + m])))
            done += m
        if len(self._const_cache) > 8:  # a few cell sizes at most in practice
            self._const_cache.clear()
        sym = [(kernel_symmetric(kx), kernel_symmetric(ky)) for kx, ky in kernels]
        ends = np.cumsum(self.arc_lengths)
        goal_w = [np.ascontiguousarray(prob.stage_weights(int(n))[0], dtype=float) for n in ends]
        out = (arcs, kernels, sigmas, weights, sym, goal_w)
        self._const_cache[key] = (prob, out)
        return out

    def _setup(self, node: Node, goal: NDArray[np.float64], belief: Belief) -> Setup:
        prob = self.problem
        veh = prob.vehicle
        if isinstance(node, GridNode):
            area = node.area
            dxc, dyc = node.cell
        else:
            area = self.cell * self.cell
            dxc = dyc = 0.0
        arcs, kernels, sigmas, weights, sym, goal_w = self._constants(dxc, dyc)
        grads = self._lattice()
        centers, scales = [], []
        cov = np.asarray(belief.cov, dtype=float)[:2, :2]
        for m, sg in zip(self.arc_lengths, sigmas, strict=True):
            # the reference: what a reading reveals across the map to the belief predicted at this arc's end
            cov = cov + m * veh.sigma_xy**2 * np.eye(2)
            c, sc = info_statistics(grads, cov, sg, self._grad_squares)
            centers.append(c)
            scales.append(sc)
        return Setup(
            problem=prob,
            level_arcs=arcs,
            level_kernels=kernels,
            level_kernel_sym=sym,
            share_reads=self.depth > 1,
            level_goal_w=goal_w,
            level_sigma=sigmas,
            level_info_weight=weights,
            area=area,
            z_step=self.z_step,
            use_heading=self.use_heading and prob.map.has_heading_model,
            mass_floor=self.mass_floor,
            subcells=self.subcells if isinstance(node, GridNode) else 1,
            cell_likelihood=self.cell_likelihood,
            goal=goal,
            root_pose=np.asarray(belief.mean, dtype=float),
            info_center=centers,
            info_scale=scales,
        )

    # ----------------------------------------------------------------- API
    def expected_entropy_reduction(self, belief: Belief | ArrayLike) -> NDArray[np.float64]:
        """EER of each candidate first arc from a belief (no search).

        Parameters
        ----------
        belief : Belief or array_like, shape (3,)
            A :class:`~magopt.estimation.belief.ParticleBelief`, a
            :class:`~magopt.estimation.grid_belief.GridBelief` or a pose.

        Returns
        -------
        ndarray, shape (A,)
            ``H(bel_a) - E_z[H(bel_{a,z})]`` per action, nats (``bel_a`` the
            belief moved along arc ``a`` before the reading): the information
            the arc's reading is expected to bring, >= 0 (NaN if the arc
            leaves the map entirely).
        """
        bel = _as_belief(belief)
        node = self._node(bel)
        setup = self._setup(node, self.problem.goal_xy, bel)
        pred = node.predict(setup)
        zg = quadrature(pred.h, pred.mass, pred.starts, setup.sigma, setup.area, setup.z_step, pred.sig)
        return hist_entropy(pred.mass, pred.starts, setup.area) - zg.eh

    def plan(self, belief: Belief | ArrayLike, goal: ArrayLike | None = None) -> Plan:
        """Choose the yaw rate that minimises the (look-ahead) EER cost.

        Parameters
        ----------
        belief : Belief or array_like, shape (3,)
            A :class:`~magopt.estimation.belief.ParticleBelief` (binned to the grid when
            ``belief="grid"``), a :class:`~magopt.estimation.grid_belief.GridBelief`, or a
            bare pose (a point belief).
        goal : array_like, shape (2,), optional
            Goal override, metres.

        Returns
        -------
        Plan
            ``omega`` of shape ``(problem.horizon,)``: the chosen arc, then
            the best arcs along the most probable reading branch; ``states``
            the noise-free rollout from the belief mean; ``cost`` the search
            value (the problem's goal term of the returned sequence plus
            ``W_obs`` times the expected information terms: the scale of DP's
            and the NLP's cost); ``terms`` ``{"goal", "obs"}`` (the goal term
            of ``omega`` and the rest of the value); ``info`` with the
            per-action ``eer`` (nats), ``z`` (standardised EER) and ``cost``
            lists of the first arc, ``arc_lengths``, ``nodes`` (beliefs
            expanded) and ``info_center``/``info_scale`` (nats).
        """
        t0 = time.perf_counter()
        prob = self.problem
        g = prob.goal_for(goal)
        bel = _as_belief(belief)
        node = self._node(bel)
        self._check_budget(int(node.p.size if isinstance(node, GridNode) else node.w.size  # type: ignore[attr-defined]
                               ))  # issue 13: before search
        setup = self._setup(node, g, bel)
        res = search(node, setup, 0, np.zeros(0), beam=self.beam, root_beam=self.root_beam, branches=self.branches)
        pose = setup.root_pose
        veh = prob.vehicle
        info: dict[str, object] = {
            "arc_lengths": list(self.arc_lengths),
            "eer": res.eer.tolist(),
            "z": res.z.tolist(),
            "cost": res.q.tolist(),
            "nodes": setup.nodes,
            "actions_deg": list(self.actions_deg),
            "info_center": list(setup.info_center),
            "info_scale": list(setup.info_scale),
        }
        status = PlanStatus.OPTIMAL
        if not math.isfinite(res.value):
            if np.any(np.isfinite(res.q1)):
                res.action = int(np.argmin(res.q1))
                res.value = math.nan
                status = PlanStatus.ACCEPTABLE
                info["note"] = "look-ahead found no feasible continuation; one-arc choice"
            else:
                status = PlanStatus.INFEASIBLE
        if status is PlanStatus.INFEASIBLE:
            idx = nearest_to_centre(prob, pose, list(self._omegas[0]))
            omega = np.concatenate([om[idx] for om in self._omegas])
            cost = math.inf
            terms: dict[str, float] = {}
            states_b: NDArray[np.float64] | None = None
        else:
            seq = [res.action]
            cur = res
            while cur.branches.get(cur.action):
                _, cur = max(cur.branches[cur.action], key=lambda b: b[0])
                seq.append(cur.action)
            seq += [seq[-1]] * (self.depth - len(seq))  # a branch the search did not expand: repeat its action
            omega = np.concatenate([self._omegas[i][a] for i, a in enumerate(seq)])
            if self.depth == 1:  # the search rolled this path out and scored it already
                states_b = res.paths[res.action][None]
                goal_v = float(res.goal[res.action])
            else:
                states_b = veh.rollout(pose, omega[None, :])
                goal_v = float(prob.goal_cost(states_b, g)[0])
            if not math.isfinite(res.value):  # one-arc fallback: score the returned sequence alone
                res.value = float(res.obs[res.action]) + goal_v
            cost = res.value
            terms = {"goal": goal_v, "obs": float(res.value - goal_v)}
        if float(np.hypot(*(pose[:2] - g))) <= float(prob.goal_radius):  # type: ignore[arg-type]
            status = PlanStatus.GOAL_REACHED
        states = veh.rollout(pose, omega) if states_b is None else states_b[0].copy()
        states[:, 2] = wrap_angle(states[:, 2])
        zf = np.where(np.isfinite(res.q1) & np.isfinite(res.z), res.z, np.inf)
        return Plan(
            omega=omega,
            states=states,
            cost=cost,
            status=status,
            terms=terms,
            solve_time=time.perf_counter() - t0,
            info=info,
            dt=veh.dt,
            high_information=bool(np.min(zf) <= self.high_info_level) if zf.size else False,
        )


def _as_belief(belief: Belief | ArrayLike) -> Belief:
    # concrete classes first: a runtime Protocol check evaluates every property (the entropy included)
    if isinstance(belief, (ParticleBelief, GridBelief)):
        return belief
    return as_belief(belief)

