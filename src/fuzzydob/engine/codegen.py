"""Turn a :class:`~fuzzydob.closed_loop.ClosedLoop` into a compiled step loop.

Each component names its numba kernels (``component.kernels()``) and packs its numbers into a
float array (``component.params()``).  The *structure* of a loop is the set of kernels, the
sizes of the state's blocks (``loop.dims``: the plant's order, the number of fuzzy rules...) and
whether the controller is sampled-data (``loop.measurement``); this
module renders ``_loop_template.py`` with their imports into a small module in the kernel cache
directory, named by a hash of everything it depends on, and imports it.  Because the module is a
real file, numba's ``cache=True`` stores the machine code beside it: a second process, or a
sweep over gains, initial conditions, horizons and step sizes, loads it instead of compiling.

The cache lives in ``$FUZZYDOB_CACHE_DIR``, else ``$XDG_CACHE_HOME/fuzzydob``, else
``~/.cache/fuzzydob``.  Deleting it is always safe.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
import tempfile
from importlib import resources
from pathlib import Path
from types import ModuleType

import numba
import numpy as np

from .._version import __version__

ROLES = (
    "plant_f",
    "plant_g",
    "dist_eta_dot",
    "dist_d",
    "dist_D",
    "dist_phi",
    "dist_phi_dot",
    "dist_branch",
    "reference",
    "basis",
    "obs_gain",
    "obs_d_hat",
    "obs_z_dot",
    "obs_k_dot",
    "obs_update",
)
MARKER = "# @@STRUCTURE@@"

def cache_dir() -> Path:
    """Directory holding the generated loop modules and numba's cache of them."""
    root = os.environ.get("FUZZYDOB_CACHE_DIR")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = os.path.join(base, "fuzzydob")
    return Path(root)


def structure(loop) -> dict[str, str]:
    """The kernels (``"module:function"``) of each role: what compilation depends on."""
    names: dict[str, str] = {}
    for component in (loop.plant, loop.disturbance, loop.reference, loop.basis, loop.observer):
        names.update(component.kernels())
    missing = [r for r in ROLES if r not in names]
    if missing:
        raise ValueError(f"loop: components provide no kernel for {', '.join(missing)}")
    return {r: names[r] for r in ROLES}


@functools.cache
def _template() -> str:
    return resources.files("fuzzydob").joinpath("engine", "_rhs_template.py").read_text()


def _source(names: dict[str, str], dims: tuple[int, int, int, int], measured: bool) -> str:
    lines = [f"from {names[r].split(':')[0]} import {names[r].split(':')[1]} as {r}" for r in ROLES]
    lines.append("N_X, N_ETA, N_W, N_Z = {}, {}, {}, {}".format(*dims))
    lines.append(f"MEASURED = {measured}")
    return _template().replace(MARKER, "\n".join(lines))


@functools.cache
def _fingerprint(source: str) -> str:
    names = [line.split()[1] for line in source.splitlines() if line.startswith("from fuzzydob")]
    h = hashlib.sha256()
    # numba does not notice when a called kernel changes, so the kernels' sources are hashed too
    for module in sorted(set(names)):
        h.update(inspect.getsource(importlib.import_module(module)).encode())
    h.update(source.encode())
    h.update(f"{__version__} {numba.__version__} {np.__version__} {sys.version}".encode())
    return h.hexdigest()[:16]


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)  # atomic: concurrent processes write the same text


def load_source(name: str, source: str) -> ModuleType:
    """Write ``source`` as ``<cache>/<name>.py`` (unless it is there already), import it as
    module ``name`` and return it.  A real file lets numba cache what it compiles."""
    module = sys.modules.get(name)
    if module is not None:
        return module
    for folder in (cache_dir(), Path(tempfile.gettempdir()) / "fuzzydob"):  # the temp folder if the cache is read-only
        path = folder / f"{name}.py"
        try:
            if not path.exists() or path.read_text() != source:
                _write(path, source)
            break
        except OSError:
            continue
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def load(loop) -> ModuleType:
    """The compiled module (``evaluate``, ``integrate``) for ``loop``'s structure."""
    source = _source(structure(loop), loop.dims, loop.measurement is not None)
    return load_source(f"fuzzydob_loop_{_fingerprint(source)}", source)


def pack(loop, g_min: float) -> tuple:
    """The run-time data of ``loop``: ``(pp, dp, rp, bp, cp, Gm, op)``."""
    ctrl = loop.controller
    G = ctrl.Gamma_matrix
    Gamma_s = 0.0 if G is not None else ctrl.Gamma
    cp = np.array([ctrl.c1, ctrl.gamma, Gamma_s, g_min, *loop.filtered_error.lambdas])
    Gm = np.zeros((0, 0)) if G is None else np.ascontiguousarray(G, dtype=float)
    return (
        loop.plant.params().astype(float),
        loop.disturbance.params().astype(float),
        loop.reference.params().astype(float),
        loop.basis.params().astype(float),
        cp,
        Gm,
        loop.observer.params().astype(float),
    )


def evaluate(loop, t: float, s, g_min: float = 0.0, measured: tuple | None = None) -> tuple[int, np.ndarray, np.ndarray]:
    """One compiled evaluation: ``(status, s', signals)``; the twin of ``ClosedLoop.evaluate``."""
    if measured is not None and loop.measurement is None:
        raise ValueError("measured: this loop has no measurement, so its compiled form sees the true state only")
    module = load(loop)
    s = np.ascontiguousarray(s, dtype=float)
    n = loop.n
    ds = np.empty_like(s)
    sig = np.empty(module.N_SIG + n)
    work = np.zeros(module.work_shape(loop.basis.scratch_size()))
    if measured is None:
        meas, xm, tc, u_held = 0, np.zeros(n), 0.0, 0.0
    else:
        xm, tc, u_held = np.ascontiguousarray(measured[0], dtype=float), float(measured[1]), measured[2]
        meas, u_held = (1, 0.0) if u_held is None else (2, float(u_held))
    status = module.evaluate(float(t), s, *pack(loop, g_min), work[7], ds, sig, True, xm, tc, meas, u_held)
    return int(status), ds, sig
