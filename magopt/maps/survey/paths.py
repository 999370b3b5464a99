"""The path structure of a survey: segments along the log, the two spacings of a trajectory survey, CV folds.

A robot log is dense along its paths and empty between them. Two length
scales describe it: the *along-path* spacing ``d_along`` (median distance
between consecutive readings of a path) and the *across-path* spacing
``d_across`` (median distance from a reading to the nearest reading of
another path, or of the same path after it went away and came back). A survey
taken at grid nodes (or scattered stops) has no paths: both are the spacing
of its distinct positions.

Where the paths come from, in order: the survey's ``line`` ids; its ``time``
(sorted, split where the time step jumps); else the order of the readings
when it looks like a log (the median step between consecutive readings is
less than :data:`ORDER_FACTOR` times the median nearest-neighbour distance
of the positions). A path is split wherever a step exceeds
:data:`JUMP_FACTOR` times the median step (a gap in the log).

Cross-validation folds never split readings that lie close together along a
path: the held-out unit is a path segment of length :data:`BLOCK_FACTOR`
``x d_across`` (or, without paths, a square spatial block of that side), so
held-out readings are about as far from the training readings as the
readings of a new run are from the old ones. A survey is *along paths* (a
log) when it has a path order and its positions are not a lattice. Part of
:mod:`magopt.maps.survey`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magopt.errors import SurveyError
from magopt.maps.survey.readings import Survey

__all__ = [
    "BLOCK_FACTOR",
    "JUMP_FACTOR",
    "ORDER_FACTOR",
    "SEGMENT_STEPS",
    "PathInfo",
    "cv_folds",
    "filled_lattice",
    "path_info",
]

ORDER_FACTOR = 3.0  # file order is a log when consecutive steps are this close to the nearest-neighbour spacing
JUMP_FACTOR = 10.0  # a step longer than this many median steps starts a new segment
BLOCK_FACTOR = 4.0  # held-out segment (or block) length in across-path spacings
SEGMENT_STEPS = 25.0  # ... and at least this many along-path steps
_SAMPLE = 4000  # readings sampled to measure d_across
_NEIGHBOURS = 16


@dataclass(frozen=True)
class PathInfo:
    """Path structure of a survey (see the module notes).

    Parameters
    ----------
    order : ndarray of int, shape (N,)
        Reading indices in path order.
    segment : ndarray of int, shape (N,)
        Segment id of each reading (by reading index); ``-1`` for all when the
        survey has no path order.
    arc : ndarray, shape (N,)
        Distance along its segment of each reading, metres.
    d_along : float
        Along-path spacing, metres.
    d_across : float
        Across-path spacing, metres.
    source : str
        ``"line"``, ``"time"``, ``"order"`` (the reading order) or ``"none"``.
    lattice : bool
        The distinct positions sit on a regular lattice of step ``d_along``
        (a survey at grid nodes, e.g. the paper's).
    """

    order: NDArray[np.int64]
    segment: NDArray[np.int64]
    arc: NDArray[np.float64]
    d_along: float
    d_across: float
    source: str
    lattice: bool = False

    @property
    def along_paths(self) -> bool:
        """Whether the survey is a log along paths (it has a path order and is not a lattice walked row by row)."""
        return self.source != "none" and not self.lattice

    @property
    def block(self) -> float:
        """Held-out segment length (or spatial block side), metres.

        ``BLOCK_FACTOR`` across-path spacings, and at least ``SEGMENT_STEPS``
        along-path steps: the middle of a held-out segment is then farther
        from its own path's training readings than from the other paths.
        """
        if self.along_paths:
            return max(BLOCK_FACTOR * self.d_across, SEGMENT_STEPS * self.d_along)
        return BLOCK_FACTOR * self.d_across


def _nn_spacing(pts: NDArray[np.float64]) -> float:
    from scipy.spatial import cKDTree

    u = np.unique(pts, axis=0)
    if u.shape[0] < 2:
        raise SurveyError("all readings lie at one point")
    d, _ = cKDTree(u).query(u, k=2)
    return float(np.median(d[:, 1]))


def _segments(
    pts: NDArray[np.float64], order: NDArray[np.int64], breaks: NDArray[np.bool_]
) -> tuple[NDArray[np.int64], NDArray[np.float64], float]:
    """Segment ids and arc lengths (by reading index) of readings in ``order``; ``breaks[i]`` starts a new path."""
    p = pts[order]
    step = np.hypot(*np.diff(p, axis=0).T)
    moving = step[step > 0]
    d_along = float(np.median(moving)) if moving.size else 0.0
    new = np.concatenate([[True], breaks[1:] | (step > JUMP_FACTOR * max(d_along, 1e-300))])
    seg_sorted = np.cumsum(new) - 1
    arc_sorted = np.concatenate([[0.0], np.cumsum(step)])
    start_arc = arc_sorted[np.flatnonzero(new)]
    arc_sorted = arc_sorted - start_arc[seg_sorted]
    seg = np.empty(order.size, dtype=np.int64)
    arc = np.empty(order.size)
    seg[order] = seg_sorted
    arc[order] = arc_sorted
    return seg, arc, d_along


def _across(pts: NDArray[np.float64], seg: NDArray[np.int64], arc: NDArray[np.float64], d_along: float) -> float:
    """Median distance to the nearest reading of another path (or of this one after a loop); ``inf`` if none."""
    from scipy.spatial import cKDTree

    n = pts.shape[0]
    gen = np.random.default_rng(0)  # a fixed subsample: the spacing is a property of the data
    sample = gen.choice(n, size=min(n, _SAMPLE), replace=False)
    diag = float(np.hypot(*np.ptp(pts, axis=0)))
    h = max(d_along, 1e-9 * diag)
    while h <= diag:
        # thin every path to about one reading per h, so a few neighbours reach across to other paths
        cell = np.floor(arc / h).astype(np.int64)
        key = seg * (int(cell.max()) + 1) + cell
        _, keep = np.unique(key, return_index=True)
        tree = cKDTree(pts[keep])
        k = min(_NEIGHBOURS, keep.size)
        dist, idx = tree.query(pts[sample], k=k)
        j = keep[idx]
        same = (seg[j] == seg[sample][:, None]) & (
            np.abs(arc[j] - arc[sample][:, None]) <= 3.0 * dist + 2.0 * max(h, d_along)
        )
        dist = np.where(same, np.inf, dist)
        best = dist.min(axis=1)
        found = np.isfinite(best)
        if found.mean() >= 0.5:
            return float(np.median(best[found]))
        h *= 2.0
    return math.inf


def path_info(s: Survey) -> PathInfo:
    """Find the paths of a survey and its along- and across-path spacings.

    Parameters
    ----------
    s : Survey
        The readings.

    Returns
    -------
    PathInfo
        Order, segments, arc lengths, spacings (metres) and where the paths came from.
    """
    pts = s.positions
    n = len(s)
    d_nn = _nn_spacing(pts)
    idx = np.arange(n, dtype=np.int64)
    if s.line is not None:
        order = np.lexsort((s.time if s.time is not None else idx, s.line)).astype(np.int64)
        breaks = np.concatenate([[True], np.diff(s.line[order]) != 0])
        source = "line"
    elif s.time is not None:
        order = np.argsort(s.time, kind="stable").astype(np.int64)
        dt = np.diff(s.time[order])
        pos = dt[dt > 0]
        jump = JUMP_FACTOR * float(np.median(pos)) if pos.size else math.inf
        breaks = np.concatenate([[True], dt > jump])
        source = "time"
    else:
        order = idx
        breaks = np.zeros(n, dtype=bool)
        source = "order"
    seg, arc, d_along = _segments(pts, order, breaks)
    if source == "order" and not d_along < ORDER_FACTOR * max(d_nn, 1e-300):
        none = np.full(n, -1, dtype=np.int64)
        return PathInfo(idx, none, np.zeros(n), d_nn, d_nn, "none", _on_lattice(pts, d_nn))
    d_across = _across(pts, seg, arc, d_along)
    if not math.isfinite(d_across):  # one path that never comes back: no across spacing
        d_across = d_along
    d_along = max(d_along, 1e-300)
    return PathInfo(order, seg, arc, d_along, d_across, source, _on_lattice(pts, d_along))


def _on_lattice(pts: NDArray[np.float64], step: float) -> bool:
    """Whether the distinct positions sit on a regular lattice of ``step`` (within 5 % of a step)."""
    u = np.unique(pts, axis=0)
    if not step > 0 or u.shape[0] < 4:
        return False
    q = (u - u.min(axis=0)) / step
    return bool(np.median(np.abs(q - np.round(q))) < 0.05)


def filled_lattice(pts: NDArray[np.float64], step: float) -> bool:
    """Whether lattice positions cover an area: most have at least 3 of their 4 lattice neighbours read.

    A grid survey does (interior nodes 4, edges 3); lanes of a log that
    happen to sit on a lattice do not (2 along the lane), and holding out
    single positions of them would leak along the lane.

    Parameters
    ----------
    pts : ndarray, shape (N, 2)
        Positions on a lattice of ``step``, metres.
    step : float
        Lattice step, metres (``> 0``).

    Returns
    -------
    bool
        Whether the median position has 3 or 4 read lattice neighbours.
    """
    u = np.unique(np.round((pts - pts.min(axis=0)) / step).astype(np.int64), axis=0)
    width = int(u[:, 0].max()) + 3
    key = set(((u[:, 1] + 1) * width + u[:, 0] + 1).tolist())
    base = (u[:, 1] + 1) * width + u[:, 0] + 1
    count = sum(
        np.fromiter((int(b) in key for b in base + off), dtype=bool, count=base.size).astype(int)
        for off in (1, -1, width, -width)
    )
    return bool(np.median(count) >= 3)


def cv_folds(
    s: Survey, info: PathInfo, k: int, gen: np.random.Generator, min_block: float = 0.0
) -> tuple[NDArray[np.int64], str]:
    """Assign readings to ``k`` cross-validation folds that cannot leak along a path.

    A log along paths is held out by path segments, scattered readings by
    spatial blocks; a survey at the nodes of a lattice that covers an area
    (most nodes have 3 or 4 read neighbours) by whole nodes (all
    readings at a position together, so repeated headings do not leak). At
    nodes, the map is used between neighbouring nodes that were all read, and
    a held-out node (its neighbours kept) is the situation cross-validation
    must score: a held-out block of nodes is a hole a lattice survey does not
    have, and it rewards the smoothing that fills holes (measured: on a
    lattice survey of a sharp field, block folds chose the heaviest weight
    tried, 1.9x the default's error between the nodes; node folds the default).

    Parameters
    ----------
    s : Survey
        The readings.
    info : PathInfo
        Their path structure (:func:`path_info`).
    k : int
        Number of folds, ``>= 2``.
    gen : numpy.random.Generator
        Randomness (which group goes to which fold).
    min_block : float, optional
        Smallest held-out length, metres (the fit uses two cells: a block
        inside one cell would leak through the cell's nodes).

    Returns
    -------
    folds : ndarray of int, shape (N,)
        Fold of each reading.
    kind : str
        ``"path segments"`` or ``"spatial blocks"``, with the block length, or
        ``"survey nodes"``.

    Raises
    ------
    SurveyError
        Fewer than ``k`` groups (the survey is too small to cross-validate).
    """
    if info.lattice and filled_lattice(s.positions, info.d_along):
        _, group = np.unique(s.positions, axis=0, return_inverse=True)
        group = np.asarray(group).ravel()
        ngroups = int(group.max()) + 1
        if ngroups < k:
            raise SurveyError(
                f"cross-validation needs at least {k} held-out survey nodes, the survey has {ngroups}; "
                "use fewer folds or give the smoothing weights"
            )
        return (gen.permutation(ngroups) % k)[group].astype(np.int64), "survey nodes"
    block = max(info.block, min_block)
    for _ in range(8):  # a small survey: halve the held-out unit until there are k of them
        if info.along_paths:
            key = np.column_stack([info.segment, np.floor(info.arc / block).astype(np.int64)])
            kind = f"path segments of {block:.3g} m"
        else:
            key = np.column_stack([np.floor(s.x / block), np.floor(s.y / block)]).astype(np.int64)
            kind = f"spatial blocks of {block:.3g} m"
        _, group = np.unique(key, axis=0, return_inverse=True)
        group = np.asarray(group).ravel()
        ngroups = int(group.max()) + 1
        if ngroups >= 2 * k:
            break
        block /= 2.0
    if ngroups < k:
        raise SurveyError(
            f"cross-validation needs at least {k} held-out groups ({kind}), the survey has {ngroups}; "
            "use fewer folds or give the smoothing weights"
        )
    fold_of_group = gen.permutation(ngroups) % k
    return fold_of_group[group].astype(np.int64), kind
