"""Kernels pasted into the generated code as source (fuzzydob.engine.inline): the same numbers
as numba's own inlining, with every kind of call and return the components' kernels use."""

import importlib
import math
import re
import sys

import numpy as np
from numba import njit

from fuzzydob.engine import inline
from fuzzydob.engine.inline import Callee

LIMIT = 2.5


@njit(inline="always")
def _clip(v):
    if v < -LIMIT:
        return -LIMIT
    if v > LIMIT:
        return LIMIT
    return v


@njit(inline="always")
def _sum_clipped(x, shape):
    """A sized kernel: its shape is a constant tuple, and it calls a helper."""
    listed, m = shape
    S = 0.0
    for i in range(m if listed else x.size):
        S += _clip(x[i])
    return S


@njit(inline="always")
def _pair(x, p):
    n = x.size
    a = x[n - 1] * p[0]
    b = -x[0]
    for i in range(n - 1):
        a += p[0] * x[i]
    return a, b


@njit(inline="always")
def _fill(out, v, unused):
    for j in range(out.size):
        out[j] = math.sin(v * j)


@njit(inline="always")
def _rebinds(x, v):
    v = v * 2.0  # assigns to its argument: the caller's v must not change
    x = x[1:]
    return v + x[0]


@njit(inline="always")
def _regimes(e, p):
    if e < p[0]:
        return 0.0
    if True:
        return 1.0
    return 1.0


@njit(inline="always")
def _searches(x):
    for i in range(x.size):
        if x[i] > 0:
            return i  # a return inside a loop: left as a call
    return -1


CALLEES = {"clip_sum": Callee(_sum_clipped, (0, 3)), "pair": Callee(_pair), "fill": Callee(_fill),
           "rebinds": Callee(_rebinds), "regimes": Callee(_regimes), "searches": Callee(_searches)}

SOURCE = '''# generated for a test; this header stays
from numba import njit
from test_inline import _sum_clipped as _clip_sum_sized, _pair as pair, _fill as fill
from test_inline import _rebinds as rebinds, _regimes as regimes, _searches as searches


@njit(inline="always")
def clip_sum(x):
    return _clip_sum_sized(x, (0, 3))


@njit
def caller(x, p, out):
    v = 0.5  # a name the kernels also use
    S = clip_sum(x)
    a, b = pair(x, p)
    fill(out[1:], v + a, p[5 - 4])
    out[0] = regimes(x[2], p)
    S += rebinds(x, v)
    k = searches(x)
    S = S + 2.0 * regimes(x[1], p)  # inside an expression: computed first, then pasted
    w = regimes(x[3], p) if v > 0 else -1.0  # may be skipped: stays a call
    out[3] += regimes(x[0], p)  # out[3] is read before the call: stays a call
    return S, a, b, v, k, _tail(x, p), w


@njit
def _tail(x, p):
    return regimes(x[0], p)
'''


def _module(tmp_path, name, source):
    (tmp_path / f"{name}.py").write_text(source)
    sys.path.insert(0, str(tmp_path))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(tmp_path))


def test_pasted_kernels_compute_what_numba_inlining_computes(tmp_path):
    expanded = inline.expand(SOURCE, ("caller", "_tail"), CALLEES)
    assert expanded.startswith("# generated for a test; this header stays\n")
    caller = expanded[expanded.index("def caller"):expanded.index("def _tail")]
    for name in ("clip_sum(", "pair(", "fill(", "rebinds(", "_clip("):
        assert name not in caller, name  # pasted in
    assert caller.count("regimes(") == 2  # the call that may be skipped, the one after out[3] is read
    assert re.search(r"_sum_clipped_\d+_S\b", caller)  # a paste's locals: _<kernel>_<k>_<name>
    assert "searches(x)" in caller  # a return inside a loop: still a call
    assert "S = S + 2.0 * _call" in caller and "w = regimes(x[3], p) if v > 0" in caller
    assert "_clip_sum_sized" not in caller and "(0, 3)" not in caller  # the shape folded into constants
    assert "unused" not in caller and "p[5 - 4]" not in caller  # an argument never read is not computed
    assert "from math import sin as _math_sin" in expanded or "import math as _math" in expanded
    assert "if True" in caller  # the kernel's own conditions stay, for numba to prune
    before = _module(tmp_path, "inline_before", SOURCE)
    after = _module(tmp_path, "inline_after", expanded)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.normal(0.0, 3.0, 4)
        p = rng.normal(0.0, 1.0, 2)
        out1, out2 = np.zeros(4), np.zeros(4)
        r1, r2 = before.caller(x, p, out1), after.caller(x, p, out2)
        assert r1 == r2 and np.array_equal(out1, out2)  # bit for bit
        assert r2[3] == 0.5  # the caller's v, untouched by the kernel that rebinds its argument


