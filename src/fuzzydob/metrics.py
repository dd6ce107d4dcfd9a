"""Scalar performance measures of a :class:`~fuzzydob.result.Result`.

All are computed on the record grid (``record_dt``), integrals by the trapezoidal rule, except
``switch_events``, which the integrator counts at every step.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from .engine.solvers.batch import Reduction

if TYPE_CHECKING:
    from .result import Result


def _trapz(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.trapezoid(y, t)) if len(t) > 1 else 0.0


#: A run tracks when it completed and its largest ``|e1|`` over the final window is at most this
#: fraction of the reference's peak ``|y_d|`` over the run (see ``docs/outputs.md``).
TRACKING_FRACTION = 0.2


def tracking_bound(peak_y_d: float) -> float:
    """The largest ``|e1|`` over the final window that still tracks: :data:`TRACKING_FRACTION`
    of the peak ``|y_d|`` (with a zero reference: of 1)."""
    return TRACKING_FRACTION * (peak_y_d if peak_y_d > 0 else 1.0)


def tracks(status_ok: bool, max_abs_e1_last: float, peak_y_d: float) -> bool:
    """The tracking verdict: completed, and ``max |e1|`` over the final window at most
    :func:`tracking_bound`."""
    return bool(status_ok and np.isfinite(max_abs_e1_last) and max_abs_e1_last <= tracking_bound(peak_y_d))


def left_band_at(result: Result) -> float | None:
    """The time from which ``|e1|`` stays above :func:`tracking_bound` (a non-finite ``e1``
    counts as above) to the end of the record: where a run that does not track left the band for
    good, whatever a figure's axes show.  ``None`` when the last recorded row is within the band
    (or nothing was recorded)."""
    t = result.t
    if not len(t):
        return None
    inside = np.flatnonzero(np.abs(result["e1"]) <= tracking_bound(float(np.max(np.abs(result["y_d"])))))
    if len(inside) and inside[-1] == len(t) - 1:
        return None
    return float(t[inside[-1] + 1]) if len(inside) else float(t[0])


def metrics(result: Result, window: float = 10.0) -> dict[str, float | int | str]:
    """Tracking and effort measures; ``window`` is the final interval for the ``last`` ones.

    ``rms_e1_last10s`` and ``max_abs_e1_last10s`` keep their names whatever the window
    (``window`` is reported beside them).  For a run that stopped early the window ends at
    the last recorded row; an empty record (a run that stopped at ``t = 0``) gives NaN for every
    measure but ``switch_events``.  ``tracking`` is the verdict of :func:`tracks`.  Every key is
    described in ``docs/outputs.md``.
    """
    _check_window(window)
    t, e1, u = result.t, result["e1"], result["u"]
    if len(t) == 0:
        nan = float("nan")
        measures = dict(rms_e1_last10s=nan, max_abs_e1_last10s=nan, iae_e1=nan, max_abs_u=nan, control_energy=nan,
                        final_D_error=nan)
        x_hat = None if getattr(result.loop, "state_observer", None) is None else (nan, nan)
        if getattr(result.loop, "actuator", None) is not None:
            measures.update(max_abs_u_applied=nan, time_saturated=nan)
        return _assembled(*_told(result), window, measures, x_hat, peak_y_d=nan, tracking=False)
    last = t >= t[-1] - window - 1e-12
    measures = dict(
        rms_e1_last10s=float(np.sqrt(np.mean(e1[last] ** 2))),
        max_abs_e1_last10s=float(np.max(np.abs(e1[last]))),
        iae_e1=_trapz(np.abs(e1), t),
        max_abs_u=float(np.max(np.abs(u))),
        control_energy=_trapz(u**2, t),
        final_D_error=float(result["d_hat"][-1] - result["D"][-1]),
    )
    actuator = getattr(result.loop, "actuator", None)
    if actuator is not None:  # what the plant got, and how long the command asked for more than u_max
        measures.update(max_abs_u_applied=float(np.max(np.abs(result["u_applied"]))),
                        time_saturated=_trapz(actuator.saturated(u).astype(float), t))
    x_hat = None
    if getattr(result.loop, "state_observer", None) is not None:  # output feedback: how far the estimate is from the state
        err = np.max([np.abs(result[f"x{i + 1}_hat"] - result[f"x{i + 1}"]) for i in range(result.loop.n)], axis=0)
        x_hat = (float(np.max(err)), float(np.max(err[last])))
    return _assembled(*_told(result), window, measures, x_hat, peak_y_d=float(np.max(np.abs(result["y_d"]))))


def _told(result: Result) -> tuple:
    """What :func:`_assembled` takes of a result besides its record."""
    return result.status.value, result.message, result.t_end, result.switch_events, result.stats, result.ok


def _check_window(window: float) -> None:
    if not (np.isfinite(window) and window > 0):
        raise ValueError(f"window: must be > 0, got {window}")


def _assembled(status: str, message: str, t_end: float, switch_events: int, stats: dict | None, ok: bool,
               window: float, measures: dict, x_hat: tuple | None, peak_y_d: float,
               tracking: bool | None = None) -> dict[str, float | int | str]:
    """The dict of :func:`metrics`, in its order, from what a run says of itself (its status's
    value, message, end, switches, solver counts, whether it completed) and the measures of its
    record."""
    out: dict[str, float | int | str] = {"status": status, "message": message, "t_end": t_end, "window": window}
    out.update((k, measures[k]) for k in ("rms_e1_last10s", "max_abs_e1_last10s", "iae_e1", "max_abs_u", "control_energy"))
    out.update((k, measures[k]) for k in ("max_abs_u_applied", "time_saturated") if k in measures)  # with an actuator
    out["switch_events"] = switch_events
    out["final_D_error"] = measures["final_D_error"]
    if x_hat is not None:
        out.update(max_abs_x_hat_error=x_hat[0], max_abs_x_hat_error_last10s=x_hat[1])
    out.update(stats or {})  # the adaptive solver's work: n_rhs, n_steps, n_rejected, n_events
    out["tracking"] = tracks(ok, out["max_abs_e1_last10s"], peak_y_d) if tracking is None else tracking
    return out


# --- the compiled twin, for studies ----------------------------------------------------------

#: The signals :func:`reduce_record` reads, in the order of its ``cols``; then ``u_applied`` (an
#: actuator's; -1 without one) and the pairs ``x_i, x_i_hat`` (a state observer's; none without one).
RECORD_COLUMNS = ("e1", "u", "y_d", "d_hat", "D")
#: What :func:`reduce_record` writes, in order (the last four NaN where the loop has no actuator,
#: or no state observer).
RECORD_MEASURES = ("rms_e1_last10s", "max_abs_e1_last10s", "iae_e1", "max_abs_u", "control_energy", "final_D_error",
                   "peak_y_d", "max_abs_u_applied", "time_saturated", "max_abs_x_hat_error", "max_abs_x_hat_error_last10s")


def record_columns(loop) -> np.ndarray:
    """The ``cols`` of :func:`reduce_record` for a record of ``loop`` (its columns ``t``, states, signals)."""
    names = ("t", *loop.state_names, *loop.signal_names)
    cols = [names.index(k) for k in RECORD_COLUMNS]
    cols.append(names.index("u_applied") if getattr(loop, "actuator", None) is not None else -1)
    if getattr(loop, "state_observer", None) is not None:
        for i in range(loop.n):
            cols += [names.index(f"x{i + 1}"), names.index(f"x{i + 1}_hat")]
    return np.array(cols, dtype=np.int64)


def record_params(loop, window: float) -> np.ndarray:
    """The ``params`` of :func:`reduce_record`: the window, and the actuator's saturation level
    (infinite without one: :meth:`~fuzzydob.Actuator.saturated` is then false everywhere)."""
    actuator = getattr(loop, "actuator", None)
    u_max = math.inf if actuator is None or actuator.u_max is None else float(actuator.u_max)
    return np.array([float(window), u_max])


def _columns_fit(cols: np.ndarray, width: int) -> bool:
    """Whether ``cols`` is a :func:`record_columns` of a record ``width`` columns wide."""
    return (cols.ndim == 1 and cols.size >= 6 and cols.size % 2 == 0 and bool(np.all((cols[:5] >= 0) & (cols[:5] < width)))
            and bool(np.all((cols[5:] >= -1) & (cols[5:] < width))) and bool(np.all(cols[6:] >= 0)))


def reduced(loop, out: np.ndarray) -> tuple[dict, tuple | None]:
    """``(measures, x_hat)`` of :func:`_assembled` from what :func:`reduce_record` wrote for a
    run of ``loop``: the keys :func:`metrics` gives that loop, no others."""
    values = dict(zip(RECORD_MEASURES, map(float, out)))
    measures = {k: values[k] for k in RECORD_MEASURES[:7]}
    if getattr(loop, "actuator", None) is not None:
        measures.update(max_abs_u_applied=values["max_abs_u_applied"], time_saturated=values["time_saturated"])
    x_hat = None
    if getattr(loop, "state_observer", None) is not None:
        x_hat = (values["max_abs_x_hat_error"], values["max_abs_x_hat_error_last10s"])
    return measures, x_hat


@njit(cache=True, nogil=True)
def _block_sum(a, lo, n):
    """The sum of ``a[lo : lo + n]``, ``n <= 128``, as numpy's pairwise summation does a block: a
    plain sum under 8 numbers, else 8 running sums combined pairwise and the rest added."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    whole = n - n % 8
    while i < whole:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise_sum(a, lo, n):
    """``a[lo : lo + n].sum()`` as numpy sums a contiguous float64 array, to the bit: blocks of up
    to 128 numbers (:func:`_block_sum`), a longer range the sum of its two halves (the first a
    multiple of 8 long).  The halving is unrolled with a stack of pending ranges, since numba
    loads a recursive function from its cache into a crash."""
    los, ns, stage = np.empty(64, np.int64), np.empty(64, np.int64), np.empty(64, np.int64)
    left = np.empty(64)
    top = 0
    los[0], ns[0], stage[0] = lo, n, 0
    value = 0.0
    while top >= 0:
        m = ns[top]
        if m <= 128:  # a block: its value goes to the range above
            value = _block_sum(a, los[top], m)
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if stage[top] == 0:  # the first half first
            stage[top] = 1
            top += 1
            los[top], ns[top], stage[top] = los[top - 1], half, 0
        elif stage[top] == 1:  # the first half's value is in: the second half
            left[top] = value
            stage[top] = 2
            top += 1
            los[top], ns[top], stage[top] = los[top - 1] + half, m - half, 0
        else:  # both halves are in
            value = left[top] + value
            top -= 1
    return value


