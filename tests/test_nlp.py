"""NLPPlanner: exact transcription, DP-seeded refinement, failures as statuses, warm starts, contract."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import magopt as mo
from magopt.errors import InvalidInputError
from magopt.guidance.objectives import METRICS
from magopt.guidance.planners import build_planner
from magopt.guidance.planners.dp import DPPlanner
from magopt.guidance.planners.nlp import (
    SUCCESS_STATUSES,
    IpoptOptions,
    LocalField,
    NLPPlanner,
    check_derivatives,
)
from magopt.maps.sources import gaussian_source
from magopt.testing import check_planner, default_problem

START = np.array([-2.0, 0.5, 0.0])


@pytest.fixture(scope="module")
def lab() -> mo.MagneticMap:
    return mo.maps.builtin("lab")


@pytest.fixture(scope="module")
def lab5(lab: mo.MagneticMap) -> mo.GuidanceProblem:
    return mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), horizon=5)


@pytest.fixture(scope="module")
def lab_nlp(lab5: mo.GuidanceProblem) -> NLPPlanner:
    return NLPPlanner(lab5)


def _random_poses(prob: mo.GuidanceProblem, n: int, seed: int, inset: float = 0.0) -> np.ndarray:
    g = np.random.default_rng(seed)
    (xa, xb), (ya, yb) = prob.inner_bounds
    return np.column_stack([
        g.uniform(xa + inset, xb - inset, n), g.uniform(ya + inset, yb - inset, n), g.uniform(-np.pi, np.pi, n)
    ])


def _objective(pl: NLPPlanner) -> ca.Function:
    nlp = pl.nlp
    return ca.Function("f", [nlp["x"], nlp["p"]], [nlp["f"]])


# ----------------------------------------------------------------------------- the transcription is exact


def test_local_field_equals_table(lab: mo.MagneticMap) -> None:
    field = LocalField(lab.table, reach=0.4)
    centre = np.array([0.3, 1.1])
    origin = np.array([0.2, 1.0])
    scale = 0.05
    xi = ca.SX.sym("xi", 2)
    P = ca.SX.sym("P", field.n_params)
    h = field.symbolic(xi, P)
    fn = ca.Function("h", [xi, P], [h, ca.gradient(h, xi), ca.hessian(h, xi)[0]])
    par = field.parameters(centre, origin, scale)
    pts = centre + np.random.default_rng(0).uniform(-0.4, 0.4, (50, 2))
    v, g, H = lab.table.evaluate(np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), 2)
    for k, p in enumerate(pts):
        val, grad, hess = fn((p - origin) / scale, par)
        assert float(val) == pytest.approx(v[k], rel=1e-12, abs=1e-9)
        np.testing.assert_allclose(np.asarray(grad).ravel() / scale, g[k], rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(np.asarray(hess) / scale**2, H[k], rtol=1e-10, atol=1e-6)


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("normalize", [True, False])
def test_nlp_objective_equals_numpy_cost(lab5: mo.GuidanceProblem, metric: str, normalize: bool) -> None:
    prob = lab5.with_(metric=metric, normalize=normalize, horizon=4)
    pl = NLPPlanner(prob)
    f = _objective(pl)
    rng = np.random.default_rng(1)
    for pose in _random_poses(prob, 6, 2, inset=0.3):
        om = rng.uniform(-math.pi / 4, math.pi / 4, prob.horizon)
        ref = float(prob.horizon_cost(pose, om)[0][0])
        a = pl.nlp_arguments(pose, om)
        assert float(f(a["x0"], a["p"])) == pytest.approx(ref, rel=1e-9, abs=1e-9)


def test_nlp_backends_agree_far_from_origin() -> None:
    # an airborne-like grid: 200 m cells, origin 5e5 m east, 4e6 m north; the MX reference agrees with SX
    x = 5e5 + np.arange(0.0, 6001.0, 200.0)
    y = 4e6 + np.arange(0.0, 5001.0, 200.0)
    m = mo.MagneticMap.from_grid(x, y, gaussian_source(x, y, amplitude=300.0, center=(5e5 + 3300, 4e6 + 2400),
                                                       width=900.0))
    veh = mo.Unicycle(speed=40.0, dt=1.0, sigma_xy=8.0)
    prob = mo.GuidanceProblem(m, veh, goal=(5e5 + 5000, 4e6 + 4000), horizon=6, sigma=5.0)
    pose = np.array([5e5 + 1200.0, 4e6 + 1500.0, 0.4])
    om = np.linspace(-0.3, 0.5, 6)
    ref = float(prob.horizon_cost(pose, om)[0][0])
    for backend in ("sx", "mx"):
        pl = NLPPlanner(prob, backend=backend)
        a = pl.nlp_arguments(pose, om)
        assert float(_objective(pl)(a["x0"], a["p"])) == pytest.approx(ref, rel=1e-9, abs=1e-9)
    plan = NLPPlanner(prob).plan(pose)
    assert plan.status.success
    assert bool(np.all(prob.inside(plan.states[1:, :2])))


def test_scale_and_origin_do_not_change_the_plan(lab5: mo.GuidanceProblem) -> None:
    # the same mission on the lab map scaled x400 and moved far away: the same yaw rates
    lab = lab5.map
    s, ox, oy = 400.0, 3.0e5, 5.2e6
    big = mo.MagneticMap.from_grid(ox + s * lab.x, oy + s * lab.y, lab.values)
    veh = mo.Unicycle(speed=0.05 * s, dt=1.0, sigma_xy=0.01 * s)
    prob = mo.GuidanceProblem(big, veh, goal=(ox + 2.0 * s, oy + 2.5 * s), horizon=5)
    small = NLPPlanner(lab5.with_(map=mo.MagneticMap.from_grid(lab.x, lab.y, lab.values))).plan(START)
    plan = NLPPlanner(prob).plan(np.array([ox + s * START[0], oy + s * START[1], START[2]]))
    assert plan.status.success and small.status.success
    np.testing.assert_allclose(plan.omega, small.omega, atol=1e-5)
    assert plan.cost == pytest.approx(small.cost, abs=1e-6)


def test_ipopt_derivative_checker_finds_no_errors(lab5: mo.GuidanceProblem) -> None:
    for metric in ("neg_logdet", "fisher"):
        pl = NLPPlanner(lab5.with_(metric=metric))
        for pose in _random_poses(lab5, 3, 4, inset=0.3):
            for order in ("first-order", "second-order"):
                res = check_derivatives(pl, pose, order=order)
                assert res.ok, f"{metric} {order} at {pose}: {res.errors} error(s)"
                assert "derivative checker" in res.output
    with pytest.raises(InvalidInputError, match="hessian='exact'"):
        check_derivatives(NLPPlanner(lab5, ipopt=IpoptOptions(hessian="limited-memory")), START)


# ----------------------------------------------------------------------------- DP-seeded refinement


def test_dp_seeded_nlp_never_worse_than_dp(lab5: mo.GuidanceProblem) -> None:
    dp = DPPlanner(lab5)
    nlp = NLPPlanner(lab5, init="dp")
    poses = _random_poses(lab5, 160, 7)
    n = better = 0
    for pose in poses:
        ref = dp.plan(pose)
        if ref.status is not mo.PlanStatus.OPTIMAL:
            continue  # not a feasible state: no sequence keeps the margin
        plan = nlp.plan(pose)
        c_dp = float(lab5.horizon_cost(pose, ref.omega)[0][0])
        c_nlp = float(lab5.horizon_cost(pose, plan.omega)[0][0])
        assert c_nlp <= c_dp + 1e-9 * (1.0 + abs(c_dp)), f"NLP worse than its DP seed at {pose.tolist()}"
        assert plan.cost == pytest.approx(c_nlp, rel=1e-12, abs=1e-12)
        better += c_nlp < c_dp - 1e-6
        n += 1
        if n == 100:
            break
    assert n == 100
    # the continuous yaw rates are a real refinement, not the seed handed back
    assert better >= 80


def _mission_problem(name: str, horizon: int) -> mo.GuidanceProblem:
    if name == "rough":
        from _rough import rough_map, rough_mission

        m = rough_map()
        return mo.Scenario.from_map(m, start=rough_mission()[0], goal=rough_mission()[1], horizon=horizon).problem()
    return mo.Scenario.from_map(name, horizon=horizon).problem()


@pytest.mark.parametrize("name", ["gaussian", "lab", "field", "rough"])
def test_dp_seeded_nlp_returns_the_better_of_seed_and_solution(name: str) -> None:
    # at H = 8 the seed is the exact DP over the whole horizon: the plan is never worse than DP on any state
    prob = _mission_problem(name, 8)
    dp = DPPlanner(prob)
    nlp = NLPPlanner(prob, init="dp")
    assert nlp.dp_horizon == 8
    n = 0
    for pose in _random_poses(prob, 60, 11):
        if not bool(prob.inside(pose[None, :2])[0]):
            continue
        ref = dp.plan(pose)
        if not math.isfinite(ref.cost):
            continue
        plan = nlp.plan(pose)
        tol = 1e-9 * (1.0 + abs(ref.cost))
        assert plan.cost <= plan.info["seed_cost"] + tol, f"{name}: NLP worse than its seed at {pose.tolist()}"
        assert plan.cost <= ref.cost + tol, f"{name}: NLP worse than DP at {pose.tolist()}"
        assert plan.cost == pytest.approx(float(prob.horizon_cost(pose, plan.omega)[0][0]), rel=1e-12, abs=1e-12)
        n += 1
        if n == 6:
            break
    assert n == 6


# ----------------------------------------------------------------------------- failures are statuses


def test_infeasible_problem_gives_a_fallback_not_an_exception(lab5: mo.GuidanceProblem) -> None:
    (_, x1), (y0, y1) = lab5.inner_bounds
    out = np.array([x1 + 0.02, 0.5 * (y0 + y1), 0.0])  # past the margin, heading out: the next position is too
    for init in ("shift", "dp", "multistart"):
        plan = NLPPlanner(lab5, init=init).plan(out)
        assert plan.status in (mo.PlanStatus.INFEASIBLE, mo.PlanStatus.FALLBACK)
        assert not plan.success
        assert plan.info["ipopt_status"] not in SUCCESS_STATUSES
        assert plan.info["source"] != "nlp"
        assert bool(np.all(lab5.map.contains(plan.states[:, :2])))
        # the controls are the DP planner's turn-back plan
        assert np.all(np.abs(plan.omega) <= np.deg2rad(45) + 1e-12)


def test_iteration_limit_falls_back_and_drops_the_warm_start(lab5: mo.GuidanceProblem) -> None:
    pl = NLPPlanner(lab5, ipopt=IpoptOptions(max_iter=1), kink_rounds=0, max_failures=2)
    pose = START
    infos = []
    for _ in range(4):
        plan = pl.plan(pose)
        assert plan.status is mo.PlanStatus.FALLBACK
        assert plan.info["ipopt_status"] == "Maximum_Iterations_Exceeded"
        assert math.isfinite(plan.cost) and bool(np.all(lab5.inside(plan.states[1:, :2])))
        infos.append(plan.info)
        pose = lab5.vehicle.step(pose, plan.first)[0]
    # the cheapest of the screened guess (goal pursuit, constant turns), the shifted plan and DP
    assert infos[0]["source"] in ("guess", "dp") and infos[1]["source"] in ("guess", "shift", "dp")
    assert [i["failures"] for i in infos] == [1, 2, 3, 4]
    assert not any(i["warm"] for i in infos)
    # DP-seeded: the fallback is the DP plan itself
    dp_plan = DPPlanner(lab5).plan(START)
    fb = NLPPlanner(lab5, init="dp", ipopt=IpoptOptions(max_iter=1), kink_rounds=0).plan(START)
    assert fb.status is mo.PlanStatus.FALLBACK and fb.info["source"] == "dp_seed"
    np.testing.assert_array_equal(fb.omega, dp_plan.omega)


def test_warm_start_is_used_and_dropped_after_failures(lab5: mo.GuidanceProblem) -> None:
    pl = NLPPlanner(lab5, max_failures=2)
    pose = START
    warm = []
    for _ in range(4):
        plan = pl.plan(pose)
        assert plan.status.success
        warm.append(plan.info["warm"])
        pose = lab5.vehicle.step(pose, plan.first)[0]
    assert warm == [False, True, True, True]
    pl.reset()
    assert not pl.plan(pose).info["warm"]


def test_warm_start_after_a_change_of_goal_converges(lab5: mo.GuidanceProblem) -> None:
    # a goal override is a parameter of the NLP with the cost to go; the route's field is built into it
    lab5 = lab5.with_(goal_term="cost_to_go")
    pl = NLPPlanner(lab5)
    pose = START
    for _ in range(5):
        plan = pl.plan(pose)
        pose = lab5.vehicle.step(pose, plan.first)[0]
    shifted = np.concatenate([plan.omega[1:], plan.omega[-1:]])
    new_goal = np.array([-2.5, -0.5])  # behind the vehicle
    plan = pl.plan(pose, goal=new_goal)
    assert plan.info["warm"] and plan.status.success
    assert plan.info["ipopt_status"] in SUCCESS_STATUSES
    # the warm start was the old plan shifted; the solution improves on it for the new goal
    c_shift = float(lab5.horizon_cost(pose, shifted, goal=new_goal)[0][0])
    assert plan.cost < c_shift - 0.5
    assert plan.cost < float(lab5.horizon_cost(pose, np.zeros(lab5.horizon), goal=new_goal)[0][0])
    # and keeps converging on the following steps
    for _ in range(3):
        pose = lab5.vehicle.step(pose, plan.first)[0]
        plan = pl.plan(pose, goal=new_goal)
        assert plan.status.success and plan.info["warm"]


def test_kinks_at_cell_edges_are_pinned(lab: mo.MagneticMap) -> None:
    # the cost has a kink across every cell edge (the spline's second derivatives are only C^0):
    # where the optimum sits on one IPOPT cycles; pinning the coordinate to the edge solves it
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), horizon=10, goal_term="progress")
    pose = np.array([0.041, 1.025, 1.59])
    plain = NLPPlanner(prob, kink_rounds=0, ipopt=IpoptOptions(max_iter=150)).plan(pose)
    assert plain.status is mo.PlanStatus.FALLBACK
    assert plain.info["ipopt_status"] == "Maximum_Iterations_Exceeded"
    plan = NLPPlanner(prob).plan(pose)
    assert plan.status is mo.PlanStatus.ACCEPTABLE and plan.info["pinned"] >= 1
    assert plan.cost < plain.cost
    edges = np.concatenate([
        np.abs(plan.states[1:, 0, None] - lab.table.bx[None, :]).ravel(),
        np.abs(plan.states[1:, 1, None] - lab.table.by[None, :]).ravel(),
    ])
    assert float(np.min(edges)) < 1e-6  # a predicted position lies on a cell edge


# ----------------------------------------------------------------------------- bounds, options, quiet


def test_rate_and_rate_change_bounds(lab5: mo.GuidanceProblem) -> None:
    pl = NLPPlanner(lab5, max_rate_deg=30.0, max_rate_change_deg=10.0)
    pose = START
    prev = None
    tol = 1e-7
    for _ in range(4):
        plan = pl.plan(pose)
        assert plan.status.success
        assert np.all(np.abs(plan.omega) <= math.radians(30.0) + tol)
        steps = np.diff(plan.omega if prev is None else np.concatenate([[prev], plan.omega]))
        assert np.all(np.abs(steps) <= math.radians(10.0) + tol)
        prev = plan.first
        pose = lab5.vehicle.step(pose, plan.first)[0]
    # without the change bound the first plan turns harder
    assert np.max(np.abs(np.diff(NLPPlanner(lab5).plan(START).omega))) > math.radians(10.0)


def test_default_rate_bound_is_45_deg_per_step(lab: mo.MagneticMap) -> None:
    prob = mo.GuidanceProblem(lab, mo.Unicycle(speed=0.025, dt=2.0), goal=(2.0, 2.5), horizon=4)
    pl = NLPPlanner(prob)
    assert pl.max_rate_deg == pytest.approx(22.5)
    assert pl.dp_actions_deg == pytest.approx((-22.5, -11.0, 0.0, 11.0, 22.5))
    plan = pl.plan(START)
    # (IPOPT's solution may lie up to its bound relaxation, 1e-8 relative, outside its box)
    assert np.all(np.abs(plan.omega) * prob.vehicle.dt <= math.radians(45) * (1 + 1e-7))


def test_build_planner_passes_the_largest_action(lab5: mo.GuidanceProblem) -> None:
    pl = build_planner("nlp", lab5, actions_deg=[-30, 0, 20])
    assert isinstance(pl, NLPPlanner) and pl.max_rate_deg == 30.0
    assert build_planner("nlp", lab5, init="dp").init == "dp"


def test_options_are_validated(lab5: mo.GuidanceProblem) -> None:
    with pytest.raises(InvalidInputError, match="init"):
        NLPPlanner(lab5, init="warm")
    with pytest.raises(InvalidInputError, match="backend"):
        NLPPlanner(lab5, backend="jit")
    with pytest.raises(InvalidInputError, match="exceed max_rate_deg"):
        NLPPlanner(lab5, max_rate_deg=20.0, dp_actions_deg=[-45, 0, 45])
    with pytest.raises(InvalidInputError, match="hessian"):
        IpoptOptions(hessian="bfgs")
    with pytest.raises(InvalidInputError, match="max_iter"):
        IpoptOptions(max_iter=-1)
    with pytest.raises(InvalidInputError, match=r"without 'ipopt\.'"):
        IpoptOptions(extra={"ipopt.tol": 1e-3})
    with pytest.raises(InvalidInputError, match="ipopt must be an IpoptOptions"):
        NLPPlanner(lab5, ipopt={"max_iter": 3})  # type: ignore[arg-type]
    opts = IpoptOptions(extra={"mu_strategy": "adaptive"}).casadi_options(warm=True)
    assert opts["ipopt.mu_strategy"] == "adaptive" and opts["ipopt.warm_start_init_point"] == "yes"
    assert opts["ipopt.print_level"] == 0 and opts["ipopt.sb"] == "yes" and opts["print_time"] is False
    assert hash(IpoptOptions()) == hash(IpoptOptions())


def test_planning_prints_nothing(lab_nlp: NLPPlanner, capfd: pytest.CaptureFixture[str]) -> None:
    lab_nlp.reset()
    lab_nlp.plan(START)
    lab_nlp.plan(START + np.array([0.05, 0.0, 0.1]))
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_limited_memory_hessian_solves(lab5: mo.GuidanceProblem, lab_nlp: NLPPlanner) -> None:
    lab_nlp.reset()
    exact = lab_nlp.plan(START)
    lbfgs = NLPPlanner(lab5, ipopt=IpoptOptions(hessian="limited-memory")).plan(START)
    assert lbfgs.status.success and lbfgs.info["hessian"] == "limited-memory"
    assert lbfgs.cost == pytest.approx(exact.cost, abs=1e-4)


def test_multistart_is_at_least_as_good_as_each_start(lab5: mo.GuidanceProblem) -> None:
    ms = NLPPlanner(lab5, init="multistart")
    plan = ms.plan(START)
    assert plan.status.success and plan.info["solves"] == 5
    for a in ms.multistart_actions_deg:
        c = float(lab5.horizon_cost(START, np.full(lab5.horizon, math.radians(a)))[0][0])
        assert plan.cost <= c + 1e-12


# ----------------------------------------------------------------------------- contract and closed loop


@pytest.mark.parametrize("init", ["shift", "dp", "multistart"])
def test_check_planner(init: str) -> None:
    report = check_planner(lambda p: NLPPlanner(p, init=init))
    assert report.ok, report.failures


def test_check_planner_mx_backend() -> None:
    report = check_planner(lambda p: NLPPlanner(p, backend="mx"), default_problem(horizon=3))
    assert report.ok, report.failures


def test_closed_loop_records_every_status(lab5: mo.GuidanceProblem, lab: mo.MagneticMap) -> None:
    from magopt.estimation.particle_filter import ParticleFilter
    from magopt.sim.closed_loop import simulate

    pl = NLPPlanner(lab5)
    run = simulate(lab5, pl, ParticleFilter(lab, lab5.vehicle, n=200, sigma=100.0), start=START, steps=15,
                          rng=3)
    assert len(run.status) == run.steps == 15
    assert all(s in {st.value for st in mo.PlanStatus} for s in run.status)
    assert run.summary()["planner_failures"] == sum(s not in ("optimal", "acceptable") for s in run.status)
    assert run.summary()["planner_failures"] == 0


def test_bench_smoke(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from magopt.experiments.bench import BenchConfig, run_bench
    from magopt.experiments.bench_report import crossover as _crossover

    cfg = BenchConfig(maps=("lab",), horizons=(3, 5), methods=("dp-full", "nlp-shift"), open_loop_states=3,
                      closed_loop_horizons=(3,), seeds=2, particles=50, max_steps=4)
    res = run_bench(cfg, out=tmp_path, progress=False)
    assert {f.name for f in res.files} == {"dp_vs_nlp.md", "dp_vs_nlp.csv", "dp_vs_nlp_time.png"}
    assert all(f.exists() for f in res.files)
    rows = {(r["horizon"], r["method"]): r for r in res.rows}
    assert set(rows) == {(3, "dp-full"), (3, "nlp-shift"), (5, "dp-full"), (5, "nlp-shift")}
    assert rows[(3, "nlp-shift")]["seeds"] == 2 and math.isnan(rows[(5, "nlp-shift")]["mean_cov_trace"])
    assert rows[(5, "dp-full")]["open_failure_rate"] == 0.0
    assert "| lab | 3 | nlp-shift |" in (tmp_path / "dp_vs_nlp.md").read_text()
    fake = [{"map": "m", "horizon": h, "method": k, "open_median_ms": v}
            for h, k, v in ((3, "dp-full", 1.0), (5, "dp-full", 100.0), (3, "nlp-shift", 10.0), (5, "nlp-shift", 10.0))]
    assert _crossover(fake, "m") == pytest.approx(4.0)  # log-linear: 1 -> 100 ms crosses 10 ms half-way
    with pytest.raises(InvalidInputError, match="unknown benchmark methods"):
        BenchConfig(methods=("dp-fast",))


@pytest.mark.skipif(__import__("shutil").which("gcc") is None and __import__("shutil").which("cc") is None,
                    reason="no C compiler for CasADi's jit")
def test_jit_compiled_solver_gives_the_same_plans(lab: mo.MagneticMap, tmp_path) -> None:  # type: ignore[no-untyped-def]
    # a short horizon keeps the compile to seconds; the functions are the same, so are the iterates
    prob = mo.GuidanceProblem(lab, mo.Unicycle(), goal=(2.0, 2.5), horizon=3, w_obs=1.5)
    plain = NLPPlanner(prob, init="shift")
    jit = NLPPlanner(prob, init="shift", ipopt=IpoptOptions(jit=True, jit_cache=tmp_path))
    assert "jit" not in IpoptOptions(jit=True).casadi_options()  # the planner compiles and loads the library
    pose = START.copy()
    for _ in range(3):  # cold, then warm starts
        a, b = plain.plan(pose), jit.plan(pose)
        assert a.info["iterations"] == b.info["iterations"] and a.info["warm"] == b.info["warm"]
        np.testing.assert_allclose(b.omega, a.omega, rtol=0, atol=1e-9)
        assert b.cost == pytest.approx(a.cost, abs=1e-9)
        pose = prob.vehicle.step(pose, a.first)[0]
    with pytest.raises(InvalidInputError, match="jit_flags"):
        IpoptOptions(jit=True, jit_flags="-O2")  # type: ignore[arg-type]
