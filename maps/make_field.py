"""Generate ``maps/field.nc``: an outdoor-scale synthetic geological anomaly map for scaling runs.

A 400 m x 300 m area (x in [-200, 200] m east, y in [-150, 150] m north) at 2 m
spacing (201 x 151 nodes), seen 1 m above the ground, in a Florida-like Earth field
(45 000 nT, inclination 60 deg, declination -5 deg). The anomaly is the total-field
anomaly (harmonica forward models) of

- a deep magnetic basement block (induced), giving a broad regional high;
- a north-east striking dyke, 10 m wide, top at 15 m depth, as a chain of prisms;
- an east-west dyke with reversed remanent magnetisation (a negative lineament);
- a shallow, weakly magnetised sedimentary lens (prism);
- a dozen compact bodies: ore pods and intrusive plugs (random dipoles, 15-60 m deep)
  and buried steel (tanks, well casings: random dipoles, 5-10 m deep), placed and
  sized from the seed with ``numpy.random.default_rng``.

Values span a few hundred nT with gradients from < 1 nT/m (flat basin) to tens of
nT/m above the shallow bodies. No heading model.

Run ``python maps/make_field.py`` (or ``--out PATH``) to regenerate; it is deterministic
for a given seed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT_NAME = "field.nc"
SEED = 7
DECIMALS = 6

INCLINATION_DEG = 60.0
DECLINATION_DEG = -5.0
EARTH_INTENSITY_NT = 45000.0
SENSOR_HEIGHT_M = 1.0
SPACING_M = 2.0
X_RANGE_M = (-200.0, 200.0)
Y_RANGE_M = (-150.0, 150.0)

# Named prisms: [west, east, south, north, bottom, top] (m, z up, ground at 0) and
# magnetisation (A/m): scalar = induced along the Earth field, vector = (east, north, up).
PRISMS = [
    ("basement block", (-260.0, 40.0, -60.0, 240.0, -400.0, -90.0), 1.2),
    ("reversed E-W dyke", (-200.0, 120.0, -112.0, -104.0, -160.0, -20.0), (0.2, -1.0, 1.6)),
    ("sedimentary lens", (60.0, 170.0, 20.0, 110.0, -30.0, -12.0), 0.4),
]
# North-east striking dyke: a chain of prisms along a line, induced magnetisation.
DYKE = {
    "start_m": (-150.0, -150.0),
    "end_m": (190.0, 140.0),
    "segments": 40,
    "width_m": 10.0,
    "top_m": -15.0,
    "bottom_m": -150.0,
    "magnetization_Am": 2.5,
}
# Random compact bodies.
BODIES = {
    "deep": {"count": 8, "depth_m": (15.0, 60.0), "moment_Am2": (5.0e3, 5.0e4), "remanent_fraction": 0.3},
    "shallow": {"count": 5, "depth_m": (5.0, 10.0), "moment_Am2": (100.0, 1500.0), "remanent_fraction": 1.0},
}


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


def _dyke_prisms():
    """Return the (segments, 6) prisms of the dyke: x-adjacent boxes along its strike.

    Each box spans one x-step of the line and, in y, the dyke's width divided by the
    cosine of the strike angle, so the boxes abut without overlapping.
    """
    d = DYKE
    (x0, y0), (x1, y1) = d["start_m"], d["end_m"]
    n = d["segments"]
    xs = np.linspace(x0, x1, n + 1)
    ys = np.linspace(y0, y1, n + 1)
    half_y = 0.5 * d["width_m"] * np.hypot(x1 - x0, y1 - y0) / abs(x1 - x0)
    cy = 0.5 * (ys[:-1] + ys[1:])
    return np.column_stack(
        [xs[:-1], xs[1:], cy - half_y, cy + half_y, np.full(n, d["bottom_m"]), np.full(n, d["top_m"])]
    )


def _bodies(rng, along):
    """Return (positions (n, 3), moments (n, 3)) of the random compact bodies."""
    positions, moments = [], []
    for spec in BODIES.values():
        n = spec["count"]
        px = rng.uniform(X_RANGE_M[0] + 10.0, X_RANGE_M[1] - 10.0, n)
        py = rng.uniform(Y_RANGE_M[0] + 10.0, Y_RANGE_M[1] - 10.0, n)
        pz = -rng.uniform(*spec["depth_m"], n)
        lo, hi = np.log(spec["moment_Am2"])
        mag = np.exp(rng.uniform(lo, hi, n))
        direction = rng.normal(size=(n, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        f = spec["remanent_fraction"]
        vec = (1.0 - f) * along[None, :] + f * direction
        vec /= np.linalg.norm(vec, axis=1, keepdims=True)
        positions.append(np.column_stack([px, py, pz]))
        moments.append(mag[:, None] * vec)
    return np.vstack(positions), np.vstack(moments)


def sources_tables(seed=SEED):
    """Return ``dipoles`` (n, 3) m, ``moments`` (n, 3) A m^2, ``prisms`` (p, 6) m, ``magnetization`` (p, 3) A/m."""
    src = _sources_module()
    along = src.earth_field_direction(INCLINATION_DEG, DECLINATION_DEG)
    rng = np.random.default_rng(seed)
    dipoles, moments = _bodies(rng, along)
    named = np.array([p[1] for p in PRISMS], dtype=float)
    named_mag = np.array([np.asarray(p[2], float) * along if np.ndim(p[2]) == 0 else p[2] for p in PRISMS])
    dyke = _dyke_prisms()
    dyke_mag = np.tile(DYKE["magnetization_Am"] * along, (dyke.shape[0], 1))
    return {
        "dipoles": dipoles,
        "moments": moments,
        "prisms": np.vstack([named, dyke]),
        "magnetization": np.vstack([named_mag, dyke_mag]),
    }


def build(seed=SEED):
    """Return the outdoor map as an ``xarray.Dataset``.

    The netCDF map layout of :mod:`magopt.maps.io` (see ``docs/architecture.md``).
    """
    import xarray as xr

    src = _sources_module()
    x = _axis(*X_RANGE_M, SPACING_M)
    y = _axis(*Y_RANGE_M, SPACING_M)
    t = sources_tables(seed)
    angles = (INCLINATION_DEG, DECLINATION_DEG)
    h = src.dipole_field(x, y, t["dipoles"], t["moments"], *angles, height=SENSOR_HEIGHT_M)
    h = h + src.prism_field(x, y, t["prisms"], t["magnetization"], *angles, height=SENSOR_HEIGHT_M)
    params = {
        "inclination_deg": INCLINATION_DEG,
        "declination_deg": DECLINATION_DEG,
        "earth_intensity_nT": EARTH_INTENSITY_NT,
        "sensor_height_m": SENSOR_HEIGHT_M,
        "spacing_m": SPACING_M,
        "x_range_m": X_RANGE_M,
        "y_range_m": Y_RANGE_M,
        "prisms": [{"name": n, "bounds_m": p, "magnetization": m} for n, p, m in PRISMS],
        "dyke": DYKE,
        "bodies": BODIES,
        "random_dipoles_m_and_Am2": np.round(np.hstack([t["dipoles"], t["moments"]]), 3).tolist(),
        "moment_convention": "scalar: A/m along the Earth field; vector: east, north, up",
    }
    return xr.Dataset(
        {
            "anomaly": (
                ("y", "x"),
                np.round(h, DECIMALS) + 0.0,
                {"units": "nT", "long_name": "total-field magnetic anomaly"},
            )
        },
        coords={
            "x": ("x", x, {"units": "m", "long_name": "easting", "axis": "X"}),
            "y": ("y", y, {"units": "m", "long_name": "northing", "axis": "Y"}),
        },
        attrs={
            "title": "magopt built-in map 'field': synthetic outdoor geology",
            "description": (
                "Synthetic 400 m x 300 m outdoor map at 2 m spacing, sensor 1 m above ground: total-field "
                "anomaly (nT) of a basement block, two dykes (one reversed), a sedimentary lens and a "
                "dozen random compact bodies; Earth field 45000 nT, I = 60 deg, D = -5 deg. No heading model."
            ),
            "source_script": f"maps/{Path(__file__).name}",
            "seed": int(seed),
            "generator_parameters": json.dumps(params, sort_keys=True),
            "frame": "x = easting, y = northing, z = upward (m)",
            "inclination_deg": INCLINATION_DEG,
            "declination_deg": DECLINATION_DEG,
            "earth_intensity_nT": EARTH_INTENSITY_NT,
            "sensor_height_m": SENSOR_HEIGHT_M,
            "spacing_m": SPACING_M,
        },
    )


def main(out_path=None, seed=SEED):
    """Write the map to ``out_path`` (default ``maps/field.nc``) and return its path."""
    path = Path(out_path) if out_path is not None else HERE / OUT_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    build(seed).to_netcdf(
        path, engine="netcdf4", format="NETCDF4", encoding={"anomaly": {"zlib": True, "complevel": 4}}
    )
    return path


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", "-o", default=None, help=f"output path (default: maps/{OUT_NAME})")
    parser.add_argument("--seed", type=int, default=SEED, help=f"random seed (default: {SEED})")
    args = parser.parse_args()
    print(f"wrote {main(args.out, seed=args.seed)}")
