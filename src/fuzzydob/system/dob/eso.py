"""The linear extended state observer of active disturbance rejection control: a further baseline.

Gao's bandwidth parameterisation (Gao, "Scaling and bandwidth-parameterization based controller
tuning", ACC 2003) of the extended state observer (Han's ADRC).  From ``y = x_1`` alone it
estimates the state and, as one more state, the *total disturbance*
``F = f(x) + d + (g(x) - b0) u`` of the last equation of (1):

    z_i'     = z_(i+1) + beta_i (y - z_1)              i < n
    z_n'     = z_(n+1) + b0 u + beta_n (y - z_1)
    z_(n+1)' = beta_(n+1) (y - z_1)

with ``beta_i = C(n+1, i) omega_o^i`` (every eigenvalue at ``-omega_o``) and the input gain
``b0 = g`` at the estimated state (the known ``g``; at the measured one with
``states = "measured"``).  As in ADRC the control law (8) then uses ``D_hat = z_(n+1)``, which
includes the unknown ``f``, in place of ``W_hat^T varphi + D_hat``: the fuzzy system is off
(its weights stay at ``W_hat0``, zero by default, and do not adapt).  By default the controller
also uses the observer's state estimate ``z_1..z_n``; ``states = "measured"`` keeps the
measured state and uses the observer for ``F`` alone.

In the engine's roles this is a disturbance observer (``D_hat``, its block ``z``) that is also a
state estimate (``obs_seen``) and that reads the output, not the controller's view of the state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from .base import AbstractDisturbanceObserver, positive

#: What the controller uses besides the total disturbance.
STATES = ("estimated", "measured")


@dataclass(frozen=True)
class ExtendedStateObserver(AbstractDisturbanceObserver):
    """Linear extended state observer of order ``n + 1`` with bandwidth ``omega_o``.

    Parameters
    ----------
    omega_o
        The observer's bandwidth (rad/s): every eigenvalue of its error dynamics at ``-omega_o``.
    n
        The plant's order (filled in from the plant in experiment files and by
        :func:`fuzzydob.paper_example`).
    states
        ``"estimated"`` (default): the controller uses ``z_1..z_n``; ``"measured"``: the measured
        state.
    z0
        ``z(0)``, ``n + 1`` values; ``None`` gives ``(y(0), 0, ..., 0)``.
    """

    omega_o: float
    n: int
    states: str = "estimated"
    z0: tuple[float, ...] | None = None

    kind: ClassVar[str] = "eso"
    n_from_plant: ClassVar[bool] = True
    #: The total-disturbance estimate replaces the fuzzy system's.
    replaces_fuzzy: ClassVar[bool] = True
    #: It reads the output ``y`` (the measurement), not the controller's view of the state.
    reads_output: ClassVar[bool] = True

    def __post_init__(self):
        if isinstance(self.omega_o, bool):
            raise ValueError(f"observer.omega_o: must be > 0, got {self.omega_o!r}")
        positive("omega_o", self.omega_o)
        object.__setattr__(self, "omega_o", float(self.omega_o))
        if not (isinstance(self.n, int) and not isinstance(self.n, bool) and self.n >= 1):
            raise ValueError(f"observer.n: must be an integer >= 1, got {self.n!r}")
        if self.states not in STATES:
            raise ValueError(f"observer.states: must be one of {', '.join(map(repr, STATES))}, got {self.states!r}")
        if self.z0 is not None:
            z0 = tuple(float(v) for v in self.z0)
            if len(z0) != self.n + 1 or not all(math.isfinite(v) for v in z0):
                raise ValueError(f"observer.z0: need n + 1 = {self.n + 1} finite values, got {list(self.z0)}")
            object.__setattr__(self, "z0", z0)

    @property
    def estimates_state(self) -> bool:
        """Whether the controller uses the observer's state estimate."""
        return self.states == "estimated"

    @property
    def n_z(self) -> int:
        return self.n + 1

    @property
    def state_names(self) -> tuple[str, ...]:
        return (*(f"z{i + 1}" for i in range(self.n)), "F_hat")

    def betas(self) -> np.ndarray:
        """``beta_i = C(n+1, i) omega_o^i``, ``i = 1..n+1``."""
        return np.array([math.comb(self.n + 1, i) * self.omega_o**i for i in range(1, self.n + 2)])

    def eigenvalues(self) -> np.ndarray:
        """``-omega_o``, ``n + 1`` times: the roots of ``(s + omega_o)^(n+1)``."""
        return np.full(self.n + 1, -self.omega_o)

    def initial_state(self, phi0: float = 0.0, y0: float = 0.0) -> np.ndarray:
        """``z0``, or ``(y(0), 0, ..., 0)``: the output is known at the start, the rest is not
        (starting ``z_1`` at ``y(0)`` avoids most of the peaking, as is usual in ADRC).  ``y0`` is
        the exact ``x_1(0)``, also when a ``[measurement]`` adds noise to later samples."""
        return np.array([y0, *np.zeros(self.n)]) if self.z0 is None else np.array(self.z0)

    def gain(self, phi: float) -> float:
        return self.omega_o

    def seen(self, z) -> np.ndarray:
        """The state estimate ``z_1..z_n``."""
        return np.asarray(z[: self.n], dtype=float)

    def d_hat(self, z, x, e_f, phi) -> float:
        """``D_hat = z_(n+1)``, the total disturbance."""
        return z[self.n]

    def z_dot(self, z, x, e_f, phi, k_dot, W_phi, gu, Y_d) -> np.ndarray:
        """The observer's equations; ``x`` is the measurement (``y = x[0]``), ``gu = b0 u``."""
        z = np.asarray(z, dtype=float)
        inn = self.betas() * (x[0] - z[0])
        drift = np.append(z[1:], 0.0)
        drift[self.n - 1] += gu
        return drift + inn

    def kernels(self) -> dict:
        return {"obs_gain": _eso_gain, "obs_d_hat": _eso_d_hat, "obs_z_dot": _eso_z_dot, "obs_seen": _eso_seen,
                **self.exact_kernels()}

    def params(self) -> np.ndarray:
        """``op = [beta_1, ..., beta_(n+1), omega_o]``."""
        return np.append(self.betas(), self.omega_o)


@njit(cache=True, inline="always")
def _eso_gain(phi, op):
    """The bandwidth ``omega_o``."""
    return op[op.size - 1]


@njit(cache=True, inline="always")
def _eso_d_hat(z, x, e_f, phi, op):
    """``D_hat = z_(n+1)``, the total disturbance."""
    return z[z.size - 1]


@njit(cache=True, inline="always")
def _eso_seen(z, op, out):
    """The state estimate ``z_1..z_n``."""
    for i in range(out.size):
        out[i] = z[i]


@njit(cache=True, inline="always")
def _eso_z_dot(z, x, e_f, phi, k_dot, W_phi, gu, Y_d, op, out):
    """``z_i' = z_(i+1) + beta_i (y - z_1)``, with ``+ b0 u`` in ``z_n'``; ``z_(n+1)' = beta_(n+1) (y - z_1)``."""
    m = z.size
    inn = x[0] - z[0]
    for i in range(m - 1):
        drift = z[i + 1] + gu if i == m - 2 else z[i + 1]
        out[i] = drift + op[i] * inn
    out[m - 1] = op[m - 1] * inn
