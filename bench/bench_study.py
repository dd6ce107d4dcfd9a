"""Speed and memory of studies (``fuzzydob.studies``) against the alternatives, side by side in one run.

An Example 1 study (state-gain observer, diagonal rule base, ``t_final`` = 30 s, dt = 1e-3) of
N runs varying ``controller.c1`` over a grid (``range = [2, 5]``, ``num = N``), through:

1. ``study(..., workers=2)``: threads of this process (the generated solver is
   ``njit(nogil=True)``), against the project's own serial loop of
   ``fuzzydob.simulate.run(loop, settings)`` over the same loops, built beforehand (target:
   the study's throughput at least 1.8x), and against the study's threads alone
   (``execute.local`` on the prebuilt chunks: the study without its serial set-up);
2. python-control: the same loops as ``nlsys`` (``fuzzydob.to_nlsys``, the plain numpy
   right-hand side) through ``input_output_response`` (RK45, rtol 1e-8, atol 1e-10), a few runs
   timed and extrapolated to N (target: the study at least 150x faster);
3. a ``prange`` batch (``numba.njit(parallel=True)``) of the hand-fused loop of
   ``handfused.py`` over parameter rows that vary c1 the same way: what a prange engine over
   packed parameter rows could reach (target: the study within 1.3x of it);
4. a real local Dask cluster (``dask scheduler`` and two ``dask worker --nthreads 1`` processes
   on 127.0.0.1, no dashboard), M runs after one warm-up chunk per worker, against the local
   study of the same M runs (target: Dask time / local time at most 1.15x);
5. the peak memory (``ru_maxrss``) of a study of many short runs (``--memory-t-final``, 1 s by
   default), in the command (a fresh child process) and in each Dask worker (restarted first)
   (target: under 2 GB each).  On Linux ``ru_maxrss`` starts at the parent's maximum at the fork
   (the benchmark's, the nanny's), so each process's own high-water mark (``VmHWM``) is reported
   beside it; the target is checked on ``ru_maxrss``, the larger.

fuzzydob, the study and the prange batch are timed in interleaved repetitions (best and median
of each) after the compile cache is warm; compile and load times are reported apart and excluded
from every throughput.  Every timed section also records the CPU this run used and the CPU the
rest of the machine used meanwhile, so that a shared machine shows in the results.  Answers are
checked: the study's ``rms_e1_last10s`` against the prange batch's, and the final outputs of the
serial loop and of python-control against the prange batch's.
A shared machine skews the ratios: ``--wait-idle S`` waits up to S seconds before each timed
section for the rest of the machine to go idle.  ``--profile N`` profiles the study's per-run
Python cost on N short runs (cProfile, in one thread).
Run:  python bench/bench_study.py [--quick] [--runs 400] [--dask-runs 1000] [--memory-runs 10000]
                                  [--repeat 3] [--profile 300] [--wait-idle S] [--json FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import math
import os
import platform
import pstats
import resource
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import numba
from numba import prange

import fuzzydob
from fuzzydob.simulate import run as simulate_run
try:  # the studies' package (fuzzydob.studies; fuzzydob.study before its rename)
    import fuzzydob.studies as studies_pkg
except ImportError:
    import fuzzydob.study as studies_pkg

execute, runs, spec = studies_pkg.execute, studies_pkg.runs, studies_pkg.spec
load, study = studies_pkg.load, studies_pkg.study


import handfused  # noqa: E402  (beside this script: running it puts its folder first on sys.path)
_hand_simulate = handfused.simulate

TARGETS = {"serial": 1.8, "control": 150.0, "prange": 1.3, "dask": 1.15, "memory_mib": 2048.0}
WINDOW = 10.0  # the metrics' final window (fuzzydob.metrics: rms_e1_last10s)


# --- the prange batch of the hand-fused loop ---------------------------------------------


@numba.njit(parallel=True)
def hand_batch(s0, P, dt, n_steps, rec_every, finals, rms_last):
    """Row i of ``P`` is the parameter vector of the hand-fused loop; each row one run, side by
    side on numba's threads.  Keeps the final state and the RMS of e1 over the final window of
    the record (as fuzzydob.metrics computes ``rms_e1_last10s``)."""
    for i in prange(P.shape[0]):
        s, rec = _hand_simulate(s0, P[i], dt, n_steps, rec_every)
        finals[i, :] = s
        t_last = rec[rec.shape[0] - 1, 0]
        acc, cnt = 0.0, 0
        for r in range(rec.shape[0]):
            t = rec[r, 0]
            if t >= t_last - 10.0 - 1e-12:
                e1 = rec[r, 1] - 0.5 * (math.sin(t) + math.sin(0.5 * t))
                acc += e1 * e1
                cnt += 1
        rms_last[i] = math.sqrt(acc / cnt)


def hand_rows(c1: np.ndarray) -> np.ndarray:
    P = np.tile(handfused.PARAMS, (c1.size, 1))
    P[:, 0] = c1
    return P


def run_hand(P, dt, n_steps, rec_every):
    finals = np.empty((P.shape[0], handfused.S0.size))
    rms = np.empty(P.shape[0])
    hand_batch(handfused.S0, P, dt, n_steps, rec_every, finals, rms)
    return finals, rms


# --- measuring ----------------------------------------------------------------------------


def _proc_stat() -> tuple[int, int]:
    """(busy, total) jiffies of the whole machine, or (0, 0) off Linux."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    return sum(fields) - idle, sum(fields)


