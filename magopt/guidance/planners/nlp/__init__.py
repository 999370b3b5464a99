r"""Receding-horizon NLP planner: continuous yaw rates, multiple shooting, CasADi + IPOPT.

:class:`NLPPlanner` transcribes the :class:`~magopt.guidance.problem.GuidanceProblem`
(the same stage cost as :class:`~magopt.guidance.planners.dp.DPPlanner`) into a
nonlinear programme over ``H`` continuous turns and solves it with IPOPT
(CasADi's bundled build with MUMPS).

Transcription
-------------
Multiple shooting over the unicycle, in dimensionless local coordinates so
that nothing depends on the map's origin, extent or units: positions are
measured from the planning position in step lengths ``l = V dt``
(``xi = (p - p_0) / l``), the controls are the turns per step
``phi_k = omega_k dt`` (rad), and the states are ``[xi_x, xi_y, theta]``::

    xi_{k+1} = xi_k + [cos theta_k, sin theta_k],  theta_{k+1} = theta_k + phi_k,

with ``|phi_k| <= max_rate * dt``, optionally ``|phi_k - phi_{k-1}| <=
max_rate_change * dt`` (the first against the previous plan's first turn),
and the positions inside :attr:`GuidanceProblem.inner_bounds` (the map less
its margin of at least one cell). With
:attr:`GuidanceProblem.turn_rate` (terminal viability) the centre of one of
the last pose's turning circles must lie in those bounds less the circle's
radius: the side the start favours, none when the start's path arrives (a
solution that ends neither arrived nor viable has an infinite
:meth:`GuidanceProblem.path_cost` and loses to the seed or a fallback), and
a shifted warm start continues on its turning circle. The objective is the problem's horizon cost.
The NLP is built once, at construction, with the start pose, the goal and
the local map as parameters; each :meth:`NLPPlanner.plan` only sets
parameters and the initial guess.

Two exact representations of the map (``backend``):

* ``"sx"`` (default) — the bicubic pieces of the map's spline
  (:attr:`MagneticMap.table`) in a window of cells per stage, written as SX
  polynomials selected by comparisons (:class:`LocalField`). The windows'
  coefficients are NLP *parameters*, so moving to a new region only changes
  parameter values. The whole NLP is then SX and IPOPT gets its exact Hessian
  from an expanded graph. Inside its window the field equals the numpy face
  to round-off (tested to 1e-9).

  *Trust-region windows* (``window_cells``, default 3): stage ``j``'s window
  is a fixed number of cells per axis (the same rule on every map, whatever
  its cell size) centred on the stage's position in the solve's start, and
  its box is a bound on that stage's position (intersected with the map's
  inner bounds; bounds cost IPOPT nothing and need no rebuild). When a
  solution sits on a window bound (not on a map bound), the planner recentres
  that stage's window on the solution and re-solves warm from it (up to
  ``window_rounds`` times; ``Plan.info["window_rounds"]``). With no window
  bound active the solution is a KKT point of the unwindowed problem (the
  field is exact inside each window); if one still is after the rounds the
  plan is ``ACCEPTABLE`` with ``info["window_active"]``. A stage whose whole
  reach (a square of half-width ``j l``) fits in that many cells keeps its
  whole-reach window and no window bound, so at short horizons (``H l`` up
  to about one cell) the NLP is the whole-reach one. ``window_cells=None``
  gives every stage its whole-reach window (the NLP before issue 15; the
  default of ``init="multistart"``, whose constant-turn starts lie far from
  the optimum: there the windows' path of recentred warm solves ends in
  worse local optima than IPOPT's long steps). Cold solves from the
  screened guesses and from DP seeds end with no window bound active in
  nearly every case measured (20-30 random states per map, H = 8 and 20),
  and the warm solves of a closed loop need no rounds.
* ``"mx"`` — :meth:`GuidanceProblem.casadi_path_cost` on the degree-5 MX
  B-spline of :func:`magopt.guidance.objectives.casadi_field` (not expandable; kept as
  the reference and measured in ``benchmarks/dp_vs_nlp.py``).

Initial guesses (``init``)
--------------------------
* ``"shift"`` — the previous solution shifted by one step, primal *and* dual
  (IPOPT warm start). Cheap guesses (goal pursuit and constant turns) are
  screened by their exact cost: when the warm start ends worse than the best
  of them, IPOPT also solves cold from that guess, and the plan is never
  worse than it (a warm start alone got stuck in poor local optima of this
  non-convex cost, e.g. weaving at the largest turn). The first call, and
  any call after ``max_failures`` failures in a row, starts cold from the
  best guess.
* ``"dp"`` — a :class:`~magopt.guidance.planners.dp.DPPlanner` on the same problem
  (its horizon capped by ``dp_horizon``, the rest padded by goal pursuit)
  gives the seed, which IPOPT refines; the better of the two (numpy cost) is
  returned, so the plan is never worse than the DP plan.
* ``"multistart"`` — one cold solve from each constant turn of a discrete
  set; the best is kept.

Failures are part of the API
----------------------------
IPOPT's ``Solve_Succeeded`` gives status ``OPTIMAL`` and
``Solved_To_Acceptable_Level`` ``ACCEPTABLE``; anything else (infeasible,
iteration or time limit, restoration failure, invalid number, an exception in
CasADi), or a solution whose rollout fails :meth:`GuidanceProblem.inside`
(e.g. a masked cell, which the NLP cannot see), gives a plan with status
``FALLBACK`` whose controls are the cheapest of the DP seed (or the best
screened guess), the shifted previous plan and, when neither keeps the
margin, a short-horizon DP plan (``INFEASIBLE`` when that does not either:
the DP plan then turns back inside). ``plan`` never raises for a solver
failure. ``Plan.info`` records the IPOPT status and iterations. The NLP keeps
to the map's bounding box less the margin; masked cells are only caught
afterwards, by the rollout check (the plan then falls back).

Kinks at cell edges
-------------------
The cost uses the map's second derivatives, which a cubic spline has only
continuous: the cost has a kink across every cell edge, and where an
optimum sits on one IPOPT's Newton steps cycle until the iteration limit.
When that happens the planner pins the position coordinate nearest to a
cell edge onto the edge (its bounds, no rebuild) and solves again (up to
``kink_rounds`` times); on the edge the problem is smooth. Such plans have
status ``ACCEPTABLE`` and ``info["pinned"] > 0``. A warm solve (6-8
iterations when it converges) is taken to cycle after ``kink_iter``
iterations (15) rather than at ``max_iter`` (40): on lab at H = 20 this cut
the mean iterations of a closed loop's warm plans from 22 to 15 and their
90th-percentile time by about a quarter, at the same plans. When no
coordinate is near an edge the solve goes on from where it stopped.

Hessian: IPOPT's exact Hessian works on both backends (four derivatives of
the map exist) and is the default; L-BFGS (``IpoptOptions(hessian=
"limited-memory")``) needs two to three times the iterations and more time
(``benchmarks/dp_vs_nlp.py``).

Where the time goes (``benchmarks/nlp.py``, lab, H = 20, a warm solve of 6-7
iterations): about 80 % of a warm ``plan()`` is IPOPT's solve, the rest
Python (guess screening, the exact numpy cost of the result, parameters;
about 1 ms). The solver is called through CasADi's buffer interface
(:class:`~magopt.guidance.planners.nlp._call.BufferedCall`: fixed numpy
arrays in and out): the dictionary call's conversions of the 3,000
parameters and the outputs cost 0.5-1 ms per plan (6-12 %, measured
interleaved; identical plans). With whole-reach windows the ``"sx"`` map picked each stage's
cell by comparisons over everything the stage could reach: the objective
was about 43,000 SX instructions, its gradient 52,000 and the Hessian of
the Lagrangian 86,000 (12,000 coefficient parameters), and evaluating them
was about 3.7 ms of a solve. With the 3 x 3-cell trust-region windows they
were 15,000 / 23,000 / 52,000 (3,000 parameters), about 1.9 ms: what was
left of the Hessian was the metric's derivatives (a stage with a one-cell
window cost about 1,800 Hessian instructions; CasADi's common-subexpression
elimination removes only about 10 %). The field's gradient and Hessian are
therefore written out as the cell polynomial's derivative polynomials
(:meth:`LocalField.derivatives`, equal to round-off) instead of automatic
differentiation of its value: 12,700 / 16,100 / 28,800 instructions, about
1.2 ms per warm solve.
IPOPT itself (MUMPS on the 140-row KKT system, its set-up per call) is
about 0.75 ms per solve plus 0.35 ms per iteration; SPRAL is slower, HSL
solvers are not bundled; tolerances, warm-start ``mu_init`` and linear-solver
scaling change neither the iterations nor the time measurably. Warm plans
that end up at a kink of the spline (below) take 40-130 iterations and set
the 90th percentile. ``IpoptOptions(jit=True)`` compiles the same functions
to native code once per NLP into a disk cache (compile about 15-20 s at
H = 20 with the windows, about 100 s without; loaded from the cache in
under half a second): the same iterates with about 0.3 ms of function
evaluations per solve.

Modules
-------
* :mod:`~magopt.guidance.planners.nlp.options` — :class:`IpoptOptions` and the allowed option names;
* :mod:`~magopt.guidance.planners.nlp.local_field` — :class:`LocalField`, the ``"sx"`` map;
* :mod:`~magopt.guidance.planners.nlp._transcription` — the symbolic NLP, its windows and its IPOPT solves;
* :mod:`~magopt.guidance.planners.nlp._compiled` — the compiled NLP library and its disk cache (``jit``);
* :mod:`~magopt.guidance.planners.nlp._call` — the solver called through fixed numpy buffers;
* :mod:`~magopt.guidance.planners.nlp._goals` — goal overrides with ``goal_term="route"`` (an NLP per goal);
* :mod:`~magopt.guidance.planners.nlp.planner` — :class:`NLPPlanner` (guesses, warm start, fallbacks);
* :mod:`~magopt.guidance.planners.nlp.derivatives` — :func:`check_derivatives`.

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=5)
>>> planner = NLPPlanner(prob)
>>> plan = planner.plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.status.name, plan.omega.shape, bool(np.all(np.abs(plan.omega) <= np.deg2rad(45) * (1 + 1e-7)))
('OPTIMAL', (5,), True)
"""

from magopt.guidance.planners.nlp.derivatives import DerivativeCheck, check_derivatives
from magopt.guidance.planners.nlp.local_field import LocalField
from magopt.guidance.planners.nlp.options import BACKENDS, HESSIANS, INITS, SUCCESS_STATUSES, IpoptOptions
from magopt.guidance.planners.nlp.planner import NLPPlanner

__all__ = [
    "BACKENDS",
    "HESSIANS",
    "INITS",
    "SUCCESS_STATUSES",
    "DerivativeCheck",
    "IpoptOptions",
    "LocalField",
    "NLPPlanner",
    "check_derivatives",
]
