"""Components from plain Python functions, compiled with numba.

``FunctionPlant(n=2, f=my_f, g=my_g)`` with ``my_f(x) -> float`` (``x`` a numpy array, ``x[0]``
is ``x_1``) and ``FunctionDisturbance(d=my_d, phi=my_phi)`` with ``my_d(x, t)`` and
``my_phi(x)``.  Each function is compiled with numba when the component is built; one that numba
cannot compile is reported by name with numba's reason.  The plain Python functions are what
:meth:`ClosedLoop.evaluate` calls, so the compiled loop is checked against them like any other.

A function defined at the top level of an importable module (or of the script being run) is
compiled once and cached on disk like the built-in kernels; any other (a lambda, a closure, a
function typed at the prompt) works too but is compiled again in each new process.
"""

from __future__ import annotations

import hashlib
import sys
import types
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import numba
import numpy as np
from numba import types as nbt

from ..engine import cache
from ..system.base import AbstractDisturbance, AbstractPlant
from ..system.disturbances import STATELESS, _zero_phi_dot

_X = nbt.float64[::1]


def _compile_check(path: str, fn: Any, signature: tuple) -> None:
    if not callable(fn):
        raise ValueError(f"{path}: must be a Python function, got {fn!r}")
    try:
        numba.njit(fn).compile(signature)
    except Exception as exc:  # numba reports typing and lowering problems with many classes
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip() and not ln.startswith(("-", "File", "During"))]
        reason = "; ".join(lines[:3]) or type(exc).__name__
        name = getattr(fn, "__qualname__", repr(fn))
        raise ValueError(f"{path}: the function {name!r} could not be compiled with numba: {reason}") from None


def _importable(fn) -> tuple[str, str] | None:
    module, qualname = getattr(fn, "__module__", None), getattr(fn, "__qualname__", "")
    if not module or "<" in qualname or "." in qualname:
        return None
    mod = sys.modules.get(module)
    return (module, qualname) if mod is not None and getattr(mod, qualname, None) is fn else None


def _wrapper_module(functions: dict[str, tuple[Callable, str]]) -> types.ModuleType:
    """A module of kernels ``name(args) -> fn(call args)``; ``functions`` maps a kernel name to
    (user function, "signature -> call")."""
    head, body, key = ["from numba import njit", ""], [], hashlib.sha256()
    for name, (fn, sig) in functions.items():
        if fn is None:
            continue
        where = _importable(fn)
        if where is None:  # a registry module that lives in this process only
            reg = f"fuzzydob_fn_{id(fn):x}_{hashlib.sha256(repr(fn).encode()).hexdigest()[:8]}"
            sys.modules.setdefault(reg, types.ModuleType(reg)).fn = fn
            where = (reg, "fn")
        # the function's source and its whole module: a changed helper it calls is a change too
        key.update(cache.function_fingerprint(fn).encode())
        head.append(f"from {where[0]} import {where[1]} as _user_{name}")
        head.append(f'_jit_{name} = njit(inline="always")(_user_{name})')
        args, call = sig.split(" -> ")
        body.append(f'@njit(cache=True, inline="always")\ndef {name}({args}):\n    return _jit_{name}({call})\n')
    source = "\n".join(head) + "\n\n\n" + "\n\n".join(body)
    # the users' sources make the name: a changed function is a new module, so numba's cache of
    # a loop that inlined the old one is never reused
    key.update(source.encode())
    return cache.write_and_import(f"fuzzydob_fn_{key.hexdigest()[:16]}", source)


@dataclass(frozen=True)
class FunctionPlant(AbstractPlant):
    """``x_n' = f(x) + g(x) u`` with ``f(x)`` and ``g(x)`` plain Python functions."""

    n: int
    f_fn: Callable
    g_fn: Callable

    kind: ClassVar[str] = "python"

    def __post_init__(self):
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1:
            raise ValueError(f"plant.n: must be an integer >= 1, got {self.n!r}")
        _compile_check("plant.f", self.f_fn, (_X,))
        _compile_check("plant.g", self.g_fn, (_X,))

    def f(self, x) -> float:
        return float(self.f_fn(np.asarray(x, dtype=float)))

    def g(self, x) -> float:
        return float(self.g_fn(np.asarray(x, dtype=float)))

    def kernels(self) -> dict:
        module = _wrapper_module({"plant_f": (self.f_fn, "x, pp -> x"), "plant_g": (self.g_fn, "x, pp -> x")})
        return {"plant_f": module.plant_f, "plant_g": module.plant_g}

    def params(self) -> np.ndarray:
        return np.zeros(0)


@dataclass(frozen=True)
class FunctionDisturbance(AbstractDisturbance):
    """``d(x, t)``, its smooth part ``D(x, t)`` (default: ``d`` itself) and the bound ``phi(x)``
    on ``|D'|`` as Python functions; ``phi_dot(x)``, the exact ``d phi / dt``, is optional (without
    it the state-gain observer needs the sliding-mode differentiator).  No internal states: for
    integrals such as ``g(x_1, t)`` use an expression disturbance."""

    d_fn: Callable
    phi_fn: Callable
    D_fn: Callable | None = None
    phi_dot_fn: Callable | None = None

    kind: ClassVar[str] = "python"
    n_eta: ClassVar[int] = 0
    state_names: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self):
        _compile_check("disturbance.d", self.d_fn, (_X, nbt.float64))
        _compile_check("disturbance.phi", self.phi_fn, (_X,))
        if self.D_fn is not None:
            _compile_check("disturbance.D", self.D_fn, (_X, nbt.float64))
        if self.phi_dot_fn is not None:
            _compile_check("disturbance.phi_dot", self.phi_dot_fn, (_X,))

    def initial_state(self) -> np.ndarray:
        return np.zeros(0)

    def eta_dot(self, x, t, eta) -> np.ndarray:
        return np.zeros(0)

    def d(self, x, t, eta) -> float:
        return float(self.d_fn(np.asarray(x, dtype=float), float(t)))

    def D(self, x, t, eta) -> float:
        fn = self.D_fn or self.d_fn
        return float(fn(np.asarray(x, dtype=float), float(t)))

    def phi(self, x) -> float:
        return float(self.phi_fn(np.asarray(x, dtype=float)))

    def phi_dot(self, x) -> float:
        return 0.0 if self.phi_dot_fn is None else float(self.phi_dot_fn(np.asarray(x, dtype=float)))

    def phi_depends_on_last_state(self, n: int) -> bool:
        return self.phi_dot_fn is None

    def branch(self, x, t, eta) -> int:
        return 0

    def thresholds(self) -> tuple[float, ...]:
        return ()

    def kernels(self) -> dict:
        module = _wrapper_module({
            "dist_d": (self.d_fn, "x, t, eta, dp -> x, t"),
            "dist_D": (self.D_fn or self.d_fn, "x, t, eta, dp -> x, t"),
            "dist_phi": (self.phi_fn, "x, dp -> x"),
            "dist_phi_dot": (self.phi_dot_fn, "x, dp -> x"),
        })
        return {**STATELESS, "dist_d": module.dist_d, "dist_D": module.dist_D, "dist_phi": module.dist_phi,
                "dist_phi_dot": module.dist_phi_dot if self.phi_dot_fn else _zero_phi_dot}

    def params(self) -> np.ndarray:
        return np.zeros(0)
