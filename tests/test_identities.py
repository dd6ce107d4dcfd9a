"""The identities of NOTES section 5 and the reading of the misprinted (16) and (29)."""

import numpy as np
import pytest

import fuzzydob
from fuzzydob import ConstantGainObserver, SetInvarianceObserver, StateGainObserver, simulate

from conftest import CATALOGUE, random_state


def _d_hat(loop, t, s):
    return loop.evaluate(t, s)[1]["d_hat"]


def _d_hat_rate(loop, t, s, h=1e-6):
    """d D_hat / dt along the closed-loop flow, by a central difference."""
    F = loop.rhs(t, s)
    return (_d_hat(loop, t + h, s + h * F) - _d_hat(loop, t - h, s - h * F)) / (2 * h)


@pytest.mark.parametrize("name", ["ex1-state-gain-diagonal", "ex2-state-gain-grid", "ex1-set-invariance-diagonal",
                                  "ex2-constant-gain-diagonal", "smooth-n4-state-gain", "case1-dead-zone-n3"])
def test_estimate_obeys_D_hat_dot_equals_k_times_d_minus_D_hat_plus_f_minus_W_phi(name):
    # D_hat' = k (d - D_hat) + k (f - W_hat^T phi), with k = k0 + phi(x(t)) for the state-gain
    # observer (exact k_dot), c2 for (29) and L for the constant-gain observer
    loop = CATALOGUE[name]
    rng = np.random.default_rng(7)
    for _ in range(25):
        s = random_state(loop, rng, scale=0.8)
        t = rng.uniform(0, 20)
        _, sig = loop.evaluate(t, s)
        x, _, W, _, _, _, _ = loop.split(s)
        W_phi = W @ loop.basis.evaluate(x)
        k = loop.observer.gain(loop.disturbance.phi(x))  # the signal k is left empty for a constant gain
        expected = k * (sig["d"] - sig["d_hat"]) + k * (loop.plant.f(x) - W_phi)
        assert _d_hat_rate(loop, t, s) == pytest.approx(expected, rel=1e-5, abs=1e-5)


def test_constant_gain_and_set_invariance_coincide_with_matched_initial_estimates():
    base = fuzzydob.paper_example(1, observer="set-invariance")
    c2 = base.observer.c2
    s0 = base.initial_state()
    x0 = s0[: base.n]
    e_f0 = base.evaluate(0.0, s0)[1]["e_f"]
    D_hat0 = base.observer.zeta_hat0 + c2 * e_f0
    # D_hat(0) = z(0) + L x_n(0) must equal zeta_hat(0) + c2 e_f(0), with L = c2
    twin = fuzzydob.ClosedLoop(**{**base.__dict__, "observer": ConstantGainObserver(L=c2, z0=D_hat0 - c2 * x0[-1])})
    a = simulate(base, t_final=10.0)
    b = simulate(twin, t_final=10.0)
    for name in ("x1", "x2", "x3", "u", "d_hat", "w_norm"):
        np.testing.assert_allclose(a[name], b[name], rtol=1e-8, atol=1e-9, err_msg=name)
    # ... and they differ when the initial estimates do not match (the paper's z(0) = 10)
    c = simulate(fuzzydob.paper_example(1, observer="constant-gain"), t_final=10.0)
    assert np.max(np.abs(c["x1"] - a["x1"])) > 1e-2


@pytest.mark.parametrize("name", ["ex1-state-gain-diagonal", "ex2-state-gain-diagonal", "ex1-set-invariance-grid", "smooth-n4-state-gain"])
def test_bracket_of_14_reduces_to_minus_c1_e_f_under_the_control_law(name):
    # with u from (8): W_hat^T phi + g u + k e_f + zeta_hat + Y_d = -c1 e_f, so
    # zeta_hat' = k c1 e_f - k_dot e_f (and k_dot = 0 for (29))
    loop = CATALOGUE[name]
    rng = np.random.default_rng(3)
    for _ in range(25):
        s = random_state(loop, rng)
        x = s[: loop.n]
        ds, sig = loop.evaluate(rng.uniform(0, 30), s)
        k_dot = loop.disturbance.phi_dot(x) if isinstance(loop.observer, StateGainObserver) else 0.0
        k = loop.observer.gain(loop.disturbance.phi(x))
        expected = k * loop.controller.c1 * sig["e_f"] - k_dot * sig["e_f"]
        assert ds[-1] == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_16_is_algebraic_and_29_uses_W_hat():
    loop = CATALOGUE["ex1-set-invariance-diagonal"]
    rng = np.random.default_rng(5)
    s = random_state(loop, rng)
    ds, sig = loop.evaluate(0.7, s)
    assert sig["d_hat"] == pytest.approx(s[-1] + loop.observer.c2 * sig["e_f"])
    x, _, W, z, _, _, _ = loop.split(s)
    obs = loop.observer
    assert isinstance(obs, SetInvarianceObserver)
    W_phi = W @ loop.basis.evaluate(x)
    Y_d = loop.filtered_error.Y_d([sig[f"e{i + 1}"] for i in range(loop.n)], loop.reference.derivatives(0.7, 3)[3])
    gu = sig["g"] * sig["u"]
    assert ds[-1] == pytest.approx(-obs.c2 * (W_phi + gu + z[0] + obs.c2 * sig["e_f"] + Y_d))


@pytest.mark.parametrize("example, formula", [
    (1, lambda x: 4.5 * x[0] * abs(x[0]) * x[1]),
    (2, lambda x: 1.5 * np.sign(x[0]) * x[1]),
])
def test_k_dot_has_the_closed_form_of_the_notes(example, formula):
    loop = fuzzydob.paper_example(example)
    rng = np.random.default_rng(11)
    for _ in range(50):
        x = rng.normal(size=loop.n)
        assert loop.disturbance.phi_dot(x) == pytest.approx(formula(x), rel=1e-12, abs=1e-14)
