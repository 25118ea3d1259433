"""Fast MAVLink 2 decode and encode for the few messages of the control loop, derived from
pymavlink's generated message classes.

Everything here is read from the generated classes of ``pymavlink.dialects.v20.common``:
the payload ``unpacker`` (a ``struct.Struct`` in wire order), ``ordered_fieldnames``,
``fieldnames``, ``orders``, ``array_lengths``, ``crc_extra`` and the message ``id``; the
checksum is pymavlink's own CRC-16/MCRF4XX (``pymavlink.generator.mavcrc``, fastcrc when
installed). Nothing about a layout is written by hand, so a dialect update moves the fast path
with it.

:class:`HotDecoder` turns a datagram made only of whole, unsigned MAVLink 2 frames into the
same pymavlink message objects ``MAVLink.parse_buffer`` would give (fields, header, ``_msgbuf``,
``_payload``, ``_crc``), decoding the hot message ids itself and handing every other frame to a
full pymavlink parser. A datagram it cannot split into whole frames (noise, a truncated frame, a
MAVLink 1 frame) or a frame whose checksum fails is given whole to the full parser, which counts
it the way it always has. :func:`pack` packs a message of a hot type to the exact bytes of
``MAVLink.send`` and advances the sender's sequence number and totals as ``send`` does;
:func:`pack_values` does the same from the constructor's values (its argument names and
defaults read from the class too), without building the message object.
"""

from __future__ import annotations

import inspect
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator import mavcrc

#: Messages decoded by :class:`HotDecoder`: the telemetry of the control loop (companion side),
#: its set-points (autopilot side, e.g. the SITL stand-in), the other periodic streams (also
#: those of PX4's onboard link that the companion does not read) and the acknowledgement of
#: the set-point PX4 answers every cycle (COMMAND_ACK of MAV_CMD_DO_SET_ACTUATOR).
HOT_RX: tuple[type[mavlink.MAVLink_message], ...] = (
    mavlink.MAVLink_attitude_message,
    mavlink.MAVLink_local_position_ned_message,
    mavlink.MAVLink_attitude_quaternion_message,
    mavlink.MAVLink_set_actuator_control_target_message,
    mavlink.MAVLink_command_long_message,
    mavlink.MAVLink_set_attitude_target_message,
    mavlink.MAVLink_highres_imu_message,
    mavlink.MAVLink_extended_sys_state_message,
    mavlink.MAVLink_timesync_message,
    mavlink.MAVLink_servo_output_raw_message,
    mavlink.MAVLink_actuator_output_status_message,
    mavlink.MAVLink_command_ack_message,
    mavlink.MAVLink_global_position_int_message,
    mavlink.MAVLink_odometry_message,
    mavlink.MAVLink_altitude_message,
    mavlink.MAVLink_vfr_hud_message,
    mavlink.MAVLink_gps_raw_int_message,
    mavlink.MAVLink_attitude_target_message,
)
#: Messages packed by :func:`pack`: the set-points of the control loop (companion side),
#: the periodic telemetry streams (autopilot side, e.g. the SITL stand-in) and the sensor
#: messages a HIL simulator sends PX4 every step (``sitl_plant.px4sitl.simulator``).
HOT_TX: tuple[type[mavlink.MAVLink_message], ...] = (
    mavlink.MAVLink_set_actuator_control_target_message,
    mavlink.MAVLink_command_long_message,
    mavlink.MAVLink_set_attitude_target_message,
    mavlink.MAVLink_attitude_message,
    mavlink.MAVLink_local_position_ned_message,
    mavlink.MAVLink_attitude_quaternion_message,
    mavlink.MAVLink_highres_imu_message,
    mavlink.MAVLink_sys_status_message,
    mavlink.MAVLink_extended_sys_state_message,
    mavlink.MAVLink_timesync_message,
    mavlink.MAVLink_servo_output_raw_message,
    mavlink.MAVLink_actuator_output_status_message,
    mavlink.MAVLink_hil_sensor_message,
    mavlink.MAVLink_hil_gps_message,
)

_V2_MAGIC = mavlink.PROTOCOL_MARKER_V2
_HEADER_LEN = 10
_SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_HEADER = struct.Struct("<BBBBBBBHB")  # MAVLink_header.pack (v2)
_CRC = struct.Struct("<H")


def _crc_function() -> Callable[[bytes], int]:
    """pymavlink's CRC-16/MCRF4XX of a byte string (its fastcrc binding when available)."""
    fast = getattr(mavcrc, "mcrf4xx", None)
    if fast is not None:
        return lambda data: int(fast(bytes(data), 0xFFFF))
    return lambda data: int(mavcrc.x25crc(bytes(data)).crc)


x25 = _crc_function()


