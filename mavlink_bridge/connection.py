"""One MAVLink connection over a byte transport, on pymavlink's generated dialect.

The hot path is pymavlink's own ``MAVLink.parse_buffer`` (receive) and
``MAVLink.send`` / ``*_encode`` (transmit); ``mavutil`` is not used. Nothing
read from the wire can raise out of :meth:`MavConnection.poll`: every bad input
is counted by reason in :class:`MavLinkCounters` and dropped.
"""

from __future__ import annotations

import select
from dataclasses import dataclass
from typing import Any, Protocol, TypeAlias, cast

from pymavlink.dialects.v20 import common as mavlink

from . import fastpath
from .links import Transport
from .signing import LinkSigning

#: A decoded pymavlink message (pymavlink has no type information).
MavMessage: TypeAlias = mavlink.MAVLink_message


class _DatagramTransport(Transport, Protocol):
    """A transport that reports each datagram's sender (UDP) and locks replies to a peer."""

    def read_datagrams(self) -> list[tuple[bytes, tuple[str, int]]]: ...

    def accept_peer(self, addr: tuple[str, int]) -> None: ...


@dataclass
class MavLinkCounters:
    """Receive/transmit statistics of one connection; every reject has its reason."""

    bytes_received: int = 0
    messages_received: int = 0  # well-formed messages accepted by the filter
    bad_crc: int = 0  # frames whose checksum (or CRC_EXTRA) did not match
    bad_prefix: int = 0  # bytes that were not the start of a frame (line noise)
    bad_frame: int = 0  # other malformed frames (bad length, incompat flags)
    truncated: int = 0  # datagrams that ended inside a frame
    unknown_message: int = 0  # frames with a message id the dialect does not know
    foreign_source: int = 0  # well-formed messages from another sysid/compid
    seq_dropped: int = 0  # messages missing according to per-source sequence numbers
    decode_error: int = 0  # anything else the parser threw
    unsigned: int = 0  # unsigned frames refused because signing is required
    bad_signature: int = 0  # signed frames whose signature/timestamp failed (wrong key, replay)
    messages_sent: int = 0
    bytes_sent: int = 0

    @property
    def rejected(self) -> int:
        return (
            self.bad_crc
            + self.bad_prefix
            + self.bad_frame
            + self.truncated
            + self.unknown_message
            + self.foreign_source
            + self.decode_error
            + self.unsigned
            + self.bad_signature
        )

    def as_dict(self) -> dict[str, int]:
        """All counters by name."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


@dataclass(frozen=True)
class SourceFilter:
    """Accept only messages from this system (and component; 0 = any component)."""

    sysid: int
    compid: int = 0

    def accepts(self, sysid: int, compid: int) -> bool:
        return sysid == self.sysid and (self.compid == 0 or compid == self.compid)


class _TransportFile:
    """The ``file`` pymavlink's ``MAVLink.send`` writes to."""

    def __init__(self, transport: Transport, counters: MavLinkCounters) -> None:
        self._transport = transport
        self._counters = counters

    def write(self, data: bytes) -> None:
        self._transport.write(bytes(data))
        self._counters.bytes_sent += len(data)
        self._counters.messages_sent += 1


def classify_bad_data(reason: str) -> str:
    """Counter name for a pymavlink ``MAVLink_bad_data.reason`` (pure).

    "signature" is refined by the connection into ``unsigned`` / ``bad_signature``.
    """
    text = reason.lower()
    if "signature" in text:
        return "signature"
    if "crc" in text:
        return "bad_crc"
    if "prefix" in text:
        return "bad_prefix"
    return "bad_frame"


def sequence_gap(last_seq: int, seq: int) -> int:
    """Number of messages lost between two consecutive sequence numbers (mod 256)."""
    return (seq - last_seq - 1) % 256


