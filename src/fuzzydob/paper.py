"""The paper's Examples 1 and 2 (Section V) as ready closed loops.

Numbers the paper omits follow the project's reading notes: the five-rule diagonal fuzzy basis
with centres ``-2..2`` and ``exp(-(x_i - c)^2 / 4)``, scalar ``Gamma``, ``W_hat(0) = 0``,
``zeta_hat(0) = 10`` (the paper's ``D_hat(0) = zeta_hat(0) = 10`` cannot both hold when
``e_f(0) != 0``), and the constant-gain baseline with ``L = k0`` and ``z(0) = 10``.  See
``docs/reproduction.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import ClassVar

from .closed_loop import ClosedLoop
from .system.controller import AdaptiveFuzzyController
from .system.differentiators import LevantDifferentiator
from .system.disturbances import DeadZoneDisturbance, JumpDisturbance, TrigTerm
from .system.filtered_error import FilteredError
from .system.fuzzy import FuzzyBasis
from .system.dob import OBSERVERS, ConstantGainObserver, ExtendedStateObserver, NoObserver, SetInvarianceObserver, StateGainObserver
from .system.plants import Example1Plant, LinearPlant
from .system.references import SinusoidReference

EXAMPLES = (1, 2)
KDOT = ("exact", "levant")
#: Default Lipschitz constant of the differentiator for both examples: along the exact-k_dot
#: runs, |d^2 phi / dt^2| stays below 5.1 (Example 1) and, away from theta = 0 where phi has a
#: kink, below 7.6 (Example 2); see docs/differentiator.md.
KDOT_L = 10.0


@dataclass(frozen=True)
class Airframe:
    """Longitudinal pitch model of (45): ``q' = f0 + f1 q + f2 theta + f3 u``.

    ``f0 = qbar S c_A Cm0 / I_y``, ``f1 = qbar S c_A Cmq / I_y * (c_A / V)``,
    ``f2 = qbar S c_A Cm_theta / I_y``, ``f3 = qbar S c_A Cm_delta / I_y``, ``qbar = rho V^2 / 2``.

    The paper prints ``f1`` without the factor that makes the pitch rate dimensionless; here it
    is ``c_A / V``, the convention of the source of the defaults.  The defaults are a published
    cargo-drop longitudinal model of a Tu-154-class transport at 600 m: ``V = 97.2`` m/s,
    ``rho = 1.167`` kg/m^3, ``S = 201.45`` m^2, ``c_A = 5.285`` m, ``Cmq = -13``,
    ``Cm_theta = -1.83`` (read as ``Cm_alpha``), ``Cm_delta = -0.96``, ``Cm0 = 0.2``.  The source
    gives ``qbar S c_A / I_y = 0.907`` s^-2, from which ``I_y`` below is derived.  ``trimmed``
    sets ``f0 = 0`` (the default; ``0.181`` untrimmed).
    """

    V: float = 97.2
    rho: float = 1.167
    S: float = 201.45
    c_A: float = 5.285
    I_y: float = 0.5 * 1.167 * 97.2**2 * 201.45 * 5.285 / 0.907
    Cm0: float = 0.2
    Cmq: float = -13.0
    Cm_theta: float = -1.83
    Cm_delta: float = -0.96
    trimmed: bool = True

    kind: ClassVar[str] = "airframe"

    def __post_init__(self):
        for name in ("V", "rho", "S", "c_A", "I_y"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"airframe.{name}: must be > 0, got {v}")
        if self.Cm_delta == 0:
            raise ValueError("airframe.Cm_delta: must be nonzero (it sets the control gain f3), got 0")

    def coefficients(self) -> tuple[float, float, float, float]:
        """``(f0, f1, f2, f3)`` of (45)."""
        scale = 0.5 * self.rho * self.V**2 * self.S * self.c_A / self.I_y
        f0 = 0.0 if self.trimmed else scale * self.Cm0
        return (f0, scale * self.Cmq * self.c_A / self.V, scale * self.Cm_theta, scale * self.Cm_delta)

    def plant(self) -> LinearPlant:
        f0, f1, f2, f3 = self.coefficients()
        return LinearPlant(a=(f2, f1), b=f3, a0=f0)


#: Example 2's default coefficients (NOTES section 3): f0..f3 = 0, -0.64, -1.66, -0.87.
EXAMPLE2_COEFFICIENTS = (0.0, -0.64, -1.66, -0.87)


def example2_plant(f0=0.0, f1=-0.64, f2=-1.66, f3=-0.87) -> LinearPlant:
    """The aircraft pitch plant (45) from its coefficients (defaults: the rounded airframe)."""
    return LinearPlant(a=(f2, f1), b=f3, a0=f0)


def example1_disturbance() -> JumpDisturbance:
    """(44): ``d = 1.5 g + 0.5 cos^2 t`` if ``g < 0.5`` else ``1.5 g + 0.5 sin^3 t``, ``g' = x_1^3``, ``g(0) = 1``."""
    return JumpDisturbance(
        m=1.5, threshold=0.5, integrand=(0.0, 0.0, 0.0, 1.0),
        below=TrigTerm(amplitude=0.5, cos_power=2), above=TrigTerm(amplitude=0.5, sin_power=3),
        eta0=1.0, state_name="g_x1",
    )


