"""Security: MAVLink 2 signing, foreign sources, loopback-only servers."""

from __future__ import annotations

import itertools
import os
import stat
import time

import pytest
from pymavlink.dialects.v20 import common as M

from can_paddles.bus import RemoteCanServer
from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig
from mavlink_bridge.connection import MavConnection, SourceFilter
from mavlink_bridge.links import TcpServerTransport, UdpTransport, open_transport, parse_link
from mavlink_bridge.profiles import RateSetpoint, SetpointProfile
from mavlink_bridge.signing import (
    KeyFileError,
    LinkSigning,
    SigningConfig,
    parse_key,
    read_key_file,
    setup_signing_message,
    signing_timestamp,
    write_key_file,
)
from sitl_plant.px4 import (
    Px4StandIn,
    Px4StandInConfig,
    UdpEndpointConfig,
    VehicleTelemetry,
    start_realtime_thread,
)
from sitl_plant.sitl.procs import free_udp_port

pytestmark = [pytest.mark.timeout(60), pytest.mark.realtime]  # a stand-in in a real-time thread

GCS_SYSID = 255


@pytest.fixture
def key_path(tmp_path):
    path = tmp_path / "mavlink.key"
    write_key_file(path)
    return str(path)


@pytest.fixture
def other_key_path(tmp_path):
    path = tmp_path / "other.key"
    write_key_file(path)
    return str(path)


def sender_to(
    port: int, sysid: int = 1, compid: int = 191, signing: LinkSigning | None = None
) -> MavConnection:
    """A raw MAVLink endpoint on an ephemeral port sending to 127.0.0.1:``port``."""
    return MavConnection(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port)), sysid, compid, signing=signing)


def step_standin(standin: Px4StandIn, t0: float, duration_s: float = 0.05, dt_s: float = 0.001) -> float:
    """Step the stand-in in sim time, giving loopback datagrams a moment to land."""
    t = t0
    for _ in range(int(duration_s / dt_s)):
        t += dt_s
        standin.step(t, VehicleTelemetry())
        time.sleep(0.0002)
    return t


def standin_with(signing: SigningConfig | None = None, **kw) -> tuple[Px4StandIn, int]:
    port = free_udp_port()
    s = Px4StandIn(
        Px4StandInConfig(
            onboard_udp=UdpEndpointConfig(0, port),
            gcs_udp=None,
            signing=signing,
            estimator_settle_s=0.0,
            **kw,
        )
    )
    return s, port


# --- key files --------------------------------------------------------------------------------
def test_key_file_is_private_hex_and_round_trips(tmp_path):
    path = tmp_path / "k"
    key = write_key_file(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert len(key) == 32 and read_key_file(path) == key
    assert path.read_text().strip() == key.hex()
    with pytest.raises(FileExistsError):
        write_key_file(path)  # never silently replaced
    raw = tmp_path / "raw"
    write_key_file(raw, key=bytes(range(1, 33)), hex_text=False)
    assert read_key_file(raw) == bytes(range(1, 33))


@pytest.mark.parametrize("content", [b"", b"abc", b"00" * 31, b"zz" * 32, bytes(32), b"0" * 64])
def test_bad_key_files_are_refused(content):
    with pytest.raises(KeyFileError):
        parse_key(content)


def test_signing_timestamp_unit_is_10us_since_2015():
    assert signing_timestamp(1_420_070_400.0) == 0
    assert signing_timestamp(1_420_070_401.0) == 100_000
    assert signing_timestamp(0.0) == 0


def test_transmit_timestamp_is_monotonic_when_the_wall_clock_steps_back(key_path):
    clock = [1.7e9]
    signing = LinkSigning(SigningConfig(key_path), clock=lambda: clock[0])
    mav = M.MAVLink(None)
    signing.arm_transmitter(mav)
    stamps = []
    for wall in (1.7e9, 1.7e9 + 1.0, 1.7e9 - 100.0, 1.7e9 - 100.0):
        clock[0] = wall
        signing.before_send(mav)
        mav.heartbeat_encode(0, 0, 0, 0, 0).pack(mav)
        stamps.append(mav.signing.timestamp)
    assert all(b > a for a, b in itertools.pairwise(stamps))


def test_setup_signing_message_carries_the_key(key_path):
    key = read_key_file(key_path)
    msg = setup_signing_message(M.MAVLink(None), 1, 1, key, unix_time_s=1_420_070_402.0)
    assert bytes(msg.secret_key) == key and msg.initial_timestamp == 200_000


# --- signing end to end ------------------------------------------------------------------------
def test_signed_companion_and_signed_standin_stream_and_arm(key_path):
    standin, port = standin_with(SigningConfig(key_path, link_id=1))
    thread, stop = start_realtime_thread(standin, lambda _t, _r: VehicleTelemetry(x_m=2.0, roll_rad=0.1))
    companion = AutopilotLink(
        AutopilotLinkConfig(
            link=f"udpin://127.0.0.1:{port}",
            profile=SetpointProfile.RATES,
            signing=SigningConfig(key_path, link_id=2),
        )
    )
    try:
        assert companion.wait_heartbeat(5.0)
        assert [r.ok for r in companion.request_streams()] == [True, True]
        assert companion.arm().ok and standin.actuator_request.armed
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            companion.send_setpoint(RateSetpoint(0.1, 0.0, 0.0, 0.4))
            companion.service()
            companion.connection.wait_readable(0.005)
        assert companion.attitude is not None and companion.attitude.roll_rad == pytest.approx(0.1, abs=1e-6)
        assert companion.position is not None and companion.position.x_m == pytest.approx(2.0)
        link = standin.link_counters()["onboard"]
        assert link.unsigned == 0 and link.bad_signature == 0 and standin.setpoints_received > 0
        c = companion.connection.counters
        assert c.unsigned == 0 and c.bad_signature == 0
        assert companion.connection.parser_signing.goodsig_count > 100  # telemetry really was signed
        assert standin.endpoints["onboard"].connection.parser_signing.goodsig_count > 10
    finally:
        stop.set()
        thread.join(5.0)
        companion.close()
        standin.close()


def test_standin_ignores_and_counts_unsigned_commands_and_setpoints(key_path):
    standin, _ = standin_with(SigningConfig(key_path))
    rogue = sender_to(standin.udp_port("onboard"))  # right sysid, no key
    try:
        rogue.send(
            rogue.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        )
        for _ in range(5):
            rogue.send(rogue.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 1.0, 0, 0, 0.9))
        step_standin(standin, 0.0)
        link = standin.link_counters()["onboard"]
        assert link.unsigned == 6 and link.messages_received == 0
        assert not standin.actuator_request.armed
        assert standin.counters.commands_received == 0 and standin.setpoints_received == 0
        assert not [m for m in rogue.poll() if m.get_type() == "COMMAND_ACK"]  # not even acked
    finally:
        rogue.close()
        standin.close()


