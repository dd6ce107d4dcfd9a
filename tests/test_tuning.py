"""Gain tuning: a case with a known answer, determinism, resume after SIGKILL, bad tuning files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from fuzzydob.front.cli import main
from fuzzydob.studies import StudyError, study
from fuzzydob.tuning import tune

EXE = Path(sys.executable).with_name("fuzzydob")
QUIET = {"progress": lambda msg: None}


def _tuning(**kw) -> dict:
    t = {"base": "example-2", "set": {"simulation.t_final": 15.0}, "objective": "control_energy",
         "constraints": ["rms_e1_last10s <= 0.025"], "seed": 3, "budget": 160, "popsize": 8,
         "gain": [{"key": "controller.c1", "range": [1.0, 24.0], "scale": "log"}]}
    t.update(kw)
    return {"tune": t}


def _rms(c1s) -> list[float]:
    df = study({"study": {"base": "example-2", "set": {"simulation.t_final": 15.0},
                          "vary": [{"key": "controller.c1", "values": [float(c) for c in c1s]}]}}, workers=2, quiet=True, **QUIET)
    return list(df["rms_e1_last10s"]), list(df["control_energy"])


def test_the_smallest_gain_meeting_the_bound_is_found_to_two_percent():
    """Example 2's plant is linear; over c1 in [1, 24] its residual falls and its control energy
    grows with c1 (checked here), so the least energy meeting rms <= 0.025 is at the smallest such c1."""
    grid = [1.0, 2.0, 4.0, 8.0, 16.0, 24.0]
    rms, energy = _rms(grid)
    assert all(a > b for a, b in zip(rms, rms[1:])) and all(a < b for a, b in zip(energy, energy[1:]))
    coarse = [4.0 + 0.25 * i for i in range(17)]  # rms(4) > 0.025 > rms(8): the boundary in between
    first = next(c for c, r in zip(coarse, _rms(coarse)[0]) if r <= 0.025)
    fine = [first - 0.25 + 0.01 * i for i in range(26)]
    c1_star = next(c for c, r in zip(fine, _rms(fine)[0]) if r <= 0.025)  # to 0.01, about 0.15%
    res = tune(_tuning(), workers=2, **QUIET)
    assert res.feasible
    assert res.gains["controller.c1"] == pytest.approx(c1_star, rel=0.02)
    assert (res.history["rms_e1_last10s"] <= 0.025).sum() > 0


def test_the_result_does_not_depend_on_the_number_of_workers():
    small = _tuning(budget=48, popsize=4, set={"simulation.t_final": 5.0})
    one = tune(small, workers=1, **QUIET)
    two = tune(small, workers=2, **QUIET)
    assert one.gains == two.gains and one.generations == two.generations
    # the count of the size check: the generations it pays for, and no more runs than it says (and the base's gains)
    from fuzzydob.tuning import load, spec

    assert one.generations == spec.generations(48, 4, 1) == 12
    assert len(one.history) <= spec.n_runs(load(small)) + 1 == 5 * 12 + 1  # scipy's population: 5 at least
    assert max(c["candidates"] for c in one.convergence) == spec.population(4, 1) == 5
    pd.testing.assert_frame_equal(one.history, two.history, check_exact=True)


def test_max_runs_limits_a_tuning_before_anything_is_written(tmp_path, capsys):
    import tomli_w

    from fuzzydob.tuning import load, spec

    file = tmp_path / "t.toml"
    file.write_text(tomli_w.dumps(_tuning()))
    assert spec.n_runs(load(file)) == 8 * 1 * 20 == 160  # budget 160, 8 candidates: 20 generations
    out = tmp_path / "out"
    assert main(["tune", str(file), "--out", str(out), "--max-runs", "159"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "fuzzydob: error: tune: 8 candidates x 1 scenario(s) x 20 generations = 160 runs, more than the limit of 159: "
        "lower tune.budget, tune.popsize or the scenarios (or raise the limit with --max-runs)"]
    assert not out.exists()
    with pytest.raises(StudyError, match="160 runs, more than the limit of 100"):
        tune(load(file), tmp_path / "api", max_runs=100, **QUIET)
    assert not (tmp_path / "api").exists()


def test_infeasible_everywhere_is_a_result_not_an_error(tmp_path):
    res = tune(_tuning(budget=32, popsize=4, constraints=["rms_e1_last10s <= 1e-9"], set={"simulation.t_final": 3.0}),
               tmp_path / "T", workers=2, **QUIET)
    assert not res.feasible and res.violation > 0
    assert (tmp_path / "T" / "best.toml").exists() and (tmp_path / "T" / "index.html").exists()


def test_a_tuning_killed_with_sigkill_resumes_to_the_uninterrupted_result(tmp_path):
    file = tmp_path / "t.toml"
    file.write_text(
        '[tune]\nbase = "example-2"\nset = { "simulation.t_final" = 15.0 }\nobjective = "control_energy"\n'
        'constraints = ["rms_e1_last10s <= 0.025"]\nseed = 5\nbudget = 64\npopsize = 4\n'
        '[[tune.gain]]\nkey = "controller.c1"\nrange = [1.0, 24.0]\nscale = "log"\n'
        '[[tune.scenario]]\n"reference.parameters.A" = 0.5\n[[tune.scenario]]\n"reference.parameters.A" = 1.0\n'
    )
    whole = tmp_path / "whole"
    assert subprocess.run([EXE, "tune", str(file), "--out", str(whole), "--workers", "2"], capture_output=True,
                          timeout=600).returncode == 0
    out = tmp_path / "killed"
    proc = subprocess.Popen([EXE, "tune", str(file), "--out", str(out), "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while len(list((out / "chunks").glob("chunk-*.json")) if (out / "chunks").is_dir() else []) < 12 and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert proc.poll() is None, "the tuning ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    assert not (out / "history.csv").exists()
    again = subprocess.run([EXE, "tune", str(file), "--out", str(out), "--workers", "2"], capture_output=True, text=True,
                           timeout=600)
    assert again.returncode == 0, again.stderr
    for name in ("history.csv", "comparison.csv", "best.toml"):
        assert (out / name).read_bytes() == (whole / name).read_bytes(), name
    history = pd.read_csv(out / "history.csv")
    assert history["run"].is_unique and list(history["run"]) == list(range(len(history)))


def test_best_toml_reruns_the_tuned_gains(tmp_path):
    said = []
    res = tune(_tuning(budget=32, popsize=4, set={"simulation.t_final": 5.0}), tmp_path / "T", workers=2,
               progress=said.append)
    # what it does after the last generation, said before it does it
    assert said[-3] == "tune: running the base's own gains for the comparison (1 scenario(s)) ..."
    assert said[-2].startswith("tune: ") and " runs (" in said[-2]  # its summary
    assert said[-1] == f"tune: writing best.toml, history.parquet and the report into {tmp_path / 'T'} ..."
    assert main(["run", "--config", str(tmp_path / "T" / "best.toml"), "--out", str(tmp_path / "R")]) == 0
    rerun = pd.read_json(tmp_path / "R" / "metrics.json", typ="series")
    tuned = res.comparison[res.comparison["gains"] == "tuned"].iloc[0]
    assert rerun["control_energy"] == pytest.approx(tuned["control_energy"], rel=1e-12)


@pytest.mark.parametrize("change, message", [
    ({"objective": "fun"}, "tune.objective: must be one of"),
    ({"aggregate": "median"}, "tune.aggregate: must be one of worst, mean, got 'median'"),
    ({"constraints": ["rms <= 1"]}, "tune.constraints[0]: unknown metric 'rms'"),
    ({"constraints": ["rms_e1_last10s = 1"]}, "tune.constraints[0]: must be 'METRIC <= NUMBER'"),
    ({"gain": []}, "tune.gain: must list at least one"),
    ({"gain": [{"key": "controller.c1", "values": [1.0, 2.0]}]}, "tune.gain[0]: unknown key 'values'"),
    ({"gain": [{"key": "controller.c1", "range": [-1.0, 2.0]}]}, "tune.gain[0].range: controller.c1: must be > 0"),
    ({"gain": [{"key": "controller.c1", "range": [0.0, 2.0], "scale": "log"}]}, "a log scale needs low > 0"),
    ({"budget": 10}, "tune.budget: 10 runs do not cover two generations"),
    ({"popsize": 2}, "tune.popsize: must be an integer >= 4, got 2"),
    ({"scenario": [{"controller.gamma": -1.0}]}, "tune.scenario[0]: controller.gamma: must be > 0"),
    ({"scenario": [{"reference.parameters.A": 1.0}], "vary": [{"key": "controller.gamma", "values": [1.0]}]},
     "not both"),
    ({"base": "example-9"}, "tune.base: the paper has examples 1 and 2"),
    ({"theorey": True}, "tune: unknown key 'theorey' (did you mean 'theory'?)"),
    ({"budget": 100000000000000, "popsize": 100000000},
     "tune: 100000000 candidates x 1 scenario(s) x 1000000 generations = 100000000000000 runs, more than the limit of "
     "10000000: lower tune.budget, tune.popsize or the scenarios (or raise the limit with --max-runs)"),
    ({"budget": 10**30, "vary": [{"key": f"initial.x0[{i}]", "range": [0.1, 0.2], "num": 10**8} for i in (0, 1)]},
     "tune: 8 candidates x 10000000000000000 scenario(s) x 12500000000000 generations = 1000000000000000000000000000000 "
     "runs, more than the limit of 10000000"),
    ({"gain": [{"key": "reference.parameters.AA", "range": [0.5, 2.0]}]},
     "tune.gain[0]: reference.parameters.AA: unused, no expression of the reference names it (did you mean 'A'?)"),
    ({"set": {"disturbance.parameters.mm": 2.0}},
     "tune.set: disturbance.parameters.mm: unused, no expression of the disturbance names it (did you mean 'm'?)"),
    ({"scenario": [{"plant.parameters.f00": 1.0}]},
     "tune.scenario[0]: plant.parameters.f00: unused, no expression of the plant names it (did you mean 'f0'?)"),
])
def test_a_bad_tuning_file_exits_2_with_one_line_and_writes_nothing(change, message, tmp_path, capsys):
    import tomli_w

    file = tmp_path / "bad.toml"
    file.write_text(tomli_w.dumps(_tuning(**change)))
    out = tmp_path / "out"
    assert main(["tune", str(file), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fuzzydob: error: ") and message in err[0], err
    assert not out.exists()


def test_the_evaluations_figure_keeps_its_legend_off_the_data_and_its_text_at_8_pt_or_more():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Text

    from fuzzydob.tuning import report, spec

    t = spec.from_dict(_tuning(budget=32, popsize=4, set={"simulation.t_final": 3.0},
                               gain=[{"key": "controller.c1", "range": [1.0, 24.0], "scale": "log"},
                                     {"key": "initial.x0[0]", "range": [0.1, 0.9]}],
                               vary=[{"key": "reference.parameters.A", "values": [0.5, 1.0]}]))
    res = tune(t, workers=2, **QUIET)
    fig = report.figure_evaluations(t, res)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    texts = [a for a in fig.findobj(Text) if a.get_visible() and a.get_text().strip()]
    assert texts and min(a.get_fontsize() for a in texts) >= 8, sorted({(a.get_fontsize(), a.get_text()) for a in texts})[:3]
    panels = [ax for ax in fig.axes if ax.collections]
    assert len(panels) == 2 and len(fig.legends) == 1 and not any(ax.get_legend() for ax in panels)
    legend = fig.legends[0].get_window_extent(renderer)
    assert not any(legend.overlaps(ax.get_window_extent(renderer)) for ax in panels)  # below them, off every point
    entries = [e.get_text() for e in fig.legends[0].get_texts()]
    assert entries[:2] == ["reference.parameters.A = 0.5", "reference.parameters.A = 1.0"] and "tuned" in entries
    assert panels[1].get_xlabel() == r"initial pitch $\theta$ [rad] (initial.x0[0])"  # Example 2's state, with its unit
