"""The actuator between the controller and the plant: rate limit, saturation, dead zone, quantisation.

The paper's control law (8) assumes that the plant receives the ``u`` it computes.  A real
actuator delivers ``u_applied = A(u)`` instead, the composition, in this order, of

* a first-order actuator state (``tau``) with a rate limit (``rate_max``),
  ``u_a' = clip((u - u_a) / tau, -rate_max, rate_max)``, whose output is ``u_a`` (without ``tau``
  the command passes straight on);
* a saturation ``sat(v) = clip(v, -u_max, u_max)``;
* a dead zone with edges ``b_left < 0 < b_right`` (any ``b_left < b_right`` is allowed) and
  slopes ``m_left``, ``m_right`` (the model of Tao and Kokotovic, "Adaptive control of plants with
  unknown dead-zones", IEEE TAC 39(1), 1994)::

      DZ(v) = m_right (v - b_right)   if v >= b_right
              0                       if b_left < v < b_right
              m_left (v - b_left)     if v <= b_left

* a uniform quantiser of step ``quantum``, ``q(v) = quantum floor(v / quantum + 1/2)`` (halves
  round up, the same in every twin).

Each stage is off unless its key is given.  ``u`` stays what the controller commands (so the
metrics ``max_abs_u`` and ``control_energy`` keep their meaning); ``u_applied`` is what the plant
gets.  The controller knows its actuator's model, so the disturbance observers are fed
``g u_applied`` (``observer_input = "applied"``); ``"commanded"`` feeds them ``g u`` instead, the
design that ignores the actuator.  With a sampled-data controller the actuator acts on the held
command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from .base import Layout

#: ``ap``, the actuator's numbers as its kernels read them: a stage that is off is the identity
#: (``u_max = inf``, the dead zone's edges 0 with slopes 1, ``quantum = 0``, ``rate_max = inf``).
AP = Layout("u_max", "b_left", "b_right", "m_left", "m_right", "quantum", "tau", "rate_max", "applied")
_U_MAX, _B_L, _B_R, _M_L, _M_R, _Q, _TAU, _RATE, _APPLIED = (AP[k] for k in (
    "u_max", "b_left", "b_right", "m_left", "m_right", "quantum", "tau", "rate_max", "applied"))

#: What the disturbance observers are fed: ``g u_applied`` or ``g u``.
OBSERVER_INPUTS = ("applied", "commanded")


def _positive(name: str, v) -> None:
    if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
        raise ValueError(f"actuator.{name}: must be > 0, got {v!r}")


@dataclass(frozen=True)
class Actuator:
    """What stands between the command ``u`` of (8) and the plant (1).

    Parameters
    ----------
    u_max
        Saturation level: the plant never gets ``|u_applied| > u_max``.
    rate_max, tau
        The actuator's first-order state ``u_a' = clip((u - u_a) / tau, -rate_max, rate_max)``
        (``rate_max`` needs ``tau``; ``tau`` alone is a first-order lag).
    dead_zone, m_left, m_right
        The dead zone's edges ``[b_left, b_right]`` and its slopes (1 by default; slopes need a
        dead zone).
    quantum
        Step of the uniform quantiser.
    u_a0
        The actuator state's initial value (with ``tau`` only).
    observer_input
        ``"applied"`` (the disturbance observers are fed ``g u_applied``: the controller knows
        its actuator) or ``"commanded"`` (``g u``).
    """

    u_max: float | None = None
    rate_max: float | None = None
    tau: float | None = None
    dead_zone: tuple[float, ...] | None = None
    m_left: float = 1.0
    m_right: float = 1.0
    quantum: float | None = None
    u_a0: float = 0.0
    observer_input: str = "applied"

    kind: ClassVar[str] = "actuator"

    def __post_init__(self):
        for name in ("u_max", "rate_max", "tau", "quantum", "m_left", "m_right"):
            _positive(name, getattr(self, name))
        if self.rate_max is not None and self.tau is None:
            raise ValueError(f"actuator.rate_max: needs tau, the time constant of u_a' = clip((u - u_a)/tau, "
                             f"-rate_max, rate_max); got rate_max = {self.rate_max} without it")
        if self.dead_zone is not None:
            dz = tuple(self.dead_zone)
            if len(dz) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in dz):
                raise ValueError(f"actuator.dead_zone: must be two finite numbers [b_left, b_right], got {self.dead_zone!r}")
            if not dz[0] < dz[1]:
                raise ValueError(f"actuator.dead_zone: needs b_left < b_right, got [{dz[0]}, {dz[1]}] (reversed edges?)")
            object.__setattr__(self, "dead_zone", tuple(float(v) for v in dz))
        elif (self.m_left, self.m_right) != (1.0, 1.0):
            raise ValueError(f"actuator.m_left, m_right: the slopes of a dead zone; give dead_zone too "
                             f"(got m_left = {self.m_left}, m_right = {self.m_right} without it)")
        if not (isinstance(self.u_a0, (int, float)) and not isinstance(self.u_a0, bool) and math.isfinite(self.u_a0)):
            raise ValueError(f"actuator.u_a0: must be a finite number, got {self.u_a0!r}")
        if self.u_a0 != 0.0 and self.tau is None:
            raise ValueError(f"actuator.u_a0: the initial actuator state needs tau (got u_a0 = {self.u_a0} without it)")
        if self.observer_input not in OBSERVER_INPUTS:
            raise ValueError(f"actuator.observer_input: must be one of {', '.join(OBSERVER_INPUTS)}, got {self.observer_input!r}")

    # --- the state block u_a -----------------------------------------------------------------
    @property
    def n_u_a(self) -> int:
        """Size of the block ``u_a``: 1 with ``tau``, else 0."""
        return 0 if self.tau is None else 1

    @property
    def state_names(self) -> tuple[str, ...]:
        return ("u_a",) * self.n_u_a

    def initial_state(self) -> np.ndarray:
        return np.full(self.n_u_a, float(self.u_a0))

    # --- plain evaluation --------------------------------------------------------------------
    def applied(self, u: float, u_a=()) -> float:
        """``u_applied``: saturation, dead zone and quantiser applied to ``u_a`` (with ``tau``) or ``u``."""
        v = float(u_a[0]) if self.tau is not None else float(u)
        if self.u_max is not None:
            v = min(max(v, -self.u_max), self.u_max)
        v = self.dead_zone_only(v)
        return self.quantised(v)

    def quantised(self, v: float) -> float:
        """The uniform quantiser, ``quantum floor(v / quantum + 1/2)`` (the identity without one)."""
        return v if self.quantum is None else self.quantum * math.floor(v / self.quantum + 0.5)

    def u_a_dot(self, u: float, u_a) -> np.ndarray:
        """``u_a' = clip((u - u_a) / tau, -rate_max, rate_max)`` (empty without ``tau``)."""
        if self.tau is None:
            return np.zeros(0)
        r = (float(u) - float(u_a[0])) / self.tau
        if self.rate_max is not None:
            r = min(max(r, -self.rate_max), self.rate_max)
        return np.array([r])

    def observed(self, u: float, u_applied: float) -> float:
        """What the disturbance observers multiply by ``g``: ``u_applied``, or ``u`` when
        ``observer_input = "commanded"``."""
        return u_applied if self.observer_input == "applied" else u

    def dead_zone_only(self, v: float) -> float:
        """The dead zone alone (the identity without one)."""
        if self.dead_zone is None:
            return float(v)
        b_l, b_r = self.dead_zone
        return self.m_right * (v - b_r) if v >= b_r else self.m_left * (v - b_l) if v <= b_l else 0.0

    def inverse(self, u_d: float) -> float:
        """The dead-zone inverse of the desired input ``u_d`` (Tao and Kokotovic):
        ``u_d / m_right + b_right`` for ``u_d > 0``, ``u_d / m_left + b_left`` for ``u_d < 0``, 0 at 0,
        so that the dead zone gives ``u_d`` back."""
        if self.dead_zone is None:
            return float(u_d)
        b_l, b_r = self.dead_zone
        return u_d / self.m_right + b_r if u_d > 0.0 else u_d / self.m_left + b_l if u_d < 0.0 else 0.0

    def saturated(self, u) -> np.ndarray:
        """Where the command exceeds the saturation level, ``|u| > u_max`` (all false without one)."""
        u = np.asarray(u, dtype=float)
        return np.zeros(u.shape, dtype=bool) if self.u_max is None else np.abs(u) > self.u_max

    # --- guards: the edges of the saturation, the dead zone and the rate limit (the adaptive solver's events)
    @property
    def guard_names(self) -> tuple[str, ...]:
        """The saturation's two edges and the dead zone's two, then (with ``tau``) the rate
        limit's two.  A stage that is off has its guards, constant (+1): one structure for every
        actuator of the same ``tau``."""
        rate = ("actuator.rate_max+", "actuator.rate_max-") if self.tau is not None else ()
        return ("actuator.u_max+", "actuator.u_max-", "actuator.dead_zone.right", "actuator.dead_zone.left", *rate)

    def structure_flags(self, n: int) -> dict[str, bool | int]:
        """The structure constants of the generated right-hand side an actuator decides (see
        :meth:`fuzzydob.system.base.AbstractComponent.structure_flags`)."""
        return {"ACTUATED": True, "N_GUARD_A": len(self.guard_names)}

    @staticmethod
    def absent_flags() -> dict[str, bool | int]:
        """Those constants in a loop without an actuator."""
        return {"ACTUATED": False, "N_GUARD_A": 0}

    def guards(self, u: float, u_a=()) -> np.ndarray:
        """The guard values (numpy twin of ``act_guards``): ``u_max - v`` and ``v + u_max`` for the
        actuator's input ``v`` (``u_a`` with ``tau``, else ``u``), ``sat(v) - b_right`` and
        ``sat(v) - b_left``, and ``rate_max - r``, ``r + rate_max`` for ``r = (u - u_a)/tau``."""
        v = float(u_a[0]) if self.tau is not None else float(u)
        out = [1.0, 1.0, 1.0, 1.0]
        if self.u_max is not None:
            out[0], out[1] = self.u_max - v, v + self.u_max
            v = min(max(v, -self.u_max), self.u_max)
        if self.dead_zone is not None:
            out[2], out[3] = v - self.dead_zone[1], v - self.dead_zone[0]
        if self.tau is not None:
            r = (float(u) - float(u_a[0])) / self.tau
            out += [1.0, 1.0] if self.rate_max is None else [self.rate_max - r, r + self.rate_max]
        return np.array(out)

    def applied_held(self, mode, u: float, u_a=()) -> float:
        """``u_applied`` on the held sides ``mode`` of the guards (the quantiser live; twin of
        ``act_apply_held``): saturated where ``mode`` says so, unclipped otherwise."""
        v = float(u_a[0]) if self.tau is not None else float(u)
        if self.u_max is not None:
            v = self.u_max if mode[0] < 0 else -self.u_max if mode[1] < 0 else v
        if self.dead_zone is not None:
            b_l, b_r = self.dead_zone
            v = self.m_right * (v - b_r) if mode[2] >= 0 else self.m_left * (v - b_l) if mode[3] < 0 else 0.0
        return self.quantised(v)

    def u_a_dot_held(self, mode, u: float, u_a) -> np.ndarray:
        """``u_a'`` on the held sides ``mode[4:6]`` of the rate limit's guards (twin of ``act_rate_held``)."""
        if self.tau is None:
            return np.zeros(0)
        if self.rate_max is not None and mode[4] < 0:
            return np.array([self.rate_max])
        if self.rate_max is not None and mode[5] < 0:
            return np.array([-self.rate_max])
        return np.array([(float(u) - float(u_a[0])) / self.tau])

    # --- compiled form -------------------------------------------------------------------
    def kernels(self) -> dict:
        return {"act_apply": _applied, "act_rate": _rate, "act_observed": _observed, "act_inverse": _inverse,
                "act_dead_zone": _dead_zone, "act_guards": _guards, "act_apply_held": _applied_held,
                "act_rate_held": _rate_held}

    def params(self) -> np.ndarray:
        """``ap``, laid out by :data:`AP` (a stage that is off is the identity)."""
        b_l, b_r = (0.0, 0.0) if self.dead_zone is None else self.dead_zone
        return AP.pack(u_max=math.inf if self.u_max is None else self.u_max, b_left=b_l, b_right=b_r,
                       m_left=self.m_left, m_right=self.m_right, quantum=0.0 if self.quantum is None else self.quantum,
                       tau=1.0 if self.tau is None else self.tau, rate_max=math.inf if self.rate_max is None else self.rate_max,
                       applied=1.0 if self.observer_input == "applied" else 0.0)


