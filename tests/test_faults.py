"""Faults (issue 13): nothing lost, every stop honoured, inputs refused before work starts.

Each test reproduces one item of the issue: writes that survive a full disk or a
killed writer (a file-size limit in a subprocess, monkeypatched writers), a safe
``--resume``, Ctrl-C through CasADi (SIGINT sent to a running NLP solve), bounded
searches, the one-spike robust survey fit, and the weak answers of the command line.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import magopt as mo
from magopt import _atomic
from magopt.cli.app import exit_code, main
from magopt.errors import (
    ExperimentError,
    InvalidInputError,
    MagoptError,
    MapFileError,
    OutputFileError,
    SolverError,
    WorkBudgetError,
)
from magopt.experiments import SweepConfig, store, sweep
from magopt.experiments import runner as runner_mod

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["MPLBACKEND"] = "Agg"
    return env


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _rough_map(nx: int = 24, ny: int = 20, cell: float = 0.25, hole: bool = False) -> mo.MagneticMap:
    """A lab-scale map with sharp features (a step and narrow bumps), optionally a masked hole."""
    x = np.arange(nx) * cell - 2.0
    y = np.arange(ny) * cell + 10.0
    X, Y = np.meshgrid(x, y)
    v = (300 * np.exp(-((X - 0.4) ** 2 + (Y - 12.0) ** 2) / 0.3) - 250 * np.exp(-((X - 2.5) ** 2 + (Y - 13.5) ** 2)
         / 0.1) + 60 * np.tanh((X - 1.0) / 0.1) + 5 * np.sin(7 * X) * np.cos(5 * Y))
    mask = None
    if hole:
        mask = np.ones(v.shape, dtype=bool)
        mask[8:13, 9:15] = False
    return mo.MagneticMap(x, y, v, mask=mask)


# ============================================================================ 1. atomic writes
def test_a_failing_writer_keeps_the_old_file_and_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "keep.json"
    target.write_text("old contents")
    with pytest.raises(OutputFileError, match=r"keep\.json.*RuntimeError: disk on fire"):
        with _atomic.atomic_path(target) as tmp:
            tmp.write_text("half a file")
            raise RuntimeError("disk on fire")
    assert target.read_text() == "old contents"
    assert _listing(tmp_path) == ["keep.json"]


def test_an_interrupted_writer_reraises_keyboardinterrupt_and_keeps_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "keep.csv"
    target.write_text("a,b\n1,2\n")
    with pytest.raises(KeyboardInterrupt):
        with _atomic.atomic_open(target, "w") as fh:
            fh.write("x,y\n")
            raise KeyboardInterrupt
    assert target.read_text() == "a,b\n1,2\n"
    assert _listing(tmp_path) == ["keep.csv"]


def test_new_files_get_the_permissions_of_a_plain_open(tmp_path: Path) -> None:
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    new = _atomic.write_text(tmp_path / "new.txt", "y")
    assert stat.S_IMODE(new.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode)
    os.chmod(plain, 0o640)
    _atomic.write_text(plain, "z")  # replacing keeps the old file's mode
    assert stat.S_IMODE(plain.stat().st_mode) == 0o640


def test_check_output_refuses_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match=r"must end in \.json"):
        _atomic.check_output("--json", tmp_path / "x.txt", suffixes=(".json",))
    with pytest.raises(InvalidInputError, match="does not exist"):
        _atomic.check_output("--json", tmp_path / "missing" / "x.json", suffixes=(".json",))
    with pytest.raises(InvalidInputError, match="is a folder"):
        _atomic.check_output("--out", tmp_path)
    assert _atomic.check_output("--out", tmp_path / "new" / "deeper" / "x.nc", make_folder=True).name == "x.nc"


def test_a_killed_writer_leaves_the_old_file_whole(tmp_path: Path) -> None:
    """SIGKILL in the middle of a write: the target is the old file; a later part store clears the debris."""
    target = tmp_path / "keep.nc"
    target.write_bytes(b"old map bytes")
    script = textwrap.dedent(f"""
        import sys, time
        from magopt._atomic import atomic_open
        with atomic_open({str(target)!r}, "wb") as fh:
            fh.write(b"new" * 1000)
            fh.flush()
            print("writing", flush=True)
            time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=_env())
    assert p.stdout is not None and p.stdout.readline().strip() == "writing"
    p.kill()
    p.wait(timeout=30)
    assert target.read_bytes() == b"old map bytes"
    # a part store left by a killed sweep: its temporary files are removed when the folder is opened again
    parts = store.PartStore(tmp_path / "r.nc", {})
    parts.folder.mkdir()
    (parts.folder / ".part-000003.nc.1a2b3c4d.tmp.nc").write_bytes(b"partial")
    parts.open()
    parts.release()
    assert _listing(parts.folder) == []


