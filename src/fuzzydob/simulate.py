"""One entry point: :func:`simulate` runs a closed loop and returns a :class:`Result`."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from . import layout
from . import metrics as metrics_mod
from .engine.codegen import structure_key
from .engine.solvers import adaptive, batch, fixed
from .engine.solvers.common import reused
from .closed_loop import ClosedLoop
from .result import Result, Status

METHODS = (*fixed.METHODS, *adaptive.METHODS)

#: The message of a run that completed.
COMPLETED = "completed"

#: The settings only the adaptive method reads.
ADAPTIVE_ONLY = ("rtol", "atol", "max_step", "events", "sliding")


@dataclass(frozen=True)
class Settings:
    """Simulation settings (every field is run-time data: none triggers a compilation).

    Parameters
    ----------
    t_final
        Horizon in seconds, a whole number of steps ``dt``.
    dt
        Fixed step of the integrator.
    record_dt
        Interval between recorded rows, a whole number of steps.
    method
        ``"rk4"`` (classical fourth-order Runge-Kutta), ``"euler"`` (explicit Euler), or
        ``"dopri5"``: the adaptive Dormand-Prince 5(4) pair with event location
        (:mod:`fuzzydob.engine.solvers.adaptive`).  With ``dopri5``, ``dt`` is not a step: it is the
        period of the sliding-mode differentiator's updates and the unit of a sampled-data
        controller's sample time, and ``t_final`` and ``record_dt`` stay whole multiples of it.
    rtol, atol
        ``dopri5``'s relative and absolute tolerances (default 1e-6 and 1e-9, both > 0): a step is accepted
        when the root mean square of its error estimate over ``atol + rtol |s_i|`` is at most 1.
    max_step
        ``dopri5``'s largest step (default: none).
    events
        ``dopri5`` holds the disturbance's regimes and kinks over each step and locates their
        switches (default ``True``); ``False`` integrates across them, as the fixed steps do.
    sliding
        What ``dopri5`` does where both sides of a switch push into it: ``"filippov"`` (default)
        continues on the surface with Filippov's convex combination; ``"stop"`` ends the run there
        with the status ``chattering``.
    state_bound
        A run whose state leaves ``|s_i| <= state_bound`` stops as diverged.
    g_min
        A run stops when ``|g(x)| < g_min``, before dividing by it in (8).
    """

    t_final: float = 30.0
    dt: float = 1e-3
    record_dt: float = 0.01
    method: str = "rk4"
    state_bound: float = 1e8
    g_min: float = 1e-9
    rtol: float | None = None
    atol: float | None = None
    max_step: float | None = None
    events: bool | None = None
    sliding: str | None = None

    kind: ClassVar[str] = "settings"

    def __post_init__(self):
        for name in ("t_final", "dt", "record_dt", "state_bound"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"simulation.{name}: must be a finite number > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not (isinstance(self.g_min, (int, float)) and math.isfinite(self.g_min) and self.g_min >= 0):
            raise ValueError(f"simulation.g_min: must be >= 0, got {self.g_min!r}")
        object.__setattr__(self, "g_min", float(self.g_min))
        if self.method not in METHODS:
            raise ValueError(f"simulation.method: must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.method in fixed.METHODS:
            given = [name for name in ADAPTIVE_ONLY if getattr(self, name) is not None]
            if given:
                raise ValueError(f"simulation.{given[0]}: only the adaptive method dopri5 uses it, "
                                 f"and method = {self.method!r}")
        for name in ("rtol", "atol", "max_step"):  # atol = 0 would divide by zero at a state component 0
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"simulation.{name}: must be a finite number > 0, got {v!r}")
            if v is not None:  # a float, as the solvers are compiled for: an int would compile them again
                object.__setattr__(self, name, float(v))
        if self.rtol is not None and self.rtol < 1e-14:
            raise ValueError(f"simulation.rtol: must be at least 1e-14 (about 100 times the rounding of a double), got {self.rtol!r}")
        if self.sliding not in (None, "filippov", "stop"):
            raise ValueError(f"simulation.sliding: must be 'filippov' or 'stop', got {self.sliding!r}")
        if self.dt >= self.t_final:
            raise ValueError(f"simulation.dt: must be below t_final = {self.t_final}, got {self.dt}")
        self._whole("t_final", self.t_final)
        self._whole("record_dt", self.record_dt)

    def _whole(self, name: str, value: float) -> int:
        if not math.isfinite(value / self.dt):  # t_final = 1e308: more steps than a float counts
            raise ValueError(f"simulation.{name}: {value:g} s is too many steps of dt = {self.dt:g} s")
        k = round(value / self.dt)
        if k < 1 or abs(k * self.dt - value) > 1e-9 * max(1.0, value):
            raise ValueError(f"simulation.{name}: must be a whole number of steps dt = {self.dt}, got {value}")
        return k

    @property
    def n_steps(self) -> int:
        return self._whole("t_final", self.t_final)

    @property
    def record_every(self) -> int:
        return self._whole("record_dt", self.record_dt)


def check_consistency(loop: ClosedLoop, settings: Settings) -> None:
    """Raise ``ValueError`` naming the field when ``loop`` and ``settings`` do not fit together.

    The rules between fields that neither the loop nor the settings can check alone (those within
    each, such as ``record_dt`` against ``dt``, are theirs):

    - the sample time of a sampled-data controller is a whole number of steps ``dt``;
    - the initial state lies within ``state_bound`` (a run would otherwise stop as diverged after
      its first step).
    - the eigenvalues of a state observer (near ``-1/eps``) or of an extended state observer
      (``-omega_o``) lie inside the stability region of the fixed step ``dt``
      (:func:`observer_step_check`).
    - the actuator's time constant ``tau`` is inside that region too.

    Parameters
    ----------
    loop
        The closed loop.
    settings
        The simulation settings it is to run with.
    """
    if loop.measurement is not None:
        loop.measurement.steps_per_sample(settings.dt)
    fast = [*(() if loop.state_observer is None else loop.state_observer.eigenvalues(loop.n)), *loop.observer.eigenvalues()]
    if fast and settings.method in fixed.METHODS:  # the adaptive step follows them by itself
        observer_step_check(fast, settings.dt, settings.method)
    tau = None if loop.actuator is None else loop.actuator.tau
    if tau is not None and settings.method in fixed.METHODS:  # the actuator's state, u_a' = (u - u_a)/tau at most
        limit = stable_step([-1.0 / tau], settings.method)
        if settings.dt > limit:
            raise ValueError(f"simulation.dt: dt = {settings.dt:g} s is beyond the stable {settings.method} step "
                             f"{limit:.3g} s for the actuator's time constant actuator.tau = {tau:g} s; use dt <= "
                             f"{tau / 5:.3g} s (tau/5, which keeps the step's own error out of u_a) or a slower actuator")
    try:
        s0 = loop.initial_state()  # evaluates phi(x0) for a differentiator that starts on it
    except (ArithmeticError, ValueError) as exc:
        raise ValueError(f"disturbance.phi: cannot be evaluated at the initial state x0 = {loop.x0} ({exc})") from None
    for name, value in zip(loop.state_names, s0):
        if not abs(value) <= settings.state_bound:
            raise ValueError(
                f"simulation.state_bound: the initial state must lie within |s_i| <= {settings.state_bound:g}, "
                f"got {name}(0) = {value:g}"
            )


class StepWarning(UserWarning):
    """A fixed step that is stable but coarse for a fast component (a state observer)."""


#: The stability function of each fixed-step method, ``R(z)`` with ``z = dt lambda``.
_STABILITY = {"rk4": lambda z: 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24, "euler": lambda z: 1 + z}

#: Above this ``dt |lambda|`` a stable step still shows its own error in a fast observer (RK4's
#: relative error per unit time on ``exp(lambda t)`` is about ``(dt |lambda|)^4 / 120`` there).
OBSERVER_STEP_ACCURACY = 0.2


def stable_step(eigenvalues, method: str) -> float:
    """The largest ``dt`` for which every ``dt * lambda`` lies in the method's stability region
    (``|R| <= 1``), found by bisection along each eigenvalue's ray."""
    R = _STABILITY[method]
    best = math.inf
    for lam in np.atleast_1d(eigenvalues):
        lo, hi = 0.0, 10.0 / abs(lam)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if abs(R(mid * lam)) <= 1.0 else (lo, mid)
        best = min(best, lo)
    return best


