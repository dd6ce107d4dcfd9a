"""Fixed-step solvers: classical fourth-order Runge-Kutta and explicit Euler.

Both come from one template (``_fixed_template.py``), the method being a run-time value, so a
structure compiles once for either.  Sampled-data control, the observer's discrete update,
recording on the uniform grid and the stop conditions are the template's; the maths is the
generated right-hand side's.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import cache, codegen

METHODS = {"rk4": 0, "euler": 1}

#: The most a run may record (the record is allocated before the run): 4 GiB.
RECORD_LIMIT = 4 * 2**30

log = logging.getLogger("fuzzydob")


def _size(n_bytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n_bytes < 1024 or unit == "PiB":
            return f"{n_bytes:.3g} {unit}"
        n_bytes /= 1024


def check_record(loop, settings) -> None:
    """Refuse a run whose record would not fit :data:`RECORD_LIMIT`, before allocating it."""
    rows = settings.n_steps // settings.record_every + 1
    columns = 1 + loop.initial_state().size + len(loop.signal_names)
    n_bytes = 8.0 * rows * columns
    if loop.measurement is not None:  # the noise of every sample is drawn beforehand
        n_bytes += 8.0 * (settings.n_steps // loop.measurement.steps_per_sample(settings.dt) + 1) * loop.n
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
    """What a solver hands back: the filled record, how it ended and where."""

    rec: np.ndarray
    status: int
    switches: int
    t_fail: float
    s_fail: np.ndarray


def integrate(loop, settings) -> RawRun:
    """Integrate ``loop`` from ``t = 0`` with the fixed step and method of ``settings``."""
    check_record(loop, settings)
    module = codegen.load_solver(loop, "fixed")
    s0 = loop.initial_state()
    n_steps, every = settings.n_steps, settings.record_every
    n_rec_rows = n_steps // every + 1
    rec = np.full((n_rec_rows, 1 + s0.size + len(loop.signal_names)), np.nan)
    s_fail = np.full_like(s0, np.nan)
    work = np.zeros(module.work_shape(module.wk_size(loop.basis.scratch_size())))
    if loop.measurement is None:
        sample_every, noise = 0, np.zeros((1, loop.n))
    else:
        sample_every = loop.measurement.steps_per_sample(settings.dt)
        noise = loop.measurement.noise(n_steps // sample_every + 1, loop.n)
    args = (s0, 0.0, settings.dt, n_steps, every, METHODS[settings.method], settings.state_bound, settings.g_min,
            *codegen.pack(loop), rec, s_fail, work, sample_every, noise)
    if module.integrate.signatures:
        out = module.integrate(*args)
    else:  # the first use in this process: one process compiles, the others wait and load it
        with cache.compile_lock(module.__name__):
            compiling = not _cached(module.integrate)
            if compiling:
                log.info("compiling %s (the first run of this structure; later runs load it from %s) ...",
                         module.__name__, cache.cache_dir())
            started = time.perf_counter()
            out = module.integrate(*args)
            if compiling:
                log.info("compiled %s in %.1f s", module.__name__, time.perf_counter() - started)
    status, n_rec, switches, t_fail = out
    return RawRun(rec=rec[:n_rec], status=int(status), switches=int(switches), t_fail=float(t_fail), s_fail=s_fail)