_FULL_DISK = r'''
import contextlib, io, json, os, resource, signal, sys
from pathlib import Path
import numpy as np
import xarray as xr
import magopt as mo
from magopt.cli.app import main
from magopt.experiments import store, tables
from magopt import _atomic, plot

signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead of killing us
LIMIT = 4096
d = Path(sys.argv[1])
soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
results = {}

@contextlib.contextmanager
def full_disk():
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))

def case(name, old_path, write):
    old_path = Path(old_path)
    before = sorted(p.name for p in old_path.parent.iterdir())
    old = old_path.read_bytes() if old_path.exists() else None
    err = io.StringIO()
    try:
        with full_disk(), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            out = write(old_path)
        res = {"raised": None, "code": out}
    except BaseException as exc:
        res = {"raised": type(exc).__name__, "mro": [c.__name__ for c in type(exc).__mro__], "msg": str(exc)}
    res["stderr"] = err.getvalue()
    res["old_kept"] = (old_path.read_bytes() == old) if old is not None else (not old_path.exists())
    res["listing_same"] = sorted(p.name for p in old_path.parent.iterdir()) == before
    results[name] = res

rng = np.random.default_rng(0)
small = mo.MagneticMap(np.arange(6.0), np.arange(5.0), rng.normal(size=(5, 6)))
big = mo.MagneticMap(np.arange(60.0) * 0.25, np.arange(50.0) * 0.25, rng.normal(size=(50, 60)) * 100)
for suffix in (".nc", ".npz", ".csv"):
    sub = d / f"map{suffix[1:]}"
    sub.mkdir()
    small.save(sub / f"keep{suffix}")
    case(f"map{suffix}", sub / f"keep{suffix}", big.save)

ds = xr.Dataset({"v": (("a", "b"), rng.normal(size=(200, 100)))})
sub = d / "sweep"; sub.mkdir()
store.write_atomic(xr.Dataset({"v": ("a", [1.0])}), sub / "results.nc")
case("sweep final file", sub / "results.nc", lambda p: store.write_atomic(ds, p))
parts = store.PartStore(sub / "other.nc", {"fingerprint": "x"})
parts.open()
case("sweep part file", parts.folder / "part-000000.nc", lambda p: parts.write(ds))
parts.release()

sub = d / "csv"; sub.mkdir()
tables.write_csv({"a": [1], "b": [2]}, sub / "table.csv")
case("csv table", sub / "table.csv", lambda p: tables.write_csv({"a": list(range(5000)), "b": list(range(5000))}, p))

sub = d / "survey"; sub.mkdir()
from magopt.maps import survey as _survey
_survey.Survey(np.arange(4.0), np.arange(4.0), np.ones(4)).write_csv(sub / "s.csv")
big_s = _survey.Survey(rng.normal(size=3000), rng.normal(size=3000), rng.normal(size=3000))
case("survey csv", sub / "s.csv", big_s.write_csv)

sub = d / "json"; sub.mkdir()
_atomic.write_text(sub / "s.json", "{}")
case("json summary", sub / "s.json", lambda p: _atomic.write_text(p, json.dumps(list(range(5000)))))

sub = d / "fig"; sub.mkdir()
def fig():
    f = plot.pyplot().figure(figsize=(4, 4))
    f.add_subplot().imshow(rng.normal(size=(200, 200)))
    return f
plot.save(fig(), sub / "f.png")
case("figure", sub / "f.png", lambda p: plot.save(fig(), p))

sub = d / "cli_json"; sub.mkdir()
run_args = ["run", "--steps", "15", "--particles", "50", "--planner", "goal"]
main(run_args + ["--json", str(sub / "r.json")])  # warm (numba, fonts) and the old file
case("magopt run --json", sub / "r.json", lambda p: main(run_args + ["--json", str(p)]))

sub = d / "cli_diff"; sub.mkdir()
main(["map", "compare", "lab", "lab", "--diff", str(sub / "d.nc")])
case("magopt map compare --diff", sub / "d.nc", lambda p: main(["map", "compare", "lab", "gaussian", "--diff", str(p)]))
print(json.dumps(results))
'''


