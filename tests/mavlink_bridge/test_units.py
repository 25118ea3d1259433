"""Pure parts of mavlink_bridge and the stand-in: link strings, modes, budget, encoders, parser."""

import errno
import math
import os
import socket
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from mavlink_bridge.autopilot import AutopilotLinkConfig, budget_for
from mavlink_bridge.budget import capacity_bytes_s, frame_bytes
from mavlink_bridge.connection import MavConnection, SourceFilter, sequence_gap
from mavlink_bridge.links import LinkSpec, LinkStringError, UdpTransport, parse_link
from mavlink_bridge.profiles import (
    MavTarget,
    NonFiniteSetpoint,
    RateSetpoint,
    RotorSetpoint,
    decode_actuator_values,
    encode_actuator_legacy,
    encode_actuator_set,
    encode_rates,
    signed_to_rotor_norm,
)
from mavlink_bridge.px4_modes import (
    HOLD,
    OFFBOARD,
    Px4Mode,
    decode_custom_mode,
    encode_custom_mode,
)
from sitl_plant.px4.params import decode_param_value, encode_param_value
from sitl_plant.px4.streams import StreamSchedule
from sitl_plant.px4.telemetry import euler_to_quaternion


def test_parse_link_forms():
    assert parse_link("udpin://127.0.0.1:14540") == LinkSpec("udpin", "127.0.0.1", 14540)
    assert parse_link("udpout://127.0.0.1:14580") == LinkSpec("udpout", "127.0.0.1", 14580)
    assert parse_link("tcpout://127.0.0.1:5760").scheme == "tcpout"
    assert parse_link("tcpin://:5760") == LinkSpec("tcpin", "127.0.0.1", 5760)  # loopback by default
    s = parse_link("serial:///dev/ttyUSB0:921600")
    assert (s.device, s.baud_bps, s.is_serial) == ("/dev/ttyUSB0", 921600, True)
    for bad in ("udp:14540", "http://x:1", "serial:///dev/ttyUSB0", "udpout://:14580", "udpin://h:99999"):
        with pytest.raises(LinkStringError):
            parse_link(bad)


def test_px4_custom_mode_encoding():
    assert OFFBOARD.custom_mode == 6 << 16
    assert HOLD.custom_mode == (4 << 16) | (3 << 24)
    assert decode_custom_mode(HOLD.custom_mode) == HOLD
    assert str(HOLD) == "AUTO.LOITER"


@given(st.integers(0, 255), st.integers(0, 255))
def test_custom_mode_round_trip(main, sub):
    assert decode_custom_mode(encode_custom_mode(main, sub)) == Px4Mode(main, sub)


def test_link_budget_57600_vs_921600():
    cfg = AutopilotLinkConfig(link="serial:///dev/ttyS1:57600", control_rate_hz=250.0)
    slow, fast = budget_for(cfg, 57600), budget_for(cfg, 921600)
    assert capacity_bytes_s(57600) == 5760.0
    assert frame_bytes(M.MAVLINK_MSG_ID_ATTITUDE) == 12 + 28
    assert slow.downlink.required_bytes_s >= 250 * 40
    assert not slow.fits and not slow.downlink.fits
    assert fast.fits
    assert "DOES NOT FIT" in slow.summary() and "DOES NOT FIT" not in fast.summary()


def test_encoders_reject_non_finite_and_map_ranges():
    mav = M.MAVLink(None, 1, 191)
    tgt = MavTarget(1, 1)
    for bad in (RotorSetpoint((0.1, math.nan, 0.2, 0.3)), RotorSetpoint((0.1, 0.2, math.inf, 0.3))):
        with pytest.raises(NonFiniteSetpoint):
            encode_actuator_set(mav, tgt, bad)
        with pytest.raises(NonFiniteSetpoint):
            encode_actuator_legacy(mav, tgt, 0, bad)
    with pytest.raises(NonFiniteSetpoint):
        encode_rates(mav, tgt, 0, RateSetpoint(0.0, math.nan, 0.0, 0.5))
    sp = RotorSetpoint((0.0, 0.25, 0.5, 1.0))
    cmd = encode_actuator_set(mav, tgt, sp)
    assert cmd.command == M.MAV_CMD_DO_SET_ACTUATOR
    assert [cmd.param1, cmd.param2, cmd.param3, cmd.param4] == [-1.0, -0.5, 0.0, 1.0]
    assert math.isnan(cmd.param5) and math.isnan(cmd.param6) and cmd.param7 == 0.0  # "leave unchanged"
    legacy = encode_actuator_legacy(mav, tgt, 123, sp)
    assert legacy.group_mlx == 0 and [signed_to_rotor_norm(c) for c in legacy.controls[:4]] == list(
        sp.rotor_cmd_norm
    )
    rates = encode_rates(mav, tgt, 5, RateSetpoint(0.1, -0.2, 0.3, 0.6))
    assert rates.type_mask == 128 and rates.thrust == pytest.approx(0.6)
    # every encoded message survives pymavlink's own round trip
    for msg in (cmd, legacy, rates):
        parsed = M.MAVLink(None).parse_buffer(msg.pack(mav))
        assert parsed and parsed[0].get_msgId() == msg.get_msgId()


