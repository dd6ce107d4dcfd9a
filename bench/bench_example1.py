"""Speed of fuzzydob against the alternatives, side by side in one process.

Example 1 of the paper (state-gain observer, diagonal rule base, 30 s, dt = 1e-3) through:

* fuzzydob: ``simulate`` (fixed-step RK4, the compiled loop);
* python-control: the same closed loop as an ``nlsys`` (its right-hand side is the plain numpy
  ``ClosedLoop.rhs``), simulated by ``input_output_response`` (scipy RK45, tight tolerances);
* scipy: ``solve_ivp`` with LSODA and the same Python right-hand side;
* a hand-fused numba loop written only for this benchmark (``handfused.py``): the practical limit.

Every alternative must reach fuzzydob's final output to 1e-6.  Then the whole command
``fuzzydob run --example 1`` (warm compile cache) and ``fuzzydob reproduce`` are timed as
separate processes.  Run:  python bench/bench_example1.py [--t-final 30] [--skip-cli] [--json FILE]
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

sys.path.insert(0, str(Path(__file__).resolve().parent))  # handfused.py beside this file

import control  # noqa: E402
import numba  # noqa: E402
import scipy  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import fuzzydob  # noqa: E402
import handfused  # noqa: E402

TOL = 1e-6


def best_of(fn, repeat: int) -> tuple[float, object]:
    """Minimum wall time over ``repeat`` calls (after one untimed call) and the last result."""
    out = fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def timed_once(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def run_library_side_by_side(t_final: float, dt: float) -> list[dict]:
    loop = fuzzydob.paper_example(1, observer="state-gain", basis="diagonal")
    s0 = loop.initial_state()
    n_steps = round(t_final / dt)
    rows = []

    t, res = best_of(lambda: fuzzydob.simulate(loop, t_final=t_final, dt=dt), repeat=20)
    y_ref = float(res.final_state[0])
    rows.append({"name": "fuzzydob simulate (compiled RK4)", "seconds": t, "y_final": y_ref})

    t, (s_end, _) = best_of(lambda: handfused.simulate(handfused.S0, handfused.PARAMS, dt, n_steps, 10), repeat=20)
    rows.append({"name": "hand-fused numba loop (practical limit)", "seconds": t, "y_final": float(s_end[0])})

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
    return rows


def run_commands(t_final: float) -> list[dict]:
    exe = str(Path(sys.executable).with_name("fuzzydob"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [exe, "run", "--example", "1", "--observer", "state-gain", "--t-final", str(t_final), "--out", f"{tmp}/run"]
        subprocess.run(cmd, check=True, capture_output=True)  # warm the compile cache
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
        rows.append({"name": "fuzzydob run --example 1 (whole process, warm cache)", "seconds": min(times), "target": 3.0})
        t0 = time.perf_counter()
        subprocess.run([exe, "reproduce", "--out", f"{tmp}/rep", "--t-final", str(t_final)], check=True, capture_output=True)
        rows.append({"name": f"fuzzydob reproduce (10 runs, figures, {os.cpu_count()} cores)", "seconds": time.perf_counter() - t0, "target": 120.0})
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--t-final", type=float, default=30.0)
    p.add_argument("--dt", type=float, default=1e-3)
    p.add_argument("--skip-cli", action="store_true", help="do not time the command-line processes")
    p.add_argument("--json", help="also write the results to this file")
    args = p.parse_args()

    print(f"fuzzydob {fuzzydob.__version__}, numba {numba.__version__}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"python-control {control.__version__}, Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores")
    print(f"Example 1, state-gain observer, diagonal basis, t_final = {args.t_final:g} s, dt = {args.dt:g} s\n")
    rows = run_library_side_by_side(args.t_final, args.dt)
    print(f"| {'implementation':<52} | {'time [s]':>9} | {'x fuzzydob':>10} | {'|y(T) - y_fuzzydob(T)|':>23} |")
    print(f"|{'-' * 54}|{'-' * 11}:|{'-' * 12}:|{'-' * 25}:|")
    for r in rows:
        print(f"| {r['name']:<52} | {r['seconds']:>9.4f} | {r['ratio_to_fuzzydob']:>10.2f} | {r['abs_diff_vs_fuzzydob']:>23.2e} |")
    by = {r["name"].split()[0]: r for r in rows}
    speedup_ct = by["python-control"]["seconds"] / by["fuzzydob"]["seconds"]
    vs_hand = by["fuzzydob"]["seconds"] / by["hand-fused"]["seconds"]
    print(f"\nfuzzydob is {speedup_ct:.0f}x faster than python-control (target >= 30x), "
          f"{by['scipy']['seconds'] / by['fuzzydob']['seconds']:.0f}x faster than LSODA, "
          f"and {vs_hand:.2f}x the hand-fused loop's time (target <= 1.5x).")
    ok = all(r["agrees"] for r in rows)
    print("all final outputs agree to 1e-6" if ok else "DISAGREEMENT beyond 1e-6: see the table")
    cli = [] if args.skip_cli else run_commands(args.t_final)
    for r in cli:
        print(f"{r['name']}: {r['seconds']:.2f} s (target < {r['target']:g} s)")
    if args.json:
        Path(args.json).write_text(json.dumps({"library": rows, "commands": cli}, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
