"""The one set of argument checks used by every wing of magopt.

Each check takes the argument's *name* first and its *value* second, returns the
value converted (``float``, ``int``, ``str``, ``ndarray``) and raises
:class:`~magopt.errors.InvalidInputError` (or the error class passed as
``error``) with a message that names the argument, what was given and what is
allowed. Booleans are never accepted as numbers.

Examples
--------
>>> from magopt import _validate as v
>>> v.finite("speed", 0.2, low=0.0, strict=True)
0.2
>>> v.integer("horizon", 5, minimum=1)
5
>>> v.choice("metric", "inv_det", ("inv_det", "neg_logdet"))
'inv_det'
>>> v.finite("w_obs", -1.0, low=0.0)
Traceback (most recent call last):
    ...
magopt.errors.InvalidInputError: w_obs must be a finite number >= 0, got -1.0
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magopt.errors import InvalidInputError

__all__ = ["choice", "covariance", "finite", "flag", "integer", "nonneg", "pose", "position", "positive", "vector"]


def _describe(low: float | None, strict: bool, high: float | None, allow_inf: bool) -> str:
    kind = "a number" if allow_inf else "a finite number"
    parts = []
    if low is not None:
        parts.append(f"{'>' if strict else '>='} {low:g}")
    if high is not None:
        parts.append(f"<= {high:g}")
    return kind + (" " + " and ".join(parts) if parts else "")


def _as_float(value: Any) -> float | None:
    """``value`` as a Python float, or None when it is not a real scalar (bools excluded)."""
    if isinstance(value, bool | str | bytes | np.bool_):
        return None
    if isinstance(value, int | float | np.integer | np.floating):
        return float(value)
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iuf":
        return float(value)
    return None


def finite(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    strict: bool = False,
    high: float | None = None,
    allow_none: bool = False,
    allow_inf: bool = False,
    error: type[Exception] = InvalidInputError,
) -> Any:
    """Check a real scalar, optionally bounded.

    Parameters
    ----------
    name : str
        Argument name for the message.
    value : object
        The value (int, float, numpy scalar or 0-d array; not bool or str).
    low : float, optional
        Lower bound (inclusive unless ``strict``).
    strict : bool
        Make ``low`` exclusive.
    high : float, optional
        Inclusive upper bound.
    allow_none : bool
        Accept ``None`` and return it.
    allow_inf : bool
        Accept ``+inf``/``-inf`` (never NaN).
    error : type of Exception
        The exception class to raise (a :class:`~magopt.errors.MagoptError` subclass).

    Returns
    -------
    float or None
        The value as a float.
    """
    if value is None and allow_none:
        return None
    f = _as_float(value)
    ok = f is not None and not math.isnan(f) and (allow_inf or math.isfinite(f))
    if ok and f is not None:
        ok = (low is None or (f > low if strict else f >= low)) and (high is None or f <= high)
    if not ok or f is None:
        what = _describe(low, strict, high, allow_inf) + (" or None" if allow_none else "")
        raise error(f"{name} must be {what}, got {value!r}")
    return f


def positive(
    name: str, value: Any, *, allow_zero: bool = False, allow_none: bool = False,
    error: type[Exception] = InvalidInputError,
) -> Any:
    """Check a finite number ``> 0`` (``>= 0`` with ``allow_zero``).

    Parameters
    ----------
    name : str
        Argument name for the message.
    value : object
        The value.
    allow_zero : bool
        Accept zero.
    allow_none : bool
        Accept ``None`` and return it.
    error : type of Exception
        The exception class to raise.

    Returns
    -------
    float or None
        The value as a float.
    """
    return finite(name, value, low=0.0, strict=not allow_zero, allow_none=allow_none, error=error)


def nonneg(
    name: str, value: Any, *, allow_none: bool = False, allow_inf: bool = False,
    error: type[Exception] = InvalidInputError,
) -> Any:
    """Check a number ``>= 0`` (finite unless ``allow_inf``).

    Parameters
    ----------
    name : str
        Argument name for the message.
    value : object
        The value.
    allow_none : bool
        Accept ``None`` and return it.
    allow_inf : bool
        Accept ``+inf``.
    error : type of Exception
        The exception class to raise.

    Returns
    -------
    float or None
        The value as a float.
    """
    return finite(name, value, low=0.0, allow_none=allow_none, allow_inf=allow_inf, error=error)


def integer(
    name: str, value: Any, minimum: int = 1, *, maximum: int | None = None, allow_none: bool = False,
    error: type[Exception] = InvalidInputError,
) -> Any:
    """Check an integer in ``[minimum, maximum]`` (not a bool, not a float).

    Parameters
    ----------
    name : str
        Argument name for the message.
    value : object
        The value (int or numpy integer).
    minimum : int
        Smallest allowed value.
    maximum : int, optional
        Largest allowed value.
    allow_none : bool
        Accept ``None`` and return it.
    error : type of Exception
        The exception class to raise.

    Returns
    -------
    int or None
        The value as an int.
    """
    if value is None and allow_none:
        return None
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)
    if ok:
        ok = int(value) >= minimum and (maximum is None or int(value) <= maximum)
    if not ok:
        rng = f">= {minimum}" + (f" and <= {maximum}" if maximum is not None else "")
        raise error(f"{name} must be an integer {rng}{' or None' if allow_none else ''}, got {value!r}")
    return int(value)


def choice(name: str, value: Any, allowed: Collection[str], *, error: type[Exception] = InvalidInputError) -> str:
    """Check one of a fixed set of names.

    Parameters
    ----------
    name : str
        Argument name for the message.
    value : object
        The value.
    allowed : collection of str
        The accepted names, in the order the message lists them.
    error : type of Exception
        The exception class to raise.

    Returns
    -------
    str
        The value.
    """
    if not isinstance(value, str) or value not in allowed:
        raise error(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def vector(
    name: str, value: Any, n: int, *, low: float | None = None, strict: bool = False, allow_none: bool = False,
    unit: str = "", error: type[Exception] = InvalidInputError,
) -> Any:
    """Check ``n`` finite numbers, returned as a float array of shape ``(n,)``.

    Parameters
    ----------
    name : str
        Argument name for the message.
    value : array_like
        The values.
    n : int
        Required length.
    low : float, optional
        Lower bound of every element (inclusive unless ``strict``).
    strict : bool
        Make ``low`` exclusive.
    allow_none : bool
        Accept ``None`` and return it.
    unit : str
        Unit named in the message (e.g. ``"m"``).
    error : type of Exception
        The exception class to raise.

    Returns
    -------
    ndarray, shape (n,) or None
        The values.
    """
    if value is None and allow_none:
        return None
    try:
        arr = None if isinstance(value, str | bytes) else np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        arr = None
    ok = arr is not None and arr.shape == (n,) and bool(np.all(np.isfinite(arr)))
    if ok and arr is not None and low is not None:
        ok = bool(np.all(arr > low)) if strict else bool(np.all(arr >= low))
    if not ok or arr is None:
        bound = f", each {'>' if strict else '>='} {low:g}" if low is not None else ""
        raise error(f"{name} must be {n} finite numbers{bound}{' in ' + unit if unit else ''}, got {value!r}")
    return arr


def position(name: str, value: Any) -> NDArray[np.float64]:
    """Check a position ``(x, y)`` in metres.

    Parameters
    ----------
    name : str
        Argument name for the message (e.g. ``"goal"``).
    value : array_like, shape (2,)
        The position, metres.

    Returns
    -------
    ndarray, shape (2,)
        The position as floats.
    """
    if isinstance(value, np.ndarray) and value.shape == (2,) and value.dtype == np.float64:
        g = value  # the planners pass a checked goal on to every cost call: the short way
    else:
        try:
            g = np.asarray(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            g = np.zeros(0)
    if g.shape != (2,) or not (math.isfinite(g[0]) and math.isfinite(g[1])):
        raise InvalidInputError(f"{name} must be two finite numbers (x, y) in metres, got {value!r}")
    return g


def flag(name: str, value: Any, *, error: type[Exception] = InvalidInputError) -> bool:
    """Check a boolean switch (``True``/``False`` or a numpy bool; not 0/1, not a string).

    Parameters
    ----------
    name : str
        Argument name for the message.
    value : object
        The value.
    error : type of Exception
        The exception class to raise.

    Returns
    -------
    bool
        The value as a Python bool.

    Examples
    --------
    >>> flag("use_heading", True)
    True
    """
    if not isinstance(value, bool | np.bool_):
        raise error(f"{name} must be True or False, got {value!r}")
    return bool(value)


def pose(name: str, value: Any) -> NDArray[np.float64]:
    """Check one pose ``[x, y, theta]`` (metres, radians) of shape exactly ``(3,)``.

    Parameters
    ----------
    name : str
        Argument name for the message (e.g. ``"pose"``).
    value : array_like, shape (3,)
        The pose.

    Returns
    -------
    ndarray, shape (3,)
        A new float array.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be [x, y, theta] (shape (3,)), got {value!r}") from None
    if arr.shape != (3,):
        raise InvalidInputError(f"{name} must have shape (3,) as [x, y, theta], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def covariance(name: str, value: Any, n: int) -> NDArray[np.float64]:
    """Check a symmetric positive semi-definite ``(n, n)`` covariance (round-off tolerated).

    Parameters
    ----------
    name : str
        Argument name for the message (e.g. ``"cov"``).
    value : array_like, shape (n, n)
        The covariance (units squared of the state, e.g. m^2 and rad^2).
    n : int
        The state dimension.

    Returns
    -------
    ndarray, shape (n, n)
        The symmetrised covariance ``(C + C^T) / 2``.
    """
    try:
        c = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a ({n}, {n}) array of numbers, got {value!r}") from None
    if c.shape != (n, n):
        raise InvalidInputError(f"{name} must have shape ({n}, {n}), got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise InvalidInputError(f"{name} must be finite")
    scale = max(float(np.max(np.abs(c))), 1e-300)
    if not np.allclose(c, c.T, rtol=1e-9, atol=1e-12 * scale):
        raise InvalidInputError(f"{name} must be symmetric, got {c.tolist()}")
    lam = np.linalg.eigvalsh(0.5 * (c + c.T))
    if float(lam[0]) < -1e-9 * scale:
        raise InvalidInputError(f"{name} must be positive semi-definite; its smallest eigenvalue is {float(lam[0]):g}")
    return 0.5 * (c + c.T)
