"""What a sweep runs: :class:`PlannerSpec` (a planner setting) and :class:`SweepConfig` (the grid and shared settings).

Both are frozen and validated on construction (:mod:`magopt._validate`), and
round-trip through JSON (a results file stores its configuration in
``attrs["config"]``). :meth:`SweepConfig.scenario` turns the shared settings
into the :class:`~magopt.sim.scenario.Scenario` of one (map, ratio) cell.

Examples
--------
>>> from magopt.experiments.config import PlannerSpec, SweepConfig
>>> cfg = SweepConfig(planners=("goal", PlannerSpec("dp", "dp-pruned", {"search": "pruned"})), ratios=(0, 1.5), runs=4)
>>> cfg.grid_size, [p.label for p in cfg.planners]
(16, ['goal', 'dp-pruned'])
>>> cfg.scenario("lab", 1.5).w_obs
1.5
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from magopt import _validate as chk
from magopt.errors import InvalidInputError
from magopt.guidance.metrics import check_metric
from magopt.guidance.planners import PLANNER_NAMES
from magopt.guidance.problem import GOAL_TERMS
from magopt.sim.scenario import Scenario

__all__ = ["PlannerSpec", "SweepConfig"]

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


def _pair(name: str, value: Any, n: int, *, positive: bool = False) -> tuple[float, ...] | None:
    arr = chk.vector(name, value, n, low=0.0 if positive else None, strict=positive, allow_none=True)
    return None if arr is None else tuple(float(x) for x in arr)


#: Fields added after results files existed, and the value a file without them was made with: left out of
#: :meth:`SweepConfig.to_dict` at that value (so old files keep their fingerprint), read back as it when missing.
_LATER_FIELDS: dict[str, Any] = {"sensor_rate": None, "sensor_rate_high": None, "fill": None, "viability": False,
                                 "stop_at_goal": False, "goal_term": "cost_to_go"}

#: Words of the ``fill`` policy for NaN nodes of a map file (:meth:`~magopt.maps.grid.MagneticMap.load`).
_FILL_WORDS = ("nearest", "mask")


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep runs: the grid and the shared closed-loop settings (validated, frozen).

    The shared settings mirror the flags of ``magopt run``; ``None`` means
    the map-scaled default of :class:`~magopt.sim.scenario.Scenario`, the
    mission every run of a cell plays (:meth:`scenario`). Angles are in degrees
    here, as the command line and the results files give them; ``W_obs = ratio * w_goal``.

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
        (:func:`magopt.sim.scenario.default_mission`).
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
    sensor_rate, sensor_rate_high : float, optional
        Magnetometer reading rate and the adaptive faster rate, Hz
        (:class:`~magopt.sim.scenario.Scenario`); default a reading every step, no adaptive rate.
    fill : {None, "nearest", "mask"} or float, optional
        Policy for NaN or empty nodes of the map files (``MagneticMap.load``'s ``fill``: copy the
        nearest node, mask them, or set this value in nT); default None refuses such files,
        naming the nodes. Built-in maps have none.
    viability : bool
        Terminal viability of every plan (:class:`~magopt.sim.scenario.Scenario`'s
        ``viability``; default off).
    stop_at_goal : bool
        Plans that end at the goal (:class:`~magopt.sim.scenario.Scenario`'s
        ``stop_at_goal``; default off).
    goal_term : str
        The problem's goal term (:data:`magopt.guidance.problem.GOAL_TERMS`; default ``"route"``).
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
    sensor_rate: float | None = None
    sensor_rate_high: float | None = None
    fill: str | float | None = None
    viability: bool = False
    stop_at_goal: bool = False
    goal_term: str = "route"

    def __post_init__(self) -> None:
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
        ratios = tuple(chk.nonneg("ratio", r) for r in rlist)
        if len(set(ratios)) != len(ratios):
            raise InvalidInputError(f"ratios repeat a value: {list(ratios)}")
        set_("ratios", ratios)
        set_("runs", chk.integer("runs", self.runs, 1))
        set_("seed", chk.integer("seed", self.seed, 0))
        set_("w_goal", chk.positive("w_goal", self.w_goal))
        set_("horizon", chk.integer("horizon", self.horizon, 1))
        set_("particles", chk.integer("particles", self.particles, 1))
        set_("sigma", chk.positive("sigma (nT)", self.sigma))
        set_("speed", chk.positive("speed (m/s)", self.speed, allow_none=True))
        set_("dt", chk.positive("dt (s)", self.dt))
        set_("sigma_xy", chk.nonneg("sigma_xy (m)", self.sigma_xy, allow_none=True))
        set_("sigma_theta_deg", chk.nonneg("sigma_theta_deg", self.sigma_theta_deg))
        set_("start", _pair("start (x, y in m)", self.start, 2))
        set_("start_heading_deg", chk.finite("start_heading_deg", self.start_heading_deg))
        if self.start is None and self.start_heading_deg != 0.0:
            raise InvalidInputError("start_heading_deg applies to a given start; give start=(x, y) too")
        set_("goal", _pair("goal (x, y in m)", self.goal, 2))
        set_("p0_std", _pair("p0_std (sx, sy in m)", self.p0_std, 2, positive=True))
        set_("p0_std_heading_deg", chk.nonneg("p0_std_heading_deg", self.p0_std_heading_deg))
        if self.p0_std is None and self.p0_std_heading_deg != 2.0:
            raise InvalidInputError("p0_std_heading_deg applies to a given p0_std; give p0_std=(sx, sy) too")
        if self.actions_deg is not None:
            acts = tuple(chk.finite("actions_deg", a) for a in np.asarray(self.actions_deg).reshape(-1))
            if not acts:
                raise InvalidInputError("actions_deg must hold at least one yaw rate (deg/s)")
            set_("actions_deg", acts)
        check_metric(self.metric)
        set_("steps", chk.integer("steps", self.steps, 1, allow_none=True))
        set_("sensor_rate", chk.positive("sensor_rate (Hz)", self.sensor_rate, allow_none=True))
        set_("sensor_rate_high", chk.positive("sensor_rate_high (Hz)", self.sensor_rate_high, allow_none=True))
        if self.fill is not None and not (isinstance(self.fill, str) and self.fill in _FILL_WORDS):
            if isinstance(self.fill, str):
                raise InvalidInputError(f"fill must be None, 'nearest', 'mask' or a number of nT, got {self.fill!r}")
            set_("fill", chk.finite("fill (nT)", self.fill))
        set_("viability", chk.flag("viability", self.viability))
        set_("stop_at_goal", chk.flag("stop_at_goal", self.stop_at_goal))
        chk.choice("goal_term", self.goal_term, GOAL_TERMS)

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
            if f.name in _LATER_FIELDS and v == _LATER_FIELDS[f.name]:
                continue  # as before the field existed: left out, so that results written then keep their fingerprint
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
        # a setting added later and missing from the text: the value it was made with (not today's default)
        return cls(**{**_LATER_FIELDS, **d})

    def scenario(self, source: str, ratio: float) -> Scenario:
        """Return the mission of one (map, ratio) cell: every run of the cell plays it with its own seed.

        Parameters
        ----------
        source : str
            Built-in map name or map file.
        ratio : float
            Weight ratio ``W_obs / W_goal``.

        Returns
        -------
        Scenario
            The shared settings in SI units, ``w_obs = ratio * w_goal``.
        """
        where: Any = source
        if self.fill is not None:
            from magopt.maps.catalog import names, resolve

            if source not in names():  # built-in maps have no NaN nodes and keep their standard mission
                where = resolve(source, fill=self.fill)
        return Scenario.from_map(
            where,
            start=None if self.start is None else (*self.start, math.radians(self.start_heading_deg)),
            goal=self.goal, w_goal=self.w_goal, w_obs=ratio * self.w_goal, horizon=self.horizon,
            metric=self.metric, sigma=self.sigma, speed=self.speed, dt=self.dt, sigma_xy=self.sigma_xy,
            sigma_theta=math.radians(self.sigma_theta_deg),
            p0_std=None if self.p0_std is None else (*self.p0_std, math.radians(self.p0_std_heading_deg)),
            particles=self.particles, steps=self.steps, seed=self.seed, actions_deg=self.actions_deg,
            sensor_rate=self.sensor_rate, sensor_rate_high=self.sensor_rate_high, viability=self.viability,
            stop_at_goal=self.stop_at_goal, goal_term=self.goal_term,
        )
