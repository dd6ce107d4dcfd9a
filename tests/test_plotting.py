"""Figures: no global matplotlib state, and the panels draw what the components report."""

import dataclasses
import struct
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import pytest
from matplotlib.figure import Figure

import fuzzydob
from fuzzydob.front import plotting


def test_importing_and_plotting_leave_the_backend_and_rcparams_alone(tmp_path):
    png = tmp_path / "summary.png"
    script = textwrap.dedent(f"""
        import copy, sys
        import matplotlib
        matplotlib.use("svg")
        backend, before = matplotlib.get_backend(), copy.deepcopy(dict(matplotlib.rcParams))
        import fuzzydob
        from fuzzydob.front import plotting
        result = fuzzydob.simulate(fuzzydob.paper_example(1), t_final=1.0)
        plotting.save(plotting.figure_run(result, "t"), {str(png.with_suffix(""))!r})
        after = dict(matplotlib.rcParams)
        assert matplotlib.get_backend() == backend == "svg", matplotlib.get_backend()
        assert after.keys() == before.keys()
        changed = {{k: (before[k], after[k]) for k in before if after[k] != before[k]}}
        assert not changed, changed
        assert "matplotlib.pyplot" not in sys.modules
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    head = png.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert struct.unpack(">II", head[16:24]) == (11 * 150, 9 * 150)  # figsize at the house savefig.dpi
    assert png.with_suffix(".pdf").stat().st_size > 0


def _threshold_lines(ax) -> list[float]:
    return [float(line.get_ydata()[0]) for line in ax.get_lines() if list(line.get_xdata()) == [0, 1]]


@pytest.mark.parametrize("example, levels", [(1, [0.5]), (2, [1.5, -1.2])])
def test_the_integral_state_panel_draws_the_paper_thresholds(example, levels):
    result = fuzzydob.simulate(fuzzydob.paper_example(example), t_final=1.0)
    assert list(result.loop.disturbance.thresholds()) == levels  # jump: threshold; dead zone: b0, -a0
    ax = Figure().subplots()
    plotting.plot_integral_state(ax, result)
    assert _threshold_lines(ax) == levels
    lo, hi = ax.get_ylim()
    assert lo < min(levels) and max(levels) < hi


def test_the_integral_state_panel_draws_what_the_disturbance_reports():
    result = fuzzydob.simulate(fuzzydob.paper_example(2), t_final=1.0)
    reported = (0.25, -2.0, 3.0)
    stub = SimpleNamespace(state_names=("mu",), thresholds=lambda: reported)
    ax = Figure().subplots()
    plotting.plot_integral_state(ax, dataclasses.replace(result, loop=SimpleNamespace(disturbance=stub)))
    assert _threshold_lines(ax) == list(reported)
    lo, hi = ax.get_ylim()
    assert lo < -2.0 and 3.0 < hi
