"""NLPPlanner's trust-region map windows (issue 15) and the disk cache of the compiled NLP."""

from __future__ import annotations

import dataclasses
import math
import shutil

import casadi as ca
import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError, SolverError
from magopt.guidance.planners.nlp import IpoptOptions, LocalField, NLPPlanner
from magopt.guidance.planners.nlp.options import DEFAULT_WINDOW_CELLS


def _random_poses(prob: mo.GuidanceProblem, n: int, seed: int, inset: float) -> np.ndarray:
    g = np.random.default_rng(seed)
    (xa, xb), (ya, yb) = prob.inner_bounds
    return np.column_stack([
        g.uniform(xa + inset, xb - inset, n), g.uniform(ya + inset, yb - inset, n), g.uniform(-3.0, 3.0, n)
    ])


# ----------------------------------------------------------------------------- the windowed field is exact


@pytest.mark.parametrize("name", ["lab", "gaussian", "field"])
@pytest.mark.parametrize("cells", [1, 2, 3, 4])
def test_windowed_field_equals_the_numpy_face_inside_its_window(name: str, cells: int) -> None:
    m = mo.maps.builtin(name)
    field = LocalField(m.table, cells=cells)
    assert field.shape == (cells, cells) and field.cells == cells
    xi = ca.SX.sym("xi", 2)
    P = ca.SX.sym("P", field.n_params)
    h = field.symbolic(xi, P)
    fn = ca.Function("h", [xi, P], [h, ca.gradient(h, xi), ca.hessian(h, xi)[0]])
    d_xi, d2_xi = field.derivatives(xi, P)  # the explicit derivative polynomials the NLP uses
    fd = ca.Function("d", [xi, P], [d_xi, d2_xi])
    g = np.random.default_rng(cells)
    x0, x1 = m.table.bx[0], m.table.bx[-1]
    y0, y1 = m.table.by[0], m.table.by[-1]
    centres = np.column_stack([g.uniform(x0, x1, 4), g.uniform(y0, y1, 4)])
    i0, j0 = field.centred(centres)
    boxes = field.box(i0, j0)
    first = np.stack([i0, j0], axis=1)
    scale = float(np.min(np.diff(m.table.bx))) / 5.0
    origin = centres[0] + 0.3
    many = field.parameters_many(first, origin, scale)
    for k, c in enumerate(centres):
        lo_x, hi_x, lo_y, hi_y = boxes[k]
        assert lo_x <= c[0] <= hi_x and lo_y <= c[1] <= hi_y  # the window holds its centre
        par = field.parameters(c, origin, scale, (int(i0[k]), int(j0[k])))
        np.testing.assert_array_equal(many[k], par)
        # points anywhere in the closed box, its corners included
        pts = np.column_stack([g.uniform(lo_x, hi_x, 30), g.uniform(lo_y, hi_y, 30)])
        pts = np.vstack([pts, [[lo_x, lo_y], [hi_x, hi_y], [lo_x, hi_y], [hi_x, lo_y]]])
        v, gr, H = m.table.evaluate(np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), 2)
        for q, p in enumerate(pts):
            val, grad, hess = fn((p - origin) / scale, par)
            assert float(val) == pytest.approx(v[q], rel=1e-12, abs=1e-9 * max(1.0, abs(v[q])))
            np.testing.assert_allclose(np.asarray(grad).ravel() / scale, gr[q], rtol=1e-9, atol=1e-8)
            np.testing.assert_allclose(np.asarray(hess) / scale**2, H[q], rtol=1e-9, atol=1e-6)
            d1, d2 = fd((p - origin) / scale, par)
            np.testing.assert_allclose(np.asarray(d1).ravel() / scale, gr[q], rtol=1e-9, atol=1e-8)
            np.testing.assert_allclose(np.asarray(d2) / scale**2, H[q], rtol=1e-9, atol=1e-6)


