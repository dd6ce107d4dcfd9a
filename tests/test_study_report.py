"""The report of a study: figures that fit its shape, failed runs marked and counted, a page whose
links and images all work (checked in a real headless chromium)."""

from __future__ import annotations

import html.parser
import math
import os
import re
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from fuzzydob.studies import load, report, spec, study

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--allow-file-access-from-files"]

# Example 1 over 3 s: without an observer, the smaller gains diverge before the end
SHORT = {"simulation.t_final": 3.0}
OBSERVERS = {"key": "observer", "values": ["state-gain", "none"]}


def _run(tmp_path_factory, name: str, table: dict):
    out = tmp_path_factory.mktemp(name) / "S"
    st = load({"study": table})
    df = study(st, out=out, workers=2, quiet=True, progress=lambda msg: None)
    return st, df, out


@pytest.fixture(scope="module")
def line(tmp_path_factory):
    return _run(tmp_path_factory, "line", {"base": "example-1", "set": SHORT, "vary": [
        OBSERVERS, {"key": "controller.c1", "range": [1.0, 4.0], "num": 4}]})


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    return _run(tmp_path_factory, "grid", {"base": "example-1", "set": SHORT, "vary": [
        OBSERVERS, {"key": "controller.c1", "range": [1.0, 4.0], "num": 3},
        {"key": "initial.x0[0]", "range": [0.2, 2.0], "num": 3}]})


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    return _run(tmp_path_factory, "drawn", {"base": "example-1", "set": SHORT, "design": "random", "samples": 6, "vary": [
        {**OBSERVERS, "each": True}, {"key": "controller.c1", "range": [0.5, 8.0], "scale": "log"}]})


def _some_fail(df: pd.DataFrame) -> pd.Series:
    """Which runs did not complete; the checks below need some of each kind."""
    failed = df["status"] != "ok"
    assert failed.any() and not failed.all(), df[["run", "observer", "status"]]
    return failed


def _count_marks(ax) -> int:
    """How many failed runs ``ax`` marks: crosses, or hatched cells of a heatmap."""
    total = 0
    for c in ax.collections:
        if c.get_gid() != "failed":
            continue
        offsets = c.get_offsets()
        total += len(offsets) if type(c).__name__ == "PathCollection" else len(c.get_paths())
    return total


def _figures(st, df) -> dict:
    return {stem: fig for stem, fig, _ in report.figures(st, df)}


def _pngs(out) -> set[str]:
    return {p.stem for p in out.glob("*.png")}


# --- figures that fit the shape ------------------------------------------------------------


def test_one_axis_draws_each_metric_against_it_one_line_per_observer_failures_crossed(line):
    st, df, out = line
    failed = _some_fail(df)
    assert _pngs(out) == {"metrics_vs_controller-c1"}
    assert (out / "metrics_vs_controller-c1.pdf").stat().st_size > 5_000
    fig = _figures(st, df)["metrics_vs_controller-c1"]
    panels = [ax for ax in fig.axes if ax.get_ylabel()]
    assert [ax.get_ylabel().split(" (")[0] for ax in panels][:2] == ["RMS $e_1$", "max $|u|$"]
    assert panels[-1].get_xlabel() == "controller.c1"
    for ax in panels:
        assert _count_marks(ax) == failed.sum()
        assert len([ln for ln in ax.get_lines() if len(ln.get_xdata()) == 4]) == 2  # one line per observer
    legend = [t.get_text() for t in panels[0].get_legend().get_texts()]
    assert "did not complete" in legend and any("no observer" in t for t in legend)


def test_two_axes_give_log_colour_heatmaps_one_panel_per_observer_failed_cells_hatched(grid):
    st, df, out = grid
    failed = _some_fail(df)
    assert _pngs(out) == {"heatmap_rms_e1_last10s", "heatmap_max_abs_u"}
    fig = _figures(st, df)["heatmap_rms_e1_last10s"]
    panels = [ax for ax in fig.axes if ax.get_images()]
    assert [ax.get_title().split(" (")[0] for ax in panels] == ["state-gain", "none"]
    for ax, obs in zip(panels, ["state-gain", "none"]):
        assert _count_marks(ax) == (failed & (df["observer"] == obs)).sum()
        assert ax.get_images()[0].get_array().shape == (3, 3)
    assert type(panels[0].get_images()[0].norm).__name__ == "LogNorm"
    assert panels[0].get_xlabel() == "controller.c1" and panels[0].get_ylabel() == "initial $x_{1}$ (initial.x0[0])"


