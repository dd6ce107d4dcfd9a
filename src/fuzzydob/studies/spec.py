"""Study files: what to vary, how to sample it, and the design of runs it gives.

A study is a base experiment (``example-1``, ``example-2`` or an experiment file), fixed
overrides (``set``, the keys of ``fuzzydob run --set``) and the keys it varies, each over a list
of ``values`` or a ``range``.  The *design* turns them into runs:

``grid``
    every combination of the axes (a range gives ``num`` points, linear or log spaced);
``random`` / ``sobol`` / ``lhs``
    ``samples`` joint draws in the unit cube (independent uniforms; a scrambled Sobol sequence;
    a Latin hypercube, both from :mod:`scipy.stats.qmc`), mapped to each range (uniformly, or
    uniformly in the logarithm) or to an index into each list of values.

A vary marked ``each = true`` is not drawn: every design point runs with each of its values (in
a grid it is an axis like the others).  Runs that differ only in such a key share their *sample*:
the same draw and the same measurement noise, so that observers are compared on equal terms.

The design is drawn once, from the study's ``seed``, by the command that runs the study; the
noise seed of sample ``j`` is ``SeedSequence(seed, spawn_key=(j,))``'s first word
(:func:`noise_seed`), never a worker's.  See ``docs/studies.md``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..io import config

DESIGNS = ("grid", "random", "sobol", "lhs")
#: The most runs a study or a tuning may have unless told otherwise (``--max-runs``): counted
#: before anything is drawn, allocated or written.
MAX_RUNS = 10**7
SCALES = ("linear", "log")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*(\.[A-Za-z_][A-Za-z0-9_\-]*)*(\[(0|[1-9][0-9]*)\])?$")


class StudyError(ValueError):
    """A study file or option that cannot be run: one line naming the field."""


@dataclass(frozen=True)
class Vary:
    """One varied key: a list of ``values``, or a ``range`` with ``num`` grid points and a ``scale``."""

    key: str
    values: tuple | None = None
    range: tuple[float, float] | None = None
    num: int | None = None
    scale: str = "linear"
    each: bool = False

    def grid(self) -> tuple:
        """The values of this axis in a grid design (or of an ``each`` key in any design)."""
        if self.values is not None:
            return self.values
        lo, hi = self.range
        pts = np.geomspace(lo, hi, self.num) if self.scale == "log" else np.linspace(lo, hi, self.num)
        return tuple(float(v) for v in pts)

    def draw(self, u: np.ndarray) -> list:
        """Map uniforms ``u`` in [0, 1) to values of this key."""
        if self.values is not None:
            idx = np.minimum((u * len(self.values)).astype(int), len(self.values) - 1)
            return [self.values[i] for i in idx]
        lo, hi = self.range
        if self.scale == "log":
            return [float(v) for v in np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo)))]
        return [float(v) for v in lo + u * (hi - lo)]


@dataclass(frozen=True)
class Study:
    """A resolved study: its base experiment (as data), fixed overrides and varied keys."""

    base: str
    base_data: dict
    design: str = "grid"
    samples: int | None = None
    seed: int = 0
    set: tuple[tuple[str, Any], ...] = ()
    vary: tuple[Vary, ...] = ()
    #: names of the signals (or states) of every run kept in ``DIR/signals.zarr``, every ``keep_dt`` s
    keep: tuple[str, ...] = ()
    keep_dt: float | None = None
    source: Path | None = field(default=None, compare=False)
    #: ``result -> {column: value}``, more columns for each row (a picklable function, for Dask)
    reduce: Any = field(default=None, compare=False)

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(v.key for v in self.vary)

    def to_dict(self) -> dict:
        """The study as a ``[study]`` table (what ``DIR/study.toml`` holds, base resolved)."""
        vary = []
        for v in self.vary:
            entry: dict[str, Any] = {"key": v.key}
            if v.values is not None:
                entry["values"] = [list(x) if isinstance(x, tuple) else x for x in v.values]
            else:
                entry.update(range=list(v.range), scale=v.scale)
                if v.num is not None:
                    entry["num"] = v.num
            if v.each:
                entry["each"] = True
            vary.append(entry)
        out: dict[str, Any] = {"base": self.base, "design": self.design, "seed": self.seed}
        if self.samples is not None:
            out["samples"] = self.samples
        if self.set:
            out["set"] = {k: v for k, v in self.set}
        out["vary"] = vary
        if self.keep:
            out["keep"] = list(self.keep)
            if self.keep_dt is not None:
                out["keep_dt"] = self.keep_dt
        return out

    def fingerprint(self) -> str:
        """A hash of everything that decides the table: the study and its base experiment."""
        return fingerprint({"study": self.to_dict(), "base": self.base_data})


def fingerprint(document: dict) -> str:
    """A short hash of plain data (a resolved study or tuning file)."""
    return hashlib.sha256(json.dumps(document, sort_keys=True, default=repr).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Run:
    """One run of a design: its index, its sample, the values of the varied keys, its noise seed."""

    index: int
    sample: int
    values: tuple[tuple[str, Any], ...]
    seed: int | None


def size(vary: Vary) -> int:
    """The number of values of a grid axis (or of an ``each`` key), counted without making them."""
    return len(vary.values) if vary.values is not None else vary.num


def n_runs(study: Study) -> int:
    """The number of runs of the design (a Python integer: exact, whatever its size)."""
    each = math.prod(size(v) for v in study.vary if v.each)
    return math.prod(size(v) for v in study.vary) if study.design == "grid" else study.samples * each


def check_size(study: Study, max_runs: int = MAX_RUNS) -> None:
    """Refuse a design of more than ``max_runs`` runs, saying how many and how to have fewer."""
    total = n_runs(study)
    if total <= max_runs:
        return
    if study.design == "grid":
        where = f"study: a grid of {' x '.join(str(size(v)) for v in study.vary)} = {total} runs"
        fewer = "give fewer values or a smaller num"
    else:
        each = [str(size(v)) for v in study.vary if v.each]
        where = (f"study: {study.samples} samples x {' x '.join(each)} (each = true) = {total} runs" if each
                 else f"study.samples: {total} runs")
        fewer = "draw fewer samples" + (" or give the each = true keys fewer values" if each else "")
    raise StudyError(f"{where}, more than the limit of {max_runs}: {fewer} (or raise the limit with --max-runs)")


def noise_seed(study_seed: int, sample: int) -> int:
    """The measurement-noise seed of sample ``sample``: a pure function of the study seed."""
    return int(np.random.SeedSequence(study_seed, spawn_key=(sample,)).generate_state(1)[0])


# --- reading ------------------------------------------------------------------------------


def _fmt(v: Any) -> str:
    return repr(v) if isinstance(v, str) else str(v)


def _number(path: str, v: Any) -> float:
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
        raise StudyError(f"{path}: must be a finite number, got {_fmt(v)}")
    return float(v)


def _vary(path: str, table: Any, design: str) -> Vary:
    if not isinstance(table, dict):
        raise StudyError(f"{path}: must be a table, got {_fmt(table)}")
    _check_keys(path, table, ("key", "values", "range", "num", "scale", "each"))
    key = table.get("key")
    if not isinstance(key, str) or not _KEY.match(key):
        raise StudyError(f"{path}.key: must be a dotted key such as 'controller.c1' or 'initial.x0[0]', got {_fmt(key)}")
    each = table.get("each", False)
    if not isinstance(each, bool):
        raise StudyError(f"{path}.each: must be true or false, got {_fmt(each)}")
    has_values, has_range = "values" in table, "range" in table
    if has_values == has_range:
        raise StudyError(f"{path}: give either values or range")
    if has_values:
        for extra in ("num", "scale"):
            if extra in table:
                raise StudyError(f"{path}.{extra}: only with a range, not with values")
        values = table["values"]
        if not isinstance(values, list) or not values:
            raise StudyError(f"{path}.values: must be a non-empty list, got {_fmt(values)}")
        values = tuple(tuple(v) if isinstance(v, list) else v for v in values)
        if len(set(map(repr, values))) != len(values):
            raise StudyError(f"{path}.values: a value appears twice")
        return Vary(key=key, values=values, each=each)
    rng = table["range"]
    if not isinstance(rng, list) or len(rng) != 2:
        raise StudyError(f"{path}.range: must be [low, high], got {_fmt(rng)}")
    lo, hi = (_number(f"{path}.range[{i}]", v) for i, v in enumerate(rng))
    if not lo < hi:
        raise StudyError(f"{path}.range: low must be below high, got [{lo:g}, {hi:g}]")
    scale = table.get("scale", "linear")
    if scale not in SCALES:
        raise StudyError(f"{path}.scale: must be one of {', '.join(SCALES)}, got {_fmt(scale)}")
    if scale == "log" and lo <= 0:
        raise StudyError(f"{path}.range: a log scale needs low > 0, got {lo:g}")
    num = table.get("num")
    gridded = design == "grid" or each
    if gridded:
        if num is None:
            raise StudyError(f"{path}.num: a range {'with each = true' if each else 'in a grid'} needs num, the number of points")
        if not (isinstance(num, int) and not isinstance(num, bool) and num >= 2):
            raise StudyError(f"{path}.num: must be an integer >= 2, got {_fmt(num)}")
    elif num is not None:
        raise StudyError(f"{path}.num: only for grid designs or each = true; a {design} design draws within the range")
    return Vary(key=key, range=(lo, hi), num=num, scale=scale, each=each)


def _check_keys(path: str, table: dict, allowed) -> None:
    try:
        config._check_keys(path, table, allowed)
    except ValueError as exc:
        raise StudyError(str(exc)) from None


def base_data(base: str, relative_to: Path | None = None) -> dict:
    """The raw tables of a study's base: ``example-N`` or an experiment file."""
    from ..io.examples import example_data

    m = re.fullmatch(r"example-(\d+)", base)
    if m:
        number = int(m.group(1))
        if number not in (1, 2):
            raise StudyError(f"study.base: the paper has examples 1 and 2, got {base!r}")
        return example_data(number)
    path = Path(base)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    try:
        return config.read(path)
    except ValueError as exc:
        raise StudyError(f"study.base: {str(exc).removeprefix('--config: ')}") from None


