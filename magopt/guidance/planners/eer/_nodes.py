"""Belief nodes of the EER search: a grid or particle belief, moved along every arc before the reading.

:class:`GridNode` moves each heading layer rigidly and convolves it with the
arc's process noise; :class:`ParticleNode` moves each particle along the arc
with its own heading. Both give a :class:`Pred` (the units, their predicted
readings and likelihood widths) and, for a chosen arc and reading
weights, the child node (see :mod:`magopt.guidance.planners.eer`, "Beliefs").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from magopt.errors import InvalidInputError
from magopt.estimation.belief import Belief, ParticleBelief
from magopt.estimation.grid_belief import GridBelief
from magopt.guidance.planners.eer._grid import diffuse_units, occupied_box, posterior_weights, scatter_cells
from magopt.guidance.planners.eer.quadrature import hist_entropy, label_starts

if TYPE_CHECKING:
    from magopt.guidance.planners.eer._model import Setup
    from magopt.guidance.planners.eer.arcs import Arcs

__all__ = ["GridNode", "Node", "ParticleNode", "Pred", "node_from_belief", "particle_node"]

_NO_KERNEL = np.ones(1)
_PAD = 4  # cells kept around a grid node's occupied cells (the arc's diffusion reaches 1-3)


@dataclass
class Pred:
    """A node's belief moved along every arc (before the reading).

    ``pos0``, ``head0``, ``dx`` and ``dy`` (the units' start poses and displacements) are kept
    where a child needs them (particles, sub-cells); a grid node with whole cells keeps only
    its cell indices in ``extra``.
    """

    mass: NDArray[np.float64]  # (N,) prior of each unit (action independent)
    starts: NDArray[np.int64]  # label boundaries of the units
    pos0: NDArray[np.float64] | None  # (N, 2) unit positions before the motion
    head0: NDArray[np.float64] | None  # (N,)
    dx: NDArray[np.float64] | None  # (A, N) displacement
    dy: NDArray[np.float64] | None
    h: NDArray[np.float64]  # (A, N) predicted reading (NaN outside the map)
    sig: NDArray[np.float64] | None = None  # (A, N) likelihood width per unit, nT (None: the reading noise)
    extra: dict[str, NDArray[np.int64]] = field(default_factory=dict)
    # particle children's positions and headings after each arc, shared by its reading branches
    moved: dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]] = field(default_factory=dict)

    def likelihood(self, a: int, z: float, sigma: float) -> NDArray[np.float64]:
        """Unnormalised posterior weights of the units for reading ``z`` after arc ``a``."""
        sg = sigma if self.sig is None else self.sig[a]
        r = (z - self.h[a]) / sg
        with np.errstate(invalid="ignore"):
            w = self.mass * np.exp(-0.5 * r * r) / sg
        w[~np.isfinite(w)] = 0.0
        return w


class Node:
    """Common interface of grid and particle nodes."""

    entropy: float
    pose: NDArray[np.float64]  # mean pose (3,)

    def predict(self, plan: Setup) -> Pred:  # pragma: no cover - interface
        """Move the belief along every arc of ``plan`` and predict the readings."""
        raise NotImplementedError

    def child(self, pred: Pred, a: int, arcs: Arcs, weights: NDArray[np.float64]) -> Node:  # pragma: no cover
        """Return the posterior node after arc ``a`` with unit weights ``weights`` (the reading's likelihood)."""
        raise NotImplementedError


def _mean_pose(pos: NDArray[np.float64], head: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    tot = float(w.sum())
    th = math.atan2(float(w @ np.sin(head)), float(w @ np.cos(head)))
    return np.array([float(w @ pos[:, 0]) / tot, float(w @ pos[:, 1]) / tot, th])


class GridNode(Node):
    """A grid belief: masses ``p`` (layers, ny, nx) on cell centres ``xc``, ``yc`` (m).

    Each heading layer ``k`` has its own offset ``offsets[k]`` (m, the exact
    rigid motion so far) and heading ``headings[k]`` (rad); ``cell`` is the
    cell size ``(dx, dy)`` in metres. The window is cropped to the occupied
    cells plus a margin for the arc's diffusion; ``origin`` is the (row,
    column) of ``p[:, 0, 0]`` in the root node's window ``window`` (its cell
    centres ``(x, y)``; default ``(xc, yc)``: this node is the root).
    """

    def __init__(
        self,
        p: NDArray[np.float64],
        xc: NDArray[np.float64],
        yc: NDArray[np.float64],
        offsets: NDArray[np.float64],
        headings: NDArray[np.float64],
        cell: tuple[float, float],
        origin: tuple[int, int] = (0, 0),
        window: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    ) -> None:
        # crop the window to the occupied cells plus a margin for the arc's diffusion
        j0, j1, i0, i1 = occupied_box(p, _PAD)
        self.p = np.ascontiguousarray(p[:, j0:j1, i0:i1])
        self.cell = cell
        self.xc = xc[i0:i1]
        self.yc = yc[j0:j1]
        self.offsets = offsets
        self.headings = headings
        self.area = cell[0] * cell[1]
        # where the crop sits in the root's window (the search shares map reads over that window)
        self.origin = (origin[0] + j0, origin[1] + i0)
        self.window = (xc, yc) if window is None else window
        self._disp: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None

    @cached_property
    def entropy(self) -> float:  # type: ignore[override]
        """Histogram entropy of the position, nats (computed on first use: the search does not need it)."""
        marg = self.p.sum(axis=0).ravel()
        marg = marg[marg > 0]
        marg = marg / marg.sum()
        return float(-np.sum(marg * (np.log(marg) - math.log(self.area))))

    @cached_property
    def pose(self) -> NDArray[np.float64]:  # type: ignore[override]
        """Mean pose ``(x, y, theta)``, m, m, rad (computed on first use)."""
        p, xc, yc, offsets, headings = self.p, self.xc, self.yc, self.offsets, self.headings
        lm = p.sum(axis=(1, 2))
        tot = float(lm.sum())
        mx = float(np.sum(p.sum(axis=1) @ xc) + lm @ offsets[:, 0]) / tot
        my = float(np.sum(p.sum(axis=2) @ yc) + lm @ offsets[:, 1]) / tot
        return np.array([mx, my, math.atan2(float(lm @ np.sin(headings)), float(lm @ np.cos(headings)))])

    def predict(self, plan: Setup) -> Pred:
        """Move every layer rigidly along each arc, diffuse it and predict the readings (see :meth:`Node.predict`)."""
        # the arc's diffusion (scipy's convolve1d to the bit) and the cells above the floor sorted by
        # cell then layer in one compiled pass; their masses normalised by numpy's sum
        (kx, ky), (sx, sy) = plan.kernels, plan.kernel_sym
        if sx and sy:
            _, j, i, k, mass = diffuse_units(self.p, kx, ky, plan.mass_floor)
        else:  # an asymmetric kernel (not a discrete Gaussian): scipy diffuses, the kernel selects
            pc = self.p
            for ax, ker in ((-1, kx), (-2, ky)):
                if ker.size > 1:
                    pc = ndimage.convolve1d(pc, ker, axis=ax, mode="constant", cval=0.0)
            _, j, i, k, mass = diffuse_units(np.ascontiguousarray(pc), _NO_KERNEL, _NO_KERNEL, plan.mass_floor)
        mass = mass / mass.sum()
        nx = self.p.shape[2]
        s = plan.subcells
        ddx, ddy = plan.displacement(self.headings)  # (A, layers)
        self._disp = (ddx, ddy)  # for the children (the search moves them along the same arcs)
        # cell-averaged likelihood: the reading anywhere in a (sub)cell, linearised map
        sub_cell = (self.cell[0] / s, self.cell[1] / s) if plan.cell_likelihood else None
        if s == 1:
            # the moved cell centres of a layer form a tensor grid: read by column and row
            starts = np.arange(j.size + 1, dtype=np.int64) if self.p.shape[0] == 1 else label_starts(j * nx + i)
            h, sig = plan.read_cells(self, ddx, ddy, (j, i, k), sub_cell)
            return Pred(mass, starts, None, None, None, None, h, sig, {"j": j, "i": i, "k": k})
        pos0 = np.column_stack([self.xc[i] + self.offsets[k, 0], self.yc[j] + self.offsets[k, 1]])
        # each cell read at s x s points spread uniformly over it (its mass shared equally)
        u = (np.arange(s) + 0.5) / s - 0.5
        sub = np.stack(np.meshgrid(u * self.cell[0], u * self.cell[1]), axis=-1).reshape(-1, 2)
        pos0 = (pos0[:, None, :] + sub[None, :, :]).reshape(-1, 2)
        mass = np.repeat(mass / (s * s), s * s)
        k = np.repeat(k, s * s)
        lab = np.repeat(j * nx + i, s * s)
        starts = label_starts(lab)
        head0 = self.headings[k]
        # displacement per layer, gathered per unit
        dx, dy = ddx[:, k], ddy[:, k]
        h, sig = plan.read(pos0, head0, dx, dy, cell=sub_cell)
        return Pred(mass, starts, pos0, head0, dx, dy, h, sig, {"j": j, "i": i, "k": k[:: s * s]})

    def child(self, pred: Pred, a: int, arcs: Arcs, weights: NDArray[np.float64]) -> Node:
        """Return the posterior node after arc ``a`` (see :meth:`Node.child`)."""
        j, i, k = pred.extra["j"], pred.extra["i"], pred.extra["k"]
        p = np.zeros_like(self.p)
        w = weights.reshape(j.size, -1).sum(axis=1)
        p[k, j, i] = np.where(w >= 1e-300, w, 0.0)
        return self._moved(p, a, arcs)

    def reading_child(self, pred: Pred, a: int, arcs: Arcs, z: float, sigma: float) -> GridNode | None:
        """Return the posterior node after arc ``a`` and reading ``z`` (nT), ``None`` if no cell can give it.

        :meth:`child` with the reading's likelihood (:meth:`Pred.likelihood`, reading noise
        ``sigma``) in one compiled pass, for whole cells (``pred.pos0`` is ``None``).
        """
        j, i, k = pred.extra["j"], pred.extra["i"], pred.extra["k"]
        sig = pred.sig[a] if pred.sig is not None else np.zeros(0)
        w = posterior_weights(pred.mass, pred.h[a], sig, float(sigma), float(z))
        s = float(w.sum())
        if not s > 0:
            return None
        return self._moved(scatter_cells(self.p.shape, w / s, j, i, k), a, arcs)

    def _moved(self, p: NDArray[np.float64], a: int, arcs: Arcs) -> GridNode:
        ddx, ddy = arcs.displacement(self.headings) if self._disp is None else self._disp
        off = self.offsets + np.column_stack([ddx[a], ddy[a]])
        return GridNode(p, self.xc, self.yc, off, self.headings + arcs.turn[a], self.cell, self.origin,
                        self.window)


class ParticleNode(Node):
    """Weighted particles: positions ``pos`` (N, 2) m, headings ``head`` (N,) rad, weights ``w`` (N,).

    The particles are sorted by histogram cell (boundaries ``starts``, cell
    area ``area`` in m^2).
    """

    def __init__(
        self,
        pos: NDArray[np.float64],
        head: NDArray[np.float64],
        w: NDArray[np.float64],
        starts: NDArray[np.int64],
        area: float,
    ) -> None:
        self.pos = pos
        self.head = head
        self.w = w
        self.starts = starts
        self.area = area

    @cached_property
    def entropy(self) -> float:  # type: ignore[override]
        """Histogram entropy of the particles' cells, nats (computed on first use)."""
        return hist_entropy(self.w, self.starts, self.area)

    @cached_property
    def pose(self) -> NDArray[np.float64]:  # type: ignore[override]
        """Weighted mean pose, m, m, rad (computed on first use)."""
        return _mean_pose(self.pos, self.head, self.w)

    def predict(self, plan: Setup) -> Pred:
        """Move every particle along each arc with its own heading and predict the readings."""
        dx, dy, h = plan.read_particles(self.pos, self.head)
        return Pred(self.w, self.starts, self.pos, self.head, dx, dy, h)

    def child(self, pred: Pred, a: int, arcs: Arcs, weights: NDArray[np.float64]) -> Node:
        """Return the posterior node after arc ``a`` (see :meth:`Node.child`).

        The reading branches of one arc share the moved positions and headings (the same arrays),
        so a look-ahead reads the map once for all of them (:meth:`Setup.read_particles`).
        """
        if pred.dx is None or pred.dy is None:  # pragma: no cover - a particle node's Pred keeps them
            raise RuntimeError("a particle node's prediction must keep the displacements")
        moved = pred.moved.get(a)
        if moved is None:
            moved = pred.moved[a] = (self.pos + np.column_stack([pred.dx[a], pred.dy[a]]), self.head + arcs.turn[a])
        return ParticleNode(moved[0], moved[1], weights, self.starts, self.area)


def node_from_belief(
    belief: Belief, mode: str, cell: float, window: tuple[int, int], heading_bins: int | None
) -> Node:
    """Return the search's root node of a belief.

    Parameters
    ----------
    belief : ParticleBelief or GridBelief
        The belief.
    mode : {"grid", "particles"}
        What the expectation is computed on: a grid belief is used as is (or
        turned into one particle per occupied cell), a particle belief is
        binned onto ``window`` cells of side ``cell`` (or used as is).
    cell : float
        Histogram cell side, metres.
    window : (int, int)
        Cells ``(ny, nx)`` a particle belief is binned onto.
    heading_bins : int or None
        Heading layers when binning a particle belief.

    Returns
    -------
    Node
        A :class:`GridNode` or a :class:`ParticleNode`.
    """
    if isinstance(belief, GridBelief):
        gb = belief
        if mode == "particles":
            return particle_node(gb.to_particles(), cell)
        return GridNode(np.asarray(gb.prob), gb.x, gb.y, gb.offsets, gb.headings, gb.cell)
    if not isinstance(belief, ParticleBelief):
        raise InvalidInputError(f"belief must be a ParticleBelief or a GridBelief, got {type(belief).__name__}")
    if mode == "particles":
        return particle_node(belief, cell)
    gb = GridBelief.from_particles(belief, cell, window, heading_bins=heading_bins)
    return GridNode(np.asarray(gb.prob), gb.x, gb.y, gb.offsets, gb.headings, gb.cell)


def particle_node(belief: ParticleBelief, cell: float) -> ParticleNode:
    """Return the particle node of weighted particles, labelled by their cell of side ``cell`` (metres).

    Parameters
    ----------
    belief : ParticleBelief
        The particles (those of zero weight are dropped).
    cell : float
        Histogram cell side, metres.

    Returns
    -------
    ParticleNode
        The node, its particles sorted by cell.
    """
    w = belief.weights
    keep = w > 0
    parts = belief.particles[keep]
    w = w[keep]
    ij = np.floor(parts[:, :2] / cell).astype(np.int64)
    ij -= ij.min(axis=0)
    lab = ij[:, 1] * (int(ij[:, 0].max()) + 1) + ij[:, 0]
    order = np.argsort(lab, kind="stable")
    return ParticleNode(
        parts[order, :2].copy(),
        parts[order, 2].copy(),
        w[order] / w.sum(),
        label_starts(lab[order]),
        cell * cell,
    )
