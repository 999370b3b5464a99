"""Map readers: from_xarray, verde/harmonica netCDF, MagNav.jl HDF5/MAT, geographic grids, describe."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

import magopt as mo
from magopt.errors import MapFileError, MapNaNError
from magopt.maps.describe import describe
from magopt.maps.geo import LocalProjection

h5py = pytest.importorskip("h5py")
pytest.importorskip("pyproj")


def _field(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A field with real-data traits at any scale: a sharp dipole-like bump on a regional trend."""
    X, Y = np.meshgrid(x, y)
    sx, sy = np.ptp(x), np.ptp(y)
    r2 = ((X - x.mean() - 0.2 * sx) / (0.08 * sx)) ** 2 + ((Y - y.mean()) / (0.08 * sy)) ** 2
    return 300.0 * np.exp(-r2) - 120.0 * np.exp(-r2 / 4.0) + 40.0 * X / sx - 25.0 * Y / sy


# ------------------------------------------------------------------ xarray and verde/harmonica grids
@pytest.mark.parametrize("dims", [("northing", "easting"), ("easting", "northing")])
def test_from_xarray_easting_northing_any_order(dims: tuple[str, str]) -> None:
    e = 4.5e5 + np.arange(30) * 250.0  # UTM-like origin, 250 m cells
    n = 4.1e6 + np.arange(20) * 250.0
    v = _field(e, n)
    data = v if dims[0] == "northing" else v.T
    da = xr.DataArray(data, coords={"easting": e, "northing": n}, dims=dims, name="total_field_anomaly")
    m = mo.MagneticMap.from_xarray(da)
    np.testing.assert_allclose(m.x, e)
    np.testing.assert_allclose(m.y, n)
    np.testing.assert_allclose(m.values, v, atol=1e-9)
    # a Dataset with several variables: chosen by name
    ds = xr.Dataset({"a": da, "b": da * 2.0})
    with pytest.raises(MapFileError, match="several grid variables"):
        mo.MagneticMap.from_xarray(ds)
    m2 = mo.MagneticMap.from_xarray(ds, variable="b")
    np.testing.assert_allclose(m2.values, 2.0 * v, atol=1e-9)


def test_verde_style_netcdf_with_nan_edges_and_fill(tmp_path) -> None:
    e = np.arange(40) * 0.1
    n = np.arange(25)[::-1] * 0.1  # north-up raster order
    v = _field(e, n)
    v[:3, :] = np.nan  # masked edge (no data outside the survey)
    v[10, 7] = np.nan
    ds = xr.Dataset({"scalars": (("northing", "easting"), v)}, coords={"easting": e, "northing": n})
    p = tmp_path / "verde.nc"
    ds.to_netcdf(p)
    with pytest.raises(MapNaNError, match="fill="):
        mo.MagneticMap.load(p)
    m = mo.MagneticMap.load(p, fill="mask")
    assert np.all(np.diff(m.y) > 0)
    assert not m.valid[-1].any() and m.valid[0].all()  # reversed: the NaN rows are now the top ones
    assert not m.contains([[0.75, n.min() + 1.45]])[0]  # near the isolated NaN node
    np.testing.assert_allclose(m.value([[1.0, 0.5]]), mo.MagneticMap.from_grid(e, n[::-1], v[::-1], fill="nearest")
                               .value([[1.0, 0.5]]), rtol=1e-6)


def test_from_xarray_errors_name_what_is_missing() -> None:
    da = xr.DataArray(np.zeros((5, 6)), dims=("row", "col"))
    with pytest.raises(MapFileError, match="x/y or easting/northing"):
        mo.MagneticMap.from_xarray(da)


