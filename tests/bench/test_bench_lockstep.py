"""The lockstep bench's CPU figures (no timing): what they mean and when they are absent."""

from __future__ import annotations

import math

import pytest

from bench.lockstep_vs_offline import cpu_bounds


def test_plant_only_bound_is_the_offline_cpu_over_the_plants() -> None:
    # The figures of a run on this machine kind: offline 85 µs, plant 340 µs, companion 235 µs
    # of CPU per 4 ms period.
    b = cpu_bounds(85.0, 340.0, 235.0)
    assert b["plant_only_bound"] == pytest.approx(0.25)  # under 1/3 before any companion or hop
    assert b["cpu_ratio"] == pytest.approx(575.0 / 85.0)


@pytest.mark.parametrize("plant,companion", [(None, 235.0), (340.0, None), (0.0, 235.0)])
def test_a_missing_cpu_figure_gives_nan_not_a_number_that_looks_measured(plant, companion) -> None:
    b = cpu_bounds(85.0, plant, companion)
    assert math.isnan(b["plant_only_bound"]) and math.isnan(b["cpu_ratio"])
