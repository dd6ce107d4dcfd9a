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


def test_theory_groups_each_condition_under_its_theorem_and_says_what_they_mean(tmp_path, capsys):
    out = tmp_path / "th"
    assert main(["theory", "--example", "1", "--out", str(out)]) == 0
    said = capsys.readouterr()
    # the paper's gains: Theorem 2's c3 fails (2.625 - 2.667), which says nothing against a state-gain run
    assert said.out.splitlines() == [
        "Theorem 1 (this run's, the state-gain observer): rho = 0.6667, kappa/rho = 1253, p = 1254; every condition holds",
        "Theorem 2 (the set-invariance observer's, not this run's): c3_positive (-0.04167) fails",
        "Theorem 2's conditions are sufficient, not necessary, and stated for another observer: c3_positive fails, "
        "and this run tracks (rms e1 over the last 10 s = 0.01831).",
        f"files in {out}: theory.json, index.html",
    ]
    # it said what it was doing while it worked
    assert said.err.splitlines() == [
        "fuzzydob: theory: running the design (30 s, rk4) ...",
        "fuzzydob: theory: estimating W*, eps* and Delta over the run's region, and the theorems' constants ...",
        f"fuzzydob: theory: writing theory.json, the figures and index.html into {out} ...",
    ]
    doc = json.loads((out / "theory.json").read_text())
    assert {k: c["theorem"] for k, c in doc["conditions"].items()} == {
        "c0_positive": "theorem1", "c3_positive": "theorem2", "rho_positive": "theorem1",
        "kappa_over_rho_le_p": "theorem1", "V1_stays_below_p": "theorem1"}
    page = (out / "index.html").read_text()
    # the failing c3 sits under Theorem 2's heading, after every row of Theorem 1
    assert page.index("Theorem 1 (this run") < page.index("V1_stays_below_p") < page.index(
        "Theorem 2 (the set-invariance") < page.index("<td>c3_positive")
    assert "sufficient, not necessary" in page


def test_where_the_runs_own_theorem_fails_the_run_still_tracks_and_it_says_so(tmp_path, capsys):
    assert main(["theory", "--example", "1", "--observer", "set-invariance", "--out", str(tmp_path / "th")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("Theorem 2 (this run's, the set-invariance observer): rho = -0.08333, kappa/rho = n/a")
    assert lines[0].endswith("; V1_stays_below_p holds; c3_positive (-0.04167), rho_positive (-0.08333) fail")
    assert lines[1] == "Theorem 1 (the state-gain observer's, not this run's): every condition holds"
    assert lines[2] == ("The theorems' conditions are sufficient, not necessary: this run tracks (rms e1 over the last "
                        "10 s = 0.02029) although c3_positive, rho_positive fail.")


def test_a_run_on_a_terminal_says_what_it_does_and_is_silent_in_a_pipe(tmp_path):
    import os
    import pty
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "fuzzydob.front.cli", "run", "--example", "2", "--t-final", "0.5"]
    subprocess.run([*cmd, "--out", str(tmp_path / "warm")], check=True, capture_output=True)  # compiled, if need be
    piped = subprocess.run([*cmd, "--out", str(tmp_path / "pipe")], capture_output=True, text=True)
    assert piped.returncode == 0 and piped.stderr == ""
    leader, follower = pty.openpty()
    with subprocess.Popen([*cmd, "--out", str(tmp_path / "tty")], stdout=subprocess.DEVNULL, stderr=follower) as proc:
        os.close(follower)
        err = b""
        while True:
            try:
                chunk = os.read(leader, 4096)
            except OSError:  # the terminal closed with the process
                break
            if not chunk:
                break
            err += chunk
    os.close(leader)
    assert proc.returncode == 0
    assert err.decode().splitlines() == [
        "fuzzydob: running Example 2, state-gain (0.5 s, rk4) ...",
        f"fuzzydob: writing trajectory.csv, metrics.json and the figures into {tmp_path / 'tty'} ...",
    ]
