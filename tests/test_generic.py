"""The generic right-hand side (fuzzydob.engine.generic) against each structure's own: the same
records to the bit, on every catalogue loop, with RK4, Euler and dopri5."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import fuzzydob
from fuzzydob import ClosedLoop, Settings
from fuzzydob.engine import codegen, generic
from fuzzydob.engine.solvers import adaptive, fixed
from fuzzydob.system.base import Sized

from conftest import CATALOGUE, by_structure

COVERED = sorted(CATALOGUE)


def _same(a, b) -> None:
    assert (a.status, a.switches) == (b.status, b.switches)
    assert a.t_fail == b.t_fail or (np.isnan(a.t_fail) and np.isnan(b.t_fail))
    assert a.rec.shape == b.rec.shape
    assert np.array_equal(a.rec, b.rec, equal_nan=True), np.nanmax(np.abs(a.rec - b.rec))
    assert np.array_equal(a.s_fail, b.s_fail, equal_nan=True)


def test_the_generated_package_files_are_current():
    """solvers/_generic.py and solvers/_builtin_roles.py are what their sources make of them now
    (python -m fuzzydob.front.generated writes them), and the package uses them."""
    from fuzzydob.front import generated

    assert generic.PATH.read_text(encoding="utf-8") == generic.source()
    assert generic.BUILTIN_PATH.read_text(encoding="utf-8") == generated.builtin_source()
    assert generic.module().__name__ == generic.MODULE
    assert generic.builtin_module() is not None and len(generic.builtin_module().WRAPPERS) >= 30


def test_every_structure_flag_is_run_time_data_or_folded():
    """The generic module reads every flag a structure declares (codegen.FLAGS) from off, or has it
    folded; DISCRETE only the solvers read, from lp."""
    assert set(codegen.FLAGS) <= set(generic.RUNTIME) | set(generic.FOLDED) | {"DISCRETE"}


def _same_adaptive(a, b) -> None:
    _same(a, b)
    assert a.counts == b.counts
    assert np.array_equal(a.events, b.events, equal_nan=True)


@pytest.mark.parametrize("name", [by_structure(n) for n in COVERED])
def test_generic_records_are_the_structures_own_to_the_bit(name):
    """RK4, Euler and dopri5 (its events located, its regimes held): the same records, counts and
    event logs."""
    loop = CATALOGUE[name]
    for method in ("rk4", "euler"):
        settings = Settings(t_final=1.5, dt=1e-3, record_dt=0.01, method=method)
        _same(fixed.integrate(loop, settings, tier="generic"), fixed.integrate(loop, settings, tier="own"))
    settings = Settings(t_final=1.5, dt=1e-3, record_dt=0.01, method="dopri5")
    _same_adaptive(adaptive.integrate(loop, settings, tier="generic"), adaptive.integrate(loop, settings, tier="own"))


@pytest.mark.parametrize("which", ["friction-in-the-plant", "expression-reference"])
def test_guards_of_a_plant_and_a_reference_and_held_rates_alike(which):
    """The expression loops of test_adaptive whose plant (with a kink in a rate: held rates) and
    whose reference have guards, and which slide: dopri5 on both sides."""
    from test_adaptive import _expression_reference, _friction_in_the_plant

    loop, settings = (_friction_in_the_plant if which == "friction-in-the-plant" else _expression_reference)()
    assert loop.n_guards > 0
    settings = dataclasses.replace(settings, t_final=min(settings.t_final, 3.0))
    a, b = adaptive.integrate(loop, settings, tier="generic"), adaptive.integrate(loop, settings, tier="own")
    assert a.counts["n_events"] > 0
    _same_adaptive(a, b)


def test_a_failing_run_fails_alike():
    """A run that diverges stops at the same step, with the same state, on both."""
    loop = fuzzydob.paper_example(1)
    loop = dataclasses.replace(loop, x0=(3.0, 3.0, 3.0))
    settings = Settings(t_final=5.0, dt=0.05, record_dt=0.05)
    a, b = fixed.integrate(loop, settings, tier="generic"), fixed.integrate(loop, settings, tier="own")
    assert a.status != 0
    _same(a, b)


def test_sampled_data_runs_alike():
    loop = CATALOGUE["ex2-sampled-noisy"]
    assert loop.measurement is not None and loop.observer.discrete
    settings = Settings(t_final=2.0, dt=1e-3, record_dt=0.005)
    _same(fixed.integrate(loop, settings, tier="generic"), fixed.integrate(loop, settings, tier="own"))


def test_an_unknown_tier_is_refused():
    with pytest.raises(ValueError, match="tier: 'own' or 'generic', got 'fast'"):
        fixed.integrate(fuzzydob.paper_example(1), Settings(t_final=0.1), tier="fast")


@pytest.mark.parametrize("observer", ["state-gain", "eso"])
def test_a_loop_behind_an_actuator_runs_alike(observer):
    """Every stage of the actuator (saturation, dead zone, quantiser, a first-order lag with a rate
    limit) and the anti-windup system, which no catalogue loop has; RK4 and dopri5."""
    base = fuzzydob.paper_example(1, observer)
    actuator = fuzzydob.Actuator(u_max=6.0, tau=0.05, rate_max=200.0, dead_zone=(-0.1, 0.1), quantum=0.01)
    loop = dataclasses.replace(base, actuator=actuator, controller=dataclasses.replace(base.controller, anti_windup=True))
    settings = Settings(t_final=1.5)
    _same(fixed.integrate(loop, settings, tier="generic"), fixed.integrate(loop, settings, tier="own"))
    settings = Settings(t_final=1.5, method="dopri5")
    a = adaptive.integrate(loop, settings, tier="generic")
    assert a.counts["n_events"] > 0
    _same_adaptive(a, adaptive.integrate(loop, settings, tier="own"))


def _fresh_structure(c1: float = 3.5) -> ClosedLoop:
    """A structure no other test runs: the reference's amplitude list is one longer."""
    loop = fuzzydob.paper_example(2)
    return dataclasses.replace(loop, reference=fuzzydob.SinusoidReference(amplitudes=(0.5, 0.25, 0.125),
                                                                          omegas=(1.0, 0.5, 0.25), phases=(0.0, 0.0, 0.0)))


