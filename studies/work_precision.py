"""Work against precision of the integrators across the disturbance's switches: the numbers and
figures of docs/integration.md.

    python studies/work_precision.py OUT [--figures DIR]

Two systems: Example 2 (the dead zone (46), 30 s, every observer) and the friction mass of
examples/friction_mass.toml (20 s, whose mass sticks where its velocity reaches zero; the
observers that need no differentiator).  Solvers: rk4 at five steps, dopri5 without and with
events at rtol 1e-4 ... 1e-10 (atol = rtol / 100; on the friction mass without events down to
1e-7 only, its work growing tenfold per decade until the run stops at adaptive.MAX_STEPS), and
scipy's solve_ivp (RK45, DOP853, LSODA) driven through the same events by :class:`ScipyDriver`:
it holds the guard signs, stops at each crossing, flips the guards that crossed and restarts,
and slides with Filippov's convex combination (alpha not clamped, as in the compiled solver)
where both sides push into a surface.  The reference is dopri5 with events at rtol 1e-13, atol
1e-15, checked against the scipy driver's DOP853 at the same tolerances.

Writes into OUT:

- ``work_precision.csv``: one row per (system, observer, solver, setting): the error
  max |x1 - x1_ref| on the record grid (0, 0.01, ... s), the right-hand-side evaluations
  (``n_rhs`` as the solver counts them; ``n_rhs_steps`` without dopri5's record after its first
  row: one evaluation per row, two per row on a sliding segment, ``sliding_rows`` of them),
  the best of three wall times, the status and the time it reached (``t_end``), the steps and
  events, and the largest distance of
  each kind of event from the reference's (``dt_crossing``, ``dt_sliding-entry``,
  ``dt_sliding-exit``);
- ``orders.csv``: the observed orders (least-squares slopes of log error against log dt, log
  n_rhs and log rtol);
- ``reference.csv``: each reference and its distance to the scipy DOP853 driver;
- ``differentiator.csv``: the friction mass as shipped (the sliding-mode differentiator, updated
  every dt) with dopri5 at two dt and three tolerances, and rk4;
- the figures ``work_precision_example2.png`` and ``work_precision_friction.png`` (into DIR,
  default OUT);

and prints a summary.  About a minute and a half once the compiled solvers are in the cache,
most of it the scipy runs (they evaluate the compiled right-hand side from Python) and dopri5
without events on the friction mass.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from scipy.integrate import solve_ivp

import fuzzydob
from fuzzydob import layout, simulate
from fuzzydob.engine import codegen
from fuzzydob.engine.solvers import adaptive
from fuzzydob.io import config

ROOT = Path(__file__).resolve().parents[1]
FRICTION = ROOT / "examples" / "friction_mass.toml"

T_FINAL = {"example-2": 30.0, "friction": 20.0}
OBSERVERS = {"example-2": tuple(fuzzydob.OBSERVERS), "friction": ("set-invariance", "constant-gain", "none")}
#: The observer of each system's scipy runs and figure.
FIGURE_OBSERVER = {"example-2": "state-gain", "friction": "set-invariance"}
RECORD_DT = 0.01
CLOCK = 1e-3  # dopri5's dt: no part of these loops is discrete in time, so it changes nothing
RK4_DTS = (5e-3, 2.5e-3, 1.25e-3, 6.25e-4, 3.125e-4)  # each divides the record interval
RTOLS = tuple(10.0**-k for k in range(4, 11))
#: dopri5 without events where the friction mass sticks: every step straddles x2 = 0, the error
#: estimate rejects it and the steps shrink to the tolerance's scale, so the work grows about
#: tenfold per decade of rtol.  At 1e-7 the run reaches adaptive.MAX_STEPS and stops
#: (step-too-small): that row shows the limit, and has no error.
RTOLS_EVENTS_OFF = {"example-2": RTOLS, "friction": RTOLS[:4]}
ATOL_PER_RTOL = 1e-2
REF_RTOL, REF_ATOL = 1e-13, 1e-15
SCIPY_METHODS = ("RK45", "DOP853", "LSODA")
REPEATS = 3
SOLVERS = ("rk4", "dopri5", "dopri5+events", *(f"scipy-{m}" for m in SCIPY_METHODS))
LABELS = {"rk4": "fuzzydob rk4 (dt = 5e-3 ... 3.1e-4 s)", "dopri5": "fuzzydob dopri5, events off",
          "dopri5+events": "fuzzydob dopri5, events on", "scipy-RK45": "scipy RK45 + event driver",
          "scipy-DOP853": "scipy DOP853 + event driver", "scipy-LSODA": "scipy LSODA + event driver"}
STYLES = {"rk4": ("k", "s", "-"), "dopri5": ("tab:red", "v", "--"), "dopri5+events": ("tab:red", "o", "-"),
          "scipy-RK45": ("tab:blue", "o", ":"), "scipy-DOP853": ("tab:green", "D", ":"),
          "scipy-LSODA": ("tab:purple", "^", ":")}


def friction_loop(observer: str):
    """The friction mass with an observer that needs no differentiator, at its state-gain k0."""
    data = config.read(FRICTION)
    k0 = float(data["observer"]["k0"])
    data["observer"] = {"set-invariance": {"type": "set-invariance", "c2": k0, "zeta_hat0": 10.0},
                        "constant-gain": {"type": "constant-gain", "L": k0, "z0": 10.0},
                        "none": {"type": "none"}}[observer]
    return config.from_dict(data)[0]


def make_loop(system: str, observer: str):
    return fuzzydob.paper_example(2, observer=observer) if system == "example-2" else friction_loop(observer)


# --- scipy's solvers, driven through the events ------------------------------------------------


class RhsFailure(RuntimeError):
    pass


def _terminal(fn):
    fn.terminal, fn.direction = True, -1
    return fn


class ScipyDriver:
    """solve_ivp on the loop's compiled right-hand side with the guard signs held, restarted at
    every located event (the adaptive solver's event logic, written with scipy's own event
    location)."""

    def __init__(self, loop):
        self.loop = loop
        self.n_guards = loop.disturbance.n_guards
        self._module = codegen.load(loop)
        self._P, self._off = codegen.pack(loop)
        self._sig = np.empty(self._module.N_SIG + loop.n)
        self._wk = np.zeros(self._module.wk_size(loop.basis.scratch_size()))
        self._xm = np.zeros(loop.n)
        self._pair_key = None
        self.calls = 0

    def f(self, t, s, mode):
        """``codegen.evaluate(loop, t, s, mode=mode)[1]``, with the module loaded and the
        parameters packed once (:func:`check_evaluation` compares the two)."""
        self.calls += 1
        ds = np.empty(s.size)
        status = self._module.evaluate_at(float(t), np.ascontiguousarray(s, dtype=float), self._P, self._off, self._wk,
                                          ds, self._sig, True, True, self._xm, 0.0, layout.SEES["true-state"], 0.0, 0.0,
                                          mode, True)
        if status != layout.STATUS["ok"]:
            raise RhsFailure(f"status {list(layout.STATUS)[status]} at t = {t:.6g}")
        return ds

    def guards(self, t, s):
        x, eta = self.loop.split(s)[:2]
        return self.loop.disturbance.guards(x, t, eta)

    def gdot(self, t, s, f, k):
        """The time derivative of guard k along the flow f: a central difference (the compiled
        solver's step)."""
        nf, ny = np.max(np.abs(f)), np.max(np.abs(s))
        dl = 1e-7 * (1.0 + abs(t))
        if nf > 0.0:
            dl = min(dl, 1e-7 * (1.0 + ny) / nf)
        return (self.guards(t + dl, s + dl * f)[k] - self.guards(t - dl, s - dl * f)[k]) / (2.0 * dl)

    def _pair(self, t, s, k, ma, mb):
        """Both sides of surface k at (t, s): their fields and the guard's derivative along each."""
        key = (t, s.tobytes())
        if key != self._pair_key:
            fa, fb = self.f(t, s, ma), self.f(t, s, mb)
            self._pair_key, self._pair_value = key, (fa, fb, self.gdot(t, s, fa, k), self.gdot(t, s, fb, k))
        return self._pair_value

    def _filippov(self, t, s, k, ma, mb):
        fa, fb, ga, gb = self._pair(t, s, k, ma, mb)
        a = gb / (gb - ga) if gb != ga else 0.5  # not clamped, as in the compiled solver
        return a * fa + (1.0 - a) * fb

    def initial_mode(self, s0):
        """The guards' signs at t = 0; a guard at exactly zero takes the side the live flow moves to."""
        g = self.guards(0.0, s0)
        mode = np.where(g >= 0.0, 1.0, -1.0)
        if np.any(g == 0.0):
            f = codegen.evaluate(self.loop, 0.0, s0)[1]
            self.calls += 1
            for k in np.flatnonzero(g == 0.0):
                mode[k] = 1.0 if self.gdot(0.0, s0, f, k) >= 0.0 else -1.0
        return mode

    def run(self, method: str, rtol: float, atol: float, t_final: float, t_rec: np.ndarray) -> dict:
        """Integrate from 0 to t_final; the state on t_rec from each segment's dense output."""
        self.calls, self._pair_key = 0, None
        y = self.loop.initial_state()
        t = 0.0
        mode = self.initial_mode(y)
        slide = None  # (guard, mode of side A, mode of side B) on a sliding segment
        Y = np.full((t_rec.size, y.size), np.nan)
        kr, status, events, chatter, t_last = 0, "ok", [], 0, -1.0
        t_tol = 1e-12 * max(1.0, t_final)
        while t < t_final - t_tol:
            G = self.n_guards
            if slide is None:
                m = mode.copy()
                fun = lambda tt, s, m=m: self.f(tt, s, m)  # noqa: E731
                evs = [_terminal(lambda tt, s, k=k, m=m: self.guards(tt, s)[k] * m[k]) for k in range(G)]
            else:
                k, ma, mb = slide
                fun = lambda tt, s: self._filippov(tt, s, k, ma, mb)  # noqa: E731
                evs = [_terminal(lambda tt, s, j=j: self.guards(tt, s)[j] * ma[j] if j != k else 1.0) for j in range(G)]
                evs.append(_terminal(lambda tt, s: -self._pair(tt, s, k, ma, mb)[2] * ma[k]))  # A stops pushing in
                evs.append(_terminal(lambda tt, s: self._pair(tt, s, k, ma, mb)[3] * ma[k]))  # B stops pushing in
            try:
                sol = solve_ivp(fun, (t, t_final), y, method=method, rtol=rtol, atol=atol, events=evs, dense_output=True)
            except RhsFailure:
                status = "failed"
                break
            if sol.status < 0:
                status = "failed"
                break
            t_end = float(sol.t[-1])
            while kr < t_rec.size and t_rec[kr] <= t_end + t_tol:
                Y[kr] = sol.sol(min(t_rec[kr], t_end))
                kr += 1
            fired = [i for i, te in enumerate(sol.t_events) if te.size]
            if sol.status == 0 or not fired:
                t = t_end
                break
            i = fired[0]
            t, y = float(sol.t_events[i][0]), np.array(sol.y_events[i][0])
            chatter = chatter + 1 if t - t_last < 1e-9 * max(1.0, t) else 0
            t_last = t
            if chatter >= 50:
                status = "chattering"
                break
            if slide is not None:
                k, ma, mb = slide
                if i < G:  # another surface crossed on the sliding segment: both sides change
                    ma, mb = ma.copy(), mb.copy()
                    ma[i], mb[i] = -ma[i], -mb[i]
                    slide = (k, ma, mb)
                    events.append((t, i, "crossing"))
                else:
                    mode = ma.copy() if i == G else mb.copy()
                    slide = None
                    events.append((t, k, "sliding-exit"))
                continue
            g = self.guards(t, y)
            crossed = [j for j in range(G) if j == i or g[j] * mode[j] < 0.0]
            mb = mode.copy()
            mb[crossed] *= -1.0
            fa, fb = self.f(t, y, mode), self.f(t, y, mb)
            s_a = mode[i]
            if self.gdot(t, y, fa, i) * s_a < 0.0 and self.gdot(t, y, fb, i) * s_a > 0.0:
                slide = (i, mode.copy(), mb)
                events.append((t, i, "sliding-entry"))
            else:
                mode = mb
                events.append((t, i, "crossing"))
        if status == "ok" and kr < t_rec.size:
            status = "failed"
        return {"y": Y, "status": status, "n_rhs": self.calls, "events": events}


def check_evaluation(loop, driver: ScipyDriver, n: int = 20) -> float:
    """The largest difference between the driver's right-hand side and codegen.evaluate's, over
    random signs at states near the initial one."""
    rng = np.random.default_rng(3)
    s0 = loop.initial_state()
    worst = 0.0
    for _ in range(n):
        s = s0 + 0.1 * rng.standard_normal(s0.size)
        t = float(rng.uniform(0.0, 10.0))
        mode = rng.choice([-1.0, 1.0], size=loop.disturbance.n_guards)
        ref = codegen.evaluate(loop, t, s, mode=mode)[1]
        worst = max(worst, float(np.max(np.abs(driver.f(t, s, mode) - ref))))
    return worst


# --- the runs -------------------------------------------------------------------------------


def _best_of(fn):
    best, out = math.inf, None
    for _ in range(REPEATS):
        started = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - started)
    return out, best


