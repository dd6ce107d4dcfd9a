"""The runs of a study: each is the single run of ``fuzzydob run`` with the study's overrides.

:func:`experiment` applies a run's values to the study's base (as ``--set`` does, plus ``observer``
by name and list elements ``key[i]``); :func:`build` checks and builds it with the memo of
:func:`fuzzydob.io.config.from_dict` (components whose table repeats are built once); and
:func:`execute` simulates a list of built runs and reduces each to the metrics of
``metrics.json`` (:func:`fuzzydob.metrics.metrics`), so that no trajectory outlives its run
(only the samples of ``study.keep``, when the study asks for them).
"""

from __future__ import annotations

import copy
import itertools
import json
import re
from typing import Any

import numpy as np

from .. import paper
from ..io import config
from ..metrics import metrics
from ..simulate import run as simulate_run
from ..simulate import run_metrics_batch
from ..system.dob import ALL_OBSERVERS as OBSERVERS
from . import variants
from .spec import Run, Study, StudyError

_INDEX = re.compile(r"^(.*)\[(\d+)\]$")
#: The key of a row that carries its kept signals (``study.keep``) back to the command.
KEPT = "_kept"


def _set(data: dict, key: str, value: Any) -> None:
    """``data[key] = value`` for a dotted key, ``key[i]`` setting one element of a list."""
    m = _INDEX.match(key)
    if m is None:
        try:
            config.set_value(data, key, list(value) if isinstance(value, tuple) else value)
        except ValueError as exc:
            raise StudyError(str(exc)) from None
        return
    path, i = m.group(1), int(m.group(2))
    node = data
    for part in path.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    if not isinstance(node, list):
        raise StudyError(f"{key}: {path} is not a list in the base experiment")
    if i >= len(node):
        raise StudyError(f"{key}: {path} has {len(node)} element(s), no element {i}")
    node[i] = value


def experiment(study: Study, run: Run) -> dict:
    """The experiment tables of ``run``: base, then ``set``, then the run's values and noise seed.

    Only the tables that a key changes are copied; the others are the base's own, shared by every
    run and never written (deep-copying the whole base cost 0.4 ms per run)."""
    data = dict(study.base_data)
    owned: set[str] = set()

    def own(key: str) -> None:
        top = re.split(r"[.\[]", key, maxsplit=1)[0]
        if top not in owned:
            if top in data:
                data[top] = copy.deepcopy(data[top])
            owned.add(top)

    for key, value in [*study.set, *run.values]:
        if key == "observer":
            data["observer"] = _observer(study, value)
            owned.add("observer")
        else:
            own(key)
            _set(data, key, value)
    if run.seed is not None and isinstance(data.get("measurement"), dict):
        own("measurement")
        data["measurement"]["seed"] = run.seed
    return data


def _observer(study: Study, name: Any) -> dict:
    """An observer by name: the paper's gains for an example; for an experiment file, the gain of
    its own observer carried over (the paper gives ``k0``, ``c2`` and ``L`` one value).  A table
    is the observer's table itself."""
    if isinstance(name, dict):
        return copy.deepcopy(name)
    if name not in OBSERVERS:
        raise StudyError(f"observer: must be one of {', '.join(OBSERVERS)}, got {name!r}")
    m = re.fullmatch(r"example-(\d+)", study.base)
    if m:
        return config.component_to_dict(paper.observer_for(int(m.group(1)), name))
    own = study.base_data.get("observer", {})
    keys = [cls.gain_key for cls in OBSERVERS.values() if cls.gain_key is not None]
    gain = next((own[k] for k in keys if isinstance(own, dict) and k in own), None)
    table: dict[str, Any] = {"type": name}
    if gain is not None and OBSERVERS[name].gain_key is not None:
        table[OBSERVERS[name].gain_key] = gain
    return table


def uses_noise(study: Study) -> bool:
    """Whether runs draw measurement noise whose seed the study gives (a measurement table whose
    seed neither ``set`` nor a vary fixes)."""
    keys = {k for k, _ in study.set} | set(study.keys)
    if "measurement.seed" in keys:
        return False
    data = copy.deepcopy(study.base_data)
    for key, value in study.set:
        if key != "observer":
            _set(data, key, value)
    return isinstance(data.get("measurement"), dict) or any(k.startswith("measurement.") for k in study.keys)


def _describe(run: Run) -> str:
    return ", ".join(f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v}" for k, v in run.values)


