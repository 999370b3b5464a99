"""Histogram (grid) Bayes filter on a magnetic map: the paper's EER belief recursion.

The filter keeps a :class:`~magopt.estimation.grid_belief.GridBelief`: masses on a
window of cells (default the larger map spacing, the paper's 0.25 m on its
lab map) and, optionally, heading layers. One step follows the paper's
equations for ``bel(x_{k+1} | x_k, u_k)`` and ``bel(x_k | z_k)``:

**Motion update** (:meth:`GridFilter.predict`) — *shift plus process-noise
convolution*. Each heading layer moves rigidly by ``V dt (cos theta_k,
sin theta_k)``: the displacement is added to the layer's sub-cell offset and
whole cells are shifted once the offset passes half a cell, so a 5 cm step on
25 cm cells moves the mass exactly instead of smearing it (linear
interpolation of a fractional shift ``f`` would add a numerical variance of
``f (1 - f)`` cells^2 per step: 0.01 m^2 for 5 cm steps on 25 cm cells, 100
times the paper's 1 cm process noise). The position noise ``sigma_xy`` is then a convolution with the discrete Gaussian
kernel (:func:`~magopt.estimation.grid_belief.discrete_gaussian`, ``scipy.ndimage``),
whose variance is exactly ``(sigma_xy / cell)^2`` cells^2 even when that is far
below one cell. With one layer (the default, the paper's "heading from the
filter's estimate") the heading is a Gaussian whose mean follows the yaw rate
and whose variance grows by ``sigma_theta^2`` per step; it is not corrected by
readings, and heading errors do not spread the position. With
``heading_bins=K`` the heading is a histogram of ``K`` layers equally spaced
on the circle, turned by the yaw rate and convolved with the heading noise,
and each layer moves with its own heading (so heading uncertainty spreads the
position as it does for particles; mass moving between layers keeps its
cell, an error below half a cell for the few per cent that move per step).

**Measurement update** (:meth:`GridFilter.update`) — every occupied cell is
weighted by the Gaussian likelihood of the reading, ``N(z; h, s^2)`` with
``h`` the map at the cell (plus its heading model at the layer heading), in
log space before normalising. By default ``s^2 = sigma^2 + g^T diag(dx^2,
dy^2) g / 12`` (``g`` the map gradient): the likelihood of the reading taken
anywhere in the cell, the map linearised over it
(:func:`~magopt.estimation.likelihood.cell_reading_std`) (``cell_likelihood=False``
gives the cell-centre likelihood ``s = sigma``).

**The grid is the support; masked cells are unknown field.** Cells outside
the grid's bounds have probability zero after every motion update; cells in
masked map cells are weighed by the field prior, as in the particle filter
(``off_map="prior"``, counted in ``events.off_map``; ``"impossible"``: zero).
``map_std=True`` adds the map's standard error to the variance
(:mod:`magopt.estimation.likelihood`).

**Degenerate weights.** When no mass is left (every occupied cell left the
map, or a reading is impossible everywhere) the filter does not crash and
never returns NaN: it counts a *degenerate* event and re-spreads the belief
as a Gaussian ``N(mu, k (C + diag(dx^2, dy^2, (2 deg)^2)))`` around the last
good mean and covariance (``k = recovery_inflation``), the recovery rule of
:mod:`magopt.estimation.filtering` shared with the particle filter; if that
Gaussian puts no mass inside the map the valid cells of the window are filled
uniformly (``uniform_fills``). After recovering in an update
the reading is applied once more and dropped if it is still impossible.
Mass that diffuses past the window edge is lost and counted
(``truncations``); the window follows the belief (it is re-centred by whole
cells when the mean drifts more than one cell from its centre).

Examples
--------
>>> import numpy as np
>>> import magopt as mo
>>> from magopt.estimation.grid_filter import GridFilter
>>> x = np.linspace(0.0, 4.0, 17); y = np.linspace(0.0, 4.0, 17)
>>> X, Y = np.meshgrid(x, y)
>>> m = mo.MagneticMap.from_grid(x, y, 100.0 * X + 50.0 * Y)
>>> gf = GridFilter(m, mo.Unicycle(), sigma=10.0)
>>> gf.initialize([1.0, 2.0, 0.0])
>>> gf.predict(0.0)
>>> gf.update(205.0)
>>> gf.belief.mean.shape, gf.events.degenerate
((3,), 0)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from magopt import _validate
from magopt.errors import InvalidInputError, MagoptError, OutsideMapError
from magopt.estimation.filtering import PAPER_P0, EventLog, FilterEvent, FilterEvents, recovery_covariance
from magopt.estimation.grid_belief import GridBelief, as_cell, diffuse, discrete_gaussian, shift_cells
from magopt.estimation.grid_window import heading_layer_masses, recentre_shift
from magopt.estimation.likelihood import OFF_MAP_POLICIES, FieldPrior, check_map_std, reading_log_likelihood
from magopt.estimation.map_sampling import in_support
from magopt.estimation.vehicle import Unicycle, wrap_angle
from magopt.maps.grid import MagneticMap
from magopt.rng import RngLike, as_generator

__all__ = ["GridFilter"]

_MAX_WINDOW = 161


class GridFilter:
    """Histogram Bayes filter over position (and optional heading layers) on a magnetic map.

    Offers the particle filter's interface (:meth:`initialize`,
    :meth:`predict`, :meth:`update`, :attr:`belief`, :attr:`events`,
    :meth:`reseed`), so :func:`magopt.sim.closed_loop.simulate` drives either. See the
    module notes for the algorithm.

    Parameters
    ----------
    map : MagneticMap
        The prior anomaly map (the measurement model).
    vehicle : Unicycle
        Motion model and process noise.
    sigma : float
        Magnetometer noise standard deviation, nT (> 0). Paper: 100.
    cell : float or (float, float), optional
        Cell side(s), metres; default the larger map spacing (the paper's
        0.25 m cells on its lab map, and the cell of the particle filter's
        entropy).
    shape : (int, int), optional
        Window ``(ny, nx)`` in cells; default twice the map extent plus one
        cell per axis (so the window covers the map wherever the vehicle
        is), capped at 161 cells.
    heading_bins : int, optional
        Number of heading layers on the circle (>= 2); ``None`` keeps one
        layer with a Gaussian heading.
    use_heading : bool
        Include the map's heading model (if any) in the predicted reading.
    recovery_inflation : float
        Factor ``k >= 1`` on the recovery covariance.
    mass_floor : float
        Cells lighter than ``mass_floor`` times the heaviest are set to zero
        after each step (keeps the belief sparse; default 1e-12).
    cell_likelihood : bool
        Weight each cell by the likelihood of the reading taken anywhere in
        it (the map linearised over the cell: variance ``sigma^2 + g^T
        diag(dx^2, dy^2) g / 12``, ``g`` the gradient) instead of at its
        centre. Without it a cell is as sharp as a point: on a 0.25 m grid
        and a 1000 nT/m gradient the reading varies by 250 nT inside one cell,
        and the centre likelihood overstates what a 100 nT reading reveals.
    rng : numpy.random.Generator or int or None
        Accepted for interface parity; the grid filter draws no random numbers.
    off_map : {"prior", "impossible"}
        Masked cells: weighed by the field prior (default) or impossible.
    map_std : bool
        Add the map's standard error to the variance (needs ``map.has_std``).

    Raises
    ------
    InvalidInputError
        A parameter out of range, or ``map_std=True`` without ``map.has_std``.
    """

    def __init__(
        self,
        map: MagneticMap,
        vehicle: Unicycle,
        sigma: float = 100.0,
        cell: float | tuple[float, float] | None = None,
        shape: tuple[int, int] | None = None,
        heading_bins: int | None = None,
        use_heading: bool = True,
        recovery_inflation: float = 4.0,
        mass_floor: float = 1e-12,
        cell_likelihood: bool = True,
        rng: RngLike = None,
        off_map: str = "prior",
        map_std: bool = False,
    ) -> None:
        if not isinstance(map, MagneticMap):
            raise InvalidInputError(f"map must be a MagneticMap, got {type(map).__name__}")
        if not isinstance(vehicle, Unicycle):
            raise InvalidInputError(f"vehicle must be a Unicycle, got {type(vehicle).__name__}")
        s = _validate.positive("sigma (the magnetometer noise in nT)", sigma)
        dx, dy = as_cell(max(map.spacing) if cell is None else cell)
        if shape is None:
            ex, ey = map.extent
            shape = (min(2 * math.ceil(ey / dy) + 1, _MAX_WINDOW), min(2 * math.ceil(ex / dx) + 1, _MAX_WINDOW))
        try:
            ny, nx = shape
        except (TypeError, ValueError):
            raise InvalidInputError(f"shape must be a pair (ny, nx) of cell counts, got {shape!r}") from None
        ny, nx = _validate.integer("shape[0]", ny, 1), _validate.integer("shape[1]", nx, 1)
        heading_bins = _validate.integer("heading_bins (layers)", heading_bins, 2, allow_none=True)
        use_heading = _validate.flag("use_heading", use_heading)
        cell_likelihood = _validate.flag("cell_likelihood", cell_likelihood)
        k = _validate.finite("recovery_inflation", recovery_inflation, low=1.0)
        fl = _validate.finite("mass_floor", mass_floor, low=0.0)
        if not fl < 1e-3:
            raise InvalidInputError(f"mass_floor must be in [0, 1e-3), got {mass_floor!r}")
        self._off_map = _validate.choice("off_map", off_map, OFF_MAP_POLICIES)
        self._map_std = check_map_std(map, map_std)
        self._map = map
        self._vehicle = vehicle
        self._sigma = s
        self._cell = (dx, dy)
        self._shape = (ny, nx)
        self._nh = 1 if heading_bins is None else int(heading_bins)
        self._use_heading = use_heading and map.has_heading_model
        self._inflation = k
        self._floor = fl
        self._cell_likelihood = cell_likelihood
        self._rng = as_generator(rng)
        self._prior = FieldPrior.of(map, self._use_heading)
        self._p: NDArray[np.float64] | None = None
        self._origin = np.zeros(2)
        self._off = np.zeros((self._nh, 2))
        self._theta = 0.0  # one layer: heading mean; layers: heading of layer 0
        self._pth = 0.0  # one layer: heading variance
        self._belief: GridBelief | None = None
        self._log = EventLog()

    # ------------------------------------------------------------------ properties
    @property
    def map(self) -> MagneticMap:
        """The filter's map."""
        return self._map

    @property
    def vehicle(self) -> Unicycle:
        """The filter's motion model."""
        return self._vehicle

    @property
    def sigma(self) -> float:
        """Magnetometer noise standard deviation, nT."""
        return self._sigma

    @property
    def cell(self) -> tuple[float, float]:
        """Cell sides ``(dx, dy)``, metres."""
        return self._cell

    @property
    def shape(self) -> tuple[int, int]:
        """Window shape ``(ny, nx)`` in cells."""
        return self._shape

    @property
    def heading_bins(self) -> int | None:
        """Number of heading layers, or ``None`` for one Gaussian heading."""
        return None if self._nh == 1 else self._nh

    @property
    def initialized(self) -> bool:
        """Whether a belief exists."""
        return self._p is not None

    @property
    def off_map(self) -> str:
        """What happens to mass in masked cells: ``"prior"`` or ``"impossible"``."""
        return self._off_map

    @property
    def uses_map_std(self) -> bool:
        """Whether the likelihood variance includes the map's standard error."""
        return self._map_std

    @property
    def field_prior(self) -> FieldPrior:
        """The field prior weighing masked cells (mean nT, variance nT^2)."""
        return self._prior

    @property
    def events(self) -> FilterEvents:
        """Event counts since the last initialisation (``resampled`` is always 0)."""
        return self._log.events

    @property
    def last_event(self) -> FilterEvent:
        """Most significant event since the last :meth:`predict` (or initialisation)."""
        return self._log.last

    @property
    def belief(self) -> GridBelief:
        """The current belief (:class:`~magopt.estimation.grid_belief.GridBelief`).

        Returns
        -------
        GridBelief
            Masses, window origin, cell, layer headings and offsets; its
            ``mean``, ``cov``, ``cov_trace`` and ``entropy`` are the filter's estimate.
        """
        p = self._require()
        if self._belief is None:
            self._belief = GridBelief(
                p.copy(), self._origin, self._cell, heading=self._headings(), heading_var=self._heading_var(),
                offsets=self._off,
            )
        return self._belief

    def reseed(self, rng: RngLike) -> None:
        """Replace the random generator (interface parity; the grid filter draws nothing).

        Parameters
        ----------
        rng : numpy.random.Generator or int or None
            The new generator or seed.
        """
        self._rng = as_generator(rng)

    # ------------------------------------------------------------------ initialisation
    def initialize(self, pose: ArrayLike, cov: ArrayLike | None = None) -> None:
        """Start from a Gaussian around a pose (zero outside the map); resets the events.

        Parameters
        ----------
        pose : array_like, shape (3,)
            Mean ``[x, y, theta]``; the position must be inside the map (with
            ``off_map="prior"`` a masked cell will do).
        cov : array_like, shape (3, 3), optional
            Covariance (m^2, rad^2); default the paper's ``P0 = diag(0.1^2,
            0.1^2, (2 deg)^2)``. Position-heading correlations are ignored.

        Raises
        ------
        OutsideMapError
            The position is outside the map.
        InvalidInputError
            Bad shapes, or no mass of the Gaussian lands inside the map.
        """
        mu = _validate.pose("pose", pose)
        c = PAPER_P0.copy() if cov is None else _validate.covariance("cov", cov, 3)
        if not bool(in_support(self._map, mu[None, :2], self._off_map == "prior")[0]):
            (x0, x1), (y0, y1) = self._map.bounds
            raise OutsideMapError(
                f"pose position {mu[:2].tolist()} is outside the map x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}] m"
                + (" (or in a masked cell; off_map='prior' allows those)" if self._off_map == "impossible" else "")
            )
        self._log.reset()
        if not self._spread(mu, 0.5 * (c + c.T)):
            raise InvalidInputError(
                f"the initial Gaussian around {mu.tolist()} puts no mass inside the map within the window"
            )

    def initialize_uniform(self) -> None:
        """Uniform over the map's valid cells and over the heading layers (global localisation).

        Raises
        ------
        InvalidInputError
            With one heading layer (a uniform heading needs ``heading_bins``),
            or when the window is smaller than the map.
        """
        if self._nh == 1:
            raise InvalidInputError("global localisation needs heading layers: build the GridFilter with heading_bins")
        (x0, x1), (y0, y1) = self._map.bounds
        ny, nx = self._shape
        dx, dy = self._cell
        if nx * dx < (x1 - x0) or ny * dy < (y1 - y0):
            raise InvalidInputError(
                f"the window ({nx} x {ny} cells of {dx:g} x {dy:g} m) is smaller than the map; enlarge shape"
            )
        self._log.reset()
        self._fill_uniform(np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0]), 0.0)

    # ------------------------------------------------------------------ the step
    def predict(self, omega: float, speed: float | None = None) -> None:
        """Motion update: shift every layer by its displacement, convolve with the process noise.

        Parameters
        ----------
        omega : float
            Commanded yaw rate, rad/s.
        speed : float, optional
            Forward speed for this step, m/s (>= 0); default ``vehicle.speed``.

        Raises
        ------
        MagoptError
            The filter has not been initialised.
        InvalidInputError
            Non-finite ``omega`` or a bad ``speed``.
        """
        p = self._require()
        om = _validate.finite("omega", omega)
        v = self._vehicle.speed if speed is None else _validate.nonneg("speed (m/s)", speed)
        veh = self._vehicle
        dt = veh.dt
        self._log.new_step()
        prev = (p, self._origin, self._off, self._theta, self._pth)
        th = self._headings()
        self._off = self._off + v * dt * np.column_stack([np.cos(th), np.sin(th)])
        self._theta = float(wrap_angle(self._theta + om * dt))
        if self._nh == 1:
            self._pth += veh.sigma_theta**2
        else:
            dth = 2.0 * math.pi / self._nh
            var = (veh.sigma_theta / dth) ** 2
            if var > 0:
                p = ndimage.convolve1d(p, discrete_gaussian(var), axis=0, mode="wrap")
        before = float(p.sum())
        p = self._roll_layers(p)
        p = diffuse(p, (veh.sigma_xy / self._cell[0]) ** 2, (veh.sigma_xy / self._cell[1]) ** 2)
        p = self._recentre(p)
        after = float(p.sum())
        if before > 0 and (before - after) > 1e-9 * before:
            self._log.count("truncations", FilterEvent.TRUNCATED)
        good = p
        inside = p * self._inside_mask(p)  # within the grid's bounds (off_map="impossible": in valid cells)
        if not float(inside.sum()) > 0:
            self._log.count("degenerate")
            if float(good.sum()) > 0:
                self._commit(good)
                mean, cov = self.belief.mean, self.belief.cov
            else:  # all the mass left the window: the last belief moved by the motion model
                mean, cov = self._moved(prev, om * dt, v * dt)
            self._recover(mean, cov)
            return
        self._commit(inside)

    def _moved(
        self, prev: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float, float], dth: float,
        step: float,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mean and covariance of the belief ``prev`` (mass, origin, offsets, heading, variance) after a step."""
        now = (self._p, self._origin, self._off, self._theta, self._pth)
        self._p, self._origin, self._off, self._theta, self._pth = prev
        self._belief = None
        b = self.belief
        self._p, self._origin, self._off, self._theta, self._pth = now
        self._belief = None
        mu = b.mean + np.array([step * math.cos(b.mean[2]), step * math.sin(b.mean[2]), dth])
        return mu, b.cov

    def update(self, z: float, heading: float | None = None) -> None:
        """Measurement update with one scalar reading.

        Parameters
        ----------
        z : float
            The reading, nT (finite).
        heading : float, optional
            Heading (rad) for the map's heading model in every cell; default
            each layer's heading.

        Raises
        ------
        MagoptError
            The filter has not been initialised.
        InvalidInputError
            ``z`` or ``heading`` not finite.
        """
        self._require()
        zf = _validate.finite("z (the magnetometer reading in nT)", z)
        hd = _validate.finite("heading", heading, allow_none=True)
        new = self._weighted(zf, hd)
        if new is not None:
            self._commit(new)
            return
        self._log.count("degenerate")
        b = self.belief
        self._recover(b.mean, b.cov)
        new = self._weighted(zf, hd)
        if new is None:
            self._log.count("dropped_readings")
        else:
            self._commit(new)

    # ------------------------------------------------------------------ internals
    def _require(self) -> NDArray[np.float64]:
        if self._p is None:
            raise MagoptError("the grid filter has no belief yet; call initialize(pose) first")
        return self._p

    def _headings(self) -> NDArray[np.float64]:
        if self._nh == 1:
            return np.array([self._theta])
        return wrap_angle(self._theta + 2.0 * math.pi * np.arange(self._nh) / self._nh)

    def _heading_var(self) -> float:
        if self._nh == 1:
            return self._pth
        return (2.0 * math.pi / self._nh) ** 2 / 12.0

    def _centres(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        ny, nx = self._shape
        return (
            self._origin[0] + self._cell[0] * (np.arange(nx) + 0.5),
            self._origin[1] + self._cell[1] * (np.arange(ny) + 0.5),
        )

    def _commit(self, p: NDArray[np.float64]) -> None:
        tot = float(p.sum())
        p = p / tot
        if self._floor > 0:
            p = np.where(p >= self._floor * float(p.max()), p, 0.0)
            p /= float(p.sum())
        self._p = p
        self._belief = None

    def _active(self, p: NDArray[np.float64]) -> tuple[NDArray[np.int64], ...]:
        return np.nonzero(p > 0)

    def _positions(self, k: NDArray[np.int64], j: NDArray[np.int64], i: NDArray[np.int64]) -> NDArray[np.float64]:
        xc, yc = self._centres()
        return np.column_stack([xc[i] + self._off[k, 0], yc[j] + self._off[k, 1]])

    def _inside_mask(self, p: NDArray[np.float64], valid_only: bool = False) -> NDArray[np.float64]:
        k, j, i = self._active(p)
        mask = np.zeros_like(p)
        if k.size:
            keep = self._off_map == "prior" and not valid_only
            mask[k, j, i] = in_support(self._map, self._positions(k, j, i), keep).astype(float)
        return mask

    def _roll_layers(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        r = np.rint(self._off / np.asarray(self._cell)).astype(np.int64)
        if not np.any(r):
            return p
        out = p.copy()
        for k in np.flatnonzero(np.any(r != 0, axis=1)):
            out[k] = shift_cells(p[k], int(r[k, 1]), int(r[k, 0]))
        self._off = self._off - r * np.asarray(self._cell)
        return out

    def _recentre(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        si, sj = recentre_shift(p, self._off, self._cell)
        if si == 0 and sj == 0:
            return p
        self._origin = self._origin + np.array([si * self._cell[0], sj * self._cell[1]])
        return shift_cells(p, -sj, -si)

    def _weighted(self, z: float, heading: float | None) -> NDArray[np.float64] | None:
        p = self._require()
        k, j, i = self._active(p)
        xy = self._positions(k, j, i)
        th: NDArray[np.float64] | float | None = None
        if self._use_heading:
            th = self._headings()[k] if heading is None else heading
        ll, off = reading_log_likelihood(
            self._map, xy, z, self._sigma, heading=th, cell=self._cell if self._cell_likelihood else None,
            map_std=self._map_std, prior=self._prior if self._off_map == "prior" else None,
        )  # fmt: skip
        if off:
            self._log.count("off_map", FilterEvent.OFF_MAP)
        mx = float(np.max(ll)) if ll.size else -math.inf
        if mx == -math.inf:
            return None
        w = p[k, j, i] * np.exp(ll - mx)
        if not float(w.sum()) > 0:
            return None
        out = np.zeros_like(p)
        out[k, j, i] = w
        return out

    def _spread(self, mu: NDArray[np.float64], c: NDArray[np.float64], valid_only: bool = False) -> bool:
        """Put a Gaussian around ``mu`` into a window centred on it; False if no mass lands in the map."""
        ny, nx = self._shape
        dx, dy = self._cell
        i0 = math.floor(float(mu[0]) / dx) - nx // 2
        j0 = math.floor(float(mu[1]) / dy) - ny // 2
        self._origin = np.array([i0 * dx, j0 * dy])
        self._off = np.zeros((self._nh, 2))
        cpos = c.copy()
        cpos[2, :] = cpos[:, 2] = 0.0
        try:
            g = GridBelief.gaussian(mu, cpos, self._origin, self._cell, self._shape)
        except InvalidInputError:
            return False
        pos = np.asarray(g.prob[0])
        sd = math.sqrt(max(float(c[2, 2]), 0.0))
        self._theta = float(wrap_angle(mu[2]))
        if self._nh == 1:
            self._pth = float(c[2, 2])
            p = pos[None].copy()
        else:
            hm = heading_layer_masses(sd, self._nh)
            p = hm[:, None, None] * pos[None]
        p = p * self._inside_mask(p, valid_only)
        if not float(p.sum()) > 0:
            return False
        self._commit(p)
        return True

    def _fill_uniform(self, centre: NDArray[np.float64], theta: float) -> None:
        ny, nx = self._shape
        dx, dy = self._cell
        i0 = math.floor(float(centre[0]) / dx) - nx // 2
        j0 = math.floor(float(centre[1]) / dy) - ny // 2
        self._origin = np.array([i0 * dx, j0 * dy])
        self._off = np.zeros((self._nh, 2))
        self._theta = float(wrap_angle(theta))
        if self._nh == 1:
            self._pth = max(self._pth, (math.pi / 2) ** 2)
        p = np.ones((self._nh, ny, nx))
        p = p * self._inside_mask(p, True)
        if not float(p.sum()) > 0:  # pragma: no cover - the window always holds map cells
            raise MagoptError("the grid window holds no valid map cell")
        self._commit(p)

    def _recover(self, mean: NDArray[np.float64], cov: NDArray[np.float64]) -> None:
        c = recovery_covariance(cov, self._cell, self._inflation)
        self._log.count("recovered", FilterEvent.RECOVERED)
        centre = mean.copy()
        if not bool(self._map.contains(centre[None, :2])[0]):  # re-localise around the nearest valid node
            gx, gy = np.meshgrid(self._map.x, self._map.y)
            d = np.where(self._map.valid, np.hypot(gx - centre[0], gy - centre[1]), np.inf)
            j, i = np.unravel_index(int(np.argmin(d)), d.shape)
            centre[0], centre[1] = gx[j, i], gy[j, i]
        if not self._spread(centre, c, valid_only=True):
            self._log.count("uniform_fills")
            self._fill_uniform(centre[:2], float(centre[2]))
