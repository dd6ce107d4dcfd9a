"""Messages that must send the user the right way: each as the exact line it prints, and what it
suggests tried where that is cheap."""

import dataclasses
import json
import re
from pathlib import Path

import fuzzydob
from fuzzydob import LevantDifferentiator, layout
from fuzzydob.engine.solvers import fixed
from fuzzydob.front.cli import main
from fuzzydob.front.report import example_data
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
