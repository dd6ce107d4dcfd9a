"""What compiling the adaptive solver once per installation saves and costs, against another checkout.

The same measurements, as separate processes, on two source folders: this checkout's ``src``
(``--tree``) and another one's (``--against``, e.g. a worktree of the commit before the change):

* cold: an empty kernel cache (``FUZZYDOB_CACHE_DIR``), the first ``simulate(loop, 30.0,
  method="dopri5")`` of Example 1 (state-gain observer) in a new process, then, in the same
  process, the first of a second structure (Example 1 with the constant-gain observer), and of a
  third (Example 2, state-gain) with RK4 and then with dopri5 (where the fixed-step solvers are
  compiled once too, the dopri5 run finds the structure's entries compiled).  For a
  tree whose solver is compiled once (it has ``engine/solvers/_solvers.py``, or before the fixed-step
  solvers joined it ``_adaptive_solver.py``), twice: with
  the solver's own cache absent (the process acts as where the package's folder is read-only, so
  the solver's copy is compiled in the empty kernel cache: the same build as the first run after
  installing) and present (the package's solver built beforehand);
* warm: a new process on that cache, the same two first runs, then the per-run time of the
  solver: the best of ``--repeat`` runs of Example 1 (``rtol = 1e-6``, recording every 0.01 s),
  which shows what the calls through addresses cost against a solver with the right-hand side
  inlined.  The warm processes alternate between the trees ``--rounds`` times.

With ``--identical``, also the results of both trees, bit for bit: ``result.data`` and the events
table of Example 1 (state-gain) and Example 2 (set-invariance), and the files of ``fuzzydob run
--example 1|2 --method dopri5`` and ``--method rk4``.  Needs nothing beyond fuzzydob.  Times are the wall time of each call (``time.perf_counter``).
Run:  python bench/bench_compile_once.py --against OTHER/src [--tree src] [--repeat 15] [--rounds 2] [--identical] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_CHILD = """
import json, sys, time
import fuzzydob
from fuzzydob.engine import cache
if {read_only}:  # the package's folder taken as read-only: the solver is a copy in the kernel cache
    cache.why_unwritable = lambda folder: "as if read-only"
loops = {{"example 1": fuzzydob.paper_example(1, observer="state-gain"),
          "example 1, constant-gain": fuzzydob.paper_example(1, observer="constant-gain")}}
out = {{}}
for name, loop in loops.items():
    t0 = time.perf_counter()
    fuzzydob.simulate(loop, 30.0, method="dopri5")
    out[name] = time.perf_counter() - t0
loop2 = fuzzydob.paper_example(2, observer="state-gain")  # a third structure: RK4 first, then dopri5
for name, method in (("example 2, rk4", "rk4"), ("then example 2, dopri5", "dopri5")):
    t0 = time.perf_counter()
    fuzzydob.simulate(loop2, 30.0, method=method)
    out[name] = time.perf_counter() - t0
times = []
for _ in range({repeat}):
    t0 = time.perf_counter()
    fuzzydob.simulate(loops["example 1"], 30.0, method="dopri5", rtol=1e-6)
    times.append(time.perf_counter() - t0)
out["per run"] = min(times) if times else None
print(json.dumps(out))
"""


_SAVE = """
import os, subprocess, sys
import numpy as np
import fuzzydob
out = sys.argv[1]
arrays = {}
for name, (example, observer) in {"example 1, state-gain": (1, "state-gain"), "example 2, set-invariance": (2, "set-invariance")}.items():
    r = fuzzydob.simulate(fuzzydob.paper_example(example, observer), 30.0, method="dopri5")
    arrays[name + ": data"] = np.asarray(r.data)
    for key, column in r.events.items():
        column = np.asarray(column)
        arrays[f"{name}: events {key}"] = column.astype(str) if column.dtype == object else column
np.savez(os.path.join(out, "api.npz"), **arrays)
exe = os.path.join(os.path.dirname(sys.executable), "fuzzydob")
for example in ("1", "2"):
    for method in ("dopri5", "rk4"):
        subprocess.run([exe, "run", "--example", example, "--method", method, "--out", os.path.join(out, f"run{example}-{method}")],
                       check=True, capture_output=True)
