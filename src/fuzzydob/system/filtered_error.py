"""Filtered tracking error (4) and the known part ``Y_d`` of its derivative (7).

``e_i = x_i - y_d^(i-1)`` (3) and ``e_f = [lambda_1, ..., lambda_(n-1), 1] e`` (4).  The paper
defines the ``lambda_i`` as the binomial coefficients of ``(s + q)^(n-1)``; Section IV and both
examples use any Hurwitz ``Lambda`` instead, so both forms are accepted here and a polynomial
``lambda_1 + lambda_2 s + ... + lambda_(n-1) s^(n-2) + s^(n-1)`` that is not Hurwitz is rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from .base import hurwitz_roots


@dataclass(frozen=True)
class FilteredError:
    """``e_f = sum_i lambdas[i-1] e_i + e_n`` (4) with ``lambdas = (lambda_1, ..., lambda_(n-1))``.

    Use :meth:`from_q` for the paper's binomial choice ``(d/dt + q)^(n-1) e_1``.
    """

    lambdas: tuple[float, ...] = ()

    kind: ClassVar[str] = "filtered-error"

    def __post_init__(self):
        lam = tuple(float(v) for v in self.lambdas)
        object.__setattr__(self, "lambdas", lam)
        if not all(math.isfinite(v) for v in lam):
            raise ValueError(f"filtered_error.lambdas: must be finite, got {lam}")
        if lam:
            # np.roots wants the highest power first: s^(n-1) + lambda_(n-1) s^(n-2) + ... + lambda_1
            hurwitz, roots = hurwitz_roots([1.0, *lam[::-1]])
            if not hurwitz:
                raise ValueError(
                    f"filtered_error.lambdas: the polynomial with coefficients {lam} (lambda_1 first) "
                    f"must be Hurwitz, but has roots {np.round(roots, 6).tolist()}"
                )

    @classmethod
    def from_q(cls, q: float, n: int) -> FilteredError:
        """``lambda_i = C(n-1, i-1) q^(n-i)``: the expansion of ``(s + q)^(n-1)`` in (4)."""
        if not (math.isfinite(q) and q > 0):
            raise ValueError(f"filtered_error.q: must be > 0, got {q}")
        if int(n) != n or n < 1:
            raise ValueError(f"filtered_error.n: must be an integer >= 1, got {n}")
        n = int(n)
        return cls(tuple(math.comb(n - 1, i - 1) * q ** (n - i) for i in range(1, n)))

    @property
    def n(self) -> int:
        return len(self.lambdas) + 1

    def weights(self) -> np.ndarray:
        """The row ``[lambda_1, ..., lambda_(n-1), 1]`` of (4)."""
        return np.array([*self.lambdas, 1.0])

    def e_f(self, e) -> float:
        """Filtered error (4)."""
        return float(self.weights() @ np.asarray(e, dtype=float))

    def Y_d(self, e, yd_n: float) -> float:
        """``Y_d = -y_d^(n) + sum_(i=1)^(n-1) lambda_i e_(i+1)`` of (7)."""
        return -yd_n + float(np.dot(self.lambdas, np.asarray(e, dtype=float)[1:]))

    # --- compiled form -------------------------------------------------------------------
    def kernels(self) -> dict:
        return {"filtered_error": _e_f_Y_d}

    def params(self) -> np.ndarray:
        """``fp = [lambda_1, ..., lambda_(n-1)]``."""
        return np.array(self.lambdas, dtype=float)


@njit(cache=True, inline="always")
def _e_f_Y_d(x, yd, fp):
    """(3), (4) and (7) compiled: ``(e_f, Y_d)`` from the state ``x`` and ``yd = [y_d, ..., y_d^(n)]``."""
    n = x.size
    e_f = x[n - 1] - yd[n - 1]
    Y_d = -yd[n]
    for i in range(n - 1):
        e_f += fp[i] * (x[i] - yd[i])
        Y_d += fp[i] * (x[i + 1] - yd[i + 1])
    return e_f, Y_d
