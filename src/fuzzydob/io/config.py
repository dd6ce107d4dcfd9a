"""Experiment files (TOML): every component, every number, the settings.

An experiment file describes a whole run: one table per slot of the closed loop (``plant``,
``disturbance``, ``observer``, ``controller``, ``filtered_error``, ``reference``, ``basis``,
optionally ``measurement``, ``state_observer`` and ``actuator``), ``[initial]`` and ``[simulation]``.  Each component table has a
``type`` key naming its class (``type = "jump"``, ``type = "expression"``) and one key per field
(see ``docs/experiments.md``).  ``dump(loop, settings)`` writes what :func:`load` reads back into
an identical loop, so ``fuzzydob run --config DIR/config.toml`` reproduces a run exactly.

Everything is checked before anything runs; a message names the field's path, the value and
what is allowed: ``controller.c1: must be > 0, got -1``.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

import tomli_w

from .._version import __version__
from ..closed_loop import ClosedLoop
from ..system.actuator import Actuator
from ..system.base import WHEN_SET
from ..system.controller import AdaptiveFuzzyController
from ..system.differentiators import LevantDifferentiator
from ..system.disturbances import DISTURBANCES, TrigTerm
from ..authoring.expressions import ExpressionDisturbance, ExpressionPlant, ExpressionReference
from ..authoring.functions import FunctionDisturbance, FunctionPlant
from ..system.filtered_error import FilteredError
from ..system.fuzzy import FuzzyBasis
from ..system.sensing.high_gain import HighGainObserver
from ..system.sensing.sampled import Measurement
from ..system.dob import ALL_OBSERVERS
from ..system.plants import PLANTS
from ..system.references import SinusoidReference
from ..simulate import Settings, check_consistency

#: Which component classes may appear in each slot of a loop, by their ``type``.
SLOTS: dict[str, dict[str, type]] = {
    "plant": {**PLANTS, ExpressionPlant.kind: ExpressionPlant, FunctionPlant.kind: FunctionPlant},
    "disturbance": {**DISTURBANCES, ExpressionDisturbance.kind: ExpressionDisturbance, FunctionDisturbance.kind: FunctionDisturbance},
    "observer": ALL_OBSERVERS,
    "controller": {AdaptiveFuzzyController.kind: AdaptiveFuzzyController},
    "filtered_error": {FilteredError.kind: FilteredError},
    "reference": {SinusoidReference.kind: SinusoidReference, ExpressionReference.kind: ExpressionReference},
    "basis": {FuzzyBasis.kind: FuzzyBasis},
    "measurement": {Measurement.kind: Measurement},
    "state_observer": {HighGainObserver.kind: HighGainObserver},
    "actuator": {Actuator.kind: Actuator},
}
REQUIRED = ("plant", "disturbance", "observer", "controller", "filtered_error")
_NESTED = {TrigTerm.kind: TrigTerm, LevantDifferentiator.kind: LevantDifferentiator}


def _key(f: dataclasses.Field) -> str:
    """A field's key in a file (``f`` for ``ExpressionPlant.f_expr``...)."""
    return f.metadata.get("key", f.name)


# --- writing ------------------------------------------------------------------------------


