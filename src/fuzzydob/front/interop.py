"""Interoperability with python-control: a closed loop as an ``nlsys``.

The closed loop has no external input (the reference is part of it), so the system has zero
inputs; its states are the closed-loop state vector with the names of
:attr:`ClosedLoop.state_names`, and its outputs are chosen signals.  It evaluates the plain
numpy right-hand side, so it is slow but independent of the compiled loop: use it to reach
python-control's tools (``input_output_response``, linearization with ``linearize``...).
python-control is an optional dependency: ``pip install "fuzzydob[control]"``.
"""

from __future__ import annotations

from ..closed_loop import ClosedLoop

DEFAULT_OUTPUTS = ("y", "y_d", "e1", "e_f", "u", "d_hat")


def to_nlsys(loop: ClosedLoop, outputs=DEFAULT_OUTPUTS, name: str = "closed_loop"):
    """The closed loop as ``control.nlsys(updfcn, outfcn, inputs=0, ...)``."""
    try:
        import control
    except ImportError:
        raise ImportError('fuzzydob.to_nlsys needs python-control: pip install "fuzzydob[control]"') from None
    allowed = ("y", *loop.signal_names)
    bad = [o for o in outputs if o not in allowed]
    if bad:
        raise ValueError(f"outputs: unknown signal(s) {', '.join(map(repr, bad))}; allowed: {', '.join(allowed)}")
    outputs = tuple(outputs)

    def updfcn(t, x, u, params):
        return loop.rhs(t, x)

    def outfcn(t, x, u, params):
        sig = loop.evaluate(t, x)[1]
        return [x[0] if o == "y" else sig[o] for o in outputs]

    return control.nlsys(updfcn, outfcn, inputs=0, outputs=list(outputs), states=list(loop.state_names), name=name)
