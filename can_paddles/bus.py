"""python-can buses from configuration alone, and an in-process remote CAN server.

Bus strings (see :meth:`BusConfig.parse`)::

    virtual:cdr                         in-process (python-can ``virtual``)
    socketcan:vcan0                     Linux SocketCAN, virtual
    socketcan:can0@500000               Linux SocketCAN, real bus (bitrate is set with ``ip link``)
    remote:ws://127.0.0.1:54701/        python-can-remote client
    unixcan:@cdr-plant,listen=true      Unix-socket hub (:class:`UnixSocketBus`, cross-process SITL)
    unixcan:@cdr-plant                  a peer of that hub
    virtual:cdr,receive_own_messages=true   extra keyword arguments, comma separated

:class:`RemoteCanServer` hosts python-can-remote's websocket server in this
process. Every client connection gets its own bus opened on the server's
backend (``virtual`` channel by default), so in-process code on that channel
and all remote clients share one bus.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import select
import socket
import struct
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import can

__all__ = [
    "BusConfig",
    "RemoteCanServer",
    "UnixSocketBus",
    "close_bus",
    "decode_unix_frame",
    "encode_unix_frame",
    "open_bus",
    "parse_host_port",
]

logger = logging.getLogger(__name__)


def _parse_value(text: str) -> Any:
    """``"true"`` -> True, ``"12"`` -> 12, ``"0.5"`` -> 0.5, else the string."""
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


@dataclass(frozen=True)
class BusConfig:
    """Everything needed to open a python-can bus.

    :param interface: python-can interface name (``virtual``, ``socketcan``, ``remote``, ...).
    :param channel: interface channel (``cdr``, ``vcan0``, ``ws://127.0.0.1:PORT/``).
    :param bitrate: bit/s, or None to leave it to the interface.
    :param kwargs: further keyword arguments for :class:`can.Bus`.
    """

    interface: str
    channel: str
    bitrate: int | None = None
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str) -> BusConfig:
        """Parse ``INTERFACE:CHANNEL[@BITRATE][,KEY=VALUE...]``.

        Raises ValueError with the expected form on a malformed string.
        """
        head, *options = text.strip().split(",")
        interface, sep, channel = head.partition(":")
        if not sep or not interface or not channel:
            raise ValueError(
                f"bus string {text!r}: expected INTERFACE:CHANNEL[@BITRATE][,KEY=VALUE...], "
                "e.g. virtual:cdr, socketcan:vcan0, remote:ws://127.0.0.1:54701/"
            )
        bitrate = None
        base, at, rate = channel.rpartition("@")
        if at and rate.isdigit():
            channel, bitrate = base, int(rate)
        kwargs: dict[str, Any] = {}
        for option in options:
            key, eq, value = option.partition("=")
            if not eq or not key.strip():
                raise ValueError(f"bus string {text!r}: option {option!r} is not KEY=VALUE")
            kwargs[key.strip()] = _parse_value(value.strip())
        return cls(interface=interface.strip(), channel=channel.strip(), bitrate=bitrate, kwargs=kwargs)

    def __str__(self) -> str:
        text = f"{self.interface}:{self.channel}"
        if self.bitrate is not None:
            text += f"@{self.bitrate}"
        return text + "".join(f",{k}={v}" for k, v in self.kwargs.items())

    def bus_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for :class:`can.Bus`."""
        kwargs: dict[str, Any] = {"interface": self.interface, "channel": self.channel, **self.kwargs}
        if self.bitrate is not None:
            kwargs["bitrate"] = self.bitrate
        return kwargs


def open_bus(config: BusConfig | str) -> can.BusABC:
    """Open a python-can bus from a :class:`BusConfig` or a bus string.

    A ``remote`` bus gets TCP_NODELAY on its websocket: CAN frames are tiny, and with
    Nagle's algorithm (plus the peer's delayed ACK) the second frame of a cycle waits
    ~40 ms for the first one's ACK.
    """
    if isinstance(config, str):
        config = BusConfig.parse(config)
    bus = can.Bus(**config.bus_kwargs())
    if config.interface == "remote":
        _no_delay(getattr(bus, "socket", None))
    return bus


def _no_delay(sock: Any) -> None:
    """Disable Nagle's algorithm on a TCP socket (no-op for anything else)."""
    with contextlib.suppress(AttributeError, OSError):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


def close_bus(bus: can.BusABC) -> None:
    """Shut a bus down; a connection that is already gone (remote server exited) is not an error.

    python-can-remote's client shutdown waits for the server's websocket CLOSE on its socket;
    when the server has closed the connection first, that socket is already closed (fd -1)
    and waiting on it raises ValueError, so only python-can's own bookkeeping is left to do.
    """
    sock = getattr(bus, "socket", None)
    if sock is not None and isinstance(sock, socket.socket) and sock.fileno() == -1:
        can.BusABC.shutdown(bus)  # the peer closed the connection: nothing left to close
        return
    try:
        bus.shutdown()
    except (OSError, ValueError, can.CanError) as exc:
        logger.debug("bus shutdown: %s", exc)
        can.BusABC.shutdown(bus)  # mark it shut down so __del__ does not retry


def parse_host_port(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``"127.0.0.1:0"`` -> ``("127.0.0.1", 0)``; ``"5000"`` -> ``(default_host, 5000)``."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = default_host, text
    try:
        port_number = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: expected HOST:PORT, e.g. 127.0.0.1:0") from None
    if not 0 <= port_number <= 65535:
        raise ValueError(f"{text!r}: port outside 0..65535")
    return host.strip("[]") or default_host, port_number


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class RemoteCanServer:
    """python-can-remote websocket server hosted in this process.

    Binds 127.0.0.1 on an ephemeral port by default; any non-loopback address
    needs ``allow_non_loopback=True``. Each websocket client is connected to a
    bus opened with ``interface``/``channel`` (server-side settings override the
    client's request), so :meth:`local_config` gives the in-process side.

    >>> with RemoteCanServer(channel="cdr") as server:   # doctest: +SKIP
    ...     client = open_bus(f"remote:{server.url}")

    :param host: address to bind.
    :param port: TCP port, 0 for an ephemeral one (read it back from :attr:`port`).
    :param channel: backend channel shared by the clients.
    :param interface: backend interface (``virtual`` by default; ``socketcan`` to bridge a real bus).
    :param allow_non_loopback: permit binding a non-loopback address.
    :param bus_kwargs: further settings forced on every client's bus (e.g. ``bitrate``).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        channel: str = "cdr",
        interface: str = "virtual",
        *,
        allow_non_loopback: bool = False,
        **bus_kwargs: Any,
    ) -> None:
        if not _is_loopback(host) and not allow_non_loopback:
            raise ValueError(
                f"refusing to bind the remote CAN server to {host!r}: only loopback unless "
                "allow_non_loopback=True"
            )
        self.host = host
        self.requested_port = port
        self.channel = channel
        self.interface = interface
        self.bus_kwargs = dict(bus_kwargs)
        self._server: Any = None
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self._server is not None

    @property
    def port(self) -> int:
        """Bound TCP port (valid after :meth:`start`)."""
        if self._server is None:
            raise RuntimeError("server not started")
        return int(self._server.server_port)

    @property
    def url(self) -> str:
        """Websocket URL for clients, e.g. ``ws://127.0.0.1:54701/``."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}/"

    def client_config(self) -> BusConfig:
        """:class:`BusConfig` for a client of this server."""
        return BusConfig("remote", self.url)

    def local_config(self) -> BusConfig:
        """:class:`BusConfig` for in-process code on the same bus as the clients."""
        return BusConfig(self.interface, self.channel, kwargs=dict(self.bus_kwargs))

    def start(self) -> RemoteCanServer:
        """Bind and serve in a daemon thread. Returns self."""
        if self._server is not None:
            return self
        from can_remote.server import RemoteServer  # imported lazily: optional at import time

        class _NoDelayServer(RemoteServer):  # type: ignore[misc]  # untyped library class
            def get_request(self) -> tuple[Any, Any]:  # accepted websocket connections: no Nagle
                sock, addr = super().get_request()
                _no_delay(sock)
                return sock, addr

        config = {"interface": self.interface, "channel": self.channel, **self.bus_kwargs}
        self._server = _NoDelayServer(self.host, self.requested_port, **config)
        self._thread = threading.Thread(
            target=self._server.serve_forever,
            kwargs={"poll_interval": 0.05},
            name=f"can-remote-server:{self.port}",
            daemon=True,
        )
        self._thread.start()
        logger.info("remote CAN server on %s (%s:%s)", self.url, self.interface, self.channel)
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop accepting, close every client connection, release the port."""
        server, self._server = self._server, None
        if server is None:
            return
        server.shutdown()
        for protocol in list(server.clients):
            with contextlib.suppress(OSError):
                protocol.close()  # websocket CLOSE; the client answers and the handler ends
        server.server_close()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def __enter__(self) -> RemoteCanServer:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()


# --- a python-can bus over a Unix socket (cross-process SITL) ------------------------------

_UNIX_HEADER = struct.Struct("<IBB")  # arbitration id, flags, dlc; then the data bytes
_F_EXTENDED, _F_REMOTE, _F_ERROR, _F_FD, _F_BRS, _F_ESI = 1, 2, 4, 8, 16, 32


def encode_unix_frame(msg: can.Message) -> bytes:
    """One :class:`can.Message` as a Unix-socket packet (id, flags, dlc, data)."""
    flags = (
        (_F_EXTENDED if msg.is_extended_id else 0)
        | (_F_REMOTE if msg.is_remote_frame else 0)
        | (_F_ERROR if msg.is_error_frame else 0)
        | (_F_FD if msg.is_fd else 0)
        | (_F_BRS if msg.bitrate_switch else 0)
        | (_F_ESI if msg.error_state_indicator else 0)
    )
    return _UNIX_HEADER.pack(msg.arbitration_id, flags, msg.dlc) + bytes(msg.data or b"")


def decode_unix_frame(packet: bytes, channel: str | None = None) -> can.Message | None:
    """The inverse of :func:`encode_unix_frame`; None for a packet too short to hold a header."""
    if len(packet) < _UNIX_HEADER.size:
        return None
    arb, flags, dlc = _UNIX_HEADER.unpack_from(packet)
    return can.Message(
        timestamp=time.time(),
        arbitration_id=arb,
        is_extended_id=bool(flags & _F_EXTENDED),
        is_remote_frame=bool(flags & _F_REMOTE),
        is_error_frame=bool(flags & _F_ERROR),
        is_fd=bool(flags & _F_FD),
        bitrate_switch=bool(flags & _F_BRS),
        error_state_indicator=bool(flags & _F_ESI),
        dlc=dlc,
        data=packet[_UNIX_HEADER.size :],
        channel=channel,
        check=False,
    )


class UnixSocketBus(can.BusABC):
    """A CAN bus between processes over a ``SOCK_SEQPACKET`` Unix socket, no threads.

    python-can interface ``unixcan`` (registered through python-can's ``can.interface``
    entry points): ``unixcan:/run/cdr-can.sock,listen=true`` is the hub (it binds the
    socket, accepts peers as it is polled, and forwards every peer's frame to the other
    peers and to its own receive side), ``unixcan:/run/cdr-can.sock`` is a peer. A channel
    starting with ``@`` is a Linux abstract socket (no file). One packet per frame, so
    frames keep their boundaries and their order; a peer that hangs up is dropped. The
    plant hosts the hub in its own thread of control and waits on it with ``recv(timeout)``.
    """

    def __init__(
        self, channel: str, listen: bool = False, connect_timeout_s: float = 5.0, **kwargs: Any
    ) -> None:
        self.channel_info = f"unixcan {channel}{' (hub)' if listen else ''}"
        self._path = channel
        self._address = "\0" + channel[1:] if channel.startswith("@") else channel
        self._listen = listen
        self._peers: list[socket.socket] = []
        self._server: socket.socket | None = None
        self._pending: list[can.Message] = []
        self.frames_dropped = 0
        """Frames the hub could not hand to a peer whose queue was full."""
        if listen:
            srv = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            try:
                srv.bind(self._address)
            except OSError as exc:
                srv.close()
                raise can.CanInitializationError(f"unixcan: cannot bind {channel!r}: {exc}") from None
            srv.listen(8)
            srv.setblocking(False)
            self._server = srv
        else:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            deadline = time.monotonic() + connect_timeout_s
            while True:
                try:
                    sock.connect(self._address)
                    break
                except (FileNotFoundError, ConnectionRefusedError) as exc:
                    if time.monotonic() >= deadline:
                        sock.close()
                        raise can.CanInitializationError(
                            f"unixcan: no hub at {channel!r} ({exc.strerror})"
                        ) from None
                    time.sleep(0.05)
            sock.setblocking(False)
            self._peers.append(sock)
        super().__init__(channel=channel, **kwargs)

    @property
    def peer_count(self) -> int:
        """Connected peers (the hub) or 1 while connected (a peer)."""
        return len(self._peers)

    def fileno(self) -> int:
        sock = self._server if self._listen else (self._peers[0] if self._peers else None)
        return sock.fileno() if sock is not None else -1

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send to the hub (a peer; ``timeout`` s for room in the socket, None = wait) or to
        every peer (the hub; never waits: a peer whose queue is full misses the frame, as
        a node that cannot keep up on a real bus, counted in :attr:`frames_dropped`)."""
        packet = encode_unix_frame(msg)
        if not self._listen:
            if not self._peers:
                raise can.CanOperationError("unixcan: the hub has gone")
            sock = self._peers[0]
            try:
                sock.send(packet)  # non-blocking: room in the hub's queue (the usual case)
                return
            except (BlockingIOError, InterruptedError):
                pass  # full: wait for room as the timeout allows
            except OSError:
                self._drop(sock)
                raise can.CanOperationError("unixcan: the hub has gone") from None
            try:
                sock.settimeout(timeout)
                sock.send(packet)
            except TimeoutError:
                raise can.CanOperationError(f"unixcan: no room to send within {timeout} s") from None
            except OSError:
                self._drop(sock)
                raise can.CanOperationError("unixcan: the hub has gone") from None
            finally:
                if self._peers:
                    sock.setblocking(False)
            return
        for sock in list(self._peers):
            self._forward(sock, packet)

    def _forward(self, sock: socket.socket, packet: bytes) -> None:
        try:
            sock.send(packet, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            self.frames_dropped += 1
        except OSError:
            self._drop(sock)

    def _drop(self, sock: socket.socket) -> None:
        if sock in self._peers:
            self._peers.remove(sock)
        sock.close()

    def _accept(self) -> None:
        assert self._server is not None
        while True:
            try:
                sock, _ = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            sock.setblocking(False)
            self._peers.append(sock)

    def _read(self, sock: socket.socket) -> None:
        """Every packet waiting on ``sock``, in order (one select serves them all)."""
        while True:
            try:
                packet = sock.recv(128)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                packet = b""
            if not packet:
                self._drop(sock)
                return
            msg = decode_unix_frame(packet, self._path)
            if msg is None:
                continue
            if self._listen:  # the hub forwards every peer's frame to the other peers
                for other in list(self._peers):
                    if other is not sock:
                        self._forward(other, packet)
            self._pending.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._pending:
            return self._pending.pop(0), False
        socks: list[socket.socket] = list(self._peers)
        if self._server is not None:
            socks.append(self._server)
        if not socks:
            if timeout:
                time.sleep(timeout)
            return None, False
        try:
            readable, _, _ = select.select(socks, [], [], timeout)
        except (OSError, ValueError):
            return None, False
        for sock in readable:
            if sock is self._server:
                self._accept()
            else:
                self._read(sock)
        if self._pending:
            return self._pending.pop(0), False
        return None, False

    def shutdown(self) -> None:
        for sock in self._peers:
            sock.close()
        self._peers.clear()
        if self._server is not None:
            self._server.close()
            self._server = None
            if not self._address.startswith("\0"):
                with contextlib.suppress(OSError):
                    os.unlink(self._address)
        super().shutdown()
