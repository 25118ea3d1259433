"""Disturbances injected on the plant's channels (READING.md §6).

"A random disturbance with mean μ and variance σ²" is μ + N(0, σ²), resampled every physics
step from a seeded generator. A step adds ``step_value`` from ``step_time_s`` on. Values are
accelerations: rad/s² on roll/pitch/yaw, m/s² on surge/sway/heave (body FRD).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

CHANNELS: tuple[str, ...] = ("surge", "sway", "heave", "roll", "pitch", "yaw")


@dataclass(frozen=True, slots=True)
class DisturbanceSpec:
    """One channel's disturbance: constant ``mean`` + step + Gaussian of ``variance``."""

    channel: str
    mean: float = 0.0
    variance: float = 0.0
    step_time_s: float | None = None
    step_value: float = 0.0

    def __post_init__(self) -> None:
        if self.channel not in CHANNELS:
            raise ValueError(f"unknown disturbance channel {self.channel!r}; known: {CHANNELS}")
        if self.variance < 0.0:
            raise ValueError("variance must be ≥ 0")


class Disturbance:
    """Samples a set of ``DisturbanceSpec`` each physics step, deterministically per seed."""

    def __init__(self, specs: tuple[DisturbanceSpec, ...] = (), seed: int = 0) -> None:
        self.specs = specs
        self._rng = random.Random(seed)
        self._index = {c: i for i, c in enumerate(CHANNELS)}

    def sample(self, t_s: float) -> list[float]:
        """Accelerations on (surge, sway, heave, roll, pitch, yaw) at time ``t_s``."""
        out = [0.0] * 6
        for s in self.specs:
            v = s.mean
            if s.step_time_s is not None and t_s >= s.step_time_s:
                v += s.step_value
            if s.variance > 0.0:
                v += self._rng.gauss(0.0, math.sqrt(s.variance))
            out[self._index[s.channel]] += v
        return out
