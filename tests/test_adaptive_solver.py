"""The adaptive solver is compiled once, not per structure: the structures' entries reach it as addresses."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

import fuzzydob
from fuzzydob import simulate
from fuzzydob.engine import cache, codegen
from fuzzydob.engine.solvers import adaptive


def test_two_structures_run_on_one_compiled_solver():
    loops = [fuzzydob.paper_example(1, observer="state-gain"), fuzzydob.paper_example(2, observer="state-gain")]
    for loop in loops:
        assert simulate(loop, t_final=2.0, method="dopri5").ok
    solver = codegen.adaptive_solver()
    assert len(solver.integrate.signatures) == 1  # one machine code for both structures
    entries = [codegen.load_solver(loop, "adaptive") for loop in loops]
    assert entries[0] is not entries[1]
    lp = [adaptive.structure_array(module, solver) for module in entries]
    for module, row in zip(entries, lp):
        assert row[solver.S_NS] == module.N_S and row[solver.S_NGUARD] == module.N_GUARD
    assert lp[0][solver.S_NGUARD] != lp[1][solver.S_NGUARD]  # Example 2's dead zone has guards of its own
    assert not np.any(lp[0][: len(entries[0].ENTRIES)] == lp[1][: len(entries[1].ENTRIES)])  # and its own code


_NEW_PROCESS = """
import fuzzydob
from fuzzydob.engine import codegen
loop = fuzzydob.paper_example(1, observer="state-gain")
assert fuzzydob.simulate(loop, t_final=1.0, method="dopri5").ok
solver = codegen.adaptive_solver().integrate
entry = codegen.load_solver(loop, "adaptive").evaluate_entry
print(sum(solver.stats.cache_hits.values()), sum(solver.stats.cache_misses.values()),
      sum(entry.stats.cache_hits.values()), sum(entry.stats.cache_misses.values()))
"""


def test_a_new_process_loads_the_solver_and_the_entries_without_compiling():
    assert simulate(fuzzydob.paper_example(1, observer="state-gain"), t_final=1.0, method="dopri5").ok  # built here
    out = subprocess.run([sys.executable, "-c", _NEW_PROCESS], env=dict(os.environ), capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["1", "0", "1", "0"]  # loaded from numba's cache, compiled neither


def test_where_the_package_folder_is_read_only_the_solver_is_a_copy_in_the_cache(monkeypatch):
    package = Path(codegen.importlib.import_module(codegen.ADAPTIVE_SOLVER).__file__)
    monkeypatch.setattr(cache, "why_unwritable", lambda folder: "read-only file system")
    monkeypatch.setattr(codegen, "_LOADED", {})  # as in a new process
    module = codegen.adaptive_solver()
    assert module.__name__.startswith("fuzzydob_adaptive_solver_")
    assert Path(module.__file__).parent == cache.cache_dir()
    assert Path(module.__file__).read_text(encoding="utf-8") == package.read_text(encoding="utf-8")
    assert module.integrate is not sys.modules[codegen.ADAPTIVE_SOLVER].integrate
