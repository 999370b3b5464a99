r"""Kinematic unicycle: the paper's eq. (1), batched in numpy and symbolic in CasADi.

The pose is ``[x, y, theta]`` (metres, metres, radians; ``theta`` from the x
axis, counter-clockwise). With constant speed ``V`` and yaw rate ``omega`` as
the input, one step of length ``dt`` is

.. math::

    x_{k+1} = x_k + V \cos\theta_k\,\Delta t,\quad
    y_{k+1} = y_k + V \sin\theta_k\,\Delta t,\quad
    \theta_{k+1} = \theta_k + \omega\,\Delta t .

Note the ordering: this step's translation uses this step's *heading*, so a
yaw rate first shows in the position one step later.

Examples
--------
>>> import numpy as np
>>> from magopt.estimation.vehicle import Unicycle
>>> veh = Unicycle(speed=0.05, dt=1.0)
>>> veh.step(np.array([[0.0, 0.0, 0.0]]), 0.1).round(3).tolist()
[[0.05, 0.0, 0.1]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate
from magopt.errors import InvalidInputError

if TYPE_CHECKING:
    import casadi

__all__ = ["Unicycle", "as_poses", "wrap_angle"]


def wrap_angle(theta: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to ``[-pi, pi)``.

    Parameters
    ----------
    theta : array_like
        Angles in radians.

    Returns
    -------
    ndarray
        Wrapped angles, same shape.
    """
    t = np.asarray(theta, dtype=float)
    return (t + np.pi) % (2.0 * np.pi) - np.pi


def as_poses(poses: ArrayLike, name: str = "poses") -> NDArray[np.float64]:
    """Return ``poses`` as a float array of shape ``(N, 3)``; ``(3,)`` becomes ``(1, 3)``.

    Parameters
    ----------
    poses : array_like, shape (N, 3) or (3,)
        ``[x, y, theta]`` in metres and radians.
    name : str
        Name used in the error message.

    Returns
    -------
    ndarray, shape (N, 3)
        The poses as float64.
    """
    arr = np.asarray(poses, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InvalidInputError(f"{name} must have shape (N, 3) or (3,) as [x, y, theta], got {arr.shape}")
    return arr


@dataclass(frozen=True)
class Unicycle:
    """Constant-speed unicycle with yaw-rate input and Gaussian process noise.

    Parameters
    ----------
    speed : float
        Forward speed ``V``, m/s (> 0). Paper: 0.05 m per step.
    dt : float
        Step length, s (> 0).
    sigma_xy : float
        Standard deviation of the position noise per step, metres, applied to
        x and y independently (paper: 1 cm per 5 cm step).
    sigma_theta : float
        Standard deviation of the heading noise per step, radians (paper: 1 deg).

    Examples
    --------
    >>> Unicycle(speed=0.05).step_length
    0.05
    """

    speed: float = 0.05
    dt: float = 1.0
    sigma_xy: float = 0.01
    sigma_theta: float = math.radians(1.0)

    def __post_init__(self) -> None:
        _validate.positive("speed (m/s)", self.speed)
        _validate.positive("dt (s)", self.dt)
        _validate.positive("sigma_xy (m)", self.sigma_xy, allow_zero=True)
        _validate.positive("sigma_theta (rad)", self.sigma_theta, allow_zero=True)

    @property
    def step_length(self) -> float:
        """Distance travelled per step, ``speed * dt`` in metres."""
        return self.speed * self.dt

    @property
    def noise_std(self) -> NDArray[np.float64]:
        """Process-noise standard deviations ``[sigma_xy, sigma_xy, sigma_theta]`` per step."""
        return np.array([self.sigma_xy, self.sigma_xy, self.sigma_theta])

    def step(
        self,
        poses: ArrayLike,
        omega: ArrayLike,
        speed: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> NDArray[np.float64]:
        """Advance poses one step (vectorised).

        Parameters
        ----------
        poses : array_like, shape (N, 3) or (3,)
            ``[x, y, theta]``, metres and radians.
        omega : float or array_like, shape (N,)
            Yaw rate, rad/s.
        speed : float, optional
            Override the forward speed (m/s) for this step, e.g. odometry.
        rng : numpy.random.Generator, optional
            When given, Gaussian process noise with :attr:`noise_std` is added.

        Returns
        -------
        ndarray, shape (N, 3)
            The new poses (heading not wrapped).
        """
        p = as_poses(poses)
        v = self.speed if speed is None else float(speed)
        om = np.asarray(omega, dtype=float)
        out = np.empty_like(p)
        out[:, 0] = p[:, 0] + v * np.cos(p[:, 2]) * self.dt
        out[:, 1] = p[:, 1] + v * np.sin(p[:, 2]) * self.dt
        out[:, 2] = p[:, 2] + om * self.dt
        if rng is not None:
            out += rng.standard_normal(out.shape) * self.noise_std
        return out

    def rollout(self, pose: ArrayLike, omegas: ArrayLike) -> NDArray[np.float64]:
        """Noise-free states along a yaw-rate sequence.

        Parameters
        ----------
        pose : array_like, shape (3,)
            Start pose ``[x, y, theta]``.
        omegas : array_like, shape (H,) or (B, H)
            Yaw rates, rad/s; a batch of ``B`` sequences is allowed.

        Returns
        -------
        ndarray, shape (H + 1, 3) or (B, H + 1, 3)
            States including the start.
        """
        om = np.asarray(omegas, dtype=float)
        single = om.ndim == 1
        om2 = om[None, :] if single else om
        b, h = om2.shape
        p0 = as_poses(pose)[0]
        states = np.empty((b, h + 1, 3))
        # the steps of :meth:`step` as running sums (accumulate adds left to right: the same numbers)
        th = states[:, :, 2]
        th[:, 0] = p0[2]
        th[:, 1:] = om2 * self.dt
        np.cumsum(th, axis=1, out=th)
        for i, trig in ((0, np.cos), (1, np.sin)):
            c = states[:, :, i]
            c[:, 0] = p0[i]
            c[:, 1:] = self.speed * trig(th[:, :-1]) * self.dt
            np.cumsum(c, axis=1, out=c)
        return states[0] if single else states

    def casadi_step(self, pose: Any, omega: Any, speed: Any = None) -> casadi.MX | casadi.SX:
        """Symbolic step for CasADi (no noise).

        Parameters
        ----------
        pose : casadi.SX or casadi.MX, shape (3, 1)
            ``[x, y, theta]``.
        omega : casadi expression
            Yaw rate, rad/s.
        speed : casadi expression or float, optional
            Forward speed, default :attr:`speed`.

        Returns
        -------
        casadi expression, shape (3, 1)
            The next pose.
        """
        import casadi as ca

        v = self.speed if speed is None else speed
        return ca.vertcat(
            pose[0] + v * ca.cos(pose[2]) * self.dt,
            pose[1] + v * ca.sin(pose[2]) * self.dt,
            pose[2] + omega * self.dt,
        )
