"""The stand-in's stream values (``*_values``, extension fields left to their defaults) pack
to the bytes of the messages its encoders build."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge import fastpath
from sitl_plant.px4 import messages as enc
from sitl_plant.px4.telemetry import VehicleTelemetry


def _telemetry(k: int) -> VehicleTelemetry:
    f = [math.sin(0.37 * k + i) * (1 + i) for i in range(15)]
    return VehicleTelemetry(*f, rotor_applied_norm=(0.1, 0.2, 0.3, 0.4))  # type: ignore[arg-type]


def test_values_build_the_same_message_as_the_encoders() -> None:
    by_message, by_values = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 1, 1)
    cases = (
        (enc.attitude_values, enc.attitude, mavlink.MAVLink_attitude_message),
        (
            enc.attitude_quaternion_values,
            enc.attitude_quaternion,
            mavlink.MAVLink_attitude_quaternion_message,
        ),
        (enc.highres_imu_values, enc.highres_imu, mavlink.MAVLink_highres_imu_message),
        (enc.local_position_ned_values, enc.local_position_ned, mavlink.MAVLink_local_position_ned_message),
    )
    for k in range(50):
        t, v = 0.004 * k + 1.234, _telemetry(k)
        for values, message, cls in cases:
            m = message(by_message, t, v)
            assert type(m) is cls
            assert fastpath.pack_values(cls, values(t, v), by_values) == fastpath.pack(m, by_message)
