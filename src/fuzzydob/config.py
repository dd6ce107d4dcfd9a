"""Fully resolved configurations as TOML: every component, every number, the settings.

``dump(loop, settings)`` writes what :func:`load` reads back into an identical loop, so that
``fuzzydob run --config DIR/config.toml`` reproduces a run exactly.  Each component is a table
with a ``type`` key naming its class (``type = "jump"``) and one key per dataclass field.
"""

from __future__ import annotations

import dataclasses
import difflib
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from . import __version__
from .closed_loop import ClosedLoop
from .controller import AdaptiveFuzzyController
from .differentiators import LevantDifferentiator
from .disturbances import DISTURBANCES, TrigTerm
from .filtered_error import FilteredError
from .fuzzy import FuzzyBasis
from .measurement import Measurement
from .observers import OBSERVERS
from .plants import PLANTS
from .references import SinusoidReference
from .simulate import Settings

#: Which component classes may appear in each slot of a loop, by their ``type``.
SLOTS: dict[str, dict[str, type]] = {
    "plant": PLANTS,
    "disturbance": DISTURBANCES,
    "observer": OBSERVERS,
    "controller": {AdaptiveFuzzyController.kind: AdaptiveFuzzyController},
    "filtered_error": {FilteredError.kind: FilteredError},
    "reference": {SinusoidReference.kind: SinusoidReference},
    "basis": {FuzzyBasis.kind: FuzzyBasis},
    "measurement": {Measurement.kind: Measurement},
}
_NESTED = {TrigTerm.kind: TrigTerm, LevantDifferentiator.kind: LevantDifferentiator}


def _encode(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return component_to_dict(value)
    if isinstance(value, (tuple, list)):
        return [_encode(v) for v in value]
    return value


def component_to_dict(obj) -> dict[str, Any]:
    """``{"type": kind, field: value, ...}`` for a component dataclass (``None`` fields omitted)."""
    out: dict[str, Any] = {"type": obj.kind}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is not None:
            out[f.name] = _encode(value)
    return out


def _check_keys(path: str, given, allowed) -> None:
    for key in given:
        if key not in allowed:
            close = difflib.get_close_matches(key, list(allowed), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else f"; allowed: {', '.join(sorted(allowed))}"
            raise ValueError(f"{path}: unknown key {key!r}{hint}")


def _decode(path: str, value: Any) -> Any:
    if isinstance(value, dict):
        kind = value.get("type")
        if kind not in _NESTED:
            raise ValueError(f"{path}.type: must be one of {', '.join(_NESTED)}, got {kind!r}")
        return component_from_dict(path, value, _NESTED)
    if isinstance(value, list):
        return tuple(_decode(f"{path}[{i}]", v) for i, v in enumerate(value))
    return value


def component_from_dict(path: str, table: dict[str, Any], classes: dict[str, type]):
    """Build the component that ``table`` describes; ``path`` names it in error messages."""
    if not isinstance(table, dict):
        raise ValueError(f"{path}: must be a table, got {table!r}")
    kind = table.get("type")
    if kind not in classes:
        raise ValueError(f"{path}.type: must be one of {', '.join(classes)}, got {kind!r}")
    cls = classes[kind]
    fields = {f.name for f in dataclasses.fields(cls)}
    _check_keys(path, [k for k in table if k != "type"], fields)
    kwargs = {k: _decode(f"{path}.{k}", v) for k, v in table.items() if k != "type"}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{path}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def to_dict(loop: ClosedLoop, settings: Settings, meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """The whole experiment as plain data."""
    tables = {slot: component_to_dict(getattr(loop, slot)) for slot in SLOTS if getattr(loop, slot) is not None}
    initial = {"x0": list(loop.x0)}
    if loop.W_hat0 is not None:
        initial["W_hat0"] = list(loop.W_hat0)
    sim = {k: v for k, v in component_to_dict(settings).items() if k != "type"}
    return {"fuzzydob": {"version": __version__, **(meta or {})}, "simulation": sim, "initial": initial, **tables}


def from_dict(data: dict[str, Any]) -> tuple[ClosedLoop, Settings]:
    """Inverse of :func:`to_dict`, checking every key."""
    _check_keys("config", data, {"fuzzydob", "simulation", "initial", *SLOTS})
    missing = [slot for slot in ("plant", "disturbance", "observer", "controller", "filtered_error") if slot not in data]
    if missing:
        raise ValueError(f"config: missing table(s) {', '.join(missing)}")
    sim = dict(data.get("simulation", {}))
    _check_keys("simulation", sim, {f.name for f in dataclasses.fields(Settings)})
    try:
        settings = Settings(**sim)
    except ValueError as exc:
        raise ValueError(str(exc)) from None
    initial = dict(data.get("initial", {}))
    _check_keys("initial", initial, {"x0", "W_hat0"})
    if "x0" not in initial:
        raise ValueError("initial.x0: missing")
    parts = {slot: component_from_dict(slot, data[slot], SLOTS[slot]) for slot in SLOTS if slot in data}
    W0 = initial.get("W_hat0")
    loop = ClosedLoop(x0=tuple(initial["x0"]), W_hat0=None if W0 is None else tuple(W0), **parts)
    return loop, settings


def dumps(loop: ClosedLoop, settings: Settings, meta: dict[str, Any] | None = None) -> str:
    return tomli_w.dumps(to_dict(loop, settings, meta))


def dump(path: str | Path, loop: ClosedLoop, settings: Settings, meta: dict[str, Any] | None = None) -> None:
    Path(path).write_text(dumps(loop, settings, meta))


def load(path: str | Path) -> tuple[ClosedLoop, Settings]:
    """Read a configuration written by :func:`dump` (or by hand in the same form)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"--config: no such file {str(path)!r}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--config: {path} is not valid TOML ({exc})") from None
    return from_dict(data)
