"""Telemetry stream schedule: which message is due at a simulated time."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

M = mavlink

# PX4's MAVLINK_MODE_ONBOARD defaults (mavlink_main.cpp) for the messages the
# stand-in produces; ACTUATOR_OUTPUT_STATUS is not in PX4's list (off by default
# there) and is streamed here at the SERVO_OUTPUT_RAW rate so that what was
# applied is visible.
ONBOARD_DEFAULT_RATES_HZ: Mapping[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_TIMESYNC: 10.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
    M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 10.0,
}

STREAMABLE_IDS = frozenset(ONBOARD_DEFAULT_RATES_HZ)
MAX_RATE_HZ = 1000.0


@dataclass
class _Stream:
    interval_s: float  # math.inf = disabled
    next_due_s: float = 0.0


class StreamSchedule:
    """Per-message intervals on the simulated clock; no bursts after a stall."""

    def __init__(
        self,
        rates_hz: Mapping[int, float] = ONBOARD_DEFAULT_RATES_HZ,
        max_rates_hz: Mapping[int, float] | None = None,
    ) -> None:
        self._defaults = dict(rates_hz)
        self._streams = {m: _Stream(self._interval(r)) for m, r in rates_hz.items()}
        self._min_interval = {m: 1.0 / r for m, r in (max_rates_hz or {}).items() if r > 0}

    @staticmethod
    def _interval(rate_hz: float) -> float:
        return math.inf if rate_hz <= 0 else 1.0 / min(rate_hz, MAX_RATE_HZ)

    def interval_s(self, msg_id: int) -> float:
        return self._streams[msg_id].interval_s

    def set_interval_us(self, msg_id: int, interval_us: float, t_s: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else microseconds."""
        if msg_id not in self._streams or not math.isfinite(interval_us):
            return False
        if interval_us == -1:
            interval = math.inf
        elif interval_us == 0:
            interval = self._interval(self._defaults[msg_id])
        elif interval_us > 0:
            # PX4 accepts any interval; a stream sent on a topic update (ATTITUDE) cannot go
            # faster than that topic (streams/ATTITUDE.hpp): the estimator's rate bounds it.
            interval = max(interval_us * 1e-6, 1.0 / MAX_RATE_HZ, self._min_interval.get(msg_id, 0.0))
        else:
            return False
        stream = self._streams[msg_id]
        stream.interval_s = interval
        stream.next_due_s = t_s
        return True

    def due(self, t_s: float) -> list[int]:
        """Messages due at ``t_s``; each is rescheduled one interval later."""
        out = []
        eps = 1e-9
        not_before = t_s + eps
        for msg_id, s in self._streams.items():
            # Not yet due, or disabled (intervals are > 0: math.isinf is == inf here).
            if not_before < s.next_due_s or s.interval_s == math.inf:
                continue
            out.append(msg_id)
            s.next_due_s += s.interval_s
            if s.next_due_s + eps < t_s:  # fell behind by more than one interval
                s.next_due_s = t_s + s.interval_s
        return out

    def send_now(self, msg_id: int, t_s: float) -> None:
        """Restart a stream's period at ``t_s`` (used after an out-of-band send)."""
        if msg_id in self._streams and not math.isinf(self._streams[msg_id].interval_s):
            self._streams[msg_id].next_due_s = t_s + self._streams[msg_id].interval_s

    def restart(self, t_s: float) -> None:
        """Make every enabled stream due at ``t_s`` (phase-aligns them to ``t_s``)."""
        for s in self._streams.values():
            if not math.isinf(s.interval_s):
                s.next_due_s = t_s
