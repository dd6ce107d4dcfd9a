"""Components written as expressions: safe parsing, symbolic k_dot, and the shipped paper files."""

import pickle
import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import fuzzydob
from fuzzydob import config, simulate
from fuzzydob.engine import codegen as _compile
from fuzzydob.authoring.expressions import ExpressionDisturbance, ExpressionPlant, ExpressionReference, code, parse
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
    ({"parameters": {"a": 1.0}}, "plant.parameters.a: unused, no expression of the plant names it (its expressions use no parameters)"),
    ({"f_expr": "k*x1", "parameters": {"k": 1.0, "kk": 2.0}},
     "plant.parameters.kk: unused, no expression of the plant names it (did you mean 'k'?)"),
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


#: What the checks below bound is a hang, not a speed: exact arithmetic on these numbers would take
#: minutes and gigabytes.  1 s, the bound before, was exceeded (1.5 s) by a loaded worker's first parse.
HANG = 10.0


@pytest.mark.parametrize("text, message", [
    ("9**9**9", "the constant 9**9**9 is too large (about 10^(3.7e8)); numbers must stay within the float range"),
    ("x1 + 10**400", "the constant 10**400 is too large (about 10^(400))"),
    ("1" * 400 + "*x1", "the number 1111111111111111111111111...1111111111111111111111111 is too large (about 10^(399))"),
    ("x1 + 1e999", "the number 1e999 is too large (about 10^(999))"),
    ("-1e999*x2", "the number 1e999 is too large"),
    ("exp(1000)*x1", "the constant exp(1000) is too large (about 10^(434))"),
    ("1e308*10 + x1", "the constant 1e308*10 is too large (about 10^(309))"),
    ("sqrt(2)**(10**9)", "the constant sqrt(2)**(10**9) is too large (about 10^(1.5e8))"),
    ("(2*sqrt(-1))**(10**9)", "the constant (2*sqrt(-1))**(10**9) is too large"),
])
def test_numbers_beyond_the_float_range_are_refused_at_once(text, message):
    started = time.perf_counter()
    with pytest.raises(ValueError) as info:
        parse(text, X, "plant.f")
    assert str(info.value) == f"plant.f: {message}" or str(info.value).startswith(f"plant.f: {message}")
    assert time.perf_counter() - started < HANG  # refused, or taken in floating point, before it explodes


@pytest.mark.parametrize("text, value", [
    ("(1000001/1000000)**(10**8)", 2.6879827392112661e43),  # exactly it would have 6e8 digits: floating point
    ("9**-9**9", 0.0),                                        # below the float range: merely zero
    ("2**1023", 2.0**1023),
])
def test_powers_of_numbers_are_taken_in_floating_point_when_exact_arithmetic_would_explode(text, value):
    started = time.perf_counter()
    expr = parse(text, X, "plant.f")
    assert time.perf_counter() - started < HANG  # refused, or taken in floating point, before it explodes
    assert float(eval(code(expr))) == pytest.approx(value, rel=1e-12)


def test_integers_beyond_int64_are_printed_as_floats():
    """numba refuses an integer literal beyond int64."""
    assert code(parse("2**70*x1", X, "f")) == "1.1805916207174113e+21*v_x1"
    assert code(parse("x1/2**80", X, "f")) == "(8.2718061255302767e-25)*v_x1"
    assert code(parse("x1/2", X, "f")) == "(1/2)*v_x1"
    plant = ExpressionPlant(n=1, f_expr="x1*2**70", g_expr="1")
    assert plant.kernels()["plant_f"](np.array([2.0]), np.zeros(0)) == 2.0**71


@pytest.mark.parametrize("text, message", [
    ("x1+" * 3000 + "x1", "the expression is 9002 characters long; the limit is 2000"),
    ("(" * 500 + "x1" + ")" * 500, "cannot parse"),
    ("(" * 500 + "x1" + ")" * 500, "(too many nested parentheses)"),
    ("-" * 1500 + "x1", "the expression is nested 1501 deep; the limit is 50"),
    ("x1**" * 60 + "x1", "the expression is nested 61 deep; the limit is 50"),
    ("sin(" * 60 + "x1" + ")" * 60, "the expression is nested 61 deep; the limit is 50"),
])
def test_long_or_deep_expressions_are_refused_with_the_limit(text, message):
    with pytest.raises(ValueError) as info:
        parse(text, X, "plant.f")
    assert str(info.value).startswith("plant.f: ") and message in str(info.value)


