"""The controller (or the plant) as an FMI 2.0 co-simulation FMU, for Modelica tools, Simulink and FMPy.

The FMU is a zip of ``modelDescription.xml``, the C of :mod:`.c` with an FMI 2.0 wrapper in
``sources/`` (so that other platforms can build it) and a ``binaries/linux64`` library compiled on
the spot by the system's C compiler.

``part="controller"``: inputs ``x1 ... xn`` (or ``y`` with a state observer), outputs ``u``,
``D_hat`` and ``W_norm`` (the norm of ``W_hat``), the loop's numbers as parameters (the
controller's ``c1``, ``gamma``, ``Gamma`` and the rest by slot) that may be set before
initialisation.  Its ``u`` at a communication point depends directly on the inputs set there: set
the measurement at ``t_k``, read ``u_k``, then ``doStep(t_k, T)`` advances the controller over the
sample.  A communication step other than the sample time ``T`` is refused (``fmi2Error``, with a
logged reason).

``part="plant"``: the loop's plant and disturbance, input ``u`` (held over each step), outputs
``x1 ... xn``, stepping internally with the loop's method and ``dt``, so that the two FMUs stepped
together reproduce a fixed-step :func:`~fuzzydob.simulate` with the same sampling.
"""

from __future__ import annotations

import dataclasses
import datetime
import html
import math
import platform
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path

from .. import layout
from .._version import __version__
from ..closed_loop import ClosedLoop
from ..engine import codegen
from ..system.actuator import AP
from ..system.controller import CP
from ..system.sensing.sampled import Measurement
from . import c as export_c
from .c import ExportError
from .pyc import literal

# no -Werror: a newer compiler's new warning must not stop an export; no fused multiply-adds
CFLAGS = ["-std=c99", "-O2", "-Wall", "-pedantic", "-ffp-contract=off", "-shared", "-fPIC"]

FMI2_TYPES = r"""
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;
"""


@dataclasses.dataclass(frozen=True)
class _Var:
    name: str
    vr: int
    causality: str
    variability: str
    start: float | None = None
    initial: str | None = None
    description: str = ""


def _parameter_names(off, part: str) -> list[tuple[str, int]]:
    """``(name, index in P)`` of the numbers a ``part`` exposes: the controller's every number of
    the loop (its ``c1``, ``gamma`` and ``Gamma`` by name, the others by slot and position), the
    plant's those of the plant, the disturbance and the actuator (by name: ``actuator.u_max``)."""
    names = {"controller": {CP[field]: field for field, _ in CP.fields},
             "actuator": {AP[field]: f"actuator.{field}" for field, _ in AP.fields}}
    out = []
    for i, (slot, _) in enumerate(layout.PARAMS):
        if part == "plant" and slot not in ("plant", "disturbance", "actuator"):
            continue
        lo, hi = int(off[i]), int(off[i + 1])
        for j in range(lo, hi):
            named = names.get(slot, {})
            out.append((named[j - lo] if j - lo in named else f"{slot}[{j - lo}]", j))
    return out


def _xml_double(v: float) -> str:
    """A number as XML Schema's double writes it (``INF`` for an actuator stage that is off)."""
    if math.isinf(v):
        return "INF" if v > 0 else "-INF"
    return literal(v).rstrip("L")


