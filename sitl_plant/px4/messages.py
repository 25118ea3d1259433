"""Encoders for the messages the stand-in sends, from typed state (pure)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge.px4_modes import Px4MainMode, Px4Mode

from .state import ActuatorRequest
from .telemetry import VehicleTelemetry, euler_to_quaternion

M = mavlink
PWM_DISARMED_US = 900
PWM_MIN_US = 1000
PWM_MAX_US = 2000
HIGHRES_FIELDS_ACCEL_GYRO = 0x3F
#: MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET (bit 10): newer pymavlink names it RESERVED3.
CAP_SET_ACTUATOR_TARGET = getattr(M, "MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET", 1024)


def time_boot_ms(t_s: float) -> int:
    return round(t_s * 1000.0) & 0xFFFFFFFF


def time_usec(t_s: float) -> int:
    return round(t_s * 1e6)


_MANUAL_ATTITUDE = frozenset(
    {Px4MainMode.MANUAL, Px4MainMode.STABILIZED, Px4MainMode.ALTCTL, Px4MainMode.POSCTL}
)


def base_mode(mode: Px4Mode, armed: bool, offboard_kind: str | None) -> int:
    """HEARTBEAT.base_mode from the control-mode flags (PX4 ``streams/HEARTBEAT.hpp``).

    Manual input for the manual modes (and ACRO), STABILIZE when attitude control is on
    (multicopter MANUAL included), AUTO | GUIDED for the auto modes; in OFFBOARD the flags follow
    the setpoint kind (rates or actuator: none; attitude or position: STABILIZE).
    """
    flags = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= M.MAV_MODE_FLAG_SAFETY_ARMED
    main = mode.main
    if main in _MANUAL_ATTITUDE or main == Px4MainMode.ACRO:
        flags |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if main in _MANUAL_ATTITUDE or (
        main == Px4MainMode.OFFBOARD and offboard_kind in ("attitude", "position")
    ):
        flags |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
    if main == Px4MainMode.AUTO:
        flags |= (
            M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
        )
    return flags


def heartbeat_fields(
    mav: mavlink.MAVLink, mode: Px4Mode, armed: bool, system_status: int, offboard_kind: str | None
) -> mavlink.MAVLink_message:
    return mav.heartbeat_encode(
        M.MAV_TYPE_QUADROTOR,
        M.MAV_AUTOPILOT_PX4,
        base_mode(mode, armed, offboard_kind),
        mode.custom_mode,
        system_status,
    )


def sys_status(mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    sensors = (
        M.MAV_SYS_STATUS_SENSOR_3D_GYRO
        | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    )
    return mav.sys_status_encode(sensors, sensors, sensors, 100, 16000, -1, -1, 0, 0, 0, 0, 0, 0)


def extended_sys_state(mav: mavlink.MAVLink, armed: bool) -> mavlink.MAVLink_message:
    landed = M.MAV_LANDED_STATE_IN_AIR if armed else M.MAV_LANDED_STATE_ON_GROUND
    return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)


# The streams sent every period or so come as the constructor's values too (``*_values``),
# for ``MavConnection.send_values``; the message functions build their message from them.


def attitude_values(t_s: float, v: VehicleTelemetry) -> tuple[Any, ...]:
    return (
        time_boot_ms(t_s),
        v.roll_rad,
        v.pitch_rad,
        v.yaw_rad,
        v.rollspeed_rad_s,
        v.pitchspeed_rad_s,
        v.yawspeed_rad_s,
    )


def attitude(mav: mavlink.MAVLink, t_s: float, v: VehicleTelemetry) -> mavlink.MAVLink_message:
    return mav.attitude_encode(*attitude_values(t_s, v))


def attitude_quaternion_values(t_s: float, v: VehicleTelemetry) -> tuple[Any, ...]:
    w, x, y, z = euler_to_quaternion(v.roll_rad, v.pitch_rad, v.yaw_rad)
    return (
        time_boot_ms(t_s),
        w,
        x,
        y,
        z,
        v.rollspeed_rad_s,
        v.pitchspeed_rad_s,
        v.yawspeed_rad_s,
        [0.0, 0.0, 0.0, 0.0],
    )


def attitude_quaternion(mav: mavlink.MAVLink, t_s: float, v: VehicleTelemetry) -> mavlink.MAVLink_message:
    return mav.attitude_quaternion_encode(*attitude_quaternion_values(t_s, v))


def highres_imu(mav: mavlink.MAVLink, t_s: float, v: VehicleTelemetry) -> mavlink.MAVLink_message:
    return mav.highres_imu_encode(*highres_imu_values(t_s, v))


def highres_imu_values(t_s: float, v: VehicleTelemetry) -> tuple[Any, ...]:
    return (
        time_usec(t_s),
        v.ax_m_s2,
        v.ay_m_s2,
        v.az_m_s2,
        v.rollspeed_rad_s,
        v.pitchspeed_rad_s,
        v.yawspeed_rad_s,
        0.21,
        0.0,
        -0.43,
        1013.25,
        0.0,
        -v.z_m,
        20.0,
        HIGHRES_FIELDS_ACCEL_GYRO,
    )


def local_position_ned_values(t_s: float, v: VehicleTelemetry) -> tuple[Any, ...]:
    return (time_boot_ms(t_s), v.x_m, v.y_m, v.z_m, v.vx_m_s, v.vy_m_s, v.vz_m_s)


def local_position_ned(mav: mavlink.MAVLink, t_s: float, v: VehicleTelemetry) -> mavlink.MAVLink_message:
    return mav.local_position_ned_encode(*local_position_ned_values(t_s, v))


def home_position(
    mav: mavlink.MAVLink, t_s: float, lat_deg: float, lon_deg: float, alt_m: float
) -> mavlink.MAVLink_message:
    return mav.home_position_encode(
        int(lat_deg * 1e7),
        int(lon_deg * 1e7),
        int(alt_m * 1000),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        time_usec(t_s),
    )


def timesync_beacon(mav: mavlink.MAVLink, t_s: float) -> mavlink.MAVLink_message:
    return mav.timesync_encode(0, int(t_s * 1e9))


def rotor_pwm_us(request: ActuatorRequest) -> list[int]:
    """PWM of outputs 1-4 as PX4 would drive them (disarmed: PWM_DISARMED)."""
    if not request.armed:
        return [PWM_DISARMED_US] * 4
    return [round(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * u) for u in request.rotor_cmd_norm]


def servo_output_raw(mav: mavlink.MAVLink, t_s: float, request: ActuatorRequest) -> mavlink.MAVLink_message:
    pwm = rotor_pwm_us(request)
    return mav.servo_output_raw_encode(time_usec(t_s) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)


def actuator_output_status(
    mav: mavlink.MAVLink, t_s: float, request: ActuatorRequest
) -> mavlink.MAVLink_message:
    """ACTUATOR_OUTPUT_STATUS with the applied rotor commands 1-4 in [0, 1]."""
    values = list(request.rotor_cmd_norm) + [0.0] * 28
    return mav.actuator_output_status_encode(time_usec(t_s), 0x0F, values)


def autopilot_version(
    mav: mavlink.MAVLink, version: tuple[int, int, int], legacy_actuator: bool, uid: int
) -> mavlink.MAVLink_message:
    caps = (
        M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    )
    if legacy_actuator:
        caps |= CAP_SET_ACTUATOR_TARGET
    major, minor, patch = version
    sw = (major << 24) | (minor << 16) | (patch << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
    return mav.autopilot_version_encode(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid)
