"""The generic right-hand side: one compiled assembly for every structure, its sizes, flags and
kernels read as data.

A structure's own right-hand side (:mod:`.codegen`) is the fastest code the engine makes, but
numba takes a second or more to compile it, once per structure: a first run of Example 1, or a
study whose observer takes four values, spends most of its time there.  The generic right-hand
side is the same assembly (``_rhs_template.py``, rendered by :func:`source` into
``solvers/_generic.py``, compiled once per installation), in which

* the sizes of the state's blocks and the flags a structure may vary (:data:`RUNTIME`) are read
  from the offsets array ``off``, after the offsets of the parameters, at the indices ``G_*``;
* every kernel is called through an address, read from ``off`` at the indices ``R_*``: each role
  has one binary interface (:data:`ROLE_ABI`: an array is its address and its length), served by a
  small wrapper of the kernel: a built-in kernel's is the package's (``solvers/_builtin_roles.py``,
  compiled at its first use, once per installation), the others' compile in the kernel cache, one
  module per slot, shared by every structure with the same kernels there (:func:`_wrappers`);
* the one flag no structure varies (:data:`FOLDED`: the plant's side on) is folded in.  It serves
  the fixed-step solvers and dopri5 (its guards, its regimes held at the guards' signs).

It performs the same operations in the same order as the structure's own code, so its numbers are
the same to the bit (tests/test_generic.py runs both).  :func:`choose` says when a run uses it, :func:`build` compiles what it needs once per
installation (``fuzzydob warmup``).  Both package files are written by ``python -m
fuzzydob.front.generated``; each carries a digest of what it is made from, and where that no longer
matches (an edited template or kernel) the package does not use it.
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import logging
import threading
from pathlib import Path

import numpy as np

from .. import layout
from .._version import __version__
from ..system.base import Sized
from . import cache, specialise

log = logging.getLogger("fuzzydob")

#: Each role the generic assembly calls: its arguments (``a`` an array, passed as its address and
#: length; ``f`` a float) and its result (``f`` a float, ``ff`` two, ``-`` none).
ROLE_ABI = {
    "plant_f": ("aa", "f"),
    "plant_g": ("aa", "f"),
    "dist_eta_dot": ("afaaa", "-"),
    "dist_d": ("afaa", "f"),
    "dist_D": ("afaa", "f"),
    "dist_phi": ("aa", "f"),
    "dist_phi_dot": ("aa", "f"),
    "dist_branch": ("afaa", "f"),
    "reference": ("faa", "-"),
    "basis": ("aaaa", "-"),
    "filtered_error": ("aaa", "ff"),
    "control": ("fffffa", "f"),
    "adaptation": ("faaaaa", "-"),
    "obs_gain": ("fa", "f"),
    "obs_d_hat": ("aaffa", "f"),
    "obs_z_dot": ("aaffffffaa", "-"),
    "obs_k_dot": ("afa", "f"),
    "obs_update": ("afffa", "-"),
    # dopri5's: the kinks and regimes held at the guards' signs `mode` (the first array), and the guards
    "plant_f_held": ("aaa", "f"),
    "plant_g_held": ("aaa", "f"),
    "dist_d_held": ("aafaa", "f"),
    "dist_phi_held": ("aaa", "f"),
    "dist_phi_dot_held": ("aaa", "f"),
    "dist_eta_dot_held": ("aafaaa", "-"),
    "dist_regime": ("aa", "f"),
    "reference_held": ("afaa", "-"),
    "dist_guards": ("afaaa", "-"),
    "plant_guards": ("aaa", "-"),
    "reference_guards": ("faa", "-"),
    # output feedback, the ESO's estimate, the actuator, the anti-windup state
    "so_seen": ("aaa", "-"),
    "so_seen_held": ("aaaa", "-"),
    "so_dot": ("afffaa", "-"),
    "so_guards": ("aaa", "-"),
    "obs_seen": ("aaa", "-"),
    "act_apply": ("fa", "f"),
    "act_apply_held": ("afa", "f"),
    "act_inverse": ("fa", "f"),
    "act_observed": ("ffa", "f"),
    "act_dead_zone": ("fa", "f"),
    "act_rate": ("ffa", "f"),
    "act_rate_held": ("affa", "f"),
    "act_guards": ("fffaa", "-"),
    "aux_error": ("ffa", "f"),
    "aux_dot": ("fffa", "f"),
}


#: The generic module's names for the types of a role's signature: an array's address and length, a float.
_TYPE_NAMES = "_F, _I, _D = types.CPointer(types.float64), types.int64, types.float64"


def _abi_type(role: str) -> str:
    """Role ``role``'s signature as the generic module spells it (in :data:`_TYPE_NAMES`)."""
    args, result = ROLE_ABI[role]
    parts = [("_F, _I" if a == "a" else "_D") for a in args]
    res = {"f": "_D", "ff": "types.UniTuple(_D, 2)", "-": "types.none"}[result]
    return f"{res}({', '.join(parts)})"


