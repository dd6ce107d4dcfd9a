# Template of the adaptive solver: Dormand and Prince's embedded Runge-Kutta 5(4) pair with its
# continuous extension of order 4, Hairer's stabilised (PI) step-size control and automatic initial
# step (Hairer, Norsett and Wanner, Solving Ordinary Differential Equations I, 2nd ed., II.4-II.6
# and the code DOPRI5), and event location on the loop's guards (its components' switches and kinks).
# fuzzydob.engine.codegen writes one copy per loop structure, replacing the marker line below by
# the import of that structure's generated right-hand side, whose `evaluate_held` (the variant of
# evaluate for the guards' signs) it calls.  Like the fixed-step template it knows
# no equation of the paper and allocates nothing (_nrt=False).  Only `integrate` is called from
# Python: the other compiled functions have no Python wrappers (no_cpython_wrapper,
# no_cfunc_wrapper), which saved 1 s of the structure's 26 s compile.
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

from numba import njit

# @@RHS@@

# rows of the workspace
R_Y, R_Y1, R_K1, R_K2, R_K3, R_K4, R_K5, R_K6, R_K7, R_TMP = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
R_RC1, R_RC2, R_RC3, R_RC4, R_RC5 = 10, 11, 12, 13, 14
R_SIG, R_WK, R_XM, R_MODE, R_MODEB, R_FB, R_SIGB, R_G, R_G2 = 15, 16, 17, 18, 19, 20, 21, 22, 23
R_YD, R_YE, R_FA, R_SIGA, R_VA, R_VB, R_VC, R_ARMED, R_TWIN, R_CTX = 24, 25, 26, 27, 28, 29, 30, 31, 32, 33
WORK_ROWS = 34
# the scalars of the run, in the row R_CTX
C_TC, C_UH, C_GMIN, C_GREF, C_SEES, C_HELD, C_SLIDE, C_SK, C_GDA, C_GDB, C_ALPHA, C_RTOL, C_ATOL, C_NRHS, C_V0 = range(15)
N_CTX = 15
N_GW = max(N_GUARD, 1)  # the guard rows are never empty slices
N_VAL = N_GUARD + 2  # event values: the guards, then the two exit conditions of a sliding segment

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


