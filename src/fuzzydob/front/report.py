"""Files a person can open elsewhere: one run's folder, and the paper's reproduction.

A run folder holds ``trajectory.csv``, ``metrics.json``, ``config.toml`` and ``summary.png/.pdf``.
:func:`reproduce` runs both examples with every observer (in parallel processes), then writes
the counterparts of Figs. 2-5, ``metrics.csv``, ``metrics.md`` and ``index.html``.  Every column
and key is described in ``docs/outputs.md``.

Both commands build their folder with :func:`staged`, in a hidden ``.partial-<pid>`` folder moved
into place once complete, so a failed or interrupted command leaves nothing that looks finished.
"""

from __future__ import annotations

import csv
import html
import json
import math
import multiprocessing
import os
import shutil
import signal
import sys
import threading
import time
from contextlib import contextmanager
from multiprocessing import resource_tracker
from pathlib import Path
from typing import Callable, Iterator

from .. import studies
from ..io import config
from ..report import plotting
from ..closed_loop import ClosedLoop
from ..metrics import TRACKING_FRACTION, metrics
from ..system.dob import OBSERVERS
from .. import paper
from ..paper import EXAMPLES
from ..io.examples import example_data
from ..report.labels import LABELS, TABLE_COLUMNS, UNITS, Labels, units
from ..result import Result
from ..simulate import Settings, run


def _json_value(v):
    """JSON has no NaN or infinity: a measure that does not exist (an empty record) is ``null``
    (and an empty cell in ``metrics.csv``)."""
    return None if isinstance(v, float) and not math.isfinite(v) else v