def test_a_random_design_shows_the_spread_and_the_distributions_per_observer(drawn):
    st, df, out = drawn
    assert len(df) == 12 and set(df["observer"]) == {"state-gain", "none"}
    assert _pngs(out) == {"metrics_vs_controller-c1", "distributions"}
    figs = _figures(st, df)
    against = [ax for ax in figs["metrics_vs_controller-c1"].axes if ax.get_ylabel()]
    assert against[0].get_xscale() == "log"  # the vary's scale
    assert any(c.get_alpha() == pytest.approx(0.4) for c in against[0].collections)  # every run drawn as a point
    dist = figs["distributions"]
    ecdfs = [ax for ax in dist.axes if ax.get_ylabel() == "fraction of runs"]
    boxes = [ax for ax in dist.axes if ax.get_ylabel() and ax not in ecdfs]
    assert len(ecdfs) == 2 and len(boxes) == 2
    n_failed = int((df["status"] != "ok").sum())
    for ax in ecdfs + boxes:
        assert _count_marks(ax) == n_failed
    assert [t.get_text() for t in boxes[0].get_xticklabels()] == ["state-gain", "none"]
    legend = [t.get_text() for t in dist.legends[0].get_texts()]
    assert legend[0].startswith("state-gain observer (Sec. III): 6 runs")


# --- the page ------------------------------------------------------------------------------


def _cells(page: str, css: str) -> list[str]:
    return re.findall(rf"<td class='{css}'>([^<]*)</td>", page)


def test_the_page_sums_up_the_study_and_marks_the_failed_runs(line):
    st, df, out = line
    failed = _some_fail(df)
    page = (out / "index.html").read_text()
    assert f"{failed.sum()} of {len(df)} runs did not complete" in page
    assert "grid of 2 × 4 = 8 runs" in page
    for obs in ("state-gain", "none"):
        ok = df[(df["observer"] == obs) & ~failed]["rms_e1_last10s"]
        median = report._text(float(np.median(ok))) if len(ok) else "–"
        row = re.search(rf"<tr><td>{obs}</td><td>4</td><td class='[a-z]*'>(\d+)</td><td>([^<]*)</td>", page)
        assert row is not None, obs
        assert int(row.group(1)) == (failed & (df["observer"] == obs)).sum() and row.group(2) == median
    statuses = [s for s in _cells(page, "bad") if s not in ("ok",) and not s.isdigit()]
    # every failed run's status is marked twice: in the list of failures and in the head of the table
    assert sorted(statuses) == sorted(list(df.loc[failed, "status"]) * 2)
    assert page.count("<tr class='failed'>") == 2 * failed.sum()
    for name in ("runs.csv", "runs.parquet", "study.toml"):
        assert f'href="{name}"' in page


def _study_of(table: dict):
    return load({"study": table})


def _synthetic(st, failed=lambda r: False, empty=lambda r: False) -> pd.DataFrame:
    """A table of the design of ``st`` with made-up metrics (no simulation)."""
    rng = np.random.default_rng(3)
    rows = []
    for r in spec.runs(st, False):
        bad, nan = failed(r), empty(r)
        v = math.nan if nan else float(rng.lognormal(-1, 1))
        rows.append({"run": r.index, **{k: list(x) if isinstance(x, tuple) else x for k, x in r.values},
                     "status": "diverged" if bad else "ok", "message": "diverged at t = 1 s" if bad else "completed",
                     "t_end": 1.0 if bad else 2.0, "window": 10.0, "rms_e1_last10s": v, "max_abs_e1_last10s": v,
                     "iae_e1": v, "max_abs_u": math.nan if nan else float(rng.uniform(1, 20)), "control_energy": v,
                     "switch_events": 0, "final_D_error": v, "tracking": not bad})
    return pd.DataFrame.from_records(rows)