# ------------------------------------------------------------------ geographic grids
def _geo_grid(n: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lon = np.linspace(-95.9, -94.9, n)  # about 1 deg near 39 N, like MagNav.jl's test map
    lat = np.linspace(38.6, 39.6, n)
    LON, LAT = np.meshgrid(lon, lat)
    v = 200.0 * np.sin(np.radians(LON) * 400.0) + 150.0 * np.cos(np.radians(LAT) * 300.0)
    return lon, lat, v


def test_geographic_grid_to_local_metres_keeps_values_and_projection(tmp_path) -> None:
    lon, lat, v = _geo_grid()
    da = xr.DataArray(v, coords={"latitude": lat, "longitude": lon}, dims=("latitude", "longitude"))
    m = mo.MagneticMap.from_xarray(da)
    proj = LocalProjection.of(m)
    assert proj is not None and proj.kind == "tmerc"
    assert proj.lon0_deg == pytest.approx(-95.4) and proj.lat0_deg == pytest.approx(39.1)
    # 1 deg of latitude is ~111 km; 1 deg of longitude at 39 N ~86.5 km
    w, h = m.extent
    assert 85e3 < w < 88e3 and 110e3 < h < 112e3
    assert np.allclose(np.diff(m.x), np.diff(m.x)[0]) and np.allclose(np.diff(m.y), np.diff(m.y)[0])
    # values at a geographic point agree with the source grid there
    qlon, qlat = np.array([-95.31, -95.02]), np.array([38.93, 39.41])
    x, y = proj.to_local(qlon, qlat)
    truth = 200.0 * np.sin(np.radians(qlon) * 400.0) + 150.0 * np.cos(np.radians(qlat) * 300.0)
    np.testing.assert_allclose(m.value(np.c_[x, y]), truth, atol=2.0)
    lo2, la2 = proj.to_lonlat(x, y)
    np.testing.assert_allclose(lo2, qlon, atol=1e-9)
    np.testing.assert_allclose(la2, qlat, atol=1e-9)
    # the converging meridians leave masked corners (not invented data)
    mid = m.valid.shape[0] // 2
    assert m.has_mask and m.valid[mid, 2:-2].all() and not m.valid[-1, 0]
    # round trips keep the projection
    for suffix in (".nc", ".npz"):
        p = m.save(tmp_path / f"geo{suffix}")
        back = mo.MagneticMap.load(p)
        assert LocalProjection.of(back) == proj
        np.testing.assert_array_equal(back.valid, m.valid)
    ds = m.to_xarray()
    assert ds["anomaly"].attrs["grid_mapping"] == "crs" and "tmerc" in ds["crs"].attrs["proj4_params"]
    aeqd = mo.MagneticMap.from_xarray(da, projection="aeqd")
    assert "+proj=aeqd" in aeqd.attrs["crs"]
    assert aeqd.extent == pytest.approx(m.extent, rel=2e-3)


def _write_magnav_h5(path, lon, lat, v, *, julia_order: bool, radians: bool = False, mask=None) -> None:
    xx, yy = (np.radians(lon), np.radians(lat)) if radians else (lon, lat)
    with h5py.File(path, "w") as f:
        # HDF5.jl writes a Julia ny x nx matrix column-major: h5py sees its transpose (nx, ny)
        f["map"] = v.T if julia_order else v
        f["xx"] = xx
        f["yy"] = yy
        f["alt"] = 305.0
        f["info"] = "synthetic test map"
        if mask is not None:
            f["mask"] = (mask.T if julia_order else mask).astype(np.int8)


@pytest.mark.parametrize(("julia_order", "radians"), [(True, False), (False, False), (True, True)])
def test_magnav_hdf5_map(tmp_path, julia_order: bool, radians: bool) -> None:
    lon, lat, v = _geo_grid(50)
    lon, lat = lon[:48], lat  # not square: the shape decides the order
    v = v[:, :48]
    mask = np.ones(v.shape, dtype=bool)
    mask[:, :4] = False  # an unfilled strip
    p = tmp_path / "magnav.h5"
    _write_magnav_h5(p, lon, lat, np.where(mask, v, 0.0), julia_order=julia_order, radians=radians, mask=mask)
    m = mo.MagneticMap.load(p)
    assert m.attrs["alt_m"] == 305.0 and m.attrs["xy_units"] == ("rad" if radians else "deg")
    assert m.attrs["info"] == "synthetic test map"
    proj = LocalProjection.of(m)
    assert proj is not None
    x, y = proj.to_local([-95.3], [39.0])
    truth = 200.0 * np.sin(np.radians(-95.3) * 400.0) + 150.0 * np.cos(np.radians(39.0) * 300.0)
    assert m.value(np.c_[x, y])[0] == pytest.approx(truth, abs=2.0)
    xw, _ = proj.to_local([lon[1]], [39.0])
    assert not m.contains(np.c_[xw, y])[0]  # in the unfilled strip


def test_magnav_without_mask_treats_zero_as_unfilled(tmp_path) -> None:
    lon, lat, v = _geo_grid(40)
    v[:5, :] = 0.0
    p = tmp_path / "nomask.h5"
    _write_magnav_h5(p, lon, lat, v, julia_order=True)
    m = mo.MagneticMap.load(p)
    assert m.has_mask and not m.valid[0].any()


def test_magnav_mat_file(tmp_path) -> None:
    import scipy.io

    lon, lat, v = _geo_grid(30)
    p = tmp_path / "map.mat"
    scipy.io.savemat(p, {"map_data": {"map": v, "xx": lon, "yy": lat, "alt": 300.0}})
    m = mo.MagneticMap.load(p)
    assert m.attrs["alt_m"] == 300.0 and LocalProjection.of(m) is not None


def test_magnav_metre_axes_and_errors(tmp_path) -> None:
    xx = 5e5 + np.arange(20) * 500.0
    yy = 4e6 + np.arange(15) * 500.0
    v = _field(xx, yy)
    p = tmp_path / "utm.h5"
    _write_magnav_h5(p, xx, yy, v, julia_order=True)
    m = mo.MagneticMap.load(p)
    assert m.attrs["xy_units"] == "m" and "crs" not in m.attrs
    np.testing.assert_allclose(m.x, xx)
    bad = tmp_path / "vector.h5"
    with h5py.File(bad, "w") as f:
        f["mapX"] = v
        f["xx"], f["yy"], f["alt"] = xx, yy, 300.0
    with pytest.raises(MapFileError, match="vector map"):
        mo.MagneticMap.load(bad)


# ------------------------------------------------------------------ corrupt files, CSV NaN, atomic writes
@pytest.mark.parametrize(("suffix", "word"), [(".nc", "netCDF"), (".npz", "NPZ"), (".h5", "HDF5")])
def test_corrupt_files_say_not_a_valid_map_file(tmp_path, suffix: str, word: str) -> None:
    p = tmp_path / f"broken{suffix}"
    p.write_bytes(b"\x89HDF garbage" * 20)
    with pytest.raises(MapFileError, match=rf"not a valid {word} map file: .*broken"):
        mo.MagneticMap.load(p)


def test_csv_empty_and_nan_values_follow_fill(tmp_path) -> None:
    x = np.arange(6) * 0.5
    y = np.arange(5) * 0.5
    v = _field(x, y)
    lines = ["x,y,value"]
    for j, yv in enumerate(y):
        for i, xv in enumerate(x):
            val = "" if (i, j) == (2, 2) else ("nan" if (i, j) == (0, 4) else repr(float(v[j, i])))
            lines.append(f"{float(xv)!r},{float(yv)!r},{val}")
    p = tmp_path / "grid.csv"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(MapNaNError, match="fill='mask'"):
        mo.MagneticMap.load(p)
    m = mo.MagneticMap.load(p, fill="mask")
    assert int((~m.valid).sum()) == 2


def test_save_is_atomic_on_failure(tmp_path, monkeypatch) -> None:
    m = mo.maps.builtin("gaussian")
    p = m.save(tmp_path / "keep.npz")
    before = p.read_bytes()

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError, match=r"keep\.npz"):
        m.save(p)
    assert p.read_bytes() == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["keep.npz"]


