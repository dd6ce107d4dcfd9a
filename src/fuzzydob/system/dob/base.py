"""The interface every disturbance observer implements, documented once.

A disturbance observer estimates the smooth part ``D`` of the disturbance (2) from the closed
loop's signals.  It owns the state block ``z`` (:data:`fuzzydob.layout.BLOCKS`).  In the
signatures below ``W_phi`` is ``W_hat^T varphi(x)``, ``gu`` is ``g(x) u`` and ``Y_d`` the known
term of (7); ``phi`` is the disturbance's bound ``phi(x)`` on ``|D'|`` (Assumption 1).

Each method has a compiled twin, a numba kernel in the same file citing the same equation, that
:meth:`AbstractDisturbanceObserver.kernels` returns by role: ``obs_gain``, ``obs_d_hat``,
``obs_z_dot``, ``obs_k_dot``, ``obs_update`` and, for one that estimates the state too,
``obs_seen``.  Their numbers travel in ``op =``
:meth:`~AbstractDisturbanceObserver.params`.
"""

from __future__ import annotations

import abc
import math
from typing import ClassVar

import numpy as np
from numba import njit

from ..base import AbstractComponent


def positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"observer.{name}: must be > 0, got {value}")


def finite(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value)):
        raise ValueError(f"observer.{name}: must be finite, got {value}")


class AbstractDisturbanceObserver(AbstractComponent):
    """A disturbance observer: its states ``z``, its estimate ``D_hat`` and their dynamics.

    Concrete observers are frozen dataclasses; derive a variant with ``dataclasses.replace``.
    The defaults here are those of an observer without a differentiator: ``k_dot`` is the exact
    ``phi_dot`` and there is no discrete update.
    """

    #: Whether the observer uses the disturbance's ``phi`` (then ``k_dot`` must be available).
    uses_phi: ClassVar[bool] = False
    #: The sliding-mode differentiator giving ``k_dot``, if any (Remark 5).
    kdot: ClassVar[None] = None
    #: Whether its ``D_hat`` replaces the fuzzy system's estimate too (the fuzzy system is then
    #: off: ``W_hat^T varphi = 0``, no adaptation), as a total-disturbance estimate does.
    replaces_fuzzy: ClassVar[bool] = False
    #: Whether ``z_dot`` reads the measured output (its ``x`` argument is then the measurement,
    #: not the controller's view of the state).
    reads_output: ClassVar[bool] = False
    #: The field of the observer's one design gain (``k0``, ``c2``, ``L``: the paper gives the three
    #: observers one value), which a study carries over when it changes the observer; none here.
    gain_key: ClassVar[str | None] = None

    @property
    def estimates_state(self) -> bool:
        """Whether the controller uses the observer's own state estimate (:meth:`seen`, kernel
        ``obs_seen(z, op, out)``) in place of the measured state."""
        return False

    def eigenvalues(self) -> np.ndarray:
        """The eigenvalues of the observer's fast linear part, if it has one (for the step-size
        check of :func:`fuzzydob.simulate.check_consistency`); none here."""
        return np.zeros(0)

    def seen(self, z) -> np.ndarray:
        """The observer's state estimate (only where :attr:`estimates_state`)."""
        raise NotImplementedError(f"the {self.kind} observer does not estimate the state")

    @property
    @abc.abstractmethod
    def n_z(self) -> int:
        """Size of the block ``z``."""

    @property
    @abc.abstractmethod
    def state_names(self) -> tuple[str, ...]:
        """Names of the states in ``z`` (columns of the results)."""

    @abc.abstractmethod
    def initial_state(self, phi0: float = 0.0) -> np.ndarray:
        """``z(0)``; ``phi0 = phi(x(0))`` for a differentiator that starts on it."""

    @abc.abstractmethod
    def gain(self, phi: float) -> float:
        """The observer's gain at ``phi`` (recorded as the signal ``k``)."""

    @abc.abstractmethod
    def d_hat(self, z, x, e_f, phi) -> float:
        """The estimate ``D_hat``."""

    @abc.abstractmethod
    def z_dot(self, z, x, e_f, phi, k_dot, W_phi, gu, Y_d) -> np.ndarray:
        """``z'``."""

    @property
    def discrete(self) -> bool:
        """Whether the observer has a discrete update (a differentiator): solvers then call it."""
        return self.kdot is not None

    def structure_flags(self, n: int) -> dict[str, bool | int]:
        return {"DISCRETE": self.discrete, "STATE_GAIN": self.uses_phi, "OBS_ESTIMATE": self.estimates_state,
                "READS_OUTPUT": self.reads_output, "FUZZY": not self.replaces_fuzzy}

    def k_dot(self, z, phi_dot: float) -> float:
        """The ``k_dot`` the observer uses: here the exact ``phi_dot``."""
        return phi_dot

    def update(self, z, phi_k: float, phi_next: float, h: float) -> np.ndarray:
        """The discrete update after a step of length ``h``: here none."""
        return np.asarray(z)

    def default_kernels(self) -> dict:
        """The kernels of the optional roles an observer need not give: ``obs_seen`` (none)."""
        return {"obs_seen": _no_seen}

    def exact_kernels(self) -> dict:
        """``obs_k_dot`` and ``obs_update`` of an observer without a differentiator."""
        return {"obs_k_dot": _exact_k_dot, "obs_update": _no_update}


@njit(cache=True, inline="always")
def _exact_k_dot(z, phi_dot, op):
    """``k_dot = phi_dot``, the exact chain rule."""
    return phi_dot


@njit(cache=True, inline="always")
def _no_update(z, phi_k, phi_next, h, op):
    """No discrete update."""
    pass


@njit(cache=True, inline="always")
def _no_seen(z, op, out):
    """No state estimate (never called: the generated code prunes the call)."""
    pass
