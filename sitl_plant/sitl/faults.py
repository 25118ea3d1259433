"""Fault injection in the SITL world (``cdr-plant --fault KIND@T[:DURATION][:ARG]``).

T is physics time (s since the physics epoch, the first armed OFFBOARD instant), so a fault
hits the same point of a lockstep run every time. Kinds:

``mavlink-silence@T:D``
    the stand-in sends nothing on the companion's endpoints (onboard UDP, serial, TCP) for D s;
    it keeps receiving (setpoints, commands) and runs its failsafe as usual. The GCS link is
    untouched. In lockstep the world paces in real time while the link is silent (nothing to
    wait for), so a companion's wall-clock attitude timeout and the stand-in's sim-time
    COM_OF_LOSS_T run at the same pace; a companion on the autopilot's clock
    (``control.clock = "autopilot"``) sees the loss as the gap in time_boot_ms when the link
    is back, and sends nothing meanwhile (the drives' watchdog stops the wheels).
``drive-watchdog@T:SIDE``
    that drive disarms with WATCHDOG_TIMER_EXPIRED, as if its watchdog had run out.
``drive-error@T:SIDE:CODE``
    that drive disarms with the axis error CODE (int, 0x hex, or an ``AxisError`` name such as
    DRV_FAULT). Both latch until a Clear_Errors arrives.
``drive-silent@T:D:SIDE``
    that drive sends no CAN frame (heartbeat, encoder, replies) for D s; it keeps receiving
    and obeying commands (its watchdog keeps being fed).

SIDE is ``left`` or ``right``. :class:`FaultInjector` also records what the plant saw around
each fault (``report()``, printed in ``PLANT_SUMMARY`` under ``faults``): when both wheel
commands were 0, when the stand-in's failsafe engaged, and the physics time of every
setpoint that arrived while the link was silent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from can_paddles.protocol import AxisError

KINDS = ("mavlink-silence", "drive-watchdog", "drive-error", "drive-silent")
SIDES = ("left", "right")
#: Bit of each kind in the truth log's ``faults`` column.
FAULT_BITS = {k: 1 << i for i, k in enumerate(KINDS)}


class FaultSpecError(ValueError):
    """A --fault text that is not one of the forms above."""


@dataclass(frozen=True)
class FaultSpec:
    """One fault: kind, start (physics s), duration (s, 0 = latched / instantaneous), side, code."""

    kind: str
    t_s: float
    duration_s: float = 0.0
    side: str | None = None
    code: int = 0

    def __str__(self) -> str:
        if self.kind == "mavlink-silence":
            return f"{self.kind}@{self.t_s:g}:{self.duration_s:g}"
        if self.kind == "drive-watchdog":
            return f"{self.kind}@{self.t_s:g}:{self.side}"
        if self.kind == "drive-error":
            return f"{self.kind}@{self.t_s:g}:{self.side}:{self.code:#x}"
        return f"{self.kind}@{self.t_s:g}:{self.duration_s:g}:{self.side}"


def _float(text: str, what: str, whole: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise FaultSpecError(f"{whole!r}: {what} {text!r} is not a number") from None
    if not math.isfinite(v) or v < 0:
        raise FaultSpecError(f"{whole!r}: {what} must be finite and >= 0")
    return v


def _side(text: str, whole: str) -> str:
    if text not in SIDES:
        raise FaultSpecError(f"{whole!r}: side {text!r}; use left or right")
    return text


def _code(text: str, whole: str) -> int:
    try:
        code = int(text, 0)
    except ValueError:
        try:
            code = int(AxisError[text.upper()])
        except KeyError:
            raise FaultSpecError(
                f"{whole!r}: error code {text!r} is neither a number nor an AxisError name"
            ) from None
    if code <= 0 or code >= 1 << 32:
        raise FaultSpecError(f"{whole!r}: error code must be a non-zero 32-bit value")
    return code


def parse_fault(text: str) -> FaultSpec:
    """``KIND@T[:DURATION][:ARG]`` → :class:`FaultSpec` (pure; see the module docstring)."""
    kind, at, rest = text.partition("@")
    if not at or kind not in KINDS:
        raise FaultSpecError(f"{text!r}: expected KIND@T..., KIND one of {', '.join(KINDS)}")
    parts = rest.split(":")
    t = _float(parts[0], "time", text)
    args = parts[1:]
    want = {"mavlink-silence": 1, "drive-watchdog": 1, "drive-error": 2, "drive-silent": 2}[kind]
    if len(args) != want:
        form = {
            "mavlink-silence": "T:DURATION",
            "drive-watchdog": "T:SIDE",
            "drive-error": "T:SIDE:CODE",
            "drive-silent": "T:DURATION:SIDE",
        }[kind]
        raise FaultSpecError(f"{text!r}: {kind} takes {kind}@{form}")
    if kind == "mavlink-silence":
        return FaultSpec(kind, t, _float(args[0], "duration", text))
    if kind == "drive-watchdog":
        return FaultSpec(kind, t, side=_side(args[0], text), code=int(AxisError.WATCHDOG_TIMER_EXPIRED))
    if kind == "drive-error":
        return FaultSpec(kind, t, side=_side(args[0], text), code=_code(args[1], text))
    return FaultSpec(kind, t, _float(args[0], "duration", text), side=_side(args[1], text))


class SilenceableBus:
    """A python-can bus wrapper that drops the frames sent by silenced CANSimple nodes."""

    def __init__(self, bus) -> None:
        self._bus = bus
        self.silent_nodes: set[int] = set()
        self.dropped: dict[int, int] = {}

    def send(self, msg, timeout=None) -> None:
        node = msg.arbitration_id >> 5
        if node in self.silent_nodes:
            self.dropped[node] = self.dropped.get(node, 0) + 1
            return
        self._bus.send(msg) if timeout is None else self._bus.send(msg, timeout)

    def recv(self, timeout=None):
        return self._bus.recv(timeout=timeout)

    def __getattr__(self, name: str):
        return getattr(self._bus, name)


@dataclass
class _Active:
    spec: FaultSpec
    started_s: float | None = None
    ended_s: float | None = None
    wheels_zero_at_s: float | None = None
    failsafe_at_s: float | None = None
    setpoints_during: int = 0
    setpoint_times_s: list[float] | None = None

    def report(self) -> dict[str, Any]:
        return {
            "fault": str(self.spec),
            "kind": self.spec.kind,
            "side": self.spec.side,
            "t_s": self.spec.t_s,
            "duration_s": self.spec.duration_s,
            "started_s": self.started_s,
            "ended_s": self.ended_s,
            "wheels_zero_at_s": self.wheels_zero_at_s,
            "failsafe_at_s": self.failsafe_at_s,
            "setpoints_during": self.setpoints_during,
            "setpoint_times_s": (self.setpoint_times_s or [])[:200],
        }


class FaultInjector:
    """Applies the faults at their physics times and records what the plant saw (see module)."""

    def __init__(
        self, specs, standin=None, drives=None, companion_endpoints=("onboard", "serial", "tcp")
    ) -> None:
        self.specs: tuple[FaultSpec, ...] = tuple(specs)
        self.standin = standin
        self.drives = drives
        self._faults = [_Active(s) for s in self.specs]
        self._muted = tuple(n for n in companion_endpoints if standin is not None and n in standin.endpoints)
        self._silences = 0
        self._bus: SilenceableBus | None = None
        needs_drives = any(s.kind.startswith("drive") for s in self.specs)
        if needs_drives and drives is None:
            raise ValueError("drive faults need the emulated drives")
        if any(s.kind == "mavlink-silence" for s in self.specs) and not self._muted:
            raise ValueError("mavlink-silence needs the stand-in with a companion endpoint")
        if any(s.kind == "drive-silent" for s in self.specs):
            self._bus = SilenceableBus(drives.bus)
            drives.bus = self._bus
        self._last_setpoints = standin.setpoints_received if standin is not None else 0

    @property
    def silenced(self) -> bool:
        """The companion's MAVLink endpoints are muted now."""
        return self._silences > 0

    @property
    def muted_endpoints(self) -> tuple[str, ...]:
        return self._muted if self._silences else ()

    @property
    def active_mask(self) -> int:
        m = 0
        for f in self._faults:
            if f.started_s is not None and f.ended_s is None:
                m |= FAULT_BITS[f.spec.kind]
        return m

    def update(self, physics_t_s: float, running: bool) -> None:
        """Start and end faults due at ``physics_t_s`` (nothing before the physics epoch)."""
        if not running:
            return
        for f in self._faults:
            s = f.spec
            if f.started_s is None and physics_t_s >= s.t_s - 1e-9:
                f.started_s = physics_t_s
                self._start(s)
                if s.kind in ("drive-watchdog", "drive-error"):
                    f.ended_s = physics_t_s  # latched in the drive; the fault itself is instantaneous
            elif (
                f.started_s is not None
                and f.ended_s is None
                and s.duration_s > 0
                and physics_t_s >= s.t_s + s.duration_s - 1e-9
            ):
                f.ended_s = physics_t_s
                self._end(s)

    def _node(self, side: str) -> int:
        return self.drives.drive(side).node_id

    def _start(self, s: FaultSpec) -> None:
        if s.kind == "mavlink-silence":
            self._silences += 1
            for name in self._muted:
                self.standin.endpoints[name].connection.tx_muted = True
        elif s.kind in ("drive-watchdog", "drive-error"):
            # The emulated axis' own disarm path (the same one its watchdog and Estop take).
            self.drives.drive(s.side)._disarm(AxisError(s.code))
        elif s.kind == "drive-silent":
            assert self._bus is not None and s.side is not None  # parse_fault names the side
            self._bus.silent_nodes.add(self._node(s.side))

    def _end(self, s: FaultSpec) -> None:
        if s.kind == "mavlink-silence":
            self._silences -= 1
            if self._silences == 0:
                for name in self._muted:
                    self.standin.endpoints[name].connection.tx_muted = False
        elif s.kind == "drive-silent":
            assert self._bus is not None and s.side is not None
            self._bus.silent_nodes.discard(self._node(s.side))

    def observe(self, physics_t_s: float, request) -> None:
        """After each I/O instant: note wheel stops, failsafes and setpoints during silences."""
        n_sp = self.standin.setpoints_received if self.standin is not None else 0
        new_sp = n_sp - self._last_setpoints
        self._last_setpoints = n_sp
        wheels_zero = self.drives is not None and all(
            v == 0.0 for v in self.drives.velocity_setpoints_rev_s()
        )
        for f in self._faults:
            if f.started_s is None:
                continue
            if f.wheels_zero_at_s is None and wheels_zero:
                f.wheels_zero_at_s = physics_t_s
            if f.failsafe_at_s is None and request is not None and request.failsafe_active:
                f.failsafe_at_s = physics_t_s
            if f.spec.kind == "mavlink-silence" and f.ended_s is None and new_sp > 0:
                f.setpoints_during += new_sp
                if f.setpoint_times_s is None:
                    f.setpoint_times_s = []
                f.setpoint_times_s.append(physics_t_s)

    def report(self) -> dict[str, Any]:
        out: dict[str, Any] = {"faults": [f.report() for f in self._faults]}
        if self.standin is not None:
            out["muted_messages"] = {
                n: self.standin.endpoints[n].connection.tx_muted_messages for n in self._muted
            }
        if self._bus is not None:
            out["can_frames_dropped_by_node"] = dict(self._bus.dropped)
        return out
