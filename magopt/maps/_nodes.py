"""Argument checks of a map (node grids, query points), the ``fill=`` policy for NaN, masks and the fit.

:class:`magopt.maps.grid.MagneticMap` builds itself with :func:`prepare` and
:func:`fit`; the rules are written once here (see ``docs/architecture.md``).
Grids have shape ``(ny, nx)``: row ``j`` is ``y[j]``, column ``i`` is ``x[i]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate as v
from magopt.errors import InvalidInputError, MapAxisError, MapError, MapNaNError
from magopt.maps._bicubic import BicubicTable, fit_table

__all__ = ["FILL_WORDS", "NodeGrids", "as_points", "cells_valid", "check_axis", "check_smoothing", "fit", "prepare"]

#: The named ``fill=`` policies (besides ``None`` and a number).
FILL_WORDS = ("nearest", "mask")


def as_points(xy: ArrayLike, name: str = "xy") -> NDArray[np.float64]:
    """Return ``xy`` as a float array of shape ``(N, 2)``.

    A single point of shape ``(2,)`` becomes ``(1, 2)``.

    Parameters
    ----------
    xy : array_like, shape (N, 2) or (2,)
        Positions in metres.
    name : str
        Name used in the error message.

    Returns
    -------
    ndarray, shape (N, 2)
        The points as float64.

    Raises
    ------
    InvalidInputError
        Not numeric, or another shape.
    """
    try:
        arr = np.asarray(xy, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be numeric positions of shape (N, 2) in metres: {exc}") from exc
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InvalidInputError(f"{name} must have shape (N, 2) or (2,), got {arr.shape}")
    return arr


def _as_float_array(a: Any, name: str, error: type[MapError]) -> NDArray[np.float64]:
    try:
        return np.array(a, dtype=float)  # a copy: the map owns its data
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be numeric: {exc}") from exc


def check_axis(a: ArrayLike, name: str) -> NDArray[np.float64]:
    """Check a node axis: 1-D, at least 4 finite, strictly increasing coordinates (m).

    Parameters
    ----------
    a : array_like, shape (n,)
        Node coordinates, metres.
    name : str
        ``"x"`` or ``"y"``, for the message.

    Returns
    -------
    ndarray, shape (n,)
        A float copy.

    Raises
    ------
    MapAxisError
        Any violation, naming the first offending index.
    """
    arr = _as_float_array(a, f"axis {name}", MapAxisError)
    if arr.ndim != 1:
        raise MapAxisError(f"axis {name} must be 1-D, got shape {arr.shape}")
    if arr.size < 4:
        raise MapAxisError(f"axis {name} needs at least 4 nodes for a cubic spline, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        k = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise MapAxisError(f"axis {name} contains a non-finite coordinate {float(arr[k])!r} at index {k}")
    d = np.diff(arr)
    if np.any(d == 0):
        k = int(np.flatnonzero(d == 0)[0])
        raise MapAxisError(
            f"axis {name} has a duplicate coordinate {float(arr[k])!r} at indices {k} and {k + 1}; "
            "axes must be strictly increasing"
        )
    if np.any(d < 0):
        k = int(np.flatnonzero(d < 0)[0])
        raise MapAxisError(
            f"axis {name} must be strictly increasing; {float(arr[k + 1])!r} at index {k + 1} follows {float(arr[k])!r}"
        )
    return arr


def _check_grid(a: ArrayLike | None, shape: tuple[int, int], name: str) -> NDArray[np.float64] | None:
    if a is None:
        return None
    arr = _as_float_array(a, name, MapError)
    if arr.shape != shape:
        raise MapError(f"{name} must have shape (ny, nx) = {shape} (rows along y, columns along x), got {arr.shape}")
    return arr


def _check_mask(mask: ArrayLike | None, shape: tuple[int, int]) -> NDArray[np.bool_]:
    if mask is None:
        return np.ones(shape, dtype=bool)
    m = np.asarray(mask)
    if m.shape != shape:
        raise MapError(f"mask must have shape (ny, nx) = {shape}, got {m.shape}")
    if m.dtype != bool:
        if not (np.issubdtype(m.dtype, np.number) and np.all(np.isin(m, (0, 1)))):
            raise MapError(f"mask must be boolean (or 0/1), got dtype {m.dtype}")
    return m.astype(bool)


def check_smoothing(smoothing: Any) -> float:
    """Check the smoothing, a target RMS misfit at the nodes (>= 0, the values' units).

    Parameters
    ----------
    smoothing : float
        The value.

    Returns
    -------
    float
        The value.

    Raises
    ------
    MapError
        Not a finite number >= 0.
    """
    return float(v.nonneg("smoothing", smoothing, error=MapError))


def _check_fill(fill: Any) -> None:
    if fill is None or (isinstance(fill, str) and fill in FILL_WORDS):
        return
    try:
        v.finite("fill", fill, error=MapError)
    except MapError:
        raise MapError(f"fill must be None, 'nearest', 'mask' or a finite number, got {fill!r}") from None


def _nearest_fill(
    values: NDArray[np.float64], bad: NDArray[np.bool_], sampling: tuple[float, float]
) -> NDArray[np.float64]:
    """Replace ``values[bad]`` by the value of the nearest good node (distances in metres on the median cell)."""
    from scipy import ndimage

    idx = ndimage.distance_transform_edt(bad, sampling=sampling, return_distances=False, return_indices=True)
    return values[tuple(idx)]


def cells_valid(valid: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Compute the four-corner valid-cell mask.

    Parameters
    ----------
    valid : ndarray of bool, shape (ny, nx)
        Node mask.

    Returns
    -------
    ndarray of bool, shape (ny - 1, nx - 1)
        ``True`` where all four corner nodes of the cell are valid.
    """
    return valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:]


