r"""The unicycle + magnetometer linearised along a plan, as python-control discrete-time models.

Along a nominal path ``x_k = [x, y, theta]`` with inputs ``u_k = [V, omega]`` the
Euler-discretised unicycle of :class:`~magopt.estimation.vehicle.Unicycle` and the
magnetometer ``z = h(x, y) + a(x, y) cos theta + b(x, y) sin theta`` linearise to

.. math::

    \delta x_{k+1} = A_k \delta x_k + B_k \delta u_k, \qquad \delta z_k = C_k \delta x_k,

    A_k = \begin{bmatrix} 1 & 0 & -V\,dt \sin\theta_k \\ 0 & 1 & V\,dt \cos\theta_k \\
    0 & 0 & 1 \end{bmatrix}, \quad
    B_k = \begin{bmatrix} dt \cos\theta_k & 0 \\ dt \sin\theta_k & 0 \\ 0 & dt \end{bmatrix}, \quad
    C_k = \left[\partial_x z, \partial_y z, \partial_\theta z\right]_{x_k}

(``C_k`` in nT/m, nT/m, nT/rad, from the map's spline gradient and its heading
model). :meth:`Linearization.system` gives each step as a ``control.StateSpace``
with ``dt`` set, so python-control's ``obsv``, ``ctrb``, ``dlqr``/``lqr``,
``forced_response`` work on it directly; :meth:`Linearization.observability_matrix`
and :meth:`Linearization.gramian` are the time-varying (LTV) versions over the
plan (python-control's ``gram`` is the infinite-horizon Gramian of a *stable* LTI
system; ``A_k`` has three unit eigenvalues -- the vehicle integrates its inputs --
so apply ``gram`` to a closed loop such as ``A_k - B_k K_k``).

Relation to the observability rows of :mod:`magopt.guidance.objectives`: the
position columns of the first difference of the LTV observability matrix,
``C_{k+1} A_k - C_k``, are ``l H [cos theta, sin theta]`` on a quadratic field --
exactly the Lie-derivative row ``L_f^1 h`` scaled by ``l = V dt`` (tested).

python-control is the optional extra ``control`` (``pip install 'magopt[control]'``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError
from magopt.estimation.vehicle import Unicycle, as_poses

if TYPE_CHECKING:
    import control

    from magopt.guidance.planners.base import Plan
    from magopt.guidance.problem import GuidanceProblem
    from magopt.maps.grid import MagneticMap

__all__ = ["INPUTS", "STATES", "Linearization", "linearize", "linearize_plan"]

#: State names of the models, in order (m, m, rad).
STATES = ("x", "y", "theta")
#: Input names of the models, in order (m/s, rad/s).
INPUTS = ("speed", "yaw_rate")


def _control() -> Any:
    try:
        import control
    except ImportError as exc:
        raise ImportError(
            "the python-control bridge needs python-control: pip install 'magopt[control]'"
        ) from exc
    return control


@dataclass(frozen=True)
class Linearization:
    """The local linear models along a nominal path (see the module notes).

    Parameters
    ----------
    states : ndarray, shape (H + 1, 3)
        Nominal poses ``[x, y, theta]``, metres and radians.
    inputs : ndarray, shape (H, 2)
        Nominal inputs ``[speed (m/s), yaw rate (rad/s)]``.
    A : ndarray, shape (H, 3, 3)
        State matrices (dimensionless and metres per radian).
    B : ndarray, shape (H, 3, 2)
        Input matrices (s).
    C : ndarray, shape (H + 1, 1, 3)
        Output matrices at every nominal pose, nT/m, nT/m, nT/rad.
    dt : float
        Step, seconds.
    """

    states: NDArray[np.float64]
    inputs: NDArray[np.float64]
    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    dt: float

    @property
    def horizon(self) -> int:
        """Number of steps ``H``."""
        return int(self.A.shape[0])

    def system(self, k: int) -> control.StateSpace:
        """Step ``k`` as a discrete-time ``control.StateSpace`` (``dt`` set, named states/inputs/output).

        Parameters
        ----------
        k : int
            Step index, ``0 <= k < H``.

        Returns
        -------
        control.StateSpace
            ``(A_k, B_k, C_k, 0)`` with output ``"field"`` (nT).
        """
        ct = _control()
        if not (isinstance(k, (int, np.integer)) and 0 <= k < self.horizon):
            raise InvalidInputError(f"k must be an integer step in [0, {self.horizon}), got {k!r}")
        return ct.ss(
            self.A[k], self.B[k], self.C[k], np.zeros((1, 2)), self.dt,
            states=list(STATES), inputs=list(INPUTS), outputs=["field"], name=f"unicycle_mag_{k}",
        )

    def systems(self) -> list[control.StateSpace]:
        """Return every step's model, ``[system(0), ..., system(H - 1)]``."""
        return [self.system(k) for k in range(self.horizon)]

    def transition(self, k1: int, k0: int = 0) -> NDArray[np.float64]:
        """State-transition matrix ``Phi(k1, k0) = A_{k1-1} ... A_{k0}`` (identity when ``k1 == k0``).

        Parameters
        ----------
        k1, k0 : int
            Steps, ``0 <= k0 <= k1 <= H``.

        Returns
        -------
        ndarray, shape (3, 3)
            The transition matrix.
        """
        if not 0 <= k0 <= k1 <= self.horizon:
            raise InvalidInputError(f"need 0 <= k0 <= k1 <= {self.horizon}, got k0={k0!r}, k1={k1!r}")
        phi = np.eye(3)
        for k in range(k0, k1):
            phi = self.A[k] @ phi
        return phi

    def observability_matrix(self, k0: int = 0, k1: int | None = None) -> NDArray[np.float64]:
        """LTV observability matrix of the readings at poses ``k0..k1``: rows ``C_k Phi(k, k0)``.

        Parameters
        ----------
        k0 : int
            First pose.
        k1 : int, optional
            Last pose (default ``H``).

        Returns
        -------
        ndarray, shape (k1 - k0 + 1, 3)
            nT/m, nT/m, nT/rad; full column rank 3 means the initial pose
            error is observable from these readings.
        """
        k1 = self.horizon if k1 is None else k1
        return np.vstack([self.C[k] @ self.transition(k, k0) for k in range(k0, k1 + 1)])

    def gramian(self, sigma: float = 1.0, k0: int = 0, k1: int | None = None) -> NDArray[np.float64]:
        """Finite-horizon observability Gramian ``sum_k Phi^T C_k^T C_k Phi / sigma^2`` over poses ``k0..k1``.

        Parameters
        ----------
        sigma : float
            Reading noise standard deviation, nT (1 gives the raw Gramian):
            with ``sigma`` the result is the Fisher information of the initial
            pose, its inverse the Cramer-Rao bound (m^2, rad^2).
        k0 : int
            First pose.
        k1 : int, optional
            Last pose (default ``H``).

        Returns
        -------
        ndarray, shape (3, 3)
            Symmetric positive semi-definite.
        """
        if not (np.isfinite(sigma) and sigma > 0):
            raise InvalidInputError(f"sigma must be a positive number of nT, got {sigma!r}")
        o = self.observability_matrix(k0, k1)
        return (o.T @ o) / float(sigma) ** 2


