"""Scalar performance measures of a :class:`~fuzzydob.result.Result`.

All are computed on the record grid (``record_dt``), integrals by the trapezoidal rule, except
``switch_events``, which the integrator counts at every step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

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
    if not (np.isfinite(window) and window > 0):
        raise ValueError(f"window: must be > 0, got {window}")
    t, e1, u = result.t, result["e1"], result["u"]
    out: dict[str, float | int | str] = {"status": result.status.value, "message": result.message, "t_end": result.t_end}
    if len(t) == 0:
        nan = float("nan")
        out.update(window=window, rms_e1_last10s=nan, max_abs_e1_last10s=nan, iae_e1=nan, max_abs_u=nan,
                   control_energy=nan, switch_events=result.switch_events, final_D_error=nan)
        if getattr(result.loop, "state_observer", None) is not None:
            out.update(max_abs_x_hat_error=nan, max_abs_x_hat_error_last10s=nan)
        out.update(result.stats or {})
        out["tracking"] = False
        return out
    last = t >= t[-1] - window - 1e-12
    out.update(
        window=window,
        rms_e1_last10s=float(np.sqrt(np.mean(e1[last] ** 2))),
        max_abs_e1_last10s=float(np.max(np.abs(e1[last]))),
        iae_e1=_trapz(np.abs(e1), t),
        max_abs_u=float(np.max(np.abs(u))),
        control_energy=_trapz(u**2, t),
        switch_events=result.switch_events,
        final_D_error=float(result["d_hat"][-1] - result["D"][-1]),
    )
    if getattr(result.loop, "state_observer", None) is not None:  # output feedback: how far the estimate is from the state
        err = np.max([np.abs(result[f"x{i + 1}_hat"] - result[f"x{i + 1}"]) for i in range(result.loop.n)], axis=0)
        out.update(max_abs_x_hat_error=float(np.max(err)), max_abs_x_hat_error_last10s=float(np.max(err[last])))
    out.update(result.stats or {})  # the adaptive solver's work: n_rhs, n_steps, n_rejected, n_events
    out["tracking"] = tracks(result.ok, out["max_abs_e1_last10s"], float(np.max(np.abs(result["y_d"]))))
    return out