class Meter:
    """Wall time of a block, the cores this run used meanwhile (this process and the cluster's
    processes) and the cores the rest of the machine used."""

    cluster = None  # the running Cluster, whose processes count as ours

    def __enter__(self):
        self.cpu0 = self._own_cpu()
        self.stat0 = _proc_stat()
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t0
        busy1, total1 = _proc_stat()
        own = self._own_cpu() - self.cpu0
        ncpu = os.cpu_count() or 1
        self.own_cores = own / self.seconds if self.seconds > 0 else float("nan")
        d_total = total1 - self.stat0[1]
        machine = ncpu * (busy1 - self.stat0[0]) / d_total if d_total > 0 else float("nan")
        self.other_cores = max(0.0, machine - self.own_cores)
        return False

    def _own_cpu(self) -> float:
        t = time.process_time()
        c = resource.getrusage(resource.RUSAGE_CHILDREN)  # children that ended (the memory study's)
        t += c.ru_utime + c.ru_stime
        if Meter.cluster is not None:
            t += Meter.cluster.cpu_seconds()
        return t

    def info(self) -> dict:
        return {"seconds": self.seconds, "own_cores": self.own_cores, "other_cores": self.other_cores}


class Idle:
    """``--wait-idle``: before each timed section, wait (at most ``limit`` seconds) until the rest
    of the machine has used under 0.15 cores for two seconds (a shared machine skews ratios)."""

    limit = 0.0
    waited = 0.0
    gave_up = 0

    @classmethod
    def settle(cls) -> None:
        if cls.limit <= 0:
            return
        t0 = time.perf_counter()
        while True:
            m = Meter()
            with m:
                time.sleep(2.0)
            if m.other_cores < 0.15:
                break
            if time.perf_counter() - t0 > cls.limit:
                cls.gave_up += 1
                break
        cls.waited += time.perf_counter() - t0


def summary(samples: list[dict]) -> dict:
    times = [s["seconds"] for s in samples]
    best = min(range(len(times)), key=times.__getitem__)
    return {"best": times[best], "median": float(np.median(times)), "worst": max(times), "n": len(times),
            "own_cores": samples[best]["own_cores"], "other_cores": samples[best]["other_cores"],
            "other_cores_max": max(s["other_cores"] for s in samples), "all": times}


def maxrss_mib(who=resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0  # kilobytes on Linux


def vmhwm_mib() -> float:
    """This process's own peak RSS (``VmHWM``; NaN off Linux).  ``ru_maxrss`` is not: on Linux a
    child starts with its parent's maximum at the fork and keeps it through ``exec``."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _worker_memory() -> dict:  # runs on a Dask worker
    import resource as r

    return {"maxrss_mib": r.getrusage(r.RUSAGE_SELF).ru_maxrss / 1024.0, "vmhwm_mib": vmhwm_mib()}


# --- the study ----------------------------------------------------------------------------


def make_study(n_runs: int, t_final: float, dt: float):
    return load({"study": {"base": "example-1", "set": {"simulation.t_final": t_final, "simulation.dt": dt},
                           "vary": [{"key": "controller.c1", "range": [2.0, 5.0], "num": n_runs}]}})


def build_all(st) -> list[tuple]:
    """The study's runs as its command builds them: ``(run, loop, settings)`` in design order."""
    memo: dict = {}
    return [(r, *runs.build(st, r, memo)) for r in spec.runs(st, runs.uses_noise(st))]


def run_study(st, workers: int, chunk: int | None, scheduler: str | None = None):
    messages: list[str] = []
    df = study(st, workers=workers, scheduler=scheduler, chunk=chunk, quiet=True, report=False, progress=messages.append)
    return df, messages


def chunk_size(n_runs: int, workers: int, chunk: int | None, dask: bool = False) -> int:
    """The chunk size a study of ``n_runs`` uses (on Dask, chunks may be larger)."""
    return chunk or studies_pkg._chunk_size(n_runs, workers, studies_pkg.DASK_CHUNK_MAX if dask else studies_pkg.CHUNK_MAX)


# --- a local Dask cluster -----------------------------------------------------------------


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """``dask scheduler`` and ``n`` ``dask worker --nthreads 1`` processes on 127.0.0.1."""

    def __init__(self, n_workers: int):
        from distributed import Client

        self.logdir = Path(tempfile.mkdtemp(prefix="bench_study_dask_"))
        self.procs: list[subprocess.Popen] = []
        dask = str(Path(sys.executable).with_name("dask"))
        port = free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self.preload = ["--preload", studies_pkg.__name__]  # as docs/studies.md starts them
        self._start("scheduler", [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
                                     "--dashboard-address", "127.0.0.1:0", *self.preload])
        for i in range(n_workers):
            self._start(f"worker{i}", [dask, "worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                                       "--nworkers", "1", "--no-dashboard",
                                       "--dashboard-address", "127.0.0.1:0", *self.preload,
                                       "--name", f"bench-worker-{i}"])
        self.client = Client(self.address, timeout="60s")
        self.client.wait_for_workers(n_workers, timeout=120)
        import psutil

        self._psutil = psutil

    def _start(self, name: str, cmd: list[str]) -> None:
        log = open(self.logdir / f"{name}.log", "wb")
        self.procs.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                           start_new_session=True, env=os.environ.copy()))
        log.close()

    def workers(self) -> list[str]:
        return sorted(self.client.scheduler_info(n_workers=-1)["workers"])

    def cpu_seconds(self) -> float:
        """CPU seconds used so far by the scheduler, the workers and their children (still alive)."""
        total = 0.0
        for p in self.procs:
            try:
                root = self._psutil.Process(p.pid)
                for q in [root, *root.children(recursive=True)]:
                    c = q.cpu_times()
                    total += c.user + c.system
            except self._psutil.Error:
                pass
        return total

    def restart(self) -> None:
        self.client.restart(wait_for_workers=True, timeout=120)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close(timeout=10)
        for p in reversed(self.procs):  # the process groups this class started, by their ids
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait()

    def remove_logs(self) -> None:
        shutil.rmtree(self.logdir, ignore_errors=True)

    def logs(self) -> str:
        return "\n".join(f"--- {f.name}\n" + f.read_text(errors="replace")[-2000:] for f in sorted(self.logdir.glob("*.log")))


