"""Numbers quoted in docs/reproduction.md beyond the metrics table of ``fuzzydob reproduce``.

Run:  python docs/extra_checks.py        (about a minute; prints Markdown tables)
"""

from __future__ import annotations

import numpy as np

import fuzzydob
from fuzzydob import ConstantGainObserver, metrics, paper_example, simulate

OBSERVERS = ("state-gain", "set-invariance", "constant-gain")


def step_size_sensitivity() -> None:
    print("### Step size: dt = 1e-3 against dt = 1e-4 (RK4)\n")
    print("| example | observer | rms e1 (dt=1e-3) | rms e1 (dt=1e-4) | max |x1 difference| over the run |")
    print("|---|---|---|---|---|")
    for ex in (1, 2):
        for obs in OBSERVERS:
            loop = paper_example(ex, obs)
            a = simulate(loop, 30.0, 1e-3)
            b = simulate(loop, 30.0, 1e-4)
            diff = np.max(np.abs(a["x1"] - b["x1"]))
            print(f"| {ex} | {obs} | {metrics(a)['rms_e1_last10s']:.5f} | {metrics(b)['rms_e1_last10s']:.5f} | {diff:.1e} |")
    print()


def rule_bases() -> None:
    print("### Rule base: five diagonal rules against the full grid (5^n rules)\n")
    print("| example | observer | rms e1 diagonal | rms e1 grid | max ||W_hat|| diagonal | max ||W_hat|| grid |")
    print("|---|---|---|---|---|---|")
    for ex in (1, 2):
        for obs in OBSERVERS:
            d = simulate(paper_example(ex, obs, "diagonal"), 30.0)
            g = simulate(paper_example(ex, obs, "grid"), 30.0)
            print(f"| {ex} | {obs} | {metrics(d)['rms_e1_last10s']:.5f} | {metrics(g)['rms_e1_last10s']:.5f} | "
                  f"{d['w_norm'].max():.3f} | {g['w_norm'].max():.3f} |")
    print()


def regimes() -> None:
    print("### Regimes of the disturbance\n")
    for ex, name in ((1, "g_x1"), (2, "mu")):
        r = simulate(paper_example(ex, "set-invariance"), 30.0)
        eta = r[name]
        print(f"- Example {ex}: {name} ranges over [{eta.min():.3f}, {eta.max():.3f}]; "
              f"{r.switch_events} regime switches in 30 s; final D_hat - D = {metrics(r)['final_D_error']:.3f}")
    print()


def matched_baseline() -> None:
    print("### Constant-gain baseline with the initial estimate of (29)\n")
    for ex in (1, 2):
        base = paper_example(ex, "set-invariance")
        s0 = base.initial_state()
        e_f0 = base.evaluate(0.0, s0)[1]["e_f"]
        c2 = base.observer.c2
        z0 = base.observer.zeta_hat0 + c2 * e_f0 - c2 * s0[base.n - 1]
        twin = fuzzydob.ClosedLoop(**{**base.__dict__, "observer": ConstantGainObserver(L=c2, z0=z0)})
        a, b = simulate(base, 30.0), simulate(twin, 30.0)
        paper_baseline = simulate(paper_example(ex, "constant-gain"), 30.0)
        print(f"- Example {ex}: max |x1 difference| = {np.max(np.abs(a['x1'] - b['x1'])):.1e} with matched initial "
              f"estimates (z(0) = {z0:.4f}); with the paper's z(0) = 10 it is "
              f"{np.max(np.abs(a['x1'] - paper_baseline['x1'])):.3f}, and after t = 10 s "
              f"{np.max(np.abs((a['x1'] - paper_baseline['x1'])[a.t >= 10])):.1e}")
    print()


def peaks() -> None:
    print("### Example 1: peak output in the first 5 s\n")
    for obs in OBSERVERS:
        r = simulate(paper_example(1, obs), 30.0)
        print(f"- {obs}: {r['y'][r.t < 5].max():.3f}")
    print()


