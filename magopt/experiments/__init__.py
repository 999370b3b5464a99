"""Experiments: parameter sweeps, their durable store, statistics, figures and the DP-vs-NLP benchmark.

Fifth wing of the data flow; the command line (:mod:`magopt.cli`) sits on top of it.

* :mod:`~magopt.experiments.config` — :class:`PlannerSpec`, :class:`SweepConfig`;
* :mod:`~magopt.experiments.runner` — :func:`sweep` (with :mod:`~magopt.experiments.tasks`,
  :mod:`~magopt.experiments.executors` and :mod:`~magopt.experiments.store`);
* :mod:`~magopt.experiments.results` — :func:`open_results`, :func:`runs_from_dataset`;
* :mod:`~magopt.experiments.stats`, :mod:`~magopt.experiments.figures` (:func:`write_figures`),
  :mod:`~magopt.experiments.tables`;
* :mod:`~magopt.experiments.bench` — the DP-vs-NLP benchmark; :mod:`~magopt.experiments.demo` — ``magopt demo``.
"""

from magopt.experiments.config import PlannerSpec, SweepConfig
from magopt.experiments.figures import write_figures
from magopt.experiments.results import open_results, runs_from_dataset
from magopt.experiments.runner import sweep

__all__ = ["PlannerSpec", "SweepConfig", "open_results", "runs_from_dataset", "sweep", "write_figures"]
