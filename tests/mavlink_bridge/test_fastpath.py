"""mavlink_bridge.fastpath against pymavlink's own encode/decode, bit for bit, over random values."""

from __future__ import annotations

import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge import fastpath
from mavlink_bridge.connection import MavConnection


class _Mem:
    is_datagram = True

    def __init__(self) -> None:
        self.pending: list[bytes] = []
        self.written: list[bytes] = []

    def read(self) -> list[bytes]:
        out, self.pending = self.pending, []
        return out

    def write(self, data: bytes) -> None:
        self.written.append(bytes(data))

    def fileno_list(self) -> list[int]:
        return []

    def close(self) -> None:
        pass


def _f32(rng: random.Random) -> float:
    """A float32 value: random bits (NaN, inf, subnormals included), or 0 to exercise the
    MAVLink 2 trailing-zero truncation."""
    if rng.random() < 0.2:
        return 0.0
    return struct.unpack("<f", struct.pack("<I", rng.getrandbits(32)))[0]


def _random_fields(cls: type, rng: random.Random) -> list:
    out = []
    for name, t in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        if t == "float":
            v = [_f32(rng) for _ in range(n)] if n else _f32(rng)
        else:
            bits = int(t.removeprefix("u").removeprefix("int").removesuffix("_t"))
            signed = not t.startswith("u")

            def one(bits: int = bits, signed: bool = signed) -> int:
                if rng.random() < 0.2:
                    return 0
                x = rng.getrandbits(bits)
                return x - (1 << bits) if signed and x >= 1 << (bits - 1) else x

            v = [one() for _ in range(n)] if n else one()
        out.append(v)
    return out


def _same_value(a, b) -> bool:
    if isinstance(a, list):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    return type(a) is type(b) and a == b


def _sender(rng: random.Random) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=rng.randrange(256), srcComponent=rng.randrange(256))
    mav.seq = rng.randrange(256)
    return mav


@pytest.mark.parametrize("cls", fastpath.HOT_RX, ids=lambda c: c.msgname)
def test_decode_equals_pymavlink_decode(cls) -> None:
    rng = random.Random(cls.id)
    for _ in range(400):
        mav = _sender(rng)
        frame = bytes(cls(*_random_fields(cls, rng)).pack(mav))
        parser = mavlink.MAVLink(None)
        ref = parser.parse_buffer(frame)
        assert ref is not None and len(ref) == 1
        (want,) = ref
        got = fastpath.decode_frame(frame)
        assert got is not None and type(got) is type(want)
        for name in cls.fieldnames:
            assert _same_value(getattr(want, name), getattr(got, name)), name
        assert vars(got._header) == vars(want._header)
        assert (got._msgbuf, got._payload, got._crc, got._signed) == (
            want._msgbuf,
            want._payload,
            want._crc,
            want._signed,
        )
        assert got.get_seq() == mav.seq and got.get_srcSystem() == mav.srcSystem


@pytest.mark.parametrize("cls", fastpath.HOT_TX, ids=lambda c: c.msgname)
def test_pack_equals_pymavlink_send(cls) -> None:
    rng = random.Random(cls.id)
    for _ in range(400):
        fields = _random_fields(cls, rng)
        ref_mav, fast_mav = _sender(rng), None
        fast_mav = mavlink.MAVLink(None, srcSystem=ref_mav.srcSystem, srcComponent=ref_mav.srcComponent)
        fast_mav.seq = ref_mav.seq
        out: list[bytes] = []
        ref_mav.file = type("F", (), {"write": lambda self, b, out=out: out.append(bytes(b))})()
        ref_mav.send(cls(*fields))
        assert fastpath.packable(cls(*fields), fast_mav)
        assert fastpath.pack(cls(*fields), fast_mav) == out[0]
        assert (fast_mav.seq, fast_mav.total_packets_sent, fast_mav.total_bytes_sent) == (
            ref_mav.seq,
            ref_mav.total_packets_sent,
            ref_mav.total_bytes_sent,
        )


def test_not_packable_when_signing_or_not_hot() -> None:
    mav = mavlink.MAVLink(None)
    assert not fastpath.packable(mav.heartbeat_encode(0, 0, 0, 0, 0), mav)
    msg = mav.command_long_encode(1, 1, 187, 0, 0, 0, 0, 0, 0, 0, 0)
    mav.signing.sign_outgoing = True
    assert not fastpath.packable(msg, mav)


