"""Example 1 behind a saturating or a dead-zone actuator, with and without the remedies: what
``fuzzydob actuators`` runs and writes (``docs/actuators.md``).

The saturation cases sweep ``u_max`` below the nominal peak ``|u| = 10.6`` of Example 1, each
with no remedy, the auxiliary (anti-windup) system, the projection of ``W_hat`` in (9) and both.
The dead-zone cases run a dead zone without and with the controller's dead-zone inverse.  Every
case is one run of ``fuzzydob.paper_example(1)`` (30 s, rk4 at ``dt = 1e-3``), written as an
experiment file that reruns it exactly (``cases/NAME.toml``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np

from ..io import config
from ..metrics import metrics
from ..paper import paper_example
from ..simulate import Settings, run
from ..system.actuator import Actuator

#: The saturation levels swept (``quick``: the two that tell the story).
U_MAX = (2.5, 3.0, 3.5, 3.75, 4.0, 6.0, 8.0)
U_MAX_QUICK = (3.0, 4.0)
#: The remedies of saturation, as the controller's fields.
W_MAX = 0.5
REMEDIES = {"none": {}, "anti-windup": {"anti_windup": True}, "projection": {"W_max": W_MAX},
            "anti-windup + projection": {"anti_windup": True, "W_max": W_MAX}}
REMEDIES_QUICK = ("none", "anti-windup")
#: The dead zone of the dead-zone cases.
DEAD_ZONE = Actuator(dead_zone=(-0.5, 0.7), m_left=0.9, m_right=1.2)

COLUMNS = ("case", "actuator", "remedy", "u_max", "status", "t_end", "tracking", "rms_e1_last10s", "max_abs_e1_last10s",
           "max_abs_u", "max_abs_u_applied", "time_saturated", "max_w_norm")


def cases(quick: bool = False) -> list[tuple[str, str, str, float | None, object]]:
    """``(name, actuator, remedy, u_max, loop)`` of every case, the loop without an actuator first."""
    base = paper_example(1)
    out = [("nominal", "none", "none", None, base)]
    for u_max in U_MAX_QUICK if quick else U_MAX:
        for remedy in REMEDIES_QUICK if quick else REMEDIES:
            loop = dataclasses.replace(base, actuator=Actuator(u_max=u_max),
                                       controller=dataclasses.replace(base.controller, **REMEDIES[remedy]))
            out.append((f"saturation-{u_max:g}-{remedy.replace(' + ', '-')}", "saturation", remedy, u_max, loop))
    for remedy, fields in (("none", {}), ("dead-zone inverse", {"dead_zone_inverse": True})):
        loop = dataclasses.replace(base, actuator=DEAD_ZONE, controller=dataclasses.replace(base.controller, **fields))
        out.append((f"dead-zone-{remedy.replace(' ', '-')}", "dead zone", remedy, None, loop))
    return out


def write(folder: Path, quick: bool = False, say: Callable[[str], None] = lambda message: None) -> list[dict]:
    """Run every case, then write ``actuators.csv``, ``actuators.md``, ``actuators.png``/``.pdf``
    and ``cases/*.toml`` into ``folder``; returns the rows."""
    import pandas as pd

    settings = Settings(t_final=30.0)
    folder = Path(folder)
    (folder / "cases").mkdir(parents=True, exist_ok=True)
    rows, results = [], {}
    todo = cases(quick)
    for i, (name, kind, remedy, u_max, loop) in enumerate(todo):
        say(f"actuators: case {i + 1} of {len(todo)}, {name} ...")
        result = run(loop, settings)
        m = metrics(result)
        results[name] = result
        rows.append({"case": name, "actuator": kind, "remedy": remedy, "u_max": np.nan if u_max is None else u_max,
                     "status": m["status"], "t_end": m["t_end"], "tracking": m["tracking"], "rms_e1_last10s": m["rms_e1_last10s"],
                     "max_abs_e1_last10s": m["max_abs_e1_last10s"], "max_abs_u": m["max_abs_u"],
                     "max_abs_u_applied": m.get("max_abs_u_applied", m["max_abs_u"]),
                     "time_saturated": m.get("time_saturated", 0.0), "max_w_norm": float(np.max(result["w_norm"]))})
        config.dump(folder / "cases" / f"{name}.toml", loop, settings, {"case": name})
    table = pd.DataFrame.from_records(rows, columns=COLUMNS)
    table.to_csv(folder / "actuators.csv", index=False)
    (folder / "actuators.md").write_text(markdown(table))
    from ..report.plotting import save

    save(figure(table, results), folder / "actuators")
    return rows


def verdict(table) -> list[str]:
    """What the table shows, in sentences measured from it."""
    sat = table[table["actuator"] == "saturation"]
    lines = []
    for remedy, group in sat.groupby("remedy", sort=False):
        tracks = group.loc[group["tracking"].astype(bool), "u_max"]
        lost = group.loc[~group["tracking"].astype(bool), "u_max"]
        if len(tracks) and len(lost):
            lines.append(f"- saturation, {remedy}: tracks for u_max >= {tracks.min():g}, loses tracking for "
                         f"u_max <= {lost.max():g}.")
        elif len(tracks):
            lines.append(f"- saturation, {remedy}: tracks at every u_max swept (down to {tracks.min():g}).")
        else:
            lines.append(f"- saturation, {remedy}: loses tracking at every u_max swept (up to {lost.max():g}).")
    dz = table[table["actuator"] == "dead zone"].set_index("remedy")
    if {"none", "dead-zone inverse"} <= set(dz.index):
        lines.append(f"- dead zone: rms e1 {dz.loc['none', 'rms_e1_last10s']:.3g} without the inverse "
                     f"({_outcome(dz.loc['none'])}), {dz.loc['dead-zone inverse', 'rms_e1_last10s']:.3g} with it "
                     f"({_outcome(dz.loc['dead-zone inverse'])}).")
    return lines


def _outcome(row) -> str:
    """``tracking yes``/``no``, or how the run stopped."""
    if row["status"] != "ok":
        return f"{row['status']} at t = {row['t_end']:.3g} s"
    return f"tracking {'yes' if row['tracking'] else 'no'}"


def markdown(table) -> str:
    head = ("| case | u_max | status | tracking | rms e1 (last 10 s) | max abs u | max abs u applied | time saturated [s] "
            "| max norm W_hat |\n|---|---|---|---|---|---|---|---|---|\n")
    body = "".join(
        f"| {r.case} | {'' if np.isnan(r.u_max) else f'{r.u_max:g}'} | {r.status} | {'yes' if r.tracking else 'no'} "
        f"| {r.rms_e1_last10s:.4g} | {r.max_abs_u:.4g} | {r.max_abs_u_applied:.4g} | {r.time_saturated:.4g} "
        f"| {r.max_w_norm:.4g} |\n" for r in table.itertuples())
    return ("# Example 1 behind an actuator\n\n" + "\n".join(verdict(table)) + "\n\n" + head + body)


def figure(table, results: dict):
    """rms e1 against u_max for each remedy; y and y_d of the runs at the smallest and the largest
    u_max without a remedy; e1 with the dead zone, without and with the inverse."""
    import matplotlib
    import matplotlib.pyplot as plt

    from ..report.plotting import STYLE

    with matplotlib.rc_context(STYLE):
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), layout="constrained")
        ax = axes[0]
        sat = table[table["actuator"] == "saturation"]
        for (remedy, group), marker in zip(sat.groupby("remedy", sort=False), "osD^"):
            ax.semilogy(group["u_max"], group["rms_e1_last10s"], marker=marker, ms=4, lw=1.0, label=remedy)
        nominal = table.loc[table["case"] == "nominal", "rms_e1_last10s"].iloc[0]
        ax.axhline(nominal, color="0.3", ls="--", lw=0.8, label="no actuator")
        spread = sat.groupby("u_max")["rms_e1_last10s"].agg(lambda v: float(np.max(v) / np.min(v) - 1.0))
        if sat["remedy"].nunique() > 1 and float(spread.max()) < 0.01:
            ax.text(0.03, 0.03, "the remedies' curves coincide (within 1%)", transform=ax.transAxes, fontsize=8)
        ax.set_xlabel(r"saturation level $u_{\max}$")
        ax.set_ylabel("rms $e_1$ (last 10 s)")
        ax.set_title("(a) saturation: tracking against the limit")
        ax.legend(loc="best")
        ax = axes[1]
        plain = sat[sat["remedy"] == "none"].sort_values("u_max")
        for row, color in ((plain.iloc[0], "tab:red"), (plain.iloc[-1], "tab:blue")):
            r = results[row["case"]]
            ax.plot(r.t, r["x1"], color=color, lw=1.0, label=f"$y$, $u_{{\\max}}$ = {row['u_max']:g}")
        r = results["nominal"]
        ax.plot(r.t, r["y_d"], color="0.2", lw=0.8, ls=":", label="$y_d$")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("output")
        ax.set_title("(b) saturation, no remedy")
        ax.legend(loc="best")
        ax = axes[2]
        for remedy, color in (("none", "tab:red"), ("dead-zone inverse", "tab:blue")):
            name = table.loc[(table["actuator"] == "dead zone") & (table["remedy"] == remedy), "case"].iloc[0]
            r = results[name]
            stopped = "" if r.ok else f" ({r.status.value} at t = {r.t_end:.3g} s)"
            ax.plot(r.t, r["e1"], color=color, lw=1.0, label=remedy + stopped)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("$e_1$")
        b_l, b_r = DEAD_ZONE.dead_zone
        ax.set_title(f"(c) dead zone [{b_l:g}, {b_r:g}]")
        lo, hi = ax.get_ylim()
        if hi > 3.0 or lo < -3.0:  # a run that leaves: the panel keeps the one that tracks readable
            ax.set_ylim(max(lo, -3.0), min(hi, 3.0))
            ax.text(0.03, 0.03, "the run without the inverse leaves the panel", transform=ax.transAxes, fontsize=8)
        ax.legend(loc="best")
        fig.suptitle("Example 1 behind an actuator")
    return fig
