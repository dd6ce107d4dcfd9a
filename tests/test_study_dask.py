"""Studies on a real Dask cluster: ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1.

Every cluster listens on a free port, without dashboards, so that tests run beside each other
under ``pytest -n``; its workers inherit ``FUZZYDOB_CACHE_DIR`` and load the structures that the
command compiled first.  Every process is killed, with its process group, when the cluster's
fixture ends (and a scheduler whose test run was killed first ends by itself).  The module's cluster starts with a probe in each worker process that counts the
generated modules it asks for and the chunks it runs, from the process's start.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import cloudpickle
import distributed
import numba
import numpy as np
import pytest
from pandas.testing import assert_frame_equal

from fuzzydob.studies import StudyError, execute, load, runs, spec, study, table

# the functions this module runs on the scheduler or the workers travel by value: no worker imports tests
cloudpickle.register_pickle_by_value(sys.modules[__name__])

#: Preloaded in each worker of the module's cluster: counts, in that process, the generated modules
#: asked for (:func:`fuzzydob.engine.cache.write_and_import`) and the chunks run.  Dask imports a
#: preloaded file twice (``importlib.reload``), so the counters live on ``cache`` and wrap once.
PROBE = """
from collections import Counter

from fuzzydob.engine import cache
from fuzzydob.studies import runs

if not hasattr(cache, "probe"):
    cache.probe = loads, chunks = Counter(), Counter()
    load, execute = cache.write_and_import, runs.execute

    def counted_load(name, source):
        loads[name] += 1
        return load(name, source)

    def counted_execute(study, built):
        chunks["chunks"] += 1
        return execute(study, built)

    cache.write_and_import, runs.execute = counted_load, counted_execute
"""

#: Preloaded in the scheduler: it ends when the process that started it does (a test run killed
#: before its finalizers), and its workers then after their ``--death-timeout``.
ORPHAN_GUARD = """
import os
import threading
import time

parent = os.getppid()


def watch():
    while os.getppid() == parent:
        time.sleep(1)
    os._exit(0)


threading.Thread(target=watch, daemon=True, name="orphan-guard").start()
"""


def _quiet(msg: str) -> None:
    pass


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """A scheduler and ``n`` single-process workers of ``threads`` threads, all on 127.0.0.1.

    ``preload``: what each worker imports when it starts (the scheduler: ``fuzzydob.studies``
    whenever it is given), as docs/studies.md recommends; without, a process imports fuzzydob when
    the first chunk reaches it.  The scheduler also preloads :data:`ORPHAN_GUARD`.  :meth:`start`
    starts the processes, which connect while the test goes on; :meth:`wait` (or :attr:`client`)
    waits for them; :meth:`close` kills their process groups."""

    def __init__(self, folder: Path, n: int = 2, threads: int = 1, preload: tuple[str, ...] = ()):
        self.folder, self.n, self.threads, self.preload = folder, n, threads, preload
        self.procs: list[subprocess.Popen] = []
        self.logs: list[Path] = []
        self.address = ""
        self._client: distributed.Client | None = None
        self._attempt = 0

    def _spawn(self, name: str, *args: str) -> subprocess.Popen:
        log = self.folder / f"{name}-{self._attempt}.log"
        self.logs.append(log)
        with open(log, "wb") as fh:  # the child holds its own copy of the descriptor
            proc = subprocess.Popen([sys.executable, "-m", "dask", *args], stdout=fh, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)  # a process group of its own
        self.procs.append(proc)
        return proc

    def start(self) -> Cluster:
        # every server on 127.0.0.1; no dashboard, and the HTTP server (health, metrics) on a free port
        common = ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        guard = self.folder / "orphan_guard.py"
        guard.write_text(ORPHAN_GUARD)
        preload = ["--preload", str(guard), *(["--preload", "fuzzydob.studies"] if self.preload else [])]
        self.scheduler = self._spawn("scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port), *common,
                                     *preload)
        scratch = self.folder / "scratch"
        scratch.mkdir(exist_ok=True)
        for i in range(self.n):  # they wait for the scheduler (and end without one, after --death-timeout)
            self._spawn(f"worker-{i}", "worker", self.address, "--host", "127.0.0.1", "--nworkers", "1",
                        "--nthreads", str(self.threads), "--memory-limit", "0", "--death-timeout", "60",
                        "--local-directory", str(scratch), *common,
                        *(arg for module in self.preload for arg in ("--preload", module)))
        return self

    def log_tail(self) -> str:
        return "\n".join(f"--- {p.name}\n" + "\n".join(p.read_text(errors="replace").splitlines()[-15:])
                         for p in self.logs if p.exists())

    def wait(self) -> Cluster:
        """Connect the test's client and wait for every worker."""
        while self._client is None:
            port = int(self.address.rsplit(":", 1)[1])
            deadline = time.monotonic() + 60
            while self.scheduler.poll() is None and time.monotonic() < deadline:
                try:
                    socket.create_connection(("127.0.0.1", port), timeout=1).close()
                    break
                except OSError:
                    time.sleep(0.1)
            if self.scheduler.poll() is not None and self._attempt < 2:
                # the free port was taken between finding it and binding it: again, on another
                self.kill()
                self._attempt += 1
                self.start()
                continue
            try:
                self._client = distributed.Client(self.address, timeout="30s", set_as_default=False)
            except OSError:
                pytest.fail(f"no scheduler at {self.address}\n{self.log_tail()}")
        try:
            self._client.wait_for_workers(self.n, timeout=90)
        except TimeoutError:
            pytest.fail(f"the {self.n} workers did not connect\n{self.log_tail()}")
        return self

    @property
    def client(self) -> distributed.Client:
        return self.wait()._client

    def pids(self) -> dict[str, int]:
        """The process id of each worker process, by its address."""
        return self.client.run(os.getpid)

    def kill(self) -> None:
        for proc in self.procs:
            try:
                os.killpg(proc.pid, signal.SIGKILL)  # the nanny, its worker process and anything they started
            except ProcessLookupError:
                pass
        for proc in self.procs:
            proc.wait(timeout=30)
        self.procs.clear()

    def close(self) -> None:
        try:
            if self._client is not None:
                self._client.close()
        finally:
            self.kill()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """The module's cluster: two worker processes of two threads, fuzzydob and :data:`PROBE` preloaded."""
    folder = tmp_path_factory.mktemp("cluster")
    probe = folder / "fuzzydob_probe.py"
    probe.write_text(PROBE)
    running = Cluster(folder, threads=2, preload=("fuzzydob.studies", str(probe)))
    try:
        yield running.start()
    finally:
        running.close()