@pytest.fixture(scope="module")
def full_disk_results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, object]]:
    """Every writer run once against a 4 KB file-size limit (RLIMIT_FSIZE) in a subprocess."""
    d = tmp_path_factory.mktemp("fulldisk")
    p = subprocess.run([sys.executable, "-c", _FULL_DISK, str(d)], capture_output=True, text=True, env=_env(),
                       timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return dict(json.loads(p.stdout.strip().splitlines()[-1]))


_LIBRARY_WRITERS = ["map.nc", "map.npz", "map.csv", "sweep final file", "sweep part file", "csv table",
                    "json summary", "figure", "survey csv"]


@pytest.mark.parametrize("name", _LIBRARY_WRITERS)
def test_full_disk_library_writers_keep_the_old_file(full_disk_results: dict[str, dict[str, object]],
                                                     name: str) -> None:
    r = full_disk_results[name]
    assert r["raised"] is not None, f"{name}: the write past the file-size limit did not fail"
    assert "MagoptError" in r["mro"], r  # type: ignore[operator]
    msg = str(r["msg"])
    assert "\n" not in msg and ("File too large" in msg or "file-size limit (ulimit -f)" in msg), msg
    assert r["old_kept"], f"{name}: the old file was damaged or a partial file appeared"
    assert r["listing_same"], f"{name}: a temporary or partial file was left"


@pytest.mark.parametrize("name", ["magopt run --json", "magopt map compare --diff"])
def test_full_disk_cli_writers_exit_1_with_one_line(full_disk_results: dict[str, dict[str, object]],
                                                    name: str) -> None:
    r = full_disk_results[name]
    assert r["raised"] is None and r["code"] == 1, r
    err = str(r["stderr"]).strip().splitlines()
    assert len(err) == 1, err
    assert "File too large" in err[0] or "file-size limit (ulimit -f)" in err[0], err
    assert "r.json" in err[0] or "d.nc" in err[0], err
    assert r["old_kept"] and r["listing_same"], r


@pytest.mark.parametrize("suffix", [".nc", ".npz", ".csv"])
def test_a_map_writer_that_dies_half_way_keeps_the_old_map(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           suffix: str) -> None:
    import xarray as xr

    from magopt.maps import io as map_io

    target = tmp_path / f"keep{suffix}"
    _rough_map(8, 6).save(target)
    before = target.read_bytes()

    def dies(path, *a, **k):  # type: ignore[no-untyped-def]
        Path(path).write_bytes(b"half a file")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", lambda self, path, *a, **k: dies(path))
    monkeypatch.setattr(np, "savez", dies)
    monkeypatch.setattr(map_io, "_save_csv", lambda m, path: dies(path))
    with pytest.raises(MagoptError, match=rf"keep\{suffix}.*No space left on device"):
        _rough_map(30, 20).save(target)
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert _listing(tmp_path) == [target.name]


# ============================================================================ 2. a safe --resume
_TINY = {"maps": ("lab",), "particles": 40, "steps": 6}


def _cfg(planners: tuple[str, ...], ratios: tuple[float, ...], runs: int) -> SweepConfig:
    return SweepConfig(planners=planners, ratios=ratios, runs=runs, **_TINY)  # type: ignore[arg-type]


def test_resume_with_another_planner_refuses_and_keeps_the_finished_runs(tmp_path: Path) -> None:
    out = tmp_path / "X.nc"
    first = sweep(_cfg(("goal",), (0.0,), 3), out=out, workers=0, progress=False)
    before = out.read_bytes()
    with pytest.raises(InvalidInputError, match=r"drop 3 finished runs.*planners \['goal'\] are not in --planners"):
        sweep(_cfg(("dp",), (0.0,), 2), out=out, workers=0, progress=False, resume=True)
    assert out.read_bytes() == before
    assert int(first["cov_trace"].notnull().any("time").sum()) == 3


def test_resume_with_fewer_runs_refuses_and_keeps_the_parts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "X.nc"
    calls = {"n": 0}
    real = runner_mod._run_task

    def fail_late(config, task):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] > 4:
            raise SolverError("simulated failure after four runs")
        return real(config, task)

    monkeypatch.setattr(runner_mod, "_run_task", fail_late)
    with pytest.raises(ExperimentError, match="finished runs are kept"):
        sweep(_cfg(("goal",), (0.0,), 6), out=out, workers=0, chunk=1, progress=False)
    monkeypatch.undo()
    parts = sorted((tmp_path / "X.nc.parts").glob("part-*.nc"))
    assert len(parts) == 4
    with pytest.raises(InvalidInputError, match=r"runs up to 3 are beyond --runs 2"):
        sweep(_cfg(("goal",), (0.0,), 2), out=out, workers=0, progress=False, resume=True)
    assert sorted((tmp_path / "X.nc.parts").glob("part-*.nc")) == parts
    assert not out.exists()


