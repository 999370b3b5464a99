"""Guidance: the observability objectives, the shared :class:`GuidanceProblem` and its planners.

Third wing of the data flow: imports from :mod:`magopt.maps` and
:mod:`magopt.estimation`, never from the simulator, experiments or CLI.
"""

from magopt.guidance.problem import GuidanceProblem

__all__ = ["GuidanceProblem"]
