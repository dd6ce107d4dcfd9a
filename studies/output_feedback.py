"""Output feedback (a high-gain state observer) and the extended state observer: the numbers and
figures of docs/output-feedback.md.

    python studies/output_feedback.py OUT

writes ``OUT/output_feedback.json`` (every number the page quotes) and three figures,
``OUT/output_feedback_*.png``, and prints a summary.  About a minute on two cores: each run is a
compiled simulation at a step well below epsilon, run on threads (the solver releases the GIL).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

import fuzzydob
from fuzzydob import HighGainObserver, Measurement, metrics, saturation_levels, simulate

T_FINAL = 30.0
EPSILONS = (0.02, 0.01, 0.005, 0.0025, 0.00125)
#: Example 1 also from where the peaking drives it into divergence to where it tracks as with state feedback
EX1_EPSILONS = (0.04, *EPSILONS, 0.000625)
NOISE_EPSILONS = tuple(float(v) for v in np.geomspace(0.0005, 0.04, 12))
NOISE_STDS = (1e-3, 1e-2)  # on y = theta (rad)
SAMPLE_TIME = 1e-3  # y sampled (and held) at 1 kHz
ORDER_EPSILONS = (0.004, 0.002, 0.001)


def _dt(eps: float) -> float:
    """A step well below epsilon, dividing 0.1 ms: dt |lambda| <= 0.05 for the binomial gains
    (eigenvalues at -1/eps)."""
    return 1e-4 / math.ceil(20 * 1e-4 / eps)  # also divides the 1 ms sample time


def _run(loop, eps=None, t_final=T_FINAL, record_dt=0.01, **observer):
    if eps is not None:
        loop = dataclasses.replace(loop, state_observer=HighGainObserver(epsilon=eps, **observer))
    return simulate(loop, t_final=t_final, dt=_dt(eps or 1.0), record_dt=record_dt)


def _error(r) -> np.ndarray:
    return np.stack([r[f"x{i + 1}"] - r[f"x{i + 1}_hat"] for i in range(r.loop.n)], axis=1)


def separation(pool) -> dict:
    """rms e1 over the last 10 s against epsilon, beside the state-feedback run (x_hat(0) = 0, saturated);
    for Example 1 also where each run ended, its step and its tracking verdict."""
    out = {}
    for ex in (1, 2):
        loop = fuzzydob.paper_example(ex, "state-gain")
        sf = _run(loop)
        levels = saturation_levels(sf)
        epsilons = EX1_EPSILONS if ex == 1 else EPSILONS
        runs = list(pool.map(lambda eps: _run(loop, eps, saturation=levels), epsilons))
        out[ex] = {
            "state_feedback_rms": metrics(sf)["rms_e1_last10s"],
            "levels": levels,
            "epsilon": list(epsilons),
            "dt": [_dt(eps) for eps in epsilons],
            "rms": [metrics(r)["rms_e1_last10s"] for r in runs],
            "status": [r.status.value for r in runs],
            "t_end": [r.t_end for r in runs],
            "tracking": [metrics(r)["tracking"] for r in runs],
            "max_e1_gap": [float(np.max(np.abs(r["e1"] - sf["e1"]))) if r.ok else None for r in runs],
        }
    return out


def peaking() -> dict:
    """Example 2 at eps = 0.005 from x_hat(0) = 0, with and without the saturation."""
    loop = fuzzydob.paper_example(2, "state-gain")
    sf = _run(loop, t_final=5.0, record_dt=1e-3)
    levels = saturation_levels(sf)
    free = _run(loop, 0.005, t_final=5.0, record_dt=1e-3)
    held = _run(loop, 0.005, t_final=5.0, record_dt=1e-3, saturation=levels)
    return {"levels": levels, "runs": {"state feedback": sf, "no saturation": free, "saturated": held},
            "numbers": {name: {"max_abs_u": float(np.max(np.abs(r["u"]))),
                               "max_abs_x_hat_error": None if name == "state feedback" else float(np.max(np.abs(_error(r))))}
                        for name, r in {"state feedback": sf, "no saturation": free, "saturated": held}.items()}}


def noise(pool) -> dict:
    """Example 2 with y sampled at 1 kHz with noise: too small an epsilon amplifies it."""
    loop = fuzzydob.paper_example(2, "state-gain")
    levels = saturation_levels(_run(loop))

    def one(job):
        eps, std = job
        noisy = dataclasses.replace(loop, measurement=Measurement(sample_time=SAMPLE_TIME, noise_std=std, seed=7))
        return metrics(_run(noisy, eps, saturation=levels, x_hat0=loop.x0))["rms_e1_last10s"]

    out = {"sample_time": SAMPLE_TIME, "epsilon": list(NOISE_EPSILONS), "by_noise_std": {}}
    for std in NOISE_STDS:
        rms = list(pool.map(one, [(eps, std) for eps in NOISE_EPSILONS]))
        best = int(np.argmin(rms))
        out["by_noise_std"][f"{std:g}"] = {"rms": rms, "best_epsilon": NOISE_EPSILONS[best], "best_rms": rms[best]}
    return out


def orders(pool) -> dict:
    """Example 1 (n = 3), f and d unknown to the observer: x_i - x_hat_i of order eps^(n+1-i)."""
    loop = fuzzydob.paper_example(1, "state-gain")
    runs = list(pool.map(lambda eps: _run(loop, eps, t_final=8.0, x_hat0=loop.x0), ORDER_EPSILONS))
    peaks = [np.abs(_error(r)[r.t >= 4.0]).max(axis=0) for r in runs]
    measured = [np.log2(peaks[k] / peaks[k + 1]).tolist() for k in range(len(runs) - 1)]
    return {"epsilon": list(ORDER_EPSILONS), "max_error_after_4s": [p.tolist() for p in peaks], "orders": measured,
            "expected": [3, 2, 1]}


def eso_comparison(pool) -> dict:
    """The extended state observer (omega_o = 4 c1, from y alone or for F alone) against the
    paper's observers, on both examples and on Example 1 with its jump crossed (g(x1, 0) = 0.3,
    below the threshold 0.5), at the paper's step."""
    cases = {
        "Example 1": fuzzydob.paper_example(1),
        "Example 2": fuzzydob.paper_example(2),
        "Example 1, jump crossed": dataclasses.replace(
            fuzzydob.paper_example(1), disturbance=dataclasses.replace(fuzzydob.example1_disturbance(), eta0=0.3)),
    }
    observers = {name: (lambda ex, name=name: fuzzydob.paper.observer_for(ex, name))
                 for name in ("state-gain", "set-invariance", "constant-gain", "none", "eso")}
    observers["eso, measured state"] = lambda ex: dataclasses.replace(fuzzydob.paper.observer_for(ex, "eso"), states="measured")

    def one(job):
        case, name = job
        loop = cases[case]
        r = simulate(dataclasses.replace(loop, observer=observers[name](2 if case == "Example 2" else 1)), t_final=T_FINAL)
        m = metrics(r)
        return {"case": case, "observer": name, "status": r.status.value, "rms_e1_last10s": m["rms_e1_last10s"],
                "max_abs_u": m["max_abs_u"], "switch_events": m["switch_events"]}

    return {"rows": list(pool.map(one, [(c, o) for c in cases for o in observers]))}