BASE = {"base": "example-2", "set": {"simulation.t_final": 2.0}}
SHAPES = {
    "single-run": ({**BASE, "vary": [{"key": "controller.c1", "values": [2.0]}]}, {}, {"metrics_by_group"}),
    "all-failed-some-nan": (
        {**BASE, "vary": [OBSERVERS, {"key": "controller.c1", "range": [1, 3], "num": 3},
                          {"key": "controller.gamma", "values": [1.0, 2.0]}]},
        {"failed": lambda r: True, "empty": lambda r: r.index % 2 == 0}, {"heatmap_rms_e1_last10s", "heatmap_max_abs_u"}),
    "every-metric-nan": ({**BASE, "vary": [{"key": "controller.c1", "range": [1, 3], "num": 3}]},
                         {"failed": lambda r: True, "empty": lambda r: True}, {"metrics_vs_controller-c1"}),
    "a-list-varied-whole": ({**BASE, "vary": [{"key": "initial.x0", "values": [[0.5, 0.0], [0.2, 0.1]]},
                                              {"key": "controller.c1", "range": [1, 3], "num": 2}]},
                            {"failed": lambda r: r.index == 1}, {"metrics_vs_controller-c1"}),
    "three-axes": ({**BASE, "vary": [{"key": "controller.c1", "range": [1, 3], "num": 2},
                                     {"key": "controller.gamma", "values": [1, 2, 4]},
                                     {"key": "initial.x0[0]", "range": [0.1, 1.0], "num": 2, "scale": "log"}]},
                   {"failed": lambda r: r.index % 5 == 0},
                   {"metrics_vs_controller-c1", "metrics_vs_controller-gamma", "metrics_vs_initial-x0-0"}),
    "sobol-of-names": ({**BASE, "design": "sobol", "samples": 8,
                        "vary": [{"key": "observer", "values": ["state-gain", "set-invariance", "none"]},
                                 {"key": "basis.rules", "values": ["diagonal", "grid"]}]},
                       {"failed": lambda r: r.index % 3 == 0}, {"metrics_by_group", "distributions"}),
    "lhs-two-axes": ({**BASE, "design": "lhs", "samples": 10,
                      "vary": [{"key": "controller.c1", "range": [1, 3]}, {"key": "controller.gamma", "range": [0.1, 10], "scale": "log"}]},
                     {"failed": lambda r: r.index < 3, "empty": lambda r: r.index == 0},
                     {"scatter_rms_e1_last10s", "metrics_vs_controller-c1", "metrics_vs_controller-gamma", "distributions"}),
    "one-draw": ({**BASE, "design": "random", "samples": 1, "vary": [{"key": "controller.c1", "range": [1, 3]}]},
                 {}, {"metrics_by_group", "distributions"}),
}


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_every_shape_gets_its_figures_and_a_page(name, tmp_path):
    table, kw, stems = SHAPES[name]
    st = _study_of(table)
    df = _synthetic(st, **kw)
    written = report.write(tmp_path, st, df, pdf=False)  # the studies above write the PDFs
    assert {p.stem for p in written if p.suffix == ".png"} == stems
    assert all(p.stat().st_size > 0 for p in written) and {p.suffix for p in written} == {".png", ".html"}
    page = (tmp_path / "index.html").read_text()
    n_failed = int((df["status"] != "ok").sum())
    assert (f"{n_failed} of {len(df)} runs did not complete" in page) == (n_failed > 0)
    assert page.count("<img ") == len(stems)
    for stem, fig in _figures(st, df).items():
        if stem == "distributions":  # a run without a value has no place on an ECDF
            continue
        marks = [_count_marks(ax) for ax in fig.axes]
        if stem.startswith(("heatmap", "scatter")):  # one panel per group: each run in one of them
            assert sum(marks) == n_failed, stem
        else:  # one panel per metric, each marking every failed run
            assert [m for m in marks if m] == ([n_failed] * len([ax for ax in fig.axes if ax.get_xlabel() or ax.get_ylabel()])
                                               if n_failed else []), stem


def test_a_list_varied_whole_names_its_groups_by_the_list():
    st = _study_of(SHAPES["a-list-varied-whole"][0])
    numeric, categorical = report.shape(st, _synthetic(st))
    assert numeric == [("controller.c1", "linear")] and categorical == ["initial.x0"]
    grouped, heading, _ = report.groups(st, _synthetic(st), categorical)
    assert heading == "initial.x0" and [g["name"] for g in grouped] == ["[0.5, 0]", "[0.2, 0.1]"]


