"""Filter accuracy on corridor floors: map edges (masked cells) and map uncertainty, RMSE and degeneracy.

Run by hand::

    python benchmarks/filter_accuracy.py [--seeds 10] [--real-map PATH]

Prints Markdown tables (mean RMSE over seeds, its spread, degenerate-weight events):

(a) **Map edges.** A corridor floor (:func:`magopt.sim.replay.corridor_world`: a ring
    corridor 1.2 m wide between masked rooms, 0.1 m cells, sharp 1-5 uT steel-like
    disturbances near the walls, four unsurveyed stretches of corridor masked, about 6 m of
    the 30 m loop). A run along the loop (a reading every 2 cm, 250 nT noise, odometry with 5 %
    noise) is localised by the particle filter (1000 particles) on the masked map with
    ``off_map="impossible"`` (particles in masked cells die: the behaviour before) and
    ``off_map="prior"`` (they are weighed by the field prior), and on the unmasked truth.
    With ``--real-map`` the table is repeated with the field of a real airborne grid laid on the
    0.1 m cells (nT values kept; the 100 x 100 test map of MagNav.jl, test/test_data/
    test_data_map.mat, is what was measured), same corridors and masks.
(b) **Map uncertainty and a built map.** A floor whose disturbances are 0.3-0.6 m wide is surveyed
    along four lanes 0.3 m apart (a reading every 5 cm, Student-t noise, 0.5 % spikes, gaps;
    :func:`magopt.sim.replay.corridor_survey`), the map is built with
    :func:`magopt.maps.survey.build_map` (defaults) and a held-out run on the centre line is
    localised on the built map with and without ``map_std`` (sigma^2 + sigma_map(x)^2), with a
    constant inflation by the map's true RMS error (an oracle) for comparison, and on the true field
    with the built map's mask. Target: built map (the best option) within 1.2x the true map's RMSE.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import time
from collections.abc import Callable

import numpy as np

import magopt as mo
from magopt.maps import survey
from magopt.sim.replay import CorridorWorld, NavLog, corridor_survey, corridor_world, replay, synthetic_log

COV = np.diag([0.1**2, 0.1**2, 0.05**2])
SIGMA = 250.0


def load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()


def real_world(path: str, world: CorridorWorld) -> CorridorWorld:
    """The corridor world with its field replaced by a real grid laid on its cells (nT values kept).

    The real grid's nodes are spread over the floor (a 100 x 67-node window of a 100 x 100 grid on
    121 x 81 nodes of 0.1 m: linear interpolation at fractional node indices).
    """
    import scipy.io
    from scipy.interpolate import RegularGridInterpolator

    g = np.asarray(scipy.io.loadmat(path, simplify_cells=True)["map_data"]["map"], dtype=float)
    ny, nx = world.truth.shape
    cols = np.linspace(0.0, g.shape[1] - 1.0, nx)
    rows = np.linspace(0.0, (g.shape[1] - 1.0) * (ny - 1) / (nx - 1), ny)
    f = RegularGridInterpolator((np.arange(g.shape[0]), np.arange(g.shape[1])), g)
    R, C = np.meshgrid(rows, cols, indexing="ij")
    win = f(np.column_stack([R.ravel(), C.ravel()])).reshape(ny, nx)
    x, y = world.truth.x, world.truth.y
    truth = mo.MagneticMap.from_grid(x, y, win, attrs={"source": "real grid laid on 0.1 m cells"})
    masked = mo.MagneticMap.from_grid(x, y, win, mask=world.map.valid)
    return CorridorWorld(truth, masked, world.route, world.gap_nodes)


def run(make: Callable[[NavLog, int], mo.ParticleFilter], logs: list[NavLog]) -> tuple[list[float], int, int]:
    rmse, degenerate, off = [], 0, 0
    for k, log in enumerate(logs):
        r = replay(make(log, 100 + k), log, cov=COV)
        rmse.append(r.rmse)
        degenerate += r.events.degenerate
        off += r.events.off_map
    return rmse, degenerate, off


def row(name: str, res: tuple[list[float], int, int]) -> str:
    r = np.asarray(res[0])
    return (
        f"| {name} | {r.mean():.3f} | {np.median(r):.3f} | {r.max():.3f} | {np.mean(r > 1.0):.0%} | {res[1]} "
        f"| {res[2]} |"
    )


HEAD = (
    "| filter | mean RMSE (m) | median RMSE (m) | worst RMSE (m) | runs lost (RMSE > 1 m) "
    "| degenerate events (all runs) | off-map updates (all runs) |\n|---|---:|---:|---:|---:|---:|---:|"
)


def edges(seeds: int, real: str | None) -> None:
    world = corridor_world(rng=0)
    if real:
        world = real_world(real, world)
    logs = [synthetic_log(world.truth, world.route, sigma=SIGMA, rng=s) for s in range(seeds)]
    off = sum(int((~world.map.contains(lg.truth[:, :2])).sum()) for lg in logs) / len(logs)  # type: ignore[index]
    print(f"### (a) map edges: corridor floor{' (real-grid field)' if real else ''}, {seeds} runs\n")
    print(
        f"{world.map}; {world.gap_nodes} corridor nodes masked as unsurveyed; a run has {logs[0].steps} steps, "
        f"{off:.0f} of them in masked cells. Load before: {load()}\n"
    )
    print(HEAD)
    t0 = time.perf_counter()
    for name, m, mode in (
        ('masked map, `off_map="impossible"` (before)', world.map, "impossible"),
        ('masked map, `off_map="prior"` (default now)', world.map, "prior"),
        ("unmasked true field (reference)", world.truth, "prior"),
    ):
        res = run(lambda lg, s, m=m, mode=mode: mo.ParticleFilter(m, lg.vehicle(), n=1000, sigma=SIGMA, rng=s,
                                                                   off_map=mode), logs)  # fmt: skip
        print(row(name, res), flush=True)
    print(f"\n({time.perf_counter() - t0:.0f} s; load after: {load()})\n")


LANES = (-0.45, -0.15, 0.15, 0.45)
WIDTHS = (0.3, 0.6)


def built(seeds: int, smoothing: str | None) -> None:
    world = corridor_world(sharp_width=WIDTHS, rng=0)
    s = corridor_survey(world, offsets=LANES, rng=1)
    t0 = time.perf_counter()
    fit = survey.build_map(
        s, cell=0.1, extent=world.truth.bounds, **({} if smoothing is None else {"smoothing": smoothing})
    )
    t_build = time.perf_counter() - t0
    m = fit.map
    truth = mo.MagneticMap.from_grid(m.x, m.y, world.truth.values, mask=m.valid)
    logs = [synthetic_log(world.truth, world.lane(0.0), sigma=100.0, rng=50 + k) for k in range(seeds)]
    on = np.concatenate([lg.truth[1:, :2] for lg in logs])  # type: ignore[index]
    on = on[m.contains(on)]
    err = m.value(on) - world.truth.value(on)
    sd = m.value_std(on)
    sig = 100.0
    infl = math.sqrt(sig**2 + float(np.mean(err**2)))
    print(f"### (b) map uncertainty on a built map, {seeds} held-out runs\n")
    print(
        f"floor: disturbances {WIDTHS[0]:g}-{WIDTHS[1]:g} m wide; survey: {len(s)} readings on lanes at "
        f"{', '.join(f'{o:+g}' for o in LANES)} m, held-out run on the centre line; build_map (cell 0.1 m, "
        f"smoothing {fit.smoothing.m:g}{' by CV' if fit.cv_scores else ''}) {t_build:.0f} s; map error on the "
        f"held-out path: RMS {np.sqrt(np.mean(err**2)):.0f} nT, "
        f"median |err| {np.median(np.abs(err)):.0f} nT; its "
        f"standard error there: median {np.median(sd):.0f} nT; RMS of err / sqrt(100^2 + std^2) "
        f"{np.sqrt(np.mean(err**2 / (sig**2 + sd**2))):.2f} (1 if the std were the whole error). Held-out readings: "
        f"100 nT noise. Load before: {load()}\n"
    )
    print(HEAD)
    variants = (
        ("true field, built map's mask, sigma 100 nT", truth, sig, False),
        ("built map, sigma 100 nT", m, sig, False),
        ("built map, sigma 100 nT + `map_std=True`", m, sig, True),
        (f"built map, sigma {infl:.0f} nT = sqrt(100^2 + RMS map error^2) (oracle)", m, infl, False),
    )
    means = []
    for name, mm, sg, use in variants:
        res = run(lambda lg, k, mm=mm, sg=sg, use=use: mo.ParticleFilter(mm, lg.vehicle(), n=1000, sigma=sg, rng=k,
                                                                          map_std=use), logs)  # fmt: skip
        means.append(float(np.mean(res[0])))
        print(row(name, res), flush=True)
    best = min(means[1:])
    verdict = "PASS" if best <= 1.2 * means[0] else "FAIL"
    print(f"\nBest built-map RMSE / true-map RMSE = {best / means[0]:.2f} (target <= 1.2: **{verdict}**)")
    print(f"Load after: {load()}\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--real-map", default=None, help="a MagNav.jl MAT map (map_data) for the field of (a)")
    ap.add_argument("--only", choices=("edges", "real", "built"), default=None)
    ap.add_argument("--smoothing", default=None, help='build_map smoothing for (b), e.g. "cv" (default: its default)')
    args = ap.parse_args()
    print("## filter accuracy on corridor floors\n")
    if args.only in (None, "edges"):
        edges(args.seeds, None)
    if args.only in (None, "real") and args.real_map:
        edges(args.seeds, args.real_map)
    if args.only in (None, "built"):
        built(args.seeds, args.smoothing)


if __name__ == "__main__":
    main()
