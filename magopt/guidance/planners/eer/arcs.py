"""Candidate arcs of the EER planner: the yaw-rate sequences and their rigid displacements.

Each action is scored over a short arc (see :mod:`magopt.guidance.planners.eer`,
"What an action is: a short arc").

Examples
--------
>>> a = make_arcs(arc_omegas([0.0], 2), step=0.5, dt=1.0)
>>> a.c.tolist(), a.s.tolist()
([1.0], [0.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate as v

__all__ = ["ARC_KINDS", "Arcs", "arc_omegas", "make_arcs"]

#: Allowed ``arc`` values: rotate-then-translate or hold the yaw rate.
ARC_KINDS: tuple[str, ...] = ("turn", "hold")


def arc_omegas(actions: ArrayLike, steps: int, arc: str = "turn") -> NDArray[np.float64]:
    """Yaw-rate sequences of the candidate arcs.

    Parameters
    ----------
    actions : array_like, shape (A,)
        Yaw rates, rad/s.
    steps : int
        Arc length in steps (>= 1).
    arc : {"turn", "hold"}
        ``"turn"``: the yaw rate at the first step, then 0; ``"hold"``: held throughout.

    Returns
    -------
    ndarray, shape (A, steps)
        Yaw rates, rad/s.

    Examples
    --------
    >>> arc_omegas([0.5], 3, "turn").tolist(), arc_omegas([0.5], 3, "hold").tolist()
    ([[0.5, 0.0, 0.0]], [[0.5, 0.5, 0.5]])
    """
    a = np.asarray(actions, dtype=float).reshape(-1)
    out = np.zeros((a.size, int(steps)))
    if v.choice("arc", arc, ARC_KINDS) == "hold":
        out[:] = a[:, None]
    else:
        out[:, 0] = a
    return out


@dataclass(frozen=True)
class Arcs:
    """The candidate arcs and their displacement in the frame of the starting heading.

    Parameters
    ----------
    omega : ndarray, shape (A, m)
        Yaw rates per action and step, rad/s.
    c, s : ndarray, shape (A,)
        Displacement along and across the starting heading, metres.
    turn : ndarray, shape (A,)
        Total heading change, rad.
    phi : ndarray, shape (A, m)
        Heading offset at the start of each step, rad.
    """

    omega: NDArray[np.float64]  # (A, m)
    c: NDArray[np.float64]  # (A,) sum_j cos(phi_j) * V dt
    s: NDArray[np.float64]  # (A,)
    turn: NDArray[np.float64]  # (A,) total heading change
    phi: NDArray[np.float64]  # (A, m) heading offset at the start of step j

    def displacement(self, theta: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Arc displacements in x and y from headings.

        Parameters
        ----------
        theta : ndarray, shape (N,)
            Start headings, rad.

        Returns
        -------
        dx, dy : ndarray, shape (A, N)
            Displacement of each arc from each heading, metres.
        """
        ct, st = np.cos(theta)[None, :], np.sin(theta)[None, :]
        return self.c[:, None] * ct - self.s[:, None] * st, self.s[:, None] * ct + self.c[:, None] * st


def make_arcs(omega: NDArray[np.float64], step: float, dt: float) -> Arcs:
    """Arcs of the yaw-rate sequences ``omega`` (A, m), rad/s, with steps of ``step`` metres and ``dt`` seconds.

    Parameters
    ----------
    omega : ndarray, shape (A, m)
        Yaw rates, rad/s (:func:`arc_omegas`).
    step : float
        Step length ``V dt``, metres.
    dt : float
        Step, seconds.

    Returns
    -------
    Arcs
        The arcs.
    """
    phi = np.concatenate([np.zeros((omega.shape[0], 1)), np.cumsum(omega * dt, axis=1)[:, :-1]], axis=1)
    return Arcs(
        omega=omega,
        c=step * np.cos(phi).sum(axis=1),
        s=step * np.sin(phi).sum(axis=1),
        turn=omega.sum(axis=1) * dt,
        phi=phi,
    )

