"""Fixed-step solvers: classical fourth-order Runge-Kutta and explicit Euler.

Both come from one template (``_fixed_template.py``), the method being a run-time value, so a
structure compiles once for either.  Sampled-data control, the observer's discrete update,
recording on the uniform grid and the stop conditions are the template's; the maths is the
generated right-hand side's.
"""

from __future__ import annotations

from .. import codegen
from .common import RawRun, buffers, call, check_record

METHODS = {"rk4": 0, "euler": 1}


def integrate(loop, settings, scratch: dict | None = None) -> RawRun:
    """Integrate ``loop`` from ``t = 0`` with the fixed step and method of ``settings``
    (``scratch``: see :func:`.common.buffers`)."""
    check_record(loop, settings)  # before compiling: a record too large is refused at once
    module = codegen.load_solver(loop, "fixed")
    s0, rec, s_fail, work, sample_every, noise = buffers(loop, settings, module, scratch)
    args = (s0, 0.0, settings.dt, settings.n_steps, settings.record_every, METHODS[settings.method], settings.state_bound,
            settings.g_min,
            *codegen.pack(loop), rec, s_fail, work, sample_every, noise)
    status, n_rec, switches, t_fail = call(module, args)
    return RawRun(rec=rec[:n_rec], status=int(status), switches=int(switches), t_fail=float(t_fail), s_fail=s_fail)