def write_run(result: Result, out: str | Path, title: str, labels: Labels = Labels(), meta: dict | None = None) -> dict:
    """Write one run's files into ``out`` (created if needed); returns its metrics.

    ``metrics.json`` holds the metrics (non-finite values as ``null``) and their ``units``; a
    ``dopri5`` run adds ``events.csv``, its located events.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result.to_csv(out / "trajectory.csv")
    m = metrics(result)
    doc = {**{k: _json_value(v) for k, v in m.items()},
           "units": {**{k: v for k, v in units(labels, result.n).items() if k in UNITS or k in m},
                     **{k: "count" for k in result.stats or {}}}}
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    if result.events is not None:  # the adaptive solver's located events
        result.events_to_csv(out / "events.csv")
    config.dump(out / "config.toml", result.loop, result.settings, meta)
    plotting.save(plotting.figure_run(result, title, labels), out / "summary")
    return m


class OutputError(ValueError):
    """An output folder that cannot be written, found before anything runs (a one-line message)."""


class RunRefused(ValueError):
    """A run of :func:`reproduce` refused its settings before it started (e.g. a record too large)."""


def _problem(out: Path) -> str | None:
    if out.exists() and not out.is_dir():
        return "exists and is not a folder"
    for parent in out.parents:  # the nearest one that exists must be a folder
        if parent.exists():
            return None if parent.is_dir() else f"cannot be created: {parent} is not a folder"
    return None


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


@contextmanager
def staged(out: str | Path) -> Iterator[Path]:
    """Build the folder ``out`` elsewhere and move it into place only when the block completes.

    Yields the folder to write into: ``.<name>.partial-<pid>`` beside ``out``, or, when ``out``
    already exists, ``.partial-<pid>`` inside it (whose entries then replace their namesakes in
    ``out`` at the end; other files in ``out`` stay).  An exception or a Ctrl-C in the block
    removes the partial folder and any parent folder made for it, so ``out`` is left as it was;
    a killed process leaves its ``.partial-<pid>`` folder, named as what it is.  Raises
    :class:`OutputError` before yielding when ``out`` cannot be written.
    """
    given, out = out, Path(os.path.abspath(out))
    problem = _problem(out)
    if problem:
        raise OutputError(f"{given}: {problem}")
    existed = out.is_dir()
    partial = out / f".partial-{os.getpid()}" if existed else out.parent / f".{out.name}.partial-{os.getpid()}"
    made = [p for p in out.parents if not p.exists()]  # nearest first

    def discard():
        shutil.rmtree(partial, ignore_errors=True)
        for p in made:
            try:
                p.rmdir()
            except OSError:
                break

    try:
        partial.parent.mkdir(parents=True, exist_ok=True)
        partial.mkdir()
    except OSError as exc:
        discard()
        raise OutputError(f"{given}: cannot be created ({exc.strerror or exc})") from None
    try:
        yield partial
    except BaseException:
        discard()
        raise
    if not existed:
        try:
            partial.rename(out)
        except OSError as exc:  # another process made `out` meanwhile
            discard()
            raise OutputError(f"{given}: cannot be moved into place ({exc.strerror or exc}); nothing was written") from None
        return
    for entry in sorted(partial.iterdir()):
        target = out / entry.name
        if target.is_dir() or (entry.is_dir() and target.exists()):  # a folder cannot replace in one step
            aside = out / f".{entry.name}.old-{os.getpid()}"
            target.rename(aside)
            entry.rename(target)
            _remove(aside)
        else:
            os.replace(entry, target)
    partial.rmdir()


LEVANT = "state-gain-levant"


def _case(example: int, name: str, basis: str) -> ClosedLoop:
    data = example_data(example, "state-gain", "levant") if name == LEVANT else example_data(example, name)
    data.setdefault("basis", {})["rules"] = basis
    return config.from_dict(data)[0]


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _run_case(job: tuple) -> tuple:
    """One run of :func:`reproduce`, maybe in a worker process: ``(case, loop, settings) -> (case, result)``."""
    case, loop, settings = job
    try:
        return case, run(loop, settings)
    except ValueError as exc:  # raised before the run starts: the settings' fault, not a failed run
        raise RunRefused(str(exc)) from None


def _ignore_sigint() -> None:
    """Pool initializer: a Ctrl-C reaches the whole process group; only the parent handles it.

    The worker starts with SIGINT blocked (inherited from :func:`_sigint_blocked`); ignoring it
    before unblocking discards one that arrived meanwhile."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """Hold back Ctrl-C while worker processes start, and raise it once they have started.

    The workers inherit the blocked signal (the mask survives ``exec``), so none is interrupted
    before its initializer runs.  The mask holds only this thread: a process-directed SIGINT is
    then delivered to another thread (numba's or BLAS's), and Python would raise it here, in the
    middle of ``Pool()``, leaving half-started workers behind.  So the Python-level handler only
    records it meanwhile; it is raised on leaving the block (ignoring it would lose it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    resource_tracker.ensure_running()  # starting it later would unblock SIGINT (it blocks and unblocks it around its own start)
    held: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # one pending here runs the recorder
        signal.signal(signal.SIGINT, previous)
    if held:
        raise KeyboardInterrupt


def reproduce(out: str | Path, settings: Settings = Settings(), basis: str = "diagonal", jobs: int | None = None,
              progress: Callable[[str], None] | None = None) -> list[dict]:
    """Both paper examples with every observer: runs, figures, tables and ``index.html``.

    The folder is built by :func:`staged` (:class:`OutputError` before any run if ``out``
    cannot be written); a run that refuses ``settings`` raises :class:`RunRefused`.  On a
    Ctrl-C the worker processes (which ignore it) are stopped and nothing is written.
    """
    say = progress or (lambda msg: print(msg, file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    with staged(out) as folder:
        rows = _reproduce(folder, settings, basis, jobs, say)
    say(f"done in {time.perf_counter() - t0:.1f} s: open {Path(out) / 'index.html'}")
    return rows


def _reproduce(folder: Path, settings: Settings, basis: str, jobs: int | None, say: Callable[[str], None]) -> list[dict]:
    # every observer with exact k_dot, then the state-gain observer with the differentiator
    cases = [(ex, obs) for ex in EXAMPLES for obs in OBSERVERS] + [(ex, LEVANT) for ex in EXAMPLES]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(cases)))
    results: dict[tuple[int, str], Result] = {}
    t0 = time.perf_counter()
    say(f"simulating {len(cases)} runs on {jobs} process(es) (the first run of a structure compiles it once) ...")
    todo = [(case, _case(*case, basis), settings) for case in cases]
    pool = None
    try:
        if jobs > 1:
            with _sigint_blocked():  # the workers start here
                pool = multiprocessing.get_context("spawn").Pool(jobs, initializer=_ignore_sigint)
        done = pool.imap_unordered(_run_case, todo) if pool else map(_run_case, todo)
        for i, ((ex, obs), r) in enumerate(done, 1):
            results[ex, obs] = r
            say(f"[{i}/{len(cases)}] example {ex}, {obs}: {r.status.value} ({time.perf_counter() - t0:.1f} s)")
    finally:  # also on Ctrl-C or a refused run: the workers stop at once
        if pool is not None:
            pool.terminate()

    rows = []
    for i, (ex, obs) in enumerate(cases, 1):
        r = results[ex, obs]
        m = write_run(r, folder / f"example{ex}" / obs, f"Example {ex}, {obs}", LABELS[ex], {"example": ex})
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
        plotting.save(fig, folder / stem)
        figures.append((stem, caption))
        say(f"figure {stem}.png/.pdf")

    t1 = time.perf_counter()
    spec = amplitude_study(settings, basis)
    amplitude = studies.study(spec, folder / AMPLITUDE_FOLDER, workers=jobs, quiet=True, progress=lambda msg: None)
    say(f"study: Example 1 at {len(AMPLITUDES)} reference amplitudes, every observer: {len(amplitude)} runs in "
        f"{time.perf_counter() - t1:.1f} s, {AMPLITUDE_FOLDER}/")

    _write_tables(folder, rows)
    _write_index(folder, rows, figures, settings, basis, amplitude)
    return rows


#: The short amplitude study of ``reproduce`` (the whole one is ``studies/amplitude.toml``).
AMPLITUDE_FOLDER = "study_amplitude"
AMPLITUDES = (0.25, 0.75, 1.25, 1.75)


def amplitude_study(settings: Settings, basis: str) -> dict:
    """Example 1 at the amplitudes :data:`AMPLITUDES` of the reference, every observer, with the
    settings of the reproduction."""
    fixed = {f"simulation.{k}": v for k, v in config.component_to_dict(settings).items() if k != "type"}
    return {"study": {"base": "example-1", "set": {**fixed, "basis.rules": basis},
                      "vary": [{"key": "reference.parameters.A", "values": list(AMPLITUDES)},
                               {"key": "observer", "values": list(OBSERVERS)}]}}


def _write_tables(out: Path, rows: list[dict]) -> None:
    with open(out / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TABLE_COLUMNS)
        w.writeheader()
        w.writerows({k: _json_value(v) for k, v in r.items()} for r in rows)  # an empty cell for a NaN
    lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in TABLE_COLUMNS) + " |" for r in rows]
    (out / "metrics.md").write_text("\n".join(lines) + "\n")


