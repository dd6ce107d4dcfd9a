"""The first-order sliding-mode (robust exact) differentiator of Remark 5.

Levant's differentiator for a signal ``f`` with ``|f''| <= L`` (Levant 1998; the
parametrization of Levant 2003):

    z0' = -lambda_1 L^(1/2) |z0 - f|^(1/2) sign(z0 - f) + z1,
    z1' = -lambda_0 L sign(z0 - f),          lambda_1 = 1.5, lambda_0 = 1.1,

so that ``z1`` estimates ``f'``.  It runs as a discrete-time system beside the closed loop,
updated once per integration step ``h`` from the newest sample of ``f``:

``explicit``
    Explicit Euler: ``sigma = z0 - f_k``, ``z0 += h (-lambda_1 sqrt(L) |sigma|^(1/2) sgn(sigma) + z1)``,
    ``z1 -= h lambda_0 L sgn(sigma)``.  It chatters, with errors of order ``L h`` in ``z1``.
``implicit``
    The implicit (backward) Euler discretization of the set-valued system, solved in closed
    form.  With the prediction error ``w = z0 + h z1 - f_(k+1)``: if ``|w| <= h^2 lambda_0 L`` the
    sliding surface is reached exactly (``z0 = f_(k+1)``, ``z1 -= w / h``); otherwise
    ``r = sqrt(|z0 - f|)`` solves ``r^2 + h lambda_1 sqrt(L) r + h^2 lambda_0 L = |w|`` and
    ``z1 -= h lambda_0 L sgn(w)``.  It does not chatter (see ``docs/differentiator.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from .base import Layout

#: The differentiator's numbers as its kernel reads them, from an offset ``i`` of its host's array
#: (``method``: the index of :data:`METHODS`)
LP = Layout("L", "lambda_1", "lambda_0", "method")
_L, _LAMBDA_1, _LAMBDA_0, _METHOD = LP["L"], LP["lambda_1"], LP["lambda_0"], LP["method"]

METHODS = ("implicit", "explicit")


@dataclass(frozen=True)
class LevantDifferentiator:
    """Sliding-mode differentiator estimating ``k_dot`` (Remark 5).

    Parameters
    ----------
    L
        Bound on the second derivative of the differentiated signal, ``|f''| <= L``.
    method
        ``"implicit"`` (default) or ``"explicit"`` discretization.
    lambda_1, lambda_0
        Gains of Levant's 2003 parametrization.
    """

    L: float
    method: str = "implicit"
    lambda_1: float = 1.5
    lambda_0: float = 1.1

    kind: ClassVar[str] = "levant"
    n_q: ClassVar[int] = 2
    state_names: ClassVar[tuple[str, ...]] = ("k_hat", "k_dot_hat")

    def __post_init__(self):
        for name in ("L", "lambda_1", "lambda_0"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"differentiator.{name}: must be > 0, got {v!r}")
        if self.method not in METHODS:
            raise ValueError(f"differentiator.method: must be one of {', '.join(METHODS)}, got {self.method!r}")

    def params(self) -> list[float]:
        """Laid out by :data:`LP`."""
        return LP.pack(L=self.L, lambda_1=self.lambda_1, lambda_0=self.lambda_0,
                       method=METHODS.index(self.method)).tolist()

    def step(self, z, f_k: float, f_next: float, h: float) -> np.ndarray:
        """One update ``z_k -> z_(k+1)``: the explicit form uses ``f_k``, the implicit ``f_(k+1)``."""
        out = np.array(z, dtype=float)
        _levant_step(out, f_k, f_next, h, np.array(self.params()), 0)
        return out

    def run(self, f: np.ndarray, h: float, z0: tuple[float, float] | None = None) -> np.ndarray:
        """Differentiate the samples ``f`` taken every ``h``; returns ``z`` with shape ``(len(f), 2)``,
        ``z[k, 1]`` the estimate of ``f'(k h)``.
        """
        f = np.asarray(f, dtype=float)
        return _levant_run(f, float(h), np.array(self.params()), np.array(z0 if z0 is not None else (f[0], 0.0)))


@njit(cache=True, inline="always")
def _levant_step(z, f_k, f_next, h, p, i):
    """In place on ``z[0:2]`` with the parameters of :data:`LP` from ``p[i]`` on."""
    L, l1, l0 = p[i + _L], p[i + _LAMBDA_1], p[i + _LAMBDA_0]
    sqL = math.sqrt(L)
    if p[i + _METHOD] == 0.0:  # implicit, from the new sample f_(k+1)
        f = f_next
        w = z[0] + h * z[1] - f
        a = h * h * l0 * L
        if abs(w) <= a:
            z[0] = f
            z[1] -= w / h
        else:
            b = h * l1 * sqL
            r = 0.5 * (-b + math.sqrt(b * b + 4.0 * (abs(w) - a)))
            s = math.copysign(1.0, w)
            z[0] = f + s * r * r
            z[1] -= h * l0 * L * s
    else:  # explicit Euler, from the sample f_k
        sigma = z[0] - f_k
        s = 0.0 if sigma == 0.0 else math.copysign(1.0, sigma)
        z0 = z[0] + h * (-l1 * sqL * math.sqrt(abs(sigma)) * s + z[1])
        z[1] -= h * l0 * L * s
        z[0] = z0


@njit(cache=True)
def _levant_run(f, h, p, z_init):
    out = np.empty((f.size, 2))
    z = z_init.copy()
    out[0] = z
    for k in range(1, f.size):
        _levant_step(z, f[k - 1], f[k], h, p, 0)
        out[k] = z
    return out
