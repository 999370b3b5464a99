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

Cost
----
For a predicted path ``x_0 .. x_H`` (``x_0`` the planning state), the cost is
the paper's sum of stage costs over ``j = 1 .. H``::

    J = W_goal * sum_j G_j + W_obs * sum_j I_j

With ``normalize=True`` (the default) the terms are made dimensionless so the
weights mean the same on any map, speed and noise level:

* ``G_j = (d_j - d_{j-1}) / l`` — the change of the distance to the goal per
  metre travelled (``l = V dt``), in ``[-1, 1]``; ``-1`` is a step straight at
  the goal. Its sum telescopes to ``(d_H - d_0) / l``. (The paper's
  ``dist^2``, even divided by the start-goal distance, barely differs between
  candidate sequences over a short horizon, so any ``W_obs > 0`` lets the
  information term win and the vehicle loiters.)
* ``I_j = tanh((m(x_j) - median) / IQR)`` — the information metric (see
  :mod:`magopt.guidance.objectives`) centred by its median and divided by its
  interquartile range over a fixed lattice of the map (48 x 48 positions x 8
  headings at most, computed once per problem, :attr:`GuidanceProblem.normalization`),
  then squashed into ``(-1, 1)`` like the goal term (``squash=False`` keeps
  the linear standardised value). For ``"fisher"``, whose value belongs to
  the whole path, the single term is ``H * tanh((m(path) - median) / IQR)``
  with the statistics taken over straight ``H``-step paths.

