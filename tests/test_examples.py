"""The experiment files under examples/ run, on a short horizon; the plants under benchmarks/plants
run and track."""

import re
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


PLANTS = sorted((Path(__file__).resolve().parents[1] / "benchmarks" / "plants").glob("*.toml"))


def test_there_are_the_field_s_plants():
    assert {p.stem for p in PLANTS} >= {"inverted_pendulum", "duffing", "van_der_pol", "dc_motor", "flexible_joint"}


@pytest.mark.parametrize("path", PLANTS, ids=[p.stem for p in PLANTS])
def test_a_benchmark_plant_runs_behind_its_actuator_and_tracks_with_its_shipped_gains(path):
    """Each plant file is a whole experiment: its plant, a dead zone in d (Remark 2, Case 1), its
    actuator limit and gains that track (the benchmark tunes them; these are only a start)."""
    loop, settings = config.load(path)
    assert loop.actuator is not None and loop.actuator.u_max is not None
    header = "".join(line for line in path.read_text().splitlines(keepends=True) if line.startswith("#"))
    assert re.search(r"\b(19|20)\d\d\b", header), "the header cites the plant's source (with its year)"
    r = simulate(loop, settings.t_final, settings.dt, record_dt=settings.record_dt)
    assert r.ok, r.message
    m = __import__("fuzzydob").metrics(r)
    assert m["tracking"] and m["max_abs_u_applied"] <= loop.actuator.u_max
    assert r.switch_events > 0  # the dead zone's regimes are crossed
