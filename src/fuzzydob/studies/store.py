"""A study's folder: the resolved study, its results chunk by chunk, and the final tables.

Layout of ``DIR``:

``study.toml``
    the resolved study (its base experiment in full) and its fingerprint;
``chunks/*.json``
    the rows of each finished chunk, each file written whole and then renamed into place, so that
    a study killed at any moment leaves only complete chunks;
``runs.parquet``, ``runs.csv``
    one row per run in design order, written (also atomically) once every run is done;
``signals.zarr`` (with ``study.keep``)
    the kept signals of every run, one array ``(run, t)`` per signal, in a Zarr store that
    ``xarray.open_zarr`` opens; assembled at the end from ``chunks/*.npz`` (each chunk's signals,
    written before its rows, so that a chunk on disk always has them), one chunk in memory at a time.

A folder that holds the chunks of the same study is resumed: only its missing runs are run.  One
that holds another study's is refused, or emptied with ``restart``.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tomllib
import uuid
import warnings
from pathlib import Path

import numpy as np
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
            for orphan in self.chunks.glob("chunk-*.npz"):  # signals whose rows never reached the disk
                if not orphan.with_suffix(".json").exists():
                    orphan.unlink()
            for stale in self.out.glob(".signals.zarr.tmp-*"):
                shutil.rmtree(stale)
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

    def write_chunk(self, rows: list[dict], kept: dict[int, dict[str, np.ndarray]] | None = None) -> None:
        """Save one finished chunk (whole, or not at all), and first its runs' kept signals."""
        first = min(r["run"] for r in rows)
        name = f"chunk-{first:07d}-{uuid.uuid4().hex[:8]}"
        if kept:
            runs = sorted(kept)
            names = list(kept[runs[0]])
            length = max(len(kept[r][n]) for r in runs for n in names)
            blocks = {n: np.full((len(runs), length), np.nan) for n in names}
            for i, r in enumerate(runs):
                for n in names:
                    blocks[n][i, : len(kept[r][n])] = kept[r][n]
            buf = io.BytesIO()
            np.savez(buf, run=np.array(runs, dtype=np.int64), length=np.int64(length),  # read alone when assembling
                     **{f"signal_{n}": b for n, b in blocks.items()})
            _atomic_write(self.chunks / f"{name}.npz", buf.getvalue())
        _atomic_write(self.chunks / f"{name}.json", json.dumps(rows).encode())

    def write_signals(self, names: tuple[str, ...], dt: float, n_runs: int) -> Path:
        """``signals.zarr`` from the kept signals of the chunks that :meth:`done` reads (a run in
        two chunks counts once, from the first), NaN where a run has no sample (it stopped early,
        or ends sooner than the longest run)."""
        import zarr

        seen: set[int] = set()
        plan, length = [], 0
        for path in sorted(self.chunks.glob("chunk-*.json")):
            npz = path.with_suffix(".npz")
            if not npz.exists():
                raise StudyError(f"--out {self.out}: chunk {path.name} has no kept signals ({npz.name}); use --restart")
            with np.load(npz) as z:
                runs = z["run"]
                take = [i for i, r in enumerate(runs) if int(r) not in seen]
                seen.update(int(r) for r in runs)
                # the length alone, not a signal: each is read once, when it is written (a chunk
                # written before the length was saved has only its signals' shape)
                length = max(length, int(z["length"]) if "length" in z.files else z[f"signal_{names[0]}"].shape[1])
            plan.append((npz, take))
        final = self.out / "signals.zarr"
        tmp = self.out / f".signals.zarr.tmp-{uuid.uuid4().hex[:8]}"
        root = zarr.open_group(tmp, mode="w", attributes={"fuzzydob": __version__})
        arrays = {n: root.create_array(n, shape=(n_runs, length), chunks=(min(n_runs, 64), max(1, length)), dtype="f8",
                                       fill_value=np.nan, dimension_names=("run", "t")) for n in names}
        root.create_array("run", shape=(n_runs,), dtype="i8", fill_value=-1, dimension_names=("run",))[:] = np.arange(n_runs)
        t = root.create_array("t", shape=(length,), dtype="f8", fill_value=np.nan, dimension_names=("t",))
        t[:] = np.arange(length) * dt
        t.attrs["units"] = "s"
        for npz, take in plan:
            if take:
                with np.load(npz) as z:
                    rows = z["run"][take]
                    for n in names:
                        block = z[f"signal_{n}"][take]
                        arrays[n].set_orthogonal_selection((rows, slice(0, block.shape[1])), block)
        with warnings.catch_warnings():  # consolidated metadata is xarray's fast path, not yet in the Zarr 3 spec
            warnings.simplefilter("ignore")
            zarr.consolidate_metadata(tmp)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        return final

    def write_tables(self, table) -> None:
        """``runs.parquet`` and ``runs.csv`` from the finished table (a pandas DataFrame)."""
        buf = io.BytesIO()
        table.to_parquet(buf, engine="pyarrow", index=False)
        _atomic_write(self.out / "runs.parquet", buf.getvalue())
        _atomic_write(self.out / "runs.csv", table.to_csv(index=False).encode())
