"""The CasADi face of :class:`~magopt.guidance.problem.GuidanceProblem` (a mixin of its ``casadi_*`` methods).

The formulas are in :mod:`magopt.guidance.casadi_cost`; this class only binds
them (and the problem's cached CasADi functions of the map) to the problem.
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING, Any

from magopt.errors import InvalidInputError
from magopt.guidance import casadi_cost
from magopt.guidance import objectives as obj

if TYPE_CHECKING:
    import casadi

    from magopt.guidance.problem import GuidanceProblem

__all__ = ["CasadiFace"]


def _p(face: CasadiFace) -> GuidanceProblem:
    """Return the face as the problem it is mixed into (typing only)."""
    return face  # type: ignore[return-value]


class CasadiFace:
    """Mixin of the ``casadi_*`` methods of :class:`~magopt.guidance.problem.GuidanceProblem`."""

    @cached_property
    def _casadi_h(self) -> casadi.Function:
        return obj.casadi_field(_p(self).map)

    @cached_property
    def _casadi_obs(self) -> casadi.Function:
        p = _p(self)
        veh = p.vehicle
        return obj.casadi_grammian_function(
            p._casadi_h, veh.speed, veh.dt, int(p.lie_order), p.metric, p.normalization.eps
        )

    @cached_property
    def _casadi_info(self) -> casadi.Function:
        return obj.casadi_information_function(_p(self)._casadi_h, float(_p(self).sigma))

    def casadi_field(self) -> casadi.Function:
        """Return the map as a CasADi function ``h(p)`` that can be differentiated four times.

        Returns
        -------
        casadi.Function
            See :func:`magopt.guidance.objectives.casadi_field` (0 outside the grid).
        """
        return _p(self)._casadi_h

    def casadi_observability(self) -> casadi.Function:
        """CasADi function ``pose (3,) -> (O, O_G, metric)`` (raw, not normalised).

        Returns
        -------
        casadi.Function
            See :func:`magopt.guidance.objectives.casadi_grammian_function`.
        """
        if not _p(self).stage_additive:
            raise InvalidInputError(f"metric {_p(self).metric!r} has no per-pose Grammian metric; use casadi_path_cost")
        return _p(self)._casadi_obs

    def casadi_information(self) -> casadi.Function:
        """CasADi function ``p (2,) -> grad h grad h^T / sigma^2`` (one reading's information, 1/m^2).

        Returns
        -------
        casadi.Function
            See :func:`magopt.guidance.objectives.casadi_information_function`.
        """
        return _p(self)._casadi_info

    def casadi_stage_terms(self, pose_prev: Any, pose: Any, goal: Any = None) -> tuple[casadi.MX, casadi.MX]:
        """Return the unweighted goal and information terms of one stage (CasADi face of :meth:`stage_terms`).

        Parameters
        ----------
        pose_prev, pose : casadi.MX or casadi.SX, shape (3,)
            Poses ``[x, y, theta]`` at the start and the end of the stage, m and rad.
        goal : casadi.MX or array_like, shape (2,), optional
            Goal, metres (the problem's goal when ``None``).

        Returns
        -------
        goal_term, info_term : casadi.MX
            The dimensionless terms (see :func:`magopt.guidance.casadi_cost.stage_terms`).
        """
        return casadi_cost.stage_terms(_p(self), pose_prev, pose, goal)

    def casadi_stage_cost(self, pose_prev: Any, pose: Any, goal: Any = None, j: int = 1) -> casadi.MX:
        """Return the weighted cost of stage ``j``, ``goal_w[j] G + info_w[j] I`` (CasADi).

        Parameters
        ----------
        pose_prev, pose : casadi.MX or casadi.SX, shape (3,)
            Poses ``[x, y, theta]`` at the start and the end of the stage, m and rad.
        goal : casadi.MX or array_like, shape (2,), optional
            Goal, metres (the problem's goal when ``None``).
        j : int
            Stage index ``1 .. H`` (:meth:`GuidanceProblem.stage_weights`).

        Returns
        -------
        casadi.MX
            The stage cost (see :func:`magopt.guidance.casadi_cost.stage_cost`).
        """
        return casadi_cost.stage_cost(_p(self), pose_prev, pose, goal, j)

    def casadi_path_cost(self, states: Any, goal: Any = None, cov: Any = None) -> tuple[Any, dict[str, Any]]:
        """Return the cost of a symbolic path ``(3, H + 1)`` (CasADi face of :meth:`path_cost`), any metric.

        Parameters
        ----------
        states : casadi.MX or casadi.SX, shape (3, H + 1)
            Poses along the path, m and rad.
        goal : casadi.MX or array_like, shape (2,), optional
            Goal, metres (the problem's goal when ``None``).
        cov : casadi.MX or array_like, optional
            ``"belief_trace"``'s planning covariance, m^2 (see :func:`magopt.guidance.casadi_cost.path_cost`).

        Returns
        -------
        cost : casadi.MX
            The horizon cost.
        terms : dict
            The weighted terms by name (see :func:`magopt.guidance.casadi_cost.path_cost`).
        """
        return casadi_cost.path_cost(_p(self), states, goal, cov)

    def casadi_horizon_cost(self, x0: Any, omegas: Any, goal: Any = None) -> tuple[Any, dict[str, Any]]:
        """Return the cost of a symbolic yaw-rate sequence from a start pose (single shooting).

        Parameters
        ----------
        x0 : casadi.MX or array_like, shape (3,)
            Start pose ``[x, y, theta]``, m and rad.
        omegas : casadi.MX or casadi.SX, shape (H,)
            Yaw rates, rad/s.
        goal : casadi.MX or array_like, shape (2,), optional
            Goal, metres (the problem's goal when ``None``).
        cov : casadi.MX or array_like, optional
            ``"belief_trace"``'s planning covariance, m^2 (see :func:`magopt.guidance.casadi_cost.path_cost`).

        Returns
        -------
        cost : casadi.MX
            The horizon cost.
        terms : dict
            The weighted terms by name (see :func:`magopt.guidance.casadi_cost.horizon_cost`).
        """
        return casadi_cost.horizon_cost(_p(self), x0, omegas, goal)
