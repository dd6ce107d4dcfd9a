"""Gain tuning: the gains that meet a tracking bound with the least control effort, robustly.

:func:`tune` (``fuzzydob tune`` calls it) minimises an objective metric, aggregated over the
scenarios (worst case or mean), subject to constraints on metrics in every scenario, with
scipy's differential evolution.  Each generation is one batch of runs (every candidate in every
scenario) through the study engine (:func:`fuzzydob.studies.plan`, :func:`fuzzydob.studies.run_chunks`):
on every core, or on a Dask cluster.  The objective and the constraints are answered from the
same runs.

Constraints are handled by the feasibility rules: a candidate that meets every constraint in
every scenario is better than one that does not, feasible ones are compared by their objective,
infeasible ones by their total violation; a run that diverges makes its candidate infeasible.
Evaluations are saved chunk by chunk; an interrupted tuning started again replays the optimiser
from them (its random stream is the seed's), so it ends exactly where an uninterrupted one would.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..io import config
from ..studies import plan, run_chunks, runs, store
from ..studies.spec import MAX_RUNS, Run, StudyError, noise_seed
from . import spec
from .spec import Tuning

__all__ = ["Tuning", "TuneResult", "tune", "load"]

#: The energy of an infeasible candidate: ``PENALTY * (1 + violation)``, above any feasible one.
PENALTY = 1e20


def load(source: str | Path | dict | Tuning, overrides: list[str] = (), max_runs: int = MAX_RUNS) -> Tuning:
    """A :class:`Tuning` from a tuning file's path, its tables as a dict, or a Tuning; one of
    more than ``max_runs`` runs is refused (:func:`~fuzzydob.tuning.spec.check_size`)."""
    if isinstance(source, Tuning):
        spec.check_size(source, max_runs)
        return source
    if isinstance(source, dict):
        return spec.from_dict(source, None, list(overrides), max_runs)
    return spec.read(source, list(overrides), max_runs)


@dataclass(frozen=True)
class TuneResult:
    """What a tuning found: the best gains, whether they meet the constraints, the history."""

    gains: dict[str, float]
    feasible: bool
    objective: float
    violation: float
    generations: int
    history: Any  # pandas DataFrame: one row per run
    comparison: Any  # pandas DataFrame: the base's and the tuned gains in every scenario
    convergence: list[dict]


class _Evaluator:
    """Candidates to energies, one batch of runs per call, every run at most once."""

    def __init__(self, tuning: Tuning, workers: int, scheduler: str | None, folder, say):
        self.t, self.workers, self.scheduler, self.folder, self.say = tuning, workers, scheduler, folder, say
        self.noise = runs.uses_noise(tuning.base) or any(k.startswith("measurement.") for s in tuning.scenarios for k, _ in s)
        self.rows: dict[tuple, dict] = {}
        self.index: dict[tuple, int] = {}
        self.components: dict = {}
        self.generation = 0
        self.new_runs = 0
        self.convergence: list[dict] = []
        self.best: tuple | None = None
        if folder is not None:
            for row in folder.done().values():
                key = (tuple(float(row[k]) for k in tuning.keys), int(row["scenario"]))
                self.rows[key] = row

    def _run(self, gains: tuple[float, ...], k: int) -> Run:
        key = (gains, k)
        if key not in self.index:
            self.index[key] = len(self.index)
        values = tuple(zip(self.t.keys, gains)) + self.t.scenarios[k]
        return Run(index=self.index[key], sample=k, values=values, seed=noise_seed(self.t.seed, k) if self.noise else None)

    def evaluate(self, candidates: list[tuple[float, ...]]) -> None:
        """Run every candidate in every scenario that has not run yet."""
        wanted = [self._run(c, k) for c in candidates for k in range(len(self.t.scenarios))]
        todo, seen = [], set()
        for r in wanted:
            key = (tuple(v for _, v in r.values[: len(self.t.keys)]), r.sample)
            if key not in self.rows and key not in seen:
                seen.add(key)
                todo.append(r)
        if not todo:
            return
        built = [(r, *runs.build(self.t.base, r, self.components)) for r in todo]
        self.new_runs += len(built)
        chunks, _, _ = plan(built, self.workers)
        scenario = {r.index: r.sample for r in todo}
        for rows in run_chunks(self.t.base, chunks, self.workers, self.scheduler):
            for row in rows:
                row["scenario"] = scenario[row["run"]]
                row["generation"] = self.generation
            if self.folder is not None:
                self.folder.write_chunk(rows)
            for row in rows:
                self.rows[(tuple(float(row[k]) for k in self.t.keys), row["scenario"])] = row

    def judge(self, gains: tuple[float, ...]) -> tuple[float, float]:
        """``(objective, violation)`` of a candidate that has run in every scenario."""
        rows = [self.rows[(gains, k)] for k in range(len(self.t.scenarios))]
        violation = 0.0
        for row in rows:
            if row["status"] != "ok":
                violation += 1.0
            violation += sum(c.violation(row) for c in self.t.constraints)
        if self.t.theory:
            violation += _c3_violation(self.t, gains)
        values = [row[self.t.objective] for row in rows]
        if any(v is None or not math.isfinite(v) for v in values):
            objective = math.inf
        else:
            objective = max(values) if self.t.aggregate == "worst" else float(np.mean(values))
        return objective, violation

    def __call__(self, X: np.ndarray) -> np.ndarray:
        candidates = [tuple(float(v) for v in _from_unit(self.t, x)) for x in np.atleast_2d(X.T)]
        self.evaluate(candidates)
        energies, feasible = [], 0
        for c in candidates:
            obj, vio = self.judge(c)
            ok = vio == 0.0 and math.isfinite(obj)
            feasible += ok
            energies.append(obj if ok else PENALTY * (1.0 + min(vio, 1e6)))
            if ok and (self.best is None or obj < self.best[0]):
                self.best = (obj, c)
        entry = {"generation": self.generation, "candidates": len(candidates), "feasible": feasible,
                 "best_objective": self.best[0] if self.best else math.nan, "runs": len(self.rows)}
        self.convergence.append(entry)
        best = "none feasible yet" if self.best is None else (
            f"best {self.t.objective} = {self.best[0]:.4g} at " + ", ".join(f"{k} = {v:.4g}" for k, v in zip(self.t.keys, self.best[1])))
        self.say(f"generation {self.generation}: {feasible}/{len(candidates)} feasible; {best}")
        self.generation += 1
        return np.asarray(energies)


def _to_unit(t: Tuning, gains) -> np.ndarray:
    return np.array([math.log(v) if g.scale == "log" else v for g, v in zip(t.gains, gains)])


def _from_unit(t: Tuning, x) -> np.ndarray:
    return np.array([math.exp(v) if g.scale == "log" else v for g, v in zip(t.gains, x)])


def _bounds(t: Tuning) -> list[tuple[float, float]]:
    return [tuple(math.log(b) if g.scale == "log" else b for b in g.range) for g in t.gains]


def _c3_violation(t: Tuning, gains: tuple[float, ...]) -> float:
    """How far Theorem 2's ``c3 = 3 c1 / 4 - 4 / gamma > 0`` is missed (relative to ``4 / gamma``)."""
    c1, gamma = _controller_gain(t, gains, "c1"), _controller_gain(t, gains, "gamma")
    c3 = 0.75 * c1 - 4.0 / gamma
    return 0.0 if c3 > 0 else (4.0 / gamma - 0.75 * c1) / (4.0 / gamma) + 1e-9


