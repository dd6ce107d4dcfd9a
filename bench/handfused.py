"""Example 1 (state-gain observer, diagonal basis) as one hand-fused numba function.

Written only for the benchmark, as the practical speed limit of a fixed-step RK4 simulation of
this closed loop: every formula is inlined for n = 3 with five rules, and nothing is generic.
The numbers come in as arguments, as in fuzzydob's compiled loop.
"""

import math

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def _rhs(t, s, p, ds):
    c1, gamma, Gamma, l1, l2, k0 = p[0], p[1], p[2], p[3], p[4], p[5]
    x1, x2, x3, g_int = s[0], s[1], s[2], s[3]
    # reference 0.5 (sin t + sin 0.5 t) and its derivatives
    st, ct, sh, ch = math.sin(t), math.cos(t), math.sin(0.5 * t), math.cos(0.5 * t)
    yd0 = 0.5 * (st + sh)
    yd1 = 0.5 * (ct + 0.5 * ch)
    yd2 = 0.5 * (-st - 0.25 * sh)
    yd3 = 0.5 * (-ct - 0.125 * ch)
    e1, e2, e3 = x1 - yd0, x2 - yd1, x3 - yd2
    e_f = l1 * e1 + l2 * e2 + e3
    Y_d = -yd3 + l1 * e2 + l2 * e3
    # five-rule diagonal Gaussian basis, log-domain normalization
    a = np.empty(5)
    amax = -1e300
    S = x1 + x2 + x3
    for j in range(5):
        c = j - 2.0
        a[j] = (2.0 * c * S - 3.0 * c * c) * 0.25
        if a[j] > amax:
            amax = a[j]
    tot = 0.0
    for j in range(5):
        a[j] = math.exp(a[j] - amax)
        tot += a[j]
    W_phi = 0.0
    for j in range(5):
        a[j] /= tot
        W_phi += s[4 + j] * a[j]
    phi = abs(1.5 * x1 * x1 * x1)
    k = k0 + phi
    k_dot = 4.5 * x1 * abs(x1) * x2
    zeta = s[9]
    D_hat = zeta + k * e_f
    g = 1.0 + math.exp(x1 * x1 * x2)
    u = (-c1 * e_f - W_phi - D_hat - Y_d) / g
    if g_int < 0.5:
        d = 1.5 * g_int + 0.5 * ct * ct
    else:
        d = 1.5 * g_int + 0.5 * st * st * st
    ds[0] = x2
    ds[1] = x3
    ds[2] = x2**3 * x3 + math.sin(x1 * x1 * x2) + g * u + d
    ds[3] = x1 * x1 * x1
    for j in range(5):
        ds[4 + j] = Gamma * (e_f * a[j] - gamma * s[4 + j])
    ds[9] = -k * (W_phi + g * u + k * e_f + zeta + Y_d) - k_dot * e_f


@njit(cache=True)
def simulate(s0, p, dt, n_steps, rec_every):
    m = s0.size
    s = s0.copy()
    k1, k2, k3, k4, tmp = np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    rec = np.empty((n_steps // rec_every + 1, m + 1))
    r = 0
    for step in range(n_steps + 1):
        t = step * dt
        _rhs(t, s, p, k1)
        if step % rec_every == 0:
            rec[r, 0] = t
            rec[r, 1:] = s
            r += 1
        if step == n_steps:
            break
        for i in range(m):
            tmp[i] = s[i] + 0.5 * dt * k1[i]
        _rhs(t + 0.5 * dt, tmp, p, k2)
        for i in range(m):
            tmp[i] = s[i] + 0.5 * dt * k2[i]
        _rhs(t + 0.5 * dt, tmp, p, k3)
        for i in range(m):
            tmp[i] = s[i] + dt * k3[i]
        _rhs(t + dt, tmp, p, k4)
        for i in range(m):
            s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return s, rec


PARAMS = np.array([3.5, 1.5, 1.5, 1.0, 1.5, 5.5])
S0 = np.array([0.5, 1.0, 0.5, 1.0, 0, 0, 0, 0, 0, 10.0])
