"""Simulation: the closed loop (truth, sensor, filter, planner) and its :class:`Run` record.

Fourth wing of the data flow: calls planners only through the
:class:`~magopt.guidance.planners.base.Planner` interface.
"""

from magopt.sim.closed_loop import Filter, Run, simulate

__all__ = ["Filter", "Run", "simulate"]
