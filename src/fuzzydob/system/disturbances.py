"""Compounded disturbances ``d(x, t)`` satisfying Assumption 1.

Each disturbance is split as ``d = D + eps`` (2): ``D`` smooth with ``|D'| <= phi(x)`` and
``eps`` bounded.  The non-smooth ones below carry an internal state ``eta = int_0^t P(x_1) dtau``
(the ``g(x_1, t)`` of (44), the ``mu(theta)`` of (46), the ``mu``/``g`` of Remark 2), which is a
state of the closed loop.  With ``D = m eta`` we get ``D' = m P(x_1)`` exactly, so
``phi(x) = |m P(x_1)|`` is the tight bound, and the regime (``branch``) that selects ``eps`` is
reported so that switching events can be counted.

``phi_dot`` is the exact time derivative of ``phi(x(t))`` along the plant's known chain
``x_1' = x_2``; it is what the state-gain observer (14) needs as ``k_dot`` (Remark 5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numba import njit

from .base import AbstractDisturbance, Layout, Sized

#: A trigonometric term's numbers (:class:`TrigTerm`), from an offset ``i`` of its host's array
TRIG = Layout("offset", "amplitude", "omega", "sin_power", "cos_power")
_T_OFFSET, _T_AMPLITUDE, _T_OMEGA, _T_SIN, _T_COS = (TRIG[k] for k in ("offset", "amplitude", "omega", "sin_power", "cos_power"))
#: ``dp`` of the jump disturbance (45): ``m``, where ``P`` starts, the threshold, both terms, ``P``
JUMP = Layout("m", "i0", "threshold", ("below", TRIG.size), ("above", TRIG.size), ("P", None))
#: ``dp`` of the dead-zone disturbance (46): ``m``, where ``P`` starts, the edges, both terms, ``P``
DEAD_ZONE = Layout("m", "i0", "a0", "b0", ("upper", TRIG.size), ("lower", TRIG.size), ("P", None))
#: ``dp`` of the sinusoidal disturbance
SINUSOID = Layout("amplitude", "omega", "phase")
_M = JUMP["m"]  # the kernels both integral disturbances share read m here
assert DEAD_ZONE["m"] == _M
_J_THRESHOLD, _J_BELOW, _J_ABOVE = JUMP["threshold"], JUMP["below"], JUMP["above"]
_DZ_A0, _DZ_B0, _DZ_UPPER, _DZ_LOWER = DEAD_ZONE["a0"], DEAD_ZONE["b0"], DEAD_ZONE["upper"], DEAD_ZONE["lower"]
_S_AMPLITUDE, _S_OMEGA, _S_PHASE = SINUSOID["amplitude"], SINUSOID["omega"], SINUSOID["phase"]


@dataclass(frozen=True)
class TrigTerm:
    """``offset + amplitude * sin(omega t)^sin_power * cos(omega t)^cos_power``.

    One vocabulary for every bounded term ``eps`` of the paper: ``0.5 cos^2(t)``,
    ``sin^3(t)``, ``cos(t) sin(t)``, ``cos^2(t) + 1.5``, ``0.5 cos^3(2 t)``.
    """

    amplitude: float = 0.0
    sin_power: int = 0
    cos_power: int = 0
    omega: float = 1.0
    offset: float = 0.0

    kind: ClassVar[str] = "trig"

    def __post_init__(self):
        for name in ("sin_power", "cos_power"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise ValueError(f"trig.{name}: must be a non-negative integer, got {v}")
            object.__setattr__(self, name, int(v))
        if not all(math.isfinite(v) for v in (self.amplitude, self.omega, self.offset)):
            raise ValueError("trig: amplitude, omega and offset must be finite")

    def __call__(self, t: float) -> float:
        wt = self.omega * t
        return self.offset + self.amplitude * math.sin(wt) ** self.sin_power * math.cos(wt) ** self.cos_power

    def bound(self) -> float:
        """``sup_t |term|``, an upper estimate of its contribution to ``eps^*``."""
        return abs(self.offset) + abs(self.amplitude)

    def params(self) -> list[float]:
        """Laid out by :data:`TRIG`."""
        return TRIG.pack(offset=self.offset, amplitude=self.amplitude, omega=self.omega, sin_power=self.sin_power,
                         cos_power=self.cos_power).tolist()


def _check_integrand(coeffs) -> tuple[float, ...]:
    coeffs = tuple(float(c) for c in coeffs)
    if len(coeffs) == 0 or not all(math.isfinite(c) for c in coeffs):
        raise ValueError(f"disturbance.integrand: must be finite polynomial coefficients, got {coeffs}")
    return coeffs


class _IntegralDisturbance(AbstractDisturbance):
    """Shared evaluation of the disturbances driven by ``eta' = P(x_1)`` and ``D = m eta``."""

    n_eta: ClassVar[int] = 1

    @property
    def state_names(self) -> tuple[str, ...]:
        return (self.state_name,)

    def initial_state(self) -> np.ndarray:
        return np.array([self.eta0])

    def P(self, x1: float) -> float:
        return float(np.polynomial.polynomial.polyval(x1, self.integrand))

    def eta_dot(self, x, t, eta) -> np.ndarray:
        return np.array([self.P(x[0])])

    def D(self, x, t, eta) -> float:
        """The smooth part ``D = m eta`` of (2)."""
        return self.m * eta[0]

    def phi(self, x) -> float:
        """``phi(x) = |m P(x_1)|``, which equals ``|D'|`` (Assumption 1)."""
        return abs(self.m * self.P(x[0]))

    def phi_dot(self, x) -> float:
        """``d phi / dt = sign(m P) m P'(x_1) x_2``, exact when ``n >= 2`` (0 when ``n = 1``, where
        ``x_1' `` is not known to the controller and a differentiator must be used)."""
        if len(x) < 2:
            return 0.0
        dP = np.polynomial.polynomial.polyder(self.integrand)
        slope = float(np.polynomial.polynomial.polyval(x[0], dP)) if len(dP) else 0.0
        return float(np.sign(self.m * self.P(x[0])) * self.m * slope * x[1])

    def phi_depends_on_last_state(self, n: int) -> bool:
        return n == 1 and len(self.integrand) > 1

    def kernels(self) -> dict:
        """The shared integral kernels, with this disturbance's own ``d``, ``branch`` and guards.

        Those that evaluate ``P`` are sized (:class:`~fuzzydob.system.base.Sized`) by ``(i0, n)``:
        its coefficients are ``params()[i0:n]``."""
        d, branch, guards, regime, d_held = self._regime_kernels
        n = self.params().size
        shape = (n - len(self.integrand), n)
        return {"dist_eta_dot": Sized(_integral_eta_dot, shape), "dist_d": d, "dist_D": _integral_D,
                "dist_phi": Sized(_integral_phi, shape), "dist_phi_dot": Sized(_integral_phi_dot, shape),
                "dist_branch": branch, "dist_guards": Sized(guards, shape), "dist_regime": regime,
                "dist_d_held": d_held, "dist_phi_held": Sized(_integral_phi_held, shape),
                "dist_phi_dot_held": Sized(_integral_phi_dot_held, shape)}

    def _kink(self, x) -> float:
        """The last guard, ``m P(x_1)``: where ``phi = |m P(x_1)|`` has its kink."""
        return self.m * self.P(x[0])