def _deep(frames, call):
    return call() if frames == 0 else _deep(frames - 1, call)


def test_long_flat_sums_and_the_deepest_allowed_nesting_parse_even_deep_in_a_call_stack():
    """A run of + - (or * /) is one level, built without recursion; at the depth limit SymPy's
    derivatives and the printing still have room on the stack."""
    flat = "+".join(f"{i}*x1**{i % 7}" for i in range(200))
    assert _deep(300, lambda: parse(flat, X, "f")) == sum(i * X["x1"] ** (i % 7) for i in range(200))
    assert parse("x1*" * 600 + "x1", X, "f") == X["x1"] ** 601
    assert parse("x1 - x2 - x3 / x1 / x2", X, "f") == X["x1"] - X["x2"] - X["x3"] / X["x1"] / X["x2"]
    deepest = "sin(" * 49 + "x1" + ")" * 49
    dist = _deep(300, lambda: ExpressionDisturbance(n=2, regimes=({"d": deepest},), D_expr=deepest, phi_expr=deepest))
    assert _deep(300, dist.kernels)["dist_phi_dot"] is not None


@pytest.mark.parametrize("text, message", [
    ("2 + 1/(x1 - x1)", "the expression is undefined or not finite (2 + 1/(x1 - x1) reduces to zoo)"),
    ("log(0)*x1", "the expression is undefined or not finite (log(0)*x1 reduces to zoo*x1)"),
    ("0/0 + x1", "reduces to nan"),
    ("sqrt(-1)*x1", "the expression is undefined or not finite (sqrt(-1)*x1 reduces to I*x1)"),
    ("x1 + asin(2)", "the expression is undefined or not finite (asin(2) reduces to 1.5708 - 1.31696*I)"),
    ("(-8)**(1/3)", "reduces to 1.0 + 1.73205*I"),
    ("tan(pi/2)", "(tan(pi/2) reduces to zoo)"),
    ("min()", "(min() reduces to oo)"),
    ("sin()", "sin takes exactly 1 argument (0 given) (in 'sin()')"),
    ("atan2(x1)", "atan2 takes exactly 2 arguments (1 given)"),
])
def test_undefined_complex_or_infinite_expressions_are_refused(text, message):
    with pytest.raises(ValueError) as info:
        parse(text, X, "plant.g")
    assert str(info.value).startswith("plant.g: ") and message in str(info.value)


@pytest.mark.parametrize("text, message", [
    ("x1 < 1/(x1 - x1)", "the expression is undefined or not finite (1/(x1 - x1) reduces to zoo)"),
    ("x1 < sqrt(-1)", "(sqrt(-1) reduces to I)"),
    ("x1", "must be a condition such as 'eta < 0.5', got 'x1'"),
    ("x1 < 1 and x2", "'x2' is not a condition such as 'eta < 0.5' (in 'x1 < 1 and x2')"),
    ("not x2", "'x2' is not a condition"),
])
def test_bad_conditions_are_refused(text, message):
    with pytest.raises(ValueError) as info:
        parse(text, X, "disturbance.regimes[0].when", condition=True)
    assert str(info.value).startswith("disturbance.regimes[0].when: ") and message in str(info.value)


@pytest.mark.parametrize("first, said", [
    ({"when": "otherwise"}, '"otherwise"'),
    ({"when": "true"}, '"true"'),
    ({"when": ""}, '""'),
    ({"when": "1 < 2"}, '"1 < 2" (always true)'),
    ({}, '"otherwise" (the default)'),
])
def test_an_always_true_regime_must_be_the_last(first, said):
    regimes = ({**first, "d": "0"}, {"when": "x1 > 0", "d": "1"}, {"when": "otherwise", "d": "2"})
    with pytest.raises(ValueError) as info:
        ExpressionDisturbance(n=2, regimes=regimes, D_expr="0", phi_expr="1")
    assert str(info.value) == (f"disturbance.regimes[0].when: {said} may only be the last regime "
                               "(the regimes after it would never apply)")
    last = ExpressionDisturbance(n=2, regimes=(regimes[1], {**first, "d": "2"}), D_expr="0", phi_expr="1")
    assert last.branch([1.0, 0.0], 0.0, ()) == 0 and last.branch([-1.0, 0.0], 0.0, ()) == 1