def _role_type(role: str):
    """Role ``role``'s signature as numba's type: the text the generic module compiles, evaluated."""
    from numba import types

    names = {"types": types}
    exec(_TYPE_NAMES, names)
    return eval(_abi_type(role), names)


#: Each role's signature, from :data:`ROLE_ABI`.
ROLE_TYPES = {role: _role_type(role) for role in ROLE_ABI}

#: The structure constants a covered structure may vary, read at run time from ``off``.  A block's
#: bounds ``B_b`` take two places (start, stop).
RUNTIME = ("N_S", "N_x", "N_W_hat", "N_u_a", "N_chi", "N_SIG", "B_x", "B_eta", "B_W_hat", "B_z", "B_x_hat", "B_u_a",
           "B_chi", "MEASURED", "STATE_GAIN", "FUZZY", "READS_OUTPUT", "STATE_OBSERVER", "OBS_ESTIMATE", "ESTIMATED",
           "ACTUATED", "DZ_INVERSE", "HELD_RATES", "N_GUARD", "N_GUARD_D", "N_GUARD_P", "N_GUARD_R", "N_GUARD_S",
           "N_GUARD_A", "G_S", "G_A")

_FLAGS = ("MEASURED", "STATE_GAIN", "FUZZY", "READS_OUTPUT", "STATE_OBSERVER", "OBS_ESTIMATE", "ESTIMATED", "ACTUATED",
          "DZ_INVERSE", "HELD_RATES")  # of RUNTIME, the booleans

#: The structure constants every covered structure shares, folded into the assembly.
FOLDED = {"PLANT": True}

#: The functions of the template the generic module holds (``evaluate`` for a ``mode`` that is an array).
FUNCTIONS = ("evaluate", "branch_at", "guards", "actuator_guards", "regime_of", "phi_sample", "discrete_update")

#: The generic module in the package, compiled once per installation.
MODULE = "fuzzydob.engine.solvers._generic"
PATH = Path(__file__).parent / "solvers" / "_generic.py"


def _indices() -> tuple[dict, dict, int]:
    """Where ``off`` holds each run-time constant (``G_*``) and each role's address (``R_*``),
    after the parameters' offsets; and its length."""
    at = len(layout.PARAMS) + 1
    g = {}
    for name in RUNTIME:
        g[name] = at
        at += 2 if name.startswith("B_") else 1
    r = {}
    for role in ROLE_ABI:
        r[role] = at
        at += 1
    return g, r, at


G, R, N_OFF_G = _indices()


# --- the generic module's source -------------------------------------------------------------------

def _stub(role: str) -> str:
    """The role's function in the generic module: the kernel at its address in ``off``."""
    args, _ = ROLE_ABI[role]
    names = [f"a{i}" for i in range(len(args))]
    passed = ", ".join(f"{n}.ctypes, {n}.size" if a == "a" else n for n, a in zip(names, args))
    return (f'@njit(_nrt=False, inline="always")\ndef {role}(off, {", ".join(names)}):\n'
            f"    return _{role}_at(off[{R[role]}])({passed})\n")