@dataclass(frozen=True)
class JumpDisturbance(_IntegralDisturbance):
    """Piecewise disturbance with a jump at ``eta = threshold``: (44) and Remark 2's Case 2.

    ``d = m eta + below(t)`` when ``eta < threshold``, else ``m eta + above(t)``, with
    ``eta' = P(x_1) = sum_k integrand[k] x_1^k``.  Example 1 (44) is ``m = 1.5``,
    ``threshold = 0.5``, ``P = x_1^3``, ``below = 0.5 cos^2 t``, ``above = 0.5 sin^3 t``.
    """

    m: float
    threshold: float
    integrand: tuple[float, ...]
    below: TrigTerm = field(default_factory=TrigTerm)
    above: TrigTerm = field(default_factory=TrigTerm)
    eta0: float = 0.0
    state_name: str = "eta"

    kind: ClassVar[str] = "jump"

    def __post_init__(self):
        object.__setattr__(self, "integrand", _check_integrand(self.integrand))
        if not all(math.isfinite(v) for v in (self.m, self.threshold, self.eta0)):
            raise ValueError("disturbance: m, threshold and eta0 must be finite")

    def branch(self, x, t, eta) -> int:
        return 0 if eta[0] < self.threshold else 1

    def thresholds(self) -> tuple[float, ...]:
        """The values of ``eta`` where the regime changes (drawn in the integral-state panel)."""
        return (self.threshold,)

    def d(self, x, t, eta) -> float:
        """The compounded disturbance ``d(x, t)``."""
        term = self.below if eta[0] < self.threshold else self.above
        return self.m * eta[0] + term(t)

    guard_names: ClassVar[tuple[str, ...]] = ("eta - threshold", "m P(x1)")

    def guards(self, x, t, eta) -> np.ndarray:
        """``eta - threshold`` (the jump of (44)) and ``m P(x_1)`` (the kink of ``phi``)."""
        return np.array([eta[0] - self.threshold, self._kink(x)])

    def regime(self, mode) -> int:
        return 1 if mode[0] > 0 else 0

    @property
    def _regime_kernels(self):
        return _jump_d, _jump_branch, _jump_guards, _jump_regime, _jump_d_held

    def params(self) -> np.ndarray:
        """``dp``, laid out by :data:`JUMP`."""
        return JUMP.pack(m=self.m, i0=JUMP["P"], threshold=self.threshold, below=self.below.params(),
                         above=self.above.params(), P=self.integrand)


