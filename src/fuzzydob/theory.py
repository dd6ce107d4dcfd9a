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
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .closed_loop import ClosedLoop
from .metrics import metrics as run_metrics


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
    """``ValueError`` for an output-feedback loop: the theorems assume every state measured."""
    if loop.state_observer is not None:
        raise ValueError("state_observer: Theorems 1 and 2 are stated for state feedback (every state measured); "
                         "check the design without the [state_observer] table")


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


# --- what it says -------------------------------------------------------------------------

#: Each theorem and the observer it is stated for.
THEOREMS = {"theorem1": ("Theorem 1", "state-gain"), "theorem2": ("Theorem 2", "set-invariance")}


def grouped(doc: dict) -> list[tuple[str | None, str, dict]]:
    """The conditions of :func:`check`'s ``doc`` under their theorems: ``(theorem, heading,
    {name: condition})``, the run's own theorem first, then the other (whose conditions say nothing of
    this run), then what was observed along a run that no theorem covers."""
    own = doc["theorem"]
    order = [own] if own else []
    order += [k for k in THEOREMS if k != own]
    groups = []
    for key in order:
        title, observer = THEOREMS[key]
        heading = (f"{title} (this run's, the {observer} observer)" if key == own
                   else f"{title} (the {observer} observer's, not this run's)")
        conds = {k: c for k, c in doc["conditions"].items() if c.get("theorem") == key}
        if conds:
            groups.append((key, heading, conds))
    rest = {k: c for k, c in doc["conditions"].items() if c.get("theorem") not in THEOREMS}
    if rest:
        groups.append((None, "observed along the run (no theorem covers this observer)", rest))
    return groups


def summary(doc: dict) -> list[str]:
    """What ``fuzzydob theory`` prints: one line per theorem with its conditions that hold and
    fail, then, where a condition fails while the run tracks, that the conditions are
    sufficient, not necessary."""
    def num(v):
        return "n/a" if v is None else f"{v:.4g}"

    def verb(names, one, many):
        return f"{', '.join(names)} {one if len(names) == 1 else many}"

    own = doc["theorem"]
    lines = []
    for key, heading, conds in grouped(doc):
        held = [k for k, c in conds.items() if c["holds"]]
        failed = [k for k, c in conds.items() if not c["holds"]]
        parts = [f"rho = {num(doc['rho'])}, kappa/rho = {num(doc['kappa_over_rho'])}, p = {num(doc['p'])}"] if key is not None and key == own else []
        if held:
            parts.append("every condition holds" if not failed else verb(held, "holds", "hold"))
        if failed:
            parts.append(verb([f"{k} ({num(conds[k]['value'])})" for k in failed], "fails", "fail"))
        lines.append(f"{heading}: {'; '.join(parts)}")
    run = doc.get("run")
    if run and run["tracking"]:
        mine = [k for k, c in doc["conditions"].items() if not c["holds"] and c.get("theorem") == own]
        other = [k for k, c in doc["conditions"].items() if not c["holds"] and c.get("theorem") not in (own, None)]
        tracks = f"this run tracks (rms e1 over the last 10 s = {num(run['rms_e1_last10s'])})"
        if mine:
            lines.append(f"The theorems' conditions are sufficient, not necessary: {tracks} although "
                         f"{verb(mine, 'fails', 'fail')}.")
        elif other:
            names = " and ".join(THEOREMS[k][0] for k in THEOREMS if any(doc["conditions"][c]["theorem"] == k for c in other))
            lines.append(f"{names}'s conditions are sufficient, not necessary, and stated for another observer: "
                         f"{verb(other, 'fails', 'fail')}, and {tracks}.")
    return lines


# --- the page -----------------------------------------------------------------------------


