"""Batches: many runs of one structure in one compiled call (a study's metrics), each row the
single run's to the bit, and the inputs a batch refuses."""

from __future__ import annotations

import dataclasses
import importlib
import json

import numpy as np
import pytest
from numba import njit

import fuzzydob
from fuzzydob import Actuator
from fuzzydob.metrics import RECORD_REDUCTION, record_columns, record_params
from fuzzydob.engine import codegen
from fuzzydob.engine.solvers import batch
from fuzzydob.simulate import Settings, run_metrics, run_metrics_batch
from fuzzydob.system.sensing.sampled import Measurement

from conftest import CATALOGUE

EX1 = fuzzydob.paper_example(1, observer="state-gain")
simulate_mod = importlib.import_module("fuzzydob.simulate")  # the module, which fuzzydob.simulate (the function) hides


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
def test_a_batch_is_its_single_runs_to_the_bit(cfg, monkeypatch):
    """Runs of six structures interleaved, one that diverges (run again alone for its message),
    sampled-data loops of two sample times, output feedback and actuators of two saturation levels:
    every row is run_metrics' own, in order, and every other row came from a batch."""
    none = fuzzydob.paper_example(1, observer="none")  # completes 2 s
    diverging = dataclasses.replace(none, x0=(3.0, 1.0, 0.5))  # diverges near t = 1 s: run again alone
    ex2 = fuzzydob.paper_example(2, observer="set-invariance")
    sampled = [dataclasses.replace(ex2, measurement=Measurement(sample_time=0.002, noise_std=std, seed=seed))
               for std, seed in ((0.01, 4), (0.02, 5))]  # one batch, each with its own draw
    slower = dataclasses.replace(ex2, measurement=Measurement(sample_time=0.004, noise_std=0.01, seed=4))  # alone
    output_feedback = _variants(CATALOGUE["ex1-high-gain-sampled"], 2)  # a state observer: its errors reduced too
    actuated = [dataclasses.replace(EX1, actuator=Actuator(u_max=u_max)) for u_max in (4.0, 8.0)]  # and its saturation
    loops = _variants(EX1, 5)
    loops[2:2] = [diverging, none]
    loops[5:5] = _variants(fuzzydob.paper_example(1, observer="constant-gain"), 2)
    loops += [sampled[0], slower, sampled[1], actuated[0], *output_feedback, actuated[1]]
    single = [run_metrics(loop, cfg) for loop in loops]
    alone = []  # the runs made one at a time inside the batch: only the diverging and the sampled one
    real = simulate_mod.run_metrics
    monkeypatch.setattr(simulate_mod, "run_metrics", lambda loop, *a, **k: alone.append(loop) or real(loop, *a, **k))
    rows = run_metrics_batch(loops, cfg, scratch={})
    assert _same(rows, single)
    assert alone == [diverging, slower]  # again after its batch; the one loop of its sample time
    assert [r["status"] for r in rows].count("diverged") == 1 and rows[2]["status"] == "diverged"
    assert len({r["rms_e1_last10s"] for r in rows}) == len(rows)  # every run is its own
    assert rows[-1]["time_saturated"] < rows[-4]["time_saturated"] and "max_abs_x_hat_error" in rows[-2]
    if cfg.method == "dopri5":
        assert all(r["n_rhs"] > 0 and r["n_steps"] > 0 for r in rows)


def test_a_batch_gives_the_same_rows_on_a_scratch_its_thread_shares_with_single_runs():
    cfg = Settings(t_final=2.0, method="dopri5")
    scratch: dict = {}
    loops = _variants(EX1, 4, seed=8)
    first = run_metrics_batch(loops, cfg, scratch=scratch)
    other = _variants(EX1, 1, seed=9)[0]  # the same structure: it leaves its record and events there
    run_metrics(other, cfg, scratch=scratch)
    width = 1 + len(EX1.state_names) + len(EX1.signal_names)
    assert set(scratch) == {("rec", (201, width)), "events", ("work", 201)}  # one record, event log, workspace
    assert _same(run_metrics_batch(loops[::-1], cfg, scratch=scratch), first[::-1])
    assert run_metrics_batch([], cfg) == []
    assert _same(run_metrics_batch(iter(loops), cfg), first)  # any iterable


