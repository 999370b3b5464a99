"""DP versus NLP benchmark: solve time per step, planned cost, IPOPT behaviour and closed loop.

``magopt bench [--quick] [--out DIR]`` (also ``python benchmarks/dp_vs_nlp.py``)
runs, on the built-in ``gaussian`` and ``lab`` maps and for each horizon:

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
horizon where the NLP becomes cheaper than exhaustive DP marked).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import itertools
import json
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magopt import __version__
from magopt.errors import InvalidInputError
from magopt.guidance.planners.base import Planner

__all__ = ["METHODS", "BenchConfig", "BenchResult", "add_bench_parser", "main", "run_bench"]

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

    def __post_init__(self) -> None:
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


@dataclass(frozen=True)
class _Mission:
    name: str
    problem_args: dict[str, Any]
    start: NDArray[np.float64]
    p0: NDArray[np.float64]
    steps: int


def _mission(name: str, max_steps: int | None, step_factor: float = 1.5) -> _Mission:
    import magopt as mo
    from magopt.cli.app import default_mission

    m = mo.maps.builtin(name)
    start, goal = default_mission(m, name)
    scale = max(m.spacing) / 0.25
    speed = 0.05 * scale
    veh = mo.Unicycle(speed=speed, dt=1.0, sigma_xy=0.2 * speed, sigma_theta=math.radians(1.0))
    steps = int(step_factor * math.ceil(float(np.hypot(*(goal - start[:2]))) / veh.step_length)) + 10
    if max_steps is not None:
        steps = min(steps, max_steps)
    p0 = np.diag([(0.1 * scale) ** 2, (0.1 * scale) ** 2, math.radians(2.0) ** 2])
    return _Mission(name, {"map": m, "vehicle": veh, "goal": goal}, start, p0, steps)


def _problem(mission: _Mission, horizon: int) -> Any:
    import magopt as mo

    return mo.GuidanceProblem(horizon=horizon, **mission.problem_args)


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


def _reference_poses(mission: _Mission, n: int) -> NDArray[np.float64]:
    """Noise-free receding-horizon path of a 5-step DP from the mission's start (n poses)."""
    from magopt.guidance.planners.dp import DPPlanner

    prob = _problem(mission, 5)
    dp = DPPlanner(prob)
    poses = [mission.start.copy()]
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


def _closed_loop(planner: Planner, problem: Any, mission: _Mission, seeds: int, particles: int) -> list[_RunRecord]:
    from magopt.estimation.particle_filter import ParticleFilter
    from magopt.sim.closed_loop import simulate

    out = []
    for seed in range(seeds):
        pf = ParticleFilter(problem.map, problem.vehicle, n=particles, sigma=problem.sigma)
        run = simulate(problem, planner, pf, start=mission.start, steps=mission.steps, rng=seed, p0=mission.p0)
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


def _handwritten_ratio(mission: _Mission, horizon: int, steps: int) -> dict[str, float]:
    """Planner time per step vs a bare ``nlpsol`` solve of the same NLP along the same poses."""
    import casadi as ca

    from magopt.guidance.planners.nlp import NLPPlanner

    prob = _problem(mission, horizon)
    pl = NLPPlanner(prob, init="shift")
    H = prob.horizon
    veh = prob.vehicle
    warm = ca.nlpsol("hand_warm", "ipopt", pl.nlp, pl.ipopt.casadi_options(warm=True))
    cold = ca.nlpsol("hand_cold", "ipopt", pl.nlp, pl.ipopt.casadi_options(warm=False))
    pose = mission.start.copy()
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


# ------------------------------------------------------------------------------- analysis


def _crossover(rows: Sequence[dict[str, Any]], map_name: str) -> float:
    """Horizon where nlp-shift's median time falls below dp-full's (log-linear interpolation)."""
    def series(method: str) -> dict[int, float]:
        return {r["horizon"]: r["open_median_ms"] for r in rows
                if r["map"] == map_name and r["method"] == method and math.isfinite(r.get("open_median_ms", math.nan))}

    dp, nlp = series("dp-full"), series("nlp-shift")
    hs = sorted(set(dp) & set(nlp))
    for a, b in itertools.pairwise(hs):
        da = math.log(dp[a]) - math.log(nlp[a])
        db = math.log(dp[b]) - math.log(nlp[b])
        if da < 0 <= db:
            return a + (b - a) * (-da) / (db - da)
    if hs and math.log(dp[hs[0]]) >= math.log(nlp[hs[0]]):
        return float(hs[0])
    return math.nan