def test_centred_windows_hold_the_centre_cell_and_its_neighbours() -> None:
    m = mo.maps.builtin("lab")
    bx = m.table.bx
    f3 = LocalField(m.table, cells=3)
    f4 = LocalField(m.table, cells=4)
    c = np.array([[0.5 * (bx[10] + bx[11]), 1.1]])
    assert int(f3.centred(c)[0][0]) == 9  # cells 9, 10, 11
    low = np.array([[bx[10] + 0.1 * (bx[11] - bx[10]), 1.1]])
    high = np.array([[bx[10] + 0.9 * (bx[11] - bx[10]), 1.1]])
    assert int(f4.centred(low)[0][0]) == 8 and int(f4.centred(high)[0][0]) == 9  # the extra cell on the near side
    # shifted inside the map at its edges
    assert int(f3.centred(np.array([[bx[0] - 1.0, 1.1]]))[0][0]) == 0
    assert int(f3.centred(np.array([[bx[-1] + 1.0, 1.1]]))[0][0]) == bx.size - 1 - 3
    with pytest.raises(InvalidInputError, match="exactly one of reach and cells"):
        LocalField(m.table)
    with pytest.raises(InvalidInputError, match="exactly one of reach and cells"):
        LocalField(m.table, reach=0.5, cells=3)
    with pytest.raises(InvalidInputError, match="cells"):
        LocalField(m.table, cells=0)
    with pytest.raises(InvalidInputError, match="cells="):
        LocalField(m.table, reach=0.5).centred(c)


def test_window_boxes_bound_the_positions() -> None:
    prob = mo.Scenario.from_map("lab", horizon=10).problem()
    pl = NLPPlanner(prob)
    assert pl.window_cells == DEFAULT_WINDOW_CELLS
    pose = np.array([-0.1, 1.0, 0.3])
    om = np.linspace(-0.5, 0.5, 10)
    a = pl.nlp_arguments(pose, om)
    H = 10
    ell = prob.vehicle.step_length
    X = a["x0"][H:].reshape(3, H, order="F")
    (xa, xb), (ya, yb) = prob.inner_bounds
    lbx, ubx = a["lbx"], a["ubx"]
    # stages 1-5 reach at most 0.25 m, within 3 cells of 0.25 m: whole-reach windows, no window bound
    trust = pl._tr._trust
    assert trust.tolist() == [False] * 5 + [True] * 5
    for j in range(H):
        for ax, (lo, hi) in enumerate(((xa, xb), (ya, yb))):
            idx = H + 3 * j + ax
            assert lbx[idx] <= X[ax, j] <= ubx[idx]  # the start lies in its windows
            # inside the inner bounds, and a window's box is at most 3 cells (of at most 0.5 m) wide
            assert lbx[idx] >= (lo - pose[ax]) / ell - 1e-9 and ubx[idx] <= (hi - pose[ax]) / ell + 1e-9
            if trust[j]:
                assert (ubx[idx] - lbx[idx]) * ell <= 3 * 0.5 + 1e-9
            else:
                assert (ubx[idx] - lbx[idx]) * ell > 3.0  # the inner bounds
        assert np.isinf(lbx[H + 3 * j + 2]) and np.isinf(ubx[H + 3 * j + 2])  # headings free
    # at H = 5 every stage's reach fits: the NLP is the whole-reach one
    short = NLPPlanner(prob.with_(horizon=5))
    assert not short._tr.windowed and short.nlp["p"].numel() == NLPPlanner(prob.with_(horizon=5),
                                                                        window_cells=None).nlp["p"].numel()
    # the whole-reach windows put no bound on the positions but the map's
    b = NLPPlanner(prob, window_cells=None).nlp_arguments(pose, om)
    assert np.all(b["lbx"][H::3] == (xa - pose[0]) / ell + 1e-6 * max(1.0, abs((xa - pose[0]) / ell)))
    assert pl.nlp["p"].numel() < NLPPlanner(prob, window_cells=None).nlp["p"].numel()


# ----------------------------------------------------------------------------- recentring


def test_recentred_windows_give_the_whole_reach_plan() -> None:
    # 1-cell windows: the optimum of a cold solve lies outside the first windows, so windows move (rounds);
    # when no window bound is active at the end the plan is the whole-reach window's plan
    for name in ("gaussian", "lab"):
        # (the cost to go: measured there; with the route's extra term a 1-cell window can end in another local
        # optimum of the same cost)
        prob = mo.Scenario.from_map(name, horizon=8, goal_term="cost_to_go").problem()
        n = 0
        for pose in _random_poses(prob, 8, 5, inset=0.5):
            small = NLPPlanner(prob, window_cells=1).plan(pose)
            if small.info["window_rounds"] == 0 or small.info["window_active"]:
                continue
            whole = NLPPlanner(prob, window_cells=None).plan(pose)
            assert whole.info["window_rounds"] == 0 and not whole.info["window_active"]
            assert small.status is mo.PlanStatus.OPTIMAL
            np.testing.assert_allclose(small.omega, whole.omega, atol=1e-6)
            assert small.cost == pytest.approx(whole.cost, abs=1e-8)
            n += 1
        assert n >= 1, name


