"""Sweep results as data: run records, their grid cells, code tables and the final gridded Dataset.

A *record* is one finished closed-loop run, keyed by its grid cell
``(map, planner, ratio, run)``. Records travel as an ``xarray.Dataset`` with a
``task`` dimension (one entry per run) and the time series padded to a common
length ``n_time`` (NaN for floats, ``-1`` for integer codes).

Integer codes (planner status, filter event, termination) are stored with
CF ``flag_values`` / ``flag_meanings`` attributes, and read back *by name*
(:func:`code_names`): records written with another code table are recoded
when they are concatenated, so every event keeps its name.

Files (parts, atomic writes, compatibility checks) are :mod:`magopt.experiments.store`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from magopt.errors import ExperimentError, InvalidInputError
from magopt.estimation.filtering import FilterEvent
from magopt.guidance.planners.base import PlanStatus

if TYPE_CHECKING:
    import xarray

    from magopt.sim.run import Run

__all__ = [
    "FILTER_EVENTS",
    "STATUS_VALUES",
    "TERMINATIONS",
    "Grid",
    "TaskKey",
    "code_names",
    "concat_records",
    "encode_runs",
    "estimate_bytes",
    "grid_dataset",
    "record_keys",
    "tasks_from_grid",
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


def _current_codes() -> dict[str, dict[str, Any]]:
    """Return the code tables this version writes, by variable."""
    return {
        "status": _code_attrs(STATUS_VALUES),
        "filter_event": _code_attrs(FILTER_EVENTS),
        "termination": {"flag_values": np.arange(len(TERMINATIONS), dtype=np.int8),
                        "flag_meanings": " ".join(TERMINATIONS)},
    }


def code_names(var: Any) -> dict[int, str]:
    """Return the names of a coded variable's values, from its own ``flag_values`` / ``flag_meanings``.

    Parameters
    ----------
    var : xarray.DataArray
        ``status``, ``filter_event`` or ``termination`` of a record or results Dataset.

    Returns
    -------
    dict of int to str
        Code to name (``-1``: ``"past_end"``).
    """
    values = np.asarray(var.attrs.get("flag_values", []), dtype=np.int64).reshape(-1).tolist()
    names = str(var.attrs.get("flag_meanings", "")).split()
    if len(values) != len(names):
        raise ExperimentError(f"the codes of {var.name!r} are unreadable (flag_values {values}, flag_meanings {names})")
    return dict(zip(values, names, strict=True))


def _recode(ds: xarray.Dataset) -> xarray.Dataset:
    """Translate coded variables written with another code table into this version's codes, by name."""
    out = ds
    for name, attrs in _current_codes().items():
        if name not in ds:
            continue
        old = code_names(ds[name])
        new = {n: int(v) for v, n in zip(attrs["flag_values"], attrs["flag_meanings"].split(), strict=True)}
        if old == {v: n for n, v in new.items()}:
            continue
        other = new.get("other")
        lut = {}
        for code, label in old.items():
            if label not in new and other is None:
                raise ExperimentError(f"stored {name} value {label!r} is not known to this version of magopt")
            lut[code] = new.get(label, other)
        vals = ds[name].values
        recoded = np.vectorize(lambda c, lut=lut: lut[int(c)], otypes=[vals.dtype])(vals) if vals.size else vals
        out = out.assign({name: (ds[name].dims, recoded, {**ds[name].attrs, **attrs})})
    return out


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

    Codes written with another code table (an older magopt) are translated by name.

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
        q = _recode(p)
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


# ---------------------------------------------------------------------------- sizes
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


