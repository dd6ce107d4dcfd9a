"""The interfaces of the closed loop's components, each documented once.

A component is a frozen dataclass (derive a variant with ``dataclasses.replace``) with a plain
numpy evaluation of its equations and, for the compiled loop, ``kernels()`` (the numba twins of
those methods, by role, each citing the same equation) and ``params()`` (its numbers as one float
array, in the order its kernels read them).  The disturbance observers' interface is
:class:`fuzzydob.system.dob.base.AbstractDisturbanceObserver`; what the controller sees,
:class:`fuzzydob.system.sensing.base.AbstractSensor`.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit


#: The metadata of a field that an experiment file names only when it differs from its default (a
#: field added later, so that the files of earlier experiments are written as they were).
WHEN_SET = {"written": "when-set"}


def hurwitz_roots(coefficients) -> tuple[bool, np.ndarray]:
    """``(is Hurwitz, roots)`` of the polynomial with ``coefficients``, highest power first.

    Strictly in the left half-plane: a root on the imaginary axis (``s^3 + s^2 + s + 1`` is
    ``(s + 1)(s^2 + 1)``) comes out of ``np.roots`` with a real part of about ``-1e-16``, so the
    test allows for that rounding."""
    roots = np.roots(coefficients)
    scale = max(1.0, float(np.max(np.abs(roots)))) if roots.size else 1.0
    return bool(roots.size == 0 or np.max(roots.real) < -1e-9 * scale), roots


@dataclass(frozen=True)
class Sized:
    """A kernel compiled for the integer sizes ``shape`` of its component (a number of rules, of
    sinusoids, of polynomial coefficients): ``kernel(*args, shape)``.

    ``component.kernels()`` may give one for any role.  The generated code calls it with the role's
    arguments and ``shape`` written in as a constant, so that the kernel's loops over those sizes
    have known lengths and unroll as in hand-written code (Example 1 ran 1.5x slower than a
    hand-fused loop with the lengths read from the parameters at run time).  The shape is part
    of the loop's structure: loops that differ in it compile apart, as they already do in the
    sizes of the state's blocks.  Called from Python, it runs ``kernel`` with its shape appended.
    """

    kernel: Any
    shape: tuple[int, ...]

    def __post_init__(self):
        object.__setattr__(self, "shape", tuple(int(v) for v in self.shape))

    def __call__(self, *args):
        return self.kernel(*args, self.shape)


@dataclass(frozen=True)
class Layout:
    """Where a component's numbers sit in the flat array its kernels read (``cp``, ``dp``, ...),
    by name: each field at a fixed offset with its length, a field of variable length last.

    The order is written once, here: ``params()`` writes the numbers through :meth:`pack`, and
    the kernels read them through offsets taken by name (``_C1 = LAYOUT["c1"]``, then
    ``cp[_C1]``), module constants that numba compiles in as literals, so the machine code is
    that of ``cp[0]``.  ``Layout("c1", "gamma", ("W", 3), ("P", None))``: one number each for
    ``c1`` and ``gamma``, three for ``W``, the rest ``P``.
    """

    fields: tuple[tuple[str, int | None], ...]

    def __init__(self, *fields):
        pairs = tuple((f, 1) if isinstance(f, str) else (str(f[0]), None if f[1] is None else int(f[1])) for f in fields)
        names = [name for name, _ in pairs]
        if len(set(names)) != len(names):
            raise ValueError(f"Layout: a name appears twice in {names}")
        if any(length is None for _, length in pairs[:-1]):
            raise ValueError("Layout: only the last field may have a variable length")
        object.__setattr__(self, "fields", pairs)

    def __getitem__(self, name: str) -> int:
        """The offset of field ``name``."""
        offset = 0
        for field, length in self.fields:
            if field == name:
                return offset
            offset += length or 0
        raise KeyError(f"{name!r} is not a field of {[f for f, _ in self.fields]}")

    @property
    def size(self) -> int | None:
        """The number of numbers, ``None`` when the last field has a variable length."""
        return None if self.fields and self.fields[-1][1] is None else sum(length for _, length in self.fields)

    def pack(self, **values) -> np.ndarray:
        """The numbers of every field, in order: a number for a field of length 1, else a sequence
        of its length (any length for a variable last field)."""
        if set(values) != {name for name, _ in self.fields}:
            raise ValueError(f"Layout.pack: needs {[f for f, _ in self.fields]}, got {sorted(values)}")
        out = []
        for name, length in self.fields:
            v = np.atleast_1d(np.asarray(values[name], dtype=float)).ravel()
            if length is not None and v.size != length:
                raise ValueError(f"Layout.pack: {name} has {v.size} numbers, its field {length}")
            out.extend(v.tolist())
        return np.array(out, dtype=float)


class AbstractComponent(abc.ABC):
    """What every component of a loop has: a ``kind`` (its ``type`` in files), kernels, numbers."""

    #: The component's name in experiment files (``type = "..."``).
    kind: ClassVar[str]
    #: Whether an experiment file may leave out the component's ``n``, which then is the plant's order.
    n_from_plant: ClassVar[bool] = False

    @abc.abstractmethod
    def kernels(self) -> dict:
        """The compiled twins of the component's methods, by role (see ``engine.codegen.ROLES``):
        numba functions, or :class:`Sized` ones."""

    @abc.abstractmethod
    def params(self) -> np.ndarray:
        """The component's numbers as its kernels read them: run-time data, never compiled in."""

    def structure_flags(self, n: int) -> dict[str, bool | int]:
        """The structure constants of the generated right-hand side that this component decides,
        by name (``engine/_rhs_template.py`` branches on them; ``n``: the plant's order): none by
        default.  They are part of the structure, so they must depend on the component's kind and
        sizes only, never on its numbers."""
        return {}


