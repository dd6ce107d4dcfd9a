import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fuzzydob
from fuzzydob import Result, Status, metrics


def _synthetic(e1, u, t):
    loop = fuzzydob.paper_example(2, observer="none")
    names = ("t", *loop.state_names, *loop.signal_names)
    data = np.zeros((len(t), len(names)))
    data[:, 0] = t
    data[:, names.index("e1")] = e1
    data[:, names.index("u")] = u
    data[:, names.index("d_hat")] = 0.25
    data[:, names.index("D")] = 1.0
    return Result(t=t, data=data, names=names, status=Status.OK, message="completed", t_end=float(t[-1]) if len(t) else 0.0,
                  switch_events=4, final_state=np.zeros(0), loop=loop, settings=fuzzydob.Settings())


def test_metrics_of_known_signals():
    t = np.linspace(0.0, 30.0, 30001)
    e1 = np.where(t < 20.0, 5.0, 0.1 * np.sin(2 * np.pi * t))  # large until 20 s, then a small sinusoid
    u = np.full_like(t, -2.0)
    m = metrics(_synthetic(e1, u, t))
    assert m["rms_e1_last10s"] == pytest.approx(0.1 / math.sqrt(2), rel=1e-3)
    assert m["max_abs_e1_last10s"] == pytest.approx(0.1, rel=1e-6)
    assert m["iae_e1"] == pytest.approx(5.0 * 20.0 + 0.1 * 10.0 * 2 / np.pi, rel=1e-3)
    assert m["max_abs_u"] == 2.0
    assert m["control_energy"] == pytest.approx(4.0 * 30.0)
    assert m["switch_events"] == 4
    assert m["final_D_error"] == -0.75
    assert metrics(_synthetic(e1, u, t), window=15.0)["max_abs_e1_last10s"] == 5.0


def test_window_must_be_positive():
    t = np.linspace(0, 1, 11)
    with pytest.raises(ValueError, match="window"):
        metrics(_synthetic(t, t, t), window=0.0)


def test_tracking_verdict_of_the_paper_runs():
    """The verdict of docs/outputs.md: both examples track with each of the paper's observers;
    Example 2 without one completes but does not track, Example 1 without one diverges."""
    for ex in (1, 2):
        for obs in ("state-gain", "set-invariance", "constant-gain"):
            assert metrics(fuzzydob.simulate(fuzzydob.paper_example(ex, observer=obs)))["tracking"] is True, (ex, obs)
    r = fuzzydob.simulate(fuzzydob.paper_example(2, observer="none"))
    assert r.ok and metrics(r)["tracking"] is False
    assert metrics(fuzzydob.simulate(fuzzydob.paper_example(1, observer="none")))["tracking"] is False


def test_tracking_verdict_rule():
    from fuzzydob.metrics import TRACKING_FRACTION, tracks

    assert tracks(True, TRACKING_FRACTION * 0.9, 1.0) and not tracks(True, TRACKING_FRACTION * 1.1, 1.0)
    assert not tracks(False, 0.0, 1.0) and not tracks(True, float("nan"), 1.0)
    assert tracks(True, 0.1, 0.0) and not tracks(True, 0.3, 0.0)  # a zero reference: the scale is 1


def test_metrics_of_an_empty_record_and_of_one_row():
    """A run that stopped at t = 0 records nothing: every measure is NaN, and it does not track."""
    empty = _synthetic(np.zeros(0), np.zeros(0), np.zeros(0))
    m = metrics(empty)
    assert m["tracking"] is False and m["switch_events"] == 4 and m["window"] == 10.0
    for key in ("rms_e1_last10s", "max_abs_e1_last10s", "iae_e1", "max_abs_u", "control_energy", "final_D_error"):
        assert math.isnan(m[key]), key
    assert list(m) == list(metrics(_synthetic(np.ones(3), np.ones(3), np.arange(3.0))))  # the same keys
    one = metrics(_synthetic(np.array([0.5]), np.array([-2.0]), np.array([0.0])))
    assert one["rms_e1_last10s"] == 0.5 and one["iae_e1"] == 0.0 and one["control_energy"] == 0.0 and one["max_abs_u"] == 2.0


