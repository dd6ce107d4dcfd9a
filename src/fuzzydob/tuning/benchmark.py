"""The benchmark of every disturbance observer on the field's plants, each tuned alike.

A benchmark file (``benchmarks/benchmark.toml``) names the plants (an experiment file each, whose
disturbance is the class ``dead-zone``, with the effort bound ``U``, the reference amplitudes and
the class ``jump`` as a disturbance table), the observers (a table and the gains tuned with it),
the optimiser seeds and one budget of runs.  For every plant, class, observer and seed,
:func:`run` writes the experiment (``experiments/``) and tunes it with :func:`fuzzydob.tuning.tune`:
the same number of runs for every observer (a design with more gains gets fewer generations), the
constraint ``max_abs_u <= U`` (``U`` is also the actuator's ``u_max``), the objective
``rms_e1_last10s`` at its worst over the amplitudes.  The leaderboard gives, per plant and class,
each observer's best over the seeds and the spread between its seeds (``docs/benchmark.md``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import tomli_w

from ..io import config
from ..studies.spec import StudyError

CLASSES = ("dead-zone", "jump")
OBJECTIVE = "rms_e1_last10s"
COLUMNS = ("plant", "class", "observer", "seed", "feasible", "objective", "max_abs_u", "runs", "gains")


def load(path: str | Path, quick: bool = False, plants: list[str] | None = None) -> dict:
    """The benchmark file's tables, checked, with ``[quick]`` applied and ``plants`` kept."""
    path = Path(path)
    data = config.read_toml(path, "benchmark file")
    for key in ("benchmark", "observers", "plant"):
        if key not in data:
            raise StudyError(f"benchmark file: missing the [{key}] table")
    b = dict(data["benchmark"])
    for i, p in enumerate(data["plant"]):
        missing = [k for k in ("name", "file", "U", "amplitudes", "jump") if k not in p]
        if missing:
            raise StudyError(f"plant[{i}]: missing key(s) {', '.join(missing)}")
        if not (path.parent / p["file"]).is_file():
            raise StudyError(f"plant[{i}].file: no such file {p['file']!r} (relative to {path.name})")
    names = [p.get("name") for p in data["plant"]]
    chosen = list(names)
    if quick:
        q = data.get("quick", {})
        b.update({k: v for k, v in q.items() if k != "plants"})
        chosen = q.get("plants", names)
    if plants:  # named plants replace the file's (or [quick]'s) choice
        unknown = [p for p in plants if p not in names]
        if unknown:
            raise StudyError(f"--plant: no plant {unknown[0]!r} in {path.name}; the plants are {', '.join(names)}")
        chosen = list(plants)
    for cls in b.get("classes", CLASSES):
        if cls not in CLASSES:
            raise StudyError(f"benchmark.classes: must be among {', '.join(CLASSES)}, got {cls!r}")
    for obs in b.get("observers", ()):
        if obs not in data["observers"]:
            raise StudyError(f"benchmark.observers: {obs!r} has no [observers.{obs}] table")
    plants_data = [dict(p, file=str((path.parent / p["file"]).resolve())) for p in data["plant"] if p["name"] in chosen]
    return {"benchmark": b, "observers": data["observers"], "plants": plants_data, "source": str(path)}


def experiment(plant: dict, cls: str, observer: dict, t_final: float) -> dict:
    """The experiment of ``plant`` under disturbance class ``cls`` with ``observer``'s table."""
    data = config.read_toml(plant["file"], "benchmark plant")
    if cls == "jump":
        data["disturbance"] = plant["jump"]
    data["observer"] = dict(observer["table"])
    data.setdefault("actuator", {})["u_max"] = float(plant["U"])
    data.setdefault("simulation", {})["t_final"] = float(t_final)
    config.from_dict(data)  # checked before anything runs
    return data


def tuning(experiment_file: Path, plant: dict, observer: dict, b: dict, seed: int) -> dict:
    """The tune file of one tuning: the same budget, constraint and objective for every observer."""
    return {"tune": {"base": str(experiment_file), "objective": OBJECTIVE, "aggregate": "worst",
                     "constraints": [f"max_abs_u <= {float(plant['U'])!r}"], "seed": int(seed),
                     "budget": int(b["budget"]), "popsize": int(b["popsize"]), "gain": list(observer["gains"]),
                     "vary": [{"key": "reference.parameters.A", "values": [float(a) for a in plant["amplitudes"]]}]}}


def run(spec: dict, out: Path, workers: int | None = None, say: Callable[[str], None] = lambda m: None) -> list[dict]:
    """Every tuning of ``spec`` (:func:`load`) into ``out``; returns one row per tuning."""
    from .. import tuning as tuning_mod

    b = spec["benchmark"]
    out = Path(out)
    (out / "experiments").mkdir(parents=True, exist_ok=True)
    todo = [(p, c, o) for p in spec["plants"] for c in b.get("classes", CLASSES) for o in b["observers"]]
    total = len(todo) * len(b["seeds"])
    rows = []
    for plant, cls, obs in todo:  # one experiment file, tuned once per seed
        name = f"{plant['name']}-{cls}-{obs}"
        path = out / "experiments" / f"{name}.toml"
        path.write_text(tomli_w.dumps(experiment(plant, cls, spec["observers"][obs], b["t_final"])))
        for seed in b["seeds"]:
            say(f"benchmark: tuning {len(rows) + 1} of {total}, {name}, seed {seed} ...")
            res = tuning_mod.tune(tuning(path, plant, spec["observers"][obs], b, seed), out / "tunings" / name / f"seed-{seed}",
                                  workers=workers, report=False, progress=lambda m: None)
            rows.append({"plant": plant["name"], "class": cls, "observer": obs, "seed": seed, "feasible": bool(res.feasible),
                         "objective": float(res.objective), "max_abs_u": _worst(res, "max_abs_u"), "runs": len(res.history),
                         "gains": ", ".join(f"{k} = {v:.4g}" for k, v in res.gains.items())})
    return rows