def test_resume_extends_with_more_runs_planners_and_ratios(tmp_path: Path) -> None:
    out = tmp_path / "X.nc"
    a = sweep(_cfg(("goal",), (0.0,), 2), out=out, workers=0, progress=False)
    b = sweep(_cfg(("goal", "dp"), (0.0, 1.5), 3), out=out, workers=0, progress=False, resume=True)
    assert dict(b["cov_trace"].sizes)["run"] == 3 and list(b["planner"].values) == ["goal", "dp"]
    kept = b["cov_trace"].sel(planner="goal", ratio=0.0).isel(run=slice(0, 2))
    np.testing.assert_array_equal(kept.values, a["cov_trace"].sel(planner="goal", ratio=0.0).values)
    assert int(b["cov_trace"].notnull().any("time").sum()) == 2 * 2 * 3


def test_resume_with_other_shared_settings_names_what_changed(tmp_path: Path) -> None:
    out = tmp_path / "X.nc"
    sweep(_cfg(("goal",), (0.0,), 2), out=out, workers=0, progress=False)
    other = SweepConfig(planners=("goal",), ratios=(0.0,), runs=2, maps=("lab",), particles=60, steps=6)
    with pytest.raises(MagoptError, match=r"particles: 40 on disk vs 60 now"):
        sweep(other, out=out, workers=0, progress=False, resume=True)


