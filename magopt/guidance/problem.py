"""The guidance formulation shared by every planner.

A :class:`GuidanceProblem` holds *what* is to be solved — the map, the vehicle,
the goal, the weights, the horizon and the information metric — and nothing
about *how* (the DP tree, the NLP transcription or the EER look-ahead are
planners reading the same problem).

Examples
--------
>>> import magopt as mo
>>> m = mo.maps.builtin("lab")
>>> prob = mo.GuidanceProblem(m, mo.Unicycle(), goal=(2.0, 2.5), w_goal=1.0, w_obs=1.5, horizon=5)
>>> prob.horizon, prob.w_obs
(5, 1.5)

The cost of a candidate sequence, vectorised over a batch of sequences:

>>> import numpy as np
>>> cost, terms = prob.horizon_cost([-2.0, 0.5, 0.0], np.zeros((2, 5)))
>>> cost.shape, sorted(terms)
((2,), ['goal', 'obs'])

The cost (the paper's sum of stage costs, its normalisation and the raw
``normalize=False`` mode) is described in :mod:`magopt.guidance.numpy_cost`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate
from magopt._validate import position
from magopt.errors import InvalidInputError
from magopt.estimation.vehicle import Unicycle, as_poses
from magopt.guidance import normalization as norm
from magopt.guidance import numpy_cost
from magopt.guidance import objectives as obj
from magopt.guidance.casadi_face import CasadiFace
from magopt.guidance.normalization import CostNormalization
from magopt.guidance.objectives import LIE_ORDERS, METRICS
from magopt.maps.grid import MagneticMap

__all__ = ["GOAL_TERMS", "METRICS", "STAGES", "CostNormalization", "GuidanceProblem"]

#: Allowed ``goal_term`` values (see :mod:`magopt.guidance.numpy_cost`).
GOAL_TERMS: tuple[str, ...] = ("cost_to_go", "route", "progress", "discounted")
#: Allowed ``stages`` values: every stage ``j = 1 .. H``, or the paper's printed range ``j = 2 .. H``.
STAGES: tuple[str, ...] = ("all", "paper")


@dataclass(frozen=True)
class GuidanceProblem(CasadiFace):
    """Information-aware guidance to a goal on a magnetic map.

    Parameters
    ----------
    map : MagneticMap
        The prior anomaly map.
    vehicle : Unicycle
        Vehicle model (speed, step, process noise).
    goal : array_like, shape (2,)
        Goal position, metres; must lie inside the map.
    w_goal : float
        Weight of the goal term (>= 0). Paper: 1.
    w_obs : float
        Weight of the information term (>= 0). Paper: 1.5. ``0`` is pure goal seeking.
    horizon : int
        Planning horizon in steps (>= 1). Paper: 5.
    metric : str
        Information metric, one of :data:`METRICS`: of the Grammian, or along the path
        (``"belief_trace"``: the predicted covariance from the belief, :mod:`magopt.guidance.numpy_cost`).
    sigma : float
        Magnetometer noise standard deviation, nT (> 0), of the path metrics and of filters built from it. Paper: 100.
    goal_radius : float or None
        Arrival radius, metres; ``None`` means the larger map spacing.
    margin : float or None
        Distance from the map edge the planned positions must keep, metres;
        ``None`` means one map cell (the larger spacing). The CasADi B-spline is
        0 outside its grid, so planners must stay inside.
    normalize : bool
        Scale the two cost terms so that weights mean the same on any map
        (see :mod:`magopt.guidance.objectives`); ``False`` gives the paper's raw terms.
    lie_order : int
        Number of Lie-derivative rows of the observability matrix, 1 or 2;
        2 is the paper's zeroth and first order.
    prior_std : float or None
        Prior position standard deviation of ``"fisher"`` (and ``"belief_trace"`` planned from a
        pose), metres; ``None`` means the larger map spacing.
    regularization : float or None
        Grammian determinant regularisation relative to its median over the
        map (> 0), see :func:`magopt.guidance.objectives.regularization`.
        ``None``: ``1e-3`` with ``normalize``, ``1e-9`` without (so that the
        raw ``"inv_det"`` is the paper's ``1/det O_G`` wherever the Grammian
        is not singular to nine digits).
    squash : bool
        With ``normalize``, pass the standardised information term through
        ``tanh`` so that, like the goal term, it lies in ``(-1, 1)`` per step
        (see :mod:`magopt.guidance.numpy_cost`). Ignored when ``normalize=False``.
    goal_term : str
        The goal term with ``normalize``, one of :data:`GOAL_TERMS`:
        ``"route"`` (default: progress plus the rest of the way at the information of the best route
        to the goal, :mod:`magopt.guidance.route`), ``"cost_to_go"`` (the rest of the way at the map's
        median information; the earlier default), ``"progress"`` (progress alone) or ``"discounted"``
        (progress discounted by ``discount`` per step); see :mod:`magopt.guidance.numpy_cost`.
        Ignored when ``normalize=False``.
    discount : float
        Per-step factor of ``goal_term="discounted"``, in ``(0, 1]``.
    stages : str
        Stage range, one of :data:`STAGES`: ``"all"`` (``j = 1 .. H``) or
        ``"paper"`` (``j = 2 .. H``, the sum of the paper's equation as printed).
    turn_rate : float or None
        Yaw rate the vehicle can hold to turn around, rad/s (> 0, at most
        ``pi / dt``). With it a path is feasible only if it has arrived (a
        stage in the goal disk) or its last pose can circle at ``+turn_rate`` or ``-turn_rate`` for ever
        inside :attr:`inner_bounds` (terminal viability, see
        :mod:`magopt.guidance.numpy_cost`); ``None`` (default) checks nothing.

    Notes
    -----
    The cost and its normalisation: :mod:`magopt.guidance.numpy_cost`; constants: :attr:`normalization`.
    """

    map: MagneticMap
    vehicle: Unicycle = field(default_factory=Unicycle)
    goal: ArrayLike = (0.0, 0.0)
    w_goal: float = 1.0
    w_obs: float = 1.5
    horizon: int = 5
    metric: str = "neg_logdet"
    sigma: float = 100.0
    goal_radius: float | None = None
    margin: float | None = None
    normalize: bool = True
    lie_order: int = 2
    prior_std: float | None = None
    regularization: float | None = None
    squash: bool = True
    goal_term: str = "route"
    discount: float = 0.9
    stages: str = "all"
    turn_rate: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.map, MagneticMap):
            raise InvalidInputError(f"map must be a MagneticMap, got {type(self.map).__name__}")
        if not isinstance(self.vehicle, Unicycle):
            raise InvalidInputError(f"vehicle must be a Unicycle, got {type(self.vehicle).__name__}")
        g = position("goal", self.goal)
        object.__setattr__(self, "goal", g)
        object.__setattr__(self, "w_goal", _validate.nonneg("w_goal", self.w_goal))
        object.__setattr__(self, "w_obs", _validate.nonneg("w_obs", self.w_obs))
        _validate.integer("horizon (steps)", self.horizon, minimum=1)
        obj.check_metric(self.metric)
        _validate.positive("sigma (noise, nT)", self.sigma)
        if isinstance(self.lie_order, bool) or not isinstance(self.lie_order, int | np.integer) or (
            int(self.lie_order) not in LIE_ORDERS
        ):
            raise InvalidInputError(f"lie_order must be one of {LIE_ORDERS}, got {self.lie_order!r}")
        _validate.flag("normalize", self.normalize)
        _validate.flag("squash", self.squash)
        _validate.choice("goal_term", self.goal_term, GOAL_TERMS)
        _validate.choice("stages", self.stages, STAGES)
        object.__setattr__(self, "discount", _validate.positive("discount", self.discount))
        if self.discount > 1.0:
            raise InvalidInputError(f"discount must be in (0, 1] (a factor per step), got {self.discount!r}")
        if self.stages == "paper" and int(self.horizon) < 2:
            raise InvalidInputError(f"stages='paper' sums j = 2 .. H and needs horizon >= 2, got {self.horizon!r}")
        cell = max(self.map.spacing)
        if self.goal_radius is None:
            object.__setattr__(self, "goal_radius", cell)
        else:
            _validate.positive("goal_radius (m)", self.goal_radius)
        if self.margin is None:
            object.__setattr__(self, "margin", cell)
        else:
            _validate.nonneg("margin", self.margin)
        if self.prior_std is None:
            object.__setattr__(self, "prior_std", cell)
        else:
            _validate.positive("prior_std (m)", self.prior_std)
        _validate.positive("regularization", self.regularization, allow_none=True)
        if self.turn_rate is not None:
            tr = _validate.positive("turn_rate (rad/s)", self.turn_rate)
            if tr * float(self.vehicle.dt) > np.pi:
                raise InvalidInputError(
                    f"turn_rate must be in (0, pi / dt] = (0, {np.pi / float(self.vehicle.dt):g}] rad/s "
                    f"(at most half a turn per step), got {self.turn_rate!r}"
                )
            object.__setattr__(self, "turn_rate", tr)
        if not bool(self.inside(g[None, :])[0]):
            (x0, x1), (y0, y1) = self.map.bounds
            (ix0, ix1), (iy0, iy1) = self.inner_bounds
            if ix0 <= g[0] <= ix1 and iy0 <= g[1] <= iy1:  # issue 13: inside the bounds, so in a hole
                raise InvalidInputError(
                    f"goal {g.tolist()} is in a masked (no-data) region of the map: pick a goal in a valid cell"
                )
            raise InvalidInputError(
                f"goal {g.tolist()} is outside the map x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}] m "
                f"less the margin of {self.margin:g} m"
            )

    @property
    def goal_xy(self) -> NDArray[np.float64]:
        """The goal as an array ``(2,)``, metres."""
        return np.asarray(self.goal, dtype=float)

    def goal_for(self, goal: ArrayLike | None = None) -> NDArray[np.float64]:
        """Return the goal of one planning call: ``goal`` when given (validated), else the problem's.

        Parameters
        ----------
        goal : array_like, shape (2,), optional
            Goal override, metres.

        Returns
        -------
        ndarray, shape (2,)
            The goal, metres.
        """
        return self.goal_xy if goal is None else position("goal", goal)

    @property
    def inner_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Map bounds shrunk by the margin, ``((xmin, xmax), (ymin, ymax))`` in metres."""
        (x0, x1), (y0, y1) = self.map.bounds
        mg = float(self.margin)  # type: ignore[arg-type]
        return ((x0 + mg, x1 - mg), (y0 + mg, y1 - mg))

    def inside(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether positions keep the margin from the map edge and lie in valid cells.

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Positions, metres.

        Returns
        -------
        ndarray of bool, shape (...)
            ``True`` where feasible.
        """
        p = np.asarray(xy, dtype=float)
        (x0, x1), (y0, y1) = self.inner_bounds
        ok = (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 1] >= y0) & (p[..., 1] <= y1)
        flat = p.reshape(-1, 2)
        okf = ok.reshape(-1)
        if self.map.has_mask and np.any(okf):  # (unmasked: the inner bounds lie inside the map's)
            idx = np.flatnonzero(okf)
            okf[idx] = self.map.contains(flat[idx])
        return okf.reshape(ok.shape)

    def with_(self, **changes: object) -> GuidanceProblem:
        """Return a copy with some fields changed (validated again).

        Parameters
        ----------
        **changes
            Field names and new values.

        Returns
        -------
        GuidanceProblem
            The new problem.
        """
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    def with_weights(self, w_goal: float | None = None, w_obs: float | None = None) -> GuidanceProblem:
        """Return a copy with other weights that shares this problem's :attr:`normalization`.

        The normalisation constants depend on the map, vehicle, metric, horizon
        and bounds, never on the weights, so the copy reuses them instead of
        sampling the map again (the DP's pure-goal problem is built this way).

        Parameters
        ----------
        w_goal, w_obs : float, optional
            New weights (>= 0); ``None`` keeps the current one.

        Returns
        -------
        GuidanceProblem
            The new problem.
        """
        out = dataclasses.replace(
            self,
            w_goal=self.w_goal if w_goal is None else w_goal,
            w_obs=self.w_obs if w_obs is None else w_obs,
        )
        # ``normalization`` is a cached_property: its value lives in the instance __dict__
        out.__dict__["normalization"] = self.normalization
        return out

    def distance_to_goal(self, xy: ArrayLike, goal: ArrayLike | None = None) -> NDArray[np.float64]:
        """Euclidean distance to the goal, metres.

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Positions.
        goal : array_like, shape (2,), optional
            Override the goal.

        Returns
        -------
        ndarray, shape (...)
            Distances.
        """
        g = self.goal_for(goal)
        p = np.asarray(xy, dtype=float)
        return np.hypot(p[..., 0] - g[0], p[..., 1] - g[1])

    # ------------------------------------------------------------------ constants
    @cached_property
    def normalization(self) -> CostNormalization:
        """The normalisation constants, computed once per problem (deterministic).

        Returns
        -------
        CostNormalization
            Plain floats shared by the numpy and CasADi faces.
        """
        return norm.cost_normalization(
            self.map,
            self.vehicle,
            self.metric,
            lie_order=int(self.lie_order),
            sigma=float(self.sigma),
            prior_std=float(self.prior_std),  # type: ignore[arg-type]
            horizon=int(self.horizon),
            bounds=self.inner_bounds,
            regularization=self.relative_regularization,
            normalize=bool(self.normalize),
        )

    @property
    def relative_regularization(self) -> float:
        """The regularisation in use: ``regularization``, or ``1e-3`` (normalised) / ``1e-9`` (raw) when ``None``."""
        if self.regularization is not None:
            return float(self.regularization)
        return 1e-3 if self.normalize else 1e-9

    @property
    def stage_additive(self) -> bool:
        """Whether the cost is a sum of per-pose stage costs (the Grammian metrics, not the path metrics)."""
        return self.metric in obj.GRAMMIAN_METRICS

    # ---------------------------------------------------------------- numpy face
    def _derivatives(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return norm.clamped_derivatives(self.map, xy)

    def metric_values(self, poses: ArrayLike) -> NDArray[np.float64]:
        """Raw information metric at poses (not normalised, not weighted).

        Parameters
        ----------
        poses : array_like, shape (N, 3)
            ``[x, y, theta]``; positions outside the grid are clamped to it.

        Returns
        -------
        ndarray, shape (N,)
            The Grammian metric; for the path metrics the bound after one reading at each pose.
        """
        p = as_poses(poses)
        nz = self.normalization
        g, h = self._derivatives(p[:, :2])
        if not self.stage_additive:  # the bound after one reading
            info = np.einsum("ni,nj->nij", g, g) / float(self.sigma) ** 2
            return obj.fisher_metric(info, nz.prior_std)
        rows = obj.rows_from_derivatives(g, h, p[:, 2], self.vehicle.step_length, int(self.lie_order))
        return obj.metric_value(obj.grammian(rows), self.metric, nz.eps)

    def information_level(self, poses: ArrayLike) -> NDArray[np.float64]:
        """Per-pose metric standardised over the map: ``(m - median) / IQR`` (negative = informative).

        Uses the lattice statistics of the per-pose metric whatever ``normalize``
        says (for ``"fisher"``: the single-reading bound), so thresholds on it
        mean the same on any map. Used for the adaptive magnetometer rate.

        Parameters
        ----------
        poses : array_like, shape (N, 3)
            Poses.

        Returns
        -------
        ndarray, shape (N,)
            Standardised metric.
        """
        nz = self.normalization
        return (self.metric_values(poses) - nz.pose_median) / nz.pose_iqr

    @property
    def arrival(self) -> bool:
        """Whether a stage inside the goal disk ends the mission (``normalize``, ``goal_term`` a cost to go).

        Such a stage drops its information term and counts as a full step of
        progress (:mod:`magopt.guidance.numpy_cost`, "still travelling" weights).
        """
        return bool(self.normalize and self.goal_term in ("cost_to_go", "route"))

    @property
    def squashed(self) -> bool:
        """Whether the normalised information term goes through ``tanh`` (``normalize and squash``)."""
        return bool(self.normalize and self.squash)

    def squash_term(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """Bound the standardised information term: ``tanh(z)`` when :attr:`squashed`, else ``z``.

        Parameters
        ----------
        z : ndarray
            ``(metric - info_center) / info_scale``.

        Returns
        -------
        ndarray
            Same shape (see :func:`magopt.guidance.normalization.squash`).
        """
        return norm.squash(z, self.squashed)

    def casadi_squash(self, z: Any) -> Any:
        """CasADi face of :meth:`squash_term` (for NLP transcriptions).

        Parameters
        ----------
        z : casadi expression
            Standardised information term.

        Returns
        -------
        casadi expression
            ``tanh(z)`` when :attr:`squashed`, else ``z``.
        """
        return norm.casadi_squash(z, self.squashed)

    def stage_terms(
        self, pose_prev: ArrayLike, pose: ArrayLike, goal: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Unweighted goal and information terms of one stage, vectorised.

        Parameters
        ----------
        pose_prev : array_like, shape (N, 3)
            Poses before the step (the goal term measures progress from them).
        pose : array_like, shape (N, 3)
            Poses after the step, where the information is taken.
        goal : array_like, shape (2,), optional
            Goal override, metres.

        Returns
        -------
        goal_term : ndarray, shape (N,)
            ``G`` (dimensionless progress, or m^2 raw).
        info_term : ndarray, shape (N,)
            ``I`` (dimensionless, or the raw metric).

        Raises
        ------
        InvalidInputError
            For the path metrics (``"fisher"``, ``"belief_trace"``; use :meth:`path_cost`).
        """
        return numpy_cost.stage_terms(self, pose_prev, pose, goal)

    def feasible(self, states: ArrayLike, goal: ArrayLike | None = None) -> NDArray[np.bool_]:
        """Whether every predicted position of each path keeps the map margin (and the last pose is viable).

        Parameters
        ----------
        states : array_like, shape (B, H + 1, 3) or (H + 1, 3)
            Paths; the start ``states[:, 0]`` is not checked.
        goal : array_like, shape (2,), optional
            Goal override, metres (the arrival of the viability rule).

        Returns
        -------
        ndarray of bool, shape (B,) (or a 0-d array for one path)
            ``True`` where all of ``states[:, 1:]`` are :meth:`inside` and, with
            :attr:`turn_rate`, arrived or viable (:func:`~magopt.guidance.numpy_cost.viable_paths`).
        """
        st = np.asarray(states, dtype=float)
        ok = np.all(self.inside(st[..., 1:, :2]), axis=-1)
        return np.asarray(ok if self.turn_rate is None else ok & numpy_cost.viable_paths(self, st, goal))

    def path_cost(
        self, states: ArrayLike, goal: ArrayLike | None = None, check_feasible: bool = True, cov: Any = None
    ) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
        """Cost of predicted paths (numpy face), vectorised over a batch.

        Parameters
        ----------
        states : array_like, shape (B, H + 1, 3)
            Paths ``x_0 .. x_H`` (m, m, rad), ``x_0`` the planning state. Any
            ``H >= 1`` is accepted (not only :attr:`horizon`).
        goal : array_like, shape (2,), optional
            Goal override, metres.
        check_feasible : bool
            Give infeasible paths an infinite cost (default). ``False``
            evaluates every path, positions clamped to the grid (used for
            belief samples whose feasibility is not the question).
        cov : Belief or array_like, shape (2, 2) or (3, 3), optional
            ``"belief_trace"``'s planning covariance, m^2 (:func:`~magopt.guidance.numpy_cost.planning_cov`).

        Returns
        -------
        cost : ndarray, shape (B,)
            ``W_goal * sum G + W_obs * sum I``; ``inf`` for infeasible paths.
        terms : dict of str to ndarray, shape (B,)
            ``"goal"`` and ``"obs"``, weighted, summing to ``cost`` (``"obs"``
            is ``inf`` for infeasible paths).
        """
        return numpy_cost.path_cost(self, states, goal, check_feasible, cov)

    def goal_cost(self, states: ArrayLike, goal: ArrayLike | None = None) -> NDArray[np.float64]:
        """Weighted goal term of paths, ``path_cost(states)[1]["goal"]`` without the feasibility check.

        Parameters
        ----------
        states : array_like, shape (B, n + 1, 3)
            Paths ``x_0 .. x_n`` (m, m, rad), any ``n >= 1``.
        goal : array_like, shape (2,), optional
            Goal override, metres.

        Returns
        -------
        ndarray, shape (B,)
            Dimensionless with ``normalize`` (m^2 raw); see :func:`magopt.guidance.numpy_cost.goal_cost`.
        """
        return numpy_cost.goal_cost(self, states, goal)

    def cost_to_go(self, xy: ArrayLike, goal: ArrayLike | None = None) -> NDArray[np.float64]:
        """Remaining distance to the goal in step lengths ``l = V dt`` (dimensionless).

        The goal term of a stage is ``goal_w[j] (D(x_j) - D(x_{j-1}))`` with
        this ``D`` (:func:`magopt.guidance.numpy_cost.stage_weights`).

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Positions, metres.
        goal : array_like, shape (2,), optional
            Goal override, metres.

        Returns
        -------
        ndarray, shape (...)
            Smoothed Euclidean distance over ``l``.
        """
        ell = self.normalization.step_length
        return norm.distance(np.asarray(xy, dtype=float), self.goal_for(goal), ell) / ell

    def stage_weights(self, h: int | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Weights of the goal and information terms per stage (:func:`magopt.guidance.numpy_cost.stage_weights`).

        Parameters
        ----------
        h : int, optional
            Number of stages; default :attr:`horizon`.

        Returns
        -------
        goal_w, info_w : ndarray, shape (h,)
            Dimensionless.
        """
        return numpy_cost.stage_weights(self, int(self.horizon) if h is None else int(h))

    def horizon_cost(
        self, start_pose: ArrayLike, omegas: ArrayLike, goal: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
        """Cost of yaw-rate sequences from a start pose (numpy face).

        Parameters
        ----------
        start_pose : array_like, shape (3,)
            Planning state ``[x, y, theta]``.
        omegas : array_like, shape (B, H) or (H,)
            Yaw rates, rad/s.
        goal : array_like, shape (2,), optional
            Goal override, metres.

        Returns
        -------
        cost : ndarray, shape (B,)
            As :meth:`path_cost` (``B = 1`` for a single sequence).
        terms : dict of str to ndarray, shape (B,)
            Weighted ``"goal"`` and ``"obs"``.
        """
        om = np.asarray(omegas, dtype=float)
        if om.ndim == 1:
            om = om[None, :]
        if om.ndim != 2 or om.shape[1] < 1:
            raise InvalidInputError(f"omegas must have shape (B, H) or (H,), got {np.shape(omegas)}")
        states = self.vehicle.rollout(as_poses(start_pose, "start_pose")[0], om)
        return self.path_cost(states, goal)
