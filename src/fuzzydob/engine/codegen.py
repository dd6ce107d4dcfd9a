"""Turn a :class:`~fuzzydob.closed_loop.ClosedLoop` into compiled modules.

Each component returns its numba kernels by role (``component.kernels()``: the function objects
themselves, defined beside their numpy twins, or :class:`~fuzzydob.system.base.Sized` ones that
are compiled for the component's sizes) and packs its numbers into a float array
(``component.params()``).  The *structure* of a loop is its kernels (with their shapes), the sizes
of the state's blocks (:data:`fuzzydob.layout.BLOCKS`) and whether the controller is sampled-data.  For each
structure this module renders two small modules into the kernel cache (:mod:`.cache`):

* the right-hand side, from ``_rhs_template.py``: the imports of the kernels, the constants of
  :mod:`fuzzydob.layout`, and ``evaluate`` (and ``evaluate_held``), ``branch_at``, ``guards``,
  ``regime_of``, ``phi_sample``, ``discrete_update``, with the kernels' source pasted into them
  where they call them (:mod:`.inline`) and the structure's constants folded (:mod:`.specialise`);
* the structure's entries into the solvers (``solvers/_entries_template.py``; the solvers themselves
  are compiled once, :func:`solvers`) and the controller's step (``solvers/_step_template.py``),
  each importing that right-hand side.

Both are named by a hash of their source (the right-hand side's before the kernels are pasted
in) and of every source file of the package (:func:`.cache.package_fingerprint`), so that an
edited kernel never runs stale machine code.
Because they are real files, numba's ``cache=True`` stores the machine code beside them: a second
process, or a sweep over gains, initial conditions, horizons and steps, loads it instead of
compiling.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import inspect
import re
import sys
import threading
import weakref
from importlib import resources
from pathlib import Path
from types import ModuleType

import numpy as np

from .. import layout
from .._version import __version__
from ..system.actuator import Actuator, no_actuator_kernels
from ..system.base import Sized
from ..system.sensing.base import AbstractSensor, AbstractStateObserver, no_state_observer_kernels
from . import cache, inline, specialise


#: The kernels a loop needs, by role, and the slot of the loop that provides each.
ROLES = {
    "plant_f": "plant",
    "plant_g": "plant",
    "plant_guards": "plant",
    "plant_f_held": "plant",
    "plant_g_held": "plant",
    "dist_eta_dot": "disturbance",
    "dist_d": "disturbance",
    "dist_D": "disturbance",
    "dist_phi": "disturbance",
    "dist_phi_dot": "disturbance",
    "dist_branch": "disturbance",
    "dist_guards": "disturbance",
    "dist_regime": "disturbance",
    "dist_d_held": "disturbance",
    "dist_phi_held": "disturbance",
    "dist_phi_dot_held": "disturbance",
    "dist_eta_dot_held": "disturbance",
    "reference": "reference",
    "reference_guards": "reference",
    "reference_held": "reference",
    "basis": "basis",
    "filtered_error": "filtered_error",
    "control": "controller",
    "adaptation": "controller",
    "aux_dot": "controller",
    "aux_error": "controller",
    "obs_gain": "observer",
    "obs_d_hat": "observer",
    "obs_z_dot": "observer",
    "obs_k_dot": "observer",
    "obs_update": "observer",
    "obs_seen": "observer",
    "so_seen": "state_observer",
    "so_dot": "state_observer",
    "so_guards": "state_observer",
    "so_seen_held": "state_observer",
    "act_apply": "actuator",
    "act_rate": "actuator",
    "act_observed": "actuator",
    "act_inverse": "actuator",
    "act_dead_zone": "actuator",
    "act_guards": "actuator",
    "act_apply_held": "actuator",
    "act_rate_held": "actuator",
}
_SLOTS = tuple(dict.fromkeys(ROLES.values()))


def structure(loop) -> dict:
    """The kernel of each role: with the block sizes, what compilation depends on."""
    kernels: dict = {}
    for slot in _SLOTS:
        kernels.update(_kernels_of(getattr(loop, slot), slot, loop.n))
    missing = [r for r in ROLES if r not in kernels]
    if missing:
        raise ValueError(f"loop: components provide no kernel for {', '.join(missing)}")
    return {r: kernels[r] for r in ROLES}


def _kernels_of(component, slot: str, n: int) -> dict:
    """The kernels that ``component`` gives the roles of ``slot`` (once per component object)."""
    if component is None:  # the optional slots
        return no_actuator_kernels() if slot == "actuator" else no_state_observer_kernels()

    def compute():
        kernels = {}
        if slot in ("observer", "disturbance", "plant", "reference", "state_observer", "controller"):
            kernels.update(component.default_kernels())
        # the reference is asked for the derivatives the loop reads, up to y_d^(n)
        kernels.update(component.kernels_up_to(n) if slot == "reference" else component.kernels())
        return kernels
    return _OF_COMPONENT.get((component,), compute, f"kernels of {slot}, n = {n}")


def _import_line(role: str, kernel) -> str:
    """``from module import name as role`` (a sized kernel: ``as _role_sized``, see :func:`_sized_role`)."""
    sized = isinstance(kernel, Sized)
    dispatcher = kernel.kernel if sized else kernel
    fn = getattr(dispatcher, "py_func", None)
    module, name = getattr(fn, "__module__", None), getattr(fn, "__name__", None)
    if fn is None or getattr(sys.modules.get(module), name, None) is not dispatcher:
        raise ValueError(f"{role}: the kernel {kernel!r} must be a numba function importable as module.name")
    if sized and list(inspect.signature(fn).parameters)[-1:] != ["shape"]:
        raise ValueError(f"{role}: a sized kernel's last parameter must be `shape`, got {name}")
    return f"from {module} import {name} as {f'_{role}_sized' if sized else role}"


def _sized_role(role: str, sized: Sized) -> str:
    """The role's function for a sized kernel: it calls the kernel with its shape, a constant."""
    args = ", ".join(list(inspect.signature(sized.kernel.py_func).parameters)[:-1])
    return f'\n\n@njit(_nrt=False, inline="always")\ndef {role}({args}):\n    return _{role}_sized({args}, {sized.shape!r})\n'