def _model_description(name: str, guid: str, variables: list[_Var], outputs: list[int], inputs: list[int], T: float,
                       sources: list[str], part: str, loop: ClosedLoop) -> str:
    rows = []
    for v in variables:
        attrs = f'name="{html.escape(v.name)}" valueReference="{v.vr}" causality="{v.causality}" variability="{v.variability}"'
        if v.initial:
            attrs += f' initial="{v.initial}"'
        if v.description:
            attrs += f' description="{html.escape(v.description)}"'
        real = "<Real/>" if v.start is None else f'<Real start="{_xml_double(v.start)}"/>'
        rows.append(f"    <ScalarVariable {attrs}>\n      {real}\n    </ScalarVariable>")
    index = {v.vr: i + 1 for i, v in enumerate(variables)}
    deps = " ".join(str(index[vr]) for vr in inputs)
    kinds = " ".join("dependent" for _ in inputs)
    dep_attr = f' dependencies="{deps}" dependenciesKind="{kinds}"' if part == "controller" else ' dependencies=""'
    unknowns = "\n".join(f'      <Unknown index="{index[vr]}"{dep_attr}/>' for vr in outputs)
    initial = "\n".join(f'      <Unknown index="{index[vr]}"/>' for vr in outputs
                        if next(v for v in variables if v.vr == vr).initial == "calculated")
    initial = f"    <InitialUnknowns>\n{initial}\n    </InitialUnknowns>\n" if initial else ""
    files = "\n".join(f'        <File name="{f}"/>' for f in sources)
    when = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    what = "the controller" if part == "controller" else "the plant and disturbance"
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{guid}"
  description="{what} of a fuzzydob closed loop (observer {loop.observer.kind}), sample time {T:g} s"
  generationTool="fuzzydob {__version__}" generationDateAndTime="{when}" variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="false"
    canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false">
    <SourceFiles>
{files}
    </SourceFiles>
  </CoSimulation>
  <DefaultExperiment startTime="0.0" stepSize="{literal(T)}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}
    </Outputs>
{initial}  </ModelStructure>
</fmiModelDescription>
"""


def _wrapper(name: str, guid: str, part: str, n: int, ny: int, NP: int, starts: list[float], n_s: int,
             width: int) -> str:
    """The FMI 2.0 functions around ``<name>_step`` (the controller) or the plant's step.

    The controller computes ``u`` on a copy of its state (``pending``) whenever ``u`` is read
    after the inputs changed, so reading it twice, or setting the inputs again, never takes a
    sample twice; ``doStep`` commits the copy."""
    U = name.upper()
    controller = part == "controller"
    if controller:
        get_cases = (f"        case {n + 0}: value[i] = c->u; break;\n"
                     f"        case {n + 1}: value[i] = c->d_hat; break;\n"
                     f"        case {n + 2}: value[i] = c->w_norm; break;\n")
        inputs, in_vr = ny, "r < N_IN"
    else:
        get_cases = "".join(f"        case {i}: value[i] = c->s[X_LO + {i}]; break;\n" for i in range(n))
        inputs, in_vr = 1, f"r == {n}"
    start = ", ".join(literal(float(v)) for v in starts)
    return f"""/* The FMI 2.0 co-simulation interface of {name} ({part}), generated by fuzzydob; do not edit. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "{name}.h"
{FMI2_TYPES}
#define N_IN {inputs}
#define N_PAR {NP}
#define GUID "{guid}"

static const double in_start[N_IN] = {{{start}}};

typedef struct {{
    fmi2CallbackFunctions cb;
    char name[128];
    {name}_params p;
    {name}_state st, pending;   /* the state at the communication point; the one u was computed on */
    double in[N_IN];
    double t0, time, u, d_hat, w_norm;
    double s[{n_s}];            /* the plant part's state vector */
    double work[8][{width}];
    long long k;
    int computed, initialised;
}} Instance;

static void say(Instance *c, fmi2Status status, const char *message)
{{
    if (c->cb.logger) {{
        c->cb.logger(c->cb.componentEnvironment, c->name, status, "fuzzydob", "%s", message);
    }}
}}

static void start(Instance *c)
{{
    {name}_default_params(&c->p);
    {name}_init(&c->st, &c->p);
    memcpy(c->in, in_start, sizeof c->in);
    {"memcpy(c->s, " + name + "_s0_plant, sizeof c->s);" if not controller else "(void)c->s;"}
    c->t0 = c->time = 0.0;
    c->k = 0;
    c->computed = 0;
    c->initialised = 0;
}}

const char *fmi2GetTypesPlatform(void) {{ return "default"; }}
const char *fmi2GetVersion(void) {{ return "2.0"; }}
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {{
    (void)c; (void)on; (void)n; (void)cats; return fmi2OK;
}}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn)
{{
    Instance *c;
    (void)location; (void)visible; (void)loggingOn;
    if (type != fmi2CoSimulation || guid == NULL || strcmp(guid, GUID) != 0) {{
        if (functions && functions->logger) {{
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "fuzzydob",
                              "%s", "fmi2Instantiate: a co-simulation FMU of another guid");
        }}
        return NULL;
    }}
    c = (Instance *)calloc(1, sizeof(Instance));
    if (c == NULL) {{
        return NULL;
    }}
    if (functions) {{
        c->cb = *functions;
    }}
    strncpy(c->name, instanceName ? instanceName : "{name}", sizeof c->name - 1);
    start(c);
    return c;
}}

void fmi2FreeInstance(fmi2Component c) {{ free(c); }}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{{
    Instance *x = (Instance *)c;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    x->t0 = x->time = startTime;
    x->computed = 0;
    return fmi2OK;
}}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {{ (void)c; return fmi2OK; }}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{{
    ((Instance *)c)->initialised = 1;
    return fmi2OK;
}}

fmi2Status fmi2Terminate(fmi2Component c) {{ (void)c; return fmi2OK; }}