@dataclass(frozen=True)
class DeadZoneDisturbance(_IntegralDisturbance):
    """Dead-zone disturbance: (46) and Remark 2's Case 1.

    ``d = m (eta - b0) + upper(t)`` when ``eta >= b0``; ``0`` when ``-a0 < eta < b0``;
    ``m (eta + a0) + lower(t)`` when ``eta <= -a0``; ``eta' = P(x_1)``, ``D = m eta``.
    Example 2 (46) is ``m = 1.5``, ``b0 = 1.5``, ``a0 = 1.2``, ``P = theta``,
    ``upper = sin^2 t``, ``lower = 0.5 cos^3(2 t)``.
    """

    m: float
    a0: float
    b0: float
    integrand: tuple[float, ...]
    upper: TrigTerm = field(default_factory=TrigTerm)
    lower: TrigTerm = field(default_factory=TrigTerm)
    eta0: float = 0.0
    state_name: str = "eta"

    kind: ClassVar[str] = "dead-zone"

    def __post_init__(self):
        object.__setattr__(self, "integrand", _check_integrand(self.integrand))
        if not all(math.isfinite(v) for v in (self.m, self.a0, self.b0, self.eta0)):
            raise ValueError("disturbance: m, a0, b0 and eta0 must be finite")
        if -self.a0 >= self.b0:
            raise ValueError(f"disturbance: the dead zone needs -a0 < b0, got a0={self.a0}, b0={self.b0}")

    def thresholds(self) -> tuple[float, ...]:
        """The values of ``eta`` where the regime changes: ``b0`` and ``-a0``."""
        return (self.b0, -self.a0)

    def branch(self, x, t, eta) -> int:
        if eta[0] >= self.b0:
            return 1
        return -1 if eta[0] <= -self.a0 else 0

    def d(self, x, t, eta) -> float:
        """The compounded disturbance ``d(x, t)``."""
        if eta[0] >= self.b0:
            return self.m * (eta[0] - self.b0) + self.upper(t)
        if eta[0] <= -self.a0:
            return self.m * (eta[0] + self.a0) + self.lower(t)
        return 0.0

    guard_names: ClassVar[tuple[str, ...]] = ("eta - b0", "-a0 - eta", "m P(x1)")

    def guards(self, x, t, eta) -> np.ndarray:
        """``eta - b0`` and ``-a0 - eta`` (the edges of the dead zone (46)) and ``m P(x_1)``."""
        return np.array([eta[0] - self.b0, -self.a0 - eta[0], self._kink(x)])

    def regime(self, mode) -> int:
        if mode[0] > 0:
            return 1
        return -1 if mode[1] > 0 else 0

    @property
    def _regime_kernels(self):
        return _dead_zone_d, _dead_zone_branch, _dead_zone_guards, _dead_zone_regime, _dead_zone_d_held

    def params(self) -> np.ndarray:
        """``dp``, laid out by :data:`DEAD_ZONE`."""
        return DEAD_ZONE.pack(m=self.m, i0=DEAD_ZONE["P"], a0=self.a0, b0=self.b0, upper=self.upper.params(),
                              lower=self.lower.params(), P=self.integrand)


