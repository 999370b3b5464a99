"""Map files: the formats, readers and writers behind ``MagneticMap.save`` / ``MagneticMap.load``.

* netCDF ``.nc``: coordinates ``x``, ``y`` (m), variable ``anomaly`` with dims
  ``(y, x)``, optional ``heading_cos``, ``heading_sin`` (same dims) and
  ``valid`` (1 where a node holds data); attributes ``units``, ``smoothing``.
* CSV ``.csv``: header ``x,y,value`` (+ optional ``heading_cos,heading_sin``,
  ``valid``), one grid node per line in any order; optional leading
  ``# key: value`` comment lines (``units``, ``smoothing``).
* NPZ ``.npz``: arrays ``x``, ``y``, ``values`` (+ optional ``heading_cos``,
  ``heading_sin``, ``valid``, ``smoothing``, ``units``, ``attrs_json``).

A map's optional standard-error grid (``MagneticMap.std``, nT) is the
netCDF variable ``anomaly_std``, the NPZ array ``std`` and the CSV column
``value_std``. Masked nodes are written as NaN (with ``valid = 0``). A strictly decreasing
axis in a netCDF or NPZ file (north-up raster order) is reversed together with
the data. :func:`to_xarray`, :func:`save` and :func:`load` are the bodies of the
:class:`~magopt.maps.grid.MagneticMap` methods of the same names (``load`` a
classmethod). Add a format here: a reader returning the keyword arguments of
:class:`~magopt.maps.grid.MagneticMap`, a writer, and its suffix in
:data:`SUFFIXES` (see ``docs/architecture.md``).
"""

from __future__ import annotations

import csv
import json
from io import StringIO
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from magopt._atomic import atomic_path
from magopt.errors import MapFileError
from magopt.maps._nodes import check_smoothing
from magopt.maps.readers import XYUnits, dataset_kwargs, read_magnav

if TYPE_CHECKING:
    import xarray

    from magopt.maps.grid import MagneticMap

__all__ = ["LOAD_SUFFIXES", "SUFFIXES", "file_grids", "load", "save", "to_xarray"]

#: File suffixes :func:`save` writes (and :func:`load` reads).
SUFFIXES = (".nc", ".csv", ".npz")
#: File suffixes :func:`load` reads: :data:`SUFFIXES` and MagNav.jl's HDF5 and MAT maps.
LOAD_SUFFIXES = (*SUFFIXES, ".h5", ".hdf5", ".mat")


def file_grids(m: MagneticMap) -> dict[str, NDArray[np.float64]]:
    """Return the grids as written to files: NaN at masked nodes.

    Parameters
    ----------
    m : MagneticMap
        The map.

    Returns
    -------
    dict of str to ndarray, shape (ny, nx)
        ``"values"`` (and ``"heading_cos"``, ``"heading_sin"``), in ``m.units``.
    """
    out = {"values": m.values}
    hc, hs = m.heading_cos, m.heading_sin
    if hc is not None and hs is not None:
        out["heading_cos"] = hc
        out["heading_sin"] = hs
    if m.has_mask:
        valid = m.valid
        out = {k: np.where(valid, g, np.nan) for k, g in out.items()}
    return out


