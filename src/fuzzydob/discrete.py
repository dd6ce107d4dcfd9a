"""The controller of a closed loop as a discrete-time object: ``u = ctl.step(t, y)`` at each sample.

Everything the control side of a loop computes, without the plant: the filtered error (4), the
fuzzy system (6) and its adaptation (9), the control law (8) with the known ``g(x)``, the loop's
disturbance observer (with the bound ``phi`` and its rate, or the sliding-mode differentiator on
the samples), a high-gain state observer when the loop has one, and the reference.  At each
sample it reads what the loop's controller sees (the state, or ``y = x_1`` with a state observer)
and returns ``u``; between samples its own states advance with ``method`` in steps of ``dt`` over
the held sample, with ``u`` held.

Driven by the samples that a fixed-step :func:`~fuzzydob.simulate` of the same loop takes (a
``Measurement(sample_time=T)``, the same ``dt`` and method), it computes the same states, the
same ``u`` and the same ``D_hat``, bit for bit: its compiled step repeats the fixed-step solvers'
arithmetic on the same generated right-hand side (``engine/solvers/_step_template.py``).  What
it does not do, since it never sees the plant between samples: stop where the plant's gain
changes sign, or where the plant's state leaves a bound.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import layout
from .closed_loop import ClosedLoop
from .engine import codegen
from .engine.solvers.common import call
from .system.references import HeldReference
from .system.sensing.sampled import Measurement

METHODS = {"rk4": 0, "euler": 1}
#: The blocks of the state that are the controller's own (the others are the plant's): with an
#: actuator of its own state, the controller carries its model's ``u_a``, and its anti-windup
#: system's ``chi``.
CONTROLLER_BLOCKS = ("W_hat", "z", "x_hat", "u_a", "chi")


class ControllerError(RuntimeError):
    """The controller cannot compute ``u``: ``|g|`` of the seen state fell below ``g_min``."""


class DiscreteController:
    """A closed loop's controller, stepped sample by sample (:func:`controller` builds it).

    Attributes
    ----------
    loop
        The closed loop, with the :class:`~fuzzydob.Measurement` of the controller's sample time.
    sample_time, dt, method
        The period of the samples, the step of the controller's own states between them, and the
        method of those steps (``"rk4"`` or ``"euler"``).
    """

    def __init__(self, loop: ClosedLoop, sample_time: float, dt: float, method: str, g_min: float):
        self.loop, self.sample_time, self.dt, self.method, self.g_min = loop, sample_time, dt, method, g_min
        #: whether ``step`` reads the reference ``y_d, y_d', ..., y_d^(n)`` as an input
        self.reference_input = isinstance(loop.reference, HeldReference)
        self.n_sub = loop.measurement.steps_per_sample(dt)
        self._module = codegen.load_solver(loop, "step")
        self._P, self._off = codegen.pack(loop)
        self._slices = layout.block_slices(loop.sizes)
        self._names = loop.state_names
        width = self._module.wk_size(loop.basis.scratch_size())
        self._work = np.zeros(self._module.work_shape(width))
        self._signal = {name: i for i, name in enumerate(loop.signal_names)}
        self._x, self._eta = (slice(*self._slices[b]) for b in ("x", "eta"))
        self._y_shape = (1,) if loop.state_observer is not None else (loop.n,)
        self._xm = np.zeros(loop.n)
        self._method = METHODS[method]
        self._fn = None
        ref = [i for i, (slot, _) in enumerate(layout.PARAMS) if slot == "reference"][0]
        self._ref_slot = ref if self.reference_input else -1
        self._ref_new = np.zeros(int(self._off[ref + 1] - self._off[ref]))
        self.reset()

    # --- what it holds ---------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the loop's initial controller state; the next :meth:`step` is the first sample."""
        self._s = self.loop.initial_state()
        self._eta0 = self._s[self._eta].copy()
        self._held = np.zeros(3)
        self._k = 0
        self._t0 = None
        self._u = math.nan

    @property
    def state(self) -> dict[str, float]:
        """The controller's own states by name (``W1``..., the observer's, ``x1_hat``...)."""
        out = {}
        for block in CONTROLLER_BLOCKS:
            lo, hi = self._slices[block]
            out.update(zip(self._names[lo:hi], self._s[lo:hi].tolist()))
        return out

    @property
    def u(self) -> float:
        """The last ``u`` computed (NaN before the first sample)."""
        return self._u

    #: The signals of a run that are the plant's, which the controller does not know.
    PLANT_SIGNALS = ("d", "D", "branch")

    def signal(self, name: str) -> float:
        """A signal of the last sample, named as in a run's table (``D_hat`` is ``"d_hat"``, ``"e_f"``,
        ``"y_d"``, ``"e1"``...); the plant's own (``d``, ``D``, ``branch``) are not the controller's."""
        if name in self.PLANT_SIGNALS:
            raise KeyError(f"{name!r}: a signal of the plant, which the controller does not see")
        if name not in self._signal:
            raise KeyError(f"{name!r}: the signals are {', '.join(k for k in self._signal if k not in self.PLANT_SIGNALS)}")
        return float(self._work[5, self._signal[name]])

    # --- the sample --------------------------------------------------------------------------
    def step(self, t: float, y, y_d=None) -> float:
        """The control ``u`` at the sample time ``t`` from the measurement ``y`` (the state
        ``x_1 ... x_n``, or ``y = x_1`` with a state observer); first advances the controller's
        own states over the previous sample period.  Samples come every ``sample_time``: the
        first ``t`` sets the clock, and each later one must be the next sample's time.

        ``y_d``: with ``reference="input"``, the reference and its ``n`` derivatives at ``t``
        (held until the next sample); otherwise not given (the loop's reference is built in)."""
        if self.reference_input:
            values = np.asarray(y_d, dtype=float).reshape(-1) if y_d is not None else None
            if values is None or values.shape != (self.loop.n + 1,) or not np.all(np.isfinite(values)):
                raise ValueError(f"y_d: the controller reads the reference as an input: y_d and its {self.loop.n} "
                                 f"derivatives, {self.loop.n + 1} finite numbers, got {y_d!r}")
            self._ref_new[:] = values
        elif y_d is not None:
            raise ValueError("y_d: the loop's reference is built in; controller(..., reference=\"input\") reads it")
        t = float(t)
        y = np.asarray(y, dtype=float).reshape(-1) if not isinstance(y, float) else np.array([y])
        if y.shape != self._y_shape or not math.isfinite(float(y.sum())):
            self._refuse(y)
        if self._t0 is None:
            if not math.isfinite(t):
                raise ValueError(f"t: must be finite, got {t}")
            self._t0 = t
        else:
            expected = self._t0 + (self._k * self.n_sub) * self.dt
            if abs(t - expected) > 1e-9 * max(1.0, abs(expected)):
                self._refuse_time(t, expected)
        s, xm = self._s, self._xm
        xm[: y.size] = y
        s[self._x] = xm  # the plant's blocks: along for the ride, never read by the controller
        s[self._eta] = self._eta0
        args = (s, xm, self._k, self._t0, self.dt, self.n_sub, self._method, self.g_min, self._P, self._off,
                self._work, self._held, self._ref_new, self._ref_slot)
        if self._fn is None:  # the first call in this process: compiled or loaded, and said
            status, u = call(self._module, args, "step")
            self._fn = self._module.step
        else:
            status, u = self._fn(*args)
        if status != 0:  # the state is partway through the sample: reset() before stepping again
            raise ControllerError(f"at t = {t:.9g}: |g| of the seen state fell below g_min = {self.g_min:g} "
                                  f"(status {list(layout.STATUS)[int(status)]}); reset() to start again")
        self._k += 1
        self._u = float(u)
        return self._u

    def _refuse(self, y) -> None:
        want = self._y_shape[0]
        if y.shape != self._y_shape:
            what = "y = x1 (the loop has a state observer)" if self.loop.state_observer is not None else f"the state x1 ... x{want}"
            raise ValueError(f"y: the controller reads {what}: {want} number(s), got shape {y.shape}")
        raise ValueError(f"y: must be finite, got {y.tolist()}")

    def _refuse_time(self, t: float, expected: float) -> None:
        last = self._t0 + ((self._k - 1) * self.n_sub) * self.dt
        if t < last:
            raise ValueError(f"t: goes backwards, {t:.9g} after {last:.9g}")
        raise ValueError(f"t: the controller samples every {self.sample_time:g} s, so the next sample is at "
                         f"t = {expected:.9g}, got {t:.9g} (reset() to start again)")

    make_step = step  # the name do-mpc and others give it

    def __repr__(self) -> str:
        return (f"DiscreteController(observer={self.loop.observer.kind!r}, sample_time={self.sample_time:g}, "
                f"dt={self.dt:g}, method={self.method!r}, samples={self._k})")


