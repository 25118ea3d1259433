"""Disturbances injected on the plant's channels (docs/paper.md §6).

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
        index = {c: i for i, c in enumerate(CHANNELS)}
        # (channel index, mean, step time or +inf, step value, standard deviation or 0)
        self._terms = [
            (
                index[s.channel],
                s.mean,
                math.inf if s.step_time_s is None else s.step_time_s,
                s.step_value,
                math.sqrt(s.variance),
            )
            for s in specs
        ]

    def normal_draws(self, n_steps: int) -> list[float]:
        """The standard normal draws of the next ``n_steps`` :meth:`sample` calls, from this
        generator (which they advance as those calls would): one per spec with a variance per
        step, in the specs' order, step after step; ``sample`` adds the spec's σ times each."""
        n = sum(1 for term in self._terms if term[4] > 0.0)
        gauss = self._rng.gauss
        return [gauss(0.0, 1.0) for _ in range(n_steps * n)]

    def sample(self, t_s: float) -> list[float]:
        """Accelerations on (surge, sway, heave, roll, pitch, yaw) at time ``t_s``."""
        out = [0.0] * 6
        gauss = self._rng.gauss
        for i, mean, step_t, step_v, sigma in self._terms:
            v = mean + step_v if t_s >= step_t else mean
            if sigma > 0.0:
                v += gauss(0.0, sigma)
            out[i] += v
        return out
