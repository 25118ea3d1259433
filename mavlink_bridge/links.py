"""Link strings and byte transports (UDP, TCP, serial, file descriptor).

Link strings follow MAVSDK's forms::

    udpin://127.0.0.1:14540      listen on a UDP port, reply to the last accepted peer
    udpout://127.0.0.1:14580     send to a UDP port (local port ephemeral)
    tcpout://127.0.0.1:5760      TCP client
    tcpin://127.0.0.1:5760       TCP server (accepts any number of clients)
    serial:///dev/ttyUSB0:921600 serial device at a baud rate in bit/s

Every transport is non-blocking: ``read()`` returns the chunks that are already
waiting (one chunk per UDP datagram) and ``write()`` never blocks (bytes that do
not fit are dropped and counted in ``write_errors``). Server sockets bind to
127.0.0.1 unless another address is given explicitly.
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import os
import socket
from dataclasses import dataclass
from typing import Literal, Protocol

LinkScheme = Literal["udpin", "udpout", "tcpin", "tcpout", "serial"]

DEFAULT_BIND_HOST = "127.0.0.1"
_READ_CHUNK_BYTES = 65536


def is_loopback_host(host: str) -> bool:
    """True for ``localhost`` and loopback IP addresses (127.0.0.0/8, ::1) (pure)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class LinkStringError(ValueError):
    """A link string that is not one of the supported forms."""


@dataclass(frozen=True)
class LinkSpec:
    """A parsed link string. ``port`` for UDP/TCP, ``device`` + ``baud_bps`` for serial."""

    scheme: LinkScheme
    host: str = DEFAULT_BIND_HOST
    port: int = 0
    device: str = ""
    baud_bps: int = 0

    @property
    def is_serial(self) -> bool:
        return self.scheme == "serial"

    def __str__(self) -> str:
        if self.is_serial:
            return f"serial://{self.device}:{self.baud_bps}"
        return f"{self.scheme}://{self.host}:{self.port}"


def parse_link(text: str) -> LinkSpec:
    """Parse a MAVSDK-style link string into a :class:`LinkSpec` (pure)."""
    if "://" not in text:
        raise LinkStringError(f"link string needs a scheme (udpin://, serial://, ...): {text!r}")
    scheme, rest = text.split("://", 1)
    scheme = scheme.lower()
    if scheme == "serial":
        device, sep, baud = rest.rpartition(":")
        if not sep or not device or not baud.isdigit() or int(baud) <= 0:
            raise LinkStringError(f"serial link needs serial:///dev/ttyX:BAUD, got {text!r}")
        return LinkSpec(scheme="serial", host="", device=device, baud_bps=int(baud))
    net_schemes: dict[str, LinkScheme] = {
        "udpin": "udpin",
        "udpout": "udpout",
        "tcpin": "tcpin",
        "tcpout": "tcpout",
    }
    net_scheme = net_schemes.get(scheme)
    if net_scheme is None:
        raise LinkStringError(f"unknown link scheme {scheme!r} in {text!r}")
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise LinkStringError(f"{scheme} link needs host:port, got {text!r}")
    if not host:
        if scheme in ("udpout", "tcpout"):
            raise LinkStringError(f"{scheme} link needs a destination host: {text!r}")
        host = DEFAULT_BIND_HOST
    return LinkSpec(scheme=net_scheme, host=host, port=int(port))


class Transport(Protocol):
    """Non-blocking byte transport."""

    is_datagram: bool
    write_errors: int

    def read(self) -> list[bytes]:
        """Chunks received since the last call (one per datagram for UDP); never blocks."""

    def write(self, data: bytes) -> None:
        """Send bytes; never blocks, never raises on a peer that is not there."""

    def fileno_list(self) -> list[int]:
        """File descriptors to wait on for readability (select)."""

    def close(self) -> None: ...


UDP_RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024
"""Receive buffer a UDP link asks for, bytes: several seconds of every stream at 250 Hz."""


