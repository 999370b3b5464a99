"""The ``magopt`` command.

Subcommands: ``demo`` (the main job), ``run`` (one closed loop), ``map``
(``info``, ``build``, ``compare``), ``bench``, ``sweep`` and ``figures``.
Angles on the command line are in degrees (the help says so); everything
else is SI. Bad input exits with status 2 and one line naming the problem.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from magopt.errors import InvalidInputError, MagoptError

__all__ = ["default_mission", "main"]

#: Start pose (x, y, theta_deg) and goal (x, y) of the built-in maps' standard missions.
_MISSIONS: dict[str, tuple[tuple[float, float, float], tuple[float, float]]] = {
    # the paper's hardware run: from near (-2, 0.5) to (2, 2.5)
    "lab": ((-2.0, 0.5, 0.0), (2.0, 2.5)),
    # the paper's virtual scenario: past a single source at the origin
    "gaussian": ((-4.0, -4.0, 45.0), (4.0, 4.0)),
}


def default_mission(m: Any, name: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Default start pose and goal for a map.

    Built-in maps have a standard mission (``lab``: the paper's hardware run
    from (-2, 0.5) to (2, 2.5)); any other map goes from 15 % to 85 % of its
    extent along the diagonal, heading toward the goal.

    Parameters
    ----------
    m : MagneticMap
        The map.
    name : str, optional
        Built-in name, if any.

    Returns
    -------
    start : ndarray, shape (3,)
        ``[x, y, theta]`` in metres and radians.
    goal : ndarray, shape (2,)
        Metres.
    """
    if name in _MISSIONS:
        (sx, sy, sth), goal = _MISSIONS[name]
        return np.array([sx, sy, math.radians(sth)]), np.array(goal, dtype=float)
    (x0, x1), (y0, y1) = m.bounds
    s = np.array([x0 + 0.15 * (x1 - x0), y0 + 0.15 * (y1 - y0)])
    g = np.array([x0 + 0.85 * (x1 - x0), y0 + 0.85 * (y1 - y0)])
    th = math.atan2(g[1] - s[1], g[0] - s[0])
    return np.array([s[0], s[1], th]), g


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc


