"""One scenario, run the same way against real PX4 SITL and against the stand-in.

:func:`observe` drives a target from boot through every check and returns what a client saw,
as plain values (no timing beyond what a client can rely on). The tests compare the two.
One boot per version: PX4 needs ≈ 25 s to settle, so the checks that need a settled vehicle
come after the ones that need a fresh one.
"""

from __future__ import annotations

import itertools
import statistics
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl_plant.px4 import ftp

from .support import Target

M = mavlink
CUSTOM = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
OFFBOARD_MAIN = 6
HOLD = (4, 3)
PARAMS = (
    "COM_OF_LOSS_T",
    "COM_OBL_RC_ACT",
    "COM_OBL_ACT",
    "COM_DISARM_PRFLT",
    "COM_OBC_LOSS_T",
    "MC_ROLLRATE_P",
    "MC_ROLLRATE_I",
    "MC_ROLLRATE_D",
    "MC_ROLLRATE_K",
    "MC_RR_INT_LIM",
    "MC_PITCHRATE_P",
    "MC_YAWRATE_P",
    "MC_YAWRATE_I",
    "IMU_DGYRO_CUTOFF",
    "CA_ROTOR0_PX",
    "CA_ROTOR0_KM",
)
SETTLE_S = 60.0
RCL_EXCEPT_OFFBOARD = 1 << 2  # COM_RCL_EXCEPT bit 2: no RC-loss failsafe in OFFBOARD


def _int_bits(value: int) -> float:
    """An INT32 parameter as PARAM_SET carries it (bytewise in the float)."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


def _mode_of(hb: Any) -> tuple[int, int, bool]:
    return ((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF, bool(hb.base_mode & 0x80))


#: The loss items need the setpoint stream unbroken from the OFFBOARD entry until the mode is
#: read: a gap of PX4's COM_OF_LOSS_T (1 s, its default on 1.13-1.15) is a loss. A driver
#: descheduled for half of that on a loaded machine runs the item again, up to this often.
STREAM_GAP_LIMIT_S = 0.5
STREAM_ATTEMPTS = 3


def _stream(t: Target) -> Callable[[float], None]:
    """Zero-rate setpoints, sent by ``advance`` and while a command's ack is awaited: a reader
    kept waiting on a loaded machine must not open a gap that PX4 takes for a lost signal."""
    return lambda _t: t.rates_setpoint(0.0)


def _arm(t: Target, arm: bool = True, each: Callable[[float], None] | None = None) -> int | None:
    return t.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, each=each)


def _arm_when_ready(t: Target, budget_s: float = 40.0) -> int | None:
    """Arm, retrying once a second (setpoints streaming) while PX4 answers TEMPORARILY_REJECTED,
    for ``budget_s`` on the autopilot's clock."""
    c0 = t.clock()
    result = _arm(t, each=_stream(t))
    while result == M.MAV_RESULT_TEMPORARILY_REJECTED and t.clock() - c0 < budget_s:
        t.advance(1.0, _stream(t))
        result = _arm(t, each=_stream(t))
    return result


def _set_mode(t: Target, main: int, sub: int = 0, each: Callable[[float], None] | None = None) -> int | None:
    return t.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, float(main), float(sub), each=each)


def _mode_after(t: Target, seconds: float, stream: bool) -> tuple[int, int, bool]:
    each = (lambda _t: t.rates_setpoint(0.0)) if stream else None
    t.advance(seconds, each)
    hb = t.heartbeat(each)
    assert hb is not None, "no heartbeat"
    return _mode_of(hb)


def _mode_back(t: Target, want: tuple[int, int, bool], limit_s: float = 5.0) -> tuple[int, int, bool]:
    """Setpoints streaming again: the mode once a heartbeat shows ``want``, else the last one
    within ``limit_s`` on the autopilot's clock. How long PX4 takes to return after the first
    setpoint varies (on 1.15.2 SITL, loaded: a heartbeat 1.3 s after it still in Position, the
    next one in OFFBOARD), and a fixed wait would sample that delay, not where the vehicle goes."""
    each = lambda _t: t.rates_setpoint(0.0)  # noqa: E731
    c0 = t.clock()
    while True:
        hb = t.heartbeat(each)
        assert hb is not None, "no heartbeat"
        mode = _mode_of(hb)
        if mode == want or t.clock() - c0 >= limit_s:
            return mode


