"""Where a new structure's compile goes: the engine's build against variants of it, side by side.

The structure of ``fuzzydob run --example 1`` (its shipped file) is generated once into a cache
folder; then, for each variant and round, its generated files are copied into a fresh folder (no
numba cache files), the variant's edit is made to the right-hand side, and a new process loads the
experiment file and times its first ``simulate`` (the entries compile), the best of 15 warm RK4
and dopri5 runs, and hashes ``result.data``.  The variants:

- ``engine``: the engine's build, unedited;
- ``numba-inline``: ``evaluate_held`` with numba's ``inline="always"`` at its one call site, in
  place of LLVM's ``forceinline``;
- ``opt2``, ``opt1``, ``opt0``: the engine's build under ``NUMBA_OPT`` 2, 1, 0;
- ``uncached-rhs``: the right-hand side's functions with ``cache=False`` (numba then writes only
  the entries' machine code).

``--profile``: one more first run of the engine's build under ``cProfile``, and the shares of it
spent in llvmlite's calls and in numba comparing and hashing its compile flags, with the number of
call sites numba typed.

Run:  python bench/bench_compile_probes.py [--rounds 2] [--profile]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

FORCEINLINE = "@njit(cache=True, _nrt=False, forceinline=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)"

CHILD = r"""
import hashlib, json, sys, time
import fuzzydob
from fuzzydob.io import config
from fuzzydob.paper import experiment_file
loop, _ = config.load(experiment_file(1))
t = time.perf_counter()
r = fuzzydob.simulate(loop, 30.0)
first = time.perf_counter() - t
def best(**kw):
    out = float("inf")
    for _ in range(15):
        t = time.perf_counter(); fuzzydob.simulate(loop, 30.0, **kw); out = min(out, time.perf_counter() - t)
    return out
d5 = fuzzydob.simulate(loop, 30.0, method="dopri5")
print(json.dumps({"first": first, "rk4_ms": best() * 1e3, "dopri5_ms": best(method="dopri5") * 1e3,
                  "hash": hashlib.sha256(r.data.tobytes() + d5.data.tobytes()).hexdigest()[:16]}))
"""

PROFILE = r"""
import cProfile, json, pstats
import fuzzydob
from fuzzydob.io import config
from fuzzydob.paper import experiment_file
loop, _ = config.load(experiment_file(1))
pr = cProfile.Profile(); pr.enable(); fuzzydob.simulate(loop, 30.0); pr.disable()
stats = pstats.Stats(pr).stats
total = sum(v[2] for v in stats.values())
def tot(file_part, name):
    return sum(v[2] for k, v in stats.items() if file_part in k[0] and k[2] == name)
def cum(file_part, name):
    return max((v[3] for k, v in stats.items() if file_part in k[0] and k[2] == name), default=0.0)
typed = sum(v[1] for k, v in stats.items() if k[0].endswith("types/functions.py") and k[2] == "get_call_type")
print(json.dumps({"total": total, "llvmlite": tot("llvmlite/binding/ffi.py", "__call__"),
                  "flags": cum("numba/core/targetconfig.py", "__eq__") + cum("numba/core/targetconfig.py", "__hash__"),
                  "typed_calls": typed}))
"""


def _edit(folder: Path, variant: str) -> None:
    rhs = next(folder.glob("fuzzydob_rhs_*.py"))
    text = rhs.read_text()
    if variant == "numba-inline":  # the second forceinline is evaluate_held's, the variant the entries call
        i = text.rindex(FORCEINLINE, 0, text.index("def evaluate_held("))
        text = text[:i] + FORCEINLINE.replace("forceinline=True", 'inline="always"') + text[i + len(FORCEINLINE):]
    elif variant == "uncached-rhs":
        text = text.replace("@njit(cache=True, _nrt=False, forceinline=True", "@njit(cache=False, _nrt=False, forceinline=True")
        text = text.replace('@njit(cache=True, _nrt=False, inline="always")', '@njit(cache=False, _nrt=False, inline="always")')
    rhs.write_text(text)


def _run(script: str, cache: Path, opt: str | None = None) -> dict:
    env = {**os.environ, "FUZZYDOB_CACHE_DIR": str(cache)}
    if opt is not None:
        env["NUMBA_OPT"] = opt
    done = subprocess.run([sys.executable, "-c", script], env=env, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--profile", action="store_true")
    p.add_argument("--json")
    args = p.parse_args()
    variants = {"engine": None, "numba-inline": None, "opt2": "2", "opt1": "1", "opt0": "0", "uncached-rhs": None}
    print(f"Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores; {args.rounds} round(s)\n")
    results: dict = {v: [] for v in variants}
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / "generated"
        _run(CHILD, source)  # writes the structure's generated files (and compiles them once)
        for _ in range(args.rounds):
            for variant, opt in variants.items():
                folder = Path(tmp) / variant
                shutil.rmtree(folder, ignore_errors=True)
                folder.mkdir()
                for f in source.glob("*.py"):
                    shutil.copy(f, folder)
                _edit(folder, variant)
                results[variant].append(_run(CHILD, folder, opt))
        profile = None
        if args.profile:
            folder = Path(tmp) / "profile"
            folder.mkdir()
            for f in source.glob("*.py"):
                shutil.copy(f, folder)
            profile = _run(PROFILE, folder)
    reference = results["engine"][0]["hash"]
    print(f"| {'build':<14} | {'first run [s]':>20} | {'RK4 run [ms]':>16} | {'dopri5 run [ms]':>16} | result.data |")
    print(f"|{'-' * 16}|{'-' * 21}:|{'-' * 17}:|{'-' * 17}:|---|")
    for variant, rs in results.items():
        same = "the same bits" if all(r["hash"] == reference for r in rs) else "DIFFERENT"
        cells = [", ".join(f"{r[k]:.2f}" for r in rs) for k in ("first", "rk4_ms", "dopri5_ms")]
        print(f"| {variant:<14} | {cells[0]:>20} | {cells[1]:>16} | {cells[2]:>16} | {same} |")
    if profile:
        print(f"\nthe engine's first run under cProfile: {profile['total']:.2f} s, of it llvmlite's calls "
              f"{profile['llvmlite'] / profile['total']:.0%}, numba comparing and hashing compile flags "
              f"{profile['flags'] / profile['total']:.0%}; {profile['typed_calls']:,} call sites typed")
    if args.json:
        Path(args.json).write_text(json.dumps({"results": results, "profile": profile}, indent=1))
    ok = all(r["hash"] == reference for rs in results.values() for r in rs)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
