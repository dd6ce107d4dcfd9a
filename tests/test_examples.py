"""The experiment files under examples/ run, on a short horizon."""

from pathlib import Path

import numpy as np
import pytest

from fuzzydob import config, simulate
from fuzzydob.front.cli import main

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.toml"))


def test_there_are_examples():
    assert {p.stem for p in EXAMPLES} >= {"friction_mass", "fourth_order"}


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_and_tracks(path):
    loop, settings = config.load(path, ["simulation.t_final=6.0"])
    r = simulate(loop, settings.t_final, settings.dt, record_dt=settings.record_dt)
    assert r.ok, r.message
    assert np.all(np.isfinite(r.data))
    assert np.max(np.abs(r["e1"][r.t >= 4.0])) < 0.1


def test_an_example_through_the_command_line(tmp_path):
    out = tmp_path / "fr"
    assert main(["run", "--config", str(EXAMPLES[0]), "--set", "simulation.t_final=2", "--out", str(out)]) == 0
    assert (out / "summary.png").exists() and (out / "trajectory.csv").exists()