def from_dict(data: Any, source: Path | None = None, overrides: list[str] = ()) -> Study:
    """Check a study file's tables (plus ``--set`` ``overrides``) and resolve its base."""
    if not isinstance(data, dict):
        raise StudyError(f"study file: must hold a [study] table, got {_fmt(data)}")
    if "study" not in data:
        hint = " (this looks like an experiment file: run it with fuzzydob run --config)" if "plant" in data or "simulation" in data else ""
        raise StudyError(f"study file: missing the [study] table{hint}")
    _check_keys("study file", data, ("study",))
    s = data["study"]
    if not isinstance(s, dict):
        raise StudyError(f"study: must be a table, got {_fmt(s)}")
    _check_keys("study", s, ("base", "design", "samples", "seed", "set", "vary", "keep", "keep_dt"))
    base = s.get("base")
    if not isinstance(base, str) or not base:
        raise StudyError(f"study.base: must be 'example-1', 'example-2' or an experiment file, got {_fmt(base)}")
    design = s.get("design", "grid")
    if design not in DESIGNS:
        raise StudyError(f"study.design: must be one of {', '.join(DESIGNS)}, got {_fmt(design)}")
    samples = s.get("samples")
    if design == "grid":
        if samples is not None:
            raise StudyError("study.samples: only for random, sobol and lhs designs (a grid's size is its axes')")
    elif not (isinstance(samples, int) and not isinstance(samples, bool) and samples >= 1):
        raise StudyError(f"study.samples: a {design} design needs an integer >= 1, got {_fmt(samples)}")
    seed = s.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise StudyError(f"study.seed: must be an integer >= 0, got {_fmt(seed)}")
    fixed = s.get("set", {})
    if not isinstance(fixed, dict):
        raise StudyError(f"study.set: must be a table of key = value, got {_fmt(fixed)}")
    sets = [(str(k), v) for k, v in fixed.items()]
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise StudyError(f"--set: expected key=value with a dotted key, got {item!r}")
        sets.append((key.strip(), config._parse_value(text.strip())))
    vary_list = s.get("vary", [])
    if not isinstance(vary_list, list) or not vary_list:
        raise StudyError("study.vary: must list at least one [[study.vary]] table")
    vary = tuple(_vary(f"study.vary[{i}]", v, design) for i, v in enumerate(vary_list))
    keys = [v.key for v in vary]
    for i, k in enumerate(keys):
        if k in keys[:i]:
            raise StudyError(f"study.vary[{i}].key: {k!r} is varied twice")
        for j, other in enumerate(keys[:i]):
            if k.split("[")[0] == other.split("[")[0] and ("[" in k) != ("[" in other):
                raise StudyError(f"study.vary[{i}].key: {k!r} and {other!r} vary the same list")
    fixed_keys = dict(sets)
    for i, k in enumerate(keys):
        if k in fixed_keys:
            raise StudyError(f"study.vary[{i}].key: {k!r} is also fixed by set")
    keep, keep_dt = _keep(s)
    return Study(base=base, base_data=base_data(base, source.parent if source else None), design=design,
                 samples=samples, seed=seed, set=tuple(sets), vary=vary, keep=keep, keep_dt=keep_dt, source=source)


