"""The map's bicubic spline near the vehicle, as CasADi SX polynomials (the NLP's ``"sx"`` backend).

Inside a window of cells the field is written exactly as the numpy face's
table (:attr:`MagneticMap.table`): the same formula, the same coefficients,
the coefficients an NLP *parameter* so moving to a new region changes only
parameter values; see :mod:`magopt.guidance.planners.nlp`.

Examples
--------
>>> import magopt as mo
>>> from magopt.guidance.planners.nlp.local_field import LocalField
>>> LocalField(mo.maps.builtin("lab").table, reach=0.5).shape
(5, 5)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate as v
from magopt.maps._bicubic import locate_cells

if TYPE_CHECKING:
    from magopt.maps._bicubic import BicubicTable

__all__ = ["LocalField", "window_cells"]


def window_cells(b: NDArray[np.float64], width: float) -> int:
    """Most cells of the break points ``b`` that an interval of length ``width`` can touch.

    Parameters
    ----------
    b : ndarray, shape (n + 1,)
        Strictly increasing break points, metres.
    width : float
        Interval length, metres (>= 0).

    Returns
    -------
    int
        Number of cells, in ``[1, n]``.
    """
    n = b.size - 1
    # a start in cell i lies below b[i+1]: its end lies below b[i+1] + width, in a cell <= ends[i]
    ends = np.searchsorted(b, b[1:] + width, side="left") - 1
    need = int(np.max(np.clip(ends, 0, n - 1) - np.arange(n))) + 1
    return int(min(n, max(1, need)))



def _indicators(x: Any, b: Any, n: int) -> Any:
    """Cell indicators of ``x`` among ``n`` cells with breaks ``b`` (end cells extend to +-inf)."""
    import casadi as ca

    if n == 1:
        return ca.SX.ones(1)
    s = [x >= b[i] for i in range(1, n)]
    ind = [1 - s[0]] + [s[i - 1] - s[i] for i in range(1, n - 1)] + [s[n - 2]]
    return ca.vertcat(*ind)


class LocalField:
    """The map's bicubic spline over a window of cells, as SX polynomials with parametric coefficients.

    The window holds the fewest cells (``nx`` by ``ny``) that cover any square
    of half-width ``reach`` of the map. In the NLP's coordinates ``xi`` (metres
    from an origin, divided by a length scale) the field is
    ``h = sum_ab C_ab u^a v^b`` with ``u = (xi_x - bx_i) / wx_i`` in the cell
    ``i`` that holds ``xi_x`` (likewise ``v``), the cell picked by comparisons
    and the coefficients a parameter vector (:meth:`parameters`). Inside the
    window it *is* the numpy face's table (same formula, same coefficients);
    outside it extrapolates the window's edge cells.

    Parameters
    ----------
    table : BicubicTable
        The map's table (:attr:`MagneticMap.table`).
    reach : float
        Half-width of the squares to cover, metres.

    Examples
    --------
    >>> import magopt as mo
    >>> f = LocalField(mo.maps.builtin("lab").table, reach=0.25)
    >>> f.shape, f.n_params
    ((3, 3), 158)
    """

    def __init__(self, table: BicubicTable, reach: float) -> None:
        self._bx = np.asarray(table.bx, dtype=float)
        self._by = np.asarray(table.by, dtype=float)
        self._coef = np.asarray(table.coef, dtype=float)
        r = v.nonneg("reach (m)", reach)
        self.reach = r
        self.nx = window_cells(self._bx, 2.0 * r)
        self.ny = window_cells(self._by, 2.0 * r)
        self._blocks: dict[tuple[int, int, float], NDArray[np.float64]] = {}

    @property
    def shape(self) -> tuple[int, int]:
        """Window size in cells ``(nx, ny)``."""
        return (self.nx, self.ny)

    @property
    def n_params(self) -> int:
        """Length of the parameter vector."""
        return 2 * self.nx + 1 + 2 * self.ny + 1 + 16 * self.nx * self.ny

    def window(self, center: ArrayLike, cells: tuple[int, int] | None = None) -> tuple[int, int]:
        """First cell ``(i0, j0)`` of the window covering the square of half-width :attr:`reach` at ``center``.

        Parameters
        ----------
        center : array_like, shape (2,)
            Position, metres.
        cells : (int, int), optional
            The cells of ``center - reach`` by
            :func:`~magopt.maps._bicubic.locate_cells`, when the caller has
            located them already (e.g. for several windows in one call).

        Returns
        -------
        tuple of int
            Cell indices into the map's table.
        """
        if cells is None:
            c = np.asarray(center, dtype=float)
            cells = (int(locate_cells(self._bx, float(c[0]) - self.reach)),
                     int(locate_cells(self._by, float(c[1]) - self.reach)))
        return min(int(cells[0]), self._bx.size - 1 - self.nx), min(int(cells[1]), self._by.size - 1 - self.ny)

    def parameters(
        self, center: ArrayLike, origin: ArrayLike, scale: float, cells: tuple[int, int] | None = None
    ) -> NDArray[np.float64]:
        """Parameter vector of the window around ``center`` in coordinates ``(p - origin) / scale``.

        Parameters
        ----------
        center : array_like, shape (2,)
            Where the window is centred, metres.
        origin : array_like, shape (2,)
            Origin of the NLP coordinates, metres.
        scale : float
            Length unit of the NLP coordinates, metres (> 0).
        cells : (int, int), optional
            Located cells of ``center - reach`` (see :meth:`window`).

        Returns
        -------
        ndarray, shape (n_params,)
            Break points and inverse widths per axis, then the coefficients.
        """
        i0, j0 = self.window(center, cells)
        o = np.asarray(origin, dtype=float)
        s = float(scale)
        nx, ny = self.nx, self.ny
        key = (i0, j0, s)
        template = self._blocks.get(key)
        if template is None:
            # everything but the break points, which move with the origin
            bx = self._bx[i0 : i0 + nx + 1]
            by = self._by[j0 : j0 + ny + 1]
            c = self._coef[i0 : i0 + nx, j0 : j0 + ny].reshape(nx, 16 * ny)
            template = np.concatenate([bx, s / np.diff(bx), by, s / np.diff(by), c.ravel(order="F")])
            self._blocks[key] = template
        out = template.copy()
        out[: nx + 1] = (out[: nx + 1] - o[0]) / s
        k = 2 * nx + 1
        out[k : k + ny + 1] = (out[k : k + ny + 1] - o[1]) / s
        return out

    def symbolic(self, xi: Any, P: Any) -> Any:
        """Return the field at ``xi`` as an SX expression of the parameters ``P``.

        Parameters
        ----------
        xi : casadi.SX, shape (2, 1)
            Position in NLP coordinates.
        P : casadi.SX, shape (n_params, 1)
            Parameters (:meth:`parameters`).

        Returns
        -------
        casadi.SX
            Scalar field value, nT.
        """
        import casadi as ca

        nx, ny = self.nx, self.ny
        o = 0
        bx = P[o : o + nx + 1]
        o += nx + 1
        iwx = P[o : o + nx]
        o += nx
        by = P[o : o + ny + 1]
        o += ny + 1
        iwy = P[o : o + ny]
        o += ny
        C = ca.reshape(P[o : o + 16 * nx * ny], nx, 16 * ny)
        ix = _indicators(xi[0], bx, nx)
        iy = _indicators(xi[1], by, ny)
        u = ca.dot(ix, (xi[0] - bx[0:nx]) * iwx)
        v = ca.dot(iy, (xi[1] - by[0:ny]) * iwy)
        row = ca.mtimes(ix.T, C)  # (1, 16 ny): entries j*16 + a*4 + b
        c = ca.mtimes(ca.reshape(row, 16, ny), iy)  # (16, 1): entries a*4 + b
        val = 0
        for a in range(3, -1, -1):
            inner = ((c[4 * a + 3] * v + c[4 * a + 2]) * v + c[4 * a + 1]) * v + c[4 * a]
            val = val * u + inner
        return val

