"""Studies: sweeps and Monte Carlo over any field of an experiment, on every core or a Dask cluster.

:func:`study` is the entry point (``fuzzydob study`` calls it): it draws the design
(:mod:`.spec`), checks and builds every run before anything is written (:mod:`.runs`), compiles
each structure once, runs the missing runs chunk by chunk (:mod:`.execute`), saves each chunk as
it finishes (:mod:`.store`) and returns the table, one row per run in design order.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
import time
from pathlib import Path
from typing import Callable

from . import execute, runs, spec, store
from ..engine.codegen import structure_key
from .spec import Study, StudyError

__all__ = ["Study", "StudyError", "study", "load"]


def load(source: str | Path | dict | Study, overrides: list[str] = ()) -> Study:
    """A :class:`Study` from a study file's path, its tables as a dict, or a Study."""
    if isinstance(source, Study):
        if overrides:
            raise StudyError("overrides: pass them in the Study itself")
        return source
    if isinstance(source, dict):
        return spec.from_dict(source, None, list(overrides))
    return spec.read(source, list(overrides))


class _Progress:
    """Runs done, failed so far, runs/s and time left: a bar on a terminal, else a line every 10%."""

    def __init__(self, total: int, done: int, failed: int, quiet: bool, say: Callable[[str], None]):
        self.total, self.done, self.failed, self.say = total, done, failed, say
        self.t0, self.start_done = time.perf_counter(), done
        self.bar = None
        self.next_tenth = math.floor(10 * done / total) + 1 if total else 11
        if not quiet and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="run", dynamic_ncols=True, file=sys.stderr)
            self.bar.set_postfix(failed=failed)

    def update(self, rows: list[dict]) -> None:
        self.done += len(rows)
        self.failed += sum(r["status"] != "ok" for r in rows)
        if self.bar is not None:
            self.bar.update(len(rows))
            self.bar.set_postfix(failed=self.failed)
            return
        reached = math.floor(10 * self.done / self.total) if self.total else 0
        if reached >= self.next_tenth:
            self.next_tenth = reached + 1
            elapsed = time.perf_counter() - self.t0
            rate = (self.done - self.start_done) / elapsed if elapsed > 0 else float("nan")
            left = (self.total - self.done) / rate if rate > 0 else float("nan")
            self.say(f"{self.done}/{self.total} runs ({100 * self.done // self.total}%), {self.failed} failed, "
                     f"{rate:.3g} runs/s, {left:.0f} s left")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


#: The most runs of a chunk by default: on threads of this process, and on a Dask cluster, where
#: each chunk is also a task of the scheduler's, with its trip there and back (the study and its runs
#: out, the rows back) and its own file in the study's folder: a million runs make 3,907 chunks of
#: 256 instead of 15,625 of 64.  The time hardly depends on it (bench/bench_montecarlo.py --dask
#: --dask-chunks 64,256: 1.16x the local study both; docs/performance.md).
CHUNK_MAX, DASK_CHUNK_MAX = 64, 256


def _chunk_size(n_runs: int, workers: int, largest: int = CHUNK_MAX) -> int:
    """About eight chunks per worker, from 1 to ``largest`` runs each."""
    return max(1, min(largest, math.ceil(n_runs / (8 * max(1, workers)))))


def table(rows: list[dict]):
    """The rows as a pandas DataFrame in design order, columns: ``run``, the varied keys,
    ``seed`` (with noise), then the metrics of ``metrics.json``."""
    import pandas as pd

    return pd.DataFrame.from_records(sorted(rows, key=lambda r: r["run"]))


