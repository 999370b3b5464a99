"""Synthetic magnetic anomaly fields.

Forward models used to build test maps and the built-in maps under ``maps/``:

- :func:`gaussian_source`: the paper's *virtual scenario*, one symmetric
  source at the origin, as a Gaussian bump of the anomaly.
- :func:`dipole_field` and :func:`prism_field`: the total-field anomaly of
  point dipoles and of uniformly magnetised right rectangular prisms, computed
  with harmonica's ``dipole_magnetic`` / ``prism_magnetic`` and projected on the
  Earth field direction with ``total_field_anomaly``.
- :func:`heading_model_from_sources`: a first-order model of the heading effect
  of the vehicle's own magnetisation, ``a(x, y) cos(theta) + b(x, y) sin(theta)``.

Conventions
-----------
All grids are returned with shape ``(ny, nx)`` for 1-D axes ``x`` of shape
``(nx,)`` and ``y`` of shape ``(ny,)`` (the layout of
:class:`magopt.MagneticMap` and of the map files). Lengths are in metres,
fields in nT, magnetic moments in A m^2, magnetisations in A/m, angles
in degrees only where the parameter name says so.

The map frame is harmonica's Cartesian frame: ``x`` is **easting**, ``y`` is
**northing** and ``z`` is **upward** (metres). Inclination is positive
downward from the horizontal (northern hemisphere: positive) and declination
is measured clockwise from north (positive east), as in harmonica. The
vehicle's heading ``theta`` is the unicycle angle, counter-clockwise from the
``+x`` (east) axis, so ``theta = pi / 2`` faces north.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate
from magopt.errors import InvalidInputError

__all__ = [
    "MU0_OVER_4PI",
    "dipole_field",
    "earth_field_direction",
    "gaussian_source",
    "heading_model_from_sources",
    "prism_field",
]

#: Magnetic constant over 4 pi, in T m / A (H/m).
MU0_OVER_4PI = 1e-7


# --------------------------------------------------------------------------- checks


Grid = tuple[NDArray[np.float64], NDArray[np.float64], float, tuple[NDArray[np.float64], ...]]
"""Checked observation grid: axes ``x`` (nx,), ``y`` (ny,), height (m) and east/north/up node coordinates."""


def _harmonica() -> ModuleType:
    """Import harmonica (an optional dependency: ``pip install 'magopt[maps]'``)."""
    try:
        import harmonica
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "magopt.maps.sources needs harmonica for dipole and prism fields; "
            "install it with: pip install 'magopt[maps]' (or pip install harmonica)"
        ) from exc
    return harmonica


def _axis(values: ArrayLike, name: str) -> NDArray[np.float64]:
    """Return a validated 1-D, finite, strictly increasing float axis."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a 1-D array of numbers, got {values!r}") from exc
    if arr.ndim != 1 or arr.size < 1:
        raise InvalidInputError(f"{name} must be a non-empty 1-D array (metres), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite, got non-finite values in {arr!r}")
    if arr.size > 1 and not np.all(np.diff(arr) > 0):
        raise InvalidInputError(f"{name} must be strictly increasing, got {arr!r}")
    return arr


def _angles(inclination_deg: float, declination_deg: float) -> tuple[float, float]:
    """Validate the Earth field angles (degrees): inclination in [-90, 90], declination in [-360, 360]."""
    inc = _validate.finite("inclination_deg", inclination_deg, low=-90.0, high=90.0)
    dec = _validate.finite("declination_deg", declination_deg, low=-360.0, high=360.0)
    return inc, dec


