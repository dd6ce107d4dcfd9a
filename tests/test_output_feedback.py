"""Output feedback: the high-gain state observer (docs/output-feedback.md)."""

import dataclasses
import json
import math
import re
import shlex
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

import fuzzydob
from fuzzydob import HighGainObserver, simulate
from fuzzydob import studies
from fuzzydob.engine import codegen
from fuzzydob.front.cli import main
from fuzzydob.io import config
from fuzzydob.layout import block_slices
from fuzzydob.metrics import metrics

from conftest import CATALOGUE
from test_compiled import _numpy_solve


def _with(loop, **observer):
    return dataclasses.replace(loop, state_observer=HighGainObserver(**observer))


def _double_integrator(observer: HighGainObserver, n: int = 3) -> fuzzydob.ClosedLoop:
    """x^(n) = u: f = 0, g = 1, no disturbance, so with f0 = g u the estimation error obeys
    e' = (A - L C) e exactly, whatever u the controller computes."""
    return fuzzydob.ClosedLoop(
        plant=fuzzydob.LinearPlant(a=(0.0,) * n, b=1.0),
        disturbance=fuzzydob.SinusoidalDisturbance(amplitude=0.0),
        observer=fuzzydob.NoObserver(),
        x0=tuple(0.4 - 0.3 * i for i in range(n)),
        controller=fuzzydob.AdaptiveFuzzyController(c1=2.0, gamma=1.0, Gamma=1.0),
        filtered_error=fuzzydob.FilteredError.from_q(2.0, n),
        state_observer=observer,
    )


def _estimation_error(r, n):
    return np.stack([r[f"x{i + 1}"] - r[f"x{i + 1}_hat"] for i in range(n)], axis=1)


def test_the_error_decays_as_the_gains_predict_on_a_linear_plant():
    n, eps = 3, 0.05
    so = HighGainObserver(epsilon=eps, alphas=(6.0, 11.0, 6.0), x_hat0=(0.0, 0.0, 0.0))  # roots -1, -2, -3 over eps
    r = simulate(_double_integrator(so, n), t_final=1.0, dt=eps / 200, record_dt=0.01)
    assert r.ok
    gains = so.gains(n)
    M = np.diag(np.ones(n - 1), 1)
    M[:, 0] -= gains  # A - L C for the companion form
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(M).real), [-3 / eps, -2 / eps, -1 / eps], rtol=1e-9)
    e0 = _estimation_error(r, n)[0]
    expected = np.array([scipy.linalg.expm(M * t) @ e0 for t in r.t])
    scale = np.abs(expected).max(axis=0)  # each state to 1e-8 of its peak
    assert np.all(np.abs(_estimation_error(r, n) - expected) <= 1e-8 * scale)
    # the slowest mode sets the decay: |e| falls by about e^(-1/eps) per second once the fast ones are gone
    late = _estimation_error(r, n)
    rate = np.log(np.abs(late[60, 0]) / np.abs(late[80, 0])) / (r.t[80] - r.t[60])
    assert rate == pytest.approx(1 / eps, rel=0.02)


def test_the_errors_shrink_as_eps_to_the_power_n_plus_1_minus_i_under_a_model_error():
    """Example 1's plant: f and d are unknown to the observer (f0 = g u), a bounded model error;
    x_i - x_hat_i after the transient is of order eps^(n+1-i) (Khalil and Praly 2014)."""
    loop = fuzzydob.paper_example(1, "state-gain")
    peak = {}
    for eps in (0.004, 0.002, 0.001):
        r = simulate(_with(loop, epsilon=eps, x_hat0=loop.x0), t_final=8.0, dt=eps / 40, record_dt=0.01)
        assert r.ok
        peak[eps] = np.abs(_estimation_error(r, 3)[r.t >= 4.0]).max(axis=0)
    orders = [np.log2(peak[2 * eps] / peak[eps]) for eps in (0.002, 0.001)]
    for order in orders:
        np.testing.assert_allclose(order, [3, 2, 1], atol=0.35)


def test_as_eps_falls_the_output_feedback_run_approaches_the_state_feedback_one():
    loop = fuzzydob.paper_example(2, "state-gain")
    rms_sf = metrics(simulate(loop, t_final=30.0, dt=1e-4, record_dt=0.01))["rms_e1_last10s"]
    gaps = []
    for eps in (0.01, 0.005, 0.0025):
        r = simulate(_with(loop, epsilon=eps, x_hat0=loop.x0), t_final=30.0, dt=1e-4, record_dt=0.01)
        gaps.append(abs(metrics(r)["rms_e1_last10s"] - rms_sf))
    assert gaps[0] > 1.8 * gaps[1] > 1.8**2 * gaps[2]  # at least first order: each halving of eps about halves the gap
    assert gaps[2] < 0.2 * rms_sf


