"""A corpus of experiment files with one mistake each: every one gives its one-line message and
exit code 2, and writes nothing.  Each file's first line says what it must print."""

from pathlib import Path

import pytest

from fuzzydob.front.cli import main

CORPUS = sorted((Path(__file__).parent / "bad_configs").glob("*.toml"))


def test_the_corpus_is_there():
    assert len(CORPUS) >= 20


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_bad_file_gives_its_message_and_exit_2(path, tmp_path, capsys):
    expected = path.read_text().splitlines()[0].removeprefix("# expect: ")
    out = tmp_path / "out"
    assert main(["run", "--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("fuzzydob: error: ") and expected in err[0], err[0]
    assert not out.exists()


@pytest.mark.parametrize("override, expected", [
    ("controller.c1=-1", "controller.c1: must be > 0, got -1"),
    ("controller.c1", "--set: expected key=value with a dotted key, got 'controller.c1'"),
    ("controller.c1.x=1", "--set controller.c1.x=1: controller.c1 is not a table"),
    ("observer.type=set-invariance", "observer: unknown key 'k0'"),
    ("disturbance.parameters.m=abc", "disturbance.parameters.m: must be a finite number, got 'abc'"),
    ("disturbance.parameters.treshold=0.4",
     "disturbance.parameters.treshold: unused, no expression of the disturbance names it (did you mean 'threshold'?)"),
    ("plant.parameters.g00=1", "plant.parameters.g00: unused, no expression of the plant names it (its expressions use no parameters)"),
    ("reference.parameters.w=2", "reference.parameters.w: unused, no expression of the reference names it (its expressions use A)"),
    ("measurement.sample_time=0.0025", "measurement.sample_time: must be a whole number of steps dt = 0.001, got 0.0025"),
    ("controller.c1=inf", "controller.c1: must be a finite number, got inf"),
    ("initial.x0=[nan, 0, 0]", "initial.x0[0]: must be a finite number, got nan"),
    ('plant.f="9**9**9"', "plant.f: the constant 9**9**9 is too large (about 10^(3.7e8)); numbers must stay within the float range"),
    ('plant.f="' + "x1+" * 3000 + 'x1"', "plant.f: the expression is 9002 characters long; the limit is 2000"),
    ('plant.f="x1 + 1e999"', "plant.f: the number 1e999 is too large (about 10^(999))"),
    ('plant.g="2 + 1/(x1 - x1)"', "plant.g: the expression is undefined or not finite (2 + 1/(x1 - x1) reduces to zoo)"),
    ('disturbance.regimes=[{when = "true", d = "0"}, {d = "1"}]', 'disturbance.regimes[0].when: "true" may only be the last regime'),
    ('observer.kdot={type = {name = "levant"}, L = 10.0}', "observer.kdot.type: must be one of levant, got {'name': 'levant'}"),
])
def test_bad_overrides(override, expected, tmp_path, capsys):
    assert main(["run", "--example", "1", "--set", override, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err


def test_a_binary_config_file_names_the_file_and_the_byte(tmp_path, capsys):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"[simulation]\nt_final = 1.0\n\x80\x81")
    assert main(["run", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"fuzzydob: error: --config: {path} is not a UTF-8 text file (byte 0x80 at position 27)"]
    assert not (tmp_path / "o").exists()
