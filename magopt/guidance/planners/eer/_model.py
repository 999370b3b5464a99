"""What one EER planning call shares across its search tree: arcs per level, reading model, cost terms, margin.

The motion is one :class:`~magopt.guidance.planners.eer.arcs.Arcs` per
look-ahead level (the problem's horizon split into ``depth`` arcs); the
reading model the map (with its heading model), the noise of each arc's
readings and, on grids, the diffusion kernels and the cell-averaged
likelihood. The goal term is the problem's own
(:meth:`~magopt.guidance.problem.GuidanceProblem.goal_cost`) of the yaw-rate
sequence rolled out from the belief mean, exactly as DP and the NLP score
it; the information term is the arc's expected entropy reduction standardised
against what the map offers the current belief (:func:`info_statistics`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from magopt.guidance.planners.eer._kernels import read_grid, read_units
from magopt.guidance.planners.eer.arcs import Arcs
from magopt.guidance.problem import GuidanceProblem

__all__ = ["EER_SCALE_FLOOR", "Setup", "info_statistics", "lattice_gradients", "lattice_squares", "split_horizon"]

#: Smallest interquartile range of the reference EER, nats: below it a map offers no information
#: worth standardising (a flat map), and quadrature round-off (1e-6 nats) must not be amplified.
EER_SCALE_FLOOR = 1e-3


def split_horizon(horizon: int, depth: int) -> tuple[int, ...]:
    """Split ``horizon`` steps into ``depth`` arcs as evenly as possible, longer arcs first.

    Parameters
    ----------
    horizon : int
        Look-ahead, steps (>= 1).
    depth : int
        Arcs (``1 <= depth <= horizon``).

    Returns
    -------
    tuple of int
        The arc lengths in steps, summing to ``horizon``.

    Examples
    --------
    >>> split_horizon(5, 1), split_horizon(5, 2), split_horizon(6, 3)
    ((5,), (3, 2), (2, 2, 2))
    """
    q, r = divmod(int(horizon), int(depth))
    return tuple(q + 1 if i < r else q for i in range(int(depth)))


def lattice_gradients(problem: GuidanceProblem, n: int = 48) -> NDArray[np.float64]:
    """Map gradients on a fixed lattice of at most ``n x n`` feasible positions, nT/m, shape (M, 2).

    Parameters
    ----------
    problem : GuidanceProblem
        Map and margin (positions must be :meth:`~GuidanceProblem.inside`).
    n : int
        Lattice points per axis (at most the grid's node count).

    Returns
    -------
    ndarray, shape (M, 2)
        Gradients at the feasible lattice positions (all of the lattice when none is feasible).
    """
    (x0, x1), (y0, y1) = problem.inner_bounds
    xs = problem.map.x
    ys = problem.map.y
    nx = max(2, min(n, xs.size))
    ny = max(2, min(n, ys.size))
    gx, gy = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny))
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    ok = problem.inside(xy)
    if np.any(ok):
        xy = xy[ok]
    g = problem.map.gradient(xy, outside="clamp")
    return np.asarray(g[np.all(np.isfinite(g), axis=1)], dtype=float)


def lattice_squares(grads: NDArray[np.float64]) -> NDArray[np.float64]:
    """Products ``[g_x^2, g_x g_y, g_y^2]`` of lattice gradients, nT^2/m^2, shape (3, M).

    Parameters
    ----------
    grads : ndarray, shape (M, 2)
        Lattice gradients, nT/m (:func:`lattice_gradients`).

    Returns
    -------
    ndarray, shape (3, M)
        The products, for :func:`info_statistics`.
    """
    gx = grads[:, 0]
    gy = grads[:, 1]
    return np.stack([gx * gx, gx * gy, gy * gy])


def info_statistics(
    grads: NDArray[np.float64],
    cov_xy: NDArray[np.float64],
    sigma: float,
    squares: NDArray[np.float64] | None = None,
) -> tuple[float, float]:
    """Median and interquartile range over the map of a reading's EER for a belief of covariance ``cov_xy``.

    For a linear field under a Gaussian belief a reading's expected entropy
    reduction is ``ln(1 + g^T P g / sigma^2) / 2`` nats (its mutual
    information with the position). Taken over the map's lattice gradients
    ``g`` with the current belief's covariance ``P``, its median and IQR say
    what a reading typically reveals *on this map, to this belief*: the
    EER planner's information term is the arc's EER standardised by them, as
    DP's is the Grammian metric standardised over the same kind of lattice.
    Both are free of the map's units, extent and noise level.

    Parameters
    ----------
    grads : ndarray, shape (M, 2)
        Lattice gradients, nT/m (:func:`lattice_gradients`).
    cov_xy : ndarray, shape (2, 2)
        Position covariance of the predicted belief, m^2.
    sigma : float
        Noise of the arc's reading, nT.
    squares : ndarray, shape (3, M), optional
        ``[g_x^2, g_x g_y, g_y^2]`` of ``grads`` (nT^2/m^2), when the caller keeps them
        (a planner's lattice is fixed; the quadratic form is then three products).

    Returns
    -------
    median, iqr : float
        Nats; ``iqr >= EER_SCALE_FLOOR``.
    """
    n = grads.shape[0]
    if n == 0:
        return 0.0, 1.0
    if squares is None:
        squares = lattice_squares(grads)
    q = cov_xy[0, 0] * squares[0] + (cov_xy[0, 1] + cov_xy[1, 0]) * squares[1] + cov_xy[1, 1] * squares[2]
    # the quartiles of e = log1p(q) / 2 (numpy's linear rule): e is monotone in q, so only the
    # order statistics around the three ranks are needed (a partition, not a sort of e)
    pos = np.array([0.25, 0.5, 0.75]) * (n - 1)
    k0 = np.floor(pos).astype(np.int64)
    k1 = np.minimum(k0 + 1, n - 1)
    ks = np.unique(np.concatenate([k0, k1]))
    part = np.partition(q, ks)
    e0 = 0.5 * np.log1p(np.maximum(part[k0] / float(sigma) ** 2, 0.0))
    e1 = 0.5 * np.log1p(np.maximum(part[k1] / float(sigma) ** 2, 0.0))
    q25, q50, q75 = e0 + (pos - k0) * (e1 - e0)
    return float(q50), max(float(q75 - q25), EER_SCALE_FLOOR)


@dataclass
class Setup:
    """What one planning call shares across the tree.

    ``arcs``, ``kernels`` and ``sigma`` are those of the level being searched
    (the search sets them from ``level_arcs``, ``level_kernels`` and
    ``level_sigma``); ``root_pose`` is the belief mean the yaw-rate sequences
    are rolled out from for the goal term and the margin.
    """

    problem: GuidanceProblem
    level_arcs: list[Arcs]
    level_kernels: list[tuple[NDArray[np.float64], NDArray[np.float64]]]
    level_sigma: list[float]
    level_info_weight: list[float]  # sum of the problem's information stage weights over each level's steps
    area: float
    z_step: float
    use_heading: bool
    mass_floor: float
    subcells: int
    cell_likelihood: bool
    goal: NDArray[np.float64]
    root_pose: NDArray[np.float64]
    info_center: list[float]  # per level: median of the reference EER, nats
    info_scale: list[float]  # per level: IQR of the reference EER, nats
    arcs: Arcs = field(init=False)
    kernels: tuple[NDArray[np.float64], NDArray[np.float64]] = field(init=False)
    sigma: float = field(init=False)
    nodes: int = 0
    _path_cache: dict[bytes, tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]] = field(
        init=False, default_factory=dict, repr=False
    )

    def __post_init__(self) -> None:
        self.use_level(0)

    @property
    def depth(self) -> int:
        """Arcs in the look-ahead."""
        return len(self.level_arcs)

    def use_level(self, level: int) -> None:
        """Select the arcs, diffusion kernels and reading noise of a look-ahead level.

        Parameters
        ----------
        level : int
            The level, 0 = the root.
        """
        self.arcs = self.level_arcs[level]
        self.kernels = self.level_kernels[level]
        self.sigma = self.level_sigma[level]

    def read(
        self,
        pos0: NDArray[np.float64],
        head0: NDArray[np.float64],
        dx: NDArray[np.float64],
        dy: NDArray[np.float64],
        cell: tuple[float, float] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """Predicted noise-free readings ``(A, N)`` at the arc ends (NaN outside) and, with ``cell``, the widths.

        One compiled pass (:func:`~magopt.guidance.planners.eer._kernels.read_units`): the map's
        value (with its heading model when :attr:`use_heading`) and, with ``cell`` (the cell
        sides, metres), the cell-averaged likelihood widths ``(A, N)`` of the reading noise
        :attr:`sigma`, nT (``None`` without ``cell``).
        """
        if self.use_heading:
            return read_units(self.problem.map, pos0, dx, dy, head0=head0, turn=self.arcs.turn,
                              sigma=self.sigma, cell=cell)
        return read_units(self.problem.map, pos0, dx, dy, sigma=self.sigma, cell=cell)

    def read_grid(
        self,
        xc: NDArray[np.float64],
        yc: NDArray[np.float64],
        offsets: NDArray[np.float64],
        headings: NDArray[np.float64],
        ddx: NDArray[np.float64],
        ddy: NDArray[np.float64],
        units: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]],
        cell: tuple[float, float] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """:meth:`read` for the whole cells of a grid node, by column and row (:func:`~._kernels.read_grid`)."""
        turn = self.arcs.turn if self.use_heading else None
        return read_grid(self.problem.map, xc, yc, offsets, headings, ddx, ddy, units, turn=turn,
                         sigma=self.sigma, cell=cell)

    def paths(self, prefix: NDArray[np.float64]) -> NDArray[np.float64]:
        """Return the rollouts from :attr:`root_pose` of ``prefix`` followed by each arc of the level.

        Parameters
        ----------
        prefix : ndarray, shape (k,)
            Yaw rates of the arcs chosen so far, rad/s.

        Returns
        -------
        ndarray, shape (A, len(prefix) + m + 1, 3)
            The mean-pose paths, m, m, rad.
        """
        om = self.arcs.omega
        seq = np.concatenate([np.broadcast_to(prefix, (om.shape[0], prefix.size)), om], axis=1)
        return self.problem.vehicle.rollout(self.root_pose, seq)

    def mean_paths(
        self, prefix: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
        """Return :meth:`paths`, :meth:`feasible` and :meth:`goal_terms` of ``prefix`` and the level's arcs.

        The reading branches of one action share their prefix (the mean path does not
        depend on the reading), so the three are computed once per prefix and call.

        Parameters
        ----------
        prefix : ndarray, shape (k,)
            Yaw rates of the arcs chosen so far, rad/s.

        Returns
        -------
        paths : ndarray, shape (A, k + m + 1, 3)
            The mean-pose paths.
        feasible : ndarray of bool, shape (A,)
            Whether each keeps the map margin.
        goal : ndarray, shape (A,)
            The weighted goal terms.
        """
        key = prefix.tobytes()
        hit = self._path_cache.get(key)
        if hit is None:
            paths = self.paths(prefix)
            hit = (paths, self.feasible(paths), self.goal_terms(paths))
            self._path_cache[key] = hit
        return hit

    def goal_terms(self, paths: NDArray[np.float64]) -> NDArray[np.float64]:
        """Return the problem's weighted goal term of each path (:meth:`GuidanceProblem.goal_cost`).

        Parameters
        ----------
        paths : ndarray, shape (A, n + 1, 3)
            Mean-pose paths.

        Returns
        -------
        ndarray, shape (A,)
            The weighted goal terms.
        """
        return np.asarray(self.problem.goal_cost(paths, self.goal), dtype=float)

    def feasible(self, paths: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Return whether each mean-pose path keeps the map margin (:meth:`GuidanceProblem.feasible`).

        Parameters
        ----------
        paths : ndarray, shape (A, n + 1, 3)
            Mean-pose paths.

        Returns
        -------
        ndarray of bool, shape (A,)
            ``True`` where feasible.
        """
        return np.asarray(self.problem.feasible(paths), dtype=bool)

    def info_terms(self, eer: NDArray[np.float64], level: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the unweighted information term of each arc of ``level`` and its standardised EER.

        With ``problem.normalize`` the term is ``w_l * squash((median - EER) / IQR)``
        (``w_l`` the level's summed stage weights, ``m`` steps for uniform
        weights; negative = informative, like DP's), else the paper's raw
        ``(1/2)^EER``.

        Parameters
        ----------
        eer : ndarray, shape (A,)
            Expected entropy reduction of each arc, nats.
        level : int
            Look-ahead level.

        Returns
        -------
        term, z : ndarray, shape (A,)
            The term and ``(median - EER) / IQR`` (NaN where the EER is NaN).
        """
        z = (self.info_center[level] - eer) / self.info_scale[level]
        ez = np.where(np.isfinite(eer), eer, 0.0)
        if self.problem.normalize:
            zz = np.where(np.isfinite(z), z, 0.0)
            term = self.level_info_weight[level] * self.problem.squash_term(zz)
        else:
            with np.errstate(over="ignore"):
                term = np.power(0.5, ez)
        return np.asarray(term, dtype=float), z
