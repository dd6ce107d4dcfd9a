"""Speed of fuzzydob against the alternatives, side by side in one process.

Example 1 of the paper (state-gain observer, diagonal rule base, 30 s, dt = 1e-3) through:

* fuzzydob: ``simulate`` (fixed-step RK4, the compiled loop);
* python-control: the same closed loop as an ``nlsys`` (its right-hand side is the plain numpy
  ``ClosedLoop.rhs``), simulated by ``input_output_response`` (scipy RK45, tight tolerances);
* scipy: ``solve_ivp`` with LSODA and the same Python right-hand side;
* a hand-fused numba loop written only for this benchmark (``handfused.py``): the practical limit;
* fuzzydob's generic right-hand side (``engine/generic.py``), what a structure's first runs in a
  process use, against the structure's own code that ``simulate`` then runs.

Every alternative must reach fuzzydob's final output to 1e-6.  fuzzydob and the hand-fused loop
are timed in at least 30 interleaved repetitions (best, median and spread of each, and the ratio
of the best times).  Then, as separate processes: the compile time of every structure that
``fuzzydob reproduce`` uses, on an empty kernel cache; numba's time in each compiler pass for the
structure of ``fuzzydob run --example 1``; that command on an empty cache against the same
command warm, with RK4 and with ``--method dopri5``; and ``fuzzydob reproduce``.  ``--only-cli``:
the processes alone, without the library side by side.

Run:  python bench/bench_example1.py [--t-final 30] [--repeat 30] [--skip-cli | --only-cli] [--json FILE]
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

import numpy as np

import control
import numba
import scipy
from scipy.integrate import solve_ivp

import fuzzydob
from fuzzydob.engine import generic
from fuzzydob.engine.solvers import fixed


import handfused  # noqa: E402  (beside this script: running it puts its folder first on sys.path)

TOL = 1e-6


def timed_once(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def interleaved(fns: dict, repeat: int) -> dict[str, list[float]]:
    """Wall times of each function, called in turn ``repeat`` times (after one untimed call each),
    so that both see the same state of the machine."""
    for fn in fns.values():
        fn()
    times = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return times


def run_library_side_by_side(t_final: float, dt: float, repeat: int) -> tuple[list[dict], dict]:
    loop = fuzzydob.paper_example(1, observer="state-gain", basis="diagonal")
    s0 = loop.initial_state()
    n_steps = round(t_final / dt)
    rows = []

    ours = lambda: fuzzydob.simulate(loop, t_final=t_final, dt=dt)  # noqa: E731
    hand = lambda: handfused.simulate(handfused.S0, handfused.PARAMS, dt, n_steps, 10)  # noqa: E731
    settings = fuzzydob.Settings(t_final=t_final, dt=dt)
    on_generic = lambda: fixed.integrate(loop, settings, tier="generic")  # noqa: E731
    # simulate runs a structure on the generic right-hand side until its steps in this process pass
    # generic.GENERIC_STEPS, then on its own code: the runs before that are left out of the timing
    while generic.choose(loop, settings) == "generic":
        ours()
    times = interleaved({"fuzzydob": ours, "hand": hand, "generic": on_generic}, repeat)
    spread = {name: {"best": min(v), "median": float(np.median(v)), "worst": max(v), "n": len(v)} for name, v in times.items()}
    spread["ratio_best"] = spread["fuzzydob"]["best"] / spread["hand"]["best"]
    spread["ratio_median"] = spread["fuzzydob"]["median"] / spread["hand"]["median"]
    spread["generic_ratio_best"] = spread["generic"]["best"] / spread["fuzzydob"]["best"]
    y_ref = float(ours().final_state[0])
    rows.append({"name": "fuzzydob simulate (compiled RK4)", "seconds": spread["fuzzydob"]["best"], "y_final": y_ref})
    rows.append({"name": "fuzzydob, the generic right-hand side (first runs)", "seconds": spread["generic"]["best"],
                 "y_final": float(on_generic().rec[-1, 1])})
    rows.append({"name": "hand-fused numba loop (practical limit)", "seconds": spread["hand"]["best"], "y_final": float(hand()[0][0])})

    sys_ct = fuzzydob.to_nlsys(loop)
    T = np.linspace(0.0, t_final, n_steps // 10 + 1)
    kw = {"rtol": 1e-10, "atol": 1e-12}
    t, resp = timed_once(lambda: control.input_output_response(sys_ct, T, 0, X0=s0, solve_ivp_method="RK45", solve_ivp_kwargs=kw))
    rows.append({"name": "python-control nlsys + input_output_response (RK45)", "seconds": t, "y_final": float(resp.states[0, -1])})

    t, sol = timed_once(lambda: solve_ivp(loop.rhs, (0.0, t_final), s0, method="LSODA", **kw))
    rows.append({"name": "scipy solve_ivp LSODA, Python right-hand side", "seconds": t, "y_final": float(sol.y[0, -1])})

    for r in rows:
        r["abs_diff_vs_fuzzydob"] = abs(r["y_final"] - y_ref)
        r["agrees"] = r["abs_diff_vs_fuzzydob"] <= TOL
        r["ratio_to_fuzzydob"] = r["seconds"] / rows[0]["seconds"]
    return rows, spread


_COMPILE = """
import sys, time, fuzzydob
from fuzzydob import config, paper
from fuzzydob.engine.solvers import fixed
from fuzzydob.io.examples import example_data
settings = fuzzydob.Settings(t_final=0.1)
for ex in paper.EXAMPLES:
    for obs, kdot in [("state-gain", "exact"), ("set-invariance", "exact"), ("constant-gain", "exact"), ("none", "exact"), ("state-gain", "levant")]:
        loop = config.from_dict(example_data(ex, obs, kdot))[0]  # as reproduce builds them
        seconds = []
        for tier in ("generic", "own"):  # the first run on each, less a second one
            t0 = time.perf_counter(); fixed.integrate(loop, settings, tier=tier); cold = time.perf_counter() - t0
            t0 = time.perf_counter(); fixed.integrate(loop, settings, tier=tier); seconds.append(cold - (time.perf_counter() - t0))
        print(f"{ex} {obs}{'-levant' if kdot == 'levant' else ''} {seconds[0]:.3f} {seconds[1]:.3f}")
