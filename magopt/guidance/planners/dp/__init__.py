"""Receding-horizon dynamic programming over a discrete yaw-rate set (the paper's DP planner).

:class:`DPPlanner` returns the exact minimum of the problem's horizon cost
(:meth:`magopt.guidance.problem.GuidanceProblem.path_cost`) over all ``|A|^H`` yaw-rate
sequences drawn from the action set ``A`` — the paper's DP recursion
``J*(x_k) = min_w [J(f(x_k, w)) + J*_{k+1}(x_{k+1})]`` evaluated on the full
tree (no two sequences reach the same state, so the recursion *is* the tree).

Searches (all exact):

* ``"full"`` — every sequence, depth first in a compiled kernel. The unicycle
  moves along its *current* heading, so the ``|A|`` children of a node share
  their position: the map is evaluated once per node, the metric once per child.
* ``"pruned"`` — branch and bound with an admissible bound: children are
  visited best first, and a subtree is skipped when its cost so far plus a
  lower bound on the rest cannot beat the best complete sequence. The bound
  is exact for the goal term (the distance can shrink by at most one step
  length per step) and, for the information term, the smallest value the
  metric can take anywhere within reach of the node for each remaining stage,
  from rigorous per-cell bounds of the map derivatives (Bernstein
  coefficients of the bicubic pieces). Where the goal disk is within reach
  (the mission ends there, ``GuidanceProblem.arrival``) each remaining stage's
  bound allows its "still travelling" weight to be as small as the distance
  still to go permits (see :mod:`~magopt.guidance.planners.dp.fast`). It
  returns the same optimum as ``"full"``. Pruning is strong when the goal term dominates and weak where
  the information term is large and flat (the vehicle circling an informative
  spot), where it can approach the full tree.
* ``"auto"`` (default) — ``"full"`` up to 5^4 leaves, else ``"pruned"`` (up
  to 5^6 leaves with the path metrics ``"fisher"``, ``"belief_trace"`` or ``belief_mode="expected"``, where
  the bound costs more than it saves on small trees). Measured on every
  built-in map, a rough masked map and a real survey window: from the mean
  with a Grammian metric the pruned search takes 0.8-1.1x the full one's time
  at 5^4 leaves and 0.1-0.8x at 5^5.

Both searches run in compiled kernels: :mod:`~magopt.guidance.planners.dp.fast`
(one variant per metric, for the default options: planning from the mean,
normalised cost, unmasked map) and :mod:`~magopt.guidance.planners.dp.kernel`
(every option). ``benchmarks/dp.py`` times ``plan()`` against a plain numba
depth-first search of the same tree and a naive recursion.

The ``"fisher"`` metric, whose value belongs to the whole path, is carried
along the tree as accumulated information per node; its pruning bound adds, for
every remaining reading, the largest ``|grad h|^2 / sigma^2`` in the reachable
region (the bound is monotone in information). ``"belief_trace"`` carries the
predicted covariance per node (three numbers) from the belief's, and bounds
every remaining stage by the covariance that readings of that largest
information in every direction would leave (Loewner order).

Belief modes: ``"mean"`` (the paper) plans from the belief mean;
``"expected"`` minimises the cost averaged over ``samples`` poses drawn from
the particle belief by weight (with this planner's ``rng``); feasibility is
judged on the path from the mean, the samples' positions are clamped to the
grid for evaluation.

Hybrid rule (the paper's "switch it off when not worth it"): with
``hybrid_cov_trace`` the information term is off while the belief is tight,
with ``hybrid_gain`` when it buys too little. It is no longer needed for
long horizons to arrive: with the old goal term (``goal_term="progress"``)
the summed information term rewarded *being* in informative places and at
H = 8 on ``lab`` only 17-20 % of runs reached the goal; the default
``goal_term="cost_to_go"`` prices the rest of the way (see
:mod:`magopt.guidance.numpy_cost`) and reaches it in every run measured.

Infeasible sequences (a predicted position outside
:meth:`~magopt.guidance.problem.GuidanceProblem.inside`, or, with
:attr:`~magopt.guidance.problem.GuidanceProblem.turn_rate`, a path that neither
arrives nor ends able to circle inside the map: terminal viability,
:mod:`magopt.guidance.numpy_cost`) are discarded; if none is
feasible the plan has status ``INFEASIBLE`` and turns toward the centre of
the map at the largest yaw rate available.

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=5)
>>> plan = DPPlanner(prob).plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.omega.shape, plan.states.shape, plan.status.name
((5,), (6, 3), 'OPTIMAL')
"""

from magopt.guidance.planners.dp.bounds import cell_metric_lower_bounds
from magopt.guidance.planners.dp.planner import BELIEF_MODES, SEARCHES, DPPlanner

__all__ = ["BELIEF_MODES", "SEARCHES", "DPPlanner", "cell_metric_lower_bounds"]
