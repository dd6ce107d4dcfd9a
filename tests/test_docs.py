"""The Python examples of the docs run as written."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("doc", ["README.md", "docs/experiments.md"])
def test_python_blocks_run(doc, capsys):
    path = ROOT / doc
    text = path.read_text()
    blocks = list(re.finditer(r"```python\n(.*?)```", text, flags=re.S))
    assert blocks
    for block in blocks:
        # at the block's own lines of the file, so inspect.getsource finds a function it defines
        code = "\n" * text.count("\n", 0, block.start(1)) + block.group(1)
        exec(compile(code, str(path), "exec"), {})
    assert "Status." in capsys.readouterr().out


def test_the_readme_lists_every_observer():
    from fuzzydob.system.dob import ALL_OBSERVERS

    line = re.search(r"^Observers: (.*?)\. Rule bases", (ROOT / "README.md").read_text(), flags=re.S | re.M)
    assert line is not None
    assert set(re.findall(r"`([a-z-]+)`", line.group(1))) >= set(ALL_OBSERVERS)


@pytest.mark.parametrize("example", [1, 2])
def test_an_example_files_method_comment_names_every_method(example):
    import fuzzydob
    from fuzzydob.simulate import METHODS

    text = fuzzydob.paper.experiment_file(example).read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("method = "))
    if "#" in line:  # a comment that lists alternatives lists them all
        assert set(re.findall(r'"(\w+)"', line)) == set(METHODS), line
