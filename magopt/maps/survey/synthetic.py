"""Synthetic robot logs with the traits of real ones: runs along corridors, gaps, heavy-tailed noise, outliers.

:func:`corridor_log` drives a robot through a ladder of corridors over a
known map, several runs with different lateral offsets, reading the
magnetometer every ``step`` metres; the log has drop-outs (gaps), Student-t
noise and rare large disturbances. :func:`indoor_field` is a test field
with the shape of an indoor total field: a smooth gradient plus sharp
steel-like anomalies of several microtesla (vertical dipoles close to the
sensor). Part of :mod:`magopt.maps.survey`; used by the tests and
``benchmarks/survey_accuracy.py``.
"""

from __future__ import annotations

import math

import numpy as np

from magopt import _validate
from magopt.errors import SurveyError
from magopt.maps.grid import MagneticMap
from magopt.maps.survey.readings import SyntheticSurvey
from magopt.rng import RngLike, as_generator

__all__ = ["corridor_log", "indoor_field"]


def indoor_field(
    width: float = 8.0,
    height: float = 6.0,
    cell: float = 0.05,
    sources: int = 12,
    amplitude_nt: float = 4000.0,
    base_nt: float = 45_000.0,
    rng: RngLike = None,
) -> MagneticMap:
    """Return a map of an indoor-like total field: 40-50 uT with sharp disturbances of several uT.

    The field is ``base_nt`` plus a linear gradient (about 1 uT across the
    area) plus the vertical-dipole anomalies ``A (2 d^2 - r^2) / (r^2 + d^2)^(5/2) d^3``
    of ``sources`` steel-like objects at depths ``d`` of 0.15-0.6 m below
    the sensor (sharp: half-widths of about ``d``).

    Parameters
    ----------
    width, height : float
        Extent, metres, from the origin.
    cell : float
        Node spacing of the returned map, metres (fine: the truth).
    sources : int
        Number of disturbances.
    amplitude_nt : float
        Typical peak of a disturbance, nT (each is scaled by 0.3-1.5 with a random sign).
    base_nt : float
        Mean field, nT.
    rng : numpy.random.Generator or int or None
        Randomness.

    Returns
    -------
    MagneticMap
        The field on a regular grid, nT.
    """
    for name, val in (("width", width), ("height", height), ("cell", cell)):
        if _validate.nonneg(name, val, error=SurveyError) <= 0:
            raise SurveyError(f"{name} must be > 0 (m), got {val!r}")
    gen = as_generator(rng)
    x = np.arange(0.0, width + 1e-9 * cell, cell)
    y = np.arange(0.0, height + 1e-9 * cell, cell)
    gx, gy = np.meshgrid(x, y)
    f = base_nt + 1000.0 * (0.6 * gx / width + 0.4 * gy / height)
    for _ in range(int(sources)):
        cx, cy = gen.uniform(0.0, width), gen.uniform(0.0, height)
        d = gen.uniform(0.15, 0.6)
        amp = amplitude_nt * gen.uniform(0.3, 1.5) * gen.choice([-1.0, 1.0])
        r2 = (gx - cx) ** 2 + (gy - cy) ** 2
        f += amp * d**3 * (2 * d * d - r2) / (r2 + d * d) ** 2.5 / 2.0
    return MagneticMap.from_grid(x, y, f)


def _ladder(x0: float, x1: float, y0: float, y1: float) -> list[tuple[float, float]]:
    """Waypoints of a tour through three horizontal and two vertical corridors."""
    w, h = x1 - x0, y1 - y0
    xl, xr = x0 + 0.1 * w, x0 + 0.9 * w
    yb, ym, yt = y0 + 0.15 * h, y0 + 0.5 * h, y0 + 0.85 * h
    return [(xl, yb), (xr, yb), (xr, ym), (xl, ym), (xl, yt), (xr, yt)]


