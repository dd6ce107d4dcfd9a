"""The interface of what the controller sees, documented once.

``None`` in a loop's ``measurement`` slot is the paper's setting: the controller and the observer
see the exact state continuously.  A sensor changes that; the controller's side then runs on what
it provides, while the plant and the disturbance always evolve with the true state.  A state
observer (the ``state_observer`` slot) makes it output feedback: the controller's side then uses
an estimate built from ``y = x_1`` alone.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import numpy as np
from numba import njit


class AbstractSensor(abc.ABC):
    """What the controller measures: a sampled, noisy copy of the state."""

    #: The component's name in experiment files (``type = "..."``).
    kind: ClassVar[str]

    @abc.abstractmethod
    def check(self, n: int) -> None:
        """Raise ``ValueError`` naming the field if the sensor does not fit an ``n``-state plant."""

    @abc.abstractmethod
    def steps_per_sample(self, dt: float) -> int:
        """Integration steps per sample, for a fixed step ``dt``."""

    @abc.abstractmethod
    def noise(self, n_samples: int, n: int) -> np.ndarray:
        """The noise added at each sample, shape ``(n_samples, n)``."""

    def structure_flags(self, n: int) -> dict[str, bool | int]:
        """The structure constants of the generated right-hand side a sensor decides (see
        :meth:`fuzzydob.system.base.AbstractComponent.structure_flags`)."""
        return {"MEASURED": True}

    @staticmethod
    def absent_flags() -> dict[str, bool | int]:
        """Those constants in a loop without a sensor."""
        return {"MEASURED": False}


class AbstractStateObserver(abc.ABC):
    """An estimate ``x_hat`` of the plant's state from ``y = x_1``: output feedback.

    It owns the state block ``x_hat`` (:data:`fuzzydob.layout.BLOCKS`).  The controller, the fuzzy
    basis, the disturbance observer and ``k(x)`` use :meth:`seen` of it in place of ``x``.  Roles
    of its kernels: ``so_seen(x_hat, sp, out)`` and ``so_dot(x_hat, y, gu, W_phi_D_hat, sp, out)``;
    its numbers are ``sp = params(n)``.
    """

    #: The component's name in experiment files (``type = "..."``).
    kind: ClassVar[str]

    @abc.abstractmethod
    def check(self, n: int) -> None:
        """Raise ``ValueError`` naming the field if the observer does not fit an ``n``-state plant."""

    @abc.abstractmethod
    def initial_state(self, n: int) -> np.ndarray:
        """``x_hat(0)``."""

    @abc.abstractmethod
    def eigenvalues(self, n: int) -> np.ndarray:
        """The eigenvalues of the estimation error's linear part (for the step-size check)."""

    @abc.abstractmethod
    def seen(self, x_hat) -> np.ndarray:
        """What the controller uses of the estimate."""

    @abc.abstractmethod
    def x_hat_dot(self, x_hat, y: float, gu: float, W_phi_D_hat: float) -> np.ndarray:
        """``x_hat'`` from the output ``y``, ``g(x_hat) u`` and ``W_hat^T varphi + D_hat``."""

    @abc.abstractmethod
    def kernels(self) -> dict:
        """``so_seen`` and ``so_dot``, the compiled twins of :meth:`seen` and :meth:`x_hat_dot`."""

    @abc.abstractmethod
    def params(self, n: int) -> np.ndarray:
        """The numbers its kernels read, for an ``n``-state plant."""

    # --- guards: where what the controller sees is not smooth in x_hat (the adaptive solver's events)
    def guard_names(self, n: int) -> tuple[str, ...]:
        """Names of the guard functions of ``x_hat`` (a saturation's edges) for an ``n``-state
        plant.  Roles: ``so_guards(x_hat, sp, out)`` and ``so_seen_held(mode, x_hat, sp, out)``,
        :meth:`seen` on the held sides.  None by default."""
        return ()

    def guards(self, x_hat) -> np.ndarray:
        """The guard values at ``x_hat`` (numpy twin of ``so_guards``)."""
        return np.zeros(0)

    def structure_flags(self, n: int) -> dict[str, bool | int]:
        """The structure constants of the generated right-hand side a state observer decides (see
        :meth:`fuzzydob.system.base.AbstractComponent.structure_flags`)."""
        return {"STATE_OBSERVER": True, "N_GUARD_S": len(self.guard_names(n))}

    @staticmethod
    def absent_flags() -> dict[str, bool | int]:
        """Those constants in a loop without a state observer."""
        return {"STATE_OBSERVER": False, "N_GUARD_S": 0}

    def default_kernels(self) -> dict:
        """The kernels of the optional roles a state observer without guards need not give."""
        return {"so_guards": _no_guards, "so_seen_held": _no_seen_held}


def no_state_observer_kernels() -> dict:
    """The kernels of the roles ``so_*`` in a loop without a state observer (never called: the
    generated code prunes their calls at compile time)."""
    return {"so_seen": _no_seen, "so_dot": _no_dot, "so_guards": _no_guards, "so_seen_held": _no_seen_held}


@njit(cache=True, inline="always")
def _no_guards(x_hat, sp, out):
    pass


@njit(cache=True, inline="always")
def _no_seen_held(mode, x_hat, sp, out):
    pass


@njit(cache=True, inline="always")
def _no_seen(x_hat, sp, out):
    """No state observer: nothing to see."""
    pass


@njit(cache=True, inline="always")
def _no_dot(x_hat, y, gu, W_phi_D_hat, sp, out):
    """No state observer: no dynamics."""
    pass
