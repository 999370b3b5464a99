"""Survey readings: the :class:`Survey` data, its CSV reading and writing, and the synthetic survey generator.

Positions in metres, values in nT, headings in radians (degrees only in the
CSV column ``heading_deg``). Part of :mod:`magopt.maps.survey`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magopt import _validate
from magopt._atomic import atomic_open
from magopt.errors import SurveyError
from magopt.maps.grid import MagneticMap
from magopt.rng import RngLike, as_generator

__all__ = ["Survey", "SyntheticSurvey", "synthetic_survey"]

_CSV_COLUMNS = ("x", "y", "heading_deg", "value", "line", "time")
_ALIASES = {"track": "line"}  # other names accepted in a CSV header
_HEADERLESS = {3: ("x", "y", "value"), 4: ("x", "y", "heading_deg", "value")}


# ---------------------------------------------------------------------------- readings
def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    """Return a read-only copy of an array."""
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Survey:
    """Scattered scalar-magnetometer readings, optionally along paths (a robot log).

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
    line : array_like of int, shape (N,), optional
        Path (track, run) each reading belongs to. With ``line`` or ``time``
        the readings are known to lie along paths; cross-validation then
        holds out whole path segments. Without either, the order of the
        readings is taken as the order along the log where it looks like one
        (see :mod:`magopt.maps.survey.paths`).
    time : array_like, shape (N,), optional
        Time of each reading, seconds (any origin), finite; orders the
        readings along the log and splits it where the time jumps.

    Raises
    ------
    SurveyError
        Shapes differ, arrays are not 1-D, or a position, value, line or time
        is not finite (the message names the first bad reading).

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
    line: NDArray[np.int64] | None = None
    time: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("x", "y", "value"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.ndim != 1:
                raise SurveyError(f"survey {name} must be a 1-D array, got shape {a.shape}")
            arrays[name] = a
        n = arrays["x"].size
        for name in ("line", "time"):
            if getattr(self, name) is not None:
                a = np.asarray(getattr(self, name), dtype=float)
                if a.ndim != 1:
                    raise SurveyError(f"survey {name} must be a 1-D array, got shape {a.shape}")
                arrays[name] = a
        for name, a in arrays.items():
            if a.size != n:
                raise SurveyError(f"survey arrays differ in length: x has {n} readings, {name} has {a.size}")
            bad = ~np.isfinite(a)
            if np.any(bad):
                k = int(np.flatnonzero(bad)[0])
                raise SurveyError(f"survey {name} is not finite at reading {k} ({a[k]!r}); every reading needs one")
            if name == "line":
                if np.any(a != np.round(a)):
                    k = int(np.flatnonzero(a != np.round(a))[0])
                    raise SurveyError(f"survey line must hold integer path ids; reading {k} has {a[k]!r}")
                a = a.astype(np.int64)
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
        """Return the readings selected by a boolean mask or index array (in their order).

        Parameters
        ----------
        keep : array_like of bool, shape (N,), or of int
            Readings to keep.

        Returns
        -------
        Survey
            A new survey (same ``source``; ``line`` and ``time`` kept).
        """
        k = np.asarray(keep)
        h = None if self.heading is None else self.heading[k]
        line = None if self.line is None else self.line[k]
        t = None if self.time is None else self.time[k]
        return Survey(self.x[k], self.y[k], self.value[k], heading=h, source=self.source, line=line, time=t)

    @classmethod
    def read_csv(cls, path: str | Path) -> Survey:
        """Read a survey CSV file (pandas' C parser; errors name the line).

        The header is ``x,y,value`` or ``x,y,heading_deg,value``, optionally
        with ``line`` (or ``track``: integer path id) and ``time`` (seconds)
        columns, in any order; names are case-insensitive. A file without a
        header (its first row is numbers) is ``x,y,value`` (3 columns) or
        ``x,y,heading_deg,value`` (4 columns). ``heading_deg`` is in degrees
        in the vehicle's ``theta`` convention (counter-clockwise from east);
        an empty ``heading_deg`` field marks a reading without heading. Blank
        lines and lines starting with ``#`` are skipped. The readings keep
        their order (the order along the log).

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
            fast = _read_csv_fast(p)
            if fast is not None:
                return cls._from_columns(fast, str(p))
            with p.open(newline="", encoding="utf-8-sig") as fh:
                return cls._from_columns(_parse_csv(csv.reader(fh), str(p)), str(p))
        except UnicodeDecodeError as exc:
            raise SurveyError(f"survey file {p} is not UTF-8 text ({exc.reason})") from exc
        except csv.Error as exc:
            raise SurveyError(f"survey file {p}: malformed CSV ({exc})") from exc
        except OSError as exc:
            raise SurveyError(f"cannot read survey file {p}: {exc}") from exc

    @classmethod
    def _from_columns(cls, cols: dict[str, NDArray[np.float64]], name: str) -> Survey:
        heading = np.deg2rad(cols["heading_deg"]) if "heading_deg" in cols else None
        line, t = cols.get("line"), cols.get("time")  # line: float ids, checked to be integers by Survey
        return cls(cols["x"], cols["y"], cols["value"], heading=heading, source=name, line=line, time=t)  # type: ignore[arg-type]

    def write_csv(self, path: str | Path) -> Path:
        """Write the survey as CSV (``x,y[,heading_deg],value[,line][,time]``), in reading order.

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
        header = ["x", "y"]
        cols: list[list[str]] = [[repr(v) for v in self.x.tolist()], [repr(v) for v in self.y.tolist()]]
        if self.heading is not None:
            header.append("heading_deg")
            cols.append(["" if math.isnan(h) else repr(h) for h in np.rad2deg(self.heading).tolist()])
        header.append("value")
        cols.append([repr(v) for v in self.value.tolist()])
        if self.line is not None:
            header.append("line")
            cols.append([str(v) for v in self.line.tolist()])
        if self.time is not None:
            header.append("time")
            cols.append([repr(v) for v in self.time.tolist()])
        with atomic_open(p, "w", newline="") as fh:  # issue 13: the old file is kept if the write fails
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(zip(*cols, strict=True))
        return p


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _first_row(p: Path) -> tuple[list[str], int] | None:
    """Return the first non-blank, non-comment row of a CSV and its line number (None for an empty file)."""
    with p.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        for row in reader:
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            return row, reader.line_num
    return None


def _columns_of(first: list[str], name: str, lineno: int) -> tuple[list[str], bool]:
    """Column names of a CSV from its first row, and whether that row is a header."""
    cells = [c.strip() for c in first]
    if all(_is_number(c) for c in cells if c) and any(cells):
        if len(cells) not in _HEADERLESS:
            raise SurveyError(
                f"{name} line {lineno}: a file without a header must have 3 columns (x,y,value) or 4 "
                f"(x,y,heading_deg,value), got {len(cells)}; add a header line"
            )
        return list(_HEADERLESS[len(cells)]), False
    header = [_ALIASES.get(c.lower(), c.lower()) for c in cells]
    _parse_header(header, name, lineno)
    return header, True


def _read_csv_fast(p: Path) -> dict[str, NDArray[np.float64]] | None:
    """Parse with pandas (C engine); ``None`` when the file needs the line-by-line parser.

    The line-by-line parser (:func:`_parse_csv`) accepts the same files and
    names the line of any problem; it runs only when pandas fails or the
    result has a missing or non-finite field, so messages are the same.
    """
    import pandas as pd

    first = _first_row(p)
    if first is None:
        return None
    header, has_header = _columns_of(first[0], str(p), first[1])
    try:
        df = pd.read_csv(
            p,
            header=0 if has_header else None,
            names=header,
            comment="#",
            skip_blank_lines=True,
            dtype=np.float64,
            encoding="utf-8-sig",
            skipinitialspace=True,
            engine="c",
        )
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):
        return None
    if df.shape[0] == 0 or df.shape[1] != len(header):
        return None
    out = {c: df[c].to_numpy(dtype=np.float64, copy=True) for c in header}
    for c, a in out.items():
        if c != "heading_deg" and not np.all(np.isfinite(a)):
            return None
        if c == "heading_deg" and np.any(np.isinf(a)):
            return None
    return out


