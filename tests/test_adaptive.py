"""The adaptive solver dopri5: its steps, dense output, located events, sliding and counts."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import fuzzydob
from fuzzydob import simulate
from fuzzydob.engine import codegen
from fuzzydob.engine.solvers import adaptive
from fuzzydob.front.cli import main
from fuzzydob.io import config
from fuzzydob.simulate import Settings

from conftest import CATALOGUE, FULL_LOOPS, by_structure, engine_kernels, random_state

ROOT = Path(__file__).resolve().parents[1]
FRICTION = ROOT / "examples" / "friction_mass.toml"


def _friction(**simulation):
    data = config.read(FRICTION)
    data["simulation"].update(simulation)
    return config.from_dict(data)


def _with_disturbance(disturbance: dict, **simulation):
    """The friction mass's plant and controller with another expression disturbance, continuous
    and without a differentiator (so that no time event interferes)."""
    data = config.read(FRICTION)
    data["disturbance"] = {"type": "expression", **disturbance}
    data["observer"] = {"type": "set-invariance", "c2": 4.0}
    data["simulation"].update({"method": "dopri5", **simulation})
    return config.from_dict(data)


def _events(result, guard=None):
    ev = result.events
    keep = [i for i in range(len(ev["t"])) if guard is None or ev["guard"][i] == guard]
    return {k: v[keep] for k, v in ev.items()}


# --- the steps -----------------------------------------------------------------------------


def _dopri5_numpy(loop, t_final, rtol, atol):
    """The same Dormand-Prince steps in plain numpy on ClosedLoop.rhs: the accepted times and states."""
    c = [0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1, 1]
    a = [[], [1 / 5], [3 / 40, 9 / 40], [44 / 45, -56 / 15, 32 / 9],
         [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
         [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
         [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]]
    e = np.array([71 / 57600, 0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])
    f = loop.rhs
    y, t = loop.initial_state(), 0.0
    f0 = f(t, y)
    sk = atol + rtol * np.abs(y)
    dnf, dny = np.sum((f0 / sk) ** 2), np.sum((y / sk) ** 2)
    h = 1e-6 if dnf <= 1e-10 or dny <= 1e-10 else 0.01 * math.sqrt(dny / dnf)
    f1 = f(t + h, y + h * f0)
    der12 = max(np.sqrt(np.sum(((f1 - f0) / sk) ** 2)) / h, math.sqrt(dnf))
    h = min(100 * h, max(1e-6, h * 1e-3) if der12 <= 1e-15 else (0.01 / der12) ** 0.2)
    facold, rejected, times, states = 1e-4, False, [0.0], [y]
    k1 = f0
    while t < t_final - 1e-12:
        last = t + h >= t_final - 1e-12
        if last:
            h = t_final - t
        k = [k1]
        for i in range(1, 7):
            k.append(f(t + c[i] * h, y + h * sum(a[i][j] * k[j] for j in range(i))))
        y1 = y + h * sum(a[6][j] * k[j] for j in range(6))
        # k[6] is f at (t + h, y1): first same as last
        err = math.sqrt(np.mean((h * sum(e[j] * k[j] for j in range(7)) / (atol + rtol * np.maximum(np.abs(y), np.abs(y1)))) ** 2))
        fac11 = err ** (0.2 - 0.04 * 0.75)
        if err > 1:
            h, rejected = h / min(5.0, fac11 / 0.9), True
            continue
        h_new = h / max(0.1, min(5.0, fac11 / facold**0.04 / 0.9))
        if rejected:
            h_new = min(h_new, h)
        rejected, facold = False, max(err, 1e-4)
        t, y, k1 = (t_final if last else t + h), y1, k[6]
        times.append(t)
        states.append(y)
        h = h_new
    return np.array(times), np.array(states)


@pytest.mark.xdist_group("ex1-state-gain-diagonal")
def test_compiled_steps_are_the_numpy_steps_of_the_same_method():
    loop = fuzzydob.paper_example(1, observer="state-gain")
    r = simulate(loop, t_final=2.0, dt=1e-3, record_dt=2.0, method="dopri5", rtol=1e-7, atol=1e-9, events=False)
    times, states = _dopri5_numpy(loop, 2.0, 1e-7, 1e-9)
    assert r.stats["n_steps"] == len(times) - 1
    np.testing.assert_allclose(r.final_state, states[-1], rtol=1e-10, atol=1e-12)


@pytest.mark.xdist_group("ex1-state-gain-diagonal")
def test_dense_output_is_of_order_four():
    """Rows between steps come from the continuous extension: halving the step divides their error
    by at least 2^4 (steps held at max_step by a loose tolerance)."""
    loop = fuzzydob.paper_example(1, observer="state-gain")
    ref = simulate(loop, t_final=1.0, dt=1e-3, record_dt=1e-3, method="dopri5", rtol=1e-13, atol=1e-15)
    errors = []
    for H in (0.04, 0.02, 0.01):
        r = simulate(loop, t_final=1.0, dt=1e-3, record_dt=1e-3, method="dopri5", rtol=1.0, atol=1.0, max_step=H, events=False)
        assert r.stats["n_steps"] == round(1.0 / H) and r.stats["n_rejected"] == 0
        errors.append(np.max(np.abs(r.data[:, 1:4] - ref.data[:, 1:4])))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.8), (errors, orders)


@pytest.mark.xdist_group("ex1-state-gain-diagonal")
def test_dopri5_matches_rk4_on_the_smooth_example_1():
    loop = fuzzydob.paper_example(1, observer="state-gain")
    rk4 = simulate(loop, t_final=10.0, dt=1e-4)
    d5 = simulate(loop, t_final=10.0, dt=1e-3, method="dopri5", rtol=1e-10, atol=1e-12)
    assert d5.ok and d5.switch_events == rk4.switch_events == 0
    np.testing.assert_allclose(d5.t, rk4.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d5.data[:, 1:], rk4.data[:, 1:], rtol=0, atol=1e-8)


def test_tolerances_are_checked_and_belong_to_dopri5():
    with pytest.raises(ValueError, match="simulation.rtol: only the adaptive method dopri5"):
        Settings(rtol=1e-6)
    with pytest.raises(ValueError, match="simulation.sliding: must be"):
        Settings(method="dopri5", sliding="sometimes")
    with pytest.raises(ValueError, match="simulation.rtol: must be at least 1e-14"):
        Settings(method="dopri5", rtol=1e-16)
    for atol in (-1.0, 0.0):  # atol = 0 would divide by zero where a state component is 0
        with pytest.raises(ValueError, match="simulation.atol: must be a finite number > 0"):
            Settings(method="dopri5", atol=atol)
    assert adaptive.CHATTER_COUNT == codegen.load_solver(CATALOGUE["ex1-state-gain-diagonal"], "entries").CHATTER_COUNT


# --- guards and events -----------------------------------------------------------------------


def _check_guards_and_regimes(loop, rng, compiled: bool):
    """At 20 random states: the guard names in order, and in the mode the state is in the
    disturbance's regime is its branch; ``compiled``: the compiled ``guards`` and ``regime_of``
    equal their numpy twins, and the held evaluation is the live one (regime, derivative, signals)."""
    d = loop.disturbance
    n_g = loop.n_guards
    so = () if loop.state_observer is None else loop.state_observer.guard_names(loop.n)
    assert loop.guard_names == (*d.guard_names, *loop.plant.guard_names, *loop.reference.guard_names, *so)
    if compiled:
        module = codegen.load(loop)
        P, off = codegen.pack(loop)
    for _ in range(20):
        s = random_state(loop, rng)
        t = float(rng.uniform(0, 10))
        x, eta = loop.split(s)[:2]
        mode = rng.choice([-1.0, 1.0], size=max(1, n_g))
        g = loop.guards(t, s)
        if compiled:
            out = np.zeros(max(1, n_g))
            module.guards(t, s, P, off, out)
            np.testing.assert_allclose(out[:n_g], g, rtol=1e-13, atol=1e-13)
            assert module.regime_of(mode, P, off) == d.regime(mode[: d.n_guards])
        if n_g and np.all(np.abs(g) > 1e-9):
            live = np.where(g >= 0, 1.0, -1.0)
            assert d.regime(live[: d.n_guards]) == d.branch(x, t, eta)
            if not compiled:
                continue
            st_live, ds_live, sig_live = codegen.evaluate(loop, t, s)
            st_held, ds_held, sig_held = codegen.evaluate(loop, t, s, mode=live)
            assert st_live == st_held
            if st_live == 0:
                np.testing.assert_allclose(ds_held, ds_live, rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(sig_held, sig_live, rtol=1e-12, atol=1e-12, equal_nan=True)


def _seed(request) -> np.random.Generator:
    return np.random.default_rng(int.from_bytes(request.node.name.encode()[-8:], "little"))


def test_guard_names_and_regimes_of_every_catalogued_loop(any_loop, request):
    """The numpy half of the check, on every catalogue entry.  Its compiled half (the compiled
    ``guards``, ``regime_of`` and held evaluation against numpy) ran here on all of them, a whole
    right-hand side compiled for each; it now runs on whole loops in
    test_compiled_guards_and_regimes_equal_their_numpy_twins (conftest.FULL_LOOPS, which set every
    flag of the template) and, for every component of every entry, on its own kernels in
    test_guard_and_held_kernels_equal_their_numpy_twins."""
    _check_guards_and_regimes(any_loop, _seed(request), compiled=False)


@pytest.fixture(params=[*map(by_structure, FULL_LOOPS), by_structure("friction-in-the-plant")])
def guarded_loop(request):
    """The whole loops of conftest.FULL_LOOPS, and the friction mass with a kink in its plant and
    in a rate (guards of the plant, held rates: no catalogue entry has them)."""
    return _friction_in_the_plant()[0] if request.param == "friction-in-the-plant" else CATALOGUE[request.param]


def test_compiled_guards_and_regimes_equal_their_numpy_twins(guarded_loop, request):
    """The whole-loop half: it ran on every catalogue entry; the kernels of every entry's
    components are checked alone in test_guard_and_held_kernels_equal_their_numpy_twins."""
    _check_guards_and_regimes(guarded_loop, _seed(request), compiled=True)


def _with_guards(loops):
    """``(slot, component, loop)`` for each distinct component of ``loops`` that has guards."""
    seen = {}
    for loop in loops:
        for slot in ("disturbance", "plant", "reference", "state_observer"):
            c = getattr(loop, slot)
            if c is not None and (c.guard_names(loop.n) if slot == "state_observer" else c.guard_names):
                seen.setdefault((slot, repr(c), loop.n), (slot, c, loop))
    return list(seen.values())


def _guarded_components():
    """The catalogue's, and those of the expression loops below (a plant's guards, a reference's,
    held rates)."""
    expression = [_friction_in_the_plant()[0], _expression_reference()[0], _with_disturbance(CROSSINGS)[0]]
    return _with_guards([*CATALOGUE.values(), *expression])


def test_guard_and_held_kernels_equal_their_numpy_twins():
    """Each component with guards, its kernels called alone (a small compile each, shared by
    components of one class; the functions its loop's generated right-hand side imports and
    pastes in, conftest.engine_kernels), at random states: the guards, the regime of random signs
    and of the live ones (the branch), and on the live sides every held kernel equals the live
    kernel and the numpy twin.  This is the per-component half of what
    test_compiled_guards_and_regimes_equal_their_numpy_twins checked on every catalogue entry's
    whole compiled loop; that test keeps the whole-loop half on conftest.FULL_LOOPS."""
    components = _guarded_components()
    assert {slot for slot, _, _ in components} == {"disturbance", "plant", "reference", "state_observer"}
    rng = np.random.default_rng(21)
    close = dict(rtol=1e-12, atol=1e-12)
    for slot, c, loop in components:
        k = engine_kernels(loop)
        n = loop.n
        for _ in range(20):
            s = random_state(loop, rng)
            t = float(rng.uniform(0, 10))
            x, eta, _, _, x_hat, _, _ = loop.split(s)
            if slot == "disturbance":
                dp, g = c.params(), c.guards(x, t, eta)
                out = np.zeros(len(g))
                k["dist_guards"](x, t, eta, dp, out)
                np.testing.assert_allclose(out, g, rtol=1e-13, atol=1e-13)
                mode = rng.choice([-1.0, 1.0], size=len(g))
                assert k["dist_regime"](mode, dp) == c.regime(mode)
            elif slot == "plant":
                pp, g = c.params(), c.guards(x)
                out = np.zeros(len(g))
                k["plant_guards"](x, pp, out)
                np.testing.assert_allclose(out, g, rtol=1e-13, atol=1e-13)
            elif slot == "reference":
                rp, g = c.params(), c.guards(t)
                out = np.zeros(len(g))
                k["reference_guards"](t, rp, out)
                np.testing.assert_allclose(out, g, rtol=1e-13, atol=1e-13)
            else:
                sp, g = c.params(n), c.guards(x_hat)
                out = np.zeros(len(g))
                k["so_guards"](x_hat, sp, out)
                np.testing.assert_allclose(out, g, rtol=1e-13, atol=1e-13)
            if not np.all(np.abs(g) > 1e-9):
                continue
            live = np.where(g >= 0, 1.0, -1.0)
            if slot == "disturbance":
                assert c.regime(live) == c.branch(x, t, eta) == k["dist_branch"](x, t, eta, dp) == k["dist_regime"](live, dp)
                np.testing.assert_allclose(k["dist_d_held"](live, x, t, eta, dp), k["dist_d"](x, t, eta, dp), **close)
                np.testing.assert_allclose(k["dist_d"](x, t, eta, dp), c.d(x, t, eta), **close)
                np.testing.assert_allclose(k["dist_phi_held"](live, x, dp), k["dist_phi"](x, dp), **close)
                np.testing.assert_allclose(k["dist_phi_dot_held"](live, x, dp), k["dist_phi_dot"](x, dp), **close)
                if c.held_rates:
                    held, rates = np.zeros(eta.size), np.zeros(eta.size)
                    k["dist_eta_dot_held"](live, x, t, eta, dp, held)
                    k["dist_eta_dot"](x, t, eta, dp, rates)
                    np.testing.assert_allclose(held, rates, **close)
                    np.testing.assert_allclose(rates, c.eta_dot(x, t, eta), **close)
            elif slot == "plant":
                for role, twin in (("plant_f", c.f), ("plant_g", c.g)):
                    np.testing.assert_allclose(k[f"{role}_held"](live, x, pp), k[role](x, pp), **close)
                    np.testing.assert_allclose(k[role](x, pp), twin(x), **close)
            elif slot == "reference":
                held, yd = np.zeros(n + 1), np.zeros(n + 1)
                k["reference_held"](live, t, rp, held)
                k["reference"](t, rp, yd)
                np.testing.assert_allclose(held, yd, **close)
                # numpy's y_d'' of |sin| has a Dirac delta at the kinks, which lambdify cannot evaluate
                np.testing.assert_allclose(yd[:2], c.derivatives(t, 1), **close)
            else:
                held, seen = np.zeros(n), np.zeros(n)
                k["so_seen_held"](live, x_hat, sp, held)
                k["so_seen"](x_hat, sp, seen)
                np.testing.assert_allclose(held, seen, **close)
                np.testing.assert_allclose(seen, c.seen(x_hat), **close)


def test_full_loops_set_every_flag_the_catalogue_sets():
    """conftest.FULL_LOOPS, where whole compiled loops are checked, take every value of every
    template flag that the catalogue takes, and have guards of every kind the catalogue has."""
    def flags(loop):
        text = codegen._constants(loop).split("MEASURED = ", 1)[1]
        values = dict(line.split(" = ") for line in ("MEASURED = " + text).splitlines())
        return {k: (v if not k.startswith("N_GUARD") else v != "0") for k, v in values.items()}

    every = {(k, v) for loop in CATALOGUE.values() for k, v in flags(loop).items()}
    full = {(k, v) for name in FULL_LOOPS for k, v in flags(CATALOGUE[name]).items()}
    assert every <= full, sorted(every - full)


#: s' = s from s(0) = 1 crosses 3 at t = ln 3; c = sin t exceeds 0.999 only for 0.089 s around
#: pi/2: crossing times known in closed form, whatever the loop does (one structure for both tests).
CROSSINGS = {"states": ["s", "c"], "rates": ["s", "cos(t)"], "initial": [1.0, 0.0], "D": "0", "phi": "0",
             "regimes": [{"when": "c > 0.999", "d": "0.5"}, {"when": "s < 3", "d": "0.2"}, {"when": "otherwise", "d": "-0.5"}]}


@pytest.mark.xdist_group("crossings")
def test_crossings_are_located_to_1e_10_seconds():
    loop, st = _with_disturbance(CROSSINGS, t_final=3.0, rtol=1e-12, atol=1e-14)
    r = simulate(loop, t_final=3.0, dt=1e-3, method="dopri5", rtol=1e-12, atol=1e-14)
    assert loop.disturbance.guard_names == ("c - 0.999", "3 - s")
    ev = _events(r, "3 - s")
    assert len(ev["t"]) == 1 and abs(ev["t"][0] - math.log(3.0)) < 1e-10
    assert (ev["regime_before"][0], ev["regime_after"][0]) == (1, 2)
    ev = _events(r, "c - 0.999")
    np.testing.assert_allclose(ev["t"], [math.asin(0.999), math.pi - math.asin(0.999)], rtol=0, atol=1e-10)
    assert list(ev["regime_before"]) == [2, 0] and list(ev["regime_after"]) == [0, 2]
    assert r.switch_events == 3 == r.stats["n_events"]


def test_a_run_folder_names_the_guards_in_their_documented_order(tmp_path, capsys):
    """Three comparisons in one condition and a max in a d: guard_names and the events.csv of a
    run folder follow the written order (docs/experiments.md), never a set's."""
    loop, settings = _with_disturbance({"D": "0", "phi": "0", "regimes": [
        {"when": "abs(x1) < 5 and t < 0.855 and t > 0.355", "d": "0.5"},
        {"when": "otherwise", "d": "max(t - 0.9, 0.255)"}]}, t_final=1.5, rtol=1e-10, atol=1e-12)
    assert loop.disturbance.guard_names == ("5 - Abs(x1)", "0.855 - t", "t - 0.355", "t - 1.155")
    config.dump(tmp_path / "guards.toml", loop, settings)
    assert main(["run", "--config", str(tmp_path / "guards.toml"), "--out", str(tmp_path / "out")]) == 0
    capsys.readouterr()
    rows = (tmp_path / "out" / "events.csv").read_text().splitlines()
    assert rows[0] == "t,guard,regime_before,regime_after,kind"
    events = [row.split(",") for row in rows[1:]]
    assert [(g, int(a), int(b), k) for _, g, a, b, k in events] == [
        ("t - 0.355", 1, 0, "crossing"), ("0.855 - t", 0, 1, "crossing"), ("t - 1.155", 1, 1, "crossing")]
    np.testing.assert_allclose([float(e[0]) for e in events], [0.355, 0.855, 1.155], rtol=0, atol=1e-9)


