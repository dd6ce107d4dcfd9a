"""Figures from results.  Plotting never computes a simulation and never calls ``show()``.

Panel functions draw into a given axes; figure functions compose them into the counterparts of
the paper's Figs. 2-5 and a one-page summary of a run.  :func:`save` writes PNG and PDF.

Importing this module leaves matplotlib's backend and ``rcParams`` alone: figures are
:class:`~matplotlib.figure.Figure` objects (no pyplot, no backend) and the house style
:data:`STYLE` applies only while a figure function builds a figure and :func:`save` writes it.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..metrics import TRACKING_FRACTION, left_band_at, metrics, tracking_bound
from .labels import Labels

if TYPE_CHECKING:
    from ..result import Result

OBSERVER_STYLE = {
    "state-gain": ("tab:blue", "-", "state-gain observer (Sec. III)"),
    "set-invariance": ("tab:orange", "--", "set-invariance observer (Sec. IV)"),
    "constant-gain": ("tab:green", "-.", "constant-gain observer (baseline)"),
    "none": ("tab:red", ":", "no observer"),
    "eso": ("tab:purple", (0, (5, 1, 1, 1)), "extended state observer (ADRC baseline)"),
}

#: The house style: ``rcParams`` in force while a figure function builds and :func:`save` writes.
STYLE = {
    "figure.dpi": 110,
    "savefig.dpi": 150,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.fontsize": 8,
    "legend.framealpha": 0.85,
    "font.size": 9,
}


def _label(result: Result, fallback: str) -> str:
    return OBSERVER_STYLE.get(result.loop.observer.kind, (None, None, fallback))[2]


def _style(result: Result):
    color, ls, _ = OBSERVER_STYLE.get(result.loop.observer.kind, ("k", "-", ""))
    return {"color": color, "linestyle": ls, "linewidth": 1.3}


def _fails_to_track(result: Result) -> bool:
    """A run that completed but does not track (the verdict of ``tracks`` in ``fuzzydob/metrics.py``)."""
    return result.ok and not metrics(result)["tracking"]


def _mark_stop(ax, result: Result, verdict: bool = True) -> None:
    """Mark where a run stopped early, or (``verdict``) that a completed run does not track."""
    if not result.ok:
        ax.axvline(result.t_end, color="tab:red", lw=0.8, alpha=0.6)
        ax.annotate(f"{result.status.value} at t = {result.t_end:.3g} s", (result.t_end, 0.02),
                    xycoords=("data", "axes fraction"), color="tab:red", fontsize=7, ha="right", rotation=90)
    elif verdict and _fails_to_track(result):
        ax.annotate("does not track", (result.t_end, 0.02), xycoords=("data", "axes fraction"),
                    color="tab:red", fontsize=7, ha="right", rotation=90)


def _note_short(ax, result: Result, time_axis: bool = True) -> bool:
    """Say in ``ax`` that ``result`` has too few rows to draw a curve (a run that stopped at
    once); returns whether it did."""
    if len(result.t) >= 2:
        return False
    if result.ok:
        note = f"{len(result.t)} recorded row(s): {result.message}"
    else:
        note = f"stopped at t = {result.t_end:.3g} s: {result.message}"
    text = getattr(ax, "text2D", ax.text)  # a 3-D axes places 2-D text with text2D
    text(0.5, 0.7, textwrap.fill(note, 48), transform=ax.transAxes, ha="center", va="center", fontsize=8,
         color="tab:red", bbox={"facecolor": "white", "edgecolor": "tab:red", "alpha": 0.9})
    if time_axis:
        ax.set_xlim(result.t_end - 1.0, result.t_end + 1.0)
    return True


def _robust_ylim(ax, values, t, skip: float = 2.0) -> None:
    """Scale the y axis to the signals after the first ``skip`` seconds when the initial
    transient would flatten everything else (the transient is then clipped, and said so)."""
    values = [v for v in values if np.any(np.isfinite(v))]  # skip empty and all-NaN signals (k without a gain)
    late = [v[t >= skip] for v in values if np.any(np.isfinite(v[t >= skip]))]
    if not late:
        return
    lo = min(np.nanmin(v) for v in late)
    hi = max(np.nanmax(v) for v in late)
    full = max(np.nanmax(np.abs(v)) for v in values)
    span = hi - lo if hi > lo else 1.0
    if np.isfinite(full) and full > 4 * max(abs(lo), abs(hi), 1e-12):
        ax.set_ylim(lo - 0.25 * span, hi + 0.25 * span)
        ax.text(0.99, 0.02, f"initial transient clipped (|peak| {full:.3g})", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=7, color="0.4")


def _has_gain(result: Result) -> bool:
    """Whether the observer has a state-dependent gain, hence signals ``k`` and ``k_dot`` (NaN otherwise)."""
    return bool(result.loop.observer.uses_phi)


def short_title(title: str) -> str:
    """A title that is a file's path (``fuzzydob run --config`` passes it): the file's name."""
    path = Path(title)
    looks_like_path = path.suffix.lower() == ".toml" or (len(path.parts) > 1 and not any(c.isspace() or c == "$" for c in title))
    return path.name if looks_like_path and path.name else title


# --- panels -------------------------------------------------------------------------------


def plot_outputs(ax, results: dict[str, Result], labels: Labels = Labels(), headroom: float = 0.0) -> None:
    """Outputs ``y`` of several runs against the reference ``y_d`` (Figs. 2 and 4(a)).

    The axis is scaled to the reference (and ``headroom`` times its span more at the top, for
    the legend).  A legend entry says when a run stopped; for a completed run that does not
    track, from when its ``|e1|`` stays above the tracking bound (:func:`~fuzzydob.metrics.left_band_at`);
    for a run that tracks but leaves the axis, its peak.  None of these depends on the axis.
    """
    ref = max(results.values(), key=lambda r: len(r.t))  # the longest run: a run may have stopped at t = 0
    yd = ref["y_d"]
    span = (float(np.ptp(yd)) if len(yd) else 0.0) or 1.0
    lo, hi = (float(np.min(yd)) - 0.35 * span, float(np.max(yd)) + 0.35 * span) if len(yd) else (-span, span)
    starts = [float(r["y"][0]) for r in results.values() if len(r.t)]
    lo, hi = min([lo, *starts]), max([hi, *starts])
    hi += headroom * (hi - lo)
    ax.plot(ref.t, yd, color="k", lw=2.2, alpha=0.35, label=f"reference {labels.reference}")
    unit = f" {labels.units[0]}" if labels.units else ""
    for name, r in results.items():
        notes = []  # times and values of the run itself, never where it crosses these axes
        if not r.ok:
            notes.append(f"stopped at t = {r.t_end:.3g} s")
        elif _fails_to_track(r):
            since = left_band_at(r)
            bound = tracking_bound(float(np.max(np.abs(r["y_d"]))))
            notes.append("does not track" + ("" if since is None else f":\n$|e_1|$ > {bound:.2g}{unit} from t = {since:.3g} s on"))
        elif len(r.t) and (np.min(r["y"]) < lo or np.max(r["y"]) > hi):
            notes.append(f"peak $|y|$ = {np.max(np.abs(r['y'])):.3g}{unit}, clipped")
        label = _label(r, name) + (" (" + ";\n".join(notes) + ")" if notes else "")  # a note a line: narrow legends
        ax.plot(r.t, r["y"], label=label, **_style(r))
        _mark_stop(ax, r, verdict=False)  # the legend says which run does not track
    if len(ref.t) < 2:
        _note_short(ax, ref)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"output {labels.state(0)}")
    ax.legend(loc="upper right", ncol=2 if len(results) > 2 else 1)


def plot_errors(ax, result: Result, labels: Labels = Labels()) -> None:
    """Tracking errors ``e_1..e_n`` and the filtered error ``e_f`` (Fig. 3(a))."""
    values = []
    for i in range(result.n):
        ax.plot(result.t, result[f"e{i + 1}"], lw=1.1, label=labels.error(i))
        values.append(result[f"e{i + 1}"])
    ax.plot(result.t, result["e_f"], color="k", lw=1.3, ls="--", label="$e_f$")
    values.append(result["e_f"])
    _robust_ylim(ax, values, result.t)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("errors")
    ax.legend(loc="upper right", ncol=2)
    _note_short(ax, result)
    _mark_stop(ax, result)


def _plot_signal(ax, result: Result, name: str, color: str, ylabel: str) -> None:
    """One recorded signal against time, with the notes of a short or stopped run."""
    ax.plot(result.t, result[name], color=color, lw=1.1)
    _robust_ylim(ax, [result[name]], result.t)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    _note_short(ax, result)
    _mark_stop(ax, result)


def plot_control(ax, result: Result, labels: Labels = Labels()) -> None:
    """Control input ``u`` of (8) (Figs. 3(b) and 4(b)); with an actuator also ``u_applied``, what
    the plant got, and the saturation level."""
    _plot_signal(ax, result, "u", "tab:purple", f"control {labels.input}")
    actuator = getattr(result.loop, "actuator", None)
    if actuator is None:
        return
    ax.lines[0].set_label("u commanded")
    ax.plot(result.t, result["u_applied"], color="tab:green", lw=1.0, ls="--", label="u applied")
    if actuator.u_max is not None:
        for level in (-actuator.u_max, actuator.u_max):
            ax.axhline(level, color="0.4", lw=0.7, ls=":")
    ax.legend(loc="best")


def plot_observer(ax, result: Result) -> None:
    """Observer state, estimate ``D_hat`` and the true smooth part ``D`` (Figs. 3(c), 5(b))."""
    obs = result.loop.observer
    obs_states = obs.state_names
    ax.plot(result.t, result["D"], color="k", lw=2.2, alpha=0.35, label="true $D$")
    total = getattr(obs, "replaces_fuzzy", False)  # the ESO's D_hat estimates f + d as well
    ax.plot(result.t, result["d_hat"], color="tab:blue", lw=1.2,
            label=r"$\hat F$ (total: $f + d$)" if total else r"$\hat D$")
    if obs_states and not total:
        name = obs_states[0]
        tex = r"$\hat\zeta$" if name == "zeta_hat" else f"${name}$"
        ax.plot(result.t, result[name], color="tab:orange", lw=1.0, ls="--", label=tex)
    ax.plot(result.t, result["d"], color="0.5", lw=0.6, alpha=0.6, label="compounded $d$")
    _robust_ylim(ax, [result["D"], result["d_hat"]], result.t)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("disturbance and estimate")
    ax.legend(loc="upper right", ncol=2)
    _note_short(ax, result)
    _mark_stop(ax, result)


def plot_weight_norm(ax, result: Result) -> None:
    """``||W_hat||`` (Figs. 3(d) and 5(c))."""
    ax.plot(result.t, result["w_norm"], color="tab:brown", lw=1.2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$\|\hat W\|$")
    if getattr(result.loop.observer, "replaces_fuzzy", False):
        ax.text(0.5, 0.6, f"fuzzy system off: the {result.loop.observer.kind} observer's estimate replaces it",
                transform=ax.transAxes, ha="center", fontsize=8, color="0.4")
    _note_short(ax, result)
    _mark_stop(ax, result)


def plot_integral_state(ax, result: Result, labels: Labels = Labels()) -> None:
    """The disturbance's integral state (``g(x_1, t)`` of (44), ``mu`` of (46)) and its thresholds."""
    names = result.loop.disturbance.state_names
    if not names:  # no integral state: show the regime instead
        ax.step(result.t, result["branch"], where="post", color="tab:cyan", lw=1.0)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("disturbance regime")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))  # a regime is an index
        ax.text(0.01, 0.97, f"{result.switch_events} regime switches", transform=ax.transAxes, va="top", fontsize=7, color="0.3")
        _note_short(ax, result)
        _mark_stop(ax, result)
        return
    name = labels.eta or names[0]
    ax.plot(result.t, result[names[0]], color="tab:cyan", lw=1.3, label=name)
    levels = result.loop.disturbance.thresholds()
    eta = result[names[0]]
    if levels and len(result.t):  # keep the thresholds in view: whether they are reached matters
        values = [*levels, float(np.nanmin(eta)), float(np.nanmax(eta))]
        pad = 0.12 * (max(values) - min(values) or 1.0)
        ax.set_ylim(min(values) - pad, max(values) + pad)
    for level in levels:  # each named on its line, where the curve leaves it room
        ax.axhline(level, color="0.4", lw=0.8, ls=":", gid="threshold")
        at, va = _free_spot(ax, result.t, eta, level)
        ax.annotate(f"{name} = {level:g}", (at, level), xycoords=("axes fraction", "data"), ha="left" if at < 0.5 else "right",
                    va=va, fontsize=8, color="0.3")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(name)
    where = " (dotted: the thresholds)" if levels else ""  # only what is drawn
    ax.text(0.01, 0.97, f"{result.switch_events} regime switches{where}", transform=ax.transAxes,
            va="top", fontsize=7, color="0.3")
    _note_short(ax, result)
    _mark_stop(ax, result)


