"""A loop's controller as standalone C99: ``<name>.h`` and ``<name>.c`` with init, step and reset,
a struct for its state and one for its parameters, needing only the C library and ``math.h``.

The right-hand side is printed from the structure's generated module (:mod:`.pyc`), the step
around it repeats :mod:`fuzzydob.discrete`'s compiled step (``engine/solvers/_step_template.py``)
statement for statement: fed the samples a fixed-step run takes, the C controller gives that
run's ``u`` (``tests/test_export.py``: 1e-12).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from .. import layout
from ..authoring.functions import FunctionDisturbance, FunctionPlant
from ..closed_loop import ClosedLoop
from ..engine import codegen
from ..system.sensing.sampled import Measurement
from ..system.controller import CP
from .pyc import Printer, Unsupported, Var, literal

#: The status codes of ``<name>_step`` (the engine's, and two of the C controller's own).
STATUS = {"OK": 0, "SINGULAR_GAIN": 2, "NOT_FINITE": 6, "BAD_TIME": 7}


class ExportError(ValueError):
    """The loop cannot be exported as asked (one line, for the command line)."""


def c_name(text: str) -> str:
    """A C identifier from ``text`` (a file's stem): letters, digits and ``_``."""
    name = re.sub(r"\W", "_", text).strip("_").lower() or "controller"
    return name if not name[0].isdigit() else f"c_{name}"


def check_exportable(loop: ClosedLoop) -> None:
    for slot in ("plant", "disturbance"):
        component = getattr(loop, slot)
        if isinstance(component, (FunctionPlant, FunctionDisturbance)):
            raise ExportError(f"{slot}: a Python-function component cannot be exported to C; write it as expressions "
                              "(docs/experiments.md)")


def _params(n: int, n_s: int, n_sig: int, n_wk: int, n_p: int) -> list[tuple[str, Var]]:
    def ptr(length):
        return Var("ptr", f"{length}L")
    return [("t", Var("double")), ("s", ptr(n_s)), ("P", ptr(n_p)), ("off", Var("lptr")), ("wk", ptr(n_wk)),
            ("ds", ptr(n_s)), ("sig", ptr(n_sig)), ("full", Var("long")), ("deriv", Var("long")), ("xm", ptr(n)),
            ("tc", Var("double")), ("sees", Var("long")), ("u_held", Var("double")), ("g_min", Var("double")),
            ("mode", Var("double")), ("held", Var("long"))]


def render(loop: ClosedLoop, name: str, sample_time: float, dt: float | None = None, method: str = "rk4",
           g_min: float = 1e-9, plant: bool = False) -> dict[str, str]:
    """``{file name: text}`` of the C controller: ``<name>.h``, ``<name>.c``, ``main.c``, ``Makefile``.

    Its right-hand side is the controller's side of the loop alone (``codegen.load(...,
    plant=False)``: what the controller's states need, without the plant's derivative, the
    disturbance or the plant's signals); ``plant=True`` prints the whole loop, as the plant FMU
    integrates it."""
    check_exportable(loop)
    if method not in ("rk4", "euler"):
        raise ExportError(f"--method: must be rk4 or euler for a controller, got {method!r}")
    T = float(sample_time)
    h = T if dt is None else float(dt)
    sampled = dataclasses.replace(loop, measurement=Measurement(sample_time=T))
    try:
        n_sub = sampled.measurement.steps_per_sample(h)
    except ValueError as exc:
        raise ExportError(f"--sample-time: {str(exc).removeprefix('measurement.sample_time: ')}") from None
    module = codegen.load(sampled, plant=plant)
    printer = Printer(module, name)
    n = loop.n
    P, off = codegen.pack(sampled)
    wk_len = module.wk_size(loop.basis.scratch_size())
    try:
        evaluate = printer.function(module.evaluate, "evaluate", _params(n, module.N_S, module.N_SIG + n, wk_len, len(P)),
                                    drop=("mode", "held"))
        discrete = module.DISCRETE
        if discrete:
            phi = printer.function(module.phi_sample, "phi_sample", [("x", Var("ptr", f"{n}L")), ("P", Var("ptr", f"{len(P)}L")),
                                                                     ("off", Var("lptr"))])
            update = printer.function(module.discrete_update, "discrete_update", [
                ("s", Var("ptr", f"{module.N_S}L")), ("phi_prev", Var("double")), ("phi_new", Var("double")),
                ("h", Var("double")), ("P", Var("ptr", f"{len(P)}L")), ("off", Var("lptr"))])
    except Unsupported as exc:
        raise ExportError(f"cannot print this structure as C: {exc}") from None
    s0 = sampled.initial_state()
    sl = layout.block_slices(sampled.sizes)
    g = module.__dict__
    N_S, N_SIG = g["N_S"], g["N_SIG"] + n
    width = max(N_S, N_SIG, wk_len)
    ny = 1 if loop.state_observer is not None else n
    U = name.upper()
    header = _header(name, U, n, ny, N_S, len(P), len(off), width, T, h, n_sub, method, loop, sampled, P, off, g_min)
    rows = ",\n    ".join(", ".join(literal(float(v)) for v in P[i:i + 4]) for i in range(0, len(P), 4)) or "0.0"
    body = f"""/* {name}.c: the controller of a fuzzydob closed loop, generated by fuzzydob; do not edit.
   Its right-hand side is printed from the engine's generated code; {name}_step repeats the engine's
   sampled step (engine/solvers/_step_template.py). C99, the C library and math.h only. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "{name}.h"

#define N_S {N_S}L
#define N_x {n}L
#define N_SIG {N_SIG}L
#define WIDTH {width}L
#define X_LO {sl["x"][0]}L
#define X_HI {sl["x"][1]}L
#define ETA_LO {sl["eta"][0]}L
#define ETA_HI {sl["eta"][1]}L

static const long {name}_off[{len(off)}] = {{{", ".join(f"{int(v)}L" for v in off)}}};
static const double {name}_s0[{N_S}] = {{{", ".join(literal(float(v)) for v in s0)}}};

{printer.source()}
void {name}_default_params({name}_params *p)
{{
    static const double defaults[{U}_NP] = {{
    {rows}
    }};
    memcpy(p->P, defaults, sizeof defaults);
}}

void {name}_init({name}_state *st, const {name}_params *p)
{{
    (void)p;
    memset(st, 0, sizeof *st);
    memcpy(st->s, {name}_s0, sizeof {name}_s0);
    st->u = NAN;
}}

void {name}_reset({name}_state *st, const {name}_params *p)
{{
    {name}_init(st, p);
}}

static int {name}_stage(double t, double *s, const double *P, double *wk, double *ds, double *sig, long full,
                        const double *xm, double tc, long sees, double u_held)
{{
    return (int){evaluate.c_name}(t, s, (double *)P, {name}_off, wk, ds, sig, full, {U}_G_MIN >= 0.0, (double *)xm, tc,
                                   sees, u_held, {U}_G_MIN);
}}

int {name}_step({name}_state *st, const {name}_params *p, double t, const double *y, double *u)
{{
    double *s = st->s;
    double *k1 = st->work[0], *tmp = st->work[4], *sig = st->work[5], *wk = st->work[6], *xm = st->work[7];
    const double *P = p->P;
    double tc = st->held[0], u_held = st->held[1];
    long long k = st->k;
    long i, q, r;
    int status = {U}_OK;
    const long signals_off = {n_sub}L < 0;
    const double dt = {U}_DT;
    double tk;
    for (i = 0; i < {U}_NY; i++) {{
        if (!isfinite(y[i])) {{
            return {U}_NOT_FINITE;
        }}
    }}
    if (!isfinite(t)) {{
        return {U}_BAD_TIME;
    }}
    if (!st->started) {{
        st->t0 = t;
    }} else {{
        double expected = st->t0 + (double)(k * {U}_N_SUB) * dt;
        if (fabs(t - expected) > 1e-9 * (fabs(expected) > 1.0 ? fabs(expected) : 1.0)) {{
            return {U}_BAD_TIME;
        }}
    }}
    memset(xm, 0, sizeof st->work[7]);
    for (i = 0; i < {U}_NY; i++) {{
        xm[i] = y[i];
    }}
    for (i = X_LO; i < X_HI; i++) {{  /* the plant's blocks: along, never read by the controller */
        s[i] = xm[i - X_LO];
    }}
    for (i = ETA_LO; i < ETA_HI; i++) {{
        s[i] = {name}_s0[i];
    }}
    if (k > 0) {{
        for (q = 0; q < {U}_N_SUB; q++) {{
            double tq = st->t0 + (double)((k - 1) * {U}_N_SUB + q) * dt;  /* the fixed-step run's step */
            if (q > 0) {{  /* the first step's k1 is the sample's own evaluation, kept from the last call */
                status = {name}_stage(tq, s, P, wk, k1, sig, signals_off, st->held + 3, tc, {g["SEES_HELD_SAMPLE"]}L,
                                      u_held);
                if (status != {U}_OK) {{
                    return status;
                }}
            }}
            if ({U}_RK4) {{
                double h2 = 0.5 * dt, h6 = dt / 6.0;
                for (r = 2; r < 5; r++) {{
                    double c = r == 4 ? dt : h2;
                    double *k_prev = st->work[r - 2];
                    for (i = 0; i < N_S; i++) {{
                        tmp[i] = s[i] + c * k_prev[i];
                    }}
                    status = {name}_stage(tq + c, tmp, P, wk, st->work[r - 1], sig, signals_off, st->held + 3, tc,
                                          {g["SEES_HELD_SAMPLE"]}L, u_held);
                    if (status != {U}_OK) {{
                        return status;
                    }}
                }}
                for (i = 0; i < N_S; i++) {{
                    s[i] += h6 * (k1[i] + 2.0 * st->work[1][i] + 2.0 * st->work[2][i] + st->work[3][i]);
                }}
            }} else {{
                for (i = 0; i < N_S; i++) {{
                    s[i] += dt * k1[i];
                }}
            }}
        }}
    }}
    tk = st->t0 + (double)(k * {U}_N_SUB) * dt;
    for (i = X_LO; i < X_HI; i++) {{  /* the sample in the plant's block, for the signals of the sample */
        s[i] = xm[i - X_LO];
    }}
{_discrete_block(name, discrete, phi if discrete else None, update if discrete else None)}
    status = {name}_stage(tk, s, P, wk, k1, sig, 1L, xm, tk, {g["SEES_NEW_SAMPLE"]}L, u_held);
    if (status != {U}_OK) {{
        return status;
    }}
    if (!isfinite(sig[{g["SIG_u"]}])) {{
        return {U}_NOT_FINITE;
    }}
    st->held[0] = tk;
    st->held[1] = sig[{g["SIG_u"]}];
    for (i = 0; i < N_x; i++) {{
        st->held[3 + i] = xm[i];
    }}
    st->d_hat = sig[{g["SIG_d_hat"]}];
    st->u = sig[{g["SIG_u"]}];
    st->k = k + 1;
    st->started = 1;
    *u = st->u;
    return {U}_OK;
}}

double {name}_d_hat(const {name}_state *st)
{{
    return st->d_hat;
}}
"""
    return {f"{name}.h": header, f"{name}.c": body, "main.c": _main(name, U, ny, loop, T),
            "Makefile": _makefile(name)}


def _discrete_block(name, discrete, phi, update) -> str:
    if not discrete:
        return ""
    return f"""    {{
        double phi_prev = st->held[2];
        st->held[2] = {phi.c_name}(xm, (double *)P, {name}_off);
        if (k > 0) {{
            {update.c_name}(s, phi_prev, st->held[2], (double){name.upper()}_N_SUB * dt, (double *)P, {name}_off);
        }}
    }}"""


def _header(name, U, n, ny, N_S, NP, NOFF, width, T, h, n_sub, method, loop, sampled, P, off, g_min) -> str:
    names = {slot: (int(off[i]), int(off[i + 1])) for i, (slot, _) in enumerate(layout.PARAMS)}
    lines = [f"/*   {slot}: P[{lo}:{hi}]" + (f" = {', '.join(f'{v:.6g}' for v in P[lo:hi][:8])}" + (" ..." if hi - lo > 8 else "")
                                           if hi > lo else " (none)") + " */" for slot, (lo, hi) in names.items()]
    lo_c = names["controller"][0]
    status = "\n".join(f"#define {U}_{k} {v}" for k, v in STATUS.items())
    measured = "y = x1 (a high-gain state observer estimates the rest)" if ny == 1 else f"the state x1 ... x{n}"
    return f"""/* {name}.h: the controller of a fuzzydob closed loop (observer {loop.observer.kind}), generated by fuzzydob.
   At each sample, {name}_step reads {measured} and returns u; between samples the controller's own
   states advance with {method} in {n_sub} step(s) of {h:g} s over the held sample.  Sample time {T:g} s. */
#ifndef {U}_H
#define {U}_H

#define {U}_NY {ny}L          /* numbers {name}_step reads */
#define {U}_NP {NP}           /* parameters, in the order of fuzzydob.layout.PARAMS: */
{chr(10).join(lines)}
#define {U}_P_C1 {lo_c + CP["c1"]}       /* the controller's c1, gamma and Gamma (8)-(9) */
#define {U}_P_GAMMA {lo_c + CP["gamma"]}
#define {U}_P_GAMMA_ADAPT {lo_c + CP["Gamma"]}
#define {U}_SAMPLE_TIME {literal(T)}
#define {U}_DT {literal(h)}
#define {U}_N_SUB {n_sub}L
#define {U}_RK4 {1 if method == "rk4" else 0}
#define {U}_G_MIN {literal(float(g_min))}
{status}

typedef struct {{
    double P[{U}_NP];
}} {name}_params;

typedef struct {{
    double s[{N_S}];          /* the loop's state vector; the controller's blocks (W_hat, z, x_hat) are its own */
    double work[8][{width}];
    double held[{3 + n}];     /* the held sample's time, u, phi, and the sample */
    double t0, u, d_hat;
    long long k;              /* samples taken */
    int started;
}} {name}_state;

void {name}_default_params({name}_params *p);   /* the experiment's numbers */
void {name}_init({name}_state *st, const {name}_params *p);
void {name}_reset({name}_state *st, const {name}_params *p);
/* u at the sample time t from y; {U}_OK, or a status: {U}_SINGULAR_GAIN (|g| below g_min),
   {U}_NOT_FINITE (a non-finite y or u), {U}_BAD_TIME (t is not the next sample's time) */
int {name}_step({name}_state *st, const {name}_params *p, double t, const double *y, double *u);
/* D_hat of the last sample */
double {name}_d_hat(const {name}_state *st);

#endif
"""


def _main(name, U, ny, loop, T) -> str:
    y0 = ", ".join(literal(float(v)) for v in (loop.x0[:1] if ny == 1 else loop.x0))
    return f"""/* main.c: {name}'s controller stepped on a constant measurement, printing u at each sample. */
#include <stdio.h>
#include "{name}.h"

int main(void)
{{
    {name}_params p;
    {name}_state st;
    double y[{ny}] = {{{y0}}};
    double u = 0.0;
    long k;
    {name}_default_params(&p);
    {name}_init(&st, &p);
    for (k = 0; k < 5; k++) {{
        int status = {name}_step(&st, &p, (double)k * {U}_SAMPLE_TIME, y, &u);
        if (status != {U}_OK) {{
            fprintf(stderr, "{name}: status %d at sample %ld\\n", status, k);
            return 1;
        }}
        printf("%ld %.17g\\n", k, u);
    }}
    return 0;
}}
"""


def _makefile(name) -> str:
    return f"""# Builds the example; the controller itself is {name}.c and {name}.h.
CC ?= cc
# -ffp-contract=off: no fused multiply-adds, so that the C computes what the engine does
CFLAGS ?= -std=c99 -O2 -Wall -pedantic -ffp-contract=off

main: main.c {name}.c {name}.h
\t$(CC) $(CFLAGS) -o main main.c {name}.c -lm

clean:
\trm -f main
"""


def write(loop: ClosedLoop, out: str | Path, name: str, sample_time: float, dt: float | None = None,
          method: str = "rk4") -> list[Path]:
    """The files of :func:`render` into the folder ``out`` (made if need be); their paths."""
    files = render(loop, name, sample_time, dt, method)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for file, text in files.items():
        (out / file).write_text(text)
        paths.append(out / file)
    return paths


__all__ = ["ExportError", "STATUS", "c_name", "render", "write"]
