"""What one EER planning call shares across its search tree: arcs, reading model, goal term, margin.

The motion is the set of :class:`~magopt.guidance.planners.eer.arcs.Arcs`; the
reading model the map (with its heading model), the noise of the arc's
readings and, on grids, the diffusion kernels and the cell-averaged
likelihood; the goal term is the progress of the most probable position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magopt.guidance.planners.eer.arcs import Arcs
from magopt.guidance.problem import GuidanceProblem

__all__ = ["Setup"]


@dataclass
class Setup:
    """What one planning call shares across the tree."""

    problem: GuidanceProblem
    arcs: Arcs
    sigma: float
    area: float
    z_step: float
    use_heading: bool
    kernels: tuple[NDArray[np.float64], NDArray[np.float64]]
    mass_floor: float
    subcells: int
    cell_likelihood: bool
    goal: NDArray[np.float64]
    depth: int
    scale: float  # normalising length of the goal term (m), 0 for the raw paper cost
    relative: bool = False
    ref_dist: float = 0.0  # Dist of the root's most probable position (normalised cost)
    nodes: int = 0

    def read(
        self,
        pos0: NDArray[np.float64],
        head0: NDArray[np.float64],
        dx: NDArray[np.float64],
        dy: NDArray[np.float64],
        gradient: bool = False,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """Predicted noise-free readings ``(A, N)`` at the arc ends (NaN outside) and optionally gradients (A, N, 2)."""
        na, n = dx.shape
        xy = np.empty((na * n, 2))
        xy[:, 0] = (pos0[None, :, 0] + dx).ravel()
        xy[:, 1] = (pos0[None, :, 1] + dy).ravel()
        heading = None
        if self.use_heading:
            heading = (head0[None, :] + self.arcs.turn[:, None]).ravel()
        h = self.problem.map.value(xy, heading=heading, outside="nan").reshape(na, n)
        if not gradient:
            return h, None
        return h, self.problem.map.gradient(xy, outside="nan").reshape(na, n, 2)

    def goal_term(self, mp: NDArray[np.float64]) -> NDArray[np.float64]:
        """Goal term of most probable positions ``mp`` (..., 2): progress (normalised) or the distance (m)."""
        d = np.hypot(mp[..., 0] - self.goal[0], mp[..., 1] - self.goal[1])
        if self.scale > 0:
            if self.relative:
                return (d - self.ref_dist) / max(self.ref_dist, self.scale)
            return (d - self.ref_dist) / self.scale
        return d

    def feasible(self, pose: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether the mean pose's arcs keep the map margin, per action."""
        xy = self.problem.vehicle.rollout(pose, self.arcs.omega)[:, 1:, :2]  # (A, m, 2)
        return np.all(self.problem.inside(xy), axis=1)

