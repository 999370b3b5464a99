"""A CasADi solver called through its buffer interface: fixed numpy arrays in and out, no conversion per call.

``solver(x0=..., p=..., ...)`` converts every numpy argument into a ``DM``
and every output back, and builds the result dictionary: about 0.3 ms per
IPOPT solve of the NLP planner (measured at H = 5; more with the thousands
of map parameters of longer horizons), a twentieth of a warm ``plan()``.
:class:`BufferedCall` binds the solver's inputs and outputs once to numpy
arrays (``casadi.Function.buffer``); a call copies the arguments into them
(an input not given takes ``nlpsol``'s default: an unbound buffer input would
read as zeros), runs the solver and returns copies of the outputs;
:meth:`BufferedCall.stats` replaces ``Function.stats`` (the buffer evaluates
in its own memory). Same solver, same
numbers (tested against the dictionary call).

Examples
--------
>>> import casadi as ca
>>> x = ca.SX.sym("x", 2)
>>> s = ca.nlpsol("s", "ipopt", {"x": x, "f": (x[0] - 1) ** 2 + x[1] ** 2},
...               {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"})
>>> out = BufferedCall(s)(x0=[0.0, 1.0], lbx=[-5.0, -5.0], ubx=[5.0, 5.0])
>>> [round(float(v), 6) + 0.0 for v in out["x"]]
[1.0, 0.0]
>>> call = BufferedCall(s)
>>> _ = call(x0=[0.0, 1.0])
>>> call.stats()["return_status"]
'Solve_Succeeded'

"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BufferedCall"]

# what nlpsol assumes for an input that is not given
_DEFAULTS = {"x0": 0.0, "p": 0.0, "lbx": -np.inf, "ubx": np.inf, "lbg": -np.inf, "ubg": np.inf,
             "lam_x0": 0.0, "lam_g0": 0.0}


class BufferedCall:
    """Call a CasADi ``Function`` (here an ``nlpsol``) through fixed input and output arrays.

    Parameters
    ----------
    function : casadi.Function
        The function; its inputs and outputs must be dense vectors (as an
        ``nlpsol``'s are).
    """

    def __init__(self, function: Any) -> None:
        self.function = function
        self._buf, self._eval = function.buffer()
        self._names_in = list(function.name_in())
        self._in = [np.zeros(int(function.nnz_in(i))) for i in range(function.n_in())]
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, a.data)
        self._names_out = list(function.name_out())
        self._out = [np.zeros(int(function.nnz_out(i))) for i in range(function.n_out())]
        for i, a in enumerate(self._out):
            self._buf.set_res(i, a.data)

    def __call__(self, **args: ArrayLike) -> dict[str, NDArray[np.float64]]:
        """Evaluate with the named inputs (the others take ``nlpsol``'s defaults).

        Parameters
        ----------
        **args : array_like
            Inputs by name (e.g. ``x0``, ``p``, ``lbx``), each a vector of the
            input's length (or a scalar, broadcast).

        Returns
        -------
        dict of str to ndarray
            Every output by name, as flat float arrays (copies).

        Raises
        ------
        KeyError
            If an argument is not an input of the function.
        KeyboardInterrupt
            If Ctrl-C arrived during the call (CasADi's signal check runs
            Python's handler; the buffer call would report it as a ``SystemError``).
        """
        unknown = set(args) - set(self._names_in)
        if unknown:
            raise KeyError(f"not inputs of {self.function.name()!r}: {sorted(unknown)}; inputs: {self._names_in}")
        for name, dst in zip(self._names_in, self._in, strict=True):
            if name in args:
                dst[:] = np.ravel(np.asarray(args[name], dtype=float))
            else:
                dst[:] = _DEFAULTS[name] if name in _DEFAULTS else 0.0
        try:
            self._eval()
        except SystemError as exc:  # Ctrl-C seen by CasADi's signal check inside the buffer call
            if isinstance(exc.__cause__, KeyboardInterrupt):
                raise KeyboardInterrupt from None
            raise
        return {name: a.copy() for name, a in zip(self._names_out, self._out, strict=True)}

    def stats(self) -> dict[str, Any]:
        """Return the statistics of the last call (``Function.stats`` of the buffer's own memory).

        Returns
        -------
        dict
            E.g. ``return_status`` and ``iter_count`` for an ``nlpsol``.
        """
        return dict(self._buf.stats())
