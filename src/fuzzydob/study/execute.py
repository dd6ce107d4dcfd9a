"""Where the chunks of a study run: threads of this process, or a Dask cluster.

Both run the same function on a chunk (:func:`run_chunk`) and hand its rows back to the command,
which alone writes the folder.  Locally, chunks are lists of runs already built and their
structures compiled (:func:`warm`) before any thread starts; the compiled loop releases the GIL,
so ``workers`` threads keep as many cores busy.  On Dask, a chunk travels as its runs' indices and
values; each worker process rebuilds the loops (with a memo that lives as long as the process)
and compiles or loads each structure once, from its own kernel cache.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from typing import Iterable, Iterator

from ..simulate import run as simulate_run
from . import runs as runs_mod
from .spec import Run, Study

log = logging.getLogger("fuzzydob")

#: A chunk of built runs: (run, loop, settings) triples of one structure.
Chunk = list


def warm(loop, settings) -> None:
    """Compile (or load from the cache) the structure of ``loop``: a run of two steps."""
    short = dataclasses.replace(settings, t_final=2 * settings.dt, record_dt=settings.dt)
    simulate_run(loop, short)


def local(study: Study, chunks: list[Chunk], workers: int) -> Iterator[list[dict]]:
    """Run ``chunks`` on ``workers`` threads; yields each chunk's rows as it finishes (at most
    ``2 * workers`` chunks are in flight, so a Ctrl-C leaves little to wait for)."""
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="fuzzydob-study")
    todo = iter(chunks)
    running = set()
    try:
        while True:
            while len(running) < 2 * workers:
                chunk = next(todo, None)
                if chunk is None:
                    break
                running.add(pool.submit(runs_mod.execute, study, chunk))
            if not running:
                return
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                yield fut.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


# --- Dask ---------------------------------------------------------------------------------

_MEMO: dict = {}  # per worker process: built components, shared by every chunk it runs
_MEMO_LOCK = threading.Lock()


def run_chunk(study: Study, chunk: list[Run]) -> list[dict]:
    """A chunk on a Dask worker: build its runs, simulate them, return their rows."""
    with _MEMO_LOCK:
        if len(_MEMO) > 10_000:
            _MEMO.clear()
        built = [(r, *runs_mod.build(study, r, _MEMO)) for r in chunk]
    return runs_mod.execute(study, built)


def dask(study: Study, chunks: list[list[Run]], scheduler: str) -> Iterator[list[dict]]:
    """Run ``chunks`` on the Dask cluster at ``scheduler``; yields each chunk's rows as it finishes.

    A worker lost in the middle costs only its chunks: the scheduler runs them again elsewhere."""
    from distributed import Client, as_completed

    with Client(scheduler, timeout="30s") as client:
        key = study.fingerprint()
        futures = [client.submit(run_chunk, study, c, key=f"fuzzydob-study-{key}-{c[0].index}-{len(c)}", pure=False)
                   for c in chunks]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.cancel(futures)


def chunked(items: list, size: int) -> list[list]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def group_by_structure(built: Iterable[tuple]) -> dict:
    """``{structure: [(run, loop, settings), ...]}`` in order of first appearance."""
    from ..engine.codegen import structure_key

    groups: dict = {}
    for item in built:
        groups.setdefault(structure_key(item[1]), []).append(item)
    return groups