@njit(cache=True, inline="always")
def _no_aux_dot(chi, g, delta, cp):
    return 0.0


@njit(cache=True, inline="always")
def _no_aux_error(e_f, chi, cp):
    return e_f


class AbstractPlant(AbstractComponent):
    """A plant of the class (1): ``x_i' = x_(i+1)`` for ``i < n``, ``x_n' = f(x) + g(x) u + d``.

    Roles of its kernels: ``plant_f(x, pp)`` and ``plant_g(x, pp)``.  Every plant has an
    attribute (a field, a property or a class constant) ``n: int``, its order.
    """

    @abc.abstractmethod
    def f(self, x) -> float:
        """``f(x)``, unknown to the controller (approximated by the fuzzy system (6))."""

    @abc.abstractmethod
    def g(self, x) -> float:
        """The known control gain ``g(x)``, which must not vanish."""

    # --- guards: where f or g is not smooth (the adaptive solver's events) -------------------
    #: Names of the guard functions of ``f`` and ``g`` (an ``abs``, ``sign``, ``min``...): between
    #: two sign changes of every guard, both are smooth.  Roles of their kernels:
    #: ``plant_guards(x, pp, out)``, ``plant_f_held(mode, x, pp)``, ``plant_g_held(mode, x, pp)``
    #: (``mode[k]``, +1 or -1: the side of guard k held over a step).  None by default.
    guard_names: ClassVar[tuple[str, ...]] = ()

    @property
    def n_guards(self) -> int:
        return len(self.guard_names)

    def structure_flags(self, n: int) -> dict[str, bool | int]:
        return {"N_GUARD_P": self.n_guards}

    def guards(self, x) -> np.ndarray:
        """The guard values at ``x`` (numpy twin of ``plant_guards``)."""
        return np.zeros(0)

    def default_kernels(self) -> dict:
        """The kernels of the optional roles a plant without guards need not give."""
        return {"plant_guards": _no_plant_guards, "plant_f_held": _no_plant_held, "plant_g_held": _no_plant_held}


