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

from .base import Layout, Sized

#: ``bp``, the basis' numbers as its kernels read them: ``1 / (2 sigma^2)``, the number ``k`` of
#: listed inputs (0: every state), then the ``k`` input indices (0-based) and the centres
BP = Layout("inv_2sigma2", "k", ("inputs_then_centres", None))
_INV_2SIGMA2, _INPUTS = BP["inv_2sigma2"], BP["inputs_then_centres"]

RULE_BASES = ("diagonal", "grid")
X_CLIP = 1e150


def gaussmf(x, mean, sigma):
    """Gaussian membership ``exp(-(x - mean)^2 / (2 sigma^2))`` (scikit-fuzzy's convention)."""
    x = np.asarray(x, dtype=float)
    return np.exp(-((x - mean) ** 2) / (2.0 * sigma**2))


@dataclass(frozen=True)
class FuzzyBasis:
    """Normalized Gaussian fuzzy basis (the ``varphi(x)`` of (6)), by default on the full state.

    Parameters
    ----------
    centres
        Centres ``c_l`` of the Gaussian sets, shared by every input.
    sigma
        Width: each set is ``exp(-(x_i - c_l)^2 / (2 sigma^2))``.  The default ``sqrt(2)``
        gives the paper's ``exp(-(x_i - c_l)^2 / 4)``.
    rules
        ``"diagonal"`` (``len(centres)`` rules) or ``"grid"`` (``len(centres)**k`` rules for
        ``k`` inputs).
    inputs
        Which states feed the fuzzy system, numbered from 1 (``(1, 2)`` for ``x_1, x_2``);
        ``None`` (the default, the paper's choice) for all of them.
    """

    centres: tuple[float, ...] = (-2.0, -1.0, 0.0, 1.0, 2.0)
    sigma: float = math.sqrt(2.0)
    rules: str = "diagonal"
    inputs: tuple[int, ...] | None = None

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
        if self.inputs is not None:
            inputs = tuple(self.inputs)
            if not inputs or any(isinstance(i, bool) or not isinstance(i, int) or i < 1 for i in inputs) or len(set(inputs)) != len(inputs):
                raise ValueError(f"basis.inputs: must be distinct state numbers >= 1 (1 for x1), got {self.inputs!r}")
            object.__setattr__(self, "inputs", inputs)

    def check(self, n: int) -> None:
        if self.inputs is not None and max(self.inputs) > n:
            raise ValueError(f"basis.inputs: the plant has states x1..x{n}, got {self.inputs!r}")

    def n_rules(self, n: int) -> int:
        """Number of rules (length of ``varphi``) for an ``n``-state plant."""
        m = len(self.centres)
        return m if self.rules == "diagonal" else m ** (n if self.inputs is None else len(self.inputs))

    def evaluate(self, x) -> np.ndarray:
        """``varphi(x)``: finite, non-negative, summing to one for any finite ``x``."""
        x = np.asarray(x, dtype=float)
        if self.inputs is not None:
            x = x[[i - 1 for i in self.inputs]]
        x = np.clip(x, -X_CLIP, X_CLIP)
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
    def kernels(self) -> dict:
        """The basis kernel, sized (:class:`~fuzzydob.system.base.Sized`) by ``(k, m)``: the number of
        listed inputs (0: all the states) and of centres."""
        kernel = _diagonal_basis if self.rules == "diagonal" else _grid_basis
        return {"basis": Sized(kernel, (0 if self.inputs is None else len(self.inputs), len(self.centres)))}

    def params(self) -> np.ndarray:
        """``[1 / (2 sigma^2), k, input indices (k, 0-based), centres]``; ``k = 0``: all states
        (``k`` and the number of centres are also the kernels' shape)."""
        idx = [] if self.inputs is None else [i - 1 for i in self.inputs]
        return BP.pack(inv_2sigma2=1.0 / (2.0 * self.sigma**2), k=len(idx), inputs_then_centres=[*idx, *self.centres])

    def scratch_size(self) -> int:
        """Workspace the compiled kernel needs beyond its output."""
        return len(self.centres)


@njit(cache=True, inline="always")
def _normalize_log(v, m):
    """In place, on ``v[:m]``: v <- exp(v - max v) / sum exp(v - max v)."""
    vmax = -np.inf
    for j in range(m):
        if v[j] > vmax:
            vmax = v[j]
    total = 0.0
    for j in range(m):
        v[j] = math.exp(v[j] - vmax)
        total += v[j]
    for j in range(m):
        v[j] /= total


@njit(cache=True, inline="always")
def _input(x, bp, i, listed):
    """The i-th input of the fuzzy system, clipped."""
    v = x[int(bp[_INPUTS + i])] if listed else x[i]
    # np.clip's comparisons (NaN stays NaN); min and max would each be one more function to compile
    if v < -X_CLIP:
        return -X_CLIP
    if v > X_CLIP:
        return X_CLIP
    return v


@njit(cache=True, inline="always")
def _diagonal_basis(x, bp, out, work, shape):
    """``varphi(x)`` of (6) compiled, diagonal rule base (see :meth:`FuzzyBasis.evaluate`);
    ``shape = (listed inputs or 0 for all the states, centres)``."""
    listed, m = shape
    inv2s2 = bp[_INV_2SIGMA2]
    k = listed if listed else x.size
    c0 = _INPUTS + listed  # the centres follow the listed inputs
    # sum_i (2 c x_i - c^2) = 2 c S - k c^2 with S = sum_i x_i
    S = 0.0
    for i in range(k):
        S += _input(x, bp, i, listed)
    for j in range(m):
        c = bp[c0 + j]
        out[j] = (2.0 * c * S - k * c * c) * inv2s2
    _normalize_log(out, m)


@njit(cache=True, inline="always")
def _grid_basis(x, bp, out, work, shape):
    """``varphi(x)`` of (6) compiled, full grid rule base (see :meth:`FuzzyBasis.evaluate`);
    ``shape = (listed inputs or 0 for all the states, centres per input)``."""
    listed, m = shape
    inv2s2 = bp[_INV_2SIGMA2]
    k = listed if listed else x.size
    c0 = _INPUTS + listed  # the centres follow the listed inputs
    psi = work[:m]
    out[0] = 1.0
    size = 1
    for i in range(k):
        # normalized memberships of input i (log domain) ...
        xi = _input(x, bp, i, listed)
        for j in range(m):
            psi[j] = (2.0 * bp[c0 + j] * xi - bp[c0 + j] * bp[c0 + j]) * inv2s2
        _normalize_log(psi, m)
        # ... then expand the product in place, C order (the first input's index varies slowest)
        for r in range(size - 1, -1, -1):
            v = out[r]
            for j in range(m - 1, -1, -1):
                out[r * m + j] = v * psi[j]
        size *= m