def work_shape(wk_len):
    """Shape of the workspace `integrate` needs."""
    return (WORK_ROWS, max(N_S, N_SIG + N_x, wk_len, N_VAL, N_CTX))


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
def _eval(t, y, out, sig, full, deriv, work, P, off, mode):
    """The right-hand side with the guard signs `mode`; GAIN_SIGN_CHANGE when g's sign differs
    from the one at the step's start.  No argument of these calls is ever a literal (numba would
    compile one variant of evaluate_held per literal value): `full` and `deriv` come from _yes()/_no()."""
    ctx = work[R_CTX]
    ctx[C_NRHS] += 1.0  # every evaluation counts: stages, both sides of a sliding surface, records, events
    status = evaluate_held(t, y, P, off, work[R_WK], out, sig, full, deriv, work[R_XM, :N_x], ctx[C_TC], int(ctx[C_SEES]),
                      ctx[C_UH], ctx[C_GMIN], mode, ctx[C_HELD] > 0.0)
    if status == OK and sig[SIG_g] * ctx[C_GREF] < 0.0:
        return GAIN_SIGN_CHANGE
    return status


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _gdot(t, y, f, k, work, P, off):
    """The time derivative of guard k along the flow f at (t, y): a central difference."""
    nf = 0.0
    ny = 0.0
    for i in range(N_S):
        nf = max(nf, abs(f[i]))
        ny = max(ny, abs(y[i]))
    dl = 1e-7 * (1.0 + abs(t))
    if nf > 0.0:
        dl = min(dl, 1e-7 * (1.0 + ny) / nf)
    ye = work[R_YE, :N_S]
    g = work[R_G2, :N_GW]
    for i in range(N_S):
        ye[i] = y[i] + dl * f[i]
    guards(t + dl, ye, P, off, g)
    gp = g[k]
    for i in range(N_S):
        ye[i] = y[i] - dl * f[i]
    guards(t - dl, ye, P, off, g)
    return (gp - g[k]) / (2.0 * dl)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _rhs(t, y, out, sig, full, work, P, off):
    """What the solver integrates: the right-hand side in the held mode or, on a sliding surface,
    Filippov's convex combination of the two sides."""
    status = _eval(t, y, out, sig, full, _yes(work), work, P, off, work[R_MODE, :N_GW])
    ctx = work[R_CTX]
    if status != OK or ctx[C_SLIDE] == 0.0:
        return status
    fb = work[R_FB, :N_S]
    sb = work[R_SIGB, : N_SIG + N_x]
    status = _eval(t, y, fb, sb, full, _yes(work), work, P, off, work[R_MODEB, :N_GW])
    if status != OK:
        return status
    k = int(ctx[C_SK])
    ga = _gdot(t, y, out, k, work, P, off)
    gb = _gdot(t, y, fb, k, work, P, off)
    ctx[C_GDA] = ga
    ctx[C_GDB] = gb
    a = gb / (gb - ga) if gb != ga else 0.5  # not clamped to [0, 1]: the field stays smooth up to the exit
    ctx[C_ALPHA] = a
    for i in range(N_S):
        out[i] = a * out[i] + (1.0 - a) * fb[i]
    if full:
        for i in range(N_SIG + N_x):
            sig[i] = a * sig[i] + (1.0 - a) * sb[i]
    return OK


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _stages(t, h, work, P, off):
    """One Dormand-Prince step of size h from (t, y): y1, k2..k7 and the error's norm."""
    y, y1, tmp, sig = work[R_Y, :N_S], work[R_Y1, :N_S], work[R_TMP, :N_S], work[R_SIG, : N_SIG + N_x]
    k1, k2, k3, k4 = work[R_K1, :N_S], work[R_K2, :N_S], work[R_K3, :N_S], work[R_K4, :N_S]
    k5, k6, k7 = work[R_K5, :N_S], work[R_K6, :N_S], work[R_K7, :N_S]
    for i in range(N_S):
        tmp[i] = y[i] + h * A21 * k1[i]
    status = _rhs(t + C2 * h, tmp, k2, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(N_S):
        tmp[i] = y[i] + h * (A31 * k1[i] + A32 * k2[i])
    status = _rhs(t + C3 * h, tmp, k3, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(N_S):
        tmp[i] = y[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i])
    status = _rhs(t + C4 * h, tmp, k4, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(N_S):
        tmp[i] = y[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i])
    status = _rhs(t + C5 * h, tmp, k5, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(N_S):
        tmp[i] = y[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i])
    status = _rhs(t + h, tmp, k6, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    for i in range(N_S):
        y1[i] = y[i] + h * (A71 * k1[i] + A73 * k3[i] + A74 * k4[i] + A75 * k5[i] + A76 * k6[i])
    status = _rhs(t + h, y1, k7, sig, _no(work), work, P, off)
    if status != OK:
        return status, 0.0
    ctx = work[R_CTX]
    err = 0.0
    for i in range(N_S):
        sk = ctx[C_ATOL] + ctx[C_RTOL] * max(abs(y[i]), abs(y1[i]))
        e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]) / sk
        err += e * e
    return OK, math.sqrt(err / N_S)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _dense_coefficients(h, work):
    """The continuous extension's coefficients (DOPRI5's CONTD5) of the accepted step."""
    y, y1 = work[R_Y, :N_S], work[R_Y1, :N_S]
    k1, k3, k4, k5, k6, k7 = (work[R_K1, :N_S], work[R_K3, :N_S], work[R_K4, :N_S], work[R_K5, :N_S],
                              work[R_K6, :N_S], work[R_K7, :N_S])
    for i in range(N_S):
        ydiff = y1[i] - y[i]
        bspl = h * k1[i] - ydiff
        work[R_RC1, i] = y[i]
        work[R_RC2, i] = ydiff
        work[R_RC3, i] = bspl
        work[R_RC4, i] = ydiff - h * k7[i] - bspl
        work[R_RC5, i] = h * (D1 * k1[i] + D3 * k3[i] + D4 * k4[i] + D5 * k5[i] + D6 * k6[i] + D7 * k7[i])