def build(study: Study, run: Run, memo: dict | None = None):
    """``(loop, settings)`` of ``run``, checked as an experiment file is; a :class:`StudyError`
    names the run, its values and the field.

    With a ``memo`` kept across the runs of a study, a run that differs from the first one only in
    numbers is that run with its numbers replaced (:mod:`.variants`): the same loop, built in a
    fifth of the time."""
    try:
        replaced = None if memo is None else variants.build(study, run, memo, lambda r: _from_tables(study, r, memo))
        loop, settings = replaced or _from_tables(study, run, memo)
        if memo is not None and replaced is None:
            variants.remember(study, run, loop, settings, memo)
        if study.keep:
            _check_keep(study, loop, settings)
        return loop, settings
    except StudyError as exc:
        raise StudyError(f"run {run.index} ({_describe(run)}): {exc}") from None
    except ValueError as exc:
        raise StudyError(f"run {run.index} ({_describe(run)}): {exc}") from None


def _from_tables(study: Study, run: Run, memo: dict | None):
    return config.from_dict(experiment(study, run), memo=memo)


def _check_keep(study: Study, loop, settings) -> None:
    names = ("y", *loop.state_names, *loop.signal_names)
    for name in study.keep:
        if name not in names:
            raise StudyError(f"study.keep: no signal {name!r}; the runs have {', '.join(names)}")
    if study.keep_dt is not None:
        k = study.keep_dt / settings.record_dt
        if not (k > 1 - 1e-9 and abs(k - round(k)) <= 1e-9 * k):
            raise StudyError(f"study.keep_dt: must be a whole multiple of the runs' record_dt = {settings.record_dt:g} s, "
                             f"got {study.keep_dt:g}")


def kept(study: Study, result) -> dict[str, np.ndarray]:
    """The signals of ``study.keep`` of a finished run, every ``keep_dt`` (default: every recorded row)."""
    stride = 1 if study.keep_dt is None else round(study.keep_dt / result.settings.record_dt)
    return {name: np.array(result[name][::stride], dtype=float) for name in study.keep}


def row(study: Study, run: Run, result) -> dict:
    """The table row of a finished run: ``run``, the varied keys, ``seed`` (with noise), its metrics."""
    out = _head(run)
    out.update(metrics(result))
    if study.reduce is not None:
        out.update(study.reduce(result))
    return out


def _head(run: Run) -> dict[str, Any]:
    """What a row says of its run: ``run``, the varied keys, ``seed`` (with noise)."""
    out: dict[str, Any] = {"run": run.index}
    for key, value in run.values:
        if isinstance(value, dict):  # an observer given as a table
            value = json.dumps(value, sort_keys=True)
        out[key] = list(value) if isinstance(value, tuple) else value
    if run.seed is not None:
        out["seed"] = run.seed
    return out


def execute(study: Study, built: list[tuple[Run, Any, Any]]) -> list[dict]:
    """Simulate each ``(run, loop, settings)`` (the compiled loop releases the GIL, so threads run
    side by side) and return their rows; a run that fails is a row with its status.

    Every run was checked when it was built (:func:`build`), and each is reduced to its row before
    the next one starts, so the runs of a call share one record (``scratch``).  Without kept
    signals or a ``reduce``, a row's metrics are :func:`fuzzydob.simulate.run_metrics`, the same
    numbers as :func:`fuzzydob.metrics.metrics` of the run's result, reduced by compiled code; runs
    in a row with the same settings go to compiled code in batches
    (:func:`fuzzydob.simulate.run_metrics_batch`, the same rows to the bit)."""
    rows, signals = [], []
    scratch: dict = {}
    if not study.keep and study.reduce is None:  # the metrics only: in batches, reduced by compiled code
        for settings, group in itertools.groupby(built, key=lambda item: item[2]):
            items = list(group)
            measures = run_metrics_batch([loop for _, loop, _ in items], settings, checked=True, scratch=scratch)
            rows.extend({**_head(r), **m} for (r, _, _), m in zip(items, measures))
    else:
        for r, loop, settings in built:
            result = simulate_run(loop, settings, checked=True, scratch=scratch)
            rows.append(row(study, r, result))
            signals.append(kept(study, result) if study.keep else None)
    rows = json.loads(json.dumps(rows))  # as a chunk file holds them: a resumed table equals a whole one
    if study.keep:  # taken out by the command, which writes them apart from the table
        for r, kept_signals in zip(rows, signals):
            r[KEPT] = kept_signals
    return rows