def test_a_call_whose_value_a_kernel_may_not_give_stays_a_call():
    @njit(inline="always")
    def maybe(v):
        if v > 0:
            return 1.0

    source = "from numba import njit\n\n\n@njit\ndef f(v):\n    w = maybe(v)\n    return w\n"
    assert "w = maybe(v)" in inline.expand(source, ("f",), {"maybe": Callee(maybe)})


def test_kernels_of_a_script_or_of_this_process_only_are_not_pasted():
    fn = njit(inline="always")(lambda v: v + 1.0)
    assert inline.inlinable(fn) is None  # not importable by its name
    assert inline.inlinable(_clip) is _clip
    assert inline.inlinable(njit(_clip.py_func)) is None  # numba would not inline it either


def test_example_1s_right_hand_side_calls_no_kernel_it_could_paste():
    """Every kernel of the paper's Example 1 is pasted into evaluate: none is left for numba to inline."""
    from fuzzydob.engine import codegen
    from fuzzydob.io import config
    from fuzzydob.paper import experiment_file

    loop, _ = config.load(experiment_file(1))
    module = codegen.load(loop)
    with open(module.__file__) as f:
        source = f.read()
    body = source[source.index("def evaluate("):source.index("def evaluate_at(")]
    roles = set(codegen._callees(codegen.structure(loop)))
    called = {r for r in roles if re.search(rf"\b{r}\(", body)}
    assert not called
    assert source.startswith("# The right-hand side of a closed loop, generated by fuzzydob")


@njit(inline="always")
def _fills(x):
    x.fill(0.0)  # a write through a method call: no subscript is assigned
    return 1.0


def _copies_into(x):
    np.copyto(x, 0.0)
    return 1.0


def test_a_kernel_that_writes_through_a_method_call_is_not_moved_ahead(tmp_path, caplog):
    """``v = x[0] + 2.0 k(x)`` reads x[0] before k fills x: 5 + 2 = 7 as written, as numba computes
    it; moved ahead of the sum, the call would give 0 + 2 = 2."""
    source = (
        "from numba import njit\n"
        "from test_inline import _fills as fills\n\n\n"
        "@njit\n"
        "def caller(x):\n"
        "    v = x[0] + 2.0 * fills(x)\n"
        "    return v\n"
    )
    callees = {"fills": Callee(_fills)}
    # a numpy function that writes into its argument is a write too (not compiled here: numba has no np.copyto)
    assert not inline._pure(_fills.py_func) and not inline._pure(_copies_into)
    with caplog.at_level("DEBUG", logger="fuzzydob.engine.inline"):
        expanded = inline.expand(source, ("caller",), callees)
    assert "_call" not in expanded  # neither call was moved into a statement of its own
    assert "fills stays a call inside `v = x[0] + 2.0 * fills(x)`: it may write to an array" in caplog.text
    module = _module(tmp_path, "fills_case", expanded)
    assert module.caller(np.array([5.0, 1.0])) == 7.0


def test_every_call_left_as_a_call_says_why_at_debug_level(caplog):
    with caplog.at_level("DEBUG", logger="fuzzydob.engine.inline"):
        inline.expand(SOURCE, ("caller", "_tail"), CALLEES)
    text = caplog.text
    assert "_searches stays a call: it returns from inside a loop" in text
    assert "regimes stays a call inside `w = regimes(x[3], p) if v > 0 else -1.0`: Python may skip or repeat parts of it (IfExp)" in text
    assert "its target is read before its value" in text
