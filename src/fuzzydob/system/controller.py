"""Adaptive fuzzy control law (8) and adaptation law (9)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from .base import AbstractController, Layout

#: ``cp``, the numbers of (8) and (9) as the kernels read them (``Gamma`` 0 when it is a matrix,
#: which is passed apart, :meth:`AdaptiveFuzzyController.Gamma_param`)
CP = Layout("c1", "gamma", "Gamma")
_C1, _GAMMA, _GAMMA_I = CP["c1"], CP["gamma"], CP["Gamma"]


def _as_gamma(value) -> float | tuple[tuple[float, ...], ...]:
    if np.ndim(value) == 0:
        return float(value)
    return tuple(tuple(float(v) for v in row) for row in np.asarray(value, dtype=float))


@dataclass(frozen=True)
class AdaptiveFuzzyController(AbstractController):
    """``u = (-c1 e_f - W_hat^T varphi - D_hat - Y_d) / g(x)`` (8) and
    ``W_hat' = Gamma (e_f varphi - gamma W_hat)`` (9).

    Parameters
    ----------
    c1, gamma
        Positive design constants of (8) and (9).
    Gamma
        Adaptive gain: a positive scalar (``Gamma * I``) or a symmetric positive definite
        matrix, ``Gamma = Gamma^T > 0``, of the basis' size.
    """

    c1: float
    gamma: float
    Gamma: float | tuple[tuple[float, ...], ...]

    kind: ClassVar[str] = "adaptive-fuzzy"

    def __post_init__(self):
        for name in ("c1", "gamma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"controller.{name}: must be > 0, got {v}")
        G = _as_gamma(self.Gamma)
        object.__setattr__(self, "Gamma", G)
        if isinstance(G, float):
            if not (math.isfinite(G) and G > 0):
                raise ValueError(f"controller.Gamma: must be > 0, got {G}")
            return
        M = np.asarray(G)
        if M.ndim != 2 or M.shape[0] != M.shape[1] or not np.all(np.isfinite(M)):
            raise ValueError(f"controller.Gamma: must be a positive scalar or a finite square matrix, got shape {M.shape}")
        if not np.allclose(M, M.T):
            raise ValueError("controller.Gamma: the matrix must be symmetric")
        if np.linalg.eigvalsh(M).min() <= 0:
            raise ValueError("controller.Gamma: the matrix must be positive definite")

    @property
    def Gamma_matrix(self) -> np.ndarray | None:
        """The matrix ``Gamma``, or ``None`` when it is a scalar times identity."""
        return None if isinstance(self.Gamma, float) else np.asarray(self.Gamma)

    def u(self, e_f: float, W_phi: float, D_hat: float, Y_d: float, g: float) -> float:
        """Control law (8)."""
        return (-self.c1 * e_f - W_phi - D_hat - Y_d) / g

    def W_hat_dot(self, e_f: float, phi, W_hat) -> np.ndarray:
        """Adaptation law (9)."""
        r = e_f * np.asarray(phi) - self.gamma * np.asarray(W_hat)
        G = self.Gamma_matrix
        return self.Gamma * r if G is None else G @ r

    # --- compiled form -------------------------------------------------------------------
    def kernels(self) -> dict:
        """(8), and (9) for a scalar or a matrix ``Gamma`` (two structures)."""
        return {"control": _control_u, "adaptation": _adaptation_scalar if self.Gamma_matrix is None else _adaptation_matrix}

    def params(self) -> np.ndarray:
        """``cp``, laid out by :data:`CP`."""
        return CP.pack(c1=self.c1, gamma=self.gamma, Gamma=0.0 if self.Gamma_matrix is not None else self.Gamma)

    def Gamma_param(self) -> np.ndarray:
        """The matrix ``Gamma`` as a C-contiguous array, or ``0 x 0`` when it is a scalar."""
        G = self.Gamma_matrix
        return np.zeros((0, 0)) if G is None else np.ascontiguousarray(G, dtype=float)


@njit(cache=True, inline="always")
def _control_u(e_f, W_phi, D_hat, Y_d, g, cp):
    """Control law (8) compiled: ``u = (-c1 e_f - W_hat^T varphi - D_hat - Y_d) / g``."""
    return (-cp[_C1] * e_f - W_phi - D_hat - Y_d) / g


@njit(cache=True, inline="always")
def _adaptation_scalar(e_f, ph, W, cp, Gm, out):
    """Adaptation law (9) compiled, ``Gamma = Gamma I``: ``W_hat' = Gamma (e_f varphi - gamma W_hat)``."""
    for j in range(out.size):
        out[j] = cp[_GAMMA_I] * (e_f * ph[j] - cp[_GAMMA] * W[j])


@njit(cache=True, inline="always")
def _adaptation_matrix(e_f, ph, W, cp, Gm, out):
    """Adaptation law (9) compiled, ``Gamma`` a matrix (``Gm`` row by row): ``W_hat' = Gamma (e_f varphi - gamma W_hat)``."""
    N = out.size
    for j in range(N):
        acc = 0.0
        for l in range(N):
            acc += Gm[j * N + l] * (e_f * ph[l] - cp[_GAMMA] * W[l])
        out[j] = acc
