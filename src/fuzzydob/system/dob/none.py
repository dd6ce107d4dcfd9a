"""No disturbance compensation: ``D_hat = 0``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from .base import AbstractDisturbanceObserver


@dataclass(frozen=True)
class NoObserver(AbstractDisturbanceObserver):
    """No disturbance compensation: ``D_hat = 0``."""

    kind: ClassVar[str] = "none"
    n_z: ClassVar[int] = 0
    state_names: ClassVar[tuple[str, ...]] = ()

    def initial_state(self, phi0: float = 0.0) -> np.ndarray:
        return np.zeros(0)

    def gain(self, phi: float) -> float:
        return 0.0

    def d_hat(self, z, x, e_f, phi) -> float:
        return 0.0

    def z_dot(self, z, x, e_f, phi, k_dot, W_phi, gu, Y_d) -> np.ndarray:
        return np.zeros(0)

    def kernels(self) -> dict:
        return {"obs_gain": _none_gain, "obs_d_hat": _none_d_hat, "obs_z_dot": _none_z_dot, **self.exact_kernels()}

    def params(self) -> np.ndarray:
        return np.zeros(0)


@njit(cache=True, inline="always")
def _none_gain(phi, op):
    return 0.0


@njit(cache=True, inline="always")
def _none_d_hat(z, x, e_f, phi, op):
    return 0.0


@njit(cache=True, inline="always")
def _none_z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d, op, out):
    pass
