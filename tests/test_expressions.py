"""Components written as expressions: safe parsing, symbolic k_dot, and the shipped paper files."""

import pickle

import numpy as np
import pytest
import sympy as sp

import fuzzydob
from fuzzydob import config, simulate
from fuzzydob.engine import codegen as _compile
from fuzzydob.authoring.expressions import ExpressionDisturbance, ExpressionPlant, ExpressionReference, parse
from fuzzydob.paper import experiment_file

X = {f"x{i}": sp.Symbol(f"x{i}", real=True) for i in (1, 2, 3)}


@pytest.mark.parametrize("text, message", [
    ("x1 ^ 2", "'^' is not a power: write '**'"),
    ("y + 1", "unknown symbol 'y'"),
    ("x4", "unknown symbol 'x4' (did you mean 'x3'?); allowed: pi, x1, x2, x3"),
    ("sinn(x1)", "unknown function 'sinn'"),
    ("__import__('os').system('true')", "unknown function"),
    ("__import__('os')", "unknown function '__import__'"),
    ("x1.real", "Attribute is not allowed"),
    ("[x1]", "List is not allowed"),
    ("lambda: 1", "Lambda is not allowed"),
    ("sin(x=1)", "unknown function 'sin'"),
    ("x1 < 2", "Compare is not allowed"),
    ("x1 +", "cannot parse"),
    ("'text'", "Constant is not allowed"),
])
def test_parsing_rejects_everything_outside_the_whitelist(text, message):
    with pytest.raises(ValueError) as info:
        parse(text, X, "plant.f")
    assert str(info.value).startswith("plant.f: ") and message in str(info.value)


def test_parsing_builds_the_expected_sympy_expression():
    x1, x2 = X["x1"], X["x2"]
    assert parse("x2**3*x3 + sin(x1**2*x2)", X, "f") == x2**3 * X["x3"] + sp.sin(x1**2 * x2)
    assert parse("-abs(x1) / 2 + pi", X, "f") == -sp.Abs(x1) / 2 + sp.pi
    assert parse("x1 < 1 and not x2 >= 0", X, "c", condition=True) == sp.And(x1 < 1, sp.Not(x2 >= 0))
    with pytest.raises(ValueError, match="must be a condition"):
        parse("x1 + 1", X, "c", condition=True)


def test_symbolic_k_dot_is_the_chain_rule():
    dist = ExpressionDisturbance(n=3, regimes=({"d": "0"},), D_expr="0", phi_expr="1.5*abs(x1**3) + x2**2")
    rng = np.random.default_rng(2)
    for x in rng.normal(size=(20, 3)):
        assert dist.phi_dot(x) == pytest.approx(4.5 * x[0] * abs(x[0]) * x[1] + 2 * x[1] * x[2])
    assert not dist.phi_depends_on_last_state(3)
    needs = ExpressionDisturbance(n=2, regimes=({"d": "0"},), D_expr="0", phi_expr="abs(x2)")
    assert needs.phi_depends_on_last_state(2)


def test_state_gain_observer_with_phi_of_x_n_needs_the_differentiator():
    data = config.read(experiment_file(2))
    data["disturbance"]["phi"] = "m*abs(x2)"
    with pytest.raises(ValueError, match="observer.kdot: the state-gain observer needs k_dot"):
        config.from_dict(data)
    data["observer"]["kdot"] = {"type": "levant", "L": 20.0}
    loop, _ = config.from_dict(data)
    assert simulate(loop, 2.0).ok


@pytest.mark.parametrize("example", [1, 2])
def test_shipped_files_reproduce_the_built_in_examples(example):
    loop, settings = config.load(experiment_file(example))
    assert settings == fuzzydob.Settings()
    a = simulate(loop, 30.0)
    b = simulate(fuzzydob.paper_example(example), 30.0)
    # every column but "branch": the expression form numbers regimes 0, 1, 2 in file order
    keep = [i for i, name in enumerate(a.names) if name != "branch"]
    assert a.names == b.names
    np.testing.assert_allclose(a.data[:, keep], b.data[:, keep], rtol=1e-10, atol=1e-10)
    assert a.switch_events == b.switch_events


def test_parameter_values_are_run_time_data():
    loop, _ = config.load(experiment_file(2))
    module = _compile.load(loop)
    other, _ = config.load(experiment_file(2), ["plant.parameters.f1=-0.9", "disturbance.parameters.m=2.5"])
    assert _compile.load(other) is module
    assert not np.allclose(simulate(loop, 3.0)["x1"], simulate(other, 3.0)["x1"])


def test_expression_reference_derivatives():
    ref = ExpressionReference("A*sin(w*t) + 0.1*t**2", parameters={"A": 2.0, "w": 3.0})
    d = ref.derivatives(0.7, 3)
    assert d == pytest.approx([2 * np.sin(2.1) + 0.049, 6 * np.cos(2.1) + 0.14, -18 * np.sin(2.1) + 0.2, -54 * np.cos(2.1)])


def test_expression_components_pickle_and_round_trip():
    loop, settings = config.load(experiment_file(1))
    again = pickle.loads(pickle.dumps(loop))
    assert again == loop and again.plant.f([0.1, 0.2, 0.3]) == loop.plant.f([0.1, 0.2, 0.3])
    loop2, settings2 = config.from_dict(config.to_dict(loop, settings))
    assert loop2 == loop and settings2 == settings


@pytest.mark.parametrize("kwargs, message", [
    ({"g_expr": "0*x1"}, "plant.g: the control gain must not be identically zero"),
    ({"parameters": {"x1": 1.0}}, "plant.parameters: 'x1' is already a state"),
    ({"parameters": {"a": "big"}}, "plant.parameters.a: must be a finite number"),
    ({"n": 0}, "plant.n: must be an integer >= 1"),
])
def test_invalid_expression_plants(kwargs, message):
    with pytest.raises(ValueError) as info:
        ExpressionPlant(**{"n": 2, "f_expr": "x1", "g_expr": "1", **kwargs})
    assert message in str(info.value)


def test_filtered_error_from_q_and_basis_inputs_in_a_file():
    data = config.read(experiment_file(1))
    data["filtered_error"] = {"q": 2.0}
    loop, _ = config.from_dict(config.apply_overrides(data, ["basis.inputs=[1, 2]"]))
    assert loop.filtered_error.lambdas == (4.0, 4.0)
    assert loop.basis.inputs == (1, 2)
    assert simulate(loop, 2.0).ok
    with pytest.raises(ValueError, match="filtered_error.q: must be > 0"):
        config.from_dict({**data, "filtered_error": {"q": -1}})
    with pytest.raises(ValueError, match="give either lambdas or q"):
        config.load(experiment_file(1), ["filtered_error.q=2"])
    with pytest.raises(ValueError, match="basis.inputs: the plant has states x1..x3"):
        config.load(experiment_file(1), ["basis.inputs=[4]"])
