"""MagneticMap: the numpy and CasADi faces of one fitted spline, smoothing, masks, errors and files."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.interpolate import RectBivariateSpline

from magopt import MagneticMap
from magopt.errors import (
    InvalidInputError,
    MagoptError,
    MapAxisError,
    MapError,
    MapFileError,
    MapNaNError,
    OutsideMapError,
)
from magopt.maps._bicubic import BicubicTable, locate

FACE_RTOL = 1e-9


# ----------------------------------------------------------------------------- helpers
def smooth_field(x, y, amplitude=300.0, offset=0.0):
    """A smooth field on any grid: a few periods across the extent, whatever the scale and origin."""
    X, Y = np.meshgrid(x, y)
    u = (X - x[0]) / (x[-1] - x[0])
    v = (Y - y[0]) / (y[-1] - y[0])
    return offset + amplitude * (
        np.sin(2.7 * u + 0.3) * np.cos(3.1 * v - 0.2) + 0.4 * np.exp(-((u - 0.6) ** 2 + (v - 0.4) ** 2) / 0.05)
    )


def uneven_axis(start, stop, n, rng):
    steps = rng.uniform(0.4, 1.6, n - 1)
    return start + (stop - start) * np.concatenate([[0.0], np.cumsum(steps) / steps.sum()])


def make_maps():
    rng = np.random.default_rng(7)
    maps = {}
    x = np.linspace(-3.0, 3.0, 25)
    y = np.linspace(-1.0, 3.0, 17)
    maps["lab"] = MagneticMap.from_grid(x, y, smooth_field(x, y))
    xr_ = uneven_axis(-2.0, 5.0, 23, rng)
    yr_ = uneven_axis(10.0, 14.0, 19, rng)
    maps["rectilinear"] = MagneticMap.from_grid(xr_, yr_, smooth_field(xr_, yr_))
    xu = 5.0e5 + 500.0 * np.arange(41)
    yu = 3.0e6 + 500.0 * np.arange(31)
    maps["utm_total_field"] = MagneticMap.from_grid(xu, yu, smooth_field(xu, yu, 800.0, offset=45000.0))
    xd = np.round(np.arange(61) * 0.1, 10)
    yd = np.round(np.arange(41) * 0.1, 10)
    maps["decimetre"] = MagneticMap.from_grid(xd, yd, smooth_field(xd, yd, 50.0))
    xs = np.linspace(0.0, 100.0, 51)
    ys = np.linspace(0.0, 60.0, 31)
    noisy = smooth_field(xs, ys) + rng.normal(0.0, 4.0, (31, 51))
    maps["smoothed"] = MagneticMap.from_grid(xs, ys, noisy, smoothing=4.0)
    maps["smoothed_rectilinear"] = MagneticMap.from_grid(
        xr_, yr_, smooth_field(xr_, yr_) + rng.normal(0, 3, (19, 23)), 3.0
    )
    xf = np.linspace(0.0, 1.0, 301)
    maps["fine"] = MagneticMap.from_grid(xf, xf, smooth_field(xf, xf, 100.0))
    return maps


MAPS = make_maps()


def probe_points(m, rng, n_random=300):
    """Random points plus every kind of special point: knots, grid nodes, edges, corners."""
    (x0, x1), (y0, y1) = m.bounds
    pts = [np.column_stack([rng.uniform(x0, x1, n_random), rng.uniform(y0, y1, n_random)])]
    kx, ky = np.unique(m.table.tx), np.unique(m.table.ty)
    gx, gy = m.x, m.y
    for ax_x, ax_y in ((kx, ky), (gx, gy)):  # exactly on knots and on grid nodes
        X, Y = np.meshgrid(ax_x[:: max(1, ax_x.size // 8)], ax_y[:: max(1, ax_y.size // 8)])
        pts.append(np.column_stack([X.ravel(), Y.ravel()]))
        pts.append(np.column_stack([ax_x, rng.uniform(y0, y1, ax_x.size)]))
        pts.append(np.column_stack([rng.uniform(x0, x1, ax_y.size), ax_y]))
    t = rng.uniform(0.0, 1.0, 20)
    pts += [  # the four edges and corners
        np.column_stack([np.full(20, x0), y0 + t * (y1 - y0)]),
        np.column_stack([np.full(20, x1), y0 + t * (y1 - y0)]),
        np.column_stack([x0 + t * (x1 - x0), np.full(20, y0)]),
        np.column_stack([x0 + t * (x1 - x0), np.full(20, y1)]),
        np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]]),
    ]
    return np.concatenate(pts)


def casadi_derivatives(m, pts):
    f = m.casadi()
    p = ca.MX.sym("p", 2)
    h = f(p)
    g = ca.gradient(h, p)
    H = ca.jacobian(g, p)
    F = ca.Function("F", [p], [h, g, H]).map(pts.shape[0])
    v, gr, he = F(pts.T)
    n = pts.shape[0]
    return (
        np.asarray(v).ravel(),
        np.asarray(gr).T,
        np.asarray(he).reshape(2, n, 2).transpose(1, 0, 2),  # columns of the mapped (2, 2n) block
    )


def rel_err(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# ----------------------------------------------------------------------------- the two faces
@pytest.mark.parametrize("name", sorted(MAPS))
def test_numpy_and_casadi_faces_agree(name):
    m = MAPS[name]
    pts = probe_points(m, np.random.default_rng(1))
    v, g, h = m.derivatives(pts)
    cv, cg, ch = casadi_derivatives(m, pts)
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(h))
    assert rel_err(v, cv) < FACE_RTOL
    assert rel_err(g, cg) < FACE_RTOL
    assert rel_err(h, ch) < FACE_RTOL
    assert np.array_equal(h[:, 0, 1], h[:, 1, 0])


def test_faces_agree_with_an_independent_scipy_evaluation():
    m = MAPS["rectilinear"]
    t = m.table
    spl = RectBivariateSpline(m.x, m.y, m.values.T, kx=3, ky=3, s=0)
    pts = probe_points(m, np.random.default_rng(2))
    v, g, h = m.derivatives(pts)
    px, py = pts[:, 0], pts[:, 1]
    assert rel_err(v, spl.ev(px, py)) < FACE_RTOL
    assert rel_err(g[:, 0], spl.ev(px, py, dx=1)) < FACE_RTOL
    assert rel_err(h[:, 0, 1], spl.ev(px, py, dx=1, dy=1)) < FACE_RTOL
    assert rel_err(h[:, 1, 1], spl.ev(px, py, dy=2)) < FACE_RTOL
    assert np.array_equal(t.tx, spl.tck[0]) and np.array_equal(t.ty, spl.tck[1])


@settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.floats(0.0, 1.0, allow_nan=False),
    st.floats(0.0, 1.0, allow_nan=False),
    st.sampled_from(["rectilinear", "utm_total_field", "smoothed", "decimetre"]),
)
def test_faces_agree_at_arbitrary_points_inside(u, v, name):
    m = MAPS[name]
    (x0, x1), (y0, y1) = m.bounds
    p = np.array([[min(x0 + u * (x1 - x0), x1), min(y0 + v * (y1 - y0), y1)]])
    val, g, h = m.derivatives(p)
    cv, cg, ch = casadi_derivatives(m, p)
    scale_v = np.max(np.abs(m.values))
    ref = MAPS_SCALES[name]
    assert abs(val[0] - cv[0]) <= FACE_RTOL * scale_v
    assert np.max(np.abs(g - cg)) <= FACE_RTOL * ref[0]
    assert np.max(np.abs(h - ch)) <= FACE_RTOL * ref[1]


def _scales(m):
    _, g, h = m.derivatives(probe_points(m, np.random.default_rng(3)))
    return float(np.max(np.abs(g))), float(np.max(np.abs(h)))


MAPS_SCALES = {k: _scales(m) for k, m in MAPS.items()}


def test_casadi_heading_face_agrees_with_value_heading():
    m = heading_map()
    f = m.casadi(heading=True)
    rng = np.random.default_rng(4)
    pts = probe_points(m, rng, 50)
    th = rng.uniform(-math.pi, math.pi, pts.shape[0])
    cv = np.asarray(f.map(pts.shape[0])(pts.T, th[None, :])).ravel()
    assert rel_err(m.value(pts, heading=th), cv) < FACE_RTOL


def test_casadi_face_is_zero_outside_its_grid_as_documented():
    # If a future CasADi extrapolates, this fails and MagneticMap.casadi's docstring must change.
    m = MAPS["lab"]
    (x0, x1), (y0, y1) = m.bounds
    f = m.casadi()
    p = ca.MX.sym("p", 2)
    F = ca.Function("F", [p], [f(p), ca.gradient(f(p), p)])
    for q in ([x0 - 0.1, 0.5], [x1 + 0.1, 0.5], [0.0, y0 - 1e-3], [0.0, y1 + 5.0], [x1 + 1, y1 + 1]):
        val, grad = F(q)
        assert float(val) == 0.0
        assert np.all(np.asarray(grad) == 0.0)
    # ... while the bounds themselves are inside and match the numpy face
    corners = np.array([[x0, y0], [x1, y1], [x1, y0], [x0, y1]])
    cv, _, _ = casadi_derivatives(m, corners)
    assert rel_err(m.value(corners), cv) < FACE_RTOL
    assert "returns 0" in MagneticMap.casadi.__doc__


def test_casadi_function_is_cached_and_named():
    m = MAPS["lab"]
    assert m.casadi() is m.casadi()
    assert m.casadi(name="field").name() == "field"
    with pytest.raises(MapError, match="no heading model"):
        m.casadi(heading=True)
    with pytest.raises(InvalidInputError):
        m.casadi(heading="yes")


# ----------------------------------------------------------------------------- derivatives
@pytest.mark.parametrize("name", ["rectilinear", "utm_total_field", "decimetre", "smoothed"])
def test_derivatives_match_finite_differences_on_both_faces(name):
    m = MAPS[name]
    rng = np.random.default_rng(5)
    (x0, x1), (y0, y1) = m.bounds
    dx, dy = m.spacing
    pts = np.column_stack([rng.uniform(x0 + dx, x1 - dx, 40), rng.uniform(y0 + dy, y1 - dy, 40)])
    gs, hs = MAPS_SCALES[name]
    for face in ("numpy", "casadi"):

        def evaluate(q, face=face):
            return m.derivatives(q) if face == "numpy" else casadi_derivatives(m, q)

        _, g, h = evaluate(pts)
        for k, step in enumerate((np.array([dx, 0.0]), np.array([0.0, dy]))):
            e = 1e-4 * step
            vp, gp, _ = evaluate(pts + e)
            vm, gm, _ = evaluate(pts - e)
            fd_g = (vp - vm) / (2 * e[k])
            fd_h = (gp - gm) / (2 * e[k])
            assert np.max(np.abs(fd_g - g[:, k])) < 1e-6 * gs, face
            assert np.max(np.abs(fd_h - h[:, :, k])) < 1e-5 * hs, face


def test_interpolation_reproduces_node_values():
    for name in ("lab", "rectilinear", "utm_total_field", "decimetre", "fine"):
        m = MAPS[name]
        X, Y = np.meshgrid(m.x, m.y)
        v = m.value(np.column_stack([X.ravel(), Y.ravel()])).reshape(m.shape)
        assert np.max(np.abs(v - m.values)) < 1e-11 * np.max(np.abs(m.values)), name


def test_exact_on_constant_and_cubic_fields():
    x = np.linspace(0.0, 3.0, 13)
    y = np.linspace(0.0, 2.0, 9)
    m = MagneticMap.from_grid(x, y, np.full((9, 13), 50.0))
    v, g, h = m.derivatives(probe_points(m, np.random.default_rng(0), 50))
    assert np.all(v == 50.0) and np.all(g == 0.0) and np.all(h == 0.0)
    # a bicubic polynomial is reproduced by the interpolating spline
    X, Y = np.meshgrid(x, y)
    m = MagneticMap.from_grid(x, y, X**3 - 2 * X * Y**2 + Y**3 + 5.0)
    p = np.array([[1.3, 0.7], [2.9, 1.95]])
    h = m.hessian(p)
    exact = np.array([[[6 * a, -4 * b], [-4 * b, -4 * a + 6 * b]] for a, b in p])
    assert np.max(np.abs(h - exact)) < 1e-9


def test_translation_invariance_far_from_origin():
    x = np.linspace(0.0, 20000.0, 41)
    y = np.linspace(0.0, 15000.0, 31)
    vals = smooth_field(x, y)
    m0 = MagneticMap.from_grid(x, y, vals)
    m1 = MagneticMap.from_grid(x + 5.0e5, y + 3.0e6, vals)
    rng = np.random.default_rng(6)
    p = np.column_stack([rng.uniform(0, 20000, 200), rng.uniform(0, 15000, 200)])
    v0, g0, h0 = m0.derivatives(p)
    v1, g1, h1 = m1.derivatives(p + np.array([5.0e5, 3.0e6]))
    assert rel_err(v1, v0) < 1e-10 and rel_err(g1, g0) < 1e-8 and rel_err(h1, h0) < 1e-6


def test_total_field_offset_does_not_cost_derivative_accuracy():
    m = MAPS["utm_total_field"]
    anomaly = MagneticMap.from_grid(m.x, m.y, m.values - 45000.0)
    p = probe_points(m, np.random.default_rng(8))
    _, g, h = m.derivatives(p)
    _, ga, ha = anomaly.derivatives(p)
    assert rel_err(g, ga) < 1e-10 and rel_err(h, ha) < 1e-9


# ----------------------------------------------------------------------------- smoothing
def test_smoothing_is_the_rms_misfit_in_nt():
    rng = np.random.default_rng(9)
    x = np.linspace(0.0, 10.0, 41)
    y = np.linspace(0.0, 8.0, 33)
    truth = smooth_field(x, y, 100.0)
    noisy = truth + rng.normal(0.0, 5.0, truth.shape)
    X, Y = np.meshgrid(x, y)
    nodes = np.column_stack([X.ravel(), Y.ravel()])
    for sm in (1.0, 5.0):
        m = MagneticMap.from_grid(x, y, noisy, smoothing=sm)
        fit = m.value(nodes).reshape(truth.shape)
        rms = float(np.sqrt(np.mean((fit - noisy) ** 2)))
        assert rms == pytest.approx(sm, rel=0.01)
        assert m.smoothing == sm
    # at the noise level it removes most of the noise...
    assert np.sqrt(np.mean((fit - truth) ** 2)) < 0.5 * 5.0
    # ... with fewer knots than nodes, chosen by FITPACK
    assert m.table.tx.size < x.size + 4
    # an over-large target leaves the least-squares bicubic: the misfit stays below it
    big = MagneticMap.from_grid(x, y, noisy, smoothing=1e4)
    assert np.sqrt(np.mean((big.value(nodes).reshape(truth.shape) - noisy) ** 2)) < 1e4


def test_smoothing_means_the_same_at_any_scale():
    rng = np.random.default_rng(10)
    noise = rng.normal(0.0, 2.0, (25, 30))
    rms = []
    for cell, origin in ((0.1, 0.0), (500.0, 5.0e5)):
        x = origin + cell * np.arange(30)
        y = origin + cell * np.arange(25)
        noisy = smooth_field(x, y, 80.0) + noise
        m = MagneticMap.from_grid(x, y, noisy, smoothing=2.0)
        X, Y = np.meshgrid(x, y)
        fit = m.value(np.column_stack([X.ravel(), Y.ravel()])).reshape(noisy.shape)
        rms.append(np.sqrt(np.mean((fit - noisy) ** 2)))
    assert rms[0] == pytest.approx(2.0, rel=0.01) and rms[1] == pytest.approx(rms[0], rel=1e-6)


# ----------------------------------------------------------------------------- outside the map
def test_outside_policies():
    m = MAPS["lab"]
    (_, x1), (y0, _) = m.bounds
    pts = np.array([[0.0, 1.0], [x1 + 1.0, 1.0], [0.5, y0 - 2.0]])
    with pytest.raises(OutsideMapError, match=r"2 of 3 point\(s\).*x=\[-3, 3\]"):
        m.value(pts)
    for method in (m.gradient, m.hessian, m.derivatives, m.heading_effect):
        with pytest.raises(OutsideMapError):
            method(pts)
    v = m.value(pts, outside="nan")
    assert v[0] == m.value([0.0, 1.0])[0] and np.isnan(v[1:]).all()
    _, g, h = m.derivatives(pts, outside="nan")
    assert np.isnan(g[1:]).all() and np.isnan(h[1:]).all() and np.isfinite(h[0]).all()
    c = m.value(pts, outside="clamp")
    assert c[1] == m.value([x1, 1.0])[0] and c[2] == m.value([0.5, y0])[0]
    with pytest.raises(InvalidInputError, match="outside must be one of"):
        m.value(pts, outside="zero")


def test_non_finite_points_are_never_a_value():
    m = MAPS["lab"]
    p = np.array([[np.nan, 0.5], [0.0, np.inf]])
    assert not m.contains(p).any()
    with pytest.raises(OutsideMapError, match="not finite"):
        m.value(p)
    assert np.isnan(m.value(p, outside="nan")).all()
    assert np.isnan(m.value(p, outside="clamp")).all()


def test_contains_and_edges():
    m = MAPS["rectilinear"]
    (x0, x1), (y0, y1) = m.bounds
    p = np.array([[x0, y0], [x1, y1], [x1, 0.5 * (y0 + y1)], [x1 + 1e-9, y0], [x0, y0 - 1e-9]])
    assert m.contains(p).tolist() == [True, True, True, False, False]
    assert m.contains([x0, y0]).shape == (1,)
    with pytest.raises(InvalidInputError, match=r"shape \(N, 2\)"):
        m.contains(np.zeros((3, 3)))
    assert m.value(np.empty((0, 2))).shape == (0,)


# ----------------------------------------------------------------------------- masks and NaN
def masked_map(**kw):
    x = np.linspace(0.0, 9.0, 10)
    y = np.linspace(0.0, 7.0, 8)
    vals = smooth_field(x, y)
    mask = np.ones((8, 10), dtype=bool)
    mask[5:, 6:] = False  # the north-east corner holds no data
    return MagneticMap.from_grid(x, y, vals, mask=mask, **kw), vals, mask


def test_masked_cells_are_outside():
    m, _, _ = masked_map()
    inside = np.array([[1.0, 1.0], [4.5, 6.5], [6.0, 4.0], [5.0, 5.0]])  # (6, 4): corner of a valid cell
    masked = np.array([[7.5, 6.5], [6.2, 5.2], [5.5, 5.5], [9.0, 7.0]])
    assert m.contains(inside).all()
    assert not m.contains(masked).any()
    assert m.has_mask and not m.valid[6, 7]
    with pytest.raises(OutsideMapError, match="masked"):
        m.value(masked)
    assert np.isnan(m.value(masked, outside="nan")).all()
    assert np.isnan(m.value(masked, outside="clamp")).all()
    assert np.isnan(m.derivatives(masked, outside="nan")[2]).all()
    assert np.isfinite(m.value(inside)).all()


def test_masked_node_values_are_not_used():
    x = np.linspace(0.0, 9.0, 10)
    y = np.linspace(0.0, 7.0, 8)
    vals = smooth_field(x, y)
    mask = np.ones((8, 10), dtype=bool)
    mask[5:, 6:] = False
    a = vals.copy()
    a[~mask] = 1e6
    b = vals.copy()
    b[~mask] = np.nan
    ma = MagneticMap.from_grid(x, y, a, mask=mask)
    mb = MagneticMap.from_grid(x, y, b, mask=mask)  # NaN under the mask needs no fill
    p = np.array([[1.0, 1.0], [4.5, 4.5]])
    assert np.array_equal(ma.value(p), mb.value(p))
    assert np.array_equal(ma.values, mb.values)


def test_nan_values_need_an_explicit_fill():
    x = np.linspace(0.0, 9.0, 10)
    y = np.linspace(0.0, 7.0, 8)
    vals = smooth_field(x, y)
    vals[2, 3] = vals[4, 4] = vals[6, 1] = np.nan
    with pytest.raises(MapNaNError, match=r"values: 3 of 80 nodes.*fill="):
        MagneticMap.from_grid(x, y, vals)
    near = MagneticMap.from_grid(x, y, vals, fill="nearest")
    assert not near.has_mask and np.isfinite(near.values).all()
    assert near.values[2, 3] in (vals[1, 3], vals[3, 3], vals[2, 2], vals[2, 4])
    const = MagneticMap.from_grid(x, y, vals, fill=-7.0)
    assert const.values[4, 4] == -7.0 and not const.has_mask
    assert MagneticMap.from_grid(x, y, vals, fill=np.float32(2.0)).values[6, 1] == 2.0
    masked = MagneticMap.from_grid(x, y, vals, fill="mask")
    assert masked.valid.sum() == 77 and not masked.contains([3.5, 2.5])[0] and masked.contains([8.5, 0.5])[0]
    for bad in ("zero", True, np.nan, [1.0]):
        with pytest.raises(MapError, match="fill must be"):
            MagneticMap.from_grid(x, y, vals, fill=bad)


def test_nan_in_heading_model_is_counted_by_grid():
    x = np.linspace(0.0, 9.0, 10)
    y = np.linspace(0.0, 7.0, 8)
    hc = np.zeros((8, 10))
    hc[0, 0] = np.nan
    with pytest.raises(MapNaNError, match="heading_cos: 1"):
        MagneticMap.from_grid(x, y, smooth_field(x, y), heading_cos=hc, heading_sin=np.zeros((8, 10)))


def test_everything_masked_is_an_error():
    x = np.linspace(0.0, 3.0, 4)
    with pytest.raises(MapError, match="every node"):
        MagneticMap.from_grid(x, x, np.zeros((4, 4)), mask=np.zeros((4, 4), bool))
    checker = np.indices((4, 4)).sum(axis=0) % 2 == 0
    with pytest.raises(MapError, match="no grid cell"):
        MagneticMap.from_grid(x, x, np.zeros((4, 4)), mask=checker)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("x", "match"),
    [
        ([0.0, 1.0, 1.0, 2.0, 3.0], "duplicate coordinate 1.0"),
        ([0.0, 2.0, 1.0, 3.0, 4.0], "strictly increasing"),
        ([0.0, 1.0, 2.0], "at least 4 nodes"),
        ([[0.0, 1.0], [2.0, 3.0]], "1-D"),
        ([0.0, np.nan, 2.0, 3.0, 4.0], "non-finite"),
        (["a", "b", "c", "d", "e"], "numeric"),
    ],
)
def test_bad_axes(x, match):
    y = np.linspace(0.0, 1.0, 5)
    nx = len(x) if np.ndim(x) == 1 else 5
    with pytest.raises(MapAxisError, match=match):
        MagneticMap.from_grid(x, y, np.zeros((5, nx)))


def test_bad_shapes_and_parameters():
    x = np.linspace(0.0, 3.0, 6)
    y = np.linspace(0.0, 2.0, 5)
    v = np.zeros((5, 6))
    with pytest.raises(MapError, match=r"\(ny, nx\) = \(5, 6\).*got \(6, 5\)"):
        MagneticMap.from_grid(x, y, v.T)
    with pytest.raises(MapError, match="heading_sin"):
        MagneticMap.from_grid(x, y, v, heading_sin=v.T, heading_cos=v)
    with pytest.raises(MapError, match="both heading_cos and heading_sin"):
        MagneticMap.from_grid(x, y, v, heading_cos=v)
    with pytest.raises(MapError, match="mask must have shape"):
        MagneticMap.from_grid(x, y, v, mask=np.ones((6, 5), bool))
    with pytest.raises(MapError, match="mask must be boolean"):
        MagneticMap.from_grid(x, y, v, mask=np.full((5, 6), 0.5))
    for s in (-1.0, np.inf, "1", True):
        with pytest.raises(MapError, match="smoothing must be"):
            MagneticMap.from_grid(x, y, v, smoothing=s)
    with pytest.raises(MapError, match="units"):
        MagneticMap.from_grid(x, y, v, units="")
    m = MagneticMap.from_grid(x, y, v)
    with pytest.raises(InvalidInputError, match="heading must"):
        m.value([[1.0, 1.0], [2.0, 1.0]], heading=[0.0, 1.0, 2.0])
    with pytest.raises(InvalidInputError, match="numeric"):
        m.value("here")
    # every error is a MagoptError and the builtin a user would catch
    assert issubclass(MapAxisError, ValueError) and issubclass(MapFileError, OSError)
    assert issubclass(OutsideMapError, MagoptError)


def test_map_owns_its_data():
    x = np.linspace(0.0, 3.0, 6)
    y = np.linspace(0.0, 2.0, 5)
    v = smooth_field(x, y)
    m = MagneticMap.from_grid(x, y, v)
    before = m.value([1.0, 1.0])[0]
    v[:] = 0.0
    x[0] = -5.0
    assert m.value([1.0, 1.0])[0] == before and m.bounds[0][0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        m._values[0, 0] = 1.0


# ----------------------------------------------------------------------------- heading model
def heading_map():
    x = np.linspace(-2.0, 2.0, 17)
    y = np.linspace(0.0, 3.0, 13)
    X, Y = np.meshgrid(x, y)
    return MagneticMap.from_grid(
        x, y, smooth_field(x, y), heading_cos=40.0 + 5.0 * X, heading_sin=-25.0 + 3.0 * Y, units="nT"
    )


def test_heading_model_adds_a_cos_plus_b_sin():
    m = heading_map()
    p = np.array([[0.5, 1.0], [-1.5, 2.5], [2.0, 0.0]])
    th = np.array([0.0, math.pi / 2, 2.0])
    a = 40.0 + 5.0 * p[:, 0]
    b = -25.0 + 3.0 * p[:, 1]
    expected = m.value(p) + a * np.cos(th) + b * np.sin(th)
    assert np.allclose(m.value(p, heading=th), expected, rtol=0, atol=1e-9)
    assert np.allclose(m.value(p, heading=0.3), m.value(p) + a * math.cos(0.3) + b * math.sin(0.3), atol=1e-9)
    assert np.allclose(m.heading_effect(p), np.column_stack([a, b]), atol=1e-9)
    assert m.has_heading_model and m.heading_tables is not None
    plain = MAPS["lab"]
    assert np.array_equal(plain.value([0.0, 0.0], heading=1.0), plain.value([0.0, 0.0]))
    assert np.array_equal(plain.heading_effect([[0.0, 0.0]]), np.zeros((1, 2)))
    assert np.isnan(plain.heading_effect([[9.0, 0.0]], outside="nan")).all()


# ----------------------------------------------------------------------------- files
def rich_map():
    x = np.array([0.0, 0.5, 1.25, 2.0, 3.0, 3.5, 4.75])  # rectilinear
    y = np.linspace(-1.0, 2.0, 6)
    X, Y = np.meshgrid(x, y)
    vals = smooth_field(x, y)
    vals[0, 6] = np.nan
    return MagneticMap.from_grid(
        x,
        y,
        vals,
        smoothing=0.5,
        heading_cos=10.0 + X,
        heading_sin=-3.0 * Y,
        fill="mask",
        units="pT",
        attrs={"survey": "unit test", "altitude_m": 0.3},
    )


@pytest.mark.parametrize("suffix", [".nc", ".csv", ".npz"])
def test_round_trip(tmp_path, suffix):
    m = rich_map()
    path = m.save(tmp_path / f"map{suffix}")
    back = MagneticMap.load(path)
    assert np.array_equal(back.x, m.x) and np.array_equal(back.y, m.y)
    assert np.array_equal(back.values, m.values)
    assert np.array_equal(back.heading_cos, m.heading_cos) and np.array_equal(back.heading_sin, m.heading_sin)
    assert np.array_equal(back.valid, m.valid) and not back.valid[0, 6]
    assert back.smoothing == 0.5 and back.units == "pT"
    p = np.array([[1.0, 0.0], [4.0, 1.5]])
    assert np.array_equal(back.value(p, heading=0.7), m.value(p, heading=0.7))
    assert back.attrs["source_file"] == str(path)
    if suffix != ".csv":
        assert back.attrs["survey"] == "unit test" and back.attrs["altitude_m"] == 0.3
    assert MagneticMap.load(path, smoothing=0.0).smoothing == 0.0


def test_netcdf_layout(tmp_path):
    m = rich_map()
    m.save(tmp_path / "m.nc")
    ds = xr.load_dataset(tmp_path / "m.nc")
    assert ds["anomaly"].dims == ("y", "x") and ds["heading_cos"].dims == ("y", "x")
    assert ds["x"].attrs["units"] == "m" and ds["anomaly"].attrs["units"] == "pT"
    assert np.isnan(ds["anomaly"].values[0, 6]) and ds["valid"].values[0, 6] == 0
    assert ds.attrs["smoothing"] == 0.5


def test_netcdf_descending_axis_and_other_variable_names(tmp_path):
    x = np.linspace(0.0, 4.0, 9)
    y = np.linspace(0.0, 3.0, 7)
    vals = smooth_field(x, y)
    ds = xr.Dataset({"z": (("y", "x"), vals[::-1])}, coords={"x": x, "y": y[::-1]})
    ds.to_netcdf(tmp_path / "gmt.nc")
    with pytest.raises(MapFileError, match=r"no variable 'anomaly'.*\['z'\]"):
        MagneticMap.load(tmp_path / "gmt.nc", variable="anomaly")
    for m in (MagneticMap.load(tmp_path / "gmt.nc", variable="z"), MagneticMap.load(tmp_path / "gmt.nc")):
        assert np.array_equal(m.y, y) and np.array_equal(m.values, vals) and m.units == "nT"


def test_netcdf_nan_needs_fill(tmp_path):
    x = np.linspace(0.0, 4.0, 9)
    vals = smooth_field(x, x)
    vals[3, 3] = np.nan
    xr.Dataset({"anomaly": (("y", "x"), vals)}, coords={"x": x, "y": x}).to_netcdf(tmp_path / "n.nc")
    with pytest.raises(MapNaNError, match="values: 1 of 81"):
        MagneticMap.load(tmp_path / "n.nc")
    assert MagneticMap.load(tmp_path / "n.nc", fill="mask").valid.sum() == 80


def test_csv_any_row_order_and_optional_heading(tmp_path):
    x = np.array([0.0, 1.0, 2.5, 3.0, 4.0])
    y = np.array([10.0, 10.5, 11.0, 12.0])
    vals = smooth_field(x, y)
    X, Y = np.meshgrid(x, y)
    rows = np.column_stack([X.ravel(), Y.ravel(), vals.ravel(), (2 * X).ravel(), (3 * Y).ravel()])
    rows = rows[np.random.default_rng(0).permutation(len(rows))]
    lines = ["X, Y ,Value,heading_cos,heading_sin"] + [",".join(repr(float(c)) for c in r) for r in rows]
    (tmp_path / "g.csv").write_text("\ufeff" + "\n".join(lines) + "\n\n", encoding="utf-8")
    m = MagneticMap.load(tmp_path / "g.csv")
    assert np.array_equal(m.x, x) and np.array_equal(m.y, y) and np.array_equal(m.values, vals)
    assert np.array_equal(m.heading_cos, 2 * X) and m.units == "nT" and m.smoothing == 0.0
    plain = ["x,y,value"] + [",".join(repr(float(c)) for c in r[:3]) for r in rows]
    (tmp_path / "p.csv").write_text("\n".join(plain))
    assert not MagneticMap.load(tmp_path / "p.csv").has_heading_model


def test_csv_that_is_not_a_full_grid(tmp_path):
    x = np.linspace(0.0, 4.0, 5)
    X, Y = np.meshgrid(x, x)
    rows = [f"{a!r},{b!r},1.0" for a, b in zip(X.ravel().tolist(), Y.ravel().tolist(), strict=True)]
    (tmp_path / "missing.csv").write_text("\n".join(["x,y,value", *rows[:-1]]))
    with pytest.raises(MapFileError, match=r"not a full grid.*1 missing.*magopt map build"):
        MagneticMap.load(tmp_path / "missing.csv")
    (tmp_path / "dup.csv").write_text("\n".join(["x,y,value", *rows[:-1], rows[0]]))
    with pytest.raises(MapFileError, match=r"1 node\(s\) repeated and 1 missing"):
        MagneticMap.load(tmp_path / "dup.csv")
    (tmp_path / "nan.csv").write_text("\n".join(["x,y,value", *rows[:-1], rows[-1].replace("1.0", "nan")]))
    with pytest.raises(MapNaNError, match="values: 1 of 25"):
        MagneticMap.load(tmp_path / "nan.csv")
    assert MagneticMap.load(tmp_path / "nan.csv", fill="mask").valid.sum() == 24


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("garbage.csv", bytes(range(256)) * 4, "cannot read CSV map"),
        ("nul.csv", b"x,y,value\n0,0\x00,1\n", "binary"),
        ("header.csv", b"a,b,c\n1,2,3\n", "lacks column 'x'"),
        ("fields.csv", b"x,y,value\n1,2\n", "line 2: expected 3 fields"),
        ("text.csv", b"x,y,value\n1,2,abc\n", "non-numeric"),
        ("empty.csv", b"", "empty"),
        ("text.nc", b"hello, I am not netCDF\n", "not a valid netCDF map file"),
        ("bad.npz", b"PK\x03\x04 broken", "not a valid NPZ map file"),
    ],
)
def test_unreadable_files(tmp_path, name, content, match):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(MapFileError, match=match):
        MagneticMap.load(tmp_path / name)


def test_truncated_netcdf(tmp_path):
    MAPS["lab"].save(tmp_path / "full.nc")
    data = (tmp_path / "full.nc").read_bytes()
    (tmp_path / "cut.nc").write_bytes(data[: len(data) // 2])
    with pytest.raises(MapFileError, match="not a valid netCDF map file"):
        MagneticMap.load(tmp_path / "cut.nc")


def test_file_errors(tmp_path):
    with pytest.raises(MapFileError, match="does not exist"):
        MagneticMap.load(tmp_path / "nope.nc")
    (tmp_path / "m.tif").write_bytes(b"II*\x00")
    with pytest.raises(MapFileError, match=r"unknown suffix '.tif'; use .nc, .csv, .npz"):
        MagneticMap.load(tmp_path / "m.tif")
    m = MAPS["lab"]
    with pytest.raises(MapFileError, match="unknown suffix"):
        m.save(tmp_path / "m.txt")
    with pytest.raises(MapFileError, match="does not exist"):
        m.save(tmp_path / "no" / "m.nc")
    np.savez(tmp_path / "partial.npz", x=m.x, y=m.y)
    with pytest.raises(MapFileError, match="no array 'values'"):
        MagneticMap.load(tmp_path / "partial.npz")
    xr.Dataset({"anomaly": (("a", "b"), np.zeros((4, 4)))}).to_netcdf(tmp_path / "nocoord.nc")
    with pytest.raises(MapFileError, match="cannot tell the horizontal axes"):
        MagneticMap.load(tmp_path / "nocoord.nc")
    with pytest.raises(MapFileError):
        MagneticMap.load(tmp_path)  # a folder


# ----------------------------------------------------------------------------- the compiled kernel
def test_cell_lookup_matches_binary_search_on_any_breakpoints():
    rng = np.random.default_rng(11)
    cases = {
        "uniform": np.linspace(-3.0, 3.0, 23),
        "fitpack_ends": np.concatenate([[0.0], np.arange(2.0, 20.0), [21.0]]),
        "uneven": np.cumsum(np.concatenate([[5.0e5], rng.uniform(100.0, 900.0, 60)])),
        "decimetre": np.round(np.arange(0.0, 6.05, 0.1), 10),
        # one cell a million times narrower than the rest: binary search
        "capped": np.array([0.0, 1.0, 1.000001, 2.0, 3.0, 4.0]),
        "capped_uneven": np.cumsum(np.concatenate([[0.0], rng.uniform(0.01, 50.0, 40)])),
    }
    for name, b in cases.items():
        tab = BicubicTable(b, b, np.zeros((b.size - 1, b.size - 1, 4, 4)), b, b, np.zeros((1, 1)))
        assert bool(tab.capped[0]) == name.startswith("capped")
        p = np.concatenate([rng.uniform(b[0], b[-1], 3000), b, np.nextafter(b, -np.inf), np.nextafter(b, np.inf)])
        p = p[(p >= b[0]) & (p <= b[-1])]
        expected = np.clip(np.searchsorted(b, p, side="right") - 1, 0, b.size - 2)
        got = np.array([locate(b, tab.x_lut, tab.inv_w[0], tab.capped[0], q) for q in p])
        assert np.array_equal(got, expected), name


def test_narrow_cell_rectilinear_map_matches_scipy():
    x = np.array([0.0, 1.0, 2.0, 2.0001, 3.0, 4.0, 5.0, 6.0])
    y = np.linspace(0.0, 3.0, 7)
    X, Y = np.meshgrid(x, y)
    vals = np.sin(X) * np.cos(Y) * 100.0
    m = MagneticMap.from_grid(x, y, vals)
    spl = RectBivariateSpline(x, y, vals.T, s=0)
    p = probe_points(m, np.random.default_rng(12))
    assert rel_err(m.value(p), spl.ev(p[:, 0], p[:, 1])) < 1e-9


def test_table_evaluate_is_usable_directly():
    m = MAPS["lab"]
    p = probe_points(m, np.random.default_rng(13), 50)
    v, g, h = m.table.evaluate(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), 0)
    assert np.array_equal(v, m.value(p)) and g.shape == (0, 2) and h.shape == (0, 2, 2)


def test_eval_point_is_callable_from_other_numba_kernels():
    import numba

    from magopt.maps._bicubic import eval_point

    @numba.njit
    def first_order_sum(arrays, pts):
        bx, by, lx, ly, iw, cp, coef = arrays
        out = np.empty((pts.shape[0], 6))
        for k in range(pts.shape[0]):
            out[k] = eval_point(bx, by, lx, ly, iw, cp, coef, pts[k, 0], pts[k, 1])
        return out

    m = MAPS["rectilinear"]
    p = probe_points(m, np.random.default_rng(14), 40)
    got = first_order_sum(m.table.arrays, p)
    v, g, h = m.derivatives(p)
    want = np.column_stack([v, g, h[:, 0, 0], h[:, 0, 1], h[:, 1, 1]])
    assert np.allclose(got, want, rtol=1e-13, atol=1e-12 * np.abs(want).max())
