"""python-control bridge: the unicycle + magnetometer linearised along a plan as discrete-time StateSpace models."""

from __future__ import annotations

import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError, OutsideMapError
from magopt.guidance import objectives as obj
from magopt.guidance.linearize import linearize, linearize_plan

control = pytest.importorskip("control")


def _poly_map(coef: tuple[float, ...]) -> mo.MagneticMap:
    x = np.linspace(-2.0, 2.0, 17)
    y = np.linspace(-1.5, 1.5, 13)
    X, Y = np.meshgrid(x, y)
    a, b, cxx, cxy, cyy = coef
    return mo.MagneticMap.from_grid(x, y, a * X + b * Y + cxx * X**2 + cxy * X * Y + cyy * Y**2)


@pytest.mark.parametrize("theta", [0.0, 0.7, 2.5])
def test_obsv_matches_grammian_rows_on_a_linear_field(theta: float) -> None:
    a, b = 120.0, -45.0
    m = _poly_map((a, b, 0.0, 0.0, 0.0))
    veh = mo.Unicycle(speed=0.05, dt=1.0)
    omega = np.array([0.0, 0.1, -0.1])
    states = veh.rollout([0.3, -0.4, theta], omega)
    lin = linearize(m, veh, states, omega)
    sys0 = lin.system(0)
    assert sys0.isdtime() and sys0.dt == 1.0 and sys0.nstates == 3 and sys0.ninputs == 2
    ob = control.obsv(sys0.A, sys0.C)
    assert ob.shape == (3, 3)
    rows = obj.lie_rows(m, states[:1], veh.speed, veh.dt)[0]
    # row 0 is the map gradient; the first difference of obsv carries the Lie row L_f^1 (zero on a linear field)
    np.testing.assert_allclose(ob[0, :2], rows[0], atol=1e-8)
    d1 = ob[1] - ob[0]
    np.testing.assert_allclose(d1[:2], rows[1], atol=1e-8)
    # its heading column is the continuous-time obsv row C A_c scaled by dt (the paper's unicycle)
    v, dt = veh.speed, veh.dt
    a_c = np.array([[0, 0, -v * np.sin(theta)], [0, 0, v * np.cos(theta)], [0, 0, 0]])
    np.testing.assert_allclose(d1, (np.array([[a, b, 0.0]]) @ a_c)[0] * dt, atol=1e-8)
    # position block of the stacked rows' Grammian = our Grammian
    stacked = np.vstack([ob[0], d1])[:, :2]
    np.testing.assert_allclose(obj.grammian(rows[None])[0], stacked.T @ stacked, atol=1e-6)


def test_ltv_observability_difference_is_the_lie_row_on_a_quadratic_field() -> None:
    m = _poly_map((30.0, -20.0, 80.0, 35.0, -50.0))
    veh = mo.Unicycle(speed=0.1, dt=0.5)
    omega = np.array([0.2, -0.3, 0.1, 0.0])
    states = veh.rollout([-0.5, 0.2, 0.4], omega)
    lin = linearize(m, veh, states, omega)
    o = lin.observability_matrix()
    assert o.shape == (5, 3)
    rows = obj.lie_rows(m, states[:-1], veh.speed, veh.dt)
    for k in range(4):
        ok = linearize(m, veh, states[k:], omega[k:]).observability_matrix()
        np.testing.assert_allclose((ok[1] - ok[0])[:2], rows[k, 1], rtol=1e-7, atol=1e-7)
    w = lin.gramian(sigma=5.0)
    np.testing.assert_allclose(w, o.T @ o / 25.0)
    assert np.linalg.matrix_rank(o) == 3  # turning on a curved field: the whole pose is observable


def test_lqr_tracking_and_gram_and_simulation_on_the_models() -> None:
    m = mo.maps.builtin("lab")
    prob = mo.GuidanceProblem(m, mo.Unicycle(speed=0.05, dt=1.0), goal=(2.0, 2.5), horizon=5)
    plan = mo.DPPlanner(prob).plan(np.array([-2.0, 0.5, 0.3]))
    lin = linearize_plan(prob, plan)
    assert lin.horizon == plan.omega.size
    assert lin.C[0, 0, 2] != 0.0  # the lab map's heading model enters dz/dtheta
    q, r = np.diag([100.0, 100.0, 10.0]), np.diag([1.0, 1.0])

    for sysk in lin.systems():
        k, _, e = control.dlqr(sysk.A, sysk.B, q, r)
        assert np.all(np.abs(e) < 1.0)  # stable closed loop
        cl = control.ss(sysk.A - sysk.B @ k, sysk.B, sysk.C, sysk.D, sysk.dt)
        wo = control.gram(cl, "o")
        assert np.allclose(wo, wo.T) and np.all(np.linalg.eigvalsh(wo) > -1e-9)
        resp = control.initial_response(cl, T=np.arange(10.0), X0=[0.05, -0.03, 0.1])
        assert np.all(np.isfinite(resp.outputs))
    # frozen-time LQR gains along a 30-step nominal arc track it on the nonlinear unicycle from an offset start
    veh = prob.vehicle
    omega = np.full(30, 0.02)
    nominal = veh.rollout([-2.0, 0.5, 0.3], omega)
    track = linearize(m, veh, nominal, omega)
    gains = [control.dlqr(s.A, s.B, q, r)[0] for s in track.systems()]
    x_lqr = nominal[0] + np.array([0.04, -0.03, 0.15])
    x_ol = x_lqr.copy()
    for k, gain in enumerate(gains):
        du = -gain @ (x_lqr - nominal[k])
        x_lqr = veh.step(x_lqr, omega[k] + du[1], speed=veh.speed + du[0])[0]
        x_ol = veh.step(x_ol, omega[k])[0]
    err_lqr = np.linalg.norm(x_lqr[:2] - nominal[-1, :2])
    err_ol = np.linalg.norm(x_ol[:2] - nominal[-1, :2])
    assert err_lqr < 0.1 * err_ol and err_lqr < 0.005


def test_bad_inputs() -> None:
    m = _poly_map((1.0, 2.0, 0.0, 0.0, 0.0))
    veh = mo.Unicycle()
    with pytest.raises(InvalidInputError, match="H \\+ 1"):
        linearize(m, veh, [[0, 0, 0]], [0.1])
    with pytest.raises(OutsideMapError):
        linearize(m, veh, [[5.0, 0, 0], [5.05, 0, 0]], [0.0])
    lin = linearize(m, veh, [[0, 0, 0], [0.05, 0, 0]], [0.0])
    with pytest.raises(InvalidInputError, match="k must be"):
        lin.system(3)