def to_xarray(self: MagneticMap) -> xarray.Dataset:
    """Return the map as an ``xarray.Dataset`` in the netCDF layout (module docstring).

    Returns
    -------
    xarray.Dataset
        Coordinates ``x``, ``y`` (m), variable ``anomaly`` (dims ``(y, x)``,
        NaN at masked nodes), optional ``heading_cos``, ``heading_sin`` and
        ``valid`` (int8, 1 where the node holds data); attributes
        ``units``, ``smoothing`` and the map's :attr:`attrs`.
    """
    import xarray as xr

    grids = file_grids(self)
    data: dict[str, Any] = {
        "anomaly": (("y", "x"), grids["values"], {"units": self.units, "long_name": "magnetic anomaly"})
    }
    for k in ("heading_cos", "heading_sin"):
        if k in grids:
            data[k] = (("y", "x"), grids[k], {"units": self.units, "long_name": f"heading model {k}"})
    if self.has_mask:
        data["valid"] = (("y", "x"), self.valid.astype(np.int8), {"long_name": "node holds data"})
    if self.std is not None:
        data["anomaly_std"] = (("y", "x"), self.std, {"units": self.units, "long_name": "standard error of anomaly"})
    attrs = {str(k): _netcdf_attr(v) for k, v in self.attrs.items()}
    attrs.update({"smoothing": self.smoothing, "units": self.units, "Conventions": "magopt-map-1"})
    # --- 14A: a map from a geographic grid carries its local projection as a CF grid mapping
    if isinstance(attrs.get("crs"), str):
        data["crs"] = ((), np.int8(0), {"grid_mapping_name": "transverse_mercator" if "tmerc" in attrs["crs"]
                                        else "azimuthal_equidistant", "proj4_params": attrs["crs"],
                                        "longitude_of_projection_origin": attrs.get("crs_lon0_deg", np.nan),
                                        "latitude_of_projection_origin": attrs.get("crs_lat0_deg", np.nan)})
        data["anomaly"][2]["grid_mapping"] = "crs"
    # --- end 14A
    return xr.Dataset(
        data,
        coords={
            "x": ("x", self.x, {"units": "m", "long_name": "easting", "standard_name": "projection_x_coordinate"}),
            "y": ("y", self.y, {"units": "m", "long_name": "northing", "standard_name": "projection_y_coordinate"}),
        },
        attrs=attrs,
    )


def save(self: MagneticMap, path: str | Path) -> Path:
    """Write the map; the format follows the suffix (``.nc``, ``.csv``, ``.npz``).

    Node values, heading model, mask (masked nodes as NaN plus ``valid``),
    smoothing and units round-trip through :meth:`load` in every format;
    :attr:`attrs` round-trip through ``.nc`` and ``.npz`` (netCDF keeps
    strings and numbers; other values are written as text).

    Parameters
    ----------
    path : str or Path
        Output file. Parent folders must exist. Overwritten if present.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    MapFileError
        Unknown suffix or missing folder.
    OutputFileError
        The write failed (full disk, ...): the old file, if any, is kept
        unchanged and no partial file is left.
    """
    path = Path(path).expanduser()
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise MapFileError(f"cannot save {path}: unknown suffix {suffix!r}; use .nc, .csv or .npz")
    if not path.parent.is_dir():
        raise MapFileError(f"cannot save {path}: folder {path.parent} does not exist")
    # atomic: a temporary file beside the target replaces it only once complete (OutputFileError otherwise)
    with atomic_path(path) as tmp:
        if suffix == ".nc":
            to_xarray(self).to_netcdf(tmp)
        elif suffix == ".npz":
            _save_npz(self, tmp)
        else:
            _save_csv(self, tmp)
    return path


