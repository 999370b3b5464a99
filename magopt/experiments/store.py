"""Durable storage of sweep results: run records, part files, the final gridded Dataset.

A *record* is one finished closed-loop run, keyed by its grid cell
``(map, planner, ratio, run)``. Records travel as an ``xarray.Dataset`` with a
``task`` dimension (one entry per run) and the time series padded to a common
length ``n_time`` (NaN for floats, ``-1`` for integer codes).

While a sweep runs, finished records are written in chunks to
``<out>.parts/part-NNNNNN.nc``; every file is written under a temporary name
and renamed into place (``os.replace`` is atomic on POSIX and Windows), so a
part on disk is always complete. The final file is the gridded Dataset with
dims ``(map, planner, ratio, run, time)``, written the same way; the parts are
removed only after it is in place.

This module is private: :mod:`magopt.experiments.runner` is its only user.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from magopt.errors import ExperimentError, InvalidInputError
from magopt.estimation.particle_filter import FilterEvent
from magopt.guidance.planners.base import PlanStatus

if TYPE_CHECKING:
    import xarray

    from magopt.sim.closed_loop import Run

__all__ = [
    "FILTER_EVENTS",
    "STATUS_VALUES",
    "TERMINATIONS",
    "Grid",
    "PartStore",
    "TaskKey",
    "check_compatible",
    "check_output",
    "concat_records",
    "encode_runs",
    "estimate_bytes",
    "grid_dataset",
    "record_keys",
    "tasks_from_grid",
    "write_atomic",
]

#: Planner status codes stored in ``status`` (index = code, ``-1`` = no step).
STATUS_VALUES: tuple[str, ...] = tuple(s.value for s in PlanStatus)
#: Filter-event codes stored in ``filter_event`` (``-1`` = no step; the last catches names not listed).
FILTER_EVENTS: tuple[str, ...] = (*(e.name.lower() for e in FilterEvent), "other")
#: Termination codes stored in ``termination``.
TERMINATIONS: tuple[str, ...] = ("goal", "steps", "left_map")

_KEYS = ("key_map", "key_planner", "key_spec", "key_ratio", "key_run")
# per-time float series (time,) and pose series (time, state)
_POSE_VARS = {"truth": "m, m, rad", "estimate": "m, m, rad"}
_TIME_VARS = {"cov_trace": "m2", "entropy": "nat", "error": "m", "z": "nT"}
_STEP_VARS = {"omega": "rad/s", "plan_time": "s"}
_SUMMARY_FLOAT = {
    "mean_cov_trace": "m2",
    "rmse": "m",
    "final_goal_distance": "m",
    "mean_plan_time_s": "s",
    "entropy_reduction": "nat",
    "path_length": "m",
    "control_effort": "rad",
}
_SUMMARY_INT = ("steps", "filter_events", "planner_failures")
_BYTES_PER_SAMPLE = 10 * 8 + 1 + 2 * 8 + 1  # floats and codes per time sample
_BYTES_PER_RUN = 40 * 8 + 400  # summaries, keys and per-record overhead


@dataclass(frozen=True)
class TaskKey:
    """The grid cell of one run.

    Parameters
    ----------
    map : str
        Map label.
    planner : str
        Planner label.
    spec : str
        JSON of the planner specification (name and options).
    ratio : float
        ``W_obs / W_goal``.
    run : int
        Run (seed) index.
    """

    map: str
    planner: str
    spec: str
    ratio: float
    run: int


@dataclass(frozen=True)
class Grid:
    """The axes of a sweep's result grid.

    Parameters
    ----------
    maps : tuple of str
        Map labels.
    planners : tuple of str
        Planner labels.
    specs : tuple of str
        JSON specification of each planner (same order).
    ratios : tuple of float
        Weight ratios.
    runs : int
        Number of runs per cell.
    """

    maps: tuple[str, ...]
    planners: tuple[str, ...]
    specs: tuple[str, ...]
    ratios: tuple[float, ...]
    runs: int

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """``(maps, planners, ratios, runs)``."""
        return (len(self.maps), len(self.planners), len(self.ratios), self.runs)

    def keys(self) -> list[TaskKey]:
        """Every cell, run index outermost (so a partial sweep covers every setting).

        Returns
        -------
        list of TaskKey
            ``prod(shape)`` keys.
        """
        return [
            TaskKey(m, p, s, r, n)
            for n in range(self.runs)
            for m in self.maps
            for p, s in zip(self.planners, self.specs, strict=True)
            for r in self.ratios
        ]

    def index(self, key: TaskKey) -> tuple[int, int, int, int] | None:
        """Grid index of a key, or ``None`` when the key is not in this grid.

        Parameters
        ----------
        key : TaskKey
            The cell.

        Returns
        -------
        tuple of int or None
            ``(map, planner, ratio, run)`` indices.
        """
        try:
            mi = self.maps.index(key.map)
            pi = self.planners.index(key.planner)
            ri = self.ratios.index(key.ratio)
        except ValueError:
            return None
        if self.specs[pi] != key.spec or not 0 <= key.run < self.runs:
            return None
        return (mi, pi, ri, key.run)


# ---------------------------------------------------------------------------- records
def _pad(a: np.ndarray, n: int, fill: float | int) -> np.ndarray:
    out = np.full((n, *a.shape[1:]), fill, dtype=a.dtype if a.dtype.kind in "iu" else float)
    out[: a.shape[0]] = a
    return out


def encode_runs(items: Sequence[tuple[TaskKey, Run]], n_time: int) -> xarray.Dataset:
    """Stack finished runs into a record Dataset with a ``task`` dimension.

    Parameters
    ----------
    items : sequence of (TaskKey, Run)
        Finished runs and their cells (at least one).
    n_time : int
        Padded length of the time axis (>= every run's ``steps + 1``).

    Returns
    -------
    xarray.Dataset
        Record variables ``key_*`` (task), pose series (task, time, state),
        series (task, time) and (task, step), summaries (task).
    """
    import xarray as xr

    if not items:
        raise InvalidInputError("encode_runs needs at least one run")
    n_step = n_time - 1
    data: dict[str, Any] = {}
    keys = [k for k, _ in items]
    runs = [r for _, r in items]
    data["key_map"] = (("task",), np.array([k.map for k in keys], dtype=object))
    data["key_planner"] = (("task",), np.array([k.planner for k in keys], dtype=object))
    data["key_spec"] = (("task",), np.array([k.spec for k in keys], dtype=object))
    data["key_ratio"] = (("task",), np.array([k.ratio for k in keys], dtype=float))
    data["key_run"] = (("task",), np.array([k.run for k in keys], dtype=np.int64))
    for name, units in _POSE_VARS.items():
        arr = np.stack([_pad(getattr(r, name), n_time, math.nan) for r in runs])
        data[name] = (("task", "time", "state"), arr, {"units": units})
    for name, units in _TIME_VARS.items():
        arr = np.stack([_pad(getattr(r, name), n_time, math.nan) for r in runs])
        data[name] = (("task", "time"), arr, {"units": units})
    data["measured"] = (
        ("task", "time"),
        np.stack([_pad(r.measured.astype(np.int8), n_time, -1) for r in runs]),
        {"flag_values": np.array([-1, 0, 1], dtype=np.int8), "flag_meanings": "past_end no_reading reading"},
    )
    for name, units in _STEP_VARS.items():
        arr = np.stack([_pad(getattr(r, name), n_step, math.nan) for r in runs])
        data[name] = (("task", "step"), arr, {"units": units})
    codes = [np.array([STATUS_VALUES.index(s) for s in r.status], dtype=np.int8) for r in runs]
    data["status"] = (("task", "step"), np.stack([_pad(c, n_step, -1) for c in codes]), _code_attrs(STATUS_VALUES))
    other = len(FILTER_EVENTS) - 1
    fcodes = [
        np.array([FILTER_EVENTS.index(e) if e in FILTER_EVENTS else other for e in r.filter_event], dtype=np.int8)
        for r in runs
    ]
    data["filter_event"] = (
        ("task", "step"), np.stack([_pad(c, n_step, -1) for c in fcodes]), _code_attrs(FILTER_EVENTS)
    )
    summaries = [r.summary() for r in runs]
    for name, units in _SUMMARY_FLOAT.items():
        data[name] = (("task",), np.array([s[name] for s in summaries], dtype=float), {"units": units})
    for name in _SUMMARY_INT:
        data[name] = (("task",), np.array([s[name] for s in summaries], dtype=np.int32))
    data["reached"] = (("task",), np.array([s["reached"] for s in summaries], dtype=np.int8))
    data["termination"] = (
        ("task",),
        np.array([TERMINATIONS.index(s["termination"]) for s in summaries], dtype=np.int8),
        {"flag_values": np.arange(len(TERMINATIONS), dtype=np.int8), "flag_meanings": " ".join(TERMINATIONS)},
    )
    events = sorted({k for r in runs for k in r.filter_events})
    for ev in events:
        data[f"filter_events_{ev}"] = (
            ("task",), np.array([int(r.filter_events.get(ev, 0)) for r in runs], dtype=np.int32)
        )
    return xr.Dataset(data)


def _code_attrs(names: Sequence[str]) -> dict[str, Any]:
    return {
        "flag_values": np.arange(-1, len(names), dtype=np.int8),
        "flag_meanings": " ".join(("past_end", *names)),
    }


def record_keys(ds: xarray.Dataset) -> list[TaskKey]:
    """Keys of a record Dataset, in task order.

    Parameters
    ----------
    ds : xarray.Dataset
        Output of :func:`encode_runs` (or a part file).

    Returns
    -------
    list of TaskKey
        One per task.
    """
    cols = [ds[k].values for k in _KEYS]
    return [
        TaskKey(str(m), str(p), str(s), float(r), int(n)) for m, p, s, r, n in zip(*cols, strict=True)
    ]


def _grid_vars(records: xarray.Dataset) -> list[str]:
    return [str(v) for v in records.data_vars if v not in _KEYS]


def _fill(dtype: np.dtype) -> float | int:
    return -1 if dtype.kind in "iu" and dtype.itemsize == 1 else (0 if dtype.kind in "iu" else math.nan)


def grid_dataset(records: xarray.Dataset, grid: Grid) -> xarray.Dataset:
    """Scatter records into the sweep grid ``(map, planner, ratio, run, ...)``.

    Records outside the grid are ignored; duplicates keep the first record.

    Parameters
    ----------
    records : xarray.Dataset
        Records (``task`` dimension) covering every cell of the grid.
    grid : Grid
        The axes.

    Returns
    -------
    xarray.Dataset
        Data variables with the grid dims in front, coordinates ``map``,
        ``planner``, ``ratio``, ``run`` (time coordinates are the caller's).

    Raises
    ------
    ExperimentError
        Some cell of the grid has no record.
    """
    import xarray as xr

    shape = grid.shape
    flat = np.full(shape, -1, dtype=np.int64)
    for t, key in enumerate(record_keys(records)):
        idx = grid.index(key)
        if idx is not None and flat[idx] < 0:
            flat[idx] = t
    missing = int(np.sum(flat < 0))
    if missing:
        raise ExperimentError(f"{missing} of {flat.size} runs of the sweep grid have no result")
    order = flat.reshape(-1)
    dims = ("map", "planner", "ratio", "run")
    out: dict[str, Any] = {}
    for name in _grid_vars(records):
        var = records[name]
        vals = var.values[order]
        out[name] = (dims + var.dims[1:], vals.reshape(shape + vals.shape[1:]), dict(var.attrs))
    coords = {
        "map": ("map", np.array(grid.maps, dtype=object)),
        "planner": ("planner", np.array(grid.planners, dtype=object)),
        "ratio": ("ratio", np.array(grid.ratios, dtype=float), {"long_name": "W_obs / W_goal"}),
        "run": ("run", np.arange(grid.runs, dtype=np.int64)),
    }
    return xr.Dataset(out, coords=coords)


def tasks_from_grid(ds: xarray.Dataset) -> xarray.Dataset:
    """Turn a gridded sweep Dataset back into records (inverse of :func:`grid_dataset`).

    Parameters
    ----------
    ds : xarray.Dataset
        A final sweep file (dims ``map, planner, ratio, run`` in front).

    Returns
    -------
    xarray.Dataset
        Records with a ``task`` dimension.
    """
    import xarray as xr

    dims = ("map", "planner", "ratio", "run")
    shape = tuple(ds.sizes[d] for d in dims)
    n = int(np.prod(shape))
    mi, pi, ri, ni = (a.reshape(-1) for a in np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"))
    specs = ds["planner_spec"].values
    data: dict[str, Any] = {
        "key_map": (("task",), ds["map"].values[mi].astype(object)),
        "key_planner": (("task",), ds["planner"].values[pi].astype(object)),
        "key_spec": (("task",), specs[pi].astype(object)),
        "key_ratio": (("task",), ds["ratio"].values[ri].astype(float)),
        "key_run": (("task",), ds["run"].values[ni].astype(np.int64)),
    }
    for name, var in ds.data_vars.items():
        if var.dims[:4] != dims:
            continue
        vals = var.values.reshape((n, *var.shape[4:]))
        data[str(name)] = (("task", *var.dims[4:]), vals, dict(var.attrs))
    return xr.Dataset(data)


def concat_records(parts: Sequence[xarray.Dataset]) -> xarray.Dataset:
    """Concatenate record Datasets along ``task`` (filter-event columns missing in some are 0).

    Parameters
    ----------
    parts : sequence of xarray.Dataset
        Record Datasets (at least one).

    Returns
    -------
    xarray.Dataset
        All records.
    """
    import xarray as xr

    names = sorted({str(v) for p in parts for v in p.data_vars if str(v).startswith("filter_events_")})
    fixed = []
    n_time = max(int(p.sizes.get("time", 0)) for p in parts)
    for p in parts:
        q = p
        for name in names:
            if name not in q:
                q = q.assign({name: (("task",), np.zeros(q.sizes["task"], dtype=np.int32))})
        if int(q.sizes["time"]) < n_time:
            q = _pad_time(q, n_time)
        fixed.append(q)
    return xr.concat(fixed, dim="task", data_vars="all", coords="minimal", compat="override", join="outer")


def _pad_time(ds: xarray.Dataset, n_time: int) -> xarray.Dataset:
    out = ds.copy()
    for name, var in ds.data_vars.items():
        for dim, n in (("time", n_time), ("step", n_time - 1)):
            if dim in var.dims:
                ax = var.dims.index(dim)
                pad = [(0, 0)] * var.ndim
                pad[ax] = (0, n - var.shape[ax])
                vals = np.pad(var.values, pad, constant_values=_fill(var.dtype))
                out[name] = (var.dims, vals, dict(var.attrs))
    return out


# ---------------------------------------------------------------------------- files
def estimate_bytes(n_runs: int, n_time: int) -> int:
    """Upper estimate of the bytes ``n_runs`` records of ``n_time`` samples take uncompressed.

    Parameters
    ----------
    n_runs : int
        Number of runs.
    n_time : int
        Samples per run (padded).

    Returns
    -------
    int
        Bytes.
    """
    return int(n_runs) * (int(n_time) * _BYTES_PER_SAMPLE + _BYTES_PER_RUN)


def _encoding(ds: xarray.Dataset) -> dict[str, dict[str, Any]]:
    enc: dict[str, dict[str, Any]] = {}
    for name, var in ds.variables.items():
        if var.dtype.kind in "fiu" and var.ndim >= 2:
            enc[str(name)] = {"zlib": True, "complevel": 1}
    return enc


def write_atomic(ds: xarray.Dataset, path: Path) -> None:
    """Write a Dataset to netCDF under a temporary name, then rename it into place.

    Parameters
    ----------
    ds : xarray.Dataset
        What to write.
    path : Path
        Final file; it appears only once complete.

    Raises
    ------
    ExperimentError
        The file could not be written (disk full, permissions); no partial
        file is left under ``path``.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=_encoding(ds))
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except Exception as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise ExperimentError(f"could not write {path}: {exc}") from exc


def check_output(out: Path, needed_bytes: int) -> None:
    """Check before a sweep that its output folder is writable and has room.

    Parameters
    ----------
    out : Path
        Final results file (its folder is created when missing).
    needed_bytes : int
        Estimated bytes the sweep will write (parts and final file).

    Raises
    ------
    ExperimentError
        The folder cannot be created or written, ``out`` is a folder, or the
        free space is below the estimate.
    """
    out = Path(out)
    if out.is_dir():
        raise ExperimentError(f"output {out} is a folder; give a file name such as {out / 'results.nc'}")
    folder = out.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExperimentError(f"cannot create the output folder {folder}: {exc.strerror or exc}") from exc
    try:
        fd, probe = tempfile.mkstemp(prefix=".magopt-probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ExperimentError(f"the output folder {folder} is not writable: {exc.strerror or exc}") from exc
    free = shutil.disk_usage(folder).free
    if free < needed_bytes:
        raise ExperimentError(
            f"the sweep needs about {needed_bytes / 1e6:.1f} MB in {folder} but only {free / 1e6:.1f} MB "
            "are free; free some space or write elsewhere"
        )


class PartStore:
    """The ``<out>.parts/`` folder of an unfinished sweep.

    Parameters
    ----------
    out : Path
        Final results file; parts live in ``out`` + ``".parts"``.
    attrs : mapping
        Attributes written into every part; ``fingerprint`` and
        ``magopt_version`` must match for a part to be resumed.
    """

    def __init__(self, out: Path, attrs: Mapping[str, Any]) -> None:
        self.out = Path(out)
        self.folder = Path(str(self.out) + ".parts")
        self.attrs = dict(attrs)
        self._next = 0
        self._locked = False

    # ------------------------------------------------------------------ folder
    def part_files(self) -> list[Path]:
        """Complete part files present, in order.

        Returns
        -------
        list of Path
            ``part-*.nc`` files (temporary files are not listed).
        """
        if not self.folder.is_dir():
            return []
        return sorted(self.folder.glob("part-*.nc"))

    def open(self) -> None:
        """Create the folder, take its lock, and clear temporary files left by a killed sweep."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ExperimentError(f"cannot create {self.folder}: {exc.strerror or exc}") from exc
        self._lock()
        for tmp in self.folder.glob(".part-*.tmp"):
            tmp.unlink(missing_ok=True)
        files = self.part_files()
        self._next = 1 + max((int(f.stem.split("-")[1]) for f in files), default=-1)

    def _lock(self) -> None:
        lock = self.folder / "LOCK"
        me = f"{socket.gethostname()} {os.getpid()}"
        for _ in range(2):
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                owner = lock.read_text().strip() if lock.exists() else ""
                host, _, pid = owner.partition(" ")
                alive = True
                if host == socket.gethostname() and pid.isdigit():
                    try:
                        os.kill(int(pid), 0)
                    except ProcessLookupError:
                        alive = False
                    except PermissionError:
                        alive = True
                if alive and owner != me:
                    raise ExperimentError(
                        f"another sweep ({owner or 'unknown process'}) is writing {self.folder}; wait for it, or "
                        f"delete {lock} if it is no longer running"
                    ) from None
                lock.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(me)
            self._locked = True
            return
        raise ExperimentError(f"could not take the lock {lock}")

    def release(self) -> None:
        """Drop the lock (the folder and its parts stay)."""
        if self._locked:
            (self.folder / "LOCK").unlink(missing_ok=True)
            self._locked = False

    def remove(self) -> None:
        """Delete the folder and every part (after the final file is in place)."""
        self.release()
        shutil.rmtree(self.folder, ignore_errors=True)

    # ------------------------------------------------------------------ parts
    def load(self) -> list[xarray.Dataset]:
        """Read every part, checking it belongs to this sweep.

        Returns
        -------
        list of xarray.Dataset
            Record Datasets, loaded in memory.

        Raises
        ------
        ExperimentError
            A part is unreadable, or was written by a sweep with other shared
            settings or another magopt version.
        """
        import xarray as xr

        out = []
        for f in self.part_files():
            try:
                with xr.open_dataset(f, engine="netcdf4") as ds:
                    part = ds.load()
            except Exception as exc:
                raise ExperimentError(f"part file {f} is unreadable ({exc}); delete it and resume") from exc
            check_compatible(part.attrs, self.attrs, f)
            out.append(part)
        return out

    def write(self, records: xarray.Dataset) -> Path:
        """Write one chunk of records as the next part file (atomically).

        Parameters
        ----------
        records : xarray.Dataset
            Records to keep.

        Returns
        -------
        Path
            The part file.
        """
        path = self.folder / f"part-{self._next:06d}.nc"
        self._next += 1
        ds = records.assign_attrs(self.attrs)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=".tmp", dir=self.folder)
        os.close(fd)
        try:
            ds.to_netcdf(tmp, engine="netcdf4", encoding=_encoding(ds))
            os.replace(tmp, path)
        except Exception as exc:
            Path(tmp).unlink(missing_ok=True)
            raise ExperimentError(f"could not write the part file {path}: {exc}") from exc
        return path


def check_compatible(found: Mapping[str, Any], expected: Mapping[str, Any], source: Path) -> None:
    """Refuse results written by a different sweep configuration or magopt version.

    Parameters
    ----------
    found : mapping
        Attributes of the file on disk.
    expected : mapping
        Attributes of this sweep (``fingerprint``, ``magopt_version``, ``shared_config``,
        ``map_digests``).
    source : Path
        The file, for the message.

    Raises
    ------
    ExperimentError
        A mismatch, naming the differing settings.
    """
    if found.get("fingerprint") != expected.get("fingerprint"):
        diff = _config_diff(str(found.get("shared_config", "{}")), str(expected.get("shared_config", "{}")))
        raise ExperimentError(
            f"{source} was written by a sweep with other settings ({diff}); use the same settings to resume, "
            "or write to another file"
        )
    try:
        mine = json.loads(str(expected.get("map_digests", "{}")))
        theirs = json.loads(str(found.get("map_digests", "{}")))
    except json.JSONDecodeError:
        mine, theirs = {}, {}
    changed = sorted(k for k in set(mine) & set(theirs) if mine[k] != theirs[k])
    if changed:
        raise ExperimentError(
            f"{source} was made with other contents of the map file(s) {changed}; results of different maps are "
            "not mixed: write to another file"
        )
    if found.get("magopt_version") != expected.get("magopt_version"):
        raise ExperimentError(
            f"{source} was written by magopt {found.get('magopt_version')}, this is {expected.get('magopt_version')};"
            " results of different versions are not mixed: write to another file"
        )


def _config_diff(a: str, b: str) -> str:
    try:
        da, db = json.loads(a), json.loads(b)
    except json.JSONDecodeError:
        return "unreadable configuration"
    keys = sorted(k for k in set(da) | set(db) if da.get(k) != db.get(k))
    return ", ".join(f"{k}: {da.get(k)!r} on disk vs {db.get(k)!r} now" for k in keys) or "fingerprint differs"