class _Rows:
    """The rows of a study as they come, one small DataFrame per chunk: 8 bytes a number, where a
    row kept as a dict took about 5 KiB (a million runs: 5 GiB).  :meth:`table` is
    :func:`table` of every row added: the same columns in the same order (each key where it first
    appears in design order), the same types, the same values."""

    def __init__(self):
        self.frames: list = []
        self.first: dict[str, tuple[int, int]] = {}  # key -> (the first run that has it, its place in that row)

    def add(self, rows: list[dict]) -> None:
        import pandas as pd

        if not rows:
            return
        for r in rows:
            run = r["run"]
            for i, key in enumerate(r):
                seen = self.first.get(key)
                if seen is None or run < seen[0]:
                    self.first[key] = (run, i)
        self.frames.append(pd.DataFrame.from_records(rows))

    def table(self):
        import pandas as pd

        if not self.frames:
            return table([])
        df = pd.concat(self.frames, ignore_index=True, sort=False).sort_values("run", kind="stable")
        return df[sorted(self.first, key=self.first.get)].reset_index(drop=True)


def plan(built: list[tuple], workers: int, chunk: int | None = None) -> tuple[list[list[tuple]], int, int]:
    """``(chunks, runs per chunk, structures)``: built runs ``(run, loop, settings)`` grouped by
    compiled structure and cut into chunks, each structure compiled (or loaded) here, before any
    worker starts."""
    groups = execute.group_by_structure(built)
    return _cut(groups, {key: items[0][1:] for key, items in groups.items()}, len(built), workers, chunk)


def _cut(groups: dict, firsts: dict, n: int, workers: int, chunk: int | None,
         largest: int = CHUNK_MAX) -> tuple[list[list], int, int]:
    """:func:`plan` of ``n`` runs already grouped by structure (``groups``), with a ``(loop,
    settings)`` of each structure (``firsts``) to compile it by; chunks of ``chunk`` runs, by
    default :func:`_chunk_size` with at most ``largest``."""
    size = chunk or _chunk_size(n, workers, largest)
    for key in groups:
        execute.warm(*firsts[key])
    return [c for items in groups.values() for c in execute.chunked(items, size)], size, len(groups)


def run_chunks(st: Study, chunks: list[list], workers: int, scheduler: str | None = None, memo: dict | None = None):
    """The rows of each chunk as it finishes: on ``workers`` threads, or on the Dask cluster at
    ``scheduler`` (which rebuilds the runs from their values).  A chunk holds built runs
    ``(run, loop, settings)``, or runs (:class:`~.spec.Run`) that the threads build with ``memo``
    as they take them.  ``chunks`` is emptied as its chunks are handed out, so that a run's loop
    lives no longer than its chunk."""
    if scheduler:
        return execute.dask(st, [[item[0] if isinstance(item, tuple) else item for item in c] for c in _handed_out(chunks)],
                            scheduler)
    return execute.local(st, _handed_out(chunks), workers, memo)


def _handed_out(chunks: list):
    """Each of ``chunks`` in order, removed from the list as it is handed out."""
    chunks.reverse()
    while chunks:
        yield chunks.pop()


def _keep_dt(st: Study, record_dts: set[float]) -> float | None:
    """The interval of the kept signals: ``study.keep_dt``, else the runs' common ``record_dt``."""
    if not st.keep or st.keep_dt is not None:
        return st.keep_dt
    steps = sorted(record_dts)
    if len(steps) > 1:
        raise StudyError(f"study.keep_dt: the runs record every {', '.join(f'{v:g}' for v in steps)} s; "
                         "give the interval of the kept signals")
    return steps[0]


