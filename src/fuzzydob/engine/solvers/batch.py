"""Batches: the runs of one structure that differ only in numbers, in one compiled call.

A study reduces most of its runs to their metrics.  Run one by one, each run costs the solver's
time plus Python's around it (its buffers, its numbers, the solver's wrapper), and that Python
holds the interpreter's lock, so the threads of a study wait for each other.  A batch hands the
initial states and parameters of many runs to ``batch_adaptive`` or ``batch_fixed`` of
``_solvers.py`` as arrays: they call the very solver a single run calls, through its address, on
the same inputs (a workspace set to zero, the record and event log as the thread's previous run
left them), and reduce each completed run by a compiled reduction given by its address.  So a
batch's numbers are the single runs' to the bit, and a batch of any length holds no lock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .. import codegen
from . import adaptive, fixed
from .common import (SOLVERS_COMPILE, address, buffers, call, check_record, noise_rows, reused, samples_every,
                     structure_array)

@dataclass(frozen=True)
class Reduction:
    """A compiled reduction of a run's record, which a batch calls through its address:
    ``function(rec, columns, params, work, out)`` (:data:`_solvers.REDUCE_TYPE`) reads the columns
    ``columns`` of the rows ``rec`` (at least one) with ``n_params`` numbers ``params`` (one row of
    them per run) and writes ``size`` numbers into ``out``; ``work`` holds as many numbers as rows.
    ``columns_fit(columns, width)``: whether ``columns`` may be read from a record ``width`` columns
    wide (a batch refuses others before anything runs).  The sizes must be the function's own
    (:data:`fuzzydob.metrics.RECORD_REDUCTION`)."""

    function: Any
    size: int
    n_params: int
    columns_fit: Callable[[np.ndarray, int], bool]


@dataclass(frozen=True)
class BatchRun:
    """What a batch hands back, one row per run: ``status`` (the codes of
    :data:`fuzzydob.layout.STATUS`), rows recorded ``n_rec``, regime ``switches``, ``t_fail`` (the
    time of a failure), ``t_last`` (the last recorded time of a completed run), the reduction's
    ``out`` (rows of runs that did not complete are not written), and for ``dopri5`` its
    ``counts`` (``n_rhs, n_steps, n_rejected, n_events``; ``None`` for the fixed steps)."""

    status: np.ndarray
    n_rec: np.ndarray
    switches: np.ndarray
    t_fail: np.ndarray
    t_last: np.ndarray
    out: np.ndarray
    counts: np.ndarray | None


def noise_bytes(loop, settings) -> int:
    """The bytes of one run's drawn noise in a batch."""
    return 8 * loop.n * noise_rows(loop, settings)


def integrate(loops, settings, reduction: Reduction, columns, params, scratch: dict | None = None) -> BatchRun:
    """Integrate every loop of ``loops`` with ``settings`` in one compiled call, each completed run
    reduced by ``reduction`` (its ``columns`` of the record, and row ``k`` of ``params`` for run ``k``).

    The loops share one structure (:func:`fuzzydob.engine.codegen.structure_key`, checked) and,
    when they sample, one sample time (each draws its own noise, as its single run would); each has
    passed :func:`fuzzydob.simulate.check_consistency`.  ``scratch``: as for a single run
    (:func:`.common.buffers`), and shared with the thread's single runs."""
    loop = loops[0]
    key = codegen.structure_key(loop)
    for other in loops[1:]:
        if codegen.structure_key(other) != key:
            raise ValueError("a batch runs loops of one structure: two of these compile to different code")
    sample_every = samples_every(loop, settings)
    if any(samples_every(other, settings) != sample_every for other in loops[1:]):
        raise ValueError("a batch runs loops of one sample time: these sample at different steps")
    check_record(loop, settings)
    params = np.ascontiguousarray(params, dtype=float)
    if params.shape != (len(loops), reduction.n_params):
        raise ValueError(f"params: one row of {reduction.n_params} per loop, got the shape {params.shape}")
    module = codegen.load_solver(loop, "entries")
    solvers = codegen.solvers()
    adaptive_method = settings.method in adaptive.METHODS
    s0, rec, _, work, _, noise0 = buffers(loop, settings, module, scratch,
                                          None if adaptive_method else module.fixed_work_shape)
    columns = np.ascontiguousarray(columns, dtype=np.int64)
    if not reduction.columns_fit(columns, rec.shape[1]):
        raise ValueError(f"columns: {columns.tolist()} are not columns of this reduction of a record of {rec.shape[1]}")
    K = len(loops)
    noise = np.empty((K, *noise0.shape))
    noise[0] = noise0
    for k in range(1, K):  # each run's own draw, as buffers makes it
        noise[k] = noise0 if sample_every == 0 else loops[k].measurement.noise(noise0.shape[0], loop.n)
    P, off = codegen.pack(loop)
    S0, Ps = np.empty((K, s0.size)), np.empty((K, P.size))
    S0[0], Ps[0] = s0, P
    for k in range(1, K):
        S0[k] = loops[k].initial_state()
        Ps[k], off_k = codegen.pack(loops[k])
        if not np.array_equal(off_k, off):
            raise ValueError("a batch runs loops of one structure: their parameters are laid out differently")
    S_fail = np.full_like(S0, np.nan)
    counts = np.zeros((K, 4), dtype=np.int64)
    red = reused(scratch, ("work", len(rec)), lambda: np.empty(len(rec)))
    out = np.full((K, reduction.size), np.nan)
    status, n_rec, switches = (np.zeros(K, dtype=np.int64) for _ in range(3))
    t_fail, t_last = np.full(K, np.nan), np.full(K, np.nan)
    results = (out, status, n_rec, switches, t_fail, t_last)
    lp = structure_array(module, solvers)
    f_reduce = address(reduction.function, solvers.REDUCE_TYPE)
    if adaptive_method:
        f_solver = address(solvers.integrate, solvers.INTEGRATE_TYPE)
        events = reused(scratch, "events", lambda: np.empty((adaptive.EVENT_LOG, 6)))
        rtol = adaptive.RTOL if settings.rtol is None else settings.rtol
        atol = adaptive.ATOL if settings.atol is None else settings.atol
        h_max = math.inf if settings.max_step is None else settings.max_step
        args = (f_solver, f_reduce, lp, S0, settings.n_steps, settings.record_every, rtol, atol, h_max,
                settings.state_bound, settings.g_min, Ps, off, rec, S_fail, work, settings.dt, sample_every, noise,
                settings.events is not False, settings.sliding != "stop", adaptive.MAX_STEPS, events, counts,
                columns, params, red, *results)
        call(solvers, args, "batch_adaptive", when=SOLVERS_COMPILE)
    else:
        f_solver = address(solvers.integrate_fixed, solvers.INTEGRATE_FIXED_TYPE)
        args = (f_solver, f_reduce, lp, S0, settings.dt, settings.n_steps, settings.record_every,
                fixed.METHODS[settings.method], settings.state_bound, settings.g_min, Ps, off, rec, S_fail, work,
                sample_every, noise, counts, columns, params, red, *results)
        call(solvers, args, "batch_fixed", when=SOLVERS_COMPILE)
    return BatchRun(status=status, n_rec=n_rec, switches=switches, t_fail=t_fail, t_last=t_last, out=out,
                    counts=counts if adaptive_method else None)