class UdpTransport:
    """UDP socket bound to ``bind``; sends to ``remote``, then to the partner once one is heard.

    This is how PX4's UDP MAVLink instances behave: a configured remote port,
    replaced by the address of the partner once one is heard.

    Who counts as the partner: :meth:`read` (raw bytes, no MAVLink knowledge) follows
    whoever sent last. :class:`~mavlink_bridge.connection.MavConnection` uses
    :meth:`read_datagrams` instead, which never moves ``remote`` by itself, and calls
    :meth:`accept_peer` only for a datagram that carried at least one message its filters
    accepted (right source sysid/compid, valid signature when required). So a flood of
    foreign, forged or garbage datagrams cannot hijack the reply address.
    """

    is_datagram = True

    def __init__(
        self, bind: tuple[str, int], remote: tuple[str, int] | None = None, follow_sender: bool = True
    ) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # No SO_REUSEADDR (pymavlink's mavutil sets it): on Linux it lets two UDP sockets hold one
        # port, the last bound taking the unicast datagrams, and bind(port 0) then hands out
        # ports other such sockets hold. The socket owns its port; a port in use is refused
        # (EADDRINUSE) instead of silently taking another link's traffic.
        # The kernel's default receive buffer (212,992 bytes on Linux) holds about half a
        # second of an autopilot's streams; a process kept from its core that long loses
        # datagrams. Ask for UDP_RECEIVE_BUFFER_BYTES (the kernel caps it at rmem_max).
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)
        self._sock.bind(bind)
        self._sock.setblocking(False)
        self.remote: tuple[str, int] | None = remote
        self._follow_sender = follow_sender
        self.write_errors = 0

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self._sock.getsockname()
        return (str(host), int(port))

    def read(self) -> list[bytes]:
        chunks: list[bytes] = []
        for data, addr in self.read_datagrams():
            self.accept_peer(addr)
            chunks.append(data)
        return chunks

    def read_datagrams(self) -> list[tuple[bytes, tuple[str, int]]]:
        """Datagrams waiting, with their source address; ``remote`` is left unchanged."""
        out: list[tuple[bytes, tuple[str, int]]] = []
        errors = 0
        while True:
            try:
                data, addr = self._sock.recvfrom(_READ_CHUNK_BYTES)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # ICMP port unreachable from an earlier send: consumed, go on
                errors += 1
                if errors > 8:
                    return out
                continue
            out.append((data, addr))

    def accept_peer(self, addr: tuple[str, int]) -> None:
        """Reply to ``addr`` from now on (when following the sender)."""
        if self._follow_sender:
            self.remote = addr

    def write(self, data: bytes) -> None:
        if self.remote is None:
            return
        try:
            self._sock.sendto(data, self.remote)
        except OSError:
            self.write_errors += 1

    def fileno_list(self) -> list[int]:
        return [self._sock.fileno()]

    def close(self) -> None:
        self._sock.close()


