"""One run of a sweep, as a worker executes it: scenario, planner and closed loop.

Everything is built inside the worker from the (picklable) configuration, so
objects that do not pickle (CasADi ``Opti``) never travel. Each worker process
keeps the scenario of every (map, ratio) cell it met, and each worker thread
the planners it built, for reuse in later runs of the same cell
(:func:`~magopt.sim.closed_loop.simulate` resets and reseeds a planner at the
start of every run, so a reused planner plans exactly as a new one).
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from magopt.experiments import records

if TYPE_CHECKING:
    from magopt.experiments.config import PlannerSpec, SweepConfig
    from magopt.guidance.planners.base import Planner
    from magopt.sim.run import Run
    from magopt.sim.scenario import Scenario

__all__ = ["Task", "cell_planner", "cell_scenario", "run_task", "warm_worker"]


@dataclass(frozen=True)
class Task:
    """One run to do.

    Parameters
    ----------
    key : TaskKey
        Its grid cell and run index.
    source : str
        Built-in map name or absolute path of the map file.
    digest : str
        SHA-256 of the map file (keys the per-process scenario cache).
    spec : PlannerSpec
        The planner setting.
    """

    key: records.TaskKey
    source: str
    digest: str
    spec: PlannerSpec


@functools.lru_cache(maxsize=64)
def cell_scenario(config: SweepConfig, source: str, digest: str, ratio: float) -> Scenario:
    """Return the scenario of one (map, ratio) cell; cached per process (all immutable).

    ``digest`` (the map file's hash) is part of the key so that a long-lived
    worker never reuses a map file that changed on disk.

    Parameters
    ----------
    config : SweepConfig
        The sweep.
    source : str
        Built-in map name or map file.
    digest : str
        SHA-256 of the map file.
    ratio : float
        ``W_obs / W_goal``.

    Returns
    -------
    Scenario
        :meth:`SweepConfig.scenario` of the cell.
    """
    return config.scenario(source, ratio)


def cell_planner(spec: PlannerSpec, scenario: Scenario) -> Planner:
    """Build the planner of a setting on a cell's scenario.

    Parameters
    ----------
    spec : PlannerSpec
        Name and options (an ``actions_deg`` option overrides the sweep's).
    scenario : Scenario
        The cell.

    Returns
    -------
    Planner
        A new planner.
    """
    return scenario.planner(spec.name, **spec.kwargs())


_PLANNERS = threading.local()  # per worker thread: planners reused between runs (simulate() resets them)
_PLANNER_CACHE_SIZE = 8


def _cached_planner(config: SweepConfig, task: Task, scenario: Scenario) -> Any:
    """Return the planner of this cell, built once per worker thread (building an NLP costs ~0.5 s)."""
    cache: dict[Any, Any] = getattr(_PLANNERS, "cache", None) or {}
    _PLANNERS.cache = cache
    key = (config, task.source, task.digest, task.key.ratio, task.spec)
    planner = cache.pop(key, None)
    if planner is None:
        planner = cell_planner(task.spec, scenario)
    cache[key] = planner  # most recently used last
    while len(cache) > _PLANNER_CACHE_SIZE:
        cache.pop(next(iter(cache)))
    return planner


def run_task(config: SweepConfig, task: Task) -> Run:
    """Build everything inside the worker and run one closed loop.

    Run ``i`` is seeded with ``SeedSequence(config.seed, spawn_key=(i,))``,
    i.e. ``SeedSequence(seed).spawn(runs)[i]``, under every setting (paired design).

    Parameters
    ----------
    config : SweepConfig
        The sweep.
    task : Task
        The run.

    Returns
    -------
    Run
        The closed loop's record.
    """
    sc = cell_scenario(config, task.source, task.digest, task.key.ratio)
    planner = _cached_planner(config, task, sc)
    seq = np.random.SeedSequence(config.seed, spawn_key=(task.key.run,))
    return sc.run(planner, rng=seq)


def warm_worker() -> None:
    """Import the closed-loop modules once when a pool process starts."""
    import importlib

    for name in ("magopt.estimation.particle_filter", "magopt.sim.scenario", "magopt.guidance.planners"):
        importlib.import_module(name)