def test_a_solution_on_a_window_bound_without_rounds_is_acceptable() -> None:
    prob = mo.Scenario.from_map("gaussian", horizon=8).problem()
    pose = _random_poses(prob, 1, 5, inset=0.5)[0]
    moved = NLPPlanner(prob, window_cells=1).plan(pose)
    assert moved.info["window_rounds"] >= 1 and not moved.info["window_active"]
    stuck = NLPPlanner(prob, window_cells=1, window_rounds=0).plan(pose)
    assert stuck.info["window_rounds"] == 0 and stuck.info["window_active"]
    assert stuck.status is mo.PlanStatus.ACCEPTABLE
    assert stuck.cost >= moved.cost - 1e-9  # the first windows' optimum is a restricted one
    assert bool(np.all(prob.inside(stuck.states[1:, :2])))


@pytest.mark.parametrize("name", ["gaussian", "lab", "field"])
def test_windowed_plans_are_never_worse_than_their_start(name: str) -> None:
    # every built-in map, random states, cold and warm: never worse than the screened guess
    prob = mo.Scenario.from_map(name, horizon=10).problem()
    pl = NLPPlanner(prob)
    n = 0
    for pose in _random_poses(prob, 40, 9, inset=0.0):
        if not bool(prob.inside(pose[None, :2])[0]):
            continue
        pl.reset()
        for _ in range(2):  # a cold plan, then a warm one
            plan = pl.plan(pose)
            if not plan.status.success:
                break
            tol = 1e-9 * (1.0 + abs(plan.cost))
            assert plan.cost <= plan.info["seed_cost"] + tol, f"{name}: worse than the guess at {pose.tolist()}"
            assert plan.cost == pytest.approx(float(prob.horizon_cost(pose, plan.omega)[0][0]), rel=1e-12, abs=1e-12)
            pose = prob.vehicle.step(pose, plan.first)[0]
        n += 1
        if n == 8:
            break
    assert n == 8


def test_window_options() -> None:
    prob = mo.Scenario.from_map("lab", horizon=4).problem()
    assert NLPPlanner(prob, init="multistart").window_cells is None  # "auto": far starts, whole reach
    assert NLPPlanner(prob, init="dp").window_cells == DEFAULT_WINDOW_CELLS
    assert NLPPlanner(prob, init="multistart", window_cells=2).window_cells == 2
    assert NLPPlanner(prob, backend="mx").plan(np.array([-2.0, 0.5, 0.0])).info["window_rounds"] == 0
    with pytest.raises(InvalidInputError, match="window_cells"):
        NLPPlanner(prob, window_cells=0)
    with pytest.raises(InvalidInputError, match="window_cells"):
        NLPPlanner(prob, window_cells="small")
    with pytest.raises(InvalidInputError, match="window_rounds"):
        NLPPlanner(prob, window_rounds=-1)
    with pytest.raises(InvalidInputError, match="kink_iter"):
        NLPPlanner(prob, kink_iter=0)


def test_warm_solves_that_cycle_are_pinned_early() -> None:
    # a lab mission that crosses kinks of the spline: the early pin (kink_iter) cuts the iterations of the
    # warm plans that cycle, and leaves the plans' costs as they were (no warm plan falls back)
    sc = mo.Scenario.from_map("lab", w_obs=1.5, horizon=20, goal_term="cost_to_go")  # (the mission it was seen on)
    prob = sc.problem()
    early, late = NLPPlanner(prob), NLPPlanner(prob, kink_iter=10_000)
    pose = sc.start_pose
    it_early = it_late = 0
    c_early = c_late = 0.0
    for k in range(12):
        a, b = early.plan(pose), late.plan(pose)
        assert a.status.success and b.status.success
        if k > 0:
            it_early += a.info["iterations"]
            it_late += b.info["iterations"]
            c_early += a.cost
            c_late += b.cost
        pose = prob.vehicle.step(pose, b.first)[0]
    assert it_early < it_late
    # not worse beyond the solver's convergence (measured: 4e-6 relative over the 11 warm plans since the
    # arrival weights' fmin/fmax joined the objective, within 1e-6 before)
    assert c_early <= c_late + 1e-5 * (1.0 + abs(c_late))