def _controller_gain(t: Tuning, gains, name: str) -> float:
    values = dict(zip(t.keys, gains))
    key = f"controller.{name}"
    if key in values:
        return values[key]
    return float(runs.experiment(t.base, Run(0, 0, (), None))["controller"][name])


def _check_corners(t: Tuning) -> None:
    """Build the loops at the ends of every range: a range that reaches a value a field refuses
    is a bad file (exit 2), not a run of the optimiser."""
    middle = tuple((g.key, float(_from_unit(t, np.mean(_bounds(t), axis=1))[i])) for i, g in enumerate(t.gains))
    for k, s in enumerate(t.scenarios):
        try:
            runs.build(t.base, Run(0, k, middle + s, None))
        except StudyError as exc:
            msg = str(exc).split(": ", 1)[1]
            field = msg.split(": ", 1)[0]  # a field that a gain or the set names is theirs, not the scenario's
            where = (f"tune.gain[{t.keys.index(field)}]" if field in t.keys else
                     "tune.set" if field in dict(t.base.set) else f"tune.scenario[{k}]")
            raise StudyError(f"{where}: {msg}") from None
    for i, g in enumerate(t.gains):
        for end in g.range:
            values = tuple((h.key, end if h is g else h.range[0]) for h in t.gains)
            try:
                runs.build(t.base, Run(0, 0, values + t.scenarios[0], None))
            except StudyError as exc:
                raise StudyError(f"tune.gain[{i}].range: {str(exc).split(': ', 1)[1]}") from None


