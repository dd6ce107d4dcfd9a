"""The on-disk cache of generated kernel modules: where it lives, what names them, how they load.

Generated modules are real files in :func:`cache_dir`, so numba's ``cache=True`` stores their
machine code beside them.  numba does not notice an edit to a kernel that a generated module
calls, so their names include :func:`package_fingerprint` and :func:`function_fingerprint`.
Deleting the cache is always safe.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import importlib.util
import inspect
import linecache
import logging
import os
import stat
import sys
import tempfile
import time
import tokenize
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

import numba
import numpy as np

from .._version import __version__

log = logging.getLogger("fuzzydob")

_ENV = "FUZZYDOB_CACHE_DIR"


class CacheError(OSError):
    """No folder can hold the generated modules."""


def cache_dir() -> Path:
    """The folder for generated modules, created if missing.

    Returns
    -------
    Path
        ``$FUZZYDOB_CACHE_DIR``, else ``$XDG_CACHE_HOME/fuzzydob``, else ``~/.cache/fuzzydob``;
        if that cannot be written, the private folder ``<tmp>/fuzzydob-<uid>``.

    Raises
    ------
    CacheError
        If neither folder is usable; the one-line message names both and why.
    """
    root = os.environ.get(_ENV)
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = os.path.join(base, "fuzzydob")
    private = os.path.join(tempfile.gettempdir(), f"fuzzydob-{os.getuid()}")
    return _usable(os.path.abspath(root), private)


@functools.cache  # keyed on the folders, so a changed environment is looked at afresh
def _usable(preferred: str, fallback: str) -> Path:
    problems = []
    for folder, private in ((Path(preferred), False), (Path(fallback), True)):
        problem = _problem(folder, private)
        if problem is None:
            return folder
        problems.append(f"{folder} ({problem})")
    raise CacheError(f"no usable cache folder: {'; '.join(problems)}; set {_ENV} to a writable folder")


def _problem(folder: Path, private: bool) -> str | None:
    """Why ``folder`` cannot hold the cache, or None once it exists and is writable.  A
    ``private`` folder (in the shared temp folder) must be this user's alone, else another user
    could plant code that this process imports."""
    try:
        if private:
            with contextlib.suppress(FileExistsError):
                os.mkdir(folder, 0o700)
            st = os.lstat(folder)
            if stat.S_ISLNK(st.st_mode):
                return "a symlink"
            if st.st_uid != os.getuid():
                return f"owned by uid {st.st_uid}, not {os.getuid()}"
            if st.st_mode & 0o022:
                return f"mode {stat.S_IMODE(st.st_mode):#o}: writable by group or others"
        else:
            folder.mkdir(parents=True, exist_ok=True)
        # permission bits do not stop root, and a read-only mount shows only on writing
        with tempfile.NamedTemporaryFile(dir=folder):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def why_unwritable(folder: Path) -> str | None:
    """Why ``folder`` cannot be written, or None once it exists and is writable (created if missing)."""
    return _problem(Path(folder), False)


def _digest(*parts: bytes) -> str:
    h = hashlib.sha256()
    for part in parts:  # length-prefixed: no two lists of parts hash the same bytes
        h.update(b"%d\0" % len(part))
        h.update(part)
    return h.hexdigest()[:16]


#: The parts of the package that generated code can import, directly or through another module:
#: the kernels live in ``system/`` and ``authoring/``, the templates and their helpers in
#: ``engine/``, the constants in ``layout.py``.  The front, the configuration and the results
#: are never imported by generated code, so editing them keeps the compiled loops.
KERNEL_SOURCES = ("system", "authoring", "engine", "layout.py", "_version.py")

#: The package's folder (``fuzzydob/``), read without importing the package's face.
PACKAGE_ROOT = Path(__file__).parent.parent


@functools.cache
def package_fingerprint() -> str:
    """16 hex digits over the path and bytes of every ``.py`` file of the package that generated
    code can depend on (:data:`KERNEL_SOURCES`) and the versions of fuzzydob, numba, numpy and
    Python: an edit to any kernel, or to anything a kernel imports, changes them."""
    root = PACKAGE_ROOT
    parts = []
    for rel in sorted(p.relative_to(root).as_posix() for p in root.rglob("*.py")):
        if "__pycache__" not in rel.split("/") and rel.split("/")[0] in KERNEL_SOURCES:
            parts += [rel.encode(), (root / rel).read_bytes()]
    versions = f"{__version__} {numba.__version__} {np.__version__} {sys.version}"
    return _digest(*parts, versions.encode())


def function_fingerprint(fn) -> str:
    """16 hex digits over the source of ``fn`` and the whole file defining it, so an edited
    helper that ``fn`` calls changes them too.  Without source (a function typed at the prompt)
    they come from ``repr(fn)``, which holds an address: each process then compiles anew."""
    try:
        own = inspect.getsource(fn)
    except (OSError, TypeError, SyntaxError, tokenize.TokenError):
        # no source, or a file that is not Python at the lines the code claims (code compiled from
        # a block of a Markdown file, with the block's own line numbers)
        return _digest(repr(fn).encode())
    file = inspect.getsourcefile(inspect.unwrap(fn))
    # linecache, just refreshed by getsource, also holds files that are not on disk (notebooks)
    whole = "".join(linecache.getlines(file)) if file else ""
    return _digest(own.encode(), whole.encode())


def write_and_import(name: str, source: str | Callable[[], str]) -> ModuleType:
    """Module ``name`` from ``sys.modules``, else from ``<cache>/<name>.py`` holding ``source``.

    The file is written unless it holds ``source`` already, atomically, so concurrent processes
    are safe.  The module is in ``sys.modules`` before it runs, as numba's cache needs.  A
    callable ``source`` is called only when the file is missing: the name stands for what it
    would return (a generated module whose rewriting takes a tenth of a second, see codegen).
    """
    module = sys.modules.get(name)
    if module is not None:
        return module
    path = cache_dir() / f"{name}.py"
    if callable(source):
        same = path.is_file()
        if not same:
            source = source()
    else:
        try:
            same = path.read_text(encoding="utf-8") == source
        except OSError:
            same = False
    if not same:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(source)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


@contextlib.contextmanager
def compile_lock(name: str) -> Iterator[None]:
    """Hold an exclusive lock on ``<cache>/<name>.lock``: of the processes compiling one
    structure, the first compiles and the others wait, then load from numba's cache."""
    with open(cache_dir() / f"{name}.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


@contextlib.contextmanager
def compile_note(name: str, when: str, first: bool = True) -> Iterator[None]:
    """Where ``first``, say that ``name`` compiles in the block (``when``: which runs compile it,
    and where later ones find it), and then how long it took: every compile note of the engine."""
    if first:  # stacklevel: the record names the code that compiles, not this note
        log.info("compiling %s (%s) ...", name, when, stacklevel=3)
    started = time.perf_counter()
    yield
    if first:
        log.info("compiled %s in %.1f s", name, time.perf_counter() - started, stacklevel=3)
