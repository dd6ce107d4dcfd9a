# The solvers, compiled once per installation, not per loop structure: the adaptive one,
# Dormand and Prince's embedded Runge-Kutta 5(4) pair with its continuous extension of order 4,
# Hairer's stabilised (PI) step-size control and automatic initial step (Hairer, Norsett and
# Wanner, Solving Ordinary Differential Equations I, 2nd ed., II.4-II.6 and the code DOPRI5), with
# event location on the loop's guards (its components' switches and kinks) (`integrate`); and the
# fixed-step ones, classical RK4 and explicit Euler (`integrate_fixed`, at the end of the file).
#
# What a structure decides reaches them at run time in one int64 array `lp`
# (fuzzydob.engine.solvers.common.structure_array): the addresses of the structure's compiled
# right-hand side functions (evaluate_held, guards, regime_of, branch_at, phi_sample,
# discrete_update and actuator_guards, generated from _entries_template.py with the signatures of
# ENTRY_TYPES), then the sizes, bounds and flags they used to read as constants (lp[S_NS],
# lp[S_NGUARD], lp[S_MEASURED], ...).  They call those functions through their addresses, which
# LLVM cannot inline: the price is measured in docs/performance.md.  numba caches its machine code
# by this file's own contents, so it reads nothing compiled from another module (which is why both
# solvers live in this one file); the codes of fuzzydob.layout it uses are written out below and
# checked at import.  It knows no equation of the paper and allocates nothing (_nrt=False).  Only
# `integrate`, `integrate_fixed` and their batches (`batch_adaptive`, `batch_fixed`, at the end) are
# called from Python: the other compiled functions have no Python wrappers (no_cpython_wrapper,
# no_cfunc_wrapper).
#
# Events.  With `events`, the disturbance's regime and the sides of every kink are held fixed over
# a step (the signs `mode` of the loop's guards, fuzzydob.ClosedLoop.guard_names), so the
# right-hand side the solver sees is smooth.  After each accepted step the guards are checked on
# the dense output at N_CHECK points; the earliest crossing is bracketed and located by the
# Illinois method to T_TOL; the step is cut there (its right end, where the guard has crossed, so
# that it never triggers again), the guards that crossed change sign, and integration restarts.
# Sampled-data instants and the differentiator's updates are time events: steps end on them.
#
# Sliding.  When, at a crossing, the vector fields on both sides point into the surface, the run
# continues on it with Filippov's convex combination alpha f_A + (1 - alpha) f_B, alpha chosen so
# that the guard's derivative vanishes; it leaves the surface when one side stops pointing into it.
# Events closer than CHATTER_DT, CHATTER_COUNT times in a row, stop the run (CHATTERING).
import math

from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from fuzzydob import layout

# the codes of fuzzydob.layout (STATUS, SEES), written out: see the top of the file
OK, DIVERGED, SINGULAR_GAIN, GAIN_SIGN_CHANGE, STEP_TOO_SMALL, CHATTERING = 0, 1, 2, 3, 4, 5
SEES_TRUE_STATE, SEES_NEW_SAMPLE, SEES_HELD_SAMPLE = 0, 1, 2
_CODES = ({"ok": OK, "diverged": DIVERGED, "singular-gain": SINGULAR_GAIN, "gain-sign-change": GAIN_SIGN_CHANGE,
           "step-too-small": STEP_TOO_SMALL, "chattering": CHATTERING},
          {"true-state": SEES_TRUE_STATE, "new-sample": SEES_NEW_SAMPLE, "held-sample": SEES_HELD_SAMPLE})
if _CODES != (layout.STATUS, layout.SEES):
    raise ImportError(f"{__name__}: its codes {_CODES} differ from fuzzydob.layout's STATUS and SEES: write them out again")

# the structure `lp`: the entries' addresses (F_*), then its sizes, bounds and flags (S_*)
F_EVALUATE, F_GUARDS, F_REGIME, F_BRANCH, F_PHI, F_UPDATE, F_ACT_GUARDS = range(7)
S_NS, S_NX, S_NSIG, S_NGUARD, S_NGUARD_S, S_BX0, S_BETA1, S_MEASURED, S_DISCRETE = range(7, 16)
S_SIG_U, S_SIG_G, S_SIG_BRANCH, S_NGUARD_A = range(16, 20)
N_LP = 20

# the signatures of the structure's entries, in the order of F_*: arrays as raw pointers (each
# array of numba's calling convention is seven arguments), with the lengths the entries cannot know
# (the parameters', n_P, and the workspace row's, n_wk); every other length is a constant of the
# structure's copy of _entries_template.py
_F, _I = types.CPointer(types.float64), types.CPointer(types.int64)
ENTRY_TYPES = (
    # evaluate_held(t, s, P, off, wk, ds, sig, full, deriv, xm, tc, sees, u_held, g_min, mode, held, n_P, n_wk)
    types.int64(types.float64, _F, _F, _I, _F, _F, _F, types.boolean, types.boolean, _F, types.float64, types.int64,
                types.float64, types.float64, _F, types.boolean, types.int64, types.int64),
    types.none(types.float64, _F, _F, _I, _F, types.int64),  # guards(t, s, P, off, out, n_P)
    types.float64(_F, _F, _I, types.int64),  # regime_of(mode, P, off, n_P)
    types.float64(types.float64, _F, _F, _I, types.int64),  # branch_at(t, s, P, off, n_P)
    types.float64(_F, _F, _I, types.int64),  # phi_sample(x, P, off, n_P)
    types.none(_F, types.float64, types.float64, types.float64, _F, _I, types.int64),  # discrete_update(s, phi_prev, phi_new, h, P, off, n_P)
    types.none(types.float64, _F, _F, _I, types.float64, _F, types.int64),  # actuator_guards(t, s, P, off, u, out, n_P)
)


def _function_at(signature):
    """An intrinsic that makes a numba function value of `signature` from the address of a
    compiled function of that signature (numba's calling convention: exceptions propagate)."""
    fnty = types.FunctionType(signature)

    @intrinsic
    def function_at(typingctx, address):
        def codegen(context, builder, sig, args):
            f = cgutils.create_struct_proxy(fnty)(context, builder)
            f.c_addr = cgutils.voidptr_t(None)
            f.py_addr = cgutils.voidptr_t(None)
            f.jit_addr = builder.inttoptr(args[0], cgutils.voidptr_t)
            return f._getvalue()

        return fnty(types.int64), codegen

    return function_at


_evaluate_at, _guards_at, _regime_at, _branch_at, _phi_at, _update_at, _act_guards_at = map(_function_at, ENTRY_TYPES)


