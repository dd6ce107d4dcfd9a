"""Disturbance observers: estimates ``D_hat`` of the smooth part ``D`` of the disturbance (2).

Every observer has the same small interface: its states ``z``, its gain ``k`` (for the record),
the algebraic estimate ``D_hat(z, x, e_f)``, the state derivative ``z'``, the ``k_dot`` it uses,
and a discrete update after each integration step (only the sliding-mode differentiator of the
state-gain observer has one).  ``W_phi`` is ``W_hat^T varphi(x)``, ``gu`` is ``g(x) u`` and
``Y_d`` is the known term of (7).

``state-gain``      Section III, (14)-(16): ``k(x) = k0 + phi(x)``, ``k_dot`` by the chain rule.
``set-invariance``  Section IV, (28)-(29): constant ``c2``, no knowledge of ``phi``.
``constant-gain``   The classic nonlinear disturbance observer on ``x_n``, the baseline.
``none``            ``D_hat = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ..differentiators import LevantDifferentiator, _levant_step


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"observer.{name}: must be > 0, got {value}")


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"observer.{name}: must be finite, got {value}")


class _WithoutKdot:
    """Observers that use no ``k_dot``: no differentiator, no discrete update."""

    kdot: ClassVar[None] = None

    def k_dot(self, z, phi_dot: float) -> float:
        return phi_dot

    def update(self, z, phi_k: float, phi_next: float, h: float) -> np.ndarray:
        return np.asarray(z)


@dataclass(frozen=True)
class StateGainObserver:
    """Observer with state-dependent gain (Section III).

    ``zeta_hat' = -k [W_hat^T varphi + g u + k e_f + zeta_hat + Y_d] - k_dot e_f`` (14),
    ``k(x) = k0 + phi(x)`` (15), ``D_hat = zeta_hat + k(x) e_f`` (16; algebraic, see NOTES).
    ``phi`` comes from the disturbance.  ``k_dot`` is exact (the chain rule along
    ``x_i' = x_(i+1)``) unless ``kdot`` is a :class:`LevantDifferentiator`, whose two states then
    follow ``zeta_hat`` in ``z`` and whose estimate replaces it (Remark 5).
    """

    k0: float
    zeta_hat0: float = 10.0
    kdot: LevantDifferentiator | None = None

    kind: ClassVar[str] = "state-gain"
    uses_phi: ClassVar[bool] = True

    def __post_init__(self):
        _positive("k0", self.k0)
        _finite("zeta_hat0", self.zeta_hat0)
        if self.kdot is not None and not isinstance(self.kdot, LevantDifferentiator):
            raise ValueError(f"observer.kdot: must be a Levant differentiator or absent (exact), got {self.kdot!r}")

    @property
    def n_z(self) -> int:
        return 1 if self.kdot is None else 3

    @property
    def state_names(self) -> tuple[str, ...]:
        return ("zeta_hat",) if self.kdot is None else ("zeta_hat", *self.kdot.state_names)

    def initial_state(self, phi0: float = 0.0) -> np.ndarray:
        """``zeta_hat(0)``, then the differentiator's ``(k(0) - k0, 0)`` when there is one."""
        return np.array([self.zeta_hat0] if self.kdot is None else [self.zeta_hat0, phi0, 0.0])

    def gain(self, phi: float) -> float:
        """``k(x) = k0 + phi(x)`` (15)."""
        return self.k0 + phi

    def k_dot(self, z, phi_dot: float) -> float:
        """The ``k_dot`` used in (14): exact ``phi_dot``, or the differentiator's estimate."""
        return phi_dot if self.kdot is None else float(z[2])

    def d_hat(self, z, x, e_f, phi) -> float:
        """``D_hat = zeta_hat + k(x) e_f`` (16)."""
        return z[0] + self.gain(phi) * e_f

    def z_dot(self, z, x, e_f, phi, k_dot, W_phi, gu, Y_d) -> np.ndarray:
        """``zeta_hat'`` of (14); the differentiator's states move only in :meth:`update`."""
        k = self.gain(phi)
        return np.array([-k * (W_phi + gu + k * e_f + z[0] + Y_d) - k_dot * e_f] + [0.0] * (self.n_z - 1))

    def update(self, z, phi_k: float, phi_next: float, h: float) -> np.ndarray:
        """After a step of length ``h``: the differentiator's update from the samples of ``phi``."""
        if self.kdot is None:
            return np.asarray(z)
        return np.concatenate([z[:1], self.kdot.step(z[1:3], phi_k, phi_next, h)])

    def kernels(self) -> dict[str, str]:
        names = _kernel_names("state_gain")
        if self.kdot is not None:
            names["obs_k_dot"] = "fuzzydob.system.dob.observers:_levant_k_dot"
            names["obs_update"] = "fuzzydob.system.dob.observers:_levant_update"
        return names

    def params(self) -> np.ndarray:
        return np.array([self.k0, *(self.kdot.params() if self.kdot is not None else ())])


@dataclass(frozen=True)
class SetInvarianceObserver(_WithoutKdot):
    """Observer of Section IV, for unknown ``phi``.

    ``zeta_hat' = -c2 (W_hat^T varphi + g u + zeta_hat + c2 e_f + Y_d)`` (29; the printed
    ``W_tilde`` read as ``W_hat``) and ``D_hat = zeta_hat + c2 e_f`` from (28).
    """

    c2: float
    zeta_hat0: float = 10.0

    kind: ClassVar[str] = "set-invariance"
    n_z: ClassVar[int] = 1
    state_names: ClassVar[tuple[str, ...]] = ("zeta_hat",)
    uses_phi: ClassVar[bool] = False

    def __post_init__(self):
        _positive("c2", self.c2)
        _finite("zeta_hat0", self.zeta_hat0)

    def initial_state(self, phi0: float = 0.0) -> np.ndarray:
        return np.array([self.zeta_hat0])

    def gain(self, phi: float) -> float:
        return self.c2

    def d_hat(self, z, x, e_f, phi) -> float:
        """``D_hat = zeta_hat + c2 e_f``, from (28)."""
        return z[0] + self.c2 * e_f

    def z_dot(self, z, x, e_f, phi, k_dot, W_phi, gu, Y_d) -> np.ndarray:
        """``zeta_hat'`` of (29)."""
        return np.array([-self.c2 * (W_phi + gu + z[0] + self.c2 * e_f + Y_d)])

    def kernels(self) -> dict[str, str]:
        return _kernel_names("set_invariance")

    def params(self) -> np.ndarray:
        return np.array([self.c2])


@dataclass(frozen=True)
class ConstantGainObserver(_WithoutKdot):
    """Classic nonlinear disturbance observer on ``x_n`` with a constant gain ``L``.

    ``D_hat = z + L x_n`` and ``z' = -L (z + L x_n + W_hat^T varphi + g u)``: the baseline
    "observer of [10] with constant gain" of Example 1 (NOTES section 2).
    """

    L: float
    z0: float = 10.0

    kind: ClassVar[str] = "constant-gain"
    n_z: ClassVar[int] = 1
    state_names: ClassVar[tuple[str, ...]] = ("z",)
    uses_phi: ClassVar[bool] = False

    def __post_init__(self):
        _positive("L", self.L)
        _finite("z0", self.z0)

    def initial_state(self, phi0: float = 0.0) -> np.ndarray:
        return np.array([self.z0])

    def gain(self, phi: float) -> float:
        return self.L

    def d_hat(self, z, x, e_f, phi) -> float:
        return z[0] + self.L * x[-1]

    def z_dot(self, z, x, e_f, phi, k_dot, W_phi, gu, Y_d) -> np.ndarray:
        return np.array([-self.L * (z[0] + self.L * x[-1] + W_phi + gu)])

    def kernels(self) -> dict[str, str]:
        return _kernel_names("constant_gain")

    def params(self) -> np.ndarray:
        return np.array([self.L])


@dataclass(frozen=True)
class NoObserver(_WithoutKdot):
    """No disturbance compensation: ``D_hat = 0``."""

    kind: ClassVar[str] = "none"
    n_z: ClassVar[int] = 0
    state_names: ClassVar[tuple[str, ...]] = ()
    uses_phi: ClassVar[bool] = False

    def initial_state(self, phi0: float = 0.0) -> np.ndarray:
        return np.zeros(0)

    def gain(self, phi: float) -> float:
        return 0.0

    def d_hat(self, z, x, e_f, phi) -> float:
        return 0.0

    def z_dot(self, z, x, e_f, phi, k_dot, W_phi, gu, Y_d) -> np.ndarray:
        return np.zeros(0)

    def kernels(self) -> dict[str, str]:
        return _kernel_names("none")

    def params(self) -> np.ndarray:
        return np.zeros(0)


OBSERVERS = {cls.kind: cls for cls in (StateGainObserver, SetInvarianceObserver, ConstantGainObserver, NoObserver)}


def _kernel_names(prefix: str) -> dict[str, str]:
    names = {f"obs_{role}": f"fuzzydob.system.dob.observers:_{prefix}_{role}" for role in ("gain", "d_hat", "z_dot")}
    names["obs_k_dot"] = "fuzzydob.system.dob.observers:_exact_k_dot"
    names["obs_update"] = "fuzzydob.system.dob.observers:_no_update"
    return names


# --- compiled kernels: op holds the observer's single gain (k0, c2 or L) -------------------


@njit(cache=True, inline="always")
def _state_gain_gain(phi, op):
    return op[0] + phi


@njit(cache=True, inline="always")
def _state_gain_d_hat(z, x, e_f, phi, op):
    return z[0] + (op[0] + phi) * e_f


@njit(cache=True, inline="always")
def _state_gain_z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d, op, out):
    k = op[0] + phi
    out[0] = -k * (W_phi + gu + k * e_f + z[0] + Y_d) - k_dot * e_f
    for i in range(1, out.size):  # the differentiator's states, if any, are discrete
        out[i] = 0.0


