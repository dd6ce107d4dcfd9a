"""Speed of the discrete-time controller's step, side by side in one process.

Example 1 of the paper (state-gain observer, five rules) and the same loop with the 125-rule grid,
sampled every ``T = dt = 1e-3`` (one RK4 step of the controller's states per sample), fed the
samples of a fixed-step run:

* ``ctl.step(t, y)``: :class:`fuzzydob.discrete.DiscreteController`, a Python call into the
  compiled step;
* :func:`fuzzydob.discrete.numpy_step`: its numpy twin (``ClosedLoop.evaluate``), the readable
  baseline;
* ``simulate`` of the sampled loop, plant included, per sample: what the same work costs inside
  the simulator's compiled loop, without a Python call per sample;
* the exported C controller (``fuzzydob export --format c``), stepped in a loop in C over the
  same samples and timed there (``clock_gettime``), built with ``cc -std=c99 -O2``.

Each is the best of several repetitions after one untimed warm-up.  Run:
python bench/bench_step.py [--samples 20000] [--repeat 5] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import fuzzydob
from fuzzydob.discrete import numpy_step
from fuzzydob.export import c as export_c

C_BENCH = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "@n@.h"
int main(int argc, char **argv)
{
    long n = atol(argv[1]), repeat = atol(argv[2]), k, r, i;
    double *y = malloc(sizeof(double) * n * @N@_NY), u = 0.0, best = 1e300, sum = 0.0;
    FILE *f = fopen(argv[3], "rb");
    if (fread(y, sizeof(double), n * @N@_NY, f) != (size_t)(n * @N@_NY)) return 2;
    fclose(f);
    for (r = 0; r < repeat + 1; r++) {
        @n@_params p; @n@_state st; struct timespec a, b; double el;
        @n@_default_params(&p); @n@_init(&st, &p);
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < n; k++) {
            if (@n@_step(&st, &p, (double)k * @N@_SAMPLE_TIME, y + k * @N@_NY, &u) != @N@_OK) return 3;
            sum += u;
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        el = (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
        if (r > 0 && el < best) best = el;
    }
    (void)i;
    printf("%.9g %.17g\n", best / (double)n, sum);
    return 0;
}
"""


def _c_step(loop, T, X, repeat):
    """Seconds per ``step`` of the exported C controller, timed in C over the samples ``X``."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        export_c.write(loop, d, "bench", T)
        (d / "bench_main.c").write_text(C_BENCH.replace("@N@", "BENCH").replace("@n@", "bench"))
        np.ascontiguousarray(X, dtype=float).tofile(d / "y.bin")
        subprocess.run([cc, "-std=c99", "-O2", "-o", str(d / "b"), str(d / "bench_main.c"), str(d / "bench.c"), "-lm"],
                       check=True, capture_output=True)
        out = subprocess.run([str(d / "b"), str(len(X)), str(repeat), str(d / "y.bin")], check=True,
                             capture_output=True, text=True).stdout.split()
        return float(out[0])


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
        "C step (exported, timed in C)": _c_step(loop, T, X, repeat),
        "numpy twin": _best(numpy, max(1, repeat // 2)) / n_np,
        "simulate, per sample (plant included)": _best(simulated, repeat) / (samples + 1),
    }
    base = per["step (compiled, from Python)"]
    print(f"\n{name}: {len(t)} samples, T = dt = {T:g} s")
    for k, v in per.items():
        if v is None:
            print(f"  {k:40s} (no C compiler)")
            continue
        print(f"  {k:40s} {v * 1e6:10.3f} us   {v / base:8.3f}x the step")
    return {k: None if v is None else v * 1e6 for k, v in per.items()}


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
