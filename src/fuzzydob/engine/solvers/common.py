"""What the solvers share: the record's size limit, the result they hand back, and the first
call of a compiled solver (under the cache's lock, so that one process compiles and the others load)."""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba.core.errors import NumbaExperimentalFeatureWarning

from .. import cache

log = cache.log  # the logger of the engine's notes, which cache.compile_note writes


#: The most a run may record (the record is allocated before the run): 4 GiB.
RECORD_LIMIT = 4 * 2**30


def _size(n_bytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n_bytes < 1024 or unit == "PiB":
            return f"{n_bytes:.3g} {unit}"
        n_bytes /= 1024


def check_record(loop, settings) -> None:
    """Refuse a run whose record would not fit :data:`RECORD_LIMIT`, before allocating it."""
    rows = settings.n_steps // settings.record_every + 1
    columns = 1 + sum(loop.sizes.values()) + len(loop.signal_names)  # the state's size, without building it
    n_bytes = 8.0 * rows * columns
    if loop.measurement is not None:  # the noise of every sample is drawn beforehand
        n_bytes += 8.0 * noise_rows(loop, settings) * loop.n
    if n_bytes > RECORD_LIMIT:
        raise ValueError(
            f"simulation.record_dt: t_final = {settings.t_final:g} s at record_dt = {settings.record_dt:g} s would record "
            f"{rows:,} rows of {columns} columns ({_size(n_bytes)}); the limit is {_size(RECORD_LIMIT)}: raise record_dt "
            "or lower t_final"
        )


def _cached(dispatcher) -> bool:
    """Whether numba's disk cache holds machine code for this function (then it loads, not compiles)."""
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return index is not None and Path(index).exists()


@dataclass(frozen=True)
class RawRun:
    """What a solver hands back: the filled record, how it ended and where; an adaptive solver
    adds its counts (``n_rhs``, ``n_steps``, ``n_rejected``, ``n_events``) and its event log (rows
    ``t, guard, regime before, regime after, kind``)."""

    rec: np.ndarray
    status: int
    switches: int
    t_fail: float
    s_fail: np.ndarray
    counts: dict | None = None
    events: np.ndarray | None = None


def samples_every(loop, settings) -> int:
    """The steps ``dt`` between the samples of a sampled-data loop (0: it sees the true state)."""
    return 0 if loop.measurement is None else loop.measurement.steps_per_sample(settings.dt)


def noise_rows(loop, settings) -> int:
    """The rows of noise a run draws beforehand: one per sample (one row of zeros without sampling)."""
    every = samples_every(loop, settings)
    return 1 if every == 0 else settings.n_steps // every + 1


def buffers(loop, settings, module, scratch: dict | None = None, work_shape=None) -> tuple:
    """What a solver writes into, allocated once per run: ``(s0, rec, s_fail, work, sample_every,
    noise)``: the initial state, the record (NaN until written), the failure state, the workspace,
    and for a sampled-data controller the steps ``dt`` per sample and every sample's noise (drawn
    beforehand; 0 and one row of zeros without sampling).  The driver has called
    :func:`check_record` before compiling.

    ``scratch``: a dict kept by one thread across its runs (a study's), in which the record is
    allocated once per shape and reused as it is, not set to NaN (a solver hands back only the
    rows it wrote); the next run with the same ``scratch`` overwrites it.  ``work_shape``: the
    workspace's shape from the length of the right-hand side's (default ``module.work_shape``)."""
    s0 = loop.initial_state()
    n_rows = settings.n_steps // settings.record_every + 1
    shape = (n_rows, 1 + s0.size + len(loop.signal_names))
    rec = reused(scratch, ("rec", shape), lambda: np.full(shape, np.nan))
    s_fail = np.full_like(s0, np.nan)
    work = np.zeros((work_shape or module.work_shape)(module.wk_size(loop.basis.scratch_size())))
    sample_every = samples_every(loop, settings)
    noise = np.zeros((1, loop.n)) if sample_every == 0 else loop.measurement.noise(noise_rows(loop, settings), loop.n)
    return s0, rec, s_fail, work, sample_every, noise


def reused(scratch: dict | None, key, allocate):
    """``allocate()``, or with a ``scratch`` dict (one thread's, across its runs) the array kept
    there under ``key``, allocated on first use and handed back as the last run left it."""
    if scratch is None:
        return allocate()
    array = scratch.get(key)
    if array is None:
        array = scratch[key] = allocate()
    return array


@contextlib.contextmanager
def compiling(lock: str, dispatcher, name: str, when: str, say: bool = True):
    """Hold the cache's lock ``lock`` while ``dispatcher`` compiles (or loads from numba's cache)
    in the block, and (``say``) say so when it compiles: ``name``, and ``when`` (which runs compile it)."""
    with cache.compile_lock(lock), cache.compile_note(name, when, say and not _cached(dispatcher)):
        yield


def call(module, args, entry: str = "integrate", when: str | None = None):
    """``module.integrate(*args)`` (or another compiled ``entry``); its first call in this process
    compiles it (or loads it from the cache) under the cache's lock, and says so when it compiles
    (``when``: which runs compile it; by default the first of a structure)."""
    fn = getattr(module, entry)
    if fn.overloads:  # compiled or loaded already (a dict: cheaper than .signatures)
        return fn(*args)
    when = when or f"the first run of this structure; later runs load it from {cache.cache_dir()}"
    with compiling(module.__name__, fn, module.__name__, when), warnings.catch_warnings():
        # the adaptive solver calls functions as values, a feature numba calls experimental, at its compile
        warnings.simplefilter("ignore", NumbaExperimentalFeatureWarning)
        return fn(*args)


def address(dispatcher, fntype, say: bool = True) -> int:
    """The address of the machine code of the compiled function ``dispatcher`` for the signature
    ``fntype`` (numba's calling convention): compiled, or loaded from numba's cache, for exactly
    those argument types under the cache's lock of its module's first call (:func:`call`); a return
    type other than ``fntype``'s is refused, since a call through the address would then read the
    wrong value.  ``say``: whether to say that it compiles (the caller may say it for many at once)."""
    args = fntype.args
    if args not in dispatcher.overloads:
        module = dispatcher.__module__
        with compiling(module, dispatcher, f"{module}.{dispatcher.__name__}", SOLVERS_COMPILE, say):
            dispatcher.compile(args)
    compiled = dispatcher.overloads[args]
    if compiled.signature.return_type != fntype.return_type:
        raise TypeError(f"{dispatcher.__name__}: returns {compiled.signature.return_type} for {args}, "
                        f"where its callers through an address expect {fntype.return_type}")
    return _pointer(compiled)


#: When the solvers of ``_solvers.py`` compile (said at their first call, :func:`call`'s ``when``).
SOLVERS_COMPILE = "once per installation, or per cache folder where the package's cannot be written; later runs load it from numba's cache"


def _pointer(compiled) -> int:
    """The address of a compiled overload's machine code, in numba's calling convention."""
    return compiled.library.get_pointer_to_function(compiled.fndesc.llvm_func_name)


def _address(entry) -> int:
    """The address of the machine code of ``entry`` (compiled for its one signature)."""
    return _pointer(entry.overloads[entry.signatures[0]])


def structure_array(module, solvers) -> np.ndarray:
    """What the solvers read of a structure (``lp``): the addresses of the entries of ``module``
    (the structure's copy of ``_entries_template.py``), then its sizes, bounds and flags, at the
    indices of ``solvers`` (``_solvers.py``).  Computed once per module."""
    lp = getattr(module, "_STRUCTURE_ARRAY", None)
    if lp is None:
        lp = np.zeros(solvers.N_LP, dtype=np.int64)
        lp[: len(module.ENTRIES)] = [_address(entry) for entry in module.ENTRIES]
        for index, value in ((solvers.S_NS, module.N_S), (solvers.S_NX, module.N_x), (solvers.S_NSIG, module.N_SIG),
                             (solvers.S_NGUARD, module.N_GUARD), (solvers.S_NGUARD_S, module.N_GUARD_S),
                             (solvers.S_BX0, module.B_x[0]), (solvers.S_BETA1, module.B_eta[1]),
                             (solvers.S_MEASURED, module.MEASURED), (solvers.S_DISCRETE, module.DISCRETE),
                             (solvers.S_SIG_U, module.SIG_u), (solvers.S_SIG_G, module.SIG_g),
                             (solvers.S_SIG_BRANCH, module.SIG_branch), (solvers.S_NGUARD_A, module.N_GUARD_A)):
            lp[index] = int(value)
        module._STRUCTURE_ARRAY = lp
    return lp
