"""magopt: optimal-control formulations for information-aware magnetic-anomaly navigation.

The public names are re-exported here; see DESIGN.md and the README for the tour.
"""

from magopt import errors, maps, survey
from magopt.belief import GridBelief, ParticleBelief
from magopt.errors import MagoptError
from magopt.filters import GridFilter, ParticleFilter
from magopt.map import MagneticMap
from magopt.planners.base import Plan, Planner, PlanStatus
from magopt.planners.dp import DPPlanner
from magopt.planners.eer import EERPlanner
from magopt.planners.goal import GoalPlanner
from magopt.planners.nlp import NLPPlanner
from magopt.problem import GuidanceProblem
from magopt.sensor import Magnetometer
from magopt.sim import Run, simulate
from magopt.vehicle import Unicycle

__all__ = [
    "DPPlanner",
    "EERPlanner",
    "GoalPlanner",
    "GridBelief",
    "GridFilter",
    "GuidanceProblem",
    "MagneticMap",
    "Magnetometer",
    "MagoptError",
    "NLPPlanner",
    "ParticleBelief",
    "ParticleFilter",
    "Plan",
    "PlanStatus",
    "Planner",
    "Run",
    "Unicycle",
    "errors",
    "maps",
    "simulate",
    "survey",
]
__version__ = "0.1.0"
