"""Convergence order of the fixed-step integrators on a smooth closed loop."""

import math

import numpy as np
import pytest

from fuzzydob import SetInvarianceObserver, simulate

from conftest import smooth_loop

LOOP = smooth_loop(SetInvarianceObserver(c2=4.0), n=3)
T = 2.0


def _error(method, dt, reference):
    r = simulate(LOOP, t_final=T, dt=dt, record_dt=T, method=method)
    return np.max(np.abs(r.final_state - reference))


@pytest.mark.parametrize("method, order, dts", [("rk4", 4, (0.04, 0.02, 0.01)), ("euler", 1, (0.004, 0.002, 0.001))])
def test_observed_order(method, order, dts):
    reference = simulate(LOOP, t_final=T, dt=1e-4, record_dt=T, method="rk4").final_state
    errors = [_error(method, dt, reference) for dt in dts]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 1)]
    assert all(abs(p - order) < 0.15 for p in orders), (errors, orders)
