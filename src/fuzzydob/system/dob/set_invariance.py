"""The set-invariance observer of Section IV, (28)-(29), for an unknown ``phi``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ..base import Layout
from .base import AbstractDisturbanceObserver, finite, positive

#: ``op``: the gain ``c2`` of (28)-(29)
OP = Layout("c2")
_C2 = OP["c2"]


@dataclass(frozen=True)
class SetInvarianceObserver(AbstractDisturbanceObserver):
    """Observer of Section IV, for unknown ``phi``.

    ``zeta_hat' = -c2 (W_hat^T varphi + g u + zeta_hat + c2 e_f + Y_d)`` (29; the printed
    ``W_tilde`` read as ``W_hat``) and ``D_hat = zeta_hat + c2 e_f`` from (28).
    """

    c2: float
    zeta_hat0: float = 10.0

    kind: ClassVar[str] = "set-invariance"
    gain_key: ClassVar[str] = "c2"
    n_z: ClassVar[int] = 1
    state_names: ClassVar[tuple[str, ...]] = ("zeta_hat",)

    def __post_init__(self):
        positive("c2", self.c2)
        finite("zeta_hat0", self.zeta_hat0)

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

    def kernels(self) -> dict:
        return {"obs_gain": _set_invariance_gain, "obs_d_hat": _set_invariance_d_hat,
                "obs_z_dot": _set_invariance_z_dot, **self.exact_kernels()}

    def params(self) -> np.ndarray:
        """``op``, laid out by :data:`OP`."""
        return OP.pack(c2=self.c2)


@njit(cache=True, inline="always")
def _set_invariance_gain(phi, op):
    """The constant gain ``c2``."""
    return op[_C2]


@njit(cache=True, inline="always")
def _set_invariance_d_hat(z, x, e_f, phi, op):
    """``D_hat = zeta_hat + c2 e_f`` (28) compiled."""
    return z[0] + op[_C2] * e_f


@njit(cache=True, inline="always")
def _set_invariance_z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d, op, out):
    """``zeta_hat' = -c2 (W_hat^T varphi + g u + zeta_hat + c2 e_f + Y_d)`` (29) compiled."""
    out[0] = -op[_C2] * (W_phi + gu + z[0] + op[_C2] * e_f + Y_d)