def test_a_structure_runs_generic_until_its_steps_would_pay_for_its_own_code(tmp_path, monkeypatch):
    monkeypatch.setenv("FUZZYDOB_CACHE_DIR", str(tmp_path))  # an empty kernel cache: no structure's own code there
    loop = _fresh_structure()
    assert not codegen.own_ready(loop)
    run = Settings(t_final=30.0)  # 30,001 evaluations of the right-hand side a run
    runs = generic.GENERIC_STEPS // (run.n_steps + 1)
    assert [generic.choose(loop, run) for _ in range(runs + 1)] == ["generic"] * runs + ["own"]
    assert generic.choose(loop, Settings(t_final=0.1)) == "generic"  # a short run still fits
    long_run = Settings(t_final=generic.GENERIC_STEPS * 1e-3)
    assert generic.choose(fuzzydob.paper_example(1, basis="grid"), long_run) == "own"  # one run past it


def test_own_code_ready_is_used_at_once():
    loop = dataclasses.replace(fuzzydob.paper_example(1), observer=fuzzydob.ConstantGainObserver(L=4.0, z0=1.0))
    fixed.integrate(loop, Settings(t_final=0.1), tier="own")
    assert codegen.own_ready(loop)
    assert generic.choose(loop, Settings(t_final=0.1)) == "own"


def test_simulate_is_the_same_on_either():
    loop = fuzzydob.paper_example(1, "set-invariance")
    settings = Settings(t_final=1.0)
    a = fuzzydob.simulate(loop, 1.0)
    raw = fixed.integrate(loop, settings, tier="generic")
    assert np.array_equal(a.data, raw.rec, equal_nan=True)


_COLD = textwrap.dedent("""
    import json, sys
    from fuzzydob.engine import codegen, generic
    from fuzzydob.front.cli import main
    assert main(["run", "--example", "1", "--t-final", "0.1", "--out", sys.argv[1]]) == 0
    families = sorted(key[1] for key in codegen._LOADED if isinstance(key, tuple))
    misses = {name: sum(sum(getattr(m, r).stats.cache_misses.values()) for r in generic.ROLE_ABI if hasattr(m, r))
              for name, m in sys.modules.items() if name.startswith("fuzzydob_roles_")}
    print(json.dumps({"structures": len(generic._STRUCTURES), "families": families, "misses": misses}))
""")


