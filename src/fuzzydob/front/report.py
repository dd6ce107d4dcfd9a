"""Files a person can open elsewhere: one run's folder, and the paper's reproduction.

A run folder holds ``trajectory.csv``, ``metrics.json``, ``config.toml`` and ``summary.png/.pdf``.
:func:`reproduce` runs both examples with every observer (in parallel processes), then writes
the counterparts of Figs. 2-5, ``metrics.csv``, ``metrics.md`` and ``index.html``.
"""

from __future__ import annotations

import csv
import html
import json
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable

from ..io import config
from . import plotting
from ..closed_loop import ClosedLoop
from ..metrics import metrics
from ..system.dob import OBSERVERS
from ..paper import EXAMPLES, paper_example
from .plotting import Labels
from ..result import Result
from ..simulate import Settings, run

LABELS = {
    1: Labels(eta="$g(x_1,t)$"),
    2: Labels(states=(r"pitch $\theta$", "pitch rate $q$"), units=("rad", "rad/s"), input_unit="rad", eta=r"$\mu(\theta)$"),
}

TABLE_COLUMNS = (
    "example", "observer", "status", "t_end", "rms_e1_last10s", "max_abs_e1_last10s", "iae_e1",
    "max_abs_u", "control_energy", "switch_events", "final_D_error",
)


def write_run(result: Result, out: str | Path, title: str, labels: Labels = Labels(), meta: dict | None = None) -> dict:
    """Write one run's files into ``out``; returns its metrics."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result.to_csv(out / "trajectory.csv")
    m = metrics(result)
    (out / "metrics.json").write_text(json.dumps(m, indent=2, allow_nan=True) + "\n")
    config.dump(out / "config.toml", result.loop, result.settings, meta)
    plotting.save(plotting.figure_run(result, title, labels), out / "summary")
    return m


LEVANT = "state-gain-levant"


def _case(example: int, name: str, basis: str) -> ClosedLoop:
    if name == LEVANT:
        return paper_example(example, "state-gain", basis, kdot="levant")
    return paper_example(example, name, basis)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def reproduce(out: str | Path, settings: Settings = Settings(), basis: str = "diagonal", jobs: int | None = None,
              progress: Callable[[str], None] | None = None) -> list[dict]:
    """Both paper examples with every observer: runs, figures, tables and ``index.html``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda msg: print(msg, file=sys.stderr, flush=True))
    # every observer with exact k_dot, then the state-gain observer with the differentiator
    cases = [(ex, obs) for ex in EXAMPLES for obs in OBSERVERS] + [(ex, LEVANT) for ex in EXAMPLES]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(cases)))
    results: dict[tuple[int, str], Result] = {}
    t0 = time.perf_counter()
    say(f"simulating {len(cases)} runs on {jobs} process(es) (the first run of a structure compiles it once) ...")
    if jobs == 1:
        for i, (ex, obs) in enumerate(cases, 1):
            results[ex, obs] = run(_case(ex, obs, basis), settings)
            say(f"[{i}/{len(cases)}] example {ex}, {obs}: {results[ex, obs].status.value}")
    else:
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(run, _case(ex, obs, basis), settings): (ex, obs) for ex, obs in cases}
            for i, fut in enumerate(as_completed(futures), 1):
                ex, obs = futures[fut]
                results[ex, obs] = fut.result()
                say(f"[{i}/{len(cases)}] example {ex}, {obs}: {results[ex, obs].status.value} ({time.perf_counter() - t0:.1f} s)")

    rows = []
    for i, (ex, obs) in enumerate(cases, 1):
        r = results[ex, obs]
        m = write_run(r, out / f"example{ex}" / obs, f"Example {ex}, {obs}", LABELS[ex], {"example": ex})
        rows.append({"example": ex, "observer": obs, **{k: m[k] for k in TABLE_COLUMNS[2:]}})
        say(f"[{i}/{len(cases)}] wrote example{ex}/{obs}/")

    figures = []
    by_ex = {ex: {obs: results[ex, obs] for obs in OBSERVERS} for ex in EXAMPLES}
    main = "set-invariance"  # the paper's Figs. 3-5 show the observer for unknown phi
    specs = [
        ("fig2_example1_outputs", plotting.figure_outputs(by_ex[1], "Example 1: outputs of every observer against $y_d$ (Fig. 2)", LABELS[1]),
         "Fig. 2: output y of every observer against the reference (Example 1)"),
        ("fig3_example1_set_invariance", plotting.figure_fig3(by_ex[1][main], "Example 1, set-invariance observer (Fig. 3)", LABELS[1]),
         "Fig. 3: errors, control, observer and weights (Example 1, set-invariance observer)"),
        ("fig4_example2", plotting.figure_fig4(by_ex[2], main, "Example 2: pitch tracking (Fig. 4); panels (b)-(d) set-invariance", LABELS[2]),
         "Fig. 4: pitch of every observer, control, error, phase portrait (Example 2)"),
        ("fig5_example2_set_invariance", plotting.figure_fig5(by_ex[2][main], "Example 2, set-invariance observer (Fig. 5)", LABELS[2]),
         "Fig. 5: error phase portrait, observer, weights, mu (Example 2, set-invariance observer)"),
        ("example2_outputs", plotting.figure_outputs(by_ex[2], "Example 2: pitch of every observer against $\\theta_d$", LABELS[2]),
         "Example 2: outputs and |e1| of every observer"),
        ("kdot_exact_vs_levant", plotting.figure_kdot({ex: (results[ex, "state-gain"], results[ex, LEVANT]) for ex in EXAMPLES},
                                                      "State-gain observer: exact $\\dot k$ against the sliding-mode differentiator (Remark 5)"),
         "Remark 5: k_dot exact (chain rule) against the implicit sliding-mode differentiator, both examples"),
    ]
    for stem, fig, caption in specs:
        plotting.save(fig, out / stem)
        figures.append((stem, caption))
        say(f"figure {stem}.png/.pdf")

    _write_tables(out, rows)
    _write_index(out, rows, figures, settings, basis)
    say(f"done in {time.perf_counter() - t0:.1f} s: open {out / 'index.html'}")
    return rows