@njit(cache=True, _nrt=False, inline="always")
def _evaluate(lp, t, s, P, off, wk, ds, sig, full, deriv, xm, tc, sees, u_held, g_min, mode, held):
    f = _evaluate_at(lp[F_EVALUATE])
    return f(t, s.ctypes, P.ctypes, off.ctypes, wk.ctypes, ds.ctypes, sig.ctypes, full, deriv, xm.ctypes, tc, sees, u_held,
             g_min, mode.ctypes, held, P.size, wk.size)


@njit(cache=True, _nrt=False, inline="always")
def _guards(lp, t, s, P, off, out, work):
    """The guard values at (t, s).  An actuator's watch the command u, a signal: the right-hand
    side is evaluated for it first (live, without its derivative; counted in n_rhs)."""
    f = _guards_at(lp[F_GUARDS])
    f(t, s.ctypes, P.ctypes, off.ctypes, out.ctypes, P.size)
    if lp[S_NGUARD_A] > 0:
        ns = lp[S_NS]
        nx = lp[S_NX]
        ctx = work[R_CTX]
        ctx[C_NRHS] += 1.0
        sig = work[R_SIGG, : lp[S_NSIG] + nx]
        _evaluate(lp, t, s, P, off, work[R_WK], work[R_DSG, :ns], sig, _no(work), _no(work), work[R_XM, :nx], ctx[C_TC],
                  int(ctx[C_SEES]), ctx[C_UH], -1.0, work[R_MODE, : max(lp[S_NGUARD], 1)], _no(work))
        fa = _act_guards_at(lp[F_ACT_GUARDS])
        fa(t, s.ctypes, P.ctypes, off.ctypes, sig[lp[S_SIG_U]], out.ctypes, P.size)


@njit(cache=True, _nrt=False, inline="always")
def _regime(lp, mode, P, off):
    f = _regime_at(lp[F_REGIME])
    return f(mode.ctypes, P.ctypes, off.ctypes, P.size)


@njit(cache=True, _nrt=False, inline="always")
def _branch(lp, t, s, P, off):
    f = _branch_at(lp[F_BRANCH])
    return f(t, s.ctypes, P.ctypes, off.ctypes, P.size)


@njit(cache=True, _nrt=False, inline="always")
def _phi(lp, x, P, off):
    f = _phi_at(lp[F_PHI])
    return f(x.ctypes, P.ctypes, off.ctypes, P.size)


@njit(cache=True, _nrt=False, inline="always")
def _update(lp, s, phi_prev, phi_new, h, P, off):
    f = _update_at(lp[F_UPDATE])
    f(s.ctypes, phi_prev, phi_new, h, P.ctypes, off.ctypes, P.size)


# rows of the workspace
R_Y, R_Y1, R_K1, R_K2, R_K3, R_K4, R_K5, R_K6, R_K7, R_TMP = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
R_RC1, R_RC2, R_RC3, R_RC4, R_RC5 = 10, 11, 12, 13, 14
R_SIG, R_WK, R_XM, R_MODE, R_MODEB, R_FB, R_SIGB, R_G, R_G2 = 15, 16, 17, 18, 19, 20, 21, 22, 23
R_YD, R_YE, R_FA, R_SIGA, R_VA, R_VB, R_VC, R_ARMED, R_TWIN, R_CTX = 24, 25, 26, 27, 28, 29, 30, 31, 32, 33
R_SIGG, R_DSG = 34, 35  # the evaluation of the command u for an actuator's guards
WORK_ROWS = 36
# the scalars of the run, in the row R_CTX
C_TC, C_UH, C_GMIN, C_GREF, C_SEES, C_HELD, C_SLIDE, C_SK, C_GDA, C_GDB, C_ALPHA, C_RTOL, C_ATOL, C_NRHS, C_V0 = range(15)
N_CTX = 15

# Dormand-Prince 5(4): nodes, coefficients, error estimate (5th minus 4th order) and dense output
C2, C3, C4, C5 = 0.2, 0.3, 0.8, 8.0 / 9.0
A21 = 0.2
A31, A32 = 3.0 / 40.0, 9.0 / 40.0
A41, A42, A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
A51, A52, A53, A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
A61, A62, A63, A64, A65 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0
A71, A73, A74, A75, A76 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
E1, E3, E4, E5, E6, E7 = 71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0
D1, D3, D4 = -12715105075.0 / 11282082432.0, 87487479700.0 / 32700410799.0, -10690763975.0 / 1880347072.0
D5, D6, D7 = 701980252875.0 / 199316789632.0, -1453857185.0 / 822651844.0, 69997945.0 / 29380423.0
# step-size control as in DOPRI5: safety factor, bounds on the step's change, PI exponent beta
SAFE, FAC_MIN, FAC_MAX, BETA = 0.9, 0.2, 10.0, 0.04
EXPO1 = 0.2 - BETA * 0.75

N_CHECK = 4  # points of the dense output per step at which the guards are checked
T_TOL = 1e-12  # event location: width of the final bracket, relative to max(1, |t|)
CHATTER_DT = 1e-9  # events closer than this (relative to max(1, |t|)) ...
CHATTER_COUNT = 50  # ... this many times in a row: chattering
# kinds of logged events
EV_CROSSING, EV_SLIDE_IN, EV_SLIDE_OUT, EV_START = 0, 1, 2, 3


@njit(cache=True, _nrt=False, inline="always")
def _yes(work):
    """True, as a run-time value."""
    return work[R_CTX, C_RTOL] > 0.0


@njit(cache=True, _nrt=False, inline="always")
def _no(work):
    """False, as a run-time value."""
    return work[R_CTX, C_RTOL] <= 0.0