@pytest.mark.xdist_group("crossings")
def test_two_crossings_inside_one_step_are_both_found():
    """Steps of up to 0.3 s: the 0.089 s excursion of c above 0.999 starts and ends inside one of
    them, and the checks between a step's ends find it."""
    loop, st = _with_disturbance(CROSSINGS, t_final=3.0, rtol=1e-4, atol=1e-6, max_step=0.3)
    r = simulate(loop, t_final=3.0, dt=1e-3, method="dopri5", rtol=1e-4, atol=1e-6, max_step=0.3)
    ev = _events(r, "c - 0.999")
    assert len(ev["t"]) == 2
    np.testing.assert_allclose(ev["t"], [math.asin(0.999), math.pi - math.asin(0.999)], atol=1e-4)
    assert r.stats["n_steps"] < 40  # the steps really were that long


def test_an_event_at_the_start_of_a_step():
    """A guard exactly zero where a step starts (t = 0.5 is a sampling instant) is located once,
    there; one exactly zero at t = 0 takes the side the flow moves to, with no event."""
    data = config.read(FRICTION)
    data["disturbance"] = {"type": "expression", "D": "0", "phi": "0", "regimes": [
        {"when": "t > 0.5", "d": "0.5"}, {"when": "t > 0", "d": "0.2"}, {"when": "otherwise", "d": "0"}]}
    data["observer"] = {"type": "set-invariance", "c2": 4.0}
    data["measurement"] = {"type": "sampled", "sample_time": 0.05}
    data["simulation"].update({"method": "dopri5", "t_final": 1.0, "rtol": 1e-10, "atol": 1e-12})
    loop, st = config.from_dict(data)
    r = simulate(loop, t_final=1.0, dt=1e-3, method="dopri5", rtol=1e-10, atol=1e-12)
    ev = _events(r, "t - 0.5")
    assert len(ev["t"]) == 1 and abs(ev["t"][0] - 0.5) < 1e-10
    assert len(_events(r, "t")["t"]) == 0 and r["branch"][0] == 1 and r["branch"][-1] == 0


