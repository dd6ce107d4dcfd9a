import tomllib

import pytest

from fuzzydob import Settings, config

from conftest import CATALOGUE


def test_every_catalogued_loop_round_trips_through_toml(any_loop):
    settings = Settings(t_final=12.0, dt=2e-3, record_dt=0.02, method="euler", state_bound=1e5, g_min=1e-6)
    loop, back = config.from_dict(tomllib.loads(config.dumps(any_loop, settings)))
    assert loop == any_loop
    assert back == settings


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["controller"].update(c_1=3.0), "controller: unknown key 'c_1' (did you mean 'c1'?)"),
    (lambda d: d["controller"].update(c1=-1.0), "controller.c1: must be > 0, got -1.0"),
    (lambda d: d["observer"].update(type="kalman"), "observer.type: must be one of state-gain, set-invariance, constant-gain, none, got 'kalman'"),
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
