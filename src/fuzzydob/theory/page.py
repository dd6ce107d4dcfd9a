"""What the theory check says: its lines on the command line, its page (``index.html``) and
figures, the conditions grouped by theorem."""

from __future__ import annotations

import numpy as np

from ..closed_loop import ClosedLoop
from .constants import THEOREMS, V1


def grouped(doc: dict) -> list[tuple[str | None, str, dict]]:
    """The conditions of :func:`check`'s ``doc`` under their theorems: ``(theorem, heading,
    {name: condition})``, the run's own theorem first, then the other (whose conditions say nothing of
    this run), then what was observed along a run that no theorem covers."""
    own = doc["theorem"]
    order = [own] if own else []
    order += [k for k in THEOREMS if k != own]
    groups = []
    for key in order:
        title, observer = THEOREMS[key]
        heading = (f"{title} (this run's, the {observer} observer)" if key == own
                   else f"{title} (the {observer} observer's, not this run's)")
        conds = {k: c for k, c in doc["conditions"].items() if c.get("theorem") == key}
        if conds:
            groups.append((key, heading, conds))
    rest = {k: c for k, c in doc["conditions"].items() if c.get("theorem") not in THEOREMS}
    if rest:
        groups.append((None, "observed along the run (no theorem covers this observer)", rest))
    return groups


def summary(doc: dict) -> list[str]:
    """What ``fuzzydob theory`` prints: one line per theorem with its conditions that hold and
    fail, then, where a condition fails while the run tracks, that the conditions are
    sufficient, not necessary."""
    def num(v):
        return "n/a" if v is None else f"{v:.4g}"

    def verb(names, one, many):
        return f"{', '.join(names)} {one if len(names) == 1 else many}"

    own = doc["theorem"]
    lines = []
    for key, heading, conds in grouped(doc):
        held = [k for k, c in conds.items() if c["holds"]]
        failed = [k for k, c in conds.items() if not c["holds"]]
        parts = [f"rho = {num(doc['rho'])}, kappa/rho = {num(doc['kappa_over_rho'])}, p = {num(doc['p'])}"] if key is not None and key == own else []
        if held:
            parts.append("every condition holds" if not failed else verb(held, "holds", "hold"))
        if failed:
            parts.append(verb([f"{k} ({num(conds[k]['value'])})" for k in failed], "fails", "fail"))
        lines.append(f"{heading}: {'; '.join(parts)}")
    run = doc.get("run")
    if run and run["tracking"]:
        mine = [k for k, c in doc["conditions"].items() if not c["holds"] and c.get("theorem") == own]
        other = [k for k, c in doc["conditions"].items() if not c["holds"] and c.get("theorem") not in (own, None)]
        tracks = f"this run tracks (rms e1 over the last 10 s = {num(run['rms_e1_last10s'])})"
        if mine:
            lines.append(f"The theorems' conditions are sufficient, not necessary: {tracks} although "
                         f"{verb(mine, 'fails', 'fail')}.")
        elif other:
            names = " and ".join(THEOREMS[k][0] for k in THEOREMS if any(doc["conditions"][c]["theorem"] == k for c in other))
            lines.append(f"{names}'s conditions are sufficient, not necessary, and stated for another observer: "
                         f"{verb(other, 'fails', 'fail')}, and {tracks}.")
    return lines



