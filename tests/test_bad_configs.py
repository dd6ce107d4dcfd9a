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
])
def test_bad_overrides(override, expected, tmp_path, capsys):
    assert main(["run", "--example", "1", "--set", override, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
