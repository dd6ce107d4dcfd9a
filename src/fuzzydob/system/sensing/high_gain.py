"""A high-gain state observer: output feedback from ``y = x_1`` alone.

The paper measures every state and leaves state observers aside (Section II: "the design would
follow along similar lines").  For the companion form (1) the observer of Esfandiari and Khalil
(1992), reviewed by Khalil and Praly (2014), is

    x_hat_i' = x_hat_(i+1) + (alpha_i / eps^i) (y - x_hat_1),        i < n,
    x_hat_n' = f0(x_hat, u) + (alpha_n / eps^n) (y - x_hat_1),

with ``s^n + alpha_1 s^(n-1) + ... + alpha_n`` Hurwitz (default: binomial, ``(s + 1)^n``, so that
every eigenvalue of the error dynamics sits at ``-1/eps``).  The controller, the fuzzy basis, the
disturbance observer and ``k(x)`` then use ``x_hat`` in place of ``x``; the plant and the
disturbance evolve with the true state.

**The nominal model** ``f0`` (``model``): ``"gu"`` (default) is the known part ``g(x_hat) u``
of the plant (1); ``"none"`` is ``0``; ``"full"`` adds the controller's own estimate of the
unknown part, ``W_hat^T varphi(x_hat) + D_hat``.  The default leaves ``f`` and ``d`` out because
they are unknown: the separation results need only a bounded, locally Lipschitz ``f0``, the
estimation error is then of order ``eps^(n+1-i)`` in ``x_i`` whatever the model error, and the
adaptive estimates, which peak with ``x_hat`` at the start, would feed the peaking back into
the observer.  ``"full"`` is there to measure that choice.

**Peaking.**  With ``x_hat(0) != x(0)`` the estimates peak, of order ``1/eps^(i-1)`` in
``x_hat_i``, during a transient of order ``eps``.  As in the literature, what the controller sees
is saturated outside a compact region: ``x_hat_i`` clipped to ``[-M_i, M_i]`` (``saturation``),
with the observer itself running on the unclipped estimate.  :func:`saturation_levels` picks the
levels from a state-feedback run.

**Measurement.**  With a ``[measurement]`` table, ``y`` is sampled every ``sample_time`` with its
noise (only the first state's noise matters) and held; the observer integrates on the held
sample and the controller computes ``u`` continuously from the estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ..base import hurwitz_roots
from .base import AbstractStateObserver

#: The nominal models ``f0`` of the observer's last equation, as weights of ``(g u, W_hat^T varphi + D_hat)``.
MODELS = {"none": (0.0, 0.0), "gu": (1.0, 0.0), "full": (1.0, 1.0)}


def _numbers(name: str, values, n_expected: int | None = None) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in np.atleast_1d(values))
    except (TypeError, ValueError):
        raise ValueError(f"state_observer.{name}: must be a list of numbers, got {values!r}") from None
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"state_observer.{name}: must be finite, got {values!r}")
    return out


@dataclass(frozen=True)
class HighGainObserver(AbstractStateObserver):
    """High-gain observer of the companion form (Esfandiari and Khalil 1992).

    Parameters
    ----------
    epsilon
        The small parameter ``eps > 0``: the error dynamics' eigenvalues are the roots of the
        ``alphas`` polynomial divided by ``eps``.
    alphas
        ``(alpha_1, ..., alpha_n)`` with ``s^n + alpha_1 s^(n-1) + ... + alpha_n`` Hurwitz;
        ``None`` gives the binomial ``alpha_i = C(n, i)``.
    x_hat0
        ``x_hat(0)``; ``None`` gives zeros (the observer does not know ``x(0)``).
    saturation
        Levels ``M_i > 0`` (one for all states, or one each) to which the estimates the
        controller uses are clipped; ``None`` applies none.
    model
        The nominal part ``f0`` of the last equation: ``"gu"``, ``"none"`` or ``"full"``.
    """

    epsilon: float
    alphas: tuple[float, ...] | None = None
    x_hat0: tuple[float, ...] | None = None
    saturation: float | tuple[float, ...] | None = None
    model: str = "gu"

    kind: ClassVar[str] = "high-gain"

    def __post_init__(self):
        if isinstance(self.epsilon, bool) or not (isinstance(self.epsilon, (int, float)) and math.isfinite(self.epsilon) and self.epsilon > 0):
            raise ValueError(f"state_observer.epsilon: must be > 0, got {self.epsilon!r}")
        object.__setattr__(self, "epsilon", float(self.epsilon))
        if self.alphas is not None:
            alphas = _numbers("alphas", self.alphas)
            hurwitz, roots = hurwitz_roots([1.0, *alphas])
            if not (len(alphas) >= 1 and hurwitz):
                raise ValueError(
                    f"state_observer.alphas: s^n + alpha_1 s^(n-1) + ... + alpha_n must be Hurwitz, "
                    f"but with {list(alphas)} it has roots {np.round(roots, 6).tolist()}")
            object.__setattr__(self, "alphas", alphas)
        if self.x_hat0 is not None:
            object.__setattr__(self, "x_hat0", _numbers("x_hat0", self.x_hat0))
        if self.saturation is not None:
            levels = _numbers("saturation", self.saturation)
            if not all(v > 0 for v in levels):
                raise ValueError(f"state_observer.saturation: the levels must be > 0, got {levels[0] if len(levels) == 1 and np.ndim(self.saturation) == 0 else list(levels)}")
            object.__setattr__(self, "saturation", levels[0] if np.ndim(self.saturation) == 0 else levels)
        if self.model not in MODELS:
            raise ValueError(f"state_observer.model: must be one of {', '.join(map(repr, MODELS))}, got {self.model!r}")

    def check(self, n: int) -> None:
        for name in ("alphas", "x_hat0"):
            v = getattr(self, name)
            if v is not None and len(v) != n:
                raise ValueError(f"state_observer.{name}: need n = {n} values, got {len(v)}")
        if isinstance(self.saturation, tuple) and len(self.saturation) != n:
            raise ValueError(f"state_observer.saturation: need 1 or n = {n} levels, got {len(self.saturation)}")

    # --- the numbers --------------------------------------------------------------------
    def alpha(self, n: int) -> np.ndarray:
        """``(alpha_1, ..., alpha_n)``: the given ones, or the binomial ``C(n, i)``."""
        return np.array(self.alphas if self.alphas is not None else [math.comb(n, i) for i in range(1, n + 1)], dtype=float)

    def gains(self, n: int) -> np.ndarray:
        """The output-injection gains ``alpha_i / eps^i``."""
        return self.alpha(n) / self.epsilon ** np.arange(1, n + 1)

    def eigenvalues(self, n: int) -> np.ndarray:
        """The eigenvalues of the error dynamics ``e' = (A - L C) e``: the ``alphas`` roots over ``eps``."""
        return np.roots([1.0, *self.alpha(n)]) / self.epsilon

    def levels(self, n: int) -> np.ndarray:
        """The saturation levels ``M_i`` (``inf`` without saturation)."""
        return np.broadcast_to(np.asarray(math.inf if self.saturation is None else self.saturation, dtype=float), (n,)).copy()

    def initial_state(self, n: int) -> np.ndarray:
        return np.zeros(n) if self.x_hat0 is None else np.array(self.x_hat0)

    # --- the equations ------------------------------------------------------------------
    def seen(self, x_hat) -> np.ndarray:
        """What the controller uses: ``x_hat_i`` clipped to ``[-M_i, M_i]``."""
        M = self.levels(len(x_hat))
        return np.minimum(np.maximum(np.asarray(x_hat, dtype=float), -M), M)

    def x_hat_dot(self, x_hat, y: float, gu: float, W_phi_D_hat: float) -> np.ndarray:
        """The observer's equations, with ``f0`` from ``model``."""
        x_hat = np.asarray(x_hat, dtype=float)
        n = x_hat.size
        inn = self.gains(n) * (y - x_hat[0])
        w_gu, w_est = MODELS[self.model]
        return np.append(x_hat[1:], w_gu * gu + w_est * W_phi_D_hat) + inn

    def guard_names(self, n: int) -> tuple[str, ...]:
        """With a saturation, its two edges per state: ``M_i - x_hat_i`` and ``x_hat_i + M_i``
        (both positive inside), the kinks of :meth:`seen`."""
        if self.saturation is None:
            return ()
        return tuple(name for i, M in enumerate(self.levels(n))
                     for name in (f"{M:g} - x{i + 1}_hat", f"x{i + 1}_hat + {M:g}"))

    def guards(self, x_hat) -> np.ndarray:
        if self.saturation is None:
            return np.zeros(0)
        x_hat = np.asarray(x_hat, dtype=float)
        M = self.levels(x_hat.size)
        return np.column_stack([M - x_hat, x_hat + M]).ravel()

    # --- compiled form ------------------------------------------------------------------
    def kernels(self) -> dict:
        return {"so_seen": _high_gain_seen, "so_dot": _high_gain_dot, "so_guards": _high_gain_guards,
                "so_seen_held": _high_gain_seen_held}

    def params(self, n: int) -> np.ndarray:
        """``sp = [alpha_1/eps, ..., alpha_n/eps^n, M_1, ..., M_n, w_gu, w_est]``."""
        return np.concatenate([self.gains(n), self.levels(n), MODELS[self.model]])