def write(out, loop: ClosedLoop, result, doc: dict) -> list[str]:
    """``theory.json``, the figures of ``V1(t)`` against ``p`` and of the errors against their
    sets, and ``index.html`` into the folder ``out``; returns the figure stems."""
    import html
    import json
    from pathlib import Path

    import matplotlib
    from matplotlib.figure import Figure

    from ..report import plotting

    out = Path(out)
    (out / "theory.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    t = result.t
    b = doc["bounds"]
    stems = []
    with matplotlib.rc_context(plotting.STYLE):
        fig = Figure(figsize=(11, 7.5), layout="constrained")
        axes = fig.subplots(2, 2)
        v1 = V1(loop, result, doc["estimated"]["W_star"])
        ax = axes[0, 0]
        ax.semilogy(t, v1, color="tab:blue", label="$V_1(t)$ (31)")
        ax.axhline(doc["p"], color="k", ls="--", label=f"p = {doc['p']:.4g}")
        if b["V1"] is not None:
            ax.axhline(b["V1"], color="tab:red", ls=":", label="bound (40)")
        ax.set(xlabel="t [s]", ylabel="$V_1$", title="$V_1$ against the level p of $\\Omega_1$ (36)")
        ax.legend(fontsize=8)
        ax = axes[0, 1]
        ax.semilogy(t, np.abs(result["e_f"]) + 1e-16, color="tab:blue", label="$|e_f|$")
        for key, style, label in (("e_f", ":", "bound (42) / (26)"), ("e_f_ultimate", "--", "ultimate C (27)")):
            if b.get(key) is not None:
                ax.axhline(b[key], color="tab:red", ls=style, label=label)
        ax.set(xlabel="t [s]", ylabel="$|e_f|$", title="filtered error against its bounds")
        ax.legend(fontsize=8)
        ax = axes[1, 0]
        ax.semilogy(t, np.abs(result["D"] - result["d_hat"]) + 1e-16, color="tab:green", label="$|\\tilde D|$")
        if b.get("D_tilde_ultimate") is not None:
            ax.axhline(b["D_tilde_ultimate"], color="tab:red", ls="--", label="after the transient: (34) / (20)")
        ax.set(xlabel="t [s]", ylabel="$|\\tilde D|$", title="observer error against its bound")
        ax.legend(fontsize=8)
        ax = axes[1, 1]
        lemma = doc.get("lemma2")
        for i in range(loop.n):
            line, = ax.semilogy(t, np.abs(result[f"e{i + 1}"]) + 1e-16, label=f"$|e_{i + 1}|$")
            if lemma is not None:
                ax.axhline(lemma["bounds"][i], color=line.get_color(), ls="--", lw=1)
        title = ("Lemma 2: $|e_i| \\leq 2^{i-1} q^{i-n} C$ (dashed)" if lemma is not None
                 else "tracking errors (Lemma 2 needs a binomial $e_f$)")
        ax.set(xlabel="t [s]", ylabel="$|e_i|$", title=title)
        ax.legend(fontsize=8)
        for a in axes.flat:
            a.grid(alpha=0.3, which="both")
        theorem = {"theorem1": "Theorem 1", "theorem2": "Theorem 2"}.get(doc["theorem"], "no theorem")
        fig.suptitle(f"{theorem}, {loop.observer.kind} observer: a run against the sets")
        plotting.save(fig, out / "sets")
        stems.append("sets")

    def cell(v):
        return "n/a" if v is None else (f"{v:.4g}" if isinstance(v, float) else html.escape(str(v)))

    rows = "".join(
        f"<tr><th colspan='4' class='group'>{html.escape(heading)}</th></tr>"
        + "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(c['expression'])}</td><td>{cell(c['value'])}</td>"
                  f"<td class='{'' if c['holds'] else 'bad'}'>{'yes' if c['holds'] else 'no'}</td></tr>"
                  for k, c in conds.items())
        for _, heading, conds in grouped(doc))
    said = summary(doc)
    plainly = (f"<p class='note'>{html.escape(said[-1])}</p>" if said and "sufficient, not necessary" in said[-1] else "")
    est = doc["estimated"]
    consts = [("rho", doc["rho"]), ("kappa (Th. 2) / alpha (Th. 1)", doc.get("kappa", doc.get("alpha"))),
              ("kappa / rho", doc["kappa_over_rho"]), ("p", doc["p"]), ("||W*||", est["W_star_norm"]),
              ("eps0* (minimax)", est["eps0_star"]), ("eps0 (least squares)", est["least_squares"]["eps0"]),
              ("eps*", est["eps_star"]), ("Delta", est["Delta"])]
    consts += [(f"bound on {k}", v) for k, v in b.items()] + [(f"observed {k}", v) for k, v in doc["observed"].items()]
    ctable = "".join(f"<tr><td>{html.escape(k)}</td><td>{cell(v)}</td></tr>" for k, v in consts)
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>fuzzydob: the theorems checked</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }}
table {{ border-collapse: collapse; font-size: 0.9em; margin: 1em 0; }} th, td {{ border: 1px solid #ccc; padding: 0.3em 0.6em; }}
th {{ background: #f3f3f3; }} th.group {{ text-align: left; background: #e8eef6; }} .bad {{ color: #b00; font-weight: bold; }} img {{ max-width: 100%; }}
</style></head><body>
<h1>The theorems checked: {html.escape(loop.observer.kind)} observer</h1>
<p>{html.escape({"theorem1": "Theorem 1 (Section III)", "theorem2": "Theorem 2 (Section IV)"}.get(doc["theorem"], "Neither theorem covers this observer"))};
the derivation and its departures from the print are in <code>docs/theory-checks.md</code>. The unknown constants are
estimated over the region {html.escape(str([[round(v, 3) for v in r] for r in est["region"]]))} ({est["n_points"]} points).</p>
<h2>Conditions</h2>
<table><thead><tr><th>name</th><th>condition</th><th>value (margin)</th><th>holds</th></tr></thead><tbody>{rows}</tbody></table>
{plainly}
<h2>Constants and bounds</h2>
<table><tbody>{ctable}</tbody></table>
<p>Everything, with the paper's names: <a href="theory.json">theory.json</a>; the run's experiment: <a href="config.toml">config.toml</a>.</p>
<h2>The run against the sets</h2>
<figure><img src="sets.png" alt="V1 against p, errors against their bounds"><figcaption>(<a href="sets.pdf">PDF</a>)</figcaption></figure>
</body></html>
"""
    inv = doc.get("invariance")
    if inv is not None:
        text = inv.get("note") or (f"{inv['runs']} runs from initial states drawn in {cell(str([[round(v, 3) for v in r] for r in inv['drawn_from']]))} "
                                   f"inside V1(0) &lt; p: a fraction {cell(inv['fraction_invariant'])} keeps V1 &le; p, worst margin "
                                   f"{cell(inv['worst_margin'])}, {inv['failed']} did not complete (<a href='invariance.csv'>invariance.csv</a>).")
        page = page.replace("<h2>The run against the sets</h2>", f"<h2>Invariance of Omega_1 at scale</h2><p>{text}</p>\n<h2>The run against the sets</h2>")
    if (out / "remark7.png").exists():
        page = page.replace("</body>", "<h2>Remark 7: the bound against the achieved error</h2>"
                            "<figure><img src='remark7.png' alt='Remark 7'><figcaption>bound C = sqrt(2 kappa / rho) of (27) "
                            "and the largest |e_f| over the last third of each run (<a href='remark7.csv'>remark7.csv</a>, "
                            "<a href='remark7.pdf'>PDF</a>)</figcaption></figure>\n</body>")
    (out / "index.html").write_text(page)
    return stems


def figure_remark7(table, keys: list[str], out) -> None:
    """The bound ``C`` and the achieved late ``|e_f|`` against the first key (log-log), a line per
    value of the second."""
    import matplotlib
    from matplotlib.figure import Figure

    from ..report import plotting

    with matplotlib.rc_context(plotting.STYLE):
        fig = Figure(figsize=(7.5, 5), layout="constrained")
        ax = fig.subplots()
        groups = [((), table)] if len(keys) < 2 else list(table.groupby(keys[1], sort=True))
        for i, (value, df) in enumerate(groups):
            df = df.sort_values(keys[0])
            label = "" if len(keys) < 2 else f"{keys[1]} = {value[0] if isinstance(value, tuple) else value:g}"
            ax.loglog(df[keys[0]], df["C"], "--", color=f"C{i}", label=f"bound C (27) {label}")
            ax.loglog(df[keys[0]], df["e_f_max_late"], "o-", color=f"C{i}", label=f"achieved max |e_f| {label}")
        ax.set(xlabel=keys[0], ylabel="|e_f|", title="Remark 7: the bound against the achieved error")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
        plotting.save(fig, out)