@pytest.mark.xdist_group("ex2-state-gain-diagonal")
def test_example_2_keeps_its_order_across_switches_where_rk4_does_not():
    loop = fuzzydob.paper_example(2, observer="state-gain")
    ref = simulate(loop, t_final=30.0, dt=1e-3, method="dopri5", rtol=1e-12, atol=1e-14)
    assert ref.switch_events >= 4
    err = {}
    for rtol in (1e-6, 1e-8):
        for ev in (True, False):
            r = simulate(loop, t_final=30.0, dt=1e-3, method="dopri5", rtol=rtol, atol=rtol * 1e-2, events=ev)
            err[rtol, ev] = np.max(np.abs(r["x1"] - ref["x1"]))
            assert r.switch_events == ref.switch_events
    # located: the error follows the tolerance (a hundredth per two decades); across: far behind it
    assert err[1e-8, True] < 1e-9 and err[1e-6, True] / err[1e-8, True] > 30
    assert err[1e-8, False] > 20 * err[1e-8, True]
    # the error of a step across a switch depends on where the switch falls in it: fit the order
    dts = np.array([4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4])
    rk4 = [np.max(np.abs(simulate(loop, t_final=30.0, dt=dt, record_dt=0.02)["x1"] - ref["x1"][::2])) for dt in dts]
    order = np.polyfit(np.log(dts), np.log(rk4), 1)[0]
    assert 0.6 < order < 1.8, (rk4, order)  # first order across the switches, far from four