Why this default (measured on the built-in ``lab`` map, paper settings, 5-step
horizon, paired seeds): with the paper's ``1/det`` even divided by its median,
or with the linear standardised ``-log det``, the information term is
unbounded in informative spots and the vehicle circles there (with the linear
``-log det`` at ``W_obs = 1.5`` only 60 % of 20 runs reached the goal); the
``tanh`` bound lets one full swing of information be worth at most about one
step of progress per unit weight, and at ``W_obs = 1.5`` gave a 24 % lower
mean covariance trace over a common window than ``W_obs = 0`` with the goal
reached in 98 % of 50 runs. Longer horizons make circling pay again (see
:class:`~magopt.guidance.planners.dp.DPPlanner`'s hybrid rule).

With ``normalize=False`` the terms are the paper's raw ones:
``G_j = d_j^2`` (m^2) and ``I_j = m(x_j)`` (``m(path)`` once for ``"fisher"``).

Sequences with a predicted position outside :meth:`GuidanceProblem.inside`
are infeasible: the numpy face gives them an infinite cost. The CasADi face
cannot see the map edge (its B-spline is 0 outside the grid): NLP
transcriptions add the bounds of :attr:`GuidanceProblem.inner_bounds` as
constraints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt._validate import position
from magopt.errors import InvalidInputError
from magopt.estimation.vehicle import Unicycle, as_poses
from magopt.guidance import objectives as obj
from magopt.guidance.objectives import LIE_ORDERS, METRICS
from magopt.maps.grid import MagneticMap

if TYPE_CHECKING:
    import casadi

__all__ = ["METRICS", "CostNormalization", "GuidanceProblem"]


@dataclass(frozen=True)
class CostNormalization:
    """The constants that make the two cost terms dimensionless (plain floats).

    Parameters
    ----------
    step_length : float
        ``l = V dt``, metres; the goal term is divided by it.
    info_center : float
        Median of the metric over the map lattice (0 when not normalised).
    info_scale : float
        Interquartile range of the metric over the lattice (1 when not normalised).
    eps : float
        Grammian determinant regularisation, (nT/m)^4 (:func:`magopt.guidance.objectives.regularization`),
        computed even when not normalising.
    prior_std : float
        Prior position standard deviation of the ``"fisher"`` metric, metres.
    samples : int
        Lattice samples behind ``info_center`` and ``info_scale``.
    pose_median, pose_iqr : float
        Median and IQR of the per-pose metric over the lattice, always
        computed (see :meth:`GuidanceProblem.information_level`).
    """

    step_length: float
    info_center: float
    info_scale: float
    eps: float
    prior_std: float
    samples: int
    pose_median: float
    pose_iqr: float


def _nonneg(name: str, v: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v) or v < 0:
        raise InvalidInputError(f"{name} must be a finite number >= 0, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class GuidanceProblem:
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
        Information metric of the Grammian, one of :data:`METRICS`.
    sigma : float
        Magnetometer noise standard deviation, nT (> 0), used by the Fisher metric
        and by filters built from the problem. Paper: 100.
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
        Prior position standard deviation of the ``"fisher"`` metric, metres;
        ``None`` means the larger map spacing.
    regularization : float
        Grammian determinant regularisation relative to its median over the
        map (> 0), see :func:`magopt.guidance.objectives.regularization`.
    squash : bool
        With ``normalize``, pass the standardised information term through
        ``tanh`` so that, like the goal term, it lies in ``(-1, 1)`` per step
        (see the module notes). Ignored when ``normalize=False``.

    Notes
    -----
    See the module notes for the cost and its normalisation; the constants
    are in :attr:`normalization`.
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
    regularization: float = 1e-3
    squash: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.map, MagneticMap):
            raise InvalidInputError(f"map must be a MagneticMap, got {type(self.map).__name__}")
        if not isinstance(self.vehicle, Unicycle):
            raise InvalidInputError(f"vehicle must be a Unicycle, got {type(self.vehicle).__name__}")
        g = position("goal", self.goal)
        object.__setattr__(self, "goal", g)
        object.__setattr__(self, "w_goal", _nonneg("w_goal", self.w_goal))
        object.__setattr__(self, "w_obs", _nonneg("w_obs", self.w_obs))
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise InvalidInputError(f"horizon must be an integer >= 1 (steps), got {self.horizon!r}")
        obj.check_metric(self.metric)
        if not (isinstance(self.sigma, (int, float)) and math.isfinite(self.sigma) and self.sigma > 0):
            raise InvalidInputError(f"sigma must be a positive noise level in nT, got {self.sigma!r}")
        if isinstance(self.lie_order, bool) or not isinstance(self.lie_order, (int, np.integer)) or (
            int(self.lie_order) not in LIE_ORDERS
        ):
            raise InvalidInputError(f"lie_order must be one of {LIE_ORDERS}, got {self.lie_order!r}")
        if not isinstance(self.normalize, (bool, np.bool_)):
            raise InvalidInputError(f"normalize must be True or False, got {self.normalize!r}")
        if not isinstance(self.squash, (bool, np.bool_)):
            raise InvalidInputError(f"squash must be True or False, got {self.squash!r}")
        cell = max(self.map.spacing)
        if self.goal_radius is None:
            object.__setattr__(self, "goal_radius", cell)
        elif not (math.isfinite(self.goal_radius) and self.goal_radius > 0):
            raise InvalidInputError(f"goal_radius must be a positive length in metres, got {self.goal_radius!r}")
        if self.margin is None:
            object.__setattr__(self, "margin", cell)
        else:
            _nonneg("margin", self.margin)
        if self.prior_std is None:
            object.__setattr__(self, "prior_std", cell)
        elif isinstance(self.prior_std, bool) or not (
            isinstance(self.prior_std, (int, float, np.floating))
            and math.isfinite(self.prior_std)
            and self.prior_std > 0
        ):
            raise InvalidInputError(f"prior_std must be a positive length in metres, got {self.prior_std!r}")
        if isinstance(self.regularization, bool) or not (
            isinstance(self.regularization, (int, float, np.floating))
            and math.isfinite(self.regularization)
            and self.regularization > 0
        ):
            raise InvalidInputError(f"regularization must be a positive number, got {self.regularization!r}")
        if not bool(self.inside(g[None, :])[0]):
            (x0, x1), (y0, y1) = self.map.bounds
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
        if np.any(okf):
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
        import dataclasses

        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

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
        veh = self.vehicle
        prior = float(self.prior_std)  # type: ignore[arg-type]
        st = obj.info_statistics(
            self.map,
            self.metric,
            speed=veh.speed,
            dt=veh.dt,
            order=int(self.lie_order),
            sigma=float(self.sigma),
            prior_std=prior,
            horizon=int(self.horizon),
            bounds=self.inner_bounds,
            relative_eps=float(self.regularization),
        )
        ell = veh.step_length
        if self.metric == "fisher":
            pm, pi = self._pose_statistics(st.eps, prior)
        else:
            pm, pi = st.center, st.scale
        if not self.normalize:
            return CostNormalization(ell, 0.0, 1.0, st.eps, prior, 0, pm, pi)
        return CostNormalization(ell, st.center, st.scale, st.eps, prior, st.samples, pm, pi)

    def _pose_statistics(self, eps: float, prior: float) -> tuple[float, float]:
        poses = obj.lattice(self.inner_bounds, self.map.spacing)
        poses = poses[self.map.contains(poses[:, :2])]
        if poses.shape[0] == 0:
            return 0.0, 1.0
        g, _ = self._derivatives(poses[:, :2])
        vals = obj.fisher_metric(np.einsum("ni,nj->nij", g, g) / float(self.sigma) ** 2, prior)
        return obj.robust_statistics(vals)

    @property
    def stage_additive(self) -> bool:
        """Whether the cost is a sum of stage costs (every metric but ``"fisher"``)."""
        return self.metric != "fisher"

    # ---------------------------------------------------------------- numpy face
    def _derivatives(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # the bicubic table at positions clamped to the grid's bounding box (masks ignored:
        # feasibility is decided separately by :meth:`inside`)
        (x0, x1), (y0, y1) = self.map.bounds
        px = np.ascontiguousarray(np.clip(xy[:, 0], x0, x1))
        py = np.ascontiguousarray(np.clip(xy[:, 1], y0, y1))
        _, g, h = self.map.table.evaluate(px, py, 2)
        return g, h

    def metric_values(self, poses: ArrayLike) -> NDArray[np.float64]:
        """Raw information metric at poses (not normalised, not weighted).

        Parameters
        ----------
        poses : array_like, shape (N, 3)
            ``[x, y, theta]``; positions outside the grid are clamped to it.

        Returns
        -------
        ndarray, shape (N,)
            The Grammian metric; for ``"fisher"`` the bound after a single
            reading at each pose.
        """
        p = as_poses(poses)
        nz = self.normalization
        g, h = self._derivatives(p[:, :2])
        if self.metric == "fisher":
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
    def squashed(self) -> bool:
        """Whether the normalised information term goes through ``tanh`` (``normalize and squash``)."""
        return bool(self.normalize and self.squash)

    def _squash(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.tanh(z) if self.squashed else z

    def _casadi_squash(self, z: Any) -> Any:
        import casadi as ca

        return ca.tanh(z) if self.squashed else z

    def _distance(self, xy: NDArray[np.float64], g: NDArray[np.float64]) -> NDArray[np.float64]:
        tiny = (1e-6 * self.normalization.step_length) ** 2
        dx = xy[..., 0] - g[0]
        dy = xy[..., 1] - g[1]
        return np.sqrt(dx * dx + dy * dy + tiny)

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
            For ``metric="fisher"``, which is not stage-additive (use :meth:`path_cost`).
        """
        if not self.stage_additive:
            raise InvalidInputError("metric 'fisher' is accumulated over the path; use path_cost / casadi_path_cost")
        g = self.goal_for(goal)
        prev = as_poses(pose_prev, "pose_prev")
        cur = as_poses(pose, "pose")
        nz = self.normalization
        if self.normalize:
            gt = (self._distance(cur[:, :2], g) - self._distance(prev[:, :2], g)) / nz.step_length
        else:
            gt = np.sum((cur[:, :2] - g) ** 2, axis=1)
        it = self._squash((self.metric_values(cur) - nz.info_center) / nz.info_scale)
        return gt, it

    def feasible(self, states: ArrayLike) -> NDArray[np.bool_]:
        """Whether every predicted position of each path keeps the map margin.

        Parameters
        ----------
        states : array_like, shape (B, H + 1, 3) or (H + 1, 3)
            Paths; the start ``states[:, 0]`` is not checked.

        Returns
        -------
        ndarray of bool, shape (B,) (or a 0-d array for one path)
            ``True`` where all of ``states[:, 1:]`` are :meth:`inside`.
        """
        st = np.asarray(states, dtype=float)
        return np.all(self.inside(st[..., 1:, :2]), axis=-1)

    def path_cost(
        self, states: ArrayLike, goal: ArrayLike | None = None, check_feasible: bool = True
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

        Returns
        -------
        cost : ndarray, shape (B,)
            ``W_goal * sum G + W_obs * sum I``; ``inf`` for infeasible paths.
        terms : dict of str to ndarray, shape (B,)
            ``"goal"`` and ``"obs"``, weighted, summing to ``cost`` (``"obs"``
            is ``inf`` for infeasible paths).
        """
        st = np.asarray(states, dtype=float)
        if st.ndim != 3 or st.shape[2] != 3 or st.shape[1] < 2:
            raise InvalidInputError(f"states must have shape (B, H + 1, 3) with H >= 1, got {st.shape}")
        g = self.goal_for(goal)
        b, n1, _ = st.shape
        h = n1 - 1
        nz = self.normalization
        if self.normalize:
            d = self._distance(st[:, :, :2], g)
            goal_sum = np.sum(np.diff(d, axis=1), axis=1) / nz.step_length
        else:
            goal_sum = np.sum(np.sum((st[:, 1:, :2] - g) ** 2, axis=2), axis=1)
        ok = self.feasible(st) if check_feasible else np.ones(b, dtype=bool)
        if self.w_obs > 0:
            stage = st[:, 1:, :].reshape(-1, 3)
            if self.stage_additive:
                vals = self.metric_values(stage).reshape(b, h)
                info_sum = np.sum(self._squash((vals - nz.info_center) / nz.info_scale), axis=1)
            else:
                gr, _ = self._derivatives(stage[:, :2])
                info = np.einsum("ni,nj->nij", gr, gr) / float(self.sigma) ** 2
                val = obj.fisher_metric(info.reshape(b, h, 2, 2).sum(axis=1), nz.prior_std)
                info_sum = (h if self.normalize else 1.0) * self._squash((val - nz.info_center) / nz.info_scale)
            obs = self.w_obs * info_sum
        else:
            obs = np.zeros(b)
        goal_t = self.w_goal * goal_sum
        obs = np.where(ok, obs, np.inf)
        cost = np.where(ok, goal_t + obs, np.inf)
        return cost, {"goal": goal_t, "obs": obs}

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

    # --------------------------------------------------------------- CasADi face
    @cached_property
    def _casadi_h(self) -> casadi.Function:
        return obj.casadi_field(self.map)

    @cached_property
    def _casadi_obs(self) -> casadi.Function:
        veh = self.vehicle
        return obj.casadi_grammian_function(
            self._casadi_h, veh.speed, veh.dt, int(self.lie_order), self.metric, self.normalization.eps
        )

    @cached_property
    def _casadi_info(self) -> casadi.Function:
        return obj.casadi_information_function(self._casadi_h, float(self.sigma))

    def casadi_field(self) -> casadi.Function:
        """Return the map as a CasADi function ``h(p)`` that can be differentiated four times.

        Returns
        -------
        casadi.Function
            See :func:`magopt.guidance.objectives.casadi_field` (0 outside the grid).
        """
        return self._casadi_h

    def casadi_observability(self) -> casadi.Function:
        """CasADi function ``pose (3,) -> (O, O_G, metric)`` (raw, not normalised).

        Returns
        -------
        casadi.Function
            See :func:`magopt.guidance.objectives.casadi_grammian_function`.
        """
        if not self.stage_additive:
            raise InvalidInputError("metric 'fisher' has no per-pose Grammian metric; use casadi_path_cost")
        return self._casadi_obs

    def _casadi_goal(self, goal: Any) -> Any:
        import casadi as ca

        if goal is None:
            return ca.DM(self.goal_xy)
        if isinstance(goal, (ca.MX, ca.SX, ca.DM)):
            return goal
        return ca.DM(position("goal", goal))

    def _casadi_dist(self, p: Any, g: Any) -> Any:
        import casadi as ca

        tiny = (1e-6 * self.normalization.step_length) ** 2
        return ca.sqrt((p[0] - g[0]) ** 2 + (p[1] - g[1]) ** 2 + tiny)

    def casadi_stage_terms(self, pose_prev: Any, pose: Any, goal: Any = None) -> tuple[casadi.MX, casadi.MX]:
        """Unweighted goal and information terms of one stage (CasADi face of :meth:`stage_terms`).

        Parameters
        ----------
        pose_prev : casadi.MX, shape (3, 1)
            Pose before the step.
        pose : casadi.MX, shape (3, 1)
            Pose after the step.
        goal : casadi.MX or array_like, shape (2,), optional
            Goal (a parameter symbol is fine); default the problem's.

        Returns
        -------
        goal_term, info_term : casadi.MX
            Scalars.
        """
        if not self.stage_additive:
            raise InvalidInputError("metric 'fisher' is accumulated over the path; use casadi_path_cost")
        g = self._casadi_goal(goal)
        nz = self.normalization
        if self.normalize:
            gt = (self._casadi_dist(pose, g) - self._casadi_dist(pose_prev, g)) / nz.step_length
        else:
            gt = (pose[0] - g[0]) ** 2 + (pose[1] - g[1]) ** 2
        _, _, val = self._casadi_obs(pose)
        it = self._casadi_squash((val - nz.info_center) / nz.info_scale)
        return gt, it

    def casadi_stage_cost(self, pose_prev: Any, pose: Any, goal: Any = None) -> casadi.MX:
        """Weighted stage cost ``W_goal G + W_obs I`` (CasADi).

        Parameters
        ----------
        pose_prev : casadi.MX, shape (3, 1)
            Pose before the step.
        pose : casadi.MX, shape (3, 1)
            Pose after the step.
        goal : casadi.MX or array_like, shape (2,), optional
            Goal; default the problem's.

        Returns
        -------
        casadi.MX
            Scalar; summed over ``j = 1 .. H`` it equals :meth:`path_cost` to round-off.
        """
        gt, it = self.casadi_stage_terms(pose_prev, pose, goal)
        if self.w_obs == 0:
            return self.w_goal * gt
        return self.w_goal * gt + self.w_obs * it

    def casadi_path_cost(self, states: Any, goal: Any = None) -> tuple[Any, dict[str, Any]]:
        """Cost of a symbolic path (CasADi face of :meth:`path_cost`), any metric.

        Parameters
        ----------
        states : casadi.MX, shape (3, H + 1)
            Poses ``x_0 .. x_H`` as columns (e.g. multiple-shooting variables).
        goal : casadi.MX or array_like, shape (2,), optional
            Goal; default the problem's.

        Returns
        -------
        cost : casadi.MX
            Scalar.
        terms : dict
            Weighted ``"goal"`` and ``"obs"`` (scalars).
        """
        import casadi as ca

        n1 = int(states.shape[1])
        if int(states.shape[0]) != 3 or n1 < 2:
            raise InvalidInputError(f"states must be a (3, H + 1) CasADi matrix with H >= 1, got {states.shape}")
        g = self._casadi_goal(goal)
        h = n1 - 1
        nz = self.normalization
        goal_sum: Any = 0
        info_sum: Any = 0
        if self.stage_additive:
            for j in range(1, n1):
                gt, it = self.casadi_stage_terms(states[:, j - 1], states[:, j], g)
                goal_sum = goal_sum + gt
                info_sum = info_sum + it
        else:
            p = 1.0 / nz.prior_std**2
            F = ca.DM.eye(2) * p
            for j in range(1, n1):
                if self.normalize:
                    goal_sum = goal_sum + (
                        self._casadi_dist(states[:, j], g) - self._casadi_dist(states[:, j - 1], g)
                    ) / nz.step_length
                else:
                    goal_sum = goal_sum + (states[0, j] - g[0]) ** 2 + (states[1, j] - g[1]) ** 2
                F = F + self._casadi_info(states[0:2, j])
            a = F[0, 0]
            b = 0.5 * (F[0, 1] + F[1, 0])
            d = F[1, 1]
            val = (a + d) / (a * d - b * b)
            info_sum = (h if self.normalize else 1.0) * self._casadi_squash((val - nz.info_center) / nz.info_scale)
        goal_t = self.w_goal * goal_sum
        obs_t = self.w_obs * info_sum if self.w_obs > 0 else ca.MX(0)
        return goal_t + obs_t, {"goal": goal_t, "obs": obs_t}

    def casadi_horizon_cost(self, x0: Any, omegas: Any, goal: Any = None) -> tuple[Any, dict[str, Any]]:
        """Cost of a symbolic yaw-rate sequence from a start pose (single shooting).

        Parameters
        ----------
        x0 : casadi.MX or array_like, shape (3,)
            Start pose.
        omegas : casadi.MX, shape (H,)
            Yaw rates, rad/s.
        goal : casadi.MX or array_like, shape (2,), optional
            Goal; default the problem's.

        Returns
        -------
        cost : casadi.MX
            Scalar, equal to :meth:`horizon_cost` to round-off.
        terms : dict
            Weighted ``"goal"`` and ``"obs"``.
        """
        import casadi as ca

        x = x0 if isinstance(x0, (ca.MX, ca.SX)) else ca.DM(np.asarray(x0, dtype=float).reshape(3))
        cols: list[Any] = [x]
        for k in range(int(omegas.numel())):
            x = self.vehicle.casadi_step(x, omegas[k])
            cols.append(x)
        return self.casadi_path_cost(ca.horzcat(*cols), goal)