def _settings(solver: str, setting: float) -> dict:
    if solver == "rk4":
        return {"dt": setting}
    rtol = setting
    atol = REF_ATOL if rtol == REF_RTOL else rtol * ATOL_PER_RTOL
    return {"dt": CLOCK, "method": "dopri5", "rtol": rtol, "atol": atol, "events": solver == "dopri5+events"}


def sliding_rows(r) -> int:
    """The recorded rows after the first that fall on a sliding segment (between an entry and
    its exit, or the end of the run)."""
    if r.events is None:
        return 0
    rows, n, start = r.t[1:], 0, None
    for t, kind in zip(r.events["t"], r.events["kind"]):
        if kind == "sliding-entry":
            start = t
        elif kind == "sliding-exit" and start is not None:
            n += int(np.sum((rows > start) & (rows < t)))
            start = None
    if start is not None:
        n += int(np.sum(rows > start))
    return n


def record_cost(r) -> int:
    """The evaluations of dopri5's record after its first row: one per row for its signals, two
    on a sliding segment (both sides of the surface)."""
    return len(r.t) - 1 + sliding_rows(r)


def run_fuzzydob(loop, t_final: float, solver: str, setting: float) -> tuple:
    """(result, best seconds, evaluations that advance the solution)."""
    kw = _settings(solver, setting)
    r, seconds = _best_of(lambda: simulate(loop, t_final=t_final, record_dt=RECORD_DT, **kw))
    if solver == "rk4":
        return r, seconds, 4 * round(t_final / setting) + 1
    # dopri5 evaluates the right-hand side once more at each recorded row after the first (for
    # the signals; twice on a sliding segment); the steps do not depend on the record.  Checked
    # against the same run recording its two ends only, where that run is cheap.
    n_steps_rhs = r.stats["n_rhs"] - record_cost(r)
    if r.stats["n_rhs"] < 200_000:
        ends = simulate(loop, t_final=t_final, record_dt=t_final, **kw)
        if ends.stats["n_rhs"] - record_cost(ends) != n_steps_rhs:
            print(f"warning: {solver} at {setting:g}: {ends.stats['n_rhs'] - record_cost(ends)} evaluations without "
                  f"the record, not {n_steps_rhs}", file=sys.stderr)
    return r, seconds, n_steps_rhs