def _free_spot(ax, t: np.ndarray, v: np.ndarray, level: float) -> tuple[float, str]:
    """Where a label on the line ``level`` crosses the curve ``v(t)`` least: at the start or the
    end of the axis (a fraction of it), above or below the line (``va``)."""
    lo, hi = ax.get_ylim()
    h, span = 0.08 * (hi - lo), 0.2 * (t[-1] - t[0]) if len(t) >= 2 else 0.0
    def crossed(x, va):
        near = v[t >= t[-1] - span] if x > 0.5 else v[t <= t[0] + span]
        band = (level, level + h) if va == "bottom" else (level - h, level)
        return int(np.sum((near >= band[0]) & (near <= band[1])))
    spots = [(0.995, "bottom"), (0.005, "bottom"), (0.995, "top"), (0.005, "top")]
    return min(spots, key=lambda spot: crossed(*spot)) if len(t) else spots[0]


def plot_phase(ax, result: Result, labels: Labels = Labels()) -> None:
    """Phase portrait ``x_1``-``x_2`` with the reference's (Fig. 4(d))."""
    yd = result["y_d"]
    yd_dot = np.gradient(yd, result.t) if len(yd) >= 2 else np.full_like(yd, np.nan)  # a gradient needs two rows
    ax.plot(yd, yd_dot, color="k", lw=2.2, alpha=0.3, label="reference")
    ax.plot(result["x1"], result["x2"], color="tab:blue", lw=1.0, label="closed loop")
    ax.plot(result["x1"][:1], result["x2"][:1], "o", color="tab:blue", ms=4)
    ax.set_xlabel(labels.state(0))
    ax.set_ylabel(labels.state(1))
    ax.legend(loc="upper right")
    _note_short(ax, result, time_axis=False)