# ------------------------------------------------------------------ describe / map info
def test_describe_matches_the_loaded_map(tmp_path) -> None:
    m = mo.maps.builtin("lab")
    info = describe("lab")
    assert info.shape == m.shape and info.bounds == m.bounds and info.has_heading_model
    assert info.valid_nodes == int(m.valid.sum())
    json.dumps(info.to_dict())
    lon, lat, v = _geo_grid(30)
    p = tmp_path / "geo.nc"
    xr.Dataset({"z": (("lat", "lon"), v)}, coords={"lon": lon, "lat": lat}).to_netcdf(p)
    gi = describe(p)
    assert gi.crs is not None and "tmerc" in gi.crs and gi.masked_nodes > 0
    assert "projection" in gi.text()


def test_describe_does_not_fit_the_spline(monkeypatch) -> None:
    from magopt.maps import _nodes

    def no_fit(*args, **kwargs):
        raise AssertionError("describe must not fit the spline")

    monkeypatch.setattr(_nodes, "fit", no_fit)
    info = describe("field")
    assert info.shape[0] > 10 and math.isfinite(info.gradient[1])


def test_package_imports_without_optional_extras() -> None:
    code = (
        "import sys\n"
        "for name in ('control', 'cvxpy', 'dask', 'h5py', 'pyproj'):\n"
        "    sys.modules[name] = None\n"
        "import magopt as mo\n"
        "m = mo.maps.builtin('lab')\n"
        "from magopt.guidance import linearize\n"
        "try:\n"
        "    linearize.linearize(m, mo.Unicycle(), [[0, 1, 0], [0.05, 1, 0]], [0.0]).system(0)\n"
        "except ImportError as e:\n"
        "    print(e)\n"
        "from magopt.maps.geo import LocalProjection\n"
        "try:\n"
        "    LocalProjection(0.0, 0.0).to_local([0.0], [0.0])\n"
        "except ImportError as e:\n"
        "    print(e)\n"
        "from magopt.experiments.executors import dask_client\n"
        "try:\n"
        "    dask_client('tcp://localhost:1')\n"
        "except ImportError as e:\n"
        "    print(e)\n"
        "from magopt.maps import survey\n"
        "s = survey.synthetic_survey(m, nodes=0.5, sigma=5.0, rng=0)\n"
        "print('built', survey.build_map(s, cell=0.5, smoothing=survey.Smoothing()).map.shape)\n"
        "try:\n"
        "    survey.build_map(s, cell=0.5, smoothing=survey.Smoothing(), solver='OSQP')\n"
        "except ImportError as e:\n"
        "    print(e)\n"
        "from magopt.cli import main\n"
        "print('exit', main(['run', '--steps', '2', '--particles', '50']))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    out = proc.stdout
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "magopt[control]" in out and "magopt[geo]" in out and "magopt[dask]" in out
    assert "built" in out and "magopt[survey]" in out  # the default solver needs no cvxpy; OSQP names the extra
    assert "exit 0" in out