def test_saturating_the_estimates_bounds_u_while_the_estimates_peak():
    loop = fuzzydob.paper_example(2, "state-gain")
    sf = simulate(loop, t_final=5.0, dt=1e-4, record_dt=1e-3)
    levels = fuzzydob.saturation_levels(sf)
    assert levels == pytest.approx(tuple(1.25 * np.abs(sf[f"x{i + 1}"]).max() for i in range(2)))
    free = simulate(_with(loop, epsilon=0.005), t_final=5.0, dt=1e-4, record_dt=1e-3)
    held = simulate(_with(loop, epsilon=0.005, saturation=levels), t_final=5.0, dt=1e-4, record_dt=1e-3)
    peak_sf = np.abs(sf["u"]).max()
    assert metrics(free)["max_abs_x_hat_error"] > 10 * max(levels)  # x_hat_2 peaks, of order 1/eps
    assert np.abs(free["u"]).max() > 20 * peak_sf  # and u with it
    assert np.abs(held["u"]).max() < 5 * peak_sf  # not through the saturation
    # the saturation leaves the observer itself alone: its estimate converges the same way
    np.testing.assert_allclose(held["x2_hat"][-1], held["x2"][-1], atol=0.05)


SAMPLED = ["ex1-high-gain-sampled", "ex1-eso-sampled", "ex2-eso-measured-states-sampled"]


@pytest.mark.parametrize("name", SAMPLED)
def test_compiled_and_numpy_agree_on_samples_of_y(name):
    """The random-state cross-check (test_compiled) covers the continuous path; here the observer
    runs on a held, noisy sample while the controller sees the estimate (or, with the ESO's
    measured state, the sample, with u held between samples)."""
    loop = CATALOGUE[name]
    rng = np.random.default_rng(11)
    for _ in range(50):
        s = rng.normal(scale=1.5, size=loop.initial_state().size)
        xm, t = rng.normal(size=loop.n), rng.uniform(0, 30)
        for u_held in (None, float(rng.normal())):
            ds, sig = loop.evaluate(t, s, measured=(xm, t - 0.001, u_held))
            status, ds_c, sig_c = codegen.evaluate(loop, t, s, measured=(xm, t - 0.001, u_held))
            assert status == 0
            np.testing.assert_allclose(ds_c, ds, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(sig_c, [sig[k] for k in loop.signal_names], rtol=1e-12, atol=1e-12)
    if name != "ex1-high-gain-sampled":
        return
    # the observer reads the sample, the plant evolves with the true state: u is never held
    s = loop.initial_state()
    ds, sig = loop.evaluate(0.0, s, measured=(np.array([0.7, 0.0, 0.0]), 0.0, 123.0))
    assert sig["u"] != 123.0
    assert ds[-3] == pytest.approx(s[-2] + loop.state_observer.gains(3)[0] * (0.7 - s[-3]))


@pytest.mark.parametrize("name", ["ex2-high-gain-saturated-full-model", "ex2-eso-measured-states-with-high-gain-none-model"])
@pytest.mark.parametrize("method", ["rk4", "euler"])
def test_compiled_trajectory_equals_a_plain_python_solver(method, name):
    loop = CATALOGUE[name]
    r = simulate(loop, t_final=0.3, dt=1e-3, record_dt=0.3, method=method)
    np.testing.assert_allclose(r.final_state, _numpy_solve(loop, 0.3, 1e-3, method), rtol=1e-11, atol=1e-12)


def test_a_loop_without_state_observer_has_no_estimate():
    loop = fuzzydob.paper_example(2, "state-gain")
    assert loop.sizes["x_hat"] == 0 and not any("hat" in name for name in loop.state_names if name != "zeta_hat")
    assert "max_abs_x_hat_error" not in metrics(simulate(loop, t_final=0.1))


def test_defaults_binomial_gains_and_eigenvalues():
    so = HighGainObserver(epsilon=0.1)
    np.testing.assert_allclose(so.alpha(3), [3, 3, 1])
    np.testing.assert_allclose(so.gains(3), [30, 300, 1000])
    np.testing.assert_allclose(so.eigenvalues(3), [-10, -10, -10], rtol=1e-4)
    np.testing.assert_array_equal(so.initial_state(3), np.zeros(3))
    np.testing.assert_array_equal(so.levels(2), [math.inf, math.inf])
    np.testing.assert_array_equal(HighGainObserver(0.1, saturation=2.0).seen([3.0, -1.0, -5.0]), [2.0, -1.0, -2.0])


@pytest.mark.parametrize("kwargs, message", [
    ({"epsilon": 0.0}, "state_observer.epsilon: must be > 0, got 0.0"),
    ({"epsilon": -1}, "state_observer.epsilon: must be > 0, got -1"),
    ({"epsilon": 0.1, "alphas": (1.0, -2.0)}, "state_observer.alphas: s^n + alpha_1 s^(n-1) + ... + alpha_n must be Hurwitz"),
    ({"epsilon": 0.1, "alphas": (1.0, 1.0, 1.0)}, "state_observer.alphas: s^n + alpha_1 s^(n-1) + ... + alpha_n must be Hurwitz"),  # roots -1, +-i
    ({"epsilon": True}, "state_observer.epsilon: must be > 0, got True"),
    ({"epsilon": 0.1, "saturation": (1.0, 0.0)}, "state_observer.saturation: the levels must be > 0"),
    ({"epsilon": 0.1, "model": "exact"}, "state_observer.model: must be one of 'none', 'gu', 'full', got 'exact'"),
])
def test_bad_parameters_are_refused_naming_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("^", r"\^").replace("+", r"\+").replace(".", r"\.")):
        HighGainObserver(**kwargs)