def _targets(
    rows: Sequence[dict[str, Any]], hand: dict[str, float] | None, cfg: BenchConfig
) -> list[tuple[str, bool, str]]:
    from magopt.experiments.stats import paired_test

    out: list[tuple[str, bool, str]] = []
    if hand is not None:
        ok = hand["ratio"] <= 1.5
        out.append((
            "warm NLP (h=10) within 1.5x of a hand-written nlpsol solve", ok,
            f"planner {hand['planner_ms']:.2f} ms vs nlpsol {hand['hand_ms']:.2f} ms per step "
            f"(ratio {hand['ratio']:.2f}; iterations {hand['planner_iters']:.0f} vs {hand['hand_iters']:.0f})",
        ))
    parts, oks = [], []
    for m in cfg.maps:
        n20 = [r for r in rows if r["map"] == m and r["method"] == "nlp-shift" and r["horizon"] == 20]
        d8 = [r for r in rows if r["map"] == m and r["method"] == "dp-full" and r["horizon"] == 8]
        if n20 and d8 and math.isfinite(n20[0]["open_median_ms"]) and math.isfinite(d8[0]["open_median_ms"]):
            a, b = n20[0]["open_median_ms"], d8[0]["open_median_ms"]
            oks.append(a < b)
            parts.append(f"{m}: {a:.1f} ms vs {b:.1f} ms ({b / a:.1f}x)")
    if parts:
        out.append(("NLP at h=20 cheaper per step than exhaustive DP at h=8", all(oks), "; ".join(parts)))
    parts, oks = [], []
    for m in cfg.maps:
        for h in cfg.closed_loop_horizons:
            dp = [r for r in rows if r["map"] == m and r["horizon"] == h and r["method"] in ("dp-full", "dp-pruned")
                  and "_traces" in r]
            nl = [r for r in rows if r["map"] == m and r["horizon"] == h and r["method"] == "nlp-dp" and "_traces" in r]
            if not dp or not nl or len(nl[0]["_traces"]) < 2:
                continue
            t = paired_test(nl[0]["_traces"], dp[0]["_traces"])
            # one-sided p of "NLP worse" from the two-sided paired t-test
            p_worse = t.t_pvalue / 2 if t.mean_difference > 0 else 1 - t.t_pvalue / 2
            ok = t.mean_difference <= 0 or p_worse >= 0.05
            oks.append(ok)
            parts.append(f"{m} h={h}: {nl[0]['mean_cov_trace']:.4g} vs {dp[0]['mean_cov_trace']:.4g} m^2 "
                         f"(diff {t.mean_difference:+.2g}, p(worse)={p_worse:.2f}, n={t.n})")
    if parts:
        out.append(("DP-seeded NLP closed-loop mean tr(P) no worse than DP", all(oks), "; ".join(parts)))
    return out


# ------------------------------------------------------------------------------- outputs


_OPEN_COLS = (
    ("open_median_ms", "median [ms]", "{:.2f}"), ("open_p95_ms", "p95 [ms]", "{:.2f}"),
    ("planned_cost", "planned cost", "{:.3f}"), ("iterations", "IPOPT iters", "{:.1f}"),
    ("open_failure_rate", "fail rate", "{:.0%}"),
)
_CLOSED_COLS = (
    ("seeds", "seeds", "{:d}"), ("mean_cov_trace", "mean tr(P) [m^2]", "{:.4g}"),
    ("cov_trace_ci", "+-95%", "{:.2g}"), ("rmse", "RMSE [m]", "{:.3f}"), ("reached", "reached", "{:.0%}"),
    ("path_length", "path [m]", "{:.2f}"), ("control_effort", "effort [rad]", "{:.1f}"),
    ("closed_failure_rate", "fail rate", "{:.1%}"), ("closed_median_ms", "median [ms]", "{:.2f}"),
    ("closed_p95_ms", "p95 [ms]", "{:.2f}"),
)


