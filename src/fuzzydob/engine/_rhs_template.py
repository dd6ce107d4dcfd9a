# Template of the compiled closed loop.  fuzzydob._compile writes one copy of this file per loop
# structure (which plant, disturbance, reference, basis and observer kernels, and the sizes of
# the state's blocks), replacing the marker line below by the imports of those kernels and the
# sizes N_X, N_ETA, N_W, N_Z, and imports it.  Every number (gains, initial conditions, horizon,
# step) is an argument, so each structure compiles once and numba's on-disk cache serves every
# later process.  The sizes are compile-time constants because that made the loop 13% faster.
#
# The loop runs without numba's reference-counted runtime (_nrt=False): it allocates nothing, and
# every component kernel is inlined, so no atomic reference counting happens per evaluation (it
# cost half the run time).  The caller provides all memory, including the workspace `work`.
#
# State layout s = [x (n) | eta (n_eta) | W_hat (N) | z (n_z)] with (n, n_eta, N, n_z) the sizes.
# cp = [c1, gamma, Gamma (scalar), g_min, lambda_1, ..., lambda_(n-1)]; Gm is the Gamma matrix,
# or 0x0 when Gamma is a scalar.  Signals follow fuzzydob.closed_loop.SIGNALS, then e_1..e_n.
import math

from numba import njit

# @@STRUCTURE@@

OK = 0
DIVERGED = 1
SINGULAR_GAIN = 2
N_SIG = 11
WORK_ROWS = 9


def work_shape(n_basis_scratch):
    """Shape of the workspace `integrate` needs (rows: s, k1..k4, tmp, sig, wk, measured x)."""
    n, n_eta, N, n_z = N_X, N_ETA, N_W, N_Z
    return (WORK_ROWS, max(n + n_eta + N + n_z, N_SIG + n, 2 * n + 2 + N + n_basis_scratch))


@njit(cache=True, _nrt=False, inline="always")
def _copy(src, dst):
    for i in range(src.size):
        dst[i] = src[i]


@njit(cache=True, _nrt=False)
def evaluate(t, s, pp, dp, rp, bp, cp, Gm, op, wk, ds, sig, full, xm, tc, meas, u_held):
    """State derivative into ds (and, when full, the signals into sig) at (t, s).

    meas = 0: the controller sees the true state at t; 1: it sees the measurement xm taken at
    tc and computes u; 2: the same, but u is the held u_held (sampled-data control).
    """
    n, n_eta, N, n_z = N_X, N_ETA, N_W, N_Z
    x = s[0:n]
    eta = s[n : n + n_eta]
    W = s[n + n_eta : n + n_eta + N]
    z = s[n + n_eta + N : n + n_eta + N + n_z]
    yd_true = wk[0 : n + 1]
    yd = wk[n + 1 : 2 * n + 2]
    ph = wk[2 * n + 2 : 2 * n + 2 + N]
    scratch = wk[2 * n + 2 + N :]
    if not MEASURED:  # a compile-time constant: the continuous loop carries no sampling branches
        meas = 0
    xc = x if meas == 0 else xm  # what the controller sees
    tcc = t if meas == 0 else tc

    reference(tcc, rp, yd)
    # errors (3), filtered error (4) and Y_d of (7)
    e_f = xc[n - 1] - yd[n - 1]
    Y_d = -yd[n]
    for i in range(n - 1):
        e_f += cp[4 + i] * (xc[i] - yd[i])
        Y_d += cp[4 + i] * (xc[i + 1] - yd[i + 1])
    basis(xc, bp, ph, scratch)
    W_phi = 0.0
    for j in range(N):
        W_phi += W[j] * ph[j]
    phi = dist_phi(xc, dp)
    D_hat = obs_d_hat(z, xc, e_f, phi, op)
    g = plant_g(xc, pp)
    if not abs(g) >= cp[3]:
        return SINGULAR_GAIN
    # control law (8), or the value held since the last sample
    u = u_held if meas == 2 else (-cp[0] * e_f - W_phi - D_hat - Y_d) / g
    g_plant = g if meas == 0 else plant_g(x, pp)
    d = dist_d(x, t, eta, dp)
    # plant (1), with the true state
    for i in range(n - 1):
        ds[i] = x[i + 1]
    ds[n - 1] = plant_f(x, pp) + g_plant * u + d
    dist_eta_dot(x, t, eta, dp, ds[n : n + n_eta])
    # adaptation law (9)
    o = n + n_eta
    if Gm.shape[0] == 0:
        for j in range(N):
            ds[o + j] = cp[2] * (e_f * ph[j] - cp[1] * W[j])
    else:
        for j in range(N):
            acc = 0.0
            for l in range(N):
                acc += Gm[j, l] * (e_f * ph[l] - cp[1] * W[l])
            ds[o + j] = acc
    k_dot = obs_k_dot(z, dist_phi_dot(xc, dp), op)
    obs_z_dot(z, xc, e_f, phi, k_dot, W_phi, g * u, Y_d, op, ds[o + N : o + N + n_z])

    if not full:  # the intermediate Runge-Kutta stages need no signals
        return OK
    if meas == 0:
        _copy(yd, yd_true)
    else:
        reference(t, rp, yd_true)
    w2 = 0.0
    for j in range(N):
        w2 += W[j] * W[j]
    sig[0] = yd_true[0]
    sig[1] = e_f
    sig[2] = u
    sig[3] = d
    sig[4] = dist_D(x, t, eta, dp)
    sig[5] = D_hat
    sig[6] = math.sqrt(w2)
    sig[7] = obs_gain(phi, op)
    sig[8] = dist_branch(x, t, eta, dp)
    sig[9] = g_plant
    sig[10] = k_dot
    for i in range(n):
        sig[N_SIG + i] = x[i] - yd_true[i]
    return OK


