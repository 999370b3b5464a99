r"""Expected-entropy-reduction (EER) guidance, after Burgard et al. (1997) and the paper's section on EER.

At each call the planner scores a small set of yaw rates ``actions_deg`` by

.. math::

    J(a) = W_{obs}\,(1/2)^{EER(bel, a)} + W_{goal}\,G(a),\qquad
    EER(bel, a) = H(bel) - E_z\big[H(bel_{a,z})\big],

where ``bel_{a,z}`` is the belief after the motion of action ``a`` and the
reading ``z`` it would see, ``H`` is the histogram entropy of the position
(nats, :mod:`magopt.estimation.belief` conventions) and ``G`` the goal term.

Sign convention. ``EER`` is the expected entropy *reduction*: positive when
the reading is expected to remove uncertainty (about 0 over flat ground), so
``(1/2)^EER`` falls below one and minimising ``J`` favours informative
actions. The paper writes ``EER = E_z[H(bel_{k+1})] - H(bel_k)`` and
minimises ``W_obs (1/2)^EER``; taken literally that prefers the *least*
informative action, against the paper's own text and figures (the EER path
"takes a longer path in order to obtain more information"), so the sign
there is a slip and this module uses the one the method needs. The
information-free change ``E_z[H] - H`` is ``-EER``.

What an action is: a short arc
------------------------------
In eq. (1) the position at ``k + 1`` depends on the heading at ``k``, not on
the yaw rate at ``k``: a literal one-step look-ahead moves every candidate to
the *same* next position (and 5 cm barely moves mass between 0.25 m cells),
so it cannot tell the actions apart. Each action is therefore scored over an
**arc** of ``arc_steps`` steps, by default about one cell of travel
(``round(cell / step_length)``, 5 steps of 5 cm on the 0.25 m lab grid; 10
steps of 50 m on a 500 m airborne grid):

* ``arc="turn"`` (default): rotate-then-translate, the yaw rate is applied at
  the first step and ``0`` at the others, so the arcs fan out at the headings
  the closed loop could really hold next (``±40 deg/s`` turns by 40 deg);
* ``arc="hold"``: the yaw rate is held for the whole arc (with the paper's
  40 deg/s and 1 s steps that is a 200 deg curl over five steps).

``arc_steps=1, arc="hold"`` is the paper's literal one-step policy.

Beliefs
-------
``belief="grid"`` computes on a :class:`~magopt.estimation.grid_belief.GridBelief`: a
:class:`~magopt.estimation.grid_belief.GridBelief` given to :meth:`EERPlanner.plan`
(e.g. from :class:`~magopt.estimation.grid_filter.GridFilter`) is used as is; a
:class:`~magopt.estimation.belief.ParticleBelief` is binned to a ``window`` of cells of
side ``cell`` around its mean (default 41 x 41 cells of the map spacing, the
paper's 0.25 m on its lab map), optionally with ``heading_bins`` layers. The
motion of an arc moves every layer rigidly (exact, no interpolation) and
convolves the masses with the arc's process noise (a discrete Gaussian of
variance ``arc_steps * sigma_xy^2``). ``belief="particles"`` computes on the
weighted particles themselves (a grid belief is turned into one particle per
occupied cell): each particle follows the arc with its own heading (no
sampled noise, so a plan is deterministic) and the entropy is the histogram
entropy of its cell in the frame that moves with the belief (the cells of the
current belief). In both cases motion alone changes the entropy by the same
amount for every action, so the actions differ only by what their readings
reveal. The heading spread enters only through the per-layer (per-particle)
headings; heading noise during the arc is not modelled.

Quadrature over the predicted reading
--------------------------------------
The reading is ``z = h(x) + v`` with ``v ~ N(0, sigma^2)``, so its predictive
density is the mixture ``sum_i q_i N(z; h_i, s_i^2)`` over the predicted
cells (particles) ``i``; ``s_i = sigma`` for particles, and for grid cells the
width of the cell-averaged likelihood, ``s_i^2 = sigma^2 + g_i^T diag(dx^2,
dy^2) g_i / 12`` (``g_i`` the map gradient: the reading may come from anywhere
in the cell; see ``cell_likelihood``), which keeps a 0.25 m cell on a
1000 nT/m slope from looking as sharp as a point. All posteriors share one uniform grid of ``z`` nodes
with spacing ``z_step * sigma`` (default ``sigma / 2``) covering every
``h_i ± 6 sigma``; the expectation is the trapezoid rule on that grid with
weights ``p(z_t)`` renormalised to one. A node ``t`` only receives the cells
within ``6 sigma`` of it, so the cost is ``O(A N 12 / z_step)`` for ``A``
actions and ``N`` cells, not ``O(A N Z)``. The trapezoid rule on a uniform
grid converges geometrically for these Gaussian-smooth integrands: against a
brute-force Monte-Carlo expectation (exact posteriors, 10^5 draws) the error
is at the Monte-Carlo noise (a few 1e-3 nats, see ``tests/test_eer.py``), and
halving ``z_step`` changes the result by less than 1e-6 nats. The 6 sigma
cut drops a relative ``2e-9`` of each likelihood.

The readings of an arc (``readings``, default one per step) are modelled as
one reading at the arc's end with noise ``sigma / sqrt(readings)``: a 1-D
quadrature instead of a ``readings``-dimensional one. This is a modelling
approximation, measured against a Monte-Carlo expectation over the five
separate readings at the five step positions (particle beliefs of sd 0.12-0.3 m
on the lab map): within 0.1 nats where the gradient is steady over the arc,
but up to 0.5 nats low where it turns within one cell (the lab's table, where
readings at different points carry complementary gradient directions); the
ordering of the actions was kept in three of four test beliefs.

The cost and its normalisation
------------------------------
With ``problem.normalize`` (the default) the two terms mean the same on any
map: ``(1/2)^EER`` is already scale free (an entropy *difference*), and the
goal term is the **progress** toward the goal in units of the look-ahead's
path length,

.. math::

    G = \frac{Dist(\hat x_{end}) - Dist(\hat x_{now})}{D\,L},\qquad L = m\,V\,\Delta t,

so ``G`` lies in ``[-1, 1]`` (``-1`` heads straight at the goal) on a 6 m lab
with 0.25 m cells and on a 100 km survey with 500 m cells alike, and for a
short or a long mission alike; ``D`` is the depth and ``m`` the arc length in
steps. ``W_obs / W_goal = r`` then reads: one arc of lost progress is worth
``1 / (r ln 2)`` nats of expected entropy reduction (for small EER). ``Dist``
is measured, as in the paper, from the most probable position of the
*predicted* belief (the heaviest cell after the motion, before the reading).

``goal_scale="remaining"`` divides the progress by the remaining distance
instead (``max(Dist(now), D L)``): relative progress. It is scale free too,
but not free of the mission length: on the 4.5 m lab mission it makes the
paper's ratios 0.5-2 detour strongly (measured: +0.23 to +0.29 nats of total
entropy reduction over ``W_obs = 0``, 10-45 % longer paths, all runs reach the
goal), while on a 290 m mission across the ``field`` map (145 arcs) ratios
1 and 2 wander after information and miss the goal in 2000 steps. The default
``"arc"`` keeps the trade-off per arc the same everywhere; with it the lab
mission needs larger ratios for the same detours (``W_obs = 1.5``: +0.06
nats, ``W_obs = 4``: +0.26 nats, all runs reaching the goal; numbers from 30
paired seeds, see ``examples/paper/lab_eer.py``).

With ``problem.normalize=False`` the cost is the paper's raw
``W_obs (1/2)^EER + W_goal Dist`` with ``Dist`` in metres (whose balance
depends on the map's units and scale).

Looking further ahead (``depth > 1``)
-------------------------------------
Expectimax over ``depth`` arcs: at each node every action is scored as above;
the ``beam`` best actions (all actions at the root unless ``root_beam`` is
set) are expanded into ``branches`` readings, the conditional means of equal-
probability strata of the predicted-reading distribution (a stratified
quadrature of ``E_z``), and each posterior is searched again. The value is

.. math::

    Q(b, a) = \frac{W_{obs}}{D}(1/2)^{EER(b, a)} + E_z[V(b_{a,z})],\qquad
    V(b) = \min_a Q(b, a),

with ``W_goal G`` of the predicted belief added at the last arc, so depth 1 is
exactly the paper's cost and ``W_obs / W_goal`` means the same at any depth.
The returned plan follows, after the first arc, the most probable reading
branch.

Examples
--------
>>> import numpy as np, magopt as mo
>>> from magopt.guidance.planners.eer import EERPlanner
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5))
>>> plan = EERPlanner(prob).plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.omega.shape, plan.states.shape, plan.status.value
((5,), (6, 3), 'optimal')
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from magopt.errors import InvalidInputError
from magopt.estimation.belief import Belief, ParticleBelief, as_belief
from magopt.estimation.grid_belief import GridBelief, as_cell, discrete_gaussian
from magopt.estimation.vehicle import wrap_angle
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.problem import GuidanceProblem

__all__ = ["EERPlanner", "arc_omegas", "expected_posterior_entropy"]

_RCUT = 6.0  # likelihood cut, in sigmas
_PAD = 4  # cells kept around a grid node's occupied cells (the arc's diffusion reaches 1-3)
_MAX_Z = 200_000  # most z nodes of one quadrature grid


# ============================================================================ the quadrature kernel
@numba.njit(cache=True)
def _zsums(h, q, sig, starts, z0, dz, rcut, e, s, buf):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Accumulate, per z node, the evidence ``e_t = sum_l S_lt`` and ``s_t = sum_l S_lt log S_lt``.

    ``S_lt = sum_{i in label l} (q_i / sig_i) exp(-(z_t - h_i)^2 / (2 sig_i^2))``; units sorted by
    label with boundaries ``starts``; ``h`` and ``sig`` of shape (A, N), ``e``, ``s`` (A, nz).
    Along the uniform z nodes the Gaussian is advanced by the exact recurrence
    ``g_{k+1} = g_k c_k, c_{k+1} = c_k exp(-d^2)`` (``d = dz / sig``): two products per node
    instead of an ``exp``.
    """
    na = h.shape[0]
    nz = e.shape[1]
    nl = starts.size - 1
    for a in range(na):
        for lab in range(nl):
            i0 = starts[lab]
            i1 = starts[lab + 1]
            single = i1 - i0 == 1
            lo = nz
            hi_t = -1
            for i in range(i0, i1):
                qi = q[i]
                hi = h[a, i]
                si = sig[a, i]
                if qi <= 0.0 or not (hi == hi) or not (si > 0.0):
                    continue
                inv = 1.0 / si
                wd = rcut * si
                t0 = max(math.ceil((hi - wd - z0) / dz), 0)
                t1 = min(math.floor((hi + wd - z0) / dz), nz - 1)
                if t1 < t0:
                    continue
                d = dz * inv
                r = (z0 + t0 * dz - hi) * inv
                g = qi * inv * math.exp(-0.5 * r * r)
                c = math.exp(-r * d - 0.5 * d * d)
                dec = math.exp(-d * d)
                if single:
                    lq = math.log(qi * inv)
                    for t in range(t0, t1 + 1):
                        e[a, t] += g
                        s[a, t] += g * (lq - 0.5 * r * r)
                        g *= c
                        c *= dec
                        r += d
                else:
                    lo = min(lo, t0)
                    hi_t = max(hi_t, t1)
                    for t in range(t0, t1 + 1):
                        buf[t] += g
                        g *= c
                        c *= dec
            if not single:
                for t in range(lo, hi_t + 1):
                    sv = buf[t]
                    if sv > 0.0:
                        e[a, t] += sv
                        s[a, t] += sv * math.log(sv)
                    buf[t] = 0.0


