"""The EER look-ahead: score every arc of a node, expand the best into reading branches (expectimax).

See :mod:`magopt.guidance.planners.eer`, "Looking further ahead".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from magopt.guidance.planners.eer._model import Setup
from magopt.guidance.planners.eer._nodes import Node
from magopt.guidance.planners.eer.quadrature import quadrature, strata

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
        One-arc scores (information term plus goal term).
    eer : ndarray, shape (A,)
        Expected entropy reduction per arc, nats.
    obs : ndarray, shape (A,)
        Weighted information terms ``W_obs (1/2)^EER / depth``.
    goal : ndarray, shape (A,)
        Weighted goal terms (zero above the last arc).
    branches : dict of int to list of (float, Result)
        Reading branches (weight, child result) of each expanded action.
    """

    value: float
    action: int
    q: NDArray[np.float64]  # (A,) values (inf where pruned or infeasible)
    q1: NDArray[np.float64]  # (A,) one-arc scores
    eer: NDArray[np.float64]  # (A,)
    obs: NDArray[np.float64]
    goal: NDArray[np.float64]
    branches: dict[int, list[tuple[float, Result]]] = field(default_factory=dict)


def search(
    node: Node, setup: Setup, levels: int, root: bool, *, beam: int, root_beam: int | None, branches: int
) -> Result:
    """Search ``levels`` arcs from ``node``: the one-arc scores, then the best ``beam`` actions' reading branches.

    Parameters
    ----------
    node : Node
        The belief node.
    setup : Setup
        The call's shared model (counts the expanded nodes in ``setup.nodes``).
    levels : int
        Arcs still to look ahead (>= 1).
    root : bool
        Whether ``node`` is the root (sets the goal term's reference distance; ``root_beam`` applies).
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
    pred = node.predict(setup)
    zg = quadrature(pred.h, pred.mass, pred.starts, setup.sigma, setup.area, setup.z_step, pred.sig)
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
        res = Result(float(np.min(q)), int(np.argmin(q)), q, q1, eer, obs, goal_t)
        return res
    q = np.full(q1.size, math.inf)
    limit = root_beam if root else beam
    order = [int(a) for a in np.argsort(q1, kind="stable") if np.isfinite(q1[a])]
    if limit is not None:
        order = order[:limit]
    res = Result(math.inf, int(np.argmin(q1)), q, q1, eer, obs, goal_t)
    for a in order:
        kids: list[tuple[float, Result]] = []
        total = 0.0
        for z, wt in strata(zg, a, branches):
            lik = pred.likelihood(a, z, setup.sigma)
            s = float(lik.sum())
            if not s > 0:
                continue
            child = node.child(pred, a, setup.arcs, lik / s)
            sub = search(child, setup, levels - 1, False, beam=beam, root_beam=root_beam, branches=branches)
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

