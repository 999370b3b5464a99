"""Maps: the magnetic anomaly map, its numpy and CasADi faces, file I/O, built-in maps, sources, surveys.

The first wing of the data flow (maps -> estimation -> guidance -> sim ->
experiments -> cli): nothing here imports from a later wing.

Examples
--------
>>> import magopt as mo
>>> m = mo.maps.builtin("lab")
>>> "lab" in mo.maps.names()
True
"""

from magopt.maps.catalog import builtin, names, path, resolve
from magopt.maps.grid import MagneticMap

__all__ = ["MagneticMap", "builtin", "names", "path", "resolve"]
