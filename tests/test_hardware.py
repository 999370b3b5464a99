"""The paper's hardware scenario: the Scenario preset, the adaptive magnetometer rate, Run.summary's
readings and duration, ``--preset`` on ``magopt run`` and ``magopt sweep``, and the example script."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from magopt.cli.app import main
from magopt.errors import InvalidInputError
from magopt.experiments.config import SweepConfig
from magopt.guidance.planners import GoalLimitedPlanner
from magopt.sim.scenario import PRESETS, Scenario, sensor_steps

ROOT = Path(__file__).resolve().parents[1]


def test_hardware_preset_has_the_papers_numbers():
    sc = Scenario.preset("hardware")
    assert sc.map_name == "lab"
    assert sc.vehicle.speed == 0.2 and sc.vehicle.dt == 1.0
    assert sc.actions_deg == (-10.0, 0.0, 10.0)
    assert sc.start_pose.tolist() == [-2.0, 0.5, 0.0] and sc.goal_xy.tolist() == [2.0, 2.5]
    assert sc.particles == 1000
    np.testing.assert_allclose(np.diag(sc.p0), [0.01, 0.01, math.radians(2.0) ** 2])
    mag = sc.magnetometer()
    assert (mag.every, mag.fast_every) == (4, 2)  # 0.25 Hz, 0.5 Hz where informative, at 1 s steps
    assert sc.problem().w_obs == 1.5 and sc.problem().w_goal == 1.0
    # the look-ahead spans the turning circle (2 / (omega dt) = 11.5 steps), plans end viable and at the goal
    assert sc.problem().horizon == 12 and sc.viability and sc.stop_at_goal
    assert sc.problem().turn_rate == pytest.approx(math.radians(10.0))
    assert isinstance(sc.planner("dp"), GoalLimitedPlanner)
    # overrides replace the preset's settings; the planner gets the preset's yaw rates
    sc0 = Scenario.preset("hardware", w_obs=0.0, particles=200)
    assert sc0.problem().w_obs == 0.0 and sc0.particles == 200
    assert np.allclose(np.degrees(sc0.planner("dp").actions), [-10.0, 0.0, 10.0])
    assert sc0.planner("eer").reading_every == 4  # the EER planner expects the slow reading rate
    with pytest.raises(InvalidInputError, match="preset must be one of 'hardware'"):
        Scenario.preset("turtlebot")
    assert "hardware" in PRESETS


def test_sensor_rate_must_be_a_whole_number_of_steps():
    assert sensor_steps("sensor_rate", 0.5, 1.0) == 2
    assert sensor_steps("sensor_rate", 0.25, 0.5) == 8
    with pytest.raises(InvalidInputError, match=r"0\.3 Hz is not one reading every whole number of 1 s steps"):
        sensor_steps("sensor_rate", 0.3, 1.0)
    with pytest.raises(InvalidInputError, match="sensor_rate"):
        sensor_steps("sensor_rate", 2.0, 1.0)  # faster than the step
    with pytest.raises(InvalidInputError, match="sensor_rate"):
        sensor_steps("sensor_rate", -1.0, 1.0)
    with pytest.raises(InvalidInputError, match="must be at least sensor_rate"):
        Scenario.preset("hardware", sensor_rate_high=0.125)
    with pytest.raises(InvalidInputError, match="sensor_rate"):
        Scenario.from_map("lab", sensor_rate=0.3)


def test_adaptive_rate_and_summary_readings_and_duration():
    sc = Scenario.preset("hardware", particles=300, steps=24)
    run = sc.run("dp", rng=3)
    s = run.summary()
    steps = run.steps
    assert s["duration_s"] == pytest.approx(steps * 1.0)
    assert s["readings"] == int(run.measured.sum())
    # between the slow rate (every 4 steps) and the fast one (every 2 steps), start included
    assert 1 + steps // 4 <= s["readings"] <= 1 + steps // 2
    idx = np.flatnonzero(run.measured)
    assert np.all(idx % 2 == 0)  # readings only fall on even steps
    # the fast rate was used somewhere (the lab's table is informative) and not everywhere
    fast = [k for k in idx if k % 4 == 2]
    assert fast, "the adaptive rate never raised the reading rate"
    # without the adaptive rate: exactly every 4 steps
    slow = Scenario.preset("hardware", particles=300, steps=24, sensor_rate_high=None).run("dp", rng=3)
    assert np.all(np.flatnonzero(slow.measured) % 4 == 0)
    assert slow.summary()["readings"] < s["readings"]
    # a default scenario reads every step
    plain = Scenario.from_map("lab", particles=100, steps=5).run("goal", rng=0)
    assert plain.summary()["readings"] == 6 and plain.summary()["duration_s"] == 5.0


def test_run_preset_on_the_command_line(tmp_path, capsys):
    out = tmp_path / "run.json"
    assert main(["run", "--preset", "hardware", "--steps", "12", "--particles", "200", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "dp" in text
    d = json.loads(out.read_text())
    s = d["summary"]
    assert s["duration_s"] == s["steps"] * 1.0 and 1 <= s["readings"] <= 7
    settings = d["settings"]
    assert settings["start"] == [-2.0, 0.5, 0.0] and settings["goal"] == [2.0, 2.5]
    # the speed of the preset: 0.2 m per step
    truth = np.asarray(d["truth"])
    step = np.hypot(*np.diff(truth[:, :2], axis=0).T)
    assert np.median(step) == pytest.approx(0.2, rel=0.3)


def build_parser():
    """The ``run`` and ``sweep`` subcommands on a parser of their own."""
    import argparse

    from magopt.cli.run_cmd import add_run_parser
    from magopt.cli.sweep_cmd import add_sweep_parser

    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command", required=True)
    add_run_parser(sub)
    add_sweep_parser(sub)
    return ap


def test_explicit_flags_override_the_preset():
    from magopt.cli._args import scenario_from_args

    parser = build_parser()
    args = parser.parse_args(["run", "--preset", "hardware", "--speed", "0.1", "--w-obs", "0", "--horizon", "3"])
    sc = scenario_from_args(args)
    assert sc.vehicle.speed == 0.1 and sc.problem().w_obs == 0.0 and sc.problem().horizon == 3
    assert sc.actions_deg == (-10.0, 0.0, 10.0) and sc.magnetometer().every == 4  # the rest from the preset
    plain = scenario_from_args(parser.parse_args(["run"]))
    assert plain.vehicle.speed == 0.05 and plain.magnetometer().every == 1 and plain.magnetometer().fast_every is None


def test_sweep_preset_on_the_command_line(tmp_path, capsys):
    from magopt.cli.sweep_cmd import config_from_args

    args = build_parser().parse_args(["sweep", "--preset", "hardware", "--ratios", "0,1.5", "--runs", "2"])
    cfg = config_from_args(args)
    assert cfg.speed == 0.2 and cfg.actions_deg == (-10.0, 0.0, 10.0)
    assert (cfg.sensor_rate, cfg.sensor_rate_high) == (0.25, 0.5)
    assert cfg.p0_std == (0.1, 0.1) and cfg.p0_std_heading_deg == pytest.approx(2.0)
    sc = cfg.scenario("lab", 1.5)
    assert sc.magnetometer().every == 4 and sc.magnetometer().fast_every == 2
    out = tmp_path / "hw.nc"
    code = main(["sweep", "--preset", "hardware", "--planners", "dp", "--ratios", "0", "--runs", "1",
                 "--steps", "6", "--particles", "100", "--workers", "0", "--out", str(out)])
    assert code == 0 and out.exists()
    assert "map lab" in capsys.readouterr().out


def test_sweep_config_without_rates_keeps_its_fingerprint():
    # results written before the rate fields existed resume: unset fields are left out of the fingerprint
    d = SweepConfig().to_dict()
    assert "sensor_rate" not in d and "sensor_rate_high" not in d
    assert "sensor_rate" in SweepConfig(sensor_rate=0.5).to_dict()
    assert SweepConfig.from_json(SweepConfig(sensor_rate=0.5).to_json()).sensor_rate == 0.5


def test_hardware_example_runs_headless(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    env.pop("DISPLAY", None)
    out = tmp_path / "hw"
    cmd = [sys.executable, str(ROOT / "examples" / "paper" / "hardware.py"), "--out", str(out), "--runs", "2",
           "--workers", "1"]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "hardware_paths.png").stat().st_size > 5_000
    assert (out / "hardware_trace.png").stat().st_size > 5_000
    res = json.loads((out / "hardware.json").read_text())
    for key in ("w_obs=0", "w_obs=1.5"):
        r = res[key]
        assert 0 < r["rmse_mean_m"] < 2 and r["paper_rmse_m"] in (0.32, 0.23)
        assert r["rmse_ci95_m"][0] <= r["rmse_mean_m"] <= r["rmse_ci95_m"][1]
        assert 0.25 <= r["readings_per_s"] <= 0.5 + 1e-9 + 1.0 / max(r["duration_s"], 1.0)
    assert "32 -> 23 cm" in proc.stdout


@pytest.mark.slow
@pytest.mark.parametrize("goal_term", ["route", "cost_to_go"])
def test_hardware_acceptance_over_20_paired_seeds(goal_term):
    # the paper's hardware comparison over 20 paired seeds (examples/paper/hardware.py): every run arrives and
    # none leaves the map. With the route (the default) the observability term lowers the filter's mean trace
    # of P over the common window; the position RMSE does not move (README: +0.5 cm, p = 0.69). With the cost
    # to go it lowers the RMSE (the paper: 32 -> 23 cm), as measured when the preset was chosen.
    from magopt.experiments.stats import paired_test

    runs = {}
    for w in (0.0, 1.5):
        runs[w] = [Scenario.preset("hardware", w_obs=w, goal_term=goal_term).run("dp", rng=np.random.SeedSequence(s))
                   for s in range(20)]
        assert all(r.summary()["reached"] for r in runs[w]), w
        assert not any(r.summary()["termination"] == "left_map" for r in runs[w]), w
    if goal_term == "route":
        window = min(r.steps for w in runs for r in runs[w])
        trace = {w: [float(r.summary(window=window)["mean_cov_trace"]) for r in runs[w]] for w in runs}
        t = paired_test(trace[1.5], trace[0.0])
    else:
        rmse = {w: [float(r.summary()["rmse"]) for r in runs[w]] for w in runs}
        t = paired_test(rmse[1.5], rmse[0.0])
    assert t.mean_difference < 0.0 and t.t_pvalue < 0.05, (t.mean_difference, t.t_pvalue)
