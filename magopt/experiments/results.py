"""Reading sweep results: :func:`open_results` loads a results file, :func:`runs_from_dataset` rebuilds its runs.

:mod:`magopt.experiments.stats` computes intervals, paired tests and tables
from the same Dataset, and :func:`magopt.experiments.figures.write_figures`
draws its figure set (``magopt figures``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from magopt.errors import InvalidInputError
from magopt.experiments import records
from magopt.sim.run import Run

if TYPE_CHECKING:
    import xarray

__all__ = ["open_results", "runs_from_dataset"]


def open_results(path: str | os.PathLike[str]) -> xarray.Dataset:
    """Load a sweep results file into memory.

    Parameters
    ----------
    path : str or PathLike
        File written by :func:`sweep`.

    Returns
    -------
    xarray.Dataset
        The results.
    """
    import xarray as xr

    p = Path(path)
    if not p.is_file():
        raise InvalidInputError(f"results file {p} does not exist")  # bad input: exit 2
    try:
        with xr.open_dataset(p, engine="netcdf4") as ds:
            out = ds.load()
    except Exception as exc:
        raise InvalidInputError(f"not a valid netCDF results file: {p} ({' '.join(str(exc).split())[:200]})") from exc
    if "planner_spec" not in out or "cov_trace" not in out:
        raise InvalidInputError(f"{p} is not a magopt sweep results file (no planner_spec/cov_trace variables)")
    return out


def runs_from_dataset(
    ds: xarray.Dataset, planner: str, ratio: float, map: str | None = None, runs: Iterable[int] | None = None
) -> list[Run]:
    """Rebuild :class:`~magopt.sim.closed_loop.Run` records from sweep results (padding removed).

    Parameters
    ----------
    ds : xarray.Dataset
        Sweep results.
    planner : str
        Planner label.
    ratio : float
        Weight ratio.
    map : str, optional
        Map label; may be omitted when the results hold one map.
    runs : iterable of int, optional
        Run indices; default all.

    Returns
    -------
    list of Run
        One per run index, as :func:`~magopt.sim.closed_loop.simulate` returned it
        (``filter_events`` from the ``filter_events_*`` variables).
    """
    maps_ = [str(m) for m in ds["map"].values]
    if map is None:
        if len(maps_) != 1:
            raise InvalidInputError(f"the results hold several maps {maps_}; pass map=")
        map = maps_[0]
    for name, val, allowed in (("map", map, maps_), ("planner", planner, [str(p) for p in ds["planner"].values]),
                               ("ratio", ratio, [float(r) for r in ds["ratio"].values])):
        if val not in allowed:
            raise InvalidInputError(f"{name} {val!r} is not in the results; available: {allowed}")
    cell = ds.sel(map=map, planner=planner, ratio=ratio)
    idx = list(range(ds.sizes["run"])) if runs is None else [int(i) for i in runs]
    events = [str(v) for v in ds.data_vars if str(v).startswith("filter_events_")]
    meta_base = {
        "planner": str(cell["planner_name"].values), "w_goal": float(ds.attrs.get("w_goal", 1.0)),
        "w_obs": float(cell["w_obs"].values),
    }
    cfg = json.loads(ds.attrs["config"]) if "config" in ds.attrs else {}
    for k in ("horizon", "metric", "sigma"):
        if k in cfg:
            meta_base[k] = cfg[k]
    status_names = records.code_names(ds["status"])
    event_names = records.code_names(ds["filter_event"])
    termination_names = records.code_names(ds["termination"])
    out = []
    for i in idx:
        r = cell.isel(run=i)
        steps = int(r["steps"].values)
        n = steps + 1
        out.append(Run(
            truth=r["truth"].values[:n].copy(),
            estimate=r["estimate"].values[:n].copy(),
            cov_trace=r["cov_trace"].values[:n].copy(),
            entropy=r["entropy"].values[:n].copy(),
            error=r["error"].values[:n].copy(),
            omega=r["omega"].values[:steps].copy(),
            plan_time=r["plan_time"].values[:steps].copy(),
            status=tuple(status_names[int(c)] for c in r["status"].values[:steps]),
            filter_event=tuple(event_names[int(c)] for c in r["filter_event"].values[:steps]),
            measured=r["measured"].values[:n] == 1,
            z=r["z"].values[:n].copy(),
            goal=np.asarray(cell["goal"].values, dtype=float),
            goal_radius=float(cell["goal_radius"].values),
            reached=bool(r["reached"].values),
            termination=termination_names[int(r["termination"].values)],
            filter_events={e.removeprefix("filter_events_"): int(r[e].values) for e in events},
            dt=float(ds.attrs.get("dt", 1.0)),
            meta=dict(meta_base),
        ))
    return out
