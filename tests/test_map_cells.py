"""The shared cell helpers of magopt.maps._bicubic agree with MagneticMap.contains and MagneticMap.value."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from magopt import MagneticMap
from magopt.maps._bicubic import CellLookup, cell_value, eval_point, in_valid_cell, locate, locate_cells, value_point


def _reference_contains(m: MagneticMap, p: np.ndarray) -> np.ndarray:
    """The rule of MagneticMap.contains written with searchsorted: a grid-line point belongs to both cells."""
    x, y = m.x, m.y
    with np.errstate(invalid="ignore"):
        inside = (p[:, 0] >= x[0]) & (p[:, 0] <= x[-1]) & (p[:, 1] >= y[0]) & (p[:, 1] <= y[-1])
    idx = np.flatnonzero(inside)
    ixs = [np.clip(np.searchsorted(x, p[idx, 0], side=sd) - 1, 0, x.size - 2) for sd in ("left", "right")]
    iys = [np.clip(np.searchsorted(y, p[idx, 1], side=sd) - 1, 0, y.size - 2) for sd in ("left", "right")]
    cv = m.cell_valid
    inside[idx] = cv[iys[0], ixs[0]] | cv[iys[0], ixs[1]] | cv[iys[1], ixs[0]] | cv[iys[1], ixs[1]]
    return inside


def _maps() -> dict[str, MagneticMap]:
    rng = np.random.default_rng(3)
    x = np.linspace(-2.0, 3.0, 21)
    y = np.linspace(0.0, 4.0, 17)
    xr = np.cumsum(np.r_[0.0, rng.uniform(0.1, 0.9, 14)]) + 1000.0
    yr = np.cumsum(np.r_[0.0, rng.uniform(0.05, 0.6, 11)]) - 50.0
    out = {}
    for name, (ax, ay) in {"regular": (x, y), "rectilinear": (xr, yr)}.items():
        X, Y = np.meshgrid(ax, ay)
        v = 40.0 * np.sin(X) * np.cos(0.7 * Y) + 3.0 * X
        out[name] = MagneticMap.from_grid(ax, ay, v)
        mask = rng.uniform(size=v.shape) > 0.25
        mask[:3, :3] = True
        out[name + "-masked"] = MagneticMap.from_grid(ax, ay, v, mask=mask)
        holes = np.ones_like(mask)
        holes[5, 4] = holes[6, 9] = holes[0, -1] = holes[-1, 0] = False  # isolated masked nodes, corners
        out[name + "-holes"] = MagneticMap.from_grid(ax, ay, v, mask=holes)
    return out


MAPS = _maps()


def _points(m: MagneticMap, n: int = 3000) -> np.ndarray:
    rng = np.random.default_rng(7)
    x, y = m.x, m.y
    (x0, x1), (y0, y1) = m.bounds
    w, h = x1 - x0, y1 - y0
    rand = np.column_stack([rng.uniform(x0 - 0.1 * w, x1 + 0.1 * w, n), rng.uniform(y0 - 0.1 * h, y1 + 0.1 * h, n)])
    on_x = np.column_stack([rng.choice(x, n), rng.uniform(y0, y1, n)])  # on vertical grid lines
    on_y = np.column_stack([rng.uniform(x0, x1, n), rng.choice(y, n)])  # on horizontal grid lines
    X, Y = np.meshgrid(x, y)
    nodes = np.column_stack([X.ravel(), Y.ravel()])  # every node, corners and edges included
    odd = np.array([[np.nan, y0], [x0, np.nan], [x0 - 1e-12, y0], [x1 + 1e-12, y1], [x1, y1], [x0, y1]])
    return np.vstack([rand, on_x, on_y, nodes, odd])


@pytest.mark.parametrize("name", sorted(MAPS))
def test_in_valid_cell_is_contains(name):
    m = MAPS[name]
    p = _points(m)
    ref = _reference_contains(m, p)
    assert ref.any() and (not m.has_mask or not ref.all())
    np.testing.assert_array_equal(m.contains(p), ref)
    np.testing.assert_array_equal(m.cell_lookup.contains(p[:, 0], p[:, 1]), ref)
    arrs = m.cell_lookup.arrays
    one = np.array([in_valid_cell(*arrs, float(a), float(b)) for a, b in p])
    np.testing.assert_array_equal(one, ref)


@pytest.mark.parametrize("name", sorted(MAPS))
def test_value_point_and_eval_point_are_value(name):
    m = MAPS[name]
    p = _points(m)
    p = p[m.contains(p)]
    ref = m.value(p)
    arrs = m.table.arrays
    got = np.array([value_point(*arrs, float(a), float(b)) for a, b in p])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * max(1.0, float(np.abs(ref).max())))
    full = np.array([eval_point(*arrs, float(a), float(b))[0] for a, b in p])
    np.testing.assert_allclose(got, full, rtol=0, atol=1e-12 * max(1.0, float(np.abs(ref).max())))


def test_cell_value_is_the_cell_polynomial():
    rng = np.random.default_rng(0)
    coef = rng.normal(size=(3, 2, 4, 4))
    u, v = 0.3, 0.8
    c = coef[2, 1]
    want = sum(c[a, b] * u**a * v**b for a in range(4) for b in range(4))
    assert cell_value(coef, 2, 1, u, v) == pytest.approx(want)


@pytest.mark.parametrize("name", ["regular", "rectilinear"])
def test_locate_cells_is_locate(name):
    m = MAPS[name]
    t = m.table
    rng = np.random.default_rng(1)
    v = np.r_[rng.uniform(t.bx[0] - 1, t.bx[-1] + 1, 500), t.bx, m.x]
    got = locate_cells(t.bx, v)
    one = [locate(t.bx, t.x_lut, t.inv_w[0], t.capped[0], float(q)) for q in v]
    np.testing.assert_array_equal(got, one)
    assert np.all((t.bx[got] <= v) | (got == 0)) and np.all((v < t.bx[got + 1]) | (got == t.bx.size - 2))


def test_cell_valid_and_lookup_are_read_only_and_cached():
    m = MAPS["regular-holes"]
    cv = m.cell_valid
    assert cv.shape == (m.shape[0] - 1, m.shape[1] - 1) and cv.dtype == bool
    valid = m.valid
    np.testing.assert_array_equal(cv, valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:])
    with pytest.raises(ValueError):
        cv[0, 0] = False
    assert m.cell_lookup is m.cell_lookup and m.cell_lookup.masked
    assert not MAPS["regular"].cell_lookup.masked
    m2 = pickle.loads(pickle.dumps(m))
    np.testing.assert_array_equal(m2.contains(_points(m)), m.contains(_points(m)))
    with pytest.raises(ValueError, match="cell_valid must have shape"):
        CellLookup(m.x, m.y, cv[:-1])


@pytest.mark.parametrize("name", sorted(MAPS))
def test_cell_derivatives_is_eval_point(name):
    from magopt.maps._bicubic import cell_derivatives

    m = MAPS[name]
    t = m.table
    p = _points(m)
    p = p[m.contains(p)]
    for a, b in p[:50]:
        i = locate(t.bx, t.x_lut, t.inv_w[0], t.capped[0], float(a))
        j = locate(t.by, t.y_lut, t.inv_w[1], t.capped[1], float(b))
        ihx, ihy = 1.0 / (t.bx[i + 1] - t.bx[i]), 1.0 / (t.by[j + 1] - t.by[j])
        got = cell_derivatives(t.coef, i, j, (a - t.bx[i]) * ihx, (b - t.by[j]) * ihy, ihx, ihy)
        assert got == eval_point(*t.arrays, float(a), float(b))


def test_table_arrays_are_read_only_and_share_one_locate_specialisation():
    m = MAPS["regular"]
    t = m.table
    for arr in t.arrays:
        assert not arr.flags.writeable and arr.flags.c_contiguous
        with pytest.raises(ValueError):
            arr.flat[0] = 0
    # and so after a pickle round trip (a sweep's worker processes compile the same signatures)
    t2 = pickle.loads(pickle.dumps(t))
    assert all(not arr.flags.writeable for arr in t2.arrays)
    np.testing.assert_array_equal(t2.coef, t.coef)
    # the table's axes and the node grid's lookup arrays are the same numba types: one compiled locate serves both
    import numba

    c = m.cell_lookup
    assert numba.typeof(t.bx) == numba.typeof(c.x) and numba.typeof(t.x_lut) == numba.typeof(c.x_lut)
    assert numba.typeof(t.inv_w) == numba.typeof(c.inv_w) and numba.typeof(t.capped) == numba.typeof(c.capped)
