"""The controller as a discrete-time object: driven by the samples of a fixed-step run of the same
loop with a measurement of that sample time, it gives the run's controller states, ``u`` and
``D_hat`` (to 1e-12; the step repeats the solver's arithmetic, so they agree to the bit here)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import fuzzydob
from fuzzydob import layout
from fuzzydob.discrete import CONTROLLER_BLOCKS, ControllerError, DiscreteController
from fuzzydob.io import config

ROOT = Path(__file__).resolve().parents[1]


def _worst_gap(loop, T, dt, method, t_final=30.0):
    """The largest difference between a sampled fixed-step run and the controller fed its samples,
    over the controller's states, ``u`` and ``D_hat`` at every sample."""
    sampled = dataclasses.replace(loop, measurement=fuzzydob.Measurement(sample_time=T))
    r = fuzzydob.simulate(sampled, t_final=t_final, dt=dt, record_dt=T, method=method)
    assert r.ok, r.message
    ctl = fuzzydob.controller(loop, sample_time=T, dt=dt, method=method)
    sl = layout.block_slices(loop.sizes)
    own = [loop.state_names[i] for b in CONTROLLER_BLOCKS for i in range(*sl[b])]
    assert list(ctl.state) == own
    gaps = []
    for k, t in enumerate(r.t):
        y = [r["x1"][k]] if loop.state_observer is not None else [r[f"x{i + 1}"][k] for i in range(loop.n)]
        u = ctl.step(t, y)
        state = ctl.state
        gaps.append(max([abs(u - r["u"][k]), abs(ctl.signal("d_hat") - r["d_hat"][k])]
                        + [abs(state[name] - r[name][k]) for name in own]))
    return max(gaps), len(r.t)


@pytest.mark.parametrize("method", ["rk4", "euler"])
@pytest.mark.parametrize("example", [1, 2])
def test_fed_the_samples_of_a_sampled_run_it_is_that_run_value_for_value(example, method):
    gap, samples = _worst_gap(fuzzydob.paper_example(example), T=0.01, dt=1e-3, method=method)
    assert samples == 3001 and gap <= 1e-12


@pytest.mark.parametrize("method", ["rk4", "euler"])
def test_an_experiment_file_and_the_set_invariance_observer(method):
    loop, settings = config.from_dict(config.read(ROOT / "src" / "fuzzydob" / "experiments" / "example2.toml"))
    loop = dataclasses.replace(loop, observer=fuzzydob.SetInvarianceObserver(c2=5.5))
    gap, _ = _worst_gap(loop, T=5 * settings.dt, dt=settings.dt, method=method)
    assert gap <= 1e-12


def test_output_feedback_reads_y_and_carries_its_state_observer():
    loop = fuzzydob.paper_example(1)
    loop = dataclasses.replace(loop, state_observer=fuzzydob.HighGainObserver(epsilon=0.005, saturation=(1.31, 1.26, 1.85)))
    gap, _ = _worst_gap(loop, T=1e-3, dt=1e-4, method="rk4", t_final=5.0)
    assert gap <= 1e-12
    ctl = fuzzydob.controller(loop, sample_time=1e-3, dt=1e-4)
    assert {"x1_hat", "x2_hat", "x3_hat"} <= set(ctl.state)
    with pytest.raises(ValueError, match=r"y: the controller reads y = x1 \(the loop has a state observer\): 1 number"):
        ctl.step(0.0, [0.5, 1.0, 0.5])


def test_reset_starts_again_and_gives_the_same_samples():
    ctl = fuzzydob.make_step(fuzzydob.paper_example(1), sample_time=1e-3)
    assert isinstance(ctl, DiscreteController) and ctl.dt == 1e-3 and np.isnan(ctl.u)
    xs = [[0.5, 1.0, 0.5], [0.51, 0.99, 0.45], [0.52, 0.97, 0.4]]
    first = [ctl.step(k * 1e-3, x) for k, x in enumerate(xs)]
    W = ctl.state["W1"]
    ctl.reset()
    assert ctl.state["W1"] == 0.0
    assert [ctl.make_step(k * 1e-3, x) for k, x in enumerate(xs)] == first and ctl.state["W1"] == W
    assert ctl.u == first[-1]