"""


def compile_times() -> list[dict]:
    """Seconds each structure of ``fuzzydob reproduce`` takes to compile on an empty cache, on the
    generic right-hand side (its wrappers; a structure's come after the others', which it may share)
    and as its own code."""
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", _COMPILE], env={**os.environ, "FUZZYDOB_CACHE_DIR": tmp},
                             check=True, capture_output=True, text=True).stdout
    return [{"example": int(ex), "observer": obs, "generic": float(g), "seconds": float(own)}
            for ex, obs, g, own in (line.split() for line in out.splitlines())]


_PASSES = """
import json, fuzzydob
from fuzzydob.engine import codegen
from fuzzydob.io import config
from fuzzydob.paper import experiment_file
loop, _ = config.load(experiment_file(1))  # the structure of fuzzydob run --example 1
fuzzydob.simulate(loop, t_final=0.1)
out, statements = {}, {}
for name, dispatcher in (("evaluate_held", codegen.load(loop).evaluate_held), ("entry", codegen.load_solver(loop, "entries").evaluate_entry)):
    for sig in dispatcher.signatures:
        times = dispatcher.get_metadata(sig)["pipeline_times"]["nopython"]
        out[name] = {k.split("_", 1)[1]: v.run for k, v in times.items()}
        # the typed IR numba lowered, inlined kernels included: its compile time grows with it
        statements[name] = sum(len(b.body) for b in dispatcher.overloads[sig].type_annotation.blocks.values())
print(json.dumps({"passes": out, "statements": statements}))
"""


def compile_passes() -> dict:
    """numba's time in each compiler pass for the structure of ``fuzzydob run --example 1``, on an
    empty cache: ``{"passes": {"evaluate_held": {pass: s}, "entry": {pass: s}}, "statements":
    {"evaluate_held": n, "entry": n}}`` (the entry the solvers call, ``evaluate_entry``: its type
    inference includes compiling ``evaluate_held``, which it calls; its statements are its own,
    ``evaluate_held``'s inlined at LLVM level).  The solvers themselves are compiled once per
    installation, not per structure."""
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", _PASSES], env={**os.environ, "FUZZYDOB_CACHE_DIR": tmp},
                             check=True, capture_output=True, text=True).stdout
    return json.loads(out.splitlines()[-1])


def run_commands(t_final: float) -> list[dict]:
    """``fuzzydob run --example 1`` as a whole process, with RK4 and with dopri5, each on an empty
    kernel cache (the package's solvers built) and then warm (best of 3); then ``reproduce``."""
    exe = str(Path(sys.executable).with_name("fuzzydob"))
    t0 = time.perf_counter()
    subprocess.run([exe, "warmup"], check=True, capture_output=True)  # the package's compiled code built
    rows = [{"name": "fuzzydob warmup (the package's compiled code, built already or now)", "seconds": time.perf_counter() - t0,
             "target": 600.0}]
    with tempfile.TemporaryDirectory() as tmp:
        for method, limit in (("rk4", 1.5), ("dopri5", 2.0)):
            env = {**os.environ, "FUZZYDOB_CACHE_DIR": f"{tmp}/cache-{method}"}
            cmd = [exe, "run", "--example", "1", "--observer", "state-gain", "--t-final", str(t_final), "--out",
                   f"{tmp}/run-{method}", *(() if method == "rk4" else ("--method", method))]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env=env)  # an empty cache: compiles
            cold = time.perf_counter() - t0
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True, env=env)
                times.append(time.perf_counter() - t0)
            flag = "" if method == "rk4" else f" --method {method}"
            rows.append({"name": f"fuzzydob run --example 1{flag} (whole process, empty cache)", "seconds": cold,
                         "target": limit * min(times), "ratio": cold / min(times), "ratio_target": limit})
            rows.append({"name": f"fuzzydob run --example 1{flag} (whole process, warm cache)", "seconds": min(times),
                         "target": 3.0})
        env = {**os.environ, "FUZZYDOB_CACHE_DIR": f"{tmp}/cache-rk4"}
        t0 = time.perf_counter()
        subprocess.run([exe, "reproduce", "--out", f"{tmp}/rep", "--t-final", str(t_final)], check=True, capture_output=True, env=env)
        rows.append({"name": f"fuzzydob reproduce (10 runs, figures, {os.cpu_count()} cores)", "seconds": time.perf_counter() - t0, "target": 120.0})
    return rows


