"""Child processes and ports for the SITL rig: free loopback ports, console commands, tagged lines."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

#: Each console script and the module it runs (``python -m`` when the script is not installed).
CONSOLE_MODULES = {"cdr-plant": "sitl_plant.sitl.plant_cli", "cdr-companion": "companion.process.cli"}


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
