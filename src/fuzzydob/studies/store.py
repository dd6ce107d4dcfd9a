"""A study's folder: the resolved study, its results chunk by chunk, and the final tables.

Layout of ``DIR``:

``study.toml``
    the resolved study (its base experiment in full) and its fingerprint;
``chunks/*.json``
    the rows of each finished chunk, each file written whole and then renamed into place, so that
    a study killed at any moment leaves only complete chunks;
``runs.parquet``, ``runs.csv``
    one row per run in design order, written (also atomically) once every run is done.

A folder that holds the chunks of the same study is resumed: only its missing runs are run.  One
that holds another study's is refused, or emptied with ``restart``.
"""

from __future__ import annotations

import json
import os
import shutil
import tomllib
import uuid
from pathlib import Path

import tomli_w

from .._version import __version__
from .spec import Study, StudyError, fingerprint

CHUNKS = "chunks"


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{uuid.uuid4().hex[:8]}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class Folder:
    """The output folder of a study (or of a tuning: ``marker = "tune.toml"``, ``document`` its
    resolved file); :meth:`open` checks it before any run."""

    def __init__(self, out: str | Path, study: Study, marker: str = "study.toml", document: dict | None = None):
        self.out = Path(out)
        self.document = {"study": study.to_dict(), "base": study.base_data} if document is None else document
        self.fingerprint = fingerprint(self.document)
        self.marker = marker
        self.chunks = self.out / CHUNKS

    def problem(self, restart: bool) -> str | None:
        """Why this folder cannot take the study (``None``: it can)."""
        out = self.out
        if out.exists() and not out.is_dir():
            return f"--out {out}: exists and is not a folder"
        for parent in out.parents:
            if parent.exists():
                if not parent.is_dir():
                    return f"--out {out}: cannot be created: {parent} is not a folder"
                break
        if not out.exists() or not any(out.iterdir()):
            return None
        marker = out / self.marker
        what = self.marker.removesuffix(".toml")
        if not marker.exists():
            return f"--out {out}: exists and holds no {what} (no {self.marker}); choose a new or empty folder"
        if restart:
            return None
        try:
            held = tomllib.loads(marker.read_text(encoding="utf-8")).get("fuzzydob", {}).get("fingerprint")
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            held = None
        if held != self.fingerprint:
            return (f"--out {out}: holds the results of a different {what} (its {self.marker} differs from this one); "
                    "use --restart to discard them, or another folder")
        return None

    def open(self, restart: bool) -> None:
        """Make the folder (emptied with ``restart``) and write its marker (``study.toml``)."""
        problem = self.problem(restart)
        if problem:
            raise StudyError(problem)
        try:
            if restart and self.out.exists():
                for child in self.out.iterdir():
                    shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()
            self.chunks.mkdir(parents=True, exist_ok=True)
            for stale in self.chunks.glob(".*.tmp-*"):  # a chunk being written when the process was killed
                stale.unlink()
            doc = {"fuzzydob": {"version": __version__, "fingerprint": self.fingerprint}, **self.document}
            _atomic_write(self.out / self.marker, tomli_w.dumps(doc).encode())
        except OSError as exc:
            raise StudyError(f"--out {self.out}: cannot be written ({exc.strerror or exc})") from None

    def done(self) -> dict[int, dict]:
        """The rows on disk, by run index (a run in two chunks counts once)."""
        rows: dict[int, dict] = {}
        if not self.chunks.is_dir():
            return rows
        for path in sorted(self.chunks.glob("chunk-*.json")):
            for r in json.loads(path.read_text(encoding="utf-8")):
                rows.setdefault(int(r["run"]), r)
        return rows

    def write_chunk(self, rows: list[dict]) -> None:
        """Save one finished chunk (whole, or not at all)."""
        first = min(r["run"] for r in rows)
        name = f"chunk-{first:07d}-{uuid.uuid4().hex[:8]}.json"
        _atomic_write(self.chunks / name, json.dumps(rows).encode())

    def write_tables(self, table) -> None:
        """``runs.parquet`` and ``runs.csv`` from the finished table (a pandas DataFrame)."""
        import io

        buf = io.BytesIO()
        table.to_parquet(buf, engine="pyarrow", index=False)
        _atomic_write(self.out / "runs.parquet", buf.getvalue())
        _atomic_write(self.out / "runs.csv", table.to_csv(index=False).encode())