@functools.cache
def _template(*parts: str) -> str:
    return resources.files("fuzzydob.engine").joinpath(*parts).read_text()


def _header(what: str, template: str, loop) -> str:
    kinds = ", ".join(f"{slot}={getattr(loop, slot).kind}" for slot in _SLOTS if getattr(loop, slot) is not None)
    sizes = ", ".join(f"{b}={n}" for b, n in loop.sizes.items())
    sampled = "sampled-data" if loop.measurement is not None else "continuous"
    return (f"# {what}, generated by fuzzydob {__version__} from fuzzydob/engine/{template}; do not edit.\n"
            f"# Structure: {kinds}; sizes {sizes}; {sampled}.\n")


#: The structure constants of the generated code beyond the blocks' (:func:`.layout.constants`), in
#: the order they are written: each component's own (its ``structure_flags``; an absent optional
#: component's ``absent_flags``) and, in :data:`DERIVED`, the assembly's.
FLAGS = ("PLANT", "MEASURED", "DISCRETE", "N_GUARD_D", "N_GUARD_P", "N_GUARD_R", "N_GUARD_S", "N_GUARD_A", "G_S", "G_A",
         "N_GUARD", "HELD_RATES", "STATE_GAIN", "STATE_OBSERVER", "OBS_ESTIMATE", "READS_OUTPUT", "FUZZY", "ESTIMATED",
         "ACTUATED", "DZ_INVERSE")
#: The flags the assembly computes: the plant's side on or off (the C controller's), the guards'
#: offsets and count, and whether the controller sees an estimate (a state observer's or the ESO's).
DERIVED = ("PLANT", "G_S", "G_A", "N_GUARD", "ESTIMATED")