class _Generic(ast.NodeTransformer):
    """The template's functions made generic: the run-time constants read from ``off``, ``off``
    passed to every role."""

    def visit_Name(self, node):
        if isinstance(node.ctx, ast.Load) and node.id in G and not node.id.startswith("B_"):
            read = _off(G[node.id], node)
            if node.id in _FLAGS:
                return ast.copy_location(ast.Compare(read, [ast.NotEq()], [ast.Constant(0)]), node)
            return read
        return node

    def visit_Subscript(self, node):
        if (isinstance(node.value, ast.Name) and node.value.id in G and isinstance(node.slice, ast.Constant)
                and node.slice.value in (0, 1)):
            return _off(G[node.value.id] + node.slice.value, node)
        self.generic_visit(node)
        return node

    def visit_Call(self, node):
        self.generic_visit(node)
        if isinstance(node.func, ast.Name) and node.func.id in ROLE_ABI:
            node.args.insert(0, ast.Name("off", ast.Load()))
        return node


def _off(index: int, like) -> ast.expr:
    return ast.copy_location(ast.Subscript(ast.Name("off", ast.Load()), ast.Constant(index), ast.Load()), like)


def _template_functions() -> dict[str, ast.FunctionDef]:
    from . import codegen

    body = codegen.expanded_template()
    folded = "\n".join(f"{k} = {v}" for k, v in {**FOLDED, **_layout_constants()}.items())
    source = body.replace("# @@STRUCTURE@@", folded)
    source = specialise.fold(source, FUNCTIONS, known={"evaluate": {"mode": "not None"}})
    tree = ast.parse(source)
    out = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name in FUNCTIONS:
            out[node.name] = node
    return out


def _layout_constants() -> dict:
    """The layout's constants a covered structure shares: the signals' indices and the codes."""
    names = layout.signals(True)  # u_applied after the others: an actuated loop's index, which only it writes
    out = {f"SIG_{s}": i for i, s in enumerate(names)}
    out.update({layout._code(k): v for k, v in layout.STATUS.items()})
    out.update({f"SEES_{layout._code(k)}": v for k, v in layout.SEES.items()})
    return out


def source() -> str:
    """The source of ``solvers/_generic.py``, from the template (``_rhs_template.py``)."""
    from .solvers import _solvers

    functions = _template_functions()
    functions["evaluate"].name = "evaluate_generic"
    for node in functions.values():
        _Generic().visit(node)
        ast.fix_missing_locations(node)
    folded = {name: _unused_slices_dropped(specialise.fold(ast.unparse(ast.Module([node], [])), None))
              for name, node in functions.items()}
    for name, text in folded.items():
        leftover = _unknown_names(ast.parse(text))
        if leftover:
            raise AssertionError(f"generic {name}: structure constants left unread: {sorted(leftover)}")
    abi_types = ("#: each role's signature, from ROLE_ABI\nROLE_TYPES = {\n"
                 + "".join(f"    {role!r}: {_abi_type(role)},\n" for role in ROLE_ABI) + "}\n"
                 + "\n".join(f"_{role}_at = _function_at(ROLE_TYPES[{role!r}])" for role in ROLE_ABI))
    stubs = "\n\n".join(_stub(role) for role in ROLE_ABI)
    intrinsic = inspect.getsource(_solvers._function_at)
    g = "\n".join(f"G_{k} = {v}" for k, v in G.items())
    r = "\n".join(f"R_{k} = {v}" for k, v in R.items())
    abi = "ROLE_ABI = {\n" + "".join(f"    {k!r}: {v!r},\n" for k, v in ROLE_ABI.items()) + "}\n"
    return _HEADER.format(version=__version__) + f"DIGEST = {_sources_digest(GENERIC_FILES)!r}\n\n" + _IMPORTS + "\n\n" + intrinsic + f"""

{abi}
#: where off holds the run-time constants (G_*) and the kernels' addresses (R_*), and its length
{g}
{r}
N_OFF_G = {N_OFF_G}
N_OFF = {len(layout.PARAMS) + 1}

{_TYPE_NAMES}
{abi_types}


{stubs}

""" + "\n\n".join(_decorated(name, text) for name, text in folded.items()) + _ENTRIES


