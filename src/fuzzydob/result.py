"""The result of one simulation: recorded time, named signals, status."""

from __future__ import annotations

import csv
import enum
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import pandas
    from matplotlib.figure import Figure


class Status(enum.Enum):
    """How a run ended."""

    OK = "ok"
    DIVERGED = "diverged"
    SINGULAR_GAIN = "singular-gain"
    STEP_TOO_SMALL = "step-too-small"
    CHATTERING = "chattering"


#: Columns of ``trajectory.csv`` beyond ``t``, the states ``x1..xn`` and the errors ``e1..en``
#: (with an actuator, ``u_applied`` follows ``u``, and its state ``u_a`` comes last).
CSV_SIGNALS = ("y", "y_d", "e_f", "u", "d", "D", "d_hat", "w_norm", "k", "k_dot", "branch")


@dataclass(frozen=True, eq=False)
class Result:
    """Recorded signals of one run, one row per record time.

    ``result["e1"]`` (or any name in :attr:`names`) is a column; ``result.t`` the times.
    ``y`` is an alias of ``x1``.  A run that stopped early keeps what it recorded, and
    :attr:`status`, :attr:`message` and :attr:`t_end` say where and why.
    :meth:`to_csv` writes the run, :meth:`to_pandas` tabulates it and :meth:`plot` draws it.
    A run of the adaptive method ``dopri5`` also has :attr:`stats` (``n_rhs``, ``n_steps``,
    ``n_rejected``, ``n_events``) and :attr:`events` (its located events, as columns; written by
    :meth:`events_to_csv`); for the fixed-step methods both are ``None``.
    """

    t: np.ndarray
    data: np.ndarray
    names: tuple[str, ...]
    status: Status
    message: str
    t_end: float
    switch_events: int
    final_state: np.ndarray
    loop: Any
    settings: Any
    stats: dict | None = None
    events: dict | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "y":
            name = "x1"
        try:
            return self.data[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no signal {name!r}; available: {', '.join(self.names)}") from None

    def __contains__(self, name: str) -> bool:
        return name == "y" or name in self.names

    @property
    def ok(self) -> bool:
        return self.status is Status.OK

    @property
    def n(self) -> int:
        return self.loop.n

    def csv_columns(self) -> list[str]:
        n = self.n
        lead = ["t", *(f"x{i + 1}" for i in range(n))]
        errors = [f"e{i + 1}" for i in range(n)]
        estimate = [f"x{i + 1}_hat" for i in range(self.loop.sizes["x_hat"])]  # output feedback only
        extra = [*self.loop.disturbance.state_names, *self.loop.observer.state_names, *estimate]
        signals = list(CSV_SIGNALS[2:])
        actuator = self.loop.actuator
        if actuator is not None:  # what the plant gets, beside what the controller commands
            signals.insert(signals.index("u") + 1, "u_applied")
            extra += actuator.state_names
        return [*lead, *CSV_SIGNALS[:2], *errors, *signals, *extra]

    def events_to_csv(self, path: str | Path) -> None:
        """Write ``events.csv``: one row per located event of the adaptive solver (``t``, ``guard``,
        ``regime_before``, ``regime_after``, ``kind``: crossing, sliding-entry, sliding-exit or
        at-step-start)."""
        if self.events is None:
            raise ValueError("events: only a run of the adaptive method dopri5 locates events")
        cols = ("t", "guard", "regime_before", "regime_after", "kind")
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for row in zip(*(self.events[c] for c in cols)):
                w.writerow([repr(float(row[0])), *row[1:]])

    def to_csv(self, path: str | Path) -> None:
        """Write ``trajectory.csv``: a header row, then one row per record time."""
        cols = self.csv_columns()
        table = np.column_stack([self.t if c == "t" else self[c] for c in cols]) if len(self.t) else np.zeros((0, len(cols)))
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            # an empty cell for a value that does not exist (k, k_dot without a state-dependent gain)
            w.writerows([["" if v != v else repr(float(v)) for v in row] for row in table])

    def to_pandas(self) -> pandas.DataFrame:
        """The columns of ``trajectory.csv`` as a data frame, one row per record time.

        Returns
        -------
        pandas.DataFrame
            Columns :meth:`csv_columns`, in that order.  As in python-control's
            ``TimeResponseData.to_pandas``, the time is a column (named ``t`` here, as in
            ``trajectory.csv``) and the index is the default ``RangeIndex``.

        Raises
        ------
        ImportError
            If pandas, which fuzzydob does not depend on, is not installed.
        """
        try:
            import pandas
        except ImportError as err:
            raise ImportError("Result.to_pandas needs pandas: pip install pandas") from err
        return pandas.DataFrame({c: self.t if c == "t" else self[c] for c in self.csv_columns()})

    def plot(self, kind: str = "summary", title: str | None = None, **kw) -> Figure:
        """Draw the run on a new figure.

        Parameters
        ----------
        kind : {"summary", "outputs"}
            ``"summary"``: the one-page summary that ``fuzzydob run`` saves
            (:func:`~fuzzydob.report.plotting.figure_run`); ``"outputs"``: the output against the
            reference, and ``|e_1|`` (:func:`~fuzzydob.report.plotting.figure_outputs`).
        title : str, optional
            The figure's title; by default the observer's name.
        **kw
            Passed on to the figure function: ``labels``, a :class:`~fuzzydob.report.labels.Labels`.

        Returns
        -------
        matplotlib.figure.Figure
            A figure outside pyplot: write it with ``savefig`` or :func:`~fuzzydob.report.plotting.save`.
        """
        from .report import plotting  # here, so that importing fuzzydob does not import matplotlib

        title = f"{self.loop.observer.kind} observer" if title is None else title
        if kind == "summary":
            return plotting.figure_run(self, title, **kw)
        if kind == "outputs":
            return plotting.figure_outputs({self.loop.observer.kind: self}, title, **kw)
        raise ValueError(f"kind: must be 'summary' or 'outputs', got {kind!r}")
