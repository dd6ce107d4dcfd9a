"""The million-run Monte Carlo of Example 1, projected: studies against the solver that bounds them.

The study: Example 1 (state-gain observer, 30 s, ``dopri5`` at ``rtol = 1e-6``, metrics only),
``controller.c1`` and ``initial.x0[0]`` drawn at random (``design = "random"``).  Each tree given
(this checkout, and ``--against`` another checkout's ``src``) runs, in a fresh process on a warm
kernel cache, a study of ``--small`` and one of ``--large`` runs on ``--workers`` threads; the
rounds interleave the trees, so that a shared machine slows both alike.  Reported per tree:

- the marginal rate between the two studies (best of the rounds), the time it projects for a
  million runs, and the CPU cores the large study kept busy;
- the solver alone: one run of the study's loop through ``fuzzydob.simulate`` (best of 15), its
  right-hand side evaluations and steps, and the bound it sets on a study on ``--workers`` cores
  (the solver's time divided by the cores; the rest of a study's time is Python around the runs);
- the memory: the peak resident size of each study's process and the difference per run, and a
  million runs' projected from them (the large study's peak plus that difference for each further run);
- on one thread, 30 runs of the study's loop through ``run_metrics`` one at a time against one
  ``run_metrics_batch`` and against 30 batches of one run (best of 7; the batches only where the
  tree has them).

``--dask``: the large study again on a real two-worker Dask cluster on 127.0.0.1 (``dask
scheduler`` and two ``dask worker --nthreads 1``, this checkout only), ``--rounds`` times, its best
against the local one's best; ``--dask-chunks 64,256`` compares chunk sizes.

Run:  python bench/bench_montecarlo.py [--against OTHER/src] [--small 2000] [--large 20000]
                                       [--rounds 2] [--workers 2] [--dask] [--dask-chunks 0,64] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
import fuzzydob
from fuzzydob.studies import study
N, W, scheduler = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] or None
def spec(n):
    return {"study": {"base": "example-1", "design": "random", "samples": n, "seed": 1,
                      "set": {"simulation.method": "dopri5", "simulation.rtol": 1e-6},
                      "vary": [{"key": "controller.c1", "range": [2.0, 5.0]}, {"key": "initial.x0[0]", "range": [0.0, 1.0]}]}}
quiet = dict(quiet=True, report=False, progress=lambda m: None)
study(spec(8), workers=W, scheduler=scheduler, **quiet)  # compiles or loads the structure
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
c, t = time.process_time(), time.perf_counter()
df = study(spec(N), workers=W, scheduler=scheduler, chunk=int(sys.argv[5]) or None, **quiet)
wall, cpu = time.perf_counter() - t, time.process_time() - c
out = {"wall": wall, "cpu": cpu, "rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
       "rss0_mib": rss0 / 1024, "rms_sum": float(df["rms_e1_last10s"].sum()), "ok": int((df["status"] == "ok").sum())}
if N == int(sys.argv[4]):  # the solver alone, once per tree and round
    loop = fuzzydob.paper_example(1, observer="state-gain")
    r = fuzzydob.simulate(loop, 30.0, method="dopri5", rtol=1e-6)
    best = min((lambda t0: (fuzzydob.simulate(loop, 30.0, method="dopri5", rtol=1e-6), time.perf_counter() - t0)[1])(time.perf_counter())
               for _ in range(15))
    out.update(solver=best, stats=r.stats)
    # one thread, the study's first 30 loops: run_metrics one at a time against one batch (where the tree has batches)
    import dataclasses, numpy as np
    sim = sys.modules["fuzzydob.simulate"]
    rng = np.random.default_rng(1)
    loops = [dataclasses.replace(loop, controller=dataclasses.replace(loop.controller, c1=float(c)), x0=(float(x), *loop.x0[1:]))
             for c, x in zip(rng.uniform(2.0, 5.0, 30), rng.uniform(0.0, 1.0, 30))]
    cfg = sim.Settings(t_final=30.0, method="dopri5", rtol=1e-6)
    def timed(f):
        best = float("inf")
        for _ in range(7):
            t0 = time.perf_counter(); f(); best = min(best, time.perf_counter() - t0)
        return best / len(loops)
    scratch = {}
    out["one_at_a_time"] = timed(lambda: [sim.run_metrics(l, cfg, checked=True, scratch=scratch) for l in loops])
    if hasattr(sim, "run_metrics_batch"):
        out["batch"] = timed(lambda: sim.run_metrics_batch(loops, cfg, checked=True, scratch=scratch))
        # each loop as a batch of one (which run_metrics_batch runs alone instead), its row made as a batch's
        from fuzzydob.engine.solvers import batch as B
        M = sys.modules["fuzzydob.metrics"]
        cols = M.record_columns(loop)
        def one(l):
            raw = B.integrate([l], cfg, M.RECORD_REDUCTION, cols, M.record_params(l, 10.0)[None], scratch)
            counts = dict(zip(("n_rhs", "n_steps", "n_rejected", "n_events"), map(int, raw.counts[0])))
            return sim._completed(l, 10.0, raw.out[0], float(raw.t_last[0]), int(raw.switches[0]), counts)
        out["batch_of_one"] = timed(lambda: [one(l) for l in loops])
print(json.dumps(out))
"""


