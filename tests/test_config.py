import dataclasses
import time
import tomllib

import pytest

from fuzzydob import Measurement, Settings, config
from fuzzydob.paper import experiment_file

from conftest import CATALOGUE


def test_every_catalogued_loop_round_trips_through_toml(any_loop):
    settings = Settings(t_final=12.0, dt=2.5e-3, record_dt=0.02, method="euler", state_bound=1e5, g_min=1e-6)
    loop, back = config.from_dict(tomllib.loads(config.dumps(any_loop, settings)))
    assert loop == any_loop
    assert back == settings


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["controller"].update(c_1=3.0), "controller: unknown key 'c_1' (did you mean 'c1'?)"),
    (lambda d: d["controller"].update(c1=-1.0), "controller.c1: must be > 0, got -1.0"),
    (lambda d: d["observer"].update(type="kalman"), "observer.type: must be one of state-gain, set-invariance, constant-gain, none, eso, got 'kalman'"),
    (lambda d: d["simulation"].update(dt=0.0), "simulation.dt: must be a finite number > 0, got 0.0"),
    (lambda d: d.pop("plant"), "config: missing table(s) plant"),
    (lambda d: d["initial"].update(x0=[0.1, 0.2]), "x0: the plant has n = 3 states, got 2 initial values"),
    (lambda d: d.update(extra={}), "config: unknown key 'extra'"),
])
def test_bad_configurations_name_the_field(edit, message):
    data = config.to_dict(CATALOGUE["ex1-state-gain-diagonal"], Settings())
    edit(data)
    with pytest.raises(ValueError) as info:
        config.from_dict(data)
    assert message in str(info.value)


def test_load_reports_missing_and_malformed_files(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        config.load(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        config.load(bad)


def _example1():
    return config.read(experiment_file(1))


@pytest.mark.parametrize("override, message", [
    ("controller.c1=inf", "controller.c1: must be a finite number, got inf"),
    ("controller.Gamma=nan", "controller.Gamma: must be a finite number, got nan"),
    ("initial.x0=[nan, 0, 0]", "initial.x0[0]: must be a finite number, got nan"),
    ("initial.W_hat0=[0, 0, inf, 0, 0]", "initial.W_hat0[2]: must be a finite number, got inf"),
    ("observer.zeta_hat0=-inf", "observer.zeta_hat0: must be a finite number, got -inf"),
    ("simulation.g_min=nan", "simulation.g_min: must be a finite number, got nan"),
    ("basis.centres=[0, inf]", "basis.centres[1]: must be a finite number, got inf"),
    ("disturbance.initial=[nan]", "disturbance.initial[0]: must be a finite number, got nan"),
    ("disturbance.parameters.m=inf", "disturbance.parameters.m: must be a finite number, got inf"),
    ("plant.parameters.a=nan", "plant.parameters.a: must be a finite number, got nan"),
    ("measurement.noise_std=[0, nan, 0]", "measurement.noise_std[1]: must be a finite number, got nan"),
    ("controller.c1=" + "9" * 400, "controller.c1: must be a finite number, got 999"),
    ("reference={type = 'sinusoids', amplitudes = [1, nan], omegas = [1, 2], phases = [0, 0]}",
     "reference.amplitudes[1]: must be a finite number, got nan"),
])
def test_every_number_field_must_be_finite(override, message):
    data = _example1()
    if override.startswith("reference="):
        del data["reference"]
    with pytest.raises(ValueError) as info:
        config.from_dict(config.apply_overrides(data, [override]))
    assert str(info.value).startswith(message)


def test_check_consistency_between_the_loop_and_the_settings():
    loop, settings = config.from_dict(config.apply_overrides(_example1(), ["measurement.sample_time=0.002"]))
    config.check_consistency(loop, settings)
    sampled = dataclasses.replace(loop, measurement=Measurement(sample_time=0.0025))
    with pytest.raises(ValueError) as info:
        config.check_consistency(sampled, settings)
    assert str(info.value) == "measurement.sample_time: must be a whole number of steps dt = 0.001, got 0.0025"
    config.check_consistency(sampled, Settings(dt=5e-4))
    with pytest.raises(ValueError, match="measurement.sample_time: must be a whole number of steps dt = 0.001, got 1e"):
        config.check_consistency(dataclasses.replace(loop, measurement=Measurement(sample_time=1e308)), settings)
    with pytest.raises(ValueError) as info:
        config.check_consistency(loop, Settings(state_bound=0.8))
    assert str(info.value) == "simulation.state_bound: the initial state must lie within |s_i| <= 0.8, got x2(0) = 1"


def test_from_dict_checks_the_consistency_when_the_file_is_loaded():
    with pytest.raises(ValueError) as info:
        config.from_dict(config.apply_overrides(_example1(), ["measurement.sample_time=0.0025"]))
    assert str(info.value) == "measurement.sample_time: must be a whole number of steps dt = 0.001, got 0.0025"
    with pytest.raises(ValueError, match="simulation.state_bound: the initial state must lie within"):
        config.from_dict(config.apply_overrides(_example1(), ["simulation.state_bound=5", "observer.zeta_hat0=6"]))


def test_plant_n_is_checked_against_x0_before_the_plant_is_built():
    started = time.perf_counter()
    with pytest.raises(ValueError) as info:
        config.from_dict(config.apply_overrides(_example1(), ["plant.n=100000000"]))
    assert str(info.value) == "initial.x0: the plant has n = 100000000 states, got 3 initial values (0.5, 1.0, 0.5)"
    assert time.perf_counter() - started < 1.0


def test_settings_out_of_range_are_one_line():
    with pytest.raises(ValueError, match=r"^simulation.t_final: 1e\+308 s is too many steps of dt = 0.001 s$"):
        config.from_dict(config.apply_overrides(_example1(), ["simulation.t_final=1e308"]))


def test_read_reports_a_binary_file_with_the_byte(tmp_path):
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"# fuzzydob\n\x80\x00\xff")
    with pytest.raises(ValueError) as info:
        config.read(binary)
    assert str(info.value) == f"--config: {binary} is not a UTF-8 text file (byte 0x80 at position 11)"
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes("[plant]\nf = 'x1' # caf\xe9\n".encode("latin-1"))
    with pytest.raises(ValueError, match="is not a UTF-8 text file \\(byte 0xe9 at position 22\\)"):
        config.read(latin1)
    utf8 = tmp_path / "utf8.toml"
    utf8.write_text("[plant]\nf = 'x1' # café\n", encoding="utf-8")
    assert config.read(utf8) == {"plant": {"f": "x1"}}