class MavConnection:
    """MAVLink endpoint: our identity, a transport, an optional source filter.

    ``poll()`` never blocks and returns the accepted messages; ``send()`` packs
    with our sysid/compid and sequence number. ``mav`` is the pymavlink object
    whose ``*_encode`` methods build messages.

    ``signing`` (optional): every frame sent is signed; received frames are checked
    and, when the config requires it, unsigned or wrongly signed ones are refused and
    counted (``unsigned``, ``bad_signature``) before any filter or handler sees them.

    ``rx_ids`` (optional): only messages of these ids are received. In a datagram of whole
    frames the others are skipped by their header, unread (``fastpath.HotDecoder``); malformed
    data is still counted. An observer of a busy link (an operator watching PX4's GCS streams
    for its HEARTBEAT, clock and replies) then pays for what it reads. The skipped frames'
    sequence numbers are not read, so ``seq_dropped`` is not counted on such a connection.
    """

    def __init__(
        self,
        transport: Transport,
        own_sysid: int,
        own_compid: int,
        source_filter: SourceFilter | None = None,
        signing: LinkSigning | None = None,
        rx_ids: frozenset[int] | None = None,
    ) -> None:
        self.transport = transport
        self.counters = MavLinkCounters()
        self.source_filter = source_filter
        self.signing = signing
        self.rx_ids = None if rx_ids is None else frozenset(rx_ids) | {mavlink.MAVLINK_MSG_ID_BAD_DATA}
        self.mav = mavlink.MAVLink(
            _TransportFile(transport, self.counters), srcSystem=own_sysid, srcComponent=own_compid
        )
        if signing is not None:
            signing.arm_transmitter(self.mav)
        self._parser = self._new_parser()
        self.hot = fastpath.HotDecoder(lambda data: self._parser.parse_buffer(data))
        """Datagrams of whole unsigned frames: the ``fastpath.HOT_RX`` messages decoded by
        ``fastpath`` from pymavlink's generated classes, every other frame by the parser."""
        self._last_seq: dict[tuple[int, int], int] = {}
        self.tx_muted = False
        """Fault injection (``sitl_plant.sitl.faults``): while True, :meth:`send` drops every
        message (counted in ``tx_muted_messages``); receiving goes on."""
        self.tx_muted_messages = 0

    def _new_parser(self) -> mavlink.MAVLink:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        if self.signing is not None:
            self.signing.arm_parser(parser)  # shared state: replay protection survives a reset
        return parser

    @property
    def parser_signing(self) -> mavlink.MAVLinkSigning | None:
        """pymavlink's receive signing state (goodsig_count, ...), None without signing."""
        return None if self.signing is None else self.signing.receive_state

    @property
    def own_sysid(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def own_compid(self) -> int:
        return int(self.mav.srcComponent)

    def send(self, msg: MavMessage) -> None:
        """Pack and write one message (our sysid/compid, next sequence number; signed if configured)."""
        if self.tx_muted:
            self.tx_muted_messages += 1
            return
        if self.signing is not None:
            self.signing.before_send(self.mav)
        elif self.mav.send_callback is None and fastpath.packable(msg, self.mav):
            self.mav.file.write(fastpath.pack(msg, self.mav))  # the bytes and state of mav.send
            return
        self.mav.send(msg)

    def send_values(self, cls: type[MavMessage], values: tuple[Any, ...]) -> None:
        """``send(cls(*values))`` (``values`` in the constructor's order); packed from the values
        without building the message where :meth:`send` would take the fast path."""
        if (
            self.tx_muted
            or self.signing is not None
            or self.mav.send_callback is not None
            or not fastpath.packable_type(cls, self.mav)
        ):
            self.send(cls(*values))
            return
        self.mav.file.write(fastpath.pack_values(cls, values, self.mav))  # the bytes and state of mav.send

    def poll(self) -> list[MavMessage]:
        """All messages received since the last call that pass the filter."""
        accepted: list[MavMessage] = []
        read_datagrams = getattr(self.transport, "read_datagrams", None)
        if read_datagrams is None:
            for chunk in self.transport.read():
                self._poll_chunk(chunk, accepted)
            return accepted
        # UDP: the reply address follows only a datagram that carried an accepted message
        # (see UdpTransport), never a foreign or malformed one.
        udp = cast(_DatagramTransport, self.transport)
        for chunk, addr in read_datagrams():
            n = len(accepted)
            self._poll_chunk(chunk, accepted)
            if len(accepted) > n:
                udp.accept_peer(addr)
        return accepted

    def _poll_chunk(self, chunk: bytes, accepted: list[MavMessage]) -> None:
        self.counters.bytes_received += len(chunk)
        self._parse_chunk(chunk, accepted)
        if self.transport.is_datagram and self._parser.buf_len() > 0:
            # A datagram carries whole frames; leftovers are a truncated frame.
            self.counters.truncated += 1
            self._parser = self._new_parser()

    def wait_readable(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` until the transport has data (select)."""
        fds = self.transport.fileno_list()
        if not fds:
            return False
        try:
            ready, _, _ = select.select(fds, [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return False
        return bool(ready)

    def _parse_chunk(self, chunk: bytes, out: list[MavMessage]) -> None:
        try:
            if self.signing is None and self.transport.is_datagram and self._parser.buf_len() == 0:
                msgs = self.hot.decode(chunk, self.rx_ids)
            else:
                msgs = self._parser.parse_buffer(chunk) or []
                if self.rx_ids is not None:
                    msgs = [m for m in msgs if m.get_msgId() in self.rx_ids]
        except Exception:
            self.counters.decode_error += 1
            if self.signing is not None:
                self.signing.discard_pending()
            self._parser = self._new_parser()
            return
        for msg in msgs:
            self._accept(msg, out)

    def _accept(self, msg: MavMessage, out: list[MavMessage]) -> None:
        if isinstance(msg, mavlink.MAVLink_bad_data):
            name = classify_bad_data(str(msg.reason))
            if name == "signature":
                name = self.signing.pop_reject_reason() if self.signing is not None else "bad_signature"
            setattr(self.counters, name, getattr(self.counters, name) + 1)
            return
        if isinstance(msg, mavlink.MAVLink_unknown):
            self.counters.unknown_message += 1
            return
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if self.rx_ids is None:
            key = (sysid, compid)
            seq = msg.get_seq()
            if key in self._last_seq:
                self.counters.seq_dropped += sequence_gap(self._last_seq[key], seq)
            self._last_seq[key] = seq
        if self.source_filter is not None and not self.source_filter.accepts(sysid, compid):
            self.counters.foreign_source += 1
            return
        self.counters.messages_received += 1
        out.append(msg)

    def close(self) -> None:
        self.transport.close()
