"""The controller as standalone C: printed from the engine's generated code, built with the system's
C compiler under ``-std=c99 -O2 -Wall -Werror -pedantic``, and fed the samples of a fixed-step run
of the same loop it gives the run's ``u`` and ``D_hat`` (to 1e-12)."""

from __future__ import annotations

import ctypes
import dataclasses
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import fuzzydob
from fuzzydob.export import c as export_c
from fuzzydob.front.cli import main
from fuzzydob.io import config

ROOT = Path(__file__).resolve().parents[1]
CC = shutil.which("cc") or shutil.which("gcc")
FLAGS = ["-std=c99", "-O2", "-Wall", "-Werror", "-pedantic"]
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")


def _library(folder: Path, name: str) -> ctypes.CDLL:
    lib = folder / f"lib{name}.so"
    subprocess.run([CC, *FLAGS, "-shared", "-fPIC", "-o", str(lib), str(folder / f"{name}.c"), "-lm"], check=True,
                   capture_output=True, text=True)
    return ctypes.CDLL(str(lib))


def _gap(loop, T, dt, method, tmp_path, name, t_final=30.0):
    """The largest |u_C - u| and |D_hat_C - D_hat| over a sampled run's samples."""
    sampled = dataclasses.replace(loop, measurement=fuzzydob.Measurement(sample_time=T))
    r = fuzzydob.simulate(sampled, t_final=t_final, dt=dt, record_dt=T, method=method)
    assert r.ok, r.message
    export_c.write(loop, tmp_path, name, T, dt, method)
    lib = _library(tmp_path, name)
    params, state = ctypes.create_string_buffer(1 << 16), ctypes.create_string_buffer(1 << 20)
    getattr(lib, f"{name}_default_params")(params)
    getattr(lib, f"{name}_init")(state, params)
    step = getattr(lib, f"{name}_step")
    step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(ctypes.c_double),
                     ctypes.POINTER(ctypes.c_double)]
    ny = 1 if loop.state_observer is not None else loop.n
    y, u = (ctypes.c_double * ny)(), ctypes.c_double()
    d_hat = getattr(lib, f"{name}_d_hat")
    d_hat.restype = ctypes.c_double
    gaps = []
    for k, t in enumerate(r.t):
        for i in range(ny):
            y[i] = r[f"x{i + 1}"][k]
        assert step(state, params, float(t), y, ctypes.byref(u)) == 0
        gaps.append(max(abs(u.value - r["u"][k]), abs(d_hat(state) - r["d_hat"][k])))
    return max(gaps)


@pytest.mark.parametrize("example, method", [(1, "rk4"), (2, "rk4"), (1, "euler")])
def test_the_c_controller_fed_a_runs_samples_gives_its_u(example, method, tmp_path):
    assert _gap(fuzzydob.paper_example(example), 0.01, 1e-3, method, tmp_path, f"ex{example}") <= 1e-12


def test_an_expression_file_a_differentiator_and_a_state_observer_in_c(tmp_path):
    loop, settings = config.from_dict(config.read(ROOT / "src" / "fuzzydob" / "experiments" / "example2.toml"))
    assert _gap(loop, 5 * settings.dt, settings.dt, "rk4", tmp_path / "file", "file2") <= 1e-12
    levant = dataclasses.replace(fuzzydob.paper_example(1),
                                 observer=fuzzydob.StateGainObserver(k0=1.0, kdot=fuzzydob.LevantDifferentiator(L=20.0)))
    assert _gap(levant, 0.01, 1e-3, "rk4", tmp_path / "levant", "levant", t_final=10.0) <= 1e-12
    observed = dataclasses.replace(fuzzydob.paper_example(1), state_observer=fuzzydob.HighGainObserver(
        epsilon=0.005, saturation=(1.31, 1.26, 1.85)))
    assert _gap(observed, 1e-3, 1e-4, "rk4", tmp_path / "hg", "hg", t_final=2.0) <= 1e-12


def _with_actuator(actuator):
    """Example 1 behind ``actuator``, with the anti-windup system (one structure for the tests here)."""
    base = fuzzydob.paper_example(1)
    return dataclasses.replace(base, controller=dataclasses.replace(base.controller, anti_windup=True), actuator=actuator)


