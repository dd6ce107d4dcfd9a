"""A study whose observer takes four values, on an empty kernel cache against the same study warm.

``fuzzydob study --example 1 --vary observer=state-gain,set-invariance,constant-gain,none`` (four
structures, one 30 s RK4 run each, two workers), as a new process: first on an empty kernel cache
(``FUZZYDOB_CACHE_DIR``; the package's compiled code built beforehand, as by ``fuzzydob
warmup``), then ``--repeat`` times on the cache it filled (the best is kept), each into a fresh
output folder.  With ``--against OTHER/src`` the same for another checkout, the rounds alternating
between the two, so the ratios compare on the same machine.  Wall time of each process.
Run:  python bench/bench_cold_study.py [--against OTHER/src] [--rounds 2] [--repeat 3] [--json FILE]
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

OBSERVERS = "state-gain,set-invariance,constant-gain,none"
_BUILD = """
import fuzzydob
[fuzzydob.simulate(fuzzydob.paper_example(1), 0.01, method=m) for m in ("rk4", "dopri5")]
try:  # what fuzzydob warmup builds; a checkout from before the generic right-hand side has none
    from fuzzydob.engine import generic
except ImportError:
    generic = None
if generic is not None:
    generic.build()
"""


def _process(src: Path, cache: str, out: str) -> float:
    env = {**os.environ, "PYTHONPATH": str(src), "FUZZYDOB_CACHE_DIR": cache}
    cmd = [sys.executable, "-m", "fuzzydob.front.cli", "study", "--example", "1", "--vary", f"observer={OBSERVERS}",
           "--workers", "2", "--quiet", "--out", out]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, default=Path(__file__).resolve().parent.parent / "src")
    p.add_argument("--against", type=Path, help="the src folder of another checkout, measured in turn")
    p.add_argument("--rounds", type=int, default=2, help="rounds, each on a new empty cache")
    p.add_argument("--repeat", type=int, default=3, help="warm processes per round (the best is kept)")
    p.add_argument("--json")
    a = p.parse_args()
    trees = {"tree": a.tree.resolve(), **({"against": a.against.resolve()} if a.against else {})}
    print(f"Python {platform.python_version()}, {os.cpu_count()} cores; {', '.join(f'{k} {v}' for k, v in trees.items())}\n")
    with tempfile.TemporaryDirectory() as tmp:
        for label, src in trees.items():  # the package's solvers built, in a throwaway cache
            subprocess.run([sys.executable, "-c", _BUILD], check=True, capture_output=True,
                           env={**os.environ, "PYTHONPATH": str(src), "FUZZYDOB_CACHE_DIR": f"{tmp}/build-{label}"})
        rows = []
        for r in range(a.rounds):
            for label, src in trees.items():
                cache = f"{tmp}/cache-{label}-{r}"
                cold = _process(src, cache, f"{tmp}/out-{label}-{r}-cold")
                warm = min(_process(src, cache, f"{tmp}/out-{label}-{r}-{k}") for k in range(a.repeat))
                rows.append({"tree": label, "round": r + 1, "cold": cold, "warm": warm, "ratio": cold / warm})
    print("| tree | round | empty cache [s] | warm, best [s] | empty / warm |")
    print("|---|---:|---:|---:|---:|")
    for row in rows:
        print(f"| {row['tree']} | {row['round']} | {row['cold']:.2f} | {row['warm']:.2f} | {row['ratio']:.2f}x |")
    for label in trees:
        best = min(row["ratio"] for row in rows if row["tree"] == label)
        print(f"{label}: empty / warm at best {best:.2f}x (target <= 1.5x)")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