def _unused_slices_dropped(text: str) -> str:
    """A function's source without the parameter slices (``sp = P[off[8]:off[9]]``) that nothing
    reads once the constants are folded (the state observer's guards, which no covered loop has)."""
    tree = ast.parse(text)
    fn = tree.body[0]
    loaded = {n.id for n in ast.walk(fn) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
    fn.body = [st for st in fn.body if not (
        isinstance(st, ast.Assign) and len(st.targets) == 1 and isinstance(st.targets[0], ast.Name)
        and st.targets[0].id not in loaded and isinstance(st.value, ast.Subscript)
        and isinstance(st.value.value, ast.Name) and st.value.value.id == "P")] or [ast.Pass()]
    return ast.unparse(tree)


_EVALUATE_DOC = """The template's evaluate (fuzzydob/engine/_rhs_template.py) for the guards' signs mode (held) or the live
    regimes (held false), its structure constants read from off (G_*) and its kernels called at their addresses (R_*)."""


def _decorated(name: str, text: str) -> str:
    deco = ('@njit(cache=True, _nrt=False, forceinline=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)'
            if name == "evaluate" else '@njit(cache=True, _nrt=False, inline="always")')
    tree = ast.parse(text)
    fn = tree.body[0]
    fn.decorator_list = []
    if name == "evaluate":
        fn.body[0] = ast.Expr(ast.Constant(_EVALUATE_DOC))
    return deco + "\n" + ast.unparse(tree) + "\n"


def _unknown_names(tree) -> set:
    """The structure constants (the flags of ``codegen.FLAGS``, the layout's sizes and bounds) a
    function still names: each must have been folded or moved to ``off``."""
    from . import codegen

    known_consts = set(_layout_constants()) | set(codegen.FLAGS) | {f"N_{b}" for b in layout.BLOCKS} | {
        f"B_{b}" for b in layout.BLOCKS} | {"N_S", "N_SIG"}
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and n.id in known_consts}


_HEADER = """\
# The generic right-hand side, generated by fuzzydob {version} from fuzzydob/engine/_rhs_template.py by
# fuzzydob/engine/generic.py (python -m fuzzydob.front.generated writes it; a test checks it is current);
# do not edit.  It is the template's assembly with the sizes and the flags a structure may vary read
# from off (G_*) and every kernel called through its address (R_*): compiled once per installation, for every
# structure.  numba caches it by this file's own contents, so it imports nothing
# compiled.
"""

_IMPORTS = """\
import math

from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from fuzzydob.engine.solvers._solvers import ENTRY_TYPES
"""

#: The options of every compiled entry and wrapper the generated files define.
OPTIONS_LINE = '_OPTIONS = {"cache": True, "nogil": True, "no_cpython_wrapper": True, "no_cfunc_wrapper": True}\n'

