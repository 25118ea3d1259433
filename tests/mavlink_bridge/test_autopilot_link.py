"""Companion bridge against the PX4 stand-in over UDP and the pty serial link; bad input."""

import math
import os
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as M

from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig
from mavlink_bridge.profiles import RateSetpoint, RotorSetpoint, SetpointProfile
from mavlink_bridge.px4_modes import HOLD, OFFBOARD
from sitl_plant.px4 import (
    Px4StandIn,
    Px4StandInConfig,
    UdpEndpointConfig,
    VehicleTelemetry,
    start_realtime_thread,
)
from sitl_plant.sitl.procs import free_udp_port

pytestmark = [pytest.mark.timeout(60), pytest.mark.realtime]  # a stand-in in a real-time thread


class Rig:
    """Stand-in stepped at 1 kHz sim time in a thread + a companion on one link."""

    def __init__(self, transport: str, profile: SetpointProfile, px4_version=(1, 14, 0), tmp_path=None):
        port = free_udp_port()
        serial = str(tmp_path / "cdr-telem2") if transport == "serial" else None
        self.standin = Px4StandIn(
            Px4StandInConfig(
                onboard_udp=UdpEndpointConfig(0, port),
                gcs_udp=None,
                serial_link_path=serial,
                px4_version=px4_version,
                estimator_settle_s=0.0,  # arming at once; PX4 SITL refuses for ≈ 25 s
            )
        )
        self.thread, self.stop = start_realtime_thread(self.standin, lambda _t, _r: VehicleTelemetry(x_m=3.0))
        link = f"udpin://127.0.0.1:{port}" if transport == "udp" else f"serial://{serial}:921600"
        self.companion = AutopilotLink(AutopilotLinkConfig(link=link, profile=profile))

    def pump(self, duration_s: float, setpoint=None, rate_hz: float = 100.0) -> None:
        """Service the companion for ``duration_s`` wall seconds, sending ``setpoint`` at ``rate_hz``."""
        end = time.monotonic() + duration_s
        next_sp = 0.0
        while time.monotonic() < end:
            now = time.monotonic()
            if setpoint is not None and now >= next_sp:
                self.companion.send_setpoint(setpoint)
                next_sp = now + 1.0 / rate_hz
            self.companion.service()
            self.companion.connection.wait_readable(0.002)

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        self.companion.close()
        self.standin.close()


@pytest.fixture
def rig_factory(tmp_path):
    rigs = []

    def make(transport="udp", profile=SetpointProfile.RATES, px4_version=(1, 14, 0)):
        rig = Rig(transport, profile, px4_version, tmp_path)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


@pytest.mark.parametrize("transport", ["udp", "serial"])
def test_streams_arm_offboard_rates_and_hold(rig_factory, transport):
    rig = rig_factory(transport, SetpointProfile.RATES)
    c, s = rig.companion, rig.standin
    assert c.wait_heartbeat(5.0)
    assert c.state.mode == HOLD and not c.state.armed  # PX4 >= 1.14 boots in AUTO.LOITER
    requests = c.request_streams()
    assert [r.ok for r in requests] == [True, True]
    c.reset_rate_measurement()
    rig.pump(0.6)
    assert c.measured_rate_hz(M.MAVLINK_MSG_ID_ATTITUDE) == pytest.approx(250.0, rel=0.05)
    assert c.measured_rate_hz(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED) == pytest.approx(50.0, rel=0.1)
    assert c.latest["LOCAL_POSITION_NED"].x == pytest.approx(3.0)

    # armed, OFFBOARD is refused without a setpoint (PX4 >= 1.14 accepts it while disarmed)
    assert c.arm().ok and s.actuator_request.armed
    refused = c.set_offboard()
    assert refused.result == M.MAV_RESULT_TEMPORARILY_REJECTED and not refused.ok
    sp = RateSetpoint(0.2, -0.1, 0.05, 0.45)
    rig.pump(0.3, sp)
    outcome = c.set_offboard()
    assert outcome.ok and c.state.mode == OFFBOARD
    rig.pump(0.2, sp)
    req = s.actuator_request
    assert req.profile is SetpointProfile.RATES
    assert req.body_rate_sp_rad_s == pytest.approx((0.2, -0.1, 0.05), rel=1e-6)
    assert req.thrust_sp_norm == pytest.approx(0.45)

    # a non-finite setpoint never leaves the companion
    before = s.setpoints_received
    assert not c.send_setpoint(RateSetpoint(math.nan, 0.0, 0.0, 0.5))
    assert c.setpoints.rejected_non_finite == 1

    assert c.set_hold().ok and c.state.mode == HOLD
    assert s.actuator_request.profile is None  # HOLD: the stand-in drives nothing
    assert c.disarm().ok and not s.actuator_request.armed
    assert s.counters.setpoints_non_finite == 0 and s.setpoints_received >= before
    if transport == "serial":
        assert os.path.islink(s.serial_path)