def test_the_zero_gain_check_expands_only_what_is_small():
    started = time.perf_counter()
    ExpressionPlant(n=2, f_expr="x1", g_expr="(x1 + x2 + 1)**300")  # would take a minute to expand
    assert time.perf_counter() - started < HANG  # refused, or taken in floating point, before it explodes
    with pytest.raises(ValueError, match="plant.g: the control gain must not be identically zero"):
        ExpressionPlant(n=2, f_expr="x1", g_expr="(x1 + 1)**2 - x1**2 - 2*x1 - 1")


def test_generated_kernels_bind_only_the_names_they_read():
    """numba types and lowers every line of a kernel, used or not: the unused bindings are dropped."""
    import inspect
    import re

    loop, _ = config.load(experiment_file(1))
    kernels = loop.disturbance.kernels()
    source = inspect.getsource(kernels["dist_eta_dot"].py_func)  # x1**3 reads x1 alone
    assert re.findall(r"v_\w+ = ", source) == ["v_x1 = "]
    for kernel in (*kernels.values(), *loop.plant.kernels().values(), *loop.reference.kernels().values()):
        lines = inspect.getsource(kernel.py_func).splitlines()
        for i, line in enumerate(lines):
            if m := re.match(r"    (v_\w+) = ", line):
                assert any(re.search(rf"\b{m[1]}\b", other) for other in lines[i + 1:]), (kernel, line)


def test_a_reference_compiled_for_order_n_gives_y_d_to_its_nth_derivative_and_no_more():
    """kernels_up_to(n): what a loop of order n reads, without a test of out.size per derivative."""
    import inspect

    ref = ExpressionReference("A*sin(w*t) + 0.1*t**2", parameters={"A": 2.0, "w": 3.0})
    rp = ref.params()
    for n in (1, 3, 6):
        kernel = ref.kernels_up_to(n)["reference"]
        assert "out.size" not in inspect.getsource(kernel.py_func)
        out = np.full(8, -7.0)
        kernel(0.7, rp, out)
        assert out[: n + 1] == pytest.approx(ref.derivatives(0.7, n), rel=1e-12)
        assert np.all(out[n + 1:] == -7.0)  # nothing beyond y_d^(n)
    every = np.full(3, -7.0)
    ref.kernels()["reference"](0.7, rp, every)  # any size: as many as out has room for
    assert every == pytest.approx(ref.derivatives(0.7, 2), rel=1e-12)
    with pytest.raises(ValueError, match="up to order 6, asked for 7"):
        ref.kernels_up_to(7)


def test_powers_of_a_symbol_are_printed_as_the_products_numba_computes_bit_for_bit():
    """x**k (k = 2..4) is printed as products in numba's order of repeated squaring, which is
    cheaper to compile: the numbers must stay the same, to the last bit."""
    from numba import njit

    x, y = sp.symbols("x y")
    assert code(x**3 * y) == "(v_x*(v_x*v_x))*v_y" and code(x**5) == "v_x**5" and code(sp.sin(x)**2) == "math.sin(v_x)**2"
    rng = np.random.default_rng(7)
    values = np.concatenate([rng.normal(0.0, 1.0, 500), rng.normal(0.0, 1e30, 200), rng.uniform(-3, 3, 300), [0.0, -0.0, 1e-160, -1e102]])
    for k in (2, 3, 4):
        namespace = {}
        exec(f"def printed(v_x):\n    return {code(x**k)}\ndef power(v_x):\n    return v_x**{k}\n", namespace)
        printed, power = njit(namespace["printed"]), njit(namespace["power"])
        a = np.array([printed(v) for v in values])
        b = np.array([power(v) for v in values])
        assert np.array_equal(a.view(np.int64), b.view(np.int64)), k