def load(
    cls: type[MagneticMap],
    path: str | Path,
    smoothing: float | None = None,
    fill: str | float | None = None,
    variable: str | None = None,
    *,
    xy_units: XYUnits = "auto",
    projection: str = "tmerc",
) -> MagneticMap:
    """Read a map from netCDF (``.nc``), CSV (``.csv``), NPZ (``.npz``) or a MagNav.jl file (``.h5``, ``.mat``).

    Layouts are in the :mod:`magopt.maps.io` docstring; netCDF grids of
    other tools (verde/harmonica ``easting``/``northing``, GMT, lon/lat
    grids) and MagNav.jl maps are read by :mod:`magopt.maps.readers`.
    Geographic grids are resampled to local east/north metres about their
    centre, the projection kept in ``attrs``. A strictly decreasing axis
    (north-up raster order) is reversed together with the data.

    Parameters
    ----------
    path : str or Path
        The file.
    smoothing : float, optional
        Override the smoothing stored in the file (nT RMS misfit).
    fill : {None, "nearest", "mask"} or float, optional
        Policy for NaN at nodes the file does not mark invalid, as for
        :class:`MagneticMap` (``None`` raises
        :class:`~magopt.errors.MapNaNError`).
    variable : str, optional
        netCDF data variable holding the anomaly; default ``"anomaly"``, or
        the file's only 2-D variable (GMT's ``"z"``, verde's ``"scalars"``).
    xy_units : {"auto", "deg", "rad", "m"}
        Units of a MagNav.jl file's ``xx``/``yy`` (see
        :mod:`magopt.maps.readers`; ignored for other formats).
    projection : {"tmerc", "aeqd"}
        Local projection for geographic grids (transverse Mercator or
        azimuthal equidistant about the centre; needs pyproj, extra ``geo``).

    Returns
    -------
    MagneticMap
        The map.

    Raises
    ------
    MapFileError
        Missing or unreadable file, unknown suffix, missing variable, or a
        CSV that is not a full grid.
    MapError
        Readable file with bad content (axes, NaN, shapes), as for
        :class:`MagneticMap`.
    """
    path = Path(path).expanduser()
    suffix = path.suffix.lower()
    if suffix not in LOAD_SUFFIXES:
        raise MapFileError(
            f"cannot read {path}: unknown suffix {suffix!r}; use .nc, .csv, .npz or MagNav.jl's .h5/.mat"
        )
    if not path.is_file():
        raise MapFileError(f"map file {path} does not exist" + (" (it is a folder)" if path.is_dir() else ""))
    if smoothing is not None:
        check_smoothing(smoothing)
    if suffix == ".nc":
        kw = _read_nc(path, variable, fill, projection)
    elif suffix in (".h5", ".hdf5", ".mat"):
        kw = read_magnav(path, xy_units=xy_units, fill=fill, projection=projection)
    elif suffix == ".npz":
        kw = _read_npz(path)
    else:
        kw = _read_csv(path)
    if smoothing is not None:
        kw["smoothing"] = smoothing
    kw["attrs"].setdefault("source_file", str(path))
    return cls(fill=fill, **kw)


# ---------------------------------------------------------------------------- file helpers
def _netcdf_attr(v: Any) -> Any:
    """Convert to a value netCDF can store as an attribute (strings and numbers; other values as text)."""
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (str, int, float, np.integer, np.floating)):
        return v
    return json.dumps(v, default=str) if isinstance(v, (list, tuple, dict)) else str(v)


def _increasing(axis: NDArray[np.float64], grids: list[NDArray[np.float64] | None], dim: int) -> Any:
    """Reverse a strictly decreasing axis (and the grids along ``dim``); other axes pass unchanged."""
    if axis.ndim == 1 and axis.size > 1 and np.all(np.diff(axis) < 0):
        return axis[::-1], [None if g is None else np.flip(g, axis=dim) for g in grids]
    return axis, grids


def _read_nc(path: Path, variable: str | None, fill: str | float | None, projection: str) -> dict[str, Any]:
    import xarray as xr

    try:
        ds = xr.load_dataset(path)
    except Exception as exc:  # any reader failure is a file error
        cause = " ".join(str(exc).split())[:200]
        if "IO backends" in cause:  # xarray's hint to install more engines misleads: the file is not netCDF
            cause = "neither netCDF-3 nor netCDF-4/HDF5 data"
        raise MapFileError(f"not a valid netCDF map file: {path} ({type(exc).__name__}: {cause})") from exc
    return dataset_kwargs(ds, variable, fill=fill, projection=projection, source=f"netCDF map {path}")


def _file_number(v: Any, name: str, path: Path) -> float:
    try:
        return float(np.asarray(v).item())
    except (TypeError, ValueError) as exc:
        raise MapFileError(f"map file {path}: {name} must be a number, got {v!r}") from exc


def _file_mask(valid: NDArray[np.float64], path: Path) -> NDArray[np.bool_]:
    v = np.asarray(valid, dtype=float)
    if not np.all(np.isin(v, (0.0, 1.0))):
        raise MapFileError(f"map file {path}: 'valid' must hold only 0 and 1")
    return v.astype(bool)