def test_param_bytewise_int_encoding():
    raw = encode_param_value(5, M.MAV_PARAM_TYPE_INT32)
    assert struct.pack("<f", raw) == struct.pack("<i", 5)
    assert decode_param_value(raw, M.MAV_PARAM_TYPE_INT32) == 5
    assert (
        decode_param_value(encode_param_value(0.7, M.MAV_PARAM_TYPE_REAL32), M.MAV_PARAM_TYPE_REAL32) == 0.7
    )


def test_stream_schedule_exact_on_sim_clock():
    sched = StreamSchedule({M.MAVLINK_MSG_ID_ATTITUDE: 100.0})
    assert sched.set_interval_us(M.MAVLINK_MSG_ID_ATTITUDE, 4000, 0.0)  # 250 Hz
    sent = sum(len(sched.due(k / 1000)) for k in range(1000))
    assert sent == 250
    assert not sched.set_interval_us(M.MAVLINK_MSG_ID_GPS_RAW_INT, 1000, 0.0)


def test_quaternion_level_and_yaw():
    assert euler_to_quaternion(0, 0, 0) == pytest.approx((1, 0, 0, 0))
    assert euler_to_quaternion(0, 0, math.pi / 2) == pytest.approx(
        (math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4))
    )


def test_sequence_gap_wraps():
    assert sequence_gap(10, 11) == 0 and sequence_gap(255, 0) == 0 and sequence_gap(250, 3) == 8


