"""Reference signals ``y_d`` with closed-form derivatives (Assumption 2).

The controller needs ``y_d, y_d', ..., y_d^(n)``: the errors (3) use ``y_d^(i-1)`` and ``Y_d``
in (7) uses ``y_d^(n)``.  A sum of sinusoids is smooth and bounded, so it satisfies
Assumption 2, and its derivatives of every order are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from .base import AbstractReference, Layout, Sized

#: ``rp`` of a sum of sinusoids: the offset, then the ``m`` amplitudes, the ``m`` frequencies and
#: the ``m`` phases (``m`` is the kernel's shape)
RP = Layout("offset", ("amplitudes_omegas_phases", None))
_OFFSET, _SINUSOIDS = RP["offset"], RP["amplitudes_omegas_phases"]


@dataclass(frozen=True)
class SinusoidReference(AbstractReference):
    """``y_d(t) = offset + sum_j amplitudes[j] * sin(omegas[j] * t + phases[j])``.

    The paper's reference for both examples is ``0.5 (sin t + sin 0.5 t)``, the default.
    """

    amplitudes: tuple[float, ...] = (0.5, 0.5)
    omegas: tuple[float, ...] = (1.0, 0.5)
    phases: tuple[float, ...] = (0.0, 0.0)
    offset: float = 0.0

    kind: ClassVar[str] = "sinusoids"

    def __post_init__(self):
        for name in ("amplitudes", "omegas", "phases"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        if not (len(self.amplitudes) == len(self.omegas) == len(self.phases)):
            raise ValueError(
                "reference: amplitudes, omegas and phases must have the same length, got "
                f"{len(self.amplitudes)}, {len(self.omegas)}, {len(self.phases)}"
            )
        values = (*self.amplitudes, *self.omegas, *self.phases, self.offset)
        if not all(math.isfinite(v) for v in values):
            raise ValueError("reference: every amplitude, omega, phase and the offset must be finite")

    def derivatives(self, t: float, order: int) -> np.ndarray:
        """``[y_d(t), y_d'(t), ..., y_d^(order)(t)]`` in closed form."""
        a = np.asarray(self.amplitudes)
        w = np.asarray(self.omegas)
        p = np.asarray(self.phases)
        k = np.arange(order + 1)[:, None]
        # d^k/dt^k sin(w t + p) = w^k sin(w t + p + k pi / 2)
        out = (a * w**k * np.sin(w * t + p + k * np.pi / 2)).sum(axis=1)
        out[0] += self.offset
        return out

    def kernels(self) -> dict:
        """The reference kernel, sized (:class:`~fuzzydob.system.base.Sized`) by the number of sinusoids."""
        return {"reference": Sized(_sinusoids, (len(self.amplitudes),))}

    def params(self) -> np.ndarray:
        """``rp``, laid out by :data:`RP`."""
        return RP.pack(offset=self.offset, amplitudes_omegas_phases=[*self.amplitudes, *self.omegas, *self.phases])


@njit(cache=True, inline="always")
def _sinusoids(t, rp, out, shape):
    """``[y_d, y_d', ..., y_d^(out.size - 1)]`` at ``t`` compiled, ``rp`` laid out by :data:`RP`,
    ``shape = (number of sinusoids,)``."""
    m = shape[0]
    for k in range(out.size):
        out[k] = 0.0
    out[0] = rp[_OFFSET]
    for j in range(m):
        a = rp[_SINUSOIDS + j]
        w = rp[_SINUSOIDS + m + j]
        th = w * t + rp[_SINUSOIDS + 2 * m + j]
        s = math.sin(th)
        c = math.cos(th)
        scale = a
        for k in range(out.size):
            # d/dt of (s, c) = w (c, -s): the derivatives cycle through sin, cos, -sin, -cos
            out[k] += scale * s
            s, c = c, -s
            scale *= w


@dataclass(frozen=True)
class HeldReference(AbstractReference):
    """A reference given as values: ``[y_d, y_d', ..., y_d^(n)]``, the same at every ``t`` until
    they are set again (its parameters: run-time data).  What a sampled controller fed the
    reference from outside uses (:func:`fuzzydob.controller` with ``reference="input"``): the
    values of each sample, held over the sample period, as the built-in reference of a sampled
    run is read at the sample's time."""

    values: tuple[float, ...] = (0.0,)

    kind: ClassVar[str] = "held"

    def __post_init__(self):
        object.__setattr__(self, "values", tuple(float(v) for v in self.values))
        if not self.values or not all(math.isfinite(v) for v in self.values):
            raise ValueError(f"reference.values: must be finite numbers, y_d and its derivatives, got {self.values}")

    def check(self, n: int) -> None:
        if len(self.values) != n + 1:
            raise ValueError(f"reference.values: the loop of order {n} needs y_d and {n} derivatives, {n + 1} "
                             f"values, got {len(self.values)}")

    def derivatives(self, t: float, order: int) -> np.ndarray:
        """The values, whatever ``t``."""
        return np.array(self.values[: order + 1])

    def kernels(self) -> dict:
        return {"reference": _held_values}

    def params(self) -> np.ndarray:
        """``rp``: the values."""
        return np.array(self.values)


@njit(cache=True, inline="always")
def _held_values(t, rp, out):
    """``[y_d, y_d', ..., y_d^(out.size - 1)]``: the held values."""
    for k in range(out.size):
        out[k] = rp[k]