@njit(cache=True, nogil=True)
def _max_abs(rec, col, first):
    """``max |rec[first:, col]|``, NaN if any is NaN (as ``np.max``)."""
    m = -np.inf
    for i in range(first, rec.shape[0]):
        v = abs(rec[i, col])
        if v != v:
            return v
        if v > m:
            m = v
    return m


def reduce_record(rec, cols, params, work, out) -> None:
    """The measures of :func:`metrics` from a record of at least one row (``t`` in column 0), into
    ``out`` in the order of :data:`RECORD_MEASURES`, each equal to numpy's to the bit (a test
    compares them); ``cols``: :func:`record_columns`, ``params``: :func:`record_params`; ``work``
    holds at least as many numbers as rows.  Every argument is checked first (the compiled code
    checks no index): a ``ValueError`` names the one that does not fit."""
    rec = np.asarray(rec)
    if rec.ndim != 2 or rec.shape[0] < 1 or rec.dtype != np.float64:
        raise ValueError(f"rec: a float64 record of at least one row, got shape {rec.shape} of {rec.dtype}")
    for name, a, size in (("params", params, 2), ("work", work, rec.shape[0]), ("out", out, len(RECORD_MEASURES))):
        if not (isinstance(a, np.ndarray) and a.ndim == 1 and a.dtype == np.float64 and a.size >= size):
            raise ValueError(f"{name}: a float64 array of at least {size} numbers")
    cols = np.asarray(cols)
    if cols.dtype != np.int64 or not _columns_fit(cols, rec.shape[1]):
        raise ValueError(f"cols: {cols.tolist()} are not record_columns of a record of {rec.shape[1]} columns")
    _reduce_record(np.ascontiguousarray(rec), np.ascontiguousarray(cols), params, work, out)