def _flags(loop, plant: bool) -> dict:
    """The values of :data:`FLAGS` for ``loop``: what its components declare, then :data:`DERIVED`."""
    own: dict = {}
    optional = ((loop.measurement, AbstractSensor), (loop.state_observer, AbstractStateObserver), (loop.actuator, Actuator))
    parts = [c.structure_flags(loop.n) for c in (loop.plant, loop.disturbance, loop.reference, loop.controller, loop.observer)]
    parts += [kind.absent_flags() if c is None else c.structure_flags(loop.n) for c, kind in optional]
    for part in parts:
        twice = (own.keys() | set(DERIVED)) & part.keys()
        if twice:
            raise TypeError(f"structure flags declared twice: {sorted(twice)}")
        own.update(part)
    own.update({"PLANT": plant, "G_S": own["N_GUARD_D"] + own["N_GUARD_P"] + own["N_GUARD_R"],
                "G_A": loop.n_guards - own["N_GUARD_A"], "N_GUARD": loop.n_guards,
                "ESTIMATED": own["STATE_OBSERVER"] or own["OBS_ESTIMATE"]})
    if set(own) != set(FLAGS):
        raise TypeError(f"structure flags: expected {sorted(FLAGS)}, the components declare {sorted(set(own) - set(DERIVED))}")
    return own


def flags(loop) -> dict:
    """The structure flags of ``loop`` (:data:`FLAGS`), its plant's side on."""
    return _flags(loop, True)


def _constants(loop, plant: bool = True) -> str:
    flags = _flags(loop, plant)
    return "\n".join([_block_constants(tuple(loop.sizes.items()), loop.actuator is not None),
                      *(f"{name} = {flags[name]}" for name in FLAGS)])


@functools.lru_cache(maxsize=256)
def _block_constants(sizes: tuple, actuated: bool) -> str:
    return layout.constants(dict(sizes), actuated)


def named(prefix: str, source: str) -> str:
    h = hashlib.sha256(source.encode())
    h.update(cache.package_fingerprint().encode())
    return f"fuzzydob_{prefix}_{h.hexdigest()[:16]}"


class _PerObjects:
    """Values computed once per combination of objects (frozen components), held while they
    live: looked up by the objects' ids and checked against weak references to them (an id is
    reused once its object is gone); entries whose objects are gone are dropped when the table
    has doubled.  Safe under threads: a race computes a value twice, never a wrong one."""

    def __init__(self):
        self._table: dict[tuple, tuple] = {}
        self._prune_at = 1024

    def get(self, objects: tuple, compute, tag: str = ""):
        """The value for ``objects`` (and ``tag``, which names one of several values of theirs)."""
        ids = (tag, *map(id, objects))
        hit = self._table.get(ids)
        if hit is not None and all((ref is None) if obj is None else (ref is not None and ref() is obj)
                                   for ref, obj in zip(hit[0], objects)):
            return hit[1]
        value = compute()
        if len(self._table) >= self._prune_at:
            for stale, (refs, _) in list(self._table.items()):
                if any(ref is not None and ref() is None for ref in refs):
                    self._table.pop(stale, None)
            self._prune_at = max(1024, 2 * len(self._table))
        try:
            refs = tuple(None if obj is None else weakref.ref(obj) for obj in objects)
        except TypeError:  # an object without weak references (a class with __slots__): not kept
            return value
        self._table[ids] = (refs, value)
        return value


_KEYS = _PerObjects()  # a loop's components -> its structure key
_OF_COMPONENT = _PerObjects()  # a component -> its kernels


def structure_key(loop) -> tuple:
    """What decides the compiled code of ``loop`` (loops with equal keys share it): hashable, per process.

    It depends on the components alone (not on ``x0`` or ``W_hat0``), which are frozen: it is
    computed once per combination of component objects, so that the thousands of loops of a
    study that share their components, or differ in one component only, do not compute it
    again for each (it costs a tenth of a millisecond)."""
    return _KEYS.get(tuple(getattr(loop, slot) for slot in _COMPONENTS),
                     lambda: (tuple(structure(loop).values()), _constants(loop)))  # the constants: sizes and flags


#: Every component of a loop (its fields but the initial values): the slots with kernels, and
#: the measurement, which has none but decides the constants (``MEASURED``).
_COMPONENTS = (*_SLOTS, "measurement")