def test_a_loop_refuses_what_does_not_fit():
    loop = fuzzydob.paper_example(2, "state-gain")
    with pytest.raises(ValueError, match=r"state_observer.alphas: need n = 2 values, got 3"):
        _with(loop, epsilon=0.1, alphas=(3.0, 3.0, 1.0))
    with pytest.raises(ValueError, match=r"state_observer.saturation: need 1 or n = 2 levels, got 3"):
        _with(loop, epsilon=0.1, saturation=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match=r"state_observer: the sliding-mode differentiator"):
        _with(fuzzydob.paper_example(2, "state-gain", kdot="levant"), epsilon=0.1)


def test_a_step_too_large_for_the_observer_is_refused_and_a_coarse_one_warned():
    loop = _with(fuzzydob.paper_example(2, "state-gain"), epsilon=1e-3)  # eigenvalues at -1000
    assert fuzzydob.simulate.__module__ == "fuzzydob.simulate"
    from fuzzydob.simulate import StepWarning, stable_step
    assert stable_step([-1000.0], "rk4") == pytest.approx(2.785293563 / 1000, rel=1e-6)
    assert stable_step([-1000.0], "euler") == pytest.approx(2 / 1000, rel=1e-9)
    with pytest.raises(ValueError, match=r"simulation.dt: dt = 0.003 s is beyond the stable rk4 step 0.00279 s"):
        simulate(loop, t_final=0.3, dt=3e-3, record_dt=0.3)
    with pytest.warns(StepWarning, match=r"dt \|lambda\| = 0.5"):
        simulate(loop, t_final=0.1, dt=5e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        simulate(loop, t_final=0.1, dt=1e-4)


def test_files_and_command_line(tmp_path, capsys):
    loop = _with(fuzzydob.paper_example(2, "state-gain"), epsilon=0.01, saturation=(1.1, 0.9), x_hat0=(0.5, 0.0))
    settings = fuzzydob.Settings(t_final=2.0, dt=1e-4, record_dt=0.01)
    text = config.dumps(loop, settings)
    assert "[state_observer]" in text and 'type = "high-gain"' in text
    path = tmp_path / "of.toml"
    path.write_text(text)
    again, settings_again = config.load(path)
    assert again == loop and settings_again == settings
    out = tmp_path / "run"
    assert main(["run", "--config", str(path), "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["max_abs_x_hat_error"] >= m["max_abs_x_hat_error_last10s"] > 0
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert {"x1_hat", "x2_hat"} <= set(header)
    # the quick form: --set creates the table (one type fits the slot)
    capsys.readouterr()
    assert main(["run", "--example", "2", "--set", "state_observer.epsilon=0", "--out", str(tmp_path / "bad")]) == 2
    assert "state_observer.epsilon: must be > 0, got 0" in capsys.readouterr().err
    assert main(["run", "--example", "2", "--t-final", "1", "--dt", "1e-4", "--set", "state_observer.epsilon=0.02",
                 "--out", str(tmp_path / "quick")]) == 0


ROOT = Path(__file__).resolve().parents[1]


def test_the_page_examples_run_as_written(tmp_path, capsys):
    page = (ROOT / "docs" / "output-feedback.md").read_text()
    (code,) = re.findall(r"```python\n(.*?)```", page, flags=re.S)
    scope = {}
    exec(compile(code, "docs/output-feedback.md", "exec"), scope)
    assert scope["result"].ok and scope["result"]["x2_hat"].size == 3001
    command = next(line.strip() for line in page.splitlines() if line.strip().startswith("fuzzydob run --example 2"))
    argv = shlex.split(command)[1:]
    argv[argv.index("--out") + 1] = str(tmp_path / "of-run")
    assert main([*argv, "--t-final", "2"]) == 0


def test_the_shipped_study_builds_every_run_with_a_state_observer():
    st = studies.load(ROOT / "studies" / "output_feedback.toml")
    built = [studies.runs.build(st, run) for run in studies.spec.runs(st, noise=False)]
    assert len(built) == 20
    eps = sorted({loop.state_observer.epsilon for loop, _ in built})
    assert eps == [0.00125, 0.0025, 0.005, 0.01, 0.02]
    assert all(loop.state_observer.saturation == (1.0956, 0.8973) and settings.dt == 1e-4 for loop, settings in built)


# --- the extended state observer ------------------------------------------------------------


def test_the_eso_converges_on_a_constant_disturbance_at_the_rate_omega_o_sets():
    """x'' = u + 0.7: with b0 = g exact the total disturbance is the constant 0.7, and the error
    (x - z_1..n, F - z_(n+1)) obeys e' = (A - beta C) e with every eigenvalue at -omega_o."""
    n, w = 2, 8.0
    eso = fuzzydob.ExtendedStateObserver(omega_o=w, n=n, states="measured")
    loop = fuzzydob.ClosedLoop(
        plant=fuzzydob.LinearPlant(a=(0.0, 0.0), b=1.0),
        disturbance=fuzzydob.SinusoidalDisturbance(amplitude=0.7, omega=0.0, phase=math.pi / 2),
        observer=eso, x0=(0.4, -0.2),
        controller=fuzzydob.AdaptiveFuzzyController(c1=2.0, gamma=1.0, Gamma=1.0),
        filtered_error=fuzzydob.FilteredError.from_q(2.0, n),
    )
    r = simulate(loop, t_final=3.0, dt=1e-3, record_dt=0.01)
    assert r.ok
    err = np.stack([r["x1"] - r["z1"], r["x2"] - r["z2"], r["d"] - r["F_hat"]], axis=1)
    M = np.diag(np.ones(n), 1)
    M[:, 0] -= eso.betas()
    np.testing.assert_allclose(np.linalg.eigvals(M), -w, rtol=1e-4)
    expected = np.array([scipy.linalg.expm(M * t) @ err[0] for t in r.t])
    assert np.all(np.abs(err - expected) <= 1e-8 * np.abs(expected).max(axis=0))
    assert abs(r["d_hat"][-1] - 0.7) < 1e-6  # D_hat is the estimate of the total disturbance


def test_the_eso_turns_the_fuzzy_system_off_and_the_controller_sees_its_estimate():
    loop = fuzzydob.paper_example(2, "eso")
    assert loop.observer == fuzzydob.ExtendedStateObserver(omega_o=10.0, n=2)
    r = simulate(loop, t_final=5.0, record_dt=0.01)
    assert r.ok and np.all(r["w_norm"] == 0.0)
    assert loop.state_names[-3:] == ("z1", "z2", "F_hat")
    s = loop.initial_state() + 0.1
    s[block_slices(loop.sizes)["z"][0]] += 0.2  # z_1 apart from y = x_1
    ds, sig = loop.evaluate(0.3, s)
    x, _, W, z, _, _, _ = loop.split(s)
    ctrl, fe = loop.controller, loop.filtered_error
    yd = loop.reference.derivatives(0.3, 2)
    e = z[:2] - yd[:2]  # the estimate, not x
    u = ctrl.u(fe.e_f(e), 0.0, z[2], fe.Y_d(e, yd[2]), loop.plant.g(z[:2]))
    assert sig["u"] == pytest.approx(u, rel=1e-14)
    lo, hi = block_slices(loop.sizes)["W_hat"]
    np.testing.assert_array_equal(ds[lo:hi], 0.0)  # no adaptation of W_hat
    # the observer reads y = x_1, not its own estimate z_1 that the controller sees
    lo, _ = block_slices(loop.sizes)["z"]
    beta = loop.observer.betas()
    assert ds[lo] == pytest.approx(z[1] + beta[0] * (x[0] - z[0]), rel=1e-14)
    assert ds[lo + 2] == pytest.approx(beta[2] * (x[0] - z[0]), rel=1e-14)
    assert x[0] != z[0]


@pytest.mark.parametrize("example, below, tracks", [(1, 7.0, 10.5), (2, 15.0, 20.0)])
def test_the_eso_from_y_alone_tracks_from_the_bandwidth_docs_output_feedback_gives(example, below, tracks):
    """docs/output-feedback.md (studies/eso_bandwidth_example*.toml): at the default omega_o = 4 c1
    Example 2 does not track (max |e1| 0.354 over the last 10 s against the bound 0.176); the
    ESO from y alone tracks from 3 c1 in Example 1 and from 8 c1 in Example 2."""
    loop = fuzzydob.paper_example(example, "eso")
    verdict = {}
    for w in (below, tracks, loop.observer.omega_o):
        m = fuzzydob.metrics(simulate(dataclasses.replace(loop, observer=dataclasses.replace(loop.observer, omega_o=w)),
                                      t_final=30.0))
        verdict[w] = m["tracking"], m["max_abs_e1_last10s"]
    assert not verdict[below][0] and verdict[tracks][0]
    default = verdict[loop.observer.omega_o]
    assert default[0] == (example == 1)
    if example == 2:
        assert default[1] == pytest.approx(0.354, abs=5e-4)


def test_the_eso_in_files_and_on_the_command_line(tmp_path):
    out = tmp_path / "eso"
    assert main(["run", "--example", "1", "--observer", "eso", "--t-final", "3", "--out", str(out)]) == 0
    written = (out / "config.toml").read_text()
    assert 'type = "eso"' in written and "n = 3" in written
    again, _ = config.load(out / "config.toml")
    assert again.observer == fuzzydob.ExtendedStateObserver(omega_o=14.0, n=3)
    data = config.read(out / "config.toml")
    del data["observer"]["n"]  # filled in from the plant when left out
    assert config.from_dict(data)[0].observer.n == 3


@pytest.mark.parametrize("kwargs, message", [
    ({"omega_o": 0.0, "n": 2}, "observer.omega_o: must be > 0, got 0.0"),
    ({"omega_o": 5.0, "n": 0}, "observer.n: must be an integer >= 1, got 0"),
    ({"omega_o": 5.0, "n": 2, "states": "true"}, "observer.states: must be one of 'estimated', 'measured', got 'true'"),
    ({"omega_o": 5.0, "n": 2, "z0": (0.0, 1.0)}, "observer.z0: need n + 1 = 3 finite values, got [0.0, 1.0]"),
])
def test_bad_eso_parameters_are_refused_naming_the_field(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        fuzzydob.ExtendedStateObserver(**kwargs)


def test_a_loop_refuses_an_eso_that_does_not_fit():
    loop = fuzzydob.paper_example(2, "eso")
    with pytest.raises(ValueError, match=re.escape("observer.n: the plant has n = 2 states, got 3")):
        dataclasses.replace(loop, observer=fuzzydob.ExtendedStateObserver(omega_o=5.0, n=3))
    with pytest.raises(ValueError, match="state_observer: the eso observer estimates the state itself"):
        _with(loop, epsilon=0.01)
    measured = dataclasses.replace(loop, observer=fuzzydob.ExtendedStateObserver(omega_o=5.0, n=2, states="measured"))
    assert _with(measured, epsilon=0.01).state_observer is not None  # the ESO for F, the high-gain one for x
    with pytest.raises(ValueError, match=r"beyond the stable rk4 step .* 1/epsilon, or omega_o"):
        simulate(dataclasses.replace(loop, observer=fuzzydob.ExtendedStateObserver(omega_o=3000.0, n=2)), t_final=0.01)


@pytest.mark.parametrize("method", ["rk4", "euler"])
def test_the_eso_compiled_trajectory_equals_a_plain_python_solver(method):
    loop = CATALOGUE["ex1-eso"]
    r = simulate(loop, t_final=0.3, dt=1e-3, record_dt=0.3, method=method)
    np.testing.assert_allclose(r.final_state, _numpy_solve(loop, 0.3, 1e-3, method), rtol=1e-11, atol=1e-12)


def test_the_theory_command_refuses_output_feedback(tmp_path, capsys):
    argv = ["theory", "--example", "2", "--set", "simulation.dt=1e-4", "--set", "state_observer.epsilon=0.005", "--out", str(tmp_path / "t")]
    assert main(argv) == 2
    assert "state_observer: Theorems 1 and 2 are stated for state feedback" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()
