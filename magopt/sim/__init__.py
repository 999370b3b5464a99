"""Simulation: missions (:class:`Scenario`), the closed loop (truth, sensor, filter, planner) and its :class:`Run`.

Fourth wing of the data flow: calls planners only through the
:class:`~magopt.guidance.planners.base.Planner` interface and filters through the
:class:`~magopt.estimation.filtering.Filter` protocol (re-exported here).
"""

from magopt.estimation.filtering import Filter
from magopt.sim.closed_loop import simulate
from magopt.sim.online import Command, Navigator, Odometry
from magopt.sim.run import Run, load_run, save_run
from magopt.sim.scenario import MISSIONS, Scenario, default_mission, map_scale

__all__ = [
    "MISSIONS", "Command", "Filter", "Navigator", "Odometry", "Run", "Scenario", "default_mission", "load_run",
    "map_scale", "save_run", "simulate",
]