def plot_error_phase_3d(ax, result: Result) -> None:
    """Phase portrait of ``e_1``, ``e_2`` and ``e_f`` (Fig. 5(a)); ``ax`` must be 3-D."""
    ax.plot(result["e1"], result["e2"], result["e_f"], color="tab:blue", lw=0.9)
    ax.scatter(result["e1"][:1], result["e2"][:1], result["e_f"][:1], color="tab:red", s=10)
    for axis, name in ((ax.xaxis, "$e_1$"), (ax.yaxis, "$e_2$"), (ax.zaxis, "$e_f$")):
        axis.set_major_locator(MaxNLocator(4))  # a 3-D axis is short on screen: more ticks overlap
        axis.set_tick_params(labelsize=8, pad=0)
        axis.set_label_text(name)
        axis.labelpad = 2
    _note_short(ax, result, time_axis=False)


# --- figures ------------------------------------------------------------------------------


def figure_outputs(results: dict[str, Result], title: str, labels: Labels = Labels()) -> Figure:
    """Counterpart of Fig. 2 (Example 1) and Fig. 4(a) (Example 2), with every observer."""
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(8, 6), layout="constrained")
        ax, axe = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1])
        plot_outputs(ax, results, labels)
        ax.set_xlabel("")
        for name, r in results.items():
            axe.plot(r.t, np.abs(r["e1"]), label=_label(r, name), **_style(r))
        axe.set_yscale("log")
        axe.set_xlabel("time [s]")
        axe.set_ylabel(r"$|e_1|$ (log)")
        ref = max(results.values(), key=lambda r: len(r.t))
        if len(ref.t):  # the band the verdict and the legend's "from t = ..." refer to
            bound = tracking_bound(float(np.max(np.abs(ref["y_d"]))))
            axe.axhline(bound, color="0.3", lw=0.8, ls=":", gid="tracking-bound")
            unit = f" {labels.units[0]}" if labels.units else ""
            axe.annotate(f"tracking bound {bound:.2g}{unit} ({TRACKING_FRACTION:.0%} of the peak |{labels.reference}|)",
                         (0.995, bound), xycoords=("axes fraction", "data"), ha="right", va="bottom", fontsize=8, color="0.3")
        _note_short(axe, ref)
        fig.suptitle(title)
    return fig