def heartbeat_at_1hz(stamps_s: list[float]) -> bool:
    """HEARTBEAT at a constant 1 Hz, from its arrivals on the autopilot's clock (s).

    PX4 sends it as a stream (``mavlink_stream.cpp``, ``MavlinkStream::update``): one sent late
    by less than half an interval keeps its schedule, so the next follows after two intervals
    less the delay. With PX4's mavlink thread late on its own clock (a loaded machine), single
    gaps run from 0.5 to 1.5 s while their mean stays 1 s. Judged: at least two gaps, median
    0.7-1.3 s, mean 0.8-1.25 s, none under 0.4 s (PX4's 0.5 s less the stamp's error: the
    arrival takes the newest boot time received before it)."""
    gaps = [b - a for a, b in itertools.pairwise(stamps_s)]
    if len(gaps) < 2:
        return False
    return 0.7 <= statistics.median(gaps) <= 1.3 and 0.8 <= statistics.fmean(gaps) <= 1.25 and min(gaps) > 0.4


def observe(t: Target, version: tuple[int, int, int]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    # --- boot: heartbeats (and the companion's heartbeat for the watch, then silence) -------
    first = None
    t_boot = tb = t.now()
    while first is None and t.now() - tb < 60.0:
        t.companion_heartbeat()
        first = t.heartbeat()
    assert first is not None, f"{t.kind}: no heartbeat within 60 s of boot"
    n0 = len(t.received)
    t.advance(4.0, lambda _t: t.companion_heartbeat(), period_s=1.0)
    hbs = t.on_clock("HEARTBEAT", n0)  # on the autopilot's clock: a late reader does not shift it
    out["boot_mode"] = (first.custom_mode, first.base_mode)
    out["heartbeat_1hz"] = heartbeat_at_1hz([c for c, _ in hbs])
    out["heartbeat_stamps_s"] = [round(c, 3) for c, _ in hbs]  # not compared: the reason shown
    out["boot_status"] = first.system_status
    # --- arming before the estimator settled --------------------------------------------------
    ts = t.now()
    out["arm_early"] = _arm(t)
    out["arm_early_text"] = any("Arming denied" in s or "denied" in s.lower() for s in t.texts(ts))
    # --- command acks ---------------------------------------------------------------------------
    out["ack_misaddressed"] = t.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, 30.0, target=(t.sysid + 10, 1))
    out["ack_unknown_interval"] = t.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 54321.0, 10_000.0)
    out["ack_heartbeat_interval"] = t.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0.0, 10_000.0)
    n = len(t.received)
    out["ack_get_interval"] = t.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, float(M.MAVLINK_MSG_ID_ATTITUDE))
    seq = [m.get_type() for _, m in t.received[n:] if m.get_type() in ("MESSAGE_INTERVAL", "COMMAND_ACK")]
    out["interval_before_ack"] = seq[:2] == ["MESSAGE_INTERVAL", "COMMAND_ACK"]
    out["ack_set_actuator_disarmed"] = t.command(
        M.MAV_CMD_DO_SET_ACTUATOR, 0.0, 0.0, 0.0, 0.0, float("nan"), float("nan"), 0.0
    )
    # --- stream rate: ATTITUDE asked at 500 Hz ----------------------------------------------------
    t.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(M.MAVLINK_MSG_ID_ATTITUDE), 2000.0)
    t.advance(0.5)
    ta = t.now()
    t.advance(2.0)
    atts = t.since(ta, "ATTITUDE")
    span_ms = (atts[-1][1].time_boot_ms - atts[0][1].time_boot_ms) if len(atts) > 1 else 0
    out["attitude_hz"] = (len(atts) - 1) / (span_ms * 1e-3) if span_ms else 0.0
    t.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(M.MAVLINK_MSG_ID_ATTITUDE), 0.0)
    # --- parameters -------------------------------------------------------------------------------
    params = {}
    for name in PARAMS:
        got = t.param(name)
        if got is not None:
            kind, raw = got
            value = struct.unpack("<i", struct.pack("<f", raw))[0] if kind == M.MAV_PARAM_TYPE_INT32 else raw
            params[name] = (kind, round(value, 6))
        else:
            params[name] = None
    out["params"] = params
    # --- MAVLink FTP --------------------------------------------------------------------------------
    req = ftp.HEADER.pack(3, 0, ftp.OP_OPEN_FILE_RO, 18, 0, 0, 0, 0) + b"@PARAM/param.pck\x00"
    t.send(t.mav.file_transfer_protocol_encode(0, t.sysid, 1, list(req.ljust(251, b"\x00"))))
    reply = t.wait_for("FILE_TRANSFER_PROTOCOL", lambda _m: True, 1.0)
    out["ftp_answered"] = reply is not None
    header = ftp.parse_header(reply.payload) if reply is not None else None
    out["ftp_reply"] = None if header is None else (header[2], header[4])
    # --- settle --------------------------------------------------------------------------------------
    # PX4 SITL allows arming ≈ 25 s after boot on its clock; only 1.15 shows it (UNINIT -> STANDBY)
    while t.now() - t_boot < SETTLE_S:
        hb = t.heartbeat()
        if hb is not None and hb.system_status == M.MAV_STATE_STANDBY and t.clock() >= 28.0:
            break
    t.advance(3.0)  # PX4 reports STANDBY a little before every arming check passes
    out["companion_lost_text"] = any("mission computer" in s.lower() for s in t.texts(0.0))
    out["statustext_on_onboard_link"] = bool(t.texts(0.0))
    # --- mode changes while disarmed --------------------------------------------------------------
    out["offboard_disarmed_no_setpoints"] = _set_mode(t, OFFBOARD_MAIN)
    if version[:2] >= (1, 14):
        ts = t.now()
        out["arm_offboard_no_signal"] = _arm(t)
        out["arm_no_signal_text"] = any("offboard" in s.lower() for s in t.texts(ts))
    out["hold_disarmed"] = _set_mode(t, *HOLD)
    if version[:2] < (1, 14):
        # 1.13 state_machine_helper.cpp: in OFFBOARD with RC lost (here: never connected) and no
        # Offboard bit in COM_RCL_EXCEPT, the RC-loss failsafe (NAV_RCL_ACT, default Return)
        t.advance(0.3, _stream(t))
        _set_mode(t, OFFBOARD_MAIN, each=_stream(t))
        out["offboard_without_rc"] = _mode_after(t, 1.5, stream=True)
        _set_mode(t, *HOLD)
        t.set_param("COM_RCL_EXCEPT", _int_bits(RCL_EXCEPT_OFFBOARD), M.MAV_PARAM_TYPE_INT32)
        t.advance(0.5)
    # --- OFFBOARD entry, loss, automatic return, per loss action -----------------------------------
    actions = (
        (("COM_OBL_ACT", 0), ("COM_OBL_ACT", 1))
        if version[:2] < (1, 14)
        else (("COM_OBL_RC_ACT", 0), ("COM_OBL_RC_ACT", 5), ("COM_OBL_RC_ACT", 7))
    )
    loss = {}
    restarts = 0
    for name, value in actions:
        for _attempt in range(STREAM_ATTEMPTS):
            t.set_param(name, _int_bits(value), M.MAV_PARAM_TYPE_INT32)
            t.advance(0.3, _stream(t))
            t.reset_setpoint_gap()
            entry = _set_mode(t, OFFBOARD_MAIN, each=_stream(t))
            t.advance(0.1, _stream(t))
            armed = _arm_when_ready(t)
            in_offboard = _mode_after(t, 1.0, stream=True)
            streamed = t.max_setpoint_gap_s < STREAM_GAP_LIMIT_S
            lost = _mode_after(t, 2.0, stream=False)
            back = _mode_back(t, in_offboard)
            loss[f"{name}={value}"] = (entry, armed, in_offboard, lost, back)
            _arm(t, False)
            _set_mode(t, *HOLD)
            t.advance(0.5)
            if streamed:
                break
            restarts += 1  # this driver was descheduled mid-stream: PX4 saw a loss it did not test
    out["loss"] = loss
    # --- auto-disarm: armed in OFFBOARD with zero thrust, no takeoff ---------------------------------
    t.set_param("COM_OBL_RC_ACT" if version[:2] >= (1, 14) else "COM_OBL_ACT", 0.0, M.MAV_PARAM_TYPE_INT32)
    for _attempt in range(STREAM_ATTEMPTS):
        t.advance(0.3, _stream(t))
        t.reset_setpoint_gap()
        _set_mode(t, OFFBOARD_MAIN, each=_stream(t))
        t.advance(0.1, _stream(t))
        ts = t.now()
        out["autodisarm_armed"] = _arm_when_ready(t)
        out["autodisarm_texts"] = sorted(set(t.texts(ts)))  # not compared: the reason shown
        keep = lambda _t: t.rates_setpoint(0.0)  # noqa: E731
        t.advance(8.0, keep)
        hb8 = t.heartbeat(keep)
        t.advance(4.0, keep)
        hb12 = t.heartbeat(keep)
        out["autodisarm"] = (
            None if hb8 is None else bool(hb8.base_mode & 0x80),
            None if hb12 is None else bool(hb12.base_mode & 0x80),
        )
        streamed = t.max_setpoint_gap_s < STREAM_GAP_LIMIT_S
        _arm(t, False)
        _set_mode(t, *HOLD)
        if streamed:
            break
        restarts += 1  # as above: a descheduled driver, not PX4's auto-disarm
    out["loss_stream_restarts"] = restarts
    return out