def test_actuator_set_profile_applies_on_v114(rig_factory):
    rig = rig_factory("udp", SetpointProfile.ACTUATOR_SET)
    c, s = rig.companion, rig.standin
    assert c.wait_heartbeat(5.0) and c.arm().ok
    sp = RotorSetpoint((0.1, 0.2, 0.3, 0.4))
    rig.pump(0.3, sp)
    assert c.set_offboard().ok  # kept alive by the profile's zero-rate keep-alive
    rig.pump(0.3, sp)
    req = s.actuator_request
    assert req.profile is SetpointProfile.ACTUATOR_SET
    assert req.rotor_cmd_norm == pytest.approx((0.1, 0.2, 0.3, 0.4), abs=1e-6)
    assert c.setpoints.keepalives_sent >= 2
    status = c.latest["ACTUATOR_OUTPUT_STATUS"]
    rig.pump(0.2, sp)
    status = c.latest["ACTUATOR_OUTPUT_STATUS"]
    assert list(status.actuator[:4]) == pytest.approx([0.1, 0.2, 0.3, 0.4], abs=1e-6)
    assert list(c.latest["SERVO_OUTPUT_RAW"].__dict__[f"servo{i}_raw"] for i in range(1, 5)) == [
        1100,
        1200,
        1300,
        1400,
    ]


def test_actuator_set_acked_but_drives_nothing_on_v113(rig_factory):
    """PX4 1.13 commander acks DO_SET_ACTUATOR ACCEPTED (PX4-BEHAVIOUR A.3); outputs need SYS_CTRL_ALLOC 1."""
    rig = rig_factory("udp", SetpointProfile.ACTUATOR_SET, px4_version=(1, 13, 3))
    c = rig.companion
    assert c.wait_heartbeat(5.0)
    out = c.command_long(M.MAV_CMD_DO_SET_ACTUATOR, (0.0, 0.0, 0.0, 0.0, math.nan, math.nan, 0.0))
    assert out.result == M.MAV_RESULT_ACCEPTED
    assert rig.standin.actuator_request.profile is None


def test_actuator_legacy_applies_on_v113(rig_factory):
    rig = rig_factory("udp", SetpointProfile.ACTUATOR_LEGACY, px4_version=(1, 13, 3))
    c, s = rig.companion, rig.standin
    assert c.wait_heartbeat(5.0)
    assert not c.arm().ok  # 1.13 boots in MANUAL: no arming without RC (preArmCheck.cpp)
    sp = RotorSetpoint((0.5, 0.6, 0.7, 0.8))
    rig.pump(0.3, sp)
    assert c.set_offboard().ok and c.arm().ok  # OFFBOARD first, then arm
    rig.pump(0.2, sp)
    req = s.actuator_request
    assert req.profile is SetpointProfile.ACTUATOR_LEGACY
    assert req.rotor_cmd_norm == pytest.approx((0.5, 0.6, 0.7, 0.8), abs=1e-6)


def test_actuator_legacy_ignored_on_v114(rig_factory):
    rig = rig_factory("udp", SetpointProfile.ACTUATOR_LEGACY, px4_version=(1, 14, 0))
    c, s = rig.companion, rig.standin
    assert c.wait_heartbeat(5.0) and c.arm().ok
    rig.pump(0.3, RotorSetpoint((0.5, 0.6, 0.7, 0.8)))
    assert s.counters.setpoints_ignored_version > 10
    assert s.setpoints_received == 0
    assert c.set_offboard().result == M.MAV_RESULT_TEMPORARILY_REJECTED  # no stream PX4 would accept
    assert s.actuator_request.rotor_cmd_norm == (0.0, 0.0, 0.0, 0.0)


