"""The interface of what the controller sees, documented once.

``None`` in a loop's ``measurement`` slot is the paper's setting: the controller and the observer
see the exact state continuously.  A sensor changes that; the controller's side then runs on what
it provides, while the plant and the disturbance always evolve with the true state.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import numpy as np


class AbstractSensor(abc.ABC):
    """What the controller measures: a sampled, noisy copy of the state (or, later, an estimate)."""

    #: The component's name in experiment files (``type = "..."``).
    kind: ClassVar[str]

    @abc.abstractmethod
    def check(self, n: int) -> None:
        """Raise ``ValueError`` naming the field if the sensor does not fit an ``n``-state plant."""

    @abc.abstractmethod
    def steps_per_sample(self, dt: float) -> int:
        """Integration steps per sample, for a fixed step ``dt``."""

    @abc.abstractmethod
    def noise(self, n_samples: int, n: int) -> np.ndarray:
        """The noise added at each sample, shape ``(n_samples, n)``."""