def numpy_step(loop: ClosedLoop, s: np.ndarray, y, k: int, t0: float, dt: float, n_sub: int, method: str,
               held: np.ndarray, g_min: float = 1e-9) -> tuple[float, dict[str, float]]:
    """The numpy twin of the compiled step (``engine/solvers/_step_template.py``), in place on
    ``s`` and ``held`` as it is: ``(u, signals)`` of the ``k``-th sample, from
    :meth:`ClosedLoop.evaluate` with the held sample.  Readable and slow: the oracle of the tests
    and the baseline of ``bench/bench_step.py``."""
    x_m, tc, u_held = np.zeros(loop.n), float(held[0]), float(held[1])
    if k > 0:
        x_m[:] = held[3:]
        for q in range(n_sub):
            t = t0 + ((k - 1) * n_sub + q) * dt
            k1 = loop.evaluate(t, s, (x_m, tc, u_held), g_min)[0]
            if method == "rk4":
                k2 = loop.evaluate(t + 0.5 * dt, s + 0.5 * dt * k1, (x_m, tc, u_held), g_min)[0]
                k3 = loop.evaluate(t + 0.5 * dt, s + 0.5 * dt * k2, (x_m, tc, u_held), g_min)[0]
                k4 = loop.evaluate(t + dt, s + dt * k3, (x_m, tc, u_held), g_min)[0]
                s += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            else:
                s += dt * k1
    y = np.atleast_1d(np.asarray(y, dtype=float))
    x_m[:] = 0.0
    x_m[: y.size] = y
    t = t0 + (k * n_sub) * dt
    if loop.observer.discrete:
        phi_prev, held[2] = held[2], loop.disturbance.phi(x_m)
        if k > 0:
            lo, hi = layout.block_slices(loop.sizes)["z"]
            s[lo:hi] = loop.observer.update(s[lo:hi], phi_prev, held[2], n_sub * dt)
    _, signals = loop.evaluate(t, s, (x_m, t, None), g_min)
    held[0], held[1], held[3:] = t, signals["u"], x_m
    return signals["u"], signals


