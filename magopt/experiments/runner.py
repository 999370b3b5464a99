"""Monte-Carlo sweeps: local processes by default, Dask distributed when asked.

A sweep runs closed loops (:func:`magopt.sim.closed_loop.simulate`) over a grid of
maps x planners x weight ratios ``W_obs / W_goal`` x seeds, and returns one
``xarray.Dataset`` with dims ``(map, planner, ratio, run, time)``.

Seeds and the paired design
    Run ``i`` is seeded with ``numpy.random.SeedSequence(seed).spawn(runs)[i]``
    for *every* map, planner and ratio, and :func:`~magopt.sim.closed_loop.simulate` splits
    it into the truth, sensor, filter and planner streams. So the same run index
    draws the same truth and sensor noise under every setting (differences
    between planners are paired), and results do not depend on the executor,
    the number of workers or the order in which runs finish.

Executors
    ``workers=N`` runs on a local pool of ``N`` processes (``forkserver`` start
    method where available, else ``spawn``: CasADi and numba objects do not
    survive ``fork`` after threads started); ``workers=0`` runs in the calling
    process. A script that starts a process sweep must guard its top level
    with ``if __name__ == "__main__":`` (workers import the main module).
    ``client=`` a ``dask.distributed.Client`` or a scheduler address
    (``"tcp://host:port"``) sends the runs to a Dask cluster. Planners and
    filters are built inside the worker from the (picklable) configuration, so
    objects that do not pickle (CasADi ``Opti``) never travel; each worker
    thread keeps the planners it built for reuse in later runs of the same
    cell (:func:`~magopt.sim.closed_loop.simulate` resets and reseeds a planner at the
    start of every run, so a reused planner plans exactly as a new one).
    Prefer one thread per Dask worker (``nthreads=1``): the runs are CPU-bound Python.

Durable results
    With ``out=``, finished runs are written in chunks to ``<out>.parts/`` as
    they arrive (each part file written under a temporary name, then renamed):
    a part is written when ``chunk`` runs are buffered or ``flush_seconds``
    after the first of them finished, and on any error or interrupt, so a
    killed (``SIGKILL``) sweep loses only the runs in flight and at most
    ``flush_seconds`` of finished ones. ``resume=True`` keeps what is on disk (parts, and a
    previous final file of the same shared settings: a sweep can be *grown*
    with more runs, ratios or planners) and runs only the rest. The final file
    is written the same way and the parts are removed only once it is in
    place. The folder is checked for writability and free space before any run.
    Map files are hashed (``map_sha256``): results of a map file that changed
    are never merged with new ones.

Reading results
    :func:`~magopt.experiments.results.open_results` loads a results file,
    :func:`~magopt.experiments.results.runs_from_dataset` rebuilds
    :class:`~magopt.sim.closed_loop.Run` objects, :mod:`magopt.experiments.stats` computes
    intervals, paired tests and tables, and
    :func:`~magopt.experiments.figures.write_figures` draws the figure set (``magopt figures``).

The configuration is :class:`~magopt.experiments.config.SweepConfig`; runs
are executed by :mod:`magopt.experiments.tasks` inside the workers of
:mod:`magopt.experiments.executors`, and stored by :mod:`magopt.experiments.store`.

Examples
--------
>>> from magopt.experiments import SweepConfig, sweep
>>> cfg = SweepConfig(maps=("lab",), planners=("goal",), ratios=(0.0, 1.5), runs=2, particles=50, steps=5)
>>> cfg.grid_size, cfg.planners[0].label
(4, 'goal')
>>> ds = sweep(cfg, workers=0, progress=False)
>>> dict(ds["cov_trace"].sizes)
{'map': 1, 'planner': 1, 'ratio': 2, 'run': 2, 'time': 6}
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import json
import os
import sys
from collections.abc import Mapping, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from magopt import _validate as chk
from magopt.errors import ExperimentError, InvalidInputError, MagoptError
from magopt.experiments import records
from magopt.experiments import store as store
from magopt.experiments.config import SweepConfig
from magopt.experiments.executors import Sink, TaskFailed, dask_client, run_dask, run_inline, run_processes
from magopt.experiments.tasks import Task, cell_planner, cell_scenario
from magopt.experiments.tasks import run_task as _run_task  # looked up at call time (tests replace it)

if TYPE_CHECKING:
    import xarray

__all__ = ["sweep"]


# ---------------------------------------------------------------------------- preparation
@dataclass(frozen=True)
class _MapInfo:
    label: str
    source: str
    digest: str
    start: np.ndarray
    goal: np.ndarray
    goal_radius: float
    steps: int
    speed: float


def _map_source(label: str) -> tuple[str, str]:
    """Where workers load a map from (built-in name or absolute path), and the file's SHA-256."""
    from magopt import maps

    if label in maps.names():
        source, path = label, maps.path(label)
    else:
        path = Path(label)
        if not path.is_file():
            raise InvalidInputError(f"map {label!r} is neither a built-in map ({', '.join(maps.names())}) nor a file")
        source = str(path.resolve())
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(functools.partial(fh.read, 1 << 20), b""):
            h.update(block)
    return source, h.hexdigest()