def _encode(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return component_to_dict(value)
    if isinstance(value, (tuple, list)):
        return [_encode(v) for v in value]
    if isinstance(value, dict):
        return {k: _encode(v) for k, v in value.items()}
    if callable(value):  # a Python function: recorded by name, for the reader (not loadable)
        return f"{getattr(value, '__module__', '?')}:{getattr(value, '__qualname__', repr(value))}"
    return value


def component_to_dict(obj) -> dict[str, Any]:
    """``{"type": kind, key: value, ...}`` for a component dataclass (``None`` fields omitted, and
    fields marked :data:`WHEN_SET` at their default)."""
    out: dict[str, Any] = {"type": obj.kind}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None or (f.metadata.get("written") == WHEN_SET["written"] and value == f.default):
            continue
        out[_key(f)] = _encode(value)
    return out


def to_dict(loop: ClosedLoop, settings: Settings, meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """The whole experiment as plain data."""
    tables = {slot: component_to_dict(getattr(loop, slot)) for slot in SLOTS if getattr(loop, slot) is not None}
    initial = {"x0": list(loop.x0)}
    if loop.W_hat0 is not None:
        initial["W_hat0"] = list(loop.W_hat0)
    sim = {k: v for k, v in component_to_dict(settings).items() if k != "type"}
    return {"fuzzydob": {"version": __version__, **(meta or {})}, "simulation": sim, "initial": initial, **tables}


def dumps(loop: ClosedLoop, settings: Settings, meta: dict[str, Any] | None = None) -> str:
    return tomli_w.dumps(to_dict(loop, settings, meta))


def dump(path: str | Path, loop: ClosedLoop, settings: Settings, meta: dict[str, Any] | None = None) -> None:
    Path(path).write_text(dumps(loop, settings, meta), encoding="utf-8")


# --- reading ------------------------------------------------------------------------------


def _check_keys(path: str, given, allowed) -> None:
    for key in given:
        if key not in allowed:
            close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.5)
            hint = f" (did you mean {close[0]!r}?)" if close else f"; allowed: {', '.join(sorted(allowed))}"
            raise ValueError(f"{path}: unknown key {key!r}{hint}")


def _fmt(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value).replace("True", "true").replace("False", "false")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_finite(v) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer beyond the float range
        return False


def _convert(path: str, value: Any, hint: Any) -> Any:
    """Check ``value`` against the field's annotation and convert lists to tuples."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _convert(path, value, option)
            except ValueError as exc:
                errors.append(exc)
        # the option that got furthest into the value (its message names an item: noise_std[1])
        raise max(errors, key=lambda exc: len(str(exc).partition(": ")[0]))
    if hint is float:
        if not _is_number(value):
            raise ValueError(f"{path}: must be a number, got {_fmt(value)}")
        if not _is_finite(value):  # TOML's inf and nan, or an integer beyond the float range
            raise ValueError(f"{path}: must be a finite number, got {_fmt(value)}")
        return value
    if hint is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f"{path}: must be an integer, got {_fmt(value)}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{path}: must be a string, got {_fmt(value)}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{path}: must be true or false, got {_fmt(value)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{path}: must be a list, got {_fmt(value)}")
        args = typing.get_args(hint)
        inner = args[0] if args else Any
        return tuple(_convert(f"{path}[{i}]", v, inner) for i, v in enumerate(value))
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise ValueError(f"{path}: must be a table, got {_fmt(value)}")
        return dict(value)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return component_from_dict(path, value, {hint.kind: hint})
    return value


_PREFIX = re.compile(r"^[A-Za-z_]+(?=[.:\[])")


def _located(path: str, exc: Exception) -> ValueError:
    """The component's own message with its leading ``slot`` replaced by the field's path."""
    msg = str(exc)
    if msg.startswith(path):
        return ValueError(msg)
    return ValueError(_PREFIX.sub(path, msg, count=1) if _PREFIX.match(msg) else f"{path}: {msg}")


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """The evaluated annotations of a component class (evaluating them costs more than building it)."""
    return typing.get_type_hints(cls)


def _class_of(slot: str, table: dict) -> type | None:
    """The class that ``table`` names in ``slot`` by its ``type``, if it names one."""
    kind = table.get("type")
    return SLOTS[slot].get(kind) if isinstance(kind, str) else None


def component_from_dict(path: str, table: Any, classes: dict[str, type]):
    """Build the component that ``table`` describes; ``path`` names it in error messages.

    ``type`` may be left out where only one class fits the slot.
    """
    if not isinstance(table, dict):
        raise ValueError(f"{path}: must be a table, got {_fmt(table)}")
    kind = table.get("type", next(iter(classes)) if len(classes) == 1 else None)
    if not isinstance(kind, str) or kind not in classes:  # a list or a table is no type (nor hashable)
        raise ValueError(f"{path}.type: must be one of {', '.join(classes)}, got {_fmt(kind)}")
    cls = classes[kind]
    if kind == "python":
        raise ValueError(f"{path}: type 'python' names Python functions; a file cannot load them: build it in Python")
    fields = {_key(f): f for f in dataclasses.fields(cls)}
    _check_keys(path, [k for k in table if k != "type"], fields)
    hints = _type_hints(cls)
    kwargs = {}
    for key, value in table.items():
        if key == "type":
            continue
        f = fields[key]
        kwargs[f.name] = _convert(f"{path}.{key}", value, hints[f.name])
    missing = [k for k, f in fields.items() if f.name not in kwargs and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ValueError(f"{path}: missing key(s) {', '.join(missing)}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise _located(path, exc) from None
    except OverflowError as exc:  # e.g. t_final / dt beyond the integers
        raise ValueError(f"{path}: a value is out of range ({exc})") from None


def _located_call(path: str, build):
    try:
        return build()
    except ValueError as exc:
        raise _located(path, exc) from None


def _memo_key(slot: str, table: Any, n: int) -> str:
    return repr((slot, n, table))


def from_dict(data: dict[str, Any], memo: dict | None = None) -> tuple[ClosedLoop, Settings]:
    """Inverse of :func:`to_dict`, checking every key and value and :func:`check_consistency`.

    ``memo``: a dict kept across calls, in which a component whose table repeats is built once
    (components are frozen, so loops may share them; a study builds thousands of loops that
    differ in one field)."""
    _check_keys("config", data, {"fuzzydob", "simulation", "initial", *SLOTS})
    missing = [slot for slot in REQUIRED if slot not in data]
    if missing:
        raise ValueError(f"config: missing table(s) {', '.join(missing)}")
    sim = data.get("simulation", {})
    settings = component_from_dict("simulation", sim, {Settings.kind: Settings})
    initial = data.get("initial", {})
    if not isinstance(initial, dict):
        raise ValueError(f"initial: must be a table, got {_fmt(initial)}")
    _check_keys("initial", initial, {"x0", "W_hat0"})
    if "x0" not in initial:
        raise ValueError("initial.x0: missing (the initial plant state, one number per state)")
    x0 = _convert("initial.x0", initial["x0"], tuple[float, ...])
    W0 = _convert("initial.W_hat0", initial.get("W_hat0"), tuple[float, ...] | None)
    plant_n = data["plant"].get("n") if isinstance(data["plant"], dict) else None
    if isinstance(plant_n, int) and not isinstance(plant_n, bool) and plant_n >= 1 and plant_n != len(x0):
        # before building the plant: its size comes from n
        raise ValueError(f"initial.x0: the plant has n = {plant_n} states, got {len(x0)} initial values {tuple(map(float, x0))}")
    parts = {}
    for slot in SLOTS:
        if slot not in data:
            continue
        table = data[slot]
        n = getattr(parts.get("plant"), "n", len(x0))
        if isinstance(table, dict) and "n" not in table and getattr(_class_of(slot, table), "n_from_plant", False):
            table = {**table, "n": n}  # the component's n_from_plant: its n is the plant's order
        if slot == "filtered_error" and isinstance(table, dict) and "q" in table:
            # the binomial form of (4), (d/dt + q)^(n-1) e_1: written back resolved, as lambdas
            if "lambdas" in table:
                raise ValueError("filtered_error: give either lambdas or q (binomial lambdas of (4)), not both")
            _check_keys("filtered_error", table, {"type", "q"})
            q = _convert("filtered_error.q", table["q"], float)
            parts[slot] = _located_call("filtered_error", lambda: FilteredError.from_q(q, n))
            continue
        if memo is None:
            parts[slot] = component_from_dict(slot, table, SLOTS[slot])
        else:
            key = _memo_key(slot, table, n)
            if key not in memo:
                memo[key] = component_from_dict(slot, table, SLOTS[slot])
            parts[slot] = memo[key]
    try:
        loop = ClosedLoop(x0=x0, W_hat0=W0, **parts)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(f"initial.{msg}" if msg.startswith(("x0", "W_hat0")) else msg) from None
    check_consistency(loop, settings)
    return loop, settings


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string (e.g. observer.type=set-invariance)


def set_value(data: dict[str, Any], key: str, value: Any, where: str | None = None) -> None:
    """``data[key] = value`` for a dotted ``key``, creating missing tables; ``where`` names the
    setting in a message (default ``key``)."""
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ValueError(f"{where or key}: {'.'.join(parts[: i + 1])} is not a table")
        node = child
    node[parts[-1]] = value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """``--set key=value``: dotted keys into the file's tables, values in TOML syntax (a bare
    word is a string).  Missing tables are created; the result is checked like a file."""
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ValueError(f"--set: expected key=value with a dotted key, got {item!r}")
        set_value(data, key, _parse_value(text.strip()), f"--set {item}")
    return data


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """The tables of a TOML file; ``ValueError`` in one line starting with ``what`` (the option
    or the kind of file) when it cannot be read."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{what}: no such file {str(path)!r}") from None
    except IsADirectoryError:
        raise ValueError(f"{what}: {str(path)!r} is a folder, not a file") from None
    except OSError as exc:
        raise ValueError(f"{what}: cannot read {str(path)!r} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{what}: {path} is not a UTF-8 text file (byte 0x{exc.object[exc.start]:02x} at position {exc.start})"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{what}: {path} is not valid TOML ({exc})") from None


def read(path: str | Path) -> dict[str, Any]:
    """The raw tables of an experiment file."""
    return read_toml(path, "--config")


def load(path: str | Path, overrides: list[str] = ()) -> tuple[ClosedLoop, Settings]:
    """Read, override and check an experiment file."""
    return from_dict(apply_overrides(read(path), list(overrides)))
