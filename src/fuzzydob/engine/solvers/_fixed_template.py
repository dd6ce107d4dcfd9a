# Template of the fixed-step solvers (classical RK4 and explicit Euler, chosen at run time).
# fuzzydob.engine.codegen writes one copy per loop structure, replacing the marker line below by
# the import of that structure's generated right-hand side (evaluate, phi_sample,
# discrete_update and the constants of fuzzydob.layout).  It knows no equation of the paper: it
# steps, samples, records and stops.  Like the right-hand side it allocates nothing (_nrt=False):
# the caller provides the record, the failure state and the workspace.
from numba import njit

# @@RHS@@

RK4 = 0
EULER = 1
WORK_ROWS = 9


def work_shape(wk_len):
    """Shape of the workspace `integrate` needs (rows: s, k1..k4, tmp, sig, wk, sampled x)."""
    return (WORK_ROWS, max(N_S, N_SIG + N_x, wk_len))


@njit(cache=True, _nrt=False, inline="always")
def _stage(t, s, P, off, wk, ds, sig, full, xm, tc, sees, u_held, g_min, g_ref):
    """One evaluation of the right-hand side; GAIN_SIGN_CHANGE when g's sign differs from g_ref's
    (the gain vanished in between, though never below g_min at an evaluation).  The regimes are
    the live comparisons: no held mode (None prunes its code at compile time; `g_min < 0.0` is a
    run-time False, as a literal would compile one more variant), the fixed steps step across
    the switches.  Every evaluation computes the derivative (`g_min >= 0.0`: a run-time True)."""
    status = evaluate(t, s, P, off, wk, ds, sig, full, g_min >= 0.0, xm, tc, sees, u_held, g_min, None, g_min < 0.0)
    if status == OK and sig[SIG_g] * g_ref < 0.0:
        return GAIN_SIGN_CHANGE
    return status


@njit(cache=True, _nrt=False, nogil=True)  # threads of one process run loops side by side (studies)
def integrate(s0, t0, dt, n_steps, rec_every, method, bound, g_min, P, off, rec, s_fail, work, sample_every, noise):
    """Fixed-step integration (method RK4 or EULER).

    sample_every = 0: the controller sees the true state continuously.  Otherwise it is a
    sampled-data controller: every sample_every steps it reads x + noise[j] (row j for the
    j-th sample), computes u and holds it; the observer's discrete update, if any, runs on the
    samples.

    Writes one row [t, s, signals] into rec every rec_every steps (the signals are computed on
    those steps only), counts changes of the disturbance's branch between consecutive steps, and stops at the first non-finite or
    out-of-bound state (DIVERGED), or at a vanishing control gain: |g| below g_min
    (SINGULAR_GAIN), or g changing sign from one evaluation to the next (GAIN_SIGN_CHANGE), leaving
    the offending state in s_fail.  Returns (status, rows written, switching events, time of the failure).
    """
    m = N_S
    n = N_x
    s = work[0, :m]
    k1 = work[1, :m]
    k2 = work[2, :m]
    k3 = work[3, :m]
    k4 = work[4, :m]
    tmp = work[5, :m]
    sig = work[6, : N_SIG + n]
    wk = work[7, :]
    xm = work[8, :n]
    for i in range(m):
        s[i] = s0[i]
    measured = MEASURED and sample_every > 0
    # run-time values: a literal True, False or 0 passed to evaluate would compile one more
    # variant of it (numba specialises on literal arguments)
    signals_off = n_steps < 0
    sees = SEES_TRUE_STATE
    if MEASURED and sample_every != 0:
        sees = SEES_HELD_SAMPLE
    u_held = 0.0
    tc = t0
    j = 0
    phi_m = 0.0
    n_rec = 0
    switches = 0
    branch = 0.0
    g_prev = 0.0
    status = OK
    t_fail = t0
    failed = s  # the state at which the loop stopped: s, or tmp at an intermediate stage
    for step in range(n_steps + 1):
        t = t0 + step * dt
        if MEASURED and measured:  # the constant first: the block goes for a continuous loop
            sees = SEES_HELD_SAMPLE
            if step % sample_every == 0:  # a new sample
                for i in range(n):
                    xm[i] = s[B_x[0] + i] + noise[j, i]
                j += 1
                tc = t
                if DISCRETE:
                    phi_prev = phi_m
                    phi_m = phi_sample(xm, P, off)
                    if step > 0:
                        discrete_update(s, phi_prev, phi_m, sample_every * dt, P, off)
                sees = SEES_NEW_SAMPLE
        record = step % rec_every == 0
        status = _stage(t, s, P, off, wk, k1, sig, record, xm, tc, sees, u_held, g_min, g_prev)
        g_prev = sig[SIG_g]
        if MEASURED and sees == SEES_NEW_SAMPLE:
            u_held = sig[SIG_u]
            sees = SEES_HELD_SAMPLE
        if status != OK:
            t_fail = t
            break
        now = sig[SIG_branch]  # the regime at (t, s), as evaluate found it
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
        if DISCRETE and not measured:
            phi_old = phi_sample(s[B_x[0] : B_x[1]], P, off)
        if method == RK4:
            h2 = 0.5 * dt
            # stages 2, 3, 4 (k_q from s + c k_(q-1)) at one call site: evaluate is inlined once
            # for them instead of three times, 0.3 s less to compile for 3.5% more run time
            for q in range(2, 5):
                c = dt if q == 4 else h2
                k_prev = work[q - 1, :m]
                for i in range(m):
                    tmp[i] = s[i] + c * k_prev[i]
                status = _stage(t + c, tmp, P, off, wk, work[q, :m], sig, signals_off, xm, tc, sees, u_held, g_min, g_prev)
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
        if DISCRETE and not measured:  # the discrete update, from phi before and after the step
            discrete_update(s, phi_old, phi_sample(s[B_x[0] : B_x[1]], P, off), dt, P, off)
        for i in range(m):
            if not abs(s[i]) <= bound:
                status = DIVERGED
                break
        if status != OK:
            t_fail = t + dt
            break
    if status != OK:
        for i in range(m):
            s_fail[i] = failed[i]
    return status, n_rec, switches, t_fail