@njit(cache=True, _nrt=False, inline="always")
def _dense(theta, work, out, m=N_S):
    """The state at t + theta h on the accepted step (order 4): its first m components."""
    th1 = 1.0 - theta
    for i in range(m):
        out[i] = work[R_RC1, i] + theta * (work[R_RC2, i] + th1 * (
            work[R_RC3, i] + theta * (work[R_RC4, i] + th1 * work[R_RC5, i])))


@njit(cache=True, _nrt=False, inline="always")
def _signed(g, work, out):
    """The event values of the guard values g off a sliding segment: g_k mode_k for each armed
    guard (an event when one turns negative), 1 for the others and for the two exit conditions."""
    for k in range(N_GUARD):
        on = work[R_ARMED, k] > 0.0 and work[R_TWIN, k] == 0.0
        out[k] = g[k] * work[R_MODE, k] if on else 1.0
    out[N_GUARD] = 1.0
    out[N_GUARD + 1] = 1.0


@njit(cache=True, _nrt=False, inline="always")
def _values(t, theta, h, work, P, off, out):
    """The event values at t + theta h on the dense output: g_k mode_k for each armed guard (an
    event when one turns negative) and, on a sliding surface, whether each side still points into
    it."""
    yd = work[R_YD, :N_S]
    ctx = work[R_CTX]
    # the guards read x and eta only, the first blocks (and x_hat, the last, for a state observer's);
    # a sliding segment's exit checks need all
    _dense(theta, work, yd, N_S if ctx[C_SLIDE] != 0.0 or N_GUARD_S > 0 else B_eta[1])
    tt = t + theta * h
    g = work[R_G, :N_GW]
    guards(tt, yd, P, off, g)
    _signed(g, work, out)
    if ctx[C_SLIDE] != 0.0:
        _rhs(tt, yd, work[R_FA, :N_S], work[R_SIGA, : N_SIG + N_x], _no(work), work, P, off)
        s_a = work[R_MODE, int(ctx[C_SK])]
        out[N_GUARD] = -ctx[C_GDA] * s_a  # side A pushes into the surface
        out[N_GUARD + 1] = ctx[C_GDB] * s_a  # side B pushes into the surface


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _bracket(t, h, i, a, b, fa, fb, work, P, off):
    """The right end of a bracket of width <= T_TOL around the root of value i in [a, b]
    (Illinois' modified regula falsi, with bisection when it stalls)."""
    tol = T_TOL * max(1.0, abs(t)) / h
    v = work[R_VC, :N_VAL]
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
        _values(t, c, h, work, P, off, v)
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
def _locate(t, h, work, P, off):
    """The earliest event on the accepted step: (theta, value index), or (1, -1) when none."""
    va, vb = work[R_VA, :N_VAL], work[R_VB, :N_VAL]
    if work[R_CTX, C_V0] == 0.0:  # else _rearm left the values at the step's start in va
        _values(t, 0.0, h, work, P, off, va)
    work[R_CTX, C_V0] = 0.0
    th_a = 0.0
    for c in range(1, N_CHECK + 1):
        th_b = c / N_CHECK
        _values(t, th_b, h, work, P, off, vb)
        best, idx = 2.0, -1
        for i in range(N_VAL):
            if va[i] >= 0.0 and vb[i] < 0.0:
                th = _bracket(t, h, i, th_a, th_b, va[i], vb[i], work, P, off)
                if th < best:
                    best, idx = th, i
        if idx >= 0:
            return best, idx
        _copy(vb, va)
        th_a = th_b
    return 1.0, -1


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _log(ev, n_log, t, k, before, after, kind):
    if n_log < ev.shape[0]:
        ev[n_log, 0] = t
        ev[n_log, 1] = k
        ev[n_log, 2] = before
        ev[n_log, 3] = after
        ev[n_log, 4] = kind
    return n_log + 1


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _initial_mode(t, work, P, off):
    """The guards' signs at the start; a guard at exactly zero takes the side the flow moves to."""
    y = work[R_Y, :N_S]
    g = work[R_G, :N_GW]
    guards(t, y, P, off, g)
    for k in range(N_GUARD):
        work[R_MODE, k] = 1.0 if g[k] >= 0.0 else -1.0
        work[R_ARMED, k] = 1.0
        work[R_TWIN, k] = 0.0
    held = work[R_CTX, C_HELD]
    work[R_CTX, C_HELD] = 0.0  # the live regimes, to see where the flow goes
    f = work[R_FA, :N_S]
    status = _eval(t, y, f, work[R_SIGA, : N_SIG + N_x], _no(work), _yes(work), work, P, off, work[R_MODE, :N_GW])
    work[R_CTX, C_HELD] = held
    for k in range(N_GUARD):
        if g[k] == 0.0 and status == OK:
            work[R_MODE, k] = 1.0 if _gdot(t, y, f, k, work, P, off) >= 0.0 else -1.0


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _cross(t, idx, work, P, off, filippov):
    """At a located crossing of guard idx: flip every armed guard that crossed, or enter a sliding
    segment.  Returns (event kind, regime before, regime after, status)."""
    y = work[R_Y, :N_S]
    ctx = work[R_CTX]
    g = work[R_G, :N_GW]
    guards(t, y, P, off, g)
    mode, modeb = work[R_MODE, :N_GW], work[R_MODEB, :N_GW]
    before = regime_of(mode, P, off)
    sliding = ctx[C_SLIDE] != 0.0
    flips = work[R_VC, :N_GW]
    for k in range(N_GUARD):
        crossed = k == idx or (work[R_ARMED, k] > 0.0 and work[R_TWIN, k] == 0.0 and g[k] * mode[k] < 0.0)
        flips[k] = 1.0 if crossed else 0.0
    if sliding:  # another surface crossed on a sliding segment: both sides change
        for k in range(N_GUARD):
            if flips[k] > 0.0:
                mode[k] = -mode[k]
                modeb[k] = -modeb[k]
        return EV_CROSSING, before, regime_of(mode, P, off), OK
    for k in range(N_GUARD):
        modeb[k] = -mode[k] if flips[k] > 0.0 else mode[k]
    after = regime_of(modeb, P, off)
    fa, sa = work[R_FA, :N_S], work[R_SIGA, : N_SIG + N_x]
    fb, sb = work[R_FB, :N_S], work[R_SIGB, : N_SIG + N_x]
    status = _eval(t, y, fa, sa, _no(work), _yes(work), work, P, off, work[R_MODE, :N_GW])
    if status == OK:
        status = _eval(t, y, fb, sb, _no(work), _yes(work), work, P, off, work[R_MODEB, :N_GW])
    if status != OK:
        return EV_CROSSING, before, after, status
    s_a = mode[idx]
    into_a = _gdot(t, y, fa, idx, work, P, off) * s_a < 0.0
    into_b = _gdot(t, y, fb, idx, work, P, off) * s_a > 0.0
    if into_a and into_b:  # both sides push into the surface: sliding
        if not filippov:
            return EV_SLIDE_IN, before, after, CHATTERING
        ctx[C_SLIDE] = 1.0
        ctx[C_SK] = idx
        for k in range(N_GUARD):
            work[R_TWIN, k] = flips[k]
        return EV_SLIDE_IN, before, after, OK
    _copy(modeb, mode)
    return EV_CROSSING, before, after, OK


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _leave(idx, work, P, off):
    """The end of a sliding segment: onto side A (idx = N_GUARD) or B.  The surface's guards wait
    until the trajectory has left it before they are watched again."""
    ctx = work[R_CTX]
    mode, modeb = work[R_MODE, :N_GW], work[R_MODEB, :N_GW]
    before = regime_of(mode, P, off)
    if idx == N_GUARD + 1:
        _copy(modeb, mode)
    ctx[C_SLIDE] = 0.0
    for k in range(N_GUARD):
        if work[R_TWIN, k] > 0.0:
            work[R_ARMED, k] = 0.0
        work[R_TWIN, k] = 0.0
    return before, regime_of(mode, P, off)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _rearm(t, work, P, off):
    """Watch again the guards that have left their surface (after a sliding segment), and
    report a guard found on the wrong side at the start of a step (an event at the start).
    When nothing changes, the values are those _locate would compute at the next step's start
    (its dense output at theta = 0 is y itself): they are left in R_VA for it (C_V0)."""
    y = work[R_Y, :N_S]
    g = work[R_G, :N_GW]
    guards(t, y, P, off, g)
    ny = 0.0
    for i in range(N_S):
        ny = max(ny, abs(y[i]))
    wrong = -1
    for k in range(N_GUARD):
        v = g[k] * work[R_MODE, k]
        if work[R_ARMED, k] == 0.0:
            if v > 1e-10 * (1.0 + ny):
                work[R_ARMED, k] = 1.0
        elif work[R_TWIN, k] == 0.0 and v < 0.0 and wrong < 0:
            wrong = k
    if wrong < 0 and work[R_CTX, C_SLIDE] == 0.0:
        _signed(g, work, work[R_VA, :N_VAL])
        work[R_CTX, C_V0] = 1.0
    return wrong


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _hinit(t, h_max, work, P, off):
    """Hairer's initial step (DOPRI5's HINIT): from the sizes of f and of its change."""
    y, f0, tmp, f1 = work[R_Y, :N_S], work[R_K1, :N_S], work[R_TMP, :N_S], work[R_FA, :N_S]
    ctx = work[R_CTX]
    dnf = 0.0
    dny = 0.0
    for i in range(N_S):
        sk = ctx[C_ATOL] + ctx[C_RTOL] * abs(y[i])
        dnf += (f0[i] / sk) ** 2
        dny += (y[i] / sk) ** 2
    h = 1e-6 if (dnf <= 1e-10 or dny <= 1e-10) else 0.01 * math.sqrt(dny / dnf)
    h = min(h, h_max)
    for i in range(N_S):
        tmp[i] = y[i] + h * f0[i]
    status = _rhs(t + h, tmp, f1, work[R_SIGA, : N_SIG + N_x], _no(work), work, P, off)
    if status != OK:
        return 0.01 * h
    der2 = 0.0
    for i in range(N_S):
        sk = ctx[C_ATOL] + ctx[C_RTOL] * abs(y[i])
        der2 += ((f1[i] - f0[i]) / sk) ** 2
    der2 = math.sqrt(der2) / h
    der12 = max(abs(der2), math.sqrt(dnf))
    h1 = max(1e-6, h * 1e-3) if der12 <= 1e-15 else (0.01 / der12) ** 0.2
    return min(100.0 * h, h1, h_max)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _record(rec, row, t, y, sig):
    rec[row, 0] = t
    for i in range(N_S):
        rec[row, 1 + i] = y[i]
    for i in range(N_SIG + N_x):
        rec[row, 1 + N_S + i] = sig[i]