@dataclass(frozen=True)
class MessageLayout:
    """The wire layout of one generated message class.

    ``unpacker``: payload struct in wire order; ``wire_slices``: for each field in
    ``fieldnames`` order, the (start, stop) of its values in the unpacked tuple and whether it
    is an array (pymavlink gives arrays as lists, scalars as values); ``wire_fields``: the
    (name, array length) of each field in wire order, for packing.
    """

    cls: type[mavlink.MAVLink_message]
    msgid: int
    crc_extra: int
    unpacker: struct.Struct
    wire_slices: tuple[tuple[int, int, bool], ...]
    wire_fields: tuple[tuple[str, int], ...]
    wire_args: tuple[tuple[int, int], ...] = ()
    """For each field in wire order: its index among the constructor's arguments
    (``fieldnames`` order) and its array length, for packing from values."""
    arg_defaults: tuple[Any, ...] = ()
    """The constructor's default of each argument (``inspect.Parameter.empty``: none), for
    values that leave out trailing (extension) fields as ``mav.<name>_encode`` allows."""

    @classmethod
    def of(cls, msg_cls: type[mavlink.MAVLink_message]) -> MessageLayout:
        """Derive the layout from a generated class; refuses char arrays (strings)."""
        ordered: list[str] = list(msg_cls.ordered_fieldnames)
        names: list[str] = list(msg_cls.fieldnames)
        arrays: list[int] = list(msg_cls.array_lengths)  # wire order
        types = dict(zip(names, msg_cls.fieldtypes, strict=True))
        for name, n in zip(ordered, arrays, strict=True):
            if n and types[name] == "char":
                raise ValueError(f"{msg_cls.msgname}.{name}: strings are not on the fast path")
        starts, k = {}, 0
        for name, n in zip(ordered, arrays, strict=True):
            starts[name] = (k, k + max(n, 1), n > 0)
            k += max(n, 1)
        if k != len(msg_cls.unpacker.unpack(bytes(msg_cls.unpacker.size))):
            raise ValueError(f"{msg_cls.msgname}: field count does not match {msg_cls.unpacker.format!r}")
        return cls(
            msg_cls,
            int(msg_cls.id),
            int(msg_cls.crc_extra),
            msg_cls.unpacker,
            tuple(starts[n] for n in names),
            tuple(zip(ordered, arrays, strict=True)),
            tuple((names.index(name), n) for name, n in zip(ordered, arrays, strict=True)),
            _arg_defaults(msg_cls, names),
        )

    def values(self, payload: bytes) -> list[Any]:
        """Field values in ``fieldnames`` order from a (possibly truncated) payload."""
        size = self.unpacker.size
        if len(payload) < size:
            payload = payload + bytes(size - len(payload))  # MAVLink 2 trailing-zero truncation
        t = self.unpacker.unpack_from(payload)
        return [list(t[a:b]) if arr else t[a] for a, b, arr in self.wire_slices]

    def payload(self, msg: mavlink.MAVLink_message) -> bytes:
        """The full (untruncated) payload of ``msg``, wire order."""
        flat: list[Any] = []
        for name, n in self.wire_fields:
            v = getattr(msg, name)
            if n:
                flat.extend(v)
            else:
                flat.append(v)
        return self.unpacker.pack(*flat)

    def payload_of_values(self, values: tuple[Any, ...]) -> bytes:
        """The payload of ``cls(*values)`` (``values`` in the constructor's order), wire order."""
        if len(values) != len(self.arg_defaults):
            tail = self.arg_defaults[len(values) :]
            if len(values) > len(self.arg_defaults) or inspect.Parameter.empty in tail:
                raise TypeError(
                    f"{self.cls.__name__}: {len(values)} values for {len(self.arg_defaults)} fields"
                )
            values = (*values, *tail)
        flat: list[Any] = []
        for i, n in self.wire_args:
            if n:
                flat.extend(values[i])
            else:
                flat.append(values[i])
        return self.unpacker.pack(*flat)


def _arg_defaults(msg_cls: type[mavlink.MAVLink_message], names: list[str]) -> tuple[Any, ...]:
    params = list(inspect.signature(msg_cls.__init__).parameters.values())[1:]
    if [p.name for p in params] != names:
        raise ValueError(f"{msg_cls.msgname}: constructor arguments are not its fieldnames")
    return tuple(p.default for p in params)


_RX_LAYOUTS: dict[int, MessageLayout] = {int(c.id): MessageLayout.of(c) for c in HOT_RX}
_TX_LAYOUTS: dict[type, MessageLayout] = {c: MessageLayout.of(c) for c in HOT_TX}


def split_frames(data: bytes) -> list[tuple[int, int]] | None:
    """(start, stop) of each frame when ``data`` is exactly a run of whole MAVLink 2 frames
    (signed or not), else None (noise, a truncated frame, a MAVLink 1 frame)."""
    out: list[tuple[int, int]] = []
    i, n = 0, len(data)
    while i < n:
        if data[i] != _V2_MAGIC or i + _HEADER_LEN > n:
            return None
        stop = i + _HEADER_LEN + data[i + 1] + 2 + (_SIGNATURE_LEN if data[i + 2] & _SIGNED else 0)
        if stop > n:
            return None
        out.append((i, stop))
        i = stop
    return out