def test_the_shape_skips_keys_with_one_value_and_takes_the_scale_of_the_vary():
    st = _study_of({**BASE, "vary": [{"key": "controller.c1", "values": [2.0]}, {"key": "observer", "values": ["none"]},
                                     {"key": "controller.gamma", "range": [0.1, 10.0], "num": 3, "scale": "log"},
                                     {"key": "measurement.sample_time", "values": [0.001, 0.01, 0.1]},
                                     {"key": "basis.rules", "values": ["diagonal", "grid"]}]})
    numeric, categorical = report.shape(st, _synthetic(st))
    assert numeric == [("controller.gamma", "log"), ("measurement.sample_time", "log")]  # three decades: log
    assert categorical == ["basis.rules"]


def test_many_combinations_are_grouped_by_the_observer_and_said_so():
    st = _study_of({**BASE, "vary": [{"key": "observer", "values": ["state-gain", "set-invariance", "constant-gain", "none"]},
                                     {"key": "basis.rules", "values": ["diagonal", "grid"]},
                                     {"key": "controller.gamma", "values": [True, False, 3.0]}]})
    df = _synthetic(st)
    grouped, heading, note = report.groups(st, df, report.shape(st, df)[1])
    assert heading == "observer" and len(grouped) == 4 and "24 combinations" in note
    assert [g["color"] for g in grouped] == ["tab:blue", "tab:orange", "tab:green", "tab:red"]  # the observers' colours


@pytest.mark.parametrize("base, key, label", [
    ("example-2", "initial.x0[0]", r"initial pitch $\theta$ [rad] (initial.x0[0])"),
    ("example-2", "initial.x0[1]", "initial pitch rate $q$ [rad/s] (initial.x0[1])"),
    ("example-2", "measurement.noise_std[1]", "sensor noise std on pitch rate $q$ [rad/s] (measurement.noise_std[1])"),
    ("example-2", "disturbance.initial[0]", r"initial $\mu(\theta)$ (disturbance.initial[0])"),
    ("example-1", "initial.x0[2]", "initial $x_{3}$ (initial.x0[2])"),  # Example 1 names no units
    ("example-1", "simulation.dt", "simulation.dt [s]"),
    ("example-1", "measurement.sample_time", "measurement.sample_time [s]"),
    ("example-1", "controller.c1", "controller.c1"),  # docs/outputs.md gives no unit: the key as it is
    ("example-1", "measurement.noise_std", "measurement.noise_std"),  # one value for states of several units
])
def test_known_keys_are_labelled_with_their_name_and_unit(base, key, label):
    st = _study_of({"base": base, "vary": [{"key": "controller.c1", "values": [1.0, 2.0]}]})
    assert report.key_label(key, report.base_labels(st)) == label


def test_the_axes_of_a_study_figure_name_known_keys_with_their_units():
    st = _study_of(SHAPES["three-axes"][0])  # Example 2: x1 is the pitch, in rad
    figs = _figures(st, _synthetic(st))
    bottom = [ax for ax in figs["metrics_vs_initial-x0-0"].axes if ax.get_xlabel()]
    assert [ax.get_xlabel() for ax in bottom] == [r"initial pitch $\theta$ [rad] (initial.x0[0])"]
    assert [ax.get_xlabel() for ax in figs["metrics_vs_controller-c1"].axes if ax.get_xlabel()] == ["controller.c1"]


def test_text_from_the_study_is_escaped(tmp_path):
    st = _study_of({**BASE, "vary": [{"key": "basis.rules", "values": ["<b>bold</b>", "a & b"]}]})
    df = _synthetic(st)
    report.write(tmp_path, st, df.assign(message="<script>alert(1)</script>"), pdf=False)
    page = (tmp_path / "index.html").read_text()
    assert "<b>bold</b>" not in page and "&lt;b&gt;bold&lt;/b&gt;" in page and "a &amp; b" in page
    assert "<script>alert" not in page and page.count("<script>") == 1  # only the page's own image check


