"""Built-in maps shipped with magopt.

The data files live in the repository's ``maps/`` folder, next to the script
that generated each one (installed as the package data ``magopt.builtin_maps``).

* ``gaussian`` — the paper's virtual scenario: one symmetric source at the
  origin (10 m x 10 m, 0.25 m grid).
* ``lab`` — an indoor lab-sized map (6 m x 4 m on a 0.25 m grid) with a heading model.
* ``field`` — an outdoor-scale map (400 m x 300 m on a 2 m grid) for scaling runs.

``maps/README.md`` describes how each was generated. The lookup works from a
source checkout and from a regular (non-editable) installation.

Examples
--------
>>> import magopt as mo
>>> "lab" in mo.maps.names()
True
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

from magopt.errors import InvalidInputError, MapFileError
from magopt.maps.grid import MagneticMap

__all__ = ["builtin", "names", "path", "resolve"]

_NAMES = ("gaussian", "lab", "field")


def _folder() -> Path:
    try:
        root = resources.files("magopt.builtin_maps")
        p = Path(str(root))
        if p.is_dir():
            return p
    except (ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).resolve().parents[2] / "maps"


def names() -> tuple[str, ...]:
    """Names of the built-in maps.

    Returns
    -------
    tuple of str
        ``("gaussian", "lab", "field")``.
    """
    return _NAMES


def path(name: str) -> Path:
    """Path of a built-in map's netCDF file.

    Parameters
    ----------
    name : str
        One of :func:`names`.

    Returns
    -------
    Path
        The data file.

    Raises
    ------
    InvalidInputError
        Unknown name.
    MapFileError
        The file is missing.
    """
    if not isinstance(name, str) or name not in _NAMES:
        raise InvalidInputError(f"unknown built-in map {name!r}; available: {', '.join(_NAMES)}")
    p = _folder() / f"{name}.nc"
    if not p.exists():
        raise MapFileError(f"built-in map file {p} is missing; regenerate it with maps/make_{name}.py")
    return p


def builtin(name: str) -> MagneticMap:
    """Load a built-in map (cached: maps are immutable, so every call returns the same object).

    Parameters
    ----------
    name : str
        One of :func:`names`.

    Returns
    -------
    MagneticMap
        The map.

    Raises
    ------
    InvalidInputError
        Unknown name (the message lists the available ones).
    MapFileError
        The data file is missing from this installation.
    """
    if not isinstance(name, str) or name not in _NAMES:
        raise InvalidInputError(f"unknown built-in map {name!r}; available: {', '.join(_NAMES)}")
    return _load(name)


@lru_cache(maxsize=len(_NAMES))
def _load(name: str) -> MagneticMap:
    return MagneticMap.load(path(name))


def resolve(name_or_path: str | Path, fill: str | float | None = None) -> MagneticMap:
    """Load a built-in map by name, or a map file by path.

    Parameters
    ----------
    name_or_path : str or Path
        A name from :func:`names` or a file :meth:`MagneticMap.load` reads.
    fill : {None, "nearest", "mask"} or float, optional
        Policy for NaN nodes of a file (``MagneticMap.load``; CLI ``--fill``).

    Returns
    -------
    MagneticMap
        The map.
    """
    s = str(name_or_path)
    if isinstance(name_or_path, str) and s in _NAMES:
        return builtin(s)
    if not Path(s).exists():
        raise MapFileError(f"{s!r} is neither a built-in map ({', '.join(_NAMES)}) nor an existing file")
    return MagneticMap.load(s, fill=fill)
