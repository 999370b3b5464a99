r"""Building a :class:`~magopt.maps.grid.MagneticMap` (and its heading model) from scattered survey readings.

A survey is a set of scalar-magnetometer readings ``value`` (nT) taken at
positions ``(x, y)`` (m), each optionally tagged with the vehicle heading
``theta`` (rad, counter-clockwise from east: the vehicle's convention). The
readings are explained by three fields on a regular grid,

.. math::

    v_i = m(x_i, y_i) + a(x_i, y_i) \cos\theta_i + b(x_i, y_i) \sin\theta_i + \varepsilon_i,

where ``m`` is the heading-free anomaly and ``a``, ``b`` the sinusoidal
heading model of the paper (the vehicle's own field seen by the sensor), each
interpolated from its node values (Keys cubic convolution, or bilinear).
Readings without a heading constrain ``m`` only.

The node values are the minimiser of one sparse convex problem (built from
``scipy.sparse`` interpolation and difference matrices, solved with cvxpy)::

    J(m, a, b) = 1/N sum_i rho(r_i / s)
                 + sum_f lambda_f / K ||D f / s||^2 + tiny ridge,

with ``r_i`` the residual of reading ``i``, ``s`` a robust noise scale (nT),
``rho`` the Huber loss (or the square, ``loss="lsq"``), ``K`` the number of grid
nodes, ``D`` the stacked second differences of node values ``[d_xx; d_yy;
sqrt(2) d_xy]`` (thin-plate energy) and ``lambda_f`` the smoothing weight of
field ``f`` (:class:`Smoothing`).

**Why the weights mean the same on every survey.** The second differences
are differences of *node values* (nT), i.e. curvature times cell size
squared, so the penalty does not change with the cell size in metres; both
terms are divided by the noise scale, so it does not change with the field's
units or noise level; the data term is a mean per reading and the penalty a
mean per node, so it does not change with the number of readings. A weight
``lambda`` therefore sets the same spectral trade-off *in cells* on a 25 cm
lab floor and on a 500 m airborne grid. For least squares and data at the
nodes, a plane wave of wavelength ``L`` cells is kept with gain
``1 / (1 + 16 lambda sin(pi / L)^4)``: ``lambda = 1`` halves features of
6 cells, ``lambda = 1e-2`` of 2.6 cells, and below ``1 / 16`` nothing
resolvable is halved. With the Huber loss the data's pull on a node is
capped (at twice the threshold per reading), so where a sharp feature would
need a larger pull than that, the penalty wins and flattens it: keep the
weight of ``m`` small on sharp maps (the default ``1e-4``) or let
``smoothing="cv"`` choose. Nodes without data take the minimum-curvature
continuation of their neighbours (Briggs, Geophysics 39, 1974) and are
masked (below).

Steps of :func:`build_map`:

1. a pilot least-squares fit (sparse direct solve), followed for the Huber
   loss by one iteratively-reweighted step, gives the robust noise scale
   ``s = 1.4826 MAD(r) / sqrt(1 - p/N)`` (``p`` the effective number of
   fitted parameters, a Hutchinson trace estimate);
2. the Huber threshold defaults to ``1.345 s`` (95 % Gaussian efficiency);
3. optionally, ``smoothing="cv"`` picks the weights by k-fold
   cross-validation over readings grouped by position;
4. the cvxpy fit (OSQP by default: measured fastest here, and as accurate
   as Clarabel to ~1e-4 noise units); if the noise scale of its residuals
   differs from the pilot's by more than 25 %, the threshold is updated and
   the fit repeated once;
5. diagnostics: residuals, readings flagged as outliers (in Huber's linear
   zone and beyond ``3 s``), per-node standard errors (sandwich covariance,
   estimated by probing), and a node mask: nodes with no reading within
   ``mask_radius`` are outside the resulting map.

Examples
--------
>>> import numpy as np
>>> import magopt as mo
>>> from magopt.maps.survey import Survey, build_map, synthetic_survey
>>> x = np.linspace(0.0, 3.0, 13); y = np.linspace(0.0, 2.0, 9)
>>> X, Y = np.meshgrid(x, y)
>>> truth = mo.MagneticMap.from_grid(x, y, 40.0 * np.sin(X) * np.cos(Y))
>>> s = synthetic_survey(truth, sigma=0.5, headings_deg=None, rng=1)
>>> fit = build_map(s, cell=0.25, stderr=False)
>>> fit.map.shape
(9, 13)
>>> bool(np.sqrt(np.mean((fit.map.values - truth.values) ** 2)) < 1.0)
True
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from magopt.errors import InvalidInputError, MapError, SolverError, SurveyError
from magopt.maps.grid import MagneticMap
from magopt.rng import RngLike, as_generator

__all__ = [
    "CVScore",
    "MapComparison",
    "Smoothing",
    "Survey",
    "SurveyFit",
    "SyntheticSurvey",
    "build_map",
    "compare",
    "synthetic_survey",
]

MIN_READINGS = 10
"""Fewest readings :func:`build_map` accepts."""

MAX_NODES = 4_000_000
"""Largest grid (nodes per field) :func:`build_map` builds."""

HUBER_K = 1.345  # Huber threshold in robust sigmas (95 % efficiency at the Gaussian)
OUTLIER_K = 3.0  # readings beyond this many robust sigmas (and in Huber's linear zone) are flagged
MAD_TO_SIGMA = 1.482602218505602  # 1 / Phi^-1(3/4)
RIDGE = 1e-6  # relative ridge on all node values: keeps the problem strictly convex
REFIT_TOL = 0.25  # refit once if the noise scale moved by more than this fraction
PROBE_STRIDE = 5  # node colouring stride of the standard-error probes
TRACE_PROBES = 16
SIGMA_FLOOR = 1e-4  # working noise scale >= this fraction of the readings' spread
PILOT_READINGS = 20_000  # the pilot noise-scale fit runs on a window of about this many readings
DEFAULT_CV_GRID = (1e-2, 1e-1, 1.0, 10.0, 100.0)

Loss = Literal["huber", "lsq"]
Interpolation = Literal["cubic", "bilinear"]
_SOLVERS = ("OSQP", "CLARABEL", "SCS")
_CSV_COLUMNS = ("x", "y", "heading_deg", "value")


# ---------------------------------------------------------------------------- readings
def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Survey:
    """Scattered scalar-magnetometer readings.

    Parameters
    ----------
    x, y : array_like, shape (N,)
        Reading positions, metres (easting, northing), finite.
    value : array_like, shape (N,)
        Field readings, nT, finite.
    heading : array_like, shape (N,), optional
        Vehicle heading at each reading, radians, counter-clockwise from east
        (the vehicle's ``theta``). ``NaN`` marks a reading without a heading;
        ``None`` (or all ``NaN``) means the survey has no headings.
    source : str, optional
        Where the readings came from (a file path), kept as provenance.

    Raises
    ------
    SurveyError
        Shapes differ, arrays are not 1-D, or a position or value is not
        finite (the message names the first bad reading).

    Examples
    --------
    >>> s = Survey([0.0, 1.0], [0.0, 0.0], [10.0, 12.0], heading=[0.0, float("nan")])
    >>> len(s), s.has_heading, int(s.heading_known.sum())
    (2, True, 1)
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    value: NDArray[np.float64]
    heading: NDArray[np.float64] | None = None
    source: str = ""

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("x", "y", "value"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.ndim != 1:
                raise SurveyError(f"survey {name} must be a 1-D array, got shape {a.shape}")
            arrays[name] = a
        n = arrays["x"].size
        for name, a in arrays.items():
            if a.size != n:
                raise SurveyError(f"survey arrays differ in length: x has {n} readings, {name} has {a.size}")
            bad = ~np.isfinite(a)
            if np.any(bad):
                k = int(np.flatnonzero(bad)[0])
                raise SurveyError(f"survey {name} is not finite at reading {k} ({a[k]!r}); every reading needs one")
            object.__setattr__(self, name, _readonly(a))
        if self.heading is not None:
            h = np.asarray(self.heading, dtype=float)
            if h.shape != (n,):
                raise SurveyError(f"survey heading must have shape ({n},), got {h.shape}")
            if np.any(np.isinf(h)):
                k = int(np.flatnonzero(np.isinf(h))[0])
                raise SurveyError(f"survey heading is infinite at reading {k}; use NaN for 'no heading'")
            object.__setattr__(self, "heading", None if np.all(np.isnan(h)) else _readonly(h))
        if not isinstance(self.source, str):
            raise SurveyError(f"survey source must be a string, got {type(self.source).__name__}")

    def __len__(self) -> int:
        return int(self.x.size)

    @property
    def has_heading(self) -> bool:
        """Whether any reading carries a heading."""
        return self.heading is not None

    @property
    def heading_known(self) -> NDArray[np.bool_]:
        """Boolean mask, shape ``(N,)``: readings that carry a heading."""
        if self.heading is None:
            return np.zeros(len(self), dtype=bool)
        return np.isfinite(self.heading)

    @property
    def positions(self) -> NDArray[np.float64]:
        """Reading positions, shape ``(N, 2)``, metres."""
        return np.column_stack([self.x, self.y])

    @property
    def bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((xmin, xmax), (ymin, ymax))`` of the readings, metres."""
        if len(self) == 0:
            raise SurveyError("an empty survey has no bounds")
        return ((float(self.x.min()), float(self.x.max())), (float(self.y.min()), float(self.y.max())))

    def subset(self, keep: ArrayLike) -> Survey:
        """Return the readings selected by a boolean mask or index array.

        Parameters
        ----------
        keep : array_like of bool, shape (N,), or of int
            Readings to keep.

        Returns
        -------
        Survey
            A new survey (same ``source``).
        """
        k = np.asarray(keep)
        h = None if self.heading is None else self.heading[k]
        return Survey(self.x[k], self.y[k], self.value[k], heading=h, source=self.source)

    @classmethod
    def read_csv(cls, path: str | Path) -> Survey:
        """Read a survey CSV file.

        The header is ``x,y,value`` or ``x,y,heading_deg,value`` (any column
        order; names are case-insensitive). ``heading_deg`` is in degrees in
        the vehicle's ``theta`` convention (counter-clockwise from east); an
        empty ``heading_deg`` field marks a reading without heading. Blank
        lines and lines starting with ``#`` are skipped.

        Parameters
        ----------
        path : str or Path
            The CSV file.

        Returns
        -------
        Survey
            The readings (headings converted to radians).

        Raises
        ------
        SurveyError
            Missing or unreadable file, a bad or duplicate header, or a row
            with a missing field, a non-numeric or non-finite value; the
            message names the line.
        """
        p = Path(path)
        if not p.exists():
            raise SurveyError(f"survey file {p} does not exist")
        if p.is_dir():
            raise SurveyError(f"survey file {p} is a directory")
        try:
            with p.open(newline="", encoding="utf-8-sig") as fh:
                return cls._parse_csv(csv.reader(fh), str(p))
        except UnicodeDecodeError as exc:
            raise SurveyError(f"survey file {p} is not UTF-8 text ({exc.reason})") from exc
        except csv.Error as exc:
            raise SurveyError(f"survey file {p}: malformed CSV ({exc})") from exc
        except OSError as exc:
            raise SurveyError(f"cannot read survey file {p}: {exc}") from exc

    @classmethod
    def _parse_csv(cls, reader: Any, name: str) -> Survey:
        header: list[str] | None = None
        cols: dict[str, int] = {}
        rows: list[tuple[float, float, float, float]] = []
        for row in reader:
            lineno = reader.line_num
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            if header is None:
                header = [c.strip().lower() for c in row]
                cols = _parse_header(header, name, lineno)
                continue
            if [c.strip().lower() for c in row] == header:
                raise SurveyError(f"{name} line {lineno}: the header is repeated (concatenated files?)")
            if len(row) != len(header):
                raise SurveyError(
                    f"{name} line {lineno}: expected {len(header)} fields ({','.join(header)}), got {len(row)}"
                )
            vals = []
            for col in _CSV_COLUMNS:
                if col not in cols:
                    vals.append(math.nan)
                    continue
                text = row[cols[col]].strip()
                if not text:
                    if col == "heading_deg":
                        vals.append(math.nan)
                        continue
                    raise SurveyError(f"{name} line {lineno}: field {col!r} is empty")
                try:
                    v = float(text)
                except ValueError:
                    raise SurveyError(f"{name} line {lineno}: field {col!r} = {text!r} is not a number") from None
                if not math.isfinite(v):
                    raise SurveyError(f"{name} line {lineno}: field {col!r} = {text!r} is not finite")
                vals.append(v)
            rows.append((vals[0], vals[1], vals[2], vals[3]))
        if header is None:
            raise SurveyError(f"{name} is empty; expected a header x,y,value or x,y,heading_deg,value")
        if not rows:
            raise SurveyError(f"{name} has a header but no readings")
        arr = np.asarray(rows, dtype=float)
        heading = np.deg2rad(arr[:, 2]) if "heading_deg" in cols else None
        return cls(arr[:, 0], arr[:, 1], arr[:, 3], heading=heading, source=name)

    def write_csv(self, path: str | Path) -> Path:
        """Write the survey as CSV (``x,y,heading_deg,value``, or ``x,y,value`` without headings).

        Parameters
        ----------
        path : str or Path
            Output file; its folder must exist.

        Returns
        -------
        Path
            The path written.
        """
        p = Path(path)
        if not p.parent.exists():
            raise SurveyError(f"cannot write {p}: folder {p.parent} does not exist")
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            if self.heading is None:
                w.writerow(["x", "y", "value"])
                for xi, yi, vi in zip(self.x.tolist(), self.y.tolist(), self.value.tolist(), strict=True):
                    w.writerow([repr(xi), repr(yi), repr(vi)])
            else:
                w.writerow(["x", "y", "heading_deg", "value"])
                hd = np.rad2deg(self.heading).tolist()
                for xi, yi, hi, vi in zip(self.x.tolist(), self.y.tolist(), hd, self.value.tolist(), strict=True):
                    w.writerow([repr(xi), repr(yi), "" if math.isnan(hi) else repr(hi), repr(vi)])
        return p


def _parse_header(header: list[str], name: str, lineno: int) -> dict[str, int]:
    seen: dict[str, int] = {}
    for i, col in enumerate(header):
        if col in seen:
            raise SurveyError(f"{name} line {lineno}: header repeats column {col!r}")
        seen[col] = i
    unknown = [c for c in header if c not in _CSV_COLUMNS]
    if unknown:
        hint = " (headings go in column 'heading_deg', in degrees)" if {"heading", "theta"} & set(unknown) else ""
        raise SurveyError(
            f"{name} line {lineno}: unknown column(s) {unknown}{hint}; "
            "expected the header x,y,value or x,y,heading_deg,value"
        )
    missing = [c for c in ("x", "y", "value") if c not in seen]
    if missing:
        raise SurveyError(
            f"{name} line {lineno}: header {','.join(header)} lacks column(s) {missing}; "
            "expected x,y,value or x,y,heading_deg,value"
        )
    return seen


@dataclass(frozen=True, eq=False)
class SyntheticSurvey(Survey):
    """A :class:`Survey` simulated from a known map, with its ground truth.

    Parameters
    ----------
    x, y, value, heading, source
        As for :class:`Survey`.
    disturbed : array_like of bool, shape (N,), optional
        Readings that received a large disturbance (the outliers).
    sigma : float, optional
        Standard deviation of the Gaussian sensor noise, nT.
    """

    disturbed: NDArray[np.bool_] | None = None
    sigma: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.disturbed is not None:
            d = np.asarray(self.disturbed, dtype=bool)
            if d.shape != (len(self),):
                raise SurveyError(f"disturbed must have shape ({len(self)},), got {d.shape}")
            object.__setattr__(self, "disturbed", _readonly(d))
        if not (math.isfinite(self.sigma) and self.sigma >= 0):
            raise SurveyError(f"sigma must be a finite number >= 0 (nT), got {self.sigma!r}")


def synthetic_survey(
    map: MagneticMap,
    nodes: ArrayLike | float | None = None,
    headings_deg: Sequence[float] | None = (0.0, 90.0, 180.0, 270.0),
    sigma: float = 1.0,
    outlier_fraction: float = 0.0,
    outlier_nt: float | None = None,
    jitter: float = 0.0,
    rng: RngLike = None,
) -> SyntheticSurvey:
    """Simulate a survey of ``map`` the way the paper's robot took one.

    At every node the vehicle stops and reads the magnetometer once per
    heading; each reading is the map's field at that heading (its heading
    model included) plus Gaussian noise, and a random fraction of readings
    receives a large disturbance (a passing cart, a door).

    Parameters
    ----------
    map : MagneticMap
        The true field.
    nodes : array_like, shape (M, 2), or float, optional
        Stop positions (metres); a float is the spacing of a regular lattice
        over the map's bounds starting at its lower-left corner; ``None``
        (default) uses the map's own valid grid nodes.
    headings_deg : sequence of float or None, optional
        Headings (degrees, counter-clockwise from east) read at every stop;
        ``None`` gives one reading per stop without a heading (and without
        the heading effect).
    sigma : float, optional
        Sensor noise standard deviation, nT, ``>= 0``.
    outlier_fraction : float, optional
        Fraction of readings (in ``[0, 0.5)``) that get a disturbance.
    outlier_nt : float, optional
        Smallest disturbance magnitude, nT; magnitudes are uniform in
        ``[outlier_nt, 2 outlier_nt]`` with a random sign. Default
        ``20 * sigma``.
    jitter : float, optional
        Standard deviation (metres) of the stop position error; readings are
        tagged with the true (jittered) position, clipped to the map.
    rng : numpy.random.Generator or int or None, optional
        Randomness.

    Returns
    -------
    SyntheticSurvey
        The readings, with ``disturbed`` marking the outliers. Stops that fall
        outside the map (masked cells) are dropped.

    Examples
    --------
    >>> import numpy as np
    >>> import magopt as mo
    >>> x = np.linspace(0.0, 3.0, 13); y = np.linspace(0.0, 2.0, 9)
    >>> m = mo.MagneticMap.from_grid(x, y, np.zeros((9, 13)))
    >>> s = synthetic_survey(m, sigma=1.0, outlier_fraction=0.05, rng=0)
    >>> len(s), int(s.disturbed.sum())
    (468, 23)
    """
    if not isinstance(map, MagneticMap):
        raise SurveyError(f"map must be a MagneticMap, got {type(map).__name__}")
    _check_nonneg("sigma", sigma)
    _check_nonneg("jitter", jitter)
    if not (isinstance(outlier_fraction, (int, float)) and 0.0 <= outlier_fraction < 0.5):
        raise SurveyError(f"outlier_fraction must be in [0, 0.5), got {outlier_fraction!r}")
    if outlier_nt is None:
        if outlier_fraction > 0 and sigma == 0:
            raise SurveyError("outlier_nt must be given when sigma is 0 and outlier_fraction > 0")
        outlier_nt = 20.0 * sigma
    _check_nonneg("outlier_nt", outlier_nt)
    gen = as_generator(rng)
    (x0, x1), (y0, y1) = map.bounds
    if nodes is None:
        gx, gy = np.meshgrid(map.x, map.y)
        valid = map.valid
        pos = np.column_stack([gx[valid], gy[valid]])
    elif np.ndim(nodes) == 0:
        step = float(nodes)  # type: ignore[arg-type]
        if not (math.isfinite(step) and step > 0):
            raise SurveyError(f"nodes spacing must be a finite number > 0 (m), got {nodes!r}")
        gx, gy = np.meshgrid(np.arange(x0, x1 + 1e-9 * step, step), np.arange(y0, y1 + 1e-9 * step, step))
        pos = np.column_stack([gx.ravel(), gy.ravel()])
    else:
        pos = np.asarray(nodes, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 2 or not np.all(np.isfinite(pos)):
            raise SurveyError(f"nodes must be a finite (M, 2) array of positions (m), got shape {pos.shape}")
    if headings_deg is None:
        heads = np.array([math.nan])
    else:
        heads = np.deg2rad(np.asarray(headings_deg, dtype=float).ravel())
        if heads.size == 0 or not np.all(np.isfinite(heads)):
            raise SurveyError(f"headings_deg must be finite degrees, got {headings_deg!r}")
    px = np.repeat(pos[:, 0], heads.size)
    py = np.repeat(pos[:, 1], heads.size)
    th = np.tile(heads, pos.shape[0])
    if jitter > 0:
        px = np.clip(px + gen.normal(0.0, jitter, px.size), x0, x1)
        py = np.clip(py + gen.normal(0.0, jitter, py.size), y0, y1)
    xy = np.column_stack([px, py])
    if headings_deg is None:
        truth = map.value(xy, outside="nan")
    else:
        truth = map.value(xy, heading=th, outside="nan")
    keep = np.isfinite(truth)
    px, py, th, truth = px[keep], py[keep], th[keep], truth[keep]
    n = truth.size
    if n == 0:
        raise SurveyError("no survey stop lies inside the map")
    value = truth + gen.normal(0.0, 1.0, n) * sigma
    disturbed = np.zeros(n, dtype=bool)
    k = round(outlier_fraction * n)
    if k > 0:
        idx = gen.choice(n, size=k, replace=False)
        disturbed[idx] = True
        value[idx] += gen.choice([-1.0, 1.0], size=k) * outlier_nt * (1.0 + gen.random(k))
    return SyntheticSurvey(
        px,
        py,
        value,
        heading=None if headings_deg is None else th,
        source="synthetic",
        disturbed=disturbed,
        sigma=float(sigma),
    )


def _check_nonneg(name: str, v: Any, allow_inf: bool = False) -> float:
    ok = isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
    fv = float(v) if ok else math.nan
    if not ok or math.isnan(fv) or fv < 0 or (math.isinf(fv) and not allow_inf):
        raise SurveyError(f"{name} must be a finite number >= 0, got {v!r}")
    return fv


# ---------------------------------------------------------------------------- fit options and result
@dataclass(frozen=True)
class Smoothing:
    """Smoothing weights of the anomaly ``m`` and the heading coefficients ``a``, ``b``.

    Dimensionless and scale-free (see the module notes): each weights the mean
    squared second difference of node values per node, in noise units,
    against the mean loss per reading.

    Parameters
    ----------
    m : float
        Weight on the anomaly, ``>= 0``.
    a : float
        Weight on the cosine heading coefficient, ``>= 0``.
    b : float
        Weight on the sine heading coefficient, ``>= 0``.

    Examples
    --------
    >>> Smoothing(m=1e-3, a=0.1, b=0.1).scaled(10.0)
    Smoothing(m=0.01, a=1.0, b=1.0)
    """

    m: float = 1e-4
    a: float = 0.3
    b: float = 0.3

    def __post_init__(self) -> None:
        for name in ("m", "a", "b"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InvalidInputError(f"smoothing weight {name} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))

    def scaled(self, factor: float) -> Smoothing:
        """All three weights times ``factor``.

        Parameters
        ----------
        factor : float
            Multiplier, ``>= 0``.

        Returns
        -------
        Smoothing
            The scaled weights.
        """
        return Smoothing(self.m * factor, self.a * factor, self.b * factor)

    def as_tuple(self) -> tuple[float, float, float]:
        """Return the weights as a tuple.

        Returns
        -------
        tuple of float
            ``(m, a, b)``.
        """
        return (self.m, self.a, self.b)


@dataclass(frozen=True)
class CVScore:
    """Cross-validation score of one set of smoothing weights.

    Parameters
    ----------
    smoothing : Smoothing
        The weights tried.
    score : float
        Mean held-out loss per reading, in noise units (Huber or squared, as
        the fit); lower is better.
    spread : float
        Standard error of ``score`` over the folds.
    """

    smoothing: Smoothing
    score: float
    spread: float


@dataclass(frozen=True, eq=False)
class SurveyFit:
    """Result of :func:`build_map`.

    Parameters
    ----------
    map : MagneticMap
        The fitted map (anomaly ``m`` and, if fitted, heading model ``a``,
        ``b``); nodes without data within ``mask_radius`` are masked
        (outside). Provenance is in ``map.attrs``.
    residuals : ndarray, shape (N,)
        Reading minus the fit's model of it (node values interpolated as
        ``interpolation`` says, heading effect included), nT. At nodes this
        equals reading minus ``map.value``; between nodes the map's spline
        differs from the fit's interpolation by a small higher-order term.
    outliers : ndarray of bool, shape (N,)
        Readings in Huber's linear zone and beyond ``outlier_threshold``.
    noise_sigma : float
        Robust noise scale of the residuals, ``1.4826 MAD / sqrt(1 - p/N)``, nT.
    residual_rms : float
        RMS of all residuals, nT.
    inlier_rms : float
        RMS of the residuals of readings not flagged as outliers, nT.
    huber : float or None
        Huber threshold used, nT; ``None`` for a least-squares fit.
    outlier_threshold : float
        Residual magnitude above which a reading is flagged, nT.
    smoothing : Smoothing
        Weights used.
    cv_scores : tuple of CVScore or None
        Cross-validation scores when ``smoothing="cv"``.
    stderr : ndarray, shape (ny, nx), or None
        Per-node standard error of ``m`` from noise propagation, nT
        (excludes smoothing bias); ``None`` when not computed.
    heading_stderr : ndarray, shape (2, ny, nx), or None
        Standard errors of ``a`` and ``b``, nT.
    effective_parameters : float
        Trace of the fit's hat matrix (degrees of freedom used).
    cell : float
        Grid cell size, metres.
    mask_radius : float
        Masking radius, metres.
    n_readings : int
        Readings used (inside the extent).
    n_dropped : int
        Readings outside a given extent, not used.
    solver : str
        cvxpy solver name.
    status : str
        Solver status of the final fit.
    solve_count : int
        Number of cvxpy solves (final fit, refit and cross-validation).
    timings : tuple of (str, float)
        Wall time of each stage, seconds.
    """

    map: MagneticMap
    residuals: NDArray[np.float64]
    outliers: NDArray[np.bool_]
    noise_sigma: float
    residual_rms: float
    inlier_rms: float
    huber: float | None
    outlier_threshold: float
    smoothing: Smoothing
    cv_scores: tuple[CVScore, ...] | None
    stderr: NDArray[np.float64] | None
    heading_stderr: NDArray[np.float64] | None
    effective_parameters: float
    cell: float
    mask_radius: float
    n_readings: int
    n_dropped: int
    solver: str
    status: str
    solve_count: int
    timings: tuple[tuple[str, float], ...] = field(default=())

    @property
    def n_outliers(self) -> int:
        """Number of readings flagged as outliers."""
        return int(self.outliers.sum())

    @property
    def build_time(self) -> float:
        """Total wall time of :func:`build_map`, seconds."""
        return float(sum(t for _, t in self.timings))

    def summary(self) -> str:
        """Human-readable fit diagnostics (several lines).

        Returns
        -------
        str
            Grid, weights, noise, residuals, outliers, mask, solver, timings.
        """
        ny, nx = self.map.shape
        (x0, x1), (y0, y1) = self.map.bounds
        valid = self.map.valid
        u = self.map.units
        lines = [
            f"readings:   {self.n_readings}"
            + (f" ({self.n_dropped} outside the extent dropped)" if self.n_dropped else ""),
            f"grid:       {nx} x {ny} nodes, cell {self.cell:g} m, x=[{x0:g}, {x1:g}] m, y=[{y0:g}, {y1:g}] m",
            f"heading:    {'a, b fitted' if self.map.has_heading_model else 'none (anomaly only)'}",
            f"smoothing:  m={self.smoothing.m:g} a={self.smoothing.a:g} b={self.smoothing.b:g}"
            + (" (cross-validated)" if self.cv_scores else ""),
            "loss:       " + (f"Huber, threshold {self.huber:.4g} {u}" if self.huber is not None else "least squares"),
            f"noise:      robust sigma {self.noise_sigma:.4g} {u} "
            f"(effective parameters {self.effective_parameters:.0f})",
            f"residuals:  RMS {self.residual_rms:.4g} {u} (all), {self.inlier_rms:.4g} {u} (inliers)",
            f"outliers:   {self.n_outliers} ({100.0 * self.n_outliers / max(self.n_readings, 1):.2f} %) "
            f"beyond {self.outlier_threshold:.4g} {u}",
            f"mask:       {int((~valid).sum())} of {valid.size} nodes outside (no reading within "
            f"{self.mask_radius:g} m)",
        ]
        if self.stderr is not None:
            se = self.stderr[valid]
            lines.append(f"std error:  m median {np.median(se):.3g} {u}, max {np.max(se):.3g} {u} (valid nodes)")
        lines.append(f"solver:     {self.solver} ({self.status}), {self.solve_count} solve(s)")
        lines.append(
            "time:       " + ", ".join(f"{k} {v:.2f} s" for k, v in self.timings) + f" (total {self.build_time:.2f} s)"
        )
        return "\n".join(lines)


# ---------------------------------------------------------------------------- grid and operators
@dataclass(frozen=True, eq=False)
class _Grid:
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    cell: float

    @property
    def nx(self) -> int:
        return int(self.x.size)

    @property
    def ny(self) -> int:
        return int(self.y.size)

    @property
    def k(self) -> int:
        return self.nx * self.ny


def _default_cell(px: NDArray[np.float64], py: NDArray[np.float64]) -> float:
    """Choose a cell size from the data.

    The larger of the median nearest-neighbour distance between distinct
    positions and the side of the bounding-box area per distinct position, to
    2 significant digits.
    """
    from scipy.spatial import cKDTree

    pts = np.unique(np.column_stack([px, py]), axis=0)
    d, _ = cKDTree(pts).query(pts, k=2)
    d_nn = float(np.median(d[:, 1]))
    area = float(np.ptp(pts[:, 0]) * np.ptp(pts[:, 1]))
    d_area = math.sqrt(area / pts.shape[0]) if area > 0 else 0.0
    c = max(d_nn, d_area)
    if not c > 0:
        raise SurveyError("cannot choose a cell size: all readings lie at one point")
    return float(f"{c:.2g}")


def _axis(lo: float, hi: float, cell: float, name: str) -> NDArray[np.float64]:
    n = math.ceil((hi - lo) / cell - 1e-9) + 1
    if n < 4:
        raise SurveyError(
            f"the {name} extent [{lo:g}, {hi:g}] m spans {n} node(s) at cell {cell:g} m; a map needs at least "
            f"4 nodes per axis: choose cell <= {(hi - lo) / 3:.3g} m"
        )
    return np.asarray(lo + cell * np.arange(n), dtype=np.float64)


def _make_grid(
    survey: Survey,
    cell: float | None,
    extent: tuple[tuple[float, float], tuple[float, float]] | None,
) -> tuple[_Grid, NDArray[np.bool_]]:
    if extent is None:
        (x0, x1), (y0, y1) = survey.bounds
        inside = np.ones(len(survey), dtype=bool)
    else:
        try:
            (x0, x1), (y0, y1) = (
                (float(extent[0][0]), float(extent[0][1])),
                (float(extent[1][0]), float(extent[1][1])),
            )
        except (TypeError, ValueError, IndexError):
            raise SurveyError(f"extent must be ((xmin, xmax), (ymin, ymax)) in metres, got {extent!r}") from None
        if not all(map(math.isfinite, (x0, x1, y0, y1))) or x1 <= x0 or y1 <= y0:
            raise SurveyError(f"extent must be finite with xmin < xmax and ymin < ymax, got {extent!r}")
        inside = (survey.x >= x0) & (survey.x <= x1) & (survey.y >= y0) & (survey.y <= y1)
        if int(inside.sum()) < MIN_READINGS:
            raise SurveyError(
                f"only {int(inside.sum())} of {len(survey)} readings lie inside the extent {extent!r}; "
                f"at least {MIN_READINGS} are needed"
            )
    px, py = survey.x[inside], survey.y[inside]
    _check_geometry(px, py)
    if cell is None:
        cell = _default_cell(px, py)
    else:
        cell = _check_nonneg("cell", cell)
        if cell <= 0:
            raise SurveyError(f"cell must be a finite number > 0 (m), got {cell!r}")
    gx = _axis(x0, x1, cell, "x")
    gy = _axis(y0, y1, cell, "y")
    if gx.size * gy.size > MAX_NODES:
        raise SurveyError(
            f"a {gx.size} x {gy.size} grid at cell {cell:g} m exceeds {MAX_NODES} nodes; choose a larger cell"
        )
    return _Grid(gx, gy, float(cell)), inside


def _check_geometry(px: NDArray[np.float64], py: NDArray[np.float64]) -> None:
    n = px.size
    if n < MIN_READINGS:
        raise SurveyError(f"the survey has {n} reading(s); at least {MIN_READINGS} are needed to build a map")
    pts = np.column_stack([px, py])
    c = pts - pts.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[0] == 0:
        raise SurveyError(f"all {n} readings lie at one point {pts[0].tolist()}; a map needs readings spread in 2-D")
    if sv[1] <= 1e-9 * sv[0]:
        raise SurveyError(f"all {n} readings lie on one line; a map needs readings spread in 2-D")


def _bilinear(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64]) -> sp.csr_matrix:
    """Sparse (N, K) bilinear interpolation weights from node values (row-major ``j * nx + i``) to readings."""
    n = px.size
    u = (px - grid.x[0]) / grid.cell
    v = (py - grid.y[0]) / grid.cell
    ix = np.clip(np.floor(u).astype(np.int64), 0, grid.nx - 2)
    iy = np.clip(np.floor(v).astype(np.int64), 0, grid.ny - 2)
    fx = np.clip(u - ix, 0.0, 1.0)
    fy = np.clip(v - iy, 0.0, 1.0)
    base = iy * grid.nx + ix
    cols = np.stack([base, base + 1, base + grid.nx, base + grid.nx + 1], axis=1).ravel()
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1).ravel()
    rows = np.repeat(np.arange(n), 4)
    return sp.csr_matrix((w, (rows, cols)), shape=(n, grid.k))


def _keys_weights(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Keys (1981) cubic-convolution weights (a = -1/2) of nodes ``i-1, i, i+1, i+2`` at fraction ``t``."""
    t2, t3 = t * t, t * t * t
    return np.stack(
        [-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0, -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2],
        axis=1,
    )


