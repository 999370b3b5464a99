"""The NLP planner's buffered solver call (nlp._call.BufferedCall): same numbers as CasADi's dictionary call."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import numpy as np
import pytest

import magopt as mo
from magopt._signals import honour_interrupts
from magopt.guidance.planners.nlp import NLPPlanner
from magopt.guidance.planners.nlp._call import BufferedCall


def _context(name: str, horizon: int):  # type: ignore[no-untyped-def]
    sc = mo.Scenario.from_map(name, w_obs=1.5, horizon=horizon)
    prob = sc.problem()
    tr = NLPPlanner(prob)._tr
    pose = sc.start_pose
    ctx = tr.context(pose, prob.goal_xy, None)
    return tr, ctx, tr.guess(pose, np.full(horizon, 0.1))


@pytest.mark.parametrize("name", ["lab", "gaussian"])
def test_buffered_call_equals_the_dictionary_call(name: str) -> None:
    tr, ctx, w0 = _context(name, 8)
    args = {"x0": w0, "p": ctx.p, "lbx": ctx.lbx, "ubx": ctx.ubx, "lbg": ctx.lbg, "ubg": ctx.ubg}
    for warm in (False, True):
        s = tr.solver(warm)
        extra = {"lam_x0": np.zeros(w0.size), "lam_g0": np.zeros(tr.n_g)} if warm else {}
        ref = s(**args, **extra)
        ref_status = s.stats()["return_status"]
        call = BufferedCall(s)
        out = call(**args, **extra)
        assert call.stats()["return_status"] == ref_status
        assert set(out) == set(s.name_out())
        for key in ("x", "f", "g", "lam_x", "lam_g"):
            np.testing.assert_array_equal(out[key], np.asarray(ref[key], dtype=float).ravel())
        out2 = call(**args, **extra)  # the buffers are reused: a second call gives the same
        np.testing.assert_array_equal(out2["x"], out["x"])
        assert out2["x"] is not out["x"]


def test_buffered_call_defaults_and_errors() -> None:
    tr, ctx, w0 = _context("lab", 3)
    s = tr.solver(False)
    call = BufferedCall(s)
    # no bounds given: nlpsol's defaults (-inf, inf), not zeros -- the same as the dictionary call without them
    ref = s(x0=w0, p=ctx.p, lbg=ctx.lbg, ubg=ctx.ubg)
    out = call(x0=w0, p=ctx.p, lbg=ctx.lbg, ubg=ctx.ubg)
    np.testing.assert_array_equal(out["x"], np.asarray(ref["x"]).ravel())
    with pytest.raises(KeyError, match="x00"):
        call(x00=w0)
    with pytest.raises(ValueError):
        call(x0=w0[:-1], p=ctx.p)


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_inside_a_buffered_solve_raises_keyboardinterrupt() -> None:
    # CasADi's signal check runs Python's handler inside the call; the buffer call would otherwise
    # report a SystemError that the planner's "solver failure" handling swallows
    tr, ctx, w0 = _context("lab", 30)
    call = BufferedCall(tr.solver(False))
    args = {"x0": w0, "p": ctx.p, "lbx": ctx.lbx, "ubx": ctx.ubx, "lbg": ctx.lbg, "ubg": ctx.ubg}
    call(**args)
    stop = threading.Event()

    def fire() -> None:
        time.sleep(0.002)
        if not stop.is_set():
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        threading.Thread(target=fire, daemon=True).start()
        for _ in range(2000):
            with honour_interrupts():
                call(**args)
    stop.set()
