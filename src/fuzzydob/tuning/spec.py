"""Tuning files: the gains to tune, the objective, the constraints and the scenarios.

```toml
[tune]
base = "example-1"                      # as in a study: example-N or an experiment file
set = { "simulation.t_final" = 30.0 }   # fixed overrides
objective = "control_energy"            # the metric to minimise
aggregate = "worst"                     # over the scenarios: worst (largest) or mean
constraints = ["rms_e1_last10s <= 0.005", "tracking"]   # in every scenario; a completed run always
theory = false                          # also Theorem 2's c3 = 3 c1 / 4 - 4 / gamma > 0
seed = 1
budget = 600                            # the most runs (candidates x scenarios)
popsize = 8                             # candidates per generation, per tuned gain

[[tune.gain]]
key = "controller.c1"
range = [0.5, 30.0]
scale = "log"

[[tune.scenario]]                       # a list of overrides, each a table of key = value ...
"reference.parameters.A" = 0.5

[[tune.vary]]                           # ... or a grid of scenarios, as a study's vary
key = "reference.parameters.A"
values = [0.5, 1.0, 1.5]
```
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..studies import spec as study_spec
from ..studies.spec import Study, StudyError, Vary

#: Metrics a tuning may minimise or bound (numbers of ``metrics.json``; the last two with an actuator only).
METRICS = ("rms_e1_last10s", "max_abs_e1_last10s", "iae_e1", "max_abs_u", "control_energy", "switch_events",
           "final_D_error", "max_abs_u_applied", "time_saturated")
AGGREGATES = ("worst", "mean")
_BOUND = re.compile(r"^\s*([a-z0-9_]+)\s*(<=|>=|<|>)\s*(\S+)\s*$")


@dataclass(frozen=True)
class Constraint:
    """``metric <= bound`` (or ``>=``), or ``tracking`` (the verdict of :func:`fuzzydob.metrics.tracks`)."""

    metric: str
    op: str = "tracking"
    bound: float | None = None

    def violation(self, row: dict) -> float:
        """0 when the row meets it; else how far it misses, relative to the bound (1 for a NaN)."""
        if self.op == "tracking":
            return 0.0 if row.get("tracking") else 1.0
        v = row.get(self.metric)
        if v is None or not math.isfinite(v):
            return 1.0
        scale = abs(self.bound) if self.bound else 1.0
        miss = (v - self.bound) if self.op in ("<=", "<") else (self.bound - v)
        return max(0.0, miss / scale)

    def __str__(self) -> str:
        return "tracking" if self.op == "tracking" else f"{self.metric} {self.op} {self.bound:g}"


@dataclass(frozen=True)
class Tuning:
    """A resolved tuning: the base (as a study without axes), gains, objective, scenarios."""

    base: Study
    gains: tuple[Vary, ...]
    objective: str
    aggregate: str
    constraints: tuple[Constraint, ...]
    scenarios: tuple[tuple[tuple[str, Any], ...], ...]
    theory: bool = False
    seed: int = 0
    budget: int = 600
    popsize: int = 8

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(g.key for g in self.gains)

    def to_dict(self) -> dict:
        gains = [{"key": g.key, "range": list(g.range), "scale": g.scale} for g in self.gains]
        return {"base": self.base.base, "set": dict(self.base.set), "objective": self.objective, "aggregate": self.aggregate,
                "constraints": [str(c) for c in self.constraints], "theory": self.theory, "seed": self.seed,
                "budget": self.budget, "popsize": self.popsize, "gain": gains,
                "scenario": [dict(s) for s in self.scenarios]}


def _fmt(v: Any) -> str:
    return repr(v) if isinstance(v, str) else str(v)


def _int(path: str, v: Any, low: int) -> int:
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
        raise StudyError(f"{path}: must be an integer >= {low}, got {_fmt(v)}")
    return v


def _constraint(path: str, text: Any) -> Constraint:
    if text == "tracking":
        return Constraint("tracking")
    if text in ("status = ok", "status == ok"):
        return None  # always required
    m = _BOUND.match(text) if isinstance(text, str) else None
    if m is None:
        raise StudyError(f"{path}: must be 'METRIC <= NUMBER', 'METRIC >= NUMBER' or 'tracking', got {_fmt(text)}")
    metric, op, number = m.groups()
    if metric not in METRICS:
        raise StudyError(f"{path}: unknown metric {metric!r}; allowed: {', '.join(METRICS)}")
    try:
        bound = float(number)
    except ValueError:
        raise StudyError(f"{path}: the bound must be a number, got {number!r}") from None
    if not math.isfinite(bound):
        raise StudyError(f"{path}: the bound must be finite, got {number!r}")
    return Constraint(metric, op, bound)


def from_dict(data: Any, source: Path | None = None, overrides: list[str] = (), max_runs: int = study_spec.MAX_RUNS) -> Tuning:
    """Check a tuning file's tables (plus ``--set`` ``overrides``); a tuning of more than
    ``max_runs`` runs is refused before its scenarios are made."""
    if not isinstance(data, dict) or "tune" not in data:
        raise StudyError("tune file: missing the [tune] table")
    study_spec._check_keys("tune file", data, ("tune",))
    t = data["tune"]
    if not isinstance(t, dict):
        raise StudyError(f"tune: must be a table, got {_fmt(t)}")
    study_spec._check_keys("tune", t, ("base", "set", "objective", "aggregate", "constraints", "theory", "seed", "budget",
                                       "popsize", "gain", "scenario", "vary"))
    gains_raw = t.get("gain")
    if not isinstance(gains_raw, list) or not gains_raw:
        raise StudyError("tune.gain: must list at least one [[tune.gain]] table (key, range, scale)")
    for i, g in enumerate(gains_raw):
        if not isinstance(g, dict):
            raise StudyError(f"tune.gain[{i}]: must be a table, got {_fmt(g)}")
        study_spec._check_keys(f"tune.gain[{i}]", g, ("key", "range", "scale"))
        if "range" not in g:
            raise StudyError(f"tune.gain[{i}].range: a tuned gain needs a range [low, high]")
    # the base and the gains are checked as a random study's are: a gain is a vary with a range
    try:
        base = _base(t, gains_raw, source, overrides)
    except StudyError as exc:  # named as in the tuning file
        raise StudyError(re.sub(r"^study\.vary\[", "tune.gain[", str(exc)).replace("study.", "tune.", 1)) from None
    gains = list(base.vary)
    base = Study(base=base.base, base_data=base.base_data, set=base.set, source=source)
    objective = t.get("objective")
    if objective not in METRICS:
        raise StudyError(f"tune.objective: must be one of {', '.join(METRICS)}, got {_fmt(objective)}")
    aggregate = t.get("aggregate", "worst")
    if aggregate not in AGGREGATES:
        raise StudyError(f"tune.aggregate: must be one of {', '.join(AGGREGATES)}, got {_fmt(aggregate)}")
    raw = t.get("constraints", [])
    if not isinstance(raw, list):
        raise StudyError(f"tune.constraints: must be a list of strings, got {_fmt(raw)}")
    constraints = tuple(c for c in (_constraint(f"tune.constraints[{i}]", x) for i, x in enumerate(raw)) if c is not None)
    theory = t.get("theory", False)
    if not isinstance(theory, bool):
        raise StudyError(f"tune.theory: must be true or false, got {_fmt(theory)}")
    axes = _scenario_axes(t)  # counted before the scenarios are made: a grid of them may be vast
    seed = _int("tune.seed", t.get("seed", 0), 0)
    budget, popsize = _int("tune.budget", t.get("budget", 600), 1), _int("tune.popsize", t.get("popsize", 8), 4)
    n_scenarios = len(t["scenario"]) if axes is None else math.prod(study_spec.size(a) for a in axes)
    per_generation = popsize * len(gains) * n_scenarios
    if budget < 2 * per_generation:
        raise StudyError(f"tune.budget: {budget} runs do not cover two generations of {per_generation} runs "
                         f"({popsize} x {len(gains)} candidates x {n_scenarios} scenarios)")
    _check_size(budget, popsize, len(gains), n_scenarios, max_runs)
    scenarios = _scenarios(t, axes)
    return Tuning(base=base, gains=tuple(gains), objective=objective, aggregate=aggregate, constraints=constraints,
                  scenarios=scenarios, theory=theory, seed=seed, budget=budget, popsize=popsize)


def generations(budget: int, candidates: int, scenarios: int) -> int:
    """The generations a budget pays for, ``candidates`` being popsize x gains: the first (the
    initial population) and at least one more."""
    return max(1, budget // (candidates * scenarios) - 1) + 1


def population(popsize: int, n_gains: int) -> int:
    """The candidates of a generation: popsize x gains, and never fewer than scipy's smallest
    population of 5."""
    return max(5, popsize * n_gains)


def n_runs(tuning: Tuning) -> int:
    """The most runs of a tuning: candidates x scenarios x generations (a Python integer)."""
    return _size(tuning.budget, tuning.popsize, len(tuning.gains), len(tuning.scenarios))[-1]


def check_size(tuning: Tuning, max_runs: int = study_spec.MAX_RUNS) -> None:
    """Refuse a tuning of more than ``max_runs`` runs, saying how many and how to have fewer."""
    _check_size(tuning.budget, tuning.popsize, len(tuning.gains), len(tuning.scenarios), max_runs)


def _size(budget: int, popsize: int, n_gains: int, scenarios: int) -> tuple[int, int, int]:
    """``(candidates, generations, runs)``."""
    candidates, n_gen = population(popsize, n_gains), generations(budget, popsize * n_gains, scenarios)
    return candidates, n_gen, candidates * scenarios * n_gen


def _check_size(budget: int, popsize: int, n_gains: int, scenarios: int, max_runs: int) -> None:
    candidates, n_gen, total = _size(budget, popsize, n_gains, scenarios)
    if total > max_runs:
        raise StudyError(f"tune: {candidates} candidates x {scenarios} scenario(s) x {n_gen} generations = {total} runs, "
                         f"more than the limit of {max_runs}: lower tune.budget, tune.popsize or the scenarios "
                         "(or raise the limit with --max-runs)")


def _base(t: dict, gains_raw: list, source: Path | None, overrides) -> Study:
    """The base and the gains, checked as a random study's are (a gain is a vary with a range)."""
    vary = [{"key": g.get("key"), **{k: v for k, v in g.items() if k in ("range", "scale")}} if isinstance(g, dict) else g
            for g in gains_raw]
    return study_spec.from_dict({"study": {"base": t.get("base"), "set": t.get("set", {}), "design": "random", "samples": 1,
                                           "vary": vary}}, source, list(overrides))


