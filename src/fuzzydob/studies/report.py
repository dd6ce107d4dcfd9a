"""The report of a study: ``DIR/index.html`` and its figures (PNG and PDF) beside it.

The figures follow the study's shape.  A varied key is a *numeric axis* when it is a ``range``
or a list of numbers, and *categorical* otherwise (names, booleans, lists varied as a whole,
compared by their text); a key that takes a single value in the table is no axis at all.  Runs
are split into *groups* by the values of the categorical keys (one colour each; an observer keeps
the colour of :data:`fuzzydob.report.plotting.OBSERVER_STYLE`).

no numeric axis
    the metrics of each group, one point a run (``metrics_by_group``);
one numeric axis
    the metrics against it, one line per group; with several runs at one value (a random
    design, or keys grouped together) their spread: the runs, a median line and a 25-75 % band
    over bins of the axis (``metrics_vs_<key>``);
two numeric axes, grid design
    heatmaps of ``rms_e1_last10s`` and ``max_abs_u``, one panel per group (``heatmap_<metric>``);
two numeric axes, drawn design
    the draws in the plane coloured by ``rms_e1_last10s`` (``scatter_rms_e1_last10s``) and the
    metrics against each axis;
more than two numeric axes
    the metrics against each axis separately;
a random, Sobol or LHS design
    also the distributions of ``rms_e1_last10s`` and ``max_abs_u`` per group: ECDFs and box
    plots (``distributions``).

A run that did not complete (status other than ``ok``) is a black cross in every figure, a hatched
cell in a heatmap, and is counted in the titles, the summary and the table; the page lists them.
The page is self-contained: relative links only, and a small inline script that records on the
``<body>`` whether every image decoded (``data-images``).
"""

from __future__ import annotations

import html
import math
import re
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.collections import PatchCollection
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FuncFormatter

from ..report import labels, plotting
from ..report.labels import Labels
from ..report.plotting import OBSERVER_STYLE, STYLE

#: The metrics drawn against the axes (``switch_events`` only when some run switched).
METRICS = ("rms_e1_last10s", "max_abs_u", "switch_events")
#: The metrics whose distributions a drawn design shows.
DISTRIBUTED = ("rms_e1_last10s", "max_abs_u")
HEAD_ROWS = 20
MAX_GROUPS = 8  # more combinations of categorical keys: group by one key only
FAILED = {"marker": "x", "color": "k", "s": 34, "linewidths": 1.4, "zorder": 6}
_TAB10 = matplotlib.colormaps["tab10"]
_CMAP = matplotlib.colormaps["viridis"].with_extremes(bad="0.82")


