"""A result tabulates and draws itself."""

import csv
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

import fuzzydob
from fuzzydob.report.labels import Labels


@pytest.fixture(scope="module")
def result():
    return fuzzydob.simulate(fuzzydob.paper_example(2), t_final=1.0)  # has disturbance and observer states


def test_to_pandas_has_the_csv_columns_and_the_signals(result):
    df = result.to_pandas()
    assert list(df.columns) == result.csv_columns()
    assert {"mu", "zeta_hat"} <= set(df.columns)
    assert list(df.index) == list(range(len(result.t))) and len(df) == 101
    for name in df.columns:
        np.testing.assert_array_equal(df[name].to_numpy(), result.t if name == "t" else result[name], err_msg=name)


def test_to_pandas_is_what_to_csv_writes(result, tmp_path):
    result.to_csv(tmp_path / "trajectory.csv")
    with open(tmp_path / "trajectory.csv") as fh:
        header, *rows = csv.reader(fh)
    df = result.to_pandas()
    assert header == list(df.columns)
    np.testing.assert_array_equal(np.array([[float(v) if v else np.nan for v in row] for row in rows]), df.to_numpy())


def test_to_pandas_without_pandas_says_how_to_get_it(result, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # makes `import pandas` raise ImportError
    with pytest.raises(ImportError, match=r"^Result.to_pandas needs pandas: pip install pandas$"):
        result.to_pandas()


def test_plot_returns_a_figure_of_each_kind(result):
    summary = result.plot()
    assert isinstance(summary, Figure) and len(summary.axes) == 6
    assert summary.get_suptitle() == f"state-gain observer: {result.message}"
    outputs = result.plot("outputs", title="mine", labels=Labels(states=("pitch",)))
    assert isinstance(outputs, Figure) and len(outputs.axes) == 2
    assert outputs.get_suptitle() == "mine" and outputs.axes[0].get_ylabel() == "output pitch"
    with pytest.raises(ValueError, match="kind: must be 'summary' or 'outputs', got 'bode'"):
        result.plot("bode")


def test_importing_fuzzydob_imports_neither_matplotlib_nor_pandas():
    code = "import sys, fuzzydob; print(sorted({'matplotlib', 'pandas'} & set(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
