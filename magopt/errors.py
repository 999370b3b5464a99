"""Exception hierarchy of magopt.

Every error raised for bad user input or a failed operation is a
:class:`MagoptError`, and also subclasses the builtin exception a Python user
would expect to catch (``ValueError`` for bad values, ``OSError`` for files,
``RuntimeError`` for failed computations). Messages say what was wrong and what
is allowed.

Examples
--------
>>> from magopt.errors import InvalidInputError, MagoptError
>>> issubclass(InvalidInputError, ValueError) and issubclass(InvalidInputError, MagoptError)
True
"""

from __future__ import annotations

__all__ = [
    "ExperimentError",
    "InvalidInputError",
    "MagoptError",
    "MagoptWarning",
    "MapAxisError",
    "MapError",
    "MapFileError",
    "MapNaNError",
    "OutputFileError",
    "OutsideMapError",
    "PlannerError",
    "RunFileError",
    "SolverError",
    "SurveyError",
    "WorkBudgetError",
]


class MagoptError(Exception):
    """Base class of every error raised by magopt."""


class MagoptWarning(UserWarning):
    """A result that is computed but likely not what the user wants (the command line prints one line)."""


class InvalidInputError(MagoptError, ValueError):
    """An argument has a value, type or shape that is not allowed."""


class MapError(InvalidInputError):
    """A magnetic map cannot be built from the given data."""


class MapNaNError(MapError):
    """Map values contain NaN and no ``fill=`` policy was given."""


class MapAxisError(MapError):
    """Map axes are not strictly increasing 1-D arrays of at least 4 nodes."""


class MapFileError(MagoptError, OSError):
    """A map file is missing, unreadable, or lacks a required variable."""


class OutputFileError(MagoptError, OSError):
    """An output file could not be written; the old file (if any) is left untouched."""


class WorkBudgetError(InvalidInputError):
    """A search would exceed its work budget; the message gives the estimate and the options."""


class OutsideMapError(InvalidInputError):
    """A query point lies outside the map (or in a masked cell)."""


class RunFileError(InvalidInputError):
    """A run file (``magopt run --out run.nc``) is missing, unreadable or lacks a variable of its layout."""


class SurveyError(InvalidInputError):
    """Survey data are malformed or insufficient to build a map."""


class PlannerError(MagoptError, RuntimeError):
    """A planner could not produce a plan and had no fallback."""


class SolverError(MagoptError, RuntimeError):
    """A numerical solver failed in a way the caller must handle."""


class ExperimentError(MagoptError, RuntimeError):
    """A sweep could not be run or its results could not be written."""
