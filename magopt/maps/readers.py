"""Readers for the grids users have: xarray objects, verde/harmonica/GMT netCDF, MagNav.jl HDF5 and MAT maps.

Every reader returns the keyword arguments of :class:`~magopt.maps.grid.MagneticMap`
(``x``, ``y``, ``values``, ``mask``, ...); :func:`from_xarray` is the body of
``MagneticMap.from_xarray`` and :mod:`magopt.maps.io` calls :func:`dataset_kwargs`
for every netCDF file.

Horizontal coordinates are recognised by name (any dim order):

* metres: ``x``/``y``, ``easting``/``northing`` (verde, harmonica), ``east``/``north``;
  a ``units`` attribute of ``km`` is converted to metres;
* degrees: ``lon``/``lat``, ``longitude``/``latitude``, or any coordinate whose CF
  ``units`` is ``degrees_east``/``degrees_north`` or whose ``standard_name`` is
  ``longitude``/``latitude``.

Geographic grids are resampled to local east/north metres about the map centre
(:func:`magopt.maps.geo.resample`: transverse Mercator by default); the projection
is kept in the map's ``attrs``. Size-1 extra dimensions (a band, a time) are
dropped.

MagNav.jl maps (``.h5``, ``.mat``) hold ``map`` (``ny x nx`` in Julia, so HDF5.jl
files show it to h5py as ``(nx, ny)``; either order is accepted and the axes'
lengths decide; a square grid is taken in HDF5.jl's order), ``xx``, ``yy``
(longitude, latitude in degrees -- MagNav.jl's default file units -- or radians, or
metres), ``alt`` (m) and an optional ``mask`` (1 where the node holds data). Without
``mask`` MagNav.jl treats zero or NaN nodes as unfilled; so does this reader.
``xy_units="auto"`` takes axes as metres when ``|yy| > 90`` or ``|xx| > 360``, as
radians when ``|yy| <= pi/2`` and ``|xx| <= 2 pi`` (in degrees that box is open sea
around 0 N 0 E), otherwise degrees; pass ``xy_units`` to override.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from magopt import _validate as v
from magopt.errors import MapError, MapFileError
from magopt.maps import _nodes
from magopt.maps.geo import PROJECTIONS, resample

if TYPE_CHECKING:
    import xarray

    from magopt.maps.grid import MagneticMap

__all__ = ["XY_UNITS", "XYUnits", "dataset_kwargs", "from_xarray", "read_magnav"]

XYUnits = Literal["auto", "deg", "rad", "m"]
#: Units :func:`read_magnav` accepts for ``xx``/``yy``.
XY_UNITS = ("auto", "deg", "rad", "m")

_X = ("x", "easting", "east", "eastings")
_Y = ("y", "northing", "north", "northings")
_LON = ("lon", "longitude", "long")
_LAT = ("lat", "latitude")
_AUX = ("heading_cos", "heading_sin", "valid", "anomaly_std")
_METRES = {"m": 1.0, "metre": 1.0, "metres": 1.0, "meter": 1.0, "meters": 1.0, "km": 1000.0}


def _kind(name: str, attrs: Mapping[str, Any]) -> str | None:
    """Classify a coordinate: ``"x"``, ``"y"``, ``"lon"``, ``"lat"`` or ``None``."""
    units = str(attrs.get("units", "")).strip().lower().replace(" ", "_")
    std = str(attrs.get("standard_name", "")).strip().lower()
    if units in ("degrees_east", "degree_east", "degree_e", "degrees_e") or std == "longitude":
        return "lon"
    if units in ("degrees_north", "degree_north", "degree_n", "degrees_n") or std == "latitude":
        return "lat"
    n = name.strip().lower()
    for kind, names in (("x", _X), ("y", _Y), ("lon", _LON), ("lat", _LAT)):
        if n in names:
            if kind in ("x", "y") and units.startswith("degree"):
                return "lon" if kind == "x" else "lat"
            return kind
    if std == "projection_x_coordinate":
        return "x"
    if std == "projection_y_coordinate":
        return "y"
    return None


def _axis(ds: Any, dim: str, source: str) -> NDArray[np.float64]:
    if dim not in ds.coords:
        raise MapFileError(f"{source}: dimension {dim!r} has no coordinate values")
    return np.asarray(ds[dim].values, dtype=float).ravel()


def _choose_variable(ds: Any, variable: str | None, source: str) -> str:
    names = [str(k) for k in ds.data_vars]
    if variable is not None:
        if variable not in ds.data_vars:
            raise MapFileError(f"{source} has no variable {variable!r}; it has {sorted(names)}")
        return variable
    if "anomaly" in ds.data_vars:
        return "anomaly"
    cands = [k for k in names if k not in _AUX and sum(s > 1 for s in ds[k].shape) == 2]
    if len(cands) == 1:
        return cands[0]
    if not cands:
        raise MapFileError(f"{source} has no 2-D grid variable; it has {sorted(names)}")
    raise MapFileError(f"{source} has several grid variables {sorted(cands)}; pass variable=NAME to choose one")


def dataset_kwargs(
    obj: xarray.Dataset | xarray.DataArray,
    variable: str | None = None,
    *,
    fill: str | float | None = None,
    projection: str = "tmerc",
    source: str = "the dataset",
) -> dict[str, Any]:
    """Return :class:`~magopt.maps.grid.MagneticMap` keyword arguments for an xarray grid.

    Parameters
    ----------
    obj : xarray.Dataset or xarray.DataArray
        The grid (see the module notes for the coordinate names).
    variable : str, optional
        Data variable of a Dataset holding the anomaly; default ``"anomaly"``
        or the only 2-D variable.
    fill : {None, "nearest", "mask"} or float, optional
        The NaN policy of :class:`~magopt.maps.grid.MagneticMap`; applied
        before a geographic grid is resampled.
    projection : {"tmerc", "aeqd"}
        Local projection for geographic grids.
    source : str
        What to name in error messages (a file path).

    Returns
    -------
    dict
        ``x``, ``y`` (m), ``values`` (ny, nx), ``smoothing``, ``heading_cos``,
        ``heading_sin``, ``mask``, ``units``, ``attrs`` and, when present, ``std``.

    Raises
    ------
    MapFileError
        No grid variable, unknown or missing horizontal coordinates.
    """
    import xarray as xr

    v.choice("projection", projection, PROJECTIONS, error=MapError)
    if isinstance(obj, xr.DataArray):
        name = str(obj.name) if obj.name is not None else "anomaly"
        ds = obj.to_dataset(name=name)
        variable = name
    elif isinstance(obj, xr.Dataset):
        ds = obj
    else:
        raise MapError(f"from_xarray needs an xarray.DataArray or Dataset, got {type(obj).__name__}")
    variable = _choose_variable(ds, variable, source)
    da = ds[variable]
    extra = [d for d, n in zip(da.dims, da.shape, strict=True) if n == 1 and _kind(str(d), {}) is None]
    if extra:
        da = da.isel({d: 0 for d in extra}, drop=True)
    if da.ndim != 2:
        raise MapFileError(f"{source}: variable {variable!r} must be 2-D, got dims {da.dims}")
    kinds = {str(d): _kind(str(d), ds[d].attrs if d in ds.coords else {}) for d in da.dims}
    found = {k: d for d, k in kinds.items() if k is not None}
    geographic = "lon" in found and "lat" in found
    if not geographic and not ("x" in found and "y" in found):
        raise MapFileError(
            f"{source}: cannot tell the horizontal axes of {variable!r} from its dims {tuple(map(str, da.dims))}; "
            "expected x/y or easting/northing (metres) or lon/lat (degrees)"
        )
    xd, yd = (found["lon"], found["lat"]) if geographic else (found["x"], found["y"])
    xs, ys = _axis(ds, xd, source), _axis(ds, yd, source)

    def grid(name: str) -> NDArray[np.float64] | None:
        if name != variable and name not in ds.data_vars:
            return None
        g = da if name == variable else ds[name]
        if set(map(str, g.dims)) != {xd, yd}:
            raise MapFileError(f"{source}: variable {name!r} must have dims ({yd}, {xd}), got {g.dims}")
        return np.asarray(g.transpose(yd, xd).values, dtype=float)

    values_, hc, hs, valid, std = (grid(n) for n in (variable, "heading_cos", "heading_sin", "valid", "anomaly_std"))
    values: NDArray[np.float64] = values_ if values_ is not None else np.asarray(da.values, dtype=float)
    attrs = {str(k): a for k, a in ds.attrs.items()}
    smoothing = _number(attrs.pop("smoothing", 0.0), "smoothing", source)
    file_units = attrs.pop("units", None)
    units = str(da.attrs.get("units", file_units if file_units is not None else "nT"))
    attrs.pop("Conventions", None)
    mask = None if valid is None else _mask01(valid, source)
    if not geographic:
        scale = [_METRES.get(str(ds[d].attrs.get("units", "m")).strip().lower(), 1.0) for d in (xd, yd)]
        xs, ys = xs * scale[0], ys * scale[1]
        kw: dict[str, Any] = {"x": xs, "y": ys, "values": values, "heading_cos": hc, "heading_sin": hs, "mask": mask}
        if std is not None:
            kw["std"] = std
        _flip(kw)
    else:
        if hc is not None or std is not None:
            raise MapFileError(f"{source}: a heading model or standard-error grid on lon/lat axes is not supported")
        kw = _geographic(xs, ys, values, mask, fill, projection, units)
        attrs.update(kw.pop("attrs"))
    kw.update({"smoothing": smoothing, "units": units, "attrs": attrs})
    return kw


def from_xarray(
    cls: type[MagneticMap],
    obj: xarray.Dataset | xarray.DataArray,
    variable: str | None = None,
    *,
    smoothing: float | None = None,
    fill: str | float | None = None,
    projection: str = "tmerc",
) -> MagneticMap:
    """Build a map from an ``xarray.DataArray`` or ``Dataset`` (the body of ``MagneticMap.from_xarray``).

    Parameters
    ----------
    obj : xarray.DataArray or xarray.Dataset
        A 2-D grid with x/y, easting/northing (metres) or lon/lat (degrees)
        coordinates in any dim order (a verde/harmonica grid, a magopt map's
        :meth:`~magopt.maps.grid.MagneticMap.to_xarray`, an opened GMT grid).
    variable : str, optional
        The Dataset variable holding the anomaly (nT); default ``"anomaly"``
        or the only 2-D variable.
    smoothing : float, optional
        Target RMS misfit (nT); default the ``smoothing`` attribute or 0.
    fill : {None, "nearest", "mask"} or float, optional
        Policy for NaN nodes, as for :class:`~magopt.maps.grid.MagneticMap`.
    projection : {"tmerc", "aeqd"}
        Local projection for geographic grids (needs pyproj, extra ``geo``).

    Returns
    -------
    MagneticMap
        The map, in metres; a geographic grid's projection is in ``attrs``.

    Examples
    --------
    >>> import numpy as np, xarray as xr, magopt as mo
    >>> e = np.linspace(0.0, 300.0, 7); n = np.linspace(0.0, 200.0, 5)
    >>> da = xr.DataArray(np.add.outer(e, 2 * n), coords={"easting": e, "northing": n},
    ...                   dims=("easting", "northing"), name="scalars")
    >>> m = mo.MagneticMap.from_xarray(da)
    >>> m.shape, round(float(m.value([[100.0, 50.0]])[0]), 6)
    ((5, 7), 200.0)
    """
    if smoothing is not None:
        _nodes.check_smoothing(smoothing)
    kw = dataset_kwargs(obj, variable, fill=fill, projection=projection)
    if smoothing is not None:
        kw["smoothing"] = smoothing
    return cls(fill=fill, **kw)


# ----------------------------------------------------------------------------- helpers
def _number(val: Any, name: str, source: str) -> float:
    try:
        return float(np.asarray(val).item())
    except (TypeError, ValueError) as exc:
        raise MapFileError(f"{source}: {name} must be a number, got {val!r}") from exc


def _mask01(valid: NDArray[np.float64], source: str) -> NDArray[np.bool_]:
    arr = np.asarray(valid, dtype=float)
    if not np.all(np.isin(arr, (0.0, 1.0))):
        raise MapFileError(f"{source}: 'valid' must hold only 0 and 1")
    return arr.astype(bool)


def _flip(kw: dict[str, Any]) -> None:
    """Reverse strictly decreasing axes together with every grid (north-up raster order)."""
    keys = [k for k in ("values", "heading_cos", "heading_sin", "mask", "std") if kw.get(k) is not None]
    for axis_name, dim in (("x", 1), ("y", 0)):
        a = kw[axis_name]
        if a.size > 1 and np.all(np.diff(a) < 0):
            kw[axis_name] = a[::-1]
            for k in keys:
                kw[k] = np.flip(kw[k], axis=dim)


def _geographic(
    lon: NDArray[np.float64],
    lat: NDArray[np.float64],
    values: NDArray[np.float64],
    mask: NDArray[np.bool_] | None,
    fill: str | float | None,
    projection: str,
    units: str,
) -> dict[str, Any]:
    """Apply the fill policy on the lon/lat nodes, then resample to local metres."""
    lo, la, vals = lon, lat, values
    msk = np.ones(vals.shape, dtype=bool) if mask is None else mask
    kw = {"x": lo, "y": la, "values": vals, "mask": msk}
    _flip(kw)
    nodes = _nodes.prepare(kw["x"], kw["y"], kw["values"], 0.0, None, None, kw["mask"], fill, units)
    r = resample(nodes.x, nodes.y, np.where(nodes.valid, nodes.grids["values"], np.nan), nodes.valid, projection)  # type: ignore[arg-type]
    attrs = {
        **r.projection.attrs(),
        "source_lon_min_deg": float(nodes.x[0]),
        "source_lon_max_deg": float(nodes.x[-1]),
        "source_lat_min_deg": float(nodes.y[0]),
        "source_lat_max_deg": float(nodes.y[-1]),
    }
    return {"x": r.x, "y": r.y, "values": r.values, "heading_cos": None, "heading_sin": None,
            "mask": r.mask, "attrs": attrs}


def _magnav_units(xx: NDArray[np.float64], yy: NDArray[np.float64], xy_units: str) -> str:
    if xy_units != "auto":
        return xy_units
    if np.nanmax(np.abs(yy)) > 90.0 or np.nanmax(np.abs(xx)) > 360.0:
        return "m"
    if np.nanmax(np.abs(yy)) <= math.pi / 2 and np.nanmax(np.abs(xx)) <= 2 * math.pi:
        return "rad"
    return "deg"


def _magnav_arrays(path: Path) -> tuple[dict[str, Any], bool]:
    """Read the MagNav.jl map fields; the flag says whether arrays are column-major (HDF5.jl, MATLAB v7.3)."""
    if path.suffix.lower() == ".mat":
        import scipy.io

        try:
            data = scipy.io.loadmat(path, simplify_cells=True)
        except NotImplementedError:  # MATLAB v7.3: an HDF5 file
            return _h5_fields(path, group="map_data")
        except Exception as exc:  # any reader failure is a file error
            raise MapFileError(f"not a valid MAT map file: {path} ({type(exc).__name__}: {exc})") from exc
        structs = {k: d for k, d in data.items() if isinstance(d, dict) and "map" in d}
        if "map_data" in structs:
            return structs["map_data"], False
        if len(structs) == 1:
            return next(iter(structs.values())), False
        if "map" in data:
            return data, False
        raise MapFileError(f"MAT map file {path} has no struct with a 'map' field (MagNav.jl's map_data)")
    return _h5_fields(path, group=None)


def _h5_fields(path: Path, group: str | None) -> tuple[dict[str, Any], bool]:
    try:
        import h5py
    except ImportError as exc:
        raise ImportError("reading HDF5 (MagNav.jl) maps needs h5py: pip install 'magopt[hdf5]'") from exc
    try:
        with h5py.File(path, "r") as f:
            g = f[group] if group is not None and group in f else f
            out: dict[str, Any] = {}
            for k in ("map", "mapX", "xx", "yy", "alt", "mask", "info"):
                if k in g:
                    val = g[k][()]
                    out[k] = val.decode() if isinstance(val, bytes) else val
    except OSError as exc:
        raise MapFileError(f"not a valid HDF5 map file: {path} ({exc})") from exc
    return out, True


def read_magnav(
    path: str | Path,
    *,
    xy_units: XYUnits = "auto",
    fill: str | float | None = None,
    projection: str = "tmerc",
) -> dict[str, Any]:
    """Read a MagNav.jl map file (HDF5 ``.h5``/``.hdf5`` or MAT ``.mat``) as ``MagneticMap`` keyword arguments.

    Parameters
    ----------
    path : str or Path
        The file.
    xy_units : {"auto", "deg", "rad", "m"}
        Units of ``xx``/``yy`` (module notes; MagNav.jl's default is degrees).
    fill : {None, "nearest", "mask"} or float, optional
        Policy for NaN at nodes the mask keeps (as for ``MagneticMap``).
    projection : {"tmerc", "aeqd"}
        Local projection for geographic axes.

    Returns
    -------
    dict
        Keyword arguments of :class:`~magopt.maps.grid.MagneticMap`; ``attrs``
        hold ``alt_m`` (the map altitude, m), ``info``, ``xy_units`` and, for
        geographic axes, the projection.

    Raises
    ------
    MapFileError
        A file that is not a scalar 2-D MagNav.jl map, or inconsistent shapes.
    ImportError
        h5py (extra ``hdf5``) or pyproj (extra ``geo``) missing.
    """
    path = Path(path)
    v.choice("xy_units", xy_units, XY_UNITS, error=MapError)
    data, column_major = _magnav_arrays(path)
    if "map" not in data:
        what = " (a vector map: mapX/mapY/mapZ; magopt reads scalar maps)" if "mapX" in data else ""
        raise MapFileError(f"map file {path} has no 'map' field{what}; it has {sorted(data)}")
    for k in ("xx", "yy"):
        if k not in data:
            raise MapFileError(f"map file {path} has no {k!r} field (MagNav.jl layout: map, xx, yy, alt)")
    grid = np.asarray(data["map"], dtype=float)
    xx = np.asarray(data["xx"], dtype=float).ravel()
    yy = np.asarray(data["yy"], dtype=float).ravel()
    if grid.ndim != 2:
        raise MapFileError(f"map file {path}: 'map' has shape {grid.shape}; only 2-D scalar maps are read")
    raw_mask = data.get("mask")
    mask = None if raw_mask is None or np.size(raw_mask) <= 1 else np.asarray(raw_mask, dtype=float)

    def orient(a: NDArray[np.float64], name: str) -> NDArray[np.float64]:
        if a.shape == (yy.size, xx.size) and not (column_major and yy.size == xx.size):
            return a
        if a.shape == (xx.size, yy.size):
            return a.T
        raise MapFileError(f"map file {path}: {name} has shape {a.shape}; xx has {xx.size} and yy {yy.size} values")

    grid = orient(grid, "map")
    if mask is not None:
        mask = orient(mask, "mask")
    valid = (np.isfinite(grid) & (grid != 0.0)) if mask is None else (mask != 0) & np.isfinite(mask)
    units = _magnav_units(xx, yy, xy_units)
    attrs: dict[str, Any] = {"source_format": "MagNav.jl", "xy_units": units}
    alt = np.asarray(data.get("alt", np.nan), dtype=float)
    if alt.size == 1:
        attrs["alt_m"] = float(alt.ravel()[0])
    elif alt.size == grid.size:
        attrs["alt_m"] = float(np.nanmedian(alt))
        attrs["alt_kind"] = "drape (median altitude)"
    else:
        raise MapFileError(f"map file {path}: 'alt' has {alt.size} levels; 3-D maps are not read")
    if isinstance(data.get("info"), str):
        attrs["info"] = data["info"]
    vals = np.where(valid, grid, np.nan)
    if units == "m":
        kw: dict[str, Any] = {"x": xx, "y": yy, "values": vals, "heading_cos": None, "heading_sin": None, "mask": valid}
        _flip(kw)
    else:
        scale = 180.0 / math.pi if units == "rad" else 1.0
        kw = _geographic(xx * scale, yy * scale, vals, valid, fill, projection, "nT")
        attrs.update(kw.pop("attrs"))
    kw.update({"smoothing": 0.0, "units": "nT", "attrs": attrs})
    return kw
