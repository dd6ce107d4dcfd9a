"""The actuator between the controller and the plant (fuzzydob/system/actuator.py): its compiled
kernels against their numpy twins, what a saturated, rate-limited, dead-zone or quantised run
applies, the metrics and columns it adds, files and overrides, and what feeding the observers
``g u`` instead of ``g u_applied`` costs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fuzzydob
from fuzzydob import Actuator
from fuzzydob.engine import codegen
from fuzzydob.front.cli import main
from fuzzydob.io import config
from fuzzydob.system import actuator as act_mod

pytestmark = pytest.mark.xdist_group("actuator")

BASE = fuzzydob.paper_example(1)
# two structures: without and with the actuator's state (every other choice is data)
SATURATED = Actuator(u_max=6.0)
RATE_LIMITED = Actuator(u_max=6.0, tau=0.02, rate_max=150.0, u_a0=0.25)


def _loop(actuator):
    return dataclasses.replace(BASE, actuator=actuator)


finite = st.floats(-50.0, 50.0, allow_nan=False)


@st.composite
def actuators(draw):
    kw = {}
    if draw(st.booleans()):
        kw["u_max"] = draw(st.floats(0.1, 20.0))
    if draw(st.booleans()):
        b_l, b_r = sorted(draw(st.lists(st.floats(-3.0, 3.0), min_size=2, max_size=2, unique=True)))
        kw.update(dead_zone=(b_l, b_r), m_left=draw(st.floats(0.2, 3.0)), m_right=draw(st.floats(0.2, 3.0)))
    if draw(st.booleans()):
        kw["quantum"] = draw(st.floats(0.001, 2.0))
    if draw(st.booleans()):
        kw["tau"] = draw(st.floats(0.001, 1.0))
        if draw(st.booleans()):
            kw["rate_max"] = draw(st.floats(0.1, 500.0))
    return Actuator(**kw)


@settings(max_examples=300, deadline=None)
@given(actuators(), finite, finite, st.lists(st.sampled_from((-1.0, 1.0)), min_size=6, max_size=6))
def test_the_compiled_stages_are_their_numpy_twins(a, u, u_a, signs):
    ap = a.params()
    v = u_a if a.tau is not None else u
    assert act_mod._applied(v, ap) == a.applied(u, [u_a])
    assert act_mod._dead_zone(v, ap) == a.dead_zone_only(v)
    assert act_mod._inverse(u, ap) == a.inverse(u)
    out = np.full(6 if a.tau is not None else 4, np.nan)
    act_mod._guards(v, u, u_a, ap, out)
    np.testing.assert_array_equal(out, a.guards(u, [u_a]))
    # held sides: a stage that is off has guards fixed at +1, so the solver holds +1 there
    mode = np.array(signs)
    if a.u_max is None:
        mode[0:2] = 1.0
    if a.dead_zone is None:
        mode[2:4] = 1.0
    if a.rate_max is None:
        mode[4:6] = 1.0
    assert act_mod._applied_held(mode[:4], v, ap) == a.applied_held(mode, u, [u_a])
    if a.tau is not None:
        assert act_mod._rate(u, u_a, ap) == a.u_a_dot(u, [u_a])[0]
        assert act_mod._rate_held(mode[4:6], u, u_a, ap) == a.u_a_dot_held(mode, u, [u_a])[0]
    applied = a.applied(u, [u_a])
    if a.u_max is not None and a.dead_zone is None and a.quantum is None:
        assert abs(applied) <= a.u_max
    # the dead zone acts on the saturated input (Actuator.applied: saturation, dead zone, quantiser)
    saturated = v if a.u_max is None else min(max(v, -a.u_max), a.u_max)
    if a.dead_zone is not None and a.quantum is None and a.dead_zone[0] < saturated < a.dead_zone[1]:
        assert applied == 0.0


def test_each_stage_is_what_its_equation_says():
    assert Actuator(u_max=2.0).applied(3.5) == 2.0 and Actuator(u_max=2.0).applied(-7.0) == -2.0
    dz = Actuator(dead_zone=(-0.5, 1.0), m_left=2.0, m_right=0.5)
    assert dz.applied(0.3) == 0.0 and dz.applied(3.0) == 0.5 * (3.0 - 1.0) and dz.applied(-1.5) == 2.0 * (-1.5 + 0.5)
    q = Actuator(quantum=0.25)
    assert q.applied(0.374) == 0.25 and q.applied(0.375) == 0.5 and q.applied(-0.374) == -0.25
    lag = Actuator(tau=0.1, rate_max=3.0)
    assert lag.u_a_dot(10.0, [0.0])[0] == 3.0 and lag.u_a_dot(0.1, [0.0])[0] == pytest.approx(1.0)
    assert lag.applied(99.0, [0.7]) == 0.7  # the plant gets the actuator's state
    both = Actuator(u_max=2.0, dead_zone=(-0.5, 0.5), quantum=0.1)  # saturation, then dead zone, then quantiser
    assert both.applied(5.0) == pytest.approx(1.5)


@pytest.mark.parametrize("actuator", [SATURATED, RATE_LIMITED,
                                      Actuator(u_max=6.0, dead_zone=(-0.4, 0.6), m_left=0.8, m_right=1.3, quantum=0.05,
                                               observer_input="commanded")],
                         ids=["saturated", "rate-limited", "all-stages"])
def test_the_compiled_loop_is_its_numpy_twin(actuator):
    _same_as_twin(_loop(actuator))
    assert _sizes_ok(_loop(actuator), actuator)


def _sizes_ok(loop, actuator):
    return (loop.sizes["u_a"] == actuator.n_u_a == (actuator.tau is not None)
            and loop.state_names[len(loop.state_names) - actuator.n_u_a:] == actuator.state_names)


@pytest.mark.parametrize("controller, actuator", [
    (dict(anti_windup=True), SATURATED),
    (dict(anti_windup=True, kappa=1.0, W_max=0.2), RATE_LIMITED),
    (dict(dead_zone_inverse=True), Actuator(u_max=6.0, dead_zone=(-0.4, 0.6), m_left=0.8, m_right=1.3)),
], ids=["anti-windup", "anti-windup-kappa-projection", "dead-zone-inverse"])
def test_the_remedies_compiled_are_their_numpy_twins(controller, actuator):
    _same_as_twin(dataclasses.replace(BASE, controller=dataclasses.replace(BASE.controller, **controller), actuator=actuator))


def _same_as_twin(loop):
    rng = np.random.default_rng(4)
    names = loop.signal_names
    for t in np.linspace(0.0, 5.0, 9):
        s = loop.initial_state() + rng.normal(scale=2.0, size=len(loop.initial_state()))
        ds, sig = loop.evaluate(t, s)
        status, ds_c, sig_c = codegen.evaluate(loop, t, s)
        assert status == 0
        np.testing.assert_allclose(ds_c, ds, rtol=1e-12, atol=1e-12)
        for name, value in sig.items():
            if not math.isnan(value):
                assert sig_c[names.index(name)] == pytest.approx(value, rel=1e-12, abs=1e-12), name


def test_a_saturated_run_never_applies_more_than_u_max(tmp_path):
    loop = _loop(SATURATED)
    r = fuzzydob.simulate(loop, 10.0)
    assert r.ok, r.message
    u, ua = r["u"], r["u_applied"]
    assert np.max(np.abs(ua)) <= 6.0 and np.max(np.abs(ua)) == 6.0 and np.max(np.abs(u)) > 6.0
    np.testing.assert_array_equal(ua, np.clip(u, -6.0, 6.0))
    m = fuzzydob.metrics(r)
    assert m["max_abs_u_applied"] == 6.0 and m["max_abs_u"] == np.max(np.abs(u))
    assert m["time_saturated"] == pytest.approx(np.trapezoid((np.abs(u) > 6.0).astype(float), r.t))
    assert 0.0 < m["time_saturated"] < 1.0
    keys = list(m)
    assert keys.index("max_abs_u_applied") == keys.index("control_energy") + 1
    r.to_csv(tmp_path / "trajectory.csv")
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[header.index("u") + 1] == "u_applied" and header == r.csv_columns()
    plain = fuzzydob.simulate(BASE, 1.0)
    assert "u_applied" not in plain.csv_columns() and "max_abs_u_applied" not in fuzzydob.metrics(plain)
    assert "u_applied" not in plain.names  # without an actuator the plant gets u, and the record has no column more


def test_the_study_path_gives_the_metrics_of_the_result():
    loop = _loop(SATURATED)
    cfg = fuzzydob.Settings(t_final=5.0)
    from fuzzydob.simulate import run, run_metrics

    assert run_metrics(loop, cfg) == fuzzydob.metrics(run(loop, cfg))


def test_a_rate_limited_actuator_moves_at_most_rate_max():
    loop = _loop(RATE_LIMITED)
    r = fuzzydob.simulate(loop, 5.0, record_dt=1e-3)
    assert r.ok, r.message
    assert r["u_a"][0] == 0.25 and "u_a" in r.csv_columns()
    rate = np.diff(r["u_a"]) / np.diff(r.t)
    assert np.max(np.abs(rate)) <= 150.0 * (1 + 1e-9)
    assert np.max(np.abs(rate)) > 140.0  # the limit is reached in the first transient
    np.testing.assert_array_equal(r["u_applied"], np.clip(r["u_a"], -6.0, 6.0))


def test_a_sampled_controller_s_actuator_acts_on_the_held_command():
    loop = dataclasses.replace(_loop(SATURATED), measurement=fuzzydob.Measurement(sample_time=0.01))
    r = fuzzydob.simulate(loop, 2.0, record_dt=1e-3)
    assert r.ok, r.message
    held = r["u"][::10]
    np.testing.assert_array_equal(np.repeat(held, 10)[: len(r.t)], r["u"])
    np.testing.assert_array_equal(r["u_applied"], np.clip(r["u"], -6.0, 6.0))


def test_the_saturation_s_edges_are_located_events_with_u_at_u_max():
    """dopri5 holds the saturation's side between events and locates its edges: at each logged
    event of actuator.u_max+ or u_max-, |u| = u_max to 1e-9 (the guard's value there)."""
    loop = _loop(Actuator(u_max=6.0, dead_zone=(-0.3, 0.4)))
    a = fuzzydob.simulate(loop, 10.0, method="dopri5", rtol=1e-9, atol=1e-11)
    b = fuzzydob.simulate(loop, 10.0, dt=1e-4, record_dt=1e-2)
    assert a.ok and b.ok
    ev = a.events
    edges = [k for k, g in enumerate(ev["guard"]) if g.startswith("actuator.")]
    assert {ev["guard"][k] for k in edges} >= {"actuator.u_max-", "actuator.dead_zone.left"}
    for k in edges:
        assert abs(ev["value"][k]) <= 1e-9 and ev["kind"][k] == "crossing"
    assert np.max(np.abs(a["u_applied"])) <= 6.0
    assert np.max(np.abs(a["x1"] - b["x1"])) < 1e-7


@pytest.mark.parametrize("actuator", [SATURATED, RATE_LIMITED, Actuator(u_max=6.0, dead_zone=(-0.4, 0.6), quantum=0.05)],
                         ids=["saturated", "rate-limited", "dead-zone"])
def test_the_actuator_s_guards_and_held_sides_are_their_numpy_twins(actuator):
    loop = _loop(actuator)
    module = codegen.load(loop)
    P, off = codegen.pack(loop)
    rng = np.random.default_rng(7)
    names = loop.guard_names
    G_A = names.index("actuator.u_max+")
    assert names[G_A:] == actuator.guard_names and module.N_GUARD == len(names)
    for t in np.linspace(0.0, 3.0, 12):
        s = loop.initial_state() + rng.normal(scale=3.0, size=len(loop.initial_state()))
        u = loop.evaluate(t, s)[1]["u"]
        want = loop.guards(t, s)
        out = np.full(max(1, len(names)), np.nan)
        module.guards(t, s, P, off, out)
        module.actuator_guards(t, s, P, off, u, out)
        np.testing.assert_allclose(out[: len(names)], want, rtol=1e-12, atol=1e-12)
        live = np.where(want >= 0, 1.0, -1.0)  # held on the sides it is on: the live right-hand side
        status, ds_held, sig_held = codegen.evaluate(loop, t, s, mode=live)
        _, ds, sig = codegen.evaluate(loop, t, s)
        np.testing.assert_allclose(ds_held, ds, rtol=1e-12, atol=1e-12)
        u_a = s[-actuator.n_u_a:] if actuator.n_u_a else ()
        assert actuator.applied_held(live[G_A:], u, u_a) == pytest.approx(actuator.applied(u, u_a), abs=1e-12)
        # every held side of the saturation, the dead zone and the rate limit, compiled against the twin
        for sides in ((-1.0, 1.0, 1.0, 1.0), (1.0, -1.0, -1.0, -1.0), (1.0, 1.0, -1.0, 1.0), (1.0, 1.0, -1.0, -1.0)):
            flipped = live.copy()
            flipped[G_A : G_A + 4] = sides
            if actuator.dead_zone is None:  # its guards are +1 for good: the solver never holds another side
                flipped[G_A + 2 : G_A + 4] = 1.0
            if actuator.n_u_a:
                flipped[G_A + 4 : G_A + 6] = (-1.0, 1.0) if sides[0] < 0 else (1.0, -1.0)
            status, ds_f, sig_f = codegen.evaluate(loop, t, s, mode=flipped)
            assert sig_f[loop.signal_names.index("u_applied")] == pytest.approx(
                actuator.applied_held(flipped[G_A:], u, u_a), abs=1e-12)
            if actuator.n_u_a:
                assert ds_f[loop.state_names.index("u_a")] == pytest.approx(
                    actuator.u_a_dot_held(flipped[G_A:], u, u_a)[0], abs=1e-12)
        above = live.copy()
        above[G_A : G_A + 4] = (-1.0, 1.0, 1.0, 1.0)  # held saturated above: the plant gets the dead zone of u_max
        assert actuator.applied_held(above[G_A:], u, u_a) == pytest.approx(
            actuator.applied(actuator.u_max + 1.0, [actuator.u_max + 1.0]), abs=1e-12)


def test_the_observers_fed_g_u_instead_of_g_u_applied_estimate_worse():
    """The controller knows its actuator: the observer of (14) is fed ``g u_applied``.  Fed the
    command ``g u`` instead, it attributes the saturation's deficit to the disturbance: on Example 1
    with ``u_max = 4`` (its peak ``|u|`` is 10.6) the estimate's rms error grows by a third and the
    command stays saturated longer."""
    out = {}
    for fed in ("applied", "commanded"):
        r = fuzzydob.simulate(_loop(Actuator(u_max=4.0, observer_input=fed)), 30.0)
        assert r.ok, r.message
        out[fed] = (float(np.sqrt(np.mean((r["d_hat"] - r["D"]) ** 2))), fuzzydob.metrics(r)["time_saturated"])
    assert out["commanded"][0] > 1.2 * out["applied"][0]
    assert out["commanded"][1] > out["applied"][1]


def test_a_file_round_trips_and_set_creates_the_table(tmp_path):
    loop = _loop(Actuator(u_max=5.0, tau=0.05, rate_max=80.0, dead_zone=(-0.3, 0.4), m_left=0.9, quantum=0.01))
    cfg = fuzzydob.Settings(t_final=1.0)
    path = tmp_path / "config.toml"
    config.dump(path, loop, cfg)
    text = path.read_text()
    assert "[actuator]" in text and "dead_zone = [" in text and "quantum = 0.01" in text
    again, cfg2 = config.load(path)
    assert again == loop and cfg2 == cfg
    data = config.to_dict(BASE, cfg)
    loop2, _ = config.from_dict(config.apply_overrides(data, ["actuator.u_max=3", "actuator.dead_zone=[-0.1, 0.2]"]))
    assert loop2.actuator == Actuator(u_max=3.0, dead_zone=(-0.1, 0.2))


@pytest.mark.parametrize("override, expected", [
    ("actuator.u_max=0", "actuator.u_max: must be > 0, got 0"),
    ("actuator.u_max=-2", "actuator.u_max: must be > 0, got -2"),
    ("actuator.dead_zone=[0.5, -0.5]", "actuator.dead_zone: needs b_left < b_right, got [0.5, -0.5] (reversed edges?)"),
    ("actuator.dead_zone=[0.5]", "actuator.dead_zone: must be two finite numbers [b_left, b_right]"),
    ("actuator.rate_max=10", "actuator.rate_max: needs tau"),
    ("actuator.tau=-0.1", "actuator.tau: must be > 0, got -0.1"),
    ("actuator.quantum=0", "actuator.quantum: must be > 0, got 0"),
    ("actuator.m_left=2", "actuator.m_left, m_right: the slopes of a dead zone; give dead_zone too"),
    ("actuator.u_a0=0.5", "actuator.u_a0: the initial actuator state needs tau (got u_a0 = 0.5 without it)"),
    ("actuator.observer_input=both", "actuator.observer_input: must be one of applied, commanded, got 'both'"),
    ("actuator.umax=3", "actuator: unknown key 'umax' (did you mean 'u_max'?)"),
    ("actuator.tau=1e-4", "simulation.dt: dt = 0.001 s is beyond the stable rk4 step"),
])
def test_bad_actuators_are_refused_in_one_line(override, expected, tmp_path, capsys):
    assert main(["run", "--example", "1", "--set", override, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
    assert not (tmp_path / "o").exists()


def test_a_run_behind_an_actuator_says_what_the_plant_got(tmp_path, capsys):
    assert main(["run", "--example", "1", "--set", "actuator.u_max=4", "--set", "simulation.t_final=2",
                 "--out", str(tmp_path / "r")]) == 0
    line = capsys.readouterr().out
    assert "max |u| = 10.59 (applied 4, saturated for 0.145 s)" in line, line
    header = (tmp_path / "r" / "trajectory.csv").read_text().splitlines()[0]
    assert ",u,u_applied," in header


def test_the_theorems_are_not_checked_behind_an_actuator(tmp_path, capsys):
    assert main(["theory", "--example", "1", "--set", "actuator.u_max=6", "--out", str(tmp_path / "th")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["fuzzydob: error: actuator: Theorems 1 and 2 assume the plant gets the u of (8), with no actuator "
                   "between; check the design without the [actuator] table"]


# --- the remedies ------------------------------------------------------------------------------


def _controlled(actuator=None, **controller):
    return dataclasses.replace(BASE, controller=dataclasses.replace(BASE.controller, **controller), actuator=actuator)


def test_the_projection_keeps_the_weights_in_their_ball():
    free = fuzzydob.simulate(BASE, 10.0)
    assert np.max(free["w_norm"]) > 0.1
    r = fuzzydob.simulate(_controlled(W_max=0.05), 10.0)
    assert r.ok, r.message
    # on the boundary the flow is tangent to it; a step of rk4 leaves it by its own error (here 0.2%)
    assert np.max(r["w_norm"]) <= 0.05 * (1 + 5e-3) and np.max(r["w_norm"]) > 0.049


def test_the_dead_zone_inverse_gives_the_plant_what_8_asks_for():
    a = Actuator(dead_zone=(-0.5, 0.7), m_left=0.9, m_right=1.2)
    for u_d in (-3.0, -0.01, 0.0, 0.02, 4.5):
        assert a.dead_zone_only(a.inverse(u_d)) == pytest.approx(u_d, abs=1e-15)
    nominal = fuzzydob.metrics(fuzzydob.simulate(BASE, 30.0))["rms_e1_last10s"]
    without = fuzzydob.metrics(fuzzydob.simulate(_controlled(a), 30.0))
    inverted = fuzzydob.metrics(fuzzydob.simulate(_controlled(a, dead_zone_inverse=True), 30.0))
    assert without["rms_e1_last10s"] > 5 * nominal and not without["tracking"]
    assert inverted["rms_e1_last10s"] == pytest.approx(nominal, rel=1e-2) and inverted["tracking"]


def test_after_the_saturation_ends_chi_decays_as_its_equation_predicts():
    """On a linear plant with a known saturation: ``chi' = -kappa chi + g (u_applied - u)``, so
    once ``|u| <= u_max`` for good, ``chi(t) = chi(t_e) exp(-kappa (t - t_e))``."""
    kappa = 2.0
    loop = fuzzydob.ClosedLoop(
        plant=fuzzydob.LinearPlant(a=(-1.0, -0.5), b=2.0), disturbance=fuzzydob.SinusoidalDisturbance(0.5, 1.0),
        observer=fuzzydob.StateGainObserver(k0=2.0), x0=(1.5, 0.0),
        controller=fuzzydob.AdaptiveFuzzyController(c1=3.0, gamma=1.0, Gamma=1.0, anti_windup=True, kappa=kappa),
        filtered_error=fuzzydob.FilteredError((1.0,)), actuator=Actuator(u_max=1.5))
    r = fuzzydob.simulate(loop, 8.0, dt=1e-3, record_dt=1e-3)
    assert r.ok, r.message
    saturated = np.abs(r["u"]) > 1.5
    assert saturated.any() and saturated[0]
    k0 = int(np.flatnonzero(saturated)[-1]) + 2  # the first row after the last saturated step
    assert r.t[k0] < 4.0 and abs(r["chi"][k0]) > 1e-3
    predicted = r["chi"][k0] * np.exp(-kappa * (r.t[k0:] - r.t[k0]))
    np.testing.assert_allclose(r["chi"][k0:], predicted, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(r["u_applied"], np.clip(r["u"], -1.5, 1.5))
    # while saturated, chi follows the deficit: chi' = -kappa chi + g (u_applied - u), g = 2 (central differences)
    k = np.arange(1, k0 - 3)
    rate = (r["chi"][k + 1] - r["chi"][k - 1]) / (r.t[k + 1] - r.t[k - 1])
    predicted_rate = -kappa * r["chi"][k] + 2.0 * (r["u_applied"][k] - r["u"][k])
    inside = saturated[k - 1] & saturated[k] & saturated[k + 1]  # away from the kinks of the deficit
    assert inside.sum() > 50
    np.testing.assert_allclose(rate[inside], predicted_rate[inside], rtol=1e-4, atol=1e-4)  # the differences' own error


def test_the_compensated_error_obeys_the_unsaturated_dynamics():
    """With the auxiliary system, z = e_f - chi obeys z' = -c1 z + (f - W_hat^T varphi) + (d - D_hat)
    wherever the actuator saturates, for kappa = c1 and for another kappa: the identity that makes
    (9) see the unsaturated loop (evaluated on the numpy twin, which the compiled loop equals)."""
    rng = np.random.default_rng(11)
    for kappa in (None, 1.0):
        loop = _controlled(Actuator(u_max=2.0), anti_windup=True, kappa=kappa)
        n, ctrl = loop.n, loop.controller
        for t in np.linspace(0.0, 4.0, 9):
            s = loop.initial_state() + rng.normal(scale=1.5, size=len(loop.initial_state()))
            ds, sig = loop.evaluate(t, s)
            x, _, W, _, _, _, chi = loop.split(s)
            yd = loop.reference.derivatives(t, n)
            e = x - yd[:n]
            z_dot = loop.filtered_error.Y_d(e, yd[n]) + ds[n - 1] - ds[loop.state_names.index("chi")]
            W_phi = float(W @ loop.basis.evaluate(x))
            z = sig["e_f"] - chi[0]
            expected = -ctrl.c1 * z + (loop.plant.f(x) - W_phi) + (sig["d"] - sig["d_hat"])
            assert z_dot == pytest.approx(expected, rel=1e-10, abs=1e-10)


def test_on_example_1_the_remedies_do_not_recover_a_limit_below_the_disturbance_s_demand():
    """What the shipped command ``fuzzydob actuators`` reports: Example 1 tracks with u_max = 4
    (its command saturates in the first 0.15 s only) and loses tracking with u_max = 3, with or
    without the anti-windup system and the projection, because its disturbance grows with x_1
    and asks for more than 3 for good."""
    for remedy in ({}, dict(anti_windup=True), dict(W_max=0.5)):
        ok = fuzzydob.metrics(fuzzydob.simulate(_controlled(Actuator(u_max=4.0), **remedy), 30.0))
        lost = fuzzydob.metrics(fuzzydob.simulate(_controlled(Actuator(u_max=3.0), **remedy), 30.0))
        assert ok["tracking"] and ok["time_saturated"] < 0.2
        assert not lost["tracking"] and lost["time_saturated"] > 10.0


@pytest.mark.parametrize("override, expected", [
    ("controller.anti_windup=true", "controller.anti_windup: the auxiliary system is driven by u_applied - u"),
    ("controller.dead_zone_inverse=true", "controller.dead_zone_inverse: inverts the actuator's dead zone: give actuator.dead_zone"),
    ("controller.kappa=2", "controller.kappa: the gain of the anti-windup system; set anti_windup = true too"),
    ("controller.W_max=0", "controller.W_max: must be > 0, got 0"),
    ("controller.dead_zone_inverse=true --set actuator.dead_zone=[0.1,0.5]",
     "controller.dead_zone_inverse: the inverse commands 0 for u = 0, which the dead zone passes only if b_left <= 0 <= b_right"),
])
def test_bad_remedies_are_refused_in_one_line(override, expected, tmp_path, capsys):
    sets = [arg for item in override.split(" --set ") for arg in ("--set", item)]
    assert main(["run", "--example", "1", *sets, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err


def test_the_actuators_command_writes_its_table_figure_and_cases_which_rerun(tmp_path, capsys):
    out = tmp_path / "act"
    assert main(["actuators", "--quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "saturation, none: tracks for u_max >= 4, loses tracking for u_max <= 3." in printed
    assert "dead zone: rms e1" in printed and "(tracking yes)" in printed
    import pandas as pd

    table = pd.read_csv(out / "actuators.csv")
    assert len(table) == 1 + 2 * 2 + 2 and list(table.columns) == list(__import__(
        "fuzzydob.studies.actuators", fromlist=["COLUMNS"]).COLUMNS)
    by = table.set_index("case")
    assert not by.loc["saturation-3-anti-windup", "tracking"] and by.loc["saturation-4-anti-windup", "tracking"]
    assert not by.loc["dead-zone-none", "tracking"] and by.loc["dead-zone-dead-zone-inverse", "tracking"]
    assert (out / "actuators.png").stat().st_size > 20_000 and (out / "actuators.md").read_text().startswith("# Example 1")
    rerun = tmp_path / "rerun"
    assert main(["run", "--config", str(out / "cases" / "saturation-4-none.toml"), "--out", str(rerun)]) == 0
    import json

    m = json.loads((rerun / "metrics.json").read_text())
    assert m["rms_e1_last10s"] == by.loc["saturation-4-none", "rms_e1_last10s"]
    assert m["time_saturated"] == by.loc["saturation-4-none", "time_saturated"]
    assert "time_saturated" in m["units"] and m["units"]["time_saturated"] == "s"
