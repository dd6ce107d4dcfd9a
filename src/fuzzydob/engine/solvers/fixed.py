"""Fixed-step solvers: classical fourth-order Runge-Kutta and explicit Euler.

Both are ``integrate_fixed`` of ``_solvers.py``, compiled once per installation
(:func:`fuzzydob.engine.codegen.solvers`), the method being a run-time value; a structure compiles
only its entries (``_entries_template.py``), the same ones the adaptive solver calls.
Sampled-data control, the observer's discrete update, recording on the uniform grid and the stop
conditions are the solver's; the maths is the generated right-hand side's.
"""

from __future__ import annotations

from .. import codegen, generic
from .common import SOLVERS_COMPILE, RawRun, buffers, call, check_record

METHODS = {"rk4": 0, "euler": 1}


def integrate(loop, settings, scratch: dict | None = None, tier: str | None = None) -> RawRun:
    """Integrate ``loop`` from ``t = 0`` with the fixed step and method of ``settings``
    (``scratch``: see :func:`.common.buffers`) on the structure's own right-hand side or on the
    generic one (``tier``: ``"own"`` or ``"generic"``; None: :func:`.generic.choose` decides)."""
    check_record(loop, settings)  # before compiling: a record too large is refused at once
    solvers = codegen.solvers()
    module, lp, P, off = generic.entries(loop, settings, tier, solvers)
    s0, rec, s_fail, work, sample_every, noise = buffers(loop, settings, module, scratch, module.fixed_work_shape)
    args = (lp, s0, 0.0, settings.dt, settings.n_steps, settings.record_every,
            METHODS[settings.method], settings.state_bound, settings.g_min, P, off, rec, s_fail, work,
            sample_every, noise)
    status, n_rec, switches, t_fail = call(solvers, args, "integrate_fixed",
                                           when=SOLVERS_COMPILE)
    return RawRun(rec=rec[:n_rec], status=int(status), switches=int(switches), t_fail=float(t_fail), s_fail=s_fail)
