"""The ahead-of-time kernels (magopt._aot): built at install, used only when current, same numbers as the JIT.

The install (``pip install -e .``, as the README and CI do) builds ``magopt/_kernels_aot``.
A test here fails when that extension is missing or stale: after editing a kernel module,
reinstall (or run with ``MAGOPT_AOT=0``, which skips the tests that need the extension).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

from magopt import _aot
from magopt.maps import _bicubic

ROOT = Path(__file__).resolve().parents[1]
AOT_OFF = os.environ.get("MAGOPT_AOT", "1").strip() == "0"
needs_aot = pytest.mark.skipif(AOT_OFF, reason="MAGOPT_AOT=0: the ahead-of-time kernels are switched off")

# a numba compile-event listener in a fresh interpreter, then a magopt command: prints the kernels compiled
_COUNT_COMPILES = r"""
import sys
from numba.core import event
seen = []
class L(event.Listener):
    def on_start(self, ev):
        seen.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass
event.register("numba:compile", L())
from magopt.cli.app import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print("COMPILED", ",".join(seen), file=sys.stderr)
"""


def _run(args: list[str], tmp_path: Path, **env: str) -> subprocess.CompletedProcess[str]:
    cache = tmp_path / f"numba-{len(list(tmp_path.iterdir()))}"
    cache.mkdir()
    full = dict(os.environ, NUMBA_CACHE_DIR=str(cache), MPLBACKEND="Agg", **env)
    return subprocess.run([sys.executable, "-c", _COUNT_COMPILES, *args], env=full, capture_output=True,
                          text=True, check=True, cwd=tmp_path)


def _compiled(proc: subprocess.CompletedProcess[str]) -> list[str]:
    line = [x for x in proc.stderr.splitlines() if x.startswith("COMPILED")][-1]
    return [k for k in line.removeprefix("COMPILED").strip().split(",") if k]


@needs_aot
def test_the_extension_is_built_and_current() -> None:
    assert _aot.status().startswith("loaded"), (
        f"the ahead-of-time kernels are not in use: {_aot.status()} -- run `pip install -e .` again")


def test_kernel_modules_import_with_numpy_and_numba_only() -> None:
    # the build runs in pip's isolated environment, which has only the build requirements
    blocker = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in {'scipy', 'xarray', 'pandas', 'casadi', 'matplotlib', 'netCDF4', 'tqdm',\n"
        "                                  'h5py', 'pyproj', 'cvxpy', 'control', 'dask'}:\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        f"sys.argv = ['_aot.py', 'list', {str(ROOT)!r}]\n"
        "import runpy\n"
        f"runpy.run_path({str(ROOT / 'magopt' / '_aot.py')!r}, run_name='__main__')\n"
    )
    out = subprocess.run([sys.executable, "-c", blocker], capture_output=True, text=True, check=True,
                         env=dict(os.environ, MAGOPT_AOT="0")).stdout.split()
    assert {"bicubic_kernel", "move_weigh_kernel", "resample_step_kernel", "dp_pruned_neg_logdet",
            "dp_full_neg_logdet", "dp_pruned_goal", "dp_full_goal", "eer_occupied_box", "eer_diffuse_units",
            "eer_quartile_args", "eer_grid_read", "eer_unit_args", "eer_zsums_pass", "eer_close",
            "eer_hist_entropy", "eer_mean_paths", "predict_kernel"} == set(out)


@needs_aot
@pytest.mark.parametrize(("planner", "w_obs", "more"), [
    ("dp", "1.5", []), ("dp", "0", []), ("eer", "1.5", []), ("dp", "1.5", ["--preset", "hardware"]),
])
def test_a_default_run_compiles_no_kernel(tmp_path: Path, planner: str, w_obs: str, more: list[str]) -> None:
    # the exported signatures are the ones a default run calls with: an empty cache compiles nothing
    # (the hardware preset: readings every 4 steps, so the filter also predicts without weighing)
    proc = _run(["run", "--planner", planner, "--steps", "6", "--particles", "300", "--w-obs", w_obs, *more],
                tmp_path)
    assert _compiled(proc) == []
    assert "compiling kernels" not in proc.stderr


def test_without_the_extension_the_same_run_compiles(tmp_path: Path) -> None:
    proc = _run(["run", "--steps", "2", "--particles", "300"], tmp_path, MAGOPT_AOT="0")
    assert {"_kernel", "move_weigh_kernel", "resample_step_kernel", "_pruned_neg_logdet"} <= set(_compiled(proc))
    assert "compiling kernels" in proc.stderr


@needs_aot
@pytest.mark.parametrize("planner", ["dp", "eer"])
def test_compiled_ahead_and_just_in_time_give_the_same_run(tmp_path: Path, planner: str) -> None:
    runs = {}
    for aot in ("1", "0"):
        out = tmp_path / f"run{aot}.json"
        _run(["run", "--planner", planner, "--steps", "10", "--particles", "500", "--json", str(out)], tmp_path,
             MAGOPT_AOT=aot)
        runs[aot] = json.loads(out.read_text())
    for key in ("truth", "estimate", "cov_trace", "entropy", "omega"):
        np.testing.assert_array_equal(np.asarray(runs["1"][key]), np.asarray(runs["0"][key]), err_msg=key)


@needs_aot
def test_other_argument_types_compile_just_in_time_and_agree() -> None:
    # writable table arrays are not the exported (frozen) types: the dispatcher compiles them itself
    rng = np.random.default_rng(3)
    bx = np.linspace(0.0, 4.0, 6)
    by = np.linspace(0.0, 3.0, 5)
    x_lut = np.zeros(8, dtype=np.int64)
    inv_w = np.array([1.25, 4.0 / 3.0])
    capped = np.array([1, 1], dtype=np.int64)
    coef = rng.normal(size=(5, 4, 4, 4))
    px, py = rng.uniform(0.1, 3.9, 20), rng.uniform(0.1, 2.9, 20)
    outs = []
    for frozen in (True, False):
        tab = [a.copy() for a in (bx, by, x_lut, x_lut, inv_w, capped, coef)]
        for a in tab:
            a.flags.writeable = not frozen
        value, grad, hess = np.zeros(20), np.zeros((20, 2)), np.zeros((20, 2, 2))
        before = len(_bicubic._kernel.signatures)
        _bicubic._kernel(*tab, px, py, 2, value, grad, hess)
        compiled = len(_bicubic._kernel.signatures) - before
        outs.append((value, grad, hess, compiled))
    assert outs[0][3] == 0  # the frozen call ran the extension (nothing new compiled for it)
    for a, b in zip(outs[0][:3], outs[1][:3], strict=True):
        np.testing.assert_array_equal(a, b)


def test_manifest_names_what_is_stale(tmp_path: Path) -> None:
    (tmp_path / "k").mkdir()
    (tmp_path / "k" / "a.py").write_text("x = 1\n")
    (tmp_path / "b.py").write_text("y = 2\n")
    files = ["b.py", "k/a.py"]
    good = "\n".join(["magopt-aot-1", _aot.source_digest(tmp_path, files), "cpu generic", *files])
    assert _aot.check_manifest(good, tmp_path) == ""
    assert "another magopt version" in _aot.check_manifest(good.replace("aot-1", "aot-0"), tmp_path)
    (tmp_path / "b.py").write_text("y = 3\n")
    assert "sources changed" in _aot.check_manifest(good, tmp_path)
    (tmp_path / "b.py").unlink()
    assert "is gone" in _aot.check_manifest(good, tmp_path)


def test_export_rejects_bad_names() -> None:
    @numba.njit
    def f(x: float) -> float:  # pragma: no cover - compiled
        return x

    with pytest.raises(ValueError, match="not an identifier"):
        _aot.export(f, "two words", (numba.float64,))
    with pytest.raises(ValueError, match="registered twice"):
        _aot.export(f, "bicubic_kernel", (numba.float64,))


def test_a_reloaded_kernel_module_registers_again() -> None:
    # importlib.reload (e.g. IPython's autoreload) runs the export lines again with new dispatchers
    import importlib

    from magopt.estimation import resample

    before = resample.resample_step_kernel
    importlib.reload(resample)
    assert resample.resample_step_kernel is not before
    assert _aot._EXPORTS["resample_step_kernel"][0] is resample.resample_step_kernel


def test_version_says_whether_the_extension_is_used() -> None:
    out = subprocess.run([sys.executable, "-m", "magopt", "--version"], capture_output=True, text=True, check=True,
                         env=dict(os.environ, MAGOPT_AOT="0")).stdout
    assert "ahead-of-time kernels: disabled (MAGOPT_AOT=0)" in out
    if not AOT_OFF:
        assert "ahead-of-time kernels: loaded: 17 kernels" in subprocess.run(
            [sys.executable, "-m", "magopt", "--version"], capture_output=True, text=True, check=True).stdout