@dataclass(frozen=True)
class _ZGrid:
    z0: float
    dz: float
    e: NDArray[np.float64]  # (A, nz) evidence (unnormalised)
    eh: NDArray[np.float64]  # (A,) expected posterior entropy, nats

    def z(self) -> NDArray[np.float64]:
        return self.z0 + self.dz * np.arange(self.e.shape[1], dtype=np.float64)


def _quadrature(
    h: NDArray[np.float64],
    q: NDArray[np.float64],
    starts: NDArray[np.int64],
    sigma: float,
    area: float,
    z_step: float,
    sig: NDArray[np.float64] | None = None,
) -> _ZGrid:
    """Compute the expected posterior entropy per action on a shared z grid (see module notes).

    ``sigma`` is the reading noise; ``sig`` (A, N), when given, the per-unit
    likelihood widths (>= sigma) of the cell-averaged likelihood.
    """
    na = h.shape[0]
    sg = np.full(h.shape, sigma) if sig is None else sig
    live = q > 0
    hv = h[:, live]
    ok = np.isfinite(hv)
    if not np.any(ok):
        return _ZGrid(0.0, 1.0, np.zeros((na, 1)), np.full(na, math.nan))
    pad = _RCUT * float(np.max(sg[:, live][ok]))
    lo = float(hv[ok].min()) - pad
    hi = float(hv[ok].max()) + pad
    dz = max(z_step * sigma, (hi - lo) / _MAX_Z)
    nz = math.floor((hi - lo) / dz) + 2
    e = np.zeros((na, nz))
    s = np.zeros((na, nz))
    buf = np.zeros(nz)
    _zsums(np.ascontiguousarray(h), np.ascontiguousarray(q), np.ascontiguousarray(sg), starts, lo, dz, _RCUT, e, s, buf)
    tot = e.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        elog = np.where(e > 0, e * np.log(np.where(e > 0, e, 1.0)), 0.0)
        eh = math.log(area) - (s - elog).sum(axis=1) / tot
    eh[~(tot > 0)] = math.nan
    return _ZGrid(lo, dz, e, eh)


