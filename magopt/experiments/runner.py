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
    :func:`open_results` loads a results file, :func:`runs_from_dataset`
    rebuilds :class:`~magopt.sim.closed_loop.Run` objects, :mod:`magopt.experiments.stats` computes
    intervals, paired tests and tables, and :func:`write_figures` draws the
    figure set (``magopt figures``).

Examples
--------
>>> from magopt.experiments.runner import SweepConfig, sweep
>>> cfg = SweepConfig(maps=("lab",), planners=("goal",), ratios=(0.0, 1.5), runs=2, particles=50, steps=5)
>>> cfg.grid_size, cfg.planners[0].label
(4, 'goal')
>>> ds = sweep(cfg, workers=0, progress=False)
>>> dict(ds["cov_trace"].sizes)
{'map': 1, 'planner': 1, 'ratio': 2, 'run': 2, 'time': 6}
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures as cf
import dataclasses
import functools
import hashlib
import json
import math
import multiprocessing
import os
import sys
import threading
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from magopt.errors import ExperimentError, InvalidInputError, MagoptError
from magopt.experiments import store as store
from magopt.guidance.planners import PLANNER_NAMES

if TYPE_CHECKING:
    import xarray

    from magopt.guidance.problem import GuidanceProblem
    from magopt.sim.closed_loop import Run

__all__ = [
    "PlannerSpec",
    "SweepConfig",
    "add_figures_parser",
    "add_sweep_parser",
    "open_results",
    "runs_from_dataset",
    "sweep",
    "write_figures",
]

_OPTION_SCALARS = (bool, int, float, str, type(None))


# ---------------------------------------------------------------------------- configuration
def _option_value(key: str, v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        return tuple(_option_value(key, x) for x in v)
    if isinstance(v, np.generic):
        v = v.item()
    if not isinstance(v, _OPTION_SCALARS) or (isinstance(v, float) and not math.isfinite(v)):
        raise InvalidInputError(
            f"planner option {key}={v!r} is not allowed: values must be finite numbers, strings, booleans, "
            "None, or lists of those (they are stored in the results file)"
        )
    return v


@dataclass(frozen=True)
class PlannerSpec:
    """One planner setting of a sweep: a planner name, its options and a label.

    Parameters
    ----------
    name : str
        One of :data:`magopt.guidance.planners.PLANNER_NAMES` (``goal``, ``dp``, ``nlp``, ``eer``).
    label : str, optional
        Name of the setting in the results (the ``planner`` coordinate);
        default ``name``. Use labels to sweep one planner with several
        options, e.g. ``PlannerSpec("nlp", "nlp-dp", {"init": "dp"})``.
    options : mapping of str to value, optional
        Keyword arguments of the planner's constructor (JSON-like values:
        numbers, strings, booleans, None, lists). Stored sorted as a tuple of
        ``(key, value)`` pairs; see :meth:`kwargs`. An ``actions_deg`` option
        overrides the sweep's ``actions_deg`` for this planner.
    """

    name: str
    label: str | None = None
    options: Any = ()

    def __post_init__(self) -> None:
        if self.name not in PLANNER_NAMES:
            raise InvalidInputError(f"unknown planner {self.name!r}; available: {', '.join(PLANNER_NAMES)}")
        label = self.name if self.label is None else self.label
        if not isinstance(label, str) or not label.strip() or "," in label:
            raise InvalidInputError(f"planner label must be a non-empty string without commas, got {label!r}")
        object.__setattr__(self, "label", label)
        opts = self.options
        if isinstance(opts, Mapping):
            items = list(opts.items())
        elif isinstance(opts, (tuple, list)) and all(isinstance(p, (tuple, list)) and len(p) == 2 for p in opts):
            items = [tuple(p) for p in opts]
        else:
            raise InvalidInputError(f"planner options must be a mapping of keyword arguments, got {opts!r}")
        for k, _ in items:
            if not isinstance(k, str) or not k.isidentifier():
                raise InvalidInputError(f"planner option names must be identifiers, got {k!r}")
        if len({k for k, _ in items}) != len(items):
            raise InvalidInputError(f"planner options repeat a name: {[k for k, _ in items]}")
        object.__setattr__(self, "options", tuple(sorted((k, _option_value(k, v)) for k, v in items)))

    def kwargs(self) -> dict[str, Any]:
        """Return the options as keyword arguments (lists for sequence values).

        Returns
        -------
        dict
            Option name to value.
        """
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.options}

    def to_json(self) -> str:
        """Return a canonical JSON text of the name and options (the label excluded).

        Returns
        -------
        str
            ``{"name": ..., "options": {...}}`` with sorted keys.
        """
        return json.dumps({"name": self.name, "options": self.kwargs()}, sort_keys=True)


