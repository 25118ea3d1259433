"""The stand-in's parameters and PX4's MAVLink parameter encoding.

Names, types, defaults and ranges come from PX4's own metadata per version
(:mod:`sitl_plant.px4.param_table`, generated from the SITL bundle). PX4 sends INT32
parameters "bytewise": the int's four bytes reinterpreted as the float ``param_value``
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE). PARAM_SET does not enforce min/max on PX4
(``parameters.cpp`` stores what it is given); the stand-in does the same, but refuses a
non-finite value.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from .param_table import PARAM_TABLE

ParamValue = int | float

COM_OF_LOSS_T = "COM_OF_LOSS_T"  # s, offboard setpoint loss timeout
COM_OBL_RC_ACT = "COM_OBL_RC_ACT"  # failsafe action on offboard loss (>= 1.14; with RC on 1.13)
COM_OBL_ACT = "COM_OBL_ACT"  # failsafe action on offboard loss without RC (1.13 only)
COM_DISARM_PRFLT = "COM_DISARM_PRFLT"  # s, auto-disarm if no takeoff after arming (< 0 off)

_TYPES = {"REAL32": mavlink.MAV_PARAM_TYPE_REAL32, "INT32": mavlink.MAV_PARAM_TYPE_INT32}


@dataclass(frozen=True)
class ParamSpec:
    """One PX4 parameter: MAV_PARAM_TYPE, default, declared bounds (inf when PX4 has none)."""

    name: str
    param_type: int  # MAV_PARAM_TYPE_REAL32 or MAV_PARAM_TYPE_INT32
    default: ParamValue
    minimum: float
    maximum: float


def table_version(version: tuple[int, int, int]) -> tuple[int, int, int]:
    """The table entry used for ``version``: the same version, else the newest one not newer."""
    known = sorted(PARAM_TABLE)
    older = [v for v in known if v <= tuple(version)]
    return older[-1] if older else known[0]


def default_specs(version: tuple[int, int, int]) -> tuple[ParamSpec, ...]:
    """The parameters served when emulating ``version``, with PX4's defaults for it."""
    return tuple(
        ParamSpec(
            name,
            _TYPES[kind],
            default,
            -math.inf if lo is None else lo,
            math.inf if hi is None else hi,
        )
        for name, kind, default, lo, hi in PARAM_TABLE[table_version(version)]
    )


def encode_param_value(value: ParamValue, param_type: int) -> float:
    """Value -> PARAM_VALUE.param_value float (bytewise for INT32)."""
    if param_type == mavlink.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode_param_value(raw: float, param_type: int) -> ParamValue:
    """PARAM_SET.param_value -> value (bytewise for INT32)."""
    if param_type == mavlink.MAV_PARAM_TYPE_INT32:
        return int(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


def param_id_text(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", errors="replace")
    return param_id.split("\x00", 1)[0]


class ParamStore:
    """Named parameters with types; values as PX4 would hold them."""

    def __init__(
        self, specs: tuple[ParamSpec, ...], overrides: Mapping[str, ParamValue] | None = None
    ) -> None:
        self._specs = {s.name: s for s in specs}
        self._order = [s.name for s in specs]
        self._values: dict[str, ParamValue] = {s.name: s.default for s in specs}
        self.version = 0
        """Advanced by every value taken by :meth:`set` (for caches of derived settings)."""
        for name, value in (overrides or {}).items():
            if not self.set(name, value):
                raise ValueError(f"parameter {name}={value!r}: not served for this version or not finite")

    def __len__(self) -> int:
        return len(self._order)

    def names(self) -> list[str]:
        return list(self._order)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def spec(self, name: str) -> ParamSpec | None:
        return self._specs.get(name)

    def has(self, name: str) -> bool:
        return name in self._specs

    def get(self, name: str) -> ParamValue:
        return self._values[name]

    def get_float(self, name: str, fallback: float = math.nan) -> float:
        """Value as float, ``fallback`` when this version has no such parameter."""
        return float(self._values[name]) if name in self._values else fallback

    def set(self, name: str, value: ParamValue) -> bool:
        """Set if known and finite (PX4 does not enforce min/max); returns whether it was taken."""
        spec = self._specs.get(name)
        if spec is None or not math.isfinite(float(value)):
            return False
        self._values[name] = int(value) if spec.param_type == mavlink.MAV_PARAM_TYPE_INT32 else float(value)
        self.version += 1
        return True