#: A disturbance whose conditions hold several comparisons each (SymPy keeps the terms of `and`
#: and `or`, and the arguments of `max`, as sets), with kinks in its d's and phi.
MANY_GUARDS = [
    {"when": "abs(x1) < 0.1 and t < 8 and x2 < 0.7 and abs(x2) < 0.9", "d": "1"},
    {"when": "x1 > 0.5 or x2 > 0.2 and t > 3", "d": "max(x2, x1) + 2"},
    {"when": "not (t < 2) and sign(x1 - x2) > 0", "d": "min(x1, 0.3)"},
    {"when": "otherwise", "d": "abs(x1 + x2)"},
]
#: Their documented order (docs/experiments.md): regime by regime, its when then its d, then phi;
#: within each, left to right as written.
MANY_GUARD_NAMES = ("0.1 - Abs(x1)", "8 - t", "0.7 - x2", "0.9 - Abs(x2)", "x1 - 0.5", "x2 - 0.2", "t - 3",
                    "-x1 + x2", "t - 2", "sign(x1 - x2)", "x1 - 0.3", "x1 + x2", "x1")


def test_guards_are_numbered_in_the_documented_order():
    d = ExpressionDisturbance(n=2, regimes=MANY_GUARDS, D_expr="0", phi_expr="abs(x1)")
    assert d.guard_names == MANY_GUARD_NAMES
    # the example of docs/experiments.md
    doc = ExpressionDisturbance(n=2, D_expr="0", phi_expr="0", regimes=[
        {"when": "abs(x1) < 0.1 and t < 8 and x2 < 0.7", "d": "max(x1, x2)"}, {"when": "otherwise", "d": "0"}])
    assert doc.guard_names == ("0.1 - Abs(x1)", "8 - t", "0.7 - x2", "x1 - x2")
    # a guard met again (or its negative) keeps its number; f before g in a plant
    plant = ExpressionPlant(n=2, f_expr="max(x2, 0) - abs(x1)*sign(x2)", g_expr="2 + abs(x1 - x2) + min(0, x2)")
    assert plant.guard_names == ("x2", "x1", "x1 - x2")
    # the held side on each side of every guard is the live expression
    rng = np.random.default_rng(3)
    for _ in range(50):
        x, t = rng.uniform(-1.0, 1.0, 2), float(rng.uniform(0.0, 10.0))
        g = d.guards(x, t, ())
        if np.all(np.abs(g) > 1e-9):
            assert d.regime(np.where(g > 0, 1.0, -1.0)) == d.branch(x, t, ())


_GENERATE = """
import json, sys
from fuzzydob import config
from fuzzydob.engine import codegen
data = config.read(sys.argv[1])
data["plant"]["f"] = "-(k*x1 + c*x2)/mass - 0.6*sign(x2)/mass + max(x1, x2, 0.1)*min(x2, 0)"
data["disturbance"] = {"type": "expression", "D": "0", "phi": "abs(x1)", "regimes": json.loads(sys.argv[2])}
data["reference"] = {"type": "expression", "y_d": "0.3*abs(sin(0.8*t)) + 0.1*max(sin(t), cos(t))"}
data["observer"] = {"type": "set-invariance", "c2": 4.0}
loop, _ = config.from_dict(data)
codegen.load(loop), codegen.load_solver(loop, "entries"), codegen.load_solver(loop, "step")
print(json.dumps(loop.guard_names))
"""


def test_generated_sources_are_the_same_under_any_hash_seed(tmp_path):
    """Two processes with different hash seeds write byte-identical kernel, right-hand-side and
    solver modules (names and contents), so the second finds the first's compiled code."""
    import json
    import os
    import subprocess
    import sys

    friction = Path(__file__).resolve().parents[1] / "examples" / "friction_mass.toml"
    procs = {}
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed, "FUZZYDOB_CACHE_DIR": str(tmp_path / seed)}
        procs[seed] = subprocess.Popen([sys.executable, "-c", _GENERATE, str(friction), json.dumps(MANY_GUARDS)],
                                       env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    outputs = {seed: p.communicate() for seed, p in procs.items()}
    for seed, p in procs.items():
        assert p.returncode == 0, outputs[seed][1]
    names = [tuple(json.loads(outputs[seed][0])) for seed in procs]
    assert names[0] == names[1] and names[0][: len(MANY_GUARD_NAMES)] == MANY_GUARD_NAMES

    def sources(folder):
        return {p.name: p.read_bytes() for p in sorted(folder.glob("*.py"))}

    one, two = sources(tmp_path / "1"), sources(tmp_path / "2")
    assert {n.split("_")[1] for n in one} >= {"expr", "rhs", "entries", "step"}
    assert one == two