def figure_run(result: Result, title: str, labels: Labels = Labels()) -> Figure:
    """One-page summary of one run: output, errors, control, observer, weights, integral state."""
    with matplotlib.rc_context(STYLE):
        # a fixed layout: solving the constrained one took a third of `fuzzydob run`
        fig = Figure(figsize=(11, 9))
        axes = fig.subplots(3, 2, sharex=True)
        fig.subplots_adjust(left=0.08, right=0.98, bottom=0.06, top=0.94, wspace=0.22, hspace=0.12)
        plot_outputs(axes[0, 0], {result.loop.observer.kind: result}, labels)
        plot_errors(axes[0, 1], result, labels)
        plot_control(axes[1, 0], result, labels)
        plot_observer(axes[1, 1], result)
        plot_weight_norm(axes[2, 0], result)
        plot_integral_state(axes[2, 1], result, labels)
        for ax in axes[:2].ravel():
            ax.set_xlabel("")
        so = getattr(result.loop, "state_observer", None)
        eps = getattr(so, "epsilon", None)
        feedback = "" if so is None else f" (output feedback, {so.kind} observer" + ("" if eps is None else f", eps = {eps:g}") + ")"
        fig.suptitle(f"{short_title(title)}{feedback}: {result.message}")
        if so is not None:  # the estimate beside the output it is built from
            axes[0, 0].plot(result.t, result["x1_hat"], color="tab:orange", lw=0.9, ls="--", label=r"estimate $\hat x_1$")
            axes[0, 0].legend(loc="upper right")
        if _fails_to_track(result):  # under the title, as the title says where a stopped run stopped
            m = metrics(result)
            fig.text(0.5, 0.951, f"does not track: max $|e_1|$ = {m['max_abs_e1_last10s']:.3g} over the last {m['window']:g} s,"
                     f" more than {TRACKING_FRACTION:.0%} of the peak $|y_d|$", ha="center", color="tab:red", fontsize=8)
    return fig