KINDS = ("crossing", "sliding-entry", "sliding-exit")


def event_errors(ref_events: dict, events: list[tuple[float, str, str]]) -> dict:
    """The largest distance of each kind of event from the reference's, when both have the same
    sequence of (guard, kind); nan when the sequences differ, "" for a kind that does not occur."""
    theirs = [(str(g), str(k)) for g, k in zip(ref_events["guard"], ref_events["kind"])]
    if theirs != [(g, k) for _, g, k in events]:
        return {f"dt_{k}": math.nan for k in KINDS}
    out = {}
    for kind in KINDS:
        d = [abs(t - tr) for (t, _, k), tr in zip(events, ref_events["t"]) if k == kind]
        out[f"dt_{kind}"] = float(max(d)) if d else ""
    return out


def _compiled_events(r) -> list[tuple[float, str, str]]:
    return [(float(t), str(g), str(k)) for t, g, k in zip(r.events["t"], r.events["guard"], r.events["kind"])]


def _row(system, observer, solver, setting, error, n_rhs, n_rhs_steps, seconds, status, n_steps="", n_events="",
         event_dt=None, n_sliding_rows="", t_end=""):
    return {"system": system, "observer": observer, "solver": solver, "setting": setting, "error": error,
            "n_rhs": n_rhs, "n_rhs_steps": n_rhs_steps, "sliding_rows": n_sliding_rows, "seconds": seconds,
            "status": status, "t_end": t_end, "n_steps": n_steps, "n_events": n_events,
            **(event_dt or {f"dt_{k}": "" for k in KINDS})}


