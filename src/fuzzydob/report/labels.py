"""Names and units of what the package shows: a system's states and input (:class:`Labels`), the
paper's two examples' (:data:`LABELS`), and the metrics' units (:data:`UNITS`, ``docs/outputs.md``).

Plain data, below every figure, table and page that uses it (runs, studies, tuning, theory)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Labels:
    """Display names and units of a system's states and input."""

    states: tuple[str, ...] = ()
    units: tuple[str, ...] = ()
    input_unit: str = ""
    eta: str = ""

    def state(self, i: int) -> str:
        name = self.states[i] if i < len(self.states) else f"$x_{{{i + 1}}}$"
        unit = self.units[i] if i < len(self.units) else ""
        return f"{name} [{unit}]" if unit else name

    def error(self, i: int) -> str:
        unit = self.units[i] if i < len(self.units) else ""
        return f"$e_{{{i + 1}}}$ [{unit}]" if unit else f"$e_{{{i + 1}}}$"

    @property
    def input(self) -> str:
        return f"$u$ [{self.input_unit}]" if self.input_unit else "$u$"

    @property
    def reference(self) -> str:
        """The reference's name: the output's symbol with a subscript d (``$\\theta_d$`` for
        ``pitch $\\theta$``), ``$y_d$`` without a named output."""
        parts = self.states[0].split("$") if self.states else []
        symbol = parts[-2].strip() if len(parts) >= 3 else ""
        if not symbol:
            return "$y_d$"
        return f"${{{symbol}}}_d$" if any(c in symbol for c in "_^") else f"${symbol}_d$"


LABELS = {
    1: Labels(eta="$g(x_1,t)$"),
    2: Labels(states=(r"pitch $\theta$", "pitch rate $q$"), units=("rad", "rad/s"), input_unit="rad", eta=r"$\mu(\theta)$"),
}

TABLE_COLUMNS = (
    "example", "observer", "status", "tracking", "t_end", "rms_e1_last10s", "max_abs_e1_last10s", "iae_e1",
    "max_abs_u", "control_energy", "switch_events", "final_D_error",
)


#: Units of the metrics: ``[y]``, ``[u]`` and ``[d]`` stand for those of the output, the input and
#: the disturbance (``[x_n]/s``) where a system does not name them.
UNITS = {
    "t_end": "s", "window": "s", "rms_e1_last10s": "[y]", "max_abs_e1_last10s": "[y]", "iae_e1": "[y] s",
    "max_abs_u": "[u]", "control_energy": "[u]^2 s", "switch_events": "count", "final_D_error": "[d]",
}
#: Units of the metrics of a loop with an actuator (``fuzzydob.system.actuator``), which no other has.
ACTUATOR_UNITS = {"max_abs_u_applied": "[u]", "time_saturated": "s"}


def units(labels: Labels, n: int) -> dict[str, str]:
    """:data:`UNITS` and :data:`ACTUATOR_UNITS` with the concrete units of ``labels`` where it gives them (``n``: the order)."""
    x_n = labels.units[n - 1] if len(labels.units) >= n else ""
    known = {
        "[y]": labels.units[0] if labels.units else "",
        "[u]": labels.input_unit,
        "[d]": (x_n[:-2] + "/s^2" if x_n.endswith("/s") else x_n + "/s") if x_n else "",
    }
    out = {}
    for key, unit in {**UNITS, **ACTUATOR_UNITS}.items():
        for generic, concrete in known.items():
            if concrete:
                unit = unit.replace(generic, concrete)
        out[key] = unit
    return out
