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
its margin of at least one cell). The objective is the problem's horizon cost.
The NLP is built once, at construction, with the start pose, the goal and
the local map as parameters; each :meth:`NLPPlanner.plan` only sets
parameters and the initial guess.

Two exact representations of the map (``backend``):

* ``"sx"`` (default) — the bicubic pieces of the map's spline
  (:attr:`MagneticMap.table`) in the window of cells the horizon can reach
  (a square of half-width ``H l`` around the planning position), written as
  SX polynomials selected by comparisons (:class:`LocalField`). The window's
  coefficients are NLP *parameters*, so moving to a new region only changes
  parameter values. The whole NLP is then SX and IPOPT gets its exact Hessian
  from an expanded graph. It equals the numpy face to round-off wherever the
  horizon can go (tested to 1e-9).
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
status ``ACCEPTABLE`` and ``info["pinned"] > 0``.

Hessian: IPOPT's exact Hessian works on both backends (four derivatives of
the map exist) and is the default; L-BFGS (``IpoptOptions(hessian=
"limited-memory")``) needs two to three times the iterations and more time
(``benchmarks/dp_vs_nlp.py``).

Where the time goes (``benchmarks/nlp.py``): about 90 % of a warm ``plan()``
is IPOPT, and about half of that is evaluating the NLP's functions in
CasADi's SX virtual machine. The ``"sx"`` map picks each stage's cell by
comparisons over its whole window, so at H = 20 the objective is about
43,000 instructions, its gradient 52,000 and the Hessian of the Lagrangian
86,000, most of them the window selection (12,000 coefficient parameters).
Tolerances, warm-start ``mu_init`` and linear-solver scaling change neither
the iterations (6-8 per warm solve) nor the time measurably.
``IpoptOptions(jit=True)`` compiles the same functions to native code: the
same iterates at about a third of the time, after a compile of minutes.

Modules
-------
* :mod:`~magopt.guidance.planners.nlp.options` — :class:`IpoptOptions` and the allowed option names;
* :mod:`~magopt.guidance.planners.nlp.local_field` — :class:`LocalField`, the ``"sx"`` map;
* :mod:`~magopt.guidance.planners.nlp._transcription` — the symbolic NLP and its IPOPT solves;
* :mod:`~magopt.guidance.planners.nlp.planner` — :class:`NLPPlanner` (guesses, warm start, fallbacks);
* :mod:`~magopt.guidance.planners.nlp.derivatives` — :func:`check_derivatives`.

Examples
--------
>>> import numpy as np, magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=5)
>>> planner = NLPPlanner(prob)
>>> plan = planner.plan(np.array([-2.0, 0.5, 0.0]))
>>> plan.status.name, plan.omega.shape, bool(np.all(np.abs(plan.omega) <= np.deg2rad(45) + 1e-9))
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
