"""The report of a study: ``DIR/index.html`` (placeholder until the figures land)."""

from __future__ import annotations

from pathlib import Path


def write(out: Path, study, table) -> None:
    (Path(out) / "index.html").write_text("<html><body>" + table.head(20).to_html() + "</body></html>")
