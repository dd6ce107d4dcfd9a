"""The adaptive solver is compiled once, not per structure: the structures' entries reach it as addresses."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fuzzydob
from fuzzydob import simulate
from fuzzydob.engine import cache, codegen, generic
from fuzzydob.engine.solvers import common


def test_two_structures_run_on_one_compiled_solver():
    loops = [fuzzydob.paper_example(1, observer="state-gain"), fuzzydob.paper_example(2, observer="state-gain")]
    for loop in loops:
        assert simulate(loop, t_final=2.0, method="dopri5").ok
        assert simulate(loop, t_final=2.0, method="rk4").ok and simulate(loop, t_final=2.0, method="euler", dt=1e-4).ok
    solver = codegen.solvers()
    assert len(solver.integrate.signatures) == 1  # one machine code for both structures
    assert len(solver.integrate_fixed.signatures) == 1  # and one for RK4 and Euler, for both
    entries = [codegen.load_solver(loop, "entries") for loop in loops]
    assert entries[0] is not entries[1]
    lp = [common.structure_array(module, solver) for module in entries]
    for module, row in zip(entries, lp):
        assert row[solver.S_NS] == module.N_S and row[solver.S_NGUARD] == module.N_GUARD
    assert lp[0][solver.S_NGUARD] != lp[1][solver.S_NGUARD]  # Example 2's dead zone has guards of its own
    assert not np.any(lp[0][: len(entries[0].ENTRIES)] == lp[1][: len(entries[1].ENTRIES)])  # and its own code


_NEW_PROCESS = """
import fuzzydob
from fuzzydob.engine import codegen
loop = fuzzydob.paper_example(1, observer="state-gain")
assert fuzzydob.simulate(loop, t_final=1.0, method="dopri5").ok
solver = codegen.solvers().integrate
entry = codegen.load_solver(loop, "entries").evaluate_entry
print(sum(solver.stats.cache_hits.values()), sum(solver.stats.cache_misses.values()),
      sum(entry.stats.cache_hits.values()), sum(entry.stats.cache_misses.values()))
"""


def test_a_new_process_loads_the_solver_and_the_entries_without_compiling():
    # built here: past what a structure runs on the generic right-hand side, so it compiles its own entries
    long = generic.GENERIC_STEPS * 1e-3 + 1.0
    assert simulate(fuzzydob.paper_example(1, observer="state-gain"), t_final=long, method="dopri5").ok
    out = subprocess.run([sys.executable, "-c", _NEW_PROCESS], env=dict(os.environ), capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["1", "0", "1", "0"]  # loaded from numba's cache, compiled neither


def test_where_the_package_folder_is_read_only_the_solver_is_a_copy_in_the_cache(monkeypatch):
    package = Path(codegen.importlib.import_module(codegen.SOLVERS).__file__)
    monkeypatch.setattr(cache, "why_unwritable", lambda folder: "read-only file system")
    monkeypatch.setattr(codegen, "_LOADED", {})  # as in a new process
    module = codegen.solvers()
    assert module.__name__.startswith("fuzzydob_solvers_")
    assert Path(module.__file__).parent == cache.cache_dir()
    assert Path(module.__file__).read_text(encoding="utf-8") == package.read_text(encoding="utf-8")
    assert module.integrate is not sys.modules[codegen.SOLVERS].integrate


_RUN = """
import logging, sys
import fuzzydob
from fuzzydob.engine import cache
if sys.argv[1] == "read-only":  # as where the package's folder cannot be written: the solver's copy in the cache
    cache.why_unwritable = lambda folder: "read-only file system"
logging.basicConfig(level=logging.INFO)  # says what it compiles, as fuzzydob run does
from fuzzydob.engine import generic
# past what a structure runs on the generic right-hand side: the run compiles its own entries
long = generic.GENERIC_STEPS * 1e-3 + 1.0
assert fuzzydob.simulate(fuzzydob.paper_example(1, observer="state-gain"), t_final=long, method="dopri5").ok
"""


@pytest.mark.parametrize("package", ["writable", "read-only"])
def test_a_second_process_on_a_warm_cache_compiles_nothing(tmp_path, package):
    env = {**os.environ, "FUZZYDOB_CACHE_DIR": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", _RUN, package], env=env, capture_output=True, text=True, check=True)
            for _ in range(2)]
    first, second = (run.stdout + run.stderr for run in runs)
    assert "compiling fuzzydob_entries_" in first  # the structure's entries, in the empty cache
    if package == "read-only":
        assert "compiling fuzzydob_solvers_" in first  # the solvers' copy, in the empty cache
    assert "compiling" not in second, second