def _units_line(example: int) -> str:
    u = units(LABELS[example], paper.paper_example(example).n)
    return f"[y] = {u['rms_e1_last10s']}, [u] = {u['max_abs_u']}, [d] = {u['final_D_error']}"


def _bad(column: str, value) -> bool:
    """A cell to mark: a run that did not complete, or one that does not track."""
    return (column == "status" and value != "ok") or (column == "tracking" and not value)


def _amplitude_table(table) -> str:
    """rms e1 over the last 10 s of each observer (columns) at each amplitude (rows); a failed run
    marked."""
    head = "<th>A</th>" + "".join(f"<th>{html.escape(o)}</th>" for o in OBSERVERS)
    body = ""
    for A in AMPLITUDES:
        cells = ""
        for o in OBSERVERS:
            r = table[(table["reference.parameters.A"] == A) & (table["observer"] == o)].iloc[0]
            bad = r["status"] != "ok" or not r["tracking"]
            text = _fmt(float(r["rms_e1_last10s"])) + ("" if r["status"] == "ok" else f" ({r['status']})")
            cells += f"<td class='{'bad' if bad else ''}'>{html.escape(text)}</td>"
        body += f"<tr><td>{A:g}</td>{cells}</tr>"
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _write_index(out: Path, rows: list[dict], figures: list[tuple[str, str]], settings: Settings, basis: str,
                 amplitude) -> None:
    head = "".join(f"<th>{html.escape(c)}" + (f"<br>({html.escape(UNITS[c])})" if c in UNITS else "") + "</th>"
                   for c in TABLE_COLUMNS)
    body = "".join(
        "<tr>" + "".join(
            f"<td><a href='example{r['example']}/{r['observer']}/summary.png'>{html.escape(_fmt(r[c]))}</a></td>"
            if c == "observer" else f"<td class='{'bad' if _bad(c, r[c]) else ''}'>{html.escape(_fmt(r[c]))}</td>"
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
th {{ background: #f3f3f3; }} .bad {{ color: #b00; font-weight: bold; }}
img {{ max-width: 100%; border: 1px solid #ddd; }} figure {{ margin: 2em 0; }} figcaption {{ color: #555; }}
</style></head><body>
<h1>Reproduction of Lv, Baldi and Liu (2019), Examples 1 and 2</h1>
<p>Fixed-step {html.escape(settings.method.upper())}, dt = {settings.dt:g} s, horizon {settings.t_final:g} s, records every
{settings.record_dt:g} s, {html.escape(basis)} fuzzy rule base. Each run's folder holds trajectory.csv, metrics.json,
config.toml (rerun it with <code>fuzzydob run --config</code>) and a summary figure (click an observer).</p>
<h2>Metrics</h2><p>Error measures over the last 10 s (of what was recorded, for a run that stopped early);
integrals over the whole run on the record grid; switch events counted at every integration step.
A run <em>tracks</em> when it completed and its largest |e1| over the last 10 s is at most
{TRACKING_FRACTION:g} of the reference's peak |y_d|; a <span class="bad">no</span> marks one that does not.
Units: [y] and [u] are those of the output and the input, [d] that of the disturbance
([x_n]/s): unnamed in Example 1; in Example 2, {html.escape(_units_line(2))}.
Each column is described in <code>docs/outputs.md</code>.</p>
<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>
<p>Also as <a href="metrics.csv">metrics.csv</a> and <a href="metrics.md">metrics.md</a>.</p>
<h2>Figures</h2>{figs}
<h2>Study: the reference amplitude (Example 1)</h2>
<p>rms e1 over the last 10 s at reference amplitudes A (the paper's A = 0.5), every observer;
<span class="bad">marked</span>: a run that does not track or did not complete. The study's own page,
with its figures and table: <a href="{AMPLITUDE_FOLDER}/index.html">{AMPLITUDE_FOLDER}/index.html</a>
(the whole study, seven amplitudes: <code>fuzzydob study studies/amplitude.toml</code>).</p>
{_amplitude_table(amplitude)}
</body></html>
"""
    (out / "index.html").write_text(page)
