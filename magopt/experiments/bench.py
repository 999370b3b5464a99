"""DP versus NLP benchmark: solve time per step, planned cost, IPOPT behaviour and closed loop.

``magopt bench [--quick] [--out DIR]`` (also ``python benchmarks/dp_vs_nlp.py``)
calls :func:`run_bench`, which runs, on the built-in ``gaussian`` and ``lab`` maps and for each horizon:

* **open loop** — every method plans from the same sequence of poses (the
  noise-free receding-horizon path of a 5-step DP from the map's standard
  start), one after the other so that warm starts work as in a closed loop:
  solve time per step (median, p95), the planned cost (the problem's numpy
  horizon cost of each plan: lower is better, comparable across methods on
  the same pose), IPOPT iterations and the failure rate (plans whose status
  is not a success);
* **closed loop** — :func:`magopt.sim.closed_loop.simulate` with a particle filter over
  paired seeds: mean covariance trace and RMSE over a common window (the
  steps every run on that map has), goal reached, path length, control effort,
  planner failures and time per step.

Methods: ``dp-full`` and ``dp-pruned`` (:class:`~magopt.guidance.planners.dp.DPPlanner`,
where tractable), ``nlp-shift``, ``nlp-dp`` and ``nlp-multistart``
(:class:`~magopt.guidance.planners.nlp.NLPPlanner`), and, open loop only, the MX
B-spline backend and the L-BFGS Hessian (``nlp-shift-mx``,
``nlp-shift-lbfgs``) for comparison.

Targets, measured in the same run (PASS/FAIL printed):

1. the warm-started NLP at horizon 10 costs at most 1.5x a hand-written
   ``casadi.nlpsol`` solve of the identical expanded problem (same poses,
   same warm start, only the solver call timed), median per step;
2. the NLP (``nlp-shift``) at horizon 20 is cheaper per step than exhaustive
   DP at horizon 8, on every map;
3. the DP-seeded NLP's closed-loop mean covariance trace is no worse than
   DP's at the same horizon (paired seeds: mean difference <= 0, or a
   one-sided paired t-test of "worse" with p >= 0.05).

Outputs in ``--out``: ``dp_vs_nlp.md`` (tables and targets),
``dp_vs_nlp.csv`` (one row per map, horizon and method) and
``dp_vs_nlp_time.png`` (solve time against horizon, log scale, with the
horizon where the NLP becomes cheaper than exhaustive DP marked), written by
:mod:`magopt.experiments.bench_report`. Every mission is the built-in map's
standard :class:`~magopt.sim.scenario.Scenario` with its map-scaled defaults.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magopt import __version__
from magopt._atomic import write_text
from magopt._validate import choice
from magopt.errors import InvalidInputError
from magopt.experiments import bench_report as report
from magopt.guidance.planners.base import Planner
from magopt.guidance.problem import GOAL_TERMS
from magopt.sim.scenario import Scenario

__all__ = ["METHODS", "BenchConfig", "BenchResult", "run_bench"]

#: Methods of the benchmark, in table order.
METHODS: tuple[str, ...] = (
    "dp-full", "dp-pruned", "nlp-shift", "nlp-dp", "nlp-multistart", "nlp-shift-mx", "nlp-shift-lbfgs",
)
_OPEN_ONLY = ("nlp-shift-mx", "nlp-shift-lbfgs")
_SUCCESS = ("optimal", "acceptable", "goal_reached")


@dataclass(frozen=True)
class BenchConfig:
    """What the benchmark runs.

    Parameters
    ----------
    maps : tuple of str
        Built-in map names.
    horizons : tuple of int
        Planning horizons, steps.
    methods : tuple of str
        Methods (subset of :data:`METHODS`).
    open_loop_states : int
        Poses per open-loop sequence.
    closed_loop_horizons : tuple of int
        Horizons of the closed-loop runs.
    seeds : int
        Paired seeds per closed-loop setting (0 disables the closed loop).
    particles : int
        Particle-filter size.
    max_steps : int or None
        Cap on the closed-loop steps (``None``: ``step_factor`` times the
        straight-line steps + 10).
    step_factor : float
        Closed-loop step budget relative to the straight-line steps (> 1). A
        run that loiters near the goal without arriving stops there.
    dp_full_max_leaves : int
        ``dp-full`` runs where ``5^H`` is at most this.
    dp_pruned_max_horizon : int
        ``dp-pruned`` runs up to this horizon (open loop).
    closed_dp_max_horizon : int
        DP runs in closed loop up to this horizon.
    closed_multistart_max_horizon : int
        ``nlp-multistart`` runs in closed loop up to this horizon (it solves five NLPs per step).
    target_steps : int
        Steps of the hand-written ``nlpsol`` comparison (target 1).
    goal_term : str
        The problems' goal term (:data:`magopt.guidance.problem.GOAL_TERMS`; default ``"route"``).
    """

    maps: tuple[str, ...] = ("gaussian", "lab")
    horizons: tuple[int, ...] = (3, 5, 8, 10, 15, 20)
    methods: tuple[str, ...] = METHODS
    open_loop_states: int = 30
    closed_loop_horizons: tuple[int, ...] = (3, 5, 8, 10, 15, 20)
    seeds: int = 20
    particles: int = 1000
    max_steps: int | None = None
    step_factor: float = 1.5
    dp_full_max_leaves: int = 5**8
    dp_pruned_max_horizon: int = 10
    closed_dp_max_horizon: int = 8
    closed_multistart_max_horizon: int = 8
    target_steps: int = 40
    goal_term: str = "route"

    def __post_init__(self) -> None:
        choice("goal_term", self.goal_term, GOAL_TERMS)
        bad = [m for m in self.methods if m not in METHODS]
        if bad:
            raise InvalidInputError(f"unknown benchmark methods {bad}; allowed: {', '.join(METHODS)}")
        for name in ("horizons", "closed_loop_horizons"):
            hs = getattr(self, name)
            if not hs or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hs):
                raise InvalidInputError(f"{name} must be integers >= 1, got {hs!r}")
        for name in ("open_loop_states", "particles", "target_steps", "dp_full_max_leaves"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidInputError(f"{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 0:
            raise InvalidInputError(f"seeds must be an integer >= 0, got {self.seeds!r}")
        if self.max_steps is not None and (not isinstance(self.max_steps, int) or self.max_steps < 1):
            raise InvalidInputError(f"max_steps must be None or an integer >= 1, got {self.max_steps!r}")
        if not (isinstance(self.step_factor, (int, float)) and math.isfinite(self.step_factor)
                and self.step_factor > 1):
            raise InvalidInputError(f"step_factor must be a number > 1, got {self.step_factor!r}")

    @classmethod
    def quick(cls) -> BenchConfig:
        """Return the one-minute preset (fewer horizons, poses and seeds, short runs).

        Returns
        -------
        BenchConfig
            The preset.
        """
        return cls(
            horizons=(3, 5, 8, 10, 20), methods=("dp-full", "dp-pruned", "nlp-shift", "nlp-dp", "nlp-multistart"),
            open_loop_states=6, closed_loop_horizons=(5,), seeds=3, particles=300, max_steps=50,
            dp_pruned_max_horizon=8, target_steps=15,
        )


@dataclass(frozen=True)
class BenchResult:
    """The benchmark's measurements.

    Parameters
    ----------
    rows : tuple of dict
        One row per map, horizon and method (open-loop and closed-loop columns;
        NaN where not run).
    targets : tuple of (str, bool, str)
        Target name, whether it passed, and the measured figures.
    crossover : dict of str to float
        Per map, the horizon where ``nlp-shift`` becomes cheaper than
        ``dp-full`` (log-linear interpolation; NaN when it does not cross).
    files : tuple of Path
        Files written.
    """

    rows: tuple[dict[str, Any], ...]
    targets: tuple[tuple[str, bool, str], ...]
    crossover: dict[str, float] = field(default_factory=dict)
    files: tuple[Path, ...] = ()

    @property
    def passed(self) -> bool:
        """Whether every target passed."""
        return all(ok for _, ok, _ in self.targets)


# ------------------------------------------------------------------------------- set-up


def _mission(name: str, max_steps: int | None, step_factor: float = 1.5, goal_term: str = "route") -> Scenario:
    """Return the map's standard mission with the map-scaled defaults, ``step_factor`` times the straight-line steps."""
    sc = Scenario.from_map(name, goal_term=goal_term)
    steps = sc.step_budget(step_factor)
    if max_steps is not None:
        steps = min(steps, max_steps)
    return replace(sc, steps=steps)