# --- the study's shape ---------------------------------------------------------------------


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _text(v) -> str:
    """A value as text: lists bracketed, integers whole, floats with four significant digits,
    NaN as a dash."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_text(x) for x in v) + "]"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if _is_number(v):
        return f"{v:.4g}" if math.isfinite(v) else "–"
    if v is None or v is pd.NA:
        return "–"
    return str(v)


def _numbers(table: pd.DataFrame, column: str) -> np.ndarray:
    """A column as floats (NaN where missing or not a number)."""
    if column not in table.columns:
        return np.full(len(table), np.nan)
    return pd.to_numeric(table[column], errors="coerce").to_numpy(dtype=float, na_value=np.nan)


def _failed(table: pd.DataFrame) -> np.ndarray:
    if "status" not in table.columns:
        return np.zeros(len(table), bool)
    return (table["status"].map(_text) != "ok").to_numpy(bool)


def shape(study, table: pd.DataFrame) -> tuple[list[tuple[str, str]], list[str]]:
    """The numeric axes ``[(key, scale)]`` and the categorical keys of ``study``, in the order of
    its ``vary``, each taking at least two values in ``table``.  The scale is the vary's; a list
    of positive numbers spanning two decades or more is drawn on a log scale."""
    numeric, categorical = [], []
    for v in study.vary:
        if v.key not in table.columns:
            continue
        if v.range is not None or all(_is_number(x) for x in v.values):
            x = _numbers(table, v.key)
            x = x[np.isfinite(x)]
            if len(np.unique(x)) < 2:
                continue
            scale = v.scale if v.range is not None else ("log" if x.min() > 0 and x.max() >= 100 * x.min() else "linear")
            numeric.append((v.key, scale))
        elif table[v.key].map(_text).nunique() >= 2:
            categorical.append(v.key)
    return numeric, categorical


def _base_observer(study) -> str | None:
    """The observer every run has when the study does not vary it."""
    fixed = dict(study.set).get("observer")
    if isinstance(fixed, str):
        return fixed
    own = study.base_data.get("observer")
    return own.get("type") if isinstance(own, dict) and isinstance(own.get("type"), str) else None


def groups(study, table: pd.DataFrame, categorical: list[str]) -> tuple[list[dict], str, str]:
    """The runs split by the values of the categorical keys, in order of first appearance.

    Returns the groups (dicts with ``name``: the values joined by " / ", ``mask``, ``color``,
    ``ls`` and ``legend``), the keys they are named by (the legends' title, "" without), and a
    note when more than :data:`MAX_GROUPS` combinations were merged into the values of one key."""
    keys, note = list(categorical), ""
    if not keys:
        obs = _base_observer(study)
        names = np.full(len(table), obs or "all runs", dtype=object)
    else:
        names = _combination_names(table, keys)
        if len(set(names)) > MAX_GROUPS and len(keys) > 1:
            keep = "observer" if "observer" in keys else keys[0]
            note = f"{len(set(names))} combinations of {', '.join(keys)}: runs grouped by {keep} only"
            keys = [keep]
            names = _combination_names(table, keys)
    by_observer = keys in ([], ["observer"])
    out = []
    for i, name in enumerate(dict.fromkeys(names)):
        if by_observer and name in OBSERVER_STYLE:
            color, ls, legend = OBSERVER_STYLE[name]
        else:
            color, ls, legend = _TAB10(i % 10), ("-", "--", "-.", ":")[(i // 10) % 4], name
        out.append({"name": name, "mask": names == name, "color": color, "ls": ls, "legend": legend})
    return out, " / ".join(keys), note


def _combination_names(table: pd.DataFrame, keys: list[str]) -> np.ndarray:
    parts = [table[k].map(_text) for k in keys]
    return np.array([" / ".join(row) for row in zip(*parts)], dtype=object)


# --- labels --------------------------------------------------------------------------------


def _units(study) -> dict[str, str]:
    """The metrics' units: concrete for a paper example that names them, else ``[y]``, ``[u]``."""
    m = re.fullmatch(r"example-(\d+)", study.base)
    if m and int(m.group(1)) in labels.LABELS:
        x0 = study.base_data.get("initial", {}).get("x0", [0.0])
        return labels.units(labels.LABELS[int(m.group(1))], max(1, len(x0) if isinstance(x0, list) else 1))
    return {**labels.UNITS, **labels.ACTUATOR_UNITS}


def base_labels(study) -> Labels:
    """The names and units of the base's states: a paper example's, else none."""
    m = re.fullmatch(r"example-(\d+)", study.base)
    return labels.LABELS.get(int(m.group(1)), Labels()) if m else Labels()


#: Keys that are times (docs/outputs.md: time is in seconds).
TIME_KEYS = ("simulation.t_final", "simulation.dt", "simulation.record_dt", "simulation.max_step", "measurement.sample_time")


def key_label(key: str, names: Labels = Labels()) -> str:
    """An axis label for a varied key: what it is and its unit where ``docs/outputs.md`` gives
    them, then the key itself (``initial pitch $\\theta$ [rad] (initial.x0[0])``).  Known are an
    initial state ``initial.x0[i]``, the noise on one state ``measurement.noise_std[i]`` (both
    named and with units as ``names`` gives them), the first disturbance state
    ``disturbance.initial[0]`` and the times of :data:`TIME_KEYS` (s); any other key is shown as
    it is."""
    m = re.fullmatch(r"(initial\.x0|measurement\.noise_std)\[(\d+)\]", key)
    if m:
        what = "initial" if m.group(1) == "initial.x0" else "sensor noise std on"
        return f"{what} {names.state(int(m.group(2)))} ({key})"
    if key == "disturbance.initial[0]" and names.eta:
        return f"initial {names.eta} ({key})"
    if key in TIME_KEYS:
        return f"{key} [s]"
    return key


def _metric_label(metric: str, table: pd.DataFrame, units: dict[str, str]) -> str:
    """An axis label for ``metric``: what it measures over which window, and its unit."""
    window = _numbers(table, "window")
    window = float(np.median(window[np.isfinite(window)])) if np.isfinite(window).any() else 10.0
    t_end = _numbers(table, "t_end")
    whole = bool(np.isfinite(t_end).any() and np.nanmax(t_end) <= window)
    over = "over the run" if whole else f"last {window:g} s"
    names = {
        "rms_e1_last10s": f"RMS $e_1$ ({over})", "max_abs_e1_last10s": f"max $|e_1|$ ({over})",
        "max_abs_u": "max $|u|$", "switch_events": "regime switches", "iae_e1": r"$\int |e_1|\,dt$",
        "control_energy": r"$\int u^2\,dt$", "final_D_error": r"final $\hat D - D$",
        "max_abs_u_applied": r"max $|u_{\mathrm{applied}}|$", "time_saturated": r"time with $|u| > u_{\max}$",
    }
    unit = units.get(metric, "")
    unit = "" if not unit or "[" in unit or unit == "count" else f" [{unit}]"
    return names.get(metric, metric) + unit


def _title(study) -> str:
    m = re.fullmatch(r"example-(\d+)", study.base)
    return f"Example {m.group(1)}" if m else plotting.short_title(study.base)


def _count_note(failed: np.ndarray) -> str:
    n, k = len(failed), int(failed.sum())
    return f"{n} run{'s' if n != 1 else ''}, {k} did not complete" + (": ×" if k else "")


def _stem(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "-", key).strip("-") or "key"


def _log_ok(values: np.ndarray, ratio: float = 20.0) -> bool:
    """Whether the finite values are all positive and span at least ``ratio``."""
    v = values[np.isfinite(values)]
    return bool(len(v) and v.min() > 0 and v.max() >= ratio * v.min())


def _plain_log_labels(axis) -> None:
    """Label a log ``axis`` (of an axes or a colour bar) with plain numbers (0.5, 2, 10): the
    decades, and the minor ticks too where the axis spans less than two decades (only 2, 3 and 5
    times a power of ten above half a decade)."""

    def minor(v: float, pos) -> str:
        lo, hi = sorted(axis.get_view_interval())
        if v <= 0 or lo <= 0:
            return ""
        span = math.log10(hi / lo)
        mantissa = round(v / 10 ** math.floor(math.log10(v) + 1e-9), 6)
        return f"{v:g}" if span <= 0.5 or (span <= 2 and mantissa in (2, 3, 5)) else ""

    axis.set_major_formatter(FuncFormatter(lambda v, pos: f"{v:g}"))
    axis.set_minor_formatter(FuncFormatter(minor))


def _log(ax, which: str) -> None:
    """A log scale on the ``which`` ("x" or "y") axis of ``ax``, with plain labels."""
    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    _plain_log_labels(ax.xaxis if which == "x" else ax.yaxis)


def _no_values(ax, what: str = "no finite values") -> None:
    ax.text(0.5, 0.5, what, transform=ax.transAxes, ha="center", va="center", color="0.4", fontsize=8)


def _mark_failed(ax, pos: np.ndarray, value: np.ndarray, failed: np.ndarray, horizontal: bool = False) -> int:
    """Crosses at the failed runs; one without a value sits at the edge of the value axis.
    ``horizontal``: values on the x axis.  Returns how many were marked."""
    ok_pos = failed & np.isfinite(pos)
    have, none = ok_pos & np.isfinite(value), ok_pos & ~np.isfinite(value)
    if have.any():
        xy = (value[have], pos[have]) if horizontal else (pos[have], value[have])
        ax.scatter(*xy, gid="failed", **FAILED)
    if none.any():
        edge = np.full(int(none.sum()), 0.03)
        xy, tr = ((edge, pos[none]), ax.get_yaxis_transform()) if horizontal else ((pos[none], edge), ax.get_xaxis_transform())
        ax.scatter(*xy, transform=tr, clip_on=False, gid="failed", **FAILED)
    return int(have.sum() + none.sum())


def _failed_handle(reason: str = "did not complete") -> Line2D:
    return Line2D([], [], ls="none", marker="x", color="k", markeredgewidth=1.4, label=reason)


def _metrics(table: pd.DataFrame) -> list[str]:
    out = []
    for m in METRICS:
        v = _numbers(table, m)
        if m != "switch_events" or (np.isfinite(v).any() and np.nanmax(np.abs(v)) > 0):
            out.append(m)
    return out


# --- figures -------------------------------------------------------------------------------


def context(study, table: pd.DataFrame) -> dict:
    """What every figure of ``table`` needs: the table, which runs failed, the study's shape
    (:func:`shape`), its groups (:func:`groups`), a title and the metrics' units."""
    numeric, categorical = shape(study, table)
    grouped, heading, note = groups(study, table, categorical)
    return {"table": table, "failed": _failed(table), "numeric": numeric, "categorical": categorical,
            "groups": grouped, "heading": heading, "note": note, "title": _title(study), "units": _units(study),
            "labels": base_labels(study), "drawn": study.design != "grid"}


def _legend(fig, ax, handles: list, heading: str, below: bool = False) -> None:
    """A few entries in ``ax``; more (or ``below``) below the figure, in as many columns as fit."""
    if len(handles) <= 4 and not below:
        ax.legend(handles=handles, loc="best", title=heading or None, title_fontsize=8)
        return
    entry = 0.8 + 0.07 * max(len(h.get_label()) for h in handles)  # inches at the legend's 8 pt
    ncol = int(max(1, min(len(handles), fig.get_figwidth() // entry)))
    fig.legend(handles=handles, loc="outside lower center", ncol=ncol, title=heading or None, title_fontsize=8)


def _panel_title(ctx: dict, g: dict) -> str:
    n_bad = int((ctx["failed"] & g["mask"]).sum())
    name = g["name"] if ctx["heading"] in ("", "observer") else f"{ctx['heading']}: {g['name']}"
    return name + (f" ({n_bad} did not complete)" if n_bad else "")


def _draw_group(ax, x: np.ndarray, y: np.ndarray, g: dict, spread: bool) -> bool:
    """One group against an axis: a line through its runs, or (``spread``, or several runs at one
    value) the runs, their median per bin of the axis and a 25-75 % band.  Returns whether a band
    was drawn."""
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    style = {"color": g["color"], "linestyle": g["ls"], "linewidth": 1.4, "label": g["legend"]}
    if len(x) == 0:
        ax.plot([], [], **style)
        return False
    if not spread and len(np.unique(x)) == len(x):
        order = np.argsort(x)
        ax.plot(x[order], y[order], marker="o", ms=3.5, **style)
        return False
    ax.scatter(x, y, s=12, color=g["color"], alpha=0.4, linewidths=0)
    ux = np.unique(x)
    if len(ux) <= 15:  # a grid's values: one bin each
        bins, n_bins = np.searchsorted(ux, x), len(ux)
    else:  # drawn values: bins of about equal counts
        edges = np.unique(np.quantile(x, np.linspace(0, 1, int(np.clip(len(x) // 6, 3, 12)) + 1)))
        bins, n_bins = np.searchsorted(edges[1:-1], x, side="right"), len(edges) - 1
    centre, med, lo, hi = [], [], [], []
    for b in range(n_bins):
        inside = bins == b
        if not inside.any():
            continue
        centre.append(np.median(x[inside]))
        med.append(np.median(y[inside]))
        q = np.quantile(y[inside], [0.25, 0.75]) if inside.sum() >= 3 else (np.nan, np.nan)
        lo.append(q[0])
        hi.append(q[1])
    ax.plot(centre, med, marker="o", ms=3, **style)
    lo, hi = np.array(lo), np.array(hi)
    if np.isfinite(lo).any():
        ax.fill_between(centre, lo, hi, color=g["color"], alpha=0.18, linewidth=0, where=np.isfinite(lo))
        return True
    return False


def figure_against(ctx: dict, key: str, scale: str, spread: bool = False) -> Figure:
    """The metrics against the numeric axis ``key``, one panel a metric, one line a group
    (``spread``: the runs and their median and 25-75 % band over bins of the axis)."""
    table, failed = ctx["table"], ctx["failed"]
    x, metrics = _numbers(table, key), _metrics(table)
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(7.5, 1.3 + 2.4 * len(metrics)), layout="constrained")
        axes = fig.subplots(len(metrics), 1, sharex=True, squeeze=False)[:, 0]
        band = False
        for ax, m in zip(axes, metrics):
            y = _numbers(table, m)
            for g in ctx["groups"]:
                band |= _draw_group(ax, x[g["mask"]], y[g["mask"]], g, spread)
            _mark_failed(ax, x, y, failed)
            if not np.isfinite(y).any():
                _no_values(ax)
                ax.set_yticks([])
            elif _log_ok(y):
                _log(ax, "y")
            ax.set_ylabel(_metric_label(m, table, ctx["units"]))
        if scale == "log":
            _log(axes[0], "x")
        axes[-1].set_xlabel(key_label(key, ctx["labels"]))
        handles, _ = axes[0].get_legend_handles_labels()
        if band:
            handles.append(Patch(color="0.6", alpha=0.4, label="25-75 % of the runs (line: median)"))
        if failed.any():
            handles.append(_failed_handle())
        _legend(fig, axes[0], handles, ctx["heading"])
        fig.suptitle(f"{ctx['title']}: metrics against {key} ({_count_note(failed)})")
    return fig


def _grid_panels(n: int, width: float, height: float):
    ncol = min(n, 3)
    nrow = math.ceil(n / ncol)
    fig = Figure(figsize=(width * ncol + 1.3, height * nrow + 0.9), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False, sharex=True, sharey=True).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes[:n]:
        ax.grid(False)
    return fig, axes[:n]


def _label_panels(axes, xk: str, yk: str) -> None:
    for ax in axes:
        if ax.get_subplotspec().is_last_row():
            ax.set_xlabel(xk)
        if ax.get_subplotspec().is_first_col():
            ax.set_ylabel(yk)


def _norm(z: np.ndarray) -> Normalize:
    """A log colour scale for positive values, linear otherwise; never a degenerate one."""
    v = z[np.isfinite(z)]
    if not len(v):
        return Normalize(0.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    if lo > 0:
        return LogNorm(lo, hi) if hi > lo else LogNorm(lo / 1.5, hi * 1.5)
    return Normalize(lo, hi) if hi > lo else Normalize(lo - 1.0, hi + 1.0)


def _colorbar(fig, mappable, axes, norm: Normalize, label: str) -> None:
    bar = fig.colorbar(mappable, ax=list(axes), label=label + (" (log colour)" if isinstance(norm, LogNorm) else ""),
                       shrink=0.9)
    if isinstance(norm, LogNorm):
        _plain_log_labels(bar.ax.yaxis)


def _ticks(ax, axis: str, values: np.ndarray) -> None:
    """Cells at 0, 1, ... labelled with their values (at most about eight labels)."""
    idx = np.arange(0, len(values), max(1, math.ceil(len(values) / 8)))
    (ax.set_xticks if axis == "x" else ax.set_yticks)(idx, [f"{v:.3g}" for v in values[idx]])


def figure_heatmap(ctx: dict, keys: tuple[str, str], metric: str) -> Figure:
    """``metric`` over a grid of two numeric axes, one panel per group; a grey cell has no value,
    a hatched one holds a run that did not complete (several runs in a cell: their median)."""
    (xk, yk), table, failed = keys, ctx["table"], ctx["failed"]
    x, y, z = _numbers(table, xk), _numbers(table, yk), _numbers(table, metric)
    xs, ys = np.unique(x[np.isfinite(x)]), np.unique(y[np.isfinite(y)])
    norm, label = _norm(z), _metric_label(metric, table, ctx["units"])
    with matplotlib.rc_context(STYLE):
        fig, axes = _grid_panels(len(ctx["groups"]), 3.8, 3.3)
        image = None
        for ax, g in zip(axes, ctx["groups"]):
            cells: dict[tuple[int, int], list[float]] = {}
            bad = np.zeros((len(ys), len(xs)), bool)
            for i in np.flatnonzero(g["mask"] & np.isfinite(x) & np.isfinite(y)):
                cell = (int(np.searchsorted(ys, y[i])), int(np.searchsorted(xs, x[i])))
                cells.setdefault(cell, []).append(z[i])
                bad[cell] |= failed[i]
            grid = np.full((len(ys), len(xs)), np.nan)
            for cell, vals in cells.items():
                finite = [v for v in vals if np.isfinite(v)]
                grid[cell] = np.median(finite) if finite else np.nan
            image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", cmap=_CMAP, norm=norm, aspect="auto",
                              interpolation="nearest")
            rects = [Rectangle((ix - 0.5, iy - 0.5), 1, 1) for iy, ix in np.argwhere(bad)]
            if rects:  # a veil under the hatch keeps it visible on dark cells
                ax.add_collection(PatchCollection(rects, facecolor=(1, 1, 1, 0.45), edgecolor="k", hatch="xx",
                                                  linewidth=0.8, gid="failed", zorder=4))
            if grid.size <= 64:
                for (iy, ix), v in np.ndenumerate(grid):
                    if np.isfinite(v):
                        dark = np.dot(_CMAP(norm(v))[:3], (0.299, 0.587, 0.114)) < 0.5 and not bad[iy, ix]
                        box = {"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none", "alpha": 0.85}
                        ax.text(ix, iy, f"{v:.2g}", ha="center", va="center", fontsize=7, zorder=5,
                                color="white" if dark else "black", bbox=box if bad[iy, ix] else None)
            _ticks(ax, "x", xs)
            _ticks(ax, "y", ys)
            ax.set_title(_panel_title(ctx, g), fontsize=9)
        _label_panels(axes, key_label(xk, ctx["labels"]), key_label(yk, ctx["labels"]))
        _colorbar(fig, image, axes, norm, label)
        note = "; hatched: did not complete" if failed.any() else ""
        fig.suptitle(f"{ctx['title']}: {label} over {xk} and {yk}\n"
                     f"({_count_note(failed).removesuffix(': ×')}{note}; grey: no value)")
    return fig


def figure_scatter(ctx: dict, keys: list[tuple[str, str]], metric: str) -> Figure:
    """The draws of two numeric axes in their plane, coloured by ``metric``, one panel per group."""
    ((xk, xscale), (yk, yscale)), table, failed = keys, ctx["table"], ctx["failed"]
    x, y, z = _numbers(table, xk), _numbers(table, yk), _numbers(table, metric)
    norm, label = _norm(z), _metric_label(metric, table, ctx["units"])
    with matplotlib.rc_context(STYLE):
        fig, axes = _grid_panels(len(ctx["groups"]), 3.8, 3.3)
        points = None
        for ax, g in zip(axes, ctx["groups"]):
            sel = g["mask"] & np.isfinite(z)
            points = ax.scatter(x[sel], y[sel], c=z[sel], cmap=_CMAP, norm=norm, s=28, edgecolors="0.3", linewidths=0.4)
            blank = g["mask"] & ~np.isfinite(z)
            if blank.any():
                ax.scatter(x[blank], y[blank], s=28, color="0.82", edgecolors="0.3", linewidths=0.4)
            bad = g["mask"] & failed
            if bad.any():
                ax.scatter(x[bad], y[bad], gid="failed", **FAILED)
            if xscale == "log":
                _log(ax, "x")
            if yscale == "log":
                _log(ax, "y")
            ax.grid(True)
            ax.set_title(_panel_title(ctx, g), fontsize=9)
        _label_panels(axes, key_label(xk, ctx["labels"]), key_label(yk, ctx["labels"]))
        _colorbar(fig, points, axes, norm, label)
        fig.suptitle(f"{ctx['title']}: the draws of {xk} and {yk}, coloured by {label}\n"
                     f"({_count_note(failed)}; grey: no value)")
    return fig


def figure_distributions(ctx: dict) -> Figure:
    """Per group, the distribution of each metric of :data:`DISTRIBUTED`: its ECDF (top) and a box
    plot (bottom); the runs that did not complete are crosses on both."""
    table, failed, grouped = ctx["table"], ctx["failed"], ctx["groups"]
    names = [g["name"] for g in grouped]
    tilt = len(grouped) > 2 and max(map(len, names)) > 10
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(5.2 * len(DISTRIBUTED), 7.4), layout="constrained")
        axes = fig.subplots(2, len(DISTRIBUTED), squeeze=False)
        for col, m in enumerate(DISTRIBUTED):
            v = _numbers(table, m)
            ecdf, box = axes[0, col], axes[1, col]
            data, positions = [], []
            for k, g in enumerate(grouped, 1):
                sel = g["mask"] & np.isfinite(v)
                order = np.argsort(v[sel])
                vals, bad = v[sel][order], failed[sel][order]
                style = {"color": g["color"], "ls": g["ls"], "lw": 1.4}
                if not len(vals):
                    box.text(k, 0.5, "no value", transform=box.get_xaxis_transform(), ha="center", fontsize=7, color="0.4")
                    continue
                level = np.arange(1, len(vals) + 1) / len(vals)
                ecdf.step(np.r_[vals[0], vals], np.r_[0.0, level], where="post", **style)
                data.append(vals)
                positions.append(k)
                if bad.any():
                    ecdf.scatter(vals[bad], level[bad], gid="failed", **FAILED)
                    jitter = 0.12 * np.sin(np.arange(int(bad.sum())) * 2.4)  # crosses that coincide spread a little
                    box.scatter(k + jitter, vals[bad], gid="failed", **FAILED)
            if data:
                parts = box.boxplot(data, positions=positions, widths=0.5, patch_artist=True, manage_ticks=False,
                                    medianprops={"color": "k"}, flierprops={"markersize": 3})
                for patch, k in zip(parts["boxes"], positions):
                    patch.set_facecolor(grouped[k - 1]["color"])
                    patch.set_alpha(0.55)
                if _log_ok(v):
                    _log(ecdf, "x")
                    _log(box, "y")
            else:
                _no_values(ecdf)
                _no_values(box)
            label = _metric_label(m, table, ctx["units"])
            ecdf.set_xlabel(label)
            ecdf.set_ylabel("fraction of runs")
            ecdf.set_ylim(0, 1.02)
            box.set_xticks(range(1, len(grouped) + 1), names, rotation=20 if tilt else 0, ha="right" if tilt else "center")
            box.set_xlim(0.4, len(grouped) + 0.6)
            box.set_xlabel(ctx["heading"])
            box.set_ylabel(label)
        handles = []
        for g in grouped:
            n, n_bad = int(g["mask"].sum()), int((g["mask"] & failed).sum())
            missing = max(int((g["mask"] & ~np.isfinite(_numbers(table, m))).sum()) for m in DISTRIBUTED)
            text = f"{g['legend']}: {n} run{'s' if n != 1 else ''}" + (f", {n_bad} did not complete" if n_bad else "") \
                + (f", {missing} without a value" if missing else "")
            handles.append(Line2D([], [], color=g["color"], ls=g["ls"], lw=1.4, label=text))
        if failed.any():
            handles.append(_failed_handle())
        _legend(fig, None, handles, ctx["heading"], below=True)
        fig.suptitle(f"{ctx['title']}: distributions over the runs ({_count_note(failed)})")
    return fig


def figure_groups(ctx: dict) -> Figure:
    """Without a numeric axis: each metric of each group, one point a run and a bar at the median."""
    table, failed, grouped = ctx["table"], ctx["failed"], ctx["groups"]
    metrics = _metrics(table)
    rows = np.arange(len(grouped))[::-1]  # the first group on top
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(7.5, 1.2 + len(metrics) * (0.9 + 0.35 * len(grouped))), layout="constrained")
        axes = fig.subplots(len(metrics), 1, squeeze=False)[:, 0]
        for ax, m in zip(axes, metrics):
            v = _numbers(table, m)
            pos = np.full(len(table), np.nan)
            for row, g in zip(rows, grouped):
                pos[g["mask"]] = row
                vals = v[g["mask"] & np.isfinite(v)]
                spread = 0.15 * np.sin(np.arange(len(vals)) * 2.4) if len(vals) > 1 else np.zeros(len(vals))
                ax.scatter(vals, row + spread, s=22, color=g["color"], alpha=0.7, linewidths=0)
                if len(vals):
                    ax.plot([np.median(vals)] * 2, [row - 0.3, row + 0.3], color=g["color"], lw=2.5)
            _mark_failed(ax, pos, v, failed, horizontal=True)
            if not np.isfinite(v).any():
                _no_values(ax)
                ax.set_xticks([])
            elif _log_ok(v):
                _log(ax, "x")
            ax.set_yticks(rows, [g["name"] for g in grouped])
            ax.set_ylim(-0.6, len(grouped) - 0.4)
            ax.set_ylabel(ctx["heading"])
            ax.set_xlabel(_metric_label(m, table, ctx["units"]))
        handles = [Line2D([], [], color="0.3", lw=2.5, label="median of a group")]
        if failed.any():
            handles.append(_failed_handle())
        axes[0].legend(handles=handles, loc="best")
        fig.suptitle(f"{ctx['title']}: metrics per group ({_count_note(failed)})")
    return fig


def figures(study, table: pd.DataFrame) -> list[tuple[str, Figure, str]]:
    """The figures that fit the study's shape: ``(file stem, figure, caption)``."""
    if len(table) == 0:
        return []
    ctx = context(study, table)
    numeric, drawn = ctx["numeric"], ctx["drawn"]
    by = f", one colour per {ctx['heading']}" if ctx["heading"] else ""
    note = f" {ctx['note'][0].upper()}{ctx['note'][1:]}." if ctx["note"] else ""
    out = []
    if not numeric:
        out.append(("metrics_by_group", figure_groups(ctx), f"Metrics of every run per group{by}; a bar marks each "
                    f"group's median, a cross a run that did not complete.{note}"))
    elif len(numeric) == 2 and not drawn:
        keys = (numeric[0][0], numeric[1][0])
        for m in DISTRIBUTED:
            out.append((f"heatmap_{m}", figure_heatmap(ctx, keys, m),
                        f"{m} over {keys[0]} and {keys[1]}, one panel per {ctx['heading'] or 'group'}; hatched cells hold runs "
                        f"that did not complete.{note}"))
    else:
        if len(numeric) == 2:
            out.append(("scatter_rms_e1_last10s", figure_scatter(ctx, numeric, "rms_e1_last10s"),
                        f"The draws of {numeric[0][0]} and {numeric[1][0]} coloured by rms_e1_last10s, one panel per "
                        f"{ctx['heading'] or 'group'}; "
                        f"a cross marks a run that did not complete.{note}"))
        spread = drawn or len(numeric) > 1 or bool(ctx["note"])  # other keys vary along the axis: show their spread
        for key, scale in numeric:
            how = ", their median and 25-75 % band over bins of the axis" if spread else " joined by lines"
            out.append((f"metrics_vs_{_stem(key)}", figure_against(ctx, key, scale, spread),
                        f"Metrics against {key} on a {scale} axis{by}: every run{how}; a cross marks a run that "
                        f"did not complete.{note}"))
    if drawn:
        out.append(("distributions", figure_distributions(ctx),
                    f"Distributions of {' and '.join(DISTRIBUTED)}{by}: ECDFs (top) and box plots (bottom); "
                    f"a cross marks a run that did not complete.{note}"))
    return out


# --- the page ------------------------------------------------------------------------------


def _vary_text(v) -> str:
    if v.values is not None:
        what = f"values {', '.join(_text(x) for x in v.values)}"
    elif v.num is not None:
        what = f"{v.num} points from {v.range[0]:g} to {v.range[1]:g} ({v.scale})"
    else:
        what = f"drawn in [{v.range[0]:g}, {v.range[1]:g}] ({v.scale})"
    return what + (" (each: every design point runs with each)" if v.each else "")


def _design_text(study, n: int) -> str:
    if study.design == "grid":
        sizes = " × ".join(str(len(v.grid())) for v in study.vary)
        return f"grid of {sizes} = {n} runs" if len(study.vary) > 1 else f"grid of {n} runs"
    return f"{study.design} design, {study.samples} sample(s) from seed {study.seed}, {n} runs"


def _median(v: np.ndarray) -> str:
    v = v[np.isfinite(v)]
    return _text(float(np.median(v))) if len(v) else "–"


def _unit(ctx: dict, metric: str) -> str:
    """`` (unit)`` where the base experiment names the metric's unit, else nothing."""
    unit = ctx["units"].get(metric, "")
    return f" ({html.escape(unit)})" if unit and "[" not in unit else ""


def _summary(study, ctx: dict) -> str:
    """The design, the runs and how many did not complete, and per group the medians of the completed runs."""
    table, failed, grouped = ctx["table"], ctx["failed"], ctx["groups"]
    statuses = table["status"].map(_text).value_counts() if "status" in table.columns else pd.Series(dtype=int)
    kinds = ", ".join(f"{int(c)} {html.escape(s)}" for s, c in statuses.items() if s != "ok")
    tracks = table["tracking"] if "tracking" in table.columns else pd.Series([], dtype=bool)
    tracking = int(tracks.map(lambda v: isinstance(v, (bool, np.bool_)) and bool(v)).sum())
    fixed = ", ".join(f"<code>{html.escape(k)} = {html.escape(_text(v))}</code>" for k, v in study.set) or "none"
    varied = "".join(f"<li><code>{html.escape(v.key)}</code>: {html.escape(_vary_text(v))}</li>" for v in study.vary)
    failed_text = (f"<span class='bad'>{int(failed.sum())} of {len(table)} runs did not complete</span> ({kinds})"
                   if failed.any() else f"all {len(table)} runs completed")
    rms, umax = _numbers(table, "rms_e1_last10s"), _numbers(table, "max_abs_u")
    rows = "".join(
        f"<tr><td>{html.escape(g['name'])}</td><td>{int(g['mask'].sum())}</td>"
        f"<td class='{'bad' if (failed & g['mask']).any() else ''}'>{int((failed & g['mask']).sum())}</td>"
        f"<td>{_median(rms[g['mask'] & ~failed])}</td><td>{_median(umax[g['mask'] & ~failed])}</td></tr>"
        for g in grouped
    )
    head = (f"<th>{html.escape(ctx['heading'] or 'runs')}</th><th>runs</th><th>did not complete</th>"
            f"<th>median rms_e1_last10s{_unit(ctx, 'rms_e1_last10s')}<br>of the completed runs</th>"
            f"<th>median max_abs_u{_unit(ctx, 'max_abs_u')}<br>of the completed runs</th>")
    return f"""<p>Base experiment <code>{html.escape(study.base)}</code>; {html.escape(_design_text(study, len(table)))};
{failed_text}; {tracking} of {len(table)} track (see <code>docs/outputs.md</code>).
Fixed: {fixed}.</p>
<ul>{varied}</ul>
<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"""


def _cell(column: str, v) -> str:
    if column == "tracking" and isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    return _text(v)


def _table(table: pd.DataFrame, units: dict[str, str], failed: np.ndarray) -> str:
    """``table``'s rows as HTML (the long ``message`` last), the status of a run that did not complete marked."""
    cols = [c for c in table.columns if c != "message"] + (["message"] if "message" in table.columns else [])
    head = "".join(f"<th class='{'left' if c == 'message' else ''}'>{html.escape(c)}"
                   + (f"<br>({html.escape(units[c])})" if units.get(c) else "") + "</th>" for c in cols)
    body = []
    for bad, (_, row) in zip(failed, table.iterrows()):
        cells = "".join(
            f"<td class='{'bad' if c == 'status' and bad else ('left' if c == 'message' else '')}'>"
            f"{html.escape(_cell(c, row[c]))}</td>" for c in cols)
        body.append(f"<tr class='{'failed' if bad else ''}'>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


_STYLE = """body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; font-size: 0.85em; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: right; white-space: nowrap; }
th { background: #f3f3f3; } td.left, th.left { text-align: left; } tr.failed { background: #fdecec; }
td.left { white-space: normal; min-width: 18em; max-width: 40em; overflow-wrap: anywhere; }
.bad { color: #b00; font-weight: bold; } .wide { overflow-x: auto; }
img { max-width: 100%; border: 1px solid #ddd; } figure { margin: 2em 0; } figcaption { color: #555; }"""

_CHECK_IMAGES = """<script>
window.addEventListener("load", function () {
  var images = document.images, broken = 0;
  for (var i = 0; i < images.length; i++) { if (!images[i].complete || images[i].naturalWidth === 0) { broken++; } }
  document.body.setAttribute("data-images", images.length + " images, " + broken + " broken");
});
</script>"""


def _save(fig: Figure, stem: Path, pdf: bool) -> list[Path]:
    if pdf:
        return plotting.save(fig, stem)
    with matplotlib.rc_context(STYLE):
        fig.savefig(stem.with_suffix(".png"))
    return [stem.with_suffix(".png")]


def _kept_note(study) -> str:
    if not getattr(study, "keep", ()):
        return ""
    names = ", ".join(html.escape(n) for n in study.keep)
    return (f" The kept signals ({names}) of every run: <code>signals.zarr</code>, which "
            "<code>xarray.open_zarr</code> opens.")


def write(out: Path, study, table: pd.DataFrame, *, pdf: bool = True) -> list[Path]:
    """Write ``out/index.html`` and its figures (PNG, and PDF unless ``pdf`` is false); returns
    the files written.

    ``table`` is the study's table (one row per run, the columns of :func:`fuzzydob.studies.table`);
    ``runs.csv``, ``runs.parquet`` and ``study.toml`` are expected beside the page, which links them.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = table.reset_index(drop=True)
    units = _units(study)
    failed = _failed(table)
    written, figs = [], []
    for stem, fig, caption in figures(study, table):
        written += _save(fig, out / stem, pdf)
        img = f"<img src='{stem}.png' alt='{html.escape(caption, quote=True)}'>"
        if pdf:
            figs.append(f"<figure><a href='{stem}.pdf'>{img}</a><figcaption>{html.escape(caption)} "
                        f"(<a href='{stem}.pdf'>PDF</a>)</figcaption></figure>")
        else:
            figs.append(f"<figure>{img}<figcaption>{html.escape(caption)}</figcaption></figure>")

    key_cols = [c for c in ("run", *study.keys, "status", "t_end", "message") if c in table.columns]
    failures = ""
    if failed.any():
        shown = table.loc[failed, key_cols].head(HEAD_ROWS)
        more = f" (the first {HEAD_ROWS}; all in runs.csv)" if failed.sum() > HEAD_ROWS else ""
        failures = (f"<h2>Runs that did not complete</h2><p>{int(failed.sum())} run(s){more}.</p>"
                    f"<div class='wide'>{_table(shown, units, np.ones(len(shown), bool))}</div>")
    head_note = f"the first {HEAD_ROWS} of {len(table)}" if len(table) > HEAD_ROWS else f"all {len(table)}"
    title = f"Study of {_title(study)}: {study.design}, {len(table)} runs"
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>fuzzydob: {html.escape(title)}</title>
<style>
{_STYLE}
</style></head><body>
<h1>{html.escape(title)}</h1>
<h2>Summary</h2>{_summary(study, context(study, table)) if len(table) else "<p>The study has no runs.</p>"}
<p>Every run: <a href="runs.csv">runs.csv</a>, <a href="runs.parquet">runs.parquet</a>; the study (its base
experiment in full): <a href="study.toml">study.toml</a>.{_kept_note(study)}</p>
<h2>Figures</h2>{''.join(figs) or "<p>No figure: the study has no runs.</p>"}
{failures}
<h2>Runs</h2><p>{head_note[0].upper()}{head_note[1:]} runs, in design order; a red status marks a run that did not complete.</p>
<div class='wide'>{_table(table.head(HEAD_ROWS), units, failed[:HEAD_ROWS])}</div>
{_CHECK_IMAGES}
</body></html>
"""
    (out / "index.html").write_text(page, encoding="utf-8")
    return [*written, out / "index.html"]
