"""The optimiser's own cost: a tuning against one study batch of the very same runs.

A tuning runs each generation as one batch through the study engine; what it adds is the
optimiser, the bookkeeping of evaluations and one batch per generation instead of one for all.
This benchmark tunes, then runs every run of its history again as a single study (the same loops,
the same threads), and reports the time per run of each and their ratio (target: at most 1.2).

    python bench/bench_tuning.py [--budget 480] [--t-final 30] [--workers 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import time

from fuzzydob.studies import plan, run_chunks, runs
from fuzzydob.studies.spec import Run
from fuzzydob.tuning import load, tune


def tuning(budget: int, t_final: float) -> dict:
    return {"tune": {"base": "example-1", "set": {"simulation.t_final": t_final}, "objective": "control_energy",
                     "constraints": ["rms_e1_last10s <= 0.02"], "seed": 1, "budget": budget, "popsize": 8,
                     "gain": [{"key": "controller.c1", "range": [0.5, 30.0], "scale": "log"},
                              {"key": "observer.k0", "range": [1.0, 50.0], "scale": "log"}],
                     "vary": [{"key": "reference.parameters.A", "values": [0.5, 1.0]}]}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=480)
    ap.add_argument("--t-final", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    t = load(tuning(args.budget, args.t_final))
    tune(load(tuning(64, 2.0)), workers=args.workers, progress=lambda m: None)  # compile / load the structure
    t0 = time.perf_counter()
    res = tune(t, workers=args.workers, progress=lambda m: None)
    t_tune = time.perf_counter() - t0
    hist = res.history[res.history["generation"] >= 0]

    batch = [Run(index=int(r["run"]), sample=int(r["scenario"]),
                 values=tuple((k, float(r[k])) for k in t.keys) + t.scenarios[int(r["scenario"])], seed=None)
             for _, r in hist.iterrows()]
    t0 = time.perf_counter()
    memo: dict = {}
    built = [(r, *runs.build(t.base, r, memo)) for r in batch]
    chunks, _, _ = plan(built, args.workers)
    rows = [row for chunk in run_chunks(t.base, chunks, args.workers) for row in chunk]
    t_study = time.perf_counter() - t0
    assert len(rows) == len(hist)

    n = len(hist)
    out = {"runs": n, "generations": res.generations, "workers": args.workers, "t_final": args.t_final,
           "tuning_s": t_tune, "study_batch_s": t_study, "tuning_per_run_ms": 1e3 * t_tune / n,
           "study_per_run_ms": 1e3 * t_study / n, "ratio": t_tune / t_study}
    print(f"{n} runs of {args.t_final:g} s in {res.generations} generations on {args.workers} worker(s)")
    print(f"  tuning       {t_tune:8.2f} s  ({out['tuning_per_run_ms']:.1f} ms per run)")
    print(f"  one batch    {t_study:8.2f} s  ({out['study_per_run_ms']:.1f} ms per run)")
    print(f"  ratio        {out['ratio']:8.2f}   (target <= 1.2)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
