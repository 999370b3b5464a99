import json
import os
import subprocess
import sys

import pytest

from magopt.cli.app import main


def test_map_info(capsys):
    assert main(["map", "info", "lab"]) == 0
    out = capsys.readouterr().out
    assert "25 x 17 nodes" in out and "heading      yes" in out


def test_run_goal_writes_json_and_plot(tmp_path, capsys):
    js = tmp_path / "run.json"
    png = tmp_path / "run.png"
    code = main(["run", "--map", "lab", "--planner", "goal", "--steps", "30", "--particles", "200",
                 "--seed", "1", "--json", str(js), "--plot", str(png)])
    assert code == 0
    data = json.loads(js.read_text())
    assert data["summary"]["steps"] == 30
    assert len(data["truth"]) == 31
    assert png.stat().st_size > 10_000
    assert "mean tr(P)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "--map", "nowhere.nc", "--planner", "goal"], "neither a built-in map"),
        (["run", "--map", "lab", "--planner", "goal", "--start", "50", "0", "0"], "outside the map"),
        (["run", "--map", "lab", "--planner", "goal", "--w-obs", "-1"], "w_obs"),
        (["map", "info", "missing.nc"], "neither a built-in map"),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("magopt: error:")
    assert needle in err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "--map", "lab", "--planner", "teleport"], "invalid choice: 'teleport' (choose from 'goal', 'dp'"),
        (["run", "--map", "lab", "--planner", "goal", "--metric", "magic"], "invalid choice: 'magic'"),
    ],
)
def test_unknown_planner_or_metric_is_a_usage_error_listing_the_choices(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and needle in capsys.readouterr().err


def test_python_dash_m_entry_point(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, "-m", "magopt", "map", "info", "gaussian"], capture_output=True, text=True,
                       env=env, timeout=120, check=False)
    assert p.returncode == 0, p.stderr
    assert "41 x 41 nodes" in p.stdout