@njit(cache=True, _nrt=False, nogil=True)  # threads of one process run loops side by side (studies)
def integrate(s0, n_steps, rec_every, rtol, atol, h_max, h0, bound, g_min, P, off, rec, s_fail, work,
              clock, sample_every, noise, events, filippov, max_steps, ev, counts):
    """Adaptive integration from t = 0 to t_final = n_steps clock, recording the rows at
    k rec_every clock from the dense output (the times of the fixed-step solvers' rows).

    clock: the period of the differentiator's discrete update (and the unit of sample_every).
    sample_every = 0: the controller sees the true state; otherwise it samples x + noise[j]
    every sample_every clock periods and holds u.  events: hold the regimes and locate the guards'
    crossings (logged into ev: t, guard, regime before, regime after, kind); filippov: slide on an
    attracting surface (else stop there, CHATTERING).  More than max_steps steps (accepted and
    rejected) stop the run: STEP_TOO_SMALL.  counts gets [n_rhs, n_steps, n_rejected, n_events].
    Returns (status, rows written, regime switches, time of the failure, events logged).
    """
    y, y1, k1, k7 = work[R_Y, :N_S], work[R_Y1, :N_S], work[R_K1, :N_S], work[R_K7, :N_S]
    sig, xm, fa = work[R_SIG, : N_SIG + N_x], work[R_XM, :N_x], work[R_FA, :N_S]
    yd = work[R_YD, :N_S]
    ctx = work[R_CTX]
    _copy(s0, y)
    t = 0.0
    measured = MEASURED and sample_every > 0
    ev_every = sample_every if measured else (1 if DISCRETE else 0)  # clock periods between time events
    period = ev_every * clock
    t_final = n_steps * clock
    n_rows = n_steps // rec_every + 1
    rec_dt = rec_every * clock
    hold = events and N_GUARD > 0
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
    for k in range(N_GW):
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
    if MEASURED and measured:  # the first sample (the constant first: numba drops the block for a continuous loop)
        for i in range(N_x):
            xm[i] = y[B_x[0] + i] + noise[0, i]
        j_s = 1
        if DISCRETE:
            phi_m = phi_sample(xm, P, off)
        ctx[C_SEES] = SEES_NEW_SAMPLE
    if DISCRETE and not measured:
        phi_old = phi_sample(y[B_x[0] : B_x[1]], P, off)
    if hold:
        _initial_mode(t, work, P, off)
    status = _rhs(t, y, k1, sig, _yes(work), work, P, off)
    if status != OK:
        _copy(y, s_fail)
        counts[0], counts[1], counts[2], counts[3] = int(ctx[C_NRHS]), n_acc, n_rej, n_ev
        return status, 0, 0, t, n_log
    if ctx[C_SEES] == SEES_NEW_SAMPLE:
        ctx[C_UH] = sig[SIG_u]
        ctx[C_SEES] = SEES_HELD_SAMPLE
    ctx[C_GREF] = sig[SIG_g]
    branch = sig[SIG_branch]
    _record(rec, 0, t, y, sig)
    kr = 1
    j_ev = 1
    h = h0 if h0 > 0.0 else _hinit(t, h_max, work, P, off)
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
        st, err = _stages(t, h, work, P, off)
        if st != OK or not err <= 1e300:  # a stage left the domain: a smaller step
            n_rej += 1
            rejected = True
            h *= 0.25
            if h <= 1e-14 * max(1.0, abs(t)):
                status = st if st != OK else DIVERGED
                t_fail = t
                _copy(work[R_TMP, :N_S] if st != OK else y1, s_fail)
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
        g7 = sig[SIG_g]
        theta, idx = 1.0, -1
        if hold:
            _dense_coefficients(h, work)
            theta, idx = _locate(t, h, work, P, off)
        t_new = t_stop if (last and idx < 0) else t + theta * h
        if idx >= 0:
            _dense(theta, work, y1)
        if kr < n_rows and (kr * rec_every) * clock < t_new - tol_t:  # rows inside the step, from the dense output
            if not hold:
                _dense_coefficients(h, work)
            while kr < n_rows and (kr * rec_every) * clock < t_new - tol_t:
                tr = (kr * rec_every) * clock
                _dense((tr - t) / h, work, yd)
                if ctx[C_SLIDE] == 0.0:  # the signals only: nothing integrates this derivative
                    status = _eval(tr, yd, fa, sig, _yes(work), _no(work), work, P, off, work[R_MODE, :N_GW])
                else:  # on a sliding surface, Filippov's combination of both sides' signals
                    status = _rhs(tr, yd, fa, sig, _yes(work), work, P, off)
                _record(rec, kr, tr, yd, sig)
                kr += 1
            if status != OK:
                t_fail = rec[kr - 1, 0]
                _copy(yd, s_fail)
                break
        _copy(y1, y)
        t = t_new
        fresh = idx >= 0  # after an event the right-hand side changed: k1 is evaluated again below
        _copy(k7, k1)  # first same as last
        for i in range(N_S):
            if not abs(y[i]) <= bound:
                status = DIVERGED
        if status != OK:
            t_fail = t
            _copy(y, s_fail)
            break
        if idx >= 0:  # a located event
            n_ev += 1
            guard = idx
            if idx < N_GUARD:
                kind, before, after, status = _cross(t, idx, work, P, off, filippov)
            else:  # logged under the surface's guard
                guard = int(ctx[C_SK])
                before, after = _leave(idx, work, P, off)
                kind = EV_SLIDE_OUT
            n_log = _log(ev, n_log, t, guard, before, after, kind)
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
            if MEASURED and measured:
                for i in range(N_x):
                    xm[i] = y[B_x[0] + i] + noise[j_s, i]
                j_s += 1
                ctx[C_TC] = t
                if DISCRETE:
                    phi_prev = phi_m
                    phi_m = phi_sample(xm, P, off)
                    discrete_update(y, phi_prev, phi_m, period, P, off)
                ctx[C_SEES] = SEES_NEW_SAMPLE
            elif DISCRETE:
                phi_new = phi_sample(y[B_x[0] : B_x[1]], P, off)
                discrete_update(y, phi_old, phi_new, period, P, off)
                phi_old = phi_new
            j_ev += 1
            fresh = True
        if hold:
            wrong = _rearm(t, work, P, off)
            if wrong >= 0:  # a guard on the wrong side at the start of the step: an event here
                n_ev += 1
                kind, before, after, status = _cross(t, wrong, work, P, off, filippov)
                n_log = _log(ev, n_log, t, wrong, before, after, EV_START if kind == EV_CROSSING else kind)
                if kind != EV_CROSSING or before != after:
                    switches += 1
                fresh = True
                if status != OK:
                    t_fail = t
                    _copy(y, s_fail)
                    break
        rec_now = kr < n_rows and abs((kr * rec_every) * clock - t) <= tol_t
        if fresh or rec_now:
            status = _rhs(t, y, k1, sig, _yes(work), work, P, off)
            if status != OK:
                t_fail = t
                _copy(y, s_fail)
                break
            if ctx[C_SEES] == SEES_NEW_SAMPLE:
                ctx[C_UH] = sig[SIG_u]
                ctx[C_SEES] = SEES_HELD_SAMPLE
            g7 = sig[SIG_g]
        if rec_now:
            _record(rec, kr, (kr * rec_every) * clock, y, sig)
            kr += 1
        ctx[C_GREF] = g7
        if not hold:  # regimes crossed inside steps: counted between accepted steps
            now = sig[SIG_branch] if rec_now else branch_at(t, y, P, off)
            if now != branch:
                switches += 1
            branch = now
        h = h_new
    counts[0], counts[1], counts[2], counts[3] = int(ctx[C_NRHS]), n_acc, n_rej, n_ev
    return status, kr, switches, t_fail, n_log
