"""Argument helpers shared by the subcommands: list parsers and the mission flags of ``run`` and ``sweep``.

Angles on the command line are in degrees; :func:`scenario_from_args`
converts them to the radians of :class:`~magopt.sim.scenario.Scenario`.
"""

from __future__ import annotations

import argparse
import math

from magopt.sim.scenario import Scenario

__all__ = ["add_problem_arguments", "floats", "names", "scenario_from_args"]


def floats(text: str) -> list[float]:
    """Parse comma-separated numbers (an argparse ``type``).

    Parameters
    ----------
    text : str
        E.g. ``"-45,0,45"``.

    Returns
    -------
    list of float
        The numbers (empty items skipped).
    """
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc


def names(text: str) -> list[str]:
    """Parse comma-separated planner names (an argparse ``type``).

    Parameters
    ----------
    text : str
        E.g. ``"goal,dp"``.

    Returns
    -------
    list of str
        The names (at least one).
    """
    out = [v.strip() for v in text.split(",") if v.strip()]
    if not out:
        raise argparse.ArgumentTypeError(f"expected comma-separated planner names, got {text!r}")
    return out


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
    p.add_argument("--actions", type=floats, default=None, help="yaw rates in deg/s, comma-separated")
    p.add_argument("--metric", default="neg_logdet", help="Grammian metric (inv_det, neg_logdet, trace_inv, ...)")
    p.add_argument("--steps", type=int, default=None, help="maximum steps (default: 3x the straight-line steps)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Build the mission of the parsed flags of :func:`add_problem_arguments`.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed flags (angles in degrees).

    Returns
    -------
    Scenario
        The mission, in SI units.
    """
    start = None if args.start is None else (args.start[0], args.start[1], math.radians(args.start[2]))
    p0 = None if args.p0 is None else (args.p0[0], args.p0[1], math.radians(args.p0[2]))
    return Scenario.from_map(
        args.map, start=start, goal=args.goal, w_goal=args.w_goal, w_obs=args.w_obs, horizon=args.horizon,
        metric=args.metric, sigma=args.sigma, speed=args.speed, dt=args.dt, sigma_xy=args.sigma_xy,
        sigma_theta=math.radians(args.sigma_theta), p0_std=p0, particles=args.particles, steps=args.steps,
        seed=args.seed, actions_deg=None if args.actions is None else tuple(args.actions),
    )