fmi2Status fmi2Reset(fmi2Component c)
{{
    start((Instance *)c);
    return fmi2OK;
}}

static fmi2Status compute(Instance *c)
{{
{_compute(name, U, part)}
}}

fmi2Status fmi2GetReal(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{{
    Instance *c = (Instance *)c_;
    size_t i;
    if (!c->computed && compute(c) != fmi2OK) {{
        return fmi2Error;
    }}
    for (i = 0; i < nvr; i++) {{
        unsigned int r = vr[i];
        if (r >= 1000 && r < 1000 + N_PAR) {{
            value[i] = c->p.P[r - 1000];
            continue;
        }}
        if ({in_vr}) {{
            value[i] = c->in[{"r" if controller else "0"}];
            continue;
        }}
        switch (r) {{
{get_cases}        default:
            say(c, fmi2Error, "fmi2GetReal: unknown value reference");
            return fmi2Error;
        }}
    }}
    return fmi2OK;
}}

fmi2Status fmi2SetReal(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{{
    Instance *c = (Instance *)c_;
    size_t i;
    for (i = 0; i < nvr; i++) {{
        unsigned int r = vr[i];
        if (r >= 1000 && r < 1000 + N_PAR) {{
            if (c->initialised) {{
                say(c, fmi2Error, "fmi2SetReal: a parameter is set before initialisation only");
                return fmi2Error;
            }}
            c->p.P[r - 1000] = value[i];
        }} else if ({in_vr}) {{
            c->in[{"r" if controller else "0"}] = value[i];
        }} else {{
            say(c, fmi2Error, "fmi2SetReal: not an input or a parameter");
            return fmi2Error;
        }}
        c->computed = 0;
    }}
    return fmi2OK;
}}

fmi2Status fmi2DoStep(fmi2Component c_, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{{
    Instance *c = (Instance *)c_;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (fabs(h - {U}_SAMPLE_TIME) > 1e-9 * {U}_SAMPLE_TIME) {{
        say(c, fmi2Error, "fmi2DoStep: the communication step must be the sample time (see DefaultExperiment stepSize)");
        return fmi2Error;
    }}
    if (fabs(t - c->time) > 1e-9 * (fabs(t) > 1.0 ? fabs(t) : 1.0)) {{
        say(c, fmi2Error, "fmi2DoStep: t is not the current communication point");
        return fmi2Error;
    }}
{_do_step(name, U, part)}
    c->k += 1;
    c->time = c->t0 + (double)c->k * {U}_SAMPLE_TIME;
    c->computed = 0;
    return fmi2OK;
}}

fmi2Status fmi2CancelStep(fmi2Component c) {{ (void)c; return fmi2Error; }}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {{
    (void)c; (void)vr; (void)value; return nvr ? fmi2Error : fmi2OK;
}}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {{
    (void)c; (void)vr; (void)value; return nvr ? fmi2Error : fmi2OK;
}}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {{
    (void)c; (void)vr; (void)value; return nvr ? fmi2Error : fmi2OK;
}}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {{
    (void)c; (void)vr; (void)value; return nvr ? fmi2Error : fmi2OK;
}}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {{
    (void)c; (void)vr; (void)value; return nvr ? fmi2Error : fmi2OK;
}}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {{
    (void)c; (void)vr; (void)value; return nvr ? fmi2Error : fmi2OK;
}}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {{ (void)c; (void)s; return fmi2Error; }}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {{ (void)c; (void)s; return fmi2Error; }}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {{ (void)c; (void)s; return fmi2Error; }}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {{
    (void)c; (void)s; (void)n; return fmi2Error;
}}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {{
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {{
    (void)c; (void)b; (void)n; (void)s; return fmi2Error;
}}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {{
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {{
    (void)c; (void)vr; (void)nvr; (void)order; (void)value; return fmi2Error;
}}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {{
    (void)c; (void)vr; (void)nvr; (void)order; (void)value; return fmi2Error;
}}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {{
    (void)c; (void)s; (void)value; return fmi2Discard;
}}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {{
    Instance *x = (Instance *)c;
    if (s != fmi2LastSuccessfulTime) {{
        return fmi2Discard;
    }}
    *value = x->time;
    return fmi2OK;
}}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {{
    (void)c; (void)s; (void)value; return fmi2Discard;
}}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {{
    (void)c; (void)s; (void)value; return fmi2Discard;
}}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {{
    (void)c; (void)s; (void)value; return fmi2Discard;
}}
"""


def _compute(name: str, U: str, part: str) -> str:
    if part != "controller":
        return "    c->computed = 1;\n    return fmi2OK;"
    return f"""    double u = 0.0, w2 = 0.0;
    long j;
    int status;
    c->pending = c->st;  /* the sample on a copy: reading u again, or new inputs, take it again from st */
    status = {name}_step(&c->pending, &c->p, c->time, c->in, &u);
    if (status != {U}_OK) {{
        say(c, fmi2Error, status == {U}_SINGULAR_GAIN ? "the controller's |g| fell below g_min"
                          : status == {U}_NOT_FINITE ? "a non-finite measurement or u"
                          : "the communication point is not the next sample's time");
        return fmi2Error;
    }}
    for (j = {U}_W_LO; j < {U}_W_HI; j++) {{
        w2 += c->pending.s[j] * c->pending.s[j];
    }}
    c->u = u;
    c->d_hat = {name}_d_hat(&c->pending);
    c->w_norm = sqrt(w2);
    c->computed = 1;
    return fmi2OK;"""


def _do_step(name: str, U: str, part: str) -> str:
    if part == "controller":
        return """    if (!c->computed && compute(c) != fmi2OK) {
        return fmi2Error;
    }
    c->st = c->pending;"""
    return f"""    if ({name}_plant_step(c->s, c->work, c->p.P, c->t0, c->k, c->in[0]) != 0) {{
        say(c, fmi2Error, "the plant's step failed (|g| below g_min, or a non-finite state)");
        return fmi2Error;
    }}"""


def _plant_step(name: str, module, loop: ClosedLoop, width: int, s0) -> str:
    """The plant's step: the loop's whole right-hand side over ``n_sub`` steps with ``u`` held,
    the controller's blocks along, as a fixed-step run integrates it."""
    U = name.upper()
    g = module.__dict__
    sl = layout.block_slices(loop.sizes)
    evaluate_c = f"{name}_evaluate"
    return f"""
static const double {name}_s0_plant[{g['N_S']}] = {{{", ".join(literal(float(v)) for v in s0)}}};

static int {name}_plant_step(double *s, double work[8][{width}], const double *P, double t0, long long k, double u)
{{
    double *k1 = work[0], *tmp = work[4], *sig = work[5], *wk = work[6], *xm = work[7];
    const double dt = {U}_DT;
    double tc = t0 + (double)(k * {U}_N_SUB) * dt;
    long q, r, i;
    for (i = 0; i < {loop.n}; i++) {{
        xm[i] = s[{sl['x'][0]} + i];  /* the sample, which only the controller's blocks read */
    }}
    for (q = 0; q < {U}_N_SUB; q++) {{
        double tq = t0 + (double)(k * {U}_N_SUB + q) * dt;
        int status = (int){evaluate_c}(tq, s, (double *)P, {name}_off, wk, k1, sig, 0L, 1L, xm, tc,
                                        {g['SEES_HELD_SAMPLE']}L, u, {U}_G_MIN);
        if (status != 0) {{
            return status;
        }}
        if ({U}_RK4) {{
            double h2 = 0.5 * dt, h6 = dt / 6.0;
            for (r = 2; r < 5; r++) {{
                double c = r == 4 ? dt : h2;
                for (i = 0; i < {g['N_S']}; i++) {{
                    tmp[i] = s[i] + c * work[r - 2][i];
                }}
                status = (int){evaluate_c}(tq + c, tmp, (double *)P, {name}_off, wk, work[r - 1], sig, 0L, 1L, xm,
                                            tc, {g['SEES_HELD_SAMPLE']}L, u, {U}_G_MIN);
                if (status != 0) {{
                    return status;
                }}
            }}
            for (i = 0; i < {g['N_S']}; i++) {{
                s[i] += h6 * (k1[i] + 2.0 * work[1][i] + 2.0 * work[2][i] + work[3][i]);
            }}
        }} else {{
            for (i = 0; i < {g['N_S']}; i++) {{
                s[i] += dt * k1[i];
            }}
        }}
        for (i = 0; i < {g['N_S']}; i++) {{
            if (!isfinite(s[i])) {{
                return 1;
            }}
        }}
    }}
    return 0;
}}
"""


def check_buildable(loop: ClosedLoop, part: str) -> str:
    """The C compiler's path; :class:`ExportError` (one line) without one, or for a ``part`` that
    cannot be an FMU of this loop."""
    if part not in ("controller", "plant"):
        raise ExportError(f"--part: must be controller or plant, got {part!r}")
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        raise ExportError(f"--format fmu: the FMU's binary is built for linux64 only, this is {platform.system()} "
                          f"{platform.machine()}; --format c writes the sources alone")
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise ExportError("--format fmu: no C compiler (cc) on this machine to build the FMU's binary; "
                          "--format c writes the sources alone")
    if part == "plant" and (loop.state_observer is not None or loop.observer.estimates_state):
        raise ExportError("--part plant: the plant of a loop with a state observer or the ESO computes u from the "
                          "estimates at every stage, so u held at the samples is not its input")
    return cc


def build(loop: ClosedLoop, out: str | Path, name: str, sample_time: float, dt: float | None = None,
          method: str = "rk4", part: str = "controller", g_min: float = 1e-9) -> Path:
    """``<out>/<name>.fmu``: the FMU of ``part`` (``"controller"`` or ``"plant"``), its library
    compiled here; :class:`ExportError` without a C compiler or for what cannot be exported."""
    cc = check_buildable(loop, part)
    files = export_c.render(loop, name, sample_time, dt, method, g_min, plant=part == "plant")
    T = float(sample_time)
    sampled = dataclasses.replace(loop, measurement=Measurement(sample_time=T))
    module = codegen.load(sampled, plant=part == "plant")
    n = loop.n
    ny = 1 if loop.state_observer is not None else n
    P, off = codegen.pack(sampled)
    sl = layout.block_slices(sampled.sizes)
    width = max(module.N_S, module.N_SIG + n, module.wk_size(loop.basis.scratch_size()))
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"fuzzydob:{name}:{part}:{files[f'{name}.c']}")) + "}"
    header = files[f"{name}.h"].replace("#endif\n", f"#define {name.upper()}_W_LO {sl['W_hat'][0]}\n"
                                                   f"#define {name.upper()}_W_HI {sl['W_hat'][1]}\n#endif\n")
    source = files[f"{name}.c"]
    if part == "controller":
        ins = [_Var("y" if ny == 1 else f"x{i + 1}", i, "input", "continuous", float(loop.x0[i]),
                    description="the measurement" if ny == 1 else f"the state x{i + 1} at the sample") for i in range(ny)]
        outs = [_Var("u", n, "output", "discrete", initial="calculated", description="the control, (8)"),
                _Var("D_hat", n + 1, "output", "discrete", initial="calculated", description="the disturbance estimate"),
                _Var("W_norm", n + 2, "output", "discrete", initial="calculated", description="the norm of W_hat")]
    else:
        ins = [_Var("u", n, "input", "continuous", 0.0, description="the control, held over each step")]
        outs = [_Var(f"x{i + 1}", i, "output", "discrete", initial="exact", start=float(loop.x0[i]),
                     description=f"the plant's state x{i + 1}") for i in range(n)]
        source += _plant_step(name, module, sampled, width, sampled.initial_state())
    pars = [_Var(pname, 1000 + j, "parameter", "fixed", float(P[j]), "exact") for pname, j in _parameter_names(off, part)]
    wrapper_name = f"{name}_fmi2.c"
    wrapper = _wrapper(name, guid, part, n, ny, len(P), [v.start for v in ins], module.N_S, width)
    if part == "plant":
        # one translation unit: the plant's step calls the printed right-hand side, which is static
        wrapper = wrapper.replace(f'#include "{name}.h"\n', f'#include "{name}.h"\n#include "{name}.c"\n', 1)
        sources = [wrapper_name]
    else:
        sources = [wrapper_name, f"{name}.c"]
    description = _model_description(name, guid, ins + outs + pars, [v.vr for v in outs], [v.vr for v in ins], T,
                                      sources, part, loop)
    out = Path(out)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "sources").mkdir()
        (d / "binaries" / "linux64").mkdir(parents=True)
        (d / "sources" / f"{name}.h").write_text(header)
        (d / "sources" / f"{name}.c").write_text(source)
        (d / "sources" / wrapper_name).write_text(wrapper)
        (d / "modelDescription.xml").write_text(description)
        lib = d / "binaries" / "linux64" / f"{name}.so"
        built = subprocess.run([cc, *CFLAGS, "-o", str(lib), *[str(d / "sources" / s) for s in sources], "-lm"],
                               capture_output=True, text=True)
        if built.returncode != 0:
            first = (built.stderr.strip().splitlines() or ["(no message)"])[0]
            raise ExportError(f"the C compiler failed on the FMU's sources: {first}")
        out.mkdir(parents=True, exist_ok=True)
        target = out / f"{name}.fmu"
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
            for path in sorted(d.rglob("*")):
                if path.is_file():
                    z.write(path, path.relative_to(d).as_posix())
    return target
