"""The classic constant-gain nonlinear disturbance observer: the baseline of Example 1."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ..base import Layout
from .base import AbstractDisturbanceObserver, finite, positive

#: ``op``: the constant gain ``L``
OP = Layout("L")
_L = OP["L"]


@dataclass(frozen=True)
class ConstantGainObserver(AbstractDisturbanceObserver):
    """Classic nonlinear disturbance observer on ``x_n`` with a constant gain ``L``.

    ``D_hat = z + L x_n`` and ``z' = -L (z + L x_n + W_hat^T varphi + g u)``: the baseline
    "observer of [10] with constant gain" of Example 1 (NOTES section 2).
    """

    L: float
    z0: float = 10.0

    kind: ClassVar[str] = "constant-gain"
    gain_key: ClassVar[str] = "L"
    n_z: ClassVar[int] = 1
    state_names: ClassVar[tuple[str, ...]] = ("z",)

    def __post_init__(self):
        positive("L", self.L)
        finite("z0", self.z0)

    def initial_state(self, phi0: float = 0.0) -> np.ndarray:
        return np.array([self.z0])

    def gain(self, phi: float) -> float:
        return self.L

    def d_hat(self, z, x, e_f, phi) -> float:
        """``D_hat = z + L x_n``."""
        return z[0] + self.L * x[-1]

    def z_dot(self, z, x, e_f, phi, k_dot, W_phi, gu, Y_d) -> np.ndarray:
        """``z' = -L (z + L x_n + W_hat^T varphi + g u)``."""
        return np.array([-self.L * (z[0] + self.L * x[-1] + W_phi + gu)])

    def kernels(self) -> dict:
        return {"obs_gain": _constant_gain_gain, "obs_d_hat": _constant_gain_d_hat,
                "obs_z_dot": _constant_gain_z_dot, **self.exact_kernels()}

    def params(self) -> np.ndarray:
        """``op``, laid out by :data:`OP`."""
        return OP.pack(L=self.L)


@njit(cache=True, inline="always")
def _constant_gain_gain(phi, op):
    """The constant gain ``L``."""
    return op[_L]


@njit(cache=True, inline="always")
def _constant_gain_d_hat(z, x, e_f, phi, op):
    """``D_hat = z + L x_n`` compiled."""
    return z[0] + op[_L] * x[x.size - 1]


@njit(cache=True, inline="always")
def _constant_gain_z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d, op, out):
    """``z' = -L (z + L x_n + W_hat^T varphi + g u)`` compiled."""
    out[0] = -op[_L] * (z[0] + op[_L] * x[x.size - 1] + W_phi + gu)
