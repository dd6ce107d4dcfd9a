"""Sampled-data control and sensor noise: what the controller sees, never the plant."""

import numpy as np
import pytest

import fuzzydob
from fuzzydob import ClosedLoop, Measurement, simulate
from fuzzydob.engine import codegen as _compile

from conftest import CATALOGUE, random_state


def _with(loop: ClosedLoop, measurement) -> ClosedLoop:
    return ClosedLoop(**{**loop.__dict__, "measurement": measurement})


@pytest.mark.parametrize("name", ["ex1-state-gain-diagonal", "ex2-set-invariance-grid", "ex1-state-gain-levant-implicit",
                                  "n1-state-gain-levant", "smooth-n2-matrix-Gamma"])
def test_compiled_equals_numpy_when_the_controller_sees_a_measurement(name):
    loop = _with(CATALOGUE[name], Measurement())
    rng = np.random.default_rng(4)
    for _ in range(40):
        s = random_state(loop, rng)
        t = rng.uniform(0, 30)
        measured_x = s[: loop.n] + rng.normal(scale=0.1, size=loop.n)
        for u_held in (None, rng.normal()):
            ds, sig = loop.evaluate(t, s, (measured_x, t - 0.02, u_held))
            status, ds_c, sig_c = _compile.evaluate(loop, t, s, measured=(measured_x, t - 0.02, u_held))
            assert status == 0
            np.testing.assert_allclose(ds_c, ds, rtol=1e-11, atol=1e-11)
            np.testing.assert_allclose(sig_c, [sig[k] for k in loop.signal_names], rtol=1e-11, atol=1e-11)


def test_same_seed_same_run_and_another_seed_another_run():
    loop = fuzzydob.paper_example(2, "set-invariance")
    runs = [simulate(_with(loop, Measurement(sample_time=0.01, noise_std=(0.01, 0.02), seed=seed)), 5.0) for seed in (7, 7, 8)]
    np.testing.assert_array_equal(runs[0].data, runs[1].data)
    assert np.max(np.abs(runs[0]["u"] - runs[2]["u"])) > 1e-3


def test_the_control_is_held_between_samples():
    loop = _with(fuzzydob.paper_example(1, "state-gain"), Measurement(sample_time=0.05))
    r = simulate(loop, 2.0, dt=1e-3, record_dt=1e-3)
    u = r["u"]
    changes = np.flatnonzero(np.diff(u) != 0) + 1  # rows where u takes a new value
    assert len(changes) > 10
    assert np.all(changes % 50 == 0)


def test_noise_enters_what_the_controller_sees_but_never_the_plant():
    # explicit Euler and a record at every step: x3 must follow the true-state dynamics exactly
    loop = _with(fuzzydob.paper_example(1, "set-invariance"), Measurement(noise_std=0.2, seed=1))
    r = simulate(loop, 1.0, dt=1e-3, record_dt=1e-3, method="euler")
    X = np.column_stack([r["x1"], r["x2"], r["x3"]])
    plant = loop.plant
    rate = np.array([plant.f(x) for x in X[:-1]]) + np.array([plant.g(x) for x in X[:-1]]) * r["u"][:-1] + r["d"][:-1]
    np.testing.assert_allclose(np.diff(r["x3"]), 1e-3 * rate, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r["e1"], r["x1"] - r["y_d"], atol=1e-15)  # recorded errors are the true ones
    clean = simulate(fuzzydob.paper_example(1, "set-invariance"), 1.0, dt=1e-3, record_dt=1e-3, method="euler")
    assert np.max(np.abs(r["u"] - clean["u"])) > 0.1  # ... while the controller did see the noise


def test_a_sampled_controller_without_noise_tracks_like_the_continuous_one():
    loop = fuzzydob.paper_example(1, "state-gain")
    cont = fuzzydob.metrics(simulate(loop, 30.0))["rms_e1_last10s"]
    sampled = fuzzydob.metrics(simulate(_with(loop, Measurement(sample_time=0.002)), 30.0))["rms_e1_last10s"]
    assert sampled == pytest.approx(cont, rel=0.02)


@pytest.mark.parametrize("kwargs, match", [
    ({"sample_time": 0.0}, "measurement.sample_time: must be > 0"),
    ({"noise_std": -0.1}, "measurement.noise_std: must be >= 0"),
    ({"seed": -1}, "measurement.seed"),
])
def test_invalid_measurements_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Measurement(**kwargs)


def test_measurement_consistency_with_the_loop_and_the_step():
    with pytest.raises(ValueError, match="need 1 or n = 3 values"):
        _with(fuzzydob.paper_example(1), Measurement(noise_std=(0.1, 0.1)))
    with pytest.raises(ValueError, match="whole number of steps"):
        simulate(_with(fuzzydob.paper_example(1), Measurement(sample_time=0.0015)), 1.0)


def test_a_noisy_sample_below_g_min_is_named_as_such():
    """The controller divides by g at its (noisy) sample: that is what fell below g_min."""
    import dataclasses

    loop = dataclasses.replace(fuzzydob.paper_example(1), measurement=Measurement(sample_time=0.01, noise_std=0.5, seed=2))
    r = simulate(loop, t_final=5.0, g_min=1.5)
    assert r.status is fuzzydob.Status.SINGULAR_GAIN
    assert r.message.startswith("|g(x)| fell below g_min = 1.5 at t = ")