def _figures(out: Path, sep: dict, peak: dict, noisy: dict) -> list[Path]:
    paths = []
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    for ax, ex in zip(fig.subplots(1, 2), (1, 2)):
        s = {k: v for k, v in sep[ex].items()}
        shown = [i for i, e in enumerate(s["epsilon"]) if e in EPSILONS]  # the common range of both examples
        s["epsilon"], s["rms"] = [s["epsilon"][i] for i in shown], [s["rms"][i] for i in shown]
        ax.loglog(s["epsilon"], s["rms"], "o-", label="output feedback (high-gain observer)")
        ax.axhline(s["state_feedback_rms"], color="k", ls="--", label="state feedback")
        ax.set(xlabel=r"$\varepsilon$", ylabel=r"rms $e_1$, last 10 s", title=f"Example {ex}, state-gain observer")
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticks(s["epsilon"], [f"{e:g}" for e in s["epsilon"]])
        ax.legend(fontsize=8)
    paths.append(out / "output_feedback_separation.png")
    fig.savefig(paths[-1], dpi=120)

    fig = Figure(figsize=(9, 3.6), layout="constrained")
    a, b = fig.subplots(1, 2)
    colours = {"state feedback": "k", "no saturation": "tab:red", "saturated": "tab:blue"}
    for name, r in peak["runs"].items():
        keep = r.t <= 0.3
        a.plot(r.t[keep], r["u"][keep], color=colours[name], ls="--" if name == "state feedback" else "-", label=name)
        if name == "state feedback":
            b.plot(r.t[keep], r["x2"][keep], "k--", label=r"$x_2$, state feedback")
        else:
            b.plot(r.t[keep], r["x2_hat"][keep], color=colours[name], label=rf"$\hat x_2$, {name}")
    a.set(xlabel="t (s)", ylabel="u (rad)", title=r"control u, $\varepsilon$ = 0.005, $\hat x(0) = 0$", yscale="symlog")
    b.set(xlabel="t (s)", ylabel="pitch rate (rad/s)", title=r"the estimate $\hat x_2$ peaks either way")
    for ax in (a, b):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    paths.append(out / "output_feedback_peaking.png")
    fig.savefig(paths[-1], dpi=120)

    fig = Figure(figsize=(5.5, 3.8), layout="constrained")
    ax = fig.subplots()
    for std, v in noisy["by_noise_std"].items():
        line, = ax.loglog(noisy["epsilon"], v["rms"], "o-", label=f"noise std {std} rad on y")
        ax.axvline(v["best_epsilon"], color=line.get_color(), ls=":", label=rf"best $\varepsilon$ = {v['best_epsilon']:.2g}")
    ax.set(xlabel=r"$\varepsilon$", ylabel=r"rms $e_1$, last 10 s", title="Example 2: y sampled at 1 kHz with noise")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(out / "output_feedback_noise.png")
    fig.savefig(paths[-1], dpi=120)
    return paths


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor() as pool:
        sep, peak, noisy, order, eso = separation(pool), peaking(), noise(pool), orders(pool), eso_comparison(pool)
    figures = _figures(out, sep, peak, noisy)
    numbers = {"separation": sep, "peaking": {"levels": peak["levels"], **peak["numbers"]}, "noise": noisy, "orders": order, "eso": eso}
    (out / "output_feedback.json").write_text(json.dumps(numbers, indent=2))

    for ex, s in sep.items():
        print(f"Example {ex}: state feedback rms e1 = {s['state_feedback_rms']:.4f}; output feedback: "
              + ", ".join(f"eps={e:g}: {v:.4f}" for e, v in zip(s["epsilon"], s["rms"])))
    s = sep[1]
    print("Example 1, saturated at 1.25 x the state-feedback peaks (eps, dt, how it ended, tracking, rms e1 last 10 s):")
    for e, dt, status, t_end, tracking, rms in zip(s["epsilon"], s["dt"], s["status"], s["t_end"], s["tracking"], s["rms"]):
        ended = "completed" if status == "ok" else f"{status} at {t_end:.3g} s"
        print(f"  {e:g}  {dt:g}  {ended}  {'yes' if tracking else 'no'}  {rms:.3g}")
    for name, v in peak["numbers"].items():
        print(f"peaking, {name}: max|u| = {v['max_abs_u']:.3g}" + ("" if v["max_abs_x_hat_error"] is None else f", max|x - x_hat| = {v['max_abs_x_hat_error']:.3g}"))
    for std, v in noisy["by_noise_std"].items():
        print(f"noise std {std}: best eps = {v['best_epsilon']:.2g} (rms {v['best_rms']:.4f}); "
              + ", ".join(f"{e:.2g}: {r:.4f}" for e, r in zip(noisy["epsilon"], v["rms"])))
    print("orders of x_i - x_hat_i as eps halves (expected 3, 2, 1):",
          "; ".join(", ".join(f"{o:.2f}" for o in row) for row in order["orders"]))
    print("ESO against the paper's observers (rms e1 last 10 s, max |u|, switch events; * did not complete):")
    for row in eso["rows"]:
        flag = "" if row["status"] == "ok" else "*"
        print(f"  {row['case']:24s} {row['observer']:20s} {row['rms_e1_last10s']:.4g}{flag}  {row['max_abs_u']:.4g}  {row['switch_events']}")
    print("figures:", ", ".join(p.name for p in figures))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