def observer_step_check(eigenvalues, dt: float, method: str) -> None:
    """Refuse a step ``dt`` outside the fixed-step method's stability region for a state
    observer's eigenvalues (the run would show the integrator, not the observer), and warn when it
    is stable but ``dt |lambda|`` exceeds :data:`OBSERVER_STEP_ACCURACY`."""
    fastest = float(np.max(np.abs(eigenvalues)))
    limit = stable_step(eigenvalues, method)
    if dt > limit:
        raise ValueError(
            f"simulation.dt: dt = {dt:g} s is beyond the stable {method} step {limit:.3g} s for the state observer "
            f"(its fastest eigenvalue has |lambda| = {fastest:.3g} 1/s: 1/epsilon, or omega_o); "
            f"use dt <= {OBSERVER_STEP_ACCURACY / fastest:.3g} s or a slower observer")
    if dt * fastest > OBSERVER_STEP_ACCURACY:
        warnings.warn(
            f"simulation.dt: dt |lambda| = {dt * fastest:.3g} for the state observer's fastest eigenvalue; "
            f"dt <= {OBSERVER_STEP_ACCURACY / fastest:.3g} s keeps the integrator's error out of its estimate",
            StepWarning, stacklevel=2)


def simulate(loop: ClosedLoop, t_final: float = 30.0, dt: float = 1e-3, **settings) -> Result:
    """Simulate ``loop`` from ``t = 0`` to ``t_final`` with a fixed step ``dt``, or adaptively.

    The closed loop of (1), (2), (4), (8), (9) and the observer is integrated by compiled code
    (see :class:`Settings` for ``record_dt``, ``method``, ``state_bound`` and ``g_min``).
    ``method="dopri5"`` (with ``rtol``, ``atol``, ``max_step``, ``events``, ``sliding``) is the
    adaptive Dormand-Prince solver that locates the disturbance's switches (docs/integration.md).

    Examples
    --------
    >>> import fuzzydob
    >>> loop = fuzzydob.paper_example(1, observer="state-gain")
    >>> result = fuzzydob.simulate(loop, t_final=1.0, dt=1e-3)
    >>> result.status.value, round(float(result.t[-1]), 6)
    ('ok', 1.0)
    """
    cfg = Settings(t_final=t_final, dt=dt, **settings)
    return run(loop, cfg)


