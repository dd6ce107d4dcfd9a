# Template of a sampled-data controller's step (fuzzydob.discrete): what the control side of a
# closed loop computes at each sample and between samples, without the plant.  fuzzydob.engine.codegen
# writes one copy per loop structure, replacing the marker line below by the import of that
# structure's generated right-hand side.  It repeats the fixed-step solvers' arithmetic operation
# for operation (_solvers.py's integrate_fixed), and calls the variant of the right-hand side they
# call, evaluate_held with held false (the live comparisons), so that a structure compiles one
# variant for both: driven by the samples a fixed-step run takes, it computes the same controller
# states and the same u, bit for bit.
#
# Between samples the controller sees the held sample (SEES_HELD_SAMPLE): its states (W_hat, the
# disturbance observer's z, a state observer's x_hat) read the sample, never the plant's state, so
# they advance alone.  The first stage of a sample period is the evaluation that computed u at the
# sample (the fixed-step solvers use it so too: u_held is that u, so the held evaluation would give
# the same numbers); it stays in k1 from one call to the next.  The plant's blocks of `s` are computed along (the right-hand side is one
# function) and set back by the caller at each sample; nothing the controller computes reads them.
from numba import njit

# @@RHS@@

RK4 = 0
EULER = 1
WORK_ROWS = 9
N_GW = max(N_GUARD, 1)


def work_shape(wk_len):
    """Shape of the workspace `step` needs (rows: k1..k4, tmp, sig, wk, the sample, the guard
    signs that evaluate_held reads but, with held false, never uses)."""
    return (WORK_ROWS, max(N_S, N_SIG + N_x, wk_len, N_GW))


@njit(cache=True, _nrt=False, inline="always")
def _stage(t, s, P, off, wk, ds, sig, full, xm, tc, sees, u_held, g_min, mode):
    """One evaluation of the right-hand side, as the fixed-step solvers make it (held = False, a
    run-time value: `g_min < 0.0`)."""
    return evaluate_held(t, s, P, off, wk, ds, sig, full, g_min >= 0.0, xm, tc, sees, u_held, g_min, mode, g_min < 0.0)


@njit(cache=True, _nrt=False, nogil=True)
def step(s, y, k, t0, dt, n_sub, method, g_min, P, off, work, held, ref_new, ref_slot):
    """The controller's k-th sample, at ``t = t0 + k n_sub dt``: first its states advance over the
    previous sample period (``k > 0``: ``n_sub`` steps of ``dt`` with ``method``, over the held
    sample), then it takes the sample ``y`` (its discrete update, if any) and computes u from it.

    ``held = [t of the held sample, u_held, phi of the held sample]``, kept between calls.
    ``ref_slot >= 0``: the parameters of slot ``ref_slot`` (a held reference's values) become
    ``ref_new`` at the sample, after the advance, which the previous values held.
    Returns ``(status, u)``; the signals of the sample are in ``work[5]``.
    """
    m = N_S
    n = N_x
    k1 = work[0, :m]
    k2 = work[1, :m]
    k3 = work[2, :m]
    k4 = work[3, :m]
    tmp = work[4, :m]
    sig = work[5, : N_SIG + n]
    wk = work[6, :]
    xm = work[7, :n]
    mode = work[8, :N_GW]
    status = OK
    signals_off = n_sub < 0  # a run-time False, as in the fixed-step solvers
    # and what the controller sees, as run-time values too: a literal code passed to evaluate_held
    # would compile a variant of it for each (the solvers' entry passes an int64)
    sees_held = SEES_HELD_SAMPLE if n_sub >= 0 else SEES_NEW_SAMPLE
    sees_new = SEES_NEW_SAMPLE if n_sub >= 0 else SEES_HELD_SAMPLE
    tc = held[0]
    u_held = held[1]
    if k > 0:
        for q in range(n_sub):
            t = t0 + ((k - 1) * n_sub + q) * dt  # the time of the fixed-step run's step
            if q > 0:  # the first step's k1 is the sample's own evaluation, left in k1 by the last call
                status = _stage(t, s, P, off, wk, k1, sig, signals_off, xm, tc, sees_held, u_held, g_min, mode)
                if status != OK:
                    return status, u_held
            if method == RK4:
                h2 = 0.5 * dt
                for r in range(2, 5):
                    c = dt if r == 4 else h2
                    k_prev = work[r - 2, :m]
                    for i in range(m):
                        tmp[i] = s[i] + c * k_prev[i]
                    status = _stage(t + c, tmp, P, off, wk, work[r - 1, :m], sig, signals_off, xm, tc, sees_held,
                                    u_held, g_min, mode)
                    if status != OK:
                        return status, u_held
                h6 = dt / 6.0
                for i in range(m):
                    s[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            else:
                for i in range(m):
                    s[i] += dt * k1[i]
    t = t0 + (k * n_sub) * dt
    if ref_slot >= 0:
        for i in range(ref_new.size):
            P[off[ref_slot] + i] = ref_new[i]
    for i in range(n):
        xm[i] = y[i]
        s[B_x[0] + i] = y[i]  # the sample in the plant's block, for the signals of the sample (e_i)
    if DISCRETE:
        phi_prev = held[2]
        held[2] = phi_sample(xm, P, off)
        if k > 0:
            discrete_update(s, phi_prev, held[2], n_sub * dt, P, off)
    status = _stage(t, s, P, off, wk, k1, sig, not signals_off, xm, t, sees_new, u_held, g_min, mode)
    held[0] = t
    held[1] = sig[SIG_u]
    return status, sig[SIG_u]
