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

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate as v
from magopt.errors import InvalidInputError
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

    The window is either a fixed number of cells per axis (``cells``: the
    NLP's trust-region windows, centred on a point by :meth:`centred`, whose
    box :meth:`box` bounds the positions that use it) or the fewest cells
    (``nx`` by ``ny``) that cover any square of half-width ``reach`` of the
    map (everything a stage can reach). In the NLP's coordinates ``xi`` (metres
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
    reach : float, optional
        Half-width of the squares to cover, metres (>= 0).
    cells : int, optional
        Fixed window size in cells per axis (>= 1; at most the map's cells).
        Give exactly one of ``reach`` and ``cells``.

    Raises
    ------
    InvalidInputError
        If neither or both of ``reach`` and ``cells`` are given, or one is out of range.

    Examples
    --------
    >>> import magopt as mo
    >>> f = LocalField(mo.maps.builtin("lab").table, reach=0.25)
    >>> f.shape, f.n_params
    ((3, 3), 158)
    >>> LocalField(mo.maps.builtin("lab").table, cells=4).shape
    (4, 4)
    """

    def __init__(self, table: BicubicTable, reach: float | None = None, cells: int | None = None) -> None:
        self._bx = np.asarray(table.bx, dtype=float)
        self._by = np.asarray(table.by, dtype=float)
        self._coef = np.asarray(table.coef, dtype=float)
        if (reach is None) == (cells is None):
            raise InvalidInputError(f"give exactly one of reach and cells, got reach={reach!r}, cells={cells!r}")
        if cells is not None:
            k = v.integer("cells", cells, 1)
            self.reach = math.nan
            self.cells: int | None = k
            self.nx = min(k, self._bx.size - 1)
            self.ny = min(k, self._by.size - 1)
        else:
            r = v.nonneg("reach (m)", reach)
            self.reach = r
            self.cells = None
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
        """First cell ``(i0, j0)`` of the window at ``center``.

        With ``reach``: the window covering the square of half-width
        :attr:`reach` at ``center``; with ``cells``: the window centred on
        ``center``'s cell (:meth:`centred`).

        Parameters
        ----------
        center : array_like, shape (2,)
            Position, metres.
        cells : (int, int), optional
            When the caller has located them already (e.g. for several
            windows in one call): with ``reach``, the cells of ``center -
            reach`` by :func:`~magopt.maps._bicubic.locate_cells`; with
            ``cells``, the first cells of :meth:`centred`.

        Returns
        -------
        tuple of int
            Cell indices into the map's table.
        """
        if cells is None:
            if self.cells is not None:
                i0, j0 = self.centred(np.asarray(center, dtype=float).reshape(1, 2))
                return int(i0[0]), int(j0[0])
            c = np.asarray(center, dtype=float)
            cells = (int(locate_cells(self._bx, float(c[0]) - self.reach)),
                     int(locate_cells(self._by, float(c[1]) - self.reach)))
        return min(int(cells[0]), self._bx.size - 1 - self.nx), min(int(cells[1]), self._by.size - 1 - self.ny)

    def centred(self, centres: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """First cells ``(i0, j0)`` of the fixed-size windows centred on the cells of ``centres``.

        A window of ``cells`` cells per axis holds the cell of the centre and
        ``cells // 2`` cells on each side (an even count puts the extra cell on
        the side of the cell's half that holds the centre), shifted inside the
        map at its edges.

        Parameters
        ----------
        centres : array_like, shape (m, 2)
            Window centres, metres.

        Returns
        -------
        i0, j0 : ndarray of int64, shape (m,)
            First cell of each window along x and y.

        Raises
        ------
        InvalidInputError
            If the field was built with ``reach`` instead of ``cells``.
        """
        if self.cells is None:
            raise InvalidInputError("centred windows need a LocalField built with cells=, not reach=")
        c = np.asarray(centres, dtype=float).reshape(-1, 2)
        out = []
        for b, n, col in ((self._bx, self.nx, c[:, 0]), (self._by, self.ny, c[:, 1])):
            i = locate_cells(b, col)
            first = i - n // 2
            if n % 2 == 0:
                first = first + (col - b[i] >= 0.5 * (b[i + 1] - b[i]))
            out.append(np.minimum(np.maximum(first, 0), b.size - 1 - n).astype(np.int64))
        return out[0], out[1]

    def box(self, i0: NDArray[np.int64], j0: NDArray[np.int64]) -> NDArray[np.float64]:
        """Extent of windows: ``[x_lo, x_hi, y_lo, y_hi]`` per window, metres.

        Parameters
        ----------
        i0, j0 : ndarray of int, shape (m,)
            First cells of the windows (:meth:`centred`).

        Returns
        -------
        ndarray, shape (m, 4)
            The windows' edges (the field is exact on the closed box).
        """
        i0 = np.asarray(i0, dtype=np.int64)
        j0 = np.asarray(j0, dtype=np.int64)
        return np.stack([self._bx[i0], self._bx[i0 + self.nx], self._by[j0], self._by[j0 + self.ny]], axis=-1)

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
            Located cells (see :meth:`window`).

        Returns
        -------
        ndarray, shape (n_params,)
            Break points and inverse widths per axis, then the coefficients.
        """
        o = np.asarray(origin, dtype=float)
        s = float(scale)
        nx, ny = self.nx, self.ny
        out = self.template(self.window(center, cells), s).copy()
        out[: nx + 1] = (out[: nx + 1] - o[0]) / s
        k = 2 * nx + 1
        out[k : k + ny + 1] = (out[k : k + ny + 1] - o[1]) / s
        return out

    def template(self, first: tuple[int, int], scale: float) -> NDArray[np.float64]:
        """:meth:`parameters` before the break points are moved to the origin (cached; do not modify).

        Parameters
        ----------
        first : (int, int)
            The window's first cells (:meth:`window`).
        scale : float
            Length unit of the NLP coordinates, metres (> 0).

        Returns
        -------
        ndarray, shape (n_params,)
            The break points in metres at ``[0, nx]`` and ``[2 nx + 1, 2 nx + 1 + ny]``, the rest final.
        """
        i0, j0 = first
        s = float(scale)
        nx, ny = self.nx, self.ny
        key = (i0, j0, s)
        template = self._blocks.get(key)
        if template is None:
            bx = self._bx[i0 : i0 + nx + 1]
            by = self._by[j0 : j0 + ny + 1]
            c = self._coef[i0 : i0 + nx, j0 : j0 + ny].reshape(nx, 16 * ny)
            template = np.concatenate([bx, s / np.diff(bx), by, s / np.diff(by), c.ravel(order="F")])
            self._blocks[key] = template
        return template

    def parameters_many(
        self, first: NDArray[np.int64], origin: ArrayLike, scale: float
    ) -> NDArray[np.float64]:
        """Parameter vectors of several windows at once (what :meth:`parameters` gives for each).

        Parameters
        ----------
        first : ndarray of int, shape (m, 2)
            First cells ``(i0, j0)`` of the windows (e.g. :meth:`centred`).
        origin : array_like, shape (2,)
            Origin of the NLP coordinates, metres.
        scale : float
            Length unit of the NLP coordinates, metres (> 0).

        Returns
        -------
        ndarray, shape (m, n_params)
            One window's parameters per row.
        """
        f = np.asarray(first, dtype=np.int64).reshape(-1, 2)
        o = np.asarray(origin, dtype=float)
        s = float(scale)
        nx, ny = self.nx, self.ny
        ix = f[:, 0:1] + np.arange(nx + 1)[None, :]  # (m, nx + 1)
        iy = f[:, 1:2] + np.arange(ny + 1)[None, :]
        bx = self._bx[ix]
        by = self._by[iy]
        c = self._coef[ix[:, :nx, None], iy[:, None, :ny]]  # (m, nx, ny, 4, 4)
        c = c.reshape(f.shape[0], nx, 16 * ny).transpose(0, 2, 1).reshape(f.shape[0], -1)
        return np.concatenate([(bx - o[0]) / s, s / np.diff(bx, axis=1), (by - o[1]) / s,
                               s / np.diff(by, axis=1), c], axis=1)

    def _split(self, xi: Any, P: Any) -> tuple[Any, Any, Any, Any, Any]:
        """Return ``u``, ``v``, the selected cell's inverse widths and its 16 coefficients (SX)."""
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
        sx = ca.dot(ix, iwx)
        sy = ca.dot(iy, iwy)
        # the indicators are 0/1: the same numbers as dot(ix, (xi_x - bx) * iwx), bit for bit
        u = (xi[0] - ca.dot(ix, bx[0:nx])) * sx
        v = (xi[1] - ca.dot(iy, by[0:ny])) * sy
        row = ca.mtimes(ix.T, C)  # (1, 16 ny): entries j*16 + a*4 + b
        c = ca.mtimes(ca.reshape(row, 16, ny), iy)  # (16, 1): entries a*4 + b
        return u, v, sx, sy, c

    def derivatives(self, xi: Any, P: Any) -> tuple[Any, Any]:
        """Return the field's gradient and Hessian at ``xi`` in NLP coordinates, as SX expressions of ``P``.

        Written out as the cell polynomial's derivative polynomials (not by
        automatic differentiation of :meth:`symbolic`): the same numbers to
        round-off, and their own derivatives, which IPOPT's Hessian of the
        Lagrangian needs, take about 45 % fewer SX instructions.

        Parameters
        ----------
        xi : casadi.SX, shape (2, 1)
            Position in NLP coordinates.
        P : casadi.SX, shape (n_params, 1)
            Parameters (:meth:`parameters`).

        Returns
        -------
        grad : casadi.SX, shape (2, 1)
            ``dh / dxi``, nT per NLP length unit.
        hess : casadi.SX, shape (2, 2)
            ``d2h / dxi2``, nT per NLP length unit squared.
        """
        import casadi as ca

        u, v, sx, sy, c = self._split(xi, P)

        def poly(da: int, db: int) -> Any:
            # sum_ab c_ab d^da/du^da d^db/dv^db (u^a v^b), by Horner in v then u
            val: Any = 0
            for a in range(3, da - 1, -1):
                inner: Any = 0
                for b in range(3, db - 1, -1):
                    inner = inner * v + float(math.perm(a, da) * math.perm(b, db)) * c[4 * a + b]
                val = val * u + inner
            return val

        grad = ca.vertcat(poly(1, 0) * sx, poly(0, 1) * sy)
        hxy = poly(1, 1) * sx * sy
        hess = ca.vertcat(ca.horzcat(poly(2, 0) * sx * sx, hxy), ca.horzcat(hxy, poly(0, 2) * sy * sy))
        return grad, hess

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
        u, v, _, _, c = self._split(xi, P)
        val = 0
        for a in range(3, -1, -1):
            inner = ((c[4 * a + 3] * v + c[4 * a + 2]) * v + c[4 * a + 1]) * v + c[4 * a]
            val = val * u + inner
        return val