def test_standin_rejects_a_wrong_key_and_a_replayed_frame(key_path, other_key_path):
    standin, _ = standin_with(SigningConfig(key_path))
    port = standin.udp_port("onboard")
    forger = sender_to(port, signing=LinkSigning(SigningConfig(other_key_path)))
    captured: list[bytes] = []
    good = sender_to(port, signing=LinkSigning(SigningConfig(key_path)))
    try:
        forger.send(
            forger.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        )
        step_standin(standin, 0.0)
        link = standin.link_counters()["onboard"]
        assert link.bad_signature == 1 and not standin.actuator_request.armed

        # a correctly signed command works once; the same bytes replayed are refused
        real_write = good.transport.write
        good.transport.write = lambda data: (captured.append(bytes(data)), real_write(data))  # type: ignore
        good.send(good.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        t = step_standin(standin, 0.1)
        assert standin.actuator_request.armed and standin.counters.commands_received == 1
        real_write(captured[0])
        step_standin(standin, t)
        assert link.bad_signature == 2 and standin.counters.commands_received == 1
    finally:
        forger.close()
        good.close()
        standin.close()


def test_companion_ignores_and_counts_unsigned_telemetry(key_path):
    standin, port = standin_with(None)  # autopilot without signing
    companion = AutopilotLink(
        AutopilotLinkConfig(link=f"udpin://127.0.0.1:{port}", signing=SigningConfig(key_path))
    )
    try:
        t = 0.0
        for _ in range(3):
            companion.service()
            t = step_standin(standin, t, 0.4)
            companion.service()
        c = companion.connection.counters
        assert c.unsigned > 10 and c.messages_received == 0
        assert companion.state is None and companion.attitude is None and not companion.latest
    finally:
        companion.close()
        standin.close()


def test_unsigned_accepted_when_signing_not_required(key_path):
    """require_signed=False: we sign, and accept unsigned input (migration); bad signatures still fail."""
    standin, _ = standin_with(SigningConfig(key_path, require_signed=False))
    rogue = sender_to(standin.udp_port("onboard"))
    try:
        rogue.send(
            rogue.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        )
        step_standin(standin, 0.0)
        assert standin.actuator_request.armed
        assert standin.link_counters()["onboard"].unsigned == 0
    finally:
        rogue.close()
        standin.close()


# --- foreign sources ---------------------------------------------------------------------------
def test_companion_takes_telemetry_and_acks_only_from_its_autopilot():
    port = free_udp_port()
    companion = AutopilotLink(
        AutopilotLinkConfig(
            link=f"udpin://127.0.0.1:{port}",
            command_ack_timeout_s=0.1,
            command_attempts=1,
            state_confirm_timeout_s=0.1,
        )
    )
    impostors = [sender_to(port, sysid=2, compid=1), sender_to(port, sysid=1, compid=2)]
    try:
        companion.service()
        for imp in impostors:
            armed = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            imp.send(imp.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, armed, 0, 4))
            imp.send(imp.mav.attitude_encode(10, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0))
            imp.send(
                imp.mav.command_ack_encode(
                    M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED, 0, 0, 1, 191
                )
            )
            imp.send(
                imp.mav.command_long_encode(1, 191, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            )
        outcome = companion.arm()  # the forged acks must not count
        assert outcome.result is None and not outcome.ok
        assert companion.state is None and companion.attitude is None and not companion.latest
        assert companion.connection.counters.foreign_source == 8
        assert companion.connection.counters.messages_received == 0
    finally:
        for imp in impostors:
            imp.close()
        companion.close()


def test_standin_ignores_and_counts_commands_from_other_systems():
    standin, _ = standin_with(None, command_sources=(1, GCS_SYSID))
    port = standin.udp_port("onboard")
    stranger = sender_to(port, sysid=42, compid=190)
    try:
        stranger.send(
            stranger.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        )
        stranger.send(stranger.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 1.0, 0, 0, 0.9))
        stranger.send(stranger.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 30.0, M.MAV_PARAM_TYPE_REAL32))
        t = step_standin(standin, 0.0)
        c = standin.counters
        assert (c.commands_foreign_source, c.setpoints_foreign_source, c.params_foreign_source) == (1, 1, 1)
        assert not standin.actuator_request.armed and standin.params.get("COM_OF_LOSS_T") == 1.0
        assert not [m for m in stranger.poll() if m.get_type() == "COMMAND_ACK"]
        # the companion's own system is obeyed
        friend = sender_to(port, sysid=1, compid=191)
        friend.send(
            friend.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        )
        step_standin(standin, t)
        assert standin.actuator_request.armed
        friend.close()
    finally:
        stranger.close()
        standin.close()


