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

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

from magopt import _aot
from magopt.guidance.planners.eer._grid import gather_units, kernel_symmetric
from magopt.guidance.planners.eer._kernels import read_grid, read_units
from magopt.guidance.planners.eer._paths import mean_paths
from magopt.guidance.planners.eer.arcs import Arcs

if TYPE_CHECKING:  # annotations only: this module imports with numpy and numba alone (magopt._aot)
    from magopt.guidance.planners.eer._nodes import GridNode
    from magopt.guidance.problem import GuidanceProblem

__all__ = ["EER_SCALE_FLOOR", "Setup", "info_statistics", "lattice_gradients", "lattice_squares", "split_horizon"]

#: Smallest interquartile range of the reference EER, nats: below it a map offers no information
#: worth standardising (a flat map), and quadrature round-off (1e-6 nats) must not be amplified.
EER_SCALE_FLOOR = 1e-3

_READ_CACHE_BYTES = 64 * 2**20  # most bytes of shared grid reads one search keeps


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
    # the quartiles of e = log1p(q) / 2 (numpy's linear rule), q = g^T P g: e is monotone in q, so
    # only the order statistics around the three ranks are needed (a compiled selection, not a sort)
    x, frac = _quartile_args(np.ascontiguousarray(squares, dtype=np.float64), float(cov_xy[0, 0]),
                             float(cov_xy[0, 1] + cov_xy[1, 0]), float(cov_xy[1, 1]), float(sigma) ** 2)
    e = 0.5 * np.log1p(x)  # numpy's log1p, as the map statistics always were
    q25, q50, q75 = (float(e[m]) + float(frac[m]) * (float(e[m + 3]) - float(e[m])) for m in range(3))
    return q50, max(q75 - q25, EER_SCALE_FLOOR)


