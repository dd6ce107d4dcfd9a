import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzydob import FilteredError


@pytest.mark.parametrize(
    "q, n, expected",
    [(2.0, 1, ()), (2.0, 2, (2.0,)), (2.0, 3, (4.0, 4.0)), (2.0, 4, (8.0, 12.0, 6.0)), (1.0, 5, (1.0, 4.0, 6.0, 4.0))],
)
def test_binomial_coefficients_from_q(q, n, expected):
    # (s + q)^(n-1) = lambda_1 + lambda_2 s + ... + s^(n-1), lambda_i = C(n-1, i-1) q^(n-i)
    assert FilteredError.from_q(q, n).lambdas == pytest.approx(expected)


def test_filtered_error_is_the_operator_of_4_applied_to_e1():
    # e_1 = sin(2t) so e_(i+1) = e_1^(i); (d/dt + q)^2 e_1 = e1'' + 2q e1' + q^2 e1
    q, t = 0.7, 0.4
    e = np.array([math.sin(2 * t), 2 * math.cos(2 * t), -4 * math.sin(2 * t)])
    expected = e[2] + 2 * q * e[1] + q**2 * e[0]
    assert FilteredError.from_q(q, 3).e_f(e) == pytest.approx(expected)


def test_Y_d():
    fe = FilteredError((1.0, 1.5))
    e = np.array([0.1, 0.2, 0.3])
    assert fe.Y_d(e, yd_n=0.5) == pytest.approx(-0.5 + 1.0 * 0.2 + 1.5 * 0.3)


@pytest.mark.parametrize("lambdas", [(-1.0,), (0.0,), (1.0, 0.0), (-1.0, 1.0), (1.0, 1.0, 2.0)])
def test_non_hurwitz_lambdas_are_rejected(lambdas):
    # (1, 1, 2): s^3 + 2 s^2 + s + 1 is Hurwitz (2*1 > 1); (1, 1, 0.4) is not -- check both sides
    if lambdas == (1.0, 1.0, 2.0):
        FilteredError(lambdas)
        with pytest.raises(ValueError, match="Hurwitz"):
            FilteredError((1.0, 1.0, 0.4))
        return
    with pytest.raises(ValueError, match="Hurwitz"):
        FilteredError(lambdas)


@given(st.lists(st.floats(0.05, 5.0), min_size=1, max_size=4))
@settings(max_examples=100, deadline=None)
def test_any_polynomial_with_roots_in_the_left_half_plane_is_accepted(neg_roots):
    coeffs = np.poly(-np.array(neg_roots))  # highest power first, leading 1
    fe = FilteredError(tuple(coeffs[1:][::-1]))
    assert fe.n == len(neg_roots) + 1


def test_q_must_be_positive():
    with pytest.raises(ValueError, match="q"):
        FilteredError.from_q(0.0, 3)


def test_roots_on_the_imaginary_axis_are_not_hurwitz():
    # s^3 + s^2 + s + 1 = (s + 1)(s^2 + 1): np.roots puts +-i at a real part of about -1e-16
    with pytest.raises(ValueError, match="Hurwitz"):
        FilteredError((1.0, 1.0, 1.0))