def _table(values: ArrayLike, name: str, ncols: int, what: str) -> NDArray[np.float64]:
    """Return ``values`` as a finite ``(n, ncols)`` float array, ``n >= 1``."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be an (n, {ncols}) array of {what}") from exc
    if arr.ndim == 1 and arr.size == ncols:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != ncols or arr.shape[0] < 1:
        raise InvalidInputError(f"{name} must have shape (n, {ncols}) with n >= 1 ({what}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite, got {arr!r}")
    return arr


def _vectors(values: ArrayLike, n: int, name: str, unit: str, inc: float, dec: float) -> NDArray[np.float64]:
    """Return ``(n, 3)`` east/north/up vectors from vectors or along-field scalars.

    A scalar or a 1-D array of ``n`` values is read as magnitudes along the
    Earth field direction (induced magnetisation, positive susceptibility). A
    single source's vector may also be given with shape ``(3,)``.
    """
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be numbers in {unit}, got {values!r}") from exc
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.ndim == 1 and arr.shape[0] == n:
        arr = arr[:, None] * earth_field_direction(inc, dec)[None, :]
    elif arr.ndim == 1 and arr.shape[0] == 3 and n == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape != (n, 3):
        raise InvalidInputError(
            f"{name} must have shape ({n}, 3) (east, north, up in {unit}) or ({n},) "
            f"(magnitude along the Earth field), got shape {np.shape(values)}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite, got {arr!r}")
    return arr


def _observation(x: ArrayLike, y: ArrayLike, height: float) -> Grid:
    """Return validated axes, the height and the harmonica coordinates of the grid."""
    xa = _axis(x, "x")
    ya = _axis(y, "y")
    h = _validate.finite("height", height)
    east, north = np.meshgrid(xa, ya)
    up = np.full_like(east, h)
    return xa, ya, h, (east, north, up)


def _check_result(values: NDArray[np.float64], what: str, hint: str) -> NDArray[np.float64]:
    """Raise if a forward model produced non-finite values at some node."""
    bad = ~np.isfinite(values)
    if np.any(bad):
        raise InvalidInputError(f"{what} is not finite at {int(bad.sum())} grid node(s): {hint}")
    return values


_DIPOLE_HINT = "a dipole lies on an observation point; move the dipoles or change height"
_PRISM_HINT = (
    "grid nodes lie on the surface of or inside a prism; keep the observation plane (height) "
    "above the prisms or the nodes outside their footprints"
)


def _check_dipoles_off_grid(
    xa: NDArray[np.float64], ya: NDArray[np.float64], height: float, locs: NDArray[np.float64]
) -> None:
    """Reject dipoles located exactly on an observation node (a singular field)."""
    for k, (e, n, u) in enumerate(locs):
        on_plane = np.isclose(u, height, rtol=0.0, atol=1e-12)
        if on_plane and np.isclose(xa, e, rtol=0.0, atol=1e-12).any() and np.isclose(ya, n, rtol=0.0, atol=1e-12).any():
            raise InvalidInputError(
                f"dipoles[{k}] = {locs[k].tolist()} lies on a grid node at height {height}: "
                "the field is singular there; move the dipole or change height"
            )


# --------------------------------------------------------------------------- public


def earth_field_direction(inclination_deg: float, declination_deg: float) -> NDArray[np.float64]:
    """Return the unit vector of the Earth (regional) field in the map frame.

    Parameters
    ----------
    inclination_deg : float
        Inclination in degrees, positive downward, in ``[-90, 90]``.
    declination_deg : float
        Declination in degrees, clockwise from north (positive east).

    Returns
    -------
    numpy.ndarray
        Shape ``(3,)``: east, north, up components (dimensionless).

    Examples
    --------
    >>> earth_field_direction(90.0, 0.0).round(12) + 0.0
    array([ 0.,  0., -1.])
    """
    inc, dec = np.deg2rad(_angles(inclination_deg, declination_deg))
    return np.array([np.cos(inc) * np.sin(dec), np.cos(inc) * np.cos(dec), -np.sin(inc)])


def gaussian_source(
    x: ArrayLike,
    y: ArrayLike,
    amplitude: float = 3000.0,
    center: ArrayLike = (0.0, 0.0),
    width: float = 1.5,
) -> NDArray[np.float64]:
    """Compute the anomaly of one symmetric Gaussian source (the paper's virtual scenario).

    ``h(x, y) = amplitude * exp(-((x - cx)**2 + (y - cy)**2) / (2 * width**2))``.
    Its gradient magnitude peaks on the circle of radius ``width`` around the
    centre at ``amplitude / width * exp(-1/2)`` nT/m and is zero at the centre.

    Parameters
    ----------
    x : array_like
        Shape ``(nx,)``, strictly increasing easting axis, metres.
    y : array_like
        Shape ``(ny,)``, strictly increasing northing axis, metres.
    amplitude : float, optional
        Peak anomaly at the centre, nT (may be negative).
    center : tuple of float, optional
        ``(cx, cy)`` of the source, metres.
    width : float, optional
        Standard deviation of the Gaussian, metres, ``> 0``.

    Returns
    -------
    numpy.ndarray
        Shape ``(ny, nx)``, anomaly in nT.

    Raises
    ------
    InvalidInputError
        If an axis is not 1-D, finite and strictly increasing, ``width <= 0``,
        or ``center`` is not two finite numbers.

    Examples
    --------
    >>> h = gaussian_source([-1.0, 0.0, 1.0], [0.0, 1.0], amplitude=100.0, width=1.0)
    >>> h.shape
    (2, 3)
    >>> h.round(2)
    array([[ 60.65, 100.  ,  60.65],
           [ 36.79,  60.65,  36.79]])
    """
    xa = _axis(x, "x")
    ya = _axis(y, "y")
    amp = _validate.finite("amplitude", amplitude)
    w = _validate.positive("width", width)
    c = _validate.position("center", center)
    r2 = (xa[None, :] - c[0]) ** 2 + (ya[:, None] - c[1]) ** 2
    return amp * np.exp(-0.5 * r2 / w**2)


def _dipole_vector(
    grid: Grid, dipoles: ArrayLike, moments: ArrayLike, inc: float, dec: float
) -> tuple[NDArray[np.float64], ...]:
    """Validate dipoles and return their (be, bn, bu) field on ``grid`` (nT)."""
    xa, ya, height, coords = grid
    locs = _table(dipoles, "dipoles", 3, "easting, northing, upward in metres")
    moms = _vectors(moments, locs.shape[0], "moments", "A m^2", inc, dec)
    _check_dipoles_off_grid(xa, ya, height, locs)
    comps = _harmonica().dipole_magnetic(
        coords,
        tuple(np.ascontiguousarray(locs[:, k]) for k in range(3)),
        tuple(np.ascontiguousarray(moms[:, k]) for k in range(3)),
        field="b",
    )
    return tuple(_check_result(np.asarray(c, dtype=float), "the dipole field", _DIPOLE_HINT) for c in comps)


def _prism_vector(
    grid: Grid, prisms: ArrayLike, magnetization: ArrayLike, inc: float, dec: float
) -> tuple[NDArray[np.float64], ...]:
    """Validate prisms and return their (be, bn, bu) field on ``grid`` (nT)."""
    coords = grid[3]
    boxes = _check_prisms(prisms)
    mags = _vectors(magnetization, boxes.shape[0], "magnetization", "A/m", inc, dec)
    comps = _harmonica().prism_magnetic(
        coords, boxes, tuple(np.ascontiguousarray(mags[:, k]) for k in range(3)), field="b"
    )
    return tuple(_check_result(np.asarray(c, dtype=float), "the prism field", _PRISM_HINT) for c in comps)


def _check_prisms(prisms: ArrayLike) -> NDArray[np.float64]:
    """Validate prism boundaries ``[west, east, south, north, bottom, top]``."""
    arr = _table(prisms, "prisms", 6, "west, east, south, north, bottom, top in metres")
    for lo, hi, label in ((0, 1, "west < east"), (2, 3, "south < north"), (4, 5, "bottom < top")):
        bad = np.flatnonzero(arr[:, lo] >= arr[:, hi])
        if bad.size:
            raise InvalidInputError(f"prisms[{int(bad[0])}] = {arr[bad[0]].tolist()} must have {label} (metres)")
    return arr


def dipole_field(
    x: ArrayLike,
    y: ArrayLike,
    dipoles: ArrayLike,
    moments: ArrayLike,
    inclination_deg: float,
    declination_deg: float,
    height: float = 0.0,
) -> NDArray[np.float64]:
    """Compute the total-field anomaly of point dipoles on a horizontal grid.

    Computes the anomalous field vector with :func:`harmonica.dipole_magnetic`
    at every node ``(x[j], y[i], height)`` and projects it on the Earth field
    direction with :func:`harmonica.total_field_anomaly` (the first-order change
    of a scalar magnetometer's reading).

    Parameters
    ----------
    x : array_like
        Shape ``(nx,)``, strictly increasing easting axis, metres.
    y : array_like
        Shape ``(ny,)``, strictly increasing northing axis, metres.
    dipoles : array_like
        Shape ``(n, 3)``: easting, northing, upward position of each dipole,
        metres.
    moments : array_like
        Shape ``(n, 3)``: east, north, up magnetic moment of each dipole,
        A m^2; or shape ``(n,)`` (or a scalar): moment magnitudes
        along the Earth field direction (induced magnetisation; a negative
        value is antiparallel).
    inclination_deg : float
        Earth field inclination in degrees, positive downward, in ``[-90, 90]``.
    declination_deg : float
        Earth field declination in degrees, positive east of north.
    height : float, optional
        Upward coordinate of the observation plane, metres.

    Returns
    -------
    numpy.ndarray
        Shape ``(ny, nx)``, total-field anomaly in nT.

    Raises
    ------
    InvalidInputError
        If an argument has a bad shape or value, or a dipole lies on a node.

    Examples
    --------
    A dipole induced by a vertical (polar) field, 1 m below the sensor, gives
    ``2 * 1e-7 * m / r**3`` T directly above it, along the field:

    >>> t = dipole_field([0.0], [0.0], [[0.0, 0.0, -1.0]], [1.0], 90.0, 0.0)
    >>> round(float(t[0, 0]), 6)
    200.0
    """
    inc, dec = _angles(inclination_deg, declination_deg)
    grid = _observation(x, y, height)
    vector = _dipole_vector(grid, dipoles, moments, inc, dec)
    return np.asarray(_harmonica().total_field_anomaly(vector, inc, dec), dtype=float)


def prism_field(
    x: ArrayLike,
    y: ArrayLike,
    prisms: ArrayLike,
    magnetization: ArrayLike,
    inclination_deg: float,
    declination_deg: float,
    height: float = 0.0,
) -> NDArray[np.float64]:
    """Compute the total-field anomaly of uniformly magnetised rectangular prisms on a grid.

    Computes the anomalous field vector with :func:`harmonica.prism_magnetic`
    at every node ``(x[j], y[i], height)`` and projects it on the Earth field
    direction with :func:`harmonica.total_field_anomaly`.

    Parameters
    ----------
    x : array_like
        Shape ``(nx,)``, strictly increasing easting axis, metres.
    y : array_like
        Shape ``(ny,)``, strictly increasing northing axis, metres.
    prisms : array_like
        Shape ``(n, 6)``: ``[west, east, south, north, bottom, top]`` of each
        prism, metres (``west < east`` etc.).
    magnetization : array_like
        Shape ``(n, 3)``: east, north, up magnetisation of each prism, A/m; or
        shape ``(n,)`` (or a scalar): magnitudes along the Earth field
        direction (induced magnetisation).
    inclination_deg : float
        Earth field inclination in degrees, positive downward, in ``[-90, 90]``.
    declination_deg : float
        Earth field declination in degrees, positive east of north.
    height : float, optional
        Upward coordinate of the observation plane, metres. Nodes on a prism's
        edges are singular and rejected; keep the plane outside the prisms.

    Returns
    -------
    numpy.ndarray
        Shape ``(ny, nx)``, total-field anomaly in nT.

    Raises
    ------
    InvalidInputError
        If an argument has a bad shape or value, or the result is not finite.

    Examples
    --------
    A wide, thin, vertically magnetised slab shows only its edges: far inside
    it the field is under 1 % of ``mu0 * M`` (1257 nT at 1 A/m), whereas a
    small block of the same magnetisation 1 m below the sensor is clearly seen:

    >>> slab = [[-500, 500, -500, 500, -2.0, -1.0]]
    >>> abs(float(prism_field([0.0], [0.0], slab, [1.0], 90.0, 0.0)[0, 0])) < 12.6
    True
    >>> block = [[-5, 5, -5, 5, -2.0, -1.0]]
    >>> round(float(prism_field([0.0], [0.0], block, [1.0], 90.0, 0.0)[0, 0]), 1)
    101.3
    """
    inc, dec = _angles(inclination_deg, declination_deg)
    grid = _observation(x, y, height)
    vector = _prism_vector(grid, prisms, magnetization, inc, dec)
    return np.asarray(_harmonica().total_field_anomaly(vector, inc, dec), dtype=float)


def heading_model_from_sources(
    x: ArrayLike,
    y: ArrayLike,
    inclination_deg: float,
    declination_deg: float,
    *,
    dipoles: ArrayLike | None = None,
    moments: ArrayLike | None = None,
    prisms: ArrayLike | None = None,
    magnetization: ArrayLike | None = None,
    height: float = 0.0,
    earth_intensity: float = 45000.0,
    vehicle_field: ArrayLike = (80.0, -40.0),
    vertical_coupling: ArrayLike = (0.02, 0.01),
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Compute the heading effect of the vehicle's own magnetisation at each grid node.

    A scalar magnetometer on a vehicle also sees the vehicle's own field ``v``
    at the sensor (hard iron: permanent magnets, motors; soft iron: steel
    magnetised by the local field). To first order in ``|v| / |F|`` the reading
    changes by ``F_hat . v``, where ``F_hat`` is the unit vector of the local
    total field ``F = earth_intensity * F0_hat + B_anomaly``. With ``v``
    horizontal and fixed in the body frame as ``(v_fwd, v_left)``, rotating
    with the heading ``theta`` (counter-clockwise from east), the reading at a
    node is ``h + a cos(theta) + b sin(theta)`` with::

        a = F_hat_e * v_fwd + F_hat_n * v_left
        b = F_hat_n * v_fwd - F_hat_e * v_left

    The body-frame field is a constant offset plus a soft-iron part induced by
    the *local vertical anomaly* ``B_u`` (the Earth's vertical field induces a
    constant that is part of the offset)::

        (v_fwd, v_left) = vehicle_field + vertical_coupling * B_u(x, y)

    so ``a`` and ``b`` are smooth, of the order of ``|vehicle_field| cos(I)``,
    and vary most near strong sources. Terms in ``cos(2 theta)`` (anisotropic
    soft iron) are neglected, as in the paper's sinusoidal heading model.

    Parameters
    ----------
    x : array_like
        Shape ``(nx,)``, strictly increasing easting axis, metres.
    y : array_like
        Shape ``(ny,)``, strictly increasing northing axis, metres.
    inclination_deg : float
        Earth field inclination in degrees, positive downward, in ``[-90, 90]``.
    declination_deg : float
        Earth field declination in degrees, positive east of north.
    dipoles, moments : array_like, optional
        Point dipoles as in :func:`dipole_field`.
    prisms, magnetization : array_like, optional
        Prisms as in :func:`prism_field`.
    height : float, optional
        Upward coordinate of the observation plane, metres.
    earth_intensity : float, optional
        Intensity of the Earth field, nT, ``> 0``.
    vehicle_field : tuple of float, optional
        Constant body-frame horizontal field of the vehicle at the sensor,
        ``(forward, left)``, nT.
    vertical_coupling : tuple of float, optional
        Dimensionless ``(forward, left)`` fractions of the local vertical
        anomaly that the vehicle's soft iron adds to its body-frame field.

    Returns
    -------
    a : numpy.ndarray
        Shape ``(ny, nx)``, coefficient of ``cos(theta)``, nT.
    b : numpy.ndarray
        Shape ``(ny, nx)``, coefficient of ``sin(theta)``, nT.

    Raises
    ------
    InvalidInputError
        If an argument has a bad shape or value, or a source lies on a node.

    Examples
    --------
    Without sources, at the magnetic equator with north-pointing field, a
    vehicle field pointing forward only shows when the vehicle faces north:

    >>> a, b = heading_model_from_sources(
    ...     [0.0], [0.0], 0.0, 0.0, vehicle_field=(50.0, 0.0), vertical_coupling=(0.0, 0.0))
    >>> float(a[0, 0].round(9)) + 0.0, float(b[0, 0].round(9))
    (0.0, 50.0)
    """
    inc, dec = _angles(inclination_deg, declination_deg)
    grid = _observation(x, y, height)
    f0 = _validate.positive("earth_intensity", earth_intensity)
    vf = _validate.vector("vehicle_field (forward, left)", vehicle_field, 2, unit="nT")
    kc = _validate.vector("vertical_coupling (forward, left)", vertical_coupling, 2)
    if (dipoles is None) != (moments is None):
        raise InvalidInputError("dipoles and moments must be given together (or neither)")
    if (prisms is None) != (magnetization is None):
        raise InvalidInputError("prisms and magnetization must be given together (or neither)")

    shape = grid[3][0].shape
    field = [np.zeros(shape), np.zeros(shape), np.zeros(shape)]
    if dipoles is not None and moments is not None:
        for k, comp in enumerate(_dipole_vector(grid, dipoles, moments, inc, dec)):
            field[k] = field[k] + comp
    if prisms is not None and magnetization is not None:
        for k, comp in enumerate(_prism_vector(grid, prisms, magnetization, inc, dec)):
            field[k] = field[k] + comp
    anomaly_up = field[2]
    direction = earth_field_direction(inc, dec)
    total = [f0 * direction[k] + field[k] for k in range(3)]
    norm = np.sqrt(total[0] ** 2 + total[1] ** 2 + total[2] ** 2)
    fe = total[0] / norm
    fn = total[1] / norm
    v_fwd = vf[0] + kc[0] * anomaly_up
    v_left = vf[1] + kc[1] * anomaly_up
    a = fe * v_fwd + fn * v_left
    b = fn * v_fwd - fe * v_left
    return a, b