def add_problem_arguments(p: argparse.ArgumentParser) -> None:
    """Add the flags shared by ``run`` and ``sweep`` (map, mission, vehicle, filter, planner).

    Parameters
    ----------
    p : argparse.ArgumentParser
        Parser to extend.
    """
    p.add_argument("--map", default="lab", help="built-in map name (gaussian, lab, field) or a map file")
    p.add_argument("--start", nargs=3, type=float, metavar=("X", "Y", "THETA_DEG"), help="start pose (m, m, deg)")
    p.add_argument("--goal", nargs=2, type=float, metavar=("X", "Y"), help="goal (m)")
    p.add_argument("--w-obs", type=float, default=1.5, help="weight of the information term (default 1.5)")
    p.add_argument("--w-goal", type=float, default=1.0, help="weight of the goal term (default 1)")
    p.add_argument("--horizon", type=int, default=5, help="planning horizon, steps (default 5)")
    p.add_argument("--particles", type=int, default=1000, help="particle count (default 1000)")
    p.add_argument("--sigma", type=float, default=100.0, help="magnetometer noise std, nT (default 100)")
    p.add_argument("--speed", type=float, default=None, help="speed, m/s (default 0.05 x map scale / 0.25 m)")
    p.add_argument("--dt", type=float, default=1.0, help="step length, s (default 1)")
    p.add_argument("--sigma-xy", type=float, default=None, help="position noise per step, m (default speed*dt/5)")
    p.add_argument("--sigma-theta", type=float, default=1.0, help="heading noise per step, deg (default 1)")
    p.add_argument(
        "--p0", nargs=3, type=float, metavar=("SX", "SY", "STHETA_DEG"),
        help="initial filter std devs (m, m, deg); default 0.1 m x map scale, 2 deg",
    )
    p.add_argument("--actions", type=_floats, default=None, help="yaw rates in deg/s, comma-separated")
    p.add_argument("--metric", default="neg_logdet", help="Grammian metric (inv_det, neg_logdet, trace_inv, ...)")
    p.add_argument("--steps", type=int, default=None, help="maximum steps (default: 3x the straight-line steps)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def _scale(m: Any) -> float:
    """Map scale relative to the paper's 0.25 m lab grid (1.0 on the lab map)."""
    return max(m.spacing) / 0.25


def problem_from_args(args: argparse.Namespace) -> tuple[Any, np.ndarray, dict[str, Any]]:
    """Build the map, problem, start and filter settings from parsed flags.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed flags of :func:`add_problem_arguments`.

    Returns
    -------
    problem : GuidanceProblem
        The problem.
    start : ndarray, shape (3,)
        Start pose, m and rad.
    settings : dict
        ``particles``, ``p0`` (3x3 covariance), ``steps``, ``seed``, ``actions_deg``, ``map_name``.
    """
    import magopt as mo

    m = mo.maps.resolve(args.map)
    name = args.map if args.map in mo.maps.names() else None
    start, goal = default_mission(m, name)
    if args.start is not None:
        start = np.array([args.start[0], args.start[1], math.radians(args.start[2])])
    if args.goal is not None:
        goal = np.array(args.goal, dtype=float)
    scale = _scale(m)
    speed = 0.05 * scale if args.speed is None else args.speed
    sigma_xy = (0.2 * speed * args.dt) if args.sigma_xy is None else args.sigma_xy
    veh = mo.Unicycle(speed=speed, dt=args.dt, sigma_xy=sigma_xy, sigma_theta=math.radians(args.sigma_theta))
    prob = mo.GuidanceProblem(
        m, veh, goal=goal, w_goal=args.w_goal, w_obs=args.w_obs, horizon=args.horizon, metric=args.metric,
        sigma=args.sigma,
    )
    if not bool(m.contains(start[None, :2])[0]):
        raise InvalidInputError(f"start {start[:2].tolist()} is outside the map {m.bounds}")
    if args.p0 is not None:
        sx, sy, sth = args.p0
    else:
        sx = sy = 0.1 * scale
        sth = 2.0
    p0 = np.diag([sx**2, sy**2, math.radians(sth) ** 2])
    steps = args.steps
    if steps is None:
        steps = int(3 * math.ceil(float(np.hypot(*(goal - start[:2]))) / veh.step_length)) + 10
    if args.particles < 1:
        raise InvalidInputError(f"--particles must be >= 1, got {args.particles}")
    return prob, start, {
        "particles": args.particles, "p0": p0, "steps": steps, "seed": args.seed,
        "actions_deg": args.actions, "map_name": args.map,
    }


def _cmd_run(args: argparse.Namespace) -> int:
    import magopt as mo
    from magopt.guidance.planners import build_planner

    prob, start, st = problem_from_args(args)
    planner = build_planner(args.planner, prob, actions_deg=st["actions_deg"])
    pf = mo.ParticleFilter(prob.map, prob.vehicle, n=st["particles"], sigma=prob.sigma)
    run = mo.simulate(prob, planner, pf, start=start, steps=st["steps"], rng=st["seed"], p0=st["p0"],
                      progress=sys.stderr.isatty())
    summ = run.summary()
    _print_table([(args.planner, summ)])
    if args.json:
        out = {
            "summary": summ,
            "truth": run.truth.tolist(), "estimate": run.estimate.tolist(), "cov_trace": run.cov_trace.tolist(),
            "entropy": run.entropy.tolist(), "error": run.error.tolist(), "omega": run.omega.tolist(),
            "plan_time": run.plan_time.tolist(), "status": list(run.status),
            "settings": {"planner": args.planner, "map": args.map, "seed": args.seed, "start": start.tolist(),
                         "goal": prob.goal_xy.tolist(), "w_obs": prob.w_obs, "w_goal": prob.w_goal,
                         "horizon": prob.horizon},
        }
        Path(args.json).write_text(json.dumps(out, indent=1))
        print(f"wrote {args.json}")
    if args.plot:
        from magopt import plot

        plot.run_comparison(prob.map, [run], [args.planner], path=args.plot)
        print(f"wrote {args.plot}")
    return 0


_COLUMNS = (
    ("mean_cov_trace", "mean tr(P) [m^2]", "{:.4f}"),
    ("rmse", "RMSE [m]", "{:.3f}"),
    ("entropy_reduction", "H0-Hend [nat]", "{:+.2f}"),
    ("reached", "reached", "{}"),
    ("steps", "steps", "{}"),
    ("path_length", "path [m]", "{:.2f}"),
    ("mean_plan_time_s", "plan [ms]", "{:.2f}"),
    ("planner_failures", "fails", "{}"),
)


def _fmt(key: str, fmt: str, v: Any) -> str:
    if key == "mean_plan_time_s":
        v = 1e3 * float(v)
    return fmt.format(v)


def _print_table(rows: Sequence[tuple[str, dict[str, Any]]]) -> None:
    head = ["planner"] + [c[1] for c in _COLUMNS]
    body = [[lab] + [_fmt(k, f, s[k]) for k, _, f in _COLUMNS] for lab, s in rows]
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in body:
        print("| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |")


def _cmd_demo(args: argparse.Namespace) -> int:
    from magopt.experiments.demo import run_demo

    return run_demo(Path(args.out), seeds=args.seeds, quick=args.quick)


def _cmd_map_info(args: argparse.Namespace) -> int:
    import magopt as mo

    m = mo.maps.resolve(args.path)
    (x0, x1), (y0, y1) = m.bounds
    ny, nx = m.shape
    vals = m.values
    pts = np.c_[np.meshgrid(m.x, m.y)[0].ravel(), np.meshgrid(m.x, m.y)[1].ravel()]
    inside = m.contains(pts)
    g = m.gradient(pts[inside])
    gm = np.hypot(g[:, 0], g[:, 1])
    dx, dy = m.spacing
    print(f"map          {args.path}")
    print(f"grid         {nx} x {ny} nodes, spacing {dx:g} x {dy:g} m")
    print(f"extent       x = [{x0:g}, {x1:g}] m, y = [{y0:g}, {y1:g}] m")
    print(f"anomaly      min {np.nanmin(vals):.1f}, max {np.nanmax(vals):.1f}, mean {np.nanmean(vals):.1f} {m.units}")
    print(f"|gradient|   median {np.median(gm):.1f}, max {np.max(gm):.1f} {m.units}/m")
    print(f"heading      {'yes' if m.has_heading_model else 'no'}")
    print(f"valid nodes  {int(m.valid.sum())} of {nx * ny}")
    print(f"smoothing    {m.smoothing:g} {m.units} RMS")
    return 0


def _parser() -> argparse.ArgumentParser:
    from magopt import __version__

    ap = argparse.ArgumentParser(
        prog="magopt", description="Information-aware guidance for magnetic-anomaly navigation"
    )
    ap.add_argument("--version", action="version", version=f"magopt {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="the main job: compare planners on the built-in lab map")
    d.add_argument("--out", default="magopt-demo", help="output folder for figures and tables")
    d.add_argument("--seeds", type=int, default=3, help="number of paired seeds (default 3)")
    d.add_argument("--quick", action="store_true", help="fewer particles and seeds (a smoke run)")
    d.set_defaults(func=_cmd_demo)

    r = sub.add_parser("run", help="one closed-loop run")
    add_problem_arguments(r)
    r.add_argument("--planner", default="dp", help="dp, nlp, eer or goal")
    r.add_argument("--json", default=None, metavar="OUT", help="write summary and arrays as JSON")
    r.add_argument("--plot", default=None, metavar="OUT.png", help="write a figure of the run")
    r.set_defaults(func=_cmd_run)

    mp = sub.add_parser("map", help="map tools: info, build, compare")
    msub = mp.add_subparsers(dest="map_command", required=True)
    mi = msub.add_parser("info", help="describe a map file or built-in map")
    mi.add_argument("path", help="map file (.nc, .csv, .npz) or built-in name")
    mi.set_defaults(func=_cmd_map_info)
    _add_optional_subcommands(sub, msub)
    return ap


def _add_optional_subcommands(sub: Any, msub: Any) -> None:
    """Add the subcommands whose implementations live in their own modules."""
    from magopt.cli import map_cmd as _cli_map
    from magopt.experiments import bench
    from magopt.experiments import runner as experiments

    _cli_map.add_map_build_parser(msub)
    _cli_map.add_map_compare_parser(msub)
    bench.add_bench_parser(sub)
    experiments.add_sweep_parser(sub)
    experiments.add_figures_parser(sub)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``magopt`` command.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0 on success, 2 on bad input or a failed operation.
    """
    ap = _parser()
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        code = int(args.func(args))
    except (MagoptError, OSError) as exc:
        print(f"magopt: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("magopt: interrupted", file=sys.stderr)
        return 130
    if args.command == "demo":
        print(f"done in {time.perf_counter() - t0:.1f} s")
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