@njit(cache=True, _nrt=False, inline="always")
def _copy(src, dst):
    for i in range(src.size):
        dst[i] = src[i]


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _eval(lp, t, y, out, sig, full, deriv, work, P, off, mode):
    """The right-hand side with the guard signs `mode`; GAIN_SIGN_CHANGE when g's sign differs
    from the one at the step's start.  `full` and `deriv` come from _yes()/_no(): run-time values."""
    nx = lp[S_NX]
    ctx = work[R_CTX]
    ctx[C_NRHS] += 1.0  # every evaluation counts: stages, both sides of a sliding surface, records, events
    status = _evaluate(lp, t, y, P, off, work[R_WK], out, sig, full, deriv, work[R_XM, :nx], ctx[C_TC], int(ctx[C_SEES]),
                      ctx[C_UH], ctx[C_GMIN], mode, ctx[C_HELD] > 0.0)
    if status == OK and sig[lp[S_SIG_G]] * ctx[C_GREF] < 0.0:
        return GAIN_SIGN_CHANGE
    return status


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _gdot(lp, t, y, f, k, work, P, off):
    """The time derivative of guard k along the flow f at (t, y): a central difference."""
    ns = lp[S_NS]
    ngw = max(lp[S_NGUARD], 1)
    nf = 0.0
    ny = 0.0
    for i in range(ns):
        nf = max(nf, abs(f[i]))
        ny = max(ny, abs(y[i]))
    dl = 1e-7 * (1.0 + abs(t))
    if nf > 0.0:
        dl = min(dl, 1e-7 * (1.0 + ny) / nf)
    ye = work[R_YE, :ns]
    g = work[R_G2, :ngw]
    for i in range(ns):
        ye[i] = y[i] + dl * f[i]
    _guards(lp, t + dl, ye, P, off, g, work)
    gp = g[k]
    for i in range(ns):
        ye[i] = y[i] - dl * f[i]
    _guards(lp, t - dl, ye, P, off, g, work)
    return (gp - g[k]) / (2.0 * dl)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _rhs(lp, t, y, out, sig, full, work, P, off):
    """What the solver integrates: the right-hand side in the held mode or, on a sliding surface,
    Filippov's convex combination of the two sides."""
    ns = lp[S_NS]
    nsg = lp[S_NSIG] + lp[S_NX]
    ngw = max(lp[S_NGUARD], 1)
    status = _eval(lp, t, y, out, sig, full, _yes(work), work, P, off, work[R_MODE, :ngw])
    ctx = work[R_CTX]
    if status != OK or ctx[C_SLIDE] == 0.0:
        return status
    fb = work[R_FB, :ns]
    sb = work[R_SIGB, : nsg]
    status = _eval(lp, t, y, fb, sb, full, _yes(work), work, P, off, work[R_MODEB, :ngw])
    if status != OK:
        return status
    k = int(ctx[C_SK])
    ga = _gdot(lp, t, y, out, k, work, P, off)
    gb = _gdot(lp, t, y, fb, k, work, P, off)
    ctx[C_GDA] = ga
    ctx[C_GDB] = gb
    a = gb / (gb - ga) if gb != ga else 0.5  # not clamped to [0, 1]: the field stays smooth up to the exit
    ctx[C_ALPHA] = a
    for i in range(ns):
        out[i] = a * out[i] + (1.0 - a) * fb[i]
    if full:
        for i in range(nsg):
            sig[i] = a * sig[i] + (1.0 - a) * sb[i]
    return OK


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _stages(lp, t, h, work, P, off):
    """One Dormand-Prince step of size h from (t, y): y1, k2..k7 and the error's norm."""
    ns = lp[S_NS]
    nsg = lp[S_NSIG] + lp[S_NX]
    y, y1, tmp, sig = work[R_Y, :ns], work[R_Y1, :ns], work[R_TMP, :ns], work[R_SIG, : nsg]
    k1, k2, k3, k4 = work[R_K1, :ns], work[R_K2, :ns], work[R_K3, :ns], work[R_K4, :ns]
    k5, k6, k7 = work[R_K5, :ns], work[R_K6, :ns], work[R_K7, :ns]
    for i in range(ns):
        tmp[i] = y[i] + h * A21 * k1[i]
    status = _rhs(lp, t + C2 * h, tmp, k2, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(ns):
        tmp[i] = y[i] + h * (A31 * k1[i] + A32 * k2[i])
    status = _rhs(lp, t + C3 * h, tmp, k3, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(ns):
        tmp[i] = y[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i])
    status = _rhs(lp, t + C4 * h, tmp, k4, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(ns):
        tmp[i] = y[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i])
    status = _rhs(lp, t + C5 * h, tmp, k5, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(ns):
        tmp[i] = y[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i])
    status = _rhs(lp, t + h, tmp, k6, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(ns):
        y1[i] = y[i] + h * (A71 * k1[i] + A73 * k3[i] + A74 * k4[i] + A75 * k5[i] + A76 * k6[i])
    status = _rhs(lp, t + h, y1, k7, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    ctx = work[R_CTX]
    err = 0.0
    for i in range(ns):
        sk = ctx[C_ATOL] + ctx[C_RTOL] * max(abs(y[i]), abs(y1[i]))
        e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]) / sk
        err += e * e
    return OK, math.sqrt(err / ns)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _dense_coefficients(lp, h, work):
    """The continuous extension's coefficients (DOPRI5's CONTD5) of the accepted step."""
    ns = lp[S_NS]
    y, y1 = work[R_Y, :ns], work[R_Y1, :ns]
    k1, k3, k4, k5, k6, k7 = (work[R_K1, :ns], work[R_K3, :ns], work[R_K4, :ns], work[R_K5, :ns],
                              work[R_K6, :ns], work[R_K7, :ns])
    for i in range(ns):
        ydiff = y1[i] - y[i]
        bspl = h * k1[i] - ydiff
        work[R_RC1, i] = y[i]
        work[R_RC2, i] = ydiff
        work[R_RC3, i] = bspl
        work[R_RC4, i] = ydiff - h * k7[i] - bspl
        work[R_RC5, i] = h * (D1 * k1[i] + D3 * k3[i] + D4 * k4[i] + D5 * k5[i] + D6 * k6[i] + D7 * k7[i])


@njit(cache=True, _nrt=False, inline="always")
def _dense(theta, work, out, m):
    """The state at t + theta h on the accepted step (order 4): its first m components."""
    th1 = 1.0 - theta
    for i in range(m):
        out[i] = work[R_RC1, i] + theta * (work[R_RC2, i] + th1 * (
            work[R_RC3, i] + theta * (work[R_RC4, i] + th1 * work[R_RC5, i])))


@njit(cache=True, _nrt=False, inline="always")
def _signed(lp, g, work, out):
    """The event values of the guard values g off a sliding segment: g_k mode_k for each armed
    guard (an event when one turns negative), 1 for the others and for the two exit conditions."""
    ng = lp[S_NGUARD]
    for k in range(ng):
        on = work[R_ARMED, k] > 0.0 and work[R_TWIN, k] == 0.0
        out[k] = g[k] * work[R_MODE, k] if on else 1.0
    out[ng] = 1.0
    out[ng + 1] = 1.0


@njit(cache=True, _nrt=False, inline="always")
def _values(lp, t, theta, h, work, P, off, out):
    """The event values at t + theta h on the dense output: g_k mode_k for each armed guard (an
    event when one turns negative) and, on a sliding surface, whether each side still points into
    it."""
    ns = lp[S_NS]
    nsg = lp[S_NSIG] + lp[S_NX]
    ng = lp[S_NGUARD]
    ngw = max(lp[S_NGUARD], 1)
    yd = work[R_YD, :ns]
    ctx = work[R_CTX]
    # the guards read x and eta only, the first blocks; a state observer's read x_hat, an
    # actuator's the command u (every block), and a sliding segment's exit checks need all
    full = ctx[C_SLIDE] != 0.0 or lp[S_NGUARD_S] > 0 or lp[S_NGUARD_A] > 0
    _dense(theta, work, yd, ns if full else lp[S_BETA1])
    tt = t + theta * h
    g = work[R_G, :ngw]
    _guards(lp, tt, yd, P, off, g, work)
    _signed(lp, g, work, out)
    if ctx[C_SLIDE] != 0.0:
        _rhs(lp, tt, yd, work[R_FA, :ns], work[R_SIGA, : nsg], _no(work), work, P, off)
        s_a = work[R_MODE, int(ctx[C_SK])]
        out[ng] = -ctx[C_GDA] * s_a  # side A pushes into the surface
        out[ng + 1] = ctx[C_GDB] * s_a  # side B pushes into the surface


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _bracket(lp, t, h, i, a, b, fa, fb, work, P, off):
    """The right end of a bracket of width <= T_TOL around the root of value i in [a, b]
    (Illinois' modified regula falsi, with bisection when it stalls)."""
    nval = lp[S_NGUARD] + 2
    tol = T_TOL * max(1.0, abs(t)) / h
    v = work[R_VC, :nval]
    side = 0
    width = b - a
    for it in range(200):
        if b - a <= tol:
            break
        c = (a * fb - b * fa) / (fb - fa)
        if it % 3 == 2 and b - a > 0.5 * width:  # it stalls: bisect
            c = 0.5 * (a + b)
        if it % 3 == 2:
            width = b - a
        if not (a < c < b):
            c = 0.5 * (a + b)
        _values(lp, t, c, h, work, P, off, v)
        fc = v[i]
        if fc >= 0.0:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
    return b


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _locate(lp, t, h, work, P, off):
    """The earliest event on the accepted step: (theta, value index), or (1, -1) when none."""
    nval = lp[S_NGUARD] + 2
    va, vb = work[R_VA, :nval], work[R_VB, :nval]
    if work[R_CTX, C_V0] == 0.0:  # else _rearm left the values at the step's start in va
        _values(lp, t, 0.0, h, work, P, off, va)
    work[R_CTX, C_V0] = 0.0
    th_a = 0.0
    for c in range(1, N_CHECK + 1):
        th_b = c / N_CHECK
        _values(lp, t, th_b, h, work, P, off, vb)
        best, idx = 2.0, -1
        for i in range(nval):
            if va[i] >= 0.0 and vb[i] < 0.0:
                th = _bracket(lp, t, h, i, th_a, th_b, va[i], vb[i], work, P, off)
                if th < best:
                    best, idx = th, i
        if idx >= 0:
            return best, idx
        _copy(vb, va)
        th_a = th_b
    return 1.0, -1


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _log(ev, n_log, t, k, before, after, kind, value):
    """One row of the event log: t, guard, regime before, regime after, kind, and the guard's value
    at the located point (NaN at a sliding segment's exit)."""
    if n_log < ev.shape[0]:
        ev[n_log, 0] = t
        ev[n_log, 1] = k
        ev[n_log, 2] = before
        ev[n_log, 3] = after
        ev[n_log, 4] = kind
        ev[n_log, 5] = value
    return n_log + 1


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _initial_mode(lp, t, work, P, off):
    """The guards' signs at the start; a guard at exactly zero takes the side the flow moves to."""
    ns = lp[S_NS]
    nsg = lp[S_NSIG] + lp[S_NX]
    ng = lp[S_NGUARD]
    ngw = max(lp[S_NGUARD], 1)
    y = work[R_Y, :ns]
    g = work[R_G, :ngw]
    _guards(lp, t, y, P, off, g, work)
    for k in range(ng):
        work[R_MODE, k] = 1.0 if g[k] >= 0.0 else -1.0
        work[R_ARMED, k] = 1.0
        work[R_TWIN, k] = 0.0
    held = work[R_CTX, C_HELD]
    work[R_CTX, C_HELD] = 0.0  # the live regimes, to see where the flow goes
    f = work[R_FA, :ns]
    status = _eval(lp, t, y, f, work[R_SIGA, : nsg], _no(work), _yes(work), work, P, off, work[R_MODE, :ngw])
    work[R_CTX, C_HELD] = held
    for k in range(ng):
        if g[k] == 0.0 and status == OK:
            work[R_MODE, k] = 1.0 if _gdot(lp, t, y, f, k, work, P, off) >= 0.0 else -1.0


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _cross(lp, t, idx, work, P, off, filippov):
    """At a located crossing of guard idx: flip every armed guard that crossed, or enter a sliding
    segment.  Returns (event kind, regime before, regime after, status)."""
    ns = lp[S_NS]
    nsg = lp[S_NSIG] + lp[S_NX]
    ng = lp[S_NGUARD]
    ngw = max(lp[S_NGUARD], 1)
    y = work[R_Y, :ns]
    ctx = work[R_CTX]
    g = work[R_G, :ngw]
    _guards(lp, t, y, P, off, g, work)
    mode, modeb = work[R_MODE, :ngw], work[R_MODEB, :ngw]
    before = _regime(lp, mode, P, off)
    sliding = ctx[C_SLIDE] != 0.0
    flips = work[R_VC, :ngw]
    for k in range(ng):
        crossed = k == idx or (work[R_ARMED, k] > 0.0 and work[R_TWIN, k] == 0.0 and g[k] * mode[k] < 0.0)
        flips[k] = 1.0 if crossed else 0.0
    if sliding:  # another surface crossed on a sliding segment: both sides change
        for k in range(ng):
            if flips[k] > 0.0:
                mode[k] = -mode[k]
                modeb[k] = -modeb[k]
        return EV_CROSSING, before, _regime(lp, mode, P, off), OK
    for k in range(ng):
        modeb[k] = -mode[k] if flips[k] > 0.0 else mode[k]
    after = _regime(lp, modeb, P, off)
    fa, sa = work[R_FA, :ns], work[R_SIGA, : nsg]
    fb, sb = work[R_FB, :ns], work[R_SIGB, : nsg]
    status = _eval(lp, t, y, fa, sa, _no(work), _yes(work), work, P, off, work[R_MODE, :ngw])
    if status == OK:
        status = _eval(lp, t, y, fb, sb, _no(work), _yes(work), work, P, off, work[R_MODEB, :ngw])
    if status != OK:
        return EV_CROSSING, before, after, status
    s_a = mode[idx]
    into_a = _gdot(lp, t, y, fa, idx, work, P, off) * s_a < 0.0
    into_b = _gdot(lp, t, y, fb, idx, work, P, off) * s_a > 0.0
    if into_a and into_b:  # both sides push into the surface: sliding
        if not filippov:
            return EV_SLIDE_IN, before, after, CHATTERING
        ctx[C_SLIDE] = 1.0
        ctx[C_SK] = idx
        for k in range(ng):
            work[R_TWIN, k] = flips[k]
        return EV_SLIDE_IN, before, after, OK
    _copy(modeb, mode)
    return EV_CROSSING, before, after, OK


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _leave(lp, idx, work, P, off):
    """The end of a sliding segment: onto side A (idx = the number of guards) or B.  The surface's guards wait
    until the trajectory has left it before they are watched again."""
    ng = lp[S_NGUARD]
    ngw = max(lp[S_NGUARD], 1)
    ctx = work[R_CTX]
    mode, modeb = work[R_MODE, :ngw], work[R_MODEB, :ngw]
    before = _regime(lp, mode, P, off)
    if idx == ng + 1:
        _copy(modeb, mode)
    ctx[C_SLIDE] = 0.0
    for k in range(ng):
        if work[R_TWIN, k] > 0.0:
            work[R_ARMED, k] = 0.0
        work[R_TWIN, k] = 0.0
    return before, _regime(lp, mode, P, off)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _rearm(lp, t, work, P, off):
    """Watch again the guards that have left their surface (after a sliding segment), and
    report a guard found on the wrong side at the start of a step (an event at the start).
    When nothing changes, the values are those _locate would compute at the next step's start
    (its dense output at theta = 0 is y itself): they are left in R_VA for it (C_V0)."""
    ns = lp[S_NS]
    ng = lp[S_NGUARD]
    ngw = max(lp[S_NGUARD], 1)
    nval = lp[S_NGUARD] + 2
    y = work[R_Y, :ns]
    g = work[R_G, :ngw]
    _guards(lp, t, y, P, off, g, work)
    ny = 0.0
    for i in range(ns):
        ny = max(ny, abs(y[i]))
    wrong = -1
    for k in range(ng):
        v = g[k] * work[R_MODE, k]
        if work[R_ARMED, k] == 0.0:
            if v > 1e-10 * (1.0 + ny):
                work[R_ARMED, k] = 1.0
        elif work[R_TWIN, k] == 0.0 and v < 0.0 and wrong < 0:
            wrong = k
    if wrong < 0 and work[R_CTX, C_SLIDE] == 0.0:
        _signed(lp, g, work, work[R_VA, :nval])
        work[R_CTX, C_V0] = 1.0
    return wrong


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _hinit(lp, t, h_max, work, P, off):
    """Hairer's initial step (DOPRI5's HINIT): from the sizes of f and of its change."""
    ns = lp[S_NS]
    nsg = lp[S_NSIG] + lp[S_NX]
    y, f0, tmp, f1 = work[R_Y, :ns], work[R_K1, :ns], work[R_TMP, :ns], work[R_FA, :ns]
    ctx = work[R_CTX]
    dnf = 0.0
    dny = 0.0
    for i in range(ns):
        sk = ctx[C_ATOL] + ctx[C_RTOL] * abs(y[i])
        dnf += (f0[i] / sk) ** 2
        dny += (y[i] / sk) ** 2
    h = 1e-6 if (dnf <= 1e-10 or dny <= 1e-10) else 0.01 * math.sqrt(dny / dnf)
    h = min(h, h_max)
    for i in range(ns):
        tmp[i] = y[i] + h * f0[i]
    status = _rhs(lp, t + h, tmp, f1, work[R_SIGA, : nsg], _no(work), work, P, off)
    if status != OK:
        return 0.01 * h
    der2 = 0.0
    for i in range(ns):
        sk = ctx[C_ATOL] + ctx[C_RTOL] * abs(y[i])
        der2 += ((f1[i] - f0[i]) / sk) ** 2
    der2 = math.sqrt(der2) / h
    der12 = max(abs(der2), math.sqrt(dnf))
    h1 = max(1e-6, h * 1e-3) if der12 <= 1e-15 else (0.01 / der12) ** 0.2
    return min(100.0 * h, h1, h_max)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _record(lp, rec, row, t, y, sig):
    ns = lp[S_NS]
    nsg = lp[S_NSIG] + lp[S_NX]
    rec[row, 0] = t
    for i in range(ns):
        rec[row, 1 + i] = y[i]
    for i in range(nsg):
        rec[row, 1 + ns + i] = sig[i]


@njit(cache=True, _nrt=False, nogil=True)  # threads of one process run loops side by side (studies)
def integrate(lp, s0, n_steps, rec_every, rtol, atol, h_max, h0, bound, g_min, P, off, rec, s_fail, work,
              clock, sample_every, noise, events, filippov, max_steps, ev, counts):
    """Adaptive integration of the structure lp (see the top of the file) from t = 0 to t_final =
    n_steps clock, recording the rows at k rec_every clock from the dense output (the times of the
    fixed-step solvers' rows).

    clock: the period of the differentiator's discrete update (and the unit of sample_every).
    sample_every = 0: the controller sees the true state; otherwise it samples x + noise[j]
    every sample_every clock periods and holds u.  events: hold the regimes and locate the guards'
    crossings (logged into ev: t, guard, regime before, regime after, kind, the guard's value);
    filippov: slide on an
    attracting surface (else stop there, CHATTERING).  More than max_steps steps (accepted and
    rejected) stop the run: STEP_TOO_SMALL.  counts gets [n_rhs, n_steps, n_rejected, n_events].
    Returns (status, rows written, regime switches, time of the failure, events logged).
    """
    ns = lp[S_NS]
    nx = lp[S_NX]
    nsg = lp[S_NSIG] + lp[S_NX]
    ng = lp[S_NGUARD]
    ngw = max(lp[S_NGUARD], 1)
    bx = lp[S_BX0]
    measured_loop = lp[S_MEASURED] != 0
    discrete = lp[S_DISCRETE] != 0
    y, y1, k1, k7 = work[R_Y, :ns], work[R_Y1, :ns], work[R_K1, :ns], work[R_K7, :ns]
    sig, xm, fa = work[R_SIG, : nsg], work[R_XM, :nx], work[R_FA, :ns]
    yd = work[R_YD, :ns]
    ctx = work[R_CTX]
    _copy(s0, y)
    t = 0.0
    measured = measured_loop and sample_every > 0
    ev_every = sample_every if measured else (1 if discrete else 0)  # clock periods between time events
    period = ev_every * clock
    t_final = n_steps * clock
    n_rows = n_steps // rec_every + 1
    rec_dt = rec_every * clock
    hold = events and ng > 0
    ctx[C_TC] = 0.0
    ctx[C_UH] = 0.0
    ctx[C_GMIN] = g_min
    ctx[C_GREF] = 0.0
    ctx[C_SEES] = SEES_TRUE_STATE
    ctx[C_HELD] = 1.0 if hold else 0.0
    ctx[C_SLIDE] = 0.0
    ctx[C_RTOL] = rtol
    ctx[C_ATOL] = atol
    ctx[C_NRHS] = 0.0
    ctx[C_V0] = 0.0
    for k in range(ngw):
        work[R_MODE, k] = 1.0
        work[R_MODEB, k] = 1.0
        work[R_ARMED, k] = 1.0
        work[R_TWIN, k] = 0.0
    n_acc = 0
    n_rej = 0
    n_ev = 0
    n_log = 0
    switches = 0
    chatter = 0
    t_last_ev = -1.0
    status = OK
    t_fail = 0.0
    j_s = 0
    phi_m = 0.0
    phi_old = 0.0
    tol_t = 1e-9 * min(rec_dt, period) if period > 0.0 else 1e-9 * rec_dt
    if measured_loop and measured:  # the first sample
        for i in range(nx):
            xm[i] = y[bx + i] + noise[0, i]
        j_s = 1
        if discrete:
            phi_m = _phi(lp, xm, P, off)
        ctx[C_SEES] = SEES_NEW_SAMPLE
    if discrete and not measured:
        phi_old = _phi(lp, y[bx : bx + nx], P, off)
    if hold:
        _initial_mode(lp, t, work, P, off)
    status = _rhs(lp, t, y, k1, sig, _yes(work), work, P, off)
    if status != OK:
        _copy(y, s_fail)
        counts[0], counts[1], counts[2], counts[3] = int(ctx[C_NRHS]), n_acc, n_rej, n_ev
        return status, 0, 0, t, n_log
    if ctx[C_SEES] == SEES_NEW_SAMPLE:
        ctx[C_UH] = sig[lp[S_SIG_U]]
        ctx[C_SEES] = SEES_HELD_SAMPLE
    ctx[C_GREF] = sig[lp[S_SIG_G]]
    branch = sig[lp[S_SIG_BRANCH]]
    _record(lp, rec, 0, t, y, sig)
    kr = 1
    j_ev = 1
    h = h0 if h0 > 0.0 else _hinit(lp, t, h_max, work, P, off)
    facold = 1e-4
    rejected = False
    while t < t_final - tol_t:
        t_stop = t_final
        if period > 0.0:
            t_stop = min(t_stop, (j_ev * ev_every) * clock)
        h = min(h, h_max)
        last = False
        if t + h >= t_stop - tol_t:
            h = t_stop - t
            last = True
        if (h <= 1e-14 * max(1.0, abs(t)) and not last) or n_acc + n_rej >= max_steps:
            status = STEP_TOO_SMALL
            t_fail = t
            _copy(y, s_fail)
            break
        st, err = _stages(lp, t, h, work, P, off)
        if st != OK or not err <= 1e300:  # a stage left the domain: a smaller step
            n_rej += 1
            rejected = True
            h *= 0.25
            if h <= 1e-14 * max(1.0, abs(t)):
                status = st if st != OK else DIVERGED
                t_fail = t
                _copy(work[R_TMP, :ns] if st != OK else y1, s_fail)
                break
            continue
        fac11 = err**EXPO1
        if err > 1.0:  # rejected
            n_rej += 1
            rejected = True
            h = h / min(1.0 / FAC_MIN, fac11 / SAFE)
            continue
        fac = fac11 / facold**BETA
        fac = max(1.0 / FAC_MAX, min(1.0 / FAC_MIN, fac / SAFE))
        h_new = h / fac
        if rejected:
            h_new = min(h_new, h)
        rejected = False
        facold = max(err, 1e-4)
        n_acc += 1
        g7 = sig[lp[S_SIG_G]]
        theta, idx = 1.0, -1
        if hold:
            _dense_coefficients(lp, h, work)
            theta, idx = _locate(lp, t, h, work, P, off)
        t_new = t_stop if (last and idx < 0) else t + theta * h
        if idx >= 0:
            _dense(theta, work, y1, ns)
        if kr < n_rows and (kr * rec_every) * clock < t_new - tol_t:  # rows inside the step, from the dense output
            if not hold:
                _dense_coefficients(lp, h, work)
            while kr < n_rows and (kr * rec_every) * clock < t_new - tol_t:
                tr = (kr * rec_every) * clock
                _dense((tr - t) / h, work, yd, ns)
                if ctx[C_SLIDE] == 0.0:  # the signals only: nothing integrates this derivative
                    status = _eval(lp, tr, yd, fa, sig, _yes(work), _no(work), work, P, off, work[R_MODE, :ngw])
                else:  # on a sliding surface, Filippov's combination of both sides' signals
                    status = _rhs(lp, tr, yd, fa, sig, _yes(work), work, P, off)
                _record(lp, rec, kr, tr, yd, sig)
                kr += 1
            if status != OK:
                t_fail = rec[kr - 1, 0]
                _copy(yd, s_fail)
                break
        _copy(y1, y)
        t = t_new
        fresh = idx >= 0  # after an event the right-hand side changed: k1 is evaluated again below
        _copy(k7, k1)  # first same as last
        for i in range(ns):
            if not abs(y[i]) <= bound:
                status = DIVERGED
        if status != OK:
            t_fail = t
            _copy(y, s_fail)
            break
        if idx >= 0:  # a located event
            n_ev += 1
            guard = idx
            value = math.nan
            if idx < ng:
                kind, before, after, status = _cross(lp, t, idx, work, P, off, filippov)
                value = work[R_G, idx]  # _cross evaluated the guards at the located point
            else:  # logged under the surface's guard
                guard = int(ctx[C_SK])
                before, after = _leave(lp, idx, work, P, off)
                kind = EV_SLIDE_OUT
            n_log = _log(ev, n_log, t, guard, before, after, kind, value)
            if kind != EV_CROSSING or before != after:
                switches += 1
            if t - t_last_ev < CHATTER_DT * max(1.0, abs(t)):
                chatter += 1
            else:
                chatter = 0
            t_last_ev = t
            if status == OK and chatter >= CHATTER_COUNT:
                status = CHATTERING
            if status != OK:
                t_fail = t
                _copy(y, s_fail)
                break
        if last and idx < 0 and period > 0.0 and abs(t - (j_ev * ev_every) * clock) <= tol_t:  # a time event
            if measured_loop and measured:
                for i in range(nx):
                    xm[i] = y[bx + i] + noise[j_s, i]
                j_s += 1
                ctx[C_TC] = t
                if discrete:
                    phi_prev = phi_m
                    phi_m = _phi(lp, xm, P, off)
                    _update(lp, y, phi_prev, phi_m, period, P, off)
                ctx[C_SEES] = SEES_NEW_SAMPLE
            elif discrete:
                phi_new = _phi(lp, y[bx : bx + nx], P, off)
                _update(lp, y, phi_old, phi_new, period, P, off)
                phi_old = phi_new
            j_ev += 1
            fresh = True
        if hold:
            wrong = _rearm(lp, t, work, P, off)
            if wrong >= 0:  # a guard on the wrong side at the start of the step: an event here
                n_ev += 1
                kind, before, after, status = _cross(lp, t, wrong, work, P, off, filippov)
                n_log = _log(ev, n_log, t, wrong, before, after, EV_START if kind == EV_CROSSING else kind, work[R_G, wrong])
                if kind != EV_CROSSING or before != after:
                    switches += 1
                fresh = True
                if status != OK:
                    t_fail = t
                    _copy(y, s_fail)
                    break
        rec_now = kr < n_rows and abs((kr * rec_every) * clock - t) <= tol_t
        if fresh or rec_now:
            status = _rhs(lp, t, y, k1, sig, _yes(work), work, P, off)
            if status != OK:
                t_fail = t
                _copy(y, s_fail)
                break
            if ctx[C_SEES] == SEES_NEW_SAMPLE:
                ctx[C_UH] = sig[lp[S_SIG_U]]
                ctx[C_SEES] = SEES_HELD_SAMPLE
            g7 = sig[lp[S_SIG_G]]
        if rec_now:
            _record(lp, rec, kr, (kr * rec_every) * clock, y, sig)
            kr += 1
        ctx[C_GREF] = g7
        if not hold:  # regimes crossed inside steps: counted between accepted steps
            now = sig[lp[S_SIG_BRANCH]] if rec_now else _branch(lp, t, y, P, off)
            if now != branch:
                switches += 1
            branch = now
        h = h_new
    counts[0], counts[1], counts[2], counts[3] = int(ctx[C_NRHS]), n_acc, n_rej, n_ev
    return status, kr, switches, t_fail, n_log


# The fixed-step solvers: classical RK4 and explicit Euler, the method a run-time value.  The rows
# of their workspace (FIXED_WORK_ROWS of them): the state, k1..k4, the intermediate state, the
# signals, the right-hand side's workspace, the sample, and the guard signs that evaluate_held
# reads but, called with held = False, never uses.
RK4, EULER = 0, 1
FX_S, FX_TMP, FX_SIG, FX_WK, FX_XM, FX_MODE = 0, 5, 6, 7, 8, 9
FIXED_WORK_ROWS = 10


@njit(cache=True, _nrt=False, inline="always")
def _fixed_stage(lp, t, s, P, off, wk, ds, sig, full, xm, tc, sees, u_held, g_min, g_ref, mode):
    """One evaluation of the right-hand side; GAIN_SIGN_CHANGE when g's sign differs from g_ref's
    (the gain vanished in between, though never below g_min at an evaluation).  The regimes are the
    live comparisons (held = False, a run-time value: `g_min < 0.0`): the fixed steps step across
    the switches.  Every evaluation computes the derivative (`g_min >= 0.0`: a run-time True)."""
    status = _evaluate(lp, t, s, P, off, wk, ds, sig, full, g_min >= 0.0, xm, tc, sees, u_held, g_min, mode, g_min < 0.0)
    if status == OK and sig[lp[S_SIG_G]] * g_ref < 0.0:
        return GAIN_SIGN_CHANGE
    return status


@njit(cache=True, _nrt=False, nogil=True)  # threads of one process run loops side by side (studies)
def integrate_fixed(lp, s0, t0, dt, n_steps, rec_every, method, bound, g_min, P, off, rec, s_fail, work, sample_every,
                    noise):
    """Fixed-step integration (method RK4 or EULER) of the structure lp.

    sample_every = 0: the controller sees the true state continuously.  Otherwise it is a
    sampled-data controller: every sample_every steps it reads x + noise[j] (row j for the j-th
    sample), computes u and holds it; the observer's discrete update, if any, runs on the samples.

    Writes one row [t, s, signals] into rec every rec_every steps (the signals are computed on
    those steps only), counts changes of the disturbance's branch between consecutive steps, and
    stops at the first non-finite or out-of-bound state (DIVERGED), or at a vanishing control gain:
    |g| below g_min (SINGULAR_GAIN), or g changing sign from one evaluation to the next
    (GAIN_SIGN_CHANGE), leaving the offending state in s_fail.  Returns (status, rows written,
    switching events, time of the failure).
    """
    m = lp[S_NS]
    n = lp[S_NX]
    bx = lp[S_BX0]
    measured_loop = lp[S_MEASURED] != 0
    discrete = lp[S_DISCRETE] != 0
    s = work[FX_S, :m]
    k1 = work[1, :m]
    k2 = work[2, :m]
    k3 = work[3, :m]
    k4 = work[4, :m]
    tmp = work[FX_TMP, :m]
    sig = work[FX_SIG, : lp[S_NSIG] + n]
    wk = work[FX_WK, :]
    xm = work[FX_XM, :n]
    mode = work[FX_MODE, : max(lp[S_NGUARD], 1)]
    _copy(s0, s)
    measured = measured_loop and sample_every > 0
    signals_off = n_steps < 0  # run-time values, as the adaptive solver's _yes and _no
    sees = SEES_TRUE_STATE
    if measured_loop and sample_every != 0:
        sees = SEES_HELD_SAMPLE
    u_held = 0.0
    tc = t0
    j = 0
    phi_m = 0.0
    phi_old = 0.0
    n_rec = 0
    switches = 0
    branch = 0.0
    g_prev = 0.0
    status = OK
    t_fail = t0
    failed = s  # the state at which the loop stopped: s, or tmp at an intermediate stage
    for step in range(n_steps + 1):
        t = t0 + step * dt
        if measured:
            sees = SEES_HELD_SAMPLE
            if step % sample_every == 0:  # a new sample
                for i in range(n):
                    xm[i] = s[bx + i] + noise[j, i]
                j += 1
                tc = t
                if discrete:
                    phi_prev = phi_m
                    phi_m = _phi(lp, xm, P, off)
                    if step > 0:
                        _update(lp, s, phi_prev, phi_m, sample_every * dt, P, off)
                sees = SEES_NEW_SAMPLE
        record = step % rec_every == 0
        status = _fixed_stage(lp, t, s, P, off, wk, k1, sig, record, xm, tc, sees, u_held, g_min, g_prev, mode)
        g_prev = sig[lp[S_SIG_G]]
        if measured_loop and sees == SEES_NEW_SAMPLE:
            u_held = sig[lp[S_SIG_U]]
            sees = SEES_HELD_SAMPLE
        if status != OK:
            t_fail = t
            break
        now = sig[lp[S_SIG_BRANCH]]  # the regime at (t, s), as evaluate found it
        if step > 0 and now != branch:
            switches += 1
        branch = now
        if record:
            rec[n_rec, 0] = t
            for i in range(m):
                rec[n_rec, 1 + i] = s[i]
            for i in range(sig.size):
                rec[n_rec, 1 + m + i] = sig[i]
            n_rec += 1
        if step == n_steps:
            break
        if discrete and not measured:
            phi_old = _phi(lp, s[bx : bx + n], P, off)
        if method == RK4:
            h2 = 0.5 * dt
            for q in range(2, 5):  # stages 2, 3, 4: k_q from s + c k_(q-1)
                c = dt if q == 4 else h2
                k_prev = work[q - 1, :m]
                for i in range(m):
                    tmp[i] = s[i] + c * k_prev[i]
                status = _fixed_stage(lp, t + c, tmp, P, off, wk, work[q, :m], sig, signals_off, xm, tc, sees, u_held, g_min,
                                      g_prev, mode)
                if status != OK:
                    break
            if status != OK:
                t_fail = t
                failed = tmp
                break
            h6 = dt / 6.0
            for i in range(m):
                s[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        else:
            for i in range(m):
                s[i] += dt * k1[i]
        if discrete and not measured:  # the discrete update, from phi before and after the step
            _update(lp, s, phi_old, _phi(lp, s[bx : bx + n], P, off), dt, P, off)
        for i in range(m):
            if not abs(s[i]) <= bound:
                status = DIVERGED
                break
        if status != OK:
            t_fail = t + dt
            break
    if status != OK:
        _copy(failed, s_fail)
    return status, n_rec, switches, t_fail


# Batches: the runs of one structure that differ only in numbers (a study's chunk of runs reduced
# to their metrics), in one call that holds no interpreter lock however many runs it makes.  Each
# run is the single run's call of the solver, made through the solver's own address (so that
# nothing of the solver compiles again here), on the same inputs: its initial state and parameters
# (row k of S0 and of Ps), a workspace set to zero, counts set to zero, and the record and event
# log as the previous run of the same thread left them (a solver reads only what it wrote).  A run
# that completes with a record is reduced by `reduce`, a compiled function of REDUCE_TYPE given by
# its address (the caller's: fuzzydob.metrics.reduce_record), into row k of `out`; the others'
# rows are left as they were, and the caller runs them again alone for their messages.
_A1F, _A1I, _A2F = (types.Array(types.float64, 1, "C"), types.Array(types.int64, 1, "C"),
                    types.Array(types.float64, 2, "C"))
_I64, _F64, _B = types.int64, types.float64, types.boolean
#: integrate's one signature, as Python calls it (the batches call it through its address).
INTEGRATE_TYPE = types.Tuple((_I64, _I64, _I64, _F64, _I64))(
    _A1I, _A1F, _I64, _I64, _F64, _F64, _F64, _F64, _F64, _F64, _A1F, _A1I, _A2F, _A1F, _A2F, _F64, _I64, _A2F, _B, _B, _I64,
    _A2F, _A1I)
#: integrate_fixed's one signature, as Python calls it.
INTEGRATE_FIXED_TYPE = types.Tuple((_I64, _I64, _I64, _F64))(
    _A1I, _A1F, _F64, _F64, _I64, _I64, _I64, _F64, _F64, _A1F, _A1I, _A2F, _A1F, _A2F, _I64, _A2F)
#: A reduction of a record: (rec, columns, params, workspace, out).
REDUCE_TYPE = types.none(_A2F, _A1I, _A1F, _A1F, _A1F)
_integrate_at, _integrate_fixed_at, _reduce_at = map(_function_at, (INTEGRATE_TYPE, INTEGRATE_FIXED_TYPE, REDUCE_TYPE))


@njit(cache=True, _nrt=False, inline="always")
def _zeroed(work, counts):
    for i in range(work.shape[0]):
        for j in range(work.shape[1]):
            work[i, j] = 0.0
    for i in range(counts.size):
        counts[i] = 0


@njit(cache=True, _nrt=False, nogil=True)
def batch_adaptive(solver, reduce, lp, S0, n_steps, rec_every, rtol, atol, h_max, bound, g_min, Ps, off, rec, S_fail,
                   work, clock, sample_every, noise, events, filippov, max_steps, ev, counts, cols, params, red, out,
                   status, n_rec, switches, t_fail, t_last):
    """integrate (at address `solver`) for each row of S0 and Ps, the other arguments shared (see
    integrate; counts, S_fail and the samples' noise get one row per run: noise[k]), each completed
    run reduced (at address `reduce`, with `cols`, its row of `params` and the workspace `red`) into
    its row of `out`; each run's status, rows written, switches, failure time and last recorded time into
    `status`, `n_rec`, `switches`, `t_fail` and `t_last`."""
    f = _integrate_at(solver)
    g = _reduce_at(reduce)
    for k in range(S0.shape[0]):
        _zeroed(work, counts[k])
        st, rows, sw, tf, _ = f(lp, S0[k], n_steps, rec_every, rtol, atol, h_max, 0.0, bound, g_min, Ps[k], off, rec,
                                S_fail[k], work, clock, sample_every, noise[k], events, filippov, max_steps, ev, counts[k])
        status[k], n_rec[k], switches[k], t_fail[k] = st, rows, sw, tf
        if st == OK and rows > 0:
            t_last[k] = rec[rows - 1, 0]
            g(rec[:rows], cols, params[k], red, out[k])


@njit(cache=True, _nrt=False, nogil=True)
def batch_fixed(solver, reduce, lp, S0, dt, n_steps, rec_every, method, bound, g_min, Ps, off, rec, S_fail, work,
                sample_every, noise, counts, cols, params, red, out, status, n_rec, switches, t_fail, t_last):
    """integrate_fixed (at address `solver`) for each row of S0 and Ps, as batch_adaptive does
    integrate (`counts`, one row per run, is only set to zero: the fixed steps count nothing)."""
    f = _integrate_fixed_at(solver)
    g = _reduce_at(reduce)
    for k in range(S0.shape[0]):
        _zeroed(work, counts[k])
        st, rows, sw, tf = f(lp, S0[k], 0.0, dt, n_steps, rec_every, method, bound, g_min, Ps[k], off, rec, S_fail[k], work,
                             sample_every, noise[k])
        status[k], n_rec[k], switches[k], t_fail[k] = st, rows, sw, tf
        if st == OK and rows > 0:
            t_last[k] = rec[rows - 1, 0]
            g(rec[:rows], cols, params[k], red, out[k])