@njit(cache=True, inline="always")
def _set_invariance_gain(phi, op):
    return op[0]


@njit(cache=True, inline="always")
def _set_invariance_d_hat(z, x, e_f, phi, op):
    return z[0] + op[0] * e_f


@njit(cache=True, inline="always")
def _set_invariance_z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d, op, out):
    out[0] = -op[0] * (W_phi + gu + z[0] + op[0] * e_f + Y_d)


@njit(cache=True, inline="always")
def _constant_gain_gain(phi, op):
    return op[0]


@njit(cache=True, inline="always")
def _constant_gain_d_hat(z, x, e_f, phi, op):
    return z[0] + op[0] * x[x.size - 1]


@njit(cache=True, inline="always")
def _constant_gain_z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d, op, out):
    out[0] = -op[0] * (z[0] + op[0] * x[x.size - 1] + W_phi + gu)


@njit(cache=True, inline="always")
def _none_gain(phi, op):
    return 0.0


@njit(cache=True, inline="always")
def _none_d_hat(z, x, e_f, phi, op):
    return 0.0


@njit(cache=True, inline="always")
def _none_z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d, op, out):
    pass


@njit(cache=True, inline="always")
def _exact_k_dot(z, phi_dot, op):
    return phi_dot


@njit(cache=True, inline="always")
def _levant_k_dot(z, phi_dot, op):
    return z[2]


@njit(cache=True, inline="always")
def _no_update(z, phi_k, phi_next, h, op):
    pass


@njit(cache=True, inline="always")
def _levant_update(z, phi_k, phi_next, h, op):
    # op = [k0, L, lambda_1, lambda_0, method]; the differentiator's states are z[1:3]
    _levant_step(z[1:3], phi_k, phi_next, h, op, 1)