def library(args) -> tuple[list[dict], dict, bool]:
    """The library side by side: its table, the spread against the hand-fused loop, and whether all agree."""
    rows, spread = run_library_side_by_side(args.t_final, args.dt, max(args.repeat, 1))
    print(f"| {'implementation':<52} | {'time [s]':>9} | {'x fuzzydob':>10} | {'|y(T) - y_fuzzydob(T)|':>23} |")
    print(f"|{'-' * 54}|{'-' * 11}:|{'-' * 12}:|{'-' * 25}:|")
    for r in rows:
        print(f"| {r['name']:<52} | {r['seconds']:>9.4f} | {r['ratio_to_fuzzydob']:>10.2f} | {r['abs_diff_vs_fuzzydob']:>23.2e} |")
    by = {r["name"].split()[0]: r for r in rows}
    speedup_ct = by["python-control"]["seconds"] / by["fuzzydob"]["seconds"]
    print(f"\nfuzzydob is {speedup_ct:.0f}x faster than python-control (target >= 30x) and "
          f"{by['scipy']['seconds'] / by['fuzzydob']['seconds']:.0f}x faster than LSODA.")
    f, h = spread["fuzzydob"], spread["hand"]
    print(f"Against the hand-fused loop, {f['n']} interleaved repetitions: fuzzydob best {f['best'] * 1e3:.2f} ms, "
          f"median {f['median'] * 1e3:.2f}, worst {f['worst'] * 1e3:.2f}; hand-fused best {h['best'] * 1e3:.2f} ms, "
          f"median {h['median'] * 1e3:.2f}, worst {h['worst'] * 1e3:.2f}.\n"
          f"Ratio of the best times {spread['ratio_best']:.2f}x (target <= 1.3x), of the medians {spread['ratio_median']:.2f}x.\n"
          f"The generic right-hand side (a structure's first runs in a process) against the structure's own: "
          f"{spread['generic_ratio_best']:.2f}x (best times).")
    ok = all(r["agrees"] for r in rows)
    print("all final outputs agree to 1e-6" if ok else "DISAGREEMENT beyond 1e-6: see the table")
    return rows, spread, ok


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--t-final", type=float, default=30.0)
    p.add_argument("--dt", type=float, default=1e-3)
    p.add_argument("--repeat", type=int, default=30, help="interleaved repetitions of fuzzydob and the hand-fused loop")
    p.add_argument("--skip-cli", action="store_true", help="do not time the command-line processes")
    p.add_argument("--only-cli", action="store_true", help="time the command-line processes only")
    p.add_argument("--json", help="also write the results to this file")
    args = p.parse_args()

    print(f"fuzzydob {fuzzydob.__version__}, numba {numba.__version__}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"python-control {control.__version__}, Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores")
    print(f"Example 1, state-gain observer, diagonal basis, t_final = {args.t_final:g} s, dt = {args.dt:g} s\n")
    rows, spread, ok = ([], {}, True) if args.only_cli else library(args)
    compiled = [] if args.skip_cli or args.only_cli else compile_times()
    if compiled:
        print("\nCompile time per structure on an empty cache (a first run minus a second), on the generic right-hand "
              "side and as the structure's own code:")
        for r in compiled:
            print(f"  example {r['example']} {r['observer']:<20} generic {r['generic']:6.2f} s, own {r['seconds']:6.2f} s")
    passes = {} if args.skip_cli or args.only_cli else compile_passes()
    if passes:
        print("\nnumba's compiler passes for the structure of fuzzydob run --example 1, empty cache [s]:")
        for name, times in passes["passes"].items():
            top = sorted(times.items(), key=lambda kv: -kv[1])[:5]
            print(f"  {name:<13} {sum(times.values()):5.2f} total, {passes['statements'][name]} statements: "
                  + ", ".join(f"{k} {v:.2f}" for k, v in top))
        print("  (the entry's type inference includes compiling evaluate_held, which it calls)")
    cli = [] if args.skip_cli else run_commands(args.t_final)
    for r in cli:
        print(f"{r['name']}: {r['seconds']:.2f} s (target < {r['target']:.3g} s)")
    for r in cli:
        if "ratio" in r:
            print(f"{r['name'].replace(' (whole process, empty cache)', '')}: first run on an empty cache / warm run "
                  f"{r['ratio']:.2f}x (target <= {r['ratio_target']:g}x)")
    if args.json:
        Path(args.json).write_text(json.dumps({"library": rows, "spread": spread, "compile": compiled, "passes": passes,
                                               "commands": cli}, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