@pytest.fixture
def own_cluster(tmp_path):
    """A cluster of the test's own (two plain single-threaded workers), torn down when it ends."""
    running = Cluster(tmp_path / "cluster")
    running.folder.mkdir()
    try:
        yield running.start()
    finally:
        running.close()


def _grid(observers: list[str], c1: list[float], **extra):
    return load({"study": {"base": "example-1", "set": {"simulation.t_final": 2.0},
                           "vary": [{"key": "observer", "values": observers}, {"key": "controller.c1", "values": c1}],
                           **extra}})


def _probe(cluster: Cluster) -> dict[str, tuple[dict, int, dict]]:
    """By worker: the generated modules its process asked for (how many times each), the chunks it
    ran, and for each solver it holds, numba's (cache hits, cache misses, compiled signatures)."""

    def report():
        from fuzzydob.engine import cache, codegen

        loads, chunks = cache.probe
        solvers = {}
        for m in codegen._LOADED.values():  # the structures' entries, and the solvers compiled once
            compiled = getattr(m, "evaluate_entry", None) or getattr(m, "integrate_fixed", None)
            if compiled is not None:
                stats = compiled.stats
                solvers[m.__name__] = (sum(stats.cache_hits.values()), sum(stats.cache_misses.values()),
                                       len(compiled.signatures))
        return dict(loads), chunks["chunks"], solvers

    return cluster.client.run(report)


def test_a_cluster_gives_the_local_table(cluster, tmp_path):
    st = _grid(["state-gain", "none"], [2.0, 3.0, 3.5, 4.0], keep=["u"], keep_dt=0.05)
    local = study(st, tmp_path / "local", workers=1, quiet=True, report=False, progress=_quiet)
    remote = study(st, tmp_path / "dask", scheduler=cluster.address, chunk=2, quiet=True, report=False,
                   progress=_quiet)
    assert len(remote) == 8 and (remote["status"] == "ok").all()
    assert_frame_equal(remote, local, check_exact=True)
    # the command alone writes the folder: four chunks of two runs, then the same tables
    assert len(list((tmp_path / "dask" / "chunks").glob("chunk-*.json"))) == 4
    assert (tmp_path / "dask" / "runs.csv").read_text() == (tmp_path / "local" / "runs.csv").read_text()
    # the kept signals come back with the rows: the command writes the same store
    import xarray as xr

    kept = [xr.open_zarr(tmp_path / where / "signals.zarr").u.values for where in ("local", "dask")]
    assert kept[0].shape == (8, 41) and np.array_equal(kept[0], kept[1])


def test_each_worker_process_loads_a_structure_once(cluster):
    """Two worker processes of two threads each: a structure is loaded once per process (by one
    thread, the other waiting), from the machine code the command compiled, never compiled there."""
    st = _grid(["state-gain", "none"], [2.0, 2.5, 3.0, 3.5, 4.0, 4.5])
    local = study(st, workers=1, quiet=True, progress=_quiet)
    before = _probe(cluster.wait())
    remote = study(st, scheduler=cluster.address, chunk=1, quiet=True, progress=_quiet)
    assert_frame_equal(remote, local, check_exact=True)
    after = _probe(cluster)
    assert sorted(after) == sorted(before)  # the same two processes, none lost or restarted
    assert sum(after[w][1] - before[w][1] for w in after) == 12  # each chunk ran once
    for worker, (loads, n_chunks, solvers) in after.items():
        assert max(loads.values(), default=1) == 1, f"{worker} asked for a generated module twice: {loads}"
        entries = [name for name in solvers if name.startswith("fuzzydob_entries_")]
        assert sum(name.startswith("fuzzydob_entries_") for name in loads) == len(entries) <= 2
        for name, stats in solvers.items():
            assert stats == (1, 0, 1), f"{worker}: {name} was compiled in the worker, not loaded once"
    assert max(n for _, n, _ in after.values()) >= 3  # so a process that ran several chunks loaded once


