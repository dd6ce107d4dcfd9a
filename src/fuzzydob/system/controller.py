"""Adaptive fuzzy control law (8) and adaptation law (9), with the remedies of an actuator's
constraints (``docs/actuators.md``): the auxiliary anti-windup system, the projection of
``W_hat`` in (9) and the actuator's dead-zone inverse."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numba import njit

from .base import WHEN_SET, AbstractController, Layout

#: ``cp``, the numbers of (8) and (9) as the kernels read them (``Gamma`` 0 when it is a matrix,
#: which is passed apart, :meth:`AdaptiveFuzzyController.Gamma_param`), the auxiliary system's
#: gain ``kappa`` (0 for its default, ``c1``, so that a ``c1`` set later in an FMU carries it
#: along) and the projection's radius ``W_max`` (``inf`` without one)
CP = Layout("c1", "gamma", "Gamma", "kappa", "W_max")
_C1, _GAMMA, _GAMMA_I, _KAPPA, _W_MAX = CP["c1"], CP["gamma"], CP["Gamma"], CP["kappa"], CP["W_max"]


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
    anti_windup, kappa
        With an actuator: the auxiliary system ``chi' = -kappa chi + g (u_applied - u_nominal)``
        (``kappa`` defaults to ``c1``), whose state is taken out of the filtered error that drives
        the adaptation (9): ``W_hat' = Gamma ((e_f - chi) varphi - gamma W_hat)``.
    W_max
        The projection of ``W_hat`` in (9) onto the ball ``||W_hat|| <= W_max``.
    dead_zone_inverse
        With an actuator that has a dead zone: command its inverse of the control law's output.
    """

    c1: float
    gamma: float
    Gamma: float | tuple[tuple[float, ...], ...]
    # written into files only when set, so that the files of earlier experiments stay as they were
    anti_windup: bool = field(default=False, metadata=WHEN_SET)
    kappa: float | None = None
    W_max: float | None = None
    dead_zone_inverse: bool = field(default=False, metadata=WHEN_SET)

    kind: ClassVar[str] = "adaptive-fuzzy"

    def __post_init__(self):
        for name in ("c1", "gamma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"controller.{name}: must be > 0, got {v}")
        for name in ("kappa", "W_max"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"controller.{name}: must be > 0, got {v}")
        if self.kappa is not None and not self.anti_windup:
            raise ValueError(f"controller.kappa: the gain of the anti-windup system; set anti_windup = true too "
                             f"(got kappa = {self.kappa} without it)")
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
        """Adaptation law (9); with ``W_max``, projected onto ``||W_hat|| <= W_max``: on the ball's
        boundary and outside it, the part of ``Gamma r`` that points outward is removed,
        ``Gamma r - Gamma W W^T Gamma r / (W^T Gamma W)`` when ``W^T Gamma r > 0`` (the gradient
        projection of Ioannou and Sun, Robust Adaptive Control, 1996)."""
        W = np.asarray(W_hat, dtype=float)
        r = e_f * np.asarray(phi) - self.gamma * W
        G = self.Gamma_matrix
        out = self.Gamma * r if G is None else G @ r
        if self.W_max is not None and float(W @ W) >= self.W_max**2 and float(W @ out) > 0.0:
            GW = self.Gamma * W if G is None else G @ W
            out = out - GW * (float(W @ out) / float(W @ GW))
        return out

    @property
    def n_chi(self) -> int:
        return 1 if self.anti_windup else 0

    @property
    def kappa_value(self) -> float:
        """The auxiliary system's gain: ``kappa``, else ``c1``."""
        return self.c1 if self.kappa is None else self.kappa

    def errors(self, e_f: float, chi) -> tuple[float, float]:
        """With the auxiliary system, the filtered errors that (8) and (9) read: ``(e_f + (kappa/c1 - 1)
        chi, e_f - chi)``, so that ``z = e_f - chi`` obeys ``z' = -c1 z + ...`` as ``e_f`` does without
        saturation; ``(e_f, e_f)`` without it."""
        if not self.anti_windup:
            return e_f, e_f
        c = float(chi[0])
        return e_f + (self.kappa_value / self.c1 - 1.0) * c, e_f - c

    def chi_dot(self, chi, g: float, delta: float) -> np.ndarray:
        """The auxiliary (anti-windup) system ``chi' = -kappa chi + g delta``, ``delta`` the input
        deficit ``u_applied - u_nominal`` (Chen, Ge and Ren, Automatica 47(3), 2011)."""
        if not self.anti_windup:
            return np.zeros(0)
        return np.array([-self.kappa_value * float(chi[0]) + g * delta])

    # --- compiled form -------------------------------------------------------------------
    def kernels(self) -> dict:
        """(8), and (9) for a scalar or a matrix ``Gamma`` (two structures)."""
        scalar = self.Gamma_matrix is None
        if self.W_max is None:
            adaptation = _adaptation_scalar if scalar else _adaptation_matrix
        else:
            adaptation = _adaptation_scalar_projected if scalar else _adaptation_matrix_projected
        return {"control": _control_u, "adaptation": adaptation, "aux_dot": _aux_dot, "aux_error": _aux_error}

    def params(self) -> np.ndarray:
        """``cp``, laid out by :data:`CP`."""
        return CP.pack(c1=self.c1, gamma=self.gamma, Gamma=0.0 if self.Gamma_matrix is not None else self.Gamma,
                       kappa=0.0 if self.kappa is None else self.kappa, W_max=math.inf if self.W_max is None else self.W_max)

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


@njit(cache=True, inline="always")
def _gamma_w(W, Gm, cp, j):
    """``(Gamma W)_j``, ``Gamma`` a scalar (``Gm`` empty) or a matrix."""
    if Gm.size == 0:
        return cp[_GAMMA_I] * W[j]
    N = W.size
    acc = 0.0
    for l in range(N):
        acc += Gm[j * N + l] * W[l]
    return acc


@njit(cache=True, inline="always")
def _project(W, Gm, cp, out):
    """The projection of (9) onto ``||W_hat|| <= W_max``: ``out - Gamma W (W^T out) / (W^T Gamma W)``
    where ``||W_hat|| >= W_max`` and ``W^T out > 0``."""
    N = out.size
    w2 = 0.0
    w_out = 0.0
    for j in range(N):
        w2 += W[j] * W[j]
        w_out += W[j] * out[j]
    if w2 >= cp[_W_MAX] * cp[_W_MAX] and w_out > 0.0:
        wgw = 0.0
        for j in range(N):
            wgw += W[j] * _gamma_w(W, Gm, cp, j)
        scale = w_out / wgw
        for j in range(N):
            out[j] -= _gamma_w(W, Gm, cp, j) * scale


@njit(cache=True, inline="always")
def _adaptation_scalar_projected(e_f, ph, W, cp, Gm, out):
    """Adaptation law (9) compiled, ``Gamma = Gamma I``, projected onto ``||W_hat|| <= W_max``."""
    _adaptation_scalar(e_f, ph, W, cp, Gm, out)
    _project(W, Gm, cp, out)


@njit(cache=True, inline="always")
def _adaptation_matrix_projected(e_f, ph, W, cp, Gm, out):
    """Adaptation law (9) compiled, ``Gamma`` a matrix, projected onto ``||W_hat|| <= W_max``."""
    _adaptation_matrix(e_f, ph, W, cp, Gm, out)
    _project(W, Gm, cp, out)


@njit(cache=True, inline="always")
def _kappa(cp):
    """The auxiliary system's gain: ``kappa``, or ``c1`` where it is 0 (its default)."""
    if cp[_KAPPA] > 0.0:
        return cp[_KAPPA]
    return cp[_C1]


@njit(cache=True, inline="always")
def _aux_dot(chi, g, delta, cp):
    """The auxiliary (anti-windup) system compiled: ``chi' = -kappa chi + g delta``."""
    return -_kappa(cp) * chi + g * delta


@njit(cache=True, inline="always")
def _aux_error(e_f, chi, cp):
    """The filtered error (8) reads with the auxiliary system: ``e_f + (kappa/c1 - 1) chi``."""
    return e_f + (_kappa(cp) / cp[_C1] - 1.0) * chi
