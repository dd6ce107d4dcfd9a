"""Whether the source passes still pay: the engine with and without pasting kernels in
(``engine/inline.py``) and folding constants (``engine/specialise.py``), side by side.

Four builds of the same structures, each in its own empty kernel cache (``FUZZYDOB_CACHE_DIR``),
the package's solvers built beforehand:

* ``pasted and folded``: the engine as it is;
* ``folded only``: the kernels called, not pasted (numba inlines them itself, ``inline="always"``,
  or LLVM does);
* ``pasted only``: pasted, nothing folded (numba prunes the branches its constants rule out);
* ``neither``.

For each build, in a new process on its empty cache (``--cold-rounds`` rounds, the builds in turn,
the least kept): the first ``simulate`` of Example 1 (the shipped file, as ``fuzzydob run --example
1`` builds it: state-gain observer, 30 s) with RK4 minus a warm one (the structure's compile: its
entries, which serve every method), then the first with dopri5 (which compiles nothing more), and
the lines of the generated right-hand side.  Then ``--rounds`` rounds of new processes on the warm
caches, the builds in turn within each round: the best of ``--repeat`` runs of each method.  Every build must give the same
``result.data`` as the engine's, bit for bit (checked, and printed).  Needs nothing beyond fuzzydob.
Run:  python bench/bench_passes.py [--repeat 15] [--rounds 3] [--cold-rounds 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

BUILDS = ("pasted and folded", "folded only", "pasted only", "neither")

_CHILD = """
import ast, copy, hashlib, json, sys, time
import fuzzydob
from fuzzydob.engine import cache, codegen, inline, specialise
from fuzzydob.io import config
from fuzzydob.paper import experiment_file

build, repeat, cold = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "cold"
paste, fold = build in ("pasted and folded", "pasted only"), build in ("pasted and folded", "folded only")

def plain_variant(source, function, name, known):
    # evaluate_held as a copy of evaluate, nothing folded: numba prunes `mode is None` itself
    tree = ast.parse(source)
    node = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == function)
    twin = copy.deepcopy(node)
    twin.name = name
    lines = source.split("\\n")
    lines[node.end_lineno:node.end_lineno] = ["", ""] + ast.unparse(twin).split("\\n")
    return "\\n".join(lines)

def passes(source, kernels):
    if paste:
        source = inline.expand(source, codegen._INLINED_INTO, codegen._callees(kernels))
    if fold:
        source = specialise.variant(source, "evaluate", "evaluate_held", {"mode": "not None"})
        return specialise.fold(source, codegen._INLINED_INTO, known={"evaluate": {"mode": None}})
    return plain_variant(source, "evaluate", "evaluate_held", {})

codegen._pasted_and_folded = passes
if not fold:  # the solvers' copies too
    specialise.fold = lambda source, functions=None, known=None: source

loop, _ = config.load(experiment_file(1))
out = {}
for method in ("rk4", "dopri5"):
    t0 = time.perf_counter(); r = fuzzydob.simulate(loop, 30.0, method=method); first = time.perf_counter() - t0
    t0 = time.perf_counter(); fuzzydob.simulate(loop, 30.0, method=method); warm = time.perf_counter() - t0
    out[method] = {"first": first, "compile": first - warm, "data": hashlib.sha256(r.data.tobytes()).hexdigest()}
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter(); fuzzydob.simulate(loop, 30.0, method=method); times.append(time.perf_counter() - t0)
    out[method]["best"] = min(times)
rhs = next(cache.cache_dir().glob("*rhs*.py"))
out["lines"] = sum(1 for line in rhs.read_text().splitlines() if line.strip() and not line.lstrip().startswith("#"))
print(json.dumps(out))
"""


def child(build: str, folder: str, repeat: int, cold: bool) -> dict:
    env = {**os.environ, "FUZZYDOB_CACHE_DIR": folder}
    done = subprocess.run([sys.executable, "-c", _CHILD, build, str(repeat), "cold" if cold else "warm"], env=env,
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{build}: the child failed:\n{done.stderr}")
    return json.loads(done.stdout.splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=15, help="runs per method in each warm process (the best is kept)")
    p.add_argument("--rounds", type=int, default=3, help="rounds of warm processes, the builds in turn")
    p.add_argument("--cold-rounds", type=int, default=2, help="rounds of processes on empty caches")
    p.add_argument("--json", help="also write the results to this file")
    a = p.parse_args()
    import fuzzydob

    loop = fuzzydob.paper_example(1)
    for method in ("rk4", "dopri5"):  # the package's solvers built (on their first run): only the structures compile below
        fuzzydob.simulate(loop, 0.01, method=method)
    print(f"fuzzydob {fuzzydob.__version__}, Python {platform.python_version()}, {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        folders = {b: str(Path(tmp) / hashlib.sha1(b.encode()).hexdigest()[:8]) for b in BUILDS}
        cold = {}
        for k in range(a.cold_rounds):  # each round on empty caches, the builds in turn: the least compile is kept
            for b in BUILDS:
                folder = f"{folders[b]}-{k}"
                got = child(b, folder, 1, cold=True)
                if b not in cold or got["rk4"]["compile"] < cold[b]["rk4"]["compile"]:
                    cold[b] = {**got, "folder": folder}
        folders = {b: cold[b]["folder"] for b in BUILDS}
        warm = {b: {"rk4": [], "dopri5": []} for b in BUILDS}
        for _ in range(a.rounds):
            for b in BUILDS:
                got = child(b, folders[b], a.repeat, cold=False)
                for method in ("rk4", "dopri5"):
                    warm[b][method].append(got[method]["best"])
                    if got[method]["data"] != cold["pasted and folded"][method]["data"]:
                        raise SystemExit(f"{b}, {method}: result.data differs from the engine's")
    rows = []
    base = {m: min(warm["pasted and folded"][m]) for m in ("rk4", "dopri5")}
    for b in BUILDS:
        row = {"build": b, "lines": cold[b]["lines"], "structure compile [s]": cold[b]["rk4"]["compile"],
               "compile / engine's": cold[b]["rk4"]["compile"] / cold["pasted and folded"]["rk4"]["compile"],
               "then dopri5's first run [s]": cold[b]["dopri5"]["first"]}
        for m in ("rk4", "dopri5"):
            row[f"{m} run [ms]"] = 1e3 * min(warm[b][m])
            row[f"{m} run / engine"] = min(warm[b][m]) / base[m]
            row[f"{m} identical"] = cold[b][m]["data"] == cold["pasted and folded"][m]["data"]
        rows.append(row)
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for row in rows:
        print("| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in row.values()) + " |")
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": rows, "warm": warm}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