def _friction_in_the_plant():
    """The friction mass with its Coulomb friction written in the plant's f (a kink of the plant,
    not a regime of the disturbance), and a disturbance state whose rate |sin t| has kinks at
    t = k pi (it acts on nothing)."""
    data = config.read(FRICTION)
    data["plant"]["f"] = "-(k*x1 + c*x2)/mass - Fc*sign(x2)/mass"
    data["plant"]["parameters"]["Fc"] = 0.6
    data["disturbance"].update(regimes=[{"when": "otherwise", "d": "-kc*x1**3/mass"}],
                               states=["s"], rates=["abs(sin(t))"], initial=[0.0])
    del data["disturbance"]["parameters"]["Fc"]  # the friction is the plant's now
    data["simulation"].update({"method": "dopri5", "rtol": 1e-9, "atol": 1e-11})
    return config.from_dict(data)


@pytest.mark.xdist_group("friction-mass")
def test_kinks_of_the_plant_and_of_the_rates_are_guards():
    """Friction in f is located and slid on as in the disturbance: the same trajectory; the rate's
    kinks are located at k pi, and its state follows the closed form."""
    loop, st = _friction_in_the_plant()
    assert loop.plant.guard_names == ("x2",) and set(loop.disturbance.guard_names) == {"x2", "sin(t)"}
    assert loop.guard_names == (*loop.disturbance.guard_names, "x2")
    assert loop.disturbance.held_rates
    plant = simulate(loop, t_final=20.0, dt=1e-3, method="dopri5", rtol=1e-9, atol=1e-11)
    ref_loop, _ = _friction(method="dopri5", rtol=1e-9, atol=1e-11)
    ref = simulate(ref_loop, t_final=20.0, dt=1e-3, method="dopri5", rtol=1e-9, atol=1e-11)
    assert plant.status.value == ref.status.value == "ok"
    assert np.max(np.abs(plant.data[:, 1:3] - ref.data[:, 1:3])) < 1e-9
    kinds = lambda r: [(k, round(float(t), 9)) for t, g, k in zip(r.events["t"], r.events["guard"], r.events["kind"]) if g == "x2"]
    assert kinds(plant) == kinds(ref) and ("sliding-entry" in {k for k, _ in kinds(plant)})
    # the kinks of |sin t|: crossings without a change of regime, located to 1e-10 s
    ev = _events(plant, "sin(t)")
    np.testing.assert_allclose(ev["t"], math.pi * np.arange(1, 7), rtol=0, atol=1e-10)
    assert set(ev["kind"]) == {"crossing"} and list(ev["regime_before"]) == list(ev["regime_after"])
    t = plant.t
    np.testing.assert_allclose(plant["s"], 2 * np.floor(t / math.pi) + 1 - np.cos(np.mod(t, math.pi)), rtol=0, atol=1e-8)
    # a kink is no switch of regime: the friction crossings count where the regimes change
    assert plant.switch_events == sum(1 for k, _ in kinds(plant) if k != "crossing")


