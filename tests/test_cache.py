"""The kernel cache: its folder, the fingerprints that name generated modules, loading, locking."""

from __future__ import annotations

import fcntl
import importlib.util
import inspect
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import textwrap
import uuid
from pathlib import Path

import pytest

import fuzzydob
from fuzzydob.engine import cache


@pytest.fixture
def cache_env(tmp_path, monkeypatch) -> Path:
    """A fresh cache folder in ``$FUZZYDOB_CACHE_DIR``."""
    monkeypatch.setenv("FUZZYDOB_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture
def unusable(tmp_path, monkeypatch) -> Path:
    """``$FUZZYDOB_CACHE_DIR`` under a regular file (root can write anywhere else) and a
    private temp folder; returns the per-user fallback folder, not yet created."""
    (tmp_path / "f").write_text("")
    monkeypatch.setenv("FUZZYDOB_CACHE_DIR", str(tmp_path / "f" / "sub"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    monkeypatch.setattr(tempfile, "tempdir", None)  # gettempdir caches its answer
    return tmp_path / "tmp" / f"fuzzydob-{os.getuid()}"


def _children(code: str, *args: str, env: dict, n: int = 1) -> list[str]:
    """The stdout of ``n`` Python processes running ``code`` at once."""
    run = [sys.executable, "-c", code, *args]
    procs = [subprocess.Popen(run, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(n)]
    outs = [p.communicate(timeout=60) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
    return [out.strip() for out, _ in outs]


def test_env_folder_is_used_when_writable(tmp_path, monkeypatch, cache_env):
    assert cache.cache_dir() == cache_env
    assert cache_env.is_dir() and not list(cache_env.iterdir())  # the probe file is gone
    assert cache.cache_dir() == cache_env
    monkeypatch.setenv("FUZZYDOB_CACHE_DIR", str(tmp_path / "other"))
    assert cache.cache_dir() == tmp_path / "other"  # the memo follows the environment
    monkeypatch.delenv("FUZZYDOB_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "fuzzydob"


def test_unusable_env_folder_falls_back_to_private_temp_folder(unusable):
    assert cache.cache_dir() == unusable
    st = os.lstat(unusable)
    assert stat.S_ISDIR(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o700 and st.st_uid == os.getuid()


@pytest.mark.parametrize("how", ["other-owner", "mode-777", "symlink"])
def test_unsafe_fallback_is_refused(tmp_path, unusable, how):
    if how == "symlink":
        (tmp_path / "elsewhere").mkdir(mode=0o700)
        unusable.symlink_to(tmp_path / "elsewhere")
    else:
        unusable.mkdir(mode=0o700)
        if how == "other-owner":
            os.chown(unusable, 65534, 65534)
        else:
            os.chmod(unusable, 0o777)
    with pytest.raises(cache.CacheError) as info:
        cache.cache_dir()
    msg = str(info.value)
    assert isinstance(info.value, OSError) and "\n" not in msg
    assert str(tmp_path / "f" / "sub") in msg and str(unusable) in msg
    assert {"other-owner": "uid 65534", "mode-777": "0o777", "symlink": "symlink"}[how] in msg
    assert msg.endswith("set FUZZYDOB_CACHE_DIR to a writable folder")


def test_package_fingerprint_follows_an_edited_kernel(tmp_path):
    pkg = tmp_path / "pkg"
    shutil.copytree(Path(fuzzydob.__file__).parent, pkg / "fuzzydob", ignore=shutil.ignore_patterns("__pycache__"))
    env = {**os.environ, "PYTHONPATH": str(pkg), "FUZZYDOB_CACHE_DIR": str(tmp_path / "cache")}
    code = textwrap.dedent("""
        import sys, fuzzydob
        from fuzzydob.engine import cache
        assert fuzzydob.__file__.startswith(sys.argv[1]), fuzzydob.__file__  # the copy, not the install
        print(cache.package_fingerprint())
    """)
    (before,) = _children(code, str(pkg), env=env)
    kernel = pkg / "fuzzydob" / "system" / "differentiators.py"
    text = kernel.read_text()
    assert text.count("z[1] -= w / h") == 1
    kernel.write_text(text.replace("z[1] -= w / h", "z[1] -= 0.5 * w / h"))
    after, again = _children(code, str(pkg), env=env, n=2)
    assert len(before) == 16 and int(before, 16) >= 0
    assert before != after and after == again


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_function_fingerprint_follows_a_helper_in_the_same_module(tmp_path):
    path = tmp_path / "user_functions.py"
    text = "def helper(x):\n    return 2.0 * x\n\n\ndef f(x):\n    return helper(x[0])\n"
    path.write_text(text)
    f1 = _load(path, "user_functions_v1").f
    source1, print1 = inspect.getsource(f1), cache.function_fingerprint(f1)
    assert cache.function_fingerprint(f1) == print1
    path.write_text(text.replace("return 2.0 * x", "return 3.0 * x + 1.0"))  # as a user edits, then reruns
    f2 = _load(path, "user_functions_v2").f
    assert inspect.getsource(f2) == source1
    assert cache.function_fingerprint(f2) != print1
    assert len(cache.function_fingerprint(len)) == 16  # no source: named by its repr


@pytest.fixture
def module_name():
    name = f"fuzzydob_test_cache_{uuid.uuid4().hex}"
    yield name
    sys.modules.pop(name, None)


def test_write_and_import(cache_env, module_name):
    source = "import sys\n\nREGISTERED = __name__ in sys.modules\n\n\ndef add(a, b):\n    return a + b\n"
    module = cache.write_and_import(module_name, source)
    path = cache_env / f"{module_name}.py"
    assert module.add(2, 3) == 5 and module.REGISTERED and Path(module.__file__) == path
    assert cache.write_and_import(module_name, source) is module
    assert sorted(p.name for p in cache_env.iterdir() if p.name != "__pycache__") == [path.name]  # no temp files left

    os.utime(path, ns=(10**18, 10**18))
    del sys.modules[module_name]
    assert cache.write_and_import(module_name, source) is not module
    assert path.stat().st_mtime_ns == 10**18  # same text: not rewritten

    path.write_text("def add(a, b):\n    return a - b\n")
    del sys.modules[module_name]
    assert cache.write_and_import(module_name, source).add(2, 3) == 5
    assert path.read_text() == source


def test_compile_lock_is_held_and_released(cache_env):
    with cache.compile_lock("k"), open(cache_env / "k.lock") as other:
        with pytest.raises(BlockingIOError):
            fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
    with pytest.raises(RuntimeError), cache.compile_lock("k"):
        raise RuntimeError
    with open(cache_env / "k.lock") as other:
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)


def test_compile_lock_excludes_other_processes(tmp_path, cache_env):
    code = textwrap.dedent("""
        import sys, time
        from pathlib import Path
        from fuzzydob.engine import cache
        me, other = Path(sys.argv[1]), Path(sys.argv[2])
        (me / "ready").touch()
        while not (other / "ready").exists():  # both ask for the lock at the same moment
            time.sleep(0.005)
        with cache.compile_lock("structure"):
            t0 = time.monotonic()
            time.sleep(0.5)
            t1 = time.monotonic()
        (me / "held").write_text(f"{t0} {t1}")
    """)
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    procs = [
        subprocess.Popen([sys.executable, "-c", code, str(me), str(other)], stderr=subprocess.PIPE, text=True)
        for me, other in ((a, b), (b, a))
    ]
    for p in procs:
        _, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
    (s0, e0), (s1, e1) = (map(float, (d / "held").read_text().split()) for d in (a, b))
    assert e0 <= s1 or e1 <= s0, f"both held the lock: {s0:.3f}-{e0:.3f} and {s1:.3f}-{e1:.3f}"
    assert (cache_env / "structure.lock").exists()


def test_a_function_whose_file_is_not_python_at_its_lines_still_gets_a_fingerprint(tmp_path):
    # code compiled from a Markdown block keeps the block's line numbers: inspect.getsource then
    # reads other lines of the .md file, which need not even tokenize
    from fuzzydob.engine.cache import function_fingerprint

    doc = tmp_path / "page.md"
    doc.write_text("def f(x): (\n")
    ns = {}
    exec(compile("def f(x):\n    return x\n", str(doc), "exec"), ns)
    assert len(function_fingerprint(ns["f"])) == 16
