"""The theorems checked at scale, through the study engine: the invariance of ``Omega_1`` over
initial states drawn inside it, and Remark 7's bound against the achieved error over a grid."""

from __future__ import annotations

import functools
import math

import numpy as np

from ..closed_loop import ClosedLoop
from .constants import V1, check, check_region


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

    from ..io import config
    from ..studies import plan, run_chunks
    from ..studies.runs import build
    from ..studies.spec import Run, Study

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

    from ..io import config
    from ..studies import spec, study

    tables = []
    for item in vary:
        key, sep, text = item.partition("=")
        if not sep or not key.strip() or not text.strip():
            raise ValueError(f"--vary: expected KEY=V1,V2,..., got {item!r}")
        tables.append({"key": key.strip(), "values": [config._parse_value(v.strip()) for v in spec._split(text)]})
    checked = spec.from_dict({"study": {"base": "example-1", "vary": tables}})  # the vary tables checked as a study's
    st = dataclasses.replace(checked, base="design", base_data=data, reduce=_bound_reduce)
    return study(st, workers=workers, scheduler=scheduler, quiet=True, progress=lambda msg: None)