def _keep(s: dict) -> tuple[tuple[str, ...], float | None]:
    """``study.keep`` (distinct signal names) and ``study.keep_dt`` (> 0, only with ``keep``)."""
    keep = s.get("keep", [])
    if not (isinstance(keep, list) and all(isinstance(k, str) and k for k in keep)):
        raise StudyError(f"study.keep: must list the names of signals or states (\"y\", \"u\", \"x2\"...), got {_fmt(keep)}")
    for i, k in enumerate(keep):
        if k in keep[:i]:
            raise StudyError(f"study.keep: {k!r} is listed twice")
    keep_dt = s.get("keep_dt")
    if keep_dt is not None:
        if not keep:
            raise StudyError("study.keep_dt: only with study.keep (the signals to keep)")
        keep_dt = _number("study.keep_dt", keep_dt)
        if not keep_dt > 0:
            raise StudyError(f"study.keep_dt: must be > 0, got {_fmt(s['keep_dt'])}")
    return tuple(keep), keep_dt


def read_tables(path: Path, what: str) -> dict:
    """The tables of a study or tuning file; :class:`StudyError` in one line when unreadable."""
    try:
        return config.read_toml(path, what)
    except ValueError as exc:
        raise StudyError(str(exc)) from None


def read(path: str | Path, overrides: list[str] = ()) -> Study:
    """Read and check a study file."""
    path = Path(path)
    return from_dict(read_tables(path, "study file"), path.resolve(), overrides)