_ENTRIES = '''

''' + OPTIONS_LINE + '''

@njit(ENTRY_TYPES[0], **_OPTIONS)
def evaluate_entry(t, s, P, off, wk, ds, sig, full, deriv, xm, tc, sees, u_held, g_min, mode, held, n_P, n_wk):
    o = carray(off, (N_OFF_G,))
    ns = o[G_N_S]
    nx = o[G_N_x]
    return evaluate_generic(t, carray(s, (ns,)), carray(P, (n_P,)), o, carray(wk, (n_wk,)), carray(ds, (ns,)),
                            carray(sig, (o[G_N_SIG] + nx,)), full, deriv, carray(xm, (nx,)), tc, sees, u_held, g_min,
                            carray(mode, (max(o[G_N_GUARD], 1),)), held)


@njit(ENTRY_TYPES[1], **_OPTIONS)
def guards_entry(t, s, P, off, out, n_P):
    o = carray(off, (N_OFF_G,))
    guards(t, carray(s, (o[G_N_S],)), carray(P, (n_P,)), o, carray(out, (max(o[G_N_GUARD], 1),)))


@njit(ENTRY_TYPES[2], **_OPTIONS)
def regime_entry(mode, P, off, n_P):
    o = carray(off, (N_OFF_G,))
    return regime_of(carray(mode, (max(o[G_N_GUARD], 1),)), carray(P, (n_P,)), o)


@njit(ENTRY_TYPES[3], **_OPTIONS)
def branch_entry(t, s, P, off, n_P):
    o = carray(off, (N_OFF_G,))
    return branch_at(t, carray(s, (o[G_N_S],)), carray(P, (n_P,)), o)


@njit(ENTRY_TYPES[4], **_OPTIONS)
def phi_entry(x, P, off, n_P):
    o = carray(off, (N_OFF_G,))
    return phi_sample(carray(x, (o[G_N_x],)), carray(P, (n_P,)), o)


@njit(ENTRY_TYPES[5], **_OPTIONS)
def update_entry(s, phi_prev, phi_new, h, P, off, n_P):
    o = carray(off, (N_OFF_G,))
    discrete_update(carray(s, (o[G_N_S],)), phi_prev, phi_new, h, carray(P, (n_P,)), o)


@njit(ENTRY_TYPES[6], **_OPTIONS)
def actuator_guards_entry(t, s, P, off, u, out, n_P):
    o = carray(off, (N_OFF_G,))
    actuator_guards(t, carray(s, (o[G_N_S],)), carray(P, (n_P,)), o, u, carray(out, (max(o[G_N_GUARD], 1),)))


#: In the order of the solvers' F_* indices.
ENTRIES = (evaluate_entry, guards_entry, regime_entry, branch_entry, phi_entry, update_entry, actuator_guards_entry)
'''


def abi_arguments(role: str) -> tuple[list[str], list[str]]:
    """A wrapper's parameters for ``role``'s binary interface (an array as its address ``p`` and
    length ``n``, a float ``v``) and the arguments it passes its kernel (an array made one again)."""
    params, passed = [], []
    for i, a in enumerate(ROLE_ABI[role][0]):
        params += [f"p{i}", f"n{i}"] if a == "a" else [f"v{i}"]
        passed.append(f"carray(p{i}, (n{i},))" if a == "a" else f"v{i}")
    return params, passed


def _wrapper(role: str, kernel) -> tuple[str, str]:
    """The import of ``kernel`` and its wrapper for ``role``'s binary interface (an array arrives
    as its address and length and is made an array again)."""
    from . import codegen

    line = codegen._import_line(role, kernel).rsplit(" as ", 1)[0] + f" as _k_{role}"
    result = ROLE_ABI[role][1]
    params, passed = abi_arguments(role)
    if isinstance(kernel, Sized):
        passed.append(repr(kernel.shape))
    call = f"_k_{role}({', '.join(passed)})"
    body = call if result == "-" else f"return {call}"
    return line, f"@njit(ROLE_TYPES[{role!r}], **_OPTIONS)\ndef {role}({', '.join(params)}):\n    {body}\n"


def wrappers_source(kernels: dict) -> str:
    """The source of the module of wrappers of ``kernels`` (role -> kernel), each compiled on
    import for its role's one signature (:data:`ROLE_ABI`)."""
    parts = [_wrapper(role, kernel) for role, kernel in kernels.items()]
    imports = "\n".join(line for line, _ in parts)
    defs = "\n\n".join(d for _, d in parts)
    return (f"# Kernels for the generic right-hand side, generated by fuzzydob {__version__} "
            "(fuzzydob/engine/generic.py); do not edit.\n"
            "from numba import carray, njit\n\n"
            f"from {__name__} import ROLE_TYPES\n{imports}\n\n"
            f"{OPTIONS_LINE}\n\n{defs}")


_LOCK = threading.RLock()
_LOADED: dict = {}


#: The files :func:`source` reads (``codegen`` writes out the template's markers, ``specialise`` folds
#: with helpers of ``inline``): the generic module is current while its DIGEST is theirs.
GENERIC_FILES = ("engine/_rhs_template.py", "engine/generic.py", "engine/codegen.py", "engine/specialise.py",
                 "engine/inline.py", "engine/solvers/_solvers.py", "layout.py")