class TcpClientTransport:
    """TCP client; connects lazily and reconnects after the peer closes."""

    is_datagram = False

    def __init__(self, remote: tuple[str, int]) -> None:
        self.remote = remote
        self.write_errors = 0
        self._sock: socket.socket | None = None
        self._connect()

    def _connect(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        err = sock.connect_ex(self.remote)
        if err not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
            sock.close()
            return
        self._sock = sock

    def read(self) -> list[bytes]:
        if self._sock is None:
            self._connect()
            return []
        chunks: list[bytes] = []
        while True:
            try:
                data = self._sock.recv(_READ_CHUNK_BYTES)
            except (BlockingIOError, InterruptedError):
                return chunks
            except OSError:
                self._drop()
                return chunks
            if not data:
                self._drop()
                return chunks
            chunks.append(data)

    def write(self, data: bytes) -> None:
        if self._sock is None:
            self.write_errors += 1
            return
        try:
            sent = self._sock.send(data)
            if sent != len(data):
                self.write_errors += 1
        except (BlockingIOError, InterruptedError):
            self.write_errors += 1
        except OSError:
            self.write_errors += 1
            self._drop()

    def _drop(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None

    def fileno_list(self) -> list[int]:
        return [] if self._sock is None else [self._sock.fileno()]

    def close(self) -> None:
        self._drop()


class TcpServerTransport:
    """TCP server: accepts clients, reads from all, writes to all."""

    is_datagram = False

    def __init__(self, bind: tuple[str, int]) -> None:
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind(bind)
        self._listener.listen(4)
        self._listener.setblocking(False)
        self._clients: list[socket.socket] = []
        self.write_errors = 0

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self._listener.getsockname()
        return (str(host), int(port))

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._clients.append(client)

    def read(self) -> list[bytes]:
        self._accept()
        chunks: list[bytes] = []
        for client in list(self._clients):
            while True:
                try:
                    data = client.recv(_READ_CHUNK_BYTES)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    data = b""
                if not data:
                    self._clients.remove(client)
                    client.close()
                    break
                chunks.append(data)
        return chunks

    def write(self, data: bytes) -> None:
        for client in list(self._clients):
            try:
                if client.send(data) != len(data):
                    self.write_errors += 1
            except (BlockingIOError, InterruptedError):
                self.write_errors += 1
            except OSError:
                self.write_errors += 1
                self._clients.remove(client)
                client.close()

    def fileno_list(self) -> list[int]:
        return [self._listener.fileno()] + [c.fileno() for c in self._clients]

    def close(self) -> None:
        for client in self._clients:
            client.close()
        self._clients.clear()
        self._listener.close()


class SerialTransport:
    """Serial device through pyserial, non-blocking (timeout 0)."""

    is_datagram = False

    def __init__(self, device: str, baud_bps: int) -> None:
        import serial  # pyserial; imported here so UDP-only users do not need it

        self._port = serial.Serial(device, baud_bps, timeout=0, write_timeout=0)
        self.write_errors = 0

    def read(self) -> list[bytes]:
        try:
            data = self._port.read(_READ_CHUNK_BYTES)
        except Exception:
            return []
        return [data] if data else []

    def write(self, data: bytes) -> None:
        try:
            written = self._port.write(data)
            if written is not None and written != len(data):
                self.write_errors += 1
        except Exception:
            self.write_errors += 1

    def fileno_list(self) -> list[int]:
        return [self._port.fileno()]

    def close(self) -> None:
        self._port.close()


class FdTransport:
    """A raw non-blocking file descriptor (the master side of a pty)."""

    is_datagram = False

    def __init__(self, fd: int) -> None:
        os.set_blocking(fd, False)
        self._fd = fd
        self.write_errors = 0

    def read(self) -> list[bytes]:
        chunks: list[bytes] = []
        while True:
            try:
                data = os.read(self._fd, _READ_CHUNK_BYTES)
            except (BlockingIOError, InterruptedError):
                return chunks
            except OSError:  # EIO when no process holds the slave end
                return chunks
            if not data:
                return chunks
            chunks.append(data)

    def write(self, data: bytes) -> None:
        try:
            if os.write(self._fd, data) != len(data):
                self.write_errors += 1
        except OSError:
            self.write_errors += 1

    def fileno_list(self) -> list[int]:
        return [self._fd]

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self._fd)


def open_transport(spec: LinkSpec) -> Transport:
    """Open the transport a :class:`LinkSpec` describes (I/O edge)."""
    if spec.scheme == "udpin":
        return UdpTransport(bind=(spec.host, spec.port), remote=None)
    if spec.scheme == "udpout":
        return UdpTransport(
            bind=(DEFAULT_BIND_HOST if spec.host.startswith("127.") else "0.0.0.0", 0),
            remote=(spec.host, spec.port),
            follow_sender=False,
        )
    if spec.scheme == "tcpout":
        return TcpClientTransport(remote=(spec.host, spec.port))
    if spec.scheme == "tcpin":
        return TcpServerTransport(bind=(spec.host, spec.port))
    return SerialTransport(spec.device, spec.baud_bps)
