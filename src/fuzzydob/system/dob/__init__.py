"""Disturbance observers: estimates ``D_hat`` of the smooth part ``D`` of the disturbance (2).

One file per observer, each implementing :class:`~.base.AbstractDisturbanceObserver`:

``state-gain``      Section III, (14)-(16): ``k(x) = k0 + phi(x)``, ``k_dot`` by the chain rule
                    or the sliding-mode differentiator (Remark 5).
``set-invariance``  Section IV, (28)-(29): constant ``c2``, no knowledge of ``phi``.
``constant-gain``   The classic nonlinear disturbance observer on ``x_n``, the baseline.
``none``            ``D_hat = 0``.

and a further baseline, not in the paper:

``eso``             The linear extended state observer of ADRC (Gao 2003): the state and the
                    total disturbance from ``y`` alone; the fuzzy system off.

A new observer is one new file here and one line in :data:`OBSERVERS` (see
``docs/architecture.md``).
"""

from .base import AbstractDisturbanceObserver
from .constant_gain import ConstantGainObserver
from .eso import ExtendedStateObserver
from .none import NoObserver
from .set_invariance import SetInvarianceObserver
from .state_gain import StateGainObserver

#: The observers by name, as in files and on the command line.
OBSERVERS = {cls.kind: cls for cls in (StateGainObserver, SetInvarianceObserver, ConstantGainObserver, NoObserver)}
#: The paper's observers (the reproduction compares these) and the further baselines.
ALL_OBSERVERS = {**OBSERVERS, ExtendedStateObserver.kind: ExtendedStateObserver}

__all__ = ["ALL_OBSERVERS", "OBSERVERS", "AbstractDisturbanceObserver", "ConstantGainObserver", "ExtendedStateObserver",
           "NoObserver", "SetInvarianceObserver", "StateGainObserver"]
