"""Runs as files (CF netCDF, load_run, magopt plot), the online Navigator, the CLI vocabulary, the compile notice."""

import ast
import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

import magopt as mo
from magopt.cli import main
from magopt.errors import InvalidInputError, RunFileError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def lab():
    return mo.maps.builtin("lab")


@pytest.fixture(scope="module")
def run(lab):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), horizon=3)
    sensor = mo.Magnetometer(lab, sigma=100.0, every=3)  # gaps: NaN readings in the file
    return mo.simulate(prob, mo.GoalPlanner(prob), mo.ParticleFilter(lab, prob.vehicle, n=150),
                       start=(-2.0, 0.5, 0.0), steps=12, rng=7, sensor=sensor, map_name="lab")


def test_run_file_roundtrip_units_and_attrs(run, tmp_path):
    import xarray as xr

    path = run.save(tmp_path / "run.nc")
    ds = xr.load_dataset(path)
    units = {k: ds[k].attrs.get("units") for k in ("x", "theta", "cov_trace", "z", "omega", "plan_time", "entropy")}
    assert units == {"x": "m", "theta": "rad", "cov_trace": "m2", "z": "nT", "omega": "rad s-1",
                     "plan_time": "s", "entropy": "1"}
    assert all("long_name" in ds[k].attrs for k in ds.data_vars)
    assert ds["time"].attrs["units"] == "s"
    assert ds.attrs["Conventions"].startswith("CF-")
    assert ds.attrs["map"] == "lab" and ds.attrs["seed"] == 7 and ds.attrs["magopt_version"] == mo.__version__
    back = mo.load_run(path)
    np.testing.assert_array_equal(back.truth, run.truth)
    np.testing.assert_array_equal(back.estimate, run.estimate)
    np.testing.assert_array_equal(np.isnan(back.z), np.isnan(run.z))
    assert back.measured.tolist() == run.measured.tolist()
    assert back.status == run.status and back.filter_event == run.filter_event
    assert back.summary() == run.summary()
    assert dict(back.meta) == dict(run.meta)
    assert mo.Run.from_xarray(run.to_xarray()).summary() == run.summary()


def test_seed_in_meta_reproduces_an_unseeded_run(lab):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), horizon=3)

    def go(rng):
        return mo.simulate(prob, mo.GoalPlanner(prob), mo.ParticleFilter(lab, prob.vehicle, n=100),
                           start=(-2.0, 0.5, 0.0), steps=5, rng=rng)

    first = go(None)
    again = go(int(first.meta["seed"]))
    np.testing.assert_array_equal(first.truth, again.truth)


def test_load_run_rejects_missing_and_foreign_files(tmp_path):
    import xarray as xr

    with pytest.raises(RunFileError, match="does not exist"):
        mo.load_run(tmp_path / "none.nc")
    xr.Dataset({"a": ("t", np.arange(3.0))}).to_netcdf(tmp_path / "other.nc")
    with pytest.raises(RunFileError, match="not a magopt run file: missing x"):
        mo.load_run(tmp_path / "other.nc")
    (tmp_path / "junk.nc").write_text("not netcdf")
    with pytest.raises(RunFileError, match="cannot read"):
        mo.load_run(tmp_path / "junk.nc")
    with pytest.raises(InvalidInputError, match=r"\.nc"):
        mo.sim.save_run(mo.load_run, tmp_path / "run.json")  # suffix checked before anything else


