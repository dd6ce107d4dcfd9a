"""Runs that differ from a study's first run only in numbers, built by replacing those numbers.

A run is built as an experiment file is (:func:`fuzzydob.io.config.from_dict`): its tables are
copied, every key is checked and converted, every component built.  That costs about 0.7 ms, as
much as a third of an adaptive run of Example 1, and a study builds every run before the first one
starts.  Most studies vary numbers only: ``controller.c1``, ``initial.x0[0]``,
``plant.a[1]``, ``simulation.t_final``, the noise seed.  Such a run is the first run's loop with
those numbers replaced (``dataclasses.replace``), which runs every component's own checks on the
new values, the loop's (:class:`~fuzzydob.closed_loop.ClosedLoop`) and
:func:`~fuzzydob.simulate.check_consistency`, and leaves every other component the first run's
own object (so that its numbers and kernels are looked up, not computed again).

Which keys qualify: ``slot.field`` or ``slot.field[i]`` naming a number, or one element of a tuple
of numbers, of a component of the first run (``slot`` a slot of the loop, ``field`` the key of one of
its fields), ``initial.x0[i]``, ``initial.x0``, ``initial.W_hat0[i]`` and a number of ``simulation``.
A run with another key (``observer``, a nested table, a string), or a value that is not a finite
number, is built from its tables; so is a run whose replacement fails, whose message then comes from
the tables, as it would have.  The first replaced run of a study is also built from its tables and
the two must be equal (else the study builds every run from its tables).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import re
import weakref
from typing import Any

from ..io import config
from ..simulate import check_consistency
from .spec import Run, Study

log = logging.getLogger("fuzzydob")

_KEY = re.compile(r"^(\w+)\.(\w+)(?:\[(\d+)\])?$")
#: What a memo holds for a study, under its id (with a weak reference that checks it).
_MEMO_KEY = "variants of study"


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclasses.dataclass
class _Base:
    """A study's first run and where each of its keys lands: ``(top, field, index)``."""

    keys: tuple[str, ...]
    loop: Any
    settings: Any
    targets: dict[str, tuple[str, str, int | None]]
    checked: bool = False  # the first replaced run was compared with the one built from its tables
    on: bool = True


def _target(loop, settings, key: str) -> tuple[str, str, int | None] | None:
    """Where ``key`` lands in the first run, or ``None`` when it does not name a number there."""
    m = _KEY.match(key)
    if m is None:
        return None
    top, name, index = m[1], m[2], None if m[3] is None else int(m[3])
    if top == "initial":
        if name not in ("x0", "W_hat0"):
            return None
        obj, field = loop, name
    elif top == "simulation":
        obj, field = settings, name
    elif top in config.SLOTS:
        obj = getattr(loop, top)
        fields = {} if obj is None else {config._key(f): f.name for f in dataclasses.fields(obj) if f.init}
        if name not in fields:
            return None
        field = fields[name]
    else:
        return None
    current = getattr(obj, field, None)
    if index is None and name == "x0" and top == "initial":
        return top, field, None
    if index is None:
        return (top, field, None) if _number(current) else None
    if isinstance(current, tuple) and index < len(current) and all(_number(v) for v in current):
        return top, field, index
    return None


def _base(study: Study, memo: dict) -> _Base | None:
    entry = memo.get((_MEMO_KEY, id(study)))
    return entry[1] if entry is not None and entry[0]() is study else None


def remember(study: Study, run: Run, loop, settings, memo: dict) -> None:
    """Keep ``run``, built from its tables, as the study's first run if it is the first."""
    if _base(study, memo) is not None:
        return
    keys = tuple(k for k, _ in run.values)
    targets = {k: _target(loop, settings, k) for k in keys}
    on = len(set(keys)) == len(keys) and all(t is not None for t in targets.values())
    memo[(_MEMO_KEY, id(study))] = (weakref.ref(study), _Base(keys, loop, settings, targets, on=on))


def build(study: Study, run: Run, memo: dict, from_tables) -> tuple | None:
    """``(loop, settings)`` of ``run`` made from the study's first run, or ``None`` when it must
    be built from its tables (``from_tables(run)``, which the first replaced run is checked against)."""
    base = _base(study, memo)
    if base is None or not base.on or tuple(k for k, _ in run.values) != base.keys:
        return None
    if not all(_number(v) or (base.targets[k][1] == "x0" and base.targets[k][2] is None and isinstance(v, (list, tuple))
                              and all(_number(e) for e in v)) for k, v in run.values):
        return None
    try:
        loop, settings = _replaced(base, run)
    except (ValueError, TypeError, ArithmeticError):
        return None  # the tables give the run's own message
    if not base.checked:
        base.checked = True
        slow = from_tables(run)
        try:
            same = slow[0] == loop and slow[1] == settings
        except (ValueError, TypeError):  # a component whose fields do not compare
            same = False
        if not same:
            base.on = False
            log.debug("study: a run built by replacing numbers differs from the same run built from its tables; "
                      "every run is built from its tables")
            return slow
    return loop, settings


def _replaced(base: _Base, run: Run) -> tuple:
    changes: dict[str, dict[str, Any]] = {}
    for key, value in run.values:
        top, field, index = base.targets[key]
        slot = changes.setdefault(top, {})
        if index is not None:
            owner = base.loop if top == "initial" else base.settings if top == "simulation" else getattr(base.loop, top)
            current = list(slot.get(field, getattr(owner, field)))
            current[index] = value
            value = tuple(current)
        elif isinstance(value, list):
            value = tuple(value)
        slot[field] = value
    if run.seed is not None and base.loop.measurement is not None:
        changes.setdefault("measurement", {})["seed"] = run.seed
    parts = {top: dataclasses.replace(getattr(base.loop, top), **fields) for top, fields in changes.items()
             if top not in ("initial", "simulation")}
    loop = dataclasses.replace(base.loop, **parts, **changes.get("initial", {}))
    settings = dataclasses.replace(base.settings, **changes["simulation"]) if "simulation" in changes else base.settings
    check_consistency(loop, settings)
    return loop, settings
