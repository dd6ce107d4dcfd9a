# Template of a closed loop's right-hand side.  fuzzydob.engine.codegen writes one copy of this
# file per loop structure, replacing the marker line below by the imports of the components'
# kernels (one per role, see codegen.ROLES) and the constants of fuzzydob.layout (block sizes and
# bounds, signal indices, status codes), and imports it.  It holds only the assembly: every
# equation is a kernel that lives beside its numpy twin in fuzzydob/system, citing the same
# number.  In the copy, the kernels' source is pasted where they are called (engine/inline.py)
# and the structure's constants are folded in (engine/specialise.py), which leaves two variants
# of evaluate: `evaluate` for mode = None (the exported C controller is printed from it) and
# `evaluate_held` for the guards' signs, or with held false the live comparisons (what the solvers
# call, through the structure's entries, what the controller's step calls, and evaluate_at).  The
# entries (fuzzydob/engine/solvers/_entries_template.py) import it, `branch_at`, `guards`,
# `regime_of`, `phi_sample` and `discrete_update` from the generated module; the solvers know
# nothing of the maths.
#
# Every number (gains, initial conditions, horizon, step) is run-time data in the flat array P,
# sliced at the offsets off (the order: fuzzydob.layout.PARAMS; an UNPACK marker followed by short names
# names only those slices, without names all of them: every slice costs compile time), so each structure compiles once and numba's on-disk cache serves
# every later process.  The sizes are compile-time constants because that made the loop 13%
# faster.  Nothing here allocates: the caller provides all memory (the workspace `wk`), so the
# code runs without numba's reference-counted runtime (_nrt=False; its atomic counting cost half
# the run time).
import math

from numba import njit

# @@STRUCTURE@@


def wk_size(n_basis_scratch):
    """Length of the workspace `evaluate` needs: y_d (true and seen), varphi, the estimate the
    controller sees (output feedback), the basis' scratch."""
    return 3 * N_x + 2 + N_W_hat + n_basis_scratch


