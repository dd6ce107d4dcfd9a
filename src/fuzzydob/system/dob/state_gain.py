"""The observer with a state-dependent gain of Section III, (14)-(16)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ..differentiators import LevantDifferentiator, _levant_step
from ..base import Layout
from .base import AbstractDisturbanceObserver, _exact_k_dot, _no_update, finite, positive

#: ``op``: ``k0`` of (15), then the differentiator's numbers (its :data:`~fuzzydob.system.differentiators.LP`), if any
OP = Layout("k0", ("kdot", None))
_K0, _KDOT = OP["k0"], OP["kdot"]


@dataclass(frozen=True)
class StateGainObserver(AbstractDisturbanceObserver):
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
    gain_key: ClassVar[str] = "k0"
    uses_phi: ClassVar[bool] = True

    def __post_init__(self):
        positive("k0", self.k0)
        finite("zeta_hat0", self.zeta_hat0)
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

    def kernels(self) -> dict:
        exact = self.kdot is None
        return {
            "obs_gain": _state_gain_gain,
            "obs_d_hat": _state_gain_d_hat,
            "obs_z_dot": _state_gain_z_dot,
            "obs_k_dot": _exact_k_dot if exact else _levant_k_dot,
            "obs_update": _no_update if exact else _levant_update,
        }

    def params(self) -> np.ndarray:
        """``op``, laid out by :data:`OP`."""
        return OP.pack(k0=self.k0, kdot=self.kdot.params() if self.kdot is not None else [])


@njit(cache=True, inline="always")
def _state_gain_gain(phi, op):
    """``k(x) = k0 + phi(x)`` (15) compiled."""
    return op[_K0] + phi


@njit(cache=True, inline="always")
def _state_gain_d_hat(z, x, e_f, phi, op):
    """``D_hat = zeta_hat + k(x) e_f`` (16) compiled."""
    return z[0] + (op[_K0] + phi) * e_f


@njit(cache=True, inline="always")
def _state_gain_z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d, op, out):
    """``zeta_hat'`` of (14) compiled; a differentiator's states, if any, are discrete (zero here)."""
    k = op[_K0] + phi
    out[0] = -k * (W_phi + gu + k * e_f + z[0] + Y_d) - k_dot * e_f
    for i in range(1, out.size):
        out[i] = 0.0


@njit(cache=True, inline="always")
def _levant_k_dot(z, phi_dot, op):
    """``k_dot`` from the differentiator (Remark 5): its estimate ``z[2]``."""
    return z[2]


@njit(cache=True, inline="always")
def _levant_update(z, phi_k, phi_next, h, op):
    """The differentiator's step on ``z[1:3]`` (Remark 5), its numbers from ``op[_KDOT]`` on."""
    _levant_step(z[1:3], phi_k, phi_next, h, op, _KDOT)