def test_bad_use_is_refused_with_the_reason():
    loop = fuzzydob.paper_example(1)
    ctl = fuzzydob.controller(loop, sample_time=0.01, dt=1e-3)
    ctl.step(1.0, [0.5, 1.0, 0.5])  # the first sample sets the clock
    with pytest.raises(ValueError, match=r"t: goes backwards, 0.5 after 1"):
        ctl.step(0.5, [0.5, 1.0, 0.5])
    with pytest.raises(ValueError, match=r"the next sample is at t = 1.01, got 1.02"):
        ctl.step(1.02, [0.5, 1.0, 0.5])
    with pytest.raises(ValueError, match=r"y: the controller reads the state x1 ... x3: 3 number\(s\), got shape \(2,\)"):
        ctl.step(1.01, [0.5, 1.0])
    with pytest.raises(ValueError, match="y: must be finite"):
        ctl.step(1.01, [0.5, np.nan, 0.5])
    with pytest.raises(ValueError, match="must be a whole number of steps dt"):
        fuzzydob.controller(loop, sample_time=0.01, dt=3e-3)
    with pytest.raises(ValueError, match="method: must be one of rk4, euler"):
        fuzzydob.controller(loop, sample_time=0.01, method="dopri5")
    with pytest.raises(ValueError, match="sample_time: the loop has no measurement.sample_time"):
        fuzzydob.controller(loop)
    with pytest.raises(ValueError, match="noise_std"):
        fuzzydob.controller(dataclasses.replace(loop, measurement=fuzzydob.Measurement(sample_time=0.01, noise_std=0.1)))
    with pytest.raises(ValueError, match="reference: must be built-in or input, got 'given'"):
        fuzzydob.controller(loop, sample_time=0.01, reference="given")
    with pytest.raises(ValueError, match="g_min: must be >= 0"):
        fuzzydob.controller(loop, sample_time=0.01, g_min=-1.0)
    with pytest.raises(KeyError, match="'d': a signal of the plant, which the controller does not see"):
        ctl.signal("d")
    with pytest.raises(KeyError, match="'x9': the signals are"):
        ctl.signal("x9")
    singular = fuzzydob.controller(dataclasses.replace(
        fuzzydob.paper_example(2), plant=fuzzydob.LinearPlant(a0=0.0, a=(0.0, 0.0), b=1e-12)), sample_time=0.01)
    with pytest.raises(ControllerError, match="fell below g_min"):
        singular.step(0.0, [0.5, 0.0])


def test_a_file_gives_its_sample_time(tmp_path):
    data = config.read(ROOT / "src" / "fuzzydob" / "experiments" / "example1.toml")
    data["measurement"] = {"type": "sampled", "sample_time": 0.005}
    ctl = fuzzydob.controller(data)
    assert ctl.sample_time == 0.005 and ctl.dt == 0.005 and ctl.n_sub == 1


@pytest.mark.parametrize("observer", ["state-gain", "set-invariance", "eso"])
def test_the_compiled_step_is_its_numpy_twin(observer):
    """Against :func:`fuzzydob.discrete.numpy_step` (ClosedLoop.evaluate, an independent reading of
    the equations), over 100 samples of measurements along a run of Example 1."""
    from fuzzydob.discrete import numpy_step

    loop = fuzzydob.paper_example(1, observer)
    run = fuzzydob.simulate(loop, t_final=1.0, dt=1e-3, record_dt=0.01)
    ctl = fuzzydob.controller(loop, sample_time=0.01, dt=1e-3)
    s, held = loop.initial_state(), np.zeros(3 + loop.n)
    for k in range(100):
        y = [run[f"x{i + 1}"][k] for i in range(loop.n)]
        u = ctl.step(k * 0.01, y)
        u_np, sig = numpy_step(ctl.loop, s, y, k, 0.0, 1e-3, 10, "rk4", held)
        assert u == pytest.approx(u_np, rel=1e-10, abs=1e-10)
        assert ctl.signal("d_hat") == pytest.approx(sig["d_hat"], rel=1e-10, abs=1e-10)
    np.testing.assert_allclose(list(ctl.state.values()), np.concatenate(
        [s[slice(*layout.block_slices(loop.sizes)[b])] for b in CONTROLLER_BLOCKS]), rtol=1e-10, atol=1e-10)


def test_the_reference_as_an_input_is_the_built_in_one_read_at_each_sample():
    """With ``reference="input"`` the reference's values at each sample, held over the period: a
    sampled controller reads its built-in reference at the sample's time too, so fed the built-in
    reference's values the two agree (to the rounding of its numpy twin's derivatives)."""
    loop = fuzzydob.paper_example(2)
    built_in = fuzzydob.controller(loop, sample_time=0.01, dt=1e-3)
    fed = fuzzydob.controller(loop, sample_time=0.01, dt=1e-3, reference="input")
    assert fed.reference_input and not built_in.reference_input
    run = fuzzydob.simulate(loop, t_final=5.0, dt=1e-3, record_dt=0.01)
    for k, t in enumerate(run.t):
        x = [run["x1"][k], run["x2"][k]]
        u = built_in.step(t, x)
        assert fed.step(t, x, loop.reference.derivatives(t, loop.n)) == pytest.approx(u, rel=1e-10, abs=1e-12)
    with pytest.raises(ValueError, match=r"y_d: the controller reads the reference as an input: y_d and its 2 derivatives"):
        fed.step(run.t[-1] + 0.01, [0.0, 0.0])
    with pytest.raises(ValueError, match="the loop's reference is built in"):
        built_in.step(run.t[-1] + 0.01, [0.0, 0.0], [0.0, 0.0, 0.0])


def test_an_actuator_s_state_is_the_controller_s_own_and_its_samples_are_the_run_s():
    """The controller carries its actuator's model: the state ``u_a`` of a rate-limited actuator
    advances between samples with the held ``u``, the observer is fed ``g u_applied``, and the
    anti-windup system's ``chi`` is one of the controller's own states."""
    base = fuzzydob.paper_example(1)
    loop = dataclasses.replace(base, controller=dataclasses.replace(base.controller, anti_windup=True),
                               actuator=fuzzydob.Actuator(u_max=6.0, tau=0.02, rate_max=150.0, dead_zone=(-0.2, 0.3),
                                                          quantum=0.01))
    gap, samples = _worst_gap(loop, T=0.01, dt=1e-3, method="rk4", t_final=5.0)
    assert samples == 501 and gap <= 1e-12
    state = fuzzydob.controller(loop, sample_time=0.01, dt=1e-3).state
    assert list(state)[-2:] == ["u_a", "chi"]
