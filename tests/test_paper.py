import numpy as np
import pytest

import fuzzydob
from fuzzydob import Airframe
from fuzzydob.paper import EXAMPLE2_COEFFICIENTS, paper_example


def test_example1_configuration():
    loop = paper_example(1, observer="state-gain")
    assert loop.x0 == (0.5, 1.0, 0.5)
    assert loop.disturbance.eta0 == 1.0 and loop.disturbance.m == 1.5 and loop.disturbance.threshold == 0.5
    assert loop.controller.c1 == 3.5 and loop.controller.gamma == 1.5 and loop.controller.Gamma == 1.5
    assert loop.filtered_error.lambdas == (1.0, 1.5)
    assert loop.observer.k0 == 5.5 and loop.observer.zeta_hat0 == 10.0
    assert paper_example(1, observer="set-invariance").observer.c2 == 5.5
    assert paper_example(1, observer="constant-gain").observer.L == 5.5
    # k(x) = 5.5 + 1.5 |x_1^3|
    assert loop.observer.gain(loop.disturbance.phi([-2.0, 0.0, 0.0])) == pytest.approx(5.5 + 12.0)
    # (44): d = 1.5 g + 0.5 cos^2 t below 0.5, 1.5 g + 0.5 sin^3 t above
    assert loop.disturbance.d(None, 1.0, [0.2]) == pytest.approx(0.3 + 0.5 * 0.5403023058681398**2)
    assert loop.disturbance.d(None, 1.0, [0.7]) == pytest.approx(1.05 + 0.5 * 0.8414709848078965**3)


def test_example2_configuration():
    loop = paper_example(2, observer="set-invariance")
    assert loop.x0 == (0.5, 0.0)
    assert loop.controller.c1 == 2.5 and loop.controller.Gamma == 2.0 and loop.filtered_error.lambdas == (0.5,)
    assert loop.observer.c2 == 7.5
    assert paper_example(2).observer.gain(loop.disturbance.phi([-0.4, 0.0])) == pytest.approx(7.5 + 0.6)
    f0, f1, f2, f3 = EXAMPLE2_COEFFICIENTS
    assert loop.plant.a0 == f0 and loop.plant.a == (f2, f1) and loop.plant.b == f3
    # (46): dead zone between -1.2 and 1.5
    d = loop.disturbance
    assert d.d(None, 0.3, [0.0]) == 0.0
    assert d.d(None, 0.3, [2.0]) == pytest.approx(1.5 * 0.5 + 0.29552020666133955**2)
    assert d.d(None, 0.3, [-2.0]) == pytest.approx(1.5 * -0.8 + 0.5 * 0.8253356149096783**3)


def test_airframe_coefficients_follow_the_notes():
    f0, f1, f2, f3 = Airframe(trimmed=False).coefficients()
    assert f0 == pytest.approx(0.181, abs=1e-3)
    assert f1 == pytest.approx(-0.641, abs=1e-3)
    assert f2 == pytest.approx(-1.659, abs=1e-3)
    assert f3 == pytest.approx(-0.871, abs=1e-3)
    assert Airframe().coefficients()[0] == 0.0
    rounded = [round(v, 2) for v in Airframe().coefficients()]
    assert rounded == pytest.approx(list(EXAMPLE2_COEFFICIENTS), abs=1e-12)
    plant = paper_example(2, airframe=Airframe(V=120.0)).plant
    assert plant.b == pytest.approx(Airframe(V=120.0).coefficients()[3])


def test_bad_preset_arguments():
    with pytest.raises(ValueError, match="example"):
        paper_example(3)
    with pytest.raises(ValueError, match="observer"):
        paper_example(1, observer="kalman")
    with pytest.raises(ValueError, match="basis.rules"):
        paper_example(1, basis="full")


def test_state_gain_observer_needs_a_differentiator_when_phi_depends_on_x_n():
    from conftest import smooth_loop  # n = 1 with a disturbance whose phi depends on x_1 = x_n

    base = smooth_loop(fuzzydob.StateGainObserver(k0=2.0), n=1)
    dist = fuzzydob.JumpDisturbance(m=1.0, threshold=0.0, integrand=(0.0, 1.0))
    with pytest.raises(ValueError, match="differentiator"):
        fuzzydob.ClosedLoop(**{**base.__dict__, "disturbance": dist})


def test_remark2_cases():
    c1 = fuzzydob.remark2_case1(m_l=2.0, a0=0.5, b0=0.7)
    t = 0.9
    assert c1.d(None, t, [0.0]) == 0.0
    assert c1.d(None, t, [1.0]) == pytest.approx(2.0 * 0.3 + 0.7833269096274834**3)
    assert c1.d(None, t, [-1.0]) == pytest.approx(2.0 * -0.5 + 0.6216099682706644 * 0.7833269096274834)
    assert c1.phi([-1.5, 0.0]) == pytest.approx(abs(2.0 * -1.5**3))
    c2 = fuzzydob.remark2_case2(m_p=3.0, a0=0.4)
    assert c2.d(None, t, [-0.5]) == pytest.approx(-1.5 + 0.6216099682706644**2 + 1.5)
    assert c2.d(None, t, [-0.4]) == pytest.approx(-1.2 + 0.7833269096274834**3)
    assert c2.phi([0.5, 0.0]) == pytest.approx(3.0 * 0.75)
    # eps = d - D is bounded as Remark 2 states: |eps| <= 2.5 for Case 2, whatever eta
    for eta in (-50.0, -0.41, 0.0, 50.0):
        for tt in np.linspace(0, 7, 50):
            assert abs(c2.d(None, tt, [eta]) - c2.D(None, tt, [eta])) <= 2.5 + 1e-12