def _expression_reference():
    """The friction mass tracking y_d = 0.3 |sin 0.8 t|, with dopri5."""
    data = config.read(FRICTION)
    data["reference"] = {"type": "expression", "y_d": "0.3*abs(sin(0.8*t))"}
    data["observer"] = {"type": "set-invariance", "c2": 4.0}
    data["simulation"].update({"method": "dopri5", "rtol": 1e-10, "atol": 1e-12})
    return config.from_dict(data)


def test_kinks_of_an_expression_reference_are_guards():
    """y_d = 0.3 |sin 0.8 t| (outside Assumption 2, which wants it smooth): its kinks at
    t = k pi / 0.8 are located, and on each side the held derivatives are the live ones."""
    loop, st = _expression_reference()
    assert loop.reference.guard_names == ("sin(0.8*t)",) and loop.guard_names[-1] == "sin(0.8*t)"
    r = simulate(loop, t_final=20.0, dt=1e-3, method="dopri5", rtol=1e-10, atol=1e-12)
    assert r.status.value == "ok"
    ev = _events(r, "sin(0.8*t)")
    np.testing.assert_allclose(ev["t"], math.pi / 0.8 * np.arange(1, 6), rtol=0, atol=1e-10)
    np.testing.assert_allclose(r["y_d"], 0.3 * np.abs(np.sin(0.8 * r.t)), rtol=0, atol=1e-15)
    rng = np.random.default_rng(8)
    for t in rng.uniform(0.1, 20.0, 5):
        s = random_state(loop, rng)
        live = np.where(loop.guards(t, s) >= 0, 1.0, -1.0)
        np.testing.assert_allclose(codegen.evaluate(loop, t, s, mode=live)[1], codegen.evaluate(loop, t, s)[1], rtol=1e-12, atol=1e-12)


