"""magopt: optimal-control formulations for information-aware magnetic-anomaly navigation.

The public names are re-exported here; see the README for a tour and docs/architecture.md for the layout.
"""

from magopt import errors, maps
from magopt.errors import MagoptError
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.grid_belief import GridBelief
from magopt.estimation.grid_filter import GridFilter
from magopt.estimation.particle_filter import ParticleFilter
from magopt.estimation.sensor import Magnetometer
from magopt.estimation.vehicle import Unicycle
from magopt.guidance.planners.base import Plan, Planner, PlanStatus
from magopt.guidance.planners.dp import DPPlanner
from magopt.guidance.planners.eer import EERPlanner
from magopt.guidance.planners.goal import GoalPlanner
from magopt.guidance.planners.nlp import NLPPlanner
from magopt.guidance.problem import GuidanceProblem
from magopt.maps import survey
from magopt.maps.grid import MagneticMap
from magopt.sim.closed_loop import simulate
from magopt.sim.online import Command, Navigator, Odometry
from magopt.sim.run import Run, load_run
from magopt.sim.scenario import Scenario

__all__ = [
    "Command",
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
    "Navigator",
    "Odometry",
    "ParticleBelief",
    "ParticleFilter",
    "Plan",
    "PlanStatus",
    "Planner",
    "Run",
    "Scenario",
    "Unicycle",
    "errors",
    "load_run",
    "maps",
    "simulate",
    "survey",
]
__version__ = "0.1.0"
