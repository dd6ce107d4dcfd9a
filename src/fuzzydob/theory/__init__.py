"""The theorems checked numerically: the constants of Theorems 1 and 2 for a design, the
constants the paper calls unknown estimated over a region, and a run against the bounds.

Theorem 1 (state-gain observer, Section III) and Theorem 2 (set-invariance observer, Section IV)
both bound ``V_1 = e_f^2 / 2 + W_tilde^T Gamma^-1 W_tilde / 2`` (31) through a differential
inequality ``V_1' <= -rho V_1 + kappa``.  What depends only on the design:

Theorem 1, from (22)-(24) with (23) (the printed ``rho = min{2 c_2, ...}`` and the ``e^(-alpha t)``
of (25) are misprints: there is no ``c_2`` in Section III and the rate is ``rho``):
    ``c0 = c1 - 1/2 - 4 / gamma > 0``, ``rho_1 = min(2 c0, gamma / (2 lambda_max(Gamma^-1)))``.
Theorem 2, from (38)-(39):
    ``c3 = 3 c1 / 4 - 4 / gamma > 0``, printed ``rho = min(2 c3, gamma / (4 lambda_max(Gamma^-1)))``;
    (38) supports ``rho_sharp = min(2 c3, gamma / (2 lambda_max(Gamma^-1)))``, since
    ``-(gamma / 4) ||W_tilde||^2 <= -(gamma / (2 lambda_max)) W_tilde^T Gamma^-1 W_tilde / 2``.

The constants the paper calls unknown (:func:`estimate`): ``W*`` and ``eps0*``, the minimax fit
of ``f`` by the fuzzy basis over sampled points of a region (a linear program); ``eps*`` the
bound of the disturbance's bounded part ``d - D`` along the run; ``Delta = max phi`` over the
region.  Then ``kappa`` of (38) (Theorem 2), ``alpha`` of (24) (Theorem 1), and the bounds
(40)-(42), (26)-(27).  The derivation, and where it departs from the paper, is in
``docs/theory-checks.md``.

The package: :mod:`.constants` (the maths), :mod:`.page` (what it says: lines, page, figures)
and :mod:`.at_scale` (the checks over many runs, through the study engine).
"""

from .at_scale import e_f0, invariance, remark7
from .constants import (THEOREMS, V1, Condition, binomial_q, check, check_feedback, check_region, design, estimate,
                        gamma_inverse_eigenvalues, least_squares_fit, lemma2_bounds, minimax_fit, region_of, sample)
from .page import figure_remark7, grouped, summary, write

__all__ = ["THEOREMS", "V1", "Condition", "binomial_q", "check", "check_feedback", "check_region", "design", "e_f0",
           "estimate", "figure_remark7", "gamma_inverse_eigenvalues", "grouped", "invariance", "least_squares_fit",
           "lemma2_bounds", "minimax_fit", "region_of", "remark7", "sample", "summary", "write"]