@njit(cache=True, inline="always")
def _applied(v, ap):
    """``u_applied`` from the actuator's input ``v`` (``u_a``, or ``u`` without ``tau``):
    saturation, dead zone, quantiser, each the identity when off."""
    v = _dead_zone(min(max(v, -ap[_U_MAX]), ap[_U_MAX]), ap)
    return _quantised(v, ap)


@njit(cache=True, inline="always")
def _applied_held(mode, v, ap):
    """``u_applied`` on the held sides ``mode`` of the saturation's and the dead zone's guards."""
    if mode[0] < 0.0:
        v = ap[_U_MAX]
    elif mode[1] < 0.0:
        v = -ap[_U_MAX]
    if mode[2] >= 0.0:
        v = ap[_M_R] * (v - ap[_B_R])
    elif mode[3] < 0.0:
        v = ap[_M_L] * (v - ap[_B_L])
    else:
        v = 0.0
    return _quantised(v, ap)


@njit(cache=True, inline="always")
def _guards(v, u, u_a, ap, out):
    """The guards of the actuator's input ``v`` and, when ``out`` has six, of its rate: +1 for a
    stage that is off (a dead zone is on when ``b_left < b_right``)."""
    out[0] = 1.0
    out[1] = 1.0
    if ap[_U_MAX] < math.inf:
        out[0] = ap[_U_MAX] - v
        out[1] = v + ap[_U_MAX]
        v = min(max(v, -ap[_U_MAX]), ap[_U_MAX])
    out[2] = 1.0
    out[3] = 1.0
    if ap[_B_L] < ap[_B_R]:
        out[2] = v - ap[_B_R]
        out[3] = v - ap[_B_L]
    if out.size > 4:
        out[4] = 1.0
        out[5] = 1.0
        if ap[_RATE] < math.inf:
            r = (u - u_a) / ap[_TAU]
            out[4] = ap[_RATE] - r
            out[5] = r + ap[_RATE]


