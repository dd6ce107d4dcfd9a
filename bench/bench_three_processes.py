"""Three processes started together on an empty kernel cache: the CPU they spend against one cold
run and two warm ones.

For each method (``rk4``, the default, and ``dopri5``): on an empty ``FUZZYDOB_CACHE_DIR``, one
``fuzzydob run --example 1 --method M --out DIR`` (cold: it compiles the structure), then two
more on that cache (warm: they load it); on another empty cache, three of the same command started
at once.  The CPU time of each process (user + system, of the process and its children, from
``os.wait4``) is summed.  The target: the three together spend at most 1.2x the CPU of one cold
run plus two warm ones, which holds when only one of them compiles and the others wait for it
(the cache's lock) rather than compiling too.  The package's solvers are built first (one
``rk4`` and one ``dopri5`` run on throwaway caches), as after any first use of the installation.
Run:  python bench/bench_three_processes.py [--rounds 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

EXE = str(Path(sys.executable).with_name("fuzzydob"))


def start(method: str, cache: str, out: str) -> subprocess.Popen:
    return subprocess.Popen([EXE, "run", "--example", "1", "--method", method, "--out", out],
                            env={**os.environ, "FUZZYDOB_CACHE_DIR": cache}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def finish(procs: list[subprocess.Popen]) -> list[float]:
    """The CPU seconds of each process (with its children), waited for."""
    cpu = {}
    for p in procs:
        _, status, usage = os.wait4(p.pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"{' '.join(p.args)} failed")
        cpu[p.pid] = usage.ru_utime + usage.ru_stime
        p.returncode = 0
    return [cpu[p.pid] for p in procs]


def measure(method: str, tmp: Path, label: str) -> dict:
    serial_cache, together_cache = str(tmp / f"{label}-serial"), str(tmp / f"{label}-together")
    t0 = time.perf_counter()
    serial = [finish([start(method, serial_cache, str(tmp / f"{label}-s{i}"))])[0] for i in range(3)]
    t_serial = time.perf_counter() - t0
    t0 = time.perf_counter()
    together = finish([start(method, together_cache, str(tmp / f"{label}-t{i}")) for i in range(3)])
    t_together = time.perf_counter() - t0
    return {"cold": serial[0], "warm": serial[1:], "together": together, "ratio": sum(together) / sum(serial),
            "wall_serial": t_serial, "wall_together": t_together}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--json")
    args = p.parse_args()
    print(f"Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores\n", flush=True)
    results: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for method in ("rk4", "dopri5"):  # the package's solvers, built once
            finish([start(method, str(tmp / f"build-{method}"), str(tmp / f"build-out-{method}"))])
        for r in range(args.rounds):
            for method in ("rk4", "dopri5"):
                results.setdefault(method, []).append(measure(method, tmp, f"{method}-{r}"))
    print(f"{'method':8s} {'cold [s]':>9s} {'warm [s]':>14s} {'three together [s]':>24s} {'ratio':>7s}  (CPU seconds; target <= 1.2)")
    for method, rounds in results.items():
        for m in rounds:
            print(f"{method:8s} {m['cold']:9.2f} {' '.join(f'{w:.2f}' for w in m['warm']):>14s} "
                  f"{' '.join(f'{c:.2f}' for c in m['together']):>24s} {m['ratio']:7.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