def child(src: Path, n: int, workers: int, cache: str, scheduler: str = "", small: int = 0, chunk: int = 0) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src), "FUZZYDOB_CACHE_DIR": cache}
    done = subprocess.run([sys.executable, "-c", CHILD, str(n), str(workers), scheduler, str(small), str(chunk)], env=env,
                          check=True, capture_output=True, text=True)
    return json.loads(done.stdout.splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, default=Path(__file__).resolve().parent.parent / "src")
    p.add_argument("--against", type=Path, help="the src folder of another checkout, measured in the same rounds")
    p.add_argument("--small", type=int, default=2000)
    p.add_argument("--large", type=int, default=20000)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--dask", action="store_true", help="the large study on a two-worker Dask cluster too")
    p.add_argument("--dask-chunks", default="0", help="runs per chunk of the Dask study, comma-separated to compare "
                                                     "(0: the study's default)")
    p.add_argument("--json")
    args = p.parse_args()
    trees = {"tree": args.tree.resolve(), **({"against": args.against.resolve()} if args.against else {})}
    print(f"Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores; {args.workers} workers; "
          f"studies of {args.small:,} and {args.large:,} runs, {args.rounds} round(s)\n", flush=True)
    results: dict = {label: {"small": [], "large": []} for label in trees}
    with tempfile.TemporaryDirectory() as tmp:
        caches = {label: str(Path(tmp) / f"cache-{label}") for label in trees}
        for label, src in trees.items():  # compile each tree's structure once, outside the timing
            child(src, 8, args.workers, caches[label])
        for _ in range(args.rounds):
            for label, src in trees.items():
                results[label]["small"].append(child(src, args.small, args.workers, caches[label], small=args.small))
                results[label]["large"].append(child(src, args.large, args.workers, caches[label]))
        if args.dask:
            sys.path.insert(0, str(Path(__file__).resolve().parent))
            from bench_study import Cluster

            cluster = Cluster(2)
            try:  # as many rounds as the local studies had, the best kept: the same footing
                for size in map(int, args.dask_chunks.split(",")):
                    rounds = [child(trees["tree"], args.large, args.workers, caches["tree"], cluster.address, chunk=size)
                              for _ in range(args.rounds)]
                    results["tree"]["dask" if size == 0 else f"dask-chunk-{size}"] = min(rounds, key=lambda x: x["wall"])
            finally:
                cluster.close()
                cluster.remove_logs()
    print(f"{'tree':8s} {'small [s]':>10s} {'large [s]':>10s} {'marginal [ms/run]':>18s} {'1e6 runs [min]':>15s} "
          f"{'cores busy':>10s} {'solver [ms]':>12s} {'bound [ms/run]':>15s} {'memory [KiB/run]':>17s}")
    summary = {}
    for label, r in results.items():
        small = min(x["wall"] for x in r["small"])
        large_best = min(r["large"], key=lambda x: x["wall"])
        marginal = (large_best["wall"] - small) / (args.large - args.small)
        solver = min(x["solver"] for x in r["small"])
        stats = r["small"][0]["stats"]
        mem = (large_best["rss_mib"] - max(x["rss_mib"] for x in r["small"])) * 1024 / (args.large - args.small)
        summary[label] = {"small_s": small, "large_s": large_best["wall"], "marginal_ms": marginal * 1e3,
                          "million_min": marginal * 1e6 / 60, "cores": large_best["cpu"] / large_best["wall"],
                          "solver_ms": solver * 1e3, "bound_ms": solver * 1e3 / args.workers, "stats": stats,
                          "memory_kib_per_run": mem, "rss_large_mib": large_best["rss_mib"],
                          "rms_sum_large": large_best["rms_sum"]}
        print(f"{label:8s} {small:10.2f} {large_best['wall']:10.2f} {marginal * 1e3:18.3f} {marginal * 1e6 / 60:15.1f} "
              f"{large_best['cpu'] / large_best['wall']:10.2f} {solver * 1e3:12.3f} {solver * 1e3 / args.workers:15.3f} "
              f"{mem:17.2f}")
    s = summary["tree"]
    print(f"\nthe solver: {s['stats']['n_rhs']:,} right-hand side evaluations, {s['stats']['n_steps']} steps; a million runs "
          f"at the bound: {s['bound_ms'] * 1e3 / 60:.1f} min (target 15)")
    projected = s["rss_large_mib"] * 2**20 + s["memory_kib_per_run"] * 1024 * (1e6 - args.large)
    print(f"memory: {s['rss_large_mib']:.0f} MiB at {args.large:,} runs, {s['memory_kib_per_run']:.2f} KiB a run more; "
          f"a million runs: {projected / 1e9:.2f} GB in all (target under 2 GB)")
    for label, r in results.items():
        one = [x for x in r.get("small", []) if "one_at_a_time" in x]
        if one:
            a = min(x["one_at_a_time"] for x in one) * 1e3
            b = min((x["batch"] for x in one if "batch" in x), default=None)
            c = min((x["batch_of_one"] for x in one if "batch_of_one" in x), default=None)
            print(f"{label}: 30 runs on one thread, run_metrics one at a time {a:.3f} ms a run"
                  + ("" if b is None else f", run_metrics_batch {b * 1e3:.3f} ms a run ({b * 1e3 / a:.3f}x)")
                  + ("" if c is None else f", each as a batch of one {c * 1e3:.3f} ms a run ({c * 1e3 / a:.3f}x)"))
    if "against" in summary:
        a = summary["against"]
        print(f"marginal rate, this tree / --against: {s['marginal_ms'] / a['marginal_ms']:.2f}; tables equal: "
              f"{s['rms_sum_large'] == a['rms_sum_large']}")
    for name in [k for k in results["tree"] if k.startswith("dask")]:
        d = results["tree"][name]
        summary[name] = {"wall": d["wall"], "ratio": d["wall"] / s["large_s"], "rms_sum": d["rms_sum"]}
        how = "" if name == "dask" else f", {name.split('-')[-1]} runs per chunk"
        print(f"Dask, two workers{how}: {d['wall']:.2f} s for {args.large:,} runs, {d['wall'] / s['large_s']:.2f}x the local "
              f"study (target 1.15x); the same table: {d['rms_sum'] == s['rms_sum_large']}")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "summary": summary,
                                               "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