def corridor_log(
    truth: MagneticMap,
    runs: int = 5,
    step: float | None = None,
    corridor_width: float | None = None,
    gap_fraction: float = 0.05,
    noise_nt: float | None = None,
    t_df: float = 3.0,
    outlier_fraction: float = 0.01,
    rng: RngLike = None,
) -> SyntheticSurvey:
    """Simulate a robot log: ``runs`` tours of a corridor ladder over ``truth``, with gaps, t noise and outliers.

    Each run follows the same tour (three horizontal corridors joined at
    alternate ends) with its own lateral offset, uniform within the
    corridor width and wandering slowly along the run. Readings are every
    ``step`` metres; ``gap_fraction`` of them are lost in a few drop-outs per
    run; the noise is Student-t (``t_df`` degrees of freedom) of scale
    ``noise_nt``; ``outlier_fraction`` of readings get a disturbance of
    20-60 noise scales.

    Parameters
    ----------
    truth : MagneticMap
        The true field (no heading model is read).
    runs : int
        Number of runs (``line`` = run index, ``time`` in seconds at 0.2 m/s).
    step : float, optional
        Reading spacing along the path, metres. Default: 1/500 of the map's diagonal.
    corridor_width : float, optional
        Width of the band the runs spread over, metres. Default: 1/10 of the map's height.
    gap_fraction : float
        Fraction of readings lost in drop-outs, in ``[0, 0.5)``.
    noise_nt : float, optional
        Scale of the t noise, nT. Default: 3 % of the field's standard deviation.
    t_df : float
        Degrees of freedom of the noise (``inf`` for Gaussian).
    outlier_fraction : float
        Fraction of readings with a large disturbance, in ``[0, 0.5)``.
    rng : numpy.random.Generator or int or None
        Randomness.

    Returns
    -------
    SyntheticSurvey
        The log in time order, with ``line``, ``time``, ``disturbed`` and
        ``sigma`` (the noise scale).
    """
    gen = as_generator(rng)
    (x0, x1), (y0, y1) = truth.bounds
    diag = math.hypot(x1 - x0, y1 - y0)
    step = diag / 500.0 if step is None else _validate.nonneg("step", step, error=SurveyError)
    width = 0.1 * (y1 - y0) if corridor_width is None else _validate.nonneg("corridor_width", corridor_width)
    if not (step > 0 and 0 <= gap_fraction < 0.5 and 0 <= outlier_fraction < 0.5 and int(runs) >= 1):
        raise SurveyError("corridor_log needs step > 0, runs >= 1, gap and outlier fractions in [0, 0.5)")
    sd = float(np.std(truth.values[truth.valid]))
    noise = 0.03 * sd if noise_nt is None else _validate.nonneg("noise_nt", noise_nt, error=SurveyError)
    wp = np.asarray(_ladder(x0, x1, y0, y1))
    seg = np.diff(wp, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    xs, ys, vs, lines, times, dist = [], [], [], [], [], []
    t0 = 0.0
    for run in range(int(runs)):
        s = np.arange(0.0, cum[-1], step)
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        u = (s - cum[k]) / seg_len[k]
        p = wp[k] + u[:, None] * seg[k]
        normal = np.column_stack([-seg[k, 1], seg[k, 0]]) / seg_len[k][:, None]
        phase = gen.uniform(0, 2 * np.pi, 2)
        off = width * (
            0.35 * gen.uniform(-1, 1) + 0.15 * np.sin(2 * np.pi * s / (0.3 * cum[-1]) + phase[0])
        ) + 0.05 * width * np.sin(2 * np.pi * s / (0.05 * cum[-1]) + phase[1])
        p = p + off[:, None] * normal
        keep = np.ones(s.size, dtype=bool)
        lost = int(gap_fraction * s.size)
        for _ in range(3 if lost else 0):  # three drop-outs per run
            start = int(gen.integers(0, max(s.size - lost // 3, 1)))
            keep[start : start + lost // 3] = False
        p = np.clip(p[keep], [x0, y0], [x1, y1])
        xs.append(p[:, 0])
        ys.append(p[:, 1])
        vs.append(truth.value(p, outside="clamp"))
        lines.append(np.full(p.shape[0], run))
        times.append(t0 + s[keep] / 0.2)
        t0 = float(times[-1][-1]) + 60.0
        dist.append(np.zeros(p.shape[0], dtype=bool))
    true_v = np.concatenate(vs)
    n = true_v.size
    e = gen.standard_t(t_df, n) if math.isfinite(t_df) else gen.standard_normal(n)
    value = true_v + noise * e
    disturbed = np.zeros(n, dtype=bool)
    n_out = int(outlier_fraction * n + 0.5)
    if n_out:
        idx = gen.choice(n, size=n_out, replace=False)
        disturbed[idx] = True
        value[idx] += gen.choice([-1.0, 1.0], size=n_out) * noise * gen.uniform(20.0, 60.0, size=n_out)
    return SyntheticSurvey(
        np.concatenate(xs),
        np.concatenate(ys),
        value,
        source="synthetic corridor log",
        line=np.concatenate(lines),
        time=np.concatenate(times),
        disturbed=disturbed,
        sigma=float(noise),
    )