@numba.njit(cache=True, nogil=True)
def _quartile_args(  # pragma: no cover - compiled
    squares: NDArray[np.float64], c00: float, c01: float, c11: float, s2: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``max(q / s2, 0)`` at the order statistics of numpy's linear quartile rule, and its fractions.

    ``q = c00 g_x^2 + c01 g_x g_y + c11 g_y^2`` over the lattice; for each quartile ``p`` the
    position ``pos = p (M - 1)``, ranks ``k0 = floor(pos)`` and ``min(k0 + 1, M - 1)``: returns
    ``x`` (6,) (the three ``k0`` values, then the three ``k1`` values) and ``pos - k0`` (3,).
    """
    n = squares.shape[1]
    ks = np.empty(3, np.int64)
    frac = np.empty(3)
    for m in range(3):
        pos = (0.25 * (m + 1)) * (n - 1)
        ks[m] = math.floor(pos)
        frac[m] = pos - ks[m]
    v0, v1 = _order_statistics(squares, c00, c01, c11, ks)
    x = np.empty(6)
    for m in range(3):
        x[m] = max(v0[m] / s2, 0.0)
        x[m + 3] = max(v1[m] / s2, 0.0)
    return x, frac


@numba.njit(cache=True, nogil=True)
def _order_statistics(  # pragma: no cover - compiled
    squares: NDArray[np.float64], c00: float, c01: float, c11: float, ks: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Order statistics ``k`` and ``min(k + 1, M - 1)`` of ``q = c00 g_x^2 + c01 g_x g_y + c11 g_y^2``, ``k`` in ``ks``.

    ``ks`` ascending; a quickselect per rank on what is right of the rank before (the
    values, not an order, so any selection gives numpy's ``partition`` values).
    """
    n = squares.shape[1]
    q = np.empty(n)
    for t in range(n):
        q[t] = c00 * squares[0, t] + c01 * squares[1, t] + c11 * squares[2, t]
    v0 = np.empty(ks.shape[0])
    v1 = np.empty(ks.shape[0])
    lo = 0
    for m in range(ks.shape[0]):
        k = ks[m]
        _select(q, lo, n, k)
        v0[m] = q[k]
        if k + 1 < n:  # the next order statistic: the smallest right of k
            b = q[k + 1]
            for t in range(k + 2, n):
                b = min(b, q[t])
            v1[m] = b
        else:
            v1[m] = q[k]
        lo = k
    return v0, v1


@numba.njit(cache=True, nogil=True)
def _select(a: NDArray[np.float64], lo: int, hi: int, k: int) -> None:  # pragma: no cover - compiled
    # quickselect (Hoare partition, median-of-three pivot): a[k] the k-th smallest of a[lo:hi],
    # smaller to its left and larger to its right
    while hi - lo > 1:
        mid = (lo + hi - 1) // 2
        x, y, z = a[lo], a[mid], a[hi - 1]
        piv = max(min(x, y), min(max(x, y), z))
        i, j = lo, hi - 1
        while i <= j:
            while a[i] < piv:
                i += 1
            while a[j] > piv:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j + 1
        elif k >= i:
            lo = i
        else:
            return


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
    level_kernel_sym: list[tuple[bool, bool]] | None = None  # per level: scipy's symmetric branch (default: computed)
    share_reads: bool = False  # keep the grid reads of a node's window for the nodes that share its motion
    level_goal_w: list[NDArray[np.float64]] | None = None  # per level: goal stage weights of the path to its end
    arcs: Arcs = field(init=False)
    kernels: tuple[NDArray[np.float64], NDArray[np.float64]] = field(init=False)
    kernel_sym: tuple[bool, bool] = field(init=False)
    sigma: float = field(init=False)
    level: int = field(init=False)
    nodes: int = 0
    _path_cache: dict[bytes, tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]] = field(
        init=False, default_factory=dict, repr=False
    )
    _read_cache: dict[tuple[object, ...], tuple[NDArray[np.float64], NDArray[np.float64] | None]] = field(
        init=False, default_factory=dict, repr=False
    )
    _read_bytes: int = field(init=False, default=0, repr=False)
    _goal_w: dict[int, NDArray[np.float64]] = field(init=False, default_factory=dict, repr=False)
    _disp_cache: dict[tuple[int, bytes], tuple[NDArray[np.float64], NDArray[np.float64]]] = field(
        init=False, default_factory=dict, repr=False
    )
    _particle_reads: dict[tuple[int, int, int], tuple[NDArray[np.float64], ...]] = field(
        init=False, default_factory=dict, repr=False
    )

    def __post_init__(self) -> None:
        if self.level_kernel_sym is None:
            self.level_kernel_sym = [(kernel_symmetric(kx), kernel_symmetric(ky)) for kx, ky in self.level_kernels]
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
        self.level = level
        self.arcs = self.level_arcs[level]
        self.kernels = self.level_kernels[level]
        self.kernel_sym = self.level_kernel_sym[level]  # type: ignore[index]
        self.sigma = self.level_sigma[level]

    def displacement(self, headings: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`Arcs.displacement` of the level's arcs from ``headings`` (rad), kept for the nodes sharing them.

        Parameters
        ----------
        headings : ndarray, shape (L,)
            Start headings, rad.

        Returns
        -------
        dx, dy : ndarray, shape (A, L)
            Displacements, metres.
        """
        key = (self.level, headings.tobytes())
        hit = self._disp_cache.get(key)
        if hit is None:
            hit = self._disp_cache[key] = self.arcs.displacement(headings)
        return hit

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

    def read_particles(
        self, pos: NDArray[np.float64], head: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Displacements ``(A, N)`` of particles at ``pos`` (N, 2) with headings ``head`` and their readings.

        With :attr:`share_reads` the result is kept per level for these very arrays (the reading
        branches of one arc share them, :meth:`ParticleNode.child`); the cache holds the arrays,
        so their identities stay unique while it is used.
        """
        key = (self.level, id(pos), id(head))
        hit = self._particle_reads.get(key) if self.share_reads else None
        if hit is not None and hit[0] is pos and hit[1] is head:
            return hit[2], hit[3], hit[4]
        dx, dy = self.arcs.displacement(head)
        h, _ = self.read(pos, head, dx, dy)
        if self.share_reads:
            self._particle_reads[key] = (pos, head, dx, dy, h)
        return dx, dy, h

    def read_cells(
        self,
        node: GridNode,
        ddx: NDArray[np.float64],
        ddy: NDArray[np.float64],
        units: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]],
        cell: tuple[float, float] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """:meth:`read_grid` of a grid node's units (``units`` in the node's crop), shared across the tree.

        With :attr:`share_reads` (a look-ahead) the reads of every cell of the root's window
        are computed once per level and motion (the layers' offsets and headings: the reading
        branches of one action share them, and so do their subtrees) and gathered for the
        node's units; the numbers are those of a read of the units alone (the same compiled
        operations per cell).
        """
        if not self.share_reads:
            return self.read_grid(node.xc, node.yc, node.offsets, node.headings, ddx, ddy, units, cell)
        wx, wy = node.window
        nl = node.offsets.shape[0]
        key = (self.level, node.offsets.tobytes(), node.headings.tobytes(), cell)
        hit = self._read_cache.get(key)
        if hit is None:
            jj, ii, kk = np.meshgrid(np.arange(wy.size), np.arange(wx.size), np.arange(nl), indexing="ij")
            hit = self.read_grid(wx, wy, node.offsets, node.headings, ddx, ddy,
                                 (jj.ravel(), ii.ravel(), kk.ravel()), cell)
            size = hit[0].nbytes * 2
            while self._read_cache and self._read_bytes + size > _READ_CACHE_BYTES:  # oldest first
                old = self._read_cache.pop(next(iter(self._read_cache)))
                self._read_bytes -= old[0].nbytes * 2
            self._read_cache[key] = hit
            self._read_bytes += size
        j, i, k = units
        oj, oi = node.origin
        h = gather_units(hit[0], j, i, k, oj, oi, wx.size, nl)
        return h, (None if hit[1] is None else gather_units(hit[1], j, i, k, oj, oi, wx.size, nl))

    def mean_paths(
        self, prefix: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
        """Return the mean-pose paths of ``prefix`` then each arc of the level, their margin and goal terms.

        The rollouts from :attr:`root_pose`, :meth:`GuidanceProblem.feasible` and the problem's
        weighted :meth:`GuidanceProblem.goal_cost` of each, in one compiled pass
        (:func:`~magopt.guidance.planners.eer._kernels.mean_paths`). The reading branches of one
        action share their prefix (the mean path does not depend on the reading), so they are
        computed once per prefix and call.

        Parameters
        ----------
        prefix : ndarray, shape (k,)
            Yaw rates of the arcs chosen so far, rad/s.

        Returns
        -------
        paths : ndarray, shape (A, k + m + 1, 3)
            The mean-pose paths, m, m, rad.
        feasible : ndarray of bool, shape (A,)
            Whether each keeps the map margin.
        goal : ndarray, shape (A,)
            The weighted goal terms.
        """
        key = prefix.tobytes()
        hit = self._path_cache.get(key)
        if hit is None:
            n = prefix.size + self.arcs.omega.shape[1]
            gw = None if self.level_goal_w is None else self.level_goal_w[self.level]
            if gw is None or gw.size != n:
                gw = self._goal_w.get(n)
                if gw is None:
                    gw = self._goal_w[n] = np.asarray(self.problem.stage_weights(n)[0], dtype=float)
            hit = mean_paths(self.problem, self.root_pose, prefix, self.arcs.omega, self.goal, gw)
            self._path_cache[key] = hit
        return hit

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


_aot.export(_quartile_args, "eer_quartile_args", (_aot.array("float64", 2), *(numba.float64,) * 4))