@dataclass(frozen=True)
class SinusoidalDisturbance(AbstractDisturbance):
    """A smooth, known disturbance ``d = D = amplitude sin(omega t + phase)`` (``eps = 0``).

    ``phi = |amplitude omega|`` bounds ``|D'|``; it has no internal state and one regime.
    Useful for checking observers against a disturbance whose estimate is predictable.
    """

    amplitude: float = 1.0
    omega: float = 1.0
    phase: float = 0.0

    kind: ClassVar[str] = "sinusoid"
    n_eta: ClassVar[int] = 0
    state_names: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self):
        if not all(math.isfinite(v) for v in (self.amplitude, self.omega, self.phase)):
            raise ValueError("disturbance: amplitude, omega and phase must be finite")

    def initial_state(self) -> np.ndarray:
        return np.zeros(0)

    def eta_dot(self, x, t, eta) -> np.ndarray:
        return np.zeros(0)

    def d(self, x, t, eta) -> float:
        return self.amplitude * math.sin(self.omega * t + self.phase)

    def D(self, x, t, eta) -> float:
        return self.d(x, t, eta)

    def phi(self, x) -> float:
        return abs(self.amplitude * self.omega)

    def phi_dot(self, x) -> float:
        return 0.0

    def phi_depends_on_last_state(self, n: int) -> bool:
        return False

    def branch(self, x, t, eta) -> int:
        return 0

    def thresholds(self) -> tuple[float, ...]:
        return ()

    def kernels(self) -> dict:
        return {**STATELESS, "dist_d": _sinusoid_d, "dist_D": _sinusoid_D, "dist_phi": _sinusoid_phi, "dist_phi_dot": _zero_phi_dot}

    def params(self) -> np.ndarray:
        """``dp``, laid out by :data:`SINUSOID`."""
        return SINUSOID.pack(amplitude=self.amplitude, omega=self.omega, phase=self.phase)


DISTURBANCES = {cls.kind: cls for cls in (JumpDisturbance, DeadZoneDisturbance, SinusoidalDisturbance)}

# --- compiled kernels ----------------------------------------------------------------------
# Parameter layouts of the integral disturbances start with [m, i0] where i0 is the index of the
# coefficients of P, which come last: jump [m, i0, threshold, below(5), above(5), P...];
# dead zone [m, i0, a0, b0, upper(5), lower(5), P...].  Sinusoid: [amplitude, omega, phase].
# A trig term's five numbers are [offset, amplitude, omega, sin_power, cos_power].


@njit(cache=True, inline="always")
def _ipow(v, k):
    out = 1.0
    for _ in range(k):
        out *= v
    return out