def module():
    """The generic module, compiled once per installation: ``solvers/_generic.py`` (numba caches it
    beside the package, or where that folder cannot be written, a copy in the kernel cache); where
    that file is older than what it is made from (an edited template), its current source in the
    kernel cache instead, compiled once per cache folder."""
    from . import codegen

    loaded = _LOADED.get("module")
    if loaded is not None:
        return loaded
    with _LOCK:
        if "module" not in _LOADED:
            digest = _sources_digest(GENERIC_FILES)
            if digest is not None and _declared(PATH).get("DIGEST") == digest:
                _LOADED["module"] = codegen.package_module(MODULE, "generic", compiles_on_import=True)
            else:
                log.info("%s is older than the template (python -m fuzzydob.front.generated writes it): "
                         "the generic right-hand side compiles in the kernel cache", PATH.name)
                text = source()
                _LOADED["module"] = codegen.import_compiling(codegen.named("generic", text), text,
                                                             "once per cache folder, while the package's is stale")
        return _LOADED["module"]


def _wrappers(loop) -> dict:
    """Each role's compiled wrapper: a built-in kernel's from the package (:data:`BUILTIN`, compiled
    once per installation), the others' from one module per slot in the kernel cache (shared by
    every structure whose component in that slot has the same kernels)."""
    from . import codegen
    from .solvers.common import _address

    kernels = codegen.structure(loop)
    builtin = builtin_module()
    packaged, by_slot = {}, {}
    for role in ROLE_ABI:
        kernel = kernels[role]
        fn = None if isinstance(kernel, Sized) else kernel.py_func
        wrapper = None if builtin is None or fn is None else builtin.WRAPPERS.get((role, fn.__module__, fn.__name__))
        if wrapper is not None:
            packaged[role] = wrapper
        else:
            by_slot.setdefault(codegen.ROLES[role], {})[role] = kernel
    out = dict(zip(packaged, _packaged_addresses(list(packaged.items()))))
    for ks in by_slot.values():
        src = wrappers_source(ks)
        mod = codegen.import_compiling(codegen.named("roles", src), src,
                                       "the first run of a structure with these kernels, on the generic right-hand side")
        out.update({role: _address(getattr(mod, role)) for role in ks})
    return out


def _packaged_addresses(wrappers: list) -> list:
    """The addresses of the package's wrappers, ``(role, wrapper)`` pairs; those not compiled yet
    compile now, once per installation, with one note for all of them."""
    from .solvers.common import _cached, address

    new = sum(1 for _, w in wrappers if not w.overloads and not _cached(w))
    with cache.compile_note(f"the wrappers of {new} built-in kernels",
                            "once per installation; later runs load them from numba's cache", new > 0):
        return [address(w, ROLE_TYPES[role], say=False) for role, w in wrappers]


