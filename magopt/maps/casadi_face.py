"""The CasADi face of a map: the fitted B-spline as a ``casadi.Function``.

The numpy face (:meth:`magopt.maps.grid.MagneticMap.value` and friends)
evaluates the per-cell bicubic table of the same spline; this module hands the
B-spline's knots and coefficients to ``casadi.Function.bspline``, so both faces
agree to round-off. :meth:`magopt.maps.grid.MagneticMap.casadi` is the public
entry (it caches the functions); see ``docs/architecture.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from magopt.maps._bicubic import BicubicTable

if TYPE_CHECKING:
    import casadi

__all__ = ["bspline", "field_function"]


def bspline(name: str, table: BicubicTable) -> casadi.Function:
    """Build the spline of a bicubic table as a CasADi B-spline ``h(p)``.

    Parameters
    ----------
    name : str
        Name of the CasADi function.
    table : BicubicTable
        The fitted spline (its knots ``tx``, ``ty`` and coefficients ``c``).

    Returns
    -------
    casadi.Function
        ``h(p)`` with ``p`` a 2-vector in metres; 0 outside the knots.
    """
    import casadi as ca

    # CasADi wants the coefficients with the first (x) index fastest: Fortran order of c[ix, iy]
    coeffs = np.asarray(table.c).ravel(order="F")
    return ca.Function.bspline(name, [table.tx.tolist(), table.ty.tolist()], coeffs.tolist(), [3, 3], 1, {})


def field_function(
    table: BicubicTable, heading_tables: tuple[BicubicTable, BicubicTable] | None, name: str
) -> casadi.Function:
    """Build the field ``h(p)``, or ``h(p, theta)`` with the heading model, as one CasADi function.

    Parameters
    ----------
    table : BicubicTable
        The anomaly spline.
    heading_tables : tuple of BicubicTable or None
        ``(heading_cos, heading_sin)`` splines; ``None`` gives ``h(p)``.
    name : str
        Name of the CasADi function (the parts get suffixes).

    Returns
    -------
    casadi.Function
        ``h(p)``, or ``h(p, theta) = h0(p) + a(p) cos(theta) + b(p) sin(theta)``
        (``theta`` in radians) with inputs ``["p", "theta"]`` and output ``"h"``.
    """
    import casadi as ca

    if heading_tables is None:
        return bspline(name, table)
    h0 = bspline(name + "_anomaly", table)
    a = bspline(name + "_hcos", heading_tables[0])
    b = bspline(name + "_hsin", heading_tables[1])
    p = ca.MX.sym("p", 2)
    th = ca.MX.sym("theta")
    return ca.Function(name, [p, th], [h0(p) + a(p) * ca.cos(th) + b(p) * ca.sin(th)], ["p", "theta"], ["h"])
