"""The compiled loop against the plain numpy evaluation: the cross-check that keeps the fast path honest."""

import zlib

import numpy as np
import pytest

from fuzzydob import simulate
from fuzzydob.engine import codegen as _compile
from fuzzydob.closed_loop import ClosedLoop

from conftest import CATALOGUE, engine_kernels, random_state


def test_compiled_right_hand_side_equals_numpy_at_random_states(full_loop: ClosedLoop, request):
    """The whole compiled right-hand side against ClosedLoop.evaluate.  It ran on every catalogue
    entry, a whole loop compiled for each; now on conftest.FULL_LOOPS, which set every flag of the
    template, while every component of every entry has its kernels checked alone in
    test_kernels_of_every_catalogued_component_equal_their_numpy_twins (below)."""
    # a fixed seed per catalogue entry (str hashes change per process; crc32 does not)
    rng = np.random.default_rng(zlib.crc32(request.node.callspec.id.encode()))
    for _ in range(100):
        s = random_state(full_loop, rng)
        t = rng.uniform(0.0, 40.0)
        ds, sig = full_loop.evaluate(t, s)
        status, ds_c, sig_c = _compile.evaluate(full_loop, t, s)
        assert status == 0
        np.testing.assert_allclose(ds_c, ds, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sig_c, [sig[k] for k in full_loop.signal_names], rtol=1e-12, atol=1e-12)
        # the variant for mode = None, which no solver runs but the exported C is printed from:
        # its generated source run as Python (the kernels pasted in, nothing compiled for it)
        status, ds_p, sig_p = _printed_variant(full_loop, t, s)
        assert status == 0
        np.testing.assert_allclose(ds_p, ds, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sig_p, [sig[k] for k in full_loop.signal_names], rtol=1e-12, atol=1e-12)


def _printed_variant(loop: ClosedLoop, t: float, s):
    """``(status, s', signals)`` from the generated ``evaluate`` (mode = None) run as Python."""
    from fuzzydob import layout

    module = _compile.load(loop)
    n = loop.n
    ds, sig = np.empty_like(s), np.empty(module.N_SIG + n)
    wk = np.zeros(module.wk_size(loop.basis.scratch_size()))
    status = module.evaluate.py_func(float(t), np.ascontiguousarray(s, dtype=float), *_compile.pack(loop), wk, ds, sig, True,
                                     True, np.zeros(n), 0.0, layout.SEES["true-state"], 0.0, 0.0, None, False)
    return status, ds, sig


def _flat(params) -> np.ndarray:
    """A component's numbers as the compiled loop reads them (codegen.pack: floats, a matrix row by row)."""
    return np.asarray(params, dtype=float).ravel()


def _components(loops):
    """``(slot, component, loop)`` for each distinct component of ``loops`` (with a loop it sits
    in: the kernels are those that loop's structure resolves, for its order ``n``)."""
    seen = {}
    for loop in loops:
        for slot in ("plant", "disturbance", "reference", "basis", "filtered_error", "controller", "observer", "state_observer"):
            c = getattr(loop, slot)
            if c is not None:
                seen.setdefault((slot, repr(c), loop.n), (slot, c, loop))
    return list(seen.values())


