"""The reproduction page, opened in a real headless browser (Debian's chromium)."""

import os
import shutil
import subprocess

import pytest

from fuzzydob.front.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--allow-file-access-from-files"]


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed: .ci/run installs Debian's chromium")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    out = tmp_path_factory.mktemp("rep") / "results"
    assert main(["reproduce", "--out", str(out), "--t-final", "3"]) == 0
    return out


def _chromium(*args, profile) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args], capture_output=True, text=True, timeout=120)


def test_the_page_renders_its_table_with_the_verdict_and_the_figures(page, tmp_path):
    dom = _chromium("--dump-dom", (page / "index.html").as_uri(), profile=tmp_path / "profile").stdout
    assert "<th>tracking</th>" in dom and "<th>status</th>" in dom
    assert dom.count("<tr>") >= 11  # the header and one row per run
    assert "<td class=\"bad\">no</td>" in dom  # Example 2 without an observer does not track
    for figure in ("fig2_example1_outputs.png", "fig4_example2.png", "kdot_exact_vs_levant.png"):
        assert figure in dom and (page / figure).stat().st_size > 10_000


def test_the_page_draws(page, tmp_path):
    shot = tmp_path / "page.png"
    _chromium(f"--screenshot={shot}", "--window-size=1280,2400", (page / "index.html").as_uri(), profile=tmp_path / "profile")
    assert shot.exists() and shot.stat().st_size > 50_000  # the figures drew, not a blank page
