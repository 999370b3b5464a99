"""Geographic grids: a local projection about the map centre and resampling to a rectilinear metre grid.

A map on longitude/latitude nodes (MagNav.jl files, EMAG2/NAMAD extracts,
geographic netCDF) is not rectilinear in metres: meridians converge, so the
projected nodes form a slightly curved trapezoid. :func:`resample` therefore
projects the grid with a local transverse Mercator (default) or azimuthal
equidistant projection centred on the map (pyproj, the extra ``geo``),
lays a regular east/north grid with the source's spacing at the centre over
the projected footprint, and samples the field there with an interpolating
bicubic spline on the geographic nodes. Target nodes outside the source grid
or in its no-data cells are masked. Within a few hundred kilometres of the
centre both projections distort distances by less than 0.1 %
(transverse Mercator's scale factor is ``1 + x**2 / (2 R**2)``: 1.0006 at
200 km).

The projection is kept in the map's ``attrs`` (``crs``, a PROJ string, and
``crs_lon0_deg``, ``crs_lat0_deg``, ``crs_kind``), written by ``save`` and
``to_xarray`` (netCDF also gets a CF grid-mapping variable ``crs``), and read
back by :meth:`LocalProjection.of`, so GPS fixes can be put on the map
(:meth:`LocalProjection.to_local`) and map positions reported as
longitude/latitude (:meth:`LocalProjection.to_lonlat`).

Examples
--------
>>> p = LocalProjection(-95.0, 39.0)
>>> x, y = p.to_local([-95.0, -94.99], [39.0, 39.0])
>>> [round(float(v), 1) for v in x]
[0.0, 866.3]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate as v
from magopt.errors import MapError
from magopt.maps import _nodes
from magopt.maps._bicubic import CellLookup

if TYPE_CHECKING:
    from magopt.maps.grid import MagneticMap

__all__ = ["PROJECTIONS", "LocalProjection", "ProjectionKind", "Resampled", "resample"]

ProjectionKind = Literal["tmerc", "aeqd"]
#: Local projections :class:`LocalProjection` knows.
PROJECTIONS = ("tmerc", "aeqd")


def _pyproj() -> Any:
    try:
        import pyproj
    except ImportError as exc:
        raise ImportError(
            "geographic (longitude/latitude) maps need pyproj: pip install 'magopt[geo]'"
        ) from exc
    return pyproj


@dataclass(frozen=True)
class LocalProjection:
    """A local east/north projection (WGS 84) centred on a point.

    Parameters
    ----------
    lon0_deg, lat0_deg : float
        Centre, degrees (longitude in [-180, 360], latitude in [-90, 90]).
    kind : {"tmerc", "aeqd"}
        Transverse Mercator (scale 1 on the central meridian) or azimuthal
        equidistant (true distances from the centre).
    """

    lon0_deg: float
    lat0_deg: float
    kind: ProjectionKind = "tmerc"
    _transformers: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        v.finite("lon0_deg", self.lon0_deg, error=MapError)
        v.finite("lat0_deg", self.lat0_deg, error=MapError)
        if not -180.0 <= self.lon0_deg <= 360.0:
            raise MapError(f"lon0_deg must lie in [-180, 360] degrees, got {self.lon0_deg!r}")
        if not -90.0 <= self.lat0_deg <= 90.0:
            raise MapError(f"lat0_deg must lie in [-90, 90] degrees, got {self.lat0_deg!r}")
        v.choice("kind", self.kind, PROJECTIONS)
        object.__setattr__(self, "lon0_deg", float(self.lon0_deg))
        object.__setattr__(self, "lat0_deg", float(self.lat0_deg))

    @property
    def crs(self) -> str:
        """The projection as a PROJ string (metres, WGS 84)."""
        k = " +k_0=1" if self.kind == "tmerc" else ""
        return (
            f"+proj={self.kind} +lat_0={self.lat0_deg!r} +lon_0={self.lon0_deg!r}{k} +x_0=0 +y_0=0 "
            "+ellps=WGS84 +units=m +no_defs"
        )

    def attrs(self) -> dict[str, Any]:
        """Return the map attributes that record this projection (see the module notes)."""
        return {"crs": self.crs, "crs_kind": self.kind, "crs_lon0_deg": self.lon0_deg, "crs_lat0_deg": self.lat0_deg}

    @classmethod
    def of(cls, m: MagneticMap | dict[str, Any]) -> LocalProjection | None:
        """Return the projection recorded in a map's (or an attribute dict's) ``attrs``, or ``None``.

        Parameters
        ----------
        m : MagneticMap or dict
            A map or its ``attrs``.

        Returns
        -------
        LocalProjection or None
            ``None`` when the map is not from a geographic grid.
        """
        attrs = m if isinstance(m, dict) else m.attrs
        if "crs_lon0_deg" not in attrs or "crs_lat0_deg" not in attrs:
            return None
        kind = str(attrs.get("crs_kind", "tmerc"))
        return cls(float(attrs["crs_lon0_deg"]), float(attrs["crs_lat0_deg"]), kind)  # type: ignore[arg-type]

    def _transformer(self, inverse: bool) -> Any:
        key = "inv" if inverse else "fwd"
        t = self._transformers.get(key)
        if t is None:
            pyproj = _pyproj()
            src, dst = ("EPSG:4326", self.crs) if not inverse else (self.crs, "EPSG:4326")
            t = pyproj.Transformer.from_crs(src, dst, always_xy=True)
            self._transformers[key] = t
        return t

    def to_local(self, lon: ArrayLike, lat: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Project longitude/latitude (degrees) to local east/north metres.

        Parameters
        ----------
        lon, lat : array_like
            Degrees, any (equal) shape.

        Returns
        -------
        x, y : ndarray
            East and north of the centre, metres, the shape of the inputs.
        """
        x, y = self._transformer(False).transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_lonlat(self, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Inverse of :meth:`to_local`: local metres to longitude/latitude degrees.

        Parameters
        ----------
        x, y : array_like
            East and north of the centre, metres.

        Returns
        -------
        lon, lat : ndarray
            Degrees.
        """
        lon, lat = self._transformer(True).transform(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)


@dataclass(frozen=True)
class Resampled:
    """A geographic grid resampled to local metres (the result of :func:`resample`).

    Parameters
    ----------
    x : ndarray, shape (nx,)
        Easting of the nodes, metres (regular).
    y : ndarray, shape (ny,)
        Northing of the nodes, metres (regular).
    values : ndarray, shape (ny, nx)
        Field at the nodes, NaN where masked.
    mask : ndarray of bool, shape (ny, nx)
        ``True`` where the node lies in a valid cell of the source grid.
    projection : LocalProjection
        The projection used.
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    values: NDArray[np.float64]
    mask: NDArray[np.bool_]
    projection: LocalProjection


def resample(
    lon: ArrayLike,
    lat: ArrayLike,
    values: ArrayLike,
    mask: ArrayLike | None = None,
    kind: ProjectionKind = "tmerc",
) -> Resampled:
    """Resample a longitude/latitude grid onto a regular east/north metre grid about its centre.

    Parameters
    ----------
    lon : array_like, shape (nx,)
        Node longitudes, degrees, strictly monotonic.
    lat : array_like, shape (ny,)
        Node latitudes, degrees, strictly monotonic.
    values : array_like, shape (ny, nx)
        Field at the nodes (NaN allowed where ``mask`` is False).
    mask : array_like of bool, shape (ny, nx), optional
        ``True`` where a node holds data (default: where ``values`` is finite).
    kind : {"tmerc", "aeqd"}
        The local projection (see :class:`LocalProjection`).

    Returns
    -------
    Resampled
        The metre grid; its spacing is the source's at the centre (so about as
        many nodes as the source), its extent the projected footprint.

    Raises
    ------
    MapError
        Axes not 1-D or not monotonic, shapes that disagree, latitudes beyond
        +-90 degrees, or no valid node.
    ImportError
        pyproj is missing (extra ``geo``).
    """
    lo = np.asarray(lon, dtype=float)
    la = np.asarray(lat, dtype=float)
    vals = np.asarray(values, dtype=float)
    if lo.ndim != 1 or la.ndim != 1 or vals.shape != (la.size, lo.size):
        raise MapError(f"a geographic grid needs 1-D lon (nx,), lat (ny,) and values (ny, nx); got "
                       f"{lo.shape}, {la.shape}, {vals.shape}")
    if np.any(np.abs(la) > 90.0):
        raise MapError(f"latitudes must lie in [-90, 90] degrees, got [{la.min():g}, {la.max():g}]")
    valid = np.isfinite(vals) if mask is None else np.asarray(mask, dtype=bool) & np.isfinite(vals)
    if not valid.any():
        raise MapError("the geographic grid has no valid node")
    if lo.size > 1 and np.all(np.diff(lo) < 0):
        lo, vals, valid = lo[::-1], vals[:, ::-1], valid[:, ::-1]
    if la.size > 1 and np.all(np.diff(la) < 0):
        la, vals, valid = la[::-1], vals[::-1], valid[::-1]
    proj = LocalProjection(0.5 * (lo[0] + lo[-1]), 0.5 * (la[0] + la[-1]), kind)
    # the field as a function of (lon, lat): the same interpolating spline as every map, on degree axes
    nodes = _nodes.prepare(lo, la, np.where(valid, vals, np.nan), 0.0, None, None, valid, None, "1")
    table = _nodes.fit(nodes.x, nodes.y, nodes.grids["values"], 0.0, "values")
    lookup = CellLookup(nodes.x, nodes.y, nodes.cell_valid)
    lon_g, lat_g = np.meshgrid(lo, la)
    px, py = proj.to_local(lon_g, lat_g)
    # spacing at the centre: the median node step along the middle row and column
    dx = float(np.median(np.abs(np.diff(px[la.size // 2]))))
    dy = float(np.median(np.abs(np.diff(py[:, lo.size // 2]))))
    x0, x1 = float(px.min()), float(px.max())
    y0, y1 = float(py.min()), float(py.max())
    nx = max(4, round((x1 - x0) / dx) + 1)
    ny = max(4, round((y1 - y0) / dy) + 1)
    xs = np.linspace(x0, x1, nx)
    ys = np.linspace(y0, y1, ny)
    gx, gy = np.meshgrid(xs, ys)
    qlon, qlat = proj.to_lonlat(gx.ravel(), gy.ravel())
    inside = lookup.contains(qlon, qlat)
    flat = np.full(qlon.size, np.nan)
    flat[inside] = table.evaluate(qlon[inside], qlat[inside], 0)[0]
    out = flat.reshape(ny, nx)
    return Resampled(xs, ys, out, np.isfinite(out), proj)
