"""Plants and disturbances from plain Python functions."""

import math
from fractions import Fraction

import numpy as np
import pytest

from fuzzydob.engine import codegen as _compile
from fuzzydob import (
    AdaptiveFuzzyController, ClosedLoop, FilteredError, FunctionDisturbance, FunctionPlant, LinearPlant,
    SetInvarianceObserver, SinusoidalDisturbance, StateGainObserver, simulate,
)


def spring_f(x):
    return -2.0 * x[0] - 0.3 * x[1] * abs(x[1])


def spring_g(x):
    return 1.0 + 0.5 * math.cos(x[0])


def friction(x, t):
    return 0.8 * math.tanh(5.0 * x[1]) + 0.4 * math.sin(t)


def friction_bound(x):
    return 0.4


def _loop(plant, dist, observer=None) -> ClosedLoop:
    return ClosedLoop(
        plant=plant, disturbance=dist, observer=observer or SetInvarianceObserver(c2=6.0), x0=(0.3, 0.0),
        controller=AdaptiveFuzzyController(c1=3.0, gamma=1.0, Gamma=2.0), filtered_error=FilteredError((1.0,)),
    )


def test_compiled_python_functions_equal_their_python_evaluation():
    loop = _loop(FunctionPlant(2, spring_f, spring_g), FunctionDisturbance(friction, friction_bound))
    rng = np.random.default_rng(9)
    for _ in range(50):
        s = rng.normal(size=loop.initial_state().size)
        t = rng.uniform(0, 20)
        ds, sig = loop.evaluate(t, s)
        status, ds_c, sig_c = _compile.evaluate(loop, t, s)
        np.testing.assert_allclose(ds_c, ds, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sig_c, [sig[k] for k in loop.signal_names], rtol=1e-12, atol=1e-12)
    assert simulate(loop, 10.0).ok


def test_functions_and_built_in_components_give_the_same_run():
    built_in = _loop(LinearPlant(a=(-1.0, -0.5), b=2.0), SinusoidalDisturbance(amplitude=0.7, omega=1.3))
    python = _loop(
        FunctionPlant(2, lambda x: -1.0 * x[0] - 0.5 * x[1], lambda x: 2.0),
        FunctionDisturbance(lambda x, t: 0.7 * math.sin(1.3 * t), lambda x: 0.7 * 1.3),
    )
    np.testing.assert_allclose(simulate(python, 10.0).data, simulate(built_in, 10.0).data, rtol=1e-12, atol=1e-12)


def test_a_function_numba_cannot_compile_is_named_with_the_reason():
    def uses_fractions(x):
        return float(Fraction(1, 3)) * x[0]

    with pytest.raises(ValueError) as info:
        FunctionPlant(2, uses_fractions, spring_g)
    msg = str(info.value)
    assert msg.startswith("plant.f: the function 'test_a_function_numba_cannot_compile_is_named_with_the_reason.<locals>.uses_fractions' could not be compiled with numba: ")
    assert "Fraction" in msg
    assert len(msg.splitlines()) == 1
    with pytest.raises(ValueError, match="plant.g: must be a Python function"):
        FunctionPlant(2, spring_f, 3.0)


def test_phi_without_its_derivative_needs_the_differentiator():
    dist = FunctionDisturbance(friction, lambda x: 0.4 + abs(x[0]))
    with pytest.raises(ValueError, match="observer.kdot"):
        _loop(FunctionPlant(2, spring_f, spring_g), dist, StateGainObserver(k0=3.0))
    with_derivative = FunctionDisturbance(friction, lambda x: 0.4 + abs(x[0]), phi_dot_fn=lambda x: math.copysign(1.0, x[0]) * x[1])
    assert simulate(_loop(FunctionPlant(2, spring_f, spring_g), with_derivative, StateGainObserver(k0=3.0)), 5.0).ok


def test_a_run_of_python_functions_writes_its_files_and_names_the_functions(tmp_path):
    from fuzzydob import config
    from fuzzydob.front.report import write_run

    loop = _loop(FunctionPlant(2, spring_f, spring_g), FunctionDisturbance(friction, friction_bound))
    write_run(simulate(loop, 1.0), tmp_path, "python functions")
    text = (tmp_path / "config.toml").read_text()
    assert 'type = "python"' in text and "spring_f" in text
    with pytest.raises(ValueError, match="plant: type 'python' names Python functions; a file cannot load them"):
        config.load(tmp_path / "config.toml")