def test_a_batch_refuses_two_structures_two_sample_times_bad_columns_and_params_and_a_bad_window():
    cfg = Settings(t_final=1.0)
    names = ("t", *EX1.state_names, *EX1.signal_names)
    cols = record_columns(EX1)
    params = np.array([record_params(EX1, 10.0)] * 2)
    assert run_metrics_batch([EX1, EX1], cfg) == [run_metrics(EX1, cfg)] * 2
    with pytest.raises(ValueError, match="one structure"):
        batch.integrate([EX1, fuzzydob.paper_example(1, observer="set-invariance")], cfg, RECORD_REDUCTION, cols, params)
    sampled = [dataclasses.replace(EX1, measurement=Measurement(sample_time=h)) for h in (0.002, 0.004)]
    with pytest.raises(ValueError, match="one sample time"):
        batch.integrate(sampled, cfg, RECORD_REDUCTION, cols, params)
    for bad in (cols[:4], cols[:5], np.array([*cols[:4], len(names), -1]), np.array([*cols[:4], -1, -1]),
                np.array([*cols, 3, -1])):  # too few, beyond the record, a missing signal, a missing state
        with pytest.raises(ValueError, match=f"are not columns of this reduction of a record of {len(names)}"):
            batch.integrate([EX1, EX1], cfg, RECORD_REDUCTION, bad, params)
    with pytest.raises(ValueError, match=r"params: one row of 2 per loop, got the shape \(1, 2\)"):
        batch.integrate([EX1, EX1], cfg, RECORD_REDUCTION, cols, params[:1])
    with pytest.raises(ValueError, match="window"):
        run_metrics_batch([EX1], cfg, window=0.0)
    with pytest.raises(ValueError, match="state_bound"):  # each loop checked, as run_metrics does
        run_metrics_batch([dataclasses.replace(EX1, x0=(1e9, *EX1.x0[1:]))], cfg)
    with pytest.raises(TypeError, match="for one loop, use run_metrics"):
        run_metrics_batch(EX1, cfg)


@njit(cache=False)
def _reduce_returning_a_number(rec, cols, window, work, out):
    out[0] = rec[0, 0]
    return 1.0


def test_a_function_called_through_its_address_must_return_what_its_callers_read():
    solvers = codegen.solvers()
    with pytest.raises(TypeError, match="returns float64"):
        batch.address(_reduce_returning_a_number, solvers.REDUCE_TYPE)
    assert batch.address(RECORD_REDUCTION.function, solvers.REDUCE_TYPE) > 0


def test_a_batch_of_sampled_runs_is_cut_to_bound_the_noise_it_draws(monkeypatch):
    """Each batch draws its runs' noise beforehand: a group is cut into batches that hold at most
    BATCH_NOISE bytes of it, and the rows stay the single runs'."""
    cfg = Settings(t_final=2.0)
    loops = [dataclasses.replace(EX1, measurement=Measurement(sample_time=0.002, noise_std=0.01, seed=seed))
             for seed in range(5)]
    per_run = batch.noise_bytes(loops[0], cfg)
    assert per_run == 8 * 3 * (2000 // 2 + 1)
    sizes = []
    real = batch.integrate
    monkeypatch.setattr(batch, "integrate", lambda ls, *a, **k: sizes.append(len(ls)) or real(ls, *a, **k))
    monkeypatch.setattr(simulate_mod, "BATCH_NOISE", 2 * per_run)
    rows = run_metrics_batch(loops, cfg)
    assert sizes == [2, 2] and _same(rows, [run_metrics(loop, cfg) for loop in loops])  # the fifth alone
    assert len({r["rms_e1_last10s"] for r in rows}) == 5
