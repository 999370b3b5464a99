"""Built-in maps: each loads from this installation with sane content; unknown names are refused."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError, MapFileError

REPO = Path(__file__).resolve().parent.parent

# name -> (bounds, spacing, anomaly range in nT as documented in maps/README.md, heading model)
EXPECTED = {
    "gaussian": (((-5.0, 5.0), (-5.0, 5.0)), (0.25, 0.25), (0.0, 3000.0), False),
    "lab": (((-3.0, 3.0), (-1.0, 3.0)), (0.25, 0.25), (-1245.0, 2176.0), True),
    "field": (((-200.0, 200.0), (-150.0, 150.0)), (2.0, 2.0), (-89.0, 618.0), False),
}


def _file(name):
    return REPO / "maps" / f"{name}.nc"


def needs_file(name):
    return pytest.mark.skipif(not _file(name).exists(), reason=f"maps/{name}.nc has not been generated yet")


def test_names():
    assert set(mo.maps.names()) == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_builtin_loads_with_sane_content(name):
    if not _file(name).exists():
        pytest.skip(f"maps/{name}.nc has not been generated yet")
    m = mo.maps.builtin(name)
    bounds, spacing, (lo, hi), heading = EXPECTED[name]
    assert isinstance(m, mo.MagneticMap)
    assert m.bounds == bounds and m.spacing == pytest.approx(spacing)
    assert m.units == "nT" and m.smoothing == 0.0 and not m.has_mask
    v = m.values
    assert np.isfinite(v).all()
    assert v.min() == pytest.approx(lo, abs=1.0) and v.max() == pytest.approx(hi, abs=1.0)
    assert m.has_heading_model is heading
    assert m.attrs["source_script"] == f"maps/make_{name}.py"
    # the spline goes through the stored nodes and the CasADi face agrees with it
    (x0, x1), (y0, y1) = m.bounds
    p = np.array([[0.5 * (x0 + x1), 0.5 * (y0 + y1)], [x0, y0], [x1, y1], [m.x[3], m.y[2]]])
    assert m.value(p[3:])[0] == pytest.approx(v[2, 3], abs=1e-9 * np.abs(v).max())
    f = m.casadi()
    assert np.allclose([float(f(q)) for q in p], m.value(p), rtol=0, atol=1e-9 * np.abs(v).max())
    assert mo.maps.builtin(name) is m  # cached
    assert mo.maps.resolve(name) is m
    assert mo.maps.path(name).is_file()


@needs_file("gaussian")
def test_gaussian_is_the_papers_symmetric_source():
    m = mo.maps.builtin("gaussian")
    assert m.value([0.0, 0.0])[0] == pytest.approx(3000.0, rel=1e-6)
    r = 1.5
    g = m.gradient([[r, 0.0], [0.0, r], [-r, 0.0]])
    assert np.linalg.norm(g, axis=1) == pytest.approx(3000.0 / 1.5 * np.exp(-0.5), rel=0.02)
    assert m.value([-4.0, -4.0])[0] < 10.0


@needs_file("lab")
def test_lab_has_a_heading_model():
    m = mo.maps.builtin("lab")
    (x0, x1), (y0, y1) = m.bounds
    X, Y = np.meshgrid(np.linspace(x0, x1, 9), np.linspace(y0, y1, 7))
    p = np.column_stack([X.ravel(), Y.ravel()])
    ab = m.heading_effect(p)
    amp = np.hypot(ab[:, 0], ab[:, 1])
    assert 20.0 < amp.min() and amp.max() < 80.0  # README: amplitude 33-56 nT
    th = 0.7
    assert np.allclose(m.value(p, heading=th), m.value(p) + ab[:, 0] * np.cos(th) + ab[:, 1] * np.sin(th))
    assert m.casadi(heading=True).n_in() == 2


def test_unknown_names_are_refused_with_the_list():
    for bad in ("moon", "Lab", "", 3):
        with pytest.raises(InvalidInputError, match="available: gaussian, lab, field"):
            mo.maps.builtin(bad)
    with pytest.raises(InvalidInputError, match="unknown built-in map"):
        mo.maps.path("moon")
    with pytest.raises(MapFileError, match="neither a built-in map"):
        mo.maps.resolve("moon")


def test_resolve_reads_files(tmp_path):
    x = np.linspace(0.0, 3.0, 5)
    m = mo.MagneticMap.from_grid(x, x, np.outer(x, x))
    path = m.save(tmp_path / "m.npz")
    assert np.array_equal(mo.maps.resolve(path).values, m.values)
    assert np.array_equal(mo.maps.resolve(str(path)).values, m.values)


@pytest.mark.slow
@pytest.mark.skipif(not all(_file(n).exists() for n in EXPECTED), reason="maps/*.nc not all generated yet")
def test_a_regular_install_ships_and_finds_the_maps(tmp_path):
    """Build a wheel of this checkout, check it holds maps/*.nc, install it (not editable) and load each map."""
    src = tmp_path / "src"  # build from a copy: setuptools writes build/ and *.egg-info next to the sources
    junk = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", ".*")
    for part in ("magopt", "maps"):
        shutil.copytree(REPO / part, src / part, ignore=junk)
    for f in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / f, src / f)
    out = tmp_path / "wheel"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", str(src), "-w", str(out)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
    )
    if build.returncode != 0:
        pytest.skip(f"cannot build a wheel here (no build backend?): {build.stderr[-300:]}")
    (wheel,) = out.glob("magopt-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    for n in EXPECTED:
        assert f"magopt/builtin_maps/{n}.nc" in names
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
        cwd=tmp_path,
    )
    # -S: no site processing, so the editable checkout is invisible; dependencies come from this environment
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(target), sysconfig.get_paths()["purelib"]]))
    code = (
        "import magopt, magopt.maps.catalog as mm; print(magopt.__file__); "
        "print([mm.builtin(n).shape for n in mm.names()])"
    )
    run = subprocess.run(
        [sys.executable, "-S", "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env, check=False
    )
    assert run.returncode == 0, run.stderr
    first, second = run.stdout.splitlines()
    assert first.startswith(str(target))
    assert second == str([mo.maps.builtin(n).shape for n in mo.maps.names()])