def _save_npz(m: MagneticMap, path: Path) -> None:
    grids = file_grids(m)
    extra: dict[str, Any] = {k: g for k, g in grids.items() if k != "values"}
    if m.has_mask:
        extra["valid"] = m.valid
    if m.std is not None:
        extra["std"] = m.std
    attrs = json.dumps(m.attrs, default=str)
    np.savez(
        path, x=m.x, y=m.y, values=grids["values"], smoothing=m.smoothing, units=m.units, attrs_json=attrs, **extra
    )


def _read_npz(path: Path) -> dict[str, Any]:
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # any reader failure is a file error
        cause = " ".join(str(exc).split())[:200]
        raise MapFileError(f"not a valid NPZ map file: {path} ({type(exc).__name__}: {cause})") from exc
    for k in ("x", "y", "values"):
        if k not in data:
            raise MapFileError(f"NPZ map {path} has no array {k!r}; it has {sorted(data)}")
    attrs: dict[str, Any] = {}
    if "attrs_json" in data:
        try:
            loaded = json.loads(str(data["attrs_json"]))
        except ValueError as exc:
            raise MapFileError(f"NPZ map {path}: attrs_json is not valid JSON ({exc})") from exc
        if isinstance(loaded, dict):
            attrs = loaded
    grids = [data.get("values"), data.get("heading_cos"), data.get("heading_sin"), data.get("valid"), data.get("std")]
    x = np.asarray(data["x"], dtype=float)
    y = np.asarray(data["y"], dtype=float)
    x, grids = _increasing(x, grids, 1)
    y, grids = _increasing(y, grids, 0)
    return {
        "x": x,
        "y": y,
        "values": grids[0],
        "smoothing": _file_number(data.get("smoothing", 0.0), "smoothing", path),
        "heading_cos": grids[1],
        "heading_sin": grids[2],
        "mask": None if grids[3] is None else _file_mask(grids[3], path),
        "units": str(data["units"]) if "units" in data else "nT",
        "attrs": attrs,
        "std": grids[4],
    }


