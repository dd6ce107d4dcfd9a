"""Messages that must send the user the right way: each as the exact line it prints, and what it
suggests tried where that is cheap."""

import dataclasses
import json
import re
from pathlib import Path

import pytest

import fuzzydob
from fuzzydob import HighGainObserver, LevantDifferentiator, layout, simulate
from fuzzydob.engine.solvers import fixed
from fuzzydob.front.cli import main
from fuzzydob.io.examples import example_data
from fuzzydob.io import config

BAD = Path(__file__).parent / "bad_configs"

KDOT_MESSAGE = (
    "fuzzydob: error: observer.kdot: the state-gain observer needs k_dot, and phi(x) depends on x_n (n = 3), so it has "
    "no closed form; use the sliding-mode differentiator of Remark 5, with L a bound on |d^2 phi/dt^2|: in a file an "
    "[observer.kdot] table (type = \"levant\", L = 20), on the command line --set observer.kdot.type=levant "
    "--set observer.kdot.L=20, in Python StateGainObserver(..., kdot=LevantDifferentiator(L=20))"
)


def test_a_k_dot_without_closed_form_names_forms_that_work_and_they_do(tmp_path, capsys):
    path = BAD / "phi_needs_differentiator.toml"
    assert main(["run", "--config", str(path), "--out", str(tmp_path / "no")]) == 2
    assert capsys.readouterr().err.splitlines() == [KDOT_MESSAGE]
    # the command-line form, taken from the message itself, is accepted with --config and runs
    sets = [a for item in re.findall(r"--set ([^ ,]+)", KDOT_MESSAGE) for a in ("--set", item)]
    assert sets == ["--set", "observer.kdot.type=levant", "--set", "observer.kdot.L=20"]
    out = tmp_path / "yes"
    assert main(["run", "--config", str(path), *sets, "--t-final", "0.5", "--out", str(out)]) == 0
    assert 'type = "levant"' in (out / "config.toml").read_text()
    # the file's form and the Python form build the same observer
    text = path.read_text().replace("[controller]", '[observer.kdot]\ntype = "levant"\nL = 20\n\n[controller]')
    (tmp_path / "file.toml").write_text(text)
    loop, _ = config.load(tmp_path / "file.toml")
    assert loop.observer.kdot == LevantDifferentiator(L=20)
    assert dataclasses.replace(loop, observer=fuzzydob.StateGainObserver(k0=5.5, zeta_hat0=10.0, kdot=LevantDifferentiator(L=20))) == loop


def test_a_state_that_became_non_finite_is_reported_before_the_gain(tmp_path, capsys):
    """Example 1's file, g = 1 + exp(x1^2 x2) >= 1, from x(0) = (3, 3, 3) without an observer: the
    kernel stops on a NaN g in a Runge-Kutta stage (|NaN| >= g_min is false), whose state is NaN."""
    overrides = ["initial.x0=[3.0, 3.0, 3.0]", "simulation.t_final=1"]
    loop, settings = config.from_dict(config.apply_overrides(example_data(1, "none"), overrides))
    raw = fixed.integrate(loop, settings)
    assert list(layout.STATUS)[raw.status] == "singular-gain"  # what the kernel decided, on the NaN state
    out = tmp_path / "d"
    assert main(["run", "--example", "1", "--observer", "none", "--set", "initial.x0=[3.0, 3.0, 3.0]", "--t-final", "1",
                 "--out", str(out)]) == 3
    assert capsys.readouterr().err.splitlines()[-1] == (
        "fuzzydob: run diverged: diverged at t = 0.119 s: the state became non-finite (in x2, x3, W1 and 4 more); "
        "x = [5.86291, nan, nan]")
    assert json.loads((out / "metrics.json").read_text())["status"] == "diverged"


def test_output_feedback_that_peaks_into_divergence_names_the_saturation():
    loop = fuzzydob.paper_example(1, "state-gain")
    free = simulate(dataclasses.replace(loop, state_observer=HighGainObserver(epsilon=0.01)), t_final=1.0, dt=5e-5)
    assert free.message == (
        "diverged at t = 0.07135 s: the state left |s_i| <= 1e+08; x = [0.662923, -93.945, -1.47e+18]; the state "
        "observer's estimates peaked (largest recorded |x_i - x_hat_i| = 2.51e+03) and nothing saturates them: set "
        "state_observer.saturation (fuzzydob.saturation_levels(result) gives 1.25 times the peaks of a state-feedback run)")
    levels = (1.31, 1.26, 1.85)  # about 1.25 times the state-feedback peaks
    held = simulate(dataclasses.replace(loop, state_observer=HighGainObserver(epsilon=0.01, saturation=levels)),
                    t_final=1.0, dt=5e-5)
    assert held.ok  # what the message suggests
    coarse = simulate(dataclasses.replace(loop, state_observer=HighGainObserver(epsilon=0.04, saturation=levels)),
                      t_final=30.0, dt=1e-4)
    # the state a diverging run stopped on is shown to 6 digits; its last digits are not the point here
    head, state, tail = re.fullmatch(r"(.*; x = )\[([^]]*)\](; .*)", coarse.message).groups()
    assert head == "diverged at t = 27.6139 s: the state left |s_i| <= 1e+08; x = "
    assert [float(v) for v in state.split(", ")] == pytest.approx([-0.888078, 51.162, 1.5517e+10], rel=1e-4)
    assert tail == (
        "; the state observer's estimates peaked (largest recorded |x_i - x_hat_i| = 588), saturated for the "
        "controller at state_observer.saturation = [1.31, 1.26, 1.85]: lower state_observer.epsilon, or the levels "
        "(fuzzydob.saturation_levels(result, margin) from a state-feedback run)")