_LOADED: dict[tuple, ModuleType] = {}  # per process: (structure, what) -> module
_LOCK = threading.RLock()  # threads of one process (a study's) never import one module twice at once


def load(loop, plant: bool = True) -> ModuleType:
    """The compiled right-hand side (``evaluate``, ``evaluate_held``, ``branch_at``, ``guards``, ...) of ``loop``.

    ``plant=False``: its controller's side alone (``PLANT = False`` folded: no plant derivative,
    disturbance, plant gain or the plant's signals), the source the C controller is printed
    from; the engine never compiles it."""
    key = (structure_key(loop), "rhs" if plant else "rhs-controller")
    loaded = _LOADED.get(key)  # without the lock: another thread may be compiling another structure
    if loaded is not None:
        return loaded
    with _LOCK:
        return _LOADED[key] if key in _LOADED else _load_rhs(key, loop, plant)


#: The functions of the right-hand side whose kernel calls are pasted in as source (:mod:`.inline`).
_INLINED_INTO = ("evaluate", "branch_at", "guards", "actuator_guards", "regime_of", "phi_sample", "discrete_update")


def _callees(kernels: dict) -> dict:
    """The roles that :func:`.inline.expand` may paste in: those numba would inline."""
    out = {}
    for role, k in kernels.items():
        kernel, shape = (k.kernel, k.shape) if isinstance(k, Sized) else (k, None)
        if inline.inlinable(kernel) is not None:
            out[role] = inline.Callee(kernel, shape)
    return out


def _pasted_and_folded(source: str, kernels: dict) -> str:
    """The right-hand side with the kernels pasted in (:mod:`.inline`) and the structure's
    constants folded (:mod:`.specialise`), in two variants of ``evaluate``: for ``mode = None``
    (``evaluate``, printed as the exported C) and for the guards' signs (``evaluate_held``, what
    the solvers, the controller's step and ``evaluate_at`` run); each has none of the other's
    branches."""
    source = inline.expand(source, _INLINED_INTO, _callees(kernels))
    source = specialise.variant(source, "evaluate", "evaluate_held", {"mode": "not None"})
    return specialise.fold(source, _INLINED_INTO, known={"evaluate": {"mode": None}})


@functools.cache
def expanded_template() -> str:
    """``_rhs_template.py`` with its UNPACK markers written out (the parameters' slices each names)."""
    return re.sub(r"(?m)^( +)# @@UNPACK ?([\w ]*)@@$",  # the marker names the slices read there (none: all)
                  lambda m: m[1] + layout.unpack_params(indent=m[1], names=tuple(m[2].split()) or None),
                  _template("_rhs_template.py"))


def _rhs_source(loop, plant: bool = True) -> str:
    """The right-hand side's source before the kernels are pasted in, which names its module."""
    kernels = structure(loop)
    imports = "\n".join(_import_line(r, k) for r, k in kernels.items())
    sized = "".join(_sized_role(r, k) for r, k in kernels.items() if isinstance(k, Sized))
    return _header("The right-hand side of a closed loop", "_rhs_template.py", loop) + expanded_template().replace(
        "# @@STRUCTURE@@", f"{imports}\n{sized}\n{_constants(loop, plant)}")


def _load_rhs(key, loop, plant: bool = True) -> ModuleType:
    source = _rhs_source(loop, plant)
    # named by the source before the kernels are pasted in: the pasting follows from it, from the
    # package (in the name, engine/inline.py too) and from the kernels' modules (the expression
    # and function ones are named by their content), so a later process need not paste again
    kernels = structure(loop)
    _LOADED[key] = cache.write_and_import(named("rhs", source), lambda: _pasted_and_folded(source, kernels))
    return _LOADED[key]


def load_solver(loop, family: str) -> ModuleType:
    """The compiled module of ``family`` (its template: ``solvers/_<family>_template.py``) for
    ``loop``'s structure: ``"entries"``, what the solvers (:func:`solvers`) call, or ``"step"``,
    the controller's step (:mod:`fuzzydob.discrete`); it imports the structure's right-hand side."""
    key = (structure_key(loop), family)
    loaded = _LOADED.get(key)  # a module is put there whole, once: a loaded one needs no lock
    if loaded is not None:
        return loaded
    with _LOCK:
        return _LOADED[key] if key in _LOADED else _load_solver(key, loop, family)