def _same(a: dict, b: dict) -> bool:
    """Equal dicts, key order included, NaN equal to NaN, numbers to the bit."""
    def same(x, y):
        if isinstance(x, float) and isinstance(y, float):
            return (math.isnan(x) and math.isnan(y)) or x == y
        return type(x) is type(y) and x == y
    return list(a) == list(b) and all(same(a[k], b[k]) for k in a)


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_the_compiled_reduction_is_numpys_to_the_bit(data):
    """metrics.reduce_record, which studies use, against metrics() on the same record: every
    measure to the bit, on records of any length (numpy's pairwise sums change form at 8 and 128
    numbers), uniform or not in time, with any window."""
    from fuzzydob.metrics import RECORD_COLUMNS, RECORD_MEASURES, record_columns, record_params, reduce_record

    n = data.draw(st.integers(1, 700))
    scale = data.draw(st.floats(1e-6, 1e6))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    t = np.cumsum(rng.uniform(0.001, 0.02, n)) if data.draw(st.booleans()) else np.linspace(0.0, 0.01 * (n - 1), n)
    r = _synthetic(scale * rng.standard_normal(n), scale * rng.standard_normal(n), t)
    r.data[:, r.names.index("y_d")] = rng.standard_normal(n)
    r.data[:, r.names.index("d_hat")] = rng.standard_normal(n)
    window = data.draw(st.sampled_from([10.0, 1.0, 0.05, 1e3]))
    expected = metrics(r, window)
    out, work = np.empty(len(RECORD_MEASURES)), np.empty(n)
    assert RECORD_COLUMNS == ("e1", "u", "y_d", "d_hat", "D")
    cols = np.array([*(r.names.index(k) for k in ("e1", "u", "y_d", "d_hat", "D")), -1])  # no actuator, no state observer
    assert np.array_equal(record_columns(r.loop), cols)
    reduce_record(r.data, cols, record_params(r.loop, window), work, out)
    got = dict(zip(RECORD_MEASURES, out.tolist()))
    for key in RECORD_MEASURES[:6]:
        assert got[key] == expected[key], key
    assert all(math.isnan(got[k]) for k in RECORD_MEASURES[7:])  # no actuator, no state observer: not measured
    assert got["peak_y_d"] == float(np.max(np.abs(r["y_d"])))


@pytest.mark.xdist_group("ex1-state-gain-diagonal")
@pytest.mark.parametrize("method, window", [("rk4", 10.0), ("rk4", 0.5), ("dopri5", 10.0)])
def test_run_metrics_is_metrics_of_the_run(method, window):
    """simulate.run_metrics, what a study runs, is metrics(run(...)) key for key and to the bit,
    for a run that completes (compiled reduction) and for one that stops (through the result)."""
    import dataclasses

    from fuzzydob.simulate import Settings, run, run_metrics

    loop = fuzzydob.paper_example(1, observer="state-gain")
    cfg = Settings(t_final=3.0, method=method)
    assert _same(run_metrics(loop, cfg, window), metrics(run(loop, cfg), window))
    stops = dataclasses.replace(cfg, state_bound=10.5)  # the observer state zeta_hat leaves |s_i| <= 10.5 on the way
    assert run(loop, stops).status is not Status.OK
    assert _same(run_metrics(loop, stops, window, scratch={}), metrics(run(loop, stops), window))