@njit(cache=True, inline="always")
def _rate_held(mode, u, u_a, ap):
    """``u_a'`` on the held sides ``mode`` of the rate limit's guards."""
    if mode[0] < 0.0:
        return ap[_RATE]
    if mode[1] < 0.0:
        return -ap[_RATE]
    return (u - u_a) / ap[_TAU]


@njit(cache=True, inline="always")
def _quantised(v, ap):
    """The uniform quantiser (the identity when ``quantum = 0``)."""
    if ap[_Q] > 0.0:
        return ap[_Q] * math.floor(v / ap[_Q] + 0.5)
    return v


@njit(cache=True, inline="always")
def _dead_zone(v, ap):
    """The dead zone alone (the identity when off: edges 0, slopes 1)."""
    if v >= ap[_B_R]:
        return ap[_M_R] * (v - ap[_B_R])
    if v <= ap[_B_L]:
        return ap[_M_L] * (v - ap[_B_L])
    return 0.0


@njit(cache=True, inline="always")
def _inverse(u_d, ap):
    """The dead-zone inverse of the desired input ``u_d``."""
    if u_d > 0.0:
        return u_d / ap[_M_R] + ap[_B_R]
    if u_d < 0.0:
        return u_d / ap[_M_L] + ap[_B_L]
    return 0.0


