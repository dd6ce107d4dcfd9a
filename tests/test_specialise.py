"""A structure's constants folded into the generated code (fuzzydob.engine.specialise): the same
results, with the branches the constants rule out gone before numba sees them."""

import re

import numpy as np

from fuzzydob.engine import specialise

SOURCE = '''# header stays
N = 3
B = (1, 4)
FLAG = False
ON = True
SCALE = 0.5


def f(s, mode, k):
    n = N
    x = s[B[0]:B[1]]
    out = 2 * n + 1 - B[1] // 2
    if FLAG:
        out += 100
    elif ON and k > 0:
        out += k
    if not (FLAG or ON):
        out -= 1000
    if mode is None:
        out += 7
    else:
        out += mode[0]
    y = x[0] if ON else x[1]
    v = SCALE * 2  # a float: left to numba
    for i in range(N - 1):
        out += x[i]
    while FLAG:
        out = -1
    return out + y + v, FLAG and k, ON and k, FLAG or k


def g(k):
    N = k  # a local of that name: not the module's constant
    return N + 1
'''


def _namespace(source):
    ns = {}
    exec(source, ns)
    return ns


def test_folding_keeps_every_result_and_drops_what_the_constants_rule_out():
    folded = specialise.fold(SOURCE, ("f", "g"))
    assert folded.startswith("# header stays\nN = 3\n")
    body = folded[folded.index("def f"):folded.index("def g")]
    for name in ("FLAG", "ON", "B", "n", "N"):
        assert not re.search(rf"\b{name}\b", body), name
    for text in ("100", "while"):
        assert text not in body, text
    assert "x = s[1:4]" in body and "out = 5" in body and "SCALE * 2" in body
    assert "mode is None" in body  # nothing is known of mode here
    before, after = _namespace(SOURCE), _namespace(folded)
    rng = np.random.default_rng(0)
    for k in (-2, 0, 3):
        for mode in (None, np.array([2.5])):
            s = rng.normal(size=5)
            assert before["f"](s, mode, k) == after["f"](s, mode, k)
    assert after["g"](4) == 5


def test_a_variant_knows_whether_an_argument_is_none():
    source = specialise.variant(SOURCE, "f", "f_held", {"mode": "not None"})
    source = specialise.fold(source, ("f",), known={"f": {"mode": None}})
    ns = _namespace(source)
    f = source[source.index("def f("):source.index("def f_held(")]
    held = source[source.index("def f_held("):source.index("def g(")]
    assert "mode" not in f.split(":", 1)[1] and "mode[0]" in held and "+= 7" not in held
    s = np.arange(5.0)
    assert ns["f"](s, None, 1) == _namespace(SOURCE)["f"](s, None, 1)
    assert ns["f_held"](s, np.array([2.5]), 1) == _namespace(SOURCE)["f"](s, np.array([2.5]), 1)


def test_example_1s_evaluate_has_no_structure_constant_and_no_held_branch():
    from fuzzydob.engine import codegen
    from fuzzydob.io import config
    from fuzzydob.paper import experiment_file

    loop, _ = config.load(experiment_file(1))
    with open(codegen.load(loop).__file__) as f:
        source = f.read()
    evaluate = source[source.index("def evaluate("):source.index("def evaluate_held(")]
    held = source[source.index("def evaluate_held("):source.index("def evaluate_at(")]
    body = evaluate.split('"""', 2)[2]
    for name in ("MEASURED", "FUZZY", "STATE_OBSERVER", "B_x", "N_W_hat", "mode"):
        assert not re.search(rf"\b{name}\b", body), name
    assert "mode[" in held


def test_negative_rebound_and_unfoldable_constants_keep_their_meaning():
    source = ("NEG = -3\nA = 1\nA += 1\nB, C = 5, 6\nB = 2\nT = (0, -1)\n\n\n"
              "def f(x):\n    return NEG ** 2, (-A) ** 2, B, 0 in T, T[1] * x, -NEG, NEG.bit_length()\n")
    folded = specialise.fold(source)
    assert _namespace(folded)["f"](2) == _namespace(source)["f"](2) == (9, 4, 2, True, -2, 3, 2)
    assert "NEG" not in folded.split("def f", 1)[1] and "A" in folded.split("def f", 1)[1]
