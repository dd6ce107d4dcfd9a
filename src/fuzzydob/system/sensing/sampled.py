"""What the controller measures: sampled-data control and sensor noise.

By default (the paper's setting) the controller and observer see the exact state continuously.
A :class:`Measurement` makes the controller a sampled-data one: every ``sample_time`` seconds
(default: every integration step) it reads ``x + noise``, with seeded Gaussian noise of standard
deviation ``noise_std`` per state, computes ``u`` by (8) and holds it until the next sample.
Between samples its own states (``W_hat``, the observer, the differentiator) integrate their
equations with the held measurement.  The plant and the disturbance always evolve with the true
state; recorded errors ``e1..en`` and ``y_d`` are the true ones, while ``e_f``, ``d_hat``, ``k``
and ``k_dot`` are what the controller computes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .base import AbstractSensor


@dataclass(frozen=True)
class Measurement(AbstractSensor):
    """Sampled-data controller with seeded Gaussian sensor noise.

    Parameters
    ----------
    sample_time
        Controller period in seconds, a whole number of integration steps; ``None`` means every
        step.
    noise_std
        Standard deviation of the noise on each measured state (one value for all, or one per
        state).
    seed
        Seed of the noise generator: the same seed gives the same run.
    """

    sample_time: float | None = None
    noise_std: float | tuple[float, ...] = 0.0
    seed: int = 0

    kind: ClassVar[str] = "sampled"

    def __post_init__(self):
        if self.sample_time is not None and not (isinstance(self.sample_time, (int, float)) and math.isfinite(self.sample_time) and self.sample_time > 0):
            raise ValueError(f"measurement.sample_time: must be > 0 (or absent), got {self.sample_time!r}")
        std = self.noise_std
        values = (std,) if np.ndim(std) == 0 else tuple(std)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in values):
            raise ValueError(f"measurement.noise_std: must be >= 0, got {std!r}")
        object.__setattr__(self, "noise_std", float(std) if np.ndim(std) == 0 else tuple(float(v) for v in std))
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"measurement.seed: must be an integer >= 0, got {self.seed!r}")

    def check(self, n: int) -> None:
        if isinstance(self.noise_std, tuple) and len(self.noise_std) != n:
            raise ValueError(f"measurement.noise_std: need 1 or n = {n} values, got {len(self.noise_std)}")

    def steps_per_sample(self, dt: float) -> int:
        """Integration steps per sample; ``ValueError`` naming ``measurement.sample_time`` unless
        it is a whole number of steps ``dt``."""
        if self.sample_time is None:
            return 1
        ratio = self.sample_time / dt
        k = round(ratio) if math.isfinite(ratio) else 0
        if k < 1 or abs(k * dt - self.sample_time) > 1e-9 * max(1.0, self.sample_time):
            raise ValueError(f"measurement.sample_time: must be a whole number of steps dt = {dt}, got {self.sample_time}")
        return k

    def noise(self, n_samples: int, n: int) -> np.ndarray:
        """The noise added at each sample, shape ``(n_samples, n)``; a pure function of the seed."""
        std = np.broadcast_to(np.asarray(self.noise_std, dtype=float), (n,))
        return np.random.default_rng(self.seed).standard_normal((n_samples, n)) * std