def _worst(res, metric: str) -> float:
    """The tuned gains' worst ``metric`` over the scenarios (the comparison's tuned rows)."""
    tuned = res.comparison[res.comparison["gains"] == "tuned"]
    return float(tuned[metric].max()) if len(tuned) else math.nan


def leaderboard(rows: list[dict]) -> Any:
    """Per plant, class and observer: the best objective over the seeds (infeasible tunings count
    as missing), the spread between the seeds, how many met the bound and the runs each cost."""
    import pandas as pd

    t = pd.DataFrame.from_records(rows, columns=COLUMNS)
    ok = t[t["feasible"]]
    g = t.groupby(["plant", "class", "observer"], sort=False)
    board = g.agg(seeds=("seed", "size"), feasible=("feasible", "sum"), runs=("runs", "max")).reset_index()
    best = ok.groupby(["plant", "class", "observer"], sort=False)["objective"].agg(["min", "max"]).reset_index()
    board = board.merge(best, on=["plant", "class", "observer"], how="left").rename(columns={"min": "best", "max": "worst_seed"})
    board["spread"] = board["worst_seed"] - board["best"]
    board["rank"] = board.groupby(["plant", "class"])["best"].rank(method="min")
    # the winner's margin: how far the runner-up's best is above it, against the larger of their
    # two spreads (a margin within the seeds' spread is no clear win)
    board["margin"] = math.nan
    board["clear"] = False
    for _, grp in board.groupby(["plant", "class"], sort=False):
        ranked = grp.dropna(subset=["best"]).sort_values("best")
        if len(ranked) >= 2:
            first, second = ranked.index[0], ranked.index[1]
            margin = float(board.loc[second, "best"] - board.loc[first, "best"])
            board.loc[first, "margin"] = margin
            board.loc[first, "clear"] = margin > max(board.loc[first, "spread"], board.loc[second, "spread"])
    return board


def write(folder: Path, rows: list[dict]) -> Any:
    """``tunings.csv`` (one row per tuning), ``leaderboard.csv``, ``leaderboard.md`` and the figure
    ``leaderboard.png``/``.pdf`` into ``folder``; returns the leaderboard."""
    import pandas as pd

    from ..report.plotting import save

    folder = Path(folder)
    pd.DataFrame.from_records(rows, columns=COLUMNS).to_csv(folder / "tunings.csv", index=False)
    board = leaderboard(rows)
    board.to_csv(folder / "leaderboard.csv", index=False)
    (folder / "leaderboard.md").write_text(markdown(board))
    save(figure(board), folder / "leaderboard")
    return board


def markdown(board) -> str:
    lines = ["# The observers on the field's plants, each tuned alike", "",
             "| plant | class | observer | best rms e1 (last 10 s) | spread over the seeds | feasible seeds | runs per tuning | rank "
             "| winner's margin |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in board.itertuples():
        best = "none met the bound" if math.isnan(r.best) else f"{r.best:.4g}"
        spread = "" if math.isnan(r.spread) else f"{r.spread:.3g}"
        rank = "" if math.isnan(r.rank) else f"{int(r.rank)}"
        margin = "" if math.isnan(r.margin) else f"{r.margin:.3g} ({'clear' if r.clear else 'within the spread'})"
        lines.append(f"| {r.plant} | {r._2} | {r.observer} | {best} | {spread} | {r.feasible} of {r.seeds} | {r.runs} | {rank} "
                     f"| {margin} |")
    return "\n".join(lines) + "\n"


def figure(board):
    """Each observer's best objective (the dot) and the range over its seeds (the bar), per plant
    and class, on a log scale."""
    import matplotlib
    import matplotlib.pyplot as plt
    import numpy as np

    from ..report.plotting import OBSERVER_STYLE, STYLE

    groups = list(dict.fromkeys(zip(board["plant"], board["class"])))
    observers = list(dict.fromkeys(board["observer"]))
    with matplotlib.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(max(6.0, 1.4 * len(groups) + 2.5), 4.2), layout="constrained")
        width = 0.7 / max(1, len(observers))
        for j, obs in enumerate(observers):
            sub = board[board["observer"] == obs].set_index(["plant", "class"])
            best = np.array([sub.loc[g, "best"] if g in sub.index else np.nan for g in groups], dtype=float)
            worst = np.array([sub.loc[g, "worst_seed"] if g in sub.index else np.nan for g in groups], dtype=float)
            color = OBSERVER_STYLE.get(obs, ("0.5",))[0]
            x = np.arange(len(groups)) + (j - (len(observers) - 1) / 2) * width
            ax.vlines(x, best, worst, color=color, lw=1.5)
            ax.plot(x, best, "o", color=color, ms=5, label=obs)
        ax.set_xticks(np.arange(len(groups)), [f"{p}\n{c}" for p, c in groups], fontsize=8)
        ax.set_xlim(-0.6, len(groups) - 0.4)
        ax.set_yscale("log")
        ax.set_ylabel("rms $e_1$ (last 10 s), worst amplitude")
        ax.set_title("Each observer tuned with the same runs and effort bound\n(dot: the best seed; bar: up to the worst)",
                     fontsize=9)
        ax.legend(loc="best", fontsize=8)
    return fig