# ============================================================================ 3. Ctrl-C through CasADi
def _sigint_after(cmd: list[str], ready: object, cwd: Path, timeout: float = 240) -> tuple[int, str]:
    """Start ``cmd`` with SIGINT handled as in a terminal, wait until ``ready()`` is true, send SIGINT."""
    p = subprocess.Popen(cmd, cwd=cwd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.monotonic()
    try:
        while not ready() and p.poll() is None:  # type: ignore[operator]
            if time.monotonic() - t0 > timeout:
                raise AssertionError("the process never became ready")
            time.sleep(0.05)
        assert p.poll() is None, "the process ended before it could be interrupted"
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, out


_NLP_LOOP = r'''
import sys, time
import numpy as np
import magopt as mo
from magopt.guidance.planners.nlp import IpoptOptions, NLPPlanner
prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(speed=0.05, dt=1.0), goal=(2.0, 2.5), horizon=30)
pl = NLPPlanner(prob, ipopt=IpoptOptions(max_iter=3000))
pl.plan(np.array([-2.0, 0.5, 0.0]))
open(sys.argv[1], "w").close()
t0 = time.monotonic()
n = 0
while time.monotonic() - t0 < 40:
    pl.plan(np.array([-2.0 + 0.001 * n, 0.5, 0.1 * n]))  # almost all the time is spent inside IPOPT
    n += 1
print("finished normally after", n, "plans")
'''


def test_sigint_during_ipopt_raises_keyboardinterrupt(tmp_path: Path) -> None:
    flag = tmp_path / "ready"
    code, out = _sigint_after([sys.executable, "-c", _NLP_LOOP, str(flag)], lambda: flag.exists(), tmp_path)
    assert "finished normally" not in out, out
    assert "KeyboardInterrupt" in out and code != 0, out


def test_sigint_stops_an_nlp_sweep_keeps_finished_runs_and_writes_nothing_as_complete(tmp_path: Path) -> None:
    folder = tmp_path / "a.nc.parts"
    cmd = [sys.executable, "-m", "magopt", "sweep", "--planners", "nlp", "--ratios", "1.5", "--runs", "4",
           "--horizon", "15", "--particles", "100", "--steps", "30", "--workers", "0", "--chunk", "1",
           "--out", "a.nc"]
    code, out = _sigint_after(cmd, lambda: len(list(folder.glob("part-*.nc"))) >= 1, tmp_path)
    assert code == 130, out
    assert not (tmp_path / "a.nc").exists()
    kept = sorted(folder.glob("part-*.nc"))
    assert 1 <= len(kept) < 4 and not (folder / "LOCK").exists()
    import xarray as xr

    for f in kept:  # every kept part is a complete run with no planner failure
        with xr.open_dataset(f) as ds:
            assert int(ds["planner_failures"].sum()) == 0
    assert "interrupted" in out


@pytest.mark.slow
def test_sigint_stops_magopt_run_with_the_nlp_and_writes_no_json(tmp_path: Path) -> None:
    cmd = [sys.executable, "-c", "import sys, time; from magopt.cli.app import main; "
           "import magopt.guidance.planners.nlp as n; open('started', 'w').close(); "
           "sys.exit(main(sys.argv[1:]))",
           # a long mission (the 400 m field map, ~900 steps): still planning when the signal comes
           "run", "--map", "field", "--planner", "nlp", "--horizon", "20", "--steps", "3000", "--particles", "100",
           "--json", "r.json"]
    started = tmp_path / "started"

    def running() -> bool:  # the command line started; give it time to be deep in the NLP solves
        if not started.exists():
            return False
        time.sleep(6)
        return True

    code, out = _sigint_after(cmd, running, tmp_path)
    assert code == 130, out
    assert not (tmp_path / "r.json").exists()


# ============================================================================ 4. bounded searches
def _problem(horizon: int) -> mo.GuidanceProblem:
    return mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(speed=0.05, dt=1.0), goal=(2.0, 2.5),
                              horizon=horizon)


@pytest.mark.parametrize("search", ["auto", "full", "pruned"])
def test_dp_refuses_a_search_beyond_its_budget_with_the_estimate_and_options(search: str) -> None:
    with pytest.raises(WorkBudgetError) as info:
        mo.DPPlanner(_problem(50), search=search)
    msg = str(info.value)
    assert "5^50" in msg and "8.88e+34" in msg and "nlp" in msg and "horizon <= 10" in msg
    assert isinstance(info.value, InvalidInputError)
    assert mo.DPPlanner(_problem(12), max_leaves=5**12).work_estimate == 5.0**12