def differentiator() -> None:
    from fuzzydob import LevantDifferentiator

    print("### The sliding-mode differentiator on known signals (L = 1, after t = 5 s)\n")
    print("| h | method | max error / (L h) | total variation of the error, t >= 5 |")
    print("|---|---|---|---|")
    for h in (0.01, 0.001):
        t = np.arange(0.0, 20.0 + h / 2, h)
        for method in ("explicit", "implicit"):
            err = LevantDifferentiator(L=1.0, method=method).run(np.sin(t), h)[:, 1] - np.cos(t)
            late = err[t >= 5]
            print(f"| {h:g} | {method} | {np.max(np.abs(late)) / h:.2f} | {np.sum(np.abs(np.diff(late))):.3g} |")
    print("\n### The differentiator in the paper's examples (L = 10)\n")
    for ex in (1, 2):
        exact = simulate(paper_example(ex, "state-gain"), 30.0, record_dt=1e-3)
        est = simulate(paper_example(ex, "state-gain", kdot="levant"), 30.0)
        loop = est.loop
        X = np.column_stack([exact[f"x{i + 1}"] for i in range(loop.n)])
        k_dot = np.array([loop.disturbance.phi_dot(x) for x in X])
        smooth = np.abs(np.diff(k_dot)) < 0.05  # away from the jumps of k_dot (Example 2's kinks)
        k_ddot = np.abs(np.diff(k_dot) / 1e-3)[smooth]
        Xe = np.column_stack([est[f"x{i + 1}"] for i in range(loop.n)])
        err = np.abs(est["k_dot"] - np.array([loop.disturbance.phi_dot(x) for x in Xe]))[est.t >= 2.0]
        print(f"- Example {ex}: max |phi''| away from jumps {k_ddot.max():.2f}; k_dot error after 2 s: "
              f"max {err.max():.2g}, median {np.median(err):.2g}; rms e1 exact "
              f"{metrics(simulate(paper_example(ex, 'state-gain'), 30.0))['rms_e1_last10s']:.5f}, "
              f"estimated {metrics(est)['rms_e1_last10s']:.5f}")
    print()


def design_parameters() -> None:
    print("### Remark 7: larger gains, smaller residual (Example 1, set-invariance observer)\n")
    print("| c1 | c2 | rms e1 (last 10 s) | max |u| |")
    print("|---|---|---|---|")
    base = paper_example(1, "set-invariance")
    for c1, c2 in ((3.5, 5.5), (7.0, 5.5), (14.0, 5.5), (3.5, 11.0), (3.5, 22.0), (14.0, 22.0)):
        loop = fuzzydob.ClosedLoop(**{**base.__dict__,
                                      "controller": fuzzydob.AdaptiveFuzzyController(c1=c1, gamma=1.5, Gamma=1.5),
                                      "observer": fuzzydob.SetInvarianceObserver(c2=c2)})
        m = metrics(simulate(loop, 30.0))
        print(f"| {c1:g} | {c2:g} | {m['rms_e1_last10s']:.5f} | {m['max_abs_u']:.2f} |")
    print()


def shipped_files() -> None:
    print("### The shipped experiment files against the built-in paper_example (30 s)\n")
    print("| example | largest difference of any recorded value (branch aside) |")
    print("|---|---|")
    for ex in (1, 2):
        a = simulate(paper_example(ex), 30.0)
        b = simulate(fuzzydob.config.load(fuzzydob.paper.experiment_file(ex))[0], 30.0)
        keep = [i for i, name in enumerate(a.names) if name != "branch"]
        print(f"| {ex} | {np.max(np.abs(a.data[:, keep] - b.data[:, keep])):.2g} |")
    print()


if __name__ == "__main__":
    shipped_files()
    peaks()
    differentiator()
    design_parameters()
    regimes()
    matched_baseline()
    step_size_sensitivity()
    rule_bases()
