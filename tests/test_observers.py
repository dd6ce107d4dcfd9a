"""Each observer drives D_hat to a known smooth disturbance at the rate its gain predicts."""

import math

import numpy as np
import pytest

from fuzzydob import (
    AdaptiveFuzzyController, ClosedLoop, ConstantGainObserver, FilteredError, LinearPlant, NoObserver,
    SetInvarianceObserver, SinusoidalDisturbance, StateGainObserver, simulate,
)

A, W = 1.0, 0.5  # d = D = A sin(W t): phi = A W


def _loop(observer) -> ClosedLoop:
    # f = 0 and a negligible adaptive gain keep W_hat^T phi ~ 0 = f, so the estimation error
    # obeys D_tilde' = D' - k D_tilde exactly (NOTES section 5) with a constant k
    return ClosedLoop(
        plant=LinearPlant(a=(0.0, 0.0), b=1.0),
        disturbance=SinusoidalDisturbance(amplitude=A, omega=W),
        observer=observer,
        x0=(0.2, 0.0),
        controller=AdaptiveFuzzyController(c1=2.0, gamma=1.0, Gamma=1e-12),
        filtered_error=FilteredError((1.0,)),
    )


def _predicted_error(t, k, e0):
    """Solution of D_tilde' = A W cos(W t) - k D_tilde with D_tilde(0) = e0."""
    c = A * W / (k**2 + W**2)
    steady = c * (k * np.cos(W * t) + W * np.sin(W * t))
    return (e0 - c * k) * np.exp(-k * t) + steady


@pytest.mark.parametrize("observer, k", [
    (StateGainObserver(k0=3.0, zeta_hat0=4.0), 3.0 + A * W),
    (SetInvarianceObserver(c2=3.0, zeta_hat0=4.0), 3.0),
    (ConstantGainObserver(L=6.0, z0=4.0), 6.0),
])
def test_estimation_error_follows_the_first_order_prediction(observer, k):
    r = simulate(_loop(observer), t_final=6.0, dt=1e-3, record_dt=1e-3)
    err = r["D"] - r["d_hat"]
    assert abs(err[0]) > 2.0  # a large initial error to watch decay
    predicted = _predicted_error(r.t, k, err[0])
    np.testing.assert_allclose(err, predicted, atol=1e-6)
    # the decay rate read off the transient matches k
    i, j = np.searchsorted(r.t, [0.2, 1.0])
    c = A * W / (k**2 + W**2)
    steady = c * (k * np.cos(W * r.t) + W * np.sin(W * r.t))
    rate = -math.log(abs(err[j] - steady[j]) / abs(err[i] - steady[i])) / (r.t[j] - r.t[i])
    assert rate == pytest.approx(k, rel=1e-3)


def test_no_observer_estimates_nothing():
    r = simulate(_loop(NoObserver()), t_final=1.0)
    assert np.all(r["d_hat"] == 0.0)
