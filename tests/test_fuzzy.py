import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzydob import FuzzyBasis, gaussmf
from fuzzydob.system.fuzzy import _diagonal_basis, _grid_basis

finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300)
states = st.integers(1, 4).flatmap(lambda n: st.lists(finite, min_size=n, max_size=n))
rule_bases = st.sampled_from(["diagonal", "grid"])


@given(x=states, rules=rule_bases)
@settings(max_examples=300, deadline=None)
def test_basis_is_a_partition_of_unity_for_any_finite_state(x, rules):
    basis = FuzzyBasis(rules=rules)
    phi = basis.evaluate(np.array(x))
    assert phi.shape == (basis.n_rules(len(x)),)
    assert np.all(np.isfinite(phi))
    assert np.all(phi >= 0)
    assert math.isclose(phi.sum(), 1.0, rel_tol=0, abs_tol=1e-12)
    assert phi @ phi <= 1.0 + 1e-12


@given(x=states, rules=rule_bases)
@settings(max_examples=200, deadline=None)
def test_compiled_basis_equals_numpy_basis(x, rules):
    basis = FuzzyBasis(rules=rules)
    x = np.array(x, dtype=float)
    out = np.empty(basis.n_rules(x.size))
    kernel = basis.kernels()["basis"]  # sized: called from Python, it appends its shape
    assert kernel.kernel is (_diagonal_basis if rules == "diagonal" else _grid_basis)
    kernel(x, basis.params(), out, np.empty(basis.scratch_size()))
    np.testing.assert_allclose(out, basis.evaluate(x), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_shapes(n):
    assert FuzzyBasis(rules="diagonal").evaluate(np.zeros(n)).shape == (5,)
    assert FuzzyBasis(rules="grid").evaluate(np.zeros(n)).shape == (5**n,)
    assert FuzzyBasis(centres=(0.0, 1.0, 2.0), rules="grid").n_rules(n) == 3**n


def test_matches_the_papers_memberships_where_nothing_underflows():
    # the paper's rule l: prod_i exp(-(x_i - c_l)^2 / 4), normalized
    x = np.array([0.3, -0.7, 1.1])
    c = np.arange(-2.0, 3.0)
    raw = np.array([np.prod(np.exp(-((x - cl) ** 2) / 4)) for cl in c])
    np.testing.assert_allclose(FuzzyBasis().evaluate(x), raw / raw.sum(), rtol=1e-13)
    # grid: rule (j1, j2, j3) with x_1's index slowest
    grid = FuzzyBasis(rules="grid").evaluate(x)
    mu = np.exp(-((x[:, None] - c[None, :]) ** 2) / 4)
    raw = np.einsum("i,j,k->ijk", mu[0], mu[1], mu[2]).ravel()
    np.testing.assert_allclose(grid, raw / raw.sum(), rtol=1e-13)


def test_far_from_every_centre_the_nearest_rule_takes_all():
    # naive normalization gives 0/0 here; the log-domain one picks the closest centre
    phi = FuzzyBasis().evaluate(np.array([1e6, 1e6]))
    assert phi[-1] == 1.0 and phi[:-1].sum() == 0.0


def test_gaussmf():
    assert gaussmf(1.0, 1.0, 2.0) == 1.0
    assert math.isclose(float(gaussmf(3.0, 1.0, 2.0)), math.exp(-0.5))


@pytest.mark.parametrize("kwargs", [{"sigma": 0.0}, {"sigma": -1.0}, {"centres": ()}, {"rules": "full"}, {"centres": (0.0, math.nan)}])
def test_invalid_bases_are_rejected(kwargs):
    with pytest.raises(ValueError, match="basis"):
        FuzzyBasis(**kwargs)


def test_a_basis_on_chosen_inputs_equals_the_basis_of_those_states():
    x = np.array([0.3, -1.2, 2.5])
    for rules in ("diagonal", "grid"):
        chosen = FuzzyBasis(rules=rules, inputs=(1, 3))
        full_on_two = FuzzyBasis(rules=rules)
        np.testing.assert_allclose(chosen.evaluate(x), full_on_two.evaluate(x[[0, 2]]), rtol=1e-14)
        out = np.empty(chosen.n_rules(3))
        kernel = chosen.kernels()["basis"]
        assert kernel.kernel is (_diagonal_basis if rules == "diagonal" else _grid_basis) and kernel.shape == (2, 5)
        kernel(x, chosen.params(), out, np.empty(chosen.scratch_size()))
        np.testing.assert_allclose(out, chosen.evaluate(x), rtol=1e-12)
    assert FuzzyBasis(rules="grid", inputs=(2,)).n_rules(3) == 5
    with pytest.raises(ValueError, match="basis.inputs"):
        FuzzyBasis(inputs=(0, 1))