@pytest.mark.xdist_group("ex2-eso-measured-states-with-high-gain-none-model")
def test_the_edges_of_a_state_observers_saturation_are_guards():
    """The high-gain observer's clip of x_hat at +-M: the estimate is a state, so its edges are
    located on the dense output of x_hat, and the run stays with RK4 at a tenth of the step.  The
    loop's disturbance observer is the extended state observer, which dopri5 runs here too."""
    loop = CATALOGUE["ex2-eso-measured-states-with-high-gain-none-model"]
    assert loop.guard_names[-4:] == ("1.5 - x1_hat", "x1_hat + 1.5", "1.5 - x2_hat", "x2_hat + 1.5")
    r = simulate(loop, t_final=5.0, dt=1e-3, method="dopri5", rtol=1e-9, atol=1e-11)
    tight = simulate(loop, t_final=5.0, dt=1e-3, method="dopri5", rtol=1e-12, atol=1e-14)
    edges = [k for k, g in enumerate(r.events["guard"]) if g.endswith("_hat") or "_hat +" in g]
    assert len(edges) >= 2 and {r.events["kind"][k] for k in edges} == {"crossing"}  # none found late, at a step's start
    assert np.max(np.abs(r["x1"] - tight["x1"])) < 1e-8
    rk4 = simulate(loop, t_final=5.0, dt=1e-4, record_dt=0.01)
    assert np.max(np.abs(r["x1"] - rk4["x1"])) < 1e-6