def test_kernels_of_every_catalogued_component_equal_their_numpy_twins():
    """Every kernel of every component of every catalogue entry, called alone (a small compile,
    shared by the components of one class), against the numpy method it is the twin of, at 20
    random states and inputs each, to the tolerance of the whole-loop check.  The kernels are the
    functions each entry's generated right-hand side imports and pastes in (conftest.engine_kernels
    checks it), so this is the same code compared.  With the whole loops of conftest.FULL_LOOPS
    (above), which check the assembly and the pasting of kernels for every flag of the template,
    this is what the whole-loop check on every catalogue entry covered.  The guards and held
    kernels: test_adaptive's test_guard_and_held_kernels_equal_their_numpy_twins."""
    components = _components(CATALOGUE.values())
    assert {slot for slot, _, _ in components} == {"plant", "disturbance", "reference", "basis", "filtered_error",
                                                   "controller", "observer", "state_observer"}
    rng = np.random.default_rng(17)

    def close(compiled, numpy, what):
        np.testing.assert_allclose(compiled, numpy, rtol=1e-12, atol=1e-12, err_msg=what)

    for slot, c, loop in components:
        k = engine_kernels(loop)
        n = loop.n
        for _ in range(20):
            s = random_state(loop, rng)
            x, eta, W, z, x_hat, _, _ = loop.split(s)
            t = float(rng.uniform(0.0, 40.0))
            e_f, W_phi, D_hat, Y_d, phi, phi_dot, gu, h = rng.normal(size=8)
            g = float(rng.uniform(0.5, 2.0)) * rng.choice([-1.0, 1.0])
            what = f"{slot} {c!r}"
            if slot == "plant":
                pp = _flat(c.params())
                close(k["plant_f"](x, pp), c.f(x), what)
                close(k["plant_g"](x, pp), c.g(x), what)
            elif slot == "disturbance":
                dp = _flat(c.params())
                rates = np.zeros(eta.size)
                k["dist_eta_dot"](x, t, eta, dp, rates)
                close(rates, c.eta_dot(x, t, eta), what)
                close(k["dist_d"](x, t, eta, dp), c.d(x, t, eta), what)
                close(k["dist_D"](x, t, eta, dp), c.D(x, t, eta), what)
                close(k["dist_phi"](x, dp), c.phi(x), what)
                close(k["dist_phi_dot"](x, dp), c.phi_dot(x), what)
                assert k["dist_branch"](x, t, eta, dp) == c.branch(x, t, eta), what
            elif slot == "reference":
                yd = np.zeros(n + 1)
                k["reference"](t, _flat(c.params()), yd)
                close(yd, c.derivatives(t, n), what)
            elif slot == "basis":
                ph, scratch = np.zeros(loop.sizes["W_hat"]), np.zeros(c.scratch_size())
                k["basis"](x, _flat(c.params()), ph, scratch)
                close(ph, c.evaluate(x), what)
            elif slot == "filtered_error":
                yd = loop.reference.derivatives(t, n)
                e = x - yd[:n]
                close(k["filtered_error"](x, yd, _flat(c.params())), (c.e_f(e), c.Y_d(e, yd[n])), what)
            elif slot == "controller":
                cp = _flat(c.params())
                close(k["control"](e_f, W_phi, D_hat, Y_d, g, cp), c.u(e_f, W_phi, D_hat, Y_d, g), what)
                ph = loop.basis.evaluate(x)
                out = np.zeros(W.size)
                k["adaptation"](e_f, ph, W, cp, _flat(c.Gamma_param()), out)
                close(out, c.W_hat_dot(e_f, ph, W), what)
            elif slot == "observer":
                op = _flat(c.params())
                if c.uses_phi:
                    close(k["obs_gain"](phi, op), c.gain(phi), what)
                close(k["obs_d_hat"](z, x, e_f, phi, op), c.d_hat(z, x, e_f, phi), what)
                close(k["obs_k_dot"](z, phi_dot, op), c.k_dot(z, phi_dot), what)
                out = np.zeros(z.size)
                k["obs_z_dot"](z, x, e_f, phi, k_dot := float(rng.normal()), W_phi, gu, Y_d, op, out)
                close(out, c.z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d), what)
                h = abs(h) * 1e-3
                updated = z.copy()
                k["obs_update"](updated, phi, phi_dot, h, op)
                close(updated, c.update(z, phi, phi_dot, h), what)
                if c.estimates_state:
                    out = np.zeros(n)
                    k["obs_seen"](z, op, out)
                    close(out, c.seen(z), what)
            else:
                sp = _flat(c.params(n))
                out = np.zeros(n)
                k["so_seen"](x_hat, sp, out)
                close(out, c.seen(x_hat), what)
                k["so_dot"](x_hat, x[0], gu, W_phi + D_hat, sp, out)
                close(out, c.x_hat_dot(x_hat, x[0], gu, W_phi + D_hat), what)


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
