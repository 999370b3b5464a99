import contextlib
import dataclasses
import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import magopt as mo
from magopt.cli import app as cli
from magopt.errors import ExperimentError, InvalidInputError
from magopt.estimation.particle_filter import ParticleFilter
from magopt.experiments import PlannerSpec, SweepConfig, runs_from_dataset, sweep
from magopt.experiments import runner as experiments
from magopt.sim.closed_loop import simulate

HAVE_DP = importlib.util.find_spec("magopt.guidance.planners.dp") is not None
PLANNERS = ("goal", "dp") if HAVE_DP else ("goal",)
# wall-clock values differ between any two executions
NONDETERMINISTIC = ["plan_time", "mean_plan_time_s"]


def tiny(**kw):
    base = dict(maps=("lab",), planners=PLANNERS, ratios=(0.0, 1.0), runs=2, particles=40, steps=6, seed=11)
    base.update(kw)
    return SweepConfig(**base)


def same_results(a, b):
    xr.testing.assert_equal(a.drop_vars(NONDETERMINISTIC), b.drop_vars(NONDETERMINISTIC))
    assert a.attrs["fingerprint"] == b.attrs["fingerprint"]


@pytest.fixture(scope="module")
def reference():
    return sweep(tiny(), workers=0, progress=False)


@pytest.fixture(scope="module")
def results_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "results.nc"
    ds = sweep(tiny(), out=out, workers=0, progress=False)
    return out, ds


