"""Argument helpers shared by the subcommands: list parsers and the mission flags of ``run`` and ``sweep``.

Angles on the command line are in degrees; :func:`scenario_from_args`
converts them to the radians of :class:`~magopt.sim.scenario.Scenario`.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from magopt.guidance.metrics import METRICS
from magopt.guidance.problem import GOAL_TERMS
from magopt.sim.scenario import PRESETS, Scenario

__all__ = [
    "add_problem_arguments", "fill_policy", "floats", "names", "preset_settings", "scenario_from_args", "with_preset",
]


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
    p.add_argument("--metric", default="neg_logdet", choices=METRICS,
                   help="information metric (default neg_logdet; see magopt.guidance.metrics)")
    p.add_argument("--steps", type=int, default=None, help="maximum steps (default: 3x the straight-line steps)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    # --- issue 11B: presets and the magnetometer rate (flags left at their defaults take the preset's values)
    p.add_argument("--preset", default=None, choices=sorted(PRESETS),
                   help="a named mission (hardware: the paper's hardware run on the lab map, 0.2 m/s, yaw rates "
                        "-10,0,10 deg/s, magnetometer 0.25 Hz raised to 0.5 Hz where informative); flags given "
                        "explicitly override it")
    p.add_argument("--sensor-rate", type=float, default=None, metavar="HZ",
                   help="magnetometer reading rate, Hz (default: every step)")
    p.add_argument("--sensor-rate-high", type=float, default=None, metavar="HZ",
                   help="faster reading rate where the planner flags high information (adaptive rate), Hz")
    p.add_argument("--viability", action="store_true",
                   help="terminal viability: every plan must end in the goal disk or able to circle at the largest "
                        "yaw rate inside the map (off by default; see Scenario.viability)")
    p.add_argument("--stop-at-goal", action="store_true",
                   help="plans end at the goal: near it the planner plans only the steps left (off by default; "
                        "see Scenario.stop_at_goal)")
    p.add_argument("--goal-term", choices=GOAL_TERMS, default="route",
                   help="goal term: route (default: the rest of the way at the information of the best route), "
                        "cost_to_go (at the map's median information) or progress/discounted (see "
                        "GuidanceProblem.goal_term)")
    p.set_defaults(_problem_defaults={a.dest: a.default for a in p._actions if a.dest != "help"})
    # --- end issue 11B


def preset_settings(args: argparse.Namespace) -> dict[str, Any]:
    """Return the flag values of ``--preset`` for the flags left at their defaults (CLI units: degrees).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed flags of :func:`add_problem_arguments`.

    Returns
    -------
    dict
        Flag destination to value, empty without ``--preset``: a flag given
        explicitly (any value other than its default) keeps its value.
    """
    name = getattr(args, "preset", None)
    if name is None:
        return {}
    ps = PRESETS[name]
    flags: dict[str, Any] = {
        "map": ps.get("map"), "goal": ps.get("goal"), "w_obs": ps.get("w_obs"), "w_goal": ps.get("w_goal"),
        "horizon": ps.get("horizon"), "particles": ps.get("particles"), "sigma": ps.get("sigma"),
        "speed": ps.get("speed"), "dt": ps.get("dt"), "sigma_xy": ps.get("sigma_xy"), "metric": ps.get("metric"),
        "steps": ps.get("steps"), "sensor_rate": ps.get("sensor_rate"), "sensor_rate_high": ps.get("sensor_rate_high"),
        "viability": ps.get("viability"), "stop_at_goal": ps.get("stop_at_goal"),
    }
    if "sigma_theta" in ps:
        flags["sigma_theta"] = math.degrees(ps["sigma_theta"])
    if "start" in ps:
        x, y, th = ps["start"]
        flags["start"] = [x, y, math.degrees(th)]
    if "p0_std" in ps:
        sx, sy, sth = ps["p0_std"]
        flags["p0"] = [sx, sy, math.degrees(sth)]
    if "actions_deg" in ps:
        flags["actions"] = list(ps["actions_deg"])
    defaults: dict[str, Any] = getattr(args, "_problem_defaults", {})
    return {
        k: val for k, val in flags.items()
        if val is not None and k in defaults and getattr(args, k) == defaults[k]
    }


def with_preset(args: argparse.Namespace) -> argparse.Namespace:
    """Return a copy of the parsed flags with ``--preset`` applied (:func:`preset_settings`).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed flags.

    Returns
    -------
    argparse.Namespace
        The flags, the preset's values filled in where a flag was left at its default.
    """
    return argparse.Namespace(**{**vars(args), **preset_settings(args)})


def fill_policy(text: str) -> str | float:
    """Parse ``--fill``: ``nearest``, ``mask`` or a number of nT (the ``fill=`` policy of ``MagneticMap``).

    Parameters
    ----------
    text : str
        The flag's value.

    Returns
    -------
    str or float
        The policy.
    """
    if text in ("nearest", "mask"):
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--fill takes nearest, mask or a number of nT, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"--fill must be a finite number of nT, got {text!r}")
    return value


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
    args = with_preset(args)
    start = None if args.start is None else (args.start[0], args.start[1], math.radians(args.start[2]))
    p0 = None if args.p0 is None else (args.p0[0], args.p0[1], math.radians(args.p0[2]))
    source: Any = args.map
    if getattr(args, "fill", None) is not None:  # 14A: `run --fill` (NaN nodes of a map file)
        from magopt.maps.catalog import resolve

        source = resolve(args.map, fill=args.fill)
    return Scenario.from_map(
        source, start=start, goal=args.goal, w_goal=args.w_goal, w_obs=args.w_obs, horizon=args.horizon,
        metric=args.metric, sigma=args.sigma, speed=args.speed, dt=args.dt, sigma_xy=args.sigma_xy,
        sigma_theta=math.radians(args.sigma_theta), p0_std=p0, particles=args.particles, steps=args.steps,
        seed=args.seed, actions_deg=None if args.actions is None else tuple(args.actions),
        sensor_rate=getattr(args, "sensor_rate", None), sensor_rate_high=getattr(args, "sensor_rate_high", None),
        viability=bool(getattr(args, "viability", False)), stop_at_goal=bool(getattr(args, "stop_at_goal", False)),
        goal_term=getattr(args, "goal_term", "route"),
    )