def figure_fig3(result: Result, title: str, labels: Labels = Labels()) -> Figure:
    """Counterpart of Fig. 3: (a) errors, (b) control, (c) ``zeta_hat``, ``D_hat``, (d) ``||W_hat||``, ``g``."""
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(11, 7), layout="constrained")
        axes = fig.subplots(2, 2)
        plot_errors(axes[0, 0], result, labels)
        plot_control(axes[0, 1], result, labels)
        plot_observer(axes[1, 0], result)
        ax = axes[1, 1]
        plot_weight_norm(ax, result)
        twin = ax.twinx()
        twin.spines["right"].set_visible(True)
        twin.grid(False)
        name = result.loop.disturbance.state_names[0]
        twin.plot(result.t, result[name], color="tab:cyan", lw=1.2, ls="--")
        twin.set_ylabel(f"{labels.eta or name} (dashed)")
        for tag, a in zip("abcd", axes.ravel()):
            a.set_title(f"({tag})", loc="left", fontsize=9)
        fig.suptitle(title)
    return fig


def figure_fig4(results: dict[str, Result], main: str, title: str, labels: Labels = Labels()) -> Figure:
    """Counterpart of Fig. 4: (a) pitch of every observer, (b) ``u``, (c) ``e_1``, (d) ``theta``-``q``."""
    r = results[main]
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(11, 7), layout="constrained")
        axes = fig.subplots(2, 2)
        plot_outputs(axes[0, 0], results, labels, headroom=0.2)  # the legend above the peaks, not over them
        plot_control(axes[0, 1], r, labels)
        _plot_signal(axes[1, 0], r, "e1", "tab:blue", f"tracking error {labels.error(0)}")
        plot_phase(axes[1, 1], r, labels)
        for tag, a in zip("abcd", axes.ravel()):
            a.set_title(f"({tag})", loc="left", fontsize=9)
        fig.suptitle(title)
    return fig