class AbstractDisturbance(AbstractComponent):
    """A compounded disturbance ``d(x, t) = D + eps`` (2) satisfying Assumption 1.

    It may own internal states ``eta`` (the block ``eta`` of the state vector).  Roles of its
    kernels: ``dist_eta_dot``, ``dist_d``, ``dist_D``, ``dist_phi``, ``dist_phi_dot``,
    ``dist_branch``.
    """

    @property
    @abc.abstractmethod
    def n_eta(self) -> int:
        """Size of the block ``eta``."""

    @property
    @abc.abstractmethod
    def state_names(self) -> tuple[str, ...]:
        """Names of the states in ``eta``."""

    @abc.abstractmethod
    def initial_state(self) -> np.ndarray:
        """``eta(0)``."""

    @abc.abstractmethod
    def eta_dot(self, x, t, eta) -> np.ndarray:
        """``eta'``."""

    @abc.abstractmethod
    def d(self, x, t, eta) -> float:
        """The disturbance ``d(x, t)`` acting on ``x_n'``."""

    @abc.abstractmethod
    def D(self, x, t, eta) -> float:
        """Its smooth part ``D`` of (2)."""

    @abc.abstractmethod
    def phi(self, x) -> float:
        """The bound ``phi(x) >= |D'|`` of Assumption 1."""

    @abc.abstractmethod
    def phi_dot(self, x) -> float:
        """``d phi / dt`` along ``x_i' = x_(i+1)``: the exact ``k_dot`` of (14)."""

    @abc.abstractmethod
    def phi_depends_on_last_state(self, n: int) -> bool:
        """Whether ``phi`` depends on ``x_n`` (then ``phi_dot`` has no closed form)."""

    @abc.abstractmethod
    def branch(self, x, t, eta) -> int:
        """The regime that selects ``eps``: a change is a switching event."""

    @abc.abstractmethod
    def thresholds(self) -> tuple[float, ...]:
        """Values of ``eta[0]`` where the regime changes (the plots draw them); ``()`` if none."""

    def check(self, n: int) -> None:
        """Raise ``ValueError`` naming the field if the disturbance does not fit an ``n``-state plant."""

    # --- guards: where the disturbance is not smooth (the adaptive solver's events) -------------
    #: Names of the guard functions, one per place where ``d``, ``phi`` or ``phi_dot`` is not
    #: smooth.  A guard's sign selects a regime or a side of a kink; between two sign changes every
    #: kernel is smooth.  None by default: the adaptive solver then integrates across them.
    guard_names: ClassVar[tuple[str, ...]] = ()

    @property
    def n_guards(self) -> int:
        return len(self.guard_names)

    def guards(self, x, t, eta) -> np.ndarray:
        """The guard values at ``(x, t, eta)`` (numpy twin of ``dist_guards``)."""
        return np.zeros(0)

    def regime(self, mode) -> int:
        """The regime selected by the signs ``mode`` of the guards (twin of ``dist_regime``)."""
        return 0

    #: Whether ``eta'`` has kinks at the guards too (then ``dist_eta_dot_held(mode, x, t, eta, dp,
    #: out)`` gives it on the held sides); the built-in rates are smooth.
    held_rates: ClassVar[bool] = False

    def structure_flags(self, n: int) -> dict[str, bool | int]:
        return {"N_GUARD_D": self.n_guards, "HELD_RATES": self.held_rates and self.n_guards > 0}

    def default_kernels(self) -> dict:
        """The kernels of the optional roles a disturbance without guards need not give."""
        return {"dist_guards": _no_guards, "dist_regime": _no_regime, "dist_d_held": _no_held_d,
                "dist_phi_held": _no_held_phi, "dist_phi_dot_held": _no_held_phi, "dist_eta_dot_held": _no_held_rates}


@njit(cache=True, inline="always")
def _no_guards(x, t, eta, dp, out):
    """No guard (never called: the generated code prunes the calls when ``N_GUARD = 0``)."""
    pass


@njit(cache=True, inline="always")
def _no_regime(mode, dp):
    return 0.0


@njit(cache=True, inline="always")
def _no_held_d(mode, x, t, eta, dp):
    return 0.0


@njit(cache=True, inline="always")
def _no_held_phi(mode, x, dp):
    return 0.0


@njit(cache=True, inline="always")
def _no_held_rates(mode, x, t, eta, dp, out):
    pass


@njit(cache=True, inline="always")
def _no_plant_guards(x, pp, out):
    """No guard (never called: the generated code prunes the calls when the plant has none)."""
    pass


@njit(cache=True, inline="always")
def _no_plant_held(mode, x, pp):
    return 0.0