@njit(cache=True, inline="always")
def _rate(u, u_a, ap):
    """``u_a' = clip((u - u_a) / tau, -rate_max, rate_max)``."""
    return min(max((u - u_a) / ap[_TAU], -ap[_RATE]), ap[_RATE])


@njit(cache=True, inline="always")
def _observed(u, u_applied, ap):
    """What the disturbance observers multiply by ``g``: ``u_applied`` or the command ``u``."""
    if ap[_APPLIED] > 0.0:
        return u_applied
    return u


def no_actuator_kernels() -> dict:
    """The kernels of the roles ``act_*`` in a loop without an actuator (never called: the
    generated code prunes their calls at compile time)."""
    return {"act_apply": _no_apply, "act_rate": _no_rate, "act_observed": _no_observed, "act_inverse": _no_apply,
            "act_dead_zone": _no_apply, "act_guards": _no_guards, "act_apply_held": _no_held, "act_rate_held": _no_rate_held}


@njit(cache=True, inline="always")
def _no_apply(v, ap):
    return v


@njit(cache=True, inline="always")
def _no_rate(u, u_a, ap):
    return 0.0


@njit(cache=True, inline="always")
def _no_observed(u, u_applied, ap):
    return u


@njit(cache=True, inline="always")
def _no_guards(v, u, u_a, ap, out):
    pass


@njit(cache=True, inline="always")
def _no_held(mode, v, ap):
    return v


@njit(cache=True, inline="always")
def _no_rate_held(mode, u, u_a, ap):
    return 0.0