def _write_tables(out: Path, rows: list[dict]) -> None:
    with open(out / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TABLE_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in TABLE_COLUMNS) + " |" for r in rows]
    (out / "metrics.md").write_text("\n".join(lines) + "\n")


def _write_index(out: Path, rows: list[dict], figures: list[tuple[str, str]], settings: Settings, basis: str) -> None:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in TABLE_COLUMNS)
    body = "".join(
        "<tr>" + "".join(
            f"<td><a href='example{r['example']}/{r['observer']}/summary.png'>{html.escape(_fmt(r[c]))}</a></td>"
            if c == "observer" else f"<td class='{'bad' if c == 'status' and r[c] != 'ok' else ''}'>{html.escape(_fmt(r[c]))}</td>"
            for c in TABLE_COLUMNS
        ) + "</tr>"
        for r in rows
    )
    figs = "".join(
        f"<figure><a href='{s}.pdf'><img src='{s}.png' alt='{html.escape(c)}'></a><figcaption>{html.escape(c)} "
        f"(<a href='{s}.pdf'>PDF</a>)</figcaption></figure>"
        for s, c in figures
    )
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>fuzzydob: reproduction of Lv, Baldi and Liu (2019)</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222; }}
table {{ border-collapse: collapse; font-size: 0.85em; }} th, td {{ border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: right; }}
th {{ background: #f3f3f3; }} td.bad {{ color: #b00; font-weight: bold; }}
img {{ max-width: 100%; border: 1px solid #ddd; }} figure {{ margin: 2em 0; }} figcaption {{ color: #555; }}
</style></head><body>
<h1>Reproduction of Lv, Baldi and Liu (2019), Examples 1 and 2</h1>
<p>Fixed-step {html.escape(settings.method.upper())}, dt = {settings.dt:g} s, horizon {settings.t_final:g} s, records every
{settings.record_dt:g} s, {html.escape(basis)} fuzzy rule base. Each run's folder holds trajectory.csv, metrics.json,
config.toml (rerun it with <code>fuzzydob run --config</code>) and a summary figure (click an observer).</p>
<h2>Metrics</h2><p>Error measures over the last 10 s; integrals over the whole run on the record grid;
switch events counted at every integration step.</p>
<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>
<p>Also as <a href="metrics.csv">metrics.csv</a> and <a href="metrics.md">metrics.md</a>.</p>
<h2>Figures</h2>{figs}
</body></html>
"""
    (out / "index.html").write_text(page)
