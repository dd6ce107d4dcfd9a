"""The closed loop as data: components, initial conditions, state layout, and a plain evaluation.

The closed-loop state is one vector ``s = [x (n) | eta (n_eta) | W_hat (N) | z (n_z) | x_hat | u_a | chi]``:
plant states, the disturbance's internal states (its integrals), the fuzzy weights, the
observer's states, for output feedback a state observer's estimate (``n`` states, else
none), for an actuator with a first-order state that state, and the controller's auxiliary
(anti-windup) state (each empty without one).  :meth:`ClosedLoop.evaluate` is the plain numpy
evaluation of its right-hand side, built from each component's own methods; the compiled kernel
(``fuzzydob.engine``) must agree with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .system.filtered_error import FilteredError
from .system.fuzzy import FuzzyBasis
from .layout import BLOCKS, block_slices, signals
from .system.actuator import Actuator
from .system.base import AbstractController, AbstractDisturbance, AbstractPlant, AbstractReference
from .system.dob.base import AbstractDisturbanceObserver
from .system.references import SinusoidReference
from .system.sensing.base import AbstractSensor, AbstractStateObserver

#: The interface each slot's component must implement.
INTERFACES = {
    "plant": AbstractPlant,
    "disturbance": AbstractDisturbance,
    "observer": AbstractDisturbanceObserver,
    "controller": AbstractController,
    "filtered_error": FilteredError,
    "reference": AbstractReference,
    "basis": FuzzyBasis,
}
#: The slots that may hold ``None``.
OPTIONAL = {"measurement": AbstractSensor, "state_observer": AbstractStateObserver, "actuator": Actuator}


class SingularGain(ArithmeticError):
    """The control gain ``|g(x)|`` fell below ``g_min``, where (8) would divide by it."""


@dataclass(frozen=True)
class ClosedLoop:
    """Plant (1), disturbance (2), reference, fuzzy basis (6), filtered error (4), controller
    (8)-(9) and observer, with the initial plant state ``x0`` and weights ``W_hat0``.

    The disturbance's and the observer's initial states are their own fields (``eta0``,
    ``zeta_hat0``...).  ``W_hat0`` defaults to zero.  ``measurement`` makes the controller a
    sampled-data one with sensor noise (default: exact continuous measurement);
    ``state_observer`` makes it output feedback (default: the whole state is measured);
    ``actuator`` puts an :class:`~fuzzydob.system.actuator.Actuator` (saturation, dead zone, rate
    limit, quantiser) between the command ``u`` and the plant (default: the plant gets ``u``).  Derive a
    variant with ``dataclasses.replace(loop, observer=..., x0=...)``, as for every component.
    """

    plant: AbstractPlant
    disturbance: AbstractDisturbance
    observer: AbstractDisturbanceObserver
    x0: tuple[float, ...]
    controller: AbstractController
    filtered_error: FilteredError
    reference: AbstractReference = field(default_factory=SinusoidReference)
    basis: FuzzyBasis = field(default_factory=FuzzyBasis)
    W_hat0: tuple[float, ...] | None = None
    measurement: AbstractSensor | None = None
    state_observer: AbstractStateObserver | None = None
    actuator: Actuator | None = None

    def __post_init__(self):
        for slot, interface in {**INTERFACES, **OPTIONAL}.items():
            value = getattr(self, slot)
            if not isinstance(value, interface) and not (slot in OPTIONAL and value is None):
                raise TypeError(f"{slot}: must be a {interface.__name__}, got {type(value).__name__}")
        x0 = tuple(float(v) for v in np.atleast_1d(self.x0))
        object.__setattr__(self, "x0", x0)
        n = self.plant.n
        if len(x0) != n:
            raise ValueError(f"x0: the plant has n = {n} states, got {len(x0)} initial values {x0}")
        if not all(math.isfinite(v) for v in x0):
            raise ValueError(f"x0: must be finite, got {x0}")
        if self.filtered_error.n != n:
            raise ValueError(
                f"filtered_error.lambdas: need n - 1 = {n - 1} values for n = {n}, "
                f"got {len(self.filtered_error.lambdas)}"
            )
        self.basis.check(n)
        N = self.basis.n_rules(n)
        G = self.controller.Gamma_matrix
        if G is not None and G.shape != (N, N):
            raise ValueError(f"controller.Gamma: must be {N}x{N} for this basis, got {G.shape[0]}x{G.shape[1]}")
        if self.W_hat0 is not None:
            W0 = tuple(float(v) for v in self.W_hat0)
            if len(W0) != N:
                raise ValueError(f"W_hat0: the basis has {N} rules, got {len(W0)} values")
            object.__setattr__(self, "W_hat0", W0)
        self.disturbance.check(n)
        self.reference.check(n)
        if self.measurement is not None:
            self.measurement.check(n)
        if getattr(self.observer, "n", n) != n:
            raise ValueError(f"observer.n: the plant has n = {n} states, got {self.observer.n}")
        ctrl, act = self.controller, self.actuator
        if ctrl.anti_windup and act is None:
            raise ValueError("controller.anti_windup: the auxiliary system is driven by u_applied - u, the deficit of an "
                             "actuator: give the loop an [actuator] (actuator.u_max...)")
        if ctrl.dead_zone_inverse and (act is None or act.dead_zone is None):
            raise ValueError("controller.dead_zone_inverse: inverts the actuator's dead zone: give actuator.dead_zone")
        if ctrl.dead_zone_inverse and not act.dead_zone[0] <= 0.0 <= act.dead_zone[1]:
            raise ValueError(f"controller.dead_zone_inverse: the inverse commands 0 for u = 0, which the dead zone "
                             f"passes only if b_left <= 0 <= b_right; got actuator.dead_zone = {list(act.dead_zone)}")
        if self.state_observer is not None and self.observer.estimates_state:
            raise ValueError(
                f"state_observer: the {self.observer.kind} observer estimates the state itself "
                "(observer.states = \"estimated\"); give one or the other")
        if self.state_observer is not None:
            self.state_observer.check(n)
            if self.observer.kdot is not None:
                raise ValueError(
                    "state_observer: the sliding-mode differentiator (observer.kdot) differentiates samples "
                    "of the true state; with a state observer use the exact k_dot (no kdot table)")
        if self.observer.uses_phi and self.observer.kdot is None and self.disturbance.phi_depends_on_last_state(n):
            raise ValueError(
                "observer.kdot: the state-gain observer needs k_dot, and phi(x) depends on x_n "
                f"(n = {n}), so it has no closed form; use the sliding-mode differentiator of Remark 5, with L "
                "a bound on |d^2 phi/dt^2|: in a file an [observer.kdot] table (type = \"levant\", L = 20), on the "
                "command line --set observer.kdot.type=levant --set observer.kdot.L=20, in Python "
                "StateGainObserver(..., kdot=LevantDifferentiator(L=20))"
            )

    # --- layout ---------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return self.plant.n

    @property
    def sizes(self) -> dict[str, int]:
        """The size of each block of the state vector (:data:`fuzzydob.layout.BLOCKS`)."""
        return {"x": self.n, "eta": self.disturbance.n_eta, "W_hat": self.basis.n_rules(self.n), "z": self.observer.n_z,
                "x_hat": 0 if self.state_observer is None else self.n,
                "u_a": 0 if self.actuator is None else self.actuator.n_u_a, "chi": self.controller.n_chi}

    @property
    def dims(self) -> tuple[int, ...]:
        """The sizes of the blocks, in their order: ``(n, n_eta, N, n_z, n_x_hat, n_u_a, n_chi)``."""
        return tuple(self.sizes[b] for b in BLOCKS)

    @property
    def state_names(self) -> tuple[str, ...]:
        n, N = self.n, self.sizes["W_hat"]
        return (
            *(f"x{i + 1}" for i in range(n)),
            *self.disturbance.state_names,
            *(f"W{j + 1}" for j in range(N)),
            *self.observer.state_names,
            *(f"x{i + 1}_hat" for i in range(self.sizes["x_hat"])),
            *(() if self.actuator is None else self.actuator.state_names),
            *("chi",) * self.controller.n_chi,
        )

    @property
    def guard_names(self) -> tuple[str, ...]:
        """The guards of the loop, where its right-hand side is not smooth (the adaptive solver's
        events): the disturbance's, the plant's, the reference's, the state observer's, then the
        actuator's."""
        so = () if self.state_observer is None else self.state_observer.guard_names(self.n)
        act = () if self.actuator is None else self.actuator.guard_names
        return (*self.disturbance.guard_names, *self.plant.guard_names, *self.reference.guard_names, *so, *act)

    @property
    def n_guards(self) -> int:
        return len(self.guard_names)

    def guards(self, t: float, s, u: float | None = None) -> np.ndarray:
        """The guard values at ``(t, s)``, in the order of :attr:`guard_names` (numpy twin of the
        compiled ``guards``, then ``actuator_guards``).  The actuator's watch the command ``u``:
        by default the one :meth:`evaluate` computes at ``(t, s)`` (give it for a sampled-data
        controller, which holds it)."""
        x, eta, _, _, x_hat, u_a, _ = self.split(np.asarray(s, dtype=float))
        so = np.zeros(0) if self.state_observer is None else self.state_observer.guards(x_hat)
        act = np.zeros(0)
        if self.actuator is not None:
            act = self.actuator.guards(self.evaluate(t, s)[1]["u"] if u is None else u, u_a)
        return np.concatenate([np.asarray(g, dtype=float).reshape(-1) for g in (
            self.disturbance.guards(x, t, eta), self.plant.guards(x), self.reference.guards(t), so, act)])

    @property
    def signal_names(self) -> tuple[str, ...]:
        return (*signals(self.actuator is not None), *(f"e{i + 1}" for i in range(self.n)))

    def split(self, s):
        """``(x, eta, W_hat, z, x_hat, u_a, chi)``: views of a state vector, one per block."""
        return tuple(s[lo:hi] for lo, hi in block_slices(self.sizes).values())

    def initial_state(self) -> np.ndarray:
        W0 = np.zeros(self.sizes["W_hat"]) if self.W_hat0 is None else np.asarray(self.W_hat0)
        phi0 = self.disturbance.phi(np.asarray(self.x0)) if self.observer.kdot is not None else 0.0
        x_hat0 = np.zeros(0) if self.state_observer is None else self.state_observer.initial_state(self.n)
        z0 = self.observer.initial_state(phi0, y0=self.x0[0]) if self.observer.reads_output else self.observer.initial_state(phi0)
        u_a0 = np.zeros(0) if self.actuator is None else self.actuator.initial_state()
        return np.concatenate([self.x0, self.disturbance.initial_state(), W0, z0, x_hat0, u_a0, np.zeros(self.controller.n_chi)])

    # --- plain evaluation -----------------------------------------------------------------
    def evaluate(self, t: float, s, measured: tuple | None = None, g_min: float = 0.0) -> tuple[np.ndarray, dict[str, float]]:
        """State derivative and algebraic signals at ``(t, s)``, in plain numpy.

        Errors (3), filtered error (4), ``Y_d`` of (7), control (8), adaptation (9), the
        observer's equations and the plant (1) with the disturbance (2).  ``measured`` is
        ``(x_m, t_m, u_held)`` for a sampled-data controller: it then sees the measurement
        ``x_m`` taken at ``t_m`` and applies ``u_held`` (or computes ``u`` when it is ``None``).
        With a state observer, or a disturbance observer that estimates the state (the ESO), the
        controller's side uses that estimate instead, the observer reads ``y = x_1`` (or the sample
        ``x_m[0]``) and ``u`` is never held; an observer that replaces the fuzzy system turns
        (6) and (9) off.  With an actuator the plant gets ``u_applied`` (the signal of that name) and the
        observers ``g u_applied`` (or ``g u``: ``actuator.observer_input``).
        Raises :class:`SingularGain` when ``|g(x)| < g_min``, as the compiled loop stops there.
        """
        s = np.asarray(s, dtype=float)
        n = self.n
        x, eta, W_hat, z, x_hat, u_a, chi = self.split(s)
        dist, obs, ctrl, so = self.disturbance, self.observer, self.controller, self.state_observer
        xc, tc, u_held = (x, t, None) if measured is None else (np.asarray(measured[0], dtype=float), measured[1], measured[2])
        xo, y = xc, xc[0]  # the measurement, which an observer of the output reads
        if so is not None:
            xc, tc, u_held = so.seen(x_hat), t, None
        if obs.estimates_state:  # a disturbance observer that estimates the state too (the ESO)
            xc, tc, u_held = obs.seen(z), t, None
        yd = self.reference.derivatives(tc, n)
        e = xc - yd[:n]
        e_f = self.filtered_error.e_f(e)
        Y_d = self.filtered_error.Y_d(e, yd[n])
        fuzzy = not obs.replaces_fuzzy  # off where D_hat is a total-disturbance estimate
        phi_x = self.basis.evaluate(xc) if fuzzy else None
        W_phi = float(W_hat @ phi_x) if fuzzy else 0.0
        phi = dist.phi(xc)
        k_dot = obs.k_dot(z, dist.phi_dot(xc))
        D_hat = obs.d_hat(z, xc, e_f, phi)
        g = self.plant.g(xc)
        if not abs(g) >= g_min:
            raise SingularGain(f"|g(x)| = {abs(g):g} < g_min = {g_min:g} at t = {t:g}")
        e_c, e_ad = ctrl.errors(e_f, chi)  # what (8) and (9) read: e_f, or with the auxiliary system e_f + (kappa/c1 - 1) chi and e_f - chi
        act = self.actuator
        if u_held is not None:
            u = u_held
        else:
            u = ctrl.u(e_c, W_phi, D_hat, Y_d, g)
            if ctrl.dead_zone_inverse:  # the command: the actuator's dead-zone inverse of (8)
                u = act.inverse(u)
        u_app = u if act is None else act.applied(u, u_a)  # what the plant gets
        u_obs = u if act is None else act.observed(u, u_app)  # what the observers are fed, times g
        # the input deficit that drives the auxiliary system: what the plant gets, less what (8) asked for
        delta = 0.0 if act is None else u_app - (act.dead_zone_only(u) if ctrl.dead_zone_inverse else u)
        d = dist.d(x, t, eta)
        g_plant = self.plant.g(x)
        x_dot = np.append(x[1:], self.plant.f(x) + g_plant * u_app + d)
        x_hat_dot = np.zeros(0) if so is None else so.x_hat_dot(x_hat, y, g * u_obs, W_phi + D_hat)
        ds = np.concatenate(
            [
                x_dot,
                dist.eta_dot(x, t, eta),
                ctrl.W_hat_dot(e_ad, phi_x, W_hat) if fuzzy else np.zeros_like(W_hat),
                obs.z_dot(z, xo if obs.reads_output else xc, e_f, phi, k_dot, W_phi, g * u_obs, Y_d),
                x_hat_dot,
                np.zeros(0) if act is None else act.u_a_dot(u, u_a),
                ctrl.chi_dot(chi, g, delta),
            ]
        )
        yd_true = yd if measured is None else self.reference.derivatives(t, n)
        signals = {
            "y_d": yd_true[0],
            "e_f": e_f,
            "u": u,
            "d": d,
            "D": dist.D(x, t, eta),
            "d_hat": D_hat,
            "w_norm": float(np.linalg.norm(W_hat)),
            "k": obs.gain(phi) if obs.uses_phi else math.nan,  # empty without a state-dependent gain
            "branch": float(dist.branch(x, t, eta)),
            "g": g_plant,
            "k_dot": k_dot if obs.uses_phi else math.nan,
            **({} if act is None else {"u_applied": u_app}),
            **{f"e{i + 1}": x[i] - yd_true[i] for i in range(n)},
        }
        return ds, signals

    def rhs(self, t: float, s) -> np.ndarray:
        """The closed-loop vector field ``s' = F(t, s)``."""
        return self.evaluate(t, s)[0]

    def post_step(self, s_old, s_new, h: float) -> np.ndarray:
        """``s_new`` with the observer's discrete update after a step of length ``h`` applied
        (the sliding-mode differentiator; the identity for every other observer)."""
        x_old, (x_new, _, _, z_new, _, _, _) = self.split(s_old)[0], self.split(s_new)
        out = np.array(s_new, dtype=float)
        lo, hi = block_slices(self.sizes)["z"]
        out[lo:hi] = self.observer.update(z_new, self.disturbance.phi(x_old), self.disturbance.phi(x_new), h)
        return out