def _solver_source(loop, family: str, rhs_name: str) -> str:
    """The source of the structure's module of ``family``, which imports its right-hand side ``rhs_name``."""
    template = f"_{family}_template.py"
    line = (f"from {rhs_name} import actuator_guards, branch_at, discrete_update, evaluate, evaluate_held, guards, "
            "phi_sample, regime_of, wk_size"
            f"\n\n{_constants(loop)}")
    what = "entries into the solvers" if family == "entries" else f"{family} solver"
    return _header(f"The {what} of a closed loop", f"solvers/{template}", loop) + _template(
        "solvers", template).replace("# @@RHS@@", line)


def own_ready(loop) -> bool:
    """Whether the structure's own entries into the solvers are loaded in this process, or
    compiled in the kernel cache (then loading them costs a fraction of compiling them)."""
    if (structure_key(loop), "entries") in _LOADED:
        return True
    name = named("entries", _solver_source(loop, "entries", named("rhs", _rhs_source(loop))))
    folder = cache.cache_dir()
    return (folder / f"{name}.py").is_file() and any((folder / "__pycache__").glob(f"{name}.*.nbi"))


def _load_solver(key, loop, family: str) -> ModuleType:
    source = _solver_source(loop, family, load(loop).__name__)
    name = named(family, source)
    if family == "entries":  # they compile on import, for their one signature each: under the lock
        _LOADED[key] = import_compiling(name, source)
        return _LOADED[key]
    # the structure's constants folded, as in the right-hand side; named by the source before,
    # so a later process loads the file without folding again (40 to 80 ms of every start)
    _LOADED[key] = cache.write_and_import(name, lambda: specialise.fold(source))
    return _LOADED[key]


def import_compiling(name: str, source: str, what: str = "the first run of this structure on its own code") -> ModuleType:
    """Module ``name`` of ``source`` (:func:`.cache.write_and_import`), imported under the
    cache's lock: its functions compile on import, or load from numba's cache.  Its first import
    writes its file and says that it compiles, for ``what``."""
    if name in sys.modules:
        return sys.modules[name]
    with cache.compile_lock(name):
        first = not (cache.cache_dir() / f"{name}.py").is_file()
        with cache.compile_note(name, f"{what}; later runs load it from {cache.cache_dir()}", first):
            return cache.write_and_import(name, source)


#: The solvers' module in the package: compiled once per installation (:func:`solvers`).
SOLVERS = "fuzzydob.engine.solvers._solvers"


def solvers() -> ModuleType:
    """The solvers (``solvers/_solvers.py``: dopri5's ``integrate``, RK4's and Euler's
    ``integrate_fixed``), the same for every structure.

    numba caches their machine code beside the package (``__pycache__``), so an installation
    compiles them once; where that folder cannot be written (a read-only site-packages), a copy of
    the file in the cache folder (:func:`.cache.cache_dir`), named by the package's fingerprint, is
    compiled once per cache folder instead."""
    loaded = _LOADED.get("solvers")
    if loaded is not None:
        return loaded
    with _LOCK:
        if "solvers" not in _LOADED:
            _LOADED["solvers"] = package_module(SOLVERS, "solvers")
        return _LOADED["solvers"]


def package_module(name: str, prefix: str, compiles_on_import: bool = False) -> ModuleType:
    """The package's compiled module ``name`` (the solvers, the generic right-hand side), whose
    machine code numba caches beside the package, once per installation; where that folder cannot
    be written, a copy of its file in the cache folder, named ``prefix`` and the package's
    fingerprint, compiled once per cache folder.  A module whose functions ``compiles_on_import``
    (their signatures given) is imported under the cache's lock, saying when it compiles."""
    spec = importlib.util.find_spec(name)
    path = Path(spec.origin)
    writable = cache.why_unwritable(path.parent / "__pycache__") is None
    if writable and not compiles_on_import:
        return importlib.import_module(name)
    if writable:
        if name in sys.modules:
            return sys.modules[name]
        with cache.compile_lock(name):
            first = not any((path.parent / "__pycache__").glob(f"{path.stem}.*.nbi"))
            with cache.compile_note(name, "once per installation; later runs load it from numba's cache", first):
                return importlib.import_module(name)
    source = path.read_text(encoding="utf-8")
    if compiles_on_import:
        return import_compiling(named(prefix, source), source, "once per cache folder, where the package's cannot be written")
    return cache.write_and_import(named(prefix, source), source)