def _mixed_datagram(rng: random.Random) -> tuple[bytes, int]:
    mav = _sender(rng)
    parts, hot = [], 0
    for _ in range(rng.randrange(1, 6)):
        k = rng.randrange(4)
        if k == 0:
            parts.append(mav.heartbeat_encode(6, 12, 0, 0, 4).pack(mav))
        elif k == 1:
            parts.append(mav.sys_status_encode(*([0] * 13)).pack(mav))
        else:
            cls = fastpath.HOT_RX[k - 2]
            parts.append(cls(*_random_fields(cls, rng)).pack(mav))
            hot += 1
        mav.seq = (mav.seq + 1) % 256
    return b"".join(bytes(p) for p in parts), hot


def test_hot_decoder_gives_the_parsers_messages_in_order() -> None:
    rng = random.Random(7)
    for _ in range(200):
        data, hot = _mixed_datagram(rng)
        want = mavlink.MAVLink(None).parse_buffer(data) or []
        full = mavlink.MAVLink(None)
        dec = fastpath.HotDecoder(full.parse_buffer)
        got = dec.decode(data)
        assert [m.get_type() for m in got] == [m.get_type() for m in want]
        assert [bytes(m.get_msgbuf()) for m in got] == [bytes(m.get_msgbuf()) for m in want]
        assert dec.fast == hot


def _corrupt(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    kind = rng.randrange(3)
    if kind == 0:
        b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
    elif kind == 1:
        del b[rng.randrange(1, len(b)) :]
    else:
        b[0:0] = bytes([rng.randrange(256)])
    return bytes(b)


def test_connection_counts_bad_frames_as_the_parser_alone_does() -> None:
    """The same datagrams (good, bit-flipped, truncated, with leading noise) through a connection
    and through a signing-armed connection (which never takes the fast path): same messages
    accepted, same counters, and the fast path taken for the good hot frames."""
    rng = random.Random(11)
    datagrams = []
    for _ in range(300):
        data, _ = _mixed_datagram(rng)
        datagrams.append(_corrupt(data, rng) if rng.random() < 0.5 else data)
    fast_tp, slow_tp = _Mem(), _Mem()
    fast = MavConnection(fast_tp, 1, 191)
    slow = MavConnection(slow_tp, 1, 191)
    slow.hot.decode = lambda data, ids=None: slow._parser.parse_buffer(data) or []  # type: ignore[method-assign]
    for d in datagrams:
        fast_tp.pending.append(d)
        slow_tp.pending.append(d)
        a, b = fast.poll(), slow.poll()
        assert [bytes(m.get_msgbuf()) for m in a] == [bytes(m.get_msgbuf()) for m in b]
    assert fast.counters.messages_received > 0 and fast.hot.fast > 0
    fa, sa = fast.counters.as_dict(), slow.counters.as_dict()
    assert fa["bad_crc"] + fa["bad_prefix"] + fa["bad_frame"] + fa["truncated"] > 0
    assert fa == sa


@pytest.mark.parametrize(
    "ids",
    [
        frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_HEARTBEAT}),
        frozenset({mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_SYS_STATUS}),
    ],
    ids=["attitude+heartbeat", "local_position+sys_status"],
)
def test_hot_decoder_with_ids_gives_the_parsers_messages_of_those_ids(ids: frozenset[int]) -> None:
    """Good, bit-flipped, truncated and noise-prefixed datagrams: the messages of the wanted
    ids are those a full parser gives for the datagram (same bytes, same order), and of a
    datagram of whole frames only a wanted frame that the fast decode does not take (not
    hot, bad checksum) reaches the parser."""
    rng = random.Random(13)

    def datagram_parser() -> mavlink.MAVLink:
        p = mavlink.MAVLink(None)
        p.robust_parsing = True
        return p

    parsed: list[bytes] = []

    def parse(data: bytes) -> list:
        parsed.append(data)
        return datagram_parser().parse_buffer(data) or []

    dec = fastpath.HotDecoder(parse)
    n_wanted = n_corrupt = 0
    for _ in range(400):
        data, _ = _mixed_datagram(rng)
        if rng.random() < 0.4:
            data = _corrupt(data, rng)
            n_corrupt += 1
        want = [m for m in datagram_parser().parse_buffer(data) or [] if m.get_msgId() in ids]
        before = len(parsed)
        got = dec.decode(data, ids)
        assert [bytes(m.get_msgbuf()) for m in got] == [bytes(m.get_msgbuf()) for m in want]
        n_wanted += len(want)
        if fastpath.split_frames(data) is not None:
            for frame in parsed[before:]:
                msgid = frame[7] | frame[8] << 8 | frame[9] << 16
                assert msgid in ids and fastpath.decode_frame(frame) is None
    assert n_wanted > 100 and n_corrupt > 100


