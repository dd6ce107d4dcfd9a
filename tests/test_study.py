"""Studies: the design, a row against the single run, workers and chunks, resume after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st_

from fuzzydob.front.cli import main
from fuzzydob.studies import StudyError, load, study
from fuzzydob.studies import spec
from fuzzydob.studies.runs import build, experiment

EXE = Path(sys.executable).with_name("fuzzydob")
SHORT = {"simulation.t_final": 2.0}


def _study(vary, design="grid", **kw):
    return {"study": {"base": "example-1", "design": design, "set": kw.pop("set", SHORT), "vary": vary, **kw}}


# --- the design ---------------------------------------------------------------------------


def test_a_grid_is_every_combination_in_file_order():
    st = load(_study([{"key": "observer", "values": ["state-gain", "none"]},
                      {"key": "controller.c1", "range": [1.0, 100.0], "num": 3, "scale": "log"}]))
    runs = spec.runs(st, noise=False)
    assert [dict(r.values) for r in runs] == [
        {"observer": o, "controller.c1": c} for o in ("state-gain", "none") for c in (1.0, 10.0, 100.0)]
    assert [r.index for r in runs] == list(range(6))
    assert [r.sample for r in runs] == list(range(6))  # no key is marked each: every point its own sample


@pytest.mark.parametrize("design", ["random", "sobol", "lhs"])
def test_random_designs_are_drawn_once_from_the_seed_within_their_ranges(design):
    table = _study([{"key": "controller.c1", "range": [2.0, 4.0]},
                    {"key": "reference.parameters.A", "range": [0.1, 10.0], "scale": "log"},
                    {"key": "measurement.sample_time", "values": [0.001, 0.002, 0.005]},
                    {"key": "observer", "values": ["state-gain", "none"], "each": True}],
                   design=design, samples=12, seed=7)
    a, b = spec.runs(load(table), noise=True), spec.runs(load(table), noise=True)
    assert a == b and len(a) == 24
    c1 = np.array([dict(r.values)["controller.c1"] for r in a])
    A = np.array([dict(r.values)["reference.parameters.A"] for r in a])
    assert np.all((2.0 <= c1) & (c1 <= 4.0)) and np.all((0.1 <= A) & (A <= 10.0))
    assert {dict(r.values)["measurement.sample_time"] for r in a} <= {0.001, 0.002, 0.005}
    # each = true: both observers run every draw, with the same values and the same noise seed
    for r0, r1 in zip(a[0::2], a[1::2]):
        v0, v1 = dict(r0.values), dict(r1.values)
        assert (v0.pop("observer"), v1.pop("observer")) == ("state-gain", "none")
        assert v0 == v1 and r0.sample == r1.sample and r0.seed == r1.seed
    assert len({r.seed for r in a}) == 12
    other = spec.runs(load({"study": {**table["study"], "seed": 8}}), noise=True)
    assert [r.values for r in other] != [r.values for r in a]


def test_a_latin_hypercube_puts_one_draw_in_each_stratum():
    st = load(_study([{"key": "controller.c1", "range": [0.0, 10.0]}], design="lhs", samples=10, seed=3))
    c1 = sorted(dict(r.values)["controller.c1"] for r in spec.runs(st, noise=False))
    assert [int(v) for v in c1] == list(range(10))


def test_the_noise_seed_is_the_seed_sequence_of_the_study_seed_and_the_sample():
    assert spec.noise_seed(1, 5) == int(np.random.SeedSequence(1, spawn_key=(5,)).generate_state(1)[0])
    assert spec.noise_seed(1, 5) != spec.noise_seed(1, 6) != spec.noise_seed(2, 6)


def test_a_list_is_varied_whole_or_by_element():
    st = load(_study([{"key": "initial.x0", "values": [[0.5, 1.0, 0.5], [0.2, 0.0, 0.0]]},
                      {"key": "controller.c1", "values": [3.5]}]))
    loops = [build(st, r)[0] for r in spec.runs(st, noise=False)]
    assert [lp.x0 for lp in loops] == [(0.5, 1.0, 0.5), (0.2, 0.0, 0.0)]
    st = load(_study([{"key": "initial.x0[1]", "values": [-1.0, 2.0]}]))
    assert [build(st, r)[0].x0 for r in spec.runs(st, noise=False)] == [(0.5, -1.0, 0.5), (0.5, 2.0, 0.5)]


def test_observer_by_name_takes_the_papers_gains():
    st = load({"study": {"base": "example-2", "vary": [{"key": "observer", "values": ["constant-gain", "set-invariance"]}]}})
    obs = [build(st, r)[0].observer for r in spec.runs(st, noise=False)]
    assert obs[0].L == 7.5 and obs[1].c2 == 7.5


def test_observer_by_name_carries_over_the_gain_of_the_files_observer(tmp_path):
    """The fourth-order example's observer is state-gain with k0 = 6: each observer with a gain
    (its class's gain_key) named in its place takes 6 as that gain, and one given as L = 3 gives
    3; an ESO's table leaves out its order, which is then the plant's."""
    base = Path(__file__).resolve().parents[1] / "examples" / "fourth_order.toml"
    names = ["set-invariance", "constant-gain", "state-gain", "none", {"type": "eso", "omega_o": 10.0}]
    st = load({"study": {"base": str(base), "vary": [{"key": "observer", "values": names}]}})
    obs = [build(st, r)[0].observer for r in spec.runs(st, noise=False)]
    assert [o.kind for o in obs] == ["set-invariance", "constant-gain", "state-gain", "none", "eso"]
    assert (obs[0].c2, obs[1].L, obs[2].k0) == (6.0, 6.0, 6.0)
    assert obs[4].n == 4
    other = tmp_path / "constant_gain.toml"
    other.write_text(base.read_text().replace('type = "state-gain"\nk0 = 6.0', 'type = "constant-gain"\nL = 3.0'))
    st = load({"study": {"base": str(other), "vary": [{"key": "observer", "values": ["state-gain", "set-invariance"]}]}})
    obs = [build(st, r)[0].observer for r in spec.runs(st, noise=False)]
    assert (obs[0].k0, obs[1].c2) == (3.0, 3.0)


# --- a row is the single run --------------------------------------------------------------


def test_a_row_equals_the_single_run_of_fuzzydob_run(tmp_path):
    df = study(_study([{"key": "observer", "values": ["state-gain", "set-invariance"]},
                       {"key": "reference.parameters.A", "values": [0.5, 1.25]}], set={"simulation.t_final": 3.0}),
               workers=2, quiet=True, progress=lambda msg: None)
    for _, row in df.iterrows():
        out = tmp_path / f"run{row['run']}"
        code = main(["run", "--example", "1", "--observer", row["observer"], "--t-final", "3",
                     "--set", f"reference.parameters.A={row['reference.parameters.A']}", "--out", str(out)])
        assert code in (0, 3)
        single = json.loads((out / "metrics.json").read_text())
        for key, value in single.items():
            if key == "units":
                continue
            if isinstance(value, float):
                assert row[key] == pytest.approx(value, rel=1e-12, abs=0), key
            elif value is None:  # a non-finite value
                assert not np.isfinite(row[key]), key
            else:
                assert row[key] == value, key
    assert df["rms_e1_last10s"].nunique() == 4  # the amplitude and the observer both matter


def test_the_table_does_not_depend_on_workers_or_chunks(tmp_path):
    table = _study([{"key": "controller.c1", "range": [2.0, 5.0], "num": 3},
                    {"key": "observer", "values": ["state-gain", "none"]}], set={"simulation.t_final": 3.0})
    quiet = {"quiet": True, "progress": lambda msg: None}
    one = study(table, tmp_path / "one", workers=1, chunk=6, **quiet)
    two = study(table, tmp_path / "two", workers=2, chunk=1, **quiet)
    pd.testing.assert_frame_equal(one, two, check_exact=True)
    assert (tmp_path / "one" / "runs.csv").read_bytes() == (tmp_path / "two" / "runs.csv").read_bytes()
    back = pd.read_parquet(tmp_path / "two" / "runs.parquet")
    pd.testing.assert_frame_equal(back, two, check_exact=True)
    assert list(two.columns[:3]) == ["run", "controller.c1", "observer"] and list(two["run"]) == list(range(6))
    assert set(two["status"]) == {"ok", "diverged"}  # Example 1 without an observer diverges: a row, not an error


def test_noise_seeds_are_columns_and_runs_with_them_are_the_single_run():
    table = _study([{"key": "observer", "values": ["state-gain", "constant-gain"], "each": True}], design="random",
                   samples=2, seed=5, set={"simulation.t_final": 2.0, "measurement.noise_std": 0.01,
                                           "measurement.sample_time": 0.002})
    df = study(table, workers=2, quiet=True, progress=lambda msg: None)
    assert list(df["seed"]) == [spec.noise_seed(5, j) for j in (0, 0, 1, 1)]
    st = load(table)
    r = spec.runs(st, noise=True)[3]
    assert experiment(st, r)["measurement"]["seed"] == df["seed"][3]
    assert df["rms_e1_last10s"][2] != df["rms_e1_last10s"][0]  # another draw of the noise


@pytest.mark.parametrize("base, vary, set_", [
    ("example-1", [{"key": "controller.c1", "range": [2.0, 5.0]}, {"key": "initial.x0[0]", "range": [0.0, 1.0]},
                   {"key": "simulation.t_final", "values": [2.0, 3.0]}], {}),
    ("example-2", [{"key": "initial.x0", "values": [[0.1, 0.0], [0.2, -0.1]]}, {"key": "observer.c2", "range": [5.0, 9.0]},
                   {"key": "measurement.noise_std", "range": [0.0, 0.01]}, {"key": "filtered_error.lambdas[0]", "range": [1.0, 3.0]}],
     {"simulation.t_final": 2.0, "observer": "set-invariance", "measurement.sample_time": 0.002}),
])
def test_a_run_built_by_replacing_numbers_is_the_run_built_from_its_tables(base, vary, set_):
    """Runs that differ in numbers only are the first run with those numbers replaced
    (studies/variants.py); each equals the run built from its tables, component by component,
    number by number, in its structure."""
    from fuzzydob.engine import codegen
    from fuzzydob.studies import variants

    table = {"study": {"base": base, "design": "random", "samples": 6, "seed": 3, "set": set_, "vary": vary}}
    st = load(table)
    memo: dict = {}
    design = spec.runs(st, noise=True)
    replaced = [build(st, r, memo) for r in design]
    base_run = variants._base(st, memo)
    assert base_run is not None and base_run.on and base_run.checked  # the runs after the first were replaced
    for r, (loop, settings) in zip(design, replaced):
        loop_t, settings_t = build(st, r)  # no memo: from the tables
        assert loop == loop_t and settings == settings_t
        for a, b in zip(codegen.pack(loop), codegen.pack(loop_t)):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(loop.initial_state(), loop_t.initial_state())
        assert codegen.structure_key(loop) == codegen.structure_key(loop_t)
    assert len({(codegen.pack(loop)[0].tobytes(), loop.x0, settings) for loop, settings in replaced}) == len(design)


def test_a_replaced_run_whose_number_is_refused_has_the_message_of_its_tables():
    st = load(_study([{"key": "controller.c1", "values": [2.0, -1.0]}]))
    memo: dict = {}
    first, bad = spec.runs(st, noise=False)
    build(st, first, memo)
    with pytest.raises(StudyError, match=r"^run 1 \(controller.c1 = -1.0\): controller.c1: must be > 0, got -1.0$"):
        build(st, bad, memo)


@settings(max_examples=60, deadline=None)
@given(st_.data())
def test_the_rows_kept_chunk_by_chunk_are_the_table_of_every_row(data):
    """A study keeps its rows as one DataFrame per chunk (studies/__init__.py, _Rows): assembled,
    they are `table` of every row, columns, order, types and values, whatever the chunks and the
    order they finish in, with keys that only some rows have, ints and floats in one column, NaN,
    strings and booleans."""
    from fuzzydob.studies import _Rows, table

    n = data.draw(st_.integers(1, 12))
    rows = []
    for run in range(n):
        row = {"run": run, "controller.c1": data.draw(st_.sampled_from([1, 2.5, 3])),
               "status": data.draw(st_.sampled_from(["ok", "diverged"])), "rms": data.draw(st_.floats(allow_nan=True)),
               "tracking": data.draw(st_.booleans())}
        if data.draw(st_.booleans()):  # an adaptive run's counts, or an output-feedback run's error
            row[data.draw(st_.sampled_from(["n_rhs", "max_abs_x_hat_error"]))] = data.draw(st_.integers(0, 9))
        rows.append(row)
    order = data.draw(st_.permutations(rows))
    cuts = sorted(data.draw(st_.lists(st_.integers(0, n), max_size=4)))
    kept = _Rows()
    for a, b in zip([0, *cuts], [*cuts, n]):
        kept.add(list(order[a:b]))
    pd.testing.assert_frame_equal(kept.table(), table(rows), check_exact=True)


# --- the folder: refusals, resume ---------------------------------------------------------


def test_a_different_study_on_a_folder_with_results_is_refused_unless_restarted(tmp_path):
    quiet = {"quiet": True, "progress": lambda msg: None}
    first = _study([{"key": "controller.c1", "values": [2.0, 3.0]}])
    study(first, tmp_path / "S", workers=1, **quiet)
    other = _study([{"key": "controller.c1", "values": [2.0, 4.0]}])
    with pytest.raises(StudyError, match="holds the results of a different study.*--restart"):
        study(other, tmp_path / "S", workers=1, **quiet)
    df = study(other, tmp_path / "S", workers=1, restart=True, **quiet)
    assert list(df["controller.c1"]) == [2.0, 4.0]
    assert len(pd.read_csv(tmp_path / "S" / "runs.csv")) == 2
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "notes.txt").write_text("mine")
    with pytest.raises(StudyError, match="holds no study"):
        study(first, tmp_path / "plain", workers=1, **quiet)
    assert [p.name for p in (tmp_path / "plain").iterdir()] == ["notes.txt"]


def test_a_complete_folder_rerun_runs_nothing_and_gives_the_same_table(tmp_path):
    table = _study([{"key": "controller.c1", "values": [2.0, 3.0, 4.0]}])
    said = []
    a = study(table, tmp_path / "S", workers=2, quiet=True, progress=said.append)
    b = study(table, tmp_path / "S", workers=2, quiet=True, progress=said.append)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert any("3 already done; 0 to run" in line for line in said)
    # the tables and the report take seconds even with nothing run: it says so before
    writing = f"study: writing runs.parquet, runs.csv and the report into {tmp_path / 'S'} ..."
    assert said.count(writing) == 2 and said.index(writing) < [i for i, v in enumerate(said) if v.startswith("study: 3 runs in")][0]


def _chunks(out: Path) -> int:
    return len(list((out / "chunks").glob("chunk-*.json"))) if (out / "chunks").is_dir() else 0


def test_a_study_killed_with_sigkill_resumes_to_the_uninterrupted_table(tmp_path):
    """SIGKILL when about half of the chunks are on disk; the same command again completes, no run twice."""
    file = tmp_path / "s.toml"
    file.write_text(
        '[study]\nbase = "example-1"\nset = { "simulation.t_final" = 8.0 }\n'
        '[[study.vary]]\nkey = "controller.c1"\nrange = [2.0, 5.0]\nnum = 16\n'
    )
    whole = tmp_path / "whole"
    argv = ["study", str(file), "--workers", "2", "--chunk", "1", "--quiet"]
    assert subprocess.run([EXE, *argv, "--out", str(whole)], capture_output=True, timeout=600).returncode == 0
    out = tmp_path / "killed"
    proc = subprocess.Popen([EXE, *argv, "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while _chunks(out) < 8 and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert proc.poll() is None, "the study ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    on_disk = _chunks(out)
    assert 8 <= on_disk < 16 and not (out / "runs.csv").exists()
    again = subprocess.run([EXE, *argv, "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"{on_disk} already done; {16 - on_disk} to run" in again.stderr
    assert (out / "runs.csv").read_bytes() == (whole / "runs.csv").read_bytes()
    ran = [json.loads(p.read_text()) for p in (out / "chunks").glob("chunk-*.json")]
    indices = [r["run"] for rows in ran for r in rows]
    assert sorted(indices) == list(range(16))  # every run once
    assert not list(out.glob("**/.*tmp-*"))  # no temporary file left behind


def test_kept_signals_are_the_single_runs_in_a_store_that_xarray_opens_and_resume_alike(tmp_path):
    import xarray as xr

    from fuzzydob.simulate import run as simulate_run

    table = _study([{"key": "controller.c1", "values": [2.0, 5.0]}, {"key": "simulation.t_final", "values": [2.0, 1.0]}],
                   set={}, keep=["y", "u", "e_f"], keep_dt=0.1)
    st = load(table)
    with pytest.raises(StudyError, match="study.keep: the kept signals are written to DIR/signals.zarr"):
        study(table, None, quiet=True, progress=lambda _: None)
    df = study(table, tmp_path / "S", workers=2, chunk=1, quiet=True, progress=lambda _: None)
    ds = xr.open_zarr(tmp_path / "S" / "signals.zarr")
    assert dict(ds.sizes) == {"run": 4, "t": 21} and sorted(ds.data_vars) == ["e_f", "u", "y"]
    np.testing.assert_allclose(ds.t.values, np.arange(21) * 0.1, rtol=0, atol=1e-12)
    for r in spec.runs(st, noise=False):
        result = simulate_run(*build(st, r))
        for name in ("y", "u", "e_f"):
            got = ds[name].sel(run=r.index).values
            n = len(result[name][::10])
            assert np.array_equal(got[:n], result[name][::10]) and np.all(np.isnan(got[n:]))
        assert n == (21 if dict(r.values)["simulation.t_final"] == 2.0 else 11)
    assert df["run"].tolist() == [0, 1, 2, 3]
    # a lost chunk (its rows and signals) and a stray file of signals: the rerun restores the same store
    whole = {name: ds[name].values.copy() for name in ds.data_vars}
    lost = sorted((tmp_path / "S" / "chunks").glob("chunk-*.json"))[2]
    lost.unlink()
    lost.with_suffix(".npz").rename(tmp_path / "S" / "chunks" / "chunk-0000009-stray.npz")
    said = []
    study(table, tmp_path / "S", workers=2, chunk=1, quiet=True, progress=said.append)
    assert any("3 already done; 1 to run" in line for line in said)
    again = xr.open_zarr(tmp_path / "S" / "signals.zarr")
    for name, values in whole.items():
        assert np.array_equal(again[name].values, values, equal_nan=True)
    assert not (tmp_path / "S" / "chunks" / "chunk-0000009-stray.npz").exists()
    assert len(list((tmp_path / "S" / "chunks").glob("*.npz"))) == len(list((tmp_path / "S" / "chunks").glob("*.json"))) == 4


# --- the command --------------------------------------------------------------------------


def test_the_quick_form_varies_an_example_without_a_file(tmp_path, capsys):
    code = main(["study", "--example", "2", "--vary", "observer=state-gain,none", "--vary", "controller.c1=2,3",
                 "--set", "simulation.t_final=2", "--out", str(tmp_path / "Q"), "--quiet"])
    assert code == 0
    df = pd.read_csv(tmp_path / "Q" / "runs.csv")
    assert list(df["observer"]) == ["state-gain", "state-gain", "none", "none"] and list(df["controller.c1"]) == [2, 3, 2, 3]
    err = capsys.readouterr().err
    assert "4 runs, 0 already done" in err and "100%" in err
    study_toml = (tmp_path / "Q" / "study.toml").read_text()
    assert 'base = "example-2"' in study_toml and "[base.plant]" in study_toml


BAD = sorted((Path(__file__).parent / "bad_studies").glob("*.toml"))


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_a_bad_study_file_exits_2_with_one_line_and_writes_nothing(path, tmp_path, capsys):
    expected = path.read_text().splitlines()[0].removeprefix("# expect: ").strip()
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fuzzydob: error: "), err
    assert expected in err[0], (expected, err[0])
    assert not out.exists()


@pytest.mark.parametrize("argv, expected", [
    (["--vary", "plant.parameters.zz=1,2"],
     "run 0 (plant.parameters.zz = 1): plant.parameters.zz: unused, no expression of the plant names it "
     "(its expressions use no parameters)"),
    (["--vary", "controller.c1=2,3", "--set", "reference.parameters.a=1"],
     "run 0 (controller.c1 = 2): reference.parameters.a: unused, no expression of the reference names it "
     "(did you mean 'A'?)"),
])
def test_a_quick_study_of_an_unused_parameter_exits_2_and_writes_nothing(argv, expected, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["study", "--example", "1", *argv, "--out", str(out), "--quiet"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"fuzzydob: error: {expected}"]
    assert not out.exists()


def test_the_number_of_runs_is_counted_as_the_design_makes_them():
    for design, samples, each in (("grid", None, False), ("grid", None, True), ("random", 5, False), ("lhs", 3, True)):
        vary = [{"key": "controller.c1", "range": [1.0, 5.0], **({"num": 4} if design == "grid" else {})},
                {"key": "observer", "values": ["state-gain", "none", "set-invariance"], "each": each}]
        if design != "grid" and not each:
            vary = vary[:1]
        st = load({"study": {"base": "example-1", "design": design, "vary": vary,
                             **({"samples": samples} if samples else {})}})
        assert spec.n_runs(st) == len(spec.runs(st, noise=False))
    # beyond the float range and int64, exactly
    huge = load({"study": {"base": "example-1", "vary": [{"key": f"controller.{k}", "range": [1.0, 2.0], "num": 10**12}
                                                          for k in ("c1", "gamma")]}})
    assert spec.n_runs(huge) == 10**24


def test_max_runs_sets_the_limit_and_nothing_is_written(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["study", "--example", "1", "--vary", "controller.c1=2,3,4", "--out", str(out), "--quiet"]
    assert main([*argv, "--max-runs", "2"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "fuzzydob: error: study: a grid of 3 = 3 runs, more than the limit of 2: give fewer values or a smaller num "
        "(or raise the limit with --max-runs)"]
    assert not out.exists()
    assert main([*argv, "--max-runs", "0"]) == 2
    assert capsys.readouterr().err.strip() == "fuzzydob: error: argument --max-runs: must be >= 1, got 0"
    with pytest.raises(StudyError, match="more than the limit of 2"):
        study({"study": {"base": "example-1", "vary": [{"key": "controller.c1", "values": [2.0, 3.0, 4.0]}]}}, max_runs=2)
    assert not out.exists()


def test_the_corpus_of_bad_study_files_is_there():
    assert len(BAD) >= 15


def test_a_single_run_does_not_import_scipy_stats():
    """fuzzydob run writes its folder through the report, which imports the study package; the
    Sobol and Latin-hypercube designs import scipy.stats (about 2 s) only when a study uses them."""
    code = ("import sys, fuzzydob.front.cli, fuzzydob.front.report, fuzzydob.studies; "
            "print('scipy.stats' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
