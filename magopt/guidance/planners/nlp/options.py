"""Settings of the NLP planner: the allowed option names and :class:`IpoptOptions`.

Examples
--------
>>> from magopt.guidance.planners.nlp.options import IpoptOptions
>>> IpoptOptions().casadi_options()["ipopt.hessian_approximation"]
'exact'
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from magopt import _validate as v
from magopt.errors import InvalidInputError

__all__ = [
    "BACKENDS",
    "DEFAULT_TURNS",
    "DEFAULT_WINDOW_CELLS",
    "HESSIANS",
    "INITS",
    "SUCCESS_STATUSES",
    "IpoptOptions",
]

#: Allowed ``init`` values of :class:`~magopt.guidance.planners.nlp.NLPPlanner`.
INITS: tuple[str, ...] = ("shift", "dp", "multistart")
#: Allowed ``backend`` values of :class:`~magopt.guidance.planners.nlp.NLPPlanner`.
BACKENDS: tuple[str, ...] = ("sx", "mx")
#: Allowed :attr:`IpoptOptions.hessian` values (IPOPT's ``hessian_approximation``).
HESSIANS: tuple[str, ...] = ("exact", "limited-memory")
#: IPOPT return statuses that count as a solve.
SUCCESS_STATUSES: tuple[str, ...] = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: The paper's DP yaw-rate set relative to its largest turn (dimensionless), the default discrete turns.
DEFAULT_TURNS: tuple[float, ...] = (-1.0, -22.0 / 45.0, 0.0, 22.0 / 45.0, 1.0)
#: Cells per axis of the ``"sx"`` backend's trust-region map windows (``NLPPlanner(window_cells="auto")``).
DEFAULT_WINDOW_CELLS: int = 3


@dataclass(frozen=True)
class IpoptOptions:
    """IPOPT settings of an NLP planner (one typed field instead of an option dict).

    Parameters
    ----------
    hessian : str
        ``"exact"`` (IPOPT's exact Hessian of the Lagrangian, the default) or
        ``"limited-memory"`` (L-BFGS), see :data:`HESSIANS`.
    tol : float
        Convergence tolerance (IPOPT ``tol``) on the scaled KKT error (> 0);
        the NLP is dimensionless (positions in step lengths, turns in rad).
    acceptable_tol : float
        Tolerance of ``Solved_To_Acceptable_Level`` (> 0).
    acceptable_iter : int
        Iterations at the acceptable level before IPOPT stops there (>= 0;
        0 disables).
    max_iter : int
        Iteration limit per solve (>= 0); reaching it is a failure (fallback plan).
    max_wall_time : float or None
        Wall-time limit per solve, seconds; ``None`` for none. A limit makes
        results depend on the machine's speed.
    print_level : int
        IPOPT ``print_level`` 0..12 (0: silent; the IPOPT banner is always suppressed).
    warm_mu_init : float
        Initial barrier parameter of warm-started solves (> 0).
    warm_bound_push : float
        How far IPOPT may push a warm-start point and its multipliers from the
        bounds (``warm_start_bound_push`` and friends, > 0).
    linear_solver : str
        IPOPT ``linear_solver``; ``"mumps"`` is bundled with CasADi.
    extra : mapping of str to str, int or float
        Escape hatch: raw IPOPT options (names without the ``ipopt.`` prefix),
        applied last, e.g. ``{"mu_strategy": "monotone"}``.
    jit : bool
        Compile the NLP's functions (objective, gradient, constraint Jacobian,
        Hessian of the Lagrangian) to native code with the system C compiler
        instead of evaluating them in CasADi's SX virtual machine: CasADi
        generates their C code, the compiler builds one shared library per
        NLP into a disk cache (:attr:`jit_cache`, keyed by a hash of the code,
        the flags and the compiler) and both IPOPT solvers (cold and warm)
        load it, so the compile happens once per NLP and machine, not per
        planner or process (:mod:`magopt.guidance.planners.nlp._compiled`).
        Same functions, same iterations. Measured at H = 20 with the
        trust-region windows (``benchmarks/nlp.py --jit``, loaded 2-core
        machine): a compile of 12-27 s (``-O1``; the whole-reach NLP took
        about 100 s per solver), a later planner loads it from the cache in
        about 0.4 s, and a warm ``plan()`` is 1.1-1.4x faster (IPOPT's own
        work and Python are most of what is left). Off by default; needs a
        C compiler on ``PATH`` (``$CC``, ``gcc`` or ``cc``).
    jit_flags : tuple of str
        Compiler flags with ``jit`` (``-O0`` compiled in 54 s and gained nothing).
    jit_cache : str or path-like or None
        Folder of the compiled libraries; ``None``: ``$MAGOPT_CACHE_DIR/nlp``,
        else ``$XDG_CACHE_HOME/magopt/nlp``, else ``~/.cache/magopt/nlp``.
        Deleting it is always safe (the next planner compiles again).

    Examples
    --------
    >>> IpoptOptions(hessian="limited-memory", max_iter=50).casadi_options()["ipopt.max_iter"]
    50
    """

    hessian: str = "exact"
    tol: float = 1e-8
    acceptable_tol: float = 1e-6
    acceptable_iter: int = 10
    max_iter: int = 40
    max_wall_time: float | None = None
    print_level: int = 0
    warm_mu_init: float = 1e-6
    warm_bound_push: float = 1e-9
    linear_solver: str = "mumps"
    extra: Mapping[str, str | int | float] = field(default_factory=dict)
    jit: bool = False
    jit_flags: tuple[str, ...] = ("-O1",)
    jit_cache: str | os.PathLike[str] | None = None

    def __post_init__(self) -> None:
        v.choice("hessian", self.hessian, HESSIANS)
        v.positive("tol", self.tol)
        v.positive("acceptable_tol", self.acceptable_tol)
        v.integer("acceptable_iter", self.acceptable_iter, 0)
        v.integer("max_iter", self.max_iter, 0)
        v.positive("max_wall_time", self.max_wall_time, allow_none=True)
        v.integer("print_level", self.print_level, 0, maximum=12)
        v.positive("warm_mu_init", self.warm_mu_init)
        v.positive("warm_bound_push", self.warm_bound_push)
        if not isinstance(self.linear_solver, str) or not self.linear_solver:
            raise InvalidInputError(f"linear_solver must be an IPOPT linear solver name, got {self.linear_solver!r}")
        if not isinstance(self.extra, Mapping):
            raise InvalidInputError(f"extra must be a mapping of IPOPT option names to values, got {self.extra!r}")
        clean: dict[str, str | int | float] = {}
        for k, val in self.extra.items():
            if not isinstance(k, str) or not k or k.startswith("ipopt."):
                raise InvalidInputError(f"extra option names must be IPOPT names without 'ipopt.', got {k!r}")
            if isinstance(val, bool) or not isinstance(val, (str, int, float, np.integer, np.floating)):
                raise InvalidInputError(f"extra option {k!r} must be a str, int or float, got {val!r}")
            clean[k] = val.item() if isinstance(val, (np.integer, np.floating)) else val
        object.__setattr__(self, "extra", clean)
        object.__setattr__(self, "jit", v.flag("jit", self.jit))
        flags = self.jit_flags
        if isinstance(flags, str) or not all(isinstance(f, str) and f for f in flags):
            raise InvalidInputError(f"jit_flags must be a tuple of compiler flags (str), got {flags!r}")
        object.__setattr__(self, "jit_flags", tuple(flags))
        cache = self.jit_cache
        if cache is not None:
            if not isinstance(cache, (str, os.PathLike)) or not os.fspath(cache):
                raise InvalidInputError(f"jit_cache must be a folder path or None, got {cache!r}")
            object.__setattr__(self, "jit_cache", os.fspath(cache))

    def __hash__(self) -> int:
        return hash((self.hessian, self.tol, self.acceptable_tol, self.acceptable_iter, self.max_iter,
                     self.max_wall_time, self.print_level, self.warm_mu_init, self.warm_bound_push,
                     self.linear_solver, tuple(sorted((k, str(val)) for k, val in self.extra.items())),
                     self.jit, self.jit_flags, self.jit_cache))

    def casadi_options(self, warm: bool = False) -> dict[str, Any]:
        """Return the ``casadi.nlpsol`` option dictionary.

        Parameters
        ----------
        warm : bool
            Add IPOPT's warm-start options (primal and dual start point).

        Returns
        -------
        dict
            Options for ``casadi.nlpsol(..., "ipopt", nlp, options)``; no
            banner, no timing printout, no exception on a failed solve. (With
            :attr:`jit` the planner compiles the NLP itself and passes the
            library to ``nlpsol``; the options are the same.)
        """
        o: dict[str, Any] = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt.sb": "yes",
            "ipopt.print_level": int(self.print_level),
            "ipopt.tol": float(self.tol),
            "ipopt.acceptable_tol": float(self.acceptable_tol),
            "ipopt.acceptable_iter": int(self.acceptable_iter),
            "ipopt.max_iter": int(self.max_iter),
            "ipopt.hessian_approximation": self.hessian,
            "ipopt.linear_solver": self.linear_solver,
        }
        if self.max_wall_time is not None:
            o["ipopt.max_wall_time"] = float(self.max_wall_time)
        if warm:
            push = float(self.warm_bound_push)
            o.update({
                "ipopt.warm_start_init_point": "yes",
                "ipopt.mu_init": float(self.warm_mu_init),
                "ipopt.warm_start_bound_push": push,
                "ipopt.warm_start_bound_frac": push,
                "ipopt.warm_start_slack_bound_push": push,
                "ipopt.warm_start_slack_bound_frac": push,
                "ipopt.warm_start_mult_bound_push": push,
            })
        for k, val in self.extra.items():
            o["ipopt." + k] = val
        return o