def quick(example: int, vary: list[str], overrides: list[str] = (), design: str = "grid", samples: int | None = None,
          seed: int = 0) -> Study:
    """The study of ``fuzzydob study --example N --vary KEY=V1,V2,...``: a grid of the listed values."""
    tables = []
    for item in vary:
        key, sep, text = item.partition("=")
        if not sep or not key.strip() or not text.strip():
            raise StudyError(f"--vary: expected KEY=V1,V2,..., got {item!r}")
        values = [config._parse_value(v.strip()) for v in _split(text)]
        tables.append({"key": key.strip(), "values": values})
    table: dict[str, Any] = {"base": f"example-{example}", "design": design, "seed": seed, "vary": tables}
    if samples is not None:
        table["samples"] = samples
    return from_dict({"study": table}, None, overrides)


def _split(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets (``[0.5, 1.0],[0.2, 0.0]``)."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += ch == "["
        depth -= ch == "]"
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    return [*parts, cur]


# --- the design ---------------------------------------------------------------------------


def _unit_cube(design: str, n: int, d: int, seed: int) -> np.ndarray:
    """``n`` points in ``[0, 1)^d``.  Sobol: the first ``n`` of a scrambled sequence of the next
    power of two (its balance holds for powers of two only; any ``n`` is accepted)."""
    rng = np.random.default_rng(seed)
    if d == 0:
        return np.zeros((n, 0))
    if design == "random":
        return rng.random((n, d))
    from scipy.stats import qmc  # here: importing scipy.stats takes about 2 s, and only these designs need it

    if design == "sobol":
        return qmc.Sobol(d, scramble=True, seed=rng).random_base2(max(0, math.ceil(math.log2(n))))[:n]
    return qmc.LatinHypercube(d, seed=rng).random(n)


def runs(study: Study, noise: bool) -> list[Run]:
    """Every run of the design, in design order; ``noise``: give each sample a noise seed."""
    drawn = [v for v in study.vary if not v.each]
    if study.design == "grid":
        rows = []
        for combo in itertools.product(*(v.grid() for v in study.vary)):
            rows.append(tuple(zip(study.keys, combo)))
        n_drawn = [len(v.grid()) for v in drawn]
        samples = []
        for combo_idx in itertools.product(*(range(len(v.grid())) for v in study.vary)):
            j = 0
            for v, i in zip(study.vary, combo_idx):
                if not v.each:
                    j = j * n_drawn[drawn.index(v)] + i
            samples.append(j)
    else:
        u = _unit_cube(study.design, study.samples, len(drawn), study.seed)
        columns = {v.key: v.draw(u[:, i]) for i, v in enumerate(drawn)}
        each = [v for v in study.vary if v.each]
        rows, samples = [], []
        for j in range(study.samples):
            for combo in itertools.product(*(v.grid() for v in each)):
                chosen = dict(zip((v.key for v in each), combo))
                rows.append(tuple((v.key, chosen[v.key] if v.each else columns[v.key][j]) for v in study.vary))
                samples.append(j)
    return [Run(index=i, sample=j, values=row, seed=noise_seed(study.seed, j) if noise else None)
            for i, (row, j) in enumerate(zip(rows, samples))]