class Structure:
    """A structure on the generic right-hand side: what the solvers read of it (``lp``), the end of
    ``off`` after its parameters' offsets (sizes, flags and the kernels' addresses), and the sizes
    of its workspaces."""

    def __init__(self, loop):
        from . import codegen
        from .solvers import _solvers as S
        from .solvers.common import _address

        gm = module()
        flags = codegen.flags(loop)
        sizes, bounds = loop.sizes, layout.block_slices(loop.sizes)
        names = layout.signals(loop.actuator is not None)
        self.n_s, self.n_x, self.n_w, self.n_sig = sum(sizes.values()), loop.n, sizes["W_hat"], len(names)
        self.n_guard = loop.n_guards
        lp = np.zeros(S.N_LP, dtype=np.int64)
        lp[: len(gm.ENTRIES)] = [_address(entry) for entry in gm.ENTRIES]
        for index, value in ((S.S_NS, self.n_s), (S.S_NX, self.n_x), (S.S_NSIG, self.n_sig),
                             (S.S_NGUARD, self.n_guard), (S.S_NGUARD_S, flags["N_GUARD_S"]), (S.S_BX0, bounds["x"][0]),
                             (S.S_BETA1, bounds["eta"][1]), (S.S_MEASURED, flags["MEASURED"]),
                             (S.S_DISCRETE, flags["DISCRETE"]), (S.S_SIG_U, names.index("u")),
                             (S.S_SIG_G, names.index("g")), (S.S_SIG_BRANCH, names.index("branch")),
                             (S.S_NGUARD_A, flags["N_GUARD_A"])):
            lp[index] = int(value)
        base = len(layout.PARAMS) + 1
        tail = np.zeros(N_OFF_G - base, dtype=np.int64)
        values = {**flags, "N_S": self.n_s, "N_x": self.n_x, "N_W_hat": self.n_w, "N_u_a": sizes["u_a"],
                  "N_chi": sizes["chi"], "N_SIG": self.n_sig, "N_GUARD": self.n_guard}
        for name in RUNTIME:
            if name.startswith("B_"):
                tail[G[name] - base: G[name] - base + 2] = bounds[name[2:]]
            else:
                tail[G[name] - base] = int(values[name])
        for role, pointer in _wrappers(loop).items():
            tail[R[role] - base] = pointer
        self.lp, self.tail = lp, tail
        self.fixed_work_rows, self.work_rows, self.n_ctx = S.FIXED_WORK_ROWS, S.WORK_ROWS, S.N_CTX

    def wk_size(self, n_basis_scratch: int) -> int:
        """The right-hand side's workspace, as the structure's own (``_rhs_template.wk_size``)."""
        return 3 * self.n_x + 2 + self.n_w + n_basis_scratch

    def fixed_work_shape(self, wk_len: int) -> tuple[int, int]:
        """The fixed-step solvers' workspace, as the structure's own (``_entries_template.fixed_work_shape``)."""
        return (self.fixed_work_rows, max(self.n_s, self.n_sig + self.n_x, wk_len, max(self.n_guard, 1)))

    def work_shape(self, wk_len: int) -> tuple[int, int]:
        """The adaptive solver's workspace, as the structure's own (``_entries_template.work_shape``)."""
        return (self.work_rows, max(self.n_s, self.n_sig + self.n_x, wk_len, self.n_guard + 2, self.n_ctx))

    def off(self, off: np.ndarray) -> np.ndarray:
        """The offsets of a run's parameters followed by the structure's tail."""
        return np.concatenate([off, self.tail])


_STRUCTURES: dict = {}
_RUNS: dict = {}  # the steps this process has run each structure on the generic right-hand side
_COUNT_LOCK = threading.Lock()


def structure(loop) -> Structure:
    """The :class:`Structure` of ``loop`` (once per structure and process)."""
    from . import codegen

    key = codegen.structure_key(loop)
    found = _STRUCTURES.get(key)
    if found is None:
        with _LOCK:
            found = _STRUCTURES.get(key) or _STRUCTURES.setdefault(key, Structure(loop))
    return found


#: The steps a structure runs on the generic right-hand side in one process, its runs added up,
#: before its own code compiles: a run there takes about twice as long (2.07x for Example 1 on RK4,
#: 14 ms more for its 30,000 steps: bench/bench_example1.py), so this many steps cost about 0.15 s
#: more, a tenth of compiling the structure's own code (about a second and a half): a sweep of many
#: runs pays little.
GENERIC_STEPS = 300_000


def choose(loop, settings) -> str:
    """Which right-hand side a run of ``loop`` uses (fixed-step or dopri5; a batch always runs the
    structure's own): the structure's ``"own"`` where its code is ready (loaded in this process, or
    compiled in the kernel cache when the process first met the structure), or where this run would
    take the structure past :data:`GENERIC_STEPS` in this process; else the ``"generic"`` one, which
    compiles only the wrappers of the kernels it has not met.  The count is per process: a
    structure that only ever runs in short processes (single ``fuzzydob run`` commands) stays on
    the generic side."""
    from . import codegen

    key = codegen.structure_key(loop)
    with _COUNT_LOCK:
        before = _RUNS.get(key)
        steps = (before or 0) + settings.n_steps + 1
        if steps > GENERIC_STEPS or (key, "entries") in codegen._LOADED:
            return "own"
        if before is None and codegen.own_ready(loop):  # looked up once per structure and process
            return "own"
        _RUNS[key] = steps
        return "generic"