def tune(source: str | Path | dict | Tuning, out: str | Path | None = None, *, workers: int | None = None,
         scheduler: str | None = None, overrides: list[str] = (), restart: bool = False, report: bool = True,
         progress: Callable[[str], None] | None = None, max_runs: int = MAX_RUNS) -> TuneResult:
    """Tune the gains of a tuning file; see the module's text.

    A tuning of more than ``max_runs`` runs (candidates x scenarios x generations, default 10^7)
    is refused before anything is run or written.

    ``out`` receives ``tune.toml`` (the resolved file), ``chunks/`` (every run as it finishes),
    ``history.parquet``/``.csv``, ``comparison.csv``, ``best.toml`` (an experiment file with the
    tuned gains, for ``fuzzydob run --config``) and ``index.html``; a folder holding the same
    tuning's runs is resumed.
    """
    from scipy.optimize import differential_evolution

    say = progress or (lambda msg: print(msg, file=sys.stderr, flush=True))
    t = load(source, overrides, max_runs)
    workers = workers or os.cpu_count() or 1
    _check_corners(t)
    folder = None
    if out is not None:
        folder = store.Folder(out, t.base, marker="tune.toml", document={"tune": t.to_dict(), "base": t.base.base_data})
        folder.open(restart)
    ev = _Evaluator(t, workers, scheduler, folder, say)
    per_generation = t.popsize * len(t.gains)
    maxiter = spec.generations(t.budget, per_generation, len(t.scenarios)) - 1
    say(f"tune: {len(t.gains)} gain(s), {len(t.scenarios)} scenario(s), {per_generation} candidates per generation, "
        f"at most {maxiter + 1} generations ({t.budget} runs); {len(ev.rows)} runs already done")
    t0 = time.perf_counter()
    result = differential_evolution(ev, _bounds(t), rng=t.seed, popsize=t.popsize, maxiter=maxiter,
                                    vectorized=True, updating="deferred", polish=False, init="latinhypercube",
                                    tol=0.0, atol=0.0)  # the budget ends it (the penalties defeat a relative tolerance)
    gains = tuple(float(v) for v in _from_unit(t, result.x))
    if (gains, 0) not in ev.rows:  # the optimiser's point is one it evaluated; guard against rounding
        gains = min(((c, ev.judge(c)) for c in {c for c, _ in ev.rows}), key=lambda cj: _rank(*cj[1]))[0]
    objective, violation = ev.judge(gains)
    feasible = violation == 0.0 and math.isfinite(objective)
    baseline = spec.base_gains(t)
    ev.generation = -1  # the base's gains, for the comparison
    if baseline is not None:
        say(f"tune: running the base's own gains for the comparison ({len(t.scenarios)} scenario(s)) ...")
        ev.evaluate([baseline])
    history = _history(t, ev)
    comparison = _comparison(t, ev, gains, baseline)
    say(f"tune: {len(ev.rows)} runs ({ev.new_runs} run now) in {time.perf_counter() - t0:.1f} s; "
        + (f"{t.objective} = {objective:.4g} at " if feasible else "no candidate met the constraints; the least violating: ")
        + ", ".join(f"{k} = {v:.4g}" for k, v in zip(t.keys, gains)))
    res = TuneResult(gains=dict(zip(t.keys, gains)), feasible=feasible, objective=objective, violation=violation,
                     generations=len(ev.convergence), history=history, comparison=comparison, convergence=ev.convergence)
    if folder is not None:
        say(f"tune: writing best.toml, history.parquet{' and the report' if report else ''} into {out} ...")
        _write(folder, t, res)
        if report:
            from . import report as report_mod

            report_mod.write(folder.out, t, res)
    return res


def _rank(objective: float, violation: float) -> tuple:
    return (violation > 0 or not math.isfinite(objective), violation, objective)


def _history(t: Tuning, ev: _Evaluator):
    import pandas as pd

    df = pd.DataFrame.from_records(sorted(ev.rows.values(), key=lambda r: r["run"]))
    df["meets_constraints"] = [r["status"] == "ok" and all(c.violation(r) == 0 for c in t.constraints)
                               for r in df.to_dict("records")]
    front = ["run", "generation", "scenario", *t.keys, "meets_constraints"]
    return df[front + [c for c in df.columns if c not in front]]


def _comparison(t: Tuning, ev: _Evaluator, gains, baseline):
    import pandas as pd

    rows = []
    for label, g in (("base", baseline), ("tuned", gains)):
        if g is None:
            continue
        for k in range(len(t.scenarios)):
            r = ev.rows[(tuple(g), k)]
            entry = {"gains": label, "scenario": k, **dict(zip(t.keys, g)), **dict(t.scenarios[k])}
            entry.update({m: r[m] for m in ("status", "rms_e1_last10s", "max_abs_u", "control_energy", "tracking")})
            rows.append(entry)
    return pd.DataFrame.from_records(rows)


def _write(folder, t: Tuning, res: TuneResult) -> None:
    import io

    buf = io.BytesIO()
    res.history.to_parquet(buf, engine="pyarrow", index=False)
    store._atomic_write(folder.out / "history.parquet", buf.getvalue())
    store._atomic_write(folder.out / "history.csv", res.history.to_csv(index=False).encode())
    store._atomic_write(folder.out / "comparison.csv", res.comparison.to_csv(index=False).encode())
    loop, settings = runs.build(t.base, Run(0, 0, tuple(res.gains.items()), None))
    meta = {"tuned": {k: v for k, v in res.gains.items()}, "feasible": res.feasible, "objective": t.objective}
    store._atomic_write(folder.out / "best.toml", config.dumps(loop, settings, meta).encode())
