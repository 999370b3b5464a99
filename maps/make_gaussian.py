"""Generate ``maps/gaussian.nc``: the paper's virtual scenario, one symmetric source at the origin.

A 10 m x 10 m square (x, y in [-5, 5] m) at 0.25 m spacing (41 x 41 nodes) holding a
single Gaussian anomaly ``h = A exp(-r^2 / (2 w^2))`` with ``A = 3000 nT`` and
``w = 1.5 m`` (:func:`magopt.maps.sources.gaussian_source`). The gradient magnitude peaks at
``A / w * exp(-1/2) ~ 1213 nT/m`` on the circle ``r = w`` and is zero at the centre;
the corners, such as the default start (-4, -4), are flat (a few nT, < 10 nT/m), so a
sensor with 100 nT noise learns nothing there and a lot near the source. No heading
model. Nothing here is random; the seed is recorded for uniformity with the other maps.

Run ``python maps/make_gaussian.py`` (or ``--out PATH``) to regenerate.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT_NAME = "gaussian.nc"
SEED = 0
DECIMALS = 6

AMPLITUDE_NT = 3000.0
WIDTH_M = 1.5
CENTER_M = (0.0, 0.0)
SPACING_M = 0.25
X_RANGE_M = (-5.0, 5.0)
Y_RANGE_M = (-5.0, 5.0)


def _sources_module():
    """Return :mod:`magopt.maps.sources`, also from a source checkout that is not installed."""
    try:
        from magopt.maps import sources
    except ImportError:
        sys.path.insert(0, str(HERE.parent))
        from magopt.maps import sources
    return sources


def _axis(lo, hi, step):
    n = round((hi - lo) / step) + 1
    return np.round(np.linspace(lo, hi, n), 9)


def build(seed=SEED):
    """Return the virtual-scenario map as an ``xarray.Dataset``.

    The netCDF map layout of :mod:`magopt.maps.io` (see ``docs/architecture.md``).
    """
    import xarray as xr

    src = _sources_module()
    x = _axis(*X_RANGE_M, SPACING_M)
    y = _axis(*Y_RANGE_M, SPACING_M)
    h = src.gaussian_source(x, y, amplitude=AMPLITUDE_NT, center=CENTER_M, width=WIDTH_M)
    params = {
        "amplitude_nT": AMPLITUDE_NT,
        "width_m": WIDTH_M,
        "center_m": CENTER_M,
        "spacing_m": SPACING_M,
        "x_range_m": X_RANGE_M,
        "y_range_m": Y_RANGE_M,
        "model": "h = amplitude * exp(-((x - cx)^2 + (y - cy)^2) / (2 width^2))",
    }
    return xr.Dataset(
        {
            "anomaly": (
                ("y", "x"),
                np.round(h, DECIMALS) + 0.0,
                {"units": "nT", "long_name": "magnetic anomaly of one symmetric Gaussian source"},
            )
        },
        coords={
            "x": ("x", x, {"units": "m", "long_name": "easting", "axis": "X"}),
            "y": ("y", y, {"units": "m", "long_name": "northing", "axis": "Y"}),
        },
        attrs={
            "title": "magopt built-in map 'gaussian': the paper's virtual scenario",
            "description": (
                "One symmetric Gaussian magnetic source at the origin (amplitude 3000 nT, width 1.5 m) "
                "on a 10 m x 10 m grid at 0.25 m spacing; flat near the corners, strongest gradients "
                "(~1213 nT/m) on the circle r = 1.5 m. No heading model."
            ),
            "source_script": f"maps/{Path(__file__).name}",
            "seed": int(seed),
            "generator_parameters": json.dumps(params, sort_keys=True),
            "frame": "x = easting, y = northing (m)",
            "spacing_m": SPACING_M,
        },
    )


def main(out_path=None, seed=SEED):
    """Write the map to ``out_path`` (default ``maps/gaussian.nc``) and return its path."""
    path = Path(out_path) if out_path is not None else HERE / OUT_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    build(seed).to_netcdf(path, engine="netcdf4", format="NETCDF4")
    return path


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", "-o", default=None, help=f"output path (default: maps/{OUT_NAME})")
    args = parser.parse_args()
    print(f"wrote {main(args.out)}")