def figure_fig5(result: Result, title: str, labels: Labels = Labels()) -> Figure:
    """Counterpart of Fig. 5: (a) ``e_1, e_2, e_f``, (b) ``zeta_hat``, ``D_hat``, (c) ``||W_hat||``, (d) ``mu``."""
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(11, 7), layout="constrained")
        ax3 = fig.add_subplot(2, 2, 1, projection="3d")
        plot_error_phase_3d(ax3, result)
        axes = [ax3, fig.add_subplot(2, 2, 2), fig.add_subplot(2, 2, 3), fig.add_subplot(2, 2, 4)]
        plot_observer(axes[1], result)
        plot_weight_norm(axes[2], result)
        plot_integral_state(axes[3], result, labels)
        for tag, a in zip("abcd", axes):
            a.set_title(f"({tag})", loc="left", fontsize=9)
        fig.suptitle(title)
    return fig


def figure_kdot(pairs: dict[int, tuple[Result, Result]], title: str) -> Figure:
    """Exact ``k_dot`` against its sliding-mode estimate: per example, ``k_dot`` and ``|e_1|``."""
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(5.5 * len(pairs), 6.5), layout="constrained")
        axes = fig.subplots(2, len(pairs), squeeze=False)
        for col, (ex, (exact, est)) in enumerate(sorted(pairs.items())):
            ax = axes[0, col]
            drawn = []
            for r, style in ((exact, {"color": "k", "lw": 2.0, "alpha": 0.35, "label": r"exact $\dot k$ (chain rule)"}),
                             (est, {"color": "tab:red", "lw": 0.9, "label": "differentiator estimate"})):
                if _has_gain(r):  # otherwise k_dot is NaN: there is nothing to draw
                    ax.plot(r.t, r["k_dot"], **style)
                    drawn.append(r)
            constant = sorted({r.loop.observer.kind for r in (exact, est) if not _has_gain(r)})
            if constant:
                ax.text(0.01, 0.97, f"{' and '.join(constant)} observer: no state-dependent gain, no $\\dot k$",
                        transform=ax.transAxes, va="top", fontsize=7, color="0.3")
            if drawn:
                _robust_ylim(ax, [drawn[0]["k_dot"]], drawn[0].t, skip=1.0)
                ax.legend(loc="upper right")
            ax.set_title(f"Example {ex}", fontsize=10)
            ax.set_xlabel("time [s]")
            ax.set_ylabel(r"$\dot k$ [1/s$^2$]")  # k is a rate (D_hat' = k (d - D_hat) + ...): 1/s
            _note_short(ax, exact)
            ax = axes[1, col]
            ax.plot(exact.t, np.abs(exact["e1"]), color="tab:blue", lw=1.1, label="exact $\\dot k$")
            ax.plot(est.t, np.abs(est["e1"]), color="tab:red", lw=0.9, ls="--", label="estimated $\\dot k$")
            ax.set_yscale("log")
            ax.set_xlabel("time [s]")
            ax.set_ylabel(r"$|e_1|$ (log)")
            ax.legend(loc="upper right")
            _note_short(ax, exact)
        fig.suptitle(title)
    return fig


def save(fig: Figure, path_stem: str | Path) -> list[Path]:
    """Write ``<stem>.png`` and ``<stem>.pdf`` in the house style; returns their paths."""
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    with matplotlib.rc_context(STYLE):
        fig.savefig(paths[0])
        fig.set_layout_engine("none")  # the layout is done: the PDF reuses it instead of solving it again
        fig.savefig(paths[1])
    return paths