@njit(cache=True, inline="always")
def _trig(t, p, i):
    """A :class:`TrigTerm` compiled: ``offset + amplitude sin(omega t)^a cos(omega t)^b``."""
    # integer powers by multiplication (pow() was a tenth of the run time), and no sine or cosine
    # for a zero power (each is a fifth of a trigonometric term's cost; x^0 = 1 exactly)
    wt = p[i + _T_OMEGA] * t
    a, b = int(p[i + _T_SIN]), int(p[i + _T_COS])
    sa = _ipow(math.sin(wt), a) if a > 0 else 1.0
    cb = _ipow(math.cos(wt), b) if b > 0 else 1.0
    return p[i + _T_OFFSET] + p[i + _T_AMPLITUDE] * sa * cb


@njit(cache=True, inline="always")
def _poly(p, shape, x1):
    """``P(x_1)``, Horner, from the coefficients ``p[i0:n]`` (``shape = (i0, n)``)."""
    i0, n = shape
    acc = 0.0
    for k in range(n - 1, i0 - 1, -1):
        acc = acc * x1 + p[k]
    return acc


@njit(cache=True, inline="always")
def _poly_slope(p, shape, x1):
    """``P'(x_1)``, Horner, from the coefficients ``p[i0:n]`` (``shape = (i0, n)``)."""
    i0, n = shape
    acc = 0.0
    for k in range(n - 1, i0, -1):
        acc = acc * x1 + (k - i0) * p[k]
    return acc


@njit(cache=True, inline="always")
def _integral_eta_dot(x, t, eta, dp, out, shape):
    """``eta' = P(x_1)`` compiled: the integral state of (44), (46), Remark 2."""
    out[0] = _poly(dp, shape, x[0])


@njit(cache=True, inline="always")
def _integral_D(x, t, eta, dp):
    """The smooth part ``D = m eta`` of (2) compiled."""
    return dp[_M] * eta[0]


@njit(cache=True, inline="always")
def _integral_phi(x, dp, shape):
    """``phi(x) = |m P(x_1)|`` (Assumption 1) compiled."""
    return abs(dp[_M] * _poly(dp, shape, x[0]))


@njit(cache=True, inline="always")
def _integral_phi_dot(x, dp, shape):
    """``d phi / dt`` along ``x_1' = x_2`` compiled: the exact ``k_dot`` of (14)."""
    mp = dp[_M] * _poly(dp, shape, x[0])
    if mp == 0.0 or x.size < 2:
        return 0.0
    return math.copysign(1.0, mp) * dp[_M] * _poly_slope(dp, shape, x[0]) * x[1]


@njit(cache=True, inline="always")
def _jump_d(x, t, eta, dp):
    """The jump disturbance (44) compiled."""
    if eta[0] < dp[_J_THRESHOLD]:
        return dp[_M] * eta[0] + _trig(t, dp, _J_BELOW)
    return dp[_M] * eta[0] + _trig(t, dp, _J_ABOVE)


@njit(cache=True, inline="always")
def _jump_branch(x, t, eta, dp):
    """The regime of (44): 0 below the threshold, 1 above."""
    return 0.0 if eta[0] < dp[_J_THRESHOLD] else 1.0


@njit(cache=True, inline="always")
def _dead_zone_d(x, t, eta, dp):
    """The dead-zone disturbance (46) compiled."""
    if eta[0] >= dp[_DZ_B0]:
        return dp[_M] * (eta[0] - dp[_DZ_B0]) + _trig(t, dp, _DZ_UPPER)
    if eta[0] <= -dp[_DZ_A0]:
        return dp[_M] * (eta[0] + dp[_DZ_A0]) + _trig(t, dp, _DZ_LOWER)
    return 0.0


@njit(cache=True, inline="always")
def _dead_zone_branch(x, t, eta, dp):
    """The regime of (46): -1 below -a0, 0 inside, 1 above b0."""
    if eta[0] >= dp[_DZ_B0]:
        return 1.0
    return -1.0 if eta[0] <= -dp[_DZ_A0] else 0.0


