"""The command line end to end, on short horizons."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from fuzzydob.front.cli import main

REQUIRED_COLUMNS = ["t", "x1", "x2", "x3", "y", "y_d", "e1", "e_f", "u", "d", "D", "d_hat", "w_norm"]
REQUIRED_METRICS = ["status", "t_end", "rms_e1_last10s", "max_abs_e1_last10s", "max_abs_u", "switch_events"]


def _rows(path):
    with open(path) as fh:
        return list(csv.reader(fh))


def test_run_writes_its_files_and_the_config_reproduces_it_exactly(tmp_path, capsys):
    out = tmp_path / "a"
    assert main(["run", "--example", "1", "--observer", "set-invariance", "--t-final", "2", "--out", str(out)]) == 0
    rows = _rows(out / "trajectory.csv")
    header = rows[0]
    assert all(c in header for c in REQUIRED_COLUMNS)
    assert len(rows) == 1 + 201  # default record interval 0.01 s
    assert float(rows[-1][header.index("t")]) == 2.0
    m = json.loads((out / "metrics.json").read_text())
    assert all(k in m for k in REQUIRED_METRICS) and m["status"] == "ok" and m["t_end"] == 2.0
    for name in ("config.toml", "summary.png", "summary.pdf"):
        assert (out / name).stat().st_size > 0
    printed = capsys.readouterr().out
    assert "completed" in printed and f"tracking = {'yes' if m['tracking'] else 'no'}" in printed

    again = tmp_path / "b"
    assert main(["run", "--config", str(out / "config.toml"), "--out", str(again)]) == 0
    assert (again / "trajectory.csv").read_bytes() == (out / "trajectory.csv").read_bytes()
    assert (again / "metrics.json").read_text() == (out / "metrics.json").read_text()


def test_options_reach_the_simulation(tmp_path):
    out = tmp_path / "o"
    assert main(["run", "--example", "2", "--observer", "none", "--basis", "grid", "--t-final", "1",
                 "--dt", "0.002", "--record-dt", "0.1", "--method", "euler", "--out", str(out)]) == 0
    text = (out / "config.toml").read_text()
    assert 'rules = "grid"' in text and 'method = "euler"' in text and "dt = 0.002" in text
    assert len(_rows(out / "trajectory.csv")) == 1 + 11


def test_kdot_option_selects_the_differentiator(tmp_path):
    out = tmp_path / "k"
    assert main(["run", "--example", "2", "--kdot", "levant", "--t-final", "2", "--out", str(out)]) == 0
    text = (out / "config.toml").read_text()
    assert 'type = "levant"' in text and "L = 10.0" in text
    header = _rows(out / "trajectory.csv")[0]
    assert "k_dot" in header and "k_dot_hat" in header
    again = tmp_path / "k2"
    assert main(["run", "--config", str(out / "config.toml"), "--out", str(again)]) == 0
    assert (again / "trajectory.csv").read_bytes() == (out / "trajectory.csv").read_bytes()


def test_a_diverging_run_writes_its_files_says_why_and_exits_3(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["run", "--example", "1", "--observer", "none", "--t-final", "8", "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "diverged at t =" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "diverged" and 0 < m["t_end"] < 8
    assert len(_rows(out / "trajectory.csv")) > 10 and (out / "summary.png").exists()


@pytest.mark.parametrize("argv, expected", [
    (["run", "--example", "3", "--out", "x"], "argument --example: invalid choice: 3 (choose from 1, 2)"),
    (["run", "--example", "1", "--observer", "kalman", "--out", "x"], "invalid choice: 'kalman' (choose from 'state-gain', 'set-invariance', 'constant-gain', 'none', 'eso')"),
    (["run", "--example", "1", "--basis", "full", "--out", "x"], "argument --basis: invalid choice: 'full' (choose from 'diagonal', 'grid')"),
    (["run", "--example", "1", "--dt", "-1", "--out", "x"], "argument --dt: must be a finite number > 0, got '-1'"),
    (["run", "--example", "1", "--dt", "abc", "--out", "x"], "argument --dt: must be a number > 0, got 'abc'"),
    (["run", "--example", "1", "--t-final", "1", "--dt", "2", "--out", "x"], "simulation.dt: must be below t_final = 1.0, got 2.0"),
    (["run", "--example", "1", "--record-dt", "0.0015", "--out", "x"], "simulation.record_dt: must be a whole number of steps"),
    (["run", "--example", "1"], "the following arguments are required: --out"),
    (["run", "--out", "x"], "one of the arguments --example --config is required"),
    (["run", "--config", "missing.toml", "--out", "x"], "--config: no such file 'missing.toml'"),
    (["reproduce", "--out", "x", "--jobs", "0"], "argument --jobs: must be >= 1, got 0"),
    (["run", "--example", "1", "--observer", "none", "--kdot", "levant", "--out", "x"], "kdot: only the state-gain observer uses k_dot, not 'none'"),
    (["simulate"], "invalid choice: 'simulate' (choose from 'run', 'example', 'study', 'tune', 'theory', 'export', 'actuators', "
                   "'benchmark', 'warmup', 'reproduce')"),
    (["example", "3"], "argument number: invalid choice: 3 (choose from 1, 2)"),
])
def test_bad_arguments_exit_2_with_one_line(argv, expected, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], captured.err
    assert "Traceback" not in captured.err
    assert not (tmp_path / "x").exists()


def test_reproduce_writes_figures_tables_and_index(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--t-final", "3", "--jobs", "2"]) == 0
    err = capsys.readouterr().err
    assert "[10/10]" in err and "index.html" in err
    for stem in ("fig2_example1_outputs", "fig3_example1_set_invariance", "fig4_example2", "fig5_example2_set_invariance",
                 "kdot_exact_vs_levant"):
        assert (out / f"{stem}.png").stat().st_size > 10_000 and (out / f"{stem}.pdf").exists()
    table = _rows(out / "metrics.csv")
    assert len(table) == 1 + 10 and table[0][:4] == ["example", "observer", "status", "tracking"]
    verdicts = [row[3] for row in table[1:]]
    assert set(verdicts) <= {"True", "False"}
    assert any(row[2] == "ok" and row[3] == "False" for row in table[1:])  # completed, not tracking (3 s)
    html = (out / "index.html").read_text()
    assert "fig2_example1_outputs.png" in html and "<table>" in html
    assert html.count("<td class='bad'>no</td>") == verdicts.count("False")  # each run that does not track, marked
    assert "<th>tracking</th>" in html and "<th>control_energy<br>([u]^2 s)</th>" in html and "[y] = rad" in html
    md = (out / "metrics.md").read_text()
    assert md.count("\n") == 2 + 10 and md.startswith("| example | observer | status | tracking |")
    assert md.count("| no |") + md.count("| yes |") == 10
    for ex in (1, 2):
        for obs in ("state-gain", "set-invariance", "constant-gain", "none", "state-gain-levant"):
            assert (out / f"example{ex}" / obs / "trajectory.csv").exists()


def test_example_prints_the_shipped_file_which_runs(tmp_path, capsys):
    assert main(["example", "2"]) == 0
    text = capsys.readouterr().out
    assert "[plant]" in text and 'f = "f0 + f1*x2 + f2*x1"' in text
    mine = tmp_path / "mine.toml"
    mine.write_text(text.replace("c1 = 2.5", "c1 = 4.0"))
    assert main(["run", "--config", str(mine), "--t-final", "2", "--out", str(tmp_path / "o")]) == 0
    assert "c1 = 4.0" in (tmp_path / "o" / "config.toml").read_text()


def test_console_script_is_installed(tmp_path):
    exe = Path(sys.executable).with_name("fuzzydob")  # installed beside this interpreter
    assert exe.exists(), f"the fuzzydob console script is not installed at {exe}"
    bad = subprocess.run([exe, "run", "--example", "1", "--observer", "x", "--out", str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr
    ok = subprocess.run([exe, "run", "--example", "2", "--t-final", "0.5", "--out", str(tmp_path / "r")], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "r" / "trajectory.csv").exists()


# test_a_first_run_of_a_structure_says_it_compiles (a first `run` prints "fuzzydob: compiling ...",
# "fuzzydob: compiled ... s", a second nothing) is part of test_engine.py's test_a_cold_start, the
# suite's one run on an empty kernel cache.


def test_no_writable_folder_for_compiled_code_is_one_line(tmp_path):
    import os
    import subprocess
    import sys

    (tmp_path / "file").write_text("")
    (tmp_path / "tmp").mkdir()
    (tmp_path / "tmp" / f"fuzzydob-{os.getuid()}").write_text("")  # the per-user fallback is taken by a file
    env = {**os.environ, "FUZZYDOB_CACHE_DIR": str(tmp_path / "file" / "sub"), "TMPDIR": str(tmp_path / "tmp")}
    r = subprocess.run([sys.executable, "-m", "fuzzydob.front.cli", "run", "--example", "2", "--t-final", "0.1",
                        "--out", str(tmp_path / "out")], env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("fuzzydob: error: no usable cache folder: ")
    assert not (tmp_path / "out").exists()