def test_bad_input_to_standin_is_counted_and_ignored(rig_factory):
    rig = rig_factory("udp", SetpointProfile.RATES)
    c, s = rig.companion, rig.standin
    assert c.wait_heartbeat(5.0)
    port = s.udp_port("onboard")
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dst = ("127.0.0.1", port)
    rogue = M.MAVLink(None, 42, 190)
    try:
        raw.sendto(bytes(range(256)).replace(b"\xfd", b"").replace(b"\xfe", b""), dst)
        raw.sendto(os.urandom(200), dst)
        bad = bytearray(rogue.heartbeat_encode(6, 8, 0, 0, 4).pack(rogue))
        bad[-2] ^= 0x55
        raw.sendto(bytes(bad), dst)
        raw.sendto(
            rogue.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(
                rogue
            )[:14],
            dst,
        )  # truncated
        raw.sendto(
            rogue.command_long_encode(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(
                rogue
            ),
            dst,
        )  # other sysid's command
        raw.sendto(rogue.set_attitude_target_encode(0, 7, 1, 128, [1, 0, 0, 0], 1, 1, 1, 1).pack(rogue), dst)
        raw.sendto(
            rogue.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], math.nan, 0, 0, 0.5).pack(rogue), dst
        )  # non-finite setpoint
        raw.sendto(
            rogue.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0).pack(rogue), dst
        )  # unsupported, acked
        raw.sendto(
            rogue.command_long_encode(1, 1, M.MAV_CMD_DO_SET_ACTUATOR, 0, math.nan, 0, 0, 0, 0, 0, 0).pack(
                rogue
            ),
            dst,
        )
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and s.counters.commands_unsupported < 1:
            time.sleep(0.01)
        time.sleep(0.1)
    finally:
        raw.close()
    lc = s.link_counters()["onboard"]
    assert lc.bad_prefix >= 1 and lc.bad_crc >= 1 and lc.truncated >= 1
    assert s.counters.commands_foreign_target == 1
    assert s.counters.setpoints_foreign_target == 1
    assert s.counters.setpoints_non_finite == 2
    assert s.counters.commands_unsupported == 1
    assert s.counters.handler_errors == 0
    assert not s.actuator_request.armed and s.setpoints_received == 0
    # the link still works afterwards
    assert c.arm().ok


def test_companion_filters_foreign_autopilot(rig_factory):
    rig = rig_factory("udp", SetpointProfile.RATES)
    c = rig.companion
    assert c.wait_heartbeat(5.0)
    rig.pump(0.1)
    heartbeats = c.state.heartbeats
    rogue = M.MAVLink(None, 9, 1)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        port = c.connection.transport.local_address[1]
        for _ in range(3):  # an armed OFFBOARD heartbeat from another vehicle
            raw.sendto(rogue.heartbeat_encode(2, 12, 129, 6 << 16, 4).pack(rogue), ("127.0.0.1", port))
        c.wait_until(lambda: c.connection.counters.foreign_source >= 3, 2.0)
    finally:
        raw.close()
    assert c.connection.counters.foreign_source == 3
    assert not c.state.armed and c.state.mode == HOLD
    assert c.state.heartbeats == heartbeats


class _Inbox:
    """In-memory transport: bytes queued by the test are what the companion reads."""

    is_datagram = True

    def __init__(self) -> None:
        self.queue: list[bytes] = []
        self.written: list[bytes] = []

    def read(self) -> list[bytes]:
        out, self.queue = self.queue, []
        return out

    def write(self, data: bytes) -> None:
        self.written.append(data)

    def fileno_list(self) -> list[int]:
        return []

    def close(self) -> None:
        pass


def _link_with_inbox():
    from mavlink_bridge.autopilot import ONBOARD_COMPUTER_COMPID
    from mavlink_bridge.connection import MavConnection, SourceFilter

    inbox = _Inbox()
    conn = MavConnection(inbox, 1, ONBOARD_COMPUTER_COMPID, SourceFilter(1, 1))
    t = [0.0]
    link = AutopilotLink(AutopilotLinkConfig(link="udpin://127.0.0.1:0"), connection=conn, clock=lambda: t[0])
    px4 = M.MAVLink(None, srcSystem=1, srcComponent=1)
    return link, inbox, px4, t


