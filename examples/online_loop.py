"""Replay a logged drive through the online API: timestamps, odometry and (sometimes) a reading in, commands out.

The log (examples/data/online_log.csv, written by examples/data/make_online_log.py) has
irregular timestamps, noisy odometry, heavy-tailed readings with outliers and gaps. Each row
is one call of ``Navigator.step(odometry, reading, t)``: the filter is predicted over the
interval with the odometry, updated when there is a reading, and the planner gives the yaw
rate to command until the next row. The replay is open loop (the log's robot did what it
did); it shows what the navigator would have commanded and how well the filter tracked
the motion-capture reference.

The shipped log is synthetic with the traits of a real one: a unicycle on the lab map
driving from (-2, 0.5) toward (2, 2.5) under pure pursuit, timestamps 0.5 to 1.5 s apart,
noisy odometry, readings with heavy-tailed noise (Student t, 3 dof, scale 60 nT), a few
outliers (+-2000 nT) and gaps (about one in four missing, one 8-row dropout).
Columns: t [s], speed [m/s], omega [rad/s] (odometry over the interval ending at t),
reading [nT] (empty when missing), x_ref, y_ref [m] (a motion-capture reference, for the
error only). ``--make-log FILE`` rewrites it (deterministic).

Run: python examples/online_loop.py [--log FILE] [--planner dp] [--particles 500] [--seed 0] [--out DIR]
Writes DIR/online_loop.png (estimate and reference over the map, trace of P over time).
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

import magopt as mo

LOG = Path(__file__).with_name("data") / "online_log.csv"


def make_log(path: Path) -> None:
    """Write a synthetic log with the traits of a real one (see the module notes)."""
    rng = np.random.default_rng(2024)
    m = mo.maps.builtin("lab")
    sensor = mo.Magnetometer(m, sigma=0.0)
    x = np.array([-2.0, 0.5, 0.2])
    goal = np.array([2.0, 2.5])
    t = 0.0
    rows = []
    for k in range(120):
        if k:
            dt = float(rng.uniform(0.5, 1.5))
            bearing = np.arctan2(goal[1] - x[1], goal[0] - x[0])
            err = (bearing - x[2] + np.pi) % (2 * np.pi) - np.pi
            omega = float(np.clip(0.6 * err, -0.35, 0.35))
            speed = 0.05
            x = x + np.array([speed * np.cos(x[2]) * dt, speed * np.sin(x[2]) * dt, omega * dt])
            x[:2] += rng.normal(0.0, 0.004 * np.sqrt(dt), 2)
            t += dt
            odo_speed = speed * (1 + rng.normal(0, 0.03))
            odo_omega = omega + rng.normal(0, 0.01)
        else:
            odo_speed = odo_omega = 0.0
        if np.hypot(*(x[:2] - goal)) < 0.1 or not m.contains(x[None, :2])[0]:
            break
        z = float(sensor.expected(x))  # the noise-free reading at the true pose (heading model included)
        z += 60.0 * float(rng.standard_t(3))
        if rng.random() < 0.03:
            z += float(rng.choice([-2000.0, 2000.0]))
        missing = rng.random() < 0.25 or 40 <= k < 48
        rows.append([f"{t:.3f}", f"{odo_speed:.4f}", f"{odo_omega:.4f}", "" if missing else f"{z:.1f}",
                     f"{x[0]:.3f}", f"{x[1]:.3f}"])
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "speed", "omega", "reading", "x_ref", "y_ref"])
        w.writerows(rows)
    print(f"wrote {path} ({len(rows)} rows)")



def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=str(LOG), help="CSV: t, speed, omega, reading (empty = none)[, x_ref, y_ref]")
    ap.add_argument("--planner", default="dp", choices=("goal", "dp", "nlp", "eer"))
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="online-loop", help="output folder for the figure (default online-loop)")
    ap.add_argument("--make-log", default=None, metavar="FILE", help="write the synthetic log to FILE and stop")
    args = ap.parse_args(argv)
    if args.make_log:
        make_log(Path(args.make_log))
        return 0

    m = mo.maps.builtin("lab")
    veh = mo.Unicycle(speed=0.05, dt=1.0)           # the filter's nominal step; the log's intervals vary
    prob = mo.GuidanceProblem(m, veh, goal=(2.0, 2.5), w_goal=1.0, w_obs=1.5, horizon=5)
    planner = {"goal": mo.GoalPlanner, "dp": mo.DPPlanner, "nlp": mo.NLPPlanner, "eer": mo.EERPlanner}[args.planner]
    pf = mo.ParticleFilter(m, veh, n=args.particles, sigma=100.0)
    nav = mo.Navigator(prob, planner(prob), pf, start=(-2.0, 0.5, 0.2), rng=args.seed)

    errors, fused, ts, est, ref, traces = [], 0, [], [], [], []
    with open(args.log, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for i, row in enumerate(rows):
        odo = mo.Odometry(speed=float(row["speed"]), omega=float(row["omega"]))
        reading = float(row["reading"]) if row["reading"].strip() else None
        cmd = nav.step(odo if i else None, reading, t=float(row["t"]))
        fused += cmd.fused
        ts.append(cmd.t)
        est.append(cmd.estimate[:2])
        traces.append(cmd.cov_trace)
        if "x_ref" in row:
            ref.append((float(row["x_ref"]), float(row["y_ref"])))
            errors.append(math.hypot(cmd.estimate[0] - ref[-1][0], cmd.estimate[1] - ref[-1][1]))
        if i % 10 == 0 or cmd.reached:
            print(f"t = {cmd.t:6.2f} s  dt = {cmd.dt:4.2f} s  reading {'yes' if cmd.fused else ' no'}  "
                  f"estimate ({cmd.estimate[0]:+.2f}, {cmd.estimate[1]:+.2f}) m  tr(P) {cmd.cov_trace:.4f} m^2  "
                  f"command v = {cmd.speed:.2f} m/s, omega = {math.degrees(cmd.omega):+5.1f} deg/s")
        if cmd.reached:
            print("goal reached (belief mean within the goal radius): command stop")
            break
    print(f"{len(rows)} rows, {fused} readings fused; position error vs reference: "
          f"mean {np.mean(errors):.3f} m, final {errors[-1]:.3f} m" if errors else f"{fused} readings fused")
    from magopt import plot

    plt = plot.pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.6), width_ratios=[1.4, 1], layout="constrained")
    plot.map_contours(m, ax=a1)
    e = np.asarray(est)
    if ref:
        r = np.asarray(ref)
        a1.plot(r[:, 0], r[:, 1], "-", color="tab:orange", lw=2, label="reference (motion capture)")
    a1.plot(e[:, 0], e[:, 1], "--", color="w", lw=1.2, label="belief mean (navigator)")
    a1.legend(fontsize=7, loc="lower right")
    a2.plot(ts, traces, color="tab:blue")
    a2.set_xlabel("time [s]")
    a2.set_ylabel("trace of P [m$^2$]")
    plot.log_axis(a2)
    a2.grid(True, which="both", alpha=0.3)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plot.save(fig, out / "online_loop.png")
    print(f"wrote {out / 'online_loop.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