def test_source_filter_semantics():
    f = SourceFilter(1, 1)
    assert f.accepts(1, 1) and not f.accepts(1, 2) and not f.accepts(2, 1)
    assert SourceFilter(1, 0).accepts(1, 77)


# --- loopback binding -----------------------------------------------------------------------
def test_standin_endpoints_bind_loopback_by_default():
    defaults = Px4StandInConfig()
    assert defaults.onboard_udp.bind_host == "127.0.0.1" and defaults.gcs_udp.bind_host == "127.0.0.1"
    assert defaults.tcp_bind_host == "127.0.0.1" and not defaults.allow_non_loopback
    standin = Px4StandIn(
        Px4StandInConfig(
            onboard_udp=UdpEndpointConfig(0, free_udp_port()),
            gcs_udp=UdpEndpointConfig(0, free_udp_port()),
            tcp_port=0,
        )
    )
    try:
        for name in ("onboard", "gcs", "tcp"):
            assert standin.endpoints[name].connection.transport.local_address[0] == "127.0.0.1"
    finally:
        standin.close()


@pytest.mark.parametrize("where", ["udp", "tcp"])
def test_standin_refuses_a_non_loopback_bind_without_the_explicit_option(where):
    udp = UdpEndpointConfig(0, free_udp_port(), bind_host="0.0.0.0" if where == "udp" else "127.0.0.1")
    kw = dict(
        onboard_udp=udp,
        gcs_udp=None,
        tcp_port=0 if where == "tcp" else None,
        tcp_bind_host="0.0.0.0" if where == "tcp" else "127.0.0.1",
    )
    with pytest.raises(ValueError, match="allow_non_loopback"):
        Px4StandIn(Px4StandInConfig(**kw))
    standin = Px4StandIn(Px4StandInConfig(**kw, allow_non_loopback=True))
    name = "onboard" if where == "udp" else "tcp"
    try:
        assert standin.endpoints[name].connection.transport.local_address[0] == "0.0.0.0"
    finally:
        standin.close()


def test_standin_cli_needs_allow_non_loopback_for_another_address():
    from sitl_plant.px4.cli import build_parser, main

    assert build_parser().parse_args([]).bind == "127.0.0.1"
    with pytest.raises(SystemExit) as exc:
        main(["--bind", "0.0.0.0", "--onboard-port", "0", "--gcs-port", "0", "--serial-link", ""])
    assert exc.value.code == 2


def test_companion_server_links_default_to_loopback():
    assert parse_link("udpin://:14540").host == "127.0.0.1"
    assert parse_link("tcpin://:5760").host == "127.0.0.1"
    for text in ("udpin://:0", "tcpin://:0"):
        transport = open_transport(parse_link(text))
        try:
            assert isinstance(transport, (UdpTransport, TcpServerTransport))
            assert transport.local_address[0] == "127.0.0.1"
        finally:
            transport.close()


def test_remote_can_server_binds_loopback_by_default_and_needs_the_option_elsewhere():
    with RemoteCanServer(channel="sec-test") as server:
        assert server.host == "127.0.0.1"
        assert server._server.server_address[0] == "127.0.0.1"
        assert server.url.startswith("ws://127.0.0.1:")
    with pytest.raises(ValueError, match="allow_non_loopback"):
        RemoteCanServer(host="0.0.0.0")
    RemoteCanServer(host="0.0.0.0", allow_non_loopback=True)  # constructing is allowed; not started
