"""The maths of the theorems: the design's constants and conditions, the unknown constants
estimated over a region, and one run checked against the bounds (``theory.json``).  Equation
numbers are the paper's; the derivation is in ``docs/theory-checks.md``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..closed_loop import ClosedLoop
from ..metrics import metrics as run_metrics

#: Each theorem and the observer it is stated for.
THEOREMS = {"theorem1": ("Theorem 1", "state-gain"), "theorem2": ("Theorem 2", "set-invariance")}


@dataclass(frozen=True)
class Condition:
    """A condition of a theorem: its expression, the value of its left side, whether it holds."""

    name: str
    expression: str
    value: float
    holds: bool
    #: ``"theorem1"`` or ``"theorem2"``: the theorem the condition belongs to (``None``: observed along the run)
    theorem: str | None = None

    @property
    def margin(self) -> float:
        """How far the condition is met (positive) or missed (negative)."""
        return self.value

    def to_dict(self) -> dict:
        return {"expression": self.expression, "value": self.value, "holds": self.holds, "margin": self.margin,
                "theorem": self.theorem}


def gamma_inverse_eigenvalues(loop: ClosedLoop) -> np.ndarray:
    """The eigenvalues of ``Gamma^-1``, ascending (``N`` copies of ``1 / Gamma`` for a scalar)."""
    G = loop.controller.Gamma_matrix
    N = loop.sizes["W_hat"]
    if G is None:
        return np.full(N, 1.0 / loop.controller.Gamma)
    return np.sort(1.0 / np.linalg.eigvalsh(G))


def design(loop: ClosedLoop) -> dict:
    """The constants and conditions of Theorems 1 and 2 that depend only on the design."""
    c1, gamma = loop.controller.c1, loop.controller.gamma
    lam = gamma_inverse_eigenvalues(loop)
    lam_max, lam_min = float(lam[-1]), float(lam[0])
    c0 = c1 - 0.5 - 4.0 / gamma
    c3 = 0.75 * c1 - 4.0 / gamma
    rho_1 = min(2 * c0, gamma / (2 * lam_max))
    rho = min(2 * c3, gamma / (4 * lam_max))
    rho_sharp = min(2 * c3, gamma / (2 * lam_max))
    conditions = {
        "c0_positive": Condition("c0_positive", "c0 = c1 - 1/2 - 4/gamma > 0 (Theorem 1, (24))", c0, c0 > 0, "theorem1"),
        "c3_positive": Condition("c3_positive", "c3 = 3 c1/4 - 4/gamma > 0 (Theorem 2, (38))", c3, c3 > 0, "theorem2"),
    }
    return {
        "c1": c1, "gamma": gamma, "Gamma_inverse_eigenvalues": [float(v) for v in lam],
        "lambda_max_Gamma_inv": lam_max, "lambda_min_Gamma_inv": lam_min,
        "theorem1": {"c0": c0, "rho": rho_1},
        "theorem2": {"c3": c3, "rho": rho, "rho_sharp": rho_sharp},
        "conditions": {k: c.to_dict() for k, c in conditions.items()},
        "c1_for_c3": 16.0 / (3.0 * gamma),
    }


def minimax_fit(F: np.ndarray, Phi: np.ndarray) -> tuple[np.ndarray, float]:
    """``W`` minimising ``max_j |F_j - W^T Phi_j|`` and that maximum: the linear program
    ``min t`` s.t. ``-t <= F_j - Phi_j W <= t``, solved by HiGHS; of the minimisers, the one of
    least ``sum |W_j|`` (a second linear program), so that ``||W*||`` is not inflated by the
    solver's choice."""
    from scipy.optimize import linprog

    F = np.asarray(F, dtype=float)
    Phi = np.asarray(Phi, dtype=float)
    m, N = Phi.shape
    c = np.zeros(N + 1)
    c[-1] = 1.0
    ones = np.ones((m, 1))
    A = np.vstack([np.hstack([-Phi, -ones]), np.hstack([Phi, -ones])])
    b = np.concatenate([-F, F])
    res = linprog(c, A_ub=A, b_ub=b, bounds=[(None, None)] * N + [(0, None)], method="highs")
    if res.status != 0:
        raise RuntimeError(f"minimax fit: the linear program did not solve ({res.message})")
    eps = float(res.x[-1])
    # the minimiser is not unique: of those within the optimal error, the least sum |W_j|
    # (variables W, u with -u <= W <= u; min sum u s.t. |F - Phi W| <= eps)
    tol = eps * (1 + 1e-7) + 1e-12
    I = np.eye(N)
    A2 = np.vstack([np.hstack([-Phi, np.zeros((m, N))]), np.hstack([Phi, np.zeros((m, N))]),
                    np.hstack([I, -I]), np.hstack([-I, -I])])
    b2 = np.concatenate([tol - F, tol + F, np.zeros(2 * N)])
    res2 = linprog(np.concatenate([np.zeros(N), np.ones(N)]), A_ub=A2, b_ub=b2, bounds=[(None, None)] * (2 * N),
                   method="highs")
    W = res2.x[:N] if res2.status == 0 else res.x[:N]
    return W, float(np.max(np.abs(F - Phi @ W)))


