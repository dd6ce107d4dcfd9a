"""The adaptive solver: Dormand-Prince 5(4) with dense output, PI step-size control, and event
location on the loop's guards (``integrate`` of ``_solvers.py``).

It records on the same uniform grid as the fixed-step solvers (rows ``k record_dt``, from the
dense output), so runs compare across methods.  ``dt`` keeps one meaning here: the clock of what
is discrete in time, the sliding-mode differentiator's update period and the unit of a sampled-data
controller's sample time; steps end on those instants (time events).

The solver is compiled once per installation (:func:`fuzzydob.engine.codegen.solvers`); a
structure compiles only its entries (``_entries_template.py``), whose addresses and sizes
:func:`.common.structure_array` hands to it.
"""

from __future__ import annotations

import math

import numpy as np

from .. import codegen, generic
from .common import SOLVERS_COMPILE, RawRun, buffers, call, check_record, reused

METHODS = ("dopri5",)

#: Default tolerances (``[simulation] rtol, atol``).
RTOL, ATOL = 1e-6, 1e-9

#: The most steps (accepted and rejected) a run makes before it stops as ``step-too-small``: a
#: run that crosses a sliding surface back and forth without events would otherwise creep on.
MAX_STEPS = 2_000_000

#: The most events a run logs (it counts them all).
EVENT_LOG = 100_000

#: Chattering: this many events in a row, each within CHATTER_DT max(1, |t|) of the last (the
#: solver's constants of the same names).
CHATTER_COUNT, CHATTER_DT = 50, 1e-9

#: What a run counts (``counts``, in order): right-hand side evaluations, steps, rejected steps, events.
COUNTS = ("n_rhs", "n_steps", "n_rejected", "n_events")

#: The kinds of a logged event, by code.
EVENT_KINDS = ("crossing", "sliding-entry", "sliding-exit", "at-step-start")


def integrate(loop, settings, scratch: dict | None = None, tier: str | None = None) -> RawRun:
    """Integrate ``loop`` from ``t = 0`` to ``settings.t_final`` with ``dopri5`` (``scratch``: see
    :func:`.common.buffers`; the event log is kept there too), on the structure's own right-hand
    side or the generic one (``tier``, as :func:`.fixed.integrate`'s)."""
    check_record(loop, settings)  # before compiling: a record too large is refused at once
    solver = codegen.solvers()
    module, lp, P, off = generic.entries(loop, settings, tier, solver)
    s0, rec, s_fail, work, sample_every, noise = buffers(loop, settings, module, scratch)
    events = reused(scratch, "events", lambda: np.empty((EVENT_LOG, 6)))  # only the rows written are read: zeroing 4 MB cost a tenth of a run
    counts = np.zeros(4, dtype=np.int64)
    rtol = RTOL if settings.rtol is None else settings.rtol
    atol = ATOL if settings.atol is None else settings.atol
    h_max = math.inf if settings.max_step is None else settings.max_step
    args = (lp, s0, settings.n_steps, settings.record_every, rtol, atol, h_max, 0.0,
            settings.state_bound, settings.g_min, P, off, rec, s_fail, work, settings.dt, sample_every,
            noise, settings.events is not False, settings.sliding != "stop", MAX_STEPS, events, counts)
    status, n_rec, switches, t_fail, n_log = call(solver, args,
                                                   when=SOLVERS_COMPILE)
    stats = dict(zip(COUNTS, map(int, counts)))
    return RawRun(rec=rec[:n_rec], status=int(status), switches=int(switches), t_fail=float(t_fail), s_fail=s_fail,
                  counts=stats, events=events[: min(int(n_log), EVENT_LOG)].copy())