def _axis_cubic(u: NDArray[np.float64], n: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Per-axis node indices and weights, shape (N, 6).

    Keys weights, with the ghost nodes beyond either end replaced by Keys'
    boundary extrapolation ``f[-1] = 3 f[0] - 3 f[1] + f[2]`` (so 6 slots,
    some zero).
    """
    i = np.clip(np.floor(u).astype(np.int64), 0, n - 2)
    t = np.clip(u - i, 0.0, 1.0)
    w4 = _keys_weights(t)
    idx = np.stack([i - 1, i, i + 1, i + 2], axis=1)
    extra_idx = np.zeros((u.size, 2), dtype=np.int64)
    extra_w = np.zeros((u.size, 2))
    lo = idx[:, 0] < 0  # ghost f[-1]: 3 f0 - 3 f1 + f2
    if np.any(lo):
        g = w4[lo, 0].copy()
        w4[lo, 0] = 0.0
        idx[lo, 0] = 0
        w4[lo, 1] += 3.0 * g
        w4[lo, 2] -= 3.0 * g
        extra_idx[lo, 0] = 2
        extra_w[lo, 0] = g
    hi = idx[:, 3] > n - 1  # ghost f[n]: 3 f[n-1] - 3 f[n-2] + f[n-3]
    if np.any(hi):
        g = w4[hi, 3].copy()
        w4[hi, 3] = 0.0
        idx[hi, 3] = n - 1
        w4[hi, 2] += 3.0 * g
        w4[hi, 1] -= 3.0 * g
        extra_idx[hi, 1] = n - 3
        extra_w[hi, 1] = g
    return np.concatenate([idx, extra_idx], axis=1), np.concatenate([w4, extra_w], axis=1)


def _cubic(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64]) -> sp.csr_matrix:
    """Sparse (N, K) cubic-convolution interpolation weights from node values to readings.

    16 nodes per reading inside, a few more next to the edges; exact for
    quadratics, interpolating at the nodes.
    """
    n = px.size
    ix, wx = _axis_cubic((px - grid.x[0]) / grid.cell, grid.nx)
    iy, wy = _axis_cubic((py - grid.y[0]) / grid.cell, grid.ny)
    cols = (iy[:, :, None] * grid.nx + ix[:, None, :]).reshape(n, -1)
    w = (wy[:, :, None] * wx[:, None, :]).reshape(n, -1)
    keep = w != 0.0
    rows = np.broadcast_to(np.arange(n)[:, None], w.shape)
    m = sp.csr_matrix((w[keep], (rows[keep], cols[keep])), shape=(n, grid.k))
    m.sum_duplicates()
    return m


def _second_differences(nx: int, ny: int) -> sp.csr_matrix:
    """Stacked ``[d_xx; d_yy; sqrt(2) d_xy]`` of node values (row-major), shape (R, nx * ny)."""

    def d2(n: int) -> sp.spmatrix:
        return sp.diags([np.ones(n - 2), -2.0 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2], shape=(n - 2, n))

    def d1(n: int) -> sp.spmatrix:
        return sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))

    dxx = sp.kron(sp.identity(ny), d2(nx))
    dyy = sp.kron(d2(ny), sp.identity(nx))
    dxy = math.sqrt(2.0) * sp.kron(d1(ny), d1(nx))
    return sp.vstack([dxx, dyy, dxy]).tocsr()


@dataclass(frozen=True, eq=False)
class _Problem:
    """The linear-algebra pieces of a fit, in noise-scaled units."""

    a: sp.csr_matrix  # (N, F*K) design matrix
    d: sp.csr_matrix  # (R, K) second differences
    nx: int
    ny: int
    fields: int  # 1 (m) or 3 (m, a, b)
    reach: int  # largest index distance between two nodes coupled by the normal equations

    @property
    def k(self) -> int:
        """Nodes per field."""
        return self.nx * self.ny

    def factor(self, s: sp.spmatrix) -> _Factor:
        """Factor a symmetric positive definite (F*K, F*K) matrix in nested-dissection order."""
        return _Factor(s, _nested_dissection(self.nx, self.ny, max(self.reach, 2), self.fields))

    def penalty_matrix(self, weights: Sequence[float], n: int) -> sp.csr_matrix:
        """Rows ``L`` with ``||L z||^2 = n/K sum_f lambda_f ||D z_f||^2 + ridge``; shape (F*(R+K), F*K)."""
        scale = n / self.k
        blocks = []
        ident = sp.identity(self.k, format="csr")
        for f in range(self.fields):
            blocks.append(sp.vstack([math.sqrt(scale * weights[f]) * self.d, math.sqrt(scale * RIDGE) * ident]))
        return sp.block_diag(blocks, format="csr")


def _build_problem(grid: _Grid, s: Survey, interpolation: str, fit_heading: bool) -> _Problem:
    if interpolation == "cubic":
        w, reach = _cubic(grid, s.x, s.y), 3
    else:
        w, reach = _bilinear(grid, s.x, s.y), 1
    a, fields = _design(w, s.heading, fit_heading)
    return _Problem(a, _second_differences(grid.nx, grid.ny), grid.nx, grid.ny, fields, reach)


def _design(w: sp.csr_matrix, heading: NDArray[np.float64] | None, fit_heading: bool) -> tuple[sp.csr_matrix, int]:
    if not fit_heading or heading is None:
        return w, 1
    known = np.isfinite(heading)
    c = np.where(known, np.cos(np.where(known, heading, 0.0)), 0.0)
    s = np.where(known, np.sin(np.where(known, heading, 0.0)), 0.0)
    return sp.hstack([w, sp.diags(c) @ w, sp.diags(s) @ w], format="csr"), 3


def _check_heading_spread(heading: NDArray[np.float64]) -> None:
    h = heading[np.isfinite(heading)]
    basis = np.column_stack([np.ones(h.size), np.cos(h), np.sin(h)])
    gram = basis.T @ basis / max(h.size, 1)
    lo = float(np.linalg.eigvalsh(gram)[0])
    if lo < 1e-2:
        distinct = np.unique(np.round(np.rad2deg(np.mod(h, 2 * np.pi)), 3))
        shown = ", ".join(f"{d:g}" for d in distinct[:6]) + (", ..." if distinct.size > 6 else "")
        raise SurveyError(
            f"the survey headings ({shown} deg) do not determine a heading model a cos(theta) + b sin(theta): "
            "read at least 3 well-spread headings, or pass heading_model=False to fit the anomaly only"
        )


# ---------------------------------------------------------------------------- solves
def _robust_sigma(r: NDArray[np.float64], p_eff: float) -> float:
    n = r.size
    mad = float(np.median(np.abs(r - np.median(r))))
    dof = max(1.0 - p_eff / n, 1.0 / n)
    return MAD_TO_SIGMA * mad / math.sqrt(dof)


def _nested_dissection(nx: int, ny: int, width: int, fields: int) -> NDArray[np.int64]:
    """Nested-dissection order of the unknowns of a regular grid (fields of a node kept together).

    The grid is split recursively across its longer side by a separator
    ``width`` nodes wide (at least the coupling reach of the matrix, so the two
    halves do not interact), halves first and separator last: the fill of a
    sparse Cholesky factor of a 2-D grid then grows as ``K log K``
    (George, SIAM J. Numer. Anal. 10, 1973), which SuperLU's minimum-degree
    orderings did not reach here (measured 1.5-2x more time).
    """
    order: list[NDArray[np.int64]] = []
    stack = [(0, nx, 0, ny, False)]
    while stack:
        i0, i1, j0, j1, emit = stack.pop()
        w, h = i1 - i0, j1 - j0
        if emit or w * h <= 16 or (w <= 2 * width + 1 and h <= 2 * width + 1):
            jj, ii = np.mgrid[j0:j1, i0:i1]
            order.append((jj * nx + ii).ravel())
            continue
        # pushed in reverse: first half, second half, then the separator
        if w >= h:
            m = i0 + (w - width) // 2
            stack += [(m, m + width, j0, j1, True), (m + width, i1, j0, j1, False), (i0, m, j0, j1, False)]
        else:
            m = j0 + (h - width) // 2
            stack += [(i0, i1, m, m + width, True), (i0, i1, m + width, j1, False), (i0, i1, j0, m, False)]
    nodes = np.concatenate(order)
    k = nx * ny
    return (nodes[:, None] + k * np.arange(fields)[None, :]).ravel()


class _Factor:
    """Sparse LU (no pivoting: the matrix is symmetric positive definite) in a given order."""

    def __init__(self, s: sp.spmatrix, perm: NDArray[np.int64]) -> None:
        from scipy.sparse.linalg import splu

        csr = sp.csr_matrix(s)
        self._perm = perm
        try:
            self._lu = splu(
                sp.csc_matrix(csr[perm][:, perm]),
                permc_spec="NATURAL",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError as exc:  # singular: the ridge prevents it, but say so if it happens
            raise SolverError(f"the survey normal equations are singular ({exc})") from exc

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """``S^-1 b`` for a vector, or column by column for a matrix (SuperLU's multi-column solve is slower)."""
        b = np.asarray(b, dtype=float)
        out = np.empty_like(b)
        if b.ndim == 1:
            out[self._perm] = self._lu.solve(np.ascontiguousarray(b[self._perm]))
            return out
        for j in range(b.shape[1]):
            out[self._perm, j] = self._lu.solve(np.ascontiguousarray(b[self._perm, j]))
        return out


def _hat_trace(lu: _Factor, gram: sp.spmatrix, nz: int, gen: np.random.Generator) -> float:
    """Hutchinson estimate of ``tr(S^-1 G)`` (Rademacher probes)."""
    u = gen.choice([-1.0, 1.0], size=(nz, TRACE_PROBES))
    y = lu.solve(np.asarray(gram @ u))
    return float(np.mean(np.sum(u * y, axis=0)))


def _pilot_sigma(
    prob: _Problem, v: NDArray[np.float64], weights: Sequence[float], robust: bool, gen: np.random.Generator
) -> float:
    """Robust noise scale from a least-squares fit by a sparse direct solve (nT, like ``v``).

    With ``robust``, one iteratively-reweighted step towards the Huber fit
    follows (weights ``min(1, 1.345 s / |r|)``), so that gross outliers, which
    least squares smears over their neighbours, do not inflate the scale.
    """
    n = v.size
    lmat = prob.penalty_matrix(weights, n)
    ltl = lmat.T @ lmat
    w = np.ones(n)
    sigma = 0.0
    for _ in range(2 if robust else 1):
        gram = (prob.a.T @ sp.diags(w) @ prob.a).tocsr()
        lu = prob.factor(gram + ltl)
        z = lu.solve(np.asarray(prob.a.T @ (w * v)).ravel())
        r = v - prob.a @ z
        sigma = _robust_sigma(r, _hat_trace(lu, gram, prob.a.shape[1], gen))
        if not sigma > 0:
            break
        w = np.minimum(1.0, HUBER_K * sigma / np.maximum(np.abs(r), 1e-300))
    return sigma


def _pilot_window(grid: _Grid, s: Survey) -> tuple[_Grid, NDArray[np.bool_]]:
    """Choose a sub-grid around the survey's median position holding about :data:`PILOT_READINGS` readings.

    The pilot only estimates the noise scale, so on large surveys it runs on
    a window; this keeps its cost bounded (the final fit, on all readings,
    re-estimates the scale and refits if it moved).
    """
    n = len(s)
    if n <= PILOT_READINGS:
        return grid, np.ones(n, dtype=bool)
    ci = int(np.clip(np.searchsorted(grid.x, np.median(s.x)), 0, grid.nx - 1))
    cj = int(np.clip(np.searchsorted(grid.y, np.median(s.y)), 0, grid.ny - 1))
    half = 2
    while True:
        i0, i1 = max(ci - half, 0), min(ci + half + 1, grid.nx)
        j0, j1 = max(cj - half, 0), min(cj + half + 1, grid.ny)
        x0, x1, y0, y1 = grid.x[i0], grid.x[i1 - 1], grid.y[j0], grid.y[j1 - 1]
        keep = (s.x >= x0) & (s.x <= x1) & (s.y >= y0) & (s.y <= y1)
        whole = i0 == 0 and j0 == 0 and i1 == grid.nx and j1 == grid.ny
        if whole:
            return grid, np.ones(n, dtype=bool)
        if int(keep.sum()) >= PILOT_READINGS and i1 - i0 >= 4 and j1 - j0 >= 4:
            return _Grid(grid.x[i0:i1], grid.y[j0:j1], grid.cell), keep
        half = int(half * 1.25) + 1


def _solver_options(solver: str) -> dict[str, Any]:
    if solver == "OSQP":
        from importlib.metadata import PackageNotFoundError, version

        try:
            major = int(version("osqp").split(".")[0])
        except (PackageNotFoundError, ValueError):
            major = 1
        polish = "polishing" if major >= 1 else "polish"  # renamed in OSQP 1.0
        return {"eps_abs": 1e-5, "eps_rel": 1e-5, polish: False, "max_iter": 50_000}
    if solver == "SCS":
        return {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iters": 50_000}
    return {}


def _cvx_fit(
    a: sp.csr_matrix,
    v: NDArray[np.float64],
    lmat: sp.csr_matrix,
    huber: float | None,
    solver: str,
) -> tuple[NDArray[np.float64], str]:
    """Solve ``min sum rho(A z - v) + ||L z||^2`` with cvxpy (noise-scaled units)."""
    import cvxpy as cp

    z = cp.Variable(a.shape[1])
    r = a @ z - v
    data = cp.sum(cp.huber(r, huber)) if huber is not None else cp.sum_squares(r)  # type: ignore[arg-type]
    problem = cp.Problem(cp.Minimize(data + cp.sum_squares(lmat @ z)))
    try:
        problem.solve(solver=solver, **_solver_options(solver))
    except cp.error.SolverError as exc:
        raise SolverError(f"cvxpy solver {solver} failed on the survey fit: {exc}") from exc
    if problem.status not in ("optimal", "optimal_inaccurate") or z.value is None:
        raise SolverError(f"cvxpy solver {solver} returned status {problem.status!r} for the survey fit")
    return np.asarray(z.value, dtype=float), str(problem.status)


def _loss(r: NDArray[np.float64], huber: float | None) -> NDArray[np.float64]:
    if huber is None:
        return r * r
    ar = np.abs(r)
    return np.where(ar <= huber, r * r, 2.0 * huber * ar - huber * huber)


def _folds(
    px: NDArray[np.float64], py: NDArray[np.float64], k: int, cell: float, gen: np.random.Generator
) -> NDArray[np.int64]:
    """Fold index per reading; readings at the same position share a fold."""
    key = np.round(np.column_stack([px, py]) / (1e-6 * cell)).astype(np.int64)
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = np.asarray(group).ravel()
    ngroups = int(group.max()) + 1
    if ngroups < k:
        raise SurveyError(f"cross-validation needs at least {k} distinct positions, the survey has {ngroups}")
    fold_of_group = gen.permutation(ngroups) % k
    return fold_of_group[group]


def _cross_validate(
    prob: _Problem,
    v: NDArray[np.float64],
    base: Smoothing,
    grid_factors: Sequence[float],
    folds: NDArray[np.int64],
    k: int,
    huber: float | None,
    solver: str,
) -> tuple[CVScore, ...]:
    scores = []
    for factor in grid_factors:
        sm = base.scaled(factor)
        per_fold = []
        for f in range(k):
            train = folds != f
            a_tr = prob.a[train]
            lmat = prob.penalty_matrix(sm.as_tuple(), int(train.sum()))
            z, _ = _cvx_fit(a_tr, v[train], lmat, huber, solver)
            r = v[~train] - prob.a[~train] @ z
            per_fold.append(float(np.mean(_loss(r, huber))))
        arr = np.asarray(per_fold)
        scores.append(CVScore(sm, float(arr.mean()), float(arr.std(ddof=1) / math.sqrt(k)) if k > 1 else 0.0))
    return tuple(scores)


def _stderr(
    lu: _Factor,
    prob: _Problem,
    psi2: NDArray[np.float64],
    grid: _Grid,
) -> NDArray[np.float64]:
    """Estimate standard errors: sqrt of the diagonal of the sandwich covariance ``S^-1 G S^-1``.

    ``lu`` factors ``S = A^T diag(omega) A + L^T L`` (the objective's
    curvature at the solution) and ``G = A^T diag(psi2) A`` is the variance of
    its gradient. The diagonal is estimated by coloured probing: nodes are
    coloured by ``(i mod d, j mod d, field)`` and one probe sums the unit
    vectors of a colour, so each node's estimate is contaminated only by its
    covariances with nodes at least ``d`` cells away (exact when the fit is
    local, as with readings at nodes and light smoothing).
    """
    a = prob.a
    g = (a.T @ sp.diags(psi2) @ a).tocsr()
    d = PROBE_STRIDE
    jj, ii = np.divmod(np.arange(grid.k), grid.nx)
    ncol = d * d
    colour = np.concatenate([(jj % d) * d + (ii % d) + f * ncol for f in range(prob.fields)])
    nz = a.shape[1]
    diag = np.empty(nz)
    batch = 25
    for start in range(0, prob.fields * ncol, batch):
        stop = min(start + batch, prob.fields * ncol)
        rows = np.flatnonzero((colour >= start) & (colour < stop))
        cols = colour[rows] - start
        e = np.zeros((nz, stop - start))
        e[rows, cols] = 1.0
        zc = lu.solve(np.asarray(g @ lu.solve(e)))
        diag[rows] = zc[rows, cols]
    return np.sqrt(np.maximum(diag, 0.0))


def _mask(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64], radius: float) -> NDArray[np.bool_]:
    from scipy.spatial import cKDTree

    if math.isinf(radius):
        return np.ones((grid.ny, grid.nx), dtype=bool)
    gx, gy = np.meshgrid(grid.x, grid.y)
    tree = cKDTree(np.unique(np.column_stack([px, py]), axis=0))
    dist, _ = tree.query(np.column_stack([gx.ravel(), gy.ravel()]), k=1)
    return (dist <= radius * (1 + 1e-9)).reshape(grid.ny, grid.nx)


def _default_mask_radius(grid: _Grid, px: NDArray[np.float64], py: NDArray[np.float64]) -> float:
    """Return ``max(1.5 cell, 3 * median node-to-nearest-reading distance)``.

    It covers the regular gaps between survey lines while masking holes.
    """
    from scipy.spatial import cKDTree

    gx, gy = np.meshgrid(grid.x, grid.y)
    tree = cKDTree(np.unique(np.column_stack([px, py]), axis=0))
    dist, _ = tree.query(np.column_stack([gx.ravel(), gy.ravel()]), k=1)
    return float(max(1.5 * grid.cell, 3.0 * float(np.median(dist))))


# ---------------------------------------------------------------------------- build
def _magopt_version() -> str:
    try:
        from importlib.metadata import version

        return version("magopt")
    except Exception:  # metadata missing in a bare checkout
        return "unknown"


def _as_smoothing(smoothing: float | Smoothing | str | Sequence[float]) -> Smoothing | None:
    if isinstance(smoothing, Smoothing):
        return smoothing
    if isinstance(smoothing, str):
        if smoothing.strip().lower() == "cv":
            return None
        try:
            return _as_smoothing(float(smoothing))
        except ValueError:
            raise InvalidInputError(
                f"smoothing must be a number >= 0, a Smoothing, (m, a, b) or 'cv', got {smoothing!r}"
            ) from None
    if isinstance(smoothing, (int, float)) and not isinstance(smoothing, bool):
        return Smoothing(float(smoothing), float(smoothing), float(smoothing))
    if isinstance(smoothing, Sequence) and len(smoothing) == 3:
        return Smoothing(*(float(s) for s in smoothing))
    raise InvalidInputError(f"smoothing must be a number >= 0, a Smoothing, (m, a, b) or 'cv', got {smoothing!r}")


def build_map(
    survey: Survey,
    cell: float | None = None,
    *,
    extent: tuple[tuple[float, float], tuple[float, float]] | None = None,
    smoothing: float | Smoothing | Sequence[float] | str = Smoothing(),
    loss: Loss = "huber",
    huber: float | None = None,
    mask_radius: float | None = None,
    heading_model: bool | None = None,
    interpolation: Interpolation = "cubic",
    solver: str = "OSQP",
    cv_folds: int = 5,
    cv_grid: Sequence[float] = DEFAULT_CV_GRID,
    stderr: bool = True,
    rng: RngLike = 0,
) -> SurveyFit:
    """Fit a :class:`~magopt.maps.grid.MagneticMap` (and heading model) to scattered survey readings.

    See the module documentation for the model, the objective and why its
    weights are scale-free.

    Parameters
    ----------
    survey : Survey
        The readings (at least :data:`MIN_READINGS`, spread in 2-D).
    cell : float, optional
        Grid cell size, metres. Default: the larger of the median distance
        between neighbouring distinct reading positions and the side of the
        survey's bounding-box area per position, to 2 significant digits (the
        node spacing of a survey taken at grid nodes).
    extent : ((xmin, xmax), (ymin, ymax)), optional
        Area to map, metres; readings outside are dropped. Default: the
        readings' bounding box. Nodes start at ``(xmin, ymin)`` and cover the
        extent.
    smoothing : float or Smoothing or (m, a, b) or "cv", optional
        Smoothing weights (dimensionless): a number applies to all three
        fields; ``"cv"`` chooses a multiple of the default weights by k-fold
        cross-validation. Default ``Smoothing()``: ``m=1e-4`` (barely
        smooths the anomaly: surveys at nodes resolve sharp features) and
        ``a=b=0.3`` (the heading coefficients vary slowly, and smoothing them
        gives the redundancy that exposes outliers when a node has only a
        few headings).
    loss : {"huber", "lsq"}, optional
        Data loss: robust Huber (default) or least squares.
    huber : float, optional
        Huber threshold, nT. Default ``1.345`` times the robust noise scale of
        a pilot least-squares fit.
    mask_radius : float, optional
        Nodes farther than this (metres) from every reading are masked:
        outside the returned map. Default ``max(1.5 cell, 3 median
        node-to-reading distance)``; ``math.inf`` disables masking.
    heading_model : bool, optional
        Fit the heading coefficients ``a``, ``b``. Default: when the survey
        has headings. ``True`` without headings is an error.
    interpolation : {"cubic", "bilinear"}, optional
        How node values give the field at a reading: Keys cubic convolution
        (default; 16 nodes per reading, third-order accurate, consistent
        with the cubic spline of the returned map) or bilinear (4 nodes,
        second-order: between nodes it errs by about ``cell^2 / 8`` times the
        field's curvature, which for scattered readings shows as a bias of
        the node values). Readings exactly at nodes see one node either way.
    solver : {"OSQP", "CLARABEL", "SCS"}, optional
        cvxpy solver (all ship with cvxpy). OSQP is the fastest measured on
        this problem; Clarabel (interior point) is more accurate and slower.
    cv_folds : int, optional
        Folds of the cross-validation (readings at one position stay together).
    cv_grid : sequence of float, optional
        Multipliers of the default weights tried by the cross-validation.
    stderr : bool, optional
        Compute per-node standard errors (two sparse solves per probe
        colour; about as costly as the fit on large grids).
    rng : numpy.random.Generator or int or None, optional
        Randomness of the fold assignment and trace probes; the default seed
        makes builds reproducible.

    Returns
    -------
    SurveyFit
        The map, residuals, outliers, noise scale, standard errors and
        diagnostics; provenance is in ``fit.map.attrs``.

    Raises
    ------
    SurveyError
        Too few readings, readings at one point or on one line, a grid with
        fewer than 4 nodes per axis, headings that cannot determine a heading
        model, or bad options.
    SolverError
        The convex solver failed.
    """
    t_start = time.perf_counter()
    timings: list[tuple[str, float]] = []
    if not isinstance(survey, Survey):
        raise SurveyError(f"survey must be a Survey, got {type(survey).__name__}")
    if loss not in ("huber", "lsq"):
        raise InvalidInputError(f"loss must be 'huber' or 'lsq', got {loss!r}")
    if interpolation not in ("cubic", "bilinear"):
        raise InvalidInputError(f"interpolation must be 'cubic' or 'bilinear', got {interpolation!r}")
    solver_name = str(solver).upper()
    if solver_name not in _SOLVERS:
        raise InvalidInputError(f"solver must be one of {_SOLVERS}, got {solver!r}")
    sm_given = _as_smoothing(smoothing)
    if huber is not None:
        if loss == "lsq":
            raise InvalidInputError("huber= is a threshold of the Huber loss; it cannot be combined with loss='lsq'")
        huber = _check_nonneg("huber", huber)
        if huber <= 0:
            raise SurveyError(f"huber must be a threshold > 0 (nT), got {huber!r}")
    if mask_radius is not None:
        mask_radius = _check_nonneg("mask_radius", mask_radius, allow_inf=True)
    if not isinstance(cv_folds, (int, np.integer)) or isinstance(cv_folds, bool) or cv_folds < 2:
        raise InvalidInputError(f"cv_folds must be an integer >= 2, got {cv_folds!r}")
    factors = [float(f) for f in cv_grid]
    if not factors or any(not (math.isfinite(f) and f >= 0) for f in factors):
        raise InvalidInputError(f"cv_grid must be a non-empty sequence of numbers >= 0, got {cv_grid!r}")
    gen = as_generator(rng)

    grid, inside = _make_grid(survey, cell, extent)
    s = survey.subset(inside) if not np.all(inside) else survey
    fit_heading = s.has_heading if heading_model is None else bool(heading_model)
    if fit_heading:
        if s.heading is None:
            raise SurveyError("heading_model=True needs readings with headings; this survey has none")
        _check_heading_spread(s.heading)
    n = len(s)
    prob = _build_problem(grid, s, interpolation, fit_heading)
    a, fields = prob.a, prob.fields
    offset = float(np.median(s.value))
    v_nt = s.value - offset
    timings.append(("setup", time.perf_counter() - t_start))

    # 1. pilot least squares -> robust noise scale
    t0 = time.perf_counter()
    base = sm_given if sm_given is not None else Smoothing()
    pilot_grid, pilot_keep = _pilot_window(grid, s)
    if pilot_grid is grid:
        sigma = _pilot_sigma(prob, v_nt, base.as_tuple(), loss == "huber", gen)
    else:
        pilot_prob = _build_problem(pilot_grid, s.subset(pilot_keep), interpolation, fit_heading)
        sigma = _pilot_sigma(pilot_prob, v_nt[pilot_keep], base.as_tuple(), loss == "huber", gen)
    # floor of the working noise scale: noise-free (synthetic) data would otherwise give 0
    floor = SIGMA_FLOOR * max(float(np.std(v_nt)), 1e-300)
    sigma = max(sigma, floor)
    timings.append(("pilot", time.perf_counter() - t0))

    def threshold(sig: float) -> float | None:
        if loss == "lsq":
            return None
        return huber if huber is not None else HUBER_K * sig

    # 2. cross-validation of the smoothing weights
    solves = 0
    cv_scores: tuple[CVScore, ...] | None = None
    if sm_given is None:
        t0 = time.perf_counter()
        folds = _folds(s.x, s.y, int(cv_folds), grid.cell, gen)
        m_thr = threshold(sigma)
        cv_thr = None if m_thr is None else m_thr / sigma
        cv_scores = _cross_validate(prob, v_nt / sigma, base, factors, folds, int(cv_folds), cv_thr, solver_name)
        solves += len(factors) * int(cv_folds)
        chosen = min(cv_scores, key=lambda c: c.score).smoothing
        timings.append(("cross-validation", time.perf_counter() - t0))
    else:
        chosen = sm_given

    # 3. the cvxpy fit (in units of the noise scale), refit once if the noise scale moved
    t0 = time.perf_counter()
    lmat = prob.penalty_matrix(chosen.as_tuple(), n)
    sigma_fit = sigma
    for attempt in range(2):
        thr = threshold(sigma_fit)
        thr_s = None if thr is None else thr / sigma_fit
        z, status = _cvx_fit(a, v_nt / sigma_fit, lmat, thr_s, solver_name)
        solves += 1
        r = v_nt / sigma_fit - a @ z
        omega = np.ones(n) if thr_s is None else (np.abs(r) <= thr_s).astype(float)
        h_in = (a.T @ sp.diags(omega) @ a).tocsr()
        lu = prob.factor(h_in + lmat.T @ lmat)
        p_eff = _hat_trace(lu, h_in, a.shape[1], gen)
        sigma_est = sigma_fit * _robust_sigma(r, p_eff)  # ~0 for noise-free data
        sigma = max(sigma_est, floor)
        if attempt == 0 and loss == "huber" and huber is None and abs(sigma / sigma_fit - 1.0) > REFIT_TOL:
            sigma_fit = sigma
            continue
        break
    timings.append(("fit", time.perf_counter() - t0))

    # 4. diagnostics
    t0 = time.perf_counter()
    zs = z * sigma_fit
    residuals = r * sigma_fit
    k = grid.k
    m_nodes = zs[:k] + offset
    shape = (grid.ny, grid.nx)
    hc = zs[k : 2 * k].reshape(shape) if fields == 3 else None
    hs = zs[2 * k :].reshape(shape) if fields == 3 else None
    flag_thr = OUTLIER_K * sigma if thr is None else max(thr, OUTLIER_K * sigma)
    outliers = np.abs(residuals) > flag_thr if flag_thr > 0 else np.zeros(n, dtype=bool)
    se_m = se_h = None
    if stderr:
        # variance of the loss gradient per reading (Huber 1981, sec. 7.6): the noise variance for least
        # squares; the mean squared clipped residual, corrected for the fitted degrees of freedom, for Huber
        if thr_s is None:
            psi2 = np.full(n, (sigma / sigma_fit) ** 2)
        else:
            psi2 = np.full(n, float(np.mean(np.clip(r, -thr_s, thr_s) ** 2)) / max(1.0 - p_eff / n, 1.0 / n))
        se = _stderr(lu, prob, psi2, grid) * sigma_fit
        se_m = se[:k].reshape(shape)
        if fields == 3:
            se_h = np.stack([se[k : 2 * k].reshape(shape), se[2 * k :].reshape(shape)])
    radius = _default_mask_radius(grid, s.x, s.y) if mask_radius is None else float(mask_radius)
    valid = _mask(grid, s.x, s.y, radius)
    cell_ok = valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:]
    if not np.any(cell_ok):
        raise SurveyError(
            f"with mask_radius={radius:g} m no grid cell has data at all four corners; "
            "increase mask_radius or the cell size"
        )
    inl = ~outliers
    rms_all = float(np.sqrt(np.mean(residuals**2)))
    rms_in = float(np.sqrt(np.mean(residuals[inl] ** 2))) if np.any(inl) else math.nan
    attrs: dict[str, Any] = {
        "title": "magopt map built from survey readings",
        "history": f"magopt.maps.survey.build_map, {datetime.now(timezone.utc).isoformat(timespec='seconds')}",
        "magopt_version": _magopt_version(),
        "survey_source": s.source or "arrays",
        "n_readings": int(n),
        "n_readings_with_heading": int(s.heading_known.sum()),
        "cell_m": float(grid.cell),
        "interpolation": interpolation,
        "heading_model": int(fields == 3),
        "smoothing_m": chosen.m,
        "smoothing_a": chosen.a,
        "smoothing_b": chosen.b,
        "smoothing_chosen_by": "cross-validation" if cv_scores else "user",
        "loss": "huber" if thr is not None else "least_squares",
        "solver": solver_name,
        "solver_status": status,
        "noise_sigma_nT": float(sigma_est),
        "residual_rms_nT": rms_all,
        "inlier_rms_nT": rms_in,
        "n_outliers": int(outliers.sum()),
        "outlier_threshold_nT": float(flag_thr),
        "mask_radius_m": float(radius) if math.isfinite(radius) else "inf",
        "n_masked_nodes": int((~valid).sum()),
    }
    if thr is not None:
        attrs["huber_nT"] = float(thr)
    if cv_scores:
        attrs["cv_folds"] = int(cv_folds)
    fitted = MagneticMap.from_grid(
        grid.x, grid.y, m_nodes.reshape(shape), smoothing=0.0, heading_cos=hc, heading_sin=hs, mask=valid, attrs=attrs
    )
    timings.append(("diagnostics", time.perf_counter() - t0))
    return SurveyFit(
        map=fitted,
        residuals=_readonly(residuals),
        outliers=_readonly(outliers),
        noise_sigma=float(sigma_est),
        residual_rms=rms_all,
        inlier_rms=rms_in,
        huber=None if thr is None else float(thr),
        outlier_threshold=float(flag_thr),
        smoothing=chosen,
        cv_scores=cv_scores,
        stderr=None if se_m is None else _readonly(se_m),
        heading_stderr=None if se_h is None else _readonly(se_h),
        effective_parameters=float(p_eff),
        cell=float(grid.cell),
        mask_radius=float(radius),
        n_readings=int(n),
        n_dropped=int(len(survey) - n),
        solver=solver_name,
        status=status,
        solve_count=solves,
        timings=tuple(timings),
    )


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
