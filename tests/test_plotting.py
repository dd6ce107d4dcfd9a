"""Figures: no global matplotlib state, and the panels draw what the components report."""

import dataclasses
import io
import struct
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.figure import Figure

import fuzzydob
from fuzzydob.metrics import left_band_at, tracking_bound
from fuzzydob.report import plotting


def test_importing_and_plotting_leave_the_backend_and_rcparams_alone(tmp_path):
    png = tmp_path / "summary.png"
    script = textwrap.dedent(f"""
        import copy, sys
        import matplotlib
        matplotlib.use("svg")
        backend, before = matplotlib.get_backend(), copy.deepcopy(dict(matplotlib.rcParams))
        import fuzzydob
        from fuzzydob.report import plotting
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


@pytest.fixture(scope="module")
def stopped_at_zero():
    """Example 1 with a control gain that vanishes at x0: a singular gain at the first step."""
    data = fuzzydob.config.read(fuzzydob.paper.experiment_file(1))
    loop, _ = fuzzydob.config.from_dict(fuzzydob.config.apply_overrides(data, ["plant.g=x1 - 0.5"]))
    result = fuzzydob.simulate(loop, t_final=1.0)
    assert len(result.t) == 0 and result.status is fuzzydob.Status.SINGULAR_GAIN and result.t_end == 0.0
    return result


def _texts(fig) -> list[str]:
    return [t.get_text().replace("\n", " ") for ax in fig.axes for t in ax.texts]  # notes are wrapped


def test_a_run_that_stopped_at_t0_draws_a_summary_that_says_so(stopped_at_zero, tmp_path):
    fig = plotting.figure_run(stopped_at_zero, "Example 1, state-gain")
    paths = plotting.save(fig, tmp_path / "summary")
    assert all(p.stat().st_size > 0 for p in paths)
    notes = [t for t in _texts(fig) if t.startswith("stopped at t = 0 s:")]
    assert len(notes) == 6  # every panel says why it is empty
    assert "|g(x)| fell below" in notes[0]


@pytest.mark.parametrize("rows", [0, 1])
def test_every_figure_draws_an_empty_or_one_row_result(rows):
    full = fuzzydob.simulate(fuzzydob.paper_example(2, observer="set-invariance"), t_final=1.0)
    short = dataclasses.replace(full, t=full.t[:rows], data=full.data[:rows], status=fuzzydob.Status.SINGULAR_GAIN,
                                message="|g(x)| fell below g_min", t_end=float(full.t[0]))
    figures = [
        plotting.figure_run(short, "t"),
        plotting.figure_outputs({"set-invariance": short}, "t"),
        plotting.figure_outputs({"set-invariance": short, "other": full}, "t"),
        plotting.figure_fig3(short, "t"),
        plotting.figure_fig4({"set-invariance": short, "other": full}, "set-invariance", "t"),
        plotting.figure_fig5(short, "t"),
        plotting.figure_kdot({2: (short, short)}, "t"),
    ]
    for fig in figures:
        fig.savefig(io.BytesIO(), format="png")  # drawing, not only building, must not fail or warn
        legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()] if fig.axes[0].get_legend() else []
        said = any(t.startswith("stopped at t = 0 s: |g(x)| fell below") for t in _texts(fig))
        assert said or any("(stopped at t = 0 s)" in t for t in legend)  # beside a full run: in its legend entry


@pytest.fixture(scope="module")
def example2_runs():
    return {obs: fuzzydob.simulate(fuzzydob.paper_example(2, observer=obs), t_final=15.0)
            for obs in ("set-invariance", "none")}


def test_a_completed_run_that_does_not_track_is_marked(example2_runs):
    good, bad = example2_runs["set-invariance"], example2_runs["none"]
    assert bad.ok and not fuzzydob.metrics(bad)["tracking"] and fuzzydob.metrics(good)["tracking"]
    fig = plotting.figure_run(bad, "Example 2, none")
    assert fig.get_suptitle() == "Example 2, none: completed"
    assert [t.get_text()[:16] for t in fig.texts][1:] == ["does not track: "]  # under the title
    assert any("(does not track" in t.get_text() for t in fig.axes[0].get_legend().get_texts())
    assert _texts(fig).count("does not track") == 5  # as a stopped run is marked: every other panel
    fig = plotting.figure_run(good, "Example 2, set-invariance")
    assert len(fig.texts) == 1 and "does not track" not in _texts(fig)  # the title alone
    for fig in (plotting.figure_outputs(example2_runs, "t"), plotting.figure_fig4(example2_runs, "set-invariance", "t")):
        entries = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert [e for e in entries if "does not track" in e] == [e for e in entries if e.startswith("no observer")]
        assert len(entries) == 3


def test_k_panels_skip_observers_without_a_state_dependent_gain():
    runs = {obs: fuzzydob.simulate(fuzzydob.paper_example(1, observer=obs), t_final=3.0) for obs in fuzzydob.OBSERVERS}
    assert [obs for obs, r in runs.items() if r.loop.observer.uses_phi] == ["state-gain"]
    assert all(np.isnan(r["k_dot"]).all() for obs, r in runs.items() if obs != "state-gain")
    fig = plotting.figure_kdot({1: (runs["state-gain"], runs["set-invariance"]), 2: (runs["constant-gain"], runs["none"])}, "t")
    fig.savefig(io.BytesIO(), format="png")  # no warning (an all-NaN nanmin would warn)
    top = fig.axes[0], fig.axes[1]
    assert [line.get_label() for line in top[0].get_lines()] == [r"exact $\dot k$ (chain rule)"]
    assert top[1].get_lines() == [] and top[1].get_legend() is None
    assert "set-invariance observer: no state-dependent gain" in " ".join(t.get_text() for t in top[0].texts)
    assert "constant-gain and none observer: no state-dependent gain" in " ".join(t.get_text() for t in top[1].texts)
    assert all(ax.get_ylabel() == r"$\dot k$ [1/s$^2$]" for ax in top)  # k is a rate: 1/s


def test_the_reference_is_named_after_the_output():
    assert plotting.Labels().reference == "$y_d$"
    assert plotting.Labels(states=(r"pitch $\theta$", "q")).reference == r"$\theta_d$"
    assert plotting.Labels(states=("$x_1$",)).reference == "${x_1}_d$"
    result = fuzzydob.simulate(fuzzydob.paper_example(2), t_final=0.5)
    ax = Figure().subplots()
    plotting.plot_outputs(ax, {"state-gain": result}, plotting.Labels(states=(r"pitch $\theta$",)))
    assert ax.get_legend().get_texts()[0].get_text() == r"reference $\theta_d$"


def test_fig4_keeps_its_legend_off_the_peaks(example2_runs):
    fig = plotting.figure_fig4(example2_runs, "set-invariance", "t")
    fig.draw_without_rendering()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent().transformed(ax.transData.inverted())
    peak = max(float(np.max(r["y"][r["y"] < ax.get_ylim()[1]])) for r in example2_runs.values() if fuzzydob.metrics(r)["tracking"])
    assert legend.y0 > max(peak, float(np.max(example2_runs["set-invariance"]["y_d"])))


@pytest.mark.parametrize("title, shown", [("examples/friction_mass.toml", "friction_mass.toml"),
                                          ("/tmp/run/config.toml", "config.toml"),
                                          ("Example 1, state-gain", "Example 1, state-gain")])
def test_the_summary_of_an_experiment_file_is_titled_by_its_name(title, shown):
    result = fuzzydob.simulate(fuzzydob.paper_example(1), t_final=0.5)
    assert plotting.figure_run(result, title).get_suptitle().startswith(f"{shown}: completed")


def test_the_regime_index_has_integer_ticks():
    result = fuzzydob.simulate(fuzzydob.paper_example(2), t_final=1.0)
    stub = SimpleNamespace(state_names=(), thresholds=lambda: ())
    ax = Figure().subplots()
    plotting.plot_integral_state(ax, dataclasses.replace(result, loop=SimpleNamespace(disturbance=stub)))
    ticks = [t for t in ax.get_yticks() if ax.get_ylim()[0] <= t <= ax.get_ylim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks)


# --- thresholds from an experiment file's guards, times that do not depend on an axis --------


def _file_loop(example: int, observer: str = "set-invariance"):
    from fuzzydob.io.examples import example_data
    return fuzzydob.config.from_dict(example_data(example, observer))[0]


@pytest.fixture(scope="module")
def file_example2():
    """Example 2 from its shipped experiment file (an expression disturbance), 3 s."""
    return fuzzydob.simulate(_file_loop(2), t_final=3.0)


def _disturbance(when: str, **parameters):
    return fuzzydob.ExpressionDisturbance(
        n=2, regimes=({"when": when, "d": "1"}, {"when": "otherwise", "d": "0"}), D_expr="0", phi_expr="0",
        states=("mu",), rates=("x1",), initial=(0.0,), parameters=parameters)


@pytest.mark.parametrize("when, parameters, levels", [
    ("mu >= b0", {"b0": 1.5}, [1.5]),
    ("2*mu > 1", {}, [0.5]),
    ("mu**2 < 4", {}, [-2.0, 2.0]),
    ("abs(mu) > 1", {}, [-1.0, 1.0]),
    ("mu >= b0 and t < 8", {"b0": 1.5}, [1.5]),  # the level in mu; t is no level of mu
    ("x1 > 0", {}, []),
    ("t < 8", {}, []),
    ("mu > x1", {}, []),  # a level that moves with x1 is none
])
def test_an_expression_disturbance_reports_the_levels_of_its_first_state_where_a_condition_changes(when, parameters, levels):
    assert sorted(_disturbance(when, **parameters).thresholds()) == levels


@pytest.mark.parametrize("example, levels", [(1, [0.5]), (2, [-1.2, 1.5])])
def test_the_shipped_files_report_the_papers_thresholds(example, levels):
    assert sorted(_file_loop(example).disturbance.thresholds()) == levels  # jump at 0.5; dead zone -a0, b0


def test_an_experiment_files_thresholds_are_drawn_and_named_on_their_lines(file_example2):
    ax = Figure().subplots()
    plotting.plot_integral_state(ax, file_example2, plotting.Labels(eta=r"$\mu$"))
    assert sorted(_threshold_lines(ax)) == [-1.2, 1.5]
    lo, hi = ax.get_ylim()
    assert lo < -1.2 and 1.5 < hi
    texts = [t.get_text() for t in ax.texts]
    assert sorted(t for t in texts if " = " in t) == [r"$\mu$ = -1.2", r"$\mu$ = 1.5"]
    assert any("(dotted: the thresholds)" in t for t in texts)


def test_a_panel_without_thresholds_does_not_speak_of_them(file_example2):
    stub = SimpleNamespace(state_names=("mu",), thresholds=lambda: ())
    for fig_of in (lambda r: plotting.figure_run(r, "t"), lambda r: plotting.figure_fig5(r, "t")):
        fig = fig_of(dataclasses.replace(file_example2, loop=dataclasses.replace(
            file_example2.loop, disturbance=_disturbance("t < 8"))))
        ax = fig.axes[-1]
        assert _threshold_lines(ax) == [] and [ln for ln in ax.get_lines() if ln.get_linestyle() == ":"] == []
        assert not any("threshold" in t for t in _texts(fig))
    ax = Figure().subplots()
    plotting.plot_integral_state(ax, dataclasses.replace(file_example2, loop=SimpleNamespace(disturbance=stub)))
    assert not any("threshold" in t.get_text() for t in ax.texts)


def test_the_time_a_run_left_the_tracking_band_is_where_e1_stays_above_it():
    full = fuzzydob.simulate(fuzzydob.paper_example(2, observer="none"), t_final=1.0)
    t = full.t
    def with_e1(e1):
        data = full.data.copy()
        data[:, full.names.index("e1")] = e1
        data[:, full.names.index("y_d")] = 0.5  # the bound: 0.2 * 0.5 = 0.1
        return dataclasses.replace(full, data=data)
    assert left_band_at(with_e1(np.where(t < 0.4, 0.0, 0.2))) == pytest.approx(0.4)
    assert left_band_at(with_e1(np.where((t > 0.2) & (t < 0.3), 0.0, 0.2))) == pytest.approx(0.3)
    assert left_band_at(with_e1(np.full(len(t), 0.2))) == 0.0  # never inside
    assert left_band_at(with_e1(np.where(t < 0.4, 0.0, np.nan))) == pytest.approx(0.4)  # NaN: outside
    assert left_band_at(with_e1(np.where(t < 0.9, 0.2, 0.05))) is None  # ends inside
    assert left_band_at(dataclasses.replace(full, t=t[:0], data=full.data[:0])) is None


def test_the_figures_give_one_time_for_a_run_that_does_not_track_whatever_their_axes(example2_runs):
    since = left_band_at(example2_runs["none"])
    assert since is not None and 2.0 < since < 15.0
    said = []
    for fig in (plotting.figure_outputs(example2_runs, "t"), plotting.figure_fig4(example2_runs, "set-invariance", "t")):
        entries = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert not any("leaves the plot" in e for e in entries)  # where a curve leaves an axis depends on the axis
        said += [e for e in entries if f"from t = {since:.3g} s on" in e]
    assert len(said) == 2 and all(e.startswith("no observer (does not track:") for e in said)
    fig = plotting.figure_outputs(example2_runs, "t")
    bound = tracking_bound(float(np.max(np.abs(example2_runs["none"]["y_d"]))))
    assert [ln.get_ydata()[0] for ln in fig.axes[1].get_lines() if ln.get_gid() == "tracking-bound"] == [bound]


def test_fig5s_3d_tick_labels_do_not_overlap(file_example2):
    import itertools
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = plotting.figure_fig5(file_example2, "t")
    with matplotlib.rc_context(plotting.STYLE):  # as plotting.save draws it: the ticks follow the font and dpi
        fig.set_dpi(plotting.STYLE["savefig.dpi"])
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        renderer = canvas.get_renderer()
        ax = fig.axes[0]
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            boxes = {id(t): t.label1.get_window_extent(renderer) for t in axis.get_major_ticks()}
            drawn = [boxes[id(t)] for t in axis._update_ticks() if t.label1.get_text()]  # the ticks a 3-D axis draws
            assert len(drawn) >= 2, axis.axis_name
            assert not any(a.overlaps(b) for a, b in itertools.combinations(drawn, 2)), axis.axis_name