def linearize(
    m: MagneticMap,
    vehicle: Unicycle,
    states: ArrayLike,
    omega: ArrayLike,
    speed: ArrayLike | None = None,
    heading: bool = True,
) -> Linearization:
    """Linearise unicycle + magnetometer along a nominal path.

    Parameters
    ----------
    m : MagneticMap
        The map (``C_k`` from its spline gradient; its heading model when
        ``heading`` and the map has one).
    vehicle : Unicycle
        Its ``dt`` (s) and default speed (m/s).
    states : array_like, shape (H + 1, 3)
        Nominal poses ``[x, y, theta]`` (m, m, rad), e.g. ``Plan.states``; all
        inside the map.
    omega : array_like, shape (H,)
        Nominal yaw rates, rad/s (``Plan.omega``).
    speed : float or array_like of shape (H,), optional
        Nominal speeds, m/s (default ``vehicle.speed``).
    heading : bool
        Include the heading model in ``C_k`` (``dz/dtheta`` and its position
        gradient); a map without one gives ``dz/dtheta = 0``.

    Returns
    -------
    Linearization
        ``A_k``, ``B_k``, ``C_k`` and the models as python-control systems.

    Raises
    ------
    InvalidInputError
        Shapes that disagree or an empty path.
    OutsideMapError
        A nominal pose outside the map.
    """
    if not isinstance(vehicle, Unicycle):
        raise InvalidInputError(f"vehicle must be a Unicycle, got {type(vehicle).__name__}")
    p = as_poses(states, "states")
    om = np.asarray(omega, dtype=float).reshape(-1)
    h = om.size
    if h < 1 or p.shape[0] != h + 1:
        raise InvalidInputError(
            f"states must have shape (H + 1, 3) for omega of shape (H,), got {p.shape} and {om.shape}"
        )
    sp = np.broadcast_to(np.asarray(vehicle.speed if speed is None else speed, dtype=float), (h,)).copy()
    if not (np.all(np.isfinite(om)) and np.all(np.isfinite(sp))):
        raise InvalidInputError("omega and speed must be finite")
    dt = float(vehicle.dt)
    th = p[:-1, 2]
    c, s = np.cos(th), np.sin(th)
    a_mat = np.tile(np.eye(3), (h, 1, 1))
    a_mat[:, 0, 2] = -sp * dt * s
    a_mat[:, 1, 2] = sp * dt * c
    b_mat = np.zeros((h, 3, 2))
    b_mat[:, 0, 0] = dt * c
    b_mat[:, 1, 0] = dt * s
    b_mat[:, 2, 1] = dt
    grad = m.gradient(p[:, :2])  # raises OutsideMapError outside the map
    c_mat = np.zeros((h + 1, 1, 3))
    c_mat[:, 0, :2] = grad
    tables = m.heading_tables if heading else None
    if tables is not None:
        ta, tb = tables
        va, ga, _ = ta.evaluate(p[:, 0], p[:, 1], 1)
        vb, gb, _ = tb.evaluate(p[:, 0], p[:, 1], 1)
        ct, st = np.cos(p[:, 2]), np.sin(p[:, 2])
        c_mat[:, 0, :2] += ga * ct[:, None] + gb * st[:, None]
        c_mat[:, 0, 2] = -va * st + vb * ct
    return Linearization(p.copy(), np.c_[sp, om], a_mat, b_mat, c_mat, dt)


def linearize_plan(problem: GuidanceProblem, plan: Plan, heading: bool = True) -> Linearization:
    """Linearise along a planner's :class:`~magopt.guidance.planners.base.Plan` (its ``states`` and ``omega``).

    Parameters
    ----------
    problem : GuidanceProblem
        Supplies the map and the vehicle.
    plan : Plan
        The plan (predicted ``states`` (H+1, 3), ``omega`` (H,) in rad/s).
    heading : bool
        As for :func:`linearize`.

    Returns
    -------
    Linearization
        The models along the plan.
    """
    return linearize(problem.map, problem.vehicle, plan.states, plan.omega, heading=heading)