def _udp_pair():
    rx = UdpTransport(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return rx, tx, rx.local_address


def test_a_udp_link_owns_its_port():
    """A second link on a port in use is refused, and a link on port 0 never gets a port
    another holds: with SO_REUSEADDR Linux lets both bind, the later one takes the unicast
    datagrams (a companion started twice, or a test's stand-in beside another's, silently
    lost its traffic), and bind(0) hands out ports in use (dozens among 2,000 sockets)."""
    first = UdpTransport(("127.0.0.1", 0))
    links: list[UdpTransport] = []
    try:
        with pytest.raises(OSError) as refused:
            UdpTransport(first.local_address)
        assert refused.value.errno == errno.EADDRINUSE
        links = [UdpTransport(("127.0.0.1", 0)) for _ in range(500)]
        ports = [first.local_address[1]] + [t.local_address[1] for t in links]
        assert len(set(ports)) == len(ports)
    finally:
        for t in [first, *links]:
            t.close()


def test_connection_counts_bad_input_by_reason_and_filters_source():
    rx, tx, addr = _udp_pair()
    conn = MavConnection(rx, 1, 191, SourceFilter(1, 1))
    ap = M.MAVLink(None, 1, 1)
    other = M.MAVLink(None, 42, 1)
    good = ap.heartbeat_encode(2, 12, 0, 0, 3).pack(ap)
    ap.seq += 1
    tx.sendto(good, addr)
    tx.sendto(os.urandom(64).replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00"), addr)  # line noise
    corrupt = bytearray(ap.attitude_encode(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(ap))
    ap.seq += 1
    corrupt[-1] ^= 0xFF
    tx.sendto(bytes(corrupt), addr)  # wrong CRC
    tx.sendto(ap.attitude_encode(2, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(ap)[:20], addr)  # truncated
    ap.seq += 1
    tx.sendto(other.heartbeat_encode(2, 12, 0, 0, 3).pack(other), addr)  # foreign sysid
    unknown = bytearray(ap.heartbeat_encode(2, 12, 0, 0, 3).pack(ap))
    ap.seq += 1
    unknown[7:10] = (60000).to_bytes(3, "little")  # unknown msg id
    tx.sendto(bytes(unknown), addr)
    tx.sendto(ap.heartbeat_encode(2, 12, 0, 0, 3).pack(ap), addr)
    msgs = []
    assert conn.wait_readable(1.0)
    for _ in range(50):
        msgs += conn.poll()
        if len(msgs) >= 2:
            break
        conn.wait_readable(0.05)
    c = conn.counters
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "HEARTBEAT"]
    assert c.bad_prefix >= 1 and c.bad_crc == 1 and c.truncated == 1
    assert c.foreign_source == 1 and c.unknown_message == 1
    assert c.seq_dropped == 3  # corrupt, truncated and unknown-id frames of sysid 1 (not accepted)
    rx.close()
    tx.close()


def test_a_connection_with_rx_ids_receives_only_those_and_still_counts_bad_input():
    """``rx_ids``: an operator watching PX4's GCS streams reads its HEARTBEAT and replies; the
    other frames of a datagram are skipped by their header, a corrupt one is still counted, and
    the same frames are delivered, in order, as by a connection without the filter."""
    rx, tx, addr = _udp_pair()
    ids = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_STATUSTEXT})
    conn = MavConnection(rx, 255, 190, SourceFilter(1, 1), rx_ids=ids)
    ap = M.MAVLink(None, 1, 1)
    imu = ap.highres_imu_encode(1, *[0.1] * 13, 0xFFFF).pack(ap)
    hb = ap.heartbeat_encode(2, 12, 0, 0, 3).pack(ap)
    att = ap.attitude_encode(3, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(ap)
    text = ap.statustext_encode(6, b"Arming denied").pack(ap)
    corrupt = bytearray(ap.heartbeat_encode(2, 12, 0, 0, 3).pack(ap))
    corrupt[-1] ^= 0xFF
    datagrams = [imu + hb + att, att, text + imu, bytes(corrupt)]
    for d in datagrams:
        tx.sendto(d, addr)
    msgs = []
    for _ in range(50):
        conn.wait_readable(0.05)
        msgs += conn.poll()
        if conn.counters.bad_crc:
            break
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "STATUSTEXT"]
    assert msgs[1].text == "Arming denied"
    assert conn.counters.bad_crc == 1 and conn.counters.messages_received == 2
    assert conn.counters.seq_dropped == 0  # the skipped frames' sequence numbers are not read
    # the same datagrams unfiltered: the filter only leaves out the other ids
    plain = M.MAVLink(None)
    plain.robust_parsing = True
    every = [m for d in datagrams for m in plain.parse_buffer(d) or [] if m.get_msgId() in ids]
    assert [(m.get_type(), m.get_seq()) for m in every] == [(m.get_type(), m.get_seq()) for m in msgs]
    rx.close()
    tx.close()


@settings(max_examples=60, deadline=None)
@given(st.binary(min_size=0, max_size=300))
def test_parser_never_raises_on_random_bytes(data):
    class Feed:
        is_datagram = False
        write_errors = 0

        def __init__(self):
            self.chunks = [data]

        def read(self):
            out, self.chunks = self.chunks, []
            return out

        def write(self, _):
            pass

        def fileno_list(self):
            return []

        def close(self):
            pass

    conn = MavConnection(Feed(), 1, 191)
    conn.poll()
    assert conn.counters.bytes_received == len(data)


def test_decode_actuator_values_takes_the_first_four_and_refuses_fewer():
    assert decode_actuator_values([-1.0, 0.0, 1.0, 0.5, 0.9, 0.9]) == (0.0, 0.5, 1.0, 0.75)
    with pytest.raises(ValueError, match="4 actuator values"):
        decode_actuator_values([0.0, 0.0, 0.0])


def test_udp_link_keeps_two_seconds_of_streams_for_a_reader_kept_from_its_core():
    """2 s of ATTITUDE at 250 Hz plus LOCAL_POSITION_NED at 50 Hz, sent while nobody reads, are
    all there when the reader comes back (the kernel's default buffer keeps about half of it)."""
    if int(Path("/proc/sys/net/core/rmem_max").read_text()) < 2 * 1024 * 1024:
        pytest.skip("net.core.rmem_max below 2 MiB caps the receive buffer on this machine")
    rx, tx, addr = _udp_pair()
    ap = M.MAVLink(None, 1, 1)
    sent = 0
    for k in range(500):
        tx.sendto(ap.attitude_encode(4 * k, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(ap), addr)
        sent += 1
        if k % 5 == 0:
            tx.sendto(ap.local_position_ned_encode(4 * k, 1, 2, 3, 0, 0, 0).pack(ap), addr)
            sent += 1
    assert len(rx.read_datagrams()) == sent
    rx.close()
    tx.close()