def _label_starts(labels: NDArray[np.int64]) -> NDArray[np.int64]:
    """Boundaries of runs of equal values in sorted ``labels``."""
    if labels.size == 0:
        return np.zeros(1, dtype=np.int64)
    cut = np.flatnonzero(np.diff(labels)) + 1
    out: NDArray[np.int64] = np.concatenate([[0], cut, [labels.size]]).astype(np.int64)
    return out


def _hist_entropy(mass: NDArray[np.float64], starts: NDArray[np.int64], area: float) -> float:
    m = np.add.reduceat(mass, starts[:-1]) if mass.size else mass
    m = m[m > 0]
    tot = float(m.sum())
    m = m / tot
    return float(-np.sum(m * (np.log(m) - math.log(area))))


def expected_posterior_entropy(
    h: ArrayLike,
    mass: ArrayLike,
    sigma: float,
    cell_area: float,
    labels: ArrayLike | None = None,
    z_step: float = 0.5,
) -> NDArray[np.float64]:
    """Compute the expected histogram entropy after one scalar reading, ``E_z[H(bel | z)]``, in nats.

    Parameters
    ----------
    h : array_like, shape (N,) or (A, N)
        Predicted noise-free reading of each unit (cell or particle), nT, for
        ``A`` candidate motions; NaN marks a unit outside the map (zero likelihood).
    mass : array_like, shape (N,)
        Prior probability of each unit (normalised here).
    sigma : float
        Reading noise standard deviation, nT (> 0).
    cell_area : float
        Area of a histogram cell, m^2.
    labels : array_like of int, shape (N,), optional
        Histogram cell of each unit (units sharing a label are pooled); default
        every unit its own cell.
    z_step : float
        Quadrature node spacing in units of ``sigma`` (> 0; see the module notes).

    Returns
    -------
    ndarray, shape (A,)
        Expected posterior entropy per motion (NaN when every unit is outside the map).

    Examples
    --------
    >>> import numpy as np
    >>> flat = expected_posterior_entropy(np.zeros(4), np.full(4, 0.25), 100.0, 1.0)
    >>> bool(np.isclose(flat[0], np.log(4.0)))
    True
    >>> steep = expected_posterior_entropy([0.0, 1e4, 2e4, 3e4], np.full(4, 0.25), 100.0, 1.0)
    >>> bool(abs(steep[0]) < 1e-6)
    True
    """
    hh = np.atleast_2d(np.asarray(h, dtype=float))
    q = np.asarray(mass, dtype=float).reshape(-1)
    if hh.shape[1] != q.size:
        raise InvalidInputError(f"h must have N = {q.size} columns like mass, got shape {hh.shape}")
    if not np.all(np.isfinite(q)) or np.any(q < 0) or not q.sum() > 0:
        raise InvalidInputError("mass must be finite, >= 0 and not all zero")
    if not (math.isfinite(sigma) and sigma > 0):
        raise InvalidInputError(f"sigma must be a positive noise level in nT, got {sigma!r}")
    if not (math.isfinite(cell_area) and cell_area > 0):
        raise InvalidInputError(f"cell_area must be a positive area in m^2, got {cell_area!r}")
    if not (math.isfinite(z_step) and 0 < z_step <= 2):
        raise InvalidInputError(f"z_step must be in (0, 2] (units of sigma), got {z_step!r}")
    lab = np.arange(q.size) if labels is None else np.asarray(labels).reshape(-1).astype(np.int64)
    if lab.shape != q.shape:
        raise InvalidInputError(f"labels must have shape ({q.size},), got {lab.shape}")
    order = np.argsort(lab, kind="stable")
    q = q[order] / q.sum()
    return _quadrature(hh[:, order], q, _label_starts(lab[order]), float(sigma), float(cell_area), z_step).eh