def _scenario_axes(t: dict) -> list[Vary] | None:
    """The axes of a grid of scenarios (``[[tune.vary]]``), or None for listed ones (or none)."""
    listed, grid = t.get("scenario"), t.get("vary")
    if listed is not None and grid is not None:
        raise StudyError("tune: give scenarios as [[tune.scenario]] or as [[tune.vary]], not both")
    if listed is not None:
        if not isinstance(listed, list) or not listed or not all(isinstance(s, dict) for s in listed):
            raise StudyError("tune.scenario: must be a list of tables of key = value")
        return None
    if grid is None:
        return []  # one scenario: the base itself
    if not isinstance(grid, list) or not grid:
        raise StudyError("tune.vary: must list at least one [[tune.vary]] table")
    return [study_spec._vary(f"tune.vary[{i}]", v, "grid") for i, v in enumerate(grid)]


def _scenarios(t: dict, axes: list[Vary] | None) -> tuple[tuple[tuple[str, Any], ...], ...]:
    if axes is None:
        return tuple(tuple((str(k), tuple(v) if isinstance(v, list) else v) for k, v in s.items()) for s in t["scenario"])
    return tuple(tuple(zip((a.key for a in axes), combo)) for combo in itertools.product(*(a.grid() for a in axes)))


def read(path: str | Path, overrides: list[str] = (), max_runs: int = study_spec.MAX_RUNS) -> Tuning:
    """Read and check a tuning file."""
    path = Path(path)
    return from_dict(study_spec.read_tables(path, "tune file"), path.resolve(), overrides, max_runs)


def base_gains(tuning: Tuning) -> tuple[float, ...] | None:
    """The gains of the base experiment (after ``set``): the design being improved upon
    (``None`` when one of them is not a number there)."""
    from ..studies.runs import experiment

    data = experiment(tuning.base, study_spec.Run(index=0, sample=0, values=(), seed=None))
    values = []
    for key in tuning.keys:
        node: Any = data
        m = re.fullmatch(r"(.*)\[(\d+)\]", key)
        for part in (m.group(1) if m else key).split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if m and isinstance(node, list) and int(m.group(2)) < len(node):
            node = node[int(m.group(2))]
        if not isinstance(node, (int, float)) or isinstance(node, bool):
            return None
        values.append(float(node))
    return tuple(values)