def run(loop: ClosedLoop, cfg: Settings, *, checked: bool = False, scratch: dict | None = None) -> Result:
    """:func:`simulate` with its settings already gathered.

    For a caller that runs many loops (a study): ``checked`` says that :func:`check_consistency`
    has passed for this loop and these settings already; ``scratch`` is a dict the caller keeps
    across the runs of one thread, in which the solver keeps its record, so that the returned
    result's ``data`` is overwritten by the next run with the same ``scratch`` (reduce it first)."""
    if not checked:
        check_consistency(loop, cfg)
    return _result(loop, cfg, _integrate(loop, cfg, scratch))


def run_metrics(loop: ClosedLoop, cfg: Settings, window: float = 10.0, *, checked: bool = False,
                scratch: dict | None = None) -> dict:
    """``metrics(run(loop, cfg), window)`` (:func:`fuzzydob.metrics.metrics`), the same dict to the
    bit, for a caller that wants the measures only (a study): a run that completes is reduced by
    compiled code (:func:`fuzzydob.metrics.reduce_record`), without a :class:`Result`; one that
    stops early goes through the result, for its message.  ``checked`` and ``scratch`` as in
    :func:`run`."""
    metrics_mod._check_window(window)
    if not checked:
        check_consistency(loop, cfg)
    raw = _integrate(loop, cfg, scratch)
    if raw.status != 0 or len(raw.rec) == 0:
        return metrics_mod.metrics(_result(loop, cfg, raw), window)
    out = np.empty(len(metrics_mod.RECORD_MEASURES))
    work = reused(scratch, ("work", len(raw.rec)), lambda: np.empty(len(raw.rec)))
    metrics_mod._reduce_record(raw.rec, metrics_mod.record_columns(loop), metrics_mod.record_params(loop, window), work, out)
    return _completed(loop, window, out, float(raw.rec[-1, 0]), raw.switches, raw.counts)


def _completed(loop, window: float, out: np.ndarray, t_end: float, switches: int, counts: dict | None) -> dict:
    """The dict of :func:`fuzzydob.metrics.metrics` of a completed run of ``loop``, from what
    :func:`fuzzydob.metrics.reduce_record` wrote (``out``) and what the solver counted."""
    measures, x_hat = metrics_mod.reduced(loop, out)
    return metrics_mod._assembled(Status.OK.value, COMPLETED, t_end, switches, counts, True, window, measures, x_hat,
                                  peak_y_d=measures["peak_y_d"])