def _parse_csv(reader: Any, name: str) -> dict[str, NDArray[np.float64]]:
    """Line-by-line parser: the reference behaviour and the line-numbered error messages."""
    header: list[str] | None = None
    raw_header: list[str] | None = None
    rows: list[list[float]] = []
    for row in reader:
        lineno = reader.line_num
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if header is None:
            header, has_header = _columns_of(row, name, lineno)
            if has_header:
                raw_header = [c.strip().lower() for c in row]
                continue
        if [c.strip().lower() for c in row] == raw_header:
            raise SurveyError(f"{name} line {lineno}: the header is repeated (concatenated files?)")
        if len(row) != len(header):
            raise SurveyError(
                f"{name} line {lineno}: expected {len(header)} fields ({','.join(header)}), got {len(row)}"
            )
        vals = []
        for col, cell in zip(header, row, strict=True):
            text = cell.strip()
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
        rows.append(vals)
    if header is None:
        raise SurveyError(f"{name} is empty; expected a header x,y,value or x,y,heading_deg,value")
    if not rows:
        raise SurveyError(f"{name} has a header but no readings")
    arr = np.asarray(rows, dtype=float)
    return {c: arr[:, i] for i, c in enumerate(header)}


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
            "expected the header x,y,value or x,y,heading_deg,value (optionally with line and time)"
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
    x, y, value, heading, source, line, time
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
    _validate.nonneg("sigma", sigma, error=SurveyError)
    _validate.nonneg("jitter", jitter, error=SurveyError)
    if not (isinstance(outlier_fraction, (int, float)) and 0.0 <= outlier_fraction < 0.5):
        raise SurveyError(f"outlier_fraction must be in [0, 0.5), got {outlier_fraction!r}")
    if outlier_nt is None:
        if outlier_fraction > 0 and sigma == 0:
            raise SurveyError("outlier_nt must be given when sigma is 0 and outlier_fraction > 0")
        outlier_nt = 20.0 * sigma
    _validate.nonneg("outlier_nt", outlier_nt, error=SurveyError)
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