def saturation_levels(result, margin: float = 1.25) -> tuple[float, ...]:
    """Saturation levels from a state-feedback run: ``margin`` times the largest ``|x_i|`` it visits.

    Run the same loop without the state observer first; the levels then bound a region the
    state-feedback trajectory stays in, which is what the literature's saturation asks for.
    """
    if not (math.isfinite(margin) and margin >= 1):
        raise ValueError(f"margin: must be >= 1, got {margin}")
    n = result.loop.n
    return tuple(float(margin * np.max(np.abs(result[f"x{i + 1}"]))) for i in range(n))


@njit(cache=True, inline="always")
def _high_gain_seen(x_hat, sp, out):
    """The estimate the controller uses, ``x_hat_i`` clipped to ``[-M_i, M_i]``."""
    n = out.size
    for i in range(n):
        out[i] = min(max(x_hat[i], -sp[n + i]), sp[n + i])


@njit(cache=True, inline="always")
def _high_gain_guards(x_hat, sp, out):
    """The saturation's edges, ``M_i - x_hat_i`` and ``x_hat_i + M_i`` (twin of :meth:`HighGainObserver.guards`)."""
    n = x_hat.size
    for i in range(n):
        out[2 * i] = sp[n + i] - x_hat[i]
        out[2 * i + 1] = x_hat[i] + sp[n + i]


@njit(cache=True, inline="always")
def _high_gain_seen_held(mode, x_hat, sp, out):
    """The clipped estimate on the held sides of the saturation's edges: ``M_i`` above, ``-M_i``
    below, ``x_hat_i`` between."""
    n = out.size
    for i in range(n):
        if mode[2 * i] < 0.0:
            out[i] = sp[n + i]
        elif mode[2 * i + 1] < 0.0:
            out[i] = -sp[n + i]
        else:
            out[i] = x_hat[i]


@njit(cache=True, inline="always")
def _high_gain_dot(x_hat, y, gu, W_phi_D_hat, sp, out):
    """``x_hat_i' = x_hat_(i+1) + (alpha_i/eps^i)(y - x_hat_1)``, ``x_hat_n' = f0 + (alpha_n/eps^n)(y - x_hat_1)``."""
    n = out.size
    inn = y - x_hat[0]
    for i in range(n - 1):
        out[i] = x_hat[i + 1] + sp[i] * inn
    out[n - 1] = sp[2 * n] * gu + sp[2 * n + 1] * W_phi_D_hat + sp[n - 1] * inn