def test_autopilot_time_follows_validated_samples_and_restarts_on_reboot():
    link, inbox, px4, t = _link_with_inbox()
    assert link.autopilot_time_s is None and link.last_rx_s is None
    inbox.queue.append(px4.attitude_encode(5000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(px4))
    t[0] = 1.0
    link.service()
    assert link.autopilot_time_s == 5.0 and link.last_rx_s == 1.0
    inbox.queue.append(px4.local_position_ned_encode(5200, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(px4))
    link.service()
    assert link.autopilot_time_s == 5.2  # a newer position advances it
    inbox.queue.append(px4.attitude_encode(5100, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(px4))
    link.service()
    assert link.autopilot_time_s == 5.2  # an older attitude does not move it back
    inbox.queue.append(px4.attitude_encode(30000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(px4))
    inbox.queue.append(px4.attitude_encode(1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(px4))  # rebooted
    link.service()
    assert link.guard.counters["autopilot_reboot"] == 1 and link.autopilot_time_s == 1.0


def test_statustext_is_kept_for_refusal_reasons_and_acks_reach_requests():
    link, inbox, px4, _t = _link_with_inbox()
    req = link.request_arm()
    text = b"Arming denied: Resolve system health failures first"
    inbox.queue.append(px4.statustext_encode(M.MAV_SEVERITY_CRITICAL, text).pack(px4))
    inbox.queue.append(
        px4.command_ack_encode(
            M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_TEMPORARILY_REJECTED, 0, 0, 1, 191
        ).pack(px4)
    )
    link.service()
    assert list(link.status_texts) == [text.decode()[:50]]  # STATUSTEXT carries 50 characters
    assert req.done and req.result == M.MAV_RESULT_TEMPORARILY_REJECTED


class _SentLog:
    """A connection that keeps what is sent (the link's encoders need a real ``mav``)."""

    def __init__(self) -> None:
        self.mav = M.MAVLink(None, 1, 191)
        self.sent: list[M.MAVLink_message] = []

    def send(self, msg: M.MAVLink_message) -> None:
        self.sent.append(msg)

    def close(self) -> None:
        pass


@pytest.mark.parametrize("on_autopilot_time", [True, False])
def test_actuator_set_keepalive_runs_on_the_configured_clock(on_autopilot_time):
    """1 s of the autopilot's time at 250 Hz while the wall clock stands still (a lockstep plant
    far faster than real time): on the autopilot's time the keep-alive goes out at its 10 Hz;
    on the wall clock only once, so a fast lockstep would starve PX4's offboard watch."""
    conn = _SentLog()
    config = AutopilotLinkConfig(
        link="udpin://127.0.0.1:0",
        profile=SetpointProfile.ACTUATOR_SET,
        on_autopilot_time=on_autopilot_time,
    )
    link = AutopilotLink(config, connection=conn, clock=lambda: 100.0)  # type: ignore[arg-type]
    for k in range(250):
        link.autopilot_time_s = 50.0 + 0.004 * k
        assert link.send_setpoint(RotorSetpoint((0.1, 0.1, 0.1, 0.1)))
    assert link.setpoints.sent == 250
    assert link.setpoints.keepalives_sent == (10 if on_autopilot_time else 1)
    # an autopilot reboot (its time starts again) restarts the schedule instead of stopping it
    link.autopilot_time_s = 0.5
    link.send_setpoint(RotorSetpoint((0.1, 0.1, 0.1, 0.1)))
    assert link.setpoints.keepalives_sent == (11 if on_autopilot_time else 1)


def test_actuator_set_keepalive_restarts_with_the_mission_so_it_falls_on_the_same_mission_instants():
    """Two lockstep runs of one mission: the companion began streaming at different autopilot
    times (its start-up and the operator's steps run on the wall clock), irregularly at first,
    and its mission (with which the plant's physics starts) began at 12.0 s in one and 13.376 s
    in the other. From the mission's first set-point on, the keep-alives go out at the same
    instants of the mission (every 0.1 s from its start), so PX4's offboard set-point age is
    the same in both runs."""

    def keepalive_mission_times(first_sends_s: list[float], mission_s: float) -> list[float]:
        conn = _SentLog()
        config = AutopilotLinkConfig(
            link="udpin://127.0.0.1:0", profile=SetpointProfile.ACTUATOR_SET, on_autopilot_time=True
        )
        link = AutopilotLink(config, connection=conn, clock=lambda: 100.0)  # type: ignore[arg-type]
        sent_at = []
        stream = [*first_sends_s, *(mission_s - 0.5 + 0.004 * k for k in range(125))]
        mission = [mission_s + 0.004 * k for k in range(500)]
        for k, t in enumerate([*stream, *mission]):
            if k == len(stream):
                link.restart_keepalive()
            link.autopilot_time_s = t
            before = link.setpoints.keepalives_sent
            link.send_setpoint(RotorSetpoint((0.1, 0.1, 0.1, 0.1)))
            if link.setpoints.keepalives_sent > before and t >= mission_s:
                sent_at.append(round(t - mission_s, 6))
        return sent_at

    a = keepalive_mission_times([11.137, 11.254, 11.302], 12.0)
    b = keepalive_mission_times([12.702, 12.859, 12.86], 13.376)
    assert a == b == [round(0.1 * k, 6) for k in range(20)]