def _planner_spec(p: Any) -> PlannerSpec:
    if isinstance(p, PlannerSpec):
        return p
    if isinstance(p, str):
        return PlannerSpec(p.strip())
    raise InvalidInputError(f"planners must be names or PlannerSpec objects, got {p!r}")


def _finite(name: str, v: Any, *, positive: bool = False, nonneg: bool = False, none: bool = False) -> float | None:
    if v is None and none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
        raise InvalidInputError(f"{name} must be a finite number{' or None' if none else ''}, got {v!r}")
    if positive and not v > 0:
        raise InvalidInputError(f"{name} must be > 0, got {v!r}")
    if nonneg and v < 0:
        raise InvalidInputError(f"{name} must be >= 0, got {v!r}")
    return float(v)


def _integer(name: str, v: Any, low: int, *, none: bool = False) -> int | None:
    if v is None and none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
        raise InvalidInputError(f"{name} must be an integer >= {low}{' or None' if none else ''}, got {v!r}")
    return int(v)


def _pair(name: str, v: Any, n: int, *, positive: bool = False) -> tuple[float, ...] | None:
    if v is None:
        return None
    vals = tuple(np.asarray(v, dtype=float).reshape(-1).tolist()) if not isinstance(v, str) else ()
    if len(vals) != n:
        raise InvalidInputError(f"{name} must be {n} numbers, got {v!r}")
    for x in vals:
        _finite(name, x, positive=positive)
    return vals


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep runs: the grid and the shared closed-loop settings (validated, frozen).

    The shared settings mirror the flags of ``magopt run`` (see
    :func:`magopt.cli.app.add_problem_arguments`); ``None`` means the same
    map-scaled default as the command line. ``W_obs = ratio * w_goal``.

    Parameters
    ----------
    maps : tuple of str
        Built-in map names or map files (``.nc``, ``.csv``, ``.npz``); the ``map`` coordinate.
    planners : tuple of str or PlannerSpec
        Planner settings; names are turned into :class:`PlannerSpec`. Labels must be unique.
    ratios : tuple of float
        Weight ratios ``W_obs / W_goal`` (finite, >= 0, unique).
    runs : int
        Runs (seeds) per cell (>= 1).
    seed : int
        Base seed (>= 0); run ``i`` uses ``SeedSequence(seed).spawn(runs)[i]``.
    w_goal : float
        Goal weight (> 0).
    horizon : int
        Planning horizon, steps (>= 1).
    particles : int
        Particle-filter size (>= 1).
    sigma : float
        Magnetometer noise standard deviation, nT (> 0), for truth and filter.
    speed : float, optional
        Vehicle speed, m/s (> 0); default 0.05 m/s times the map scale (map spacing / 0.25 m).
    dt : float
        Step length, s (> 0).
    sigma_xy : float, optional
        Position process noise per step, m (>= 0); default ``speed * dt / 5``.
    sigma_theta_deg : float
        Heading process noise per step, degrees (>= 0).
    start : tuple of float, optional
        Start position ``(x, y)``, m; default the map's standard mission
        (:func:`magopt.cli.app.default_mission`).
    start_heading_deg : float
        Start heading, degrees (with ``start`` only).
    goal : tuple of float, optional
        Goal ``(x, y)``, m; default the map's standard mission.
    p0_std : tuple of float, optional
        Initial filter standard deviations ``(sx, sy)``, m; default 0.1 m
        times the map scale.
    p0_std_heading_deg : float
        Initial heading standard deviation, degrees (with ``p0_std`` only; default 2).
    actions_deg : tuple of float, optional
        Yaw rates, deg/s, for the discrete planners (sets the rate bound of the others).
    metric : str
        Information metric (:data:`magopt.guidance.problem.METRICS`).
    steps : int, optional
        Maximum steps per run; default three times the straight-line steps plus 10.
    """

    maps: tuple[str, ...] = ("lab",)
    planners: tuple[Any, ...] = ("goal", "dp")
    ratios: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5, 2.0)
    runs: int = 20
    seed: int = 0
    w_goal: float = 1.0
    horizon: int = 5
    particles: int = 1000
    sigma: float = 100.0
    speed: float | None = None
    dt: float = 1.0
    sigma_xy: float | None = None
    sigma_theta_deg: float = 1.0
    start: tuple[float, float] | None = None
    start_heading_deg: float = 0.0
    goal: tuple[float, float] | None = None
    p0_std: tuple[float, float] | None = None
    p0_std_heading_deg: float = 2.0
    actions_deg: tuple[float, ...] | None = None
    metric: str = "neg_logdet"
    steps: int | None = None

    def __post_init__(self) -> None:
        from magopt.guidance.problem import METRICS

        set_ = functools.partial(object.__setattr__, self)
        maps = (self.maps,) if isinstance(self.maps, (str, os.PathLike)) else tuple(self.maps)
        if not maps or not all(isinstance(m, (str, os.PathLike)) and str(m).strip() for m in maps):
            raise InvalidInputError(f"maps must be one or more built-in names or map files, got {self.maps!r}")
        maps = tuple(str(m) for m in maps)
        if len(set(maps)) != len(maps):
            raise InvalidInputError(f"maps repeat an entry: {list(maps)}")
        set_("maps", maps)
        plist = (self.planners,) if isinstance(self.planners, (str, PlannerSpec)) else tuple(self.planners)
        if not plist:
            raise InvalidInputError(f"planners must name at least one of {', '.join(PLANNER_NAMES)}")
        specs = tuple(_planner_spec(p) for p in plist)
        labels = [s.label for s in specs]
        if len(set(labels)) != len(labels):
            raise InvalidInputError(f"planner labels must be unique, got {labels}; give PlannerSpec labels")
        set_("planners", specs)
        rlist = (self.ratios,) if isinstance(self.ratios, (int, float)) else tuple(self.ratios)
        if not rlist:
            raise InvalidInputError("ratios must hold at least one W_obs/W_goal ratio")
        ratios = tuple(float(_finite("ratio", r, nonneg=True)) for r in rlist)  # type: ignore[arg-type]
        if len(set(ratios)) != len(ratios):
            raise InvalidInputError(f"ratios repeat a value: {list(ratios)}")
        set_("ratios", ratios)
        set_("runs", _integer("runs", self.runs, 1))
        set_("seed", _integer("seed", self.seed, 0))
        set_("w_goal", _finite("w_goal", self.w_goal, positive=True))
        set_("horizon", _integer("horizon", self.horizon, 1))
        set_("particles", _integer("particles", self.particles, 1))
        set_("sigma", _finite("sigma (nT)", self.sigma, positive=True))
        set_("speed", _finite("speed (m/s)", self.speed, positive=True, none=True))
        set_("dt", _finite("dt (s)", self.dt, positive=True))
        set_("sigma_xy", _finite("sigma_xy (m)", self.sigma_xy, nonneg=True, none=True))
        set_("sigma_theta_deg", _finite("sigma_theta_deg", self.sigma_theta_deg, nonneg=True))
        set_("start", _pair("start (x, y in m)", self.start, 2))
        set_("start_heading_deg", _finite("start_heading_deg", self.start_heading_deg))
        if self.start is None and self.start_heading_deg != 0.0:
            raise InvalidInputError("start_heading_deg applies to a given start; give start=(x, y) too")
        set_("goal", _pair("goal (x, y in m)", self.goal, 2))
        set_("p0_std", _pair("p0_std (sx, sy in m)", self.p0_std, 2, positive=True))
        set_("p0_std_heading_deg", _finite("p0_std_heading_deg", self.p0_std_heading_deg, nonneg=True))
        if self.p0_std is None and self.p0_std_heading_deg != 2.0:
            raise InvalidInputError("p0_std_heading_deg applies to a given p0_std; give p0_std=(sx, sy) too")
        if self.actions_deg is not None:
            acts = tuple(float(_finite("actions_deg", a)) for a in np.asarray(self.actions_deg).reshape(-1))  # type: ignore[arg-type]
            if not acts:
                raise InvalidInputError("actions_deg must hold at least one yaw rate (deg/s)")
            set_("actions_deg", acts)
        if self.metric not in METRICS:
            raise InvalidInputError(f"unknown metric {self.metric!r}; allowed: {', '.join(METRICS)}")
        set_("steps", _integer("steps", self.steps, 1, none=True))

    # ------------------------------------------------------------------ views
    @property
    def grid_size(self) -> int:
        """Number of closed-loop runs in the grid."""
        return len(self.maps) * len(self.planners) * len(self.ratios) * self.runs

    def shared_settings(self) -> dict[str, Any]:
        """Return the settings every run shares (everything but the grid axes).

        Returns
        -------
        dict
            JSON-ready field values; results with equal shared settings can be
            merged (a sweep grown with more runs, ratios, planners or maps).
        """
        d = self.to_dict()
        for k in ("maps", "planners", "ratios", "runs"):
            d.pop(k)
        return d

    @property
    def fingerprint(self) -> str:
        """Hash of :meth:`shared_settings` (16 hex digits)."""
        text = json.dumps(self.shared_settings(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        """Return the configuration as JSON-ready values.

        Returns
        -------
        dict
            Field name to value; planners as ``{"name", "label", "options"}``.
        """
        d: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "planners":
                v = [{"name": p.name, "label": p.label, "options": p.kwargs()} for p in v]
            elif isinstance(v, tuple):
                v = list(v)
            d[f.name] = v
        return d

    def to_json(self) -> str:
        """Return the configuration as JSON text (see :meth:`from_json`).

        Returns
        -------
        str
            Sorted-key JSON.
        """
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> SweepConfig:
        """Rebuild a configuration, e.g. from a results file's ``attrs["config"]``.

        Parameters
        ----------
        text : str
            Output of :meth:`to_json`.

        Returns
        -------
        SweepConfig
            The configuration.
        """
        try:
            d = json.loads(text)
        except (TypeError, json.JSONDecodeError) as exc:
            raise InvalidInputError(f"not a sweep configuration (invalid JSON): {exc}") from exc
        if not isinstance(d, dict):
            raise InvalidInputError("not a sweep configuration (expected a JSON object)")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise InvalidInputError(f"unknown sweep settings {unknown}; allowed: {sorted(names)}")
        if "planners" in d:
            d["planners"] = tuple(
                PlannerSpec(p["name"], p.get("label"), p.get("options", {})) if isinstance(p, dict) else p
                for p in d["planners"]
            )
        for k, v in list(d.items()):
            if isinstance(v, list):
                d[k] = tuple(v)
        return cls(**d)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> SweepConfig:
        """Build a configuration from the ``magopt sweep`` flags.

        Parameters
        ----------
        args : argparse.Namespace
            Parsed flags of :func:`add_sweep_parser`.

        Returns
        -------
        SweepConfig
            The configuration.
        """
        options: dict[str, dict[str, Any]] = {}
        for item in args.planner_option or []:
            name, sep, rest = item.partition(":")
            key, eq, raw = rest.partition("=")
            if not sep or not eq or not key:
                raise InvalidInputError(f"--planner-option must look like PLANNER:KEY=VALUE, got {item!r}")
            try:
                value = json.loads(raw)
            except json.JSONDecodeError:
                value = raw
            options.setdefault(name.strip(), {})[key.strip()] = value
        names = list(args.planners)
        stray = sorted(set(options) - set(names))
        if stray:
            raise InvalidInputError(f"--planner-option names planners not in --planners: {stray}")
        planners = tuple(PlannerSpec(n, None, options.get(n, {})) for n in names)
        start = heading = None
        if args.start is not None:
            start, heading = (args.start[0], args.start[1]), args.start[2]
        p0 = p0h = None
        if args.p0 is not None:
            p0, p0h = (args.p0[0], args.p0[1]), args.p0[2]
        return cls(
            maps=(args.map,), planners=planners, ratios=tuple(args.ratios), runs=args.runs, seed=args.seed,
            w_goal=args.w_goal, horizon=args.horizon, particles=args.particles, sigma=args.sigma,
            speed=args.speed, dt=args.dt, sigma_xy=args.sigma_xy, sigma_theta_deg=args.sigma_theta,
            start=start, start_heading_deg=0.0 if heading is None else heading, goal=args.goal,
            p0_std=p0, p0_std_heading_deg=2.0 if p0h is None else p0h,
            actions_deg=None if args.actions is None else tuple(args.actions), metric=args.metric,
            steps=args.steps,
        )


# ---------------------------------------------------------------------------- one run
@dataclass(frozen=True)
class _Task:
    key: store.TaskKey
    source: str  # built-in name or absolute path of the map
    digest: str  # content hash of the map file (keys the per-process problem cache)
    spec: PlannerSpec


def _namespace(config: SweepConfig, source: str, ratio: float) -> argparse.Namespace:
    from magopt.cli.app import add_problem_arguments

    parser = argparse.ArgumentParser(add_help=False)
    add_problem_arguments(parser)
    ns = parser.parse_args([])
    ns.map = source
    ns.start = None if config.start is None else [*config.start, config.start_heading_deg]
    ns.goal = None if config.goal is None else list(config.goal)
    ns.w_goal = config.w_goal
    ns.w_obs = ratio * config.w_goal
    ns.horizon = config.horizon
    ns.particles = config.particles
    ns.sigma = config.sigma
    ns.speed = config.speed
    ns.dt = config.dt
    ns.sigma_xy = config.sigma_xy
    ns.sigma_theta = config.sigma_theta_deg
    ns.p0 = None if config.p0_std is None else [*config.p0_std, config.p0_std_heading_deg]
    ns.actions = None if config.actions_deg is None else list(config.actions_deg)
    ns.metric = config.metric
    ns.steps = config.steps
    ns.seed = config.seed
    return ns


@functools.lru_cache(maxsize=64)
def _problem(
    config: SweepConfig, source: str, digest: str, ratio: float
) -> tuple[GuidanceProblem, np.ndarray, dict[str, Any]]:
    """Problem, start and settings of one (map, ratio) cell; cached per process (all immutable).

    ``digest`` (the map file's hash) is part of the key so that a long-lived
    worker never reuses a map file that changed on disk.
    """
    from magopt.cli.app import problem_from_args

    return problem_from_args(_namespace(config, source, ratio))


def _planner(spec: PlannerSpec, problem: GuidanceProblem, settings: Mapping[str, Any]) -> Any:
    from magopt.guidance.planners import build_planner

    opts = spec.kwargs()
    actions = opts.pop("actions_deg", settings["actions_deg"])
    return build_planner(spec.name, problem, actions_deg=actions, **opts)


_PLANNERS = threading.local()  # per worker thread: planners reused between runs (simulate() resets them)
_PLANNER_CACHE_SIZE = 8


def _cached_planner(config: SweepConfig, task: _Task, prob: GuidanceProblem, settings: Mapping[str, Any]) -> Any:
    """Return the planner of this cell, built once per worker thread (building an NLP costs ~0.5 s).

    :func:`~magopt.sim.closed_loop.simulate` calls ``reset()`` and reseeds the planner at
    the start of every run, so a reused planner plans exactly as a new one.
    """
    cache: dict[Any, Any] = getattr(_PLANNERS, "cache", None) or {}
    _PLANNERS.cache = cache
    key = (config, task.source, task.digest, task.key.ratio, task.spec)
    planner = cache.pop(key, None)
    if planner is None:
        planner = _planner(task.spec, prob, settings)
    cache[key] = planner  # most recently used last
    while len(cache) > _PLANNER_CACHE_SIZE:
        cache.pop(next(iter(cache)))
    return planner


def _run_task(config: SweepConfig, task: _Task) -> Run:
    """Build everything inside the worker and run one closed loop."""
    from magopt.estimation.particle_filter import ParticleFilter
    from magopt.sim.closed_loop import simulate

    prob, start, settings = _problem(config, task.source, task.digest, task.key.ratio)
    planner = _cached_planner(config, task, prob, settings)
    pf = ParticleFilter(prob.map, prob.vehicle, n=settings["particles"], sigma=prob.sigma)
    seq = np.random.SeedSequence(config.seed, spawn_key=(task.key.run,))
    return simulate(prob, planner, pf, start=start, steps=settings["steps"], rng=seq, p0=settings["p0"])


def _warm_worker() -> None:
    """Import the closed-loop modules once when a pool process starts."""
    import importlib

    for name in ("magopt.estimation.particle_filter", "magopt.sim.closed_loop", "magopt.guidance.planners"):
        importlib.import_module(name)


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
        prob, start, settings = _problem(config, source, digest, config.ratios[0])
        for spec in config.planners:
            try:
                _planner(spec, prob, settings)
            except ModuleNotFoundError as exc:
                raise InvalidInputError(
                    f"planner {spec.name!r} is not available in this installation ({exc.name} is missing)"
                ) from exc
            except (TypeError, InvalidInputError) as exc:
                raise InvalidInputError(f"planner {spec.label!r} with options {spec.kwargs()}: {exc}") from exc
        radius = float(prob.goal_radius)  # type: ignore[arg-type]
        infos.append(_MapInfo(label, source, digest, np.asarray(start, dtype=float), prob.goal_xy.copy(), radius,
                              int(settings["steps"]), float(prob.vehicle.speed)))
    return infos


def _grid(config: SweepConfig) -> store.Grid:
    return store.Grid(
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


# ---------------------------------------------------------------------------- executors
class _Sink:
    """Collect finished runs; write them to parts in chunks."""

    def __init__(self, parts: store.PartStore | None, n_time: int, chunk: int, flush_seconds: float,
                 bar: Any) -> None:
        self.parts = parts
        self.n_time = n_time
        self.chunk = chunk
        self.flush_seconds = flush_seconds
        self.bar = bar
        self.buffer: list[tuple[store.TaskKey, Run]] = []
        self.records: list[xarray.Dataset] = []
        self.kept = 0
        self._since = time.monotonic()

    def __call__(self, key: store.TaskKey, run: Run) -> None:
        if not self.buffer:
            self._since = time.monotonic()
        self.buffer.append((key, run))
        if self.bar is not None:
            self.bar.update(1)
        if len(self.buffer) >= self.chunk or time.monotonic() - self._since >= self.flush_seconds:
            self.flush()

    def due_in(self) -> float | None:
        """Seconds until the buffered runs must be written (``None`` when nothing is buffered)."""
        if not self.buffer:
            return None
        return max(0.0, self.flush_seconds - (time.monotonic() - self._since))

    def tick(self) -> None:
        """Write the buffered runs if they waited ``flush_seconds``."""
        if self.buffer and time.monotonic() - self._since >= self.flush_seconds:
            self.flush()

    def flush(self) -> None:
        if not self.buffer:
            return
        rec = store.encode_runs(self.buffer, self.n_time)
        if self.parts is not None:
            self.parts.write(rec)
        self.records.append(rec)
        self.kept += len(self.buffer)
        self.buffer = []


class _TaskFailed(Exception):
    def __init__(self, key: store.TaskKey, exc: BaseException) -> None:
        super().__init__(str(exc))
        self.key = key
        self.exc = exc


def _run_inline(config: SweepConfig, tasks: Sequence[_Task], sink: _Sink) -> None:
    for t in tasks:
        try:
            run = _run_task(config, t)
        except Exception as exc:
            raise _TaskFailed(t.key, exc) from exc
        sink(t.key, run)


def _mp_context() -> multiprocessing.context.BaseContext:
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    return multiprocessing.get_context(method)


def _run_processes(config: SweepConfig, tasks: Sequence[_Task], sink: _Sink, workers: int) -> None:
    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context(), initializer=_warm_worker)
    try:
        futs = {ex.submit(_run_task, config, t): t for t in tasks}
        pending = set(futs)
        while pending:
            done, pending = cf.wait(pending, timeout=sink.due_in(), return_when=cf.FIRST_COMPLETED)
            for fut in done:
                t = futs[fut]
                try:
                    run = fut.result()
                except Exception as exc:
                    raise _TaskFailed(t.key, exc) from exc
                sink(t.key, run)
            sink.tick()
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def _dask_client(client: Any) -> tuple[Any, bool]:
    try:
        from dask.distributed import Client
    except ModuleNotFoundError as exc:  # pragma: no cover - dask is a dependency
        raise ExperimentError("the Dask executor needs dask[distributed]: pip install 'dask[distributed]'") from exc
    if isinstance(client, Client):
        return client, False
    if isinstance(client, str):
        if "://" not in client:
            raise InvalidInputError(f"a Dask scheduler address looks like tcp://HOST:PORT, got {client!r}")
        try:
            return Client(client, timeout="10s"), True
        except Exception as exc:
            raise ExperimentError(f"cannot connect to the Dask scheduler at {client}: {exc}") from exc
    raise InvalidInputError(f"client must be a dask.distributed.Client or a scheduler address, got {client!r}")


def _run_dask(config: SweepConfig, tasks: Sequence[_Task], sink: _Sink, client: Any) -> None:
    from dask.distributed import wait

    futs = [client.submit(_run_task, config, t, pure=False) for t in tasks]
    by_key = {f.key: t for f, t in zip(futs, tasks, strict=True)}
    try:
        pending = set(futs)
        while pending:
            try:
                done = set(wait(list(pending), timeout=sink.due_in(), return_when="FIRST_COMPLETED").done)
            except (TimeoutError, asyncio.TimeoutError):
                done = set()
            for fut in done:
                t = by_key[fut.key]
                try:
                    run = fut.result()
                except Exception as exc:
                    raise _TaskFailed(t.key, exc) from exc
                sink(t.key, run)
                fut.release()
            pending = {f for f in pending if f not in done}
            sink.tick()
    finally:
        left = [f for f in futs if not f.done()]
        if left:
            client.cancel(left)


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
        found.insert(0, store.tasks_from_grid(final))
    return found


def _assemble(config: SweepConfig, infos: Sequence[_MapInfo], records: Sequence[xarray.Dataset],
              n_time: int, executor: str) -> xarray.Dataset:
    import datetime

    from magopt import __version__

    grid = _grid(config)
    ds = store.grid_dataset(store.concat_records(list(records)), grid)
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
    chunk = int(_integer("chunk", chunk, 1))  # type: ignore[arg-type]
    flush = float(_finite("flush_seconds", flush_seconds, positive=True))  # type: ignore[arg-type]
    if client is None:
        workers = (os.cpu_count() or 1) if workers is None else _integer("workers", workers, 0)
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
    on_disk = {k for rec in existing for k in store.record_keys(rec)}
    done = {k for k in on_disk if grid.index(k) is not None}
    if len(on_disk) > len(done):
        warnings.warn(
            f"{len(on_disk) - len(done)} runs on disk are not in this sweep's grid (other maps, planners, "
            "ratios or runs) and are left out of its results",
            stacklevel=2,
        )
    by_label = {i.label: i for i in infos}
    specs = {str(s.label): s for s in config.planners}
    todo = [_Task(k, by_label[k.map].source, by_label[k.map].digest, specs[k.planner])
            for k in grid.keys() if k not in done]
    if out_path is not None and parts is not None:
        store.check_output(out_path, store.estimate_bytes(len(todo) + config.grid_size, n_time) + 1_000_000)
        parts.open()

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
    sink = _Sink(parts, n_time, chunk, flush, bar)
    try:
        if client is not None:
            cl, own = _dask_client(client)
            executor = f"dask ({getattr(cl.scheduler, 'address', 'cluster')})"
            try:
                _run_dask(config, todo, sink, cl)
            finally:
                if own:
                    cl.close()
        elif executor == "inline":
            _run_inline(config, todo, sink)
        else:
            _run_processes(config, todo, sink, int(workers))  # type: ignore[arg-type]
    except _TaskFailed as fail:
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

    records = existing + sink.records
    if not records:  # pragma: no cover - a grid always has cells
        raise ExperimentError("the sweep produced no runs")
    ds = _assemble(config, infos, records, n_time, executor)
    if out_path is not None and parts is not None:
        try:
            store.write_atomic(ds, out_path)
        except ExperimentError as exc:
            parts.release()
            raise ExperimentError(f"{exc}; the finished runs are kept in {parts.folder}: resume to retry") from exc
        parts.remove()
    return ds


def _save_on_error(sink: _Sink, parts: store.PartStore | None) -> None:
    try:
        sink.flush()
    except MagoptError as exc:
        print(f"magopt sweep: {exc}", file=sys.stderr)
    finally:
        if parts is not None:
            parts.release()


# ---------------------------------------------------------------------------- reading results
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
    from magopt.sim.closed_loop import Run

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
            status=tuple(store.STATUS_VALUES[int(c)] for c in r["status"].values[:steps]),
            filter_event=tuple(store.FILTER_EVENTS[int(c)] for c in r["filter_event"].values[:steps]),
            measured=r["measured"].values[:n] == 1,
            z=r["z"].values[:n].copy(),
            goal=np.asarray(cell["goal"].values, dtype=float),
            goal_radius=float(cell["goal_radius"].values),
            reached=bool(r["reached"].values),
            termination=store.TERMINATIONS[int(r["termination"].values)],
            filter_events={e.removeprefix("filter_events_"): int(r[e].values) for e in events},
            dt=float(ds.attrs.get("dt", 1.0)),
            meta=dict(meta_base),
        ))
    return out


# ---------------------------------------------------------------------------- CLI
def _names(text: str) -> list[str]:
    names = [v.strip() for v in text.split(",") if v.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated planner names, got {text!r}")
    return names


def _ratios(text: str) -> list[float]:
    from magopt.cli.app import _floats

    return _floats(text)


def add_sweep_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``magopt sweep`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``magopt`` subcommand registry.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` runs the sweep).
    """
    from magopt.cli.app import add_problem_arguments

    p = subparsers.add_parser(
        "sweep", conflict_handler="resolve",
        help="Monte-Carlo sweep over planners x W_obs/W_goal ratios x seeds (netCDF results)",
        description="Run closed loops over planners x ratios x seeds on local processes (default) or a Dask "
                    "cluster; finished runs are kept in OUT.parts/ so an interrupted sweep can be resumed.",
    )
    add_problem_arguments(p)
    p.add_argument("--w-obs", default=None, help=argparse.SUPPRESS)
    p.add_argument("--planners", type=_names, default=["goal", "dp"],
                   help=f"comma-separated planners ({', '.join(PLANNER_NAMES)}); default goal,dp")
    p.add_argument("--ratios", type=_ratios, default=[0.0, 0.5, 1.0, 1.5, 2.0],
                   help="comma-separated W_obs/W_goal ratios (W_obs = ratio x W_goal); default 0,0.5,1,1.5,2")
    p.add_argument("--runs", type=int, default=20, help="runs (paired seeds) per planner and ratio (default 20)")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count; 0: "
                                                              "in this process)")
    ex.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="run on this Dask scheduler")
    p.add_argument("--out", default="results.nc", help="results file (netCDF, default results.nc)")
    p.add_argument("--resume", action="store_true", help="keep the finished runs on disk and run the rest")
    p.add_argument("--chunk", type=int, default=16, help="finished runs per part file (default 16)")
    p.add_argument("--planner-option", action="append", default=[], metavar="PLANNER:KEY=VALUE",
                   help="a planner constructor option (VALUE parsed as JSON, else text); repeatable")
    p.add_argument("--table", default=None, metavar="CSV", help="also write the per-run summary table as CSV")
    p.set_defaults(func=_cmd_sweep)
    return p


