"""The report of a tuning: ``DIR/index.html`` with the convergence, every evaluation, and the
tuned against the base's gains in every scenario."""

from __future__ import annotations

import html
import math
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..report import plotting
from ..studies import report as study_report


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _convergence(t, res, out: Path) -> str:
    conv = res.convergence
    gen = [c["generation"] for c in conv]
    fig = Figure(figsize=(10, 3.6), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    best = [c["best_objective"] for c in conv]
    ax1.plot(gen, best, "o-", color="tab:blue")
    ax1.set(xlabel="generation", ylabel=f"best feasible {t.objective}", title="Convergence")
    if all(b > 0 for b in best if not math.isnan(b)) and any(not math.isnan(b) for b in best):
        ax1.set_yscale("log")
    ax2.bar(gen, [c["feasible"] / c["candidates"] for c in conv], color="tab:green")
    ax2.set(xlabel="generation", ylabel="feasible fraction", ylim=(0, 1.05), title="Candidates meeting every constraint")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    plotting.save(fig, out / "convergence")
    return "convergence"


def figure_evaluations(t, res) -> Figure:
    """Every run's objective against each gain: a colour per scenario, hollow where the run misses
    a constraint, a cross where it did not complete; the legend below the panels, off the data."""
    df = res.history[res.history["generation"] >= 0]
    names = study_report.base_labels(t.base)
    with matplotlib.rc_context(plotting.STYLE):
        fig = Figure(figsize=(5.5 * len(t.keys), 4.6), layout="constrained")
        axes = np.atleast_1d(fig.subplots(1, len(t.keys)))
        ok = df["status"] == "ok"
        top = np.nanmax(df.loc[ok, t.objective]) if ok.any() else 1.0
        bad = ~ok
        for ax, key, g in zip(axes, t.keys, t.gains):
            for k in range(len(t.scenarios)):
                sel = (df["scenario"] == k) & ok
                meets = sel & df["meets_constraints"]
                ax.scatter(df.loc[meets, key], df.loc[meets, t.objective], s=16, color=f"C{k % 10}")
                ax.scatter(df.loc[sel & ~meets, key], df.loc[sel & ~meets, t.objective], s=16, facecolors="none",
                           edgecolors=f"C{k % 10}")
            if bad.any():
                ax.scatter(df.loc[bad, key], np.full(bad.sum(), top), marker="x", color="tab:red", s=20)
            ax.axvline(res.gains[key], color="k", lw=1, ls="--")
            label = study_report.key_label(key, names)
            ax.set(xlabel=label, ylabel=t.objective, title=f"every run against {label}")
            if g.scale == "log":
                ax.set_xscale("log")
            if ok.any() and (df.loc[ok, t.objective] > 0).all():
                ax.set_yscale("log")
            ax.grid(alpha=0.3)
        handles = [Line2D([], [], ls="none", marker="o", color=f"C{k % 10}",
                          label=", ".join(f"{a} = {b}" for a, b in scen) or "base") for k, scen in enumerate(t.scenarios)]
        handles += [Line2D([], [], ls="none", marker="o", color="0.45", label="meets every constraint"),
                    Line2D([], [], ls="none", marker="o", markerfacecolor="none", markeredgecolor="0.45", label="misses a constraint")]
        if bad.any():
            handles.append(Line2D([], [], ls="none", marker="x", color="tab:red", label="did not complete (drawn at the top)"))
        handles.append(Line2D([], [], color="k", lw=1, ls="--", label="tuned"))
        fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 3 if len(t.keys) == 1 else 4))
    return fig


def _evaluations(t, res, out: Path) -> str:
    plotting.save(figure_evaluations(t, res), out / "evaluations")
    return "evaluations"


def write(out: Path, t, res) -> None:
    out = Path(out)
    figs = [_convergence(t, res, out), _evaluations(t, res, out)]
    cmp_cols = list(res.comparison.columns)
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cmp_cols)
    body = "".join("<tr>" + "".join(
        f"<td class='{'bad' if (c == 'status' and r[c] != 'ok') or (c == 'tracking' and not r[c]) else ''}'>{html.escape(_fmt(r[c]))}</td>"
        for c in cmp_cols) + "</tr>" for _, r in res.comparison.iterrows())
    verdict = (f"{html.escape(t.objective)} = {res.objective:.4g} ({t.aggregate} over {len(t.scenarios)} scenario(s)), "
               "every constraint met" if res.feasible else
               f"<span class='bad'>no candidate met the constraints</span> (least violation {res.violation:.3g})")
    gains = ", ".join(f"{html.escape(k)} = {v:.5g}" for k, v in res.gains.items())
    constraints = ", ".join(html.escape(str(c)) for c in t.constraints) or "none but completed runs"
    images = "".join(f"<figure><img src='{f}.png' alt='{f}'><figcaption>{f} (<a href='{f}.pdf'>PDF</a>)</figcaption></figure>"
                     for f in figs)
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>fuzzydob: gain tuning</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222; }}
table {{ border-collapse: collapse; font-size: 0.85em; }} th, td {{ border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: right; }}
th {{ background: #f3f3f3; }} .bad {{ color: #b00; font-weight: bold; }} img {{ max-width: 100%; }}
</style></head><body>
<h1>Gain tuning</h1>
<p>Minimise {html.escape(t.objective)} ({html.escape(t.aggregate)} over the scenarios) subject to {constraints}
in every scenario{', and Theorem 2&#39;s c3 &gt; 0' if t.theory else ''}; differential evolution, seed {t.seed},
{res.generations} generation(s), {len(res.history)} runs.</p>
<p><b>Tuned gains:</b> {gains}: {verdict}. <a href="best.toml">best.toml</a> reruns them
(<code>fuzzydob run --config best.toml</code>).</p>
<h2>Base against tuned gains</h2>
<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>
<p>Every run: <a href="history.csv">history.csv</a>, <a href="history.parquet">history.parquet</a>;
this table: <a href="comparison.csv">comparison.csv</a>; the resolved file: <a href="tune.toml">tune.toml</a>.</p>
<h2>Figures</h2>{images}
</body></html>
"""
    (out / "index.html").write_text(page)
