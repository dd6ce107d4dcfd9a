"""The sliding-mode differentiator of Remark 5 on known signals, and inside the closed loop."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fuzzydob
from fuzzydob import LevantDifferentiator, simulate


def _signals(h):
    t = np.arange(0.0, 20.0 + h / 2, h)
    smooth = (np.sin(t), np.cos(t))  # |f''| <= 1
    kink = (np.sin(t) + 0.5 * np.abs(t - 10.0), np.cos(t) + 0.5 * np.sign(t - 10.0))  # f' jumps at t = 10
    return t, smooth, kink


@pytest.mark.parametrize("method, bound", [("explicit", 4.0), ("implicit", 0.6)])
@pytest.mark.parametrize("h", [0.01, 0.001])
def test_error_after_the_transient_is_of_order_L_h(method, bound, h):
    # Levant: with sampling step h the error of z1 is at most mu L h; measured here: 3.6 (explicit), 0.5 (implicit)
    t, (f, df), (fk, dfk) = _signals(h)
    z = LevantDifferentiator(L=1.0, method=method).run(f, h)
    assert np.max(np.abs(z[t >= 5, 1] - df[t >= 5])) <= bound * 1.0 * h
    # the kink: a transient after t = 10, then the same accuracy again
    zk = LevantDifferentiator(L=1.0, method=method).run(fk, h)
    before = (t >= 5) & (t < 9.9)
    after = t >= 14.0
    assert np.max(np.abs(zk[before, 1] - dfk[before])) <= bound * h
    assert np.max(np.abs(zk[after, 1] - dfk[after])) <= bound * h


@pytest.mark.parametrize("h", [0.01, 0.001])
def test_the_implicit_form_chatters_less_than_the_explicit_one(h):
    t, (f, df), _ = _signals(h)
    late = t >= 5
    tv, rms = {}, {}
    for method in ("explicit", "implicit"):
        err = LevantDifferentiator(L=1.0, method=method).run(f, h)[late, 1] - df[late]
        tv[method] = np.sum(np.abs(np.diff(err)))  # total variation of the error: chattering
        rms[method] = math.sqrt(np.mean(err**2))
    assert tv["implicit"] < tv["explicit"] / 50
    assert rms["implicit"] < rms["explicit"] / 2


@given(
    z0=st.floats(-10, 10), z1=st.floats(-10, 10), f=st.floats(-10, 10),
    h=st.floats(1e-4, 0.1), L=st.floats(0.1, 100),
)
@settings(max_examples=300, deadline=None)
def test_the_implicit_update_solves_the_backward_euler_inclusion(z0, z1, f, h, L):
    d = LevantDifferentiator(L=L)
    n0, n1 = d.step([z0, z1], 0.0, f, h)
    sigma = n0 - f
    # z1+ = z1 - h l0 L s and z0+ = z0 + h (-l1 sqrt(L) |sigma|^(1/2) s + z1+), s in sign(sigma)
    s = (z1 - n1) / (h * d.lambda_0 * L)
    if abs(sigma) > 1e-9 * (1 + abs(f)):
        assert s == pytest.approx(math.copysign(1.0, sigma), abs=1e-9)
    else:
        assert abs(s) <= 1 + 1e-9
    rhs = z0 + h * (-d.lambda_1 * math.sqrt(L) * math.sqrt(abs(sigma)) * s + n1)
    assert n0 == pytest.approx(rhs, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("kwargs, match", [({"L": 0.0}, "differentiator.L"), ({"L": 1.0, "method": "rk4"}, "method"),
                                           ({"L": 1.0, "lambda_0": -1.0}, "lambda_0")])
def test_invalid_differentiators_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LevantDifferentiator(**kwargs)


@pytest.mark.parametrize("example", [1, 2])
def test_estimated_k_dot_in_the_paper_examples(example):
    exact = simulate(fuzzydob.paper_example(example, "state-gain"), 30.0)
    est = simulate(fuzzydob.paper_example(example, "state-gain", kdot="levant"), 30.0)
    loop = est.loop
    X = np.column_stack([est[f"x{i + 1}"] for i in range(loop.n)])
    true_k_dot = np.array([loop.disturbance.phi_dot(x) for x in X])
    err = np.abs(est["k_dot"] - true_k_dot)
    late = est.t >= 2.0
    if example == 1:
        assert err[late].max() < 2e-3  # phi = 1.5 |x_1|^3 is C^2
    else:  # phi = 1.5 |theta| has a kink at theta = 0: transients there, accurate elsewhere
        assert np.median(err[late]) < 1e-2
    rms = [fuzzydob.metrics(r)["rms_e1_last10s"] for r in (exact, est)]
    assert rms[1] == pytest.approx(rms[0], rel=0.02)


def test_levant_rejected_for_observers_without_k_dot():
    with pytest.raises(ValueError, match="only the state-gain observer"):
        fuzzydob.paper_example(1, "set-invariance", kdot="levant")
