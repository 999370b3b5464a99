"""Estimation: the vehicle and sensor models, beliefs and the filters that update them.

Second wing of the data flow: imports only from :mod:`magopt.maps` and the
package's top-level helpers (errors, rng, validation).
"""

from magopt.estimation.belief import Belief, ParticleBelief
from magopt.estimation.grid_belief import GridBelief
from magopt.estimation.grid_filter import GridFilter
from magopt.estimation.particle_filter import ParticleFilter
from magopt.estimation.sensor import Magnetometer
from magopt.estimation.vehicle import Unicycle

__all__ = ["Belief", "GridBelief", "GridFilter", "Magnetometer", "ParticleBelief", "ParticleFilter", "Unicycle"]