# Guards and held regimes (the adaptive solver's events).  ``mode[k] > 0`` holds guard k
# positive for a whole step, so that d, phi and phi_dot are smooth within it; the solver changes
# mode only at a located crossing.  The last guard of an integral disturbance is ``m P(x_1)``, the
# kink of ``phi = |m P(x_1)|``.


@njit(cache=True, inline="always")
def _integral_phi_held(mode, x, dp, shape):
    """``phi = |m P(x_1)|`` on the side ``mode[-1]`` of its kink: ``mode[-1] m P(x_1)``."""
    return mode[mode.size - 1] * dp[_M] * _poly(dp, shape, x[0])


@njit(cache=True, inline="always")
def _integral_phi_dot_held(mode, x, dp, shape):
    """``d phi / dt`` on the side ``mode[-1]`` of the kink: ``mode[-1] m P'(x_1) x_2``."""
    if x.size < 2:
        return 0.0
    return mode[mode.size - 1] * dp[_M] * _poly_slope(dp, shape, x[0]) * x[1]


@njit(cache=True, inline="always")
def _jump_guards(x, t, eta, dp, out, shape):
    """The guards of (44): ``eta - threshold`` and ``m P(x_1)``."""
    out[0] = eta[0] - dp[_J_THRESHOLD]
    out[1] = dp[_M] * _poly(dp, shape, x[0])


@njit(cache=True, inline="always")
def _jump_regime(mode, dp):
    return 1.0 if mode[0] > 0 else 0.0


@njit(cache=True, inline="always")
def _jump_d_held(mode, x, t, eta, dp):
    """(44) in the regime ``mode[0]`` (above the threshold when positive)."""
    if mode[0] > 0:
        return dp[_M] * eta[0] + _trig(t, dp, _J_ABOVE)
    return dp[_M] * eta[0] + _trig(t, dp, _J_BELOW)


@njit(cache=True, inline="always")
def _dead_zone_guards(x, t, eta, dp, out, shape):
    """The guards of (46): ``eta - b0``, ``-a0 - eta`` and ``m P(x_1)``."""
    out[0] = eta[0] - dp[_DZ_B0]
    out[1] = -dp[_DZ_A0] - eta[0]
    out[2] = dp[_M] * _poly(dp, shape, x[0])


@njit(cache=True, inline="always")
def _dead_zone_regime(mode, dp):
    if mode[0] > 0:
        return 1.0
    return -1.0 if mode[1] > 0 else 0.0


@njit(cache=True, inline="always")
def _dead_zone_d_held(mode, x, t, eta, dp):
    """(46) in the regime selected by ``mode``."""
    if mode[0] > 0:
        return dp[_M] * (eta[0] - dp[_DZ_B0]) + _trig(t, dp, _DZ_UPPER)
    if mode[1] > 0:
        return dp[_M] * (eta[0] + dp[_DZ_A0]) + _trig(t, dp, _DZ_LOWER)
    return 0.0


@njit(cache=True, inline="always")
def _no_eta_dot(x, t, eta, dp, out):
    pass


@njit(cache=True, inline="always")
def _zero_phi_dot(x, dp):
    return 0.0


@njit(cache=True, inline="always")
def _one_branch(x, t, eta, dp):
    return 0.0


@njit(cache=True, inline="always")
def _sinusoid_d(x, t, eta, dp):
    """``d = amplitude sin(omega t + phase)`` compiled."""
    return dp[_S_AMPLITUDE] * math.sin(dp[_S_OMEGA] * t + dp[_S_PHASE])


@njit(cache=True, inline="always")
def _sinusoid_D(x, t, eta, dp):
    return dp[_S_AMPLITUDE] * math.sin(dp[_S_OMEGA] * t + dp[_S_PHASE])


@njit(cache=True, inline="always")
def _sinusoid_phi(x, dp):
    return abs(dp[_S_AMPLITUDE] * dp[_S_OMEGA])


#: Kernels for a disturbance without internal states and with one regime.
STATELESS = {"dist_eta_dot": _no_eta_dot, "dist_branch": _one_branch}
