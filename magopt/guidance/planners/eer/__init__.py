r"""Expected-entropy-reduction (EER) guidance, after Burgard et al. (1997) and the paper's section on EER.

The planner is a transcription of :class:`~magopt.guidance.problem.GuidanceProblem`,
like DP and the NLP: over the problem's ``horizon`` it scores yaw-rate sequences by

.. math::

    J = \mathrm{goal\_cost}(x_0 \ldots x_H) + W_{obs} \sum_l I_l,\qquad
    EER_l = H(bel_l^-) - E_z\big[H(bel_l^+)\big],

where ``goal_cost`` is the problem's own goal term of the sequence rolled out
from the belief mean (:meth:`~magopt.guidance.problem.GuidanceProblem.goal_cost`,
exactly what DP and the NLP minimise), ``bel_l^-`` the belief moved along arc
``l`` before its reading, ``bel_l^+`` after the reading ``z`` it would see,
``H`` the histogram entropy of the position (nats,
:mod:`magopt.estimation.belief` conventions) and ``I_l`` the information term
of the arc (below).

Sign convention. ``EER`` is the expected entropy *reduction* brought by the
reading: positive when it is expected to remove uncertainty (0 over flat
ground). The paper writes ``EER = E_z[H(bel_{k+1})] - H(bel_k)`` and
minimises ``W_obs (1/2)^EER``; taken literally that prefers the *least*
informative action, against the paper's own text and figures (the EER path
"takes a longer path in order to obtain more information"), so the sign
there is a slip and this module uses the one the method needs. The motion's
own spreading of the belief (the same for every action) is not counted:
``EER`` is the mutual information between the position and the reading.

What an action is: the horizon split into arcs
----------------------------------------------
``problem.horizon`` is the look-ahead in steps, as for DP and the NLP. It is
split into ``depth`` arcs (decision points of the expectimax) of as equal
lengths as possible (``split_horizon``: 5 steps at depth 2 are arcs of 3 and
2 steps); ``depth=1`` (default) is one decision over the whole horizon. The
work grows with ``depth`` (about ``(A * beam * branches)^(depth - 1)`` belief
nodes), not with the horizon, so a long look-ahead stays tractable.

In eq. (1) the position at ``k + 1`` depends on the heading at ``k``, not on
the yaw rate at ``k``: a literal one-step look-ahead moves every candidate to
the *same* next position, so it cannot tell the actions apart (tested). Each
action is therefore an arc:

* ``arc="turn"`` (default): rotate-then-translate, the yaw rate is applied at
  the first step of the arc and ``0`` at the others, so the arcs fan out at the
  headings the closed loop could really hold next;
* ``arc="hold"``: the yaw rate is held for the whole arc.

With the paper's 5-step horizon and 5 cm steps an arc is 25 cm, one lab cell
(the package's default speed is one fifth of a cell per step on any map).
``horizon=1, arc="hold"`` is the paper's literal one-step policy.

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

The readings of an arc (``max(1, m // reading_every)`` for an arc of ``m``
steps, default one per step) are modelled as one reading at the arc's end
with noise ``sigma / sqrt(readings)``: a 1-D quadrature instead of a
``readings``-dimensional one. This is a modelling approximation, measured
against a Monte-Carlo expectation over five separate readings at five step
positions (particle beliefs of sd 0.12-0.3 m on the lab map): within 0.1
nats where the gradient is steady over the arc, but up to 0.5 nats low where
it turns within one cell (the lab's table); the ordering of the actions was
kept in three of four test beliefs.

The cost and its normalisation
------------------------------
*Goal term.* The problem's :meth:`~magopt.guidance.problem.GuidanceProblem.goal_cost`
of the whole yaw-rate sequence (all arcs, ``horizon`` steps) rolled out from
the belief mean: the same function, on the same states, as DP's and the NLP's,
so ``W_goal`` (and whatever cost-to-go the problem defines) means the same
for the three planners; the margin (and the terminal viability) is the problem's
:meth:`~magopt.guidance.problem.GuidanceProblem.feasible` of that path.

*Information term.* With ``problem.normalize`` (the default), the EER of arc
``l`` is standardised against what the map offers the present belief, then
bounded like DP's term:

.. math::

    I_l = w_l \, \mathrm{squash}\Big(\frac{\mathrm{median}_x e(x) - EER_l}{\mathrm{IQR}_x\, e(x)}\Big),
    \qquad e(x) = \tfrac12 \ln\big(1 + g(x)^T P_l\, g(x) / \sigma_l^2\big),

``e(x)`` is the EER of a reading at ``x`` for a linear field and a Gaussian
belief of the predicted covariance ``P_l`` (the belief's, plus the arcs'
process noise so far), over the lattice of map gradients ``g`` (48 x 48 at
most, computed once per planner), ``sigma_l`` the arc's reading noise, ``w_l``
the problem's information stage weights summed over the arc's steps (``m``
for uniform weights) and ``squash`` the problem's ``tanh`` (DP's,
:meth:`~magopt.guidance.problem.GuidanceProblem.squash_term`). Negative is
informative, and the sum over the arcs lies in ``(-H, H)``: the scale of DP's
``sum_j tanh((m_j - median) / IQR)``. ``Plan.cost`` is therefore comparable
with DP's and the NLP's (same goal term, information term on the same scale),
and at ``W_obs = 0`` it *equals* the problem's horizon cost of the plan
(tested). The IQR is floored at ``1e-3`` nats (a flat map: nothing to
standardise; quadrature round-off is 1e-6 nats).

Why standardise (measured). The paper's raw ``(1/2)^EER`` weighted by
``W_obs`` is not on the goal term's scale and not free of the map: on a 10 m x
7 m window of a real aeromagnetic grid laid on 0.25 m cells (the 100 x 100
test map of MagNav.jl, test/test_data/test_data_map.mat), its features span
several metres and change about 28 nT per cell against 100 nT of noise, so the
five arcs of one decision differed by 0.01-0.05 nats and ``W_obs (1/2)^EER``
moved the cost by a few hundredths while the goal term moved it by tenths:
W_obs = 1.5 vs 0 gave +0.03 nats of entropy reduction (p = 0.40, 6 paired seeds;
+0.011, p = 0.71 over 12 in the issue) although DP cut the covariance trace 24 %
there. The cause was the information term's scale, not the look-ahead (DP
looks no further at H = 5) nor the belief's cells. Standardised against the
map's own spread of reading information, the same 0.01-0.05 nats are a
measurable share of what the map offers, as DP's metric is a share of its
lattice IQR; then W_obs = 1.5 gained +0.060 nats (p = 0.013) and 13 % of mean
trace (p = 4e-5) over 20 paired seeds there, with no constant tuned to that
map (the statistics are recomputed from each map and belief).

With ``problem.normalize=False`` the cost is the paper's raw
``goal_cost + W_obs sum_l (1/2)^EER_l`` (the problem's raw goal term: metres
squared).

Looking further ahead (``depth > 1``)
-------------------------------------
Expectimax over the ``depth`` arcs: at each node every action is scored; the
``beam`` best actions (all actions at the root unless ``root_beam`` is set)
are expanded into ``branches`` readings, the conditional means of equal-
probability strata of the predicted-reading distribution (a stratified
quadrature of ``E_z``), and each posterior is searched again. The value is

.. math::

    Q(b, a) = W_{obs} I_l(b, a) + E_z[V(b_{a,z})],\qquad V(b) = \min_a Q(b, a),

with the goal term of the whole sequence added at the last arc, so depth 1 is
the one-decision cost above and ``W_obs / W_goal`` means the same at any
depth. The returned plan follows, after the first arc, the most probable
reading branch.

High information
----------------
``Plan.high_information`` (read by the simulator's adaptive magnetometer
rate) is ``True`` when the best feasible first arc's standardised EER
``(median - EER) / IQR`` is at most ``high_info_level`` (default -0.5): the
same rule, on the same standardised scale, as DP's and the NLP's
(``information_level <= -0.5``). It is free of the map's units, extent and
noise level.

Modules
-------
* :mod:`~magopt.guidance.planners.eer.quadrature` — the compiled quadrature, :func:`expected_posterior_entropy`;
* :mod:`~magopt.guidance.planners.eer._kernels` — the compiled map reads of a moved belief (a grid node's
  cells by column and row; the map's own cell code inlined), the mean paths (rollout, margin and goal term
  in one pass) and the quadrature's closing sums;
* :mod:`~magopt.guidance.planners.eer._grid` — a grid node's compiled steps: the arc's diffusion (scipy's
  ``convolve1d`` to the bit) with the unit selection, the crop, the posterior after a reading;
* :mod:`~magopt.guidance.planners.eer.arcs` — :func:`arc_omegas` and the arcs' displacements;
* :mod:`~magopt.guidance.planners.eer._model` — what one call shares (arcs per level, reading model, cost terms);
* :mod:`~magopt.guidance.planners.eer._nodes` — grid and particle belief nodes;
* :mod:`~magopt.guidance.planners.eer.search` — the depth-``k`` expectimax (the nodes that share a
  motion — the reading branches of one arc and their subtrees — share its map reads);
* :mod:`~magopt.guidance.planners.eer.planner` — :class:`EERPlanner`.

Examples
--------
>>> import numpy as np, magopt as mo
>>> from magopt.guidance.planners.eer import EERPlanner
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5))
>>> plan = EERPlanner(prob).plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.omega.shape, plan.states.shape, plan.status.value, sorted(plan.terms)
((5,), (6, 3), 'optimal', ['goal', 'obs'])
"""

from magopt.guidance.planners.eer.arcs import arc_omegas
from magopt.guidance.planners.eer.planner import EERPlanner
from magopt.guidance.planners.eer.quadrature import expected_posterior_entropy

__all__ = ["EERPlanner", "arc_omegas", "expected_posterior_entropy"]