def study_system(system: str) -> tuple[list[dict], list[dict]]:
    t_final = T_FINAL[system]
    t_rec = np.arange(round(t_final / RECORD_DT) + 1) * RECORD_DT
    rows, refs = [], []
    for observer in OBSERVERS[system]:
        print(f"{system}, {observer} ...", file=sys.stderr, flush=True)
        loop = make_loop(system, observer)
        names = loop.disturbance.guard_names
        ref, ref_s, ref_n = run_fuzzydob(loop, t_final, "dopri5+events", REF_RTOL)
        assert np.allclose(ref.t, t_rec, rtol=0, atol=1e-9)
        x1 = ref["x1"]
        driver = ScipyDriver(loop)
        started = time.perf_counter()
        chk = driver.run("DOP853", REF_RTOL, REF_ATOL, t_final, t_rec)
        chk_s = time.perf_counter() - started
        chk_ev = event_errors(ref.events, [(t, names[i], k) for t, i, k in chk["events"]])
        refs.append({"system": system, "observer": observer, "status": ref.status.value, "n_rhs_steps": ref_n,
                     "n_steps": ref.stats["n_steps"], "n_events": ref.stats["n_events"],
                     "switch_events": ref.switch_events,
                     "sliding_segments": sum(1 for k in ref.events["kind"] if k == "sliding-entry"), "seconds": ref_s,
                     "dop853_status": chk["status"], "dop853_n_rhs": chk["n_rhs"],
                     "dop853_n_events": len(chk["events"]), "dop853_seconds": chk_s,
                     "max_diff_x1": float(np.max(np.abs(chk["y"][:, 0] - x1))),
                     "max_diff_state": float(np.max(np.abs(chk["y"] - ref.data[:, 1 : 1 + chk["y"].shape[1]]))),
                     "max_diff_event_t": max((v for v in chk_ev.values() if v != ""), default=0.0),
                     "rhs_check": check_evaluation(loop, driver)})
        for solver in ("rk4", "dopri5", "dopri5+events"):
            settings = {"rk4": RK4_DTS, "dopri5": RTOLS_EVENTS_OFF[system]}.get(solver, RTOLS)
            for setting in settings:
                r, seconds, n_steps_rhs = run_fuzzydob(loop, t_final, solver, setting)
                error = float(np.max(np.abs(r["x1"] - x1))) if r.ok else math.nan
                st = r.stats or {}
                ev = event_errors(ref.events, _compiled_events(r)) if solver == "dopri5+events" else None
                rows.append(_row(system, observer, solver, setting, error, st.get("n_rhs", n_steps_rhs), n_steps_rhs,
                                 seconds, r.status.value, st.get("n_steps", round(t_final / setting)),
                                 st.get("n_events", ""), ev, "" if solver == "rk4" else sliding_rows(r), r.t_end))
        if observer != FIGURE_OBSERVER[system]:
            continue
        for method in SCIPY_METHODS:
            for rtol in RTOLS:
                out, seconds = _best_of(lambda: driver.run(method, rtol, rtol * ATOL_PER_RTOL, t_final, t_rec))
                ok = out["status"] == "ok"
                error = float(np.max(np.abs(out["y"][:, 0] - x1))) if ok else math.nan
                ev = event_errors(ref.events, [(t, names[i], k) for t, i, k in out["events"]])
                rows.append(_row(system, observer, f"scipy-{method}", rtol, error, out["n_rhs"], out["n_rhs"], seconds,
                                 out["status"], "", len(out["events"]), ev))
    return rows, refs