def example2_disturbance() -> DeadZoneDisturbance:
    """(46): dead zone on ``mu = int theta`` between ``-1.2`` and ``1.5``, slope 1.5, ``mu(0) = 0``."""
    return DeadZoneDisturbance(
        m=1.5, a0=1.2, b0=1.5, integrand=(0.0, 1.0),
        upper=TrigTerm(amplitude=1.0, sin_power=2), lower=TrigTerm(amplitude=0.5, cos_power=3, omega=2.0),
        eta0=0.0, state_name="mu",
    )


def remark2_case1(m_l: float = 1.0, a0: float = 1.0, b0: float = 1.0) -> DeadZoneDisturbance:
    """Remark 2, Case 1 (dead zone): ``mu' = x_1^3``; ``m_l (mu - b0) + sin^3 t`` above ``b0``,
    ``0`` in ``[-a0, b0]``, ``m_l (mu + a0) + cos t sin t`` below ``-a0``; ``phi = |m_l x_1^3|``.

    The remark leaves the constants free; the defaults are placeholders of order one.
    """
    return DeadZoneDisturbance(
        m=m_l, a0=a0, b0=b0, integrand=(0.0, 0.0, 0.0, 1.0),
        upper=TrigTerm(amplitude=1.0, sin_power=3), lower=TrigTerm(amplitude=1.0, sin_power=1, cos_power=1),
        state_name="mu",
    )


def remark2_case2(m_p: float = 1.0, a0: float = 1.0) -> JumpDisturbance:
    """Remark 2, Case 2 (jump): ``g' = x_1^2 + x_1``; ``m_p g + cos^2 t + 1.5`` below ``-a0``,
    ``m_p g + sin^3 t`` from ``-a0`` on; ``phi = |m_p (x_1^2 + x_1)|``.
    """
    return JumpDisturbance(
        m=m_p, threshold=-a0, integrand=(0.0, 1.0, 1.0),
        below=TrigTerm(amplitude=1.0, cos_power=2, offset=1.5), above=TrigTerm(amplitude=1.0, sin_power=3),
        state_name="g",
    )


#: (k0, c2) of each example: the state-gain observer's k0, the set-invariance observer's c2
#: (the constant-gain baseline uses L = k0).
OBSERVER_GAINS = {1: (5.5, 5.5), 2: (7.5, 7.5)}


def experiment_file(number: int) -> Path:
    """The experiment file shipped for Example ``number`` (``fuzzydob run --example N`` runs it)."""
    if number not in EXAMPLES:
        raise ValueError(f"example: must be one of {', '.join(map(str, EXAMPLES))}, got {number!r}")
    return Path(str(resources.files("fuzzydob").joinpath("experiments", f"example{number}.toml")))


#: The extended state observer's bandwidth on each example (not in the paper, which does not
#: compare it): ``omega_o = 4 c1``, within Gao's rule of thumb of 3 to 5 times the controller's
#: bandwidth, here ``c1``, the rate of the filtered error (docs/output-feedback.md).
ESO_BANDWIDTH = {1: 14.0, 2: 10.0}
#: The plant's order in each example.
ORDER = {1: 3, 2: 2}