def _prepare(config: SweepConfig) -> list[_MapInfo]:
    """Build every map's problem and every planner once, so bad settings fail before any run."""
    infos = []
    for label in config.maps:
        source, digest = _map_source(label)
        sc = cell_scenario(config, source, digest, config.ratios[0])
        for spec in config.planners:
            try:
                cell_planner(spec, sc)
            except ModuleNotFoundError as exc:
                raise InvalidInputError(
                    f"planner {spec.name!r} is not available in this installation ({exc.name} is missing)"
                ) from exc
            except (TypeError, InvalidInputError) as exc:
                raise InvalidInputError(f"planner {spec.label!r} with options {spec.kwargs()}: {exc}") from exc
        radius = float(sc.problem().goal_radius)  # type: ignore[arg-type]
        infos.append(_MapInfo(label, source, digest, sc.start_pose, sc.goal_xy, radius, sc.max_steps,
                              float(sc.vehicle.speed)))
    return infos


def _grid(config: SweepConfig) -> records.Grid:
    return records.Grid(
        maps=config.maps,
        planners=tuple(str(s.label) for s in config.planners),
        specs=tuple(s.to_json() for s in config.planners),
        ratios=config.ratios,
        runs=config.runs,
    )


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": sys.version.split()[0]}
    for pkg in ("magopt", "numpy", "scipy", "casadi", "numba", "xarray", "netCDF4", "dask", "distributed"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _part_attrs(config: SweepConfig, infos: Sequence[_MapInfo]) -> dict[str, Any]:
    from magopt import __version__

    return {
        "fingerprint": config.fingerprint,
        "shared_config": json.dumps(config.shared_settings(), sort_keys=True),
        "magopt_version": __version__,
        "map_digests": json.dumps({i.label: i.digest for i in infos}, sort_keys=True),
    }


# ---------------------------------------------------------------------------- the sweep
def _records_on_disk(out: Path, parts: store.PartStore, expected: Mapping[str, Any]) -> list[xarray.Dataset]:
    import xarray as xr

    found = parts.load()
    if out.is_file():
        try:
            with xr.open_dataset(out, engine="netcdf4") as ds:
                final = ds.load()
        except Exception as exc:
            raise ExperimentError(f"cannot read the existing results {out} to resume: {exc}") from exc
        if "planner_spec" not in final or "fingerprint" not in final.attrs:
            raise ExperimentError(f"{out} is not a magopt sweep file; cannot resume from it")
        store.check_compatible(final.attrs, expected, out)
        found.insert(0, records.tasks_from_grid(final))
    return found


def _assemble(config: SweepConfig, infos: Sequence[_MapInfo], found: Sequence[xarray.Dataset],
              n_time: int, executor: str) -> xarray.Dataset:
    from magopt import __version__

    grid = _grid(config)
    ds = records.grid_dataset(records.concat_records(list(found)), grid)
    dt = config.dt
    ds = ds.assign_coords(
        time=("time", np.arange(n_time) * dt, {"units": "s"}),
        step=("step", np.arange(n_time - 1) * dt, {"units": "s", "long_name": "time of the control"}),
        state=("state", np.array(["x", "y", "theta"], dtype=object)),
        xy=("xy", np.array(["x", "y"], dtype=object)),
    )
    ds["start"] = (("map", "state"), np.stack([i.start for i in infos]), {"units": "m, m, rad"})
    ds["goal"] = (("map", "xy"), np.stack([i.goal for i in infos]), {"units": "m"})
    ds["goal_radius"] = (("map",), np.array([i.goal_radius for i in infos]), {"units": "m"})
    ds["max_steps"] = (("map",), np.array([i.steps for i in infos], dtype=np.int32))
    ds["speed"] = (("map",), np.array([i.speed for i in infos]), {"units": "m/s"})
    ds["map_source"] = (("map",), np.array([i.source for i in infos], dtype=object))
    ds["map_sha256"] = (("map",), np.array([i.digest for i in infos], dtype=object))
    ds["planner_name"] = (("planner",), np.array([s.name for s in config.planners], dtype=object))
    ds["planner_spec"] = (("planner",), np.array(grid.specs, dtype=object))
    ds["w_obs"] = (("ratio",), np.array(config.ratios) * config.w_goal, {"units": "1"})
    ds.attrs = {
        "title": "magopt Monte-Carlo sweep",
        "config": config.to_json(),
        **_part_attrs(config, infos),
        "versions": json.dumps(_versions(), sort_keys=True),
        "seed": config.seed,
        "seeding": f"run i uses numpy.random.SeedSequence({config.seed}).spawn(runs)[i] for every map, planner "
                   "and ratio (paired design)",
        "dt": dt,
        "w_goal": config.w_goal,
        "executor": executor,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "magopt": __version__,
    }
    return ds


def sweep(
    config: SweepConfig,
    out: str | os.PathLike[str] | None = None,
    *,
    workers: int | None = None,
    client: Any = None,
    resume: bool = False,
    chunk: int = 16,
    flush_seconds: float = 10.0,
    progress: bool = True,
) -> xarray.Dataset:
    """Run a Monte-Carlo sweep and return (and optionally write) its results.

    Parameters
    ----------
    config : SweepConfig
        The grid and shared settings.
    out : str or PathLike, optional
        Final netCDF file (``.nc``). Finished runs are kept in ``<out>.parts/``
        while the sweep runs. ``None`` keeps results in memory only.
    workers : int, optional
        Local worker processes; default the number of CPUs; ``0`` runs in the
        calling process. Ignored with ``client``.
    client : dask.distributed.Client or str, optional
        Run on a Dask cluster: a client, or a scheduler address ``tcp://host:port``.
    resume : bool
        Keep the runs already in ``<out>.parts/`` (and in ``out``, when it was
        written with the same shared settings) and run only the missing ones.
    chunk : int
        Finished runs per part file (>= 1).
    flush_seconds : float
        Write a part at the latest this long after its first run finished (> 0).
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    xarray.Dataset
        Dims ``(map, planner, ratio, run, time)`` (plus ``step`` for controls,
        ``state``, ``xy``). Per step: ``truth``, ``estimate`` (m, m, rad),
        ``cov_trace`` (m^2), ``entropy`` (nat), ``error`` (m), ``z`` (nT),
        ``measured``; per control: ``omega`` (rad/s), ``plan_time`` (s),
        ``status`` and ``filter_event`` (codes, see ``flag_meanings``) — padded with NaN (``-1``
        for codes) past each run's end. Per run: the fields of
        :meth:`magopt.sim.closed_loop.Run.summary` and ``filter_events_*``. Per map:
        ``start``, ``goal``, ``goal_radius``, ``max_steps``, ``speed``. Attrs:
        ``config`` (JSON, see :meth:`SweepConfig.from_json`), ``versions``,
        ``seeding``, ``executor``, ``created``.

    Raises
    ------
    InvalidInputError
        Bad arguments, an unknown map or planner, or options a planner rejects.
    ExperimentError
        The output cannot be written (checked before any run where possible),
        parts of another sweep are in the way, or a run failed (the finished
        runs are kept; resume after fixing the cause).
    """
    if not isinstance(config, SweepConfig):
        raise InvalidInputError(f"config must be a SweepConfig, got {type(config).__name__}")
    chunk = chk.integer("chunk", chunk, 1)
    flush = chk.positive("flush_seconds", flush_seconds)
    if client is None:
        workers = (os.cpu_count() or 1) if workers is None else chk.integer("workers", workers, 0)
    if resume and out is None:
        raise InvalidInputError("resume=True needs out= (the file whose parts are resumed)")
    out_path = None if out is None else Path(out)
    if out_path is not None and out_path.is_dir():
        raise ExperimentError(f"output {out_path} is a folder; give a file name such as {out_path / 'results.nc'}")
    if out_path is not None and out_path.suffix != ".nc":
        raise InvalidInputError(f"out must be a netCDF file name ending in .nc, got {str(out_path)!r}")

    infos = _prepare(config)
    n_time = max(i.steps for i in infos) + 1
    grid = _grid(config)
    attrs = _part_attrs(config, infos)
    parts = None
    existing: list[xarray.Dataset] = []
    if out_path is not None:
        parts = store.PartStore(out_path, attrs)
        if not resume and parts.part_files():
            raise ExperimentError(
                f"{parts.folder} holds {len(parts.part_files())} part files of an unfinished sweep; resume it "
                "(resume=True, --resume) or delete the folder"
            )
        if resume:
            existing = _records_on_disk(out_path, parts, attrs)
    on_disk = {k for rec in existing for k in records.record_keys(rec)}
    done = {k for k in on_disk if grid.index(k) is not None}
    if len(on_disk) > len(done):  # a resume never drops a finished run
        raise InvalidInputError(_dropped_message(sorted(on_disk - done, key=repr), grid, Path(str(out))))
    by_label = {i.label: i for i in infos}
    specs = {str(s.label): s for s in config.planners}
    todo = [Task(k, by_label[k.map].source, by_label[k.map].digest, specs[k.planner])
            for k in grid.keys() if k not in done]
    cl, own = None, False
    if client is not None and todo:  # connect before any folder is made: an unreachable scheduler leaves nothing
        cl, own = dask_client(client)
    if out_path is not None and parts is not None:
        try:
            store.check_output(out_path, records.estimate_bytes(len(todo) + config.grid_size, n_time) + 1_000_000)
            parts.open()
        except BaseException:
            if own and cl is not None:
                cl.close()
            raise

    if client is not None:
        executor = "dask"
    elif workers == 0 or not todo:
        executor = "inline"
    else:
        workers = min(int(workers), len(todo))  # type: ignore[arg-type]
        executor = f"processes ({workers} workers)"
    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), desc=f"sweep ({executor})", unit="run", smoothing=0.05)
    sink = Sink(parts, n_time, chunk, flush, bar)
    try:
        if cl is not None:
            executor = f"dask ({getattr(cl.scheduler, 'address', 'cluster')})"
            try:
                run_dask(_run_task, config, todo, sink, cl)
            finally:
                if own:
                    cl.close()
        elif client is not None:
            executor = "dask (nothing left to run)"
        elif executor == "inline":
            run_inline(_run_task, config, todo, sink)
        else:
            run_processes(_run_task, config, todo, sink, int(workers))  # type: ignore[arg-type]
    except TaskFailed as fail:
        _save_on_error(sink, parts)
        where = f"{sink.kept} finished runs are kept in {parts.folder}" if parts else "no results were kept (no out)"
        k = fail.key
        hint = ""
        if isinstance(fail.exc, BrokenProcessPool):
            hint = (" (a worker process died: out of memory, killed, or a script without an "
                    "'if __name__ == \"__main__\":' guard)")
        raise ExperimentError(
            f"run {k.run} of planner {k.planner!r}, ratio {k.ratio:g}, map {k.map!r} failed: "
            f"{type(fail.exc).__name__}: {fail.exc}{hint}; {where}; fix the cause and resume"
        ) from fail.exc
    except BaseException:
        _save_on_error(sink, parts)
        if parts is not None and sink.kept + len(existing):
            print(f"magopt sweep: stopped; finished runs are kept in {parts.folder}: resume to continue",
                  file=sys.stderr)
        raise
    finally:
        if bar is not None:
            bar.close()
    sink.flush()

    found = existing + sink.records
    if not found:  # pragma: no cover - a grid always has cells
        raise ExperimentError("the sweep produced no runs")
    ds = _assemble(config, infos, found, n_time, executor)
    if out_path is not None and parts is not None:
        try:
            store.write_atomic(ds, out_path)
        except ExperimentError as exc:
            parts.release()
            raise ExperimentError(f"{exc}; the finished runs are kept in {parts.folder}: resume to retry") from exc
        parts.remove()
    return ds