# --- parts --------------------------------------------------------------------------------


def part_local(args, say) -> dict:
    """Parts 1 to 3: the study, the serial loop, the prange batch, python-control."""
    st = make_study(args.runs, args.t_final, args.dt)
    n_steps, rec_every = round(args.t_final / args.dt), round(0.01 / args.dt)

    with Meter() as m_build:
        built = build_all(st)
    say(f"built {len(built)} loops in {m_build.seconds:.2f} s ({1e3 * m_build.seconds / len(built):.2f} ms per run)")
    cache_dir = Path(os.environ.get("FUZZYDOB_CACHE_DIR", "~/.cache/fuzzydob")).expanduser()
    had_cache = cache_dir.is_dir() and any(cache_dir.iterdir())
    with Meter() as m_warm:
        execute.warm(built[0][1], built[0][2])
    say(f"first run of the structure (compile or load, cache {'present' if had_cache else 'empty'}): {m_warm.seconds:.2f} s")
    with Meter() as m_pcomp:
        run_hand(hand_rows(np.array([3.5, 3.5])), args.dt, 20, rec_every)
    say(f"prange batch compiled in {m_pcomp.seconds:.2f} s; numba threads: {numba.get_num_threads()}, "
        f"layer: {numba.threading_layer()}")

    with Meter() as m_first:  # the first study of a process imports pandas and starts its machinery: untimed
        run_study(make_study(4, 10 * args.dt, args.dt), args.workers, None)
    say(f"a first, untimed study of 4 short runs (imports pandas...): {m_first.seconds:.2f} s")

    c1 = np.array([dict(r.values)["controller.c1"] for r, _, _ in built])
    P = hand_rows(c1)
    loops = [(loop, settings) for _, loop, settings in built]

    def do_study():
        return run_study(st, args.workers, args.chunk)[0]

    size = chunk_size(len(built), args.workers, args.chunk)
    chunks = [c for items in execute.group_by_structure(built).values() for c in execute.chunked(items, size)]

    def do_threads():  # the study's threads alone, on the loops built beforehand (as do_serial)
        return [row for rows in execute.local(st, chunks, args.workers) for row in rows]

    def do_serial():  # keeps y(T) only: as the study, no trajectory outlives its run
        return [float(simulate_run(loop, settings).final_state[0]) for loop, settings in loops]

    def do_prange():
        return run_hand(P, args.dt, n_steps, rec_every)

    fns = {"study": do_study, "threads": do_threads, "serial": do_serial, "prange": do_prange}
    samples = {k: [] for k in fns}
    out = {}
    for rep in range(args.repeat):
        for name, fn in fns.items():
            Idle.settle()
            with Meter() as m:
                out[name] = fn()
            samples[name].append(m.info())
            say(f"  repetition {rep + 1}/{args.repeat}: {name:<6} {m.seconds:8.3f} s  "
                f"(cores: this run {m.own_cores:.2f}, others {m.other_cores:.2f})")
    stats = {k: summary(v) for k, v in samples.items()}

    Idle.settle()
    with Meter() as m_hand1:  # the prange batch on one thread: its scaling
        numba.set_num_threads(1)
        try:
            run_hand(P, args.dt, n_steps, rec_every)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    say(f"  prange batch on 1 thread: {m_hand1.seconds:.3f} s")

    df, results = out["study"], out["serial"]
    finals, rms = out["prange"]
    ok_rows = int((df["status"] == "ok").sum())
    check = {
        "study_rows_ok": ok_rows,
        "study_vs_prange_rms_e1_max_abs_diff": float(np.max(np.abs(df["rms_e1_last10s"].to_numpy() - rms))),
        "serial_vs_prange_y_final_max_abs_diff": float(max(abs(y - f[0]) for y, f in zip(results, finals))),
    }

    # python-control on a few of the same loops, extrapolated to N
    import control

    picks = sorted({round(i * (len(built) - 1) / max(1, args.control_runs - 1)) for i in range(args.control_runs)})
    T = np.linspace(0.0, args.t_final, n_steps // rec_every + 1)
    kw = {"rtol": 1e-8, "atol": 1e-10}
    ctl = []
    for i in picks:
        loop = built[i][1]
        sys_ct = fuzzydob.to_nlsys(loop)
        Idle.settle()
        with Meter() as m:
            resp = control.input_output_response(sys_ct, T, 0, X0=loop.initial_state(), solve_ivp_method="RK45",
                                                 solve_ivp_kwargs=kw)
        ctl.append({"run": i, "c1": float(c1[i]), **m.info(),
                    "y_final_abs_diff_vs_prange": float(abs(resp.states[0, -1] - finals[i, 0]))})
        say(f"  python-control run {i} (c1 = {c1[i]:.4g}): {m.seconds:.2f} s (others {m.other_cores:.2f} cores)")
    per_run_ct = float(np.mean([c["seconds"] for c in ctl]))
    check["control_vs_prange_y_final_max_abs_diff"] = max(c["y_final_abs_diff_vs_prange"] for c in ctl)

    n = len(built)
    best = {k: stats[k]["best"] for k in stats}
    return {
        "runs": n, "chunk": chunk_size(n, args.workers, args.chunk), "workers": args.workers,
        "build_seconds": m_build.seconds, "first_run_seconds": m_warm.seconds, "first_study_seconds": m_first.seconds, "cache_present_before": had_cache,
        "prange_compile_seconds": m_pcomp.seconds, "numba_threads": numba.get_num_threads(),
        "timings": stats, "prange_one_thread": m_hand1.info(), "control": ctl,
        "control_per_run_seconds": per_run_ct, "control_extrapolated_seconds": per_run_ct * n,
        "ratios": {
            "study_throughput_vs_serial": best["serial"] / best["study"],
            "threads_alone_vs_serial": best["serial"] / best["threads"],
            "control_vs_study": per_run_ct * n / best["study"],
            "study_vs_prange": best["study"] / best["prange"],
            "serial_vs_prange_one_thread": best["serial"] / m_hand1.seconds,
            "prange_scaling": m_hand1.seconds / best["prange"],
        },
        "checks": check,
    }


def part_dask(args, cluster: Cluster, say) -> dict:
    """Part 4: the same study of M runs on the local Dask cluster and on local threads."""
    run_chunk = execute.run_chunk
    st = make_study(args.dask_runs, args.t_final, args.dt)
    size = chunk_size(args.dask_runs, args.workers, args.chunk, dask=True)
    design = spec.runs(st, runs.uses_noise(st))
    names = cluster.workers()
    with Meter() as m_warm:  # one warm-up chunk per worker: imports, cached machine code, the memo
        futs = [cluster.client.submit(run_chunk, st, design[k * size:(k + 1) * size], workers=[w],
                                      allow_other_workers=False, pure=False) for k, w in enumerate(names)]
        cluster.client.gather(futs)
    say(f"warm-up chunk of {size} runs on each of {len(names)} workers: {m_warm.seconds:.2f} s")
    timings = {"local": [], "dask": []}
    for rep in range(args.dask_repeat):
        for name in ("local", "dask"):
            Idle.settle()
            with Meter() as m:
                df, _ = run_study(st, args.workers, args.chunk, cluster.address if name == "dask" else None)
            timings[name].append({**m.info(), "ok": int((df["status"] == "ok").sum())})
            say(f"  repetition {rep + 1}/{args.dask_repeat}: {name:<5} {args.dask_runs} runs {m.seconds:8.2f} s "
                f"(cores: this run {m.own_cores:.2f}, others {m.other_cores:.2f})")
            if name == "local":
                ref = df["rms_e1_last10s"].to_numpy()
            else:
                same = bool(np.array_equal(ref, df["rms_e1_last10s"].to_numpy()))
    stats = {k: summary(v) for k, v in timings.items()}
    return {"runs": args.dask_runs, "chunk": size, "workers": len(names), "warmup_seconds": m_warm.seconds,
            "timings": stats, "tables_equal": same, "ratio_dask_vs_local": stats["dask"]["best"] / stats["local"]["best"]}


def part_memory(args, cluster: Cluster | None, say) -> dict:
    """Part 5: a study of many short runs in a fresh child process, locally and on Dask."""
    out = {"runs": args.memory_runs, "t_final": args.memory_t_final}
    modes = [("local", None)] + ([("dask", cluster)] if cluster is not None else [])
    for mode, cl in modes:
        if cl is not None:
            cl.restart()  # fresh worker processes: their peak is this study's alone
            before = cl.client.run(_worker_memory)
        child = {"runs": args.memory_runs, "t_final": args.memory_t_final, "dt": args.dt, "workers": args.workers,
                 "chunk": args.chunk, "scheduler": cl.address if cl is not None else None}
        Idle.settle()
        with Meter() as m:
            proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--memory-child", json.dumps(child)],
                                  capture_output=True, text=True, env=os.environ.copy())
        if proc.returncode != 0:
            raise RuntimeError(f"memory child ({mode}) failed:\n{proc.stderr[-3000:]}")
        res = json.loads(proc.stdout.strip().splitlines()[-1])
        entry = {**res, "process_seconds": m.seconds, "other_cores": m.other_cores}
        if cl is not None:
            after = cl.client.run(_worker_memory)
            entry["worker_memory_before"] = before
            entry["worker_maxrss_mib"] = {k: v["maxrss_mib"] for k, v in after.items()}
            entry["worker_vmhwm_mib"] = {k: v["vmhwm_mib"] for k, v in after.items()}
        out[mode] = entry
        workers = "" if cl is None else ", workers " + ", ".join(
            f"{v:.0f} (own {entry['worker_vmhwm_mib'][k]:.0f})" for k, v in entry["worker_maxrss_mib"].items()) + " MiB"
        say(f"  memory, {mode}: {args.memory_runs} runs of {args.memory_t_final:g} s in {res['study_seconds']:.1f} s; "
            f"peak RSS of the command {res['maxrss_mib']:.0f} MiB (its own, VmHWM: {res['vmhwm_mib']:.0f}; "
            f"ru_maxrss after imports {res['maxrss_after_import_mib']:.0f}; "
            f"RSS {res['rss_before_mib']:.0f} MiB before the study, {res['rss_after_mib']:.0f} after){workers}")
    return out


