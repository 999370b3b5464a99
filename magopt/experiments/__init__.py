"""Experiments: parameter sweeps, their durable store, statistics, figures and the DP-vs-NLP benchmark.

Fifth wing of the data flow; the command line (:mod:`magopt.cli`) sits on top of it.
"""

from magopt.experiments.runner import PlannerSpec, SweepConfig, open_results, runs_from_dataset, sweep, write_figures

__all__ = ["PlannerSpec", "SweepConfig", "open_results", "runs_from_dataset", "sweep", "write_figures"]