# --- the differentiator's clock ----------------------------------------------------------------

DIFF_CLOCKS = (1e-3, 5e-4)
DIFF_RTOLS = (1e-6, 1e-8, 1e-10)


def differentiator() -> list[dict]:
    """The friction mass as shipped (state-gain observer, k_dot from the sliding-mode
    differentiator): dopri5 ends a step at every update of the differentiator, so dt stays a
    parameter of the loop.  Each run against dopri5 at rtol 1e-10 with the same dt."""
    loop, _ = config.from_dict(config.read(FRICTION))
    t_final = T_FINAL["friction"]
    runs = {}
    for clock in DIFF_CLOCKS:
        for rtol in DIFF_RTOLS:
            runs[clock, rtol] = simulate(loop, t_final=t_final, dt=clock, record_dt=RECORD_DT, method="dopri5",
                                         rtol=rtol, atol=rtol * ATOL_PER_RTOL)
        runs[clock, "rk4"] = simulate(loop, t_final=t_final, dt=clock, record_dt=RECORD_DT)
    out = []
    for (clock, setting), r in runs.items():
        best = runs[clock, DIFF_RTOLS[-1]]["x1"]
        other = runs[DIFF_CLOCKS[1] if clock == DIFF_CLOCKS[0] else DIFF_CLOCKS[0], setting]["x1"]
        st = r.stats or {}
        out.append({"dt": clock, "solver": "rk4" if setting == "rk4" else "dopri5+events",
                    "rtol": "" if setting == "rk4" else setting, "status": r.status.value,
                    "n_steps": st.get("n_steps", round(t_final / clock)), "n_rhs": st.get("n_rhs", 4 * round(t_final / clock) + 1),
                    "switch_events": r.switch_events,
                    "diff_x1_to_rtol_1e-10_same_dt": float(np.max(np.abs(r["x1"] - best))),
                    "diff_x1_to_other_dt": float(np.max(np.abs(r["x1"] - other)))})
    return out