def memory_child(spec_json: str) -> int:
    """In a fresh process: the peak RSS of one study (the command's side)."""
    import psutil

    a = json.loads(spec_json)
    after_import = maxrss_mib()
    rss_before = psutil.Process().memory_info().rss / 2**20
    st = make_study(a["runs"], a["t_final"], a["dt"])
    t0 = time.perf_counter()
    df, _ = run_study(st, a["workers"], a["chunk"], a["scheduler"])
    print(json.dumps({"maxrss_mib": maxrss_mib(), "vmhwm_mib": vmhwm_mib(), "maxrss_after_import_mib": after_import,
                      "rss_before_mib": rss_before,
                      "rss_after_mib": psutil.Process().memory_info().rss / 2**20,
                      "study_seconds": time.perf_counter() - t0, "ok": int((df["status"] == "ok").sum())}))
    return 0


def part_profile(args, say) -> dict:
    """The study's per-run Python cost on short runs: its path (design, build, execute: simulate
    and metrics) in this thread under cProfile (the study's own threads escape the profiler)."""
    st = make_study(args.profile, args.profile_t_final, args.dt)
    built = build_all(st)
    execute.warm(built[0][1], built[0][2])
    runs.execute(st, built[:5])  # warm

    def path():
        b = build_all(st)
        runs.execute(st, b)

    Idle.settle()
    with Meter() as m_plain:
        path()
    with Meter() as m_study:
        run_study(st, 1, None)
    prof = cProfile.Profile()
    prof.enable()
    path()
    prof.disable()
    buf = io.StringIO()
    ps = pstats.Stats(prof, stream=buf)
    total = ps.total_tt
    top = []
    for (file, line, fn), (cc, nc, tt, ct, callers) in ps.stats.items():
        top.append({"function": f"{Path(file).name}:{line}({fn})", "calls": nc, "tottime": tt, "cumtime": ct})
    by_tot = sorted(top, key=lambda r: -r["tottime"])[:args.profile_top]
    by_cum = sorted(top, key=lambda r: -r["cumtime"])[:args.profile_top]
    n = len(built)
    say(f"profile: {n} runs of {args.profile_t_final:g} s; path {1e3 * m_plain.seconds / n:.2f} ms per run, "
        f"study(workers=1) {1e3 * m_study.seconds / n:.2f} ms per run, profiled {1e3 * total / n:.2f} ms per run")
    return {"runs": n, "t_final": args.profile_t_final, "path_ms_per_run": 1e3 * m_plain.seconds / n,
            "study_ms_per_run": 1e3 * m_study.seconds / n, "profiled_ms_per_run": 1e3 * total / n,
            "top_tottime": by_tot, "top_cumtime": by_cum}


