"""What an actuator costs and what the benchmark of the observers takes, in one run.

* dopri5 on Example 1 (10 s, rtol = 1e-9) without an actuator, and behind ``u_max = 6`` with a dead
  zone, its edges located as events and not: evaluations of the right-hand side, steps, events, and
  the time of each (best of ``--repeat``, interleaved), with the ratios;
* Example 1 behind ``u_max = 4`` with the observer fed ``g u_applied`` and ``g u``: the rms error of
  ``D_hat`` and the time saturated (docs/actuators.md);
* with ``--benchmark``: the wall time of ``fuzzydob benchmark benchmarks/benchmark.toml`` on an empty
  kernel cache (docs/benchmark.md), in a subprocess.
Run:  python bench/bench_actuators.py [--repeat 5] [--benchmark]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import fuzzydob
from fuzzydob import Actuator

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--benchmark", action="store_true", help="also time the full benchmark of the observers")
    args = p.parse_args()
    base = fuzzydob.paper_example(1)
    behind = dataclasses.replace(base, actuator=Actuator(u_max=6.0, dead_zone=(-0.3, 0.4)))
    cases = {"no actuator": (base, True), "actuator, events": (behind, True), "actuator, no events": (behind, False)}
    best = {k: np.inf for k in cases}
    stats = {}
    for name, (loop, events) in cases.items():  # compile first
        stats[name] = fuzzydob.simulate(loop, 10.0, method="dopri5", rtol=1e-9, atol=1e-11, events=events).stats
    for _ in range(args.repeat):
        for name, (loop, events) in cases.items():
            t0 = time.perf_counter()
            fuzzydob.simulate(loop, 10.0, method="dopri5", rtol=1e-9, atol=1e-11, events=events)
            best[name] = min(best[name], time.perf_counter() - t0)
    print("| Example 1, dopri5, 10 s, rtol 1e-9 | n_rhs | steps | events | best time [ms] | time / no actuator |")
    print("|---|---|---|---|---|---|")
    for name in cases:
        s = stats[name]
        print(f"| {name} | {s['n_rhs']} | {s['n_steps']} | {s['n_events']} | {1e3 * best[name]:.2f} "
              f"| {best[name] / best['no actuator']:.2f} |")
    print(f"evaluations with events against without: {stats['actuator, events']['n_rhs'] / stats['actuator, no events']['n_rhs']:.2f}x")

    print("\n| Example 1, u_max = 4, observer fed | rms of D_hat - D | time saturated [s] |")
    print("|---|---|---|")
    for fed in ("applied", "commanded"):
        r = fuzzydob.simulate(dataclasses.replace(base, actuator=Actuator(u_max=4.0, observer_input=fed)), 30.0)
        rms = float(np.sqrt(np.mean((r["d_hat"] - r["D"]) ** 2)))
        print(f"| g u_{fed} | {rms:.4g} | {fuzzydob.metrics(r)['time_saturated']:.4g} |")

    if args.benchmark:
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, FUZZYDOB_CACHE_DIR=str(Path(tmp) / "cache"))
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "fuzzydob.front.cli", "benchmark", str(ROOT / "benchmarks" / "benchmark.toml"),
                            "--out", str(Path(tmp) / "out")], check=True, env=env, stdout=subprocess.DEVNULL)
            print(f"\nfuzzydob benchmark benchmarks/benchmark.toml, empty cache: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
