"""Generate ``maps/lab.nc``: a synthetic indoor-lab magnetic anomaly map with a heading model.

The map stands in for the paper's surveyed laboratory: 6 m x 4 m (x in [-3, 3] m east,
y in [-1, 3] m north) at the paper's 0.25 m node spacing (25 x 17 nodes), seen by a
scalar magnetometer 0.3 m above the floor. The anomaly is the total-field anomaly
(harmonica forward models) of

- building steel: a column outside the south-west corner (a large, distant dipole);
- a slab of floor rebar: weak dipoles on a jittered 1 m lattice 0.5 m below the floor
  (random moments from the seed: the low-level texture of the "flat" areas);
- a floor rebar mat / steel plate under the north-west corner (thin prism: strong only
  along its edges);
- an equipment bench north of the start-goal line, starting around (0.25, 1.75) m:
  a cluster of strong dipoles (power supplies, a UPS, conduit);
- a table south-east of the line (four steel legs and a computer under it);
- a steel cabinet just outside the east wall (tall prism, induced magnetisation);
- a workstation in the north-east corner.

The Earth field is Florida-like: 45 000 nT, inclination 60 deg (down), declination
-5 deg (west of north); all magnetisations without an explicit vector are induced
along it. The heading model (``heading_cos``, ``heading_sin``) is
:func:`magopt.maps.sources.heading_model_from_sources` for a robot whose body carries an
80 nT forward / -40 nT left field at the sensor plus a soft-iron part proportional
to the local vertical anomaly.

The paper's hardware run goes from (-2.0, 0.5) to (2.0, 2.5): the straight line
between them crosses moderately flat ground, with information-rich (high-gradient)
regions a little off it, north-west of the line beyond (0.25, 1.75) and south-east of
it around (0.8, 0.6), so that observability-aware guidance has something to gain.

Run ``python maps/make_lab.py`` (or ``--out PATH``) to regenerate; it is deterministic
for a given seed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT_NAME = "lab.nc"
SEED = 20230825
DECIMALS = 6  # stored values are rounded to 1e-6 nT (independent of summation-order bits)

INCLINATION_DEG = 60.0
DECLINATION_DEG = -5.0
EARTH_INTENSITY_NT = 45000.0
SENSOR_HEIGHT_M = 0.3
SPACING_M = 0.25
X_RANGE_M = (-3.0, 3.0)
Y_RANGE_M = (-1.0, 3.0)

# Point dipoles: name, (east, north, up) in m, moment: scalar = induced along the Earth
# field (A m^2), or an (east, north, up) vector in A m^2 for permanent magnetisation.
DIPOLES = [
    ("building column (SW, outside)", (-4.2, -2.4, 0.5), 40.0),
    ("bench: UPS", (0.0, 2.75, -0.2), 1.6),
    ("bench: power supply", (0.55, 2.6, -0.25), (0.4, -0.6, -0.9)),
    ("bench: conduit box", (-0.5, 2.9, -0.25), 0.9),
    ("table leg SW", (0.4, 0.45, -0.1), 0.25),
    ("table leg SE", (1.1, 0.45, -0.1), 0.25),
    ("table leg NW", (0.4, 0.95, -0.1), 0.25),
    ("table leg NE", (1.1, 0.95, -0.1), 0.25),
    ("computer under table", (0.75, 0.7, -0.15), (-0.5, 0.3, 0.6)),
    ("workstation (NE)", (2.7, 2.8, -0.15), (0.3, 0.5, -0.4)),
]

# Prisms: name, [west, east, south, north, bottom, top] in m, magnetisation (A/m):
# scalar = induced along the Earth field, or an (east, north, up) vector.
PRISMS = [
    ("floor steel plate / rebar mat (NW)", (-3.6, -1.4, 1.7, 3.6, -0.22, -0.2), 40.0),
    ("steel cabinet (E, outside the wall)", (3.2, 3.8, -0.8, 0.4, 0.0, 1.9), 1.5),
]

# Floor-slab rebar texture: weak random dipoles on a jittered lattice.
REBAR = {
    "x_range_m": (-3.5, 3.5),
    "y_range_m": (-1.5, 3.5),
    "lattice_m": 1.0,
    "jitter_m": 0.25,
    "depth_m": -0.5,
    "moment_sd_Am2": 0.06,
}

HEADING = {"vehicle_field_nT": (80.0, -40.0), "vertical_coupling": (0.02, 0.01)}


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


def _rebar(seed):
    """Return (positions (n, 3), moments (n, 3)) of the rebar texture dipoles."""
    rng = np.random.default_rng(seed)
    r = REBAR
    gx = np.arange(r["x_range_m"][0], r["x_range_m"][1] + 1e-9, r["lattice_m"])
    gy = np.arange(r["y_range_m"][0], r["y_range_m"][1] + 1e-9, r["lattice_m"])
    px, py = np.meshgrid(gx, gy)
    n = px.size
    pos = np.column_stack(
        [
            px.ravel() + rng.uniform(-r["jitter_m"], r["jitter_m"], n),
            py.ravel() + rng.uniform(-r["jitter_m"], r["jitter_m"], n),
            np.full(n, r["depth_m"]),
        ]
    )
    mom = rng.normal(0.0, r["moment_sd_Am2"], (n, 3))
    return pos, mom


def _moment_table(entries, along):
    """Turn scalar-or-vector entries into an (n, 3) table (scalars along ``along``)."""
    rows = []
    for value in entries:
        v = np.asarray(value, dtype=float)
        rows.append(v * along if v.ndim == 0 else v)
    return np.array(rows, dtype=float)


def sources_tables(seed=SEED):
    """Return the dipole and prism tables of the lab model.

    Returns
    -------
    dict
        ``dipoles`` (n, 3) m, ``moments`` (n, 3) A m^2, ``prisms`` (p, 6) m,
        ``magnetization`` (p, 3) A/m.
    """
    src = _sources_module()
    along = src.earth_field_direction(INCLINATION_DEG, DECLINATION_DEG)
    rebar_pos, rebar_mom = _rebar(seed)
    dipoles = np.vstack([np.array([d[1] for d in DIPOLES]), rebar_pos])
    moments = np.vstack([_moment_table([d[2] for d in DIPOLES], along), rebar_mom])
    prisms = np.array([p[1] for p in PRISMS], dtype=float)
    magnetization = _moment_table([p[2] for p in PRISMS], along)
    return {"dipoles": dipoles, "moments": moments, "prisms": prisms, "magnetization": magnetization}


def build(seed=SEED):
    """Return the lab map as an ``xarray.Dataset``.

    The netCDF map layout of :mod:`magopt.maps.io` (see ``docs/architecture.md``).
    """
    import xarray as xr

    src = _sources_module()
    x = _axis(*X_RANGE_M, SPACING_M)
    y = _axis(*Y_RANGE_M, SPACING_M)
    t = sources_tables(seed)
    angles = (INCLINATION_DEG, DECLINATION_DEG)
    anomaly = src.dipole_field(x, y, t["dipoles"], t["moments"], *angles, height=SENSOR_HEIGHT_M)
    anomaly = anomaly + src.prism_field(x, y, t["prisms"], t["magnetization"], *angles, height=SENSOR_HEIGHT_M)
    a, b = src.heading_model_from_sources(
        x,
        y,
        *angles,
        dipoles=t["dipoles"],
        moments=t["moments"],
        prisms=t["prisms"],
        magnetization=t["magnetization"],
        height=SENSOR_HEIGHT_M,
        earth_intensity=EARTH_INTENSITY_NT,
        vehicle_field=HEADING["vehicle_field_nT"],
        vertical_coupling=HEADING["vertical_coupling"],
    )
    params = {
        "inclination_deg": INCLINATION_DEG,
        "declination_deg": DECLINATION_DEG,
        "earth_intensity_nT": EARTH_INTENSITY_NT,
        "sensor_height_m": SENSOR_HEIGHT_M,
        "spacing_m": SPACING_M,
        "x_range_m": X_RANGE_M,
        "y_range_m": Y_RANGE_M,
        "dipoles": [{"name": n, "position_m": p, "moment": m} for n, p, m in DIPOLES],
        "prisms": [{"name": n, "bounds_m": p, "magnetization": m} for n, p, m in PRISMS],
        "rebar": REBAR,
        "heading": HEADING,
        "moment_convention": "scalar: A m^2 (or A/m) along the Earth field; vector: east, north, up",
    }
    note = "reading at heading theta = anomaly + heading_cos*cos(theta) + heading_sin*sin(theta)"
    return _dataset(
        x,
        y,
        {"anomaly": anomaly, "heading_cos": a, "heading_sin": b},
        title="magopt built-in map 'lab': synthetic indoor laboratory",
        description=(
            "Synthetic 6 m x 4 m indoor lab at 0.25 m spacing: total-field anomaly (nT) of dipoles "
            "(building column, rebar, bench equipment, table legs, computers) and magnetised prisms "
            "(floor steel plate, steel cabinet), sensor 0.3 m above the floor, Earth field 45000 nT, "
            "I = 60 deg, D = -5 deg (Florida-like), with a sinusoidal heading model. " + note
        ),
        seed=seed,
        params=params,
        xr=xr,
    )


def _dataset(x, y, grids, *, title, description, seed, params, xr):
    long_names = {
        "anomaly": "total-field magnetic anomaly (heading-free)",
        "heading_cos": "heading model coefficient of cos(theta)",
        "heading_sin": "heading model coefficient of sin(theta)",
    }
    data = {
        name: (
            ("y", "x"),
            np.round(np.asarray(v, dtype=float), DECIMALS) + 0.0,
            {"units": "nT", "long_name": long_names[name]},
        )
        for name, v in grids.items()
    }
    coords = {
        "x": ("x", x, {"units": "m", "long_name": "easting", "axis": "X"}),
        "y": ("y", y, {"units": "m", "long_name": "northing", "axis": "Y"}),
    }
    attrs = {
        "title": title,
        "description": description,
        "source_script": f"maps/{Path(__file__).name}",
        "seed": int(seed),
        "generator_parameters": json.dumps(params, sort_keys=True),
        "frame": "x = easting, y = northing, z = upward (m); heading theta counter-clockwise from +x",
        "inclination_deg": INCLINATION_DEG,
        "declination_deg": DECLINATION_DEG,
        "earth_intensity_nT": EARTH_INTENSITY_NT,
        "sensor_height_m": SENSOR_HEIGHT_M,
        "spacing_m": SPACING_M,
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def main(out_path=None, seed=SEED):
    """Write the map to ``out_path`` (default ``maps/lab.nc``) and return its path."""
    path = Path(out_path) if out_path is not None else HERE / OUT_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    build(seed).to_netcdf(path, engine="netcdf4", format="NETCDF4")
    return path


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", "-o", default=None, help=f"output path (default: maps/{OUT_NAME})")
    parser.add_argument("--seed", type=int, default=SEED, help=f"random seed (default: {SEED})")
    args = parser.parse_args()
    print(f"wrote {main(args.out, seed=args.seed)}")
