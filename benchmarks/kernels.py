"""Kernel benchmarks: map derivatives and the particle-filter step, against straightforward baselines.

Run by hand::

    python benchmarks/kernels.py [--quick]

Prints Markdown tables (medians of repeated timings with ``time.perf_counter``) and
PASS/FAIL for each target:

(a) map value + gradient + Hessian per point at N = 1e3 and 1e5: magopt's numpy face
    (``MagneticMap.derivatives``, per-cell bicubic table + numba kernel) vs the CasADi
    B-spline face (``m.casadi()``; one Function returning value, gradient and the
    jacobian-of-gradient Hessian on MX, ``.map(N)`` on a (2, N) array), with scipy's
    ``RectBivariateSpline.ev`` called six times as a reference.
    Target: ours >= 10x faster per point than CasADi at N = 1e5.
(b) one particle-filter step (predict + update + systematic resampling, forced every step
    for a fair comparison) at N = 1e3 and 1e5: magopt's ``ParticleFilter`` vs a bare numpy
    floor written here (propagate, hand-written bilinear lookup on the node grid, logsumexp,
    cumsum + searchsorted resampling) vs the same floor with
    ``filterpy.monte_carlo.systematic_resample``. Both measurement models are timed: the
    anomaly only, and anomaly + heading model (the floor then does three bilinear lookups).
    Targets at N = 1e3: ours <= 1.5x the numpy floor and >= 2x faster than the filterpy version.

The map is the built-in ``lab`` map when its data file exists, else a synthetic map of the
same size. Absolute times depend on the machine; the targets are ratios.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import RectBivariateSpline
from scipy.special import logsumexp

import magopt as mo
from magopt.errors import MapFileError
from magopt.estimation.particle_filter import PAPER_P0, ParticleFilter


# ------------------------------------------------------------------------------------ helpers
def interleaved(
    fns: dict[str, Callable[[], object]],
    repeats: int,
    number: int = 1,
    setups: dict[str, Callable[[], object]] | None = None,
) -> dict[str, float]:
    """Median time (s) of ``number`` calls of each function, repeats interleaved across the functions.

    Interleaving keeps the ratios fair when the machine's load drifts during the run. Each
    function is called once first (numba compilation, caches); ``setups[key]``, when given, runs
    untimed before every timed sample.
    """
    setups = setups or {}
    for key, fn in fns.items():
        setups.get(key, lambda: None)()
        fn()
    samples: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for key, fn in fns.items():
            setups.get(key, lambda: None)()
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            samples[key].append((time.perf_counter() - t0) / number)
    return {k: statistics.median(v) for k, v in samples.items()}


def load_map() -> tuple[mo.MagneticMap, str]:
    try:
        return mo.maps.builtin("lab"), "lab (built-in)"
    except MapFileError:
        x = np.linspace(-3.0, 3.0, 25)
        y = np.linspace(-1.0, 3.0, 17)
        X, Y = np.meshgrid(x, y)
        v = 800.0 * np.sin(1.7 * X) * np.cos(1.1 * Y) + 300.0 * np.exp(-((X - 0.5) ** 2 + (Y - 1.5) ** 2))
        return mo.MagneticMap.from_grid(x, y, v), "synthetic 25x17 (lab.nc missing)"


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


# ------------------------------------------------------------------------------ (a) map kernels
def casadi_vgh(m: mo.MagneticMap, n: int) -> ca.Function:
    h = m.casadi()
    p = ca.MX.sym("p", 2)
    val = h(p)
    grad = ca.gradient(val, p)
    hess = ca.jacobian(grad, p)
    return ca.Function("vgh", [p], [val, grad, hess]).map(n)


def bench_map(m: mo.MagneticMap, quick: bool) -> bool:
    rng = np.random.default_rng(0)
    (x0, x1), (y0, y1) = m.bounds
    spl = RectBivariateSpline(m.x, m.y, m.values.T, kx=3, ky=3, s=m.values.size * m.smoothing**2)
    orders = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
    rows = []
    target_ok = False
    for n in (1_000, 100_000):
        xy = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
        big = n >= 100_000
        reps = (3 if quick else 7) if big else (20 if quick else 100)

        fm = casadi_vgh(m, n)
        pts = np.ascontiguousarray(xy.T)
        px, py = xy[:, 0], xy[:, 1]
        t = interleaved(
            {
                "ours": lambda xy=xy: m.derivatives(xy),
                "casadi": lambda fm=fm, pts=pts: fm(pts),
                "scipy": lambda px=px, py=py: [spl.ev(px, py, dx=a, dy=b) for a, b in orders],
            },
            reps,
            1 if big else 5,
        )
        t_ours, t_ca, t_sp = t["ours"], t["casadi"], t["scipy"]

        # the faces agree (value, gradient, Hessian): a benchmark of wrong numbers is worthless
        v, g, hs = m.derivatives(xy)
        cv, cg, ch = (np.asarray(o) for o in fm(pts))
        err = max(
            float(np.abs(v - cv.ravel()).max()),
            float(np.abs(g - cg.T).max()),
            float(np.abs(hs - ch.reshape(2, n, 2).transpose(1, 0, 2)).max()),
        )
        rows.append((n, t_ours / n * 1e9, t_ca / n * 1e9, t_sp / n * 1e9, t_ca / t_ours, err))
        if big:
            target_ok = t_ca / t_ours >= 10.0

    print("### (a) map value + gradient + Hessian, per point\n")
    print(
        "| N | ours `derivatives` (ns/pt) | CasADi B-spline map (ns/pt) | scipy `ev` x6 (ns/pt) "
        "| speed-up vs CasADi | max abs diff ours-CasADi |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    for n, a, c, s, r, e in rows:
        print(f"| {n:,} | {a:,.1f} | {c:,.1f} | {s:,.1f} | {r:,.1f}x | {e:.1e} |")
    print(f"\nTarget: ours >= 10x faster than CasADi at N = 1e5: **{verdict(target_ok)}** ({rows[-1][4]:.1f}x)\n")
    return target_ok


# ------------------------------------------------------------------------------ (b) filter step
@dataclass(frozen=True)
class Scenario:
    """Controls and readings shared by every filter implementation."""

    omega: NDArray[np.float64]
    z: NDArray[np.float64]
    start: NDArray[np.float64]


def make_scenario(m: mo.MagneticMap, veh: mo.Unicycle, steps: int, sigma: float, heading: bool) -> Scenario:
    # a circle of radius V dt / omega around the map centre: the truth stays inside
    (x0, x1), (y0, y1) = m.bounds
    radius = 0.25 * min(x1 - x0, y1 - y0)
    omega = veh.step_length / radius / veh.dt
    start = np.array([(x0 + x1) / 2, (y0 + y1) / 2 - radius, 0.0])
    truth = veh.rollout(start, np.full(steps, omega))[1:]
    rng = np.random.default_rng(99)
    z = m.value(truth[:, :2], heading=truth[:, 2] if heading else None) + sigma * rng.standard_normal(steps)
    return Scenario(omega=np.full(steps, omega), z=z, start=start)


class NumpyFloor:
    """The bare numpy step: propagate, bilinear lookup on the node grid, logsumexp, searchsorted resampling."""

    def __init__(
        self,
        m: mo.MagneticMap,
        veh: mo.Unicycle,
        n: int,
        sigma: float,
        heading: bool,
        resampler: Callable[[NDArray[np.float64], np.random.Generator], NDArray[np.int64]] | None = None,
    ) -> None:
        self.x0, self.y0 = float(m.x[0]), float(m.y[0])
        self.dx, self.dy = m.spacing
        self.nx, self.ny = m.x.size, m.y.size
        self.grids = [m.values] + ([m.heading_cos, m.heading_sin] if heading and m.has_heading_model else [])
        self.v_dt = veh.speed * veh.dt
        self.dt = veh.dt
        self.std = veh.noise_std
        self.n = n
        self.sigma = sigma
        self.rng = np.random.default_rng(0)
        self.resampler = resampler
        self.p = np.zeros((n, 3))

    def initialize(self, pose: NDArray[np.float64]) -> None:
        self.p = pose + self.rng.standard_normal((self.n, 3)) * np.sqrt(np.diag(PAPER_P0))

    def _bilinear(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        fx = (x - self.x0) / self.dx
        fy = (y - self.y0) / self.dy
        i = np.clip(fx.astype(np.int64), 0, self.nx - 2)
        j = np.clip(fy.astype(np.int64), 0, self.ny - 2)
        u = fx - i
        v = fy - j
        w00 = (1 - u) * (1 - v)
        w10 = u * (1 - v)
        w01 = (1 - u) * v
        w11 = u * v
        return [g[j, i] * w00 + g[j, i + 1] * w10 + g[j + 1, i] * w01 + g[j + 1, i + 1] * w11 for g in self.grids]

    def step(self, omega: float, z: float) -> None:
        p = self.p
        th = p[:, 2]
        q = np.empty_like(p)
        q[:, 0] = p[:, 0] + self.v_dt * np.cos(th)
        q[:, 1] = p[:, 1] + self.v_dt * np.sin(th)
        q[:, 2] = th + omega * self.dt
        q += self.rng.standard_normal(q.shape) * self.std
        looks = self._bilinear(q[:, 0], q[:, 1])
        h = looks[0]
        if len(looks) == 3:
            h = h + looks[1] * np.cos(q[:, 2]) + looks[2] * np.sin(q[:, 2])
        lw = -0.5 * ((z - h) / self.sigma) ** 2
        w = np.exp(lw - logsumexp(lw))
        if self.resampler is None:
            c = np.cumsum(w)
            c /= c[-1]
            idx = np.minimum(np.searchsorted(c, (self.rng.random() + np.arange(self.n)) / self.n), self.n - 1)
        else:
            idx = self.resampler(w, self.rng)
        self.p = q[idx]

    def mean(self) -> NDArray[np.float64]:
        return self.p.mean(axis=0)


def filterpy_resampler() -> Callable[[NDArray[np.float64], np.random.Generator], NDArray[np.int64]]:
    from filterpy.monte_carlo import systematic_resample as fp_resample

    # filterpy draws its offset from numpy's *global* RNG (benchmark only; magopt never does this)
    np.random.seed(0)  # noqa: NPY002

    def resample(w: NDArray[np.float64], _rng: np.random.Generator) -> NDArray[np.int64]:
        return fp_resample(w)

    return resample


def run_steps(step: Callable[[int], None], steps: int) -> Callable[[], None]:
    """A callable running ``steps`` steps (its time / steps is the per-step time)."""

    def run() -> None:
        for k in range(steps):
            step(k)

    return run


def bench_filter(m: mo.MagneticMap, quick: bool) -> bool:
    veh = mo.Unicycle(speed=0.05, dt=1.0, sigma_xy=0.01, sigma_theta=math.radians(1.0))
    sigma = 100.0
    variants = [False] + ([True] if m.has_heading_model else [])
    rows = []
    ok_all = True
    for heading in variants:
        for n in (1_000, 100_000):
            big = n >= 100_000
            steps = (10 if quick else 20) if big else (100 if quick else 300)
            repeats = 3 if quick else 7
            sc = make_scenario(m, veh, steps, sigma, heading)

            pf = ParticleFilter(m, veh, n=n, sigma=sigma, rng=0, resample_threshold=1.0, use_heading=heading)

            def pf_step(k: int, pf: ParticleFilter = pf, sc: Scenario = sc) -> None:
                pf.predict(float(sc.omega[k]))
                pf.update(float(sc.z[k]))

            floor = NumpyFloor(m, veh, n, sigma, heading)
            fp = NumpyFloor(m, veh, n, sigma, heading, resampler=filterpy_resampler())
            fp_steps = steps if not big else max(3, steps // 4)
            t = interleaved(
                {
                    "ours": run_steps(pf_step, steps),
                    "floor": run_steps(lambda k, f=floor, sc=sc: f.step(float(sc.omega[k]), float(sc.z[k])), steps),
                    "filterpy": run_steps(lambda k, f=fp, sc=sc: f.step(float(sc.omega[k]), float(sc.z[k])), fp_steps),
                },
                repeats,
                setups={
                    "ours": lambda pf=pf, sc=sc: pf.initialize(sc.start),
                    "floor": lambda f=floor, sc=sc: f.initialize(sc.start),
                    "filterpy": lambda f=fp, sc=sc: f.initialize(sc.start),
                },
            )
            t_ours, t_floor, t_fp = t["ours"] / steps, t["floor"] / steps, t["filterpy"] / fp_steps
            events = pf.events
            err = float(np.linalg.norm(pf.belief.mean[:2] - floor.mean()[:2]))
            rows.append((heading, n, t_ours, t_floor, t_fp, err, events))
            if not big:
                ok_all &= t_ours <= 1.5 * t_floor and t_fp >= 2.0 * t_ours

    print("### (b) particle-filter step (predict + update + forced systematic resampling)\n")
    print(
        "| measurement model | N | ours `ParticleFilter` (us) | numpy floor (us) | floor + filterpy resample (us) "
        "| ours / floor | filterpy / ours | ours <= 1.5x floor | >= 2x vs filterpy |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|:---:|:---:|")
    for heading, n, a, f, p, _err, _ev in rows:
        model = "anomaly + heading model" if heading else "anomaly"
        small = n < 100_000
        c1 = verdict(a <= 1.5 * f) if small else "-"
        c2 = verdict(p >= 2.0 * a) if small else "-"
        print(
            f"| {model} | {n:,} | {a * 1e6:,.1f} | {f * 1e6:,.1f} | {p * 1e6:,.1f} | {a / f:.2f} | {p / a:.1f} "
            f"| {c1} | {c2} |"
        )
    print(
        "\nNotes: ours evaluates the smoothed bicubic spline (the floor a bilinear interpolant), checks every "
        "particle against the map and its mask and wraps headings; the floor does neither. "
        "Final |mean(ours) - mean(floor)| per row (m): "
        + ", ".join(f"{r[5]:.3f}" for r in rows)
        + f". Filter events of the last run: {rows[-1][6]}.\n"
    )
    print(f"Targets at N = 1e3 (every measurement model): **{verdict(ok_all)}**\n")
    return ok_all


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and steps")
    args = ap.parse_args()
    m, name = load_map()
    print(f"## magopt kernel benchmarks\n\nmap: {name}, {m}  ")
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, casadi {ca.__version__}, "
        f"{os.cpu_count()} CPUs, {'quick' if args.quick else 'full'} run; times are medians.\n"
    )
    a = bench_map(m, args.quick)
    b = bench_filter(m, args.quick)
    print(f"Overall: **{verdict(a and b)}**")


if __name__ == "__main__":
    main()