def test_dp_budget_counts_belief_tracks() -> None:
    pl = mo.DPPlanner(_problem(5), belief_mode="expected", samples=16)
    assert pl.work_estimate == 5**5 * 17
    with pytest.raises(WorkBudgetError, match="with tracks"):
        mo.DPPlanner(_problem(9), belief_mode="expected", samples=16)


def test_eer_refuses_a_deep_search_beyond_its_budget() -> None:
    with pytest.raises(WorkBudgetError, match=r"depth 10 .*options: depth <= \d"):
        mo.EERPlanner(_problem(10), depth=10)
    pl = mo.EERPlanner(_problem(5), depth=1)
    assert pl.work_estimate(41 * 41) <= pl.max_work


def test_cli_run_with_a_huge_horizon_exits_2_at_once() -> None:
    t0 = time.perf_counter()
    code, _, err = _cli(["run", "--horizon", "50", "--steps", "1", "--particles", "50"])
    assert code == 2 and "work budget" in err and "nlp" in err
    assert time.perf_counter() - t0 < 60  # generous: it must not search 5^50 sequences


# ============================================================================ 5. one spike and the robust fit
def test_one_spike_does_not_break_the_robust_survey_fit() -> None:
    from magopt.maps import survey

    truth = _rough_map(17, 13)
    s = survey.synthetic_survey(truth, nodes=0.125, headings_deg=None, sigma=2.0, rng=0)
    rng = np.random.default_rng(1)
    value = s.value + 2.0 * rng.standard_t(3, size=s.value.size)  # heavy-tailed noise
    clean = survey.Survey(s.x, s.y, value)
    spiky_v = value.copy()
    spiky_v[value.size // 2] += 1e5
    spiky = survey.Survey(s.x, s.y, spiky_v)
    fa = survey.build_map(clean, cell=0.25, smoothing=1.0, holdout=False, stderr=False)
    fb = survey.build_map(spiky, cell=0.25, smoothing=1.0, holdout=False, stderr=False)
    diff = fb.map.values - fa.map.values
    # a spike 5e4 sigma high moves the robust fit by less than a quarter of the noise anywhere
    # (main before the fix: 1.6 sigma, the scale came from a least-squares pilot the spike inflated)
    assert float(np.nanmax(np.abs(diff))) < 0.25 * 2.0, float(np.nanmax(np.abs(diff)))


def test_an_absurd_survey_value_is_a_magopt_error() -> None:
    from magopt.maps import survey

    s = survey.synthetic_survey(_rough_map(12, 10), nodes=0.125, headings_deg=None, sigma=2.0, rng=0)
    v = s.value.copy()
    v[3] = 1e252
    with pytest.raises(MagoptError, match="1e\\+252"):
        survey.build_map(survey.Survey(s.x, s.y, v), cell=0.25, holdout=False, stderr=False)


# ============================================================================ exit codes
@pytest.mark.parametrize(("exc", "code"), [
    (InvalidInputError("x"), 2), (WorkBudgetError("x"), 2), (MapFileError("x"), 2),
    (OutputFileError("x"), 1), (ExperimentError("x"), 1), (SolverError("x"), 1), (OSError(28, "No space"), 1),
    (KeyboardInterrupt(), 130),
])
def test_exit_code_mapping(exc: BaseException, code: int) -> None:
    assert exit_code(exc) == code


def test_main_maps_errors_to_exit_codes(monkeypatch: pytest.MonkeyPatch) -> None:
    from magopt.cli import run_cmd

    assert _cli(["run", "--no-such-flag"])[0] == 2
    for exc, code in [(OutputFileError("cannot write /x/y.json: No space left on device"), 1),
                      (KeyboardInterrupt(), 130), (InvalidInputError("bad"), 2)]:
        def boom(args, exc=exc):  # type: ignore[no-untyped-def]
            raise exc

        monkeypatch.setattr(run_cmd, "run_run", boom)
        c, _, err = _cli(["run"])
        assert c == code
        assert len(err.strip().splitlines()) == 1


# ============================================================================ weak answers
def test_negative_p0_is_refused() -> None:
    code, _, err = _cli(["run", "--p0", "-0.1", "-0.1", "2", "--steps", "2", "--particles", "50"])
    assert code == 2 and "p0" in err


def test_one_particle_warns_in_one_line() -> None:
    code, _, err = _cli(["run", "--particles", "1", "--steps", "2", "--planner", "goal"])
    assert code == 0
    assert "magopt: warning: a particle filter of 1 particle cannot represent its own uncertainty" in err
    with pytest.warns(mo.errors.MagoptWarning):
        mo.ParticleFilter(mo.maps.builtin("lab"), mo.Unicycle(), n=1)


def test_a_huge_particle_set_is_refused_before_allocating(monkeypatch: pytest.MonkeyPatch) -> None:
    import magopt._resources as res

    monkeypatch.setattr(res, "available_memory", lambda: 2 * 10**9)
    with pytest.raises(InvalidInputError, match=r"needs about 16 GB of memory but only 2 GB"):
        mo.ParticleFilter(mo.maps.builtin("lab"), mo.Unicycle(), n=10**8)
    code, _, err = _cli(["run", "--particles", "100000000", "--steps", "2"])
    assert code == 2 and "GB of memory" in err


@pytest.mark.parametrize(("flag", "value", "words"), [
    ("--plot", "r.xyz", ".png"), ("--json", "/missing/dir/x.json", "does not exist"),
])
def test_output_paths_are_checked_before_any_work(monkeypatch: pytest.MonkeyPatch, flag: str, value: str,
                                                  words: str) -> None:
    from magopt.sim.scenario import Scenario

    def no_run(*a, **k):  # type: ignore[no-untyped-def]
        raise AssertionError("the run started before the output path was checked")

    monkeypatch.setattr(Scenario, "run", no_run)
    code, _, err = _cli(["run", "--steps", "2", "--particles", "50", flag, value])
    assert code == 2 and words in err


def test_start_or_goal_in_a_masked_hole_says_so(tmp_path: Path) -> None:
    from magopt.sim.scenario import Scenario

    m = _rough_map(hole=True)
    cx, cy = float(m.x[11]), float(m.y[10])  # inside the hole
    ok = (float(m.x[3]), float(m.y[3]))
    with pytest.raises(InvalidInputError, match=r"in a masked \(no-data\) region"):
        Scenario.from_map(m, start=(cx, cy, 0.0), goal=(float(m.x[20]), float(m.y[16])))
    with pytest.raises(InvalidInputError, match=r"goal .* in a masked \(no-data\) region"):
        Scenario.from_map(m, start=(ok[0], ok[1], 0.0), goal=(cx, cy))


def test_a_run_that_left_the_map_says_so() -> None:
    from magopt.experiments.tables import run_table

    base = {"mean_cov_trace": 0.01, "rmse": 0.1, "entropy_reduction": 0.0, "steps": 3, "path_length": 0.1,
            "mean_plan_time_s": 0.001, "planner_failures": 0}
    text = "\n".join(run_table([("dp", {**base, "reached": False, "termination": "left_map"}),
                                ("goal", {**base, "reached": True, "termination": "goal"})]))
    assert "False (left_map)" in text and "True (" not in text


def test_corrupt_map_files_are_named(tmp_path: Path) -> None:
    for suffix, kind in ((".nc", "netCDF"), (".npz", "NPZ")):
        p = tmp_path / f"broken{suffix}"
        p.write_bytes(b"\x00\x01 this is not a map" * 50)
        with pytest.raises(MapFileError, match=rf"not a valid {kind} map file: .*broken\{suffix}"):
            mo.MagneticMap.load(p)
        code, _, err = _cli(["map", "info", str(p)])
        assert code == 2 and f"not a valid {kind} map file" in err


def test_nan_csv_values_and_the_fill_flag(tmp_path: Path) -> None:
    m = _rough_map()
    p = tmp_path / "holes.csv"
    m.save(p)
    lines = p.read_text().splitlines()
    body = [i for i, ln in enumerate(lines) if ln and ln[0] not in "#x"]
    row = lines[body[1]].split(",")  # a node at the edge of the map, away from the mission
    row[2] = ""
    lines[body[1]] = ",".join(row)
    p.write_text("\n".join(lines) + "\n")
    run = ["run", "--map", str(p), "--planner", "goal", "--steps", "2", "--particles", "30"]
    code, _, err = _cli(run)
    assert code == 2 and "--fill" in err  # the hint names the flag the command has
    code, _, err = _cli([*run, "--fill", "mask"])
    assert code == 0, err
    m = mo.MagneticMap.load(p, fill="mask")
    assert int((~m.valid).sum()) == 1
    out = tmp_path / "sweep.nc"
    sweep = ["sweep", "--map", str(p), "--planners", "goal", "--ratios", "0", "--runs", "1", "--steps", "2",
             "--particles", "30", "--workers", "0", "--out", str(out)]
    code, _, err = _cli(sweep)
    assert code == 2 and "--fill" in err and not out.exists()
    code, _, err = _cli([*sweep, "--fill", "mask"])
    assert code == 0, err
    import xarray as xr

    with xr.open_dataset(out) as ds:
        assert SweepConfig.from_json(ds.attrs["config"]).fill == "mask"
    with pytest.raises(InvalidInputError, match="fill must be"):
        SweepConfig(fill="zero")
    assert "fill" not in SweepConfig().to_dict()  # unset: old results keep their fingerprint


def test_map_info_does_not_build_evaluation_tables(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "big.nc"
    _rough_map(60, 50).save(p)
    from magopt.maps import _nodes

    def no_fit(*a, **k):  # type: ignore[no-untyped-def]
        raise AssertionError("map info fitted the spline / built the evaluation tables")

    monkeypatch.setattr(_nodes, "prepare", no_fit)
    code, out, err = _cli(["map", "info", str(p)])
    assert code == 0, err
    assert "60" in out and "50" in out


def test_sweep_files_have_consistent_permissions(tmp_path: Path) -> None:
    code, _, err = _cli(["sweep", "--planners", "goal", "--ratios", "0", "--runs", "1", "--particles", "30",
                         "--steps", "4", "--workers", "0", "--out", str(tmp_path / "s.nc"),
                         "--table", str(tmp_path / "s.csv")])
    assert code == 0, err
    modes = {stat.S_IMODE((tmp_path / n).stat().st_mode) for n in ("s.nc", "s.csv")}
    plain = tmp_path / "plain"
    plain.write_text("")
    assert modes == {stat.S_IMODE(plain.stat().st_mode)}


def test_an_unreachable_scheduler_leaves_no_parts_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def unreachable(client):  # type: ignore[no-untyped-def]
        raise ExperimentError(f"cannot connect to the Dask scheduler at {client}: timed out")

    monkeypatch.setattr(runner_mod, "dask_client", unreachable)
    code, _, err = _cli(["sweep", "--planners", "goal", "--ratios", "0", "--runs", "1", "--particles", "30",
                         "--steps", "4", "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "s.nc")])
    assert code == 1 and "cannot connect" in err
    assert _listing(tmp_path) == []


def test_an_interrupt_that_a_library_turned_into_its_own_error_is_raised_as_keyboardinterrupt() -> None:
    from magopt._signals import honour_interrupts

    with pytest.raises(KeyboardInterrupt) as info:
        with honour_interrupts():
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1.0)  # the handler runs here and raises
            except KeyboardInterrupt:
                raise RuntimeError("a library's own error") from None
    assert isinstance(info.value.__cause__, RuntimeError)
    with pytest.raises(RuntimeError, match="no interrupt"):  # without an interrupt the error passes through
        with honour_interrupts():
            raise RuntimeError("no interrupt")