# --- sliding ---------------------------------------------------------------------------------


def _applied_force(r, p):
    """What pushes the friction mass besides friction: m x2' + friction."""
    x1, x2, u = r["x1"], r["x2"], r["u"]
    return -p["k"] * x1 - p["c"] * x2 + u - p["kc"] * x1**3


@pytest.mark.xdist_group("friction-mass")
def test_the_friction_mass_sticks_inside_the_coulomb_band_and_is_released_at_its_edge():
    loop, st = _friction(method="dopri5", rtol=1e-9, atol=1e-11)
    r = simulate(loop, **{k: getattr(st, k) for k in ("t_final", "dt", "record_dt", "method", "rtol", "atol")})
    assert r.ok
    ev = r.events
    entries = [i for i, k in enumerate(ev["kind"]) if k == "sliding-entry"]
    exits = [i for i, k in enumerate(ev["kind"]) if k == "sliding-exit"]
    assert len(entries) >= 3 and len(exits) == len(entries)
    p = {"k": 4.0, "c": 0.5, "kc": 3.0}
    Fc = 0.6
    force = _applied_force(r, p)
    for i, j in zip(entries, exits):
        t_in, t_out = ev["t"][i], ev["t"][j]
        assert t_out > t_in + 0.05
        stuck = (r.t > t_in + 1e-9) & (r.t < t_out - 1e-9)
        assert stuck.sum() >= 5
        assert np.max(np.abs(r["x2"][stuck])) < 1e-9  # held at zero velocity
        assert np.max(np.abs(force[stuck])) <= Fc * (1 + 1e-6)  # while the force is inside the band
        # released where the force reaches the band's edge
        assert abs(force[stuck][-1]) > 0.9 * Fc
    # a sliding segment counts its entry and its exit
    crossings = sum(1 for i, k in enumerate(ev["kind"]) if k == "crossing" and ev["regime_before"][i] != ev["regime_after"][i])
    assert r.switch_events == len(entries) + len(exits) + crossings
    # the fixed step chatters across x2 = 0 instead
    rk4 = simulate(loop, t_final=st.t_final, dt=st.dt)
    assert rk4.switch_events > 3 * r.switch_events


