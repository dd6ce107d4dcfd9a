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
import functools
import hashlib
import logging
import platform
import threading
import uuid
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from typing import Iterable, Iterator

from .._version import __version__
from ..engine.cache import KERNEL_SOURCES, PACKAGE_ROOT
from ..engine.codegen import structure_key
from ..simulate import run as simulate_run
from . import runs as runs_mod
from .spec import Run, Study, StudyError

log = logging.getLogger("fuzzydob")

#: A chunk of runs of one structure: built, as (run, loop, settings) triples, or runs to build.
Chunk = list


def warm(loop, settings) -> None:
    """Compile (or load from the cache) the structure of ``loop``: a run of two steps."""
    short = dataclasses.replace(settings, t_final=2 * settings.dt, record_dt=settings.dt)
    simulate_run(loop, short)


def local(study: Study, chunks: Iterable[Chunk], workers: int, memo: dict | None = None) -> Iterator[list[dict]]:
    """Run ``chunks`` on ``workers`` threads; yields each chunk's rows as it finishes (at most
    ``2 * workers`` chunks are in flight, so a Ctrl-C leaves little to wait for).  A chunk holds
    built runs, or runs that its thread builds with ``memo`` (shared by the threads)."""
    memo = {} if memo is None else memo
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="fuzzydob-study")
    todo = iter(chunks)
    running = set()
    try:
        while True:
            while len(running) < 2 * workers:
                chunk = next(todo, None)
                if chunk is None:
                    break
                running.add(pool.submit(_built_and_executed, study, chunk, memo))
            if not running:
                return
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                yield fut.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _built_and_executed(study: Study, chunk: list, memo: dict) -> list[dict]:
    """The rows of a chunk of built runs ``(run, loop, settings)`` or of runs, built here first
    (each was checked when the study started: building it again gives the same loop)."""
    return runs_mod.execute(study, [item if isinstance(item, tuple) else (item, *runs_mod.build(study, item, memo))
                                    for item in chunk])


# --- Dask ---------------------------------------------------------------------------------

_MEMO: dict = {}  # per worker process: built components, shared by every chunk it runs
_WARM: set = set()  # per worker process: the structures compiled or loaded, each once
_MEMO_LOCK = threading.Lock()  # a worker's threads build and warm one at a time, then simulate side by side


#: What computes a chunk's rows beside the kernels: the solvers' drivers are in ``engine``, the
#: reduction to metrics and its batches here.
ROW_SOURCES = ("metrics.py", "simulate.py", "studies")


@functools.cache
def _identity() -> tuple[tuple[str, str], ...]:
    """What besides the study decides a chunk's rows: fuzzydob's version, the source of its kernels
    (:data:`fuzzydob.engine.cache.KERNEL_SOURCES`) and of what reduces a run to its row
    (:data:`ROW_SOURCES`), and the versions of the packages it compiles and evaluates them with."""
    from importlib.metadata import version

    root = PACKAGE_ROOT
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if "__pycache__" not in path.parts and rel.split("/")[0] in (*KERNEL_SOURCES, *ROW_SOURCES):
            data = path.read_bytes()
            h.update(b"%s\0%d\0" % (rel.encode(), len(data)))
            h.update(data)
    return (("fuzzydob", __version__), ("fuzzydob's kernels and rows", h.hexdigest()[:16]),
            *((name, version(name)) for name in ("numba", "llvmlite", "numpy", "sympy")),
            ("Python", platform.python_version()))


def _differs(expected: tuple, own: tuple) -> str:
    mine = dict(own)
    return ", ".join(f"{name} {mine.get(name)} (the command: {value})" for name, value in expected
                     if mine.get(name) != value)


def run_chunk(study: Study, chunk: list[Run], expected: tuple | None = None) -> list[dict]:
    """A chunk on a Dask worker: build its runs, simulate them, return their rows.

    The first chunk of a structure in this process compiles it (or loads it from this machine's
    kernel cache); later chunks, in any thread, find it loaded.  ``expected``: the command's
    :func:`_identity`, which this process must share for the rows to be the command's own."""
    if expected is not None and _identity() != tuple(expected):
        try:
            from distributed import get_worker

            where = f"the Dask worker at {get_worker().address}"
        except (ImportError, ValueError):
            where = "a Dask worker"
        raise StudyError(f"{where} runs {_differs(expected, _identity())}: install the same fuzzydob, "
                         "numba, numpy, sympy and Python on every worker as on the machine that starts the study")
    with _MEMO_LOCK:
        if len(_MEMO) > 10_000:
            _MEMO.clear()
        built = [(r, *runs_mod.build(study, r, _MEMO)) for r in chunk]
        for _, loop, settings in built:
            key = structure_key(loop)
            if key not in _WARM:  # under the lock: two threads never load one generated module at once
                warm(loop, settings)
                _WARM.add(key)
    return runs_mod.execute(study, built)


def dask(study: Study, chunks: list[list[Run]], scheduler: str) -> Iterator[list[dict]]:
    """Run ``chunks`` on the Dask cluster at ``scheduler``; yields each chunk's rows as it finishes.

    The rows come back to this process (through the scheduler: the workers need no shared disk
    and this process no route to them).  A worker lost in the middle costs only the chunks it was
    running: the scheduler runs them again elsewhere, and a chunk already handed back is
    released at once, so none is run twice for a worker lost later."""
    from distributed import Client, as_completed

    try:
        client = Client(scheduler, timeout="30s", set_as_default=False)
    except (OSError, ValueError, TypeError) as exc:  # no scheduler there, a bad address
        raise StudyError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    with client:
        if not client.nthreads():
            log.info("the Dask cluster at %s has no workers yet: the chunks wait for some", scheduler)
        # a key of its own per call: a chunk never picks up a result the cluster still holds
        # from another command, whose chunk may start at the same run and hold others
        prefix = f"fuzzydob-study-{study.fingerprint()}-{uuid.uuid4().hex[:8]}"
        expected = _identity()
        pending = {client.submit(run_chunk, study, c, expected, key=f"{prefix}-{c[0].index}") for c in chunks}
        try:
            for fut in as_completed(list(pending), loop=client.loop):
                rows = fut.result()
                pending.discard(fut)
                fut.release()
                yield rows
        finally:
            if pending:
                client.cancel(list(pending))


def cluster_threads(scheduler: str) -> int:
    """The threads of the Dask cluster at ``scheduler`` (at least 1), asked before anything
    compiles: an unreachable scheduler is reported at once, and chunks are cut for the cluster."""
    from distributed import Client

    try:
        with Client(scheduler, timeout="30s", set_as_default=False) as client:
            return max(1, sum(client.nthreads().values()))
    except (OSError, ValueError, TypeError) as exc:
        raise StudyError(f"--scheduler {scheduler}: cannot connect ({exc})") from None


def chunked(items: list, size: int) -> list[list]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def group_by_structure(built: Iterable[tuple]) -> dict:
    """``{structure: [(run, loop, settings), ...]}`` in order of first appearance."""
    from ..engine.codegen import structure_key

    groups: dict = {}
    for item in built:
        groups.setdefault(structure_key(item[1]), []).append(item)
    return groups

