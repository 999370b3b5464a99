"""The EER planner's compiled node steps against the numpy/scipy code they replace (issue 15).

Each kernel must give the numbers of what it replaced: bit for bit where it repeats the same
arithmetic (scipy's convolution, numpy's pairwise sum, the partition quartiles, the inside
test), and a look-ahead that shares map reads across the tree must search exactly as one that
reads every node on its own.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

import magopt as mo
from magopt.estimation.belief import ParticleBelief
from magopt.estimation.grid_belief import GridBelief, discrete_gaussian
from magopt.guidance.planners.eer import EERPlanner
from magopt.guidance.planners.eer._grid import (
    diffuse_units,
    gather_units,
    kernel_symmetric,
    occupied_box,
)
from magopt.guidance.planners.eer._model import EER_SCALE_FLOOR, info_statistics, lattice_squares
from magopt.guidance.planners.eer._paths import paths_feasible
from magopt.guidance.planners.eer.search import search


def _scipy_units(p, kx, ky, floor):
    pc = p
    for ax, ker in ((-1, kx), (-2, ky)):
        if ker.size > 1:
            pc = ndimage.convolve1d(pc, ker, axis=ax, mode="constant", cval=0.0)
    j, i, k = np.nonzero(np.transpose(pc, (1, 2, 0)) > floor * float(pc.max()))
    mass = pc[k, j, i]
    return pc, j, i, k, mass / mass.sum()


@pytest.mark.parametrize("var", [0.0, 0.0016, 0.3, 6.0])
@pytest.mark.parametrize("shape", [(1, 41, 41), (3, 17, 23), (2, 1, 9)])
def test_diffuse_units_is_scipy_to_the_bit(var, shape):
    rng = np.random.default_rng(int(var * 100) + shape[0])
    p = rng.random(shape) * (rng.random(shape) > 0.4)
    p[0, 0, 0] = 1.0  # some mass in any case
    kx, ky = discrete_gaussian(var), discrete_gaussian(1.7 * var)
    want = _scipy_units(p, kx, ky, 1e-6)
    pc, j, i, k, mass = diffuse_units(p, kx, ky, 1e-6)
    for w, g in zip(want, (pc, j, i, k, mass / mass.sum()), strict=True):
        np.testing.assert_array_equal(g, w)


def test_asymmetric_kernel_diffuses_by_scipy():
    # only symmetric kernels (discrete Gaussians) are compiled; another kernel goes through scipy
    k = np.array([0.2, 0.5, 0.3])
    assert not kernel_symmetric(k) and kernel_symmetric(discrete_gaussian(0.4))
    rng = np.random.default_rng(1)
    p = rng.random((2, 9, 12))
    want = _scipy_units(p, np.ones(1), np.ones(1), 0.0)
    pc, j, i, kk, mass = diffuse_units(p, np.ones(1), np.ones(1), 0.0)
    for w, g in zip(want, (pc, j, i, kk, mass / mass.sum()), strict=True):
        np.testing.assert_array_equal(g, w)
    lab = mo.maps.builtin("lab")
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5))
    pl = EERPlanner(prob, belief="grid", window=21)
    bel = ParticleBelief(np.column_stack([rng.normal(0.3, 0.3, 2000), rng.normal(1.2, 0.3, 2000),
                                          np.zeros(2000)]))
    node = pl._node(bel)
    setup = pl._setup(node, prob.goal_xy, bel)
    setup.kernels = (k, k)
    setup.kernel_sym = (False, False)
    pred = node.predict(setup)
    _, j, i, kk, mass = _scipy_units(node.p, k, k, setup.mass_floor)
    np.testing.assert_array_equal(pred.mass, mass)
    np.testing.assert_array_equal(pred.extra["j"], j)


def test_occupied_box_and_gather():
    p = np.zeros((2, 20, 30))
    p[1, 5, 7] = 1.0
    p[0, 12, 25] = 2.0
    assert occupied_box(p, 4) == (1, 17, 3, 30)
    assert occupied_box(np.zeros((1, 4, 5)), 4) == (0, 4, 0, 5)  # no mass: the whole window
    rng = np.random.default_rng(2)
    full = rng.random((5, 20 * 30 * 2))
    jj, ii, kk = rng.integers(0, 10, 50), rng.integers(0, 20, 50), rng.integers(0, 2, 50)
    want = full[:, ((jj + 3) * 30 + ii + 4) * 2 + kk]
    np.testing.assert_array_equal(gather_units(full, jj, ii, kk, 3, 4, 30, 2), want)


def _quartiles_by_partition(grads, cov, sigma):
    # the numpy formula the compiled selection replaced
    sq = lattice_squares(grads)
    n = grads.shape[0]
    q = cov[0, 0] * sq[0] + (cov[0, 1] + cov[1, 0]) * sq[1] + cov[1, 1] * sq[2]
    pos = np.array([0.25, 0.5, 0.75]) * (n - 1)
    k0 = np.floor(pos).astype(np.int64)
    k1 = np.minimum(k0 + 1, n - 1)
    part = np.partition(q, np.unique(np.concatenate([k0, k1])))
    e0 = 0.5 * np.log1p(np.maximum(part[k0] / float(sigma) ** 2, 0.0))
    e1 = 0.5 * np.log1p(np.maximum(part[k1] / float(sigma) ** 2, 0.0))
    a, b, c = e0 + (pos - k0) * (e1 - e0)
    return float(b), max(float(c - a), EER_SCALE_FLOOR)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 100, 2304])
def test_info_statistics_equal_the_partition_quartiles(n):
    rng = np.random.default_rng(n)
    for trial in range(20):
        g = rng.normal(0.0, 50.0, (n, 2)) * (rng.random((n, 1)) < 0.6)  # many ties at zero
        if trial % 2:
            g = np.round(g, -1)
        cov = np.array([[0.3, 0.05], [0.05, 0.2]]) * rng.uniform(0.01, 10.0)
        assert info_statistics(g, cov, 40.0, lattice_squares(g)) == _quartiles_by_partition(g, cov, 40.0)


def test_paths_feasible_is_the_problems_feasible():
    x = np.arange(0.0, 4.0001, 0.25)
    y = np.arange(0.0, 3.0001, 0.25)
    mask = np.ones((y.size, x.size), dtype=bool)
    mask[5:8, 9:12] = False
    masked = mo.MagneticMap.from_grid(x, y, np.add.outer(y, x), mask=mask)
    rng = np.random.default_rng(3)
    for m in (masked, mo.maps.builtin("lab")):
        (x0, x1), (y0, y1) = m.bounds
        prob = mo.GuidanceProblem(m, mo.Unicycle(), goal=(x0 + 0.3 * (x1 - x0), y0 + 0.3 * (y1 - y0)))
        st = np.stack([rng.uniform(x0 - 0.3, x1 + 0.3, (400, 4)), rng.uniform(y0 - 0.3, y1 + 0.3, (400, 4)),
                       np.zeros((400, 4))], axis=-1)
        st[:100, :, :2] = np.round(st[:100, :, :2] * 4.0) / 4.0  # on grid lines
        st[100:110, 2, 0] = np.nan
        st[110:200, 1:, :2] = st[110:200, :1, :2] * 0.3  # shorter excursions: some feasible
        want = prob.feasible(st)
        assert want.any() and not want.all()
        np.testing.assert_array_equal(paths_feasible(prob, st), want)
        # with terminal viability: random headings, the turning circle (R = 0.5 m) near the edges
        viab = prob.with_(turn_rate=0.5)
        st[:, :, 2] = rng.uniform(-np.pi, np.pi, (400, 4))
        want_v = viab.feasible(st)
        assert (want & ~want_v).any() and want_v.any()
        np.testing.assert_array_equal(paths_feasible(viab, st), want_v)
        goal = st[300, -1, :2]  # an override goal: its arrival makes the path viable
        if prob.feasible(st[300:301])[0]:
            assert paths_feasible(viab, st[300:301], goal)[0] and viab.feasible(st[300:301], goal)[0]


def _results_equal(a, b):
    assert a.value == b.value and a.action == b.action
    for f in ("q", "q1", "eer", "z", "obs", "goal", "paths"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert sorted(a.branches) == sorted(b.branches)
    for act, kids in a.branches.items():
        assert len(kids) == len(b.branches[act])
        for (wa, ra), (wb, rb) in zip(kids, b.branches[act], strict=True):
            assert wa == wb
            _results_equal(ra, rb)


@pytest.mark.parametrize(("belief", "heading_bins"), [("grid", None), ("grid", 4), ("particles", None)])
def test_shared_reads_search_exactly_as_reading_every_node(belief, heading_bins):
    lab = mo.maps.builtin("lab")
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), w_obs=1.5, horizon=6)
    rng = np.random.default_rng(4)
    n = 4000
    bel = ParticleBelief(np.column_stack([rng.normal(0.3, 0.3, n), rng.normal(1.2, 0.3, n), rng.normal(0.2, 0.3, n)]))
    pl = EERPlanner(prob, belief=belief, depth=3, heading_bins=heading_bins, window=31)
    src = GridBelief.from_particles(bel, pl.cell, pl.window, heading_bins=heading_bins) if belief == "grid" else bel
    out = []
    for share in (True, False):
        node = pl._node(src)
        setup = pl._setup(node, prob.goal_xy, src)
        assert setup.share_reads  # a look-ahead shares them by default
        setup.share_reads = share
        out.append((search(node, setup, 0, np.zeros(0), beam=pl.beam, root_beam=pl.root_beam, branches=pl.branches),
                    setup.nodes))
    assert out[0][1] == out[1][1] == pl.search_nodes
    _results_equal(out[0][0], out[1][0])
