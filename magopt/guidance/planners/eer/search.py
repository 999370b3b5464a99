"""The EER look-ahead: score every arc of a node, expand the best into reading branches (expectimax).

See :mod:`magopt.guidance.planners.eer`, "Looking further ahead".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from magopt.guidance.planners.eer._model import Setup
from magopt.guidance.planners.eer._nodes import GridNode, Node
from magopt.guidance.planners.eer.quadrature import hist_entropy, quadrature, strata

__all__ = ["Result", "search"]


@dataclass
class Result:
    """Value of one search node.

    Parameters
    ----------
    value : float
        Best value ``V(b) = min_a Q(b, a)`` (inf when no action is feasible).
    action : int
        Index of the best action.
    q : ndarray, shape (A,)
        Values ``Q(b, a)`` (inf where pruned or infeasible).
    q1 : ndarray, shape (A,)
        One-arc scores: the arc's weighted information term plus the goal term
        of the path so far and the arc (inf where infeasible).
    eer : ndarray, shape (A,)
        Expected entropy reduction per arc, nats.
    z : ndarray, shape (A,)
        The EER standardised against the map, ``(median - EER) / IQR`` (negative = informative).
    obs : ndarray, shape (A,)
        Weighted information terms ``W_obs I(a)`` of this level's arc.
    goal : ndarray, shape (A,)
        Weighted goal terms of the path up to and including each arc.
    paths : ndarray, shape (A, n + 1, 3)
        The mean-pose paths up to and including each arc (m, m, rad).
    branches : dict of int to list of (float, Result)
        Reading branches (weight, child result) of each expanded action.
    """

    value: float
    action: int
    q: NDArray[np.float64]
    q1: NDArray[np.float64]
    eer: NDArray[np.float64]
    z: NDArray[np.float64]
    obs: NDArray[np.float64]
    goal: NDArray[np.float64]
    paths: NDArray[np.float64]
    branches: dict[int, list[tuple[float, Result]]] = field(default_factory=dict)


def search(
    node: Node,
    setup: Setup,
    level: int,
    prefix: NDArray[np.float64],
    *,
    beam: int,
    root_beam: int | None,
    branches: int,
) -> Result:
    """Search from ``node`` at look-ahead ``level``: the one-arc scores, then the best actions' reading branches.

    Parameters
    ----------
    node : Node
        The belief node.
    setup : Setup
        The call's shared model (counts the expanded nodes in ``setup.nodes``).
    level : int
        Look-ahead level of the node (0 = the root; ``setup.depth - 1`` is the last arc).
    prefix : ndarray, shape (k,)
        Yaw rates of the arcs chosen above this node, rad/s (the goal term and
        the margin are those of the whole sequence rolled out from the belief mean).
    beam : int
        Actions expanded at inner nodes.
    root_beam : int or None
        Actions expanded at the root (``None``: all).
    branches : int
        Readings per expanded action.

    Returns
    -------
    Result
        The node's value and best action.
    """
    setup.nodes += 1
    prob = setup.problem
    setup.use_level(level)
    arcs = setup.arcs
    pred = node.predict(setup)
    zg = quadrature(pred.h, pred.mass, pred.starts, setup.sigma, setup.area, setup.z_step, pred.sig)
    # the reading's information: the predicted (moved, diffused) belief's entropy less the expected posterior's
    eer = hist_entropy(pred.mass, pred.starts, setup.area) - zg.eh
    info, z = setup.info_terms(eer, level)
    paths, feas_path, goal_t = setup.mean_paths(prefix)
    feas = feas_path & np.isfinite(eer)
    obs = prob.w_obs * info
    q1 = np.where(feas, obs + goal_t, math.inf)
    last = level == setup.depth - 1
    if last:
        return Result(float(np.min(q1)), int(np.argmin(q1)), q1, q1, eer, z, obs, goal_t, paths)
    q = np.full(q1.size, math.inf)
    limit = root_beam if level == 0 else beam
    order = [int(a) for a in np.argsort(q1, kind="stable") if np.isfinite(q1[a])]
    if limit is not None:
        order = order[:limit]
    res = Result(math.inf, int(np.argmin(q1)), q, q1, eer, z, obs, goal_t, paths)
    for a in order:
        kids: list[tuple[float, Result]] = []
        total = 0.0
        seq = np.concatenate([prefix, arcs.omega[a]])
        for zr, wt in strata(zg, a, branches):
            child: Node | None
            if isinstance(node, GridNode) and pred.pos0 is None:  # whole cells: one compiled pass
                child = node.reading_child(pred, a, arcs, zr, setup.sigma)
                if child is None:
                    continue
            else:
                lik = pred.likelihood(a, zr, setup.sigma)
                s = float(lik.sum())
                if not s > 0:
                    continue
                child = node.child(pred, a, arcs, lik / s)
            sub = search(child, setup, level + 1, seq, beam=beam, root_beam=root_beam, branches=branches)
            setup.use_level(level)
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
