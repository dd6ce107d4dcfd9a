"""Output folders: checked before anything runs, complete whatever the run's fate, in place only
once complete (docs/outputs.md)."""

import csv
import json
import sys
from pathlib import Path

import pytest

from fuzzydob.front.cli import main
from fuzzydob.front.report import staged

RUN_FILES = ["config.toml", "metrics.json", "summary.pdf", "summary.png", "trajectory.csv"]


def _strict_json(path):
    """JSON as the standard has it: NaN or Infinity in the file is an error."""
    def refuse(name):
        raise ValueError(f"{path}: non-standard JSON constant {name}")

    return json.loads(Path(path).read_text(), parse_constant=refuse)


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _no_simulation(monkeypatch):
    def refuse(*args, **kw):
        raise AssertionError("simulated before the output folder was checked")

    for module in ("fuzzydob.simulate", "fuzzydob.front.report"):
        monkeypatch.setattr(sys.modules[module], "run", refuse)


@pytest.mark.parametrize("command", ["run", "reproduce"])
@pytest.mark.parametrize("where, expected", [
    ("file", "--out {out}: exists and is not a folder"),
    ("under-file", "--out {out}: cannot be created: {file} is not a folder"),
    ("proc", "--out {out}: cannot be created ("),  # then the system's reason
])
def test_an_output_that_cannot_be_written_exits_2_before_simulating(command, where, expected, tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    file = tmp_path / "afile"
    file.write_text("mine\n")
    out = {"file": file, "under-file": file / "sub" / "x", "proc": Path("/proc/fuzzydob-out")}[where]
    argv = ["run", "--example", "1"] if command == "run" else ["reproduce"]
    assert main([*argv, "--t-final", "2", "--out", str(out)]) == 2
    assert _error_line(capsys).startswith("fuzzydob: error: " + expected.format(out=out, file=file))
    assert file.read_text() == "mine\n" and [p.name for p in tmp_path.iterdir()] == ["afile"]


def test_a_record_too_large_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "X"
    assert main(["run", "--example", "1", "--t-final", "1e9", "--out", str(out)]) == 2
    line = _error_line(capsys)
    assert line.startswith("fuzzydob: error: simulation.") and "record_dt" in line
    assert list(tmp_path.iterdir()) == []


def test_a_record_too_large_in_reproduce_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "new" / "R"
    assert main(["reproduce", "--t-final", "1e9", "--jobs", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("fuzzydob: error: simulation.")
    assert "record_dt" in err
    assert list(tmp_path.iterdir()) == []  # nor the parent folder made for it


def test_a_run_that_stops_at_t0_writes_a_complete_folder_and_exits_3(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["run", "--example", "1", "--set", "plant.g=x1 - 0.5", "--out", str(out)]) == 3
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "fell below g_min" in captured.err
    assert "tracking = no" in captured.out
    assert sorted(p.name for p in out.iterdir()) == RUN_FILES
    for name in RUN_FILES:
        assert (out / name).stat().st_size > 0
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == 1 and rows[0][:2] == ["t", "x1"]  # the header alone
    m = _strict_json(out / "metrics.json")
    assert m["status"] == "singular-gain" and m["t_end"] == 0.0 and m["tracking"] is False
    assert m["rms_e1_last10s"] is None and m["max_abs_u"] is None and m["final_D_error"] is None
    assert m["units"]["control_energy"] == "[u]^2 s"
    assert not list(tmp_path.glob(".*partial*"))


def test_metrics_json_is_standard_json_with_units(tmp_path):
    out = tmp_path / "e2"
    assert main(["run", "--example", "2", "--t-final", "1", "--out", str(out)]) == 0
    m = _strict_json(out / "metrics.json")
    assert isinstance(m["tracking"], bool)
    assert m["units"] == {
        "t_end": "s", "window": "s", "rms_e1_last10s": "rad", "max_abs_e1_last10s": "rad", "iae_e1": "rad s",
        "max_abs_u": "rad", "control_energy": "rad^2 s", "switch_events": "count", "final_D_error": "rad/s^2",
    }


def test_a_rerun_replaces_the_outputs_and_keeps_other_files(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--example", "2", "--t-final", "1", "--out", str(out)]) == 0
    (out / "notes.txt").write_text("mine\n")
    (out / "trajectory.csv").write_text("stale\n")
    assert main(["run", "--example", "2", "--t-final", "2", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([*RUN_FILES, "notes.txt"])
    assert (out / "notes.txt").read_text() == "mine\n"
    assert _strict_json(out / "metrics.json")["t_end"] == 2.0
    assert (out / "trajectory.csv").read_text().startswith("t,")


def test_staged_moves_a_folder_into_place_only_when_complete(tmp_path):
    out = tmp_path / "a" / "b" / "X"
    with pytest.raises(KeyboardInterrupt):
        with staged(out) as folder:
            assert folder.parent == out.parent and folder.name.startswith(".X.partial-")
            (folder / "sub").mkdir()
            (folder / "sub" / "f.txt").write_text("1")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []  # the parents made for it are gone too

    with staged(out) as folder:
        (folder / "sub").mkdir()
        (folder / "sub" / "f.txt").write_text("1")
        assert not out.exists()
    assert (out / "sub" / "f.txt").read_text() == "1" and sorted(p.name for p in out.parent.iterdir()) == ["X"]

    (out / "keep.txt").write_text("k")
    with pytest.raises(RuntimeError):
        with staged(out) as folder:
            assert folder.parent == out
            (folder / "sub").mkdir()
            raise RuntimeError("boom")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt", "sub"] and (out / "sub" / "f.txt").exists()

    with staged(out) as folder:
        (folder / "sub").mkdir()
        (folder / "sub" / "g.txt").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt", "sub"]
    assert [p.name for p in (out / "sub").iterdir()] == ["g.txt"]  # a folder is replaced as a whole


def test_tables_write_a_missing_measure_as_an_empty_cell(tmp_path):
    from fuzzydob.front.report import _write_tables
    from fuzzydob.report.labels import TABLE_COLUMNS

    row = {c: float("nan") for c in TABLE_COLUMNS} | {"example": 1, "observer": "none", "status": "singular-gain",
                                                      "tracking": False, "switch_events": 0}
    _write_tables(tmp_path, [row])
    with open(tmp_path / "metrics.csv") as fh:
        header, values = list(csv.reader(fh))
    cells = dict(zip(header, values))
    assert cells["rms_e1_last10s"] == "" and cells["tracking"] == "False" and cells["switch_events"] == "0"
    assert "| singular-gain | no | nan |" in (tmp_path / "metrics.md").read_text()
