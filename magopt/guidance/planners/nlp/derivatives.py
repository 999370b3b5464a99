"""IPOPT's derivative checker on an :class:`~magopt.guidance.planners.nlp.NLPPlanner`'s NLP.

Examples
--------
>>> import numpy as np, magopt as mo
>>> from magopt.guidance.planners.nlp import NLPPlanner
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=3)
>>> check_derivatives(NLPPlanner(prob), np.array([-2.0, 0.5, 0.0])).ok
True
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from magopt import _validate as v
from magopt.errors import InvalidInputError, SolverError
from magopt.estimation.belief import Belief, as_belief
from magopt.guidance.planners.nlp.planner import NLPPlanner

__all__ = ["DerivativeCheck", "check_derivatives"]


@dataclass(frozen=True)
class DerivativeCheck:
    """Result of IPOPT's derivative checker on a planner's NLP.

    Parameters
    ----------
    errors : int
        Entries the checker flagged (0: none).
    order : str
        ``"first-order"`` or ``"second-order"``.
    output : str
        IPOPT's output of the check.
    """

    errors: int
    order: str
    output: str

    @property
    def ok(self) -> bool:
        """Whether no error was reported."""
        return self.errors == 0


def check_derivatives(
    planner: NLPPlanner,
    belief: Belief | ArrayLike,
    goal: ArrayLike | None = None,
    order: str = "second-order",
    tol: float = 1e-3,
    perturbation: float = 1e-7,
) -> DerivativeCheck:
    """Run IPOPT's derivative checker (finite differences) on a planner's NLP.

    The check runs at the goal-pursuit guess from the belief mean, with the
    planner's transcription and options plus ``derivative_test``; nothing is
    printed (IPOPT writes to a temporary file that is read back).

    Parameters
    ----------
    planner : NLPPlanner
        The planner.
    belief : Belief or array_like, shape (3,)
        Where to check.
    goal : array_like, shape (2,), optional
        Goal override, metres.
    order : str
        ``"first-order"`` (gradient and Jacobian) or ``"second-order"`` (also
        the Hessian; needs ``hessian="exact"``).
    tol : float
        Relative tolerance of the checker (``derivative_test_tol``).
    perturbation : float
        Relative finite-difference step (``derivative_test_perturbation``).

    Notes
    -----
    IPOPT's own defaults (``tol = 1e-4``, ``perturbation = 1e-8``) flag
    correct entries below about 1e-4: forward differences of an objective of
    size 10 carry a round-off of about 1e-7. The defaults here (1e-3, 1e-7)
    still flag any real mistake, which gives errors of order one.

    Returns
    -------
    DerivativeCheck
        The number of flagged entries and IPOPT's text.
    """
    import casadi as ca

    if not isinstance(planner, NLPPlanner):
        raise InvalidInputError(f"planner must be an NLPPlanner, got {type(planner).__name__}")
    v.choice("order", order, ("first-order", "second-order"))
    if order == "second-order" and planner.ipopt.hessian != "exact":
        raise InvalidInputError("a second-order derivative check needs IpoptOptions(hessian='exact')")
    v.positive("tol", tol)
    v.positive("perturbation", perturbation)
    pose = np.asarray(as_belief(belief).mean, dtype=float).reshape(3)
    g = planner.problem.goal_for(goal)
    om = planner._pursuit(pose, planner.problem.horizon, g)
    args = planner.nlp_arguments(pose, om, g)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ipopt.out"
        opts = planner.ipopt.casadi_options(False)
        opts.update({
            "ipopt.derivative_test": order,
            "ipopt.derivative_test_tol": float(tol),
            "ipopt.derivative_test_perturbation": float(perturbation),
            "ipopt.max_iter": 0,
            "ipopt.output_file": str(out),
            "ipopt.file_print_level": 5,
        })
        solver = ca.nlpsol("derivative_check", "ipopt", planner.nlp, opts)
        solver(**args)
        text = out.read_text() if out.exists() else ""
    m = re.search(r"Derivative checker detected (\d+) error", text)
    if m:
        errors = int(m.group(1))
    elif "No errors detected by derivative checker" in text:
        errors = 0
    else:
        errors = -1
    if errors < 0:
        raise SolverError("IPOPT's derivative checker produced no verdict; output:\n" + text[-2000:])
    return DerivativeCheck(errors, order, text)
