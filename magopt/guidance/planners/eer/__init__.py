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

High information
----------------
``Plan.high_information`` (read by the simulator's adaptive magnetometer
rate) is ``True`` when the largest EER of the arcs from the belief (what a
reading about one cell ahead can reveal there, whatever the goal term
chooses) is at least
``ln(1 + high_info_snr) / 2`` nats (default ``high_info_snr = 1``: 0.35
nats). EER is the mutual information between the position and the reading,
and for a linear field under a Gaussian belief it equals
``ln(1 + g^T P g / sigma^2) / 2``: the threshold is the information of a
reading whose signal (the field's spread over the belief) matches its noise.
Like the EER itself it does not depend on the map's units, extent or noise
level (:func:`~magopt.guidance.planners.eer.planner.high_information`).

Modules
-------
* :mod:`~magopt.guidance.planners.eer.quadrature` — the compiled quadrature, :func:`expected_posterior_entropy`;
* :mod:`~magopt.guidance.planners.eer.arcs` — :func:`arc_omegas` and the arcs' displacements;
* :mod:`~magopt.guidance.planners.eer._model` — what one call shares (reading model, goal term, margin);
* :mod:`~magopt.guidance.planners.eer._nodes` — grid and particle belief nodes;
* :mod:`~magopt.guidance.planners.eer.search` — the depth-``k`` expectimax;
* :mod:`~magopt.guidance.planners.eer.planner` — :class:`EERPlanner`.

Examples
--------
>>> import numpy as np, magopt as mo
>>> from magopt.guidance.planners.eer import EERPlanner
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5))
>>> plan = EERPlanner(prob).plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.omega.shape, plan.states.shape, plan.status.value
((5,), (6, 3), 'optimal')
"""

from magopt.guidance.planners.eer.arcs import arc_omegas
from magopt.guidance.planners.eer.planner import EERPlanner
from magopt.guidance.planners.eer.quadrature import expected_posterior_entropy

__all__ = ["EERPlanner", "arc_omegas", "expected_posterior_entropy"]