def study(source: str | Path | dict | Study, out: str | Path | None = None, *, workers: int | None = None,
          scheduler: str | None = None, overrides: list[str] = (), chunk: int | None = None, restart: bool = False,
          quiet: bool = False, report: bool = True, progress: Callable[[str], None] | None = None,
          max_runs: int = spec.MAX_RUNS):
    """Run a study; returns its table (a pandas DataFrame, one row per run in design order).

    Parameters
    ----------
    source
        A study file, its tables as a dict, or a :class:`Study`.
    out
        The folder for ``study.toml``, the chunks, ``runs.parquet``, ``runs.csv`` and the report;
        a folder holding the same study's chunks is resumed.  ``None``: nothing is written.
    workers
        Threads running chunks side by side (default: every core).  Ignored with ``scheduler``.
    scheduler
        The address of a running ``dask.distributed`` scheduler (``tcp://HOST:PORT``).
    overrides
        ``KEY=VALUE`` settings on top of the study's ``set``.
    chunk
        Runs per chunk (default: about eight chunks per worker, at most :data:`CHUNK_MAX` runs, on
        a Dask cluster :data:`DASK_CHUNK_MAX`); the table does not depend on it.
    restart
        Discard the results of a different study in ``out`` instead of refusing them.
    max_runs
        The most runs the design may have (default :data:`~fuzzydob.studies.spec.MAX_RUNS`, 10^7):
        a larger one is refused before anything is drawn or written.
    """
    say = progress or (lambda msg: print(msg, file=sys.stderr, flush=True))
    st = load(source, overrides)
    spec.check_size(st, max_runs)
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise StudyError(f"--workers: must be >= 1, got {workers}")
    if chunk is not None and chunk < 1:
        raise StudyError(f"--chunk: must be >= 1, got {chunk}")
    if scheduler:  # chunks cut for the cluster; an unreachable scheduler reported before any compile
        workers = execute.cluster_threads(scheduler)
    design = spec.runs(st, runs.uses_noise(st))
    folder = store.Folder(out, st) if out is not None else None
    if folder is not None:
        problem = folder.problem(restart)
        if problem:
            raise StudyError(problem)
    done = folder.done() if folder is not None and not restart else {}

    if st.keep and folder is None:
        raise StudyError("study.keep: the kept signals are written to DIR/signals.zarr; give an output folder")
    if st.keep and importlib.util.find_spec("zarr") is None:
        raise StudyError("study.keep: writing the kept signals needs zarr: pip install 'fuzzydob[zarr]'")
    memo: dict = {}
    firsts: dict = {}  # structure -> its first run's (loop, settings): compiled here before the workers start
    groups: dict = {}  # structure -> the runs still to run, in design order
    record_dts: set = set()
    for r in design:  # every run checked before anything is written; of its loop only the structure is kept
        loop, settings = runs.build(st, r, memo)
        key = structure_key(loop)
        firsts.setdefault(key, (loop, settings))
        record_dts.add(settings.record_dt)
        if r.index not in done:
            groups.setdefault(key, []).append(r)
    keep_dt = _keep_dt(st, record_dts)
    n_todo, n_design = sum(map(len, groups.values())), len(design)
    if folder is not None:
        folder.open(restart)
    chunks, size, n_structures = _cut(groups, firsts, n_todo, workers, chunk, DASK_CHUNK_MAX if scheduler else CHUNK_MAX)
    where = f"the Dask cluster at {scheduler}" if scheduler else f"{workers} thread(s)"
    say(f"study: {n_design} runs, {len(done)} already done; {n_todo} to run in {n_structures} structure(s) "
        f"on {where}, {size} per chunk")
    bar = _Progress(n_design, len(done), sum(r["status"] != "ok" for r in done.values()), quiet, say)
    rows = _Rows()
    rows.add(list(done.values()))
    del done, design, groups, firsts  # from here on, the chunks hold the runs (until each is handed out), the table its rows
    t0 = time.perf_counter()
    try:
        for chunk_rows in run_chunks(st, chunks, workers, scheduler, memo):
            kept = {r["run"]: r.pop(runs.KEPT) for r in chunk_rows} if st.keep else None
            if folder is not None:
                folder.write_chunk(chunk_rows, kept)
            rows.add(chunk_rows)
            bar.update(chunk_rows)
    finally:
        bar.close()
    df = rows.table()
    if folder is not None:
        say(f"study: writing runs.parquet, runs.csv{' and the report' if report else ''} into {out} ...")
        folder.write_tables(df)
        if st.keep:
            path = folder.write_signals(st.keep, keep_dt, n_design)
            say(f"study: kept {', '.join(st.keep)} of every run every {keep_dt:g} s in {path}")
        if report:
            from . import report as report_mod

            report_mod.write(folder.out, st, df)
    failed = int((df["status"] != "ok").sum())
    say(f"study: {n_todo} runs in {time.perf_counter() - t0:.1f} s; {failed} of {len(df)} did not complete")
    return df
