# Template of a loop structure's entries into the solvers.  The solvers themselves (_solvers.py:
# dopri5, RK4 and Euler) are compiled once per installation; fuzzydob.engine.codegen writes one
# copy of this file per loop structure, replacing the marker line below by the import of that
# structure's generated right-hand side and its constants.  Each entry is the right-hand side's
# function of the same name compiled alone, for the one signature of ENTRY_TYPES (so numba compiles
# it on import, or loads it from its cache), with the structure's kernels inlined into it and its
# arrays passed as raw pointers; the solvers call it through its address
# (fuzzydob.engine.solvers.common.structure_array passes the addresses and the constants below to
# them as data).  No entry has a Python wrapper: only the solvers call them.
from numba import carray, njit

from fuzzydob.engine.solvers._solvers import CHATTER_COUNT, CHATTER_DT, ENTRY_TYPES, FIXED_WORK_ROWS, N_CTX, WORK_ROWS  # noqa: F401
from fuzzydob.layout import PARAMS

# @@RHS@@

N_GW = max(N_GUARD, 1)  # the solver's guard rows are never empty
N_OFF = len(PARAMS) + 1
# numba's reference counting stays on here (carray makes arrays): the entries' arrays are views of
# the solver's memory, which it never counts, and everything they call runs without it
_OPTIONS = {"cache": True, "nogil": True, "no_cpython_wrapper": True, "no_cfunc_wrapper": True}


@njit(ENTRY_TYPES[0], **_OPTIONS)
def evaluate_entry(t, s, P, off, wk, ds, sig, full, deriv, xm, tc, sees, u_held, g_min, mode, held, n_P, n_wk):
    return evaluate_held(t, carray(s, (N_S,)), carray(P, (n_P,)), carray(off, (N_OFF,)), carray(wk, (n_wk,)),
                         carray(ds, (N_S,)), carray(sig, (N_SIG + N_x,)), full, deriv, carray(xm, (N_x,)), tc, sees, u_held,
                         g_min, carray(mode, (N_GW,)), held)


@njit(ENTRY_TYPES[1], **_OPTIONS)
def guards_entry(t, s, P, off, out, n_P):
    guards(t, carray(s, (N_S,)), carray(P, (n_P,)), carray(off, (N_OFF,)), carray(out, (N_GW,)))


@njit(ENTRY_TYPES[2], **_OPTIONS)
def regime_entry(mode, P, off, n_P):
    return regime_of(carray(mode, (N_GW,)), carray(P, (n_P,)), carray(off, (N_OFF,)))


@njit(ENTRY_TYPES[3], **_OPTIONS)
def branch_entry(t, s, P, off, n_P):
    return branch_at(t, carray(s, (N_S,)), carray(P, (n_P,)), carray(off, (N_OFF,)))


@njit(ENTRY_TYPES[4], **_OPTIONS)
def phi_entry(x, P, off, n_P):
    return phi_sample(carray(x, (N_x,)), carray(P, (n_P,)), carray(off, (N_OFF,)))


@njit(ENTRY_TYPES[5], **_OPTIONS)
def update_entry(s, phi_prev, phi_new, h, P, off, n_P):
    discrete_update(carray(s, (N_S,)), phi_prev, phi_new, h, carray(P, (n_P,)), carray(off, (N_OFF,)))


@njit(ENTRY_TYPES[6], **_OPTIONS)
def actuator_guards_entry(t, s, P, off, u, out, n_P):
    actuator_guards(t, carray(s, (N_S,)), carray(P, (n_P,)), carray(off, (N_OFF,)), u, carray(out, (N_GW,)))


#: In the order of the solver's F_* indices.
ENTRIES = (evaluate_entry, guards_entry, regime_entry, branch_entry, phi_entry, update_entry, actuator_guards_entry)


def work_shape(wk_len):
    """Shape of the workspace the adaptive solver's `integrate` needs."""
    return (WORK_ROWS, max(N_S, N_SIG + N_x, wk_len, N_GUARD + 2, N_CTX))


def fixed_work_shape(wk_len):
    """Shape of the workspace the fixed-step solvers' `integrate_fixed` needs."""
    return (FIXED_WORK_ROWS, max(N_S, N_SIG + N_x, wk_len, N_GW))