# ---------------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"ratios": (0.0, -1.0)}, "ratio must be a finite number >= 0, got -1"),
        ({"ratios": (0.0, float("nan"))}, "ratio must be a finite number"),
        ({"ratios": (1.0, 1.0)}, "repeat"),
        ({"ratios": ()}, "at least one"),
        ({"runs": 0}, "runs must be an integer >= 1, got 0"),
        ({"runs": 2.5}, "runs must be an integer"),
        ({"planners": ("goal", "astar")}, "unknown planner 'astar'; available: goal, dp, nlp, eer"),
        ({"planners": ("goal", "goal")}, "labels must be unique"),
        ({"planners": ()}, "at least one"),
        ({"metric": "bogus"}, "unknown metric 'bogus'; allowed"),
        ({"particles": 0}, "particles must be an integer >= 1"),
        ({"sigma": -5.0}, "sigma"),
        ({"dt": 0.0}, "dt"),
        ({"maps": ()}, "maps"),
        ({"start_heading_deg": 30.0}, "give start"),
        ({"p0_std_heading_deg": 5.0}, "give p0_std"),
        ({"start": (1.0, 2.0, 3.0)}, "start"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_config_names_the_value(kw, match):
    with pytest.raises(InvalidInputError, match=match):
        tiny(**kw)


def test_bad_planner_options():
    with pytest.raises(InvalidInputError, match="not allowed"):
        PlannerSpec("goal", options={"max_rate_deg": object()})
    with pytest.raises(InvalidInputError, match="identifiers"):
        PlannerSpec("goal", options={"max rate": 3})
    with pytest.raises(InvalidInputError, match="label"):
        PlannerSpec("goal", label="a,b")
    # options a planner rejects fail before any run, naming the planner
    cfg = tiny(planners=(PlannerSpec("goal", "g-bad", {"max_rate_deg": -3.0}),))
    with pytest.raises(InvalidInputError, match="g-bad"):
        sweep(cfg, workers=0, progress=False)
    cfg = tiny(planners=(PlannerSpec("goal", "g-typo", {"max_rate": 3.0}),))
    with pytest.raises(InvalidInputError, match="g-typo"):
        sweep(cfg, workers=0, progress=False)
    with pytest.raises(InvalidInputError, match="neither a built-in map"):
        sweep(tiny(maps=("no/such/map.nc",)), workers=0, progress=False)
    with pytest.raises(InvalidInputError, match="outside the map"):
        sweep(tiny(start=(1e6, 0.0)), workers=0, progress=False)


def test_config_json_roundtrip_and_fingerprint():
    cfg = tiny(planners=("goal", PlannerSpec("goal", "goal-slow", {"max_rate_deg": 20})), actions_deg=(-45, 0, 45))
    again = SweepConfig.from_json(cfg.to_json())
    assert again == cfg and hash(again) == hash(cfg)
    assert again.planners[1].kwargs() == {"max_rate_deg": 20}
    # the grid axes do not change the fingerprint (a sweep can be grown); shared settings do
    assert tiny(runs=7, ratios=(0.0, 2.0), planners=("goal",)).fingerprint == tiny().fingerprint
    assert tiny(particles=41).fingerprint != tiny().fingerprint
    with pytest.raises(InvalidInputError, match="unknown sweep settings"):
        SweepConfig.from_json('{"runz": 3}')


def test_seeds_are_the_spawned_children():
    children = np.random.SeedSequence(11).spawn(5)
    for i, child in enumerate(children):
        mine = np.random.SeedSequence(11, spawn_key=(i,))
        np.testing.assert_array_equal(mine.generate_state(4), child.generate_state(4))


# ---------------------------------------------------------------------------- results
def test_sweep_runs_are_the_closed_loops_with_spawned_seeds(reference):
    ds = reference
    assert dict(ds["cov_trace"].sizes) == {"map": 1, "planner": len(PLANNERS), "ratio": 2, "run": 2, "time": 7}
    assert list(ds["planner"].values) == list(PLANNERS)
    sc = tiny().scenario("lab", 1.0)
    prob, start, settings = sc.problem(), sc.start_pose, {"p0": sc.p0}
    child = np.random.SeedSequence(11).spawn(2)[1]
    pf = ParticleFilter(prob.map, prob.vehicle, n=40, sigma=prob.sigma)
    direct = simulate(prob, mo.GoalPlanner(prob), pf, start=start, steps=6, rng=child, p0=settings["p0"])
    (got,) = runs_from_dataset(ds, "goal", 1.0, runs=[1])
    for name in ("truth", "estimate", "cov_trace", "entropy", "error", "omega", "z", "measured"):
        np.testing.assert_array_equal(getattr(got, name), getattr(direct, name), err_msg=name)
    assert got.status == direct.status and got.filter_event == direct.filter_event
    assert got.termination == direct.termination
    assert got.filter_events == dict(vars(pf.events))
    s_got, s_dir = got.summary(), direct.summary()
    for k in ("mean_cov_trace", "rmse", "entropy_reduction", "steps", "reached", "path_length"):
        assert s_got[k] == s_dir[k]
        assert float(ds[k].sel(planner="goal", ratio=1.0).isel(map=0, run=1)) == float(s_dir[k])
    # paired design: the goal planner ignores W_obs, so equal seeds give equal runs at every ratio ...
    g = ds.sel(planner="goal")
    np.testing.assert_array_equal(g["truth"].sel(ratio=0.0).values, g["truth"].sel(ratio=1.0).values)
    # ... while different seeds differ
    assert not np.array_equal(g["truth"].isel(run=0).values, g["truth"].isel(run=1).values)
    assert set(np.unique(ds["status"].values)) <= set(range(-1, 6))
    np.testing.assert_array_equal(ds["w_obs"].values, [0.0, 1.0])


ALL_PLANNERS = [n for n in ("goal", "dp", "nlp", "eer") if importlib.util.find_spec(f"magopt.guidance.planners.{n}")]


@pytest.mark.parametrize("name", ALL_PLANNERS)
def test_reused_planners_plan_like_fresh_ones(name):
    # a worker reuses one planner per cell between runs; run 1 below ran on the planner of run 0
    from magopt.guidance.planners import build_planner

    cfg = tiny(planners=(name,), ratios=(1.5,), steps=8)
    ds = sweep(cfg, workers=0, progress=False)
    sc = cfg.scenario("lab", 1.5)
    prob, start, settings = sc.problem(), sc.start_pose, {"p0": sc.p0}
    for i, child in enumerate(np.random.SeedSequence(11).spawn(2)):
        pf = ParticleFilter(prob.map, prob.vehicle, n=40, sigma=prob.sigma)
        fresh = simulate(prob, build_planner(name, prob), pf, start=start, steps=8, rng=child, p0=settings["p0"])
        (got,) = runs_from_dataset(ds, name, 1.5, runs=[i])
        np.testing.assert_array_equal(got.truth, fresh.truth)
        np.testing.assert_array_equal(got.omega, fresh.omega)
        assert got.status == fresh.status


def test_windowed_summary_equals_run_summary(reference):
    from magopt.experiments.stats import windowed_summary

    ws = windowed_summary(reference, window=3)
    for p in PLANNERS:
        for r in (0.0, 1.0):
            for i, run in enumerate(runs_from_dataset(reference, p, r)):
                s = run.summary(window=3)
                cell = ws.sel(planner=p, ratio=r).isel(map=0, run=i)
                assert float(cell["mean_cov_trace"]) == pytest.approx(s["mean_cov_trace"], rel=1e-12)
                assert float(cell["entropy_reduction"]) == pytest.approx(s["entropy_reduction"], rel=1e-12, abs=1e-12)


def test_netcdf_roundtrip(results_file, reference):
    out, ds = results_file
    with xr.open_dataset(out) as back:
        xr.testing.assert_identical(back.load(), ds)
    same_results(ds, reference)
    assert not Path(str(out) + ".parts").exists()
    cfg = SweepConfig.from_json(ds.attrs["config"])
    assert cfg == tiny()
    assert "numpy" in ds.attrs["versions"]


def test_process_pool_matches_inline(reference):
    ds = sweep(tiny(), workers=2, progress=False)
    assert ds.attrs["executor"] == "processes (2 workers)"
    same_results(ds, reference)


def test_dask_local_cluster_matches_inline(reference):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        ds = sweep(tiny(), client=client, progress=False)
    assert ds.attrs["executor"].startswith("dask")
    same_results(ds, reference)


# ---------------------------------------------------------------------------- durability
def test_failed_run_keeps_finished_runs_and_resume_completes(tmp_path, monkeypatch, reference):
    out = tmp_path / "r.nc"
    real = experiments._run_task
    calls = []

    def flaky(config, task):
        calls.append(task.key)
        if len(calls) == 4:
            raise RuntimeError("injected failure")
        return real(config, task)

    monkeypatch.setattr(experiments, "_run_task", flaky)
    with pytest.raises(ExperimentError, match=r"injected failure.*3 finished runs are kept.*resume"):
        sweep(tiny(), out=out, workers=0, chunk=1, progress=False)
    parts = sorted((tmp_path / "r.nc.parts").glob("part-*.nc"))
    assert len(parts) == 3 and not out.exists()
    assert not (tmp_path / "r.nc.parts" / "LOCK").exists()
    # parts in the way without resume
    with pytest.raises(ExperimentError, match=r"3 part files.*resume"):
        sweep(tiny(), out=out, workers=0, progress=False)
    # other shared settings refuse to mix
    with pytest.raises(ExperimentError, match="particles: 40 on disk vs 41 now"):
        sweep(tiny(particles=41), out=out, workers=0, resume=True, progress=False)
    calls.clear()
    monkeypatch.setattr(experiments, "_run_task", lambda c, t: (calls.append(t.key), real(c, t))[1])
    ds = sweep(tiny(), out=out, workers=0, resume=True, progress=False)
    assert len(calls) == tiny().grid_size - 3
    same_results(ds, reference)
    assert out.exists() and not (tmp_path / "r.nc.parts").exists()


def test_parts_are_written_after_flush_seconds_even_in_big_chunks(tmp_path, monkeypatch):
    real = experiments._run_task
    calls = []

    def flaky(config, task):
        calls.append(task.key)
        if len(calls) == 3:
            raise RuntimeError("stop")
        return real(config, task)

    monkeypatch.setattr(experiments, "_run_task", flaky)
    with pytest.raises(ExperimentError, match="stop"):
        sweep(tiny(), out=tmp_path / "r.nc", workers=0, chunk=100, flush_seconds=1e-9, progress=False)
    assert len(list((tmp_path / "r.nc.parts").glob("part-*.nc"))) == 2


def test_disk_full_while_writing_leaves_no_partial_results(tmp_path, monkeypatch, reference):
    out = tmp_path / "r.nc"
    real = xr.Dataset.to_netcdf

    def full_disk(self, path=None, *args, **kwargs):
        if Path(path).name.startswith(".r.nc."):  # the final file's temporary name
            Path(path).write_bytes(b"CDF\x01 half a file")
            raise OSError(28, "No space left on device")
        return real(self, path, *args, **kwargs)

    monkeypatch.setattr(xr.Dataset, "to_netcdf", full_disk)
    with pytest.raises(ExperimentError, match=r"No space left.*kept in.*resume"):
        sweep(tiny(), out=out, workers=0, chunk=2, progress=False)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.nc.parts"]
    assert len(list((tmp_path / "r.nc.parts").glob("part-*.nc"))) == tiny().grid_size // 2
    monkeypatch.setattr(xr.Dataset, "to_netcdf", real)
    same_results(sweep(tiny(), out=out, workers=0, resume=True, progress=False), reference)


def test_grow_a_finished_sweep(tmp_path, monkeypatch, reference):
    out = tmp_path / "grow.nc"
    sweep(tiny(ratios=(1.0,), runs=1), out=out, workers=0, progress=False)
    real = experiments._run_task
    calls = []
    monkeypatch.setattr(experiments, "_run_task", lambda c, t: (calls.append(t.key), real(c, t))[1])
    ds = sweep(tiny(), out=out, workers=0, resume=True, progress=False)
    assert len(calls) == tiny().grid_size - len(PLANNERS)
    same_results(ds, reference)


def test_killed_sweep_resumes_to_the_uninterrupted_result(tmp_path):
    cfg = tiny(planners=("goal",), runs=12, steps=20, particles=300)
    out = tmp_path / "killed.nc"
    parts = tmp_path / "killed.nc.parts"
    script = (
        "from magopt.experiments import SweepConfig, sweep\n"
        f"sweep(SweepConfig.from_json({cfg.to_json()!r}), out={str(out)!r}, workers=0, chunk=1, progress=False)\n"
    )
    cmd = [sys.executable, "-c", script]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(list(parts.glob("part-*.nc"))) < 3 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    kept = len(list(parts.glob("part-*.nc")))
    assert 3 <= kept < cfg.grid_size, "the sweep was not interrupted part-way"
    assert not out.exists()
    resumed = sweep(cfg, out=out, workers=0, resume=True, progress=False)  # the dead process's lock is stale
    same_results(resumed, sweep(cfg, workers=0, progress=False))


def test_unwritable_output_fails_before_any_run(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(experiments, "_run_task", lambda c, t: calls.append(t))
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with pytest.raises(ExperimentError, match="cannot create the output folder"):
        sweep(tiny(), out=blocker / "sub" / "r.nc", workers=0, progress=False)
    with pytest.raises(ExperimentError, match="is a folder"):
        sweep(tiny(), out=tmp_path, workers=0, progress=False)
    with pytest.raises(InvalidInputError, match=r"\.nc"):
        sweep(tiny(), out=tmp_path / "r.csv", workers=0, progress=False)

    class Tiny:
        free = 10_000

    monkeypatch.setattr(experiments.store.shutil, "disk_usage", lambda p: Tiny())
    with pytest.raises(ExperimentError, match="MB are free"):
        sweep(tiny(), out=tmp_path / "full" / "r.nc", workers=0, progress=False)
    assert not (tmp_path / "full" / "r.nc.parts").exists()
    assert calls == []


def test_sweep_argument_errors():
    with pytest.raises(InvalidInputError, match="resume"):
        sweep(tiny(), resume=True, workers=0, progress=False)
    with pytest.raises(InvalidInputError, match="workers"):
        sweep(tiny(), workers=-1, progress=False)
    with pytest.raises(InvalidInputError, match="chunk"):
        sweep(tiny(), workers=0, chunk=0, progress=False)
    with pytest.raises(InvalidInputError, match="tcp://"):
        sweep(tiny(), client="localhost", progress=False)
    with pytest.raises(InvalidInputError, match="SweepConfig"):
        sweep({"runs": 2}, workers=0, progress=False)


# ---------------------------------------------------------------------------- CLI
def test_cli_sweep_and_figures(tmp_path, capsys, results_file):
    out = tmp_path / "cli.nc"
    table = tmp_path / "runs.csv"
    argv = ["sweep", "--map", "lab", "--planners", ",".join(PLANNERS), "--ratios", "0,1", "--runs", "2",
            "--particles", "40", "--steps", "6", "--seed", "11", "--workers", "0", "--out", str(out),
            "--table", str(table)]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "mean tr(P)" in text and f"wrote {out}" in text
    with xr.open_dataset(out) as ds:
        same_results(ds.load(), results_file[1])
    assert len(table.read_text().splitlines()) == 1 + tiny().grid_size
    # resuming a finished sweep runs nothing and rewrites the same results
    assert cli.main([*argv, "--resume"]) == 0
    assert "sweep (" not in capsys.readouterr().err
    with xr.open_dataset(out) as ds:
        same_results(ds.load(), results_file[1])
    assert cli.main([*argv, "--w-obs", "1"]) == 2
    assert "--ratios" in capsys.readouterr().err
    assert cli.main(["sweep", "--planners", "astar", "--workers", "0", "--out", str(tmp_path / "x.nc")]) == 2
    assert cli.main(["sweep", "--planners", "goal", "--planner-option", "dp:horizon=3", "--workers", "0"]) == 2

    figs = tmp_path / "figs"
    assert cli.main(["figures", str(out), "--out", str(figs)]) == 0
    pngs = sorted(p.name for p in figs.glob("*.png"))
    for name in ("paths_lab_goal.png", "cov_trace_lab_goal.png", "entropy_lab_goal.png",
                 "ratio_bars_cov_trace_lab.png", "ratio_bars_entropy_reduction_lab.png"):
        assert name in pngs
        assert (figs / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    if len(PLANNERS) > 1:
        assert "paths_lab_ratio1.png" in pngs
    assert len((figs / "summary.csv").read_text().splitlines()) == 1 + tiny().grid_size
    assert (figs / "paired.csv").exists()
    assert cli.main(["figures", str(tmp_path / "missing.nc"), "--out", str(figs)]) == 2


def test_map_files_are_hashed_and_changed_maps_not_mixed(tmp_path):
    x = np.linspace(0.0, 5.0, 21)
    X, Y = np.meshgrid(x, x)
    path = tmp_path / "bump.nc"
    mo.MagneticMap.from_grid(x, x, 800.0 * np.exp(-((X - 2.5) ** 2 + (Y - 2.0) ** 2))).save(path)
    cfg = tiny(maps=(str(path),), planners=("goal",), ratios=(0.0,))
    out = tmp_path / "r.nc"
    ds = sweep(cfg, out=out, workers=0, progress=False)
    assert ds["map_source"].values[0] == str(path.resolve())
    assert len(ds["map_sha256"].values[0]) == 64
    mo.MagneticMap.from_grid(x, x, 900.0 * np.exp(-((X - 2.5) ** 2 + (Y - 2.0) ** 2))).save(path)
    with pytest.raises(ExperimentError, match="other contents of the map"):
        sweep(dataclasses.replace(cfg, runs=3), out=out, workers=0, resume=True, progress=False)


def test_filter_events_are_stored_and_read_by_name(reference):
    # every event of the one FilterEvent enum has its own code (the grid filter's "truncated" is no longer "other")
    from magopt.estimation.filtering import FilterEvent
    from magopt.experiments import records

    assert {e.name.lower() for e in FilterEvent} <= set(records.FILTER_EVENTS)
    names = records.code_names(reference["filter_event"])
    assert names[-1] == "past_end" and set(names.values()) == {"past_end", *records.FILTER_EVENTS}
    # records written with another code table (an older magopt: recovered=2, other=3) are recoded by name
    rec = records.tasks_from_grid(reference)
    old = ("none", "resampled", "recovered", "other")
    codes = {"none": 0, "resampled": 1, "recovered": 2}
    new_codes = rec["filter_event"].values
    inverse = {v: k for k, v in records.code_names(rec["filter_event"]).items()}
    legacy = np.vectorize(lambda c: -1 if c < 0 else codes[records.FILTER_EVENTS[c]])(new_codes).astype(np.int8)
    legacy_rec = rec.assign(filter_event=(rec["filter_event"].dims, legacy, {
        "flag_values": np.arange(-1, len(old), dtype=np.int8), "flag_meanings": " ".join(("past_end", *old))}))
    back = records.concat_records([legacy_rec])
    np.testing.assert_array_equal(back["filter_event"].values, new_codes)
    assert inverse["recovered"] == records.FILTER_EVENTS.index("recovered")
