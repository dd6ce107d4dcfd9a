"""The findings of the shipped studies, from their tables (docs/studies.md quotes this output).

    for s in amplitude remark7_set_invariance remark7_state_gain jumps montecarlo; do
        fuzzydob study studies/$s.toml --out studies-out/$s
    done
    python studies/findings.py studies-out
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

OBSERVERS = ["state-gain", "set-invariance", "constant-gain", "none"]


def _table(root: Path, name: str) -> pd.DataFrame | None:
    path = root / name / "runs.parquet"
    if not path.exists():
        print(f"({name}: no table at {path}; run its study first)\n")
        return None
    return pd.read_parquet(path)


def amplitude(df: pd.DataFrame) -> None:
    print("## (a) amplitude: rms e1 over the last 10 s (a * marks a run that did not complete)")
    rms = df.pivot(index="reference.parameters.A", columns="observer", values="rms_e1_last10s")[OBSERVERS]
    ok = df.pivot(index="reference.parameters.A", columns="observer", values="status")[OBSERVERS] == "ok"
    cells = rms.map(lambda v: f"{v:.4f}") + ok.map(lambda v: "" if v else "*")
    print(cells.to_string(), "\n")
    gain = rms["constant-gain"] / rms["state-gain"]
    print("constant-gain / state-gain rms ratio:", ", ".join(f"A={a:g}: {g:.2f}" for a, g in gain.items()), "\n")


def remark7(df: pd.DataFrame, gain_key: str) -> None:
    ok = df[df["status"] == "ok"]
    X = np.column_stack([np.ones(len(ok)), np.log(ok["controller.c1"]), np.log(ok[gain_key])])
    coef, *_ = np.linalg.lstsq(X, np.log(ok["rms_e1_last10s"]), rcond=None)
    resid = np.log(ok["rms_e1_last10s"]) - X @ coef
    print(f"## (b) Remark 7, {gain_key}: log rms = {coef[0]:.2f} {coef[1]:+.2f} log c1 {coef[2]:+.2f} log {gain_key.split('.')[-1]}"
          f" (fit over {len(ok)} of {len(df)} runs, rms residual {np.sqrt(np.mean(resid**2)):.2f} in log)")
    worst = df[df["status"] != "ok"]
    if len(worst):
        print("   did not complete:", "; ".join(f"c1={r['controller.c1']:.3g}, {gain_key}={r[gain_key]:.3g}: {r['status']}"
                                              for _, r in worst.iterrows()))
    print()


def jumps(df: pd.DataFrame) -> None:
    print("## (c) jumps crossed: runs that track, of those at each m (switch events: median)")
    keys = ["disturbance.parameters.m", "observer"]
    g = df.groupby(keys).agg(track=("tracking", "sum"), runs=("tracking", "size"), switches=("switch_events", "median"),
                             rms=("rms_e1_last10s", "median"))
    g["tracks"] = g["track"].astype(int).astype(str) + "/" + g["runs"].astype(str)
    print(g[["tracks", "switches", "rms"]].unstack("observer").swaplevel(axis=1)[OBSERVERS].to_string(), "\n")


def montecarlo(df: pd.DataFrame) -> None:
    print("## (d) Monte Carlo: quantiles per observer (5%, median, 95%) and runs that track")
    for metric in ("rms_e1_last10s", "max_abs_u"):
        q = df.groupby("observer")[metric].quantile([0.05, 0.5, 0.95]).unstack()
        print(metric)
        print(q.loc[OBSERVERS].to_string(float_format=lambda v: f"{v:.4g}"))
    t = df.groupby("observer").agg(track=("tracking", "mean"), completed=("status", lambda s: (s == "ok").mean()))
    print((100 * t.loc[OBSERVERS]).round(1).astype(str).add(" %").to_string(), "\n")
    paired = df.pivot(index=[c for c in df.columns if c.startswith(("initial.", "measurement."))] + ["seed"],
                      columns="observer", values="rms_e1_last10s")
    better = (paired["state-gain"] < paired["set-invariance"]).mean()
    print(f"on the same draw, the state-gain observer's rms is below the set-invariance observer's in {100 * better:.1f} % of draws\n")


def main(root: str) -> None:
    root = Path(root)
    for name, show in (("amplitude", amplitude), ("remark7_set_invariance", lambda d: remark7(d, "observer.c2")),
                       ("remark7_state_gain", lambda d: remark7(d, "observer.k0")), ("jumps", jumps),
                       ("montecarlo", montecarlo)):
        df = _table(root, name)
        if df is not None:
            show(df)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "studies-out")