def _problem(mission: Scenario, horizon: int) -> Any:
    return replace(mission, horizon=horizon).problem()


def _tractable(method: str, horizon: int, cfg: BenchConfig, closed: bool) -> bool:
    if closed and method in _OPEN_ONLY:
        return False
    if method == "dp-full":
        ok = 5**horizon <= cfg.dp_full_max_leaves
        return ok and (not closed or horizon <= cfg.closed_dp_max_horizon)
    if method == "dp-pruned":
        return horizon <= (cfg.closed_dp_max_horizon if closed else cfg.dp_pruned_max_horizon)
    if method == "nlp-multistart" and closed:
        return horizon <= cfg.closed_multistart_max_horizon
    return True


def _planner(method: str, problem: Any) -> Planner:
    from magopt.guidance.planners.dp import DPPlanner
    from magopt.guidance.planners.nlp import IpoptOptions, NLPPlanner

    if method == "dp-full":
        return DPPlanner(problem, search="full")
    if method == "dp-pruned":
        return DPPlanner(problem, search="pruned")
    if method == "nlp-shift":
        return NLPPlanner(problem, init="shift")
    if method == "nlp-dp":
        return NLPPlanner(problem, init="dp")
    if method == "nlp-multistart":
        return NLPPlanner(problem, init="multistart")
    if method == "nlp-shift-mx":
        return NLPPlanner(problem, init="shift", backend="mx")
    if method == "nlp-shift-lbfgs":
        return NLPPlanner(problem, init="shift", ipopt=IpoptOptions(hessian="limited-memory"))
    raise InvalidInputError(f"unknown method {method!r}")