def _cmd_sweep(args: argparse.Namespace) -> int:
    if args.w_obs is not None:
        raise InvalidInputError("--w-obs is set by --ratios in a sweep (W_obs = ratio x W_goal)")
    config = SweepConfig.from_args(args)
    ds = sweep(config, out=args.out, workers=args.workers, client=args.scheduler, resume=args.resume,
               chunk=args.chunk, progress=True)
    _print_summary(ds)
    print(f"wrote {args.out} ({config.grid_size} runs)")
    if args.table:
        from magopt.experiments.stats import summary_table

        _write_csv(summary_table(ds, as_frame=False), Path(args.table))
        print(f"wrote {args.table}")
    return 0


def _write_csv(cols: Mapping[str, Sequence[Any]], path: Path) -> None:
    import csv

    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(cols)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(cols[n] for n in names), strict=True):
            w.writerow(row)


def _print_summary(ds: xarray.Dataset) -> None:
    from magopt.experiments.stats import interval, windowed_summary

    for m in ds["map"].values:
        sub = ds.sel(map=m)
        ws = windowed_summary(sub)
        tr = interval(ws["mean_cov_trace"])
        en = interval(ws["entropy_reduction"])
        print(f"map {m}: means over {ds.sizes['run']} runs, first {ws.attrs['window']} steps, 95 % intervals")
        head = ("planner", "ratio", "mean tr(P) [m^2]", "H0-Hw [nat]", "reached", "plan [ms]")
        rows = []
        for p in sub["planner"].values:
            for r in sub["ratio"].values:
                c = {"planner": p, "ratio": r}
                reached = int(sub["reached"].sel(c).sum())
                rows.append((
                    str(p), f"{float(r):g}",
                    f"{float(tr['mean'].sel(c)):.4g} ± {_hw(tr['half_width'].sel(c))}",
                    f"{float(en['mean'].sel(c)):+.3g} ± {_hw(en['half_width'].sel(c))}",
                    f"{reached}/{sub.sizes['run']}",
                    f"{1e3 * float(sub['mean_plan_time_s'].sel(c).mean()):.2f}",
                ))
        widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
        print("| " + " | ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)) + " |")
        print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
        for row in rows:
            print("| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |")


def _hw(v: Any) -> str:
    x = float(v)
    return "n/a" if not math.isfinite(x) else f"{x:.2g}"


def add_figures_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``magopt figures`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``magopt`` subcommand registry.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` writes the figures).
    """
    p = subparsers.add_parser(
        "figures", help="regenerate every figure (and summary tables) from a sweep results file",
    )
    p.add_argument("results", help="results file written by magopt sweep")
    p.add_argument("--out", default="figures", help="output folder (default figures)")
    p.add_argument("--format", default="png", choices=("png", "pdf", "svg"), help="image format (default png)")
    p.set_defaults(func=_cmd_figures)
    return p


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
        raise ExperimentError(f"results file {p} does not exist")
    try:
        with xr.open_dataset(p, engine="netcdf4") as ds:
            out = ds.load()
    except Exception as exc:
        raise ExperimentError(f"cannot read {p} as netCDF: {exc}") from exc
    if "planner_spec" not in out or "cov_trace" not in out:
        raise InvalidInputError(f"{p} is not a magopt sweep results file (no planner_spec/cov_trace variables)")
    return out


def write_figures(ds: xarray.Dataset, out: str | os.PathLike[str], fmt: str = "png") -> list[Path]:
    """Write the figure set and summary tables of sweep results (what ``magopt figures`` does).

    Per map: paths over the map per planner (ratios compared) and per ratio
    (planners compared), covariance trace and entropy over time per planner
    (mean over runs with the 2.5-97.5 % band), ratio bars of the time-averaged
    covariance trace and of the entropy reduction over the common window (95 %
    t-intervals); and ``summary.csv`` (one row per run) and ``paired.csv``
    (paired tests against the first planner and the first ratio) when there are
    at least two runs. Headless (Agg backend without a display).

    Parameters
    ----------
    ds : xarray.Dataset
        Results of :func:`sweep` (or :func:`open_results`).
    out : str or PathLike
        Output folder (created).
    fmt : str
        Image format: ``png``, ``pdf`` or ``svg``.

    Returns
    -------
    list of Path
        Files written.
    """
    from magopt.experiments import figures as _sweep_plots

    return _sweep_plots.write_figures(ds, Path(out), fmt=fmt)


def _cmd_figures(args: argparse.Namespace) -> int:
    ds = open_results(args.results)
    written = write_figures(ds, Path(args.out), fmt=args.format)
    print(f"wrote {len(written)} files to {args.out}")
    for w in written:
        print(f"  {w}")
    return 0