def least_squares_fit(F: np.ndarray, Phi: np.ndarray) -> tuple[np.ndarray, float]:
    """The least-squares ``W`` and its largest residual, for comparison with the minimax fit."""
    W, *_ = np.linalg.lstsq(np.asarray(Phi, dtype=float), np.asarray(F, dtype=float), rcond=None)
    return W, float(np.max(np.abs(F - Phi @ W)))


def region_of(result, margin: float = 0.1) -> np.ndarray:
    """The box ``[lo_i, hi_i]`` of the plant states a run visits, widened by ``margin`` of its width
    on each side: shape ``(n, 2)``."""
    X = np.column_stack([result[f"x{i + 1}"] for i in range(result.n)])
    X = X[np.all(np.isfinite(X), axis=1)]
    lo, hi = X.min(axis=0), X.max(axis=0)
    pad = margin * np.maximum(hi - lo, 1e-12)
    return np.column_stack([lo - pad, hi + pad])


def sample(region: np.ndarray, n_points: int, seed: int = 0, also: np.ndarray | None = None) -> np.ndarray:
    """``n_points`` uniform points of the box ``region`` (and the rows of ``also``)."""
    rng = np.random.default_rng(seed)
    region = np.asarray(region, dtype=float)
    pts = region[:, 0] + rng.random((n_points, len(region))) * (region[:, 1] - region[:, 0])
    return pts if also is None else np.vstack([pts, also])


def check_region(region, n: int) -> np.ndarray:
    """A region as an ``(n, 2)`` array of finite ``[low, high]`` rows with ``low < high``."""
    R = np.asarray(region, dtype=float)
    if R.shape != (n, 2):
        raise ValueError(f"region: need one [low, high] pair per state, {n} in all, got shape {R.shape}")
    if not np.all(np.isfinite(R)) or not np.all(R[:, 0] < R[:, 1]):
        raise ValueError(f"region: each row must be finite with low < high, got {R.tolist()}")
    return R