def _save_csv(m: MagneticMap, path: Path) -> None:
    grids = file_grids(m)
    xx, yy = np.meshgrid(m.x, m.y)
    header = ["x", "y", "value"]
    cols = [xx.ravel(), yy.ravel(), grids["values"].ravel()]
    if "heading_cos" in grids:
        header += ["heading_cos", "heading_sin"]
        cols += [grids["heading_cos"].ravel(), grids["heading_sin"].ravel()]
    if m.has_mask:
        header.append("valid")
        cols.append(m.valid.ravel().astype(float))
    if m.std is not None:
        header.append("value_std")
        cols.append(m.std.ravel())
    body = np.column_stack(cols)
    with path.open("w", newline="", encoding="utf-8") as fh:
        fh.write(f"# magopt map: x, y in m; values in {m.units}\n")
        fh.write(f"# units: {m.units}\n")
        fh.write(f"# smoothing: {m.smoothing!r}\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        # repr() is the shortest text that reads back as the same float
        w.writerows([repr(float(c)) for c in row] for row in body.tolist())


def _csv_body_fast(lines: list[str], ncol: int) -> NDArray[np.float64] | None:
    """Parse numeric CSV body lines with pandas (empty fields NaN); ``None`` where the line loop must decide.

    That is: any line with another number of fields, quotes, or a field pandas
    cannot read as a number (the loop then names the line). -- 12A
    """
    import pandas as pd

    body = [ln for ln in lines if ln.strip()]
    if not body or any(ln.count(",") != ncol - 1 for ln in body) or any('"' in ln for ln in body):
        return None
    try:
        df = pd.read_csv(StringIO("\n".join(body)), header=None, dtype=np.float64, engine="c")
    except (ValueError, pd.errors.ParserError):
        return None
    if df.shape != (len(body), ncol):
        return None
    return np.asarray(df.to_numpy(dtype=np.float64))


def _read_csv(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFileError(f"cannot read CSV map {path}: {type(exc).__name__}: {exc}") from exc
    if "\x00" in text:
        raise MapFileError(f"cannot read CSV map {path}: it is binary, not text")
    meta: dict[str, str] = {}
    lines = text.splitlines()
    start = 0
    while start < len(lines) and (not lines[start].strip() or lines[start].lstrip().startswith("#")):
        key, sep, val = lines[start].lstrip().lstrip("#").partition(":")
        if sep and key.strip() and " " not in key.strip():
            meta[key.strip().lower()] = val.strip()
        start += 1
    # --- 12A: the header row alone first; the body by pandas' C parser, the loop below only names bad lines
    try:
        rows = list(csv.reader(StringIO(lines[start]))) if start < len(lines) else []
    except csv.Error as exc:
        raise MapFileError(f"cannot read CSV map {path}: {exc}") from exc
    fast = _csv_body_fast(lines[start + 1 :], len(rows[0])) if rows else None
    if fast is None and rows:
        try:
            rows = list(csv.reader(StringIO("\n".join(lines[start:]))))
        except csv.Error as exc:
            raise MapFileError(f"cannot read CSV map {path}: {exc}") from exc
    # --- end 12A
    if not rows:
        raise MapFileError(f"CSV map {path} is empty; expected a header x,y,value")
    header = [h.strip().lower() for h in rows[0]]
    for col in ("x", "y", "value"):
        if col not in header:
            raise MapFileError(f"CSV map {path} header {rows[0]} lacks column {col!r}; expected x,y,value")
    if len(set(header)) != len(header):
        raise MapFileError(f"CSV map {path} header {rows[0]} repeats a column name")
    ncol = len(header)
    body: list[list[float]] = []
    for lineno, row in enumerate(rows[1:] if fast is None else [], start=start + 2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != ncol:
            raise MapFileError(f"{path} line {lineno}: expected {ncol} fields ({','.join(header)}), got {len(row)}")
        try:
            body.append([float(c) if c.strip() else np.nan for c in row])  # empty field: NaN (fill= policy)
        except ValueError as exc:
            raise MapFileError(f"{path} line {lineno}: non-numeric field ({exc})") from exc
    if not body and fast is None:
        raise MapFileError(f"CSV map {path} has a header but no rows")
    arr = np.asarray(body) if fast is None else fast
    cx, cy = header.index("x"), header.index("y")
    if not np.all(np.isfinite(arr[:, [cx, cy]])):
        raise MapFileError(f"CSV map {path}: x and y must be finite on every line")
    xs, ix = np.unique(arr[:, cx], return_inverse=True)
    ys, iy = np.unique(arr[:, cy], return_inverse=True)
    flat = iy * xs.size + ix
    counts = np.bincount(flat, minlength=xs.size * ys.size)
    if np.any(counts != 1):
        raise MapFileError(
            f"CSV map {path} is not a full grid: {arr.shape[0]} rows on {xs.size} distinct x and {ys.size} distinct "
            f"y; {int((counts > 1).sum())} node(s) repeated and {int((counts == 0).sum())} missing "
            "(scattered survey readings are built with `magopt map build`)"
        )

    def grid(col: str) -> NDArray[np.float64] | None:
        if col not in header:
            return None
        g = np.empty((ys.size, xs.size))
        g[iy, ix] = arr[:, header.index(col)]
        return g

    valid = grid("valid")
    attrs: dict[str, Any] = {k: v for k, v in meta.items() if k not in ("units", "smoothing", "magopt map")}
    return {
        "x": xs,
        "y": ys,
        "values": grid("value"),
        "smoothing": _file_number(meta.get("smoothing", 0.0), "smoothing", path),
        "heading_cos": grid("heading_cos"),
        "heading_sin": grid("heading_sin"),
        "mask": None if valid is None else _file_mask(valid, path),
        "units": meta.get("units", "nT") or "nT",
        "attrs": attrs,
        "std": grid("value_std"),
    }