def test_connection_send_writes_pymavlink_bytes() -> None:
    tp = _Mem()
    conn = MavConnection(tp, 1, 191)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    out: list[bytes] = []
    ref.file = type("F", (), {"write": lambda self, b: out.append(bytes(b))})()
    for k in range(300):
        controls = [0.001 * k, -0.5, 0.25, 1.0, 0.0, 0.0, 0.0, 0.0]
        conn.send(conn.mav.set_actuator_control_target_encode(4000 * k, 0, 1, 1, controls))
        ref.send(ref.set_actuator_control_target_encode(4000 * k, 0, 1, 1, controls))
        conn.send(conn.mav.heartbeat_encode(18, 8, 0, 0, 4))  # not hot: pymavlink's send
        ref.send(ref.heartbeat_encode(18, 8, 0, 0, 4))
    assert tp.written == out
    assert conn.counters.messages_sent == 600 and conn.counters.bytes_sent == sum(map(len, out))


@pytest.mark.parametrize("cls", fastpath.HOT_TX, ids=lambda c: c.msgname)
def test_pack_values_equals_pymavlink_send(cls) -> None:
    rng = random.Random(1000 + cls.id)
    for _ in range(400):
        fields = _random_fields(cls, rng)
        ref_mav = _sender(rng)
        fast_mav = mavlink.MAVLink(None, srcSystem=ref_mav.srcSystem, srcComponent=ref_mav.srcComponent)
        fast_mav.seq = ref_mav.seq
        out: list[bytes] = []
        ref_mav.file = type("F", (), {"write": lambda self, b, out=out: out.append(bytes(b))})()
        ref_mav.send(cls(*fields))
        assert fastpath.packable_type(cls, fast_mav)
        assert fastpath.pack_values(cls, tuple(fields), fast_mav) == out[0]
        assert (fast_mav.seq, fast_mav.total_packets_sent, fast_mav.total_bytes_sent) == (
            ref_mav.seq,
            ref_mav.total_packets_sent,
            ref_mav.total_bytes_sent,
        )


def test_connection_send_values_writes_what_send_writes() -> None:
    """Hot and not hot, muted or not: ``send_values(cls, v)`` is ``send(cls(*v))``."""
    rng = random.Random(5)
    a, b = _Mem(), _Mem()
    by_values, by_message = MavConnection(a, 1, 1), MavConnection(b, 1, 1)
    classes = (*fastpath.HOT_TX, mavlink.MAVLink_heartbeat_message)
    for k in range(600):
        cls = classes[k % len(classes)]
        fields = (
            _random_fields(cls, rng)
            if cls is not mavlink.MAVLink_heartbeat_message
            else [2, 12, rng.randrange(256), rng.getrandbits(32), 4, 3]
        )
        muted = k % 7 == 0
        by_values.tx_muted = by_message.tx_muted = muted
        by_values.send_values(cls, tuple(fields))
        by_message.send(cls(*fields))
    assert a.written == b.written
    assert by_values.counters.__dict__ == by_message.counters.__dict__
    assert by_values.tx_muted_messages == by_message.tx_muted_messages > 0


def test_pack_values_takes_the_constructors_defaults_for_left_out_extensions() -> None:
    cls = mavlink.MAVLink_highres_imu_message  # extension field ``id``, default 0
    fields = _random_fields(cls, random.Random(3))
    full, short = mavlink.MAVLink(None), mavlink.MAVLink(None)
    assert fastpath.pack_values(cls, (*fields[:-1], 0), full) == fastpath.pack_values(
        cls, tuple(fields[:-1]), short
    )
    with pytest.raises(TypeError):
        fastpath.pack_values(cls, tuple(fields[:-3]), short)  # a required field missing