def _study_tasks(dask_scheduler) -> dict[int, tuple[str, str | None, list[str]]]:
    """On the scheduler: the chunks of studies it knows, by first run (one run per chunk here):
    their state, the worker running them, the workers holding their rows."""
    out = {}
    for key, ts in dask_scheduler.tasks.items():
        if str(key).startswith("fuzzydob-study-"):
            out[int(str(key).rsplit("-", 1)[1])] = (ts.state, ts.processing_on and ts.processing_on.address,
                                                    [ws.address for ws in ts.who_has or ()])
    return out


def test_a_worker_killed_mid_study_costs_only_its_chunks(own_cluster):
    # 12 runs of 120 000 steps (about 0.15 s each here), one per chunk: the kill lands mid-study
    st = load({"study": {"base": "example-1", "set": {"simulation.t_final": 12.0, "simulation.dt": 1e-4},
                         "vary": [{"key": "controller.c1", "range": [2.0, 5.0], "num": 12}]}})
    local = study(st, workers=1, quiet=True, progress=_quiet)  # also compiles the structure here
    chunks = [[r] for r in spec.runs(st, runs.uses_noise(st))]
    client, pids = own_cluster.client, own_cluster.pids()
    rows, victim, unfetched = [], None, None
    with distributed.get_task_stream(client=client) as stream:
        for chunk_rows in execute.dask(st, chunks, own_cluster.address):
            rows.extend(chunk_rows)
            if victim is not None or len(rows) < 3:
                continue
            # once the cluster has forgotten the chunks handed back, kill a worker running one
            deadline = time.monotonic() + 10
            while {r["run"] for r in rows} & set(tasks := client.run_on_scheduler(_study_tasks)):
                assert time.monotonic() < deadline, "the chunks handed back are still held"
                time.sleep(0.01)
            busy = sorted({w for _, w, _ in tasks.values() if w in pids})
            assert busy, f"no worker had a chunk in flight: {tasks}"
            victim = busy[0]
            # its finished chunks whose rows are not here yet are lost with it (and one more may finish)
            unfetched = sum(victim in holders for _, _, holders in tasks.values())
            os.kill(pids[victim], signal.SIGKILL)  # the worker process; its nanny starts another
            done_at_kill = len(rows)
    assert victim is not None and done_at_kill < len(chunks)
    assert sorted(r["run"] for r in rows) == list(range(len(chunks)))  # each run once
    assert_frame_equal(table(rows), local, check_exact=True)
    assert victim not in client.nthreads(), f"{victim} still there: {client.nthreads()}"  # the scheduler saw it go
    # the chunks it had finished and handed back were not run again
    finished = sorted(t["key"] for t in stream.data)
    assert len(chunks) <= len(finished) <= len(chunks) + unfetched + 1, f"{victim}, {unfetched}: {finished}"
    # every chunk released: the cluster holds no result of the study
    deadline = time.monotonic() + 10
    while client.run_on_scheduler(_study_tasks):
        assert time.monotonic() < deadline, "the cluster still holds chunks of the study"
        time.sleep(0.05)


def test_a_worker_of_another_fuzzydob_is_refused():
    st = _grid(["state-gain"], [3.0])
    own = execute._identity()
    assert dict(own)["numba"] == numba.__version__
    other = tuple((k, "0.0.0" if k == "numba" else v) for k, v in own)
    with pytest.raises(StudyError, match=re.escape(f"numba {numba.__version__} (the command: 0.0.0)")):
        execute.run_chunk(st, spec.runs(st, False), other)


def test_a_tuning_on_the_cluster_is_the_local_tuning(cluster):
    """Each generation of a tuning is one batch through the same engine: on the cluster, the same
    candidates, the same history, the same gains."""
    from fuzzydob.tuning import tune

    spec = {"tune": {"base": "example-2", "set": {"simulation.t_final": 3.0}, "objective": "control_energy",
                     "constraints": ["max_abs_u <= 6"], "seed": 4, "budget": 32, "popsize": 4,
                     "gain": [{"key": "controller.c1", "range": [1.0, 10.0], "scale": "log"}]}}
    local = tune(spec, workers=1, progress=_quiet)
    remote = tune(spec, scheduler=cluster.address, progress=_quiet)
    assert remote.gains == local.gains and remote.generations == local.generations
    assert_frame_equal(remote.history, local.history, check_exact=True)