# forceinline: LLVM inlines evaluate_held (this function's copy) into the entry the solvers call
# and into the controller's step, so neither passes its sixty-odd scalar arguments to it.  numba's
# own inline="always" would type and lower the body again at each call: 43 s of compile instead of
# 5 s in a probe.  Only compiled code calls it, so it has none of the wrappers that let Python call
# it (0.1 s of compile); Python calls evaluate_at (evaluate_held).
@njit(cache=True, _nrt=False, forceinline=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def evaluate(t, s, P, off, wk, ds, sig, full, deriv, xm, tc, sees, u_held, g_min, mode, held):
    """State derivative into ds (and, when full, the signals into sig; u, g and the regime always) at (t, s).
    Without deriv, only the signals (for a recorded row between steps: ds is left alone).

    sees (fuzzydob.layout.SEES): the controller sees the true state at t, or the sample xm
    taken at tc, from which it computes u (new sample) or applies the held u_held.  With a state
    observer, or a disturbance observer that estimates the state (ESTIMATED), it sees that estimate
    at t instead and computes u from it, while the observer reads y = x_1 (or the held sample
    xm[0]).  Returns a status code: SINGULAR_GAIN
    when |g| < g_min, before dividing by it in (8).

    held (the adaptive solver with events): the disturbance's regime and the sides of its, the
    plant's, the reference's and the state observer's kinks are the signs `mode` of the guards
    (N_GUARD_D, N_GUARD_P, N_GUARD_R, N_GUARD_S of them, in that order), held over a step, not the
    comparisons at (t, s), so that the right-hand side is smooth between located events.  The
    fixed-step solvers and the controller's step pass held false.  The variant for mode = None,
    `evaluate`, has none of it: the exported C is printed from it.
    """
    # @@UNPACK pp dp rp bp cp Gm fp op@@
    # Structure constants (MEASURED, FUZZY, ...) are tested directly (`if MEASURED:`, or as the
    # first terms of an `and`/`or`), never folded into a run-time value first (as `seen = sees ==
    # SEES_TRUE_STATE and not ESTIMATED` would be), and the observers' slices are taken in their
    # blocks: engine/specialise.py then removes from the generated copy the branches a constant
    # decides and the slices this structure does not have (numba prunes what is left, such as a
    # constant after a run-time term), and numba's compile time grows with every statement it keeps.
    n = N_x
    x = s[B_x[0] : B_x[1]]
    eta = s[B_eta[0] : B_eta[1]]
    W = s[B_W_hat[0] : B_W_hat[1]]
    z = s[B_z[0] : B_z[1]]
    yd = wk[n + 1 : 2 * n + 2]
    ph = wk[2 * n + 2 : 2 * n + 2 + N_W_hat]  # varphi (here rather than in the fuzzy block: 3% faster)
    scratch = wk[3 * n + 2 + N_W_hat :]
    if MEASURED:  # what the controller sees
        xc = x if sees == SEES_TRUE_STATE else xm
        tcc = t if sees == SEES_TRUE_STATE else tc
    else:  # a continuous loop carries no sampling branches
        sees = SEES_TRUE_STATE
        xc = x
        tcc = t
    xo = xc  # the measurement, which an observer of the output reads
    if STATE_OBSERVER:  # output feedback: the state observer reads y, the controller sees its estimate
        # @@UNPACK sp@@
        x_hat = s[B_x_hat[0] : B_x_hat[1]]
        xs = wk[2 * n + 2 + N_W_hat : 3 * n + 2 + N_W_hat]
        y = xc[0]
        if mode is None:
            so_seen(x_hat, sp, xs)
        elif N_GUARD_S > 0 and held:  # the saturation's edges held: x_hat is a state, so they are exact
            so_seen_held(mode[G_S : G_S + N_GUARD_S], x_hat, sp, xs)
        else:
            so_seen(x_hat, sp, xs)
        xc = xs
        tcc = t
    if OBS_ESTIMATE:  # a disturbance observer that estimates the state too (the ESO)
        xs = wk[2 * n + 2 + N_W_hat : 3 * n + 2 + N_W_hat]
        obs_seen(z, op, xs)
        xc = xs
        tcc = t

    if mode is None:
        reference(tcc, rp, yd)
    elif N_GUARD_R > 0 and held and (sees == SEES_TRUE_STATE or ESTIMATED):  # tcc = t: the guards' time
        reference_held(mode[N_GUARD_D + N_GUARD_P : N_GUARD_D + N_GUARD_P + N_GUARD_R], tcc, rp, yd)
    else:
        reference(tcc, rp, yd)
    e_f, Y_d = filtered_error(xc, yd, fp)
    e_c = e_f  # the filtered error (8) reads
    e_ad = e_f  # the filtered error (9) reads
    if N_chi > 0:  # the controller's auxiliary (anti-windup) system: (9) reads z = e_f - chi
        chi = s[B_chi[0]]
        e_c = aux_error(e_f, chi, cp)
        e_ad = e_f - chi
    W_phi = 0.0
    if FUZZY:  # off where the observer's D_hat is a total-disturbance estimate
        basis(xc, bp, ph, scratch)
        for j in range(N_W_hat):
            W_phi += W[j] * ph[j]
    # mode is None (the exported C's variant, `evaluate`): no held branch.  The
    # held kinks apply where the guards watch what the controller sees: the true state.
    if mode is None:
        phi = dist_phi(xc, dp)
    elif N_GUARD_D > 0 and held and sees == SEES_TRUE_STATE and not ESTIMATED:
        phi = dist_phi_held(mode[:N_GUARD_D], xc, dp)
    else:
        phi = dist_phi(xc, dp)
    D_hat = obs_d_hat(z, xc, e_f, phi, op)
    if mode is None:
        g = plant_g(xc, pp)
    elif N_GUARD_P > 0 and held and sees == SEES_TRUE_STATE and not ESTIMATED:
        g = plant_g_held(mode[N_GUARD_D : N_GUARD_D + N_GUARD_P], xc, pp)
    else:
        g = plant_g(xc, pp)
    if not abs(g) >= g_min:
        return SINGULAR_GAIN
    if MEASURED and not ESTIMATED and sees == SEES_HELD_SAMPLE:
        u = u_held
    else:
        u = control(e_c, W_phi, D_hat, Y_d, g, cp)
        if DZ_INVERSE:  # the command is the actuator's dead-zone inverse of (8)
            # @@UNPACK ap@@
            u = act_inverse(u, ap)
    sig[SIG_u] = u  # always: a sampled-data controller holds it
    u_app = u  # what the plant gets
    u_obs = u  # what the disturbance observers are fed (times g)
    if ACTUATED:  # the actuator (fuzzydob/system/actuator.py), whose model the controller knows
        # @@UNPACK ap@@
        if N_u_a > 0:  # a first-order actuator: its output is the state u_a
            u_in = s[B_u_a[0]]
        else:
            u_in = u
        if mode is None:
            u_app = act_apply(u_in, ap)
        elif N_GUARD_A > 0 and held:  # the saturation's and the dead zone's sides held (the quantiser live)
            u_app = act_apply_held(mode[G_A : G_A + 4], u_in, ap)
        else:
            u_app = act_apply(u_in, ap)
        u_obs = act_observed(u, u_app, ap)
        if DZ_INVERSE:  # what (8) asked for, through the dead zone the inverse compensates
            u_nom = act_dead_zone(u, ap)
        else:
            u_nom = u
        sig[SIG_u_applied] = u_app
    if PLANT:  # the plant's side (False only in the source the C controller is printed from)
        if not (MEASURED or ESTIMATED):  # the plant's gain is the one the controller saw
            g_plant = g
        elif sees == SEES_TRUE_STATE and not ESTIMATED:
            g_plant = g
        elif mode is None:
            g_plant = plant_g(x, pp)
        elif N_GUARD_P > 0 and held:
            g_plant = plant_g_held(mode[N_GUARD_D : N_GUARD_D + N_GUARD_P], x, pp)
        else:
            g_plant = plant_g(x, pp)
        sig[SIG_g] = g_plant  # always: the solver stops where it changes sign
        if mode is None:
            d = dist_d(x, t, eta, dp)
        elif N_GUARD_D > 0 and held:
            d = dist_d_held(mode[:N_GUARD_D], x, t, eta, dp)
        else:
            d = dist_d(x, t, eta, dp)
    if deriv:
        if PLANT:
            # plant (1), with the true state
            for i in range(n - 1):
                ds[B_x[0] + i] = x[i + 1]
            if mode is None:
                f = plant_f(x, pp)
            elif N_GUARD_P > 0 and held:
                f = plant_f_held(mode[N_GUARD_D : N_GUARD_D + N_GUARD_P], x, pp)
            else:
                f = plant_f(x, pp)
            ds[B_x[0] + n - 1] = f + g_plant * u_app + d
            if mode is None:
                dist_eta_dot(x, t, eta, dp, ds[B_eta[0] : B_eta[1]])
            elif HELD_RATES and held:
                dist_eta_dot_held(mode[:N_GUARD_D], x, t, eta, dp, ds[B_eta[0] : B_eta[1]])
            else:
                dist_eta_dot(x, t, eta, dp, ds[B_eta[0] : B_eta[1]])
        if FUZZY:
            adaptation(e_ad, ph, W, cp, Gm, ds[B_W_hat[0] : B_W_hat[1]])
        else:
            for j in range(N_W_hat):
                ds[B_W_hat[0] + j] = 0.0
    if mode is None:
        phi_dot = dist_phi_dot(xc, dp)
    elif N_GUARD_D > 0 and held and sees == SEES_TRUE_STATE and not ESTIMATED:
        phi_dot = dist_phi_dot_held(mode[:N_GUARD_D], xc, dp)
    else:
        phi_dot = dist_phi_dot(xc, dp)
    k_dot = obs_k_dot(z, phi_dot, op)
    if deriv:
        if READS_OUTPUT:
            obs_z_dot(z, xo, e_f, phi, k_dot, W_phi, g * u_obs, Y_d, op, ds[B_z[0] : B_z[1]])
        else:
            obs_z_dot(z, xc, e_f, phi, k_dot, W_phi, g * u_obs, Y_d, op, ds[B_z[0] : B_z[1]])
        if STATE_OBSERVER:
            so_dot(x_hat, y, g * u_obs, W_phi + D_hat, sp, ds[B_x_hat[0] : B_x_hat[1]])
        if ACTUATED and N_u_a > 0:  # the actuator's state, on the controller's side (its model)
            # @@UNPACK ap@@
            if mode is None:
                ds[B_u_a[0]] = act_rate(u, s[B_u_a[0]], ap)
            elif N_GUARD_A > 4 and held:
                ds[B_u_a[0]] = act_rate_held(mode[G_A + 4 : G_A + 6], u, s[B_u_a[0]], ap)
            else:
                ds[B_u_a[0]] = act_rate(u, s[B_u_a[0]], ap)
        if N_chi > 0:  # driven by the input deficit u_applied - u_nominal
            ds[B_chi[0]] = aux_dot(chi, g, u_app - u_nom, cp)

    # the regime at every evaluation: the fixed solvers count its changes from step to step
    # (a comparison or two, where calling branch_at between recorded steps cost 0.1 s of compile)
    if PLANT:
        if mode is None:
            sig[SIG_branch] = dist_branch(x, t, eta, dp)
        elif N_GUARD_D > 0 and held:
            sig[SIG_branch] = dist_regime(mode[:N_GUARD_D], dp)
        else:
            sig[SIG_branch] = dist_branch(x, t, eta, dp)
    if not full:  # the intermediate Runge-Kutta stages need no other signals
        return OK
    if not MEASURED or ESTIMATED or sees == SEES_TRUE_STATE:
        yd_true = yd  # the controller's reference is the one at t
    else:
        yd_true = wk[0 : n + 1]
        reference(t, rp, yd_true)
    w2 = 0.0
    for j in range(N_W_hat):
        w2 += W[j] * W[j]
    sig[SIG_y_d] = yd_true[0]
    sig[SIG_e_f] = e_f
    if PLANT:
        sig[SIG_d] = d
        sig[SIG_D] = dist_D(x, t, eta, dp)
    sig[SIG_d_hat] = D_hat
    sig[SIG_w_norm] = math.sqrt(w2)
    if STATE_GAIN:
        sig[SIG_k] = obs_gain(phi, op)
        sig[SIG_k_dot] = k_dot
    else:  # no state-dependent gain: empty
        sig[SIG_k] = math.nan
        sig[SIG_k_dot] = math.nan
    for i in range(n):
        sig[N_SIG + i] = x[i] - yd_true[i]
    return OK


@njit(cache=True, _nrt=False)
def evaluate_at(t, s, P, off, wk, ds, sig, full, deriv, xm, tc, sees, u_held, g_min, mode, held):
    """evaluate_held (the variant of evaluate for a mode that is an array, which codegen writes),
    callable from Python (fuzzydob.engine.codegen.evaluate)."""
    return evaluate_held(t, s, P, off, wk, ds, sig, full, deriv, xm, tc, sees, u_held, g_min, mode, held)


@njit(cache=True, _nrt=False, inline="always")
def branch_at(t, s, P, off):
    """The disturbance's regime at (t, s), for counting switches between recorded rows."""
    # @@UNPACK dp@@
    return dist_branch(s[B_x[0] : B_x[1]], t, s[B_eta[0] : B_eta[1]], dp)


@njit(cache=True, _nrt=False, inline="always")
def guards(t, s, P, off, out):
    """The guard values at (t, s) into out (N_GUARD - N_GUARD_A of them: the disturbance's, the
    plant's, the reference's, the state observer's; the actuator's are actuator_guards'): the events."""
    # @@UNPACK pp dp rp sp@@
    if N_GUARD_D > 0:
        dist_guards(s[B_x[0] : B_x[1]], t, s[B_eta[0] : B_eta[1]], dp, out[:N_GUARD_D])
    if N_GUARD_P > 0:
        plant_guards(s[B_x[0] : B_x[1]], pp, out[N_GUARD_D : N_GUARD_D + N_GUARD_P])
    if N_GUARD_R > 0:
        reference_guards(t, rp, out[N_GUARD_D + N_GUARD_P : N_GUARD_D + N_GUARD_P + N_GUARD_R])
    if N_GUARD_S > 0:
        so_guards(s[B_x_hat[0] : B_x_hat[1]], sp, out[G_S : G_S + N_GUARD_S])


@njit(cache=True, _nrt=False, inline="always")
def actuator_guards(t, s, P, off, u, out):
    """The actuator's guard values (N_GUARD_A of them, from G_A in out): the edges of its
    saturation and dead zone on its input (u_a, or the command u), and of its rate limit.  They
    watch the command u, which the caller computes (the adaptive solver evaluates the right-hand
    side for it)."""
    # @@UNPACK ap@@
    if N_GUARD_A > 0:
        if N_u_a > 0:
            act_guards(s[B_u_a[0]], u, s[B_u_a[0]], ap, out[G_A : G_A + N_GUARD_A])
        else:
            act_guards(u, u, 0.0, ap, out[G_A : G_A + N_GUARD_A])


@njit(cache=True, _nrt=False, inline="always")
def regime_of(mode, P, off):
    """The disturbance's regime that the guard signs `mode` select."""
    # @@UNPACK dp@@
    return dist_regime(mode[:N_GUARD_D], dp)


@njit(cache=True, _nrt=False, inline="always")
def phi_sample(x, P, off):
    """phi(x): the signal the observer's discrete update differentiates."""
    # @@UNPACK dp@@
    return dist_phi(x, dp)


@njit(cache=True, _nrt=False, inline="always")
def discrete_update(s, phi_prev, phi_new, h, P, off):
    """The observer's discrete update after a step or sample of length h (Remark 5)."""
    # @@UNPACK op@@
    obs_update(s[B_z[0] : B_z[1]], phi_prev, phi_new, h, op)