def fit(
    x: NDArray[np.float64], y: NDArray[np.float64], values: NDArray[np.float64], smoothing: float, name: str
) -> BicubicTable:
    """Fit the smoothing spline to finite node values (:func:`magopt.maps._bicubic.fit_table`).

    Parameters
    ----------
    x : ndarray, shape (nx,)
        Node eastings, metres.
    y : ndarray, shape (ny,)
        Node northings, metres.
    values : ndarray, shape (ny, nx)
        Finite node values.
    smoothing : float
        Target RMS misfit at the nodes (values' units).
    name : str
        Name of the grid, for the message.

    Returns
    -------
    BicubicTable
        The fitted spline.

    Raises
    ------
    MapError
        FITPACK refuses the fit.
    """
    try:
        return fit_table(x, y, values, smoothing)
    except ValueError as exc:  # FITPACK refuses (e.g. storage limits with smoothing > 0)
        raise MapError(f"the smoothing spline fit of {name} failed (smoothing={smoothing:g}): {exc}") from exc


@dataclass(frozen=True)
class NodeGrids:
    """Checked node data of a map, ready to fit.

    Attributes
    ----------
    x : ndarray, shape (nx,)
        Node eastings, metres.
    y : ndarray, shape (ny,)
        Node northings, metres.
    grids : dict of str to ndarray, shape (ny, nx)
        ``"values"`` (and ``"heading_cos"``, ``"heading_sin"``), finite
        everywhere: masked nodes hold their nearest valid node's value.
    valid : ndarray of bool, shape (ny, nx)
        Node mask after the ``fill="mask"`` policy.
    cell_valid : ndarray of bool, shape (ny - 1, nx - 1)
        Four-corner valid-cell mask.
    smoothing : float
        Target RMS misfit, values' units.
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    grids: dict[str, NDArray[np.float64]]
    valid: NDArray[np.bool_]
    cell_valid: NDArray[np.bool_]
    smoothing: float


def prepare(
    x: ArrayLike,
    y: ArrayLike,
    values: ArrayLike,
    smoothing: Any,
    heading_cos: ArrayLike | None,
    heading_sin: ArrayLike | None,
    mask: ArrayLike | None,
    fill: Any,
    units: Any,
) -> NodeGrids:
    """Check a map's arguments and apply the ``fill=`` and mask rules (see :class:`~magopt.maps.grid.MagneticMap`).

    Parameters
    ----------
    x, y, values, smoothing, heading_cos, heading_sin, mask, fill, units
        As for :class:`~magopt.maps.grid.MagneticMap`.

    Returns
    -------
    NodeGrids
        The checked, filled grids and masks.

    Raises
    ------
    MapAxisError, MapError, MapNaNError
        As documented on :class:`~magopt.maps.grid.MagneticMap`.
    """
    if not (isinstance(units, str) and units.strip()):
        raise MapError(f"units must be a non-empty string such as 'nT', got {units!r}")
    xa = check_axis(x, "x")
    ya = check_axis(y, "y")
    shape = (ya.size, xa.size)
    s = check_smoothing(smoothing)
    _check_fill(fill)
    vals = _check_grid(values, shape, "values")
    if vals is None:
        raise MapError("values are required")
    hc = _check_grid(heading_cos, shape, "heading_cos")
    hs = _check_grid(heading_sin, shape, "heading_sin")
    if (hc is None) != (hs is None):
        raise MapError("a heading model needs both heading_cos and heading_sin, got only one")
    valid = _check_mask(mask, shape)
    grids: dict[str, NDArray[np.float64]] = {"values": vals}
    if hc is not None and hs is not None:
        grids["heading_cos"] = hc
        grids["heading_sin"] = hs

    # non-finite values at unmasked nodes: the fill= policy
    bad = {k: ~np.isfinite(g) & valid for k, g in grids.items()}
    counts = {k: int(b.sum()) for k, b in bad.items() if b.any()}
    if counts:
        if fill is None:
            what = ", ".join(f"{k}: {n}" for k, n in counts.items())
            raise MapNaNError(
                f"map has non-finite (NaN/inf) node values ({what} of {vals.size} nodes); pass "
                "fill='nearest', fill='mask' (treat those nodes as outside the map) or fill=<number> "
                "(on the command line: --fill nearest|mask|NT)"
            )
        if fill == "mask":
            for b in bad.values():
                valid &= ~b
        elif fill != "nearest":
            for k in counts:
                grids[k][bad[k]] = float(fill)
    if not valid.any():
        raise MapError("every node of the map is masked or non-finite; nothing is inside")
    cell_valid = cells_valid(valid)
    if not cell_valid.any():
        raise MapError("no grid cell has four valid corner nodes; nothing is inside the map")
    # the spline sees trusted data only: untrusted nodes take their nearest trusted node's value
    sampling = (float(np.median(np.diff(ya))), float(np.median(np.diff(xa))))
    for k, g in grids.items():
        good = valid & np.isfinite(g)
        if not good.all():
            if not good.any():
                raise MapNaNError(f"{k} has no finite value at a valid node; nothing to fit")
            grids[k] = _nearest_fill(g, ~good, sampling)
    return NodeGrids(xa, ya, grids, valid, cell_valid, s)
