"""Histogram (grid) beliefs over the vehicle position, with optional heading layers.

A :class:`GridBelief` holds probability masses on a regular window of
rectangular cells over ``x, y`` (the paper's 0.25 m x 0.25 m cells on its lab
map; here any cell size). The heading is carried in one of two ways:

* **one layer** (the paper's choice, "heading from the filter's estimate"):
  every cell shares one heading, with a variance kept for :attr:`GridBelief.cov`;
* **heading layers**: masses of shape ``(nh, ny, nx)``, layer ``k`` holding
  the mass whose heading is ``headings[k]``.

Each layer may carry a sub-cell ``offset`` (metres): the mass of cell
``(i, j)`` of layer ``k`` sits at the cell centre plus ``offsets[k]``. Filters
and planners move a belief rigidly by changing these offsets, so a 5 cm step
on 25 cm cells does not smear mass over cells (see :mod:`magopt.estimation.grid_filter`).

Conventions (the same as :mod:`magopt.estimation.belief`)
---------------------------------------------
* ``mean`` is ``[x, y, theta]``: the mass-weighted mean position (cell centres
  plus offsets) and the circular mean of the layer headings.
* ``cov`` is the ``(3, 3)`` covariance of the piecewise-uniform density that
  the histogram stands for: the discrete covariance of the cell centres plus
  ``diag(dx^2, dy^2) / 12`` (a uniform spread inside each cell), and for the
  heading the layer spread plus :attr:`GridBelief.heading_var`.
* ``entropy`` is the differential entropy of the position marginal in nats,
  ``-sum_i p_i log(p_i / A)`` over cells of area ``A = dx * dy`` (layers
  summed per cell); a uniform belief over ``n`` cells gives ``log(n A)``. It
  is the histogram estimate :meth:`magopt.estimation.belief.ParticleBelief.entropy` uses
  with the same cells, so a particle belief binned by
  :meth:`GridBelief.from_particles` has the same entropy.

Examples
--------
>>> import numpy as np
>>> from magopt.estimation.grid_belief import GridBelief
>>> b = GridBelief(np.ones((4, 5)), origin=(0.0, 0.0), cell=0.25)
>>> bool(np.isclose(b.entropy, np.log(20 * 0.25 ** 2)))
True
>>> b.mean.round(6).tolist()
[0.625, 0.5, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.special import erf, ive

from magopt import _validate
from magopt.errors import InvalidInputError
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.vehicle import wrap_angle

__all__ = ["GridBelief", "as_cell", "diffuse", "discrete_gaussian", "shift_cells"]


def as_cell(cell: float | Sequence[float] | ArrayLike, name: str = "cell") -> tuple[float, float]:
    """Validate a cell size: one side for square cells or ``(dx, dy)``.

    Parameters
    ----------
    cell : float or sequence of two floats
        Cell side(s), metres (> 0, finite).
    name : str
        Name for the error message.

    Returns
    -------
    tuple of float
        ``(dx, dy)`` in metres.

    Examples
    --------
    >>> as_cell(0.25), as_cell((0.5, 0.25))
    ((0.25, 0.25), (0.5, 0.25))
    """
    if isinstance(cell, bool):
        raise InvalidInputError(f"{name} must be a positive length in metres or a pair (dx, dy), got {cell!r}")
    try:
        arr = np.asarray(cell, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        msg = f"{name} must be a positive length in metres or a pair (dx, dy), got {cell!r}"
        raise InvalidInputError(msg) from None
    if arr.size == 1:
        arr = np.repeat(arr, 2)
    if arr.size != 2 or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise InvalidInputError(f"{name} must be a positive length in metres or a pair (dx, dy), got {cell!r}")
    return (float(arr[0]), float(arr[1]))


def discrete_gaussian(variance: float, tol: float = 1e-12) -> NDArray[np.float64]:
    """Return the discrete Gaussian kernel ``T(n, t) = exp(-t) I_n(t)`` of variance ``t``.

    Unlike a sampled Gaussian, this kernel has *exactly* the requested
    variance however small it is (a 1 cm step noise on 25 cm cells is a
    variance of 0.0016 cells^2), it is non-negative, sums to one and composes
    (``T(t1) * T(t2) = T(t1 + t2)``): it is the law of a continuous-time random
    walk on the integers, the natural process noise of a grid.

    Parameters
    ----------
    variance : float
        Variance in cells^2 (>= 0).
    tol : float
        Tail mass below which the kernel is truncated (then renormalised).

    Returns
    -------
    ndarray, shape (2 r + 1,)
        Symmetric kernel centred on index ``r``.

    Examples
    --------
    >>> k = discrete_gaussian(0.5)
    >>> round(float(k.sum()), 12), round(float(np.sum(k * (np.arange(k.size) - k.size // 2) ** 2)), 9)
    (1.0, 0.5)
    """
    t = float(variance)
    if not (math.isfinite(t) and t >= 0):
        raise InvalidInputError(f"variance must be finite and >= 0 (cells^2), got {variance!r}")
    if t == 0.0:
        return np.ones(1)
    r = 1
    while True:
        n = np.arange(-r, r + 1)
        k = ive(n, t)
        if k[0] < tol or r > 10_000:
            break
        r = 2 * r
    keep = k >= tol * k[r]
    keep[r] = True
    lo = int(np.argmax(keep))
    k = k[lo : k.size - lo]
    return k / k.sum()


def shift_cells(a: NDArray[np.float64], ry: int, rx: int) -> NDArray[np.float64]:
    """Shift a ``(..., ny, nx)`` array by whole cells with zero fill (positive = towards higher index).

    Parameters
    ----------
    a : ndarray, shape (..., ny, nx)
        Masses on the cells.
    ry, rx : int
        Shift in cells along y (rows) and x (columns).

    Returns
    -------
    ndarray, shape (..., ny, nx)
        The shifted masses (``a`` itself when both shifts are 0); mass shifted past an edge is lost.
    """
    if ry == 0 and rx == 0:
        return a
    out = np.zeros_like(a)
    ny, nx = a.shape[-2:]
    if abs(ry) >= ny or abs(rx) >= nx:
        return out
    ys = slice(max(ry, 0), ny + min(ry, 0))
    yd = slice(max(-ry, 0), ny + min(-ry, 0))
    xs = slice(max(rx, 0), nx + min(rx, 0))
    xd = slice(max(-rx, 0), nx + min(-rx, 0))
    out[..., ys, xs] = a[..., yd, xd]
    return out


def diffuse(prob: NDArray[np.float64], var_x: float, var_y: float) -> NDArray[np.float64]:
    """Convolve masses ``(..., ny, nx)`` with discrete Gaussians along x and y (zero outside).

    Parameters
    ----------
    prob : ndarray, shape (..., ny, nx)
        Masses.
    var_x, var_y : float
        Variances in cells^2 along x (last axis) and y.

    Returns
    -------
    ndarray, same shape
        The diffused masses (mass leaving the window is lost).
    """
    out = prob
    if var_x > 0:
        out = ndimage.convolve1d(out, discrete_gaussian(var_x), axis=-1, mode="constant", cval=0.0)
    if var_y > 0:
        out = ndimage.convolve1d(out, discrete_gaussian(var_y), axis=-2, mode="constant", cval=0.0)
    return np.clip(out, 0.0, None) if out is not prob else prob.copy()


def _interval_mass(edges: NDArray[np.float64], mu: float, sd: float) -> NDArray[np.float64]:
    if sd <= 0:
        m = np.zeros(edges.size - 1)
        k = int(np.searchsorted(edges, mu, side="right")) - 1
        if 0 <= k < m.size:
            m[k] = 1.0
        return m
    c = erf((edges - mu) / (sd * math.sqrt(2.0)))
    return np.clip(0.5 * np.diff(c), 0.0, None)


class GridBelief:
    """A histogram over position cells, with one or several heading layers.

    Parameters
    ----------
    prob : array_like, shape (ny, nx) or (nh, ny, nx)
        Non-negative masses (normalised here). Row ``j`` is the cell
        ``[y0 + j dy, y0 + (j + 1) dy)``, column ``i`` likewise in x.
    origin : array_like, shape (2,)
        ``(x0, y0)``: the lower-left corner of cell ``(0, 0)``, metres.
    cell : float or (float, float)
        Cell side ``d`` or ``(dx, dy)``, metres.
    heading : float or array_like, shape (nh,)
        Heading of each layer, radians (one value for a 2-D ``prob``).
    heading_var : float
        Heading variance inside a layer, rad^2 (>= 0): the filter's heading
        uncertainty when there is one layer.
    offsets : array_like, shape (nh, 2), optional
        Sub-cell displacement of each layer's masses, metres; default zeros.

    Raises
    ------
    InvalidInputError
        Bad shapes, negative or non-finite masses, masses summing to zero.
    """

    def __init__(
        self,
        prob: ArrayLike,
        origin: ArrayLike,
        cell: float | Sequence[float],
        heading: float | ArrayLike = 0.0,
        heading_var: float = 0.0,
        offsets: ArrayLike | None = None,
    ) -> None:
        p = np.asarray(prob, dtype=float)
        if p.ndim == 2:
            p = p[None]
        if p.ndim != 3 or min(p.shape) < 1:
            raise InvalidInputError(f"prob must have shape (ny, nx) or (nh, ny, nx), got {np.shape(prob)}")
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            raise InvalidInputError("prob must be finite and >= 0")
        tot = float(p.sum())
        if not tot > 0:
            raise InvalidInputError("prob sums to zero: the belief is empty")
        nh = p.shape[0]
        o = np.asarray(origin, dtype=float).reshape(-1)
        if o.shape != (2,) or not np.all(np.isfinite(o)):
            raise InvalidInputError(f"origin must be two finite numbers (x0, y0) in metres, got {origin!r}")
        dx, dy = as_cell(cell)
        th = np.asarray(heading, dtype=float).reshape(-1)
        if th.size == 1 and nh > 1:
            raise InvalidInputError(f"heading must give one value per layer, shape ({nh},), got one value")
        if th.shape != (nh,) or not np.all(np.isfinite(th)):
            raise InvalidInputError(f"heading must have shape ({nh},) of finite radians, got shape {th.shape}")
        hv = float(heading_var)
        if not (math.isfinite(hv) and hv >= 0):
            raise InvalidInputError(f"heading_var must be finite and >= 0 rad^2, got {heading_var!r}")
        off = np.zeros((nh, 2)) if offsets is None else np.asarray(offsets, dtype=float)
        if off.shape != (nh, 2) or not np.all(np.isfinite(off)):
            raise InvalidInputError(f"offsets must have shape ({nh}, 2) in metres, got {off.shape}")
        self._p = p / tot
        self._p.flags.writeable = False
        self._origin = o
        self._cell = (dx, dy)
        self._headings = wrap_angle(th)
        self._hvar = hv
        self._offsets = off.copy()
        self._mean: NDArray[np.float64] | None = None
        self._cov: NDArray[np.float64] | None = None
        self.lost_mass = 0.0

    # ------------------------------------------------------------- constructors
    @classmethod
    def gaussian(
        cls,
        mean: ArrayLike,
        cov: ArrayLike,
        origin: ArrayLike,
        cell: float | Sequence[float],
        shape: tuple[int, int],
    ) -> GridBelief:
        """Cell masses of a Gaussian over position (one heading layer).

        Exact cell integrals (products of error functions) when the position
        covariance is diagonal; otherwise the density averaged on 8 x 8
        points per cell.

        Parameters
        ----------
        mean : array_like, shape (3,)
            ``[x, y, theta]``, metres and radians.
        cov : array_like, shape (3, 3)
            Pose covariance (m^2, rad^2); ``cov[2, 2]`` becomes the heading variance.
        origin : array_like, shape (2,)
            Lower-left corner of the window, metres.
        cell : float or (float, float)
            Cell side(s), metres.
        shape : tuple of int
            ``(ny, nx)`` cells.

        Returns
        -------
        GridBelief
            The discretised Gaussian (raises if it puts no mass in the window).

        Examples
        --------
        >>> import numpy as np
        >>> b = GridBelief.gaussian([0.0, 0.0, 0.0], np.diag([0.04, 0.04, 0.0]), (-2.0, -2.0), 0.1, (40, 40))
        >>> # cell masses sit at the centres (+ cell^2 / 12 per axis, Sheppard), and the
        >>> # piecewise-uniform convention adds another cell^2 / 12 per axis
        >>> bool(abs(b.cov_trace - (0.08 + 4 * 0.1**2 / 12)) < 1e-4)
        True
        """
        mu = np.asarray(mean, dtype=float).reshape(-1)
        c = np.asarray(cov, dtype=float)
        if mu.shape != (3,) or c.shape != (3, 3):
            raise InvalidInputError(f"mean must have shape (3,) and cov (3, 3), got {mu.shape} and {c.shape}")
        dx, dy = as_cell(cell)
        ny, nx = _as_shape(shape)
        o = np.asarray(origin, dtype=float).reshape(2)
        ex = o[0] + dx * np.arange(nx + 1)
        ey = o[1] + dy * np.arange(ny + 1)
        sxx, syy, sxy = float(c[0, 0]), float(c[1, 1]), float(c[0, 1])
        if sxx < 0 or syy < 0:
            raise InvalidInputError("cov must have non-negative variances")
        if sxy == 0.0 or sxx == 0.0 or syy == 0.0:
            p = np.outer(_interval_mass(ey, mu[1], math.sqrt(syy)), _interval_mass(ex, mu[0], math.sqrt(sxx)))
        else:
            s = 8
            u = (np.arange(s) + 0.5) / s
            xs = (ex[:-1, None] + dx * u[None, :]).ravel()
            ys = (ey[:-1, None] + dy * u[None, :]).ravel()
            X, Y = np.meshgrid(xs - mu[0], ys - mu[1])
            inv = np.linalg.inv(np.array([[sxx, sxy], [sxy, syy]]))
            q = inv[0, 0] * X * X + 2 * inv[0, 1] * X * Y + inv[1, 1] * Y * Y
            dens = np.exp(-0.5 * q)
            p = dens.reshape(ny, s, nx, s).sum(axis=(1, 3))
        if not float(p.sum()) > 0:
            raise InvalidInputError(f"the Gaussian around {mu[:2].tolist()} puts no mass in the grid window")
        return cls(p, o, (dx, dy), heading=float(mu[2]), heading_var=max(float(c[2, 2]), 0.0))

    @classmethod
    def from_particles(
        cls,
        belief: ParticleBelief,
        cell: float | Sequence[float],
        shape: tuple[int, int] = (41, 41),
        center: ArrayLike | None = None,
        heading_bins: int | None = None,
    ) -> GridBelief:
        """Bin a particle belief onto a window of cells.

        Cells are aligned to integer multiples of the cell size (cell ``i``
        spans ``[i dx, (i + 1) dx)``), the binning that
        :func:`magopt.estimation.belief.histogram_entropy` uses, so the entropies agree
        when the window holds every particle. Particles outside the window
        are dropped; their total weight is kept in :attr:`lost_mass`.

        Parameters
        ----------
        belief : ParticleBelief
            The particles and weights.
        cell : float or (float, float)
            Cell side(s), metres.
        shape : tuple of int
            ``(ny, nx)`` cells of the window (paper-like default 41 x 41).
        center : array_like, shape (2,), optional
            Window centre, metres; default the belief mean.
        heading_bins : int, optional
            Number of heading layers; ``None`` gives one layer with the
            circular mean heading and its variance. With ``K`` layers the
            headings are split into ``K`` equal bins spanning the particles'
            spread around the circular mean; each layer's heading is the
            weighted mean of its particles.

        Returns
        -------
        GridBelief
            The binned belief.

        Raises
        ------
        InvalidInputError
            No particle weight inside the window, or bad arguments.
        """
        if not isinstance(belief, ParticleBelief):
            raise InvalidInputError(f"belief must be a ParticleBelief, got {type(belief).__name__}")
        dx, dy = as_cell(cell)
        ny, nx = _as_shape(shape)
        parts = belief.particles
        w = belief.weights
        c = belief.mean[:2] if center is None else np.asarray(center, dtype=float).reshape(2)
        i0 = math.floor(float(c[0]) / dx) - nx // 2
        j0 = math.floor(float(c[1]) / dy) - ny // 2
        ix = np.floor(parts[:, 0] / dx).astype(np.int64) - i0
        iy = np.floor(parts[:, 1] / dy).astype(np.int64) - j0
        ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny) & (w > 0)
        kept = float(w[ok].sum())
        if not kept > 0:
            raise InvalidInputError("no particle weight falls inside the grid window; enlarge shape or move center")
        wk = w[ok]
        th = parts[ok, 2]
        mu_th = math.atan2(float(wk @ np.sin(th)), float(wk @ np.cos(th)))
        res = wrap_angle(th - mu_th)
        flat = iy[ok] * nx + ix[ok]
        if heading_bins is None or heading_bins == 1:
            if heading_bins is not None:
                _validate.integer("heading_bins", heading_bins, 1)
            p = np.bincount(flat, weights=wk, minlength=nx * ny).reshape(1, ny, nx)
            hv = float(wk @ (res * res)) / kept
            out = cls(p, (i0 * dx, j0 * dy), (dx, dy), heading=[mu_th], heading_var=hv)
        else:
            k = _validate.integer("heading_bins", heading_bins, 1)
            r = float(np.max(np.abs(res))) * (1.0 + 1e-9) + 1e-12
            b = np.clip(np.floor((res + r) / (2 * r) * k).astype(np.int64), 0, k - 1)
            p = np.bincount(b * (nx * ny) + flat, weights=wk, minlength=k * nx * ny).reshape(k, ny, nx)
            mass = np.bincount(b, weights=wk, minlength=k)
            s1 = np.bincount(b, weights=wk * res, minlength=k)
            s2 = np.bincount(b, weights=wk * res * res, minlength=k)
            centre = -r + (np.arange(k) + 0.5) * (2 * r / k)
            with np.errstate(invalid="ignore", divide="ignore"):
                mres = np.where(mass > 0, s1 / np.where(mass > 0, mass, 1.0), centre)
            within = float(np.sum(s2 - mass * mres * mres)) / kept
            out = cls(p, (i0 * dx, j0 * dy), (dx, dy), heading=mu_th + mres, heading_var=max(within, 0.0))
        out.lost_mass = 1.0 - kept
        return out

    # --------------------------------------------------------------- geometry
    @property
    def prob(self) -> NDArray[np.float64]:
        """Normalised masses ``(nh, ny, nx)`` (read-only)."""
        return self._p

    @property
    def marginal(self) -> NDArray[np.float64]:
        """Position masses ``(ny, nx)``, layers summed."""
        return self._p.sum(axis=0)

    @property
    def shape(self) -> tuple[int, int]:
        """Window shape ``(ny, nx)`` in cells."""
        return (int(self._p.shape[1]), int(self._p.shape[2]))

    @property
    def n_layers(self) -> int:
        """Number of heading layers ``nh``."""
        return int(self._p.shape[0])

    @property
    def cell(self) -> tuple[float, float]:
        """Cell sides ``(dx, dy)``, metres."""
        return self._cell

    @property
    def cell_area(self) -> float:
        """Cell area ``dx * dy``, m^2."""
        return self._cell[0] * self._cell[1]

    @property
    def origin(self) -> NDArray[np.float64]:
        """Lower-left corner ``(x0, y0)`` of the window, metres."""
        return self._origin.copy()

    @property
    def x(self) -> NDArray[np.float64]:
        """Cell-centre eastings ``(nx,)``, metres (without layer offsets)."""
        return self._origin[0] + self._cell[0] * (np.arange(self._p.shape[2]) + 0.5)

    @property
    def y(self) -> NDArray[np.float64]:
        """Cell-centre northings ``(ny,)``, metres (without layer offsets)."""
        return self._origin[1] + self._cell[1] * (np.arange(self._p.shape[1]) + 0.5)

    @property
    def headings(self) -> NDArray[np.float64]:
        """Layer headings ``(nh,)``, radians in ``[-pi, pi)``."""
        return self._headings.copy()

    @property
    def heading_var(self) -> float:
        """Within-layer heading variance, rad^2."""
        return self._hvar

    @property
    def offsets(self) -> NDArray[np.float64]:
        """Per-layer sub-cell displacements ``(nh, 2)``, metres."""
        return self._offsets.copy()

    # --------------------------------------------------------------- statistics
    @property
    def mean(self) -> NDArray[np.float64]:
        """Mean pose ``(3,)``: mass-weighted position, circular mean heading."""
        if self._mean is None:
            p = self._p
            lm = p.sum(axis=(1, 2))
            mx = float(np.sum(p.sum(axis=1) @ self.x) + lm @ self._offsets[:, 0])
            my = float(np.sum(p.sum(axis=2) @ self.y) + lm @ self._offsets[:, 1])
            th = math.atan2(float(lm @ np.sin(self._headings)), float(lm @ np.cos(self._headings)))
            self._mean = np.array([mx, my, th])
        return self._mean.copy()

    @property
    def cov(self) -> NDArray[np.float64]:
        """Pose covariance ``(3, 3)`` of the piecewise-uniform density (see module notes)."""
        if self._cov is None:
            p = self._p
            mu = self.mean
            dxs = (self.x[None, None, :] + self._offsets[:, 0, None, None]) - mu[0]
            dys = (self.y[None, :, None] + self._offsets[:, 1, None, None]) - mu[1]
            dth = wrap_angle(self._headings - mu[2])[:, None, None]
            dxs = np.broadcast_to(dxs, p.shape)
            dys = np.broadcast_to(dys, p.shape)
            dth_b = np.broadcast_to(dth, p.shape)
            c = np.empty((3, 3))
            d = (dxs, dys, dth_b)
            for a in range(3):
                for b in range(a, 3):
                    c[a, b] = c[b, a] = float(np.sum(p * d[a] * d[b]))
            c[0, 0] += self._cell[0] ** 2 / 12.0
            c[1, 1] += self._cell[1] ** 2 / 12.0
            c[2, 2] += self._hvar
            self._cov = c
        return self._cov.copy()

    @property
    def cov_trace(self) -> float:
        """Trace of the position covariance, m^2."""
        c = self.cov
        return float(c[0, 0] + c[1, 1])

    @property
    def entropy(self) -> float:
        """Differential entropy of the position marginal, nats (``-sum p log(p / A)``)."""
        m = self.marginal.ravel()
        m = m[m > 0]
        return float(-np.sum(m * (np.log(m) - math.log(self.cell_area))))

    @property
    def most_probable(self) -> NDArray[np.float64]:
        """Most probable position ``(2,)``: the heaviest cell's centre plus its mass-weighted layer offset."""
        m = self.marginal
        j, i = np.unravel_index(int(np.argmax(m)), m.shape)
        col = self._p[:, j, i]
        off = (col @ self._offsets) / float(col.sum())
        return np.array([self.x[i], self.y[j]]) + off

    def to_particles(self) -> ParticleBelief:
        """Return the occupied cells as a weighted particle set (cell centres plus offsets).

        Returns
        -------
        ParticleBelief
            One particle per occupied (layer, cell), weighted by its mass,
            with the histogram cell ``max(dx, dy)`` for its entropy.
        """
        k, j, i = np.nonzero(self._p > 0)
        xy = np.column_stack([self.x[i] + self._offsets[k, 0], self.y[j] + self._offsets[k, 1]])
        parts = np.column_stack([xy, self._headings[k]])
        return ParticleBelief(parts, np.log(self._p[k, j, i]), cell=max(self._cell))

    def __repr__(self) -> str:
        ny, nx = self.shape
        return (
            f"GridBelief({nx}x{ny} cells of {self._cell[0]:g} x {self._cell[1]:g} m, {self.n_layers} heading "
            f"layer(s), origin=({self._origin[0]:g}, {self._origin[1]:g}) m)"
        )


def _as_shape(shape: object) -> tuple[int, int]:
    pair: tuple[object, ...]
    try:
        pair = tuple(shape)  # type: ignore[call-overload, arg-type]
    except TypeError:
        pair = ()
    if len(pair) != 2:
        raise InvalidInputError(f"shape must be a pair (ny, nx) of cell counts, got {shape!r}")
    return (_validate.integer("shape[0] (ny)", pair[0], 1), _validate.integer("shape[1] (nx)", pair[1], 1))
