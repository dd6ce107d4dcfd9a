"""Ctrl-C: a terminal sends SIGINT to the whole process group.  The command exits 130 without a
traceback (from itself or its worker processes) and leaves no output folder; a rerun completes."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

EXE = Path(sys.executable).with_name("fuzzydob")

pytestmark = pytest.mark.skipif(not (hasattr(os, "killpg") and Path("/proc/self/stat").exists()),
                                reason="process groups and /proc (Linux)")


def _group_size(pgid: int) -> int:
    """How many processes the group ``pgid`` holds (from /proc)."""
    n = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()  # state, ppid, pgrp, ...
        except (OSError, IndexError):
            continue
        n += fields[2] == str(pgid)
    return n


def _wait_for(condition, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "the command did not start working in time"
        time.sleep(0.05)


def _as_from_a_terminal() -> None:
    """In the child before it runs the command: SIGINT handled as a shell starts a foreground job
    (default action, not blocked), whatever the test process inherited; a process started with
    SIGINT ignored (nohup, a background job) keeps ignoring it, as it should."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _interrupt(argv, started) -> subprocess.CompletedProcess:
    """Start ``fuzzydob argv`` in its own process group, wait until ``started(pgid)``, send SIGINT
    to the group (as a terminal does) and collect the outcome."""
    proc = subprocess.Popen([EXE, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_as_from_a_terminal)
    try:
        _wait_for(lambda: proc.poll() is not None or started(proc.pid))
        assert proc.poll() is None, "the command ended before it could be interrupted"
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _assert_interrupted(done, tmp_path):
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr, done.stderr
    assert done.stderr.strip().splitlines()[-1] == "fuzzydob: interrupted"
    assert list(tmp_path.iterdir()) == []  # neither the folder nor its partial sibling


def test_ctrl_c_during_reproduce_leaves_nothing_and_a_rerun_completes(tmp_path):
    out = tmp_path / "D"
    argv = ["reproduce", "--out", str(out), "--t-final", "2", "--jobs", "2"]

    def working(pgid):  # the partial folder exists and worker processes have started
        # (the group also holds the command and multiprocessing's resource tracker)
        return bool(list(tmp_path.glob(".D.partial-*"))) and _group_size(pgid) >= 3

    done = _interrupt(argv, working)
    _assert_interrupted(done, tmp_path)

    again = subprocess.run([EXE, *argv], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert (out / "index.html").exists() and (out / "metrics.csv").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["D"]


def test_ctrl_c_during_run_leaves_nothing(tmp_path):
    out = tmp_path / "R"
    done = _interrupt(["run", "--example", "1", "--t-final", "2", "--out", str(out)],
                      lambda pgid: bool(list(tmp_path.glob(".R.partial-*"))))
    _assert_interrupted(done, tmp_path)


def _quiet_script(code: str) -> list[str]:
    """Run ``code`` in its own process group; it must exit 0 with no traceback and no
    ``KeyboardInterrupt`` on stderr.  Returns the words it printed."""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, start_new_session=True)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr, done.stderr
    return done.stdout.split()


def test_a_ctrl_c_while_workers_start_is_held_not_lost():
    """A Ctrl-C that reaches the group while the pool's workers start is raised in the parent once
    they have started (it was lost when the parent ignored SIGINT then), and no worker dies of it."""
    code = (
        "import multiprocessing, os, signal\n"
        "from fuzzydob.front.report import _ignore_sigint, _sigint_blocked\n"
        "pool = None\n"
        "try:\n"
        "    with _sigint_blocked():\n"
        "        pool = multiprocessing.get_context('spawn').Pool(2, initializer=_ignore_sigint)\n"
        "        started = {p.pid for p in multiprocessing.active_children()}\n"
        "        os.killpg(0, signal.SIGINT)\n"
        "    print('lost')\n"
        "except KeyboardInterrupt:\n"
        "    print('raised', pool.map(abs, [-1, -2]), started <= {p.pid for p in multiprocessing.active_children()})\n"
        "finally:\n"
        "    pool.terminate()\n"
    )
    assert _quiet_script(code) == ["raised", "[1,", "2]", "True"]  # the same workers, none replaced


def test_a_ctrl_c_taken_by_another_thread_while_workers_start_is_held_too():
    """The block holds only the main thread: with another thread running (numba and BLAS start
    some), the kernel hands a group's SIGINT to that one, and Python raised it inside ``Pool()``,
    leaving half-started workers that died on the pool's removed semaphores."""
    code = (
        "import multiprocessing, os, signal, threading, time\n"
        "from fuzzydob.front.report import _ignore_sigint, _sigint_blocked\n"
        "threading.Thread(target=time.sleep, args=(30,), daemon=True).start()\n"
        "pool = None\n"
        "reached = False\n"
        "try:\n"
        "    with _sigint_blocked():\n"
        "        os.killpg(0, signal.SIGINT)\n"
        "        time.sleep(0.5)\n"
        "        pool = multiprocessing.get_context('spawn').Pool(2, initializer=_ignore_sigint)\n"
        "        reached = True\n"
        "    print('lost')\n"
        "except KeyboardInterrupt:\n"
        "    print('raised', reached, pool.map(abs, [-1, -2]))\n"
        "finally:\n"
        "    if pool is not None:\n"
        "        pool.terminate()\n"
    )
    assert _quiet_script(code) == ["raised", "True", "[1,", "2]"]


def test_finalizers_that_fail_after_a_ctrl_c_print_nothing():
    """A Ctrl-C during numba's compilation leaves half-built LLVM objects whose ``__del__`` fails
    at exit ("Exception ignored in ...", a traceback on stderr: seen in CI); after an interrupt
    the command drops that noise."""
    code = (
        "import sys\n"
        "import fuzzydob.front.cli as cli\n"
        "class HalfBuilt:\n"
        "    def __del__(self):\n"
        "        raise AttributeError('_ptr')\n"
        "kept = []\n"
        "import atexit\n"
        "atexit.register(kept.clear)  # freed at exit, as the interpreter frees the compiler's objects\n"
        "def interrupted(args):\n"
        "    kept.append(HalfBuilt())\n"
        "    raise KeyboardInterrupt\n"
        "cli._cmd_run = interrupted\n"
        "sys.exit(cli.main(['run', '--example', '1', '--out', 'unused']))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 130
    assert done.stderr.strip().splitlines() == ["fuzzydob: interrupted"], done.stderr
