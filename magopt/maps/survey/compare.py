"""Comparing two maps on their common extent: :func:`compare` and :class:`MapComparison`.

Part of :mod:`magopt.maps.survey`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magopt.errors import InvalidInputError, MapError
from magopt.maps.grid import MagneticMap
from magopt.maps.survey.readings import _readonly

__all__ = ["MapComparison", "compare"]


# ---------------------------------------------------------------------------- compare
@dataclass(frozen=True, eq=False)
class MapComparison:
    """Consistency of two maps on their common extent (:func:`compare`).

    Parameters
    ----------
    mean_abs_diff : float
        Mean of ``|b - a|`` over the common valid points, nT.
    mean_rel_diff : float
        ``mean |b - a| / mean |a|`` (a fraction: the paper's repeated surveys
        agreed to 0.03).
    rms_diff : float
        RMS of ``b - a``, nT.
    max_abs_diff : float
        Largest ``|b - a|``, nT.
    bias : float
        Mean of ``b - a``, nT.
    heading_rms_diff : float or None
        RMS difference of the heading coefficients ``(a, b)`` when both maps
        have a heading model, nT.
    n_points : int
        Points compared.
    x : ndarray, shape (nx,)
        Eastings of the comparison grid (nodes of ``map_a`` in the common box), m.
    y : ndarray, shape (ny,)
        Northings of the comparison grid, m.
    difference : ndarray, shape (ny, nx)
        ``b - a`` at the grid, nT; NaN where either map is outside.
    """

    mean_abs_diff: float
    mean_rel_diff: float
    rms_diff: float
    max_abs_diff: float
    bias: float
    heading_rms_diff: float | None
    n_points: int
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    difference: NDArray[np.float64]

    def summary(self) -> str:
        """One line per figure.

        Returns
        -------
        str
            The comparison figures.
        """
        lines = [
            f"points compared:     {self.n_points} ({self.x.size} x {self.y.size} grid, common extent "
            f"x=[{self.x[0]:g}, {self.x[-1]:g}] m, y=[{self.y[0]:g}, {self.y[-1]:g}] m)",
            f"mean |B - A|:        {self.mean_abs_diff:.6g} nT",
            f"mean relative diff:  {100.0 * self.mean_rel_diff:.4g} % (mean |B - A| / mean |A|)",
            f"RMS (B - A):         {self.rms_diff:.6g} nT",
            f"max |B - A|:         {self.max_abs_diff:.6g} nT",
            f"bias mean(B - A):    {self.bias:.6g} nT",
        ]
        if self.heading_rms_diff is not None:
            lines.append(f"heading model RMS:   {self.heading_rms_diff:.6g} nT")
        return "\n".join(lines)

    def to_xarray(self) -> Any:
        """Return the difference grid as an ``xarray.Dataset`` (figures in its attrs).

        Returns
        -------
        xarray.Dataset
            Variable ``difference`` (nT) with dims ``(y, x)``.
        """
        import xarray as xr

        attrs = {
            "mean_abs_diff_nT": self.mean_abs_diff,
            "mean_rel_diff": self.mean_rel_diff,
            "rms_diff_nT": self.rms_diff,
            "max_abs_diff_nT": self.max_abs_diff,
            "bias_nT": self.bias,
            "n_points": self.n_points,
        }
        return xr.Dataset(
            {"difference": (("y", "x"), self.difference, {"units": "nT", "long_name": "map B minus map A"})},
            coords={"x": ("x", self.x, {"units": "m"}), "y": ("y", self.y, {"units": "m"})},
            attrs=attrs,
        )


def compare(map_a: MagneticMap, map_b: MagneticMap) -> MapComparison:
    """Compare two maps (e.g. repeated surveys) on their common extent.

    Both maps are evaluated at the nodes of ``map_a`` that lie inside the
    intersection of their bounding boxes; points outside either map (masked
    cells) are left out.

    Parameters
    ----------
    map_a : MagneticMap
        The reference map.
    map_b : MagneticMap
        The other map.

    Returns
    -------
    MapComparison
        Mean absolute, mean relative and RMS differences and the difference grid.

    Raises
    ------
    MapError
        The maps do not overlap, or share no valid point.

    Examples
    --------
    >>> import numpy as np
    >>> import magopt as mo
    >>> x = np.linspace(0.0, 3.0, 13); y = np.linspace(0.0, 2.0, 9)
    >>> X, Y = np.meshgrid(x, y)
    >>> a = mo.MagneticMap.from_grid(x, y, 100.0 + 10.0 * X)
    >>> c = compare(a, mo.MagneticMap.from_grid(x, y, 1.03 * (100.0 + 10.0 * X)))
    >>> round(c.mean_rel_diff, 6)
    0.03
    """
    for name, m in (("map_a", map_a), ("map_b", map_b)):
        if not isinstance(m, MagneticMap):
            raise InvalidInputError(f"{name} must be a MagneticMap, got {type(m).__name__}")
    if map_a.units != map_b.units:
        raise MapError(f"cannot compare maps in different units: {map_a.units!r} and {map_b.units!r}")
    (ax0, ax1), (ay0, ay1) = map_a.bounds
    (bx0, bx1), (by0, by1) = map_b.bounds
    x0, x1, y0, y1 = max(ax0, bx0), min(ax1, bx1), max(ay0, by0), min(ay1, by1)
    if x0 > x1 or y0 > y1:
        raise MapError(
            f"the maps do not overlap: A covers x=[{ax0:g}, {ax1:g}], y=[{ay0:g}, {ay1:g}] m, "
            f"B covers x=[{bx0:g}, {bx1:g}], y=[{by0:g}, {by1:g}] m"
        )
    ax, ay = map_a.x, map_a.y
    tol_x, tol_y = 1e-9 * max(1.0, abs(ax1 - ax0)), 1e-9 * max(1.0, abs(ay1 - ay0))
    gx = ax[(ax >= x0 - tol_x) & (ax <= x1 + tol_x)]
    gy = ay[(ay >= y0 - tol_y) & (ay <= y1 + tol_y)]
    if gx.size == 0 or gy.size == 0:
        raise MapError("the maps' common extent contains no node of map A")
    gx = np.clip(gx, x0, x1)
    gy = np.clip(gy, y0, y1)
    xx, yy = np.meshgrid(gx, gy)
    pts = np.column_stack([xx.ravel(), yy.ravel()])
    va = map_a.value(pts, outside="nan")
    vb = map_b.value(pts, outside="nan")
    ok = np.isfinite(va) & np.isfinite(vb)
    if not np.any(ok):
        raise MapError("the maps share no valid point (their masks do not intersect)")
    diff = vb - va
    d = diff[ok]
    ref = float(np.mean(np.abs(va[ok])))
    heading_rms = None
    if map_a.has_heading_model and map_b.has_heading_model:
        ha = map_a.heading_effect(pts[ok], outside="nan")
        hb = map_b.heading_effect(pts[ok], outside="nan")
        heading_rms = float(np.sqrt(np.nanmean((hb - ha) ** 2)))
    mad = float(np.mean(np.abs(d)))
    return MapComparison(
        mean_abs_diff=mad,
        mean_rel_diff=mad / ref if ref > 0 else (0.0 if mad == 0 else math.inf),
        rms_diff=float(np.sqrt(np.mean(d * d))),
        max_abs_diff=float(np.max(np.abs(d))),
        bias=float(np.mean(d)),
        heading_rms_diff=heading_rms,
        n_points=int(ok.sum()),
        x=_readonly(gx),
        y=_readonly(gy),
        difference=_readonly(np.where(ok, diff, np.nan).reshape(xx.shape)),
    )