def pack(loop) -> tuple[np.ndarray, np.ndarray]:
    """The run-time data of ``loop``: ``(P, off)``, the numbers of every entry of
    :data:`fuzzydob.layout.PARAMS` one after the other (a matrix row by row) and their offsets."""
    arrays = {
        "plant": loop.plant.params(),
        "disturbance": loop.disturbance.params(),
        "reference": loop.reference.params(),
        "basis": loop.basis.params(),
        "controller": loop.controller.params(),
        "Gamma": loop.controller.Gamma_param(),
        "filtered_error": loop.filtered_error.params(),
        "observer": loop.observer.params(),
        "state_observer": np.zeros(0) if loop.state_observer is None else loop.state_observer.params(loop.n),
        "actuator": np.zeros(0) if loop.actuator is None else loop.actuator.params(),
    }
    parts = [np.asarray(arrays[slot], dtype=float).ravel() for slot, _ in layout.PARAMS]
    off = np.concatenate([[0], np.cumsum([p.size for p in parts])]).astype(np.int64)
    return np.concatenate(parts), off


def evaluate(loop, t: float, s, g_min: float = 0.0, measured: tuple | None = None,
             mode=None) -> tuple[int, np.ndarray, np.ndarray]:
    """One compiled evaluation: ``(status, s', signals)``; the twin of ``ClosedLoop.evaluate``.

    ``measured = (x_m, t_m, u_held)`` as in :meth:`ClosedLoop.evaluate` (sampled-data loops only).
    ``mode``: the signs of the loop's guards (``+1`` or ``-1`` each, the disturbance's, the
    plant's, the reference's, the state observer's: :attr:`ClosedLoop.guard_names`) to hold the regimes and kinks at, as the adaptive
    solver does between events; ``None``: the live comparisons, as the fixed-step solvers and the
    controller's step evaluate.  Both run ``evaluate_held``, the variant the solvers call; the
    variant for ``mode = None``, ``evaluate``, is what the exported C is printed from, and the C
    export's tests check it.
    """
    if measured is not None and loop.measurement is None:
        raise ValueError("measured: this loop has no measurement, so its compiled form sees the true state only")
    module = load(loop)
    s = np.ascontiguousarray(s, dtype=float)
    n = loop.n
    ds = np.empty_like(s)
    sig = np.empty(module.N_SIG + n)
    wk = np.zeros(module.wk_size(loop.basis.scratch_size()))
    if measured is None:
        sees, xm, tc, u_held = layout.SEES["true-state"], np.zeros(n), 0.0, 0.0
    else:
        xm, tc, u_held = np.ascontiguousarray(measured[0], dtype=float), float(measured[1]), measured[2]
        sees, u_held = (layout.SEES["new-sample"], 0.0) if u_held is None else (layout.SEES["held-sample"], float(u_held))
    held = mode is not None and loop.n_guards > 0  # as the adaptive solver calls it: the regimes held at the signs
    if held and len(mode) != loop.n_guards:
        raise ValueError(f"mode: the loop has {loop.n_guards} guards, got {len(mode)} signs")
    # without held signs (no mode: the live comparisons, as the fixed-step solvers call it) a row of +1
    signs = np.ascontiguousarray(mode, dtype=float) if held else np.ones(max(1, loop.n_guards))
    status = module.evaluate_at(float(t), s, *pack(loop), wk, ds, sig, True, True, xm, tc, sees, u_held, float(g_min), signs, held)
    return int(status), ds, sig
