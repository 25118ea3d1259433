"""Parameters over MAVLink: read one (PARAM_REQUEST_READ) and set one with read-back (PARAM_SET).

PX4 carries INT32 parameters "bytewise" (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): the
int's four bytes are the float ``param_value``; REAL32 values are the float itself. PX4 answers
every PARAM_SET with the PARAM_VALUE it now holds (and does not enforce min/max), and does not
answer a read of an unknown name: the client retries, then reports the parameter missing.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge.autopilot import AutopilotLink
from mavlink_bridge.connection import MavMessage

ParamValue = int | float

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


class ParamError(RuntimeError):
    """A parameter could not be read or set; the message names it and says why."""


@dataclass(frozen=True, slots=True)
class Param:
    """One parameter as the autopilot reported it."""

    name: str
    value: ParamValue
    param_type: int  # MAV_PARAM_TYPE_*


def encode_value(value: ParamValue, param_type: int) -> float:
    """Value → the float on the wire (INT32 bytewise)."""
    if param_type == INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode_value(raw: float, param_type: int) -> ParamValue:
    """The float on the wire → the value (INT32 bytewise)."""
    if param_type == INT32:
        return int(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


def param_name(param_id: str | bytes) -> str:
    """PARAM_VALUE.param_id (16 chars, NUL-padded unless 16 long) → the name."""
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", errors="replace")
    return param_id.split("\x00", 1)[0]


def same_value(a: ParamValue, b: ParamValue, param_type: int) -> bool:
    """Equal as the autopilot stores them (INT32 exactly, REAL32 to float32 precision)."""
    if param_type == INT32:
        return int(a) == int(b)
    fa = struct.unpack("<f", struct.pack("<f", float(a)))[0]
    fb = struct.unpack("<f", struct.pack("<f", float(b)))[0]
    return bool(fa == fb or (math.isnan(fa) and math.isnan(fb)))


class ParamClient:
    """Read and set parameters of the autopilot on ``link`` (its target sysid/compid).

    A name the autopilot did not answer after ``attempts`` reads (``timeout_s`` each, on the
    link's :meth:`~mavlink_bridge.autopilot.AutopilotLink.command_time`: the wall clock, or the
    autopilot's time in lockstep, so that a loaded machine does not make a parameter look
    absent) is remembered as absent for this client's life, and read again as None without
    asking: PX4's parameters are compiled in, none appears while it runs, and each read of one
    it lacks costs ``attempts × timeout_s`` (1.5 s; PX4 SITL has no MAV_x_CONFIG, for one)."""

    def __init__(self, link: AutopilotLink, timeout_s: float = 0.5, attempts: int = 3) -> None:
        self.link = link
        self.timeout_s = timeout_s
        self.attempts = attempts
        self.cache: dict[str, Param] = {}
        self.absent: set[str] = set()

    def _await_value(self, name: str) -> Param | None:
        """Service the link until a PARAM_VALUE for ``name`` arrives or ``timeout_s`` passes on
        the link's command clock (:meth:`AutopilotLink.wait_for`)."""

        def value_of(msg: MavMessage) -> Param | None:
            if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_PARAM_VALUE and param_name(msg.param_id) == name:
                return Param(name, decode_value(msg.param_value, msg.param_type), msg.param_type)
            return None

        found = self.link.wait_for(value_of, self.timeout_s)
        if found is not None:
            self.cache[name] = found
        return found

    def read(self, name: str) -> Param | None:
        """The parameter, or None when the autopilot does not answer (no such parameter)."""
        if name in self.absent:
            return None
        t = self.link.target
        for _ in range(self.attempts):
            self.link.connection.send(
                self.link.connection.mav.param_request_read_encode(t.sysid, t.compid, name.encode(), -1)
            )
            p = self._await_value(name)
            if p is not None:
                return p
        self.absent.add(name)
        return None

    def set(self, name: str, value: ParamValue) -> Param:
        """PARAM_SET ``name`` (type as the autopilot reports it) and check the read-back."""
        current = self.cache.get(name) or self.read(name)
        if current is None:
            raise ParamError(f"{name}: no such parameter on the autopilot (no answer to a read)")
        t = self.link.target
        for _ in range(self.attempts):
            self.link.connection.send(
                self.link.connection.mav.param_set_encode(
                    t.sysid,
                    t.compid,
                    name.encode(),
                    encode_value(value, current.param_type),
                    current.param_type,
                )
            )
            p = self._await_value(name)
            if p is not None:
                if not same_value(p.value, value, current.param_type):
                    raise ParamError(f"{name}: set {value}, autopilot reports {p.value}")
                return p
        raise ParamError(f"{name}: no PARAM_VALUE after {self.attempts} PARAM_SETs")
