"""The loop-latency bench's autopilot answers the companion's set-up as PX4 does, so the real
companion passes its pre-arm check, enters OFFBOARD and arms before the bench times it."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from bench.loop_latency import PX4_VERSION, FakeVehicle, answer_setup, fit_params
from companion.process.preflight import PreflightSettings, evaluate, required_params
from mavlink_bridge.params import decode_value
from mavlink_bridge.profiles import SetpointProfile
from mavlink_bridge.px4_modes import OFFBOARD, POSCTL


def test_its_parameters_pass_the_companions_pre_arm_check() -> None:
    params = fit_params()
    profile, settings = SetpointProfile.ACTUATOR_LEGACY, PreflightSettings()
    names = required_params(profile, PX4_VERSION, settings)
    assert names and evaluate(profile, PX4_VERSION, {n: params.get(n) for n in names}, settings) == []


def test_it_answers_version_parameter_reads_mode_and_arming() -> None:
    params, vehicle = fit_params(), FakeVehicle(POSCTL)
    comp = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def cmd(command: int, *p: float) -> list:
        p7 = (list(p) + [0.0] * 7)[:7]
        return answer_setup(ap, comp.command_long_encode(1, 1, command, 0, *p7), params, vehicle)

    version = cmd(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert [m.get_type() for m in version] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert version[1].flight_sw_version >> 8 == (1 << 16) | (13 << 8) | 3
    (value,) = answer_setup(ap, comp.param_request_read_encode(1, 1, b"COM_OBL_ACT", -1), params, vehicle)
    assert value.param_id == "COM_OBL_ACT"
    assert decode_value(value.param_value, value.param_type) == params.get("COM_OBL_ACT")
    assert answer_setup(ap, comp.param_request_read_encode(1, 1, b"NO_SUCH", -1), params, vehicle) == []
    assert not vehicle.armed and vehicle.mode == POSCTL
    cmd(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)
    cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert vehicle.mode == OFFBOARD and vehicle.armed
    cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)
    assert not vehicle.armed