def observer_for(number: int, name: str, kdot: str = "exact", kdot_L: float = KDOT_L):
    """Example ``number``'s observer ``name`` with the paper's gains (the ESO with
    :data:`ESO_BANDWIDTH`)."""
    if name == ExtendedStateObserver.kind:
        if kdot != "exact":
            raise ValueError(f"kdot: only the state-gain observer uses k_dot, not {name!r}")
        return ExtendedStateObserver(omega_o=ESO_BANDWIDTH[number], n=ORDER[number])
    k0, c2 = OBSERVER_GAINS[number]
    return _observer(name, k0=k0, c2=c2, kdot=kdot, kdot_L=kdot_L)


def _observer(name: str, k0: float, c2: float, kdot: str, kdot_L: float):
    if name not in OBSERVERS:
        raise ValueError(f"observer: must be one of {', '.join(OBSERVERS)}, got {name!r}")
    if kdot not in KDOT:
        raise ValueError(f"kdot: must be one of {', '.join(KDOT)}, got {kdot!r}")
    if kdot == "levant" and name != "state-gain":
        raise ValueError(f"kdot: only the state-gain observer uses k_dot, not {name!r}")
    differentiator = LevantDifferentiator(L=kdot_L) if kdot == "levant" else None
    return {
        "state-gain": lambda: StateGainObserver(k0=k0, zeta_hat0=10.0, kdot=differentiator),
        "set-invariance": lambda: SetInvarianceObserver(c2=c2, zeta_hat0=10.0),
        "constant-gain": lambda: ConstantGainObserver(L=k0, z0=10.0),
        "none": NoObserver,
    }[name]()


def paper_example(number: int, observer: str = "state-gain", basis: str = "diagonal", airframe: Airframe | None = None,
                  kdot: str = "exact", kdot_L: float = KDOT_L) -> ClosedLoop:
    """Example 1 ((43)-(44)) or Example 2 ((45)-(46)) with the chosen observer and rule base.

    Example 1: ``x(0) = (0.5, 1, 0.5)``, ``g(x_1, 0) = 1``, ``c1 = 3.5``, ``Lambda = (1, 1.5)``,
    ``gamma = Gamma = 1.5``, ``k = 5.5 + 1.5 |x_1^3|``, ``c2 = 5.5``.
    Example 2: ``(theta, q)(0) = (0.5, 0)``, ``mu(0) = 0``, ``c1 = 2.5``, ``lambda_1 = 0.5``,
    ``gamma = 1.5``, ``Gamma = 2``, ``k = 7.5 + 1.5 |theta|``, ``c2 = 7.5``.  ``airframe``
    replaces the default coefficients of (45) by those of another aircraft.  ``kdot = "levant"``
    estimates the state-gain observer's ``k_dot`` with the implicit sliding-mode differentiator
    of Lipschitz constant ``kdot_L`` instead of the exact chain rule (Remark 5).
    """
    fuzzy = FuzzyBasis(rules=basis)
    if number == 1:
        return ClosedLoop(
            plant=Example1Plant(),
            disturbance=example1_disturbance(),
            observer=observer_for(1, observer, kdot, kdot_L),
            x0=(0.5, 1.0, 0.5),
            controller=AdaptiveFuzzyController(c1=3.5, gamma=1.5, Gamma=1.5),
            filtered_error=FilteredError((1.0, 1.5)),
            reference=SinusoidReference(),
            basis=fuzzy,
        )
    if number == 2:
        return ClosedLoop(
            plant=airframe.plant() if airframe is not None else example2_plant(),
            disturbance=example2_disturbance(),
            observer=observer_for(2, observer, kdot, kdot_L),
            x0=(0.5, 0.0),
            controller=AdaptiveFuzzyController(c1=2.5, gamma=1.5, Gamma=2.0),
            filtered_error=FilteredError((0.5,)),
            reference=SinusoidReference(),
            basis=fuzzy,
        )
    raise ValueError(f"example: must be one of {', '.join(map(str, EXAMPLES))}, got {number!r}")
