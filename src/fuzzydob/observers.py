"""Disturbance observers: estimates ``D_hat`` of the smooth part ``D`` of the disturbance (2).

Every observer has the same small interface: its states ``z``, its gain ``k`` (for the record),
the algebraic estimate ``D_hat(z, x, e_f)`` and the state derivative ``z'``.  ``W_phi`` is
``W_hat^T varphi(x)``, ``gu`` is ``g(x) u`` and ``Y_d`` is the known term of (7).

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


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"observer.{name}: must be > 0, got {value}")


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"observer.{name}: must be finite, got {value}")


@dataclass(frozen=True)
class StateGainObserver:
    """Observer with state-dependent gain (Section III).

    ``zeta_hat' = -k [W_hat^T varphi + g u + k e_f + zeta_hat + Y_d] - k_dot e_f`` (14),
    ``k(x) = k0 + phi(x)`` (15), ``D_hat = zeta_hat + k(x) e_f`` (16; algebraic, see NOTES).
    ``phi`` and its exact time derivative ``k_dot = phi_dot`` come from the disturbance.
    """

    k0: float
    zeta_hat0: float = 10.0

    kind: ClassVar[str] = "state-gain"
    n_z: ClassVar[int] = 1
    state_names: ClassVar[tuple[str, ...]] = ("zeta_hat",)
    uses_phi: ClassVar[bool] = True

    def __post_init__(self):
        _positive("k0", self.k0)
        _finite("zeta_hat0", self.zeta_hat0)

    def initial_state(self) -> np.ndarray:
        return np.array([self.zeta_hat0])

    def gain(self, phi: float) -> float:
        """``k(x) = k0 + phi(x)`` (15)."""
        return self.k0 + phi

    def d_hat(self, z, x, e_f, phi) -> float:
        """``D_hat = zeta_hat + k(x) e_f`` (16)."""
        return z[0] + self.gain(phi) * e_f

    def z_dot(self, z, x, e_f, phi, phi_dot, W_phi, gu, Y_d) -> np.ndarray:
        """``zeta_hat'`` of (14), with ``k_dot = phi_dot``."""
        k = self.gain(phi)
        return np.array([-k * (W_phi + gu + k * e_f + z[0] + Y_d) - phi_dot * e_f])

    def kernels(self) -> dict[str, str]:
        return _kernel_names("state_gain")

    def params(self) -> np.ndarray:
        return np.array([self.k0])


@dataclass(frozen=True)
class SetInvarianceObserver:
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

    def initial_state(self) -> np.ndarray:
        return np.array([self.zeta_hat0])

    def gain(self, phi: float) -> float:
        return self.c2

    def d_hat(self, z, x, e_f, phi) -> float:
        """``D_hat = zeta_hat + c2 e_f``, from (28)."""
        return z[0] + self.c2 * e_f

    def z_dot(self, z, x, e_f, phi, phi_dot, W_phi, gu, Y_d) -> np.ndarray:
        """``zeta_hat'`` of (29)."""
        return np.array([-self.c2 * (W_phi + gu + z[0] + self.c2 * e_f + Y_d)])

    def kernels(self) -> dict[str, str]:
        return _kernel_names("set_invariance")

    def params(self) -> np.ndarray:
        return np.array([self.c2])


@dataclass(frozen=True)
class ConstantGainObserver:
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

    def initial_state(self) -> np.ndarray:
        return np.array([self.z0])

    def gain(self, phi: float) -> float:
        return self.L

    def d_hat(self, z, x, e_f, phi) -> float:
        return z[0] + self.L * x[-1]

    def z_dot(self, z, x, e_f, phi, phi_dot, W_phi, gu, Y_d) -> np.ndarray:
        return np.array([-self.L * (z[0] + self.L * x[-1] + W_phi + gu)])

    def kernels(self) -> dict[str, str]:
        return _kernel_names("constant_gain")

    def params(self) -> np.ndarray:
        return np.array([self.L])


@dataclass(frozen=True)
class NoObserver:
    """No disturbance compensation: ``D_hat = 0``."""

    kind: ClassVar[str] = "none"
    n_z: ClassVar[int] = 0
    state_names: ClassVar[tuple[str, ...]] = ()
    uses_phi: ClassVar[bool] = False

    def initial_state(self) -> np.ndarray:
        return np.zeros(0)

    def gain(self, phi: float) -> float:
        return 0.0

    def d_hat(self, z, x, e_f, phi) -> float:
        return 0.0

    def z_dot(self, z, x, e_f, phi, phi_dot, W_phi, gu, Y_d) -> np.ndarray:
        return np.zeros(0)

    def kernels(self) -> dict[str, str]:
        return _kernel_names("none")

    def params(self) -> np.ndarray:
        return np.zeros(0)


OBSERVERS = {cls.kind: cls for cls in (StateGainObserver, SetInvarianceObserver, ConstantGainObserver, NoObserver)}


def _kernel_names(prefix: str) -> dict[str, str]:
    return {f"obs_{role}": f"fuzzydob.observers:_{prefix}_{role}" for role in ("gain", "d_hat", "z_dot")}


# --- compiled kernels: op holds the observer's single gain (k0, c2 or L) -------------------


@njit(cache=True, inline="always")
def _state_gain_gain(phi, op):
    return op[0] + phi


@njit(cache=True, inline="always")
def _state_gain_d_hat(z, x, e_f, phi, op):
    return z[0] + (op[0] + phi) * e_f


@njit(cache=True, inline="always")
def _state_gain_z_dot(z, x, e_f, phi, phi_dot, W_phi, gu, Y_d, op, out):
    k = op[0] + phi
    out[0] = -k * (W_phi + gu + k * e_f + z[0] + Y_d) - phi_dot * e_f


@njit(cache=True, inline="always")
def _set_invariance_gain(phi, op):
    return op[0]


@njit(cache=True, inline="always")
def _set_invariance_d_hat(z, x, e_f, phi, op):
    return z[0] + op[0] * e_f


@njit(cache=True, inline="always")
def _set_invariance_z_dot(z, x, e_f, phi, phi_dot, W_phi, gu, Y_d, op, out):
    out[0] = -op[0] * (W_phi + gu + z[0] + op[0] * e_f + Y_d)


@njit(cache=True, inline="always")
def _constant_gain_gain(phi, op):
    return op[0]


@njit(cache=True, inline="always")
def _constant_gain_d_hat(z, x, e_f, phi, op):
    return z[0] + op[0] * x[x.size - 1]


@njit(cache=True, inline="always")
def _constant_gain_z_dot(z, x, e_f, phi, phi_dot, W_phi, gu, Y_d, op, out):
    out[0] = -op[0] * (z[0] + op[0] * x[x.size - 1] + W_phi + gu)


@njit(cache=True, inline="always")
def _none_gain(phi, op):
    return 0.0


@njit(cache=True, inline="always")
def _none_d_hat(z, x, e_f, phi, op):
    return 0.0


@njit(cache=True, inline="always")
def _none_z_dot(z, x, e_f, phi, phi_dot, W_phi, gu, Y_d, op, out):
    pass