def estimate(loop: ClosedLoop, result, region=None, n_points: int = 4000, seed: int = 0) -> dict:
    """The unknown constants over ``region`` (default: the box the run visits, widened by 10%)."""
    n = loop.n
    R = region_of(result) if region is None else check_region(region, n)
    visited = np.column_stack([result[f"x{i + 1}"] for i in range(n)])
    visited = visited[np.all(np.isfinite(visited), axis=1)]
    inside = visited[np.all((visited >= R[:, 0]) & (visited <= R[:, 1]), axis=1)]
    X = sample(R, n_points, seed, inside[:: max(1, len(inside) // 1000)])
    F = np.array([loop.plant.f(x) for x in X])
    Phi = np.array([loop.basis.evaluate(x) for x in X])
    W_star, eps0 = minimax_fit(F, Phi)
    W_ls, eps0_ls = least_squares_fit(F, Phi)
    phi = np.array([loop.disturbance.phi(x) for x in X])
    bounded = result["d"] - result["D"]
    return {
        "region": R.tolist(), "n_points": int(len(X)),
        "W_star": W_star.tolist(), "W_star_norm": float(np.linalg.norm(W_star)), "eps0_star": eps0,
        "least_squares": {"W_norm": float(np.linalg.norm(W_ls)), "eps0": eps0_ls},
        "eps_star": float(np.nanmax(np.abs(bounded))) if len(bounded) else math.nan,
        "Delta": float(np.max(phi)),
    }


def V1(loop: ClosedLoop, result, W_star) -> np.ndarray:
    """``V_1(t) = e_f^2 / 2 + W_tilde^T Gamma^-1 W_tilde / 2`` (31) along a run, ``W_tilde = W* - W_hat``."""
    N = loop.sizes["W_hat"]
    W_hat = np.column_stack([result[f"W{j + 1}"] for j in range(N)])
    Wt = np.asarray(W_star)[None, :] - W_hat
    G = loop.controller.Gamma_matrix
    quad = np.sum(Wt**2, axis=1) / loop.controller.Gamma if G is None else np.einsum("ti,ij,tj->t", Wt, np.linalg.inv(G), Wt)
    return 0.5 * result["e_f"] ** 2 + 0.5 * quad


def lemma2_bounds(loop: ClosedLoop, C: float) -> np.ndarray | None:
    """Lemma 2's ``|e_i| <= 2^(i-1) q^(i-n) C`` for a binomial filtered error (4) with rate ``q``
    (``None`` when the filtered error is not binomial)."""
    q = binomial_q(loop)
    if q is None:
        return None
    n = loop.n
    return np.array([2.0 ** (i - 1) * q ** (i - n) * C for i in range(1, n + 1)])


def binomial_q(loop: ClosedLoop) -> float | None:
    """``q`` when ``lambda_i = C(n-1, i-1) q^(n-i)`` (the form Lemma 2 is about), else ``None``."""
    lam = loop.filtered_error.lambdas
    n = loop.n
    if n == 1:
        return None
    q = lam[-1] / (n - 1)
    expected = [math.comb(n - 1, i - 1) * q ** (n - i) for i in range(1, n)]
    return q if np.allclose(lam, expected, rtol=1e-12, atol=0) and q > 0 else None


def _nan_to_none(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _nan_to_none(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_nan_to_none(x) for x in v]
    return v


def check_feedback(loop: ClosedLoop) -> None:
    """``ValueError`` for an output-feedback loop or one with an actuator: the theorems assume every
    state measured and the plant getting the ``u`` of (8)."""
    if loop.state_observer is not None:
        raise ValueError("state_observer: Theorems 1 and 2 are stated for state feedback (every state measured); "
                         "check the design without the [state_observer] table")
    if loop.actuator is not None:
        raise ValueError("actuator: Theorems 1 and 2 assume the plant gets the u of (8), with no actuator between; "
                         "check the design without the [actuator] table")


def check(loop: ClosedLoop, result, p: float | None = None, region=None, transient: float | None = None,
          n_points: int = 4000, seed: int = 0) -> dict:
    """Everything :mod:`fuzzydob.theory` computes for a design and one of its runs, with the
    paper's names (``theory.json``).

    ``p``: the level of (36) (default: the smallest the theorem allows for this run,
    ``max(V1(0), kappa / rho)`` plus 0.1%); ``transient``: the time after which Lemma 2's ``C``
    is taken (default: the start of the last third of the run)."""
    if p is not None and not (math.isfinite(p) and p > 0):
        raise ValueError(f"p: must be a finite number > 0, got {p}")
    check_feedback(loop)
    d = design(loop)
    est = estimate(loop, result, region, n_points, seed)
    c1, gamma = d["c1"], d["gamma"]
    lam_min = d["lambda_min_Gamma_inv"]
    W2, eps = est["W_star_norm"] ** 2, est["eps_star"] + est["eps0_star"]
    obs = loop.observer.kind
    out = {"observer": obs, "design": d, "estimated": est}
    v1 = V1(loop, result, est["W_star"])
    V0 = float(v1[0]) if len(v1) else math.nan
    if obs == "set-invariance":
        theorem, rho = "theorem2", d["theorem2"]["rho"]
        kappa = 0.5 * gamma * W2 + (2 * est["Delta"] / loop.observer.c2 + 3 * eps) ** 2 / c1  # (38)-(39)
        names = {"kappa": kappa}
    elif obs == "state-gain":
        theorem, rho = "theorem1", d["theorem1"]["rho"]
        kappa = 0.5 * gamma * W2 + (2 + 3 * eps) ** 2 / 2  # alpha of (24), with (21)'s 2 phi / (k0 + phi) <= 2
        names = {"alpha": kappa}
    else:
        theorem, rho, kappa, names = None, math.nan, math.nan, {}
    available = theorem is not None and rho > 0
    k_over_rho = kappa / rho if available else math.nan
    if p is None:
        p = max(V0, k_over_rho if available else 0.0) * 1.001
    bound_V1 = V0 + k_over_rho if available else math.nan  # (40), (25)
    bounds = {
        "V1": bound_V1,
        "e_f": math.sqrt(2 * bound_V1) if available else math.nan,  # (42), (26)
        "W_tilde": math.sqrt(2 * bound_V1 / lam_min) if available else math.nan,  # (42)
        "e_f_ultimate": math.sqrt(2 * k_over_rho) if available else math.nan,  # (27): C
    }
    if available:
        w_bound = bounds["W_tilde"]
        bounds["D_tilde_ultimate"] = (2 * est["Delta"] / loop.observer.c2 + 2 * w_bound + 2 * eps if obs == "set-invariance"
                                      else 2 + 2 * (eps + w_bound))  # (34) / (20)
    t = result.t
    after = t >= (t[-1] * 2 / 3 if transient is None else transient) if len(t) else np.zeros(0, bool)
    D_tilde = np.abs(result["D"] - result["d_hat"])
    observed = {
        "V1_0": V0, "V1_max": float(np.max(v1)) if len(v1) else math.nan,
        "e_f_max": float(np.max(np.abs(result["e_f"]))) if len(t) else math.nan,
        "W_tilde_max": float(np.max(np.linalg.norm(np.asarray(est["W_star"])[None, :] - np.column_stack(
            [result[f"W{j + 1}"] for j in range(loop.sizes["W_hat"])]), axis=1))) if len(t) else math.nan,
        "D_tilde_max_after_transient": float(np.max(D_tilde[after])) if after.any() else math.nan,
    }
    C = float(np.max(np.abs(result["e_f"][after]))) if after.any() else math.nan
    lemma = lemma2_bounds(loop, C)
    lemma2 = None
    if lemma is not None:
        e_max = [float(np.max(np.abs(result[f"e{i + 1}"][after]))) for i in range(loop.n)]
        lemma2 = {"q": binomial_q(loop), "C": C, "bounds": lemma.tolist(), "e_max_after_transient": e_max,
                  "holds": bool(all(e <= b * (1 + 1e-9) for e, b in zip(e_max, lemma)))}
    conditions = dict(d["conditions"])
    if theorem is not None:
        conditions["rho_positive"] = Condition("rho_positive", f"rho > 0 ({THEOREMS[theorem][0]})", rho, rho > 0, theorem).to_dict()
        if available:
            conditions["kappa_over_rho_le_p"] = Condition("kappa_over_rho_le_p", "kappa / rho <= p (Remark 7)", p - k_over_rho,
                                                          k_over_rho <= p, theorem).to_dict()
    conditions["V1_stays_below_p"] = Condition("V1_stays_below_p", "V1(t) <= p along the run (invariance of Omega_1)",
                                               p - observed["V1_max"], observed["V1_max"] <= p, theorem).to_dict()
    m = run_metrics(result)
    out.update(run={"status": m["status"], "tracking": m["tracking"], "rms_e1_last10s": m["rms_e1_last10s"]})
    out.update(theorem=theorem, rho=rho, **names, kappa_over_rho=k_over_rho, p=p, bounds=bounds, observed=observed,
               conservatism={k: bounds[k] / observed[v] for k, v in (("e_f", "e_f_max"), ("W_tilde", "W_tilde_max"))
                             if available and observed[v] > 0},
               lemma2=lemma2, conditions=conditions)
    return _nan_to_none(out)