def test_a_loop_with_an_actuator_in_c(tmp_path):
    """The controller's model of its actuator (a rate-limited state, saturation, dead zone,
    quantiser) and its anti-windup system are printed with it: fed the run's samples, it gives the
    run's u and D_hat."""
    loop = _with_actuator(fuzzydob.Actuator(u_max=6.0, tau=0.02, rate_max=150.0, dead_zone=(-0.2, 0.3), quantum=0.01))
    assert _gap(loop, 0.01, 1e-3, "rk4", tmp_path, "act", t_final=5.0) <= 1e-12


def test_the_command_writes_the_files_and_its_example_builds_and_runs(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["export", "--example", "1", "--format", "c", "--sample-time", "0.01", "--dt", "0.001",
                 "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["Makefile", "example1.c", "example1.h", "main.c"]
    said = capsys.readouterr().out
    assert said.startswith(f"wrote {out}: example1.h, example1.c, main.c, Makefile")
    source = (out / "example1.c").read_text()
    assert "#include <math.h>" in source and "pow(" not in source  # powers as products
    built = subprocess.run(["make", "-C", str(out), f"CC={CC}"], capture_output=True, text=True)
    assert built.returncode == 0, built.stderr
    ran = subprocess.run([str(out / "main")], capture_output=True, text=True, check=True)
    printed = [float(line.split()[1]) for line in ran.stdout.splitlines()]
    ctl = fuzzydob.controller(fuzzydob.paper_example(1), sample_time=0.01, dt=1e-3)
    assert printed == pytest.approx([ctl.step(k * 0.01, [0.5, 1.0, 0.5]) for k in range(5)], rel=1e-12, abs=1e-12)


def test_what_cannot_be_exported_is_refused_in_one_line(tmp_path, capsys):
    cases = [
        (["--example", "1", "--format", "c", "--sample-time", "0.01", "--dt", "0.003"],
         "--sample-time: must be a whole number of steps dt = 0.003, got 0.01"),
        (["--example", "1", "--format", "xml", "--sample-time", "0.01"], "argument --format: invalid choice: 'xml'"),
        (["--example", "1", "--format", "c", "--part", "plant", "--sample-time", "0.01"],
         "argument --part: only with --format fmu"),
        (["--example", "1", "--format", "fmu", "--part", "plant", "--observer", "eso", "--sample-time", "0.01"],
         "--part plant: the plant of a loop with a state observer or the ESO computes u from the estimates"),
        (["--example", "1", "--format", "c"],
         "argument --sample-time: the experiment has no measurement.sample_time; give the controller's"),
        (["--example", "1", "--format", "c", "--method", "dopri5", "--sample-time", "0.01"],
         "argument --method: invalid choice: 'dopri5'"),
    ]
    for argv, expected in cases:
        out = tmp_path / "x"
        assert main(["export", *argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and expected in err[0], err
        assert not out.exists()
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    assert main(["export", "--example", "1", "--format", "c", "--sample-time", "0.01", "--out", str(blocked / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fuzzydob: error: --out"), err


def test_a_python_function_component_cannot_be_exported():
    def f(x):
        return -x[0]

    def g(x):
        return 1.0

    loop = dataclasses.replace(fuzzydob.paper_example(2), plant=fuzzydob.FunctionPlant(n=2, f_fn=f, g_fn=g))
    with pytest.raises(export_c.ExportError, match="plant: a Python-function component cannot be exported to C"):
        export_c.render(loop, "f", 0.01)


# --- the FMU: the client is FMPy, not ours -----------------------------------------------------


def _slave(path: Path, name: str = "i", before_init=None):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    if before_init:
        before_init(slave, vr)
    slave.exitInitializationMode()
    return slave, vr, md


def _stepped_together(ctl, cv, plant, pv, run, n, T) -> float:
    """A Python master: the controller FMU and the plant FMU stepped together over the samples of
    ``run``; the largest gap to its state, ``u`` and ``D_hat``."""
    names = [f"x{i + 1}" for i in range(n)]
    gap = 0.0
    for k in range(len(run.t)):
        x = plant.getReal([pv[v] for v in names])
        ctl.setReal([cv[v] for v in names], x)
        u, d_hat = ctl.getReal([cv["u"], cv["D_hat"]])
        gap = max(gap, abs(u - run["u"][k]), abs(d_hat - run["d_hat"][k]),
                  *(abs(a - run[v][k]) for a, v in zip(x, names)))
        plant.setReal([pv["u"]], [u])
        ctl.doStep(k * T, T)
        plant.doStep(k * T, T)
    return gap


@pytest.mark.parametrize("example", [1, 2])
def test_two_fmus_stepped_by_a_python_master_reproduce_the_sampled_run(example, tmp_path):
    from fmpy.validation import validate_fmu

    loop = fuzzydob.paper_example(example)
    T, dt = 0.01, 1e-3
    ctl_fmu = tmp_path / "c" / "ctl.fmu"
    assert main(["export", "--example", str(example), "--format", "fmu", "--sample-time", str(T), "--dt", str(dt),
                 "--name", "ctl", "--out", str(tmp_path / "c")]) == 0
    plant_fmu = tmp_path / "p" / "plant.fmu"
    assert main(["export", "--example", str(example), "--format", "fmu", "--part", "plant", "--sample-time", str(T),
                 "--dt", str(dt), "--name", "plant", "--out", str(tmp_path / "p")]) == 0
    for path in (ctl_fmu, plant_fmu):
        assert validate_fmu(str(path)) == []
        with __import__("zipfile").ZipFile(path) as z:
            names = set(z.namelist())
        assert {"modelDescription.xml", f"binaries/linux64/{path.stem}.so", f"sources/{path.stem}.c"} <= names
    ctl, cv, md = _slave(ctl_fmu)
    assert md.coSimulation.canHandleVariableCommunicationStepSize is False and md.defaultExperiment.stepSize == str(T)
    plant, pv, _ = _slave(plant_fmu)
    loop, _ = config.from_dict(__import__("fuzzydob.io.examples", fromlist=["example_data"]).example_data(example))
    run = fuzzydob.simulate(dataclasses.replace(loop, measurement=fuzzydob.Measurement(sample_time=T)), t_final=5.0,
                            dt=dt, record_dt=T)
    assert _stepped_together(ctl, cv, plant, pv, run, loop.n, T) <= 1e-9
    for s in (ctl, plant):
        s.terminate()
        s.freeInstance()


def test_the_fmu_refuses_another_step_and_takes_its_gains_before_initialisation(tmp_path, capfd):
    from fmpy.fmi1 import FMICallException

    from fuzzydob.export import fmu

    path = fmu.build(fuzzydob.paper_example(1), tmp_path, "ctl", 0.01, 1e-3)
    x0 = [0.5, 1.0, 0.5]
    plain, vr, _ = _slave(path, "plain")
    plain.setReal([vr["x1"], vr["x2"], vr["x3"]], x0)
    u_paper = plain.getReal([vr["u"]])[0]
    with pytest.raises(FMICallException):
        plain.doStep(0.0, 0.02)  # twice the sample time
    assert "the communication step must be the sample time" in capfd.readouterr().out  # FMPy's logger prints it
    with pytest.raises(FMICallException):
        plain.setReal([vr["c1"]], [4.0])  # after initialisation
    assert "a parameter is set before initialisation only" in capfd.readouterr().out
    tuned, vr, _ = _slave(path, "tuned", before_init=lambda s, v: s.setReal([v["c1"]], [4.0]))
    tuned.setReal([vr["x1"], vr["x2"], vr["x3"]], x0)
    u_tuned = tuned.getReal([vr["u"]])[0]
    ctl = fuzzydob.controller(dataclasses.replace(fuzzydob.paper_example(1), controller=dataclasses.replace(
        fuzzydob.paper_example(1).controller, c1=4.0)), sample_time=0.01, dt=1e-3)
    assert u_tuned == pytest.approx(ctl.step(0.0, x0), rel=1e-12) and u_tuned != u_paper


def test_without_a_c_compiler_the_fmu_is_refused_in_one_line(tmp_path):
    import os
    import sys

    env = {**os.environ, "PATH": str(tmp_path / "nothing")}  # no cc on the path
    done = subprocess.run([sys.executable, "-m", "fuzzydob.front.cli", "export", "--example", "1", "--format", "fmu",
                           "--sample-time", "0.01", "--out", str(tmp_path / "f")], env=env, capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "fuzzydob: error: --format fmu: no C compiler (cc) on this machine to build the FMU's binary; "
        "--format c writes the sources alone"]
    assert not (tmp_path / "f").exists()


def test_the_fmu_as_a_master_uses_it_start_values_rereads_and_its_own_master(tmp_path):
    """Inputs that were never set are their start values; reading u during initialisation, reading
    it twice and setting the inputs again at one communication point take the sample once; FMPy's
    own master (simulate_fmu) runs it."""
    from fmpy import simulate_fmu

    from fuzzydob.export import fmu

    path = fmu.build(fuzzydob.paper_example(1), tmp_path, "ctl", 0.01, 1e-3)
    x0 = [0.5, 1.0, 0.5]
    early = {}
    slave, vr, _ = _slave(path, "start", before_init=lambda s, v: early.update(u=s.getReal([v["u"]])[0]))
    ref = fuzzydob.controller(fuzzydob.paper_example(1), sample_time=0.01, dt=1e-3)
    u0 = ref.step(0.0, x0)
    assert early["u"] == pytest.approx(u0, rel=1e-12)  # in initialisation, from the inputs' start values
    assert slave.getReal([vr["u"]])[0] == slave.getReal([vr["u"]])[0] == pytest.approx(u0, rel=1e-12)
    names = [vr["x1"], vr["x2"], vr["x3"]]
    slave.setReal(names, [9.0, 9.0, 9.0])
    slave.getReal([vr["u"]])
    slave.setReal(names, x0)  # set again before the step: the last values count
    assert slave.getReal([vr["u"]])[0] == pytest.approx(u0, rel=1e-12)
    slave.doStep(0.0, 0.01)
    slave.setReal(names, [0.51, 0.99, 0.45])
    assert slave.getReal([vr["u"]])[0] == pytest.approx(ref.step(0.01, [0.51, 0.99, 0.45]), rel=1e-12)
    result = simulate_fmu(str(path), stop_time=0.05, output_interval=0.01, output=["u", "D_hat", "W_norm"])
    assert len(result) == 6 and np.all(np.isfinite(result["u"]))
    assert result["u"][0] == pytest.approx(u0, rel=1e-12)


def test_the_plant_fmu_takes_its_parameters(tmp_path):
    from fmpy import read_model_description

    from fuzzydob.export import fmu

    loop = fuzzydob.paper_example(2)
    path = fmu.build(loop, tmp_path, "plant", 0.01, 1e-3, part="plant")
    names = [v.name for v in read_model_description(str(path)).modelVariables if v.causality == "parameter"]
    assert names and all(n.startswith(("plant[", "disturbance[")) for n in names)
    pars = [n for n in names if n.startswith("plant[")]

    def after(scale):
        slave, vr, _ = _slave(path, f"p{scale}", before_init=lambda s, v: s.setReal(
            [v[n] for n in pars], [scale * x for x in s.getReal([v[n] for n in pars])]))
        for k in range(20):
            slave.setReal([vr["u"]], [1.0])
            slave.doStep(k * 0.01, 0.01)
        return slave.getReal([vr["x1"], vr["x2"]])

    assert after(1.0) != after(2.0)


def test_two_fmus_with_an_actuator_reproduce_the_sampled_run(tmp_path):
    """The plant FMU applies the actuator to the u it is given (its parameters by name, a stage
    that is off as INF), the controller FMU carries its model; stepped together they are the run."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from fuzzydob.export import fmu

    loop = _with_actuator(fuzzydob.Actuator(u_max=6.0, tau=0.02, dead_zone=(-0.2, 0.3)))
    T, dt = 0.01, 1e-3
    ctl_fmu = fmu.build(loop, tmp_path / "c", "actctl", T, dt)
    plant_fmu = fmu.build(loop, tmp_path / "p", "actplant", T, dt, part="plant")
    for path in (ctl_fmu, plant_fmu):
        assert validate_fmu(str(path)) == []
    pars = {v.name: v.start for v in read_model_description(str(plant_fmu)).modelVariables if v.causality == "parameter"}
    assert pars["actuator.u_max"] == "6.0" and pars["actuator.rate_max"] == "INF"
    ctl_pars = {v.name: v.start for v in read_model_description(str(ctl_fmu)).modelVariables if v.causality == "parameter"}
    assert ctl_pars["kappa"] == "0.0" and ctl_pars["W_max"] == "INF"  # kappa 0: c1, whatever c1 is set to
    ctl, cv, _ = _slave(ctl_fmu, "actctl")
    plant, pv, _ = _slave(plant_fmu, "actplant")
    run = fuzzydob.simulate(dataclasses.replace(loop, measurement=fuzzydob.Measurement(sample_time=T)), t_final=2.0,
                            dt=dt, record_dt=T)
    assert run.ok, run.message
    assert _stepped_together(ctl, cv, plant, pv, run, loop.n, T) <= 1e-9
    for s in (ctl, plant):
        s.terminate()
        s.freeInstance()