@njit(cache=True, nogil=True)
def _reduce_record(rec, cols, params, work, out):
    """:func:`reduce_record` without its checks: what :func:`fuzzydob.simulate.run_metrics` calls
    on the arguments it builds, and the batches of the solvers through its address, for the one
    signature Python calls it with (``REDUCE_TYPE`` of ``engine/solvers/_solvers.py``)."""
    i_e1, i_u, i_yd, i_dhat, i_D, i_ua = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    window, u_max = params[0], params[1]
    n = rec.shape[0]
    threshold = rec[n - 1, 0] - window - 1e-12
    first = 0
    while rec[first, 0] < threshold:  # the rows of the window, t >= threshold: the last ones
        first += 1
    m = n - first
    for i in range(m):
        e = rec[first + i, i_e1]
        work[i] = e * e
    out[0] = np.sqrt(_pairwise_sum(work, 0, m) / m)
    out[1] = _max_abs(rec, i_e1, first)
    for k in (2, 4, 8):  # the trapezoidal rule of np.trapezoid: (dt (y1 + y0)) / 2 summed
        if k == 8 and i_ua < 0:
            continue
        if n < 2:
            out[k] = 0.0
            continue
        for i in range(n - 1):
            if k == 2:
                y0, y1 = abs(rec[i, i_e1]), abs(rec[i + 1, i_e1])
            elif k == 4:
                y0, y1 = rec[i, i_u] * rec[i, i_u], rec[i + 1, i_u] * rec[i + 1, i_u]
            else:  # the time the command asks for more than the saturation level (Actuator.saturated)
                y0 = 1.0 if abs(rec[i, i_u]) > u_max else 0.0
                y1 = 1.0 if abs(rec[i + 1, i_u]) > u_max else 0.0
            work[i] = (rec[i + 1, 0] - rec[i, 0]) * (y1 + y0) / 2.0
        out[k] = _pairwise_sum(work, 0, n - 1)
    out[3] = _max_abs(rec, i_u, 0)
    out[5] = rec[n - 1, i_dhat] - rec[n - 1, i_D]
    out[6] = _max_abs(rec, i_yd, 0)
    if i_ua >= 0:
        out[7] = _max_abs(rec, i_ua, 0)
    else:
        out[7] = np.nan
        out[8] = np.nan
    pairs = (cols.size - 6) // 2
    out[9] = np.nan
    out[10] = np.nan
    if pairs > 0:  # max over time of max_i |x_i_hat - x_i|, NaN as soon as one is (as np.max)
        whole, last = -np.inf, -np.inf
        for r in range(n):
            e = -np.inf
            for i in range(pairs):
                v = abs(rec[r, cols[7 + 2 * i]] - rec[r, cols[6 + 2 * i]])
                if v != v or v > e:
                    e = v
                if e != e:
                    break
            if whole == whole and (e != e or e > whole):
                whole = e
            if r >= first and last == last and (e != e or e > last):
                last = e
        out[9] = whole
        out[10] = last


#: :func:`reduce_record` as a batch of runs calls it (:mod:`fuzzydob.engine.solvers.batch`), which
#: checks its columns with :func:`_columns_fit`.
RECORD_REDUCTION = Reduction(_reduce_record, len(RECORD_MEASURES), 2, _columns_fit)
