"""Estimation: the vehicle and sensor models, beliefs and the filters that update them.

Second wing of the data flow: imports only from :mod:`magopt.maps` and the
package's top-level helpers (errors, rng, validation). Every filter satisfies
:class:`~magopt.estimation.filtering.Filter` (checked by
:func:`magopt.testing.check_filter`); see ``docs/architecture.md``.
"""

from magopt.estimation.belief import Belief, ParticleBelief
from magopt.estimation.filtering import Filter, FilterEvent, FilterEvents
from magopt.estimation.grid_belief import GridBelief
from magopt.estimation.grid_filter import GridFilter
from magopt.estimation.particle_filter import ParticleFilter
from magopt.estimation.sensor import Magnetometer
from magopt.estimation.vehicle import Unicycle

__all__ = [
    "Belief",
    "Filter",
    "FilterEvent",
    "FilterEvents",
    "GridBelief",
    "GridFilter",
    "Magnetometer",
    "ParticleBelief",
    "ParticleFilter",
    "Unicycle",
]
