"""Tests of magopt.maps.sources and of the built-in map scripts under maps/."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import numpy.testing as npt
import pytest

from magopt.errors import InvalidInputError
from magopt.maps import sources

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "maps"

needs_harmonica = pytest.mark.skipif(
    importlib.util.find_spec("harmonica") is None, reason="harmonica (magopt[maps]) not installed"
)


# --------------------------------------------------------------------------- gaussian


def test_gaussian_is_symmetric_and_peaks_at_centre():
    x = np.linspace(-5, 5, 41)
    h = sources.gaussian_source(x, x, amplitude=3000.0, width=1.5)
    assert h.shape == (41, 41)
    npt.assert_allclose(h, h[::-1, :], rtol=0, atol=1e-9)
    npt.assert_allclose(h, h[:, ::-1], rtol=0, atol=1e-9)
    npt.assert_allclose(h, h.T, rtol=0, atol=1e-9)
    i, j = np.unravel_index(np.argmax(h), h.shape)
    assert (x[j], x[i]) == (0.0, 0.0)
    assert h[i, j] == pytest.approx(3000.0)
    assert np.all(h > 0)
    assert h[0, 0] < 5.0  # corners flat


def test_gaussian_shape_offset_centre_and_gradient_peak():
    x = np.linspace(-3, 5, 161)
    y = np.linspace(-2, 2, 81)
    h = sources.gaussian_source(x, y, amplitude=-200.0, center=(1.0, 0.5), width=0.8)
    assert h.shape == (y.size, x.size)
    i, j = np.unravel_index(np.argmin(h), h.shape)
    assert (x[j], y[i]) == pytest.approx((1.0, 0.5))
    gy, gx = np.gradient(h, y, x)
    assert np.hypot(gx, gy).max() == pytest.approx(200.0 / 0.8 * np.exp(-0.5), rel=0.01)


# --------------------------------------------------------------------------- dipoles


@needs_harmonica
def test_vertical_dipole_at_the_pole_has_the_expected_sign_and_value():
    # Field straight down (north magnetic pole); an induced dipole 1 m below the sensor.
    x = np.array([-30.0, 0.0, 30.0])
    t = sources.dipole_field(x, [0.0], [[0.0, 0.0, -1.0]], [2.0], 90.0, 0.0, height=0.0)
    # On the axis B = mu0/4pi * 2m/d^3 along m, i.e. along the field: positive anomaly.
    assert t[0, 1] == pytest.approx(1e9 * sources.MU0_OVER_4PI * 2 * 2.0 / 1.0**3)
    # Far out on the "equator" the dipole field opposes the moment: negative anomaly.
    assert t[0, 0] < 0 and t[0, 2] < 0
    # A moment antiparallel to the field (negative scalar) flips the sign.
    t_rev = sources.dipole_field(x, [0.0], [[0.0, 0.0, -1.0]], [-2.0], 90.0, 0.0)
    npt.assert_allclose(t_rev, -t)
    # Southern magnetic pole: field and induced moment both point up; still positive above.
    t_south = sources.dipole_field(x, [0.0], [[0.0, 0.0, -1.0]], [2.0], -90.0, 0.0)
    assert t_south[0, 1] == pytest.approx(t[0, 1])


@needs_harmonica
@pytest.mark.parametrize(("inc", "dec"), [(90.0, 0.0), (60.0, -5.0)])
def test_dipole_field_falls_off_as_inverse_cube(inc, dec):
    r = np.geomspace(20.0, 400.0, 25)
    t = sources.dipole_field(r, [0.0], [[0.0, 0.0, -0.5]], [10.0], inc, dec, height=0.0)[0]
    assert np.all(t != 0) and (np.all(t > 0) or np.all(t < 0))
    slope = np.polyfit(np.log(r), np.log(np.abs(t)), 1)[0]
    assert slope == pytest.approx(-3.0, abs=0.02)


@needs_harmonica
def test_scalar_moments_are_induced_along_the_earth_field():
    x = np.linspace(-2, 2, 9)
    y = np.linspace(-1, 1, 5)
    locs = [[0.1, 0.2, -0.5], [1.0, -0.3, -0.7]]
    f = sources.earth_field_direction(60.0, -5.0)
    as_vectors = sources.dipole_field(x, y, locs, [1.5 * f, -0.5 * f], 60.0, -5.0, height=0.3)
    as_scalars = sources.dipole_field(x, y, locs, [1.5, -0.5], 60.0, -5.0, height=0.3)
    assert as_scalars.shape == (5, 9)
    npt.assert_allclose(as_scalars, as_vectors, rtol=1e-12)
    # Superposition: two dipoles = sum of each.
    one = sources.dipole_field(x, y, [locs[0]], [1.5], 60.0, -5.0, height=0.3)
    two = sources.dipole_field(x, y, [locs[1]], [-0.5], 60.0, -5.0, height=0.3)
    npt.assert_allclose(as_scalars, one + two, rtol=1e-10, atol=1e-12)


def test_earth_field_direction():
    f = sources.earth_field_direction(60.0, -5.0)
    assert np.linalg.norm(f) == pytest.approx(1.0)
    assert f[2] < 0  # points down in the northern hemisphere
    assert f[0] < 0 < f[1]  # west of north
    assert np.degrees(np.arcsin(-f[2])) == pytest.approx(60.0)


# --------------------------------------------------------------------------- prisms


@needs_harmonica
def test_small_prism_far_away_equals_dipole_of_same_moment():
    x = np.linspace(30.0, 60.0, 4)
    y = np.array([-40.0, 10.0])
    cube = [[-0.5, 0.5, -0.5, 0.5, -3.0, -2.0]]  # 1 m^3 at 2.5 m depth
    magnetization = [[0.3, -0.2, -1.1]]  # A/m -> moment = M * V in A m^2
    tp = sources.prism_field(x, y, cube, magnetization, 60.0, -5.0, height=0.5)
    td = sources.dipole_field(x, y, [[0.0, 0.0, -2.5]], magnetization, 60.0, -5.0, height=0.5)
    npt.assert_allclose(tp, td, rtol=2e-3)


@needs_harmonica
def test_prism_field_shape_and_induced_positive_above_at_pole():
    x = np.linspace(-2, 2, 5)
    y = np.linspace(-1, 1, 3)
    t = sources.prism_field(x, y, [[-0.5, 0.5, -0.5, 0.5, -2.0, -1.0]], [2.0], 90.0, 0.0, height=0.0)
    assert t.shape == (3, 5)
    assert t[1, 2] > 0 and t[1, 2] == t.max()


# --------------------------------------------------------------------------- heading model


@needs_harmonica
def test_heading_model_matches_rotated_vehicle_field_projection():
    inc, dec = 60.0, -5.0
    x = np.linspace(-1, 1, 5)
    y = np.linspace(0, 1, 3)
    vf = (80.0, -40.0)
    a, b = sources.heading_model_from_sources(x, y, inc, dec, vehicle_field=vf, vertical_coupling=(0.0, 0.0))
    assert a.shape == b.shape == (3, 5)
    f = sources.earth_field_direction(inc, dec)
    for theta in np.linspace(0, 2 * np.pi, 7):
        fwd = np.array([np.cos(theta), np.sin(theta), 0.0])
        left = np.array([-np.sin(theta), np.cos(theta), 0.0])
        expected = f @ (vf[0] * fwd + vf[1] * left)
        npt.assert_allclose(a * np.cos(theta) + b * np.sin(theta), expected, atol=1e-9)


@needs_harmonica
def test_heading_model_varies_near_sources_and_is_tens_of_nt():
    x = np.linspace(-2, 2, 17)
    y = np.linspace(-2, 2, 17)
    kw = {"dipoles": [[0.0, 0.0, -0.3]], "moments": [2.0], "height": 0.3}
    a, b = sources.heading_model_from_sources(x, y, 60.0, -5.0, **kw)
    amp = np.hypot(a, b)
    assert np.all(np.isfinite(amp))
    assert 10.0 < amp.mean() < 150.0
    assert amp.max() - amp.min() > 5.0  # spatial variation from the local field
    corner = amp[0, 0]
    a0, b0 = sources.heading_model_from_sources(x, y, 60.0, -5.0)
    assert np.ptp(np.hypot(a0, b0)) < 1e-9
    assert corner == pytest.approx(np.hypot(a0, b0)[0, 0], rel=0.05)


# --------------------------------------------------------------------------- bad input


GRID = np.linspace(0.0, 1.0, 3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"x": [[0.0, 1.0]]}, "x must be"),
        ({"x": [0.0, 0.0, 1.0]}, "x must be strictly increasing"),
        ({"y": [0.0, np.nan]}, "y must be finite"),
        ({"y": []}, "y must be"),
        ({"width": 0.0}, "width"),
        ({"width": -1.0}, "width"),
        ({"center": (0.0,)}, "center"),
        ({"center": "origin"}, "center"),
        ({"amplitude": np.inf}, "amplitude"),
    ],
)
def test_gaussian_bad_arguments(kwargs, match):
    args = {"x": GRID, "y": GRID, **kwargs}
    with pytest.raises(InvalidInputError, match=match):
        sources.gaussian_source(**args)


@needs_harmonica
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dipoles": [[0.0, 0.0]]}, "dipoles must have shape"),
        ({"dipoles": [[0.0, 0.0, np.nan]]}, "dipoles must be finite"),
        ({"moments": [1.0, 2.0]}, "moments must have shape"),
        ({"moments": [[1.0, 2.0]]}, "moments must have shape"),
        ({"inclination_deg": 95.0}, "inclination_deg"),
        ({"declination_deg": np.nan}, "declination_deg"),
        ({"height": None}, "height"),
        ({"x": [1.0, 0.5]}, "x must be strictly increasing"),
        ({"dipoles": [[0.5, 0.5, 0.0]], "height": 0.0}, r"dipoles\[0\].*lies on a grid node"),
    ],
)
def test_dipole_bad_arguments(kwargs, match):
    args = {
        "x": GRID,
        "y": GRID,
        "dipoles": [[0.0, 0.0, -1.0]],
        "moments": [1.0],
        "inclination_deg": 60.0,
        "declination_deg": -5.0,
        "height": 0.0,
        **kwargs,
    }
    with pytest.raises(InvalidInputError, match=match):
        sources.dipole_field(**args)


@needs_harmonica
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"prisms": [[0.0, 1.0, 0.0, 1.0, -1.0]]}, "prisms must have shape"),
        ({"prisms": [[1.0, 0.0, 0.0, 1.0, -2.0, -1.0]]}, r"prisms\[0\].*west < east"),
        ({"prisms": [[0.0, 1.0, 0.0, 1.0, -1.0, -2.0]]}, r"prisms\[0\].*bottom < top"),
        ({"magnetization": [[1.0, 0.0]]}, "magnetization must have shape"),
        ({"inclination_deg": -91.0}, "inclination_deg"),
        ({"prisms": [[0.2, 0.8, 0.2, 0.8, -0.5, 0.5]]}, "inside a prism"),  # node inside
        ({"prisms": [[0.0, 1.0, 0.0, 1.0, -1.0, 0.0]]}, "surface of or inside a prism"),  # top face on nodes
    ],
)
def test_prism_bad_arguments(kwargs, match):
    args = {
        "x": GRID,
        "y": GRID,
        "prisms": [[0.0, 1.0, 0.0, 1.0, -2.0, -1.0]],
        "magnetization": [1.0],
        "inclination_deg": 60.0,
        "declination_deg": -5.0,
        **kwargs,
    }
    with pytest.raises(InvalidInputError, match=match):
        sources.prism_field(**args)


@needs_harmonica
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dipoles": [[0.0, 0.0, -1.0]]}, "dipoles and moments"),
        ({"magnetization": [1.0]}, "prisms and magnetization"),
        ({"vehicle_field": (1.0, 2.0, 3.0)}, "vehicle_field"),
        ({"vertical_coupling": (np.nan, 0.0)}, "vertical_coupling"),
        ({"earth_intensity": 0.0}, "earth_intensity"),
    ],
)
def test_heading_model_bad_arguments(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        sources.heading_model_from_sources(GRID, GRID, 60.0, -5.0, **kwargs)


def test_errors_are_value_errors():
    with pytest.raises(ValueError):
        sources.gaussian_source([0.0], [0.0], width=-1.0)


# --------------------------------------------------------------------------- built-in maps


def _load_script(name):
    path = MAPS / f"make_{name}.py"
    spec = importlib.util.spec_from_file_location(f"_magopt_make_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@needs_harmonica
@pytest.mark.parametrize("name", ["gaussian", "lab", "field"])
def test_map_script_reproduces_committed_file(name, tmp_path):
    xr = pytest.importorskip("xarray")
    committed = MAPS / f"{name}.nc"
    assert committed.exists(), f"{committed} missing: run python maps/make_{name}.py"
    out = _load_script(name).main(out_path=tmp_path / f"{name}.nc")
    assert Path(out) == tmp_path / f"{name}.nc"
    with xr.open_dataset(committed, engine="netcdf4") as old, xr.open_dataset(out, engine="netcdf4") as new:
        assert set(old.data_vars) == set(new.data_vars)
        for c in ("x", "y"):
            npt.assert_array_equal(new[c].values, old[c].values)
        for v in old.data_vars:
            npt.assert_allclose(new[v].values, old[v].values, rtol=0, atol=1e-5, err_msg=v)
        for key in ("title", "description", "source_script", "seed", "generator_parameters"):
            assert new.attrs[key] == old.attrs[key]


@pytest.mark.parametrize(
    ("name", "shape", "heading"),
    [("gaussian", (41, 41), False), ("lab", (17, 25), True), ("field", (151, 201), False)],
)
def test_map_file_layout(name, shape, heading):
    xr = pytest.importorskip("xarray")
    path = MAPS / f"{name}.nc"
    assert path.stat().st_size < 2_000_000
    with xr.open_dataset(path, engine="netcdf4") as ds:
        for c in ("x", "y"):
            assert ds[c].ndim == 1 and ds[c].attrs["units"] == "m"
            assert np.all(np.diff(ds[c].values) > 0)
        assert ds["anomaly"].dims == ("y", "x") and ds["anomaly"].shape == shape
        assert ds["anomaly"].attrs["units"] == "nT"
        assert np.all(np.isfinite(ds["anomaly"].values))
        assert ("heading_cos" in ds) is heading and ("heading_sin" in ds) is heading
        if heading:
            for v in ("heading_cos", "heading_sin"):
                assert ds[v].dims == ("y", "x") and ds[v].attrs["units"] == "nT"
        for key in ("title", "description", "source_script", "seed", "generator_parameters"):
            assert key in ds.attrs
        assert ds.attrs["source_script"] == f"maps/make_{name}.py"
        json.loads(ds.attrs["generator_parameters"])


def _gradient_norm(ds):
    h = ds["anomaly"].values
    gy, gx = np.gradient(h, ds["y"].values, ds["x"].values)
    return np.hypot(gx, gy)


def test_lab_map_has_information_off_the_start_goal_line():
    xr = pytest.importorskip("xarray")
    from scipy.interpolate import RegularGridInterpolator

    with xr.open_dataset(MAPS / "lab.nc", engine="netcdf4") as ds:
        x, y = ds["x"].values, ds["y"].values
        g = _gradient_norm(ds)
        h = ds["anomaly"].values
        a, b = ds["heading_cos"].values, ds["heading_sin"].values
    assert (x[0], x[-1], y[0], y[-1]) == (-3.0, 3.0, -1.0, 3.0)
    assert 300.0 < np.ptp(h) < 10_000.0  # hundreds to a few thousand nT
    assert 10.0 < np.hypot(a, b).max() < 150.0  # heading effect of tens of nT
    interp = RegularGridInterpolator((y, x), g)
    start, goal = np.array([-2.0, 0.5]), np.array([2.0, 2.5])
    s = np.linspace(0, 1, 41)[:, None]
    line = start + s * (goal - start)
    normal = np.array([-2.0, 4.0]) / np.sqrt(20.0)  # towards the north-west
    on_line = interp(line[:, ::-1])
    north_west = interp((line + 0.5 * normal)[:, ::-1])
    south_east = interp((line - 0.75 * normal)[:, ::-1])
    assert on_line.max() < 1000.0  # moderately flat along the straight path
    assert north_west.max() > 2.5 * on_line.max()
    assert south_east.max() > 1.5 * on_line.max()
    assert interp([[1.75, 0.25]])[0] > 300.0  # the rich region begins near (0.25, 1.75)
    # flat and strong regions both exist for a 100 nT sensor
    assert (g < 100.0).mean() > 0.2 and (g > 1000.0).mean() > 0.05


def test_gaussian_map_is_flat_at_the_default_start():
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(MAPS / "gaussian.nc", engine="netcdf4") as ds:
        g = _gradient_norm(ds)
        i, j = int(np.searchsorted(ds["y"].values, -4.0)), int(np.searchsorted(ds["x"].values, -4.0))
        assert ds["anomaly"].values[i, j] < 10.0
        assert g[i, j] < 20.0
        assert 1000.0 < g.max() < 1300.0