def decode_frame(frame: bytes) -> mavlink.MAVLink_message | None:
    """A pymavlink message for one whole unsigned MAVLink 2 frame of a ``HOT_RX`` id with a
    good checksum, built as ``MAVLink.decode`` builds it; None for anything else."""
    if len(frame) < _HEADER_LEN + 2 or frame[0] != _V2_MAGIC or frame[2] != 0:
        return None
    _, mlen, iflags, cflags, seq, sysid, compid, id_lo, id_hi = _HEADER.unpack_from(frame)
    msgid = id_lo | id_hi << 16
    layout = _RX_LAYOUTS.get(msgid)
    if layout is None or len(frame) != _HEADER_LEN + mlen + 2:
        return None
    end = _HEADER_LEN + mlen
    crc = _CRC.unpack_from(frame, end)[0]
    if crc != x25(frame[1:end] + bytes((layout.crc_extra,))):
        return None
    if mlen > layout.unpacker.size:
        return None  # longer than the dialect knows: let the full parser judge it
    m = layout.cls(*layout.values(frame[_HEADER_LEN:end]))
    buf = bytearray(frame)
    m._signed = False
    m._msgbuf = buf
    m._payload = buf[6:-2]  # as MAVLink.decode slices it
    m._crc = crc
    m._header = mavlink.MAVLink_header(msgid, iflags, cflags, mlen, seq, sysid, compid)
    return m


class HotDecoder:
    """Decode datagrams of whole frames, the ``HOT_RX`` ids here and the rest by ``parse``.

    ``parse`` is the full parser's ``parse_buffer`` (or anything with its contract: bytes in,
    list of messages out). ``fast`` and ``full`` count the frames decoded here and the
    datagrams or frames given to ``parse``.
    """

    def __init__(self, parse: Callable[[bytes], Iterable[mavlink.MAVLink_message] | None]) -> None:
        self.parse = parse
        self.fast = 0
        self.full = 0

    def decode(self, data: bytes, ids: frozenset[int] | None = None) -> list[mavlink.MAVLink_message]:
        """Messages of one datagram, in order. With ``ids``, only the messages of those ids:
        frames of other ids in a datagram of whole frames are skipped without decoding (a
        relay that forwards everything and watches a few ids)."""
        spans = split_frames(data)
        if spans is None:
            self.full += 1
            return _of_ids(self.parse(data), ids)
        out: list[mavlink.MAVLink_message] = []
        for a, b in spans:
            if ids is not None and data[a + 7] | data[a + 8] << 8 | data[a + 9] << 16 not in ids:
                continue
            frame = data if len(spans) == 1 else data[a:b]
            m = decode_frame(frame)
            if m is None:
                self.full += 1
                out.extend(_of_ids(self.parse(frame), ids))
            else:
                self.fast += 1
                out.append(m)
        return out


def _of_ids(
    msgs: Iterable[mavlink.MAVLink_message] | None, ids: frozenset[int] | None
) -> list[mavlink.MAVLink_message]:
    if ids is None:
        return list(msgs or [])
    return [m for m in msgs or [] if m.get_msgId() in ids]


def packable(msg: mavlink.MAVLink_message, mav: mavlink.MAVLink) -> bool:
    """True when :func:`pack` gives ``msg`` its exact ``MAVLink.send`` bytes (a ``HOT_TX`` type,
    MAVLink 2, no signing)."""
    return (
        type(msg) in _TX_LAYOUTS and not mav.signing.sign_outgoing and mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    )


def packable_type(cls: type[mavlink.MAVLink_message], mav: mavlink.MAVLink) -> bool:
    """:func:`packable` for a message of class ``cls``."""
    return cls in _TX_LAYOUTS and not mav.signing.sign_outgoing and mavlink.WIRE_PROTOCOL_VERSION == "2.0"


def pack(msg: mavlink.MAVLink_message, mav: mavlink.MAVLink) -> bytes:
    """The bytes ``mav.send(msg)`` writes, and ``mav``'s sequence number and totals advanced as
    ``send`` advances them (the caller writes the bytes). Only for :func:`packable` messages."""
    layout = _TX_LAYOUTS[type(msg)]
    return _frame(layout, layout.payload(msg), mav)


def pack_values(cls: type[mavlink.MAVLink_message], values: tuple[Any, ...], mav: mavlink.MAVLink) -> bytes:
    """``pack(cls(*values), mav)`` without building the message (``values`` in the constructor's
    order, as ``mav.<name>_encode`` takes them). Only for :func:`packable_type` classes."""
    layout = _TX_LAYOUTS[cls]
    return _frame(layout, layout.payload_of_values(values), mav)


def _frame(layout: MessageLayout, payload: bytes, mav: mavlink.MAVLink) -> bytes:
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:  # MAVLink 2 trailing-zero truncation, as _pack
        plen -= 1
    msgid = layout.msgid
    head = _HEADER.pack(
        _V2_MAGIC, plen, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msgid & 0xFFFF, msgid >> 16
    )
    body = head + payload[:plen]
    buf = body + _CRC.pack(x25(body[1:] + bytes((layout.crc_extra,))))
    mav.seq = (mav.seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += len(buf)
    return buf
