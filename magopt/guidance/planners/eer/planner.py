"""The EER planner: choose the arc that minimises ``W_obs (1/2)^EER + W_goal G`` (look-ahead optional).

See :mod:`magopt.guidance.planners.eer` for the arcs, beliefs, quadrature,
cost normalisation, the multi-step search and the high-information rule.

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5))
>>> EERPlanner(prob).plan(np.array([-2.0, 0.5, 0.0])).high_information
False
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate as v
from magopt.errors import InvalidInputError
from magopt.estimation.belief import Belief, ParticleBelief, as_belief
from magopt.estimation.grid_belief import GridBelief, as_cell, discrete_gaussian
from magopt.estimation.vehicle import wrap_angle
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.planners.eer._model import Setup
from magopt.guidance.planners.eer._nodes import GridNode, Node, node_from_belief
from magopt.guidance.planners.eer.arcs import ARC_KINDS, arc_omegas, make_arcs
from magopt.guidance.planners.eer.quadrature import quadrature
from magopt.guidance.planners.eer.search import search
from magopt.guidance.planners.steering import nearest_to_centre
from magopt.guidance.problem import GuidanceProblem

__all__ = ["BELIEF_MODES", "GOAL_SCALES", "EERPlanner", "high_information"]

#: Allowed ``belief`` values of :class:`EERPlanner`.
BELIEF_MODES: tuple[str, ...] = ("grid", "particles")
#: Allowed ``goal_scale`` values of :class:`EERPlanner`.
GOAL_SCALES: tuple[str, ...] = ("arc", "remaining")


class EERPlanner(Planner):
    """Expected-entropy-reduction look-ahead on grid or particle beliefs.

    See the module notes for the arcs, the quadrature, the cost normalisation
    and the multi-step search.

    Parameters
    ----------
    problem : GuidanceProblem
        Map, vehicle, goal, weights (``w_obs``, ``w_goal``), ``sigma`` (nT),
        margin and ``normalize`` (normalised or the paper's raw cost).
    actions_deg : sequence of float
        Candidate yaw rates, deg/s. Paper: ``[-40, -20, 0, 20, 40]``.
    belief : {"grid", "particles"}
        The belief representation the expectation is computed on.
    depth : int
        Number of arcs looked ahead (>= 1); 1 is the paper's policy.
    arc_steps : int, optional
        Steps per arc; default ``max(1, round(cell / step_length))`` (about one cell of travel).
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
    readings : int, optional
        Magnetometer readings taken along one arc; default ``arc_steps`` (a
        reading every step, the simulator's default sensor). The arc's
        readings are modelled as one reading at the arc's end with noise
        ``sigma / sqrt(readings)`` (they are a few centimetres apart at most).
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
    goal_scale : {"arc", "remaining"}
        Normalisation of the goal term (with ``problem.normalize``): progress
        per look-ahead path length (default) or relative to the remaining
        distance (see the module notes).
    high_info_snr : float
        ``Plan.high_information`` is ``True`` when the largest expected
        entropy reduction of the arcs from the belief is at least that of a
        linear Gaussian reading at this signal-to-noise ratio,
        ``EER >= ln(1 + high_info_snr) / 2`` nats (> 0; see
        :func:`high_information`). Read by the simulator's adaptive
        magnetometer rate.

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
        arc_steps: int | None = None,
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
        readings: int | None = None,
        subcells: int = 1,
        cell_likelihood: bool = True,
        goal_scale: str = "arc",
        high_info_snr: float = 1.0,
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
        self.depth = v.integer("depth", depth, 1)
        self.cell = max(problem.map.spacing) if cell is None else as_cell(cell, "cell")[0]
        if cell is not None and as_cell(cell)[0] != as_cell(cell)[1]:
            raise InvalidInputError("cell must be one side length (square cells)")
        step = problem.vehicle.step_length
        self.arc_steps = max(1, round(self.cell / step)) if arc_steps is None else v.integer("arc_steps", arc_steps, 1)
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
        self.goal_scale = v.choice("goal_scale", goal_scale, GOAL_SCALES)
        self.cell_likelihood = v.flag("cell_likelihood", cell_likelihood)
        self.readings = self.arc_steps if readings is None else v.integer("readings", readings, 1)
        self.high_info_snr = v.positive("high_info_snr", high_info_snr)
        self._omega = arc_omegas(np.radians(acts), self.arc_steps, arc)

    # ----------------------------------------------------------------- helpers
    @property
    def actions(self) -> NDArray[np.float64]:
        """Candidate yaw rates, rad/s, shape ``(A,)``."""
        return np.radians(np.asarray(self.actions_deg))

    @property
    def arcs(self) -> NDArray[np.float64]:
        """Yaw-rate sequences of the candidate arcs, rad/s, shape ``(A, arc_steps)``."""
        return self._omega.copy()

    @property
    def name(self) -> str:
        """Short name used in tables."""
        return "eer" if self.depth == 1 else f"eer{self.depth}"

    def _node(self, belief: Belief) -> Node:
        return node_from_belief(belief, self.belief, self.cell, self.window, self.heading_bins)

    def _setup(self, node: Node, goal: NDArray[np.float64]) -> Setup:
        prob = self.problem
        veh = prob.vehicle
        arcs = make_arcs(self._omega, veh.step_length, veh.dt)
        if isinstance(node, GridNode):
            area = node.area
            dxc, dyc = node.cell
            var = (self.arc_steps * veh.sigma_xy**2 / dxc**2, self.arc_steps * veh.sigma_xy**2 / dyc**2)
        else:
            area = self.cell * self.cell
            var = (0.0, 0.0)
        scale = self.depth * self.arc_steps * veh.step_length if prob.normalize else 0.0
        return Setup(
            problem=prob,
            arcs=arcs,
            sigma=float(prob.sigma) / math.sqrt(self.readings),
            area=area,
            z_step=self.z_step,
            use_heading=self.use_heading and prob.map.has_heading_model,
            kernels=(discrete_gaussian(var[0]), discrete_gaussian(var[1])),
            mass_floor=self.mass_floor,
            subcells=self.subcells if isinstance(node, GridNode) else 1,
            cell_likelihood=self.cell_likelihood,
            goal=goal,
            depth=self.depth,
            scale=scale,
            relative=self.goal_scale == "remaining",
        )

    # ----------------------------------------------------------------- API
    def expected_entropy_reduction(self, belief: Belief | ArrayLike) -> NDArray[np.float64]:
        """EER of each candidate arc from a belief (one arc, no search).

        Parameters
        ----------
        belief : Belief or array_like, shape (3,)
            A :class:`~magopt.estimation.belief.ParticleBelief`, a
            :class:`~magopt.estimation.grid_belief.GridBelief` or a pose.

        Returns
        -------
        ndarray, shape (A,)
            ``H(bel) - E_z[H(bel_{a,z})]`` per action, nats: positive when the
            arc's reading is expected to remove uncertainty (NaN if the arc
            leaves the map entirely).
        """
        node = self._node(_as_belief(belief))
        setup = self._setup(node, self.problem.goal_xy)
        pred = node.predict(setup)
        zg = quadrature(pred.h, pred.mass, pred.starts, setup.sigma, setup.area, setup.z_step, pred.sig)
        return node.entropy - zg.eh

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
            ``omega`` of shape ``(problem.horizon,)``: the first
            ``problem.horizon`` steps of the look-ahead (the chosen arc, then
            the best arcs along the most probable reading branch, continued
            by its last yaw rate if the look-ahead is shorter); ``states`` the
            noise-free rollout from the belief mean; ``cost`` the search
            value; ``terms`` ``{"obs", "goal"}`` (the first arc's information
            term and the rest of the value); ``info`` with the per-action
            ``eer`` (nats) and ``cost`` lists, the whole
            ``lookahead_omega`` (``depth * arc_steps`` yaw rates), ``arc_steps``,
            ``nodes`` (beliefs expanded) and ``dt``.
        """
        t0 = time.perf_counter()
        prob = self.problem
        g = prob.goal_for(goal)
        bel = _as_belief(belief)
        node = self._node(bel)
        setup = self._setup(node, g)
        res = search(node, setup, self.depth, True, beam=self.beam, root_beam=self.root_beam, branches=self.branches)
        pose = np.asarray(bel.mean, dtype=float)
        veh = prob.vehicle
        info: dict[str, object] = {
            "arc_steps": self.arc_steps,
            "eer": res.eer.tolist(),
            "cost": res.q.tolist(),
            "nodes": setup.nodes,
            "actions_deg": list(self.actions_deg),
        }
        status = PlanStatus.OPTIMAL
        if not math.isfinite(res.value):
            if np.any(np.isfinite(res.q1)):
                res.action = int(np.argmin(res.q1))
                res.value = float(res.q1[res.action])
                status = PlanStatus.ACCEPTABLE
                info["note"] = "look-ahead found no feasible continuation; one-arc choice"
            else:
                status = PlanStatus.INFEASIBLE
        if status is PlanStatus.INFEASIBLE:
            omega = np.tile(self._omega[nearest_to_centre(prob, pose, list(self._omega))], self.depth)
            cost = math.inf
            terms: dict[str, float] = {}
        else:
            seq = [res.action]
            cur = res
            while cur.branches.get(cur.action):
                _, cur = max(cur.branches[cur.action], key=lambda b: b[0])
                seq.append(cur.action)
            while len(seq) < self.depth:
                seq.append(seq[-1])
            omega = np.concatenate([self._omega[a] for a in seq])
            cost = res.value
            terms = {"obs": float(res.obs[res.action]), "goal": float(res.value - res.obs[res.action])}
        if float(np.hypot(*(pose[:2] - g))) <= float(prob.goal_radius):  # type: ignore[arg-type]
            status = PlanStatus.GOAL_REACHED
        info["lookahead_omega"] = omega.tolist()
        h = int(prob.horizon)
        if omega.size >= h:
            omega = omega[:h]
        else:  # continue the last arc (heading held for "turn", yaw rate held for "hold")
            omega = np.concatenate([omega, np.full(h - omega.size, omega[-1])])
        states = veh.rollout(pose, omega)
        states[:, 2] = wrap_angle(states[:, 2])
        return Plan(
            omega=omega,
            states=states,
            cost=cost,
            status=status,
            terms=terms,
            solve_time=time.perf_counter() - t0,
            info=info,
            dt=veh.dt,
            high_information=high_information(_best(res.eer), self.high_info_snr),
        )


def high_information(eer: float, snr: float = 1.0) -> bool:
    """Whether an arc's expected entropy reduction counts as high information.

    The EER of a reading is the mutual information between the position and
    the reading, in nats; for a linear field under a Gaussian belief it is
    ``ln(1 + s) / 2`` with ``s = g^T P g / sigma^2`` the reading's
    signal-to-noise ratio (how much the field varies over the belief,
    against the noise). The rule compares with that: an arc is
    high-information when ``eer >= ln(1 + snr) / 2``, i.e. its reading is
    worth at least a linear reading at signal-to-noise ratio ``snr``. It is
    free of the map's units, scale and noise level (at the default
    ``snr = 1``, 0.35 nats: the field varies over the belief as much as the
    noise).

    Parameters
    ----------
    eer : float
        Expected entropy reduction, nats (NaN: the arc leaves the map).
    snr : float
        Signal-to-noise ratio of the threshold (> 0).

    Returns
    -------
    bool
        ``True`` for a high-information arc (``False`` for NaN).

    Examples
    --------
    >>> high_information(0.5), high_information(0.2), high_information(float("nan"))
    (True, False, False)
    """
    return bool(math.isfinite(eer) and eer >= 0.5 * math.log1p(snr))


def _best(eer: NDArray[np.float64]) -> float:
    """Largest finite EER of the arcs, nats (NaN when every arc leaves the map)."""
    ok = eer[np.isfinite(eer)]
    return float(ok.max()) if ok.size else math.nan


def _as_belief(belief: Belief | ArrayLike) -> Belief:
    # concrete classes first: a runtime Protocol check evaluates every property (the entropy included)
    if isinstance(belief, (ParticleBelief, GridBelief)):
        return belief
    return as_belief(belief)