def run_metrics_batch(loops, cfg: Settings, window: float = 10.0, *, checked: bool = False,
                      scratch: dict | None = None) -> list[dict]:
    """``[run_metrics(loop, cfg, window, checked=checked, scratch=scratch) for loop in loops]``,
    the same dicts to the bit, for loops that differ only in numbers (a study's): the loops of each
    structure (and sample time) run in compiled calls (:mod:`fuzzydob.engine.solvers.batch`) of at
    most :data:`BATCH_RUNS` runs that hold no interpreter lock, each drawing its own measurement
    noise as its single run would.  A run
    that does not complete is run again alone, for its message; so is a structure with one loop
    (a batch of one costs more).  ``checked`` and ``scratch`` as in :func:`run`."""
    metrics_mod._check_window(window)
    if isinstance(loops, ClosedLoop):
        raise TypeError("loops: a sequence of closed loops; for one loop, use run_metrics")
    loops = list(loops)
    if not checked:
        for loop in loops:
            check_consistency(loop, cfg)
    rows: list = [None] * len(loops)
    groups: dict = {}
    for k, loop in enumerate(loops):
        groups.setdefault((structure_key(loop), batch.samples_every(loop, cfg)), []).append(k)
    for ks in groups.values():  # the noise of a batch is drawn beforehand: at most BATCH_NOISE bytes of it
        size = max(1, min(BATCH_RUNS, BATCH_NOISE // batch.noise_bytes(loops[ks[0]], cfg)))
        for part in (ks[i : i + size] for i in range(0, len(ks), size)):
            _batched(loops, part, cfg, window, scratch, rows)
    return rows


#: The most runs of one batch (their initial states and parameters are arrays of as many rows), and
#: the most bytes of measurement noise it draws beforehand (its runs' samples).
BATCH_RUNS, BATCH_NOISE = 256, 32 * 2**20


def _batched(loops: list, ks: list[int], cfg: Settings, window: float, scratch, rows: list) -> None:
    """``rows[k]`` of the loops ``ks`` (one structure and sample time), in one batch."""
    if len(ks) == 1:  # a batch of one costs more than the run alone
        rows[ks[0]] = run_metrics(loops[ks[0]], cfg, window, checked=True, scratch=scratch)
        return
    part = [loops[k] for k in ks]
    params = np.array([metrics_mod.record_params(loop, window) for loop in part])
    raw = batch.integrate(part, cfg, metrics_mod.RECORD_REDUCTION, metrics_mod.record_columns(part[0]), params, scratch)
    for j, k in enumerate(ks):
        if raw.status[j] != 0 or raw.n_rec[j] == 0:
            rows[k] = run_metrics(loops[k], cfg, window, checked=True, scratch=scratch)
            continue
        stats = None if raw.counts is None else dict(zip(adaptive.COUNTS, map(int, raw.counts[j])))
        rows[k] = _completed(loops[k], window, raw.out[j], float(raw.t_last[j]), int(raw.switches[j]), stats)


def _integrate(loop: ClosedLoop, cfg: Settings, scratch: dict | None):
    return (fixed if cfg.method in fixed.METHODS else adaptive).integrate(loop, cfg, scratch)


def _result(loop: ClosedLoop, cfg: Settings, raw) -> Result:
    """The :class:`Result` of a solver's raw run."""
    rec = raw.rec
    reason = list(layout.STATUS)[raw.status]
    if reason in ("singular-gain", "gain-sign-change") and not np.all(np.isfinite(raw.s_fail)):
        # a non-finite state gives a NaN g, which fails |g| >= g_min: the state blew up first
        reason = "diverged"
    status = Status.SINGULAR_GAIN if reason == "gain-sign-change" else Status(reason)
    state_names = loop.state_names
    names = ("t", *state_names, *loop.signal_names)
    n = loop.n
    if status is Status.OK:
        message, t_end, final = COMPLETED, float(rec[-1, 0]), rec[-1, 1 : 1 + len(state_names)].copy()
    else:
        t_end, final = raw.t_fail, raw.s_fail
        x = "[" + ", ".join(f"{v:.6g}" for v in final[:n]) + "]"
        bad = [name for name, v in zip(state_names, final) if not math.isfinite(v)]
        if status is Status.DIVERGED and bad:
            shown = ", ".join(bad[:3]) + (f" and {len(bad) - 3} more" if len(bad) > 3 else "")
            message = f"diverged at t = {t_end:.6g} s: the state became non-finite (in {shown}); x = {x}"
        elif status is Status.DIVERGED:
            message = f"diverged at t = {t_end:.6g} s: the state left |s_i| <= {cfg.state_bound:g}; x = {x}"
        elif reason == "singular-gain":
            message = f"|g(x)| fell below g_min = {cfg.g_min:g} at t = {t_end:.6g} s, x = {x}"
        elif reason == "gain-sign-change":
            message = f"the control gain g(x) changed sign within the step from t = {t_end:.6g} s (it vanished in between), x = {x}"
        elif reason == "step-too-small" and raw.counts["n_steps"] + raw.counts["n_rejected"] >= adaptive.MAX_STEPS:
            message = (f"dopri5 made {adaptive.MAX_STEPS:,} steps by t = {t_end:.6g} s, its limit (a switch crossed back "
                       f"and forth? simulation.events = true locates it), x = {x}")
        elif reason == "step-too-small":
            message = f"dopri5's step fell below 1e-14 max(1, |t|) at t = {t_end:.6g} s (rtol = {cfg.rtol}, atol = {cfg.atol}), x = {x}"
        else:
            message = _chatter_message(loop, cfg, raw, t_end, x)
        if status is Status.DIVERGED and loop.state_observer is not None:
            message += _peaking_note(loop, rec, state_names)
    events = None if raw.events is None else _events_table(loop, raw.events)
    return Result(
        t=rec[:, 0].copy(), data=rec, names=names, status=status, message=message, t_end=t_end,
        switch_events=raw.switches, final_state=final, loop=loop, settings=cfg, stats=raw.counts, events=events,
    )


def _peaking_note(loop, rec: np.ndarray, state_names: tuple[str, ...]) -> str:
    """What to change when output feedback diverged: the high-gain observer's estimates peak (of
    order ``1/eps^(i-1)`` in ``x_hat_i``), and its saturation is what keeps the peak from the control."""
    n = loop.n
    x = rec[:, [1 + state_names.index(f"x{i + 1}") for i in range(n)]]
    x_hat = rec[:, [1 + state_names.index(f"x{i + 1}_hat") for i in range(n)]]
    err = np.abs(x - x_hat)
    err = err[np.isfinite(err)]
    peak = f" (largest recorded |x_i - x_hat_i| = {float(err.max()):.3g})" if err.size else ""
    levels = loop.state_observer.saturation
    if levels is None:
        return (f"; the state observer's estimates peaked{peak} and nothing saturates them: set state_observer.saturation "
                "(fuzzydob.saturation_levels(result) gives 1.25 times the peaks of a state-feedback run)")
    shown = ", ".join(f"{v:.4g}" for v in np.atleast_1d(levels))
    return (f"; the state observer's estimates peaked{peak}, saturated for the controller at state_observer.saturation = "
            f"[{shown}]: lower state_observer.epsilon, or the levels (fuzzydob.saturation_levels(result, margin) from a "
            "state-feedback run)")


def _guard_name(loop, k: int) -> str:
    return loop.guard_names[k]


def _events_table(loop, ev: np.ndarray) -> dict[str, np.ndarray]:
    """The event log as columns: ``t``, ``guard`` (its name), ``regime_before``, ``regime_after``, ``kind``
    and ``value``, the guard's value at the located point (NaN at a sliding segment's exit; not a
    column of ``events.csv``)."""
    return {"t": ev[:, 0].copy(), "guard": np.array([_guard_name(loop, int(k)) for k in ev[:, 1]], dtype=object),
            "regime_before": ev[:, 2].astype(int), "regime_after": ev[:, 3].astype(int),
            "kind": np.array([adaptive.EVENT_KINDS[int(k)] for k in ev[:, 4]], dtype=object), "value": ev[:, 5].copy()}


def _chatter_message(loop, cfg, raw, t_end: float, x: str) -> str:
    guard = _guard_name(loop, int(raw.events[-1, 1])) if raw.events is not None and len(raw.events) else "?"
    if cfg.sliding == "stop" and raw.events is not None and len(raw.events) and int(raw.events[-1, 4]) == 1:
        return (f"both sides of the switch of guard {guard!r} push into it at t = {t_end:.6g} s (a sliding surface) "
                f"and simulation.sliding = 'stop'; x = {x}")
    return (f"the guard {guard!r} switched back and forth ({adaptive.CHATTER_COUNT} events within "
            f"{adaptive.CHATTER_DT:g} s of each other) at t = {t_end:.6g} s and the run could not slide there; x = {x}")
