"""Kernel benchmarks: map derivatives and the particle-filter step, against compiled references and peers.

Run by hand::

    python benchmarks/kernels.py [--quick]

Prints Markdown tables (medians of repeated timings with ``time.perf_counter``, every
implementation timed interleaved with the others in this process), the load average, and
PASS/FAIL for each target:

(a) map value + gradient + Hessian per point at N = 1e3, 1e4 and 1e5: magopt's numpy face
    (``MagneticMap.derivatives``: checks, per-cell bicubic table, numba kernel) vs an in-run
    compiled reference of the same work (``kernel_refs.ref_vgh``: one numba loop over the same
    cell table into preallocated outputs, written for speed), the CasADi B-spline face
    (``m.casadi()``; one Function returning value, gradient and the jacobian-of-gradient Hessian
    on MX, ``.map(N)``) and scipy's ``RectBivariateSpline.ev`` called six times.
    Targets at N = 1e5: ours <= 2x the reference per point, and >= 10x faster than CasADi.
(b) one particle-filter step (predict + update + systematic resampling, forced every step in
    every implementation, + the belief's mean pose and trace of the position covariance) at
    N = 1e3 and 1e5: magopt's ``ParticleFilter`` vs an in-run compiled reference
    (``kernel_refs.ref_pf_step``: one numba loop with numpy's ``Generator`` for the draws), a bare
    numpy floor written here (bilinear lookup on the node grid, logsumexp, searchsorted
    resampling) and the same floor with ``filterpy.monte_carlo.systematic_resample``. Both
    measurement models are timed: the anomaly only, and anomaly + heading model.
    Targets at N = 1e3: ours <= 1.5x the compiled reference, <= 1.5x the numpy floor and >= 2x
    faster than the filterpy version.
(c) scale: the filter step at 1e3 .. 1e6 particles, ours and the reference, throughput in
    particle-steps per second per core, and the reference with numba's ``parallel=True`` loops
    on every core (does it pay?).

The map is the built-in ``lab`` map when its data file exists, else a synthetic map of the
same size. Absolute times depend on the machine; the targets are ratios.

Where the time goes (profiled 2026-12-15 on the shared 2-core machine, load ~3.7; lab map, 1000
particles, resampling every step): one filter step ~100-120 us =
``Generator.standard_normal((N, 3))`` ~30-40 us (the reference draws the same) + one compiled loop that
moves and weighs the particles (``move_weigh_kernel``: the predict is kept until the update, two
scalar trig calls per particle) ~31 us anomaly-only / ~48 us with the heading model (numba's
dispatch of its 38 arguments ~2-3 us) + the fused normalise / resample / moments kernel ~14 us
(dispatch ~1 us) + Python ~9 us (argument checks on plain floats, 9 small allocations, the event
log, the belief). Before this work (the same day): a separate predict kernel (15.5 us, its own
dispatch 1.9 us), a weigh kernel whose 29 arrays came in 5 tuples (numba unboxes a tuple of arrays
at about twice the cost of the same arrays one by one: 3.4-5.8 us of dispatch), the full
``_validate`` checks (~0.7 us per argument), a closure per update and the field prior's
log-likelihood per reading on maps without masked cells (never read there): ~17-19 us of Python
and dispatch per step in all, now ~11-13 us. Earlier still the belief alone cost 150 us a step
(scipy's logsumexp ~100 us and numpy moments), ``parts[idx]`` 9.5 us and numpy's cos/sin 9 us.
Map value + gradient + Hessian at 1e5 points: the kernel 25 ns/pt (was 49: a ``coef[i, j]`` view
built per point and no FMA), ``MagneticMap.derivatives`` adds 6-14 ns/pt (point checks, the
inside test, output allocation); at 1e3 points its fixed Python cost (~30 us) dominates.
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
import numba
import numpy as np
from kernel_refs import ref_pf_step, ref_pf_step_parallel, ref_vgh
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


def interleaved_steps(
    impls: dict[str, tuple[Callable[[], object], Callable[[int], object]]], steps: int, repeats: int
) -> dict[str, float]:
    """Median time (s) of one step of each implementation, the implementations alternating step by step.

    ``impls[key] = (setup, step)``: ``setup()`` starts a run (untimed), ``step(k)`` is its step ``k``.
    Alternating single steps keeps the ratios fair on a loaded machine (a burst of load hits every
    implementation alike); one untimed run first (numba compilation, caches).
    """
    for setup, step in impls.values():
        setup()
        step(0)
    samples: dict[str, list[float]] = {k: [] for k in impls}
    for _ in range(repeats):
        for setup, _step in impls.values():
            setup()
        for k in range(steps):
            for key, (_setup, step) in impls.items():
                t0 = time.perf_counter()
                step(k)
                samples[key].append(time.perf_counter() - t0)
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


def load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f} ({os.cpu_count()} CPUs)"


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
    target_ok = ref_ok = False
    tab = m.table
    for n in (1_000, 10_000, 100_000):
        xy = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
        big = n >= 100_000
        reps = (15 if quick else 31) if big else (30 if quick else 100)

        fm = casadi_vgh(m, n)
        pts = np.ascontiguousarray(xy.T)
        px, py = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
        rv, rg, rh = np.empty(n), np.empty((n, 2)), np.empty((n, 2, 2))

        def ref(px: NDArray[np.float64] = px, py: NDArray[np.float64] = py, rv: NDArray[np.float64] = rv,
                rg: NDArray[np.float64] = rg, rh: NDArray[np.float64] = rh) -> None:
            ref_vgh(tab.bx, tab.by, tab.x_lut, tab.y_lut, float(tab.inv_w[0]), float(tab.inv_w[1]), tab.coef,
                    px, py, rv, rg, rh)

        t = interleaved(
            {
                "ours": lambda xy=xy: m.derivatives(xy),
                "ref": ref,
                "casadi": lambda fm=fm, pts=pts: fm(pts),
                "scipy": lambda px=px, py=py: [spl.ev(px, py, dx=a, dy=b) for a, b in orders],
            },
            reps,
            1 if big else 5,
        )
        t_ours, t_ref, t_ca, t_sp = t["ours"], t["ref"], t["casadi"], t["scipy"]

        # the faces agree (value, gradient, Hessian): a benchmark of wrong numbers is worthless
        v, g, hs = m.derivatives(xy)
        cv, cg, ch = (np.asarray(o) for o in fm(pts))
        err = max(
            float(np.abs(v - cv.ravel()).max()),
            float(np.abs(g - cg.T).max()),
            float(np.abs(hs - ch.reshape(2, n, 2).transpose(1, 0, 2)).max()),
        )
        ref()
        scale = max(1.0, float(np.abs(v).max()))
        err_ref = max(float(np.abs(v - rv).max()), float(np.abs(g - rg).max()), float(np.abs(hs - rh).max()))
        if err_ref > 1e-9 * scale * 1e3:
            raise RuntimeError(f"the reference disagrees with magopt's kernel: {err_ref:.3g}")
        rows.append((n, t_ours / n * 1e9, t_ref / n * 1e9, t_ca / n * 1e9, t_sp / n * 1e9, err, err_ref))
        if big:
            target_ok = t_ca / t_ours >= 10.0
            ref_ok = t_ours <= 2.0 * t_ref

    print(f"### (a) map value + gradient + Hessian, per point\n\n{load()}\n")
    print(
        "| N | ours `derivatives` (ns/pt) | compiled reference (ns/pt) | ours / reference "
        "| CasADi B-spline map (ns/pt) | scipy `ev` x6 (ns/pt) | speed-up vs CasADi "
        "| max abs diff ours-CasADi | ours-reference |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n, a, r, c, s, e, er in rows:
        print(f"| {n:,} | {a:,.1f} | {r:,.1f} | {a / r:.2f} | {c:,.1f} | {s:,.1f} | {c / a:,.1f}x | {e:.1e} "
              f"| {er:.1e} |")
    last = rows[-1]
    print(f"\nTarget: ours <= 2x the compiled reference per point at N = 1e5: **{verdict(ref_ok)}** "
          f"({last[1] / last[2]:.2f}x)  ")
    print(f"Target: ours >= 10x faster than CasADi at N = 1e5: **{verdict(target_ok)}** ({last[3] / last[1]:.1f}x)\n")
    return target_ok and ref_ok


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
        # the belief's mean pose (circular heading) and trace of the position covariance, as every row does
        p = self.p
        mxy = p[:, :2].mean(axis=0)
        self.est = np.array([mxy[0], mxy[1], math.atan2(float(np.sin(p[:, 2]).sum()), float(np.cos(p[:, 2]).sum()))])
        self.trace = float(((p[:, :2] - mxy) ** 2).sum() / self.n)

    def mean(self) -> NDArray[np.float64]:
        return self.p.mean(axis=0)


class CompiledRef:
    """The in-run compiled reference step (``kernel_refs.ref_pf_step``) with its state and buffers."""

    def __init__(self, m: mo.MagneticMap, veh: mo.Unicycle, n: int, sigma: float, heading: bool,
                 parallel: bool = False) -> None:
        t = m.table
        heads = m.heading_tables if heading and m.has_heading_model else None
        if heads is not None and not all(np.array_equal(h.bx, t.bx) and np.array_equal(h.by, t.by) for h in heads):
            raise RuntimeError("the reference assumes heading tables on the anomaly table's knots")
        self.args = (t.bx, t.by, t.x_lut, t.y_lut, float(t.inv_w[0]), float(t.inv_w[1]), t.coef,
                     heads[0].coef if heads else t.coef, heads[1].coef if heads else t.coef, heads is not None)
        self.v_dt, self.dt = veh.speed * veh.dt, veh.dt
        self.sxy, self.sth = float(veh.noise_std[0]), float(veh.noise_std[2])
        self.n, self.inv_sig = n, 1.0 / sigma
        self.rng = np.random.default_rng(0)
        self.kernel = ref_pf_step_parallel if parallel else ref_pf_step
        self.q, self.qcs, self.lw = np.empty((n, 3)), np.empty((n, 2)), np.empty(n)
        self.p, self.cs = np.empty((n, 3)), np.empty((n, 2))
        self.out, self.out_cs, self.est = np.empty((n, 3)), np.empty((n, 2)), np.empty(3)
        self.trace = 0.0

    def initialize(self, pose: NDArray[np.float64]) -> None:
        self.p = pose + self.rng.standard_normal((self.n, 3)) * np.sqrt(np.diag(PAPER_P0))
        self.cs = np.column_stack([np.cos(self.p[:, 2]), np.sin(self.p[:, 2])])

    def step(self, omega: float, z: float) -> None:
        noise = self.rng.standard_normal((self.n, 3))
        u = self.rng.random()
        self.trace = self.kernel(self.p, self.cs, noise, u, omega * self.dt, self.v_dt, self.sxy, self.sth, z,
                                 self.inv_sig, *self.args, self.q, self.qcs, self.lw, self.out, self.out_cs, self.est)
        self.p, self.out = self.out, self.p
        self.cs, self.out_cs = self.out_cs, self.cs


def filterpy_resampler() -> Callable[[NDArray[np.float64], np.random.Generator], NDArray[np.int64]]:
    from filterpy.monte_carlo import systematic_resample as fp_resample

    # filterpy draws its offset from numpy's *global* RNG (benchmark only; magopt never does this)
    np.random.seed(0)  # noqa: NPY002

    def resample(w: NDArray[np.float64], _rng: np.random.Generator) -> NDArray[np.int64]:
        return fp_resample(w)

    return resample


def _pf_step(pf: ParticleFilter, sc: Scenario) -> Callable[[int], None]:
    def step(k: int) -> None:
        pf.predict(float(sc.omega[k]))
        pf.update(float(sc.z[k]))
        b = pf.belief  # the estimate a closed loop reads every step
        _ = b.mean, b.cov_trace

    return step


def bench_filter(m: mo.MagneticMap, quick: bool) -> bool:
    veh = mo.Unicycle(speed=0.05, dt=1.0, sigma_xy=0.01, sigma_theta=math.radians(1.0))
    sigma = 100.0
    variants = [False] + ([True] if m.has_heading_model else [])
    rows = []
    ok_all = True
    for heading in variants:
        for n in (1_000, 100_000):
            big = n >= 100_000
            steps = (5 if quick else 10) if big else (100 if quick else 200)
            repeats = 3 if quick else 5
            sc = make_scenario(m, veh, steps, sigma, heading)

            pf = ParticleFilter(m, veh, n=n, sigma=sigma, rng=0, resample_threshold=1.0, use_heading=heading)
            ref = CompiledRef(m, veh, n, sigma, heading)
            floor = NumpyFloor(m, veh, n, sigma, heading)
            fp = NumpyFloor(m, veh, n, sigma, heading, resampler=filterpy_resampler())
            ours = (lambda pf=pf, sc=sc: pf.initialize(sc.start), _pf_step(pf, sc))
            # two groups, each alternating with ours step by step: the compiled pair alone (a numpy step
            # in between would flush the caches of both), then the numpy floors
            t = interleaved_steps(
                {"ours": ours, "ref": (lambda f=ref, sc=sc: f.initialize(sc.start),
                                       lambda k, f=ref, sc=sc: f.step(float(sc.omega[k]), float(sc.z[k])))},
                steps,
                repeats,
            )
            u = interleaved_steps(
                {
                    "ours": ours,
                    "floor": (lambda f=floor, sc=sc: f.initialize(sc.start),
                              lambda k, f=floor, sc=sc: f.step(float(sc.omega[k]), float(sc.z[k]))),
                    "filterpy": (lambda f=fp, sc=sc: f.initialize(sc.start),
                                 lambda k, f=fp, sc=sc: f.step(float(sc.omega[k]), float(sc.z[k]))),
                },
                steps,
                repeats,
            )
            t_ours, t_ref = t["ours"], t["ref"]
            t_floor, t_fp = t_ours * u["floor"] / u["ours"], t_ours * u["filterpy"] / u["ours"]
            events = pf.events
            err = float(np.linalg.norm(pf.belief.mean[:2] - ref.est[:2]))
            if err > 0.5:
                raise RuntimeError(f"ours and the reference track different things: |mean difference| {err:.3f} m")
            rows.append((heading, n, t_ours, t_ref, t_floor, t_fp, err, events))
            if not big:
                ok_all &= t_ours <= 1.5 * t_ref and t_ours <= 1.5 * t_floor and t_fp >= 2.0 * t_ours

    print(f"### (b) particle-filter step (predict + update + forced systematic resampling + mean and trace)\n\n"
          f"{load()}\n")
    print(
        "| measurement model | N | ours `ParticleFilter` (us) | compiled reference (us) | ours / reference "
        "| numpy floor (us) | floor + filterpy resample (us) | ours / floor | filterpy / ours "
        "| ours <= 1.5x reference | ours <= 1.5x floor | >= 2x vs filterpy |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|:---:|:---:|:---:|")
    for heading, n, a, r, f, p, _err, _ev in rows:
        model = "anomaly + heading model" if heading else "anomaly"
        small = n < 100_000
        c0 = verdict(a <= 1.5 * r) if small else "-"
        c1 = verdict(a <= 1.5 * f) if small else "-"
        c2 = verdict(p >= 2.0 * a) if small else "-"
        print(
            f"| {model} | {n:,} | {a * 1e6:,.1f} | {r * 1e6:,.1f} | {a / r:.2f} | {f * 1e6:,.1f} | {p * 1e6:,.1f} "
            f"| {a / f:.2f} | {p / a:.1f} | {c0} | {c1} | {c2} |"
        )
    print(
        "\nNotes: the reference and the numpy floors are each timed alternating step by step with ours (two "
        "groups; the floor columns are ours x the ratio measured in their group). "
        "Ours and the reference evaluate the smoothed bicubic spline (the numpy floor a bilinear "
        "interpolant); ours also checks its arguments, counts events and wraps headings. "
        "Final |mean(ours) - mean(reference)| per row (m): "
        + ", ".join(f"{r[6]:.3f}" for r in rows)
        + f". Filter events of the last run: {rows[-1][7]}.\n"
    )
    print(f"Targets at N = 1e3 (every measurement model): **{verdict(ok_all)}**\n")
    return ok_all


def bench_scale(m: mo.MagneticMap, quick: bool) -> None:
    veh = mo.Unicycle(speed=0.05, dt=1.0, sigma_xy=0.01, sigma_theta=math.radians(1.0))
    sigma = 100.0
    heading = m.has_heading_model
    threads = numba.config.NUMBA_NUM_THREADS
    reps = 3 if quick else 5
    serial, parallel = {}, {}

    def setup(n: int) -> tuple[int, Scenario, ParticleFilter, CompiledRef, CompiledRef]:
        steps = max(3, min(100, int((1e6 if quick else 3e6) / n)))
        sc = make_scenario(m, veh, steps, sigma, heading)
        pf = ParticleFilter(m, veh, n=n, sigma=sigma, rng=0, resample_threshold=1.0, use_heading=heading)
        return (steps, sc, pf, CompiledRef(m, veh, n, sigma, heading),
                CompiledRef(m, veh, n, sigma, heading, parallel=True))

    def impl(f: CompiledRef, sc: Scenario) -> tuple[Callable[[], object], Callable[[int], object]]:
        return (lambda: f.initialize(sc.start), lambda k: f.step(float(sc.omega[k]), float(sc.z[k])))

    sizes = (1_000, 10_000, 100_000, 1_000_000)
    for n in sizes:
        steps, sc, pf, ref, _par = setup(n)
        serial[n] = interleaved_steps({"ours": (lambda pf=pf, sc=sc: pf.initialize(sc.start), _pf_step(pf, sc)),
                                       "ref": impl(ref, sc)}, steps, reps)
    # the parallel variant afterwards, alternating with the serial reference in groups of its own: numba's
    # idle worker threads may spin for a while after a parallel loop and slow whatever runs next
    for n in sizes:
        steps, sc, _pf, ref, par = setup(n)
        parallel[n] = interleaved_steps({"ref": impl(ref, sc), "par": impl(par, sc)}, steps, reps)
    rows = [(n, serial[n]["ours"], serial[n]["ref"], serial[n]["ref"] * parallel[n]["par"] / parallel[n]["ref"])
            for n in sizes]
    print(f"### (c) particle-filter step vs particle count (anomaly{' + heading model' if heading else ''})\n\n"
          f"{load()}; numba threads {threads}\n")
    print("| N | ours (ms) | reference (ms) | ours / reference | ours (M particle-steps/s/core) "
          f"| reference parallel, {threads} threads (ms) | parallel speed-up | parallel (M particle-steps/s/core) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n, a, r, p in rows:
        print(f"| {n:,} | {a * 1e3:,.3f} | {r * 1e3:,.3f} | {a / r:.2f} | {n / a / 1e6:,.1f} | {p * 1e3:,.3f} "
              f"| {r / p:.2f}x | {n / p / 1e6 / threads:,.1f} |")
    print("\nThe draws (numpy's `Generator.standard_normal`, 3 per particle) are serial in every column; "
          "the parallel column spreads the rest of the step over numba's threads (timed alternating with the "
          "serial reference in a separate group; shown as reference x the measured ratio).\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and steps")
    ap.add_argument("--no-scale", action="store_true", help="skip the particle-count scale table (c)")
    args = ap.parse_args()
    m, name = load_map()
    print(f"## magopt kernel benchmarks\n\nmap: {name}, {m}  ")
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, casadi {ca.__version__}, "
        f"{os.cpu_count()} CPUs, {'quick' if args.quick else 'full'} run; times are medians.\n"
    )
    a = bench_map(m, args.quick)
    b = bench_filter(m, args.quick)
    if not args.no_scale:
        bench_scale(m, args.quick)
    print(f"Overall: **{verdict(a and b)}**")


if __name__ == "__main__":
    main()