def test_a_cold_start_on_the_generic_right_hand_side(tmp_path):
    """Three processes started together on an empty kernel cache, on an installation whose compiled
    code is built (``fuzzydob warmup``), each run ``fuzzydob run --example 1`` on the generic right-hand
    side and compile none of the structure's own code.  Each module of wrappers of the kernels that
    are not built in (the file's expressions, the basis of its size) is compiled by one of them,
    which says so, while the others wait for it and load it.  A later run says nothing."""
    build = subprocess.run([sys.executable, "-m", "fuzzydob.front.cli", "warmup"], capture_output=True, text=True)
    assert build.returncode == 0 and "the package's compiled code is ready" in build.stdout
    env = {**os.environ, "FUZZYDOB_CACHE_DIR": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", _COLD, str(tmp_path / f"run{i}")], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(3)]
    done = [(p, *p.communicate(timeout=600)) for p in procs]
    assert all(p.returncode == 0 for p, _, _ in done), [err for _, _, err in done]
    reports = [json.loads(out.splitlines()[-1]) for _, out, _ in done]
    assert all(r["structures"] == 1 and r["families"] == [] for r in reports), reports  # generic, no own module
    modules = set(reports[0]["misses"])
    assert modules and all(set(r["misses"]) == modules for r in reports)
    for name in modules:
        compilers = [i for i, r in enumerate(reports) if r["misses"][name] > 0]
        assert len(compilers) == 1, (name, reports)  # compiled once, by one process
        said = [i for i, (_, _, err) in enumerate(done) if f"compiling {name} " in err]
        assert said == compilers, (name, said, compilers)
    assert all("compiling fuzzydob_entries_" not in err for _, _, err in done)
    later = subprocess.run([sys.executable, "-m", "fuzzydob.front.cli", "run", "--example", "1", "--t-final", "0.2",
                            "--out", str(tmp_path / "later")], env=env, capture_output=True, text=True)
    assert later.returncode == 0 and later.stderr == ""


def _stale_copy(path, tmp_path, old: str, new: str):
    text = path.read_text(encoding="utf-8")
    assert old in text
    copy = tmp_path / path.name
    copy.write_text(text.replace(old, new, 1), encoding="utf-8")
    return copy


def test_stale_wrappers_of_built_in_kernels_are_not_used(tmp_path, monkeypatch, caplog):
    """_builtin_roles.py whose digest is not its files' (an edited kernel), or which lists a file
    that is gone, is not imported: every wrapper compiles in the kernel cache, and the numbers stay."""
    digest = generic._declared(generic.BUILTIN_PATH)["DIGEST"]
    for old, new in ((f"DIGEST = {digest!r}", "DIGEST = '0000000000000000'"),
                     ("FILES = ('", "FILES = ('system/gone.py', '")):
        monkeypatch.setattr(generic, "BUILTIN_PATH", _stale_copy(generic.BUILTIN_PATH, tmp_path, old, new))
        monkeypatch.delitem(generic._LOADED, "builtin", raising=False)
        with caplog.at_level("INFO", logger="fuzzydob"):
            assert generic.builtin_module() is None
        assert "is older than the kernels it wraps" in caplog.text
    loop = fuzzydob.paper_example(2, "set-invariance")
    monkeypatch.setattr(generic, "_STRUCTURES", {})
    settings = Settings(t_final=0.5)
    _same(fixed.integrate(loop, settings, tier="generic"), fixed.integrate(loop, settings, tier="own"))


def test_a_stale_generic_module_is_compiled_afresh_in_the_cache(tmp_path, monkeypatch, caplog):
    """_generic.py whose digest is not that of the files it is made from (an edited template) is
    not imported: its current source compiles in the kernel cache, and the numbers stay."""
    digest = generic._declared(generic.PATH)["DIGEST"]
    monkeypatch.setattr(generic, "PATH", _stale_copy(generic.PATH, tmp_path, f"DIGEST = {digest!r}", "DIGEST = 'stale'"))
    monkeypatch.delitem(generic._LOADED, "module", raising=False)
    monkeypatch.setattr(generic, "_STRUCTURES", {})
    with caplog.at_level("INFO", logger="fuzzydob"):
        mod = generic.module()
    assert "is older than the template" in caplog.text and mod.__name__.startswith("fuzzydob_generic_")
    loop = fuzzydob.paper_example(1, "none")
    settings = Settings(t_final=0.5)
    _same(fixed.integrate(loop, settings, tier="generic"), fixed.integrate(loop, settings, tier="own"))


def test_every_built_in_kernel_without_a_shape_has_the_package_s_wrapper():
    """A structure of built-in components compiles only the wrappers of its sized kernels: every
    other kernel of fuzzydob.system that a catalogue loop, a loop behind an actuator with the
    anti-windup system, or one with the projection of (9) uses is in _builtin_roles.py."""
    base = fuzzydob.paper_example(1)
    actuated = dataclasses.replace(base, actuator=fuzzydob.Actuator(u_max=6.0, tau=0.05, rate_max=200.0),
                                   controller=dataclasses.replace(base.controller, anti_windup=True))
    projected = [dataclasses.replace(base, controller=dataclasses.replace(base.controller, Gamma=G, W_max=1.0))
                 for G in (1.5, (2.0 * np.eye(5)).tolist())]
    wrappers = generic.builtin_module().WRAPPERS
    missing = set()
    for loop in [*CATALOGUE.values(), actuated, *projected]:
        for role, kernel in codegen.structure(loop).items():
            if role in generic.ROLE_ABI and not isinstance(kernel, Sized) and kernel.py_func.__module__.startswith("fuzzydob.system"):
                key = (role, kernel.py_func.__module__, kernel.py_func.__name__)
                if key not in wrappers:
                    missing.add(key)
    assert missing == set()