def _output_feedback_behind_an_actuator(u_max):
    """A loop with both a state observer and an actuator: every column the extra measures read."""
    import dataclasses

    from conftest import CATALOGUE

    return dataclasses.replace(CATALOGUE["ex2-high-gain-saturated-full-model"], actuator=fuzzydob.Actuator(u_max=u_max))


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_the_compiled_measures_of_an_actuator_and_a_state_observer_are_numpys_to_the_bit(data):
    """max |u_applied|, the time saturated and the estimate's errors, against metrics() on the same
    record: any length, saturation level and window, NaN in an estimate included (np.max's NaN)."""
    from fuzzydob.metrics import RECORD_MEASURES, record_columns, record_params, reduce_record, reduced

    u_max = data.draw(st.sampled_from([0.5, 1.0, 3.0]))
    loop = _output_feedback_behind_an_actuator(u_max)
    names = ("t", *loop.state_names, *loop.signal_names)
    n = data.draw(st.integers(1, 400))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    t = np.cumsum(rng.uniform(0.001, 0.02, n))
    rec = rng.standard_normal((n, len(names))) * data.draw(st.floats(0.1, 10.0))
    rec[:, 0] = t
    for name in ("x2_hat", "x1", "u", "u_applied"):  # numpy's NaN, and inf, where they may appear
        if data.draw(st.booleans()):
            rec[rng.integers(n), names.index(name)] = data.draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    if data.draw(st.booleans()):  # exactly at the saturation level: not saturated (|u| > u_max)
        rec[rng.integers(n), names.index("u")] = data.draw(st.sampled_from([u_max, -u_max]))
    r = Result(t=t, data=rec, names=names, status=Status.OK, message="completed", t_end=float(t[-1]), switch_events=0,
               final_state=np.zeros(0), loop=loop, settings=fuzzydob.Settings())
    window = data.draw(st.sampled_from([10.0, 1.0, 0.05]))
    expected = metrics(r, window)
    out, work = np.empty(len(RECORD_MEASURES)), np.empty(n)
    reduce_record(rec, record_columns(loop), record_params(loop, window), work, out)
    measures, x_hat = reduced(loop, out)
    assert set(measures) == {*RECORD_MEASURES[:6], "peak_y_d", "max_abs_u_applied", "time_saturated"}
    for key, value in measures.items():
        want = float(np.max(np.abs(r["y_d"]))) if key == "peak_y_d" else expected[key]
        assert value == want or (math.isnan(value) and math.isnan(want)), key
    got = dict(zip(("max_abs_x_hat_error", "max_abs_x_hat_error_last10s"), x_hat))
    for key, value in got.items():
        assert value == expected[key] or (math.isnan(value) and math.isnan(expected[key])), key
    assert expected["time_saturated"] > 0.0 or n < 2 or np.all(~(np.abs(r["u"]) > u_max))


def test_a_completed_run_with_a_state_observer_or_an_actuator_is_reduced_by_compiled_code_to_its_metrics():
    """run_metrics of output feedback and of a loop behind an actuator: metrics() of the run, to the bit."""
    import dataclasses

    from conftest import CATALOGUE

    from fuzzydob.simulate import Settings, run_metrics

    cfg = Settings(t_final=2.0)
    ex1 = fuzzydob.paper_example(1, observer="state-gain")
    simulate_mod = sys.modules["fuzzydob.simulate"]
    for loop in (CATALOGUE["ex1-high-gain-sampled"], dataclasses.replace(ex1, actuator=fuzzydob.Actuator(u_max=6.0)),
                 _output_feedback_behind_an_actuator(4.0)):
        r = fuzzydob.simulate(loop, 2.0)
        assert r.ok
        expected = metrics(r)
        with pytest.MonkeyPatch.context() as mp:  # no Result is reduced: metrics() is never called
            mp.setattr(simulate_mod.metrics_mod, "metrics", lambda *a, **k: pytest.fail("reduced through a Result"))
            got = run_metrics(loop, cfg)
        assert _same(got, expected)


def test_the_compiled_reduction_refuses_what_it_could_not_read():
    """reduce_record checks its arguments before the compiled code, which checks no index."""
    from fuzzydob.metrics import RECORD_MEASURES, record_columns, record_params, reduce_record

    r = _synthetic(np.ones(5), np.ones(5), np.arange(5.0))
    cols, params = record_columns(r.loop), record_params(r.loop, 10.0)
    out, work = np.empty(len(RECORD_MEASURES)), np.empty(5)
    reduce_record(r.data, cols, params, work, out)
    assert out[0] == 1.0
    width = r.data.shape[1]
    for bad_cols in (cols[:5], np.array([*cols[:5], width]), np.array([*cols, 1, -1]), cols.astype(np.int32)):
        with pytest.raises(ValueError, match=f"cols: .* are not record_columns of a record of {width} columns"):
            reduce_record(r.data, bad_cols, params, work, out)
    for name, args in (("out", (r.data, cols, params, work, np.empty(7))), ("work", (r.data, cols, params, np.empty(4), out)),
                       ("params", (r.data, cols, np.array([10.0]), work, out)),
                       ("rec", (r.data[:0], cols, params, work, out)), ("rec", (r.data.astype(np.float32), cols, params, work, out))):
        with pytest.raises(ValueError, match=f"^{name}: "):
            reduce_record(*args)
