"""python-control on a plan: linearise unicycle + magnetometer along a DP plan, check observability, track with LQR.

A control engineer's view of the guidance problem (needs the extra ``control``:
``pip install -e '.[control]'``):

1. plan 20 steps on the lab map with the information-aware DP planner (receding horizon, noise-free);
2. linearise along the executed path: one discrete-time ``control.StateSpace`` per step
   (``magopt.guidance.linearize``), states ``[x, y, theta]``, inputs ``[speed, yaw rate]``,
   output the magnetometer reading (nT);
3. compare the observability of that path with the goal-only path (``W_obs = 0``): rank and
   the smallest singular value of the LTV observability matrix, and the Cramer-Rao bound of
   the start pose from the Gramian with the lab's 100 nT noise;
4. design frozen-time LQR gains with ``control.dlqr`` on each step's model, check each closed
   loop with ``control.gram`` and simulate the nonlinear unicycle tracking the plan from an
   offset start (with process noise) against running the plan open loop.

Run: ``python examples/control_linearisation.py --out out/`` (writes ``control_linearisation.png``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import magopt as mo
from magopt.guidance.linearize import linearize

try:
    import control
except ImportError as exc:  # the extra named in the message
    raise SystemExit("this example needs python-control: pip install 'magopt[control]'") from exc


def executed_path(prob: mo.GuidanceProblem, planner: mo.Planner, start: np.ndarray, steps: int):
    """Receding-horizon plan executed without noise: poses (steps + 1, 3) and yaw rates (steps,)."""
    veh = prob.vehicle
    poses, omegas = [start], []
    for _ in range(steps):
        plan = planner.plan(poses[-1])
        omegas.append(float(plan.omega[0]))
        poses.append(veh.step(poses[-1], omegas[-1])[0])
    return np.array(poses), np.array(omegas)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out"), help="output folder")
    ap.add_argument("--steps", type=int, default=20, help="plan length, steps (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the process noise")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    m = mo.maps.builtin("lab")
    veh = mo.Unicycle(speed=0.05, dt=1.0)
    start = np.array([-2.0, 0.5, 0.0])
    sigma = 100.0  # nT, the lab's magnetometer noise
    paths = {}
    for label, w_obs in (("goal only (W_obs = 0)", 0.0), ("information-aware (W_obs = 1.5)", 1.5)):
        prob = mo.GuidanceProblem(m, veh, goal=(2.0, 2.5), w_obs=w_obs, horizon=5)
        poses, omegas = executed_path(prob, mo.DPPlanner(prob), start, args.steps)
        lin = linearize(m, veh, poses, omegas)
        o = lin.observability_matrix()
        sv = np.linalg.svd(o, compute_uv=False)
        crlb = np.linalg.inv(lin.gramian(sigma=sigma) + 1e-12 * np.eye(3))
        paths[label] = (poses, omegas, lin)
        print(f"{label:34s} rank {np.linalg.matrix_rank(o)}  smallest singular value {sv[-1]:9.3g}  "
              f"CRLB std x {np.sqrt(crlb[0, 0]):.3g} m, y {np.sqrt(crlb[1, 1]):.3g} m, "
              f"theta {np.degrees(np.sqrt(crlb[2, 2])):.3g} deg")

    # LQR tracking of the information-aware path
    poses, omegas, lin = paths["information-aware (W_obs = 1.5)"]
    q, r = np.diag([100.0, 100.0, 10.0]), np.diag([1.0, 1.0])
    gains = []
    for sysk in lin.systems():
        k, _, eig = control.dlqr(sysk.A, sysk.B, q, r)
        closed = control.ss(sysk.A - sysk.B @ k, sysk.B, sysk.C, sysk.D, sysk.dt)
        control.gram(closed, "o")  # defined: the closed loop is stable
        assert np.all(np.abs(eig) < 1.0)
        gains.append(k)
    rng = np.random.default_rng(args.seed)
    noisy = mo.Unicycle(speed=0.05, dt=1.0, sigma_xy=0.005, sigma_theta=np.radians(1.0))
    x_lqr = poses[0] + np.array([0.05, -0.04, 0.2])
    x_ol = x_lqr.copy()
    track_lqr, track_ol = [x_lqr], [x_ol]
    for k, gain in enumerate(gains):
        du = -gain @ (x_lqr - poses[k])
        x_lqr = noisy.step(x_lqr, omegas[k] + du[1], speed=max(0.0, veh.speed + du[0]), rng=rng)[0]
        x_ol = noisy.step(x_ol, omegas[k], rng=rng)[0]
        track_lqr.append(x_lqr)
        track_ol.append(x_ol)
    e_lqr = np.linalg.norm(np.array(track_lqr)[:, :2] - poses[:, :2], axis=1)
    e_ol = np.linalg.norm(np.array(track_ol)[:, :2] - poses[:, :2], axis=1)
    print(f"tracking error at the end: LQR {e_lqr[-1]:.3f} m, open loop {e_ol[-1]:.3f} m")

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    (x0, x1), (y0, y1) = m.bounds
    im = ax0.imshow(m.values, origin="lower", extent=(x0, x1, y0, y1), cmap="RdBu_r")
    fig.colorbar(im, ax=ax0, label="anomaly (nT)")
    for label, (p, _, _) in paths.items():
        ax0.plot(p[:, 0], p[:, 1], lw=2, label=label)
    ax0.plot(*np.array(track_lqr)[:, :2].T, "k--", lw=1, label="LQR tracking (offset start)")
    ax0.set(xlabel="x (m)", ylabel="y (m)", title="paths on the lab map")
    ax0.legend(fontsize=7, loc="upper left")
    ax1.plot(e_ol, label="open loop")
    ax1.plot(e_lqr, label="frozen-time LQR (control.dlqr)")
    ax1.set(xlabel="step", ylabel="position error (m)", title="tracking the information-aware plan")
    ax1.legend()
    path = args.out / "control_linearisation.png"
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
