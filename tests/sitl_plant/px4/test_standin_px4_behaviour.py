"""The stand-in over the wire, on a simulated clock, doing what PX4 does (even where unsafe).

Each test names the PX4 source (paths in the PX4 tree) or the SITL build its behaviour was
read from. Time is the test's: nothing here depends on the wall clock.
"""

from __future__ import annotations

import itertools
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge.profiles import SetpointProfile
from mavlink_bridge.px4_modes import HOLD, OFFBOARD, Px4MainMode
from sitl_plant.px4 import ftp
from sitl_plant.px4.commander import LAND

M = mavlink
SETTLED = dict(estimator_settle_s=0.0)


def keepalive(c):
    """The actuator-set profile's keep-alive: zero-rate SET_ATTITUDE_TARGET (thrust 0)."""
    return lambda _t: c.rates_setpoint(0.0)


def set_actuator(c, values, index=0.0):
    return c.command(M.MAV_CMD_DO_SET_ACTUATOR, *values, math.nan, math.nan, index)


def test_heartbeat_is_1_hz_only_through_mode_changes_and_arming(sim_client):
    """mavlink_main.cpp: HEARTBEAT at a constant 1 Hz, never on change (seen on v1.15.2)."""
    c = sim_client((1, 15, 2), **SETTLED)
    c.advance(0.5)
    c.rates_setpoint(0.3)
    assert c.set_mode(Px4MainMode.OFFBOARD) == M.MAV_RESULT_ACCEPTED
    assert c.arm() == M.MAV_RESULT_ACCEPTED
    c.advance(3.0, each=lambda _t: c.rates_setpoint(0.3))
    times = [t for t, _ in c.messages("HEARTBEAT")]
    assert all(b - a == pytest.approx(1.0, abs=0.005) for a, b in itertools.pairwise(times))
    last = c.messages("HEARTBEAT")[-1][1]
    assert last.custom_mode == 6 << 16 and last.base_mode == 0x81  # rates: CUSTOM | ARMED only


def test_actuator_set_latched_without_timeout_and_kept_through_hold_on_115(sim_client):
    """FunctionActuatorSet.hpp (no timeout, 1.15 skips non-finite), mixer_module.cpp (output in
    any mode while armed): Hold cannot stop the last rotor command. Acked ACCEPTED (1.15)."""
    c = sim_client((1, 15, 2), com_obl_rc_act=5, **SETTLED)
    c.rates_setpoint(0.0)
    assert c.set_mode(Px4MainMode.OFFBOARD) == M.MAV_RESULT_ACCEPTED and c.arm() == M.MAV_RESULT_ACCEPTED
    assert set_actuator(c, (0.2, 0.4, 0.6, 0.8)) == M.MAV_RESULT_ACCEPTED
    c.advance(0.5, each=keepalive(c))
    req = c.standin.actuator_request
    assert req.profile is SetpointProfile.ACTUATOR_SET
    assert req.rotor_cmd_norm == pytest.approx((0.6, 0.7, 0.8, 0.9))
    assert set_actuator(c, (math.nan, -1.0, math.nan, math.nan)) == M.MAV_RESULT_ACCEPTED  # never DENIED
    c.advance(3.0)  # no keep-alive, no actuator commands: failsafe Hold
    req = c.standin.actuator_request
    assert req.mode == HOLD and req.failsafe_active and req.armed
    assert req.rotor_cmd_norm == pytest.approx((0.6, 0.0, 0.8, 0.9))  # NaN skipped: kept


def test_actuator_set_on_1140_sends_no_ack_and_nan_goes_to_the_disarmed_value(sim_client):
    """1.14.0 commander ignores DO_SET_ACTUATOR (no COMMAND_ACK); FunctionActuatorSet writes NaN."""
    c = sim_client((1, 14, 0), **SETTLED)
    c.rates_setpoint(0.0)
    c.set_mode(Px4MainMode.OFFBOARD)
    c.arm()
    assert set_actuator(c, (0.2, 0.4, 0.6, 0.8)) is None
    assert set_actuator(c, (math.nan, 0.4, 0.6, 0.8)) is None
    assert c.standin.actuator_request.rotor_cmd_norm == pytest.approx((0.0, 0.7, 0.8, 0.9))


def test_actuator_set_keepalive_is_auto_disarmed_after_com_disarm_prflt(sim_client):
    """MulticopterLandDetector.cpp + Commander::handleAutoDisarm: zero thrust keep-alive → landed,
    no takeoff → disarmed after COM_DISARM_PRFLT (10 s)."""
    c = sim_client((1, 15, 2), **SETTLED)
    c.rates_setpoint(0.0)
    c.set_mode(Px4MainMode.OFFBOARD)
    c.arm()
    set_actuator(c, (0.5, 0.5, 0.5, 0.5))
    c.advance(9.9, each=keepalive(c))
    assert c.standin.armed
    c.advance(0.2, each=keepalive(c))
    assert not c.standin.armed and c.standin.actuator_request.rotor_cmd_norm == (0.0, 0.0, 0.0, 0.0)