# ----------------------------------------------------------------------------- compiled NLP, disk cache


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")
def test_compiled_nlp_is_cached_on_disk(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    prob = mo.GuidanceProblem(mo.maps.builtin("lab"), mo.Unicycle(), goal=(2.0, 2.5), horizon=3, w_obs=1.5)
    opts = IpoptOptions(jit=True, jit_cache=tmp_path / "cache")
    first = NLPPlanner(prob, ipopt=opts)
    assert first._tr.jit_compiled
    libs = list((tmp_path / "cache").glob("nlp_*.so"))
    assert len(libs) == 1
    second = NLPPlanner(prob, ipopt=opts)
    assert not second._tr.jit_compiled and second._tr.library() == libs[0]
    plain = NLPPlanner(prob)
    pose = np.array([-2.0, 0.5, 0.0])
    for _ in range(3):
        a, b = plain.plan(pose), second.plan(pose)
        assert a.info["iterations"] == b.info["iterations"]
        np.testing.assert_allclose(b.omega, a.omega, rtol=0, atol=1e-9)
        pose = prob.vehicle.step(pose, a.first)[0]
    # another NLP (horizon) is another library; the environment picks the default folder
    monkeypatch.setenv("MAGOPT_CACHE_DIR", str(tmp_path / "env"))
    NLPPlanner(prob.with_(horizon=2), ipopt=IpoptOptions(jit=True))
    assert len(list((tmp_path / "env" / "nlp").glob("nlp_*.so"))) == 1
    # a compile that fails is an error naming the compiler's complaint, not a half-written cache entry
    with pytest.raises(SolverError, match="compiling the NLP failed"):
        NLPPlanner(prob.with_(horizon=4), ipopt=IpoptOptions(jit=True, jit_cache=tmp_path / "bad",
                                                             jit_flags=("-fno-such-flag-xyz",)))
    assert list((tmp_path / "bad").glob("*.so")) == []
    with pytest.raises(InvalidInputError, match="jit_cache"):
        IpoptOptions(jit=True, jit_cache=3)  # type: ignore[arg-type]
    assert "jit" not in IpoptOptions(jit=True).casadi_options()
    assert math.isfinite(first._tr.jit_seconds)


# ----------------------------------------------------------------------------- per-call work, batched


@pytest.mark.parametrize("name", ["lab", "field"])
def test_whole_reach_parameters_in_one_block_equal_the_per_stage_ones(name: str) -> None:
    """The context's whole-reach block is, bit for bit, what each stage's ``LocalField.parameters`` gives."""
    sc = mo.Scenario.from_map(name, horizon=10)
    prob = sc.problem()
    tr = NLPPlanner(prob)._tr
    rows = tr._reach_rows
    assert rows.size > 0
    ell = prob.vehicle.step_length
    for pose in _random_poses(prob, 12, 5, 0.0):
        o = pose[:2]
        want = np.concatenate([tr.fields[k].parameters(o, o, ell) for k in rows])
        for _ in range(2):  # built, then from the cached template
            got = tr._reach_parameters(o)
            np.testing.assert_array_equal(got, want)
        got[:] = np.nan  # the caller's copy: the template is untouched
        np.testing.assert_array_equal(tr._reach_parameters(o), want)


def test_warm_plans_score_solution_and_guesses_in_one_call_as_one_by_one() -> None:
    """``costed`` on a batch gives each row the cost, terms and states a single-row call gives."""
    from magopt.guidance.planners.nlp._candidates import cheapest, costed

    prob = mo.Scenario.from_map("lab", horizon=10).problem()
    pose = np.array([-2.0, 0.5, 0.3])
    rng = np.random.default_rng(1)
    om = rng.uniform(-0.6, 0.6, (6, 10))
    om[3] = 0.0
    batch = costed(prob, pose, om, prob.goal_xy, ["nlp"] + ["guess"] * 5)
    for k, c in enumerate(batch):
        one = costed(prob, pose, om[k][None], prob.goal_xy, "x")[0]
        np.testing.assert_array_equal(c.states, one.states)
        assert c.cost == pytest.approx(one.cost, rel=1e-13, abs=1e-13)
        assert c.terms.keys() == one.terms.keys()
    assert [c.source for c in batch] == ["nlp"] + ["guess"] * 5
    best = cheapest(batch)
    assert best.cost == min(c.cost for c in batch)
    # a batch with nothing feasible: the first
    far = costed(prob, pose, np.full((2, 10), 0.0), np.asarray(prob.goal_xy), "guess")
    off = [dataclasses.replace(c, cost=math.inf) for c in far]
    assert cheapest(off) is off[0]