def _reference_poses(mission: Scenario, n: int) -> NDArray[np.float64]:
    """Noise-free receding-horizon path of a 5-step DP from the mission's start (n poses)."""
    from magopt.guidance.planners.dp import DPPlanner

    prob = _problem(mission, 5)
    dp = DPPlanner(prob)
    poses = [mission.start_pose]
    while len(poses) < n:
        plan = dp.plan(poses[-1])
        poses.append(prob.vehicle.step(poses[-1], plan.first)[0])
    return np.asarray(poses)


def _stats(x: Sequence[float] | NDArray[np.float64]) -> tuple[float, float]:
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return math.nan, math.nan
    return float(np.median(a)), float(np.percentile(a, 95))


# ------------------------------------------------------------------------------- open loop


def _open_loop(planner: Planner, problem: Any, poses: NDArray[np.float64]) -> dict[str, float]:
    planner.reset()
    times, costs, iters, fails = [], [], [], 0
    for pose in poses:
        plan = planner.plan(pose)
        times.append(plan.solve_time)
        c = float(problem.horizon_cost(pose, plan.omega)[0][0])
        costs.append(c)
        iters.append(float(plan.info.get("iterations", math.nan)))
        fails += plan.status.value not in _SUCCESS
    med, p95 = _stats(times)
    fin = np.asarray(costs)[np.isfinite(costs)]
    return {
        "open_median_ms": 1e3 * med, "open_p95_ms": 1e3 * p95,
        "planned_cost": float(np.mean(fin)) if fin.size else math.nan,
        "iterations": float(np.nanmean(iters)) if not np.all(np.isnan(iters)) else math.nan,
        "open_failure_rate": fails / len(poses),
    }


# ------------------------------------------------------------------------------- closed loop


@dataclass(frozen=True)
class _RunRecord:
    """What the tables need of one closed-loop run (JSON-friendly, see the job cache)."""

    cov_trace: list[float]
    error: list[float]
    plan_time: list[float]
    status: list[str]
    reached: bool
    path_length: float
    control_effort: float

    @property
    def steps(self) -> int:
        return len(self.plan_time)


def _closed_loop(planner: Planner, problem: Any, mission: Scenario, seeds: int, particles: int) -> list[_RunRecord]:
    from magopt.estimation.particle_filter import ParticleFilter
    from magopt.sim.closed_loop import simulate

    out = []
    for seed in range(seeds):
        pf = ParticleFilter(problem.map, problem.vehicle, n=particles, sigma=problem.sigma)
        run = simulate(problem, planner, pf, start=mission.start_pose, steps=mission.max_steps, rng=seed, p0=mission.p0)
        summ = run.summary()
        out.append(_RunRecord(
            run.cov_trace.tolist(), run.error.tolist(), run.plan_time.tolist(), list(run.status), bool(run.reached),
            float(summ["path_length"]), float(summ["control_effort"]),
        ))
    return out


