"""Disturbance: the draws its samples are made of."""

import math

from sitl_plant.physics.disturbance import CHANNELS, Disturbance, DisturbanceSpec

SPECS = (
    DisturbanceSpec("roll", 1.0, 0.1),
    DisturbanceSpec("surge", 0.5),  # no variance: no draw
    DisturbanceSpec("pitch", -0.2, 0.04, step_time_s=0.003, step_value=2.0),
)


def test_normal_draws_are_the_draws_sample_scales_and_advance_the_generator_as_it_does():
    """``normal_draws(n)`` gives the standard normals the next n ``sample`` calls would take
    (one per spec with a variance, in the specs' order) and leaves the generator where they
    would: a sample after them equals the sample after n samples, to the bit."""
    n, h = 7, 0.001
    drawn, sampled = Disturbance(SPECS, 5), Disturbance(SPECS, 5)
    z = drawn.normal_draws(n)
    assert len(z) == 2 * n
    roll, pitch, surge = (CHANNELS.index(c) for c in ("roll", "pitch", "surge"))
    for k in range(n):
        t = k * h
        out = sampled.sample(t)
        assert out[roll] == 1.0 + math.sqrt(0.1) * z[2 * k]
        assert out[pitch] == (1.8 if t >= 0.003 else -0.2) + math.sqrt(0.04) * z[2 * k + 1]
        assert out[surge] == 0.5
    assert drawn.sample(n * h) == sampled.sample(n * h)
