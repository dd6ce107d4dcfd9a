"""The Python examples of the docs run as written."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("doc", ["README.md", "docs/experiments.md"])
def test_python_blocks_run(doc, capsys):
    path = ROOT / doc
    blocks = re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)
    assert blocks
    for code in blocks:
        exec(compile(code, str(path), "exec"), {})
    assert "Status." in capsys.readouterr().out
