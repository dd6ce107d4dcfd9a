"""Fuzzy logic system: the normalized Gaussian basis ``varphi(x)`` of (6).

The unknown plant nonlinearity is approximated as ``f(x) = W^T varphi(x) + eps_0(x)`` (6), with
``varphi`` a vector of normalized fuzzy basis functions (singleton fuzzifier, product inference,
centre-average defuzzifier).  Lemma 1 is the universal-approximation property of such systems.

Two rule bases are offered (see ``docs/theory.md``):

``diagonal``
    ``M`` rules; rule ``l`` applies the Gaussian with centre ``c_l`` to *every* input, so its
    firing strength is ``prod_i exp(-(x_i - c_l)^2 / (2 sigma^2))``.  This is the convention of
    the paper's simulations (five rules, centres ``-2..2``, ``exp(-(x_i - c_l)^2 / 4)``).
``grid``
    The full tensor grid: one fuzzy set per centre on each input, ``M**n`` rules, as in the
    universal-approximation argument of Lemma 1.

Both are normalized in the log domain, so a state far from every centre (where each membership
underflows to zero) still gives a finite basis that sums to one.  The log-memberships are taken
relative to the term ``-x_i^2 / (2 sigma^2)`` that every rule shares, i.e. as
``(2 c x_i - c^2) / (2 sigma^2)``: this is exact, never squares a huge ``x_i``, and keeps far-away
rules distinguishable.  Inputs are clipped to ``|x_i| <= 1e150``, where the basis is already
one-hot to machine precision, so that no intermediate overflows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

RULE_BASES = ("diagonal", "grid")
X_CLIP = 1e150


def gaussmf(x, mean, sigma):
    """Gaussian membership ``exp(-(x - mean)^2 / (2 sigma^2))`` (scikit-fuzzy's convention)."""
    x = np.asarray(x, dtype=float)
    return np.exp(-((x - mean) ** 2) / (2.0 * sigma**2))


@dataclass(frozen=True)
class FuzzyBasis:
    """Normalized Gaussian fuzzy basis on the full state ``x`` (the ``varphi(x)`` of (6)).

    Parameters
    ----------
    centres
        Centres ``c_l`` of the Gaussian sets, shared by every input.
    sigma
        Width: each set is ``exp(-(x_i - c_l)^2 / (2 sigma^2))``.  The default ``sqrt(2)``
        gives the paper's ``exp(-(x_i - c_l)^2 / 4)``.
    rules
        ``"diagonal"`` (``len(centres)`` rules) or ``"grid"`` (``len(centres)**n`` rules).
    """

    centres: tuple[float, ...] = (-2.0, -1.0, 0.0, 1.0, 2.0)
    sigma: float = math.sqrt(2.0)
    rules: str = "diagonal"

    kind: ClassVar[str] = "gaussian"

    def __post_init__(self):
        object.__setattr__(self, "centres", tuple(float(c) for c in self.centres))
        if len(self.centres) == 0:
            raise ValueError("basis.centres: must hold at least one centre, got ()")
        if not all(math.isfinite(c) for c in self.centres):
            raise ValueError(f"basis.centres: must be finite, got {self.centres}")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"basis.sigma: must be > 0, got {self.sigma}")
        if self.rules not in RULE_BASES:
            raise ValueError(f"basis.rules: must be one of {', '.join(RULE_BASES)}, got {self.rules!r}")

    def n_rules(self, n: int) -> int:
        """Number of rules (length of ``varphi``) for an ``n``-dimensional input."""
        m = len(self.centres)
        return m if self.rules == "diagonal" else m**n

    def evaluate(self, x) -> np.ndarray:
        """``varphi(x)``: finite, non-negative, summing to one for any finite ``x``."""
        x = np.clip(np.asarray(x, dtype=float), -X_CLIP, X_CLIP)
        c = np.asarray(self.centres)
        inv2s2 = 1.0 / (2.0 * self.sigma**2)
        if self.rules == "diagonal":
            # sum_i (2 c x_i - c^2) = 2 c S - n c^2: summing x first keeps c^2 from being absorbed
            a = (2.0 * c * x.sum() - x.size * c**2) * inv2s2
            w = np.exp(a - a.max())
            return w / w.sum()
        # log-memberships up to the shared -x_i^2 / (2 sigma^2), one row per input
        logmu = (2.0 * c[None, :] * x[:, None] - c[None, :] ** 2) * inv2s2
        # grid: the normalized product factorizes into per-input normalized memberships
        psi = np.exp(logmu - logmu.max(axis=1, keepdims=True))
        psi /= psi.sum(axis=1, keepdims=True)
        out = psi[0]
        for row in psi[1:]:
            out = np.outer(out, row).ravel()
        return out

    # --- compiled form -------------------------------------------------------------------
    def kernels(self) -> dict[str, str]:
        fn = "_diagonal_basis" if self.rules == "diagonal" else "_grid_basis"
        return {"basis": f"fuzzydob.fuzzy:{fn}"}

    def params(self) -> np.ndarray:
        return np.array([1.0 / (2.0 * self.sigma**2), *self.centres])

    def scratch_size(self) -> int:
        """Workspace the compiled kernel needs beyond its output."""
        return len(self.centres)


@njit(cache=True, inline="always")
def _normalize_log(v):
    """In place: v <- exp(v - max v) / sum exp(v - max v)."""
    vmax = -np.inf
    for j in range(v.size):
        if v[j] > vmax:
            vmax = v[j]
    total = 0.0
    for j in range(v.size):
        v[j] = math.exp(v[j] - vmax)
        total += v[j]
    for j in range(v.size):
        v[j] /= total


@njit(cache=True, inline="always")
def _diagonal_basis(x, bp, out, work):
    inv2s2 = bp[0]
    n = x.size
    # sum_i (2 c x_i - c^2) = 2 c S - n c^2 with S = sum_i x_i
    S = 0.0
    for i in range(n):
        S += min(max(x[i], -X_CLIP), X_CLIP)
    for j in range(bp.size - 1):
        c = bp[1 + j]
        out[j] = (2.0 * c * S - n * c * c) * inv2s2
    _normalize_log(out)


@njit(cache=True, inline="always")
def _grid_basis(x, bp, out, work):
    inv2s2 = bp[0]
    m = bp.size - 1
    psi = work[:m]
    out[0] = 1.0
    size = 1
    for i in range(x.size):
        # normalized memberships of input i (log domain) ...
        xi = min(max(x[i], -X_CLIP), X_CLIP)
        for j in range(m):
            psi[j] = (2.0 * bp[1 + j] * xi - bp[1 + j] * bp[1 + j]) * inv2s2
        _normalize_log(psi)
        # ... then expand the product in place, C order (x_1's index varies slowest)
        for r in range(size - 1, -1, -1):
            v = out[r]
            for j in range(m - 1, -1, -1):
                out[r * m + j] = v * psi[j]
        size *= m
