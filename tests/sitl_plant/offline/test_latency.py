"""The yaw loop with the delays of a real link, offline: injected by ``sim.Latency``.

PX4's gyro low-pass (IMU_GYRO_CUTOFF 40 Hz) and a few milliseconds of transport make the yaw
rate the law sees older than the torque it commands; the companion's default controller
predicts the rate over that delay (control.yaw_rate_prediction = model), the paper's law
(measured) takes it as it comes.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from companion.control.position import circle_reference
from companion.process.settings import flight_controller, load_settings
from sitl_plant.offline.scenarios import SCENARIOS
from sitl_plant.offline.sim import DEFAULT_RATES, Latency, Trace, _Delayed, run_flight
from sitl_plant.physics.dynamics import WaterSurfacePlant, initial_state
from vehicle.limits import YAW_RATE_LIMIT_RAD_S
from vehicle.model import RobotParams

#: PX4 on a flight controller: the 40 Hz gyro low-pass, the ATTITUDE 4 ms old at the control
#: instant, 4 ms more to the wheels (cycle and CAN).
PX4_LINK = Latency(rate_lowpass_hz=40.0, measurement_delay_s=0.004, wheel_delay_s=0.004)
#: The stand-in in real time: the true rate, the wheel commands 6 ms late.
LATE_WHEELS = Latency(wheel_delay_s=0.006)


@functools.cache  # deterministic (seed 0); the tests only read the trace, so each flight flies once
def _circle(prediction: str, latency: Latency | None, duration_s: float = 30.0) -> Trace:
    settings = load_settings(overrides=[f"control.yaw_rate_prediction={prediction}"])
    p = RobotParams()
    return run_flight(
        flight_controller(settings),
        circle_reference,
        duration_s,
        p,
        SCENARIOS["circle"].disturbance,
        initial_state(-2.0, -8.0, params=p),
        seed=0,
        latency=latency,
    )


def _ringing(tr: Trace) -> float:
    """std of r after 20 s, rad/s (the circle's rate is constant there)."""
    return float(np.std(tr["r"][tr.t >= 20.0]))


@pytest.mark.parametrize("latency", [PX4_LINK, LATE_WHEELS], ids=["px4-link", "late-wheels"])
def test_measured_rate_law_rings_with_the_delay(latency: Latency) -> None:
    """The cause: the law as the paper states it, lag-free in lockstep, rings with a few ms."""
    assert _ringing(_circle("measured", None)) < 0.002
    assert _ringing(_circle("measured", latency)) > 0.03


def test_measured_rate_law_breaks_the_limit_on_a_px4_link() -> None:
    tr = _circle("measured", PX4_LINK)
    assert float(np.max(np.abs(tr["r"]))) > YAW_RATE_LIMIT_RAD_S


@pytest.mark.parametrize(
    "latency",
    [None, PX4_LINK, LATE_WHEELS, Latency(rate_lowpass_hz=40.0)],
    ids=["none", "px4-link", "late-wheels", "filter-only"],
)
def test_predicted_rate_keeps_the_limit_without_ringing(latency: Latency | None) -> None:
    """The companion's default (prediction over 5.6 + 8 ms) holds for no delay up to the PX4 link."""
    tr = _circle("model", latency)
    assert float(np.max(np.abs(tr["r"]))) < 0.9 * YAW_RATE_LIMIT_RAD_S
    assert _ringing(tr) < 0.003
    err = np.hypot(tr["x"] - tr["x_ref"], tr["y"] - tr["y_ref"])[tr.t >= 20.0]
    assert float(err.max()) < 0.1


def test_delay_injection_shifts_measurements_and_commands() -> None:
    rates = DEFAULT_RATES
    d = _Delayed(Latency(measurement_delay_s=0.003, wheel_delay_s=0.002), rates)
    plant = WaterSurfacePlant(RobotParams())
    states = [[float(i)] + [0.0] * 17 for i in range(6)]
    seen = []
    for s in states:
        d.sense(s)
        seen.append(d.measured().x_m)
    assert seen == [0.0, 0.0, 0.0, 0.0, 1.0, 2.0]  # 3 steps old (the first sample until then)
    d.command(0, (1.0, 1.0, 1.0, 1.0), (5.0, -5.0))
    wheels = []
    for step in range(4):
        d.apply(step, plant)
        wheels.append(plant.commands[4])
    assert wheels == [0.0, 0.0, 5.0, 5.0]  # rotors at once, wheels 2 steps later
    assert plant.commands[:4] == [1.0, 1.0, 1.0, 1.0]


def test_no_latency_is_the_undelayed_loop() -> None:
    a = _circle("measured", None, 2.0)
    b = _circle("measured", Latency(), 2.0)
    np.testing.assert_array_equal(a["r"], b["r"])