# --- orders ---------------------------------------------------------------------------------


def _slope(x, y) -> tuple[float, float]:
    """The least-squares slope of log y against log x, and the largest distance of a point from
    that line, in decades of y."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y) & (y > 0)
    if keep.sum() < 3:
        return math.nan, math.nan
    lx, ly = np.log10(x[keep]), np.log10(y[keep])
    p = np.polyfit(lx, ly, 1)
    return float(p[0]), float(np.max(np.abs(ly - np.polyval(p, lx))))


def orders(rows: list[dict]) -> list[dict]:
    out = []
    keys = dict.fromkeys((r["system"], r["observer"], r["solver"]) for r in rows)
    for system, observer, solver in keys:
        sel = [r for r in rows if (r["system"], r["observer"], r["solver"]) == (system, observer, solver)]
        err = np.array([r["error"] for r in sel], dtype=float)
        setting = np.array([r["setting"] for r in sel], dtype=float)
        work = np.array([r["n_rhs_steps"] for r in sel], dtype=float)
        base = {"system": system, "observer": observer, "solver": solver, "n_points": int(np.isfinite(err).sum()),
                "error_min": float(np.nanmin(err)) if np.isfinite(err).any() else math.nan,
                "error_max": float(np.nanmax(err)) if np.isfinite(err).any() else math.nan}
        against = [("dt", setting)] if solver == "rk4" else [("n_rhs_steps", work), ("rtol", setting)]
        for name, x in against:
            order, scatter = _slope(x, err)
            out.append({**base, "against": name, "order": order, "scatter_decades": scatter})
    return out


# --- output ---------------------------------------------------------------------------------


def _write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def figure(rows: list[dict], refs: list[dict], system: str, path: Path) -> None:
    """Error against work and against wall time, log-log, one line per solver family."""
    observer = FIGURE_OBSERVER[system]
    ref = next(f for f in refs if (f["system"], f["observer"]) == (system, observer))
    what = {"example-2": f"Example 2 (dead zone (46), {ref['n_events']} events)",
            "friction": f"friction mass (Coulomb friction, {ref['sliding_segments']} sliding segments)"}[system]
    unit = {"example-2": "rad", "friction": "m"}[system]
    fig = Figure(figsize=(11, 5.4), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for solver in SOLVERS:
        sel = [r for r in rows if r["system"] == system and r["observer"] == observer and r["solver"] == solver
               and np.isfinite(r["error"]) and r["error"] > 0]
        if not sel:
            continue
        colour, marker, ls = STYLES[solver]
        label = LABELS[solver]
        if solver == "dopri5" and len(sel) < len(RTOLS):
            label += f" (rtol >= {min(r['setting'] for r in sel):g}: the steps shrink where the mass sticks"
            stopped = [r["setting"] for r in rows if r["system"] == system and r["observer"] == observer
                       and r["solver"] == solver and r["status"] == "step-too-small"]
            if stopped:
                label += f"; at {min(stopped):g} the run stops after {adaptive.MAX_STEPS:,} steps"
            label += ")"
        for ax, key in zip(axes, ("n_rhs_steps", "seconds")):
            ax.loglog([r[key] for r in sel], [r["error"] for r in sel], color=colour, marker=marker, ls=ls, ms=5,
                      label=label)
    axes[0].set(xlabel="right-hand-side evaluations that advance the solution", ylabel=rf"max $|x_1 - x_{{1,\mathrm{{ref}}}}|$ "
                rf"on the 0.01 s grid ({unit})", title="error against work")
    axes[1].set(xlabel="wall time of the run, best of 3 (s)", title="error against time")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=8)
    fig.suptitle(f"Work against precision: {what}, {observer} observer, {T_FINAL[system]:g} s\n"
                 f"rk4 at dt = 5e-3 ... 3.1e-4 s; dopri5 and scipy at rtol = 1e-4 ... 1e-10, atol = rtol/100 "
                 f"(each line runs from its largest dt or rtol, top left, to its smallest)", fontsize=10)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="folder for the tables (and the figures unless --figures)")
    parser.add_argument("--figures", type=Path, default=None, help="folder for the figures (default: OUT)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    figures = args.figures or args.out
    figures.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    rows, refs = [], []
    for system in T_FINAL:
        r, f = study_system(system)
        rows += r
        refs += f
    print("friction, state-gain with the differentiator ...", file=sys.stderr, flush=True)
    diff = differentiator()
    order = orders(rows)
    _write_csv(args.out / "differentiator.csv", diff)
    _write_csv(args.out / "work_precision.csv", rows)
    _write_csv(args.out / "orders.csv", order)
    _write_csv(args.out / "reference.csv", refs)
    for system, name in (("example-2", "example2"), ("friction", "friction")):
        figure(rows, refs, system, figures / f"work_precision_{name}.png")

    for f in refs:
        print(f"reference {f['system']}, {f['observer']}: {f['status']}, {f['n_steps']} steps, {f['n_events']} events "
              f"({f['sliding_segments']} sliding); scipy DOP853 at 1e-13: {f['dop853_status']}, "
              f"max |dx1| = {f['max_diff_x1']:.2g}, max |ds| = {f['max_diff_state']:.2g}, "
              f"event times within {f['max_diff_event_t']:.2g} s")
    print("observed orders (slope of log error against log dt for rk4, against log n_rhs otherwise):")
    for system in T_FINAL:
        for observer in OBSERVERS[system]:
            parts = [f"{o['solver']} {o['order']:+.2f}" for o in order
                     if o["system"] == system and o["observer"] == observer and o["against"] in ("dt", "n_rhs_steps")]
            print(f"  {system}, {observer}: " + ", ".join(parts))
    for r in rows:
        if r["status"] != "ok":
            print(f"{r['system']}, {r['observer']}, {r['solver']} at {r['setting']:g}: {r['status']} at t = "
                  f"{r['t_end']:.4g} s after {r['n_steps']} accepted steps, {r['n_rhs']} evaluations")
    print("sliding exits against entries (the largest distance from the reference's times, s):")
    for solver in ("dopri5+events", *(f"scipy-{m}" for m in SCIPY_METHODS)):
        for observer in OBSERVERS["friction"]:
            sel = [r for r in rows if (r["system"], r["observer"], r["solver"]) == ("friction", observer, solver)
                   and r["dt_sliding-exit"] not in ("", None) and np.isfinite(r["dt_sliding-exit"])]
            if sel:
                parts = [f"{r['setting']:g}: {r['dt_sliding-exit']:.2g} / {r['dt_sliding-entry']:.2g}" for r in sel]
                print(f"  {solver}, {observer}: " + ", ".join(parts))
    for d in diff:
        if d["solver"] == "rk4" or d["rtol"] == DIFF_RTOLS[-1]:
            print(f"friction with the differentiator, dt = {d['dt']:g}, {d['solver']}: {d['n_steps']} steps, "
                  f"{d['switch_events']} switches, max |dx1| to dopri5 at 1e-10 with the same dt "
                  f"{d['diff_x1_to_rtol_1e-10_same_dt']:.2g}, to the other dt {d['diff_x1_to_other_dt']:.2g}")
    print(f"wrote {args.out / 'work_precision.csv'}, orders.csv, reference.csv, differentiator.csv and figures into {figures} "
          f"in {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
