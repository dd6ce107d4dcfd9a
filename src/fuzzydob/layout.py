"""The closed loop's binary interface: one description that the numpy evaluation, the generated
code and the results all read.

The state of a closed loop is one vector made of named blocks, in the order of :data:`BLOCKS`:

``x``      the plant's states ``x_1..x_n`` of (1)
``eta``    the disturbance's internal states (the integrals of (44), (46), Remark 2)
``W_hat``  the fuzzy weights adapted by (9)
``z``      the disturbance observer's states (``zeta_hat`` of (14) or (29), a differentiator's)
``x_hat``  a state observer's estimate of ``x`` (output feedback; empty with the full state)
``u_a``    the actuator's state (a first-order actuator with a rate limit; empty without one)
``chi``    the controller's auxiliary (anti-windup) state (empty without one)

A new block is one more name here, its size in ``ClosedLoop.sizes``,
the component that owns it and the template lines that use it.  The algebraic signals computed
with the state derivative are :data:`SIGNALS`, in this order, followed by the errors
``e_1..e_n`` of (3).  The run-time numbers of a loop travel as one flat float array ``P`` with
the offsets ``off`` of each entry of :data:`PARAMS` (a matrix is stored row by row).  :func:`constants` renders all of it as the
constants of a generated module, so that no literal index stands for a name anywhere.
"""

from __future__ import annotations

#: State blocks, in their order in the state vector.
BLOCKS = ("x", "eta", "W_hat", "z", "x_hat", "u_a", "chi")

#: Algebraic signals, in their order in the signal vector (then ``e1..en``).
SIGNALS = ("y_d", "e_f", "u", "d", "D", "d_hat", "w_norm", "k", "branch", "g", "k_dot")
#: The signals of a loop with an actuator, after :data:`SIGNALS` (before ``e1..en``): what the plant gets.
ACTUATOR_SIGNALS = ("u_applied",)

#: The run-time parameters, in their order in the flat array ``P``: (slot, short name).  The
#: short names are the local names of the slices in the generated code.
PARAMS = (
    ("plant", "pp"),
    ("disturbance", "dp"),
    ("reference", "rp"),
    ("basis", "bp"),
    ("controller", "cp"),
    ("Gamma", "Gm"),
    ("filtered_error", "fp"),
    ("observer", "op"),
    ("state_observer", "sp"),
    ("actuator", "ap"),
)

#: How a run ended, as the compiled code reports it.  A gain that changed sign between two
#: evaluations (it vanished in between) is reported as the status ``singular-gain`` with its
#: own message.  The adaptive solver adds ``step-too-small`` (its step fell below 1e-14 max(1, |t|))
#: and ``chattering`` (a guard switching back and forth where the run does not slide).
STATUS = {"ok": 0, "diverged": 1, "singular-gain": 2, "gain-sign-change": 3, "step-too-small": 4, "chattering": 5}

#: What the controller sees during an evaluation: the true state at ``t``, a new sample (from
#: which it computes ``u``), or the last sample with the ``u`` held since (sampled-data control).
SEES = {"true-state": 0, "new-sample": 1, "held-sample": 2}


def block_slices(sizes: dict[str, int]) -> dict[str, tuple[int, int]]:
    """``{block: (start, stop)}`` in the state vector, from each block's size."""
    out, start = {}, 0
    for name in BLOCKS:
        out[name] = (start, start + sizes[name])
        start += sizes[name]
    return out


def _code(name: str) -> str:
    return name.upper().replace("-", "_")


def signals(actuated: bool = False) -> tuple[str, ...]:
    """The algebraic signals of a loop, in their order (then ``e1..en``)."""
    return SIGNALS + ACTUATOR_SIGNALS if actuated else SIGNALS


def constants(sizes: dict[str, int], actuated: bool = False) -> str:
    """Python source of the constants a generated module uses: the block sizes ``N_x``, ``N_eta``...
    and bounds ``B_x = (lo, hi)``..., ``N_S`` (the state's size), the signal indices ``SIG_u``,
    ``SIG_d``, ``SIG_D``... (names as in :data:`SIGNALS`, so ``d`` and ``D`` stay apart; with an
    actuator also :data:`ACTUATOR_SIGNALS`), ``N_SIG``,
    the status codes ``OK``... and ``SEES_TRUE_STATE``..."""
    slices = block_slices(sizes)
    lines = [f"N_{b} = {sizes[b]}" for b in BLOCKS]
    lines += [f"B_{b} = ({lo}, {hi})" for b, (lo, hi) in slices.items()]
    lines.append(f"N_S = {sum(sizes[b] for b in BLOCKS)}")
    names = signals(actuated)
    lines += [f"SIG_{s} = {i}" for i, s in enumerate(names)]
    lines.append(f"N_SIG = {len(names)}")
    lines += [f"{_code(k)} = {v}" for k, v in STATUS.items()]
    lines += [f"SEES_{_code(k)} = {v}" for k, v in SEES.items()]
    return "\n".join(lines)


def unpack_params(indent: str = "    ", names: tuple[str, ...] | None = None) -> str:
    """The lines that name the parameter slices in generated code: ``pp = P[off[0] : off[1]]``...,
    all of them or only ``names`` (short names: ``("dp", "op")``)."""
    shorts = [short for _, short in PARAMS]
    unknown = set(names or ()) - set(shorts)
    if unknown:
        raise ValueError(f"unpack_params: no parameter slice named {', '.join(sorted(unknown))}")
    return f"\n{indent}".join(f"{short} = P[off[{i}] : off[{i + 1}]]" for i, short in enumerate(shorts)
                              if names is None or short in names)