@njit(cache=True, _nrt=False)
def integrate(s0, t0, dt, n_steps, rec_every, method, bound, pp, dp, rp, bp, cp, Gm, op, rec, s_fail, work,
              sample_every, noise):
    """Fixed-step integration (method 0: classical RK4, 1: explicit Euler).

    sample_every = 0: the controller sees the true state continuously.  Otherwise it is a
    sampled-data controller: every sample_every steps it reads x + noise[j] (row j for the
    j-th sample), computes u and holds it; the differentiator, if any, updates on the samples.

    Writes one row [t, s, signals] into rec every rec_every steps, counts changes of the
    disturbance's branch between consecutive steps, and stops at the first non-finite or
    out-of-bound state (DIVERGED) or vanishing |g| (SINGULAR_GAIN), leaving the offending state
    in s_fail.  Returns (status, rows written, switching events, time of the failure).
    """
    m = s0.size
    n = N_X
    s = work[0, :m]
    k1 = work[1, :m]
    k2 = work[2, :m]
    k3 = work[3, :m]
    k4 = work[4, :m]
    tmp = work[5, :m]
    sig = work[6, : N_SIG + n]
    wk = work[7, :]
    xm = work[8, :n]
    _copy(s0, s)
    measured = MEASURED and sample_every > 0
    meas = 0
    u_held = 0.0
    tc = t0
    j = 0
    phi_m = 0.0
    n_rec = 0
    switches = 0
    branch = 0.0
    status = OK
    t_fail = t0
    for step in range(n_steps + 1):
        t = t0 + step * dt
        if measured:
            meas = 2
            if step % sample_every == 0:  # a new sample
                for i in range(n):
                    xm[i] = s[i] + noise[j, i]
                j += 1
                tc = t
                phi_prev = phi_m
                phi_m = dist_phi(xm, dp)
                if step > 0:
                    obs_update(s[m - N_Z : m], phi_prev, phi_m, sample_every * dt, op)
                meas = 1
        status = evaluate(t, s, pp, dp, rp, bp, cp, Gm, op, wk, k1, sig, True, xm, tc, meas, u_held)
        if meas == 1:
            u_held = sig[2]
            meas = 2
        if status != OK:
            t_fail = t
            _copy(s, s_fail)
            break
        if step > 0 and sig[8] != branch:
            switches += 1
        branch = sig[8]
        if step % rec_every == 0:
            rec[n_rec, 0] = t
            for i in range(m):
                rec[n_rec, 1 + i] = s[i]
            for i in range(sig.size):
                rec[n_rec, 1 + m + i] = sig[i]
            n_rec += 1
        if step == n_steps:
            break
        phi_old = dist_phi(s[0:n], dp)
        if method == 0:
            h2 = 0.5 * dt
            for i in range(m):
                tmp[i] = s[i] + h2 * k1[i]
            status = evaluate(t + h2, tmp, pp, dp, rp, bp, cp, Gm, op, wk, k2, sig, False, xm, tc, meas, u_held)
            if status == OK:
                for i in range(m):
                    tmp[i] = s[i] + h2 * k2[i]
                status = evaluate(t + h2, tmp, pp, dp, rp, bp, cp, Gm, op, wk, k3, sig, False, xm, tc, meas, u_held)
            if status == OK:
                for i in range(m):
                    tmp[i] = s[i] + dt * k3[i]
                status = evaluate(t + dt, tmp, pp, dp, rp, bp, cp, Gm, op, wk, k4, sig, False, xm, tc, meas, u_held)
            if status != OK:
                t_fail = t
                _copy(tmp, s_fail)
                break
            h6 = dt / 6.0
            for i in range(m):
                s[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        else:
            for i in range(m):
                s[i] += dt * k1[i]
        if not measured:  # the differentiator's update, from phi before and after the step
            obs_update(s[m - N_Z : m], phi_old, dist_phi(s[0:n], dp), dt, op)
        for i in range(m):
            if not abs(s[i]) <= bound:
                status = DIVERGED
                break
        if status != OK:
            t_fail = t + dt
            _copy(s, s_fail)
            break
    return status, n_rec, switches, t_fail
