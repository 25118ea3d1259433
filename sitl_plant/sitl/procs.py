"""Child processes and ports for the SITL rig: free loopback ports, console commands, tagged lines."""

from __future__ import annotations

import atexit
import collections
import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

#: Each console script and the module it runs (``python -m`` when the script is not installed).
CONSOLE_MODULES = {"cdr-plant": "sitl_plant.sitl.plant_cli", "cdr-companion": "companion.process.cli"}


#: The ports :class:`PortPicker` hands out: below the kernel's ephemeral ports (Linux's default
#: 32768-60999; IANA's and macOS's 49152-65535), from which every bind to port 0 takes one, and
#: above PX4 SITL's fixed ports (4560+, 8888, 14540+, 14550, 14580+, 18570+).
PORT_BAND = (20000, 32768)

#: Linux's ephemeral port range (``ip_local_port_range``); IANA's where it cannot be read
EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")

#: How long (s) a picker keeps a port it handed out reserved: the child it is for binds it
#: within seconds, also on a loaded machine
RESERVE_S = 60.0


def ephemeral_ports(path: Path = EPHEMERAL_RANGE_FILE) -> range:
    """The ports the kernel binds a socket to when it asks for port 0."""
    try:
        lo, hi = (int(v) for v in path.read_text().split())
    except (OSError, ValueError):
        lo, hi = 49152, 65535
    return range(lo, hi + 1)


class PortPicker:
    """Loopback UDP ports for a child process to bind. Another process's bind to port 0 never
    takes one meanwhile (they lie outside the ephemeral range, :data:`PORT_BAND`), and no
    other picker on the machine hands out the same one while this one keeps it reserved
    (:data:`RESERVE_S`; an abstract Unix socket per port where the platform has them). A port
    in use, by anyone, is never handed out."""

    def __init__(self, rng: random.Random | None = None, band: tuple[int, int] = PORT_BAND) -> None:
        ephemeral = ephemeral_ports()
        ports = [p for p in range(*band) if p not in ephemeral]
        self._ports = ports or list(range(*band))
        self._rng = rng or random.Random()
        self._held: collections.deque[tuple[float, socket.socket | None]] = collections.deque()

    def __enter__(self) -> PortPicker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Give up every reservation."""
        self._release(None)

    def _release(self, older_than_s: float | None) -> None:
        """Give up the reservations older than ``older_than_s`` (all with None)."""
        now = time.monotonic()
        while self._held and (older_than_s is None or now - self._held[0][0] >= older_than_s):
            claim = self._held.popleft()[1]
            if claim is not None:
                claim.close()

    def udp_port(self) -> int:
        """A UDP port on 127.0.0.1, free now and reserved for :data:`RESERVE_S`."""
        self._release(RESERVE_S)
        now = time.monotonic()
        for _ in range(1000):
            port = self._rng.choice(self._ports)
            claimed, claim = self._claim(port)
            if not claimed:
                continue
            try:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
                    probe.bind(("127.0.0.1", port))
            except OSError:
                if claim is not None:
                    claim.close()
                continue
            self._held.append((now, claim))
            return port
        raise OSError(f"no free UDP port on 127.0.0.1 in {self._ports[0]}-{self._ports[-1]}")

    @staticmethod
    def _claim(port: int) -> tuple[bool, socket.socket | None]:
        """(claimed, the claim to hold) for ``port`` among pickers: an abstract Unix socket
        named after it on Linux, which the kernel lets one process bind and frees when it
        closes; elsewhere no claim (claimed)."""
        if not sys.platform.startswith("linux"):
            return True, None
        claim = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            claim.bind(f"\0cdr-udp-port-{port}")
        except OSError:
            claim.close()
            return False, None
        return True, claim


_PICKER = PortPicker()
atexit.register(_PICKER.close)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 for a child process to bind (:class:`PortPicker`)."""
    return _PICKER.udp_port()


#: ``--can`` of the SITL demos: the cross-process CAN between the emulated drives and the companion
CAN_TRANSPORTS = ("hub", "remote")


def can_host_args(transport: str, prefix: str) -> list[str]:
    """The options that make ``cdr-plant`` or the PX4 simulator host the drives' bus: a
    Unix-socket hub under an abstract name no other run uses (``hub``) or a python-can-remote
    server on an ephemeral loopback port (``remote``)."""
    if transport == "remote":
        return ["--can-server", "127.0.0.1:0"]
    return ["--can-hub", f"@{prefix}-{os.getpid()}-{time.monotonic_ns()}"]


def companion_can_bus(ready: dict[str, Any]) -> str:
    """The companion's ``--can`` for the bus a host's READY line names (``can_bus``, or the
    python-can-remote server's ``can_url``)."""
    return str(ready["can_bus"]) if "can_bus" in ready else f"remote:{ready['can_url']}"


def console_command(name: str) -> list[str]:
    """argv that runs console script ``name`` with this interpreter's environment.

    With ``CDR_PROFILE_DIR`` set, the plant and the companion run under cProfile and write
    ``NAME-N.prof`` there when they exit: on the wall clock by default, on each process's CPU
    time from the mission's start with ``CDR_PROFILE_CLOCK=cpu`` (``sitl_plant.sitl.cpuprofile``).
    A measuring aid: cProfile slows every call."""
    prof_dir = os.environ.get("CDR_PROFILE_DIR")
    if prof_dir and name in CONSOLE_MODULES:
        Path(prof_dir).mkdir(parents=True, exist_ok=True)  # the profile is written at exit
        out = str(Path(prof_dir) / f"{name}-{time.monotonic_ns()}.prof")
        if os.environ.get("CDR_PROFILE_CLOCK") == "cpu":
            return [sys.executable, "-m", "sitl_plant.sitl.cpuprofile", out, CONSOLE_MODULES[name]]
        return [sys.executable, "-m", "cProfile", "-o", out, "-m", CONSOLE_MODULES[name]]
    exe = Path(sys.executable).with_name(name)
    return [str(exe)] if exe.exists() else [sys.executable, "-m", CONSOLE_MODULES[name]]


def read_tagged(path: Path, tag: str) -> dict[str, Any] | None:
    """The JSON after the first line of ``path`` starting with ``tag``, or None."""
    if not path.exists():
        return None
    for line in path.read_text().splitlines():
        if line.startswith(tag + " "):
            value: dict[str, Any] = json.loads(line[len(tag) + 1 :])
            return value
    return None


def terminate(p: subprocess.Popen[bytes], timeout_s: float = 10.0) -> int:
    """SIGTERM, wait up to ``timeout_s``, then SIGKILL; the exit code."""
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            return p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            return p.wait()
    return p.returncode


def physics_time(truth_csv: Path) -> float:
    """Physics time of the last complete row of a truth log being written, s (-1 if none yet)."""
    try:
        with open(truth_csv, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4000))
            lines = f.read().decode(errors="replace").splitlines()
        return float(lines[-2].split(",", 1)[0]) if len(lines) >= 3 else -1.0
    except (OSError, ValueError, IndexError):
        return -1.0
