"""Observability objectives: hand-derived Lie rows, metric formulas, CasADi vs numpy, python-control."""

from __future__ import annotations

import casadi as ca
import control
import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.guidance import objectives as obj
from magopt.maps.sources import gaussian_source

A_NT, CX, CY, WIDTH = 3000.0, 0.3, -0.2, 1.0


@pytest.fixture(scope="module")
def fine_gauss() -> mo.MagneticMap:
    x = np.arange(-3.0, 3.0 + 1e-9, 0.05)
    y = np.arange(-2.5, 2.5 + 1e-9, 0.05)
    return mo.MagneticMap.from_grid(x, y, gaussian_source(x, y, amplitude=A_NT, center=(CX, CY), width=WIDTH))


def _analytic(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dx = p[:, 0] - CX
    dy = p[:, 1] - CY
    e = A_NT * np.exp(-(dx**2 + dy**2) / (2 * WIDTH**2))
    w2 = WIDTH**2
    g = np.stack([-dx / w2 * e, -dy / w2 * e], axis=1)
    H = np.empty((p.shape[0], 2, 2))
    H[:, 0, 0] = (dx**2 / w2**2 - 1 / w2) * e
    H[:, 1, 1] = (dy**2 / w2**2 - 1 / w2) * e
    H[:, 0, 1] = H[:, 1, 0] = dx * dy / w2**2 * e
    return g, H


POSES = np.array([[0.9, 0.4, 0.3], [-0.7, -1.1, 2.0], [1.8, -0.5, -1.2], [0.0, 1.0, np.pi]])


def test_lie_rows_equal_hand_derived(fine_gauss: mo.MagneticMap) -> None:
    speed, dt = 0.05, 2.0
    rows = obj.lie_rows(fine_gauss, POSES, speed, dt, order=2)
    g, H = _analytic(POSES)
    u = np.stack([np.cos(POSES[:, 2]), np.sin(POSES[:, 2])], axis=1)
    expect1 = speed * dt * np.einsum("nij,nj->ni", H, u)  # dt * d(L_f h)/dp = dt V H u
    scale = A_NT / WIDTH
    np.testing.assert_allclose(rows[:, 0], g, atol=2e-4 * scale)  # spline vs exact Gaussian
    np.testing.assert_allclose(rows[:, 1], expect1, atol=2e-3 * scale / WIDTH * speed * dt)
    np.testing.assert_array_equal(obj.lie_rows(fine_gauss, POSES, speed, dt, order=1), rows[:, :1])


def test_casadi_rows_and_metrics_equal_numpy(fine_gauss: mo.MagneticMap) -> None:
    h5 = obj.casadi_field(fine_gauss)
    eps = 1e3
    rows = obj.lie_rows(fine_gauss, POSES, 0.05, 1.0)
    for name in obj.GRAMMIAN_METRICS:
        f = obj.casadi_grammian_function(h5, 0.05, 1.0, 2, name, eps)
        vals = obj.metric_value(obj.grammian(rows), name, eps)
        for k, pose in enumerate(POSES):
            rows_k, _, v = (np.asarray(a) for a in f(pose))
            v = float(np.asarray(v).ravel()[0])
            np.testing.assert_allclose(rows_k, rows[k], rtol=1e-9, atol=1e-9 * np.abs(rows[k]).max())
            assert v == pytest.approx(vals[k], rel=1e-9)


def test_casadi_field_matches_numpy_and_finite_differences(fine_gauss: mo.MagneticMap) -> None:
    h5 = obj.casadi_field(fine_gauss)
    p = ca.MX.sym("p", 2)
    hv = h5(p)
    g = ca.gradient(hv, p)
    H = ca.jacobian(g, p)
    T = ca.jacobian(H[:, 0], p)  # third derivatives: d/dp of [h_xx, h_xy]
    f = ca.Function("f", [p], [hv, g, H, T])
    pts = np.array([[0.43, 0.21], [fine_gauss.x[20], fine_gauss.y[30]], [-1.234, 1.777]])
    v0, g0, H0 = fine_gauss.derivatives(pts)
    step = 1e-5
    for k, q in enumerate(pts):
        v, gg, HH, TT = (np.asarray(a) for a in f(q))
        assert v.item() == pytest.approx(v0[k], rel=1e-12, abs=1e-9)
        np.testing.assert_allclose(gg.ravel(), g0[k], rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(HH, H0[k], rtol=1e-9, atol=1e-6)
        if k == 1:
            continue  # third derivatives of a cubic spline jump at its knots
        fd = np.column_stack([
            (fine_gauss.hessian(q + step * e)[0][:, 0] - fine_gauss.hessian(q - step * e)[0][:, 0]) / (2 * step)
            for e in np.eye(2)
        ])
        np.testing.assert_allclose(TT, fd, rtol=1e-4, atol=1e-3)


def test_metric_formulas_against_linalg() -> None:
    rng = np.random.default_rng(0)
    R = rng.standard_normal((50, 2, 2)) * 30.0
    G = np.einsum("nki,nkj->nij", R, R)
    eps = 7.0
    d2 = np.sqrt(eps)
    det = np.linalg.det(G)
    np.testing.assert_allclose(obj.metric_value(G, "inv_det", eps), 1 / (det + eps), rtol=1e-10)
    np.testing.assert_allclose(obj.metric_value(G, "neg_logdet", eps), -np.log(det + eps), rtol=1e-10)
    tr = np.trace(np.linalg.inv(G + d2 * np.eye(2)), axis1=1, axis2=2)
    np.testing.assert_allclose(obj.metric_value(G, "trace_inv", eps), tr, rtol=1e-10)
    lam = np.linalg.eigvalsh(G)[:, 0]
    np.testing.assert_allclose(obj.metric_value(G, "min_eig", eps), -np.log(lam + d2), rtol=1e-8)
    F = G / 1e4
    crlb = np.trace(np.linalg.inv(F + np.eye(2) / 0.3**2), axis1=1, axis2=2)
    np.testing.assert_allclose(obj.fisher_metric(F, 0.3), crlb, rtol=1e-10)


def test_metrics_finite_on_flat_map() -> None:
    x = np.linspace(0, 3, 13)
    m = mo.MagneticMap.from_grid(x, x, np.full((13, 13), 42.0))
    for name in obj.METRICS:
        prob = mo.GuidanceProblem(m, goal=(2.0, 2.0), metric=name)
        cost, terms = prob.horizon_cost([1.0, 1.0, 0.0], np.zeros((3, 5)))
        assert np.all(np.isfinite(cost)) and np.all(np.isfinite(terms["obs"])), name
        assert prob.normalization.eps > 0 and prob.normalization.info_scale > 0


@pytest.mark.parametrize("theta", [0.0, 0.7, 2.5])
def test_python_control_cross_check_on_linear_field(theta: float) -> None:
    """Linear field h = a x + b y, unicycle linearised at a pose: rows and Grammian equal python-control's."""
    a, b, speed, dt = 120.0, -45.0, 0.05, 1.0
    x = np.linspace(-2, 2, 17)
    X, Y = np.meshgrid(x, x)
    m = mo.MagneticMap.from_grid(x, x, a * X + b * Y)
    pose = np.array([0.3, -0.4, theta])
    rows = obj.lie_rows(m, pose[None], speed, dt)[0]
    # linearised unicycle x' = A x, y = C x (constant speed, yaw rate as input)
    A = np.array([[0, 0, -speed * np.sin(theta)], [0, 0, speed * np.cos(theta)], [0, 0, 0]])
    C = np.array([[a, b, 0.0]])
    ob = control.obsv(A, C)
    np.testing.assert_allclose(rows, ob[:2, :2] * np.array([[1.0], [dt]]), atol=1e-8)
    # discrete-time linearised step (nilpotent part): the observability Gramian sums C^T C + N^T C^T C N
    sysd = control.ss(dt * A, np.zeros((3, 1)), C, 0, dt=dt)
    Wo = control.gram(sysd, "o")
    np.testing.assert_allclose(obj.grammian(rows[None])[0], Wo[:2, :2], rtol=1e-8, atol=1e-6)


def test_regularization_and_choice_errors() -> None:
    with pytest.raises(InvalidInputError, match="sigma"):
        obj.regularization(1.0, -1.0, 0.05, 0.25)
    with pytest.raises(InvalidInputError, match="inv_det, neg_logdet, trace_inv, min_eig, fisher"):
        obj.check_metric("logdet")
    with pytest.raises(InvalidInputError, match="lie_order"):
        obj.lie_rows(mo.maps.builtin("gaussian"), [[0.0, 0.0, 0.0]], 0.05, 1.0, order=3)
    with pytest.raises(InvalidInputError, match="not a per-pose"):
        obj.metric_id("fisher")


def test_info_statistics_deterministic() -> None:
    m = mo.maps.builtin("gaussian")
    kw = dict(speed=0.05, dt=1.0, order=2, sigma=100.0, prior_std=0.25, horizon=5, bounds=((-4.5, 4.5), (-4.5, 4.5)))
    a = obj.info_statistics(m, "neg_logdet", **kw)
    b = obj.info_statistics(m, "neg_logdet", **kw)
    assert a == b and a.samples > 1000 and a.scale > 0


@pytest.mark.parametrize("metric", obj.GRAMMIAN_METRICS)
def test_three_metric_faces_are_equal(metric: str) -> None:
    # one formula, bound to numpy, CasADi and (compiled) math: all faces agree
    from magopt.guidance import metrics

    rng = np.random.default_rng(3)
    eps = 0.7
    mid = metrics.metric_id(metric)
    delta2, smooth = metrics.metric_constants(eps)
    Gs = []
    for _ in range(20):
        o = rng.normal(size=(2, 2)) * rng.uniform(0.01, 10.0)
        Gs.append(o.T @ o)
    Gs.append(np.eye(2) * 3.0)  # isotropic: the smoothed min_eig
    Gs.append(np.zeros((2, 2)))
    G = np.array(Gs)
    vnp = metrics.metric_value(G, metric, eps)
    S = ca.SX.sym("G", 2, 2)
    fca = ca.Function("m", [S], [metrics.casadi_metric(S, metric, eps)])
    vca = np.array([float(fca(g)) for g in G])
    vnb = np.array([metrics.metric_kernel(g[0, 0], g[0, 1], g[1, 1], mid, eps, delta2, smooth) for g in G])
    np.testing.assert_allclose(vca, vnp, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(vnb, vnp, rtol=1e-12, atol=1e-12)
    assert metrics.trace_inverse_kernel(2.0, 0.5, 3.0) == metrics.trace_inverse(2.0, 0.5, 3.0)