def entries(loop, settings, tier: str | None, solvers) -> tuple:
    """What a solver calls for ``loop``: ``(module, lp, P, off)``, the structure's own entries
    (``tier="own"``) or the generic right-hand side's (``"generic"``; None: as
    :func:`choose` decides), with the run's numbers; ``module`` gives the workspace's
    sizes (``wk_size``, ``work_shape``, ``fixed_work_shape``)."""
    from . import codegen
    from .solvers.common import structure_array

    if tier is None:
        tier = choose(loop, settings)
    P, off = codegen.pack(loop)
    if tier == "generic":
        module = structure(loop)
        return module, module.lp, P, module.off(off)
    if tier == "own":
        module = codegen.load_solver(loop, "entries")
        return module, structure_array(module, solvers), P, off
    raise ValueError(f"tier: 'own' or 'generic', got {tier!r}")


# --- the built-in components' wrappers, compiled once per installation ----------------------------------

#: The package's module of wrappers of the built-in components' kernels (those without a shape):
#: each compiles at its first use, once per installation.  Written by :func:`write` with the
#: generic module.
BUILTIN = "fuzzydob.engine.solvers._builtin_roles"
BUILTIN_PATH = Path(__file__).parent / "solvers" / "_builtin_roles.py"


def _wrapper_name(role: str, module: str, name: str) -> str:
    return f"{role}__{module.rsplit('.', 1)[-1]}_{name.lstrip('_')}"


def _sources_digest(files) -> str | None:
    """A digest of the package's ``files`` (paths from its folder); None where one is missing."""
    h = hashlib.sha256()
    for rel in files:
        try:
            data = (cache.PACKAGE_ROOT / rel).read_bytes()
        except OSError:
            return None
        h.update(rel.encode())
        h.update(data)
    return h.hexdigest()[:16]


def _declared(path: Path) -> dict:
    """The literal assignments at the top of a generated file (``DIGEST``, ``FILES``), read
    without importing it: an import would run its imports of kernels that may be gone."""
    out = {}
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"))
    except (OSError, SyntaxError):
        return out
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            try:
                out[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                continue
    return out


def builtin_module():
    """The package's wrappers of built-in kernels, or None where the file is older than the files
    it was made from (an edited, renamed or removed kernel): then every wrapper compiles in the
    kernel cache instead."""
    import importlib

    if "builtin" not in _LOADED:
        with _LOCK:
            if "builtin" not in _LOADED:
                declared = _declared(BUILTIN_PATH)
                files = declared.get("FILES")
                digest = _sources_digest(files) if isinstance(files, tuple) else None
                current = digest is not None and declared.get("DIGEST") == digest
                if not current:
                    log.info("%s is older than the kernels it wraps (python -m fuzzydob.front.generated writes it): "
                             "their wrappers compile in the kernel cache", BUILTIN_PATH.name)
                _LOADED["builtin"] = importlib.import_module(BUILTIN) if current else None
    return _LOADED["builtin"]


def build() -> float:
    """Compile (or load from numba's cache) what the package compiles once per installation: the
    solvers, the generic right-hand side and the wrappers of the built-in kernels.  Returns the
    seconds it took."""
    import time

    from . import codegen
    from .solvers import common

    started = time.perf_counter()
    solvers = codegen.solvers()
    for fn, fntype in ((solvers.integrate, solvers.INTEGRATE_TYPE), (solvers.integrate_fixed, solvers.INTEGRATE_FIXED_TYPE)):
        common.address(fn, fntype)
    module()
    builtin = builtin_module()
    if builtin is not None:
        _packaged_addresses([(role, wrapper) for (role, _, _), wrapper in builtin.WRAPPERS.items()])
    return time.perf_counter() - started