def test_the_page_shows_the_head_of_a_long_table_and_the_first_failures(tmp_path):
    st = _study_of({**BASE, "vary": [{"key": "controller.c1", "range": [1, 3], "num": 30}]})
    df = _synthetic(st, failed=lambda r: r.index >= 5).assign(seed=3797230521)
    report.write(tmp_path, st, df, pdf=False)
    page = (tmp_path / "index.html").read_text()
    head = page.split("<h2>Runs</h2>")[1]
    assert "The first 20 of 30 runs" in head and head.count("<tr class=") == 20
    assert "25 run(s) (the first 20; all in runs.csv)" in page
    assert "<td class=''>3797230521</td>" in head  # a seed in full, not 3.797e+09


# --- in a browser --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed: .ci/run installs Debian's chromium")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    return CHROMIUM


def _chromium(browser: str, *args, profile) -> subprocess.CompletedProcess:
    return subprocess.run([browser, *FLAGS, f"--user-data-dir={profile}", *args], capture_output=True, text=True, timeout=120)


class _Refs(html.parser.HTMLParser):
    """Every ``img src`` and ``a href`` of a page, and the attributes of its ``<body>``."""

    def __init__(self):
        super().__init__()
        self.refs: list[tuple[str, str]] = []
        self.body: dict = {}

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.refs.append(("img", attrs.get("src", "")))
        elif tag == "a":
            self.refs.append(("a", attrs.get("href", "")))
        elif tag == "body":
            self.body = attrs


def test_in_chromium_every_link_and_image_is_a_file_beside_the_page_and_every_image_decodes(drawn, browser, tmp_path):
    _, _, out = drawn
    dom = _chromium(browser, "--virtual-time-budget=5000", "--dump-dom", (out / "index.html").as_uri(),
                    profile=tmp_path / "profile").stdout
    refs = _Refs()
    refs.feed(dom)
    images = [src for tag, src in refs.refs if tag == "img"]
    assert len(images) == 2 and {"runs.csv", "runs.parquet", "study.toml"} <= {h for _, h in refs.refs}
    for tag, ref in refs.refs:
        assert ref and "://" not in ref and not ref.startswith(("/", "#")), ref  # relative: the folder can move
        assert (out / ref).is_file(), f"{tag} {ref} is missing"
    assert refs.body.get("data-images") == f"{len(images)} images, 0 broken"


def test_in_chromium_a_broken_image_is_reported(line, browser, tmp_path):
    _, _, out = line
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "metrics_vs_controller-c1.png").write_bytes(b"not a png")
    dom = _chromium(browser, "--virtual-time-budget=5000", "--dump-dom", (copy / "index.html").as_uri(),
                    profile=tmp_path / "profile").stdout
    refs = _Refs()
    refs.feed(dom)
    assert refs.body.get("data-images") == "1 images, 1 broken"  # the check above can fail


def test_in_chromium_the_page_draws(grid, browser, tmp_path):
    _, _, out = grid
    shot = tmp_path / "page.png"
    _chromium(browser, f"--screenshot={shot}", "--window-size=1280,2400", (out / "index.html").as_uri(),
              profile=tmp_path / "profile")
    assert shot.exists() and shot.stat().st_size > 50_000  # the heatmaps drew, not a blank page


#: Records on the <body> how far each scroll box's content overflows it (px; <= 0: it fits).
_MEASURE = """<script>
window.addEventListener("load", function () {
  var boxes = document.querySelectorAll("div.wide"), wide = [];
  for (var i = 0; i < boxes.length; i++) { wide.push(boxes[i].scrollWidth - boxes[i].clientWidth); }
  document.body.setAttribute("data-overflow", wide.join(","));
});
</script>"""


def test_in_chromium_the_failures_and_their_messages_fit_the_page_without_scrolling(line, browser, tmp_path):
    _, df, out = line
    assert _some_fail(df).any() and df.loc[df["status"] != "ok", "message"].str.len().min() > 80  # long messages
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    page = (copy / "index.html").read_text()
    (copy / "index.html").write_text(page.replace("</body>", _MEASURE + "</body>"))
    dom = _chromium(browser, "--window-size=900,2000", "--virtual-time-budget=5000", "--dump-dom",
                    (copy / "index.html").as_uri(), profile=tmp_path / "profile").stdout
    refs = _Refs()
    refs.feed(dom)
    overflow = [int(v) for v in refs.body["data-overflow"].split(",")]
    assert len(overflow) == 2 and overflow[0] <= 0, overflow  # the failures' table: wrapped, no scroll box
