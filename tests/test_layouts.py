"""Components hand their numbers to compiled code by name: each array's order is written once, in a
:class:`~fuzzydob.system.base.Layout`, which ``params()`` packs through and the kernels read their
offsets from. Checked here: the layout itself, and that every built-in component's numbers sit
where its layout says, by name."""

from __future__ import annotations

import numpy as np
import pytest

import fuzzydob
from fuzzydob.system import (
    controller,
    differentiators,
    disturbances,
    fuzzy,
    plants,
    references,
)
from fuzzydob.system.base import Layout
from fuzzydob.system.dob import constant_gain, set_invariance, state_gain


def test_a_layout_gives_offsets_by_name_and_packs_in_its_order():
    lay = Layout("c1", ("W", 3), ("P", None))
    assert (lay["c1"], lay["W"], lay["P"]) == (0, 1, 4) and lay.size is None
    assert Layout("a", "b").size == 2
    packed = lay.pack(P=[7.0, 8.0], W=(4, 5, 6), c1=2)
    assert packed.tolist() == [2.0, 4.0, 5.0, 6.0, 7.0, 8.0] and packed.dtype == float
    with pytest.raises(ValueError, match="W has 2 numbers, its field 3"):
        lay.pack(c1=1, W=[1, 2], P=[])
    with pytest.raises(ValueError, match="needs"):
        lay.pack(c1=1, W=[1, 2, 3])
    with pytest.raises(KeyError, match="'gamma' is not a field"):
        lay["gamma"]
    with pytest.raises(ValueError, match="only the last field"):
        Layout(("P", None), "c1")
    with pytest.raises(ValueError, match="twice"):
        Layout("a", "a")


def _at(layout, array, name, length=1):
    i = layout[name]
    return array[i:i + length].tolist()


def test_every_built_in_components_numbers_sit_where_its_layout_names_them():
    ex1, ex2 = fuzzydob.paper_example(1), fuzzydob.paper_example(2, "set-invariance")
    c = ex1.controller
    cp = c.params()
    assert (_at(controller.CP, cp, "c1"), _at(controller.CP, cp, "gamma"), _at(controller.CP, cp, "Gamma")) == (
        [c.c1], [c.gamma], [c.Gamma])
    assert controller._C1 == controller.CP["c1"] and controller._GAMMA_I == controller.CP["Gamma"]

    d1 = ex1.disturbance
    dp = d1.params()
    L = disturbances.JUMP if isinstance(d1, disturbances.JumpDisturbance) else disturbances.DEAD_ZONE
    assert _at(L, dp, "m") == [d1.m] and _at(L, dp, "i0") == [L["P"]]
    assert dp[L["P"]:].tolist() == list(d1.integrand)
    for d in (d1, ex2.disturbance):
        lay = disturbances.JUMP if isinstance(d, disturbances.JumpDisturbance) else disturbances.DEAD_ZONE
        p = d.params()
        if lay is disturbances.JUMP:
            assert _at(lay, p, "threshold") == [d.threshold]
            terms = {"below": d.below, "above": d.above}
        else:
            assert (_at(lay, p, "a0"), _at(lay, p, "b0")) == ([d.a0], [d.b0])
            terms = {"upper": d.upper, "lower": d.lower}
        for name, term in terms.items():
            got = p[lay[name]:lay[name] + disturbances.TRIG.size]
            assert got[disturbances.TRIG["omega"]] == term.omega and got[disturbances.TRIG["offset"]] == term.offset
            assert got[disturbances.TRIG["sin_power"]] == term.sin_power
    s = disturbances.SinusoidalDisturbance(amplitude=2.0, omega=3.0, phase=0.5).params()
    assert [s[disturbances.SINUSOID[k]] for k in ("amplitude", "omega", "phase")] == [2.0, 3.0, 0.5]

    sg = ex1.observer
    op = sg.params()
    assert _at(state_gain.OP, op, "k0") == [sg.k0]
    lev = fuzzydob.LevantDifferentiator(L=20.0)
    with_kdot = state_gain.StateGainObserver(k0=sg.k0, kdot=lev).params()
    assert with_kdot[state_gain.OP["kdot"]:].tolist() == lev.params()
    assert lev.params()[differentiators.LP["L"]] == 20.0
    assert ex2.observer.params()[set_invariance.OP["c2"]] == ex2.observer.c2
    cg = constant_gain.ConstantGainObserver(L=4.0)
    assert cg.params()[constant_gain.OP["L"]] == 4.0

    lin = ex2.plant
    pp = lin.params()
    assert (pp[plants.LINEAR["a0"]], pp[plants.LINEAR["b"]]) == (lin.a0, lin.b)
    assert pp[plants.LINEAR["a"]:].tolist() == list(lin.a)

    r = ex1.reference
    rp = r.params()
    m = len(r.amplitudes)
    assert rp[references.RP["offset"]] == r.offset
    assert rp[references.RP["amplitudes_omegas_phases"] + m:][:m].tolist() == list(r.omegas)

    b = ex1.basis
    bp = b.params()
    assert bp[fuzzy.BP["inv_2sigma2"]] == pytest.approx(1 / (2 * b.sigma ** 2), rel=0, abs=0)
    assert np.array_equal(bp[fuzzy.BP["inputs_then_centres"] + int(bp[fuzzy.BP["k"]]):], b.centres)
