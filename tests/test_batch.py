"""Batches: many runs of one structure in one compiled call (a study's metrics), each row the
single run's to the bit, and the inputs a batch refuses."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from numba import njit

import fuzzydob
from fuzzydob.metrics import RECORD_MEASURES, reduce_record
from fuzzydob.engine import codegen
from fuzzydob.engine.solvers import batch
from fuzzydob.simulate import Settings, run_metrics, run_metrics_batch
from fuzzydob.system.sensing.sampled import Measurement

EX1 = fuzzydob.paper_example(1, observer="state-gain")


def _variants(loop, n: int, seed: int = 3) -> list:
    """``loop`` with ``n`` draws of ``c1`` and ``x0[0]``: one structure, other numbers."""
    rng = np.random.default_rng(seed)
    return [dataclasses.replace(loop, controller=dataclasses.replace(loop.controller, c1=float(c)), x0=(float(x), *loop.x0[1:]))
            for c, x in zip(rng.uniform(2.0, 5.0, n), rng.uniform(0.0, 1.0, n))]


def _same(a: list[dict], b: list[dict]) -> bool:
    """Equal to the bit, NaN equal to NaN (json writes floats by their shortest exact repr)."""
    return json.dumps(a) == json.dumps(b)


@pytest.mark.parametrize("cfg", [Settings(t_final=2.0), Settings(t_final=2.0, method="euler", dt=2e-4),
                                 Settings(t_final=2.0, method="dopri5", rtol=1e-6)], ids=["rk4", "euler", "dopri5"])
def test_a_batch_is_its_single_runs_to_the_bit(cfg):
    """Runs of two structures interleaved, one that diverges (run again alone for its message), and
    a sampled-data loop (which runs alone): every row is run_metrics' own, in order."""
    none = dataclasses.replace(fuzzydob.paper_example(1, observer="none"), x0=(3.0, 1.0, 0.5))  # diverges near t = 1 s
    sampled = dataclasses.replace(fuzzydob.paper_example(2, observer="set-invariance"),
                                  measurement=Measurement(sample_time=0.002, noise_std=0.01, seed=4))
    loops = _variants(EX1, 5)
    loops[2:2] = [none]
    loops.insert(4, fuzzydob.paper_example(1, observer="constant-gain"))
    loops.append(sampled)
    single = [run_metrics(loop, cfg) for loop in loops]
    rows = run_metrics_batch(loops, cfg, scratch={})
    assert _same(rows, single)
    assert [r["status"] for r in rows].count("diverged") == 1 and rows[2]["status"] == "diverged"
    assert len({r["rms_e1_last10s"] for r in rows}) == len(rows)  # every run is its own
    if cfg.method == "dopri5":
        assert all(r["n_rhs"] > 0 and r["n_steps"] > 0 for r in rows)


def test_a_batch_gives_the_same_rows_on_a_scratch_its_thread_shares_with_single_runs():
    cfg = Settings(t_final=2.0, method="dopri5")
    scratch: dict = {}
    loops = _variants(EX1, 4, seed=8)
    first = run_metrics_batch(loops, cfg, scratch=scratch)
    run_metrics(fuzzydob.paper_example(1, observer="none"), cfg, scratch=scratch)  # leaves its record and events there
    assert _same(run_metrics_batch(loops[::-1], cfg, scratch=scratch), first[::-1])
    assert run_metrics_batch([], cfg) == []


def test_a_batch_refuses_two_structures_a_measurement_and_a_bad_window():
    cfg = Settings(t_final=1.0)
    reduce = reduce_record
    cols = np.zeros(5, dtype=np.int64)
    n_out = len(RECORD_MEASURES)
    with pytest.raises(ValueError, match="one structure"):
        batch.integrate([EX1, fuzzydob.paper_example(1, observer="set-invariance")], cfg, reduce, cols, 10.0, n_out)
    sampled = dataclasses.replace(EX1, measurement=Measurement(sample_time=0.002))
    with pytest.raises(ValueError, match="without a measurement"):
        batch.integrate([sampled, sampled], cfg, reduce, cols, 10.0, n_out)
    with pytest.raises(ValueError, match="window"):
        run_metrics_batch([EX1], cfg, window=0.0)
    with pytest.raises(ValueError, match="state_bound"):  # each loop checked, as run_metrics does
        run_metrics_batch([dataclasses.replace(EX1, x0=(1e9, *EX1.x0[1:]))], cfg)


@njit(cache=False)
def _reduce_returning_a_number(rec, cols, window, work, out):
    out[0] = rec[0, 0]
    return 1.0


def test_a_function_called_through_its_address_must_return_what_its_callers_read():
    solvers = codegen.solvers()
    with pytest.raises(TypeError, match="returns float64"):
        batch.address(_reduce_returning_a_number, solvers.REDUCE_TYPE)
    assert batch.address(reduce_record, solvers.REDUCE_TYPE) > 0