def test_legacy_113_rate_controller_drives_passthrough_outside_offboard(sim_client):
    """MulticopterRateControl.cpp (≤ 1.13) publishes actuator_controls_0 in every armed mode
    with rate control; through a pass-through mixer motor 1 = roll torque … 4 = thrust, ≈ mid
    output. In OFFBOARD the companion's controls, kept with no staleness check; after the loss
    (COM_OBL_ACT 0 Land) the rate controller's again."""
    c = sim_client((1, 13, 3), **SETTLED)
    controls = [0.6, -0.2, 0.0, 0.4, 0.0, 0.0, 0.0, 0.0]
    send = lambda _t: c.send(c.mav.set_actuator_control_target_encode(0, 0, 1, 1, controls))  # noqa: E731
    c.advance(0.1, each=send)
    assert c.set_mode(Px4MainMode.OFFBOARD) == M.MAV_RESULT_ACCEPTED and c.arm() == M.MAV_RESULT_ACCEPTED
    c.advance(0.1, each=send)
    assert c.standin.actuator_request.rotor_cmd_norm == pytest.approx((0.8, 0.4, 0.5, 0.7))
    c.advance(1.5)
    req = c.standin.actuator_request
    assert req.mode == LAND and req.armed
    assert req.rotor_cmd_norm == pytest.approx((0.5, 0.5, 0.5, 0.5), abs=1e-3)


def test_commands_for_another_system_are_failed_and_unknown_intervals_failed(sim_client):
    """mavlink_receiver.cpp: a misaddressed COMMAND_LONG (or target_system 0) is acked FAILED;
    SET_MESSAGE_INTERVAL for an unknown id or HEARTBEAT → FAILED (mavlink_main.cpp);
    GET_MESSAGE_INTERVAL sends MESSAGE_INTERVAL before the ack."""
    c = sim_client((1, 15, 2))
    assert c.arm() == M.MAV_RESULT_TEMPORARILY_REJECTED  # not settled (≈ 25 s on PX4 SITL)
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=(2, 1)) == M.MAV_RESULT_FAILED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=(0, 0)) == M.MAV_RESULT_FAILED
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 54321, 10_000) == M.MAV_RESULT_FAILED
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 10_000) == M.MAV_RESULT_FAILED
    n = len(c.received)
    assert c.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE) == M.MAV_RESULT_ACCEPTED
    kinds = [m.get_type() for _, m in c.received[n:] if m.get_type() in ("MESSAGE_INTERVAL", "COMMAND_ACK")]
    assert kinds[:2] == ["MESSAGE_INTERVAL", "COMMAND_ACK"]
    assert c.messages("MESSAGE_INTERVAL")[-1][1].interval_us == 10_000


def test_stream_rates_and_loss_timer_run_on_the_injected_clock(sim_client):
    """Lockstep: the schedules and COM_OF_LOSS_T count the time the caller gives, not wall time."""
    c = sim_client((1, 15, 2), **SETTLED)
    c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 4000)
    t0 = c.t_s
    c.advance(2.0)
    assert len(c.messages("ATTITUDE", since_s=t0)) == pytest.approx(500, abs=1)
    c.rates_setpoint(0.3)
    c.set_mode(Px4MainMode.OFFBOARD)
    c.arm()
    c.advance(1.0 - 0.004 * 2)
    assert c.standin.mode == OFFBOARD
    c.advance(0.02)
    assert c.standin.failsafe_active


def test_ftp_is_answered_at_once(sim_client):
    """mavlink_ftp.cpp answers every request: a NAK echoing the opcode, so a ground station
    falls back to the parameter protocol without waiting for its timeout."""
    c = sim_client((1, 15, 2))
    req = ftp.HEADER.pack(7, 0, ftp.OP_OPEN_FILE_RO, 18, 0, 0, 0, 0) + b"@PARAM/param.pck\x00"
    c.send(c.mav.file_transfer_protocol_encode(0, 1, 1, list(req.ljust(251, b"\x00"))))
    c.advance(0.004)
    ((_, reply),) = c.messages("FILE_TRANSFER_PROTOCOL")
    seq, _session, opcode, size, req_opcode = ftp.parse_header(reply.payload)
    assert (seq, opcode, req_opcode, size) == (8, ftp.OP_NAK, ftp.OP_OPEN_FILE_RO, 1)
    assert reply.target_system == 1 and reply.target_component == 191


def test_companion_heartbeat_loss_is_reported(sim_client):
    """Commander: "Connection to mission computer lost" after COM_OBC_LOSS_T (5 s) without a
    MAV_TYPE_ONBOARD_CONTROLLER heartbeat (seen on v1.15.2)."""
    c = sim_client((1, 15, 2))
    hb = c.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    c.advance(2.0, each=lambda t: c.send(hb) if round(t * 250) % 250 == 0 else None)
    c.advance(4.9)
    assert "Connection to mission computer lost" not in c.texts()
    c.advance(0.2)
    assert "Connection to mission computer lost" in c.texts()


def test_com_of_loss_t_set_over_the_link_takes_effect_at_once(sim_client):
    """The commander's parameters are read again after a PARAM_SET (they are cached between
    changes): with COM_OF_LOSS_T set to 0.3 s after the commander has run on the default 1 s,
    the offboard loss comes 0.3 s after the last setpoint."""
    c = sim_client((1, 15, 2), **SETTLED)
    c.advance(0.1)  # the commander has run on COM_OF_LOSS_T = 1 s
    c.send(c.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.3, M.MAV_PARAM_TYPE_REAL32))
    c.advance(0.004)
    assert c.standin.params.get_float("COM_OF_LOSS_T") == pytest.approx(0.3)
    c.rates_setpoint(0.3)
    c.set_mode(Px4MainMode.OFFBOARD)
    c.arm()
    c.advance(0.3 - 0.004 * 2)
    assert c.standin.mode == OFFBOARD and not c.standin.failsafe_active
    c.advance(0.02)
    assert c.standin.failsafe_active