def _save_on_error(sink: Sink, parts: store.PartStore | None) -> None:
    try:
        sink.flush()
    except MagoptError as exc:
        print(f"magopt sweep: {exc}", file=sys.stderr)
    finally:
        if parts is not None:
            parts.release_if_empty()


def _dropped_message(dropped: Sequence[records.TaskKey], grid: records.Grid, out: Path) -> str:
    """Describe what a resume would drop: the finished runs on disk that this sweep's grid leaves out."""
    why = []
    maps = sorted({k.map for k in dropped if k.map not in grid.maps})
    if maps:
        why.append(f"maps {maps} are not in this sweep")
    planners = sorted({k.planner for k in dropped if k.planner not in grid.planners})
    if planners:
        why.append(f"planners {planners} are not in --planners")
    changed = sorted({k.planner for k in dropped if k.planner in grid.planners
                      and grid.specs[grid.planners.index(k.planner)] != k.spec})
    if changed:
        why.append(f"planners {changed} have other options than on disk")
    ratios = sorted({k.ratio for k in dropped if k.ratio not in grid.ratios})
    if ratios:
        why.append(f"ratios {[float(r) for r in ratios]} are not in --ratios")
    top = max((k.run for k in dropped), default=-1)
    if top >= grid.runs:
        why.append(f"runs up to {top} are beyond --runs {grid.runs}")
    return (
        f"resuming would drop {len(dropped)} finished runs kept for {out}: {'; '.join(why) or 'the grid changed'}. "
        "A resume never deletes finished runs: include them (a resume may add runs, planners, ratios and maps), "
        "or write to another --out"
    )
