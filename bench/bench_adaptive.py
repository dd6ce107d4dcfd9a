"""Speed of fuzzydob's adaptive solver (dopri5) against the alternatives, side by side in one process.

Example 1 of the paper (state-gain observer, diagonal rule base, 30 s) at rtol 1e-8, atol 1e-10:

* fuzzydob ``simulate(method="dopri5")``, recording every 0.01 s (its signals included), with
  and without event location (Example 1 never crosses its jump; the kink of phi at x1 = 0 is an
  event);
* CyRK's numba solver ``nbsolve_ivp`` (RK45, and DOP853) on the right-hand side of the hand-fused
  loop of ``handfused.py``, with the same record times (``t_eval``; states only, interpolated by
  CyRK) and without them: the compiled anchor;
* fuzzydob's fixed-step RK4 at dt = 1e-3 (the default);
* scipy's ``solve_ivp`` RK45 on the plain numpy right-hand side ``ClosedLoop.rhs``.

Each is timed as the best of several interleaved repetitions after one untimed call; its achieved
error is the largest |y - y_ref| over the record grid, y_ref being dopri5 at rtol 1e-13, and
|y(T) - y_ref(T)| at the end (the only common point of a run without a record grid).  Then
Example 2 (its dead zone switches): dopri5 at rtol 1e-8 with event location against the same solve
without it.  Needs the bench extra (``pip install -e ".[bench]"``: CyRK, python-control).
Run:  python bench/bench_adaptive.py [--repeat 20] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np
import scipy
from numba import njit
from scipy.integrate import solve_ivp

import CyRK
from CyRK import nbsolve_ivp

import fuzzydob

import handfused  # noqa: E402  (beside this script: running it puts its folder first on sys.path)
from bench_example1 import interleaved  # noqa: E402

RTOL, ATOL = 1e-8, 1e-10


@njit(cache=True)
def _cyrk_rhs(t, y):
    dy = np.empty_like(y)
    handfused._rhs(t, y, handfused.PARAMS, dy)
    return dy


def best_of(fns: dict, repeat: int) -> dict[str, float]:
    """The best wall time of each function over ``repeat`` interleaved calls."""
    return {name: min(v) for name, v in interleaved(fns, repeat).items()}


def example1(repeat: int, t_final: float) -> list[dict]:
    loop = fuzzydob.paper_example(1, observer="state-gain", basis="diagonal")
    s0 = loop.initial_state()
    T = np.round(np.arange(0.0, t_final + 1e-9, 0.01), 10)
    ref = fuzzydob.simulate(loop, t_final=t_final, method="dopri5", rtol=1e-13, atol=1e-15)
    y_ref = ref["x1"]
    assert np.allclose(s0, handfused.S0)

    runs = {
        "fuzzydob dopri5 (events)": lambda: fuzzydob.simulate(loop, t_final=t_final, method="dopri5", rtol=RTOL, atol=ATOL),
        "fuzzydob dopri5 (no events)": lambda: fuzzydob.simulate(loop, t_final=t_final, method="dopri5", rtol=RTOL, atol=ATOL,
                                                                 events=False),
        "CyRK nbsolve_ivp RK45": lambda: nbsolve_ivp(_cyrk_rhs, (0.0, t_final), s0, rtol=RTOL, atol=ATOL, rk_method=1, t_eval=T,
                                                 warnings=False),
        "CyRK nbsolve_ivp RK45 (no t_eval)": lambda: nbsolve_ivp(_cyrk_rhs, (0.0, t_final), s0, rtol=RTOL, atol=ATOL, rk_method=1,
                                                               warnings=False),
        "CyRK nbsolve_ivp DOP853": lambda: nbsolve_ivp(_cyrk_rhs, (0.0, t_final), s0, rtol=RTOL, atol=ATOL, rk_method=2, t_eval=T,
                                                   warnings=False),
        "fuzzydob rk4 dt = 1e-3": lambda: fuzzydob.simulate(loop, t_final=t_final, dt=1e-3),
    }
    best = best_of(runs, repeat)
    t0 = time.perf_counter()
    sol = solve_ivp(loop.rhs, (0.0, t_final), s0, method="RK45", rtol=RTOL, atol=ATOL, t_eval=T)
    best["scipy solve_ivp RK45 (numpy rhs)"] = time.perf_counter() - t0

    rows = []
    for name, fn in runs.items():
        out = fn()
        if name.startswith("CyRK"):  # a result object: .success, .t, .y (no step counts)
            assert out.success, out.message
            y, steps, evals = out.y[0], (out.t.size - 1 if out.t.size != T.size else None), None
        else:
            y, steps = out["x1"], (out.stats or {}).get("n_steps", round(t_final / 1e-3))
            evals = (out.stats or {}).get("n_rhs", 4 * steps)
        grid = float(np.max(np.abs(y - y_ref))) if len(y) == len(y_ref) else float("nan")
        rows.append({"name": name, "seconds": best[name], "error": grid, "error_T": abs(float(y[-1]) - float(y_ref[-1])),
                     "steps": steps, "n_rhs": evals})
    rows.append({"name": "scipy solve_ivp RK45 (numpy rhs)", "seconds": best["scipy solve_ivp RK45 (numpy rhs)"],
                 "error": float(np.max(np.abs(sol.y[0] - y_ref))), "error_T": abs(float(sol.y[0, -1]) - float(y_ref[-1])),
                 "steps": None, "n_rhs": int(sol.nfev)})
    return rows


def example2(repeat: int, t_final: float) -> dict:
    loop = fuzzydob.paper_example(2, observer="state-gain")
    ref = fuzzydob.simulate(loop, t_final=t_final, method="dopri5", rtol=1e-13, atol=1e-15)
    runs = {"events": lambda: fuzzydob.simulate(loop, t_final=t_final, method="dopri5", rtol=RTOL, atol=ATOL),
            "no events": lambda: fuzzydob.simulate(loop, t_final=t_final, method="dopri5", rtol=RTOL, atol=ATOL, events=False)}
    best = best_of(runs, repeat)
    out = {}
    for name, fn in runs.items():
        r = fn()
        out[name] = {"seconds": best[name], "error": float(np.max(np.abs(r["x1"] - ref["x1"]))), **r.stats}
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=20)
    p.add_argument("--t-final", type=float, default=30.0)
    p.add_argument("--json")
    args = p.parse_args()
    print(f"fuzzydob {fuzzydob.__version__}, CyRK {CyRK.__version__}, numba {numba.__version__}, numpy {np.__version__}, "
          f"scipy {scipy.__version__}, Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores")
    print(f"Example 1, state-gain observer, t_final = {args.t_final:g} s, rtol = {RTOL:g}, atol = {ATOL:g}, "
          f"best of {args.repeat} interleaved repetitions\n")
    rows = example1(max(1, args.repeat), args.t_final)
    ours = rows[0]["seconds"]
    print(f"| {'solver':<36} | {'time [ms]':>9} | {'x dopri5':>8} | {'max |y - y_ref| on the grid':>27} | "
          f"{'|y(T) - y_ref(T)|':>17} | {'steps':>6} | {'f evals':>7} |")
    print(f"|{'-' * 38}|{'-' * 10}:|{'-' * 9}:|{'-' * 28}:|{'-' * 18}:|{'-' * 7}:|{'-' * 8}:|")
    for r in rows:
        print(f"| {r['name']:<36} | {r['seconds'] * 1e3:>9.3f} | {r['seconds'] / ours:>8.2f} | {r['error']:>27.2e} | {r['error_T']:>17.2e} | "
              f"{r['steps'] if r['steps'] is not None else '':>6} | {r['n_rhs'] if r['n_rhs'] is not None else '':>7} |")
    by = {r["name"]: r for r in rows}
    cy = by["CyRK nbsolve_ivp RK45"]["seconds"]
    rk4 = by["fuzzydob rk4 dt = 1e-3"]["seconds"]
    sp_ = by["scipy solve_ivp RK45 (numpy rhs)"]["seconds"]
    print(f"\ndopri5 / CyRK RK45: {ours / cy:.2f}x (target <= 1.5x); rk4 dt 1e-3 / dopri5: {rk4 / ours:.1f}x (target >= 6x); "
          f"scipy RK45 / dopri5: {sp_ / ours:.0f}x (target >= 100x)")
    ex2 = example2(max(1, args.repeat), args.t_final)
    e, n = ex2["events"], ex2["no events"]
    print(f"\nExample 2 (dead zone), rtol {RTOL:g}: with event location {e['seconds'] * 1e3:.3f} ms ({e['n_steps']} steps, "
          f"{e['n_rejected']} rejected, {e['n_events']} events, error {e['error']:.2e}); without {n['seconds'] * 1e3:.3f} ms "
          f"({n['n_steps']} steps, {n['n_rejected']} rejected, error {n['error']:.2e}); ratio {e['seconds'] / n['seconds']:.2f}x "
          "(target <= 1.3x)")
    if args.json:
        Path(args.json).write_text(json.dumps({"example1": rows, "example2": ex2}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