# --- report -------------------------------------------------------------------------------


def _mark(ok: bool) -> str:
    return "met" if ok else "MISSED"


def report(res: dict) -> list[dict]:
    loc = res["local"]
    t, r = loc["timings"], loc["ratios"]
    n = loc["runs"]
    print(f"\nExample 1, {n} runs varying controller.c1 over [2, 5], t_final = {res['args']['t_final']:g} s, "
          f"dt = {res['args']['dt']:g} s; best of {t['study']['n']} interleaved repetition(s) "
          f"(study: {loc['workers']} threads, {loc['chunk']} runs per chunk)\n")
    rows = [
        ("study, local threads (workers=2)", n, t["study"]["best"], t["study"]["median"], t["study"]["own_cores"], t["study"]["other_cores"], 1.0),
        ("the study's threads alone (execute.local, loops prebuilt)", n, t["threads"]["best"], t["threads"]["median"], t["threads"]["own_cores"], t["threads"]["other_cores"], t["threads"]["best"] / t["study"]["best"]),
        ("loop of simulate.run, one process", n, t["serial"]["best"], t["serial"]["median"], t["serial"]["own_cores"], t["serial"]["other_cores"], t["serial"]["best"] / t["study"]["best"]),
        (f"python-control to_nlsys RK45 rtol 1e-8 ({len(loc['control'])} runs, extrapolated)", n, loc["control_extrapolated_seconds"], float("nan"), float("nan"),
         max(c["other_cores"] for c in loc["control"]), loc["control_extrapolated_seconds"] / t["study"]["best"]),
        ("hand-fused numba, prange batch", n, t["prange"]["best"], t["prange"]["median"], t["prange"]["own_cores"], t["prange"]["other_cores"], t["prange"]["best"] / t["study"]["best"]),
        ("hand-fused numba, prange batch on 1 thread", n, loc["prange_one_thread"]["seconds"], float("nan"), loc["prange_one_thread"]["own_cores"],
         loc["prange_one_thread"]["other_cores"], loc["prange_one_thread"]["seconds"] / t["study"]["best"]),
    ]
    if "dask" in res:
        d = res["dask"]
        dt_ = d["timings"]
        rows += [
            ("study, local threads, M runs", d["runs"], dt_["local"]["best"], dt_["local"]["median"], dt_["local"]["own_cores"], dt_["local"]["other_cores"], float("nan")),
            ("study, Dask 2 workers x 1 thread, M runs", d["runs"], dt_["dask"]["best"], dt_["dask"]["median"], dt_["dask"]["own_cores"], dt_["dask"]["other_cores"], d["ratio_dask_vs_local"]),
        ]
    print(f"| {'implementation':<62} | {'runs':>5} | {'best [s]':>9} | {'median [s]':>10} | {'runs/s':>8} | {'cores used':>10} | {'others':>6} | {'x study':>8} |")
    print(f"|{'-' * 64}|{'-' * 6}:|{'-' * 10}:|{'-' * 11}:|{'-' * 9}:|{'-' * 11}:|{'-' * 7}:|{'-' * 9}:|")
    for name, runs_, best, med, own, other, ratio in rows:
        fmt = lambda v, f: "" if not math.isfinite(v) else format(v, f)  # noqa: E731
        print(f"| {name:<62} | {runs_:>5} | {best:>9.3f} | {fmt(med, '.3f'):>10} | {runs_ / best:>8.1f} | {fmt(own, '.2f'):>10} | "
              f"{fmt(other, '.2f'):>6} | {fmt(ratio, '.2f'):>8} |")
    print("(x study: time / the study's time for the same runs; Dask row: Dask / local threads for M runs. "
          "'cores used': CPU of this run / wall; 'others': cores the rest of the machine used meanwhile)")

    targets = [
        {"name": "1. study throughput / loop of simulate.run", "value": r["study_throughput_vs_serial"], "target": f">= {TARGETS['serial']}",
         "met": r["study_throughput_vs_serial"] >= TARGETS["serial"]},
        {"name": "2. python-control (extrapolated) / study", "value": r["control_vs_study"], "target": f">= {TARGETS['control']:g}",
         "met": r["control_vs_study"] >= TARGETS["control"]},
        {"name": "3. study / prange hand-fused batch", "value": r["study_vs_prange"], "target": f"<= {TARGETS['prange']}",
         "met": r["study_vs_prange"] <= TARGETS["prange"]},
    ]
    if "dask" in res:
        v = res["dask"]["ratio_dask_vs_local"]
        targets.append({"name": f"4. Dask / local threads, {res['dask']['runs']} runs", "value": v, "target": f"<= {TARGETS['dask']}",
                        "met": v <= TARGETS["dask"]})
    if "memory" in res:
        mem = res["memory"]
        for mode in ("local", "dask"):
            if mode in mem:
                peak = max([mem[mode]["maxrss_mib"], *mem[mode].get("worker_maxrss_mib", {}).values()])
                targets.append({"name": f"5. peak RSS [MiB], {mem['runs']} runs of {mem['t_final']:g} s, {mode} (command{' and workers' if mode == 'dask' else ''})",
                                "value": peak, "target": f"< {TARGETS['memory_mib']:g}", "met": peak < TARGETS["memory_mib"]})
    print(f"\n| {'target':<76} | {'measured':>9} | {'target':>8} | {'':>6} |")
    print(f"|{'-' * 78}|{'-' * 10}:|{'-' * 9}:|{'-' * 8}|")
    for tg in targets:
        print(f"| {tg['name']:<76} | {tg['value']:>9.2f} | {tg['target']:>8} | {_mark(tg['met']):>6} |")

    print(f"\nOther numbers: building the {n} loops {loc['build_seconds']:.2f} s ({1e3 * loc['build_seconds'] / n:.2f} ms per run); "
          f"first run of the structure {loc['first_run_seconds']:.2f} s (cache {'present' if loc['cache_present_before'] else 'empty: a compile'}); "
          f"prange batch compile {loc['prange_compile_seconds']:.2f} s; a first study in the process (pandas import...) "
          f"{loc['first_study_seconds']:.2f} s, untimed; python-control {loc['control_per_run_seconds']:.2f} s per run.")
    print(f"Scaling on {loc['workers']} cores: the study {r['study_throughput_vs_serial']:.2f}x the serial loop "
          f"(its threads alone, loops prebuilt: {r['threads_alone_vs_serial']:.2f}x); the prange batch "
          f"{r['prange_scaling']:.2f}x its own 1-thread run; serial fuzzydob / 1-thread hand-fused {r['serial_vs_prange_one_thread']:.2f}x.")
    c = loc["checks"]
    print(f"Checks: {c['study_rows_ok']}/{n} study rows ok; |rms_e1_last10s study - prange| <= {c['study_vs_prange_rms_e1_max_abs_diff']:.1e}; "
          f"|y(T) serial - prange| <= {c['serial_vs_prange_y_final_max_abs_diff']:.1e}; "
          f"|y(T) python-control - prange| <= {c['control_vs_prange_y_final_max_abs_diff']:.1e}")
    if "dask" in res:
        d = res["dask"]
        print(f"Dask: warm-up chunk per worker {d['warmup_seconds']:.2f} s (excluded); {d['chunk']} runs per chunk; "
              f"tables equal to the local study's: {d['tables_equal']}")
    if "memory" in res:
        mem = res["memory"]
        for mode in ("local", "dask"):
            if mode in mem:
                e = mem[mode]
                w = "".join(f"; worker {k.rsplit(':', 1)[-1]} {v:.0f} MiB (own {e['worker_vmhwm_mib'][k]:.0f})"
                            for k, v in e.get("worker_maxrss_mib", {}).items())
                print(f"Memory ({mode}, {mem['runs']} runs of {mem['t_final']:g} s, study {e['study_seconds']:.1f} s): command peak "
                      f"{e['maxrss_mib']:.0f} MiB (own, VmHWM: {e['vmhwm_mib']:.0f} MiB; ru_maxrss after imports "
                      f"{e['maxrss_after_import_mib']:.0f} MiB; RSS {e['rss_before_mib']:.0f} MiB before the "
                      f"study, {e['rss_after_mib']:.0f} after){w}")
    if "profile" in res:
        p = res["profile"]
        print(f"\nPer-run Python cost of the study path, {p['runs']} runs of {p['t_final']:g} s: {p['path_ms_per_run']:.2f} ms per run "
              f"(study(workers=1): {p['study_ms_per_run']:.2f} ms); under cProfile {p['profiled_ms_per_run']:.2f} ms. Top by own time:")
        print(f"  {'function':<70} {'calls':>8} {'tottime ms/run':>15} {'cumtime ms/run':>15}")
        for row in p["top_tottime"]:
            print(f"  {row['function'][:70]:<70} {row['calls']:>8} {1e3 * row['tottime'] / p['runs']:>15.3f} {1e3 * row['cumtime'] / p['runs']:>15.3f}")
        print("  Top by cumulative time:")
        for row in p["top_cumtime"]:
            print(f"  {row['function'][:70]:<70} {row['calls']:>8} {1e3 * row['tottime'] / p['runs']:>15.3f} {1e3 * row['cumtime'] / p['runs']:>15.3f}")
    shared = max([t[k]["other_cores"] for k in t] + [c["other_cores"] for c in loc["control"]] + ([res["dask"]["timings"][k]["other_cores"] for k in ("local", "dask")] if "dask" in res else []))
    if shared > 0.25:
        print(f"\nWARNING: the rest of the machine used up to {shared:.2f} cores during the best timed sections: the ratios are not clean.")
    return targets


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=400, help="runs of the study of parts 1-3 (default 400)")
    p.add_argument("--t-final", type=float, default=30.0)
    p.add_argument("--dt", type=float, default=1e-3)
    p.add_argument("--workers", type=int, default=2, help="threads of the local study (default 2)")
    p.add_argument("--chunk", type=int, default=None, help="runs per chunk (default: the study's own choice)")
    p.add_argument("--repeat", type=int, default=3, help="interleaved repetitions of study / serial / prange (default 3)")
    p.add_argument("--control-runs", type=int, default=3, help="python-control runs timed and extrapolated (default 3)")
    p.add_argument("--dask-runs", type=int, default=1000, help="runs of the Dask comparison (default 1000; 0 skips it)")
    p.add_argument("--dask-repeat", type=int, default=1)
    p.add_argument("--memory-runs", type=int, default=10_000, help="runs of the memory study (default 10000; 0 skips it)")
    p.add_argument("--memory-t-final", type=float, default=1.0, help="t_final of the memory study's runs (default 1 s)")
    p.add_argument("--profile", type=int, default=300, help="short runs profiled for the per-run Python cost (default 300; 0 skips)")
    p.add_argument("--profile-t-final", type=float, default=0.1)
    p.add_argument("--profile-top", type=int, default=15)
    p.add_argument("--wait-idle", type=float, default=0.0, metavar="S",
                   help="before each timed section wait up to S seconds for the rest of the machine to go idle (default 0: no wait)")
    p.add_argument("--quick", action="store_true", help="a small version of everything (about 2-3 minutes)")
    p.add_argument("--json", help="also write the results to this file")
    p.add_argument("--memory-child", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.memory_child:
        return memory_child(args.memory_child)
    if args.quick:
        args.runs, args.repeat, args.control_runs = min(args.runs, 60), 1, 1
        args.dask_runs, args.memory_runs, args.profile = min(args.dask_runs, 200), min(args.memory_runs, 1000), min(args.profile, 200)

    import control
    import dask
    import distributed

    Idle.limit = args.wait_idle
    say = lambda msg: print(msg, flush=True)  # noqa: E731
    say(f"fuzzydob {fuzzydob.__version__}, numba {numba.__version__}, numpy {np.__version__}, dask {dask.__version__}, "
        f"distributed {distributed.__version__}, python-control {control.__version__}, Python {platform.python_version()}, "
        f"{platform.machine()}, {os.cpu_count()} cores; load average before: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    t_start = time.perf_counter()
    res: dict = {"args": vars(args), "env": {"fuzzydob": fuzzydob.__version__, "numba": numba.__version__, "numpy": np.__version__,
                                             "dask": dask.__version__, "python_control": control.__version__,
                                             "python": platform.python_version(), "cores": os.cpu_count(),
                                             "loadavg_before": os.getloadavg()}}
    say(f"\n== parts 1-3: {args.runs} runs of {args.t_final:g} s")
    res["local"] = part_local(args, say)
    cluster, clean = None, False
    try:
        if args.dask_runs > 0 or args.memory_runs > 0:
            say("\n== starting a local Dask cluster (1 scheduler, 2 workers x 1 thread)")
            with Meter() as m:
                cluster = Cluster(2)
            Meter.cluster = cluster
            say(f"cluster at {cluster.address} ready in {m.seconds:.1f} s")
        if args.dask_runs > 0:
            say(f"\n== part 4: {args.dask_runs} runs, Dask against local threads")
            res["dask"] = part_dask(args, cluster, say)
        if args.memory_runs > 0:
            say(f"\n== part 5: peak memory, {args.memory_runs} runs of {args.memory_t_final:g} s")
            res["memory"] = part_memory(args, cluster, say)
    except BaseException:
        if cluster is not None:
            print(cluster.logs(), file=sys.stderr)
        raise
    else:
        clean = True
    finally:
        Meter.cluster = None
        if cluster is not None:
            cluster.close()
            if clean:
                cluster.remove_logs()  # kept (and printed) when something failed
    if args.profile > 0:
        say(f"\n== the study's per-run Python cost: {args.profile} runs of {args.profile_t_final:g} s under cProfile")
        res["profile"] = part_profile(args, say)
    res["targets"] = report(res)
    res["wall_seconds"] = time.perf_counter() - t_start
    res["idle_wait"] = {"limit": Idle.limit, "waited_seconds": Idle.waited, "gave_up": Idle.gave_up}
    if Idle.limit > 0:
        print(f"waited {Idle.waited:.0f} s in all for the machine to go idle; gave up waiting {Idle.gave_up} time(s)")
    res["env"]["loadavg_after"] = os.getloadavg()
    print(f"\nwhole benchmark: {res['wall_seconds']:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
