"""The benchmark of the observers on the field's plants (benchmarks/benchmark.toml): every
experiment it tunes is a valid one, its --quick form runs end to end with the same number of runs
for every observer, the tuned gains are stored so that a row reruns, and a plant that does not
exist is refused in one line."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from fuzzydob.front.cli import main
from fuzzydob.io import config
from fuzzydob.tuning import benchmark

SPEC = Path(__file__).resolve().parents[1] / "benchmarks" / "benchmark.toml"

pytestmark = pytest.mark.xdist_group("benchmark")


def test_every_experiment_of_the_benchmark_is_valid():
    spec = benchmark.load(SPEC)
    b = spec["benchmark"]
    assert {p["name"] for p in spec["plants"]} == {"inverted-pendulum", "duffing", "van-der-pol", "dc-motor", "flexible-joint"}
    assert set(b["observers"]) == {"state-gain", "set-invariance", "constant-gain", "eso", "none"} and len(b["seeds"]) == 3
    for plant in spec["plants"]:
        for cls in b["classes"]:
            for obs in b["observers"]:
                data = benchmark.experiment(plant, cls, spec["observers"][obs], b["t_final"])
                loop, settings = config.from_dict(data)
                assert loop.actuator.u_max == plant["U"] and loop.observer.kind == obs
                t = benchmark.tuning(Path("x.toml"), plant, spec["observers"][obs], b, 1)["tune"]
                assert t["constraints"] == [f"max_abs_u <= {float(plant['U'])!r}"] and t["objective"] == "rms_e1_last10s"
                assert t["budget"] == b["budget"]  # the same runs for every observer


def test_the_quick_benchmark_runs_and_its_rows_rerun(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["benchmark", str(SPEC), "--quick", "--out", str(out)]) == 0
    tunings = pd.read_csv(out / "tunings.csv")
    assert len(tunings) == 2 and set(tunings["observer"]) == {"state-gain", "none"}
    assert tunings["runs"].nunique() == 1  # 3 gains or 2: the same total number of runs
    board = pd.read_csv(out / "leaderboard.csv")
    assert len(board) == 2 and sorted(board["rank"]) == [1, 2]
    assert (out / "leaderboard.png").stat().st_size > 10_000 and (out / "leaderboard.md").read_text().startswith("# ")
    # the tuned gains are stored: the best.toml of a tuning reruns its row's scenario
    folder = out / "tunings" / "van-der-pol-dead-zone-none" / "seed-1"
    comparison = pd.read_csv(folder / "comparison.csv")
    tuned = comparison[(comparison["gains"] == "tuned") & (comparison["reference.parameters.A"] == 1.0)]
    rerun = tmp_path / "rerun"
    assert main(["run", "--config", str(folder / "best.toml"), "--out", str(rerun)]) == 0
    m = json.loads((rerun / "metrics.json").read_text())
    assert m["rms_e1_last10s"] == pytest.approx(float(tuned["rms_e1_last10s"].iloc[0]), rel=1e-12)


def test_a_plant_that_does_not_exist_is_refused_in_one_line(tmp_path, capsys):
    assert main(["benchmark", str(SPEC), "--plant", "segway", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["fuzzydob: error: --plant: no plant 'segway' in benchmark.toml; the plants are inverted-pendulum, "
                   "duffing, van-der-pol, dc-motor, flexible-joint"]
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("edit, expected", [
    (lambda t: t.replace('classes = ["dead-zone", "jump"]', 'classes = ["dead-zone", "drift"]'),
     "benchmark.classes: must be among dead-zone, jump, got 'drift'"),
    (lambda t: t.replace('observers = ["state-gain", "set-invariance"', 'observers = ["kalman", "set-invariance"'),
     "benchmark.observers: 'kalman' has no [observers.kalman] table"),
    (lambda t: t.replace('file = "plants/duffing.toml"', 'file = "plants/nowhere.toml"'),
     "plant[1].file: no such file 'plants/nowhere.toml' (relative to benchmark.toml)"),
    (lambda t: t.replace('[benchmark]', '[benchmarks]', 1), "benchmark file: missing the [benchmark] table"),
])
def test_a_bad_benchmark_file_is_refused_in_one_line(edit, expected, tmp_path, capsys):
    folder = tmp_path / "spec"
    (folder / "plants").mkdir(parents=True)
    for plant in (SPEC.parent / "plants").glob("*.toml"):
        (folder / "plants" / plant.name).write_text(plant.read_text())
    (folder / "benchmark.toml").write_text(edit(SPEC.read_text()))
    assert main(["benchmark", str(folder / "benchmark.toml"), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"fuzzydob: error: {expected}"]
    assert not (tmp_path / "b").exists()


def test_the_benchmark_s_workers_must_be_positive(tmp_path, capsys):
    assert main(["benchmark", str(SPEC), "--workers", "0", "--out", str(tmp_path / "b")]) == 2
    assert capsys.readouterr().err.strip() == "fuzzydob: error: argument --workers: must be >= 1, got 0"