def _closed_columns(runs: Sequence[_RunRecord], window: int) -> dict[str, Any]:
    from magopt.experiments.stats import mean_ci

    n = window + 1  # as Run.summary(window): the first window + 1 samples
    tr = np.array([float(np.mean(r.cov_trace[:n])) for r in runs])
    rmse = [float(np.sqrt(np.mean(np.square(r.error[:n])))) for r in runs]
    ci = mean_ci(tr)
    times = np.concatenate([np.asarray(r.plan_time) for r in runs]) if runs else np.zeros(0)
    statuses = [s for r in runs for s in r.status]
    med, p95 = _stats(times)
    return {
        "seeds": len(runs),
        "mean_cov_trace": float(ci.mean), "cov_trace_ci": float(ci.half_width),
        "rmse": float(np.mean(rmse)),
        "reached": float(np.mean([r.reached for r in runs])),
        "path_length": float(np.mean([r.path_length for r in runs])),
        "control_effort": float(np.mean([r.control_effort for r in runs])),
        "closed_failure_rate": (sum(s not in _SUCCESS for s in statuses) / len(statuses)) if statuses else math.nan,
        "closed_median_ms": 1e3 * med, "closed_p95_ms": 1e3 * p95,
        "_traces": tr,
    }


# ------------------------------------------------------------------------------- target 1


def _handwritten_ratio(mission: Scenario, horizon: int, steps: int) -> dict[str, float]:
    """Planner time per step vs a bare ``nlpsol`` solve of the same NLP along the same poses."""
    import casadi as ca

    from magopt.guidance.planners.nlp import NLPPlanner

    prob = _problem(mission, horizon)
    pl = NLPPlanner(prob, init="shift")
    H = prob.horizon
    veh = prob.vehicle
    warm = ca.nlpsol("hand_warm", "ipopt", pl.nlp, pl.ipopt.casadi_options(warm=True))
    cold = ca.nlpsol("hand_cold", "ipopt", pl.nlp, pl.ipopt.casadi_options(warm=False))
    pose = mission.start_pose
    t_plan, t_hand, it_plan, it_hand = [], [], [], []
    prev: dict[str, NDArray[np.float64]] | None = None
    for k in range(steps):
        plan = pl.plan(pose)
        # the hand-written loop: pack the arguments, shift the last solution (primal re-rolled, duals shifted)
        if prev is None:
            args = pl.nlp_arguments(pose, np.zeros(H))
            t0 = time.perf_counter()
            sol = cold(**args)
            t1 = time.perf_counter()
            stats = cold.stats()
        else:
            phi = prev["x"][:H]
            om = np.concatenate([phi[1:], phi[-1:]]) / veh.dt
            args = pl.nlp_arguments(pose, om)
            lx = prev["lam_x"]
            lxu = np.concatenate([lx[1:H], lx[H - 1 : H]])
            ms = lx[H:].reshape(3, H, order="F")
            lxs = np.concatenate([ms[:, 1:], ms[:, -1:]], axis=1).ravel(order="F")
            mg = prev["lam_g"].reshape(3, H, order="F")
            lg = np.concatenate([mg[:, 1:], mg[:, -1:]], axis=1).ravel(order="F")
            t0 = time.perf_counter()
            sol = warm(**args, lam_x0=np.concatenate([lxu, lxs]), lam_g0=lg)
            t1 = time.perf_counter()
            stats = warm.stats()
        prev = {key: np.asarray(sol[key], dtype=float).ravel() for key in ("x", "lam_x", "lam_g")}
        if k > 0:  # warm steps only
            t_plan.append(plan.solve_time)
            t_hand.append(t1 - t0)
            it_plan.append(plan.info["iterations"])
            it_hand.append(int(stats["iter_count"]))
        pose = veh.step(pose, plan.first)[0]
    mp = float(np.median(t_plan))
    mh = float(np.median(t_hand))
    return {"planner_ms": 1e3 * mp, "hand_ms": 1e3 * mh, "ratio": mp / mh,
            "planner_iters": float(np.median(it_plan)), "hand_iters": float(np.median(it_hand))}


# ------------------------------------------------------------------------------- driver


