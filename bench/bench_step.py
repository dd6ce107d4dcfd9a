"""Speed of the discrete-time controller's step, side by side in one process.

Example 1 of the paper (state-gain observer, five rules) and the same loop with the 125-rule grid,
sampled every ``T = dt = 1e-3`` (one RK4 step of the controller's states per sample), fed the
samples of a fixed-step run:

* ``ctl.step(t, y)``: :class:`fuzzydob.discrete.DiscreteController`, a Python call into the
  compiled step;
* :func:`fuzzydob.discrete.numpy_step`: its numpy twin (``ClosedLoop.evaluate``), the readable
  baseline;
* ``simulate`` of the sampled loop, plant included, per sample: what the same work costs inside
  the simulator's compiled loop, without a Python call per sample.

Each is the best of several repetitions after one untimed warm-up.  Run:
python bench/bench_step.py [--samples 20000] [--repeat 5] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time

import numpy as np

import fuzzydob
from fuzzydob.discrete import numpy_step


def _samples(loop, T, n):
    sampled = dataclasses.replace(loop, measurement=fuzzydob.Measurement(sample_time=T))
    r = fuzzydob.simulate(sampled, t_final=n * T, dt=T, record_dt=T)
    return r.t, np.column_stack([r[f"x{i + 1}"] for i in range(loop.n)])


def _best(fn, repeat):
    fn()
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench(name, loop, T, samples, repeat):
    t, X = _samples(loop, T, samples)
    ctl = fuzzydob.controller(loop, sample_time=T)

    def compiled():
        ctl.reset()
        for k in range(len(t)):
            ctl.step(t[k], X[k])

    n_np = min(len(t), 500)  # the numpy twin is slow: fewer samples, timed per sample all the same

    def numpy():
        s, held = loop.initial_state(), np.zeros(3 + loop.n)
        for k in range(n_np):
            numpy_step(ctl.loop, s, X[k], k, 0.0, T, 1, "rk4", held)

    sampled = dataclasses.replace(loop, measurement=fuzzydob.Measurement(sample_time=T))

    def simulated():
        fuzzydob.simulate(sampled, t_final=samples * T, dt=T, record_dt=samples * T)

    per = {
        "step (compiled, from Python)": _best(compiled, repeat) / len(t),
        "numpy twin": _best(numpy, max(1, repeat // 2)) / n_np,
        "simulate, per sample (plant included)": _best(simulated, repeat) / (samples + 1),
    }
    base = per["step (compiled, from Python)"]
    print(f"\n{name}: {len(t)} samples, T = dt = {T:g} s")
    for k, v in per.items():
        print(f"  {k:40s} {v * 1e6:10.2f} us   {v / base:8.2f}x the step")
    return {k: v * 1e6 for k, v in per.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    print(f"fuzzydob {fuzzydob.__version__}, Python {platform.python_version()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}")
    ex1 = fuzzydob.paper_example(1, "state-gain")
    grid = dataclasses.replace(ex1, basis=dataclasses.replace(ex1.basis, rules="grid"))
    out = {"Example 1, five rules": bench("Example 1, five rules", ex1, 1e-3, args.samples, args.repeat),
           "Example 1, 125-rule grid": bench("Example 1, 125-rule grid", grid, 1e-3, args.samples, args.repeat)}
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"microseconds_per_sample": out, "load": os.getloadavg()[0]}, f, indent=2)


if __name__ == "__main__":
    main()