class AbstractReference(AbstractComponent):
    """A reference ``y_d(t)`` with its derivatives (Assumption 2).  Role: ``reference(t, rp, out)``."""

    @abc.abstractmethod
    def derivatives(self, t: float, order: int) -> np.ndarray:
        """``[y_d(t), y_d'(t), ..., y_d^(order)(t)]``."""

    def check(self, n: int) -> None:
        """Raise ``ValueError`` if the derivatives up to order ``n`` are not available."""

    def kernels_up_to(self, order: int) -> dict:
        """The kernels as a loop of order ``n = order`` calls them: ``out`` has ``order + 1``
        entries (``y_d`` to ``y_d^(n)``, what (3), (4) and (7) read).  :meth:`kernels` by default;
        a reference whose kernel can do with less to compile overrides it."""
        return self.kernels()

    # --- guards: where y_d or a derivative is not smooth in t (the adaptive solver's events) ----
    #: Names of the guard functions of ``t`` (Assumption 2 wants none; an ``abs`` or ``sign`` in an
    #: expression reference makes them).  Roles: ``reference_guards(t, rp, out)`` and
    #: ``reference_held(mode, t, rp, out)``, the derivatives on the held sides.  None by default.
    guard_names: ClassVar[tuple[str, ...]] = ()

    @property
    def n_guards(self) -> int:
        return len(self.guard_names)

    def structure_flags(self, n: int) -> dict[str, bool | int]:
        return {"N_GUARD_R": self.n_guards}

    def guards(self, t: float) -> np.ndarray:
        """The guard values at ``t`` (numpy twin of ``reference_guards``)."""
        return np.zeros(0)

    def default_kernels(self) -> dict:
        """The kernels of the optional roles a reference without guards need not give."""
        return {"reference_guards": _no_reference_guards, "reference_held": _no_reference_held}


@njit(cache=True, inline="always")
def _no_reference_guards(t, rp, out):
    pass


@njit(cache=True, inline="always")
def _no_reference_held(mode, t, rp, out):
    pass


class AbstractController(AbstractComponent):
    """The control side of the loop: a control law for ``u`` and the adaptation of the fuzzy
    weights ``W_hat`` (the block ``W`` of the state vector), as (8) and (9) are.

    Roles of its kernels: ``control(e_f, W_phi, D_hat, Y_d, g, cp)``, returning ``u``, and
    ``adaptation(e_f, varphi, W_hat, cp, Gm, out)``, writing ``W_hat'``; ``cp`` is
    :meth:`params`, ``Gm`` is :meth:`Gamma_param` row by row.
    """

    @abc.abstractmethod
    def u(self, e_f: float, W_phi: float, D_hat: float, Y_d: float, g: float) -> float:
        """The control input from the filtered error, ``W_hat^T varphi``, the estimate ``D_hat``,
        the reference term ``Y_d`` and the known gain ``g(x)``."""

    @abc.abstractmethod
    def W_hat_dot(self, e_f: float, phi, W_hat) -> np.ndarray:
        """The weights' rate ``W_hat'``."""

    @property
    @abc.abstractmethod
    def Gamma_matrix(self) -> np.ndarray | None:
        """The adaptation gain as a matrix, or ``None`` when it is a scalar times identity."""

    @abc.abstractmethod
    def Gamma_param(self) -> np.ndarray:
        """The matrix adaptation gain as its kernels read it (``0 x 0`` when there is none)."""

    # --- with an actuator (fuzzydob.system.actuator): the remedies of input constraints ------
    #: Whether the command is the actuator's dead-zone inverse of the control law's output.
    dead_zone_inverse: ClassVar[bool] = False

    def structure_flags(self, n: int) -> dict[str, bool | int]:
        return {"DZ_INVERSE": self.dead_zone_inverse}

    @property
    def n_chi(self) -> int:
        """Size of the auxiliary (anti-windup) state ``chi`` the controller owns (the block
        ``chi``): 0 by default.  Role of its kernel: ``aux_dot(chi, g, delta, cp)``, ``chi'`` from
        ``g`` and the input deficit ``delta = u_applied - u``, and ``aux_error(e_f, chi, cp)``,
        the filtered error (8) then reads (:meth:`errors`; (9) reads ``e_f - chi``)."""
        return 0

    def chi_dot(self, chi, g: float, delta: float) -> np.ndarray:
        """``chi'`` (numpy twin of ``aux_dot``)."""
        return np.zeros(0)

    def errors(self, e_f: float, chi) -> tuple[float, float]:
        """The filtered errors that (8) and (9) read (``aux_error`` is the first): ``e_f`` both."""
        return e_f, e_f

    def default_kernels(self) -> dict:
        """The kernel of the optional role a controller without an auxiliary state need not give."""
        return {"aux_dot": _no_aux_dot, "aux_error": _no_aux_error}
