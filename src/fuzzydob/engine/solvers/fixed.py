"""Fixed-step solvers: classical fourth-order Runge-Kutta and explicit Euler.

Both come from one template (``_fixed_template.py``), the method being a run-time value, so a
structure compiles once for either.  Sampled-data control, the observer's discrete update,
recording on the uniform grid and the stop conditions are the template's; the maths is the
generated right-hand side's.
"""

from __future__ import annotations

import numpy as np

from .. import codegen
from .common import RawRun, call, check_record

METHODS = {"rk4": 0, "euler": 1}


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
    status, n_rec, switches, t_fail = call(module, args)
    return RawRun(rec=rec[:n_rec], status=int(status), switches=int(switches), t_fail=float(t_fail), s_fail=s_fail)
