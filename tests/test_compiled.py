"""The compiled loop against the plain numpy evaluation: the cross-check that keeps the fast path honest."""

import zlib

import numpy as np
import pytest

from fuzzydob import simulate
from fuzzydob.engine import codegen as _compile
from fuzzydob.closed_loop import ClosedLoop

from conftest import CATALOGUE, random_state


def test_compiled_right_hand_side_equals_numpy_at_random_states(any_loop: ClosedLoop, request):
    # a fixed seed per catalogue entry (str hashes change per process; crc32 does not)
    rng = np.random.default_rng(zlib.crc32(request.node.callspec.id.encode()))
    for _ in range(100):
        s = random_state(any_loop, rng)
        t = rng.uniform(0.0, 40.0)
        ds, sig = any_loop.evaluate(t, s)
        status, ds_c, sig_c = _compile.evaluate(any_loop, t, s)
        assert status == 0
        np.testing.assert_allclose(ds_c, ds, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sig_c, [sig[k] for k in any_loop.signal_names], rtol=1e-12, atol=1e-12)


def _numpy_step(loop: ClosedLoop, t: float, s, dt: float, method: str) -> np.ndarray:
    k1 = loop.rhs(t, s)
    if method == "euler":
        return s + dt * k1
    k2 = loop.rhs(t + dt / 2, s + dt / 2 * k1)
    k3 = loop.rhs(t + dt / 2, s + dt / 2 * k2)
    k4 = loop.rhs(t + dt, s + dt * k3)
    return s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _numpy_solve(loop: ClosedLoop, t_final: float, dt: float, method: str) -> np.ndarray:
    s = loop.initial_state()
    for k in range(round(t_final / dt)):
        s = loop.post_step(s, _numpy_step(loop, k * dt, s, dt, method), dt)
    return s


@pytest.mark.parametrize("method", ["rk4", "euler"])
def test_compiled_trajectory_equals_a_plain_python_solver(method):
    for name in ("ex1-state-gain-diagonal", "ex2-set-invariance-grid", "smooth-n2-matrix-Gamma",
                 "ex1-state-gain-levant-implicit", "ex2-state-gain-levant-explicit", "n1-state-gain-levant"):
        loop = CATALOGUE[name]
        r = simulate(loop, t_final=0.3, dt=1e-3, record_dt=0.3, method=method)
        np.testing.assert_allclose(r.final_state, _numpy_solve(loop, 0.3, 1e-3, method), rtol=1e-11, atol=1e-12)
