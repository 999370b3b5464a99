"""Smoke test: every example script runs headless (MPLBACKEND=Agg) with small settings and writes figures."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "examples").rglob("*.py"))

#: Small-setting arguments per script (every script takes --out).
QUICK_ARGS = {
    "examples/build_map_from_survey.py": [],
    "examples/control_linearisation.py": ["--steps", "8"],
    "examples/paper/figures.py": ["--map", "lab", "--planners", "goal,dp", "--ratios", "0,1.5", "--runs", "1",
                                  "--particles", "100", "--workers", "0"],
    "examples/paper/lab_dp.py": ["--quick"],
    "examples/paper/lab_eer.py": ["--quick", "--no-depth3"],
    "examples/paper/hardware.py": ["--runs", "2", "--workers", "1"],
    "examples/paper/virtual_sweep_dp.py": ["--ratios", "0,1.5", "--steps", "60"],
    "examples/paper/virtual_sweep_eer.py": ["--ratios", "0,1.5", "--steps", "40"],
    "examples/online_loop.py": ["--planner", "goal", "--particles", "200"],
}


def test_every_example_has_smoke_settings():
    assert set(EXAMPLES) == set(QUICK_ARGS), "add the new example to QUICK_ARGS (or remove a stale entry)"


@pytest.mark.parametrize("script", EXAMPLES)
def test_example_runs_headless(script, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    env.pop("DISPLAY", None)
    out = tmp_path / "out"
    cmd = [sys.executable, str(ROOT / script), "--out", str(out), *QUICK_ARGS.get(script, [])]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, f"{script} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    figures = list(out.rglob("*.png"))
    assert figures, f"{script} wrote no PNG into --out"
    assert all(f.stat().st_size > 5_000 for f in figures)