def _cell(fmt: str, v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(int(v) if fmt == "{:d}" else v)


def _markdown_table(rows: Sequence[dict[str, Any]], cols: Sequence[tuple[str, str, str]], need: str) -> list[str]:
    head = ["map", "h", "method"] + [c[1] for c in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        if not math.isfinite(float(r.get(need, math.nan))):
            continue
        lines.append("| " + " | ".join([r["map"], str(r["horizon"]), r["method"]]
                                        + [_cell(f, r.get(k)) for k, _, f in cols]) + " |")
    return lines


def _write_outputs(
    rows: Sequence[dict[str, Any]], targets: Sequence[tuple[str, bool, str]], crossover: dict[str, float],
    hand: dict[str, float] | None, cfg: BenchConfig, out: Path, seconds: float, figure: Path | None,
) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    keys = ["map", "horizon", "method"] + [k for k, _, _ in _OPEN_COLS] + [k for k, _, _ in _CLOSED_COLS]
    csv_path = out / "dp_vs_nlp.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for r in rows:
            w.writerow([r.get(k, "") if not (isinstance(r.get(k), float) and math.isnan(r[k])) else "" for k in keys])
    lines = [
        "# DP vs NLP benchmark",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; "
        f"load average at the end {os.getloadavg()[0]:.1f}; wall time {seconds:.0f} s.",
        f"Config: maps {', '.join(cfg.maps)}; horizons {list(cfg.horizons)}; {cfg.open_loop_states} open-loop poses; "
        f"closed loop at horizons {list(cfg.closed_loop_horizons)} over {cfg.seeds} paired seeds, "
        f"{cfg.particles} particles.",
        "",
        "## Open loop (same poses for every method)",
        "",
        *_markdown_table(rows, _OPEN_COLS, "open_median_ms"),
        "",
        "Planned cost: the problem's horizon cost of each plan from the same pose, mean over the poses (lower is "
        "better). Fail rate: plans whose status is not a success (fallback, infeasible).",
        "",
    ]
    if cfg.seeds > 0:
        lines += [
            "## Closed loop (particle filter, paired seeds)",
            "",
            *_markdown_table(rows, _CLOSED_COLS, "mean_cov_trace"),
            "",
            "mean tr(P) and RMSE over the common window of each map (the steps every run on it has); path length, "
            "control effort (sum |omega| dt) and goal reached over the whole run.",
            "",
        ]
    lines += ["## Crossover", ""]
    for m, h in crossover.items():
        txt = f"NLP (shift) cheaper per step than exhaustive DP from horizon ~{h:.1f}" if math.isfinite(h) else (
            "no crossover in the measured horizons")
        lines.append(f"- {m}: {txt}")
    if figure is not None:
        lines += ["", f"![solve time vs horizon]({figure.name})"]
    lines += ["", "## Targets", ""]
    for name, ok, detail in targets:
        lines.append(f"- **{'PASS' if ok else 'FAIL'}** {name}: {detail}")
    md = out / "dp_vs_nlp.md"
    md.write_text("\n".join(lines) + "\n")
    return [md, csv_path]


_STYLE = {
    "dp-full": ("tab:red", "o", "-"), "dp-pruned": ("tab:orange", "s", "-"), "nlp-shift": ("tab:blue", "o", "--"),
    "nlp-dp": ("tab:purple", "^", "--"), "nlp-multistart": ("tab:green", "v", "--"),
    "nlp-shift-mx": ("tab:gray", "x", ":"), "nlp-shift-lbfgs": ("tab:brown", "+", ":"),
}


def _figure(rows: Sequence[dict[str, Any]], cfg: BenchConfig, crossover: dict[str, float], path: Path) -> Path:
    import matplotlib

    if not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cfg.maps), figsize=(5.2 * len(cfg.maps), 4.2), sharey=True, squeeze=False)
    for ax, m in zip(axes[0], cfg.maps, strict=True):
        for method in cfg.methods:
            pts = sorted((r["horizon"], r["open_median_ms"], r["open_p95_ms"]) for r in rows
                         if r["map"] == m and r["method"] == method
                         and math.isfinite(r.get("open_median_ms", math.nan)))
            if not pts:
                continue
            h, med, p95 = (np.array(v) for v in zip(*pts, strict=True))
            color, marker, ls = _STYLE[method]
            ax.errorbar(h, med, yerr=[np.zeros_like(med), np.maximum(p95 - med, 0)], color=color, marker=marker,
                        ls=ls, capsize=2, label=method)
        xh = crossover.get(m, math.nan)
        if math.isfinite(xh):
            ax.axvline(xh, color="k", lw=0.8, ls="-.")
            ax.annotate(f"NLP < exhaustive DP\nfrom h ~ {xh:.1f}", (xh, 0.95), xycoords=("data", "axes fraction"),
                        xytext=(4, -4), textcoords="offset points", va="top", fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("horizon H [steps]")
        ax.set_title(f"{m} map")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("solve time per step [ms] (median, bar to p95)")
    axes[0][-1].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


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
    missions = {m: _mission(m, cfg.max_steps, cfg.step_factor) for m in cfg.maps}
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
        if resume and path.exists():
            data = json.loads(path.read_text())
            if data.get("fingerprint") == fp:
                return data["value"]
        value = compute()
        path.write_text(json.dumps({"fingerprint": fp, "value": value}))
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
            fp = {"seeds": cfg.seeds, "particles": cfg.particles, "steps": missions[m].steps}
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
        for k, _, _ in _OPEN_COLS + _CLOSED_COLS:
            r.setdefault(k, math.nan)
    crossover = {m: _crossover(ordered, m) for m in cfg.maps}
    targets = _targets(ordered, hand, cfg)
    fig = _figure(ordered, cfg, crossover, out / "dp_vs_nlp_time.png")
    files = _write_outputs(ordered, targets, crossover, hand, cfg, out, time.perf_counter() - t_start, fig)
    clean = tuple({k: v for k, v in r.items() if not k.startswith("_")} for r in ordered)
    return BenchResult(clean, tuple(targets), crossover, (*files, fig))


def _print_summary(res: BenchResult) -> None:
    md = [f for f in res.files if f.suffix == ".md"]
    if md:
        print(md[0].read_text())
    for name, ok, detail in res.targets:
        print(f"{'PASS' if ok else 'FAIL'}  {name}: {detail}")
    print("wrote " + ", ".join(str(f) for f in res.files))


def _cmd_bench(args: argparse.Namespace) -> int:
    cfg = BenchConfig.quick() if args.quick else BenchConfig()
    if args.seeds is not None:
        cfg = replace(cfg, seeds=int(args.seeds))
    res = run_bench(cfg, out=args.out, progress=True, resume=bool(args.resume))
    _print_summary(res)
    return 0


def add_bench_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``magopt bench`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``magopt`` subcommand registry.

    Returns
    -------
    argparse.ArgumentParser
        The new parser (its ``func`` runs the benchmark and returns the exit status).
    """
    p = subparsers.add_parser(
        "bench", help="DP vs NLP benchmark: solve time per step, planned cost, closed loop (table + figure)",
        description="Benchmark DPPlanner (full, pruned) against NLPPlanner (shift, dp-seeded, multistart) on the "
                    "gaussian and lab maps for horizons 3..20; writes dp_vs_nlp.md/.csv/_time.png and prints "
                    "PASS/FAIL per target.",
    )
    p.add_argument("--quick", action="store_true", help="the one-minute version (fewer horizons, poses and seeds)")
    p.add_argument("--out", default="magopt-bench", help="output folder (default magopt-bench)")
    p.add_argument("--seeds", type=int, default=None, help="closed-loop seeds (default 20; quick 3; 0 skips)")
    p.add_argument("--resume", action="store_true",
                   help="reuse the jobs an interrupted run with the same settings finished (OUT/cache/)")
    p.set_defaults(func=_cmd_bench)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark from the command line (``python benchmarks/dp_vs_nlp.py [--quick]``).

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status (0).
    """
    ap = argparse.ArgumentParser(prog="dp_vs_nlp", description="DP vs NLP benchmark")
    sub = ap.add_subparsers(dest="command")
    add_bench_parser(sub)
    args = ap.parse_args(["bench", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))