# ============================================================================ arcs
def arc_omegas(actions: ArrayLike, steps: int, arc: str = "turn") -> NDArray[np.float64]:
    """Yaw-rate sequences of the candidate arcs.

    Parameters
    ----------
    actions : array_like, shape (A,)
        Yaw rates, rad/s.
    steps : int
        Arc length in steps (>= 1).
    arc : {"turn", "hold"}
        ``"turn"``: the yaw rate at the first step, then 0; ``"hold"``: held throughout.

    Returns
    -------
    ndarray, shape (A, steps)
        Yaw rates, rad/s.

    Examples
    --------
    >>> arc_omegas([0.5], 3, "turn").tolist(), arc_omegas([0.5], 3, "hold").tolist()
    ([[0.5, 0.0, 0.0]], [[0.5, 0.5, 0.5]])
    """
    a = np.asarray(actions, dtype=float).reshape(-1)
    out = np.zeros((a.size, int(steps)))
    if arc == "hold":
        out[:] = a[:, None]
    elif arc == "turn":
        out[:, 0] = a
    else:
        raise InvalidInputError(f"arc must be 'turn' or 'hold', got {arc!r}")
    return out


@dataclass(frozen=True)
class _Arcs:
    omega: NDArray[np.float64]  # (A, m)
    c: NDArray[np.float64]  # (A,) sum_j cos(phi_j) * V dt
    s: NDArray[np.float64]  # (A,)
    turn: NDArray[np.float64]  # (A,) total heading change
    phi: NDArray[np.float64]  # (A, m) heading offset at the start of step j

    def displacement(self, theta: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Arc displacement (A, N) in x and y for headings (N,)."""
        ct, st = np.cos(theta)[None, :], np.sin(theta)[None, :]
        return self.c[:, None] * ct - self.s[:, None] * st, self.s[:, None] * ct + self.c[:, None] * st


def _arcs(omega: NDArray[np.float64], step: float, dt: float) -> _Arcs:
    phi = np.concatenate([np.zeros((omega.shape[0], 1)), np.cumsum(omega * dt, axis=1)[:, :-1]], axis=1)
    return _Arcs(
        omega=omega,
        c=step * np.cos(phi).sum(axis=1),
        s=step * np.sin(phi).sum(axis=1),
        turn=omega.sum(axis=1) * dt,
        phi=phi,
    )


# ============================================================================ belief nodes
@dataclass
class _Pred:
    """A node's belief moved along every arc (before the reading)."""

    mass: NDArray[np.float64]  # (N,) prior of each unit (action independent)
    starts: NDArray[np.int64]  # label boundaries of the units
    pos0: NDArray[np.float64]  # (N, 2) unit positions before the motion
    head0: NDArray[np.float64]  # (N,)
    dx: NDArray[np.float64]  # (A, N) displacement
    dy: NDArray[np.float64]
    h: NDArray[np.float64]  # (A, N) predicted reading (NaN outside the map)
    sig: NDArray[np.float64] | None = None  # (A, N) likelihood width per unit, nT (None: the reading noise)
    extra: dict[str, NDArray[np.int64]] = field(default_factory=dict)

    def likelihood(self, a: int, z: float, sigma: float) -> NDArray[np.float64]:
        """Unnormalised posterior weights of the units for reading ``z`` after arc ``a``."""
        sg = sigma if self.sig is None else self.sig[a]
        r = (z - self.h[a]) / sg
        with np.errstate(invalid="ignore"):
            w = self.mass * np.exp(-0.5 * r * r) / sg
        w[~np.isfinite(w)] = 0.0
        return w

    def most_probable(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Most probable position now ``(2,)`` and after each arc ``(A, 2)``: heaviest cell's mean."""
        lm = np.add.reduceat(self.mass, self.starts[:-1])
        k = int(np.argmax(lm))
        sl = slice(int(self.starts[k]), int(self.starts[k + 1]))
        w = self.mass[sl] / float(self.mass[sl].sum())
        p0 = w @ self.pos0[sl]
        return p0, p0[None, :] + np.column_stack([self.dx[:, sl] @ w, self.dy[:, sl] @ w])


class _Node:
    """Common interface of grid and particle nodes."""

    entropy: float
    pose: NDArray[np.float64]  # mean pose (3,)

    def predict(self, plan: _Setup) -> _Pred:  # pragma: no cover - interface
        raise NotImplementedError

    def child(self, pred: _Pred, a: int, arcs: _Arcs, weights: NDArray[np.float64]) -> _Node:  # pragma: no cover
        raise NotImplementedError


def _mean_pose(pos: NDArray[np.float64], head: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    tot = float(w.sum())
    th = math.atan2(float(w @ np.sin(head)), float(w @ np.cos(head)))
    return np.array([float(w @ pos[:, 0]) / tot, float(w @ pos[:, 1]) / tot, th])


class _GridNode(_Node):
    def __init__(
        self,
        p: NDArray[np.float64],
        xc: NDArray[np.float64],
        yc: NDArray[np.float64],
        offsets: NDArray[np.float64],
        headings: NDArray[np.float64],
        cell: tuple[float, float],
    ) -> None:
        # crop the window to the occupied cells plus a margin for the arc's diffusion
        occ_y = np.flatnonzero(p.any(axis=(0, 2)))
        occ_x = np.flatnonzero(p.any(axis=(0, 1)))
        j0, j1 = max(int(occ_y[0]) - _PAD, 0), min(int(occ_y[-1]) + _PAD + 1, p.shape[1])
        i0, i1 = max(int(occ_x[0]) - _PAD, 0), min(int(occ_x[-1]) + _PAD + 1, p.shape[2])
        p = p[:, j0:j1, i0:i1]
        self.p = p
        self.cell = cell
        area = cell[0] * cell[1]
        self.xc = xc[i0:i1]
        self.yc = yc[j0:j1]
        xc, yc = self.xc, self.yc
        self.offsets = offsets
        self.headings = headings
        self.area = area
        marg = p.sum(axis=0).ravel()
        marg = marg[marg > 0]
        marg = marg / marg.sum()
        self.entropy = float(-np.sum(marg * (np.log(marg) - math.log(area))))
        lm = p.sum(axis=(1, 2))
        tot = float(lm.sum())
        mx = float(np.sum(p.sum(axis=1) @ xc) + lm @ offsets[:, 0]) / tot
        my = float(np.sum(p.sum(axis=2) @ yc) + lm @ offsets[:, 1]) / tot
        self.pose = np.array([mx, my, math.atan2(float(lm @ np.sin(headings)), float(lm @ np.cos(headings)))])

    def predict(self, plan: _Setup) -> _Pred:
        pc = self.p
        for ax, ker in ((-1, plan.kernels[0]), (-2, plan.kernels[1])):
            if ker.size > 1:
                pc = ndimage.convolve1d(pc, ker, axis=ax, mode="constant", cval=0.0)
        thr = plan.mass_floor * float(pc.max())
        j, i, k = np.nonzero(np.transpose(pc, (1, 2, 0)) > thr)  # sorted by cell, then layer
        nx = pc.shape[2]
        mass = pc[k, j, i]
        mass = mass / mass.sum()
        lab = j * nx + i
        pos0 = np.column_stack([self.xc[i] + self.offsets[k, 0], self.yc[j] + self.offsets[k, 1]])
        s = plan.subcells
        if s > 1:
            # each cell read at s x s points spread uniformly over it (its mass shared equally)
            u = (np.arange(s) + 0.5) / s - 0.5
            sub = np.stack(np.meshgrid(u * self.cell[0], u * self.cell[1]), axis=-1).reshape(-1, 2)
            pos0 = (pos0[:, None, :] + sub[None, :, :]).reshape(-1, 2)
            mass = np.repeat(mass / (s * s), s * s)
            k = np.repeat(k, s * s)
            lab = np.repeat(lab, s * s)
        starts = _label_starts(lab)
        head0 = self.headings[k]
        # displacement per layer, gathered per unit
        ddx, ddy = plan.arcs.displacement(self.headings)
        dx, dy = ddx[:, k], ddy[:, k]
        h, g = plan.read(pos0, head0, dx, dy, gradient=plan.cell_likelihood)
        sig = None
        if g is not None:
            # cell-averaged likelihood: the reading anywhere in a (sub)cell, linearised map
            var = (g[..., 0] ** 2 * self.cell[0] ** 2 + g[..., 1] ** 2 * self.cell[1] ** 2) / (12.0 * s * s)
            sig = np.sqrt(plan.sigma**2 + var)
        return _Pred(mass, starts, pos0, head0, dx, dy, h, sig, {"j": j, "i": i, "k": k[:: s * s]})

    def child(self, pred: _Pred, a: int, arcs: _Arcs, weights: NDArray[np.float64]) -> _Node:
        j, i, k = pred.extra["j"], pred.extra["i"], pred.extra["k"]
        p = np.zeros_like(self.p)
        w = weights.reshape(j.size, -1).sum(axis=1)
        p[k, j, i] = np.where(w >= 1e-300, w, 0.0)
        ddx, ddy = arcs.displacement(self.headings)
        off = self.offsets + np.column_stack([ddx[a], ddy[a]])
        return _GridNode(p, self.xc, self.yc, off, self.headings + arcs.turn[a], self.cell)


class _ParticleNode(_Node):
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
        self.entropy = _hist_entropy(w, starts, area)
        self.pose = _mean_pose(pos, head, w)

    def predict(self, plan: _Setup) -> _Pred:
        dx, dy = plan.arcs.displacement(self.head)
        h, _ = plan.read(self.pos, self.head, dx, dy)
        return _Pred(self.w, self.starts, self.pos, self.head, dx, dy, h)

    def child(self, pred: _Pred, a: int, arcs: _Arcs, weights: NDArray[np.float64]) -> _Node:
        pos = self.pos + np.column_stack([pred.dx[a], pred.dy[a]])
        return _ParticleNode(pos, self.head + arcs.turn[a], weights, self.starts, self.area)


# ============================================================================ search
@dataclass
class _Setup:
    """What one planning call shares across the tree."""

    problem: GuidanceProblem
    arcs: _Arcs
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
        d = np.hypot(mp[..., 0] - self.goal[0], mp[..., 1] - self.goal[1])
        if self.scale > 0:
            if self.relative:
                return (d - self.ref_dist) / max(self.ref_dist, self.scale)
            return (d - self.ref_dist) / self.scale
        return d

    def feasible(self, pose: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether the mean pose's arcs keep the map margin, per action."""
        th = pose[2] + self.arcs.phi  # (A, m)
        step = self.problem.vehicle.step_length
        px = pose[0] + step * np.cumsum(np.cos(th), axis=1)
        py = pose[1] + step * np.cumsum(np.sin(th), axis=1)
        return np.all(self.problem.inside(np.stack([px, py], axis=-1)), axis=1)


@dataclass
class _Result:
    value: float
    action: int
    q: NDArray[np.float64]  # (A,) values (inf where pruned or infeasible)
    q1: NDArray[np.float64]  # (A,) one-arc scores
    eer: NDArray[np.float64]  # (A,)
    obs: NDArray[np.float64]
    goal: NDArray[np.float64]
    branches: dict[int, list[tuple[float, _Result]]] = field(default_factory=dict)


def _strata(zg: _ZGrid, a: int, k: int) -> list[tuple[float, float]]:
    """``k`` representative readings (conditional means of equal-probability strata) and their weights."""
    e = zg.e[a]
    tot = float(e.sum())
    if not tot > 0:
        return []
    z = zg.z()
    c = (np.cumsum(e) - 0.5 * e) / tot
    idx = np.minimum((c * k).astype(np.int64), k - 1)
    m = np.bincount(idx, weights=e, minlength=k)
    mz = np.bincount(idx, weights=e * z, minlength=k)
    return [(float(mz[i] / m[i]), float(m[i] / tot)) for i in range(k) if m[i] > 0]


# ============================================================================ the planner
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
        if belief not in ("grid", "particles"):
            raise InvalidInputError(f"belief must be 'grid' or 'particles', got {belief!r}")
        if arc not in ("turn", "hold"):
            raise InvalidInputError(f"arc must be 'turn' or 'hold', got {arc!r}")
        self.problem = problem
        self.actions_deg = tuple(float(a) for a in acts)
        self.belief = belief
        self.depth = _count(depth, "depth")
        self.cell = max(problem.map.spacing) if cell is None else as_cell(cell, "cell")[0]
        if cell is not None and as_cell(cell)[0] != as_cell(cell)[1]:
            raise InvalidInputError("cell must be one side length (square cells)")
        step = problem.vehicle.step_length
        self.arc_steps = max(1, round(self.cell / step)) if arc_steps is None else _count(arc_steps, "arc_steps")
        self.arc = arc
        win = (window, window) if isinstance(window, (int, np.integer)) and not isinstance(window, bool) else window
        try:
            wy, wx = win  # type: ignore[misc]
        except (TypeError, ValueError):
            msg = f"window must be an int or a pair (ny, nx) of cell counts, got {window!r}"
            raise InvalidInputError(msg) from None
        self.window = (_count(wy, "window[0]"), _count(wx, "window[1]"))
        self.heading_bins = None if heading_bins is None else _count(heading_bins, "heading_bins")
        if not (isinstance(z_step, (int, float)) and math.isfinite(z_step) and 0 < z_step <= 2):
            raise InvalidInputError(f"z_step must be in (0, 2] (units of sigma), got {z_step!r}")
        self.z_step = float(z_step)
        self.branches = _count(branches, "branches")
        self.beam = _count(beam, "beam")
        self.root_beam = None if root_beam is None else _count(root_beam, "root_beam")
        if not isinstance(use_heading, (bool, np.bool_)):
            raise InvalidInputError(f"use_heading must be True or False, got {use_heading!r}")
        self.use_heading = bool(use_heading)
        if not (isinstance(mass_floor, (int, float)) and 0 <= mass_floor < 1):
            raise InvalidInputError(f"mass_floor must be in [0, 1), got {mass_floor!r}")
        self.mass_floor = float(mass_floor)
        self.subcells = _count(subcells, "subcells")
        if goal_scale not in ("arc", "remaining"):
            raise InvalidInputError(f"goal_scale must be 'arc' or 'remaining', got {goal_scale!r}")
        self.goal_scale = goal_scale
        if not isinstance(cell_likelihood, (bool, np.bool_)):
            raise InvalidInputError(f"cell_likelihood must be True or False, got {cell_likelihood!r}")
        self.cell_likelihood = bool(cell_likelihood)
        self.readings = self.arc_steps if readings is None else _count(readings, "readings")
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

    def _node(self, belief: Belief) -> _Node:
        if isinstance(belief, GridBelief):
            gb = belief
            if self.belief == "particles":
                return self._particle_node(gb.to_particles())
            return _GridNode(np.asarray(gb.prob), gb.x, gb.y, gb.offsets, gb.headings, gb.cell)
        if not isinstance(belief, ParticleBelief):
            raise InvalidInputError(f"belief must be a ParticleBelief or a GridBelief, got {type(belief).__name__}")
        if self.belief == "particles":
            return self._particle_node(belief)
        gb = GridBelief.from_particles(belief, self.cell, self.window, heading_bins=self.heading_bins)
        return _GridNode(np.asarray(gb.prob), gb.x, gb.y, gb.offsets, gb.headings, gb.cell)

    def _particle_node(self, belief: ParticleBelief) -> _ParticleNode:
        w = belief.weights
        keep = w > 0
        parts = belief.particles[keep]
        w = w[keep]
        ij = np.floor(parts[:, :2] / self.cell).astype(np.int64)
        ij -= ij.min(axis=0)
        lab = ij[:, 1] * (int(ij[:, 0].max()) + 1) + ij[:, 0]
        order = np.argsort(lab, kind="stable")
        return _ParticleNode(
            parts[order, :2].copy(),
            parts[order, 2].copy(),
            w[order] / w.sum(),
            _label_starts(lab[order]),
            self.cell * self.cell,
        )

    def _setup(self, node: _Node, goal: NDArray[np.float64]) -> _Setup:
        prob = self.problem
        veh = prob.vehicle
        arcs = _arcs(self._omega, veh.step_length, veh.dt)
        if isinstance(node, _GridNode):
            area = node.area
            dxc, dyc = node.cell
            var = (self.arc_steps * veh.sigma_xy**2 / dxc**2, self.arc_steps * veh.sigma_xy**2 / dyc**2)
        else:
            area = self.cell * self.cell
            var = (0.0, 0.0)
        scale = self.depth * self.arc_steps * veh.step_length if prob.normalize else 0.0
        return _Setup(
            problem=prob,
            arcs=arcs,
            sigma=float(prob.sigma) / math.sqrt(self.readings),
            area=area,
            z_step=self.z_step,
            use_heading=self.use_heading and prob.map.has_heading_model,
            kernels=(discrete_gaussian(var[0]), discrete_gaussian(var[1])),
            mass_floor=self.mass_floor,
            subcells=self.subcells if isinstance(node, _GridNode) else 1,
            cell_likelihood=self.cell_likelihood,
            goal=goal,
            depth=self.depth,
            scale=scale,
            relative=self.goal_scale == "remaining",
        )

    def _search(self, node: _Node, setup: _Setup, levels: int, root: bool) -> _Result:
        setup.nodes += 1
        prob = self.problem
        pred = node.predict(setup)
        zg = _quadrature(pred.h, pred.mass, pred.starts, setup.sigma, setup.area, setup.z_step, pred.sig)
        eer = node.entropy - zg.eh
        mp0, mp = pred.most_probable()
        if root and setup.scale > 0:
            setup.ref_dist = float(np.hypot(*(mp0 - setup.goal)))
        feas = setup.feasible(node.pose) & np.isfinite(eer)
        with np.errstate(over="ignore"):
            obs = prob.w_obs * np.power(0.5, np.where(np.isfinite(eer), eer, 0.0)) / setup.depth
        goal_t = prob.w_goal * setup.goal_term(mp) if levels == 1 else np.zeros(len(eer))
        q1 = obs + prob.w_goal * setup.goal_term(mp)
        q1 = np.where(feas, q1, math.inf)
        if levels == 1:
            q = q1
            res = _Result(float(np.min(q)), int(np.argmin(q)), q, q1, eer, obs, goal_t)
            return res
        q = np.full(q1.size, math.inf)
        limit = self.root_beam if root else self.beam
        order = [int(a) for a in np.argsort(q1, kind="stable") if np.isfinite(q1[a])]
        if limit is not None:
            order = order[:limit]
        res = _Result(math.inf, int(np.argmin(q1)), q, q1, eer, obs, goal_t)
        for a in order:
            kids: list[tuple[float, _Result]] = []
            total = 0.0
            for z, wt in _strata(zg, a, self.branches):
                lik = pred.likelihood(a, z, setup.sigma)
                s = float(lik.sum())
                if not s > 0:
                    continue
                child = node.child(pred, a, setup.arcs, lik / s)
                sub = self._search(child, setup, levels - 1, root=False)
                kids.append((wt, sub))
                total += wt * sub.value
            wsum = sum(w for w, _ in kids)
            if kids and wsum > 0:
                q[a] = obs[a] + total / wsum
            res.branches[a] = kids
        if np.any(np.isfinite(q)):
            res.value = float(np.min(q))
            res.action = int(np.argmin(q))
        return res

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
        zg = _quadrature(pred.h, pred.mass, pred.starts, setup.sigma, setup.area, setup.z_step, pred.sig)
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
        res = self._search(node, setup, self.depth, root=True)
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
            omega = self._turn_back(pose)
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
        )

    def _turn_back(self, pose: NDArray[np.float64]) -> NDArray[np.float64]:
        """Arc (of the best action) that ends closest to the map centre."""
        (x0, x1), (y0, y1) = self.problem.map.bounds
        c = np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0])
        veh = self.problem.vehicle
        ends = np.array([veh.rollout(pose, om)[-1, :2] for om in self._omega])
        a = int(np.argmin(np.hypot(*(ends - c).T)))
        out = self._omega[a].copy()
        for _ in range(self.depth - 1):
            out = np.concatenate([out, self._omega[a]])
        return out


def _as_belief(belief: Belief | ArrayLike) -> Belief:
    # concrete classes first: a runtime Protocol check evaluates every property (the entropy included)
    if isinstance(belief, (ParticleBelief, GridBelief)):
        return belief
    return as_belief(belief)


def _count(v: object, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise InvalidInputError(f"{name} must be an integer >= 1, got {v!r}")
    return int(v)