def write(out, loop: ClosedLoop, result, doc: dict) -> list[str]:
    """``theory.json``, the figures of ``V1(t)`` against ``p`` and of the errors against their
    sets, and ``index.html`` into the folder ``out``; returns the figure stems."""
    import html
    import json
    from pathlib import Path

    import matplotlib
    from matplotlib.figure import Figure

    from .report import plotting

    out = Path(out)
    (out / "theory.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    t = result.t
    b = doc["bounds"]
    stems = []
    with matplotlib.rc_context(plotting.STYLE):
        fig = Figure(figsize=(11, 7.5), layout="constrained")
        axes = fig.subplots(2, 2)
        v1 = V1(loop, result, doc["estimated"]["W_star"])
        ax = axes[0, 0]
        ax.semilogy(t, v1, color="tab:blue", label="$V_1(t)$ (31)")
        ax.axhline(doc["p"], color="k", ls="--", label=f"p = {doc['p']:.4g}")
        if b["V1"] is not None:
            ax.axhline(b["V1"], color="tab:red", ls=":", label="bound (40)")
        ax.set(xlabel="t [s]", ylabel="$V_1$", title="$V_1$ against the level p of $\\Omega_1$ (36)")
        ax.legend(fontsize=8)
        ax = axes[0, 1]
        ax.semilogy(t, np.abs(result["e_f"]) + 1e-16, color="tab:blue", label="$|e_f|$")
        for key, style, label in (("e_f", ":", "bound (42) / (26)"), ("e_f_ultimate", "--", "ultimate C (27)")):
            if b.get(key) is not None:
                ax.axhline(b[key], color="tab:red", ls=style, label=label)
        ax.set(xlabel="t [s]", ylabel="$|e_f|$", title="filtered error against its bounds")
        ax.legend(fontsize=8)
        ax = axes[1, 0]
        ax.semilogy(t, np.abs(result["D"] - result["d_hat"]) + 1e-16, color="tab:green", label="$|\\tilde D|$")
        if b.get("D_tilde_ultimate") is not None:
            ax.axhline(b["D_tilde_ultimate"], color="tab:red", ls="--", label="after the transient: (34) / (20)")
        ax.set(xlabel="t [s]", ylabel="$|\\tilde D|$", title="observer error against its bound")
        ax.legend(fontsize=8)
        ax = axes[1, 1]
        lemma = doc.get("lemma2")
        for i in range(loop.n):
            line, = ax.semilogy(t, np.abs(result[f"e{i + 1}"]) + 1e-16, label=f"$|e_{i + 1}|$")
            if lemma is not None:
                ax.axhline(lemma["bounds"][i], color=line.get_color(), ls="--", lw=1)
        title = ("Lemma 2: $|e_i| \\leq 2^{i-1} q^{i-n} C$ (dashed)" if lemma is not None
                 else "tracking errors (Lemma 2 needs a binomial $e_f$)")
        ax.set(xlabel="t [s]", ylabel="$|e_i|$", title=title)
        ax.legend(fontsize=8)
        for a in axes.flat:
            a.grid(alpha=0.3, which="both")
        theorem = {"theorem1": "Theorem 1", "theorem2": "Theorem 2"}.get(doc["theorem"], "no theorem")
        fig.suptitle(f"{theorem}, {loop.observer.kind} observer: a run against the sets")
        plotting.save(fig, out / "sets")
        stems.append("sets")

    def cell(v):
        return "n/a" if v is None else (f"{v:.4g}" if isinstance(v, float) else html.escape(str(v)))

    rows = "".join(
        f"<tr><th colspan='4' class='group'>{html.escape(heading)}</th></tr>"
        + "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(c['expression'])}</td><td>{cell(c['value'])}</td>"
                  f"<td class='{'' if c['holds'] else 'bad'}'>{'yes' if c['holds'] else 'no'}</td></tr>"
                  for k, c in conds.items())
        for _, heading, conds in grouped(doc))
    said = summary(doc)
    plainly = (f"<p class='note'>{html.escape(said[-1])}</p>" if said and "sufficient, not necessary" in said[-1] else "")
    est = doc["estimated"]
    consts = [("rho", doc["rho"]), ("kappa (Th. 2) / alpha (Th. 1)", doc.get("kappa", doc.get("alpha"))),
              ("kappa / rho", doc["kappa_over_rho"]), ("p", doc["p"]), ("||W*||", est["W_star_norm"]),
              ("eps0* (minimax)", est["eps0_star"]), ("eps0 (least squares)", est["least_squares"]["eps0"]),
              ("eps*", est["eps_star"]), ("Delta", est["Delta"])]
    consts += [(f"bound on {k}", v) for k, v in b.items()] + [(f"observed {k}", v) for k, v in doc["observed"].items()]
    ctable = "".join(f"<tr><td>{html.escape(k)}</td><td>{cell(v)}</td></tr>" for k, v in consts)
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>fuzzydob: the theorems checked</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }}
table {{ border-collapse: collapse; font-size: 0.9em; margin: 1em 0; }} th, td {{ border: 1px solid #ccc; padding: 0.3em 0.6em; }}
th {{ background: #f3f3f3; }} th.group {{ text-align: left; background: #e8eef6; }} .bad {{ color: #b00; font-weight: bold; }} img {{ max-width: 100%; }}
</style></head><body>
<h1>The theorems checked: {html.escape(loop.observer.kind)} observer</h1>
<p>{html.escape({"theorem1": "Theorem 1 (Section III)", "theorem2": "Theorem 2 (Section IV)"}.get(doc["theorem"], "Neither theorem covers this observer"))};
the derivation and its departures from the print are in <code>docs/theory-checks.md</code>. The unknown constants are
estimated over the region {html.escape(str([[round(v, 3) for v in r] for r in est["region"]]))} ({est["n_points"]} points).</p>
<h2>Conditions</h2>
<table><thead><tr><th>name</th><th>condition</th><th>value (margin)</th><th>holds</th></tr></thead><tbody>{rows}</tbody></table>
{plainly}
<h2>Constants and bounds</h2>
<table><tbody>{ctable}</tbody></table>
<p>Everything, with the paper's names: <a href="theory.json">theory.json</a>; the run's experiment: <a href="config.toml">config.toml</a>.</p>
<h2>The run against the sets</h2>
<figure><img src="sets.png" alt="V1 against p, errors against their bounds"><figcaption>(<a href="sets.pdf">PDF</a>)</figcaption></figure>
</body></html>
"""
    inv = doc.get("invariance")
    if inv is not None:
        text = inv.get("note") or (f"{inv['runs']} runs from initial states drawn in {cell(str([[round(v, 3) for v in r] for r in inv['drawn_from']]))} "
                                   f"inside V1(0) &lt; p: a fraction {cell(inv['fraction_invariant'])} keeps V1 &le; p, worst margin "
                                   f"{cell(inv['worst_margin'])}, {inv['failed']} did not complete (<a href='invariance.csv'>invariance.csv</a>).")
        page = page.replace("<h2>The run against the sets</h2>", f"<h2>Invariance of Omega_1 at scale</h2><p>{text}</p>\n<h2>The run against the sets</h2>")
    if (out / "remark7.png").exists():
        page = page.replace("</body>", "<h2>Remark 7: the bound against the achieved error</h2>"
                            "<figure><img src='remark7.png' alt='Remark 7'><figcaption>bound C = sqrt(2 kappa / rho) of (27) "
                            "and the largest |e_f| over the last third of each run (<a href='remark7.csv'>remark7.csv</a>, "
                            "<a href='remark7.pdf'>PDF</a>)</figcaption></figure>\n</body>")
    (out / "index.html").write_text(page)
    return stems


# --- at scale, through the study engine ---------------------------------------------------


def _v1_reduce(W_star: tuple[float, ...], p: float, result) -> dict:
    """A study row's columns for the invariance check: ``V1(0)``, ``max V1`` and ``p - max V1``."""
    v = V1(result.loop, result, np.asarray(W_star))
    v_max = float(np.max(v)) if len(v) else math.nan
    return {"V1_0": float(v[0]) if len(v) else math.nan, "V1_max": v_max, "margin": p - v_max}


def e_f0(loop: ClosedLoop, x0) -> float:
    """``e_f(0)`` of (4) for the initial state ``x0`` (and the reference at ``t = 0``)."""
    yd = loop.reference.derivatives(0.0, loop.n)
    e = np.asarray(x0, dtype=float) - yd[: loop.n]
    return float(loop.filtered_error.weights() @ e)


def invariance(loop: ClosedLoop, settings, W_star, p: float, region, n_runs: int = 200, seed: int = 0,
               workers: int | None = None, scheduler: str | None = None) -> dict:
    """The invariance of ``Omega_1`` (36) over initial states drawn inside ``V1(0) < p``.

    Initial plant states are drawn uniformly in ``region`` and kept when ``V1(0) = e_f(0)^2 / 2 +
    W*^T Gamma^-1 W* / 2 < p`` (``W_hat(0)`` is the loop's); each runs as a row of a study (every
    core, or the Dask cluster at ``scheduler``), reduced to its ``max V1``.  Returns the fraction of
    runs whose ``V1`` stays at or below ``p``, the worst margin, and the rows."""
    import os

    from .io import config
    from .studies import plan, run_chunks
    from .studies.runs import build
    from .studies.spec import Run, Study

    if not (math.isfinite(p) and p > 0):
        raise ValueError(f"p: must be a finite number > 0, got {p}")
    R = check_region(region, loop.n)
    W_star = np.asarray(W_star, dtype=float)
    W0 = np.zeros_like(W_star) if loop.W_hat0 is None else np.asarray(loop.W_hat0)
    G = loop.controller.Gamma_matrix
    Wt = W_star - W0
    quad = float(Wt @ Wt / loop.controller.Gamma if G is None else Wt @ np.linalg.solve(G, Wt))
    room = 2 * p - quad  # e_f(0)^2 must stay below it
    if room <= 0:
        return {"runs": 0, "fraction_invariant": None, "worst_margin": None, "rows": [],
                "note": f"no initial state lies inside V1(0) < p: W_tilde(0) alone gives {quad / 2:.6g} >= p = {p:.6g}"}
    rng = np.random.default_rng(seed)
    x0s, tries = [], 0
    while len(x0s) < n_runs and tries < 1000 * n_runs:
        x = R[:, 0] + rng.random(loop.n) * (R[:, 1] - R[:, 0])
        tries += 1
        if e_f0(loop, x) ** 2 < room:
            x0s.append([float(v) for v in x])
    st = Study(base="design", base_data=config.to_dict(loop, settings), reduce=functools.partial(_v1_reduce, tuple(W_star), p))
    runs = [Run(index=i, sample=i, values=(("initial.x0", tuple(x)),), seed=None) for i, x in enumerate(x0s)]
    memo: dict = {}
    workers = workers or os.cpu_count() or 1
    built = [(r, *build(st, r, memo)) for r in runs]
    chunks, _, _ = plan(built, workers)
    rows = sorted((row for chunk in run_chunks(st, chunks, workers, scheduler) for row in chunk), key=lambda r: r["run"])
    inside = [r for r in rows if r["status"] == "ok" and r["V1_max"] <= p]
    return {"runs": len(rows), "drawn_from": R.tolist(), "tries": tries,
            "fraction_invariant": len(inside) / len(rows) if rows else None,
            "worst_margin": min((r["margin"] for r in rows if r["status"] == "ok"), default=None),
            "failed": sum(r["status"] != "ok" for r in rows), "rows": rows}


def _bound_reduce(result) -> dict:
    """A study row's columns for Remark 7: ``kappa / rho``, its ultimate ``C = sqrt(2 kappa / rho)``
    (27) and the largest ``|e_f|`` over the last third of the run."""
    doc = check(result.loop, result, n_points=1000)
    t = result.t
    late = np.abs(result["e_f"][t >= t[-1] * 2 / 3]) if len(t) else np.zeros(0)
    return {"rho": doc["rho"], "kappa_over_rho": doc["kappa_over_rho"], "C": doc["bounds"]["e_f_ultimate"],
            "e_f_max_late": float(late.max()) if late.size else None}


def remark7(data: dict, vary: list[str], workers: int | None = None, scheduler: str | None = None):
    """Remark 7 on a grid: the bound ``C = sqrt(2 kappa / rho)`` of (27) against the achieved
    ``|e_f|`` as the gains vary.  ``data``: an experiment's tables; ``vary``: ``KEY=V1,V2,...``
    items as for ``fuzzydob study --vary``.  Returns the study's table with the columns of
    :func:`_bound_reduce`."""
    import dataclasses

    from .io import config
    from .studies import spec, study

    tables = []
    for item in vary:
        key, sep, text = item.partition("=")
        if not sep or not key.strip() or not text.strip():
            raise ValueError(f"--vary: expected KEY=V1,V2,..., got {item!r}")
        tables.append({"key": key.strip(), "values": [config._parse_value(v.strip()) for v in spec._split(text)]})
    checked = spec.from_dict({"study": {"base": "example-1", "vary": tables}})  # the vary tables checked as a study's
    st = dataclasses.replace(checked, base="design", base_data=data, reduce=_bound_reduce)
    return study(st, workers=workers, scheduler=scheduler, quiet=True, progress=lambda msg: None)


def figure_remark7(table, keys: list[str], out) -> None:
    """The bound ``C`` and the achieved late ``|e_f|`` against the first key (log-log), a line per
    value of the second."""
    import matplotlib
    from matplotlib.figure import Figure

    from .report import plotting

    with matplotlib.rc_context(plotting.STYLE):
        fig = Figure(figsize=(7.5, 5), layout="constrained")
        ax = fig.subplots()
        groups = [((), table)] if len(keys) < 2 else list(table.groupby(keys[1], sort=True))
        for i, (value, df) in enumerate(groups):
            df = df.sort_values(keys[0])
            label = "" if len(keys) < 2 else f"{keys[1]} = {value[0] if isinstance(value, tuple) else value:g}"
            ax.loglog(df[keys[0]], df["C"], "--", color=f"C{i}", label=f"bound C (27) {label}")
            ax.loglog(df[keys[0]], df["e_f_max_late"], "o-", color=f"C{i}", label=f"achieved max |e_f| {label}")
        ax.set(xlabel=keys[0], ylabel="|e_f|", title="Remark 7: the bound against the achieved error")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
        plotting.save(fig, out)