@pytest.mark.xdist_group("friction-mass")
def test_sliding_stop_ends_the_run_with_a_clear_status():
    loop, st = _friction(method="dopri5", sliding="stop")
    r = simulate(loop, t_final=st.t_final, dt=st.dt, method="dopri5", sliding="stop")
    assert r.status is fuzzydob.Status.CHATTERING
    assert "both sides of the switch of guard 'x2' push into it" in r.message
    assert r.t_end == pytest.approx(r.events["t"][-1])


# --- files and the command line ----------------------------------------------------------------


@pytest.mark.xdist_group("friction-mass")
def test_run_folder_has_events_and_counts(tmp_path, capsys):
    out = tmp_path / "friction"
    assert main(["run", "--config", str(FRICTION), "--method", "dopri5", "--rtol", "1e-7", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["n_steps"] > 0 and m["n_rhs"] > 6 * m["n_steps"] and m["n_events"] >= m["switch_events"] > 0
    lines = (out / "events.csv").read_text().splitlines()
    assert lines[0] == "t,guard,regime_before,regime_after,kind"
    assert len(lines) - 1 == m["n_events"]
    back, settings = config.load(out / "config.toml")
    assert (settings.method, settings.rtol) == ("dopri5", 1e-7)
    capsys.readouterr()
    assert main(["run", "--example", "1", "--rtol", "1e-7", "--out", str(tmp_path / "no")]) == 2
    assert "simulation.rtol: only the adaptive method dopri5 uses it" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


@pytest.mark.parametrize("name", [by_structure("ex2-state-gain-levant-explicit"), by_structure("ex2-sampled-noisy")])
def test_other_components_run_with_dopri5_close_to_rk4(name):
    """Example 2 with two things the other dopri5 tests here do not use: a differentiator (time
    events every dt) and sampled-data control with noise."""
    any_loop = CATALOGUE[name]
    rk4 = simulate(any_loop, t_final=2.0, dt=2e-4, record_dt=0.01)
    d5 = simulate(any_loop, t_final=2.0, dt=2e-4 if any_loop.observer.discrete else 1e-3, record_dt=0.01,
                  method="dopri5", rtol=1e-9, atol=1e-11)
    assert d5.status == rk4.status
    n = len(d5.t)
    scale = 1.0 + np.max(np.abs(rk4.data[:n, 1 : 1 + any_loop.n]))
    assert np.max(np.abs(d5.data[:n, 1 : 1 + any_loop.n] - rk4.data[:n, 1 : 1 + any_loop.n])) < 1e-4 * scale


@pytest.mark.xdist_group("friction-mass")
def test_a_study_may_choose_the_method_and_its_rows_are_the_single_runs(tmp_path, capsys):
    """On the friction mass, the structure of the sliding tests above (their xdist group)."""
    import pandas as pd

    out = tmp_path / "S"
    study = tmp_path / "methods.toml"
    study.write_text(f'[study]\nbase = {str(FRICTION)!r}\nset = {{ "simulation.t_final" = 12.0 }}\n\n'
                     '[[study.vary]]\nkey = "simulation.method"\nvalues = ["rk4", "dopri5"]\n')
    assert main(["study", str(study), "--out", str(out), "--quiet"]) == 0
    df = pd.read_csv(out / "runs.csv")
    assert list(df["simulation.method"]) == ["rk4", "dopri5"]
    assert np.isnan(df["n_rhs"][0]) and df["n_rhs"][1] > 0
    single = tmp_path / "single"
    assert main(["run", "--config", str(FRICTION), "--method", "dopri5", "--t-final", "12", "--out", str(single)]) in (0, 3)
    m = json.loads((single / "metrics.json").read_text())
    for key in ("rms_e1_last10s", "max_abs_u", "switch_events", "n_rhs", "n_steps", "n_events"):
        assert df[key][1] == pytest.approx(m[key], rel=1e-12, abs=0), key
