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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError
from magopt.map import MagneticMap
from magopt.planners.base import check_goal
from magopt.vehicle import Unicycle

__all__ = ["METRICS", "GuidanceProblem"]

#: Names of the information metrics of the observability Grammian.
METRICS: tuple[str, ...] = ("inv_det", "neg_logdet", "trace_inv", "min_eig", "fisher")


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
        (see :mod:`magopt.objectives`); ``False`` gives the paper's raw terms.
    lie_order : int
        Number of Lie-derivative rows of the observability matrix (>= 1);
        2 is the paper's zeroth and first order.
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

    def __post_init__(self) -> None:
        if not isinstance(self.map, MagneticMap):
            raise InvalidInputError(f"map must be a MagneticMap, got {type(self.map).__name__}")
        if not isinstance(self.vehicle, Unicycle):
            raise InvalidInputError(f"vehicle must be a Unicycle, got {type(self.vehicle).__name__}")
        g = check_goal(self.goal)
        object.__setattr__(self, "goal", g)
        _nonneg("w_goal", self.w_goal)
        _nonneg("w_obs", self.w_obs)
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise InvalidInputError(f"horizon must be an integer >= 1 (steps), got {self.horizon!r}")
        if self.metric not in METRICS:
            raise InvalidInputError(f"unknown metric {self.metric!r}; allowed: {', '.join(METRICS)}")
        if not (isinstance(self.sigma, (int, float)) and math.isfinite(self.sigma) and self.sigma > 0):
            raise InvalidInputError(f"sigma must be a positive noise level in nT, got {self.sigma!r}")
        if isinstance(self.lie_order, bool) or not isinstance(self.lie_order, int) or self.lie_order < 1:
            raise InvalidInputError(f"lie_order must be an integer >= 1, got {self.lie_order!r}")
        cell = max(self.map.spacing)
        if self.goal_radius is None:
            object.__setattr__(self, "goal_radius", cell)
        elif not (math.isfinite(self.goal_radius) and self.goal_radius > 0):
            raise InvalidInputError(f"goal_radius must be a positive length in metres, got {self.goal_radius!r}")
        if self.margin is None:
            object.__setattr__(self, "margin", cell)
        else:
            _nonneg("margin", self.margin)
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
        g = self.goal_xy if goal is None else check_goal(goal)
        p = np.asarray(xy, dtype=float)
        return np.hypot(p[..., 0] - g[0], p[..., 1] - g[1])
