import numpy as np
import pytest

import fuzzydob

control = pytest.importorskip("control")


def test_nlsys_response_matches_simulate():
    loop = fuzzydob.paper_example(2, observer="set-invariance")
    sys = fuzzydob.to_nlsys(loop)
    assert sys.ninputs == 0 and sys.nstates == loop.initial_state().size
    assert sys.output_labels == ["y", "y_d", "e1", "e_f", "u", "d_hat"]
    T = np.linspace(0.0, 2.0, 201)
    resp = control.input_output_response(sys, T, 0, X0=loop.initial_state(), solve_ivp_method="RK45",
                                         solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
    r = fuzzydob.simulate(loop, t_final=2.0)
    for i, name in enumerate(sys.output_labels):
        np.testing.assert_allclose(resp.outputs[i], r[name], atol=1e-6, err_msg=name)


def test_unknown_outputs_are_rejected():
    with pytest.raises(ValueError, match="unknown signal"):
        fuzzydob.to_nlsys(fuzzydob.paper_example(1), outputs=("y", "speed"))


def test_without_python_control_the_message_names_the_extra(monkeypatch):
    import sys

    import pytest

    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(ImportError, match=r'pip install "fuzzydob\[control\]"'):
        fuzzydob.to_nlsys(fuzzydob.paper_example(1))
