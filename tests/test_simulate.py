import sys

import numpy as np
import pytest

import fuzzydob
from fuzzydob import LinearPlant, Settings, Status, simulate
from fuzzydob.engine import codegen as _compile

from conftest import CATALOGUE


def test_result_api_and_record_grid():
    r = simulate(fuzzydob.paper_example(1), t_final=2.0, dt=1e-3, record_dt=0.05)
    assert r.status is Status.OK and r.ok and r.t_end == 2.0
    np.testing.assert_allclose(r.t, np.arange(41) * 0.05, atol=1e-12)
    np.testing.assert_array_equal(r["y"], r["x1"])
    np.testing.assert_allclose(r["e1"], r["x1"] - r["y_d"], atol=1e-15)
    for name in ("t", "x1", "x3", "y_d", "e1", "e_f", "u", "d", "D", "d_hat", "w_norm", "g_x1", "zeta_hat", "W5"):
        assert name in r
    with pytest.raises(KeyError, match="available"):
        r["nope"]


def test_a_diverging_run_stops_with_its_time_and_keeps_the_record():
    r = simulate(fuzzydob.paper_example(1, observer="none"), t_final=10.0)
    assert r.status is Status.DIVERGED
    assert 1.0 < r.t_end < 10.0
    assert r.t[-1] <= r.t_end and len(r.t) > 100
    empty = [r.names.index("k"), r.names.index("k_dot")]  # no state-dependent gain: empty by design
    assert np.all(np.isfinite(np.delete(r.data, empty, axis=1))) and np.all(np.isnan(r.data[:, empty]))
    assert "diverged at t =" in r.message and "x = [" in r.message


def test_a_vanishing_control_gain_stops_the_run_before_dividing():
    loop = fuzzydob.ClosedLoop(**{**CATALOGUE["case2-jump-n2-none"].__dict__, "plant": LinearPlant(a=(-1.0, -1.0), b=1e-12)})
    r = simulate(loop, t_final=1.0)
    assert r.status is Status.SINGULAR_GAIN
    assert r.t_end == 0.0 and "t = 0 s" in r.message and "x = [0.2, 0]" in r.message


@pytest.mark.parametrize("kwargs, match", [
    ({"dt": 0.0}, "dt"), ({"dt": -1e-3}, "dt"), ({"dt": 40.0}, "dt"), ({"record_dt": 0.0015}, "record_dt"),
    ({"method": "rk45"}, "method"), ({"t_final": float("nan")}, "t_final"), ({"t_final": 1.0005}, "t_final"),
    ({"t_final": 1e308}, r"^simulation.t_final: 1e\+308 s is too many steps of dt = 0.001 s$"),
    ({"g_min": "0"}, "g_min"), ({"g_min": -1.0}, "g_min"), ({"method": "dopri5", "rtol": "1e-6"}, "rtol"),
])
def test_invalid_settings_are_rejected_with_the_field_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Settings(**{"t_final": 30.0, **kwargs})


def test_whole_numbers_are_floats_so_they_compile_nothing_new():
    """The solvers are compiled for float settings: an int tolerance or bound is made a float."""
    cfg = Settings(t_final=1.0, method="dopri5", rtol=1, atol=1, max_step=1, g_min=0, state_bound=100)
    assert all(type(getattr(cfg, k)) is float for k in ("rtol", "atol", "max_step", "g_min", "state_bound"))
    assert type(Settings(g_min=0).g_min) is float
    loop = fuzzydob.paper_example(1, observer="state-gain")
    simulate(loop, t_final=0.1, method="dopri5", rtol=1e-6)
    simulate(loop, t_final=0.1, method="dopri5", rtol=1, atol=1, max_step=1, g_min=0)
    simulate(loop, t_final=0.1, g_min=0)
    assert len(_compile.solvers().integrate.signatures) == 1
    assert len(_compile.solvers().integrate_fixed.signatures) == 1


def test_numbers_never_trigger_a_compilation():
    a = fuzzydob.paper_example(2, observer="state-gain")
    b = fuzzydob.ClosedLoop(**{**a.__dict__, "x0": (-0.3, 0.2), "controller": fuzzydob.AdaptiveFuzzyController(c1=9.0, gamma=0.1, Gamma=7.0)})
    module = _compile.load_solver(a, "entries")
    assert _compile.load_solver(b, "entries") is module
    assert _compile.load(b) is _compile.load(a)
    simulate(a, t_final=1.0, dt=1e-3)
    simulate(b, t_final=3.0, dt=2e-3, record_dt=0.02, method="euler")
    assert len(_compile.solvers().integrate_fixed.signatures) == 1  # the entries: one signature each, by construction


# test_a_second_process_loads_the_compiled_loop_from_the_cache (a first process compiles the
# solver and one variant of evaluate, a second loads the solver from the cache and compiles
# nothing) is part of test_engine.py's test_a_cold_start, the suite's one run on an empty cache.


def test_euler_and_rk4_agree_on_a_fine_step():
    loop = fuzzydob.paper_example(2, observer="set-invariance")
    a = simulate(loop, t_final=2.0, dt=1e-4, method="euler")
    b = simulate(loop, t_final=2.0, dt=1e-3, method="rk4")
    np.testing.assert_allclose(a["x1"], b["x1"], atol=1e-3)


def test_docstring_example_runs():
    import doctest

    from fuzzydob import simulate as module

    assert doctest.testmod(sys.modules[module.__module__], raise_on_error=True).attempted >= 1