def run_bench(
    config: BenchConfig | None = None, out: str | Path = "magopt-bench", progress: bool = True, resume: bool = False
) -> BenchResult:
    """Run the DP-vs-NLP benchmark and write its table, CSV and figure.

    Parameters
    ----------
    config : BenchConfig, optional
        What to run; default the full benchmark (:meth:`BenchConfig.quick` for a one-minute version).
    out : str or Path
        Output folder (created).
    progress : bool
        Show a tqdm progress bar.
    resume : bool
        Reuse the jobs an earlier (interrupted) run with the same settings
        finished: every job's result is kept in ``out/cache/`` as it completes.

    Returns
    -------
    BenchResult
        Rows, targets, crossover horizons and the files written.
    """
    from tqdm.auto import tqdm

    cfg = BenchConfig() if config is None else config
    if not isinstance(cfg, BenchConfig):
        raise InvalidInputError(f"config must be a BenchConfig, got {type(cfg).__name__}")
    out = Path(out)
    t_start = time.perf_counter()
    missions = {m: _mission(m, cfg.max_steps, cfg.step_factor, cfg.goal_term) for m in cfg.maps}
    jobs: list[tuple[str, str, str, int, str]] = []  # kind, map, method, horizon, label
    for m in cfg.maps:
        for h in cfg.horizons:
            for method in cfg.methods:
                if _tractable(method, h, cfg, closed=False):
                    jobs.append(("open", m, method, h, f"open {m} h={h} {method}"))
    if 10 in cfg.horizons and "nlp-shift" in cfg.methods:
        jobs.append(("hand", "lab" if "lab" in cfg.maps else cfg.maps[0], "nlp-shift", 10, "hand-written nlpsol"))
    if cfg.seeds > 0:
        for m in cfg.maps:
            for h in cfg.closed_loop_horizons:
                for method in cfg.methods:
                    if _tractable(method, h, cfg, closed=True):
                        jobs.append(("closed", m, method, h, f"closed {m} h={h} {method}"))
    rows: dict[tuple[str, int, str], dict[str, Any]] = {}
    runs: dict[str, list[_RunRecord]] = {m: [] for m in cfg.maps}
    closed_runs: dict[tuple[str, int, str], list[_RunRecord]] = {}
    poses = {m: _reference_poses(missions[m], cfg.open_loop_states) for m in cfg.maps}
    hand: dict[str, float] | None = None
    planners: dict[tuple[str, int, str], Planner] = {}

    def get_planner(m: str, h: int, method: str) -> tuple[Planner, Any]:
        key = (m, h, method)
        if key not in planners:
            planners[key] = _planner(method, _problem(missions[m], h))
        pl = planners[key]
        return pl, pl.problem

    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)

    def cached(name: str, fingerprint: dict[str, Any], compute: Any) -> Any:
        path = cache / f"{name}.json"
        fp = {"magopt": __version__, **fingerprint}
        if cfg.goal_term != "cost_to_go":  # (left out at the earlier default: caches made with it stay valid)
            fp["goal_term"] = cfg.goal_term
        if resume and path.exists():
            data = json.loads(path.read_text())
            if data.get("fingerprint") == fp:
                return data["value"]
        value = compute()
        write_text(path, json.dumps({"fingerprint": fp, "value": value}))
        return value

    bar = tqdm(jobs, desc="dp vs nlp", disable=not progress, unit="job", smoothing=0.1)
    for kind, m, method, h, label in bar:
        bar.set_postfix_str(label)
        row = rows.setdefault((m, h, method), {"map": m, "horizon": h, "method": method})
        name = f"{kind}-{m}-h{h}-{method}"
        if kind == "open":
            row.update(cached(name, {"poses": poses[m].tolist()},
                              lambda m=m, h=h, method=method: _open_loop(*get_planner(m, h, method), poses[m])))
        elif kind == "hand":
            hand = cached(name, {"steps": cfg.target_steps},
                          lambda m=m, h=h: _handwritten_ratio(missions[m], h, cfg.target_steps))
        else:
            fp = {"seeds": cfg.seeds, "particles": cfg.particles, "steps": missions[m].max_steps}
            recs = cached(name, fp, lambda m=m, h=h, method=method: [
                dataclasses.asdict(r) for r in _closed_loop(*get_planner(m, h, method), missions[m], cfg.seeds,
                                                            cfg.particles)])
            rr = [_RunRecord(**r) for r in recs]
            closed_runs[(m, h, method)] = rr
            runs[m].extend(rr)
    bar.close()
    for m in cfg.maps:
        if not runs[m]:
            continue
        window = min(r.steps for r in runs[m])
        for (mm, h, method), rr in closed_runs.items():
            if mm == m:
                rows[(mm, h, method)].update(_closed_columns(rr, window))
    order = {name: i for i, name in enumerate(METHODS)}
    ordered = sorted(rows.values(), key=lambda r: (cfg.maps.index(r["map"]), r["horizon"], order[r["method"]]))
    for r in ordered:
        for k, _, _ in report.OPEN_COLUMNS + report.CLOSED_COLUMNS:
            r.setdefault(k, math.nan)
    crossover = {m: report.crossover(ordered, m) for m in cfg.maps}
    targets = report.targets(ordered, hand, cfg)
    fig = report.figure(ordered, cfg, crossover, out / "dp_vs_nlp_time.png")
    files = report.write_outputs(ordered, targets, crossover, hand, cfg, out, time.perf_counter() - t_start, fig)
    clean = tuple({k: v for k, v in r.items() if not k.startswith("_")} for r in ordered)
    return BenchResult(clean, tuple(targets), crossover, (*files, fig))
