"""can_paddles.fastpack against cantools.Message.encode/decode, bit for bit, over random values,
for every message of the packaged DBC."""

from __future__ import annotations

import math
import random
import struct

import can
import pytest
from cantools.database import EncodeError

from can_paddles import fastpack
from can_paddles.protocol import CanSimpleCodec, Frame, Request, SetInputVel, load_database

DB = load_database()
MESSAGES = [m for m in DB.messages if m.signals]


def _value(sig, rng: random.Random) -> float | int:
    lo = sig.minimum if sig.minimum is not None else -1e6
    hi = sig.maximum if sig.maximum is not None else 1e6
    if sig.is_float:
        x = rng.uniform(lo, hi) if rng.random() < 0.8 else rng.choice([lo, hi, 0.0, -0.0])
        return x
    return rng.randint(int(lo), int(hi))


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, float) and isinstance(b, float) and struct.pack("<d", a) == struct.pack("<d", b)
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
def test_encode_equals_cantools(msg) -> None:
    ff = fastpack.FastFrame(msg)
    rng = random.Random(msg.frame_id)
    for _ in range(500):
        values = [_value(s, rng) for s in msg.signals]
        want = msg.encode(dict(zip(ff.signal_names, values, strict=True)), strict=True)
        assert ff.encode(*values) == want


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
def test_decode_equals_cantools(msg) -> None:
    ff = fastpack.FastFrame(msg)
    rng = random.Random(1000 + msg.frame_id)
    for k in range(500):
        n = msg.length if k % 5 else rng.randint(ff.min_length, msg.length)
        data = bytes(rng.getrandbits(8) for _ in range(n))
        want = msg.decode(data, decode_choices=False, scaling=True, allow_truncated=True)
        got = ff.decode(data)
        assert all(_same(want[name], v) for name, v in zip(ff.signal_names, got, strict=True)), (
            data.hex(),
            want,
            got,
        )


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
def test_out_of_range_refused_like_cantools(msg) -> None:
    ff = fastpack.FastFrame(msg)
    rng = random.Random(2000 + msg.frame_id)
    for i, sig in enumerate(msg.signals):
        if sig.maximum is None or sig.conversion.choices:
            continue
        values = [_value(s, rng) for s in msg.signals]
        values[i] = sig.maximum + 1
        with pytest.raises(EncodeError):
            msg.encode(dict(zip(ff.signal_names, values, strict=True)), strict=True)
        with pytest.raises(EncodeError):
            ff.encode(*values)


def test_non_finite_never_encoded() -> None:
    ff = fastpack.hot_frames()["Set_Input_Vel"]
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="not finite"):
            ff.encode(bad, 0.0)


def test_struct_layout_taken_where_the_dbc_allows_it() -> None:
    frames = fastpack.hot_frames()
    assert frames["Set_Input_Vel"]._struct is not None
    assert frames["Get_Encoder_Estimates"]._struct is not None
    assert frames["Heartbeat"]._struct is None  # 1-bit Trajectory_Done_Flag: bit-field path


def test_message_equals_codec_frame() -> None:
    ff = fastpack.hot_frames()["Set_Input_Vel"]
    codec = CanSimpleCodec()
    rng = random.Random(5)
    for _ in range(200):
        node, vel, tff = rng.randrange(64), rng.uniform(-1000, 1000), rng.uniform(-1000, 1000)
        a, b = ff.message(node, vel, tff), codec.encode(node, SetInputVel(vel, tff))
        assert (a.arbitration_id, a.is_extended_id, bytes(a.data), a.dlc) == (
            b.arbitration_id,
            b.is_extended_id,
            bytes(b.data),
            b.dlc,
        )


def _cantools_codec() -> CanSimpleCodec:
    """The codec on cantools alone (its fast frames removed): the reference."""
    ref = CanSimpleCodec()
    ref._fast = {}
    return ref


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
def test_codec_decode_and_encode_equal_the_cantools_codec(msg) -> None:
    """CanSimpleCodec on its fast frames gives what it gives on cantools alone: the same
    payload or rejection for random frames of every length, the same bytes back."""
    codec, ref = CanSimpleCodec(), _cantools_codec()
    rng = random.Random(3000 + msg.frame_id)
    decoded = 0
    for k in range(500):
        if k % 2:  # random bits, at the DBC length or any length
            n = msg.length if k % 3 else rng.randint(0, 8)
            data = bytes(rng.getrandbits(8) for _ in range(n))
        else:  # values in range, as a sender encodes them
            data = msg.encode({s.name: _value(s, rng) for s in msg.signals}, strict=True)
        node = rng.randrange(64)
        frame = can.Message(arbitration_id=node << 5 | msg.frame_id, is_extended_id=False, data=data)
        got, want = codec.decode(frame), ref.decode(frame)
        assert got == want, (data.hex(), got, want)
        if isinstance(got, Frame) and not isinstance(got.payload, Request):
            decoded += 1
            a, b = codec.encode(node, got.payload), ref.encode(node, want.payload)
            assert (a.arbitration_id, bytes(a.data), a.dlc) == (b.arbitration_id, bytes(b.data), b.dlc)
    assert decoded > 0


def test_codec_refuses_out_of_range_like_cantools() -> None:
    codec, ref = CanSimpleCodec(), _cantools_codec()
    bad = SetInputVel(1e30, 0.0)  # beyond the DBC's Input_Vel range
    for c in (codec, ref):
        with pytest.raises(EncodeError):
            c.encode(3, bad)