"""


def identical(runs: dict[str, tuple[Path, str]], tmp: str) -> list[str]:
    """What differs between the trees' results: ``result.data`` and the events table of Example 1
    (state-gain) and Example 2 (set-invariance), bit for bit, and the files of ``fuzzydob run
    --example 1|2 --method dopri5`` and ``rk4`` (a PDF but for its creation date)."""
    folders = {}
    for label, (src, cache_dir) in runs.items():
        folders[label] = Path(tmp) / f"results-{label}"
        folders[label].mkdir()
        subprocess.run([sys.executable, "-c", _SAVE, str(folders[label])], check=True, capture_output=True,
                       env={**os.environ, "PYTHONPATH": str(src), "FUZZYDOB_CACHE_DIR": cache_dir})
    a, b = (folders[label] for label in runs)
    differ = []
    with np.load(a / "api.npz") as x, np.load(b / "api.npz") as y:
        if sorted(x.files) != sorted(y.files):
            differ.append(f"the arrays: {sorted(set(x.files) ^ set(y.files))}")
        for key in sorted(set(x.files) & set(y.files)):
            u, v = x[key], y[key]
            same = u.shape == v.shape and (np.array_equal(u.view(np.uint64), v.view(np.uint64)) if u.dtype == np.float64
                                           else np.array_equal(u, v))
            if not same:
                differ.append(key)
    for f in sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name != "api.npz"):
        one, two = (a / f).read_bytes(), (b / f).read_bytes() if (b / f).is_file() else None
        if f.suffix == ".pdf" and two is not None:
            one, two = (re.sub(rb"/CreationDate \(D:\d+Z\)", b"", data) for data in (one, two))
        if one != two:
            differ.append(str(f))
    return differ


def child(src: Path, cache_dir: str, read_only: bool = False, repeat: int = 0) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src), "FUZZYDOB_CACHE_DIR": cache_dir}
    code = _CHILD.format(read_only=read_only, repeat=repeat)
    done = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.splitlines()[-1])


def compiled_once(src: Path) -> bool:
    solvers = src / "fuzzydob" / "engine" / "solvers"
    return (solvers / "_solvers.py").is_file() or (solvers / "_adaptive_solver.py").is_file()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, default=Path(__file__).resolve().parent.parent / "src")
    p.add_argument("--against", type=Path, required=True, help="the src folder of the checkout to compare with")
    p.add_argument("--repeat", type=int, default=15)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--identical", action="store_true", help="also check that both trees' results (dopri5, and the run command's with RK4) are the same, bit for bit")
    p.add_argument("--json")
    args = p.parse_args()
    trees = {"against": args.against.resolve(), "tree": args.tree.resolve()}
    print(f"Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores; "
          f"--against {args.against}, --tree {args.tree}\n")
    results: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        caches = {}
        for label, src in trees.items():
            variants = [("solver's cache absent", True), ("solver's cache present", False)] if compiled_once(src) else [("", False)]
            for variant, read_only in variants:
                if variant == "solver's cache present":  # build the package's solver first, in a throwaway cache
                    child(src, f"{tmp}/{label}-build")
                name = f"{label} {variant}".strip()
                caches[name] = (src, f"{tmp}/{name}", read_only)
                results[name] = {"cold": child(src, caches[name][1], read_only)}
        for r in range(args.rounds):
            for name, (src, cache_dir, read_only) in caches.items():
                results[name][f"warm {r + 1}"] = child(src, cache_dir, read_only, args.repeat)
        if args.identical:
            last = {label: caches[[n for n in caches if n.startswith(label)][-1]][:2] for label in ("against", "tree")}
            differ = identical(last, tmp)  # each tree's last cache (its solvers' cache present, where it has them)
            print("the results of both trees: " + (f"DIFFER in {', '.join(differ)}" if differ else "the same, bit for bit") + "\n")
    print(f"| {'tree, cache':<36} | {'first example 1 [s]':>19} | {'then constant-gain [s]':>22} | "
          f"{'example 2, rk4 [s]':>18} | {'then its dopri5 [s]':>19} | {'per run [ms]':>12} |")
    print(f"|{'-' * 38}|{'-' * 20}:|{'-' * 23}:|{'-' * 19}:|{'-' * 20}:|{'-' * 13}:|")
    for name, res in results.items():
        for when, t in res.items():
            per = f"{t['per run'] * 1e3:.2f}" if t["per run"] is not None else ""
            print(f"| {name + ', ' + when:<36} | {t['example 1']:>19.2f} | {t['example 1, constant-gain']:>22.2f} | "
                  f"{t['example 2, rk4']:>18.2f} | {t['then example 2, dopri5']:>19.2f} | {per:>12} |")
    mine, theirs = ([n for n in results if n.startswith(label)][-1] for label in ("tree", "against"))
    per = {n: min(t["per run"] for w, t in results[n].items() if w != "cold") for n in (theirs, mine)}
    print(f"\nper run, best of the warm rounds: tree {per[mine] * 1e3:.2f} ms / against {per[theirs] * 1e3:.2f} ms "
          f"= {per[mine] / per[theirs]:.3f}x")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