def test_cli_run_out_then_plot(tmp_path, capsys):
    nc, png, fig = tmp_path / "run.nc", tmp_path / "run.png", tmp_path / "again.svg"
    code = main(["run", "--planner", "goal", "--particles", "100", "--steps", "6", "--seed", "3",
                 "--out", str(nc), "--plot", str(png)])
    assert code == 0 and nc.stat().st_size > 0 and png.stat().st_size > 5_000
    r = mo.load_run(nc)
    assert r.meta["map"] == "lab" and r.meta["seed"] == 3 and r.steps == 6
    assert main(["plot", str(nc), "--out", str(fig)]) == 0
    assert fig.read_text().lstrip().startswith("<?xml")
    capsys.readouterr()
    assert main(["plot", str(tmp_path / "missing.nc"), "--out", str(fig)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["plot", str(nc), "--out", str(tmp_path / "fig.txt")]) == 2


def test_cli_choices_and_deprecated_spellings(capsys):
    from magopt.cli.app import _parser

    with pytest.raises(SystemExit) as exc:
        _parser().parse_args(["run", "--planner", "bogus"])
    assert exc.value.code == 2 and "invalid choice" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _parser().parse_args(["run", "--metric", "det"])
    capsys.readouterr()
    args = _parser().parse_args(["demo", "--seeds", "4"])
    assert args.runs == 4 and "--seeds is deprecated" in capsys.readouterr().err
    args = _parser().parse_args(["bench", "--runs", "2"])
    assert args.runs == 2 and capsys.readouterr().err == ""
    args = _parser().parse_args(["map", "build", "s.csv", "--output", "m.nc"])
    assert args.out == "m.nc" and "use --out" in capsys.readouterr().err
    assert _parser().parse_args(["map", "build", "s.csv", "-o", "m.nc"]).out == "m.nc"


def test_map_info_json(tmp_path, capsys):
    assert main(["map", "info", "lab", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["nx"], info["ny"], info["dx_m"]) == (25, 17, 0.25) and info["heading_model"] is True
    assert main(["map", "info", "gaussian", "--json", str(tmp_path / "g.json")]) == 0
    assert json.loads((tmp_path / "g.json").read_text())["heading_model"] is False


# ------------------------------------------------------------------ the online API
class CountingFilter(mo.ParticleFilter):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.predicts, self.updates = [], 0

    def predict(self, omega, speed=None):
        self.predicts.append((omega, speed))
        super().predict(omega, speed)

    def update(self, z, heading=None):
        self.updates += 1
        super().update(z, heading)


def _nav(lab, planner=mo.GoalPlanner, n=200, goal=(2.0, 2.5)):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(speed=0.05, dt=1.0), goal=goal, horizon=3)
    flt = CountingFilter(lab, prob.vehicle, n=n)
    return mo.Navigator(prob, planner(prob), flt, start=(-2.0, 0.5, 0.0), rng=0), flt


def test_navigator_variable_dt_and_missing_readings(lab):
    nav, flt = _nav(lab)
    c = nav.step(None, 300.0, t=10.0)
    assert c.dt == 0.0 and c.fused and flt.predicts == [] and flt.updates == 1
    c = nav.step(mo.Odometry(0.05, 0.1), None, t=13.0)           # 3 s: three filter steps, exact motion
    assert c.dt == pytest.approx(3.0) and not c.fused and len(flt.predicts) == 3
    assert all(o == pytest.approx(0.1) and s == pytest.approx(0.05) for o, s in flt.predicts)
    c = nav.step((0.04, -0.2), float("nan"), t=13.4)              # 0.4 s: one step scaled to 0.4 s
    om, sp = flt.predicts[-1]
    assert len(flt.predicts) == 4 and om * 1.0 == pytest.approx(-0.2 * 0.4) and sp == pytest.approx(0.04 * 0.4)
    assert not c.fused and flt.updates == 1
    assert math.isfinite(c.omega) and c.speed == 0.05 and c.plan is not None
    with pytest.raises(InvalidInputError, match="timestamps must increase"):
        nav.step((0.05, 0.0), None, t=13.4)
    with pytest.raises(InvalidInputError, match="odometry"):
        nav.step((0.05,), None, t=14.0)
    with pytest.raises(InvalidInputError, match="speed"):
        nav.step(mo.Odometry(-1.0, 0.0), None, t=14.0)


def test_navigator_matches_the_filter_driven_by_hand(lab):
    nav, _ = _nav(lab)
    prob = nav.problem
    ref = mo.ParticleFilter(lab, prob.vehicle, n=200)
    ref.reseed(np.random.default_rng(np.random.SeedSequence(
        int(np.random.default_rng(0).integers(0, 2**63 - 1))).spawn(2)[0]))
    ref.initialize((-2.0, 0.5, 0.0))
    nav.step(None, None, t=0.0)
    for k, z in enumerate([250.0, None, 260.0]):
        c = nav.step((0.05, 0.05), z, t=float(k + 1))
        ref.predict(0.05, speed=0.05)
        if z is not None:
            ref.update(z)
        np.testing.assert_allclose(c.estimate, ref.belief.mean)


def test_navigator_stops_at_the_goal(lab):
    nav, _ = _nav(lab, goal=(-1.95, 0.5))
    c = nav.step(None, None, t=0.0)
    assert c.reached and c.speed == 0.0 and c.omega == 0.0 and c.plan is None and nav.reached


def test_navigator_rejects_bad_parts(lab):
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), horizon=3)
    pf = mo.ParticleFilter(lab, prob.vehicle, n=50)
    with pytest.raises(InvalidInputError, match="outside the map"):
        mo.Navigator(prob, mo.GoalPlanner(prob), pf, start=(50.0, 0.0, 0.0))
    with pytest.raises(InvalidInputError, match="Planner"):
        mo.Navigator(prob, object(), pf, start=(-2.0, 0.5, 0.0))
    with pytest.raises(InvalidInputError, match="Filter protocol"):
        mo.Navigator(prob, mo.GoalPlanner(prob), object(), start=(-2.0, 0.5, 0.0))


# ------------------------------------------------------------------ cold start
def test_compile_notice_once_for_magopt_kernels_only():
    import numba

    from magopt.cli._notice import MESSAGE, compile_notice

    def kernel(a):
        return a + 1

    def other(a):
        return a * 2

    kernel.__module__ = "magopt.fake_kernels"
    other.__module__ = "someone_else"
    fk, fo = numba.njit(kernel), numba.njit(other)
    err = io.StringIO()
    with compile_notice(err) as note:
        fo(1)
        assert not note.shown
        fk(1)
        fk(2.0)  # a second compile: no second line
    assert err.getvalue() == MESSAGE + "\n"
    with contextlib.redirect_stderr(io.StringIO()) as quiet:
        fk(3)  # already compiled, listener gone
    assert quiet.getvalue() == ""


def test_every_numba_kernel_is_cached():
    missing = []
    for path in (ROOT / "magopt").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in (
                    "njit", "jit") and getattr(node.func.value, "id", "") == "numba":
                if not any(k.arg == "cache" and getattr(k.value, "value", None) is True for k in node.keywords):
                    missing.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not missing, f"numba kernels without cache=True: {missing}"
