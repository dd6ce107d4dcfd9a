"""Plants of the system class (1), in companion form.

``x_i' = x_(i+1)`` for ``i < n`` and ``x_n' = f(x) + g(x) u + d(x, t)``, ``y = x_1``.  The
controller treats ``f`` as unknown (it is approximated by the fuzzy system, (6)) and uses the
known control gain ``g``, which must never vanish.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from .base import AbstractPlant, Layout

#: ``pp`` of the linear plant: ``a0``, ``b``, then ``a``
LINEAR = Layout("a0", "b", ("a", None))
_A0, _B, _A = LINEAR["a0"], LINEAR["b"], LINEAR["a"]


@dataclass(frozen=True)
class Example1Plant(AbstractPlant):
    """The third-order plant (43) of the paper's Example 1.

    ``f(x) = x_2^3 x_3 + sin(x_1^2 x_2)`` and ``g(x) = 1 + exp(x_1^2 x_2)`` (so ``g > 1``).
    """

    kind: ClassVar[str] = "example-1"
    n: ClassVar[int] = 3

    def f(self, x) -> float:
        return x[1] ** 3 * x[2] + math.sin(x[0] ** 2 * x[1])

    def g(self, x) -> float:
        return 1.0 + math.exp(x[0] ** 2 * x[1])

    def kernels(self) -> dict:
        return {"plant_f": _example1_f, "plant_g": _example1_g}

    def params(self) -> np.ndarray:
        return np.zeros(0)


@dataclass(frozen=True)
class LinearPlant(AbstractPlant):
    """``f(x) = a0 + sum_i a[i] x_(i+1)`` and a constant gain ``g(x) = b`` (``b != 0``).

    Example 2's longitudinal aircraft model (45) is this plant with ``n = 2``,
    ``a0 = f0``, ``a = (f2, f1)`` (the coefficients of ``theta`` and ``q``) and ``b = f3``;
    see :func:`fuzzydob.paper.Airframe`.
    """

    a: tuple[float, ...]
    b: float
    a0: float = 0.0

    kind: ClassVar[str] = "linear"

    def __post_init__(self):
        object.__setattr__(self, "a", tuple(float(v) for v in self.a))
        if len(self.a) == 0:
            raise ValueError("plant.a: must hold one coefficient per state (n >= 1), got ()")
        if not all(math.isfinite(v) for v in (*self.a, self.b, self.a0)):
            raise ValueError("plant: a, a0 and b must be finite")
        if self.b == 0.0:
            raise ValueError("plant.b: the control gain g(x) = b must be nonzero, got 0")

    @property
    def n(self) -> int:
        return len(self.a)

    def f(self, x) -> float:
        return self.a0 + float(np.dot(self.a, x))

    def g(self, x) -> float:
        return self.b

    def kernels(self) -> dict:
        return {"plant_f": _linear_f, "plant_g": _linear_g}

    def params(self) -> np.ndarray:
        """``pp``, laid out by :data:`LINEAR`."""
        return LINEAR.pack(a0=self.a0, b=self.b, a=self.a)


@njit(cache=True, inline="always")
def _example1_f(x, pp):
    """``f`` of (43) compiled."""
    return x[1] ** 3 * x[2] + math.sin(x[0] ** 2 * x[1])


@njit(cache=True, inline="always")
def _example1_g(x, pp):
    """``g`` of (43) compiled."""
    return 1.0 + math.exp(x[0] ** 2 * x[1])


@njit(cache=True, inline="always")
def _linear_f(x, pp):
    """``f(x) = a0 + a^T x`` compiled, ``pp`` laid out by :data:`LINEAR` ((45) for Example 2)."""
    acc = pp[_A0]
    for i in range(x.size):
        acc += pp[_A + i] * x[i]
    return acc


@njit(cache=True, inline="always")
def _linear_g(x, pp):
    """``g(x) = b`` compiled."""
    return pp[_B]


PLANTS = {cls.kind: cls for cls in (Example1Plant, LinearPlant)}
