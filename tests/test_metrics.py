import math

import numpy as np
import pytest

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