def controller(loop: ClosedLoop, sample_time: float | None = None, dt: float | None = None, method: str = "rk4",
               g_min: float = 1e-9, reference: str = "built-in") -> DiscreteController:
    """The discrete-time controller of ``loop``, sampled every ``sample_time`` (default: the
    loop's own ``measurement.sample_time``), its states advancing between samples with
    ``method`` (``"rk4"`` or ``"euler"``) in steps of ``dt`` (default: ``sample_time``; a whole
    number of them per sample).  ``g_min`` as in :class:`~fuzzydob.Settings`.
    ``reference``: ``"built-in"`` (the loop's own), or ``"input"``: ``step(t, y, y_d)`` reads
    ``y_d`` and its ``n`` derivatives at each sample, held over the sample period
    (:class:`~fuzzydob.system.references.HeldReference`).

    >>> import fuzzydob
    >>> ctl = fuzzydob.controller(fuzzydob.paper_example(1), sample_time=1e-3)
    >>> round(ctl.step(0.0, [0.5, 1.0, 0.5]), 6) == round(ctl.u, 6)
    True
    """
    if not isinstance(loop, ClosedLoop):
        raise TypeError(f"loop: must be a ClosedLoop (or, through fuzzydob.controller, an experiment file), got {type(loop).__name__}")
    if method not in METHODS:
        raise ValueError(f"method: must be one of {', '.join(METHODS)} (dopri5's step control would need the plant), got {method!r}")
    own = loop.measurement.sample_time if loop.measurement is not None else None
    T = own if sample_time is None else sample_time
    if T is None:
        raise ValueError("sample_time: the loop has no measurement.sample_time; give the controller's sample time")
    if not (isinstance(T, (int, float)) and math.isfinite(T) and T > 0):
        raise ValueError(f"sample_time: must be > 0, got {T!r}")
    h = float(T) if dt is None else dt
    if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
        raise ValueError(f"dt: must be > 0, got {h!r}")
    if not (isinstance(g_min, (int, float)) and g_min >= 0):
        raise ValueError(f"g_min: must be >= 0, got {g_min!r}")
    noise = loop.measurement.noise_std if loop.measurement is not None else 0.0
    if np.any(np.asarray(noise) != 0):
        raise ValueError("measurement.noise_std: a controller reads real measurements, with their own noise; "
                         "give a loop without simulated noise")
    if reference not in ("built-in", "input"):
        raise ValueError(f"reference: must be built-in or input, got {reference!r}")
    if reference == "input":
        loop = dataclasses.replace(loop, reference=HeldReference(values=tuple(loop.reference.derivatives(0.0, loop.n))))
    sampled = dataclasses.replace(loop, measurement=Measurement(sample_time=float(T)))
    sampled.measurement.steps_per_sample(float(h))  # a whole number of steps dt per sample, or its error
    return DiscreteController(sampled, float(T), float(h), method, float(g_min))

