"""Fakes for driving CompanionApp directly: a clock, an autopilot link that behaves like PX4, drives.

The fake autopilot follows docs/PX4 facts the state machine depends on (each named where
used): OFFBOARD accepted while disarmed (PX4 >= 1.14 ``UserModeIntention.cpp``), arming
refused TEMPORARILY_REJECTED with a STATUSTEXT while the estimator settles, the offboard-loss
failsafe after COM_OF_LOSS_T and the automatic return to OFFBOARD when setpoints flow again
(``commander/failsafe/failsafe.cpp`` ``checkModeFallback``), HEARTBEAT-confirmed commands.
Every wait advances the fake clock by one control period, so nothing depends on the machine.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

from companion.process.app import CompanionApp
from companion.process.settings import Settings, load_settings
from mavlink_bridge.autopilot import AutopilotState, CommandOutcome, StreamRequest
from mavlink_bridge.commands import CommandRequest
from mavlink_bridge.profiles import RateSetpoint, RotorSetpoint
from mavlink_bridge.px4_modes import HOLD, OFFBOARD, POSCTL, Px4Mode
from mavlink_bridge.telemetry import AttitudeSample, PositionSample

PERIOD_S = 0.004


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@dataclass
class FakeAutopilot:
    clock: FakeClock
    heartbeat: bool = True
    telemetry: bool = True
    """ATTITUDE (and position) flow; False = the downlink is silent."""
    autopilot_clock_runs: bool = True
    attitude_rate_hz: float = 250.0
    arm_refusals: int = 0
    offboard_loss_s: float = 1.0
    stream_result: int = M.MAV_RESULT_ACCEPTED
    hold_result: int = M.MAV_RESULT_ACCEPTED
    armed: bool = False
    mode: Px4Mode = HOLD
    intention: Px4Mode = HOLD
    failsafe: bool = False
    t_ap: float = 5.0
    last_setpoint_ap: float = -math.inf
    setpoints: list[tuple[float, str, Any]] = field(default_factory=list)
    """(autopilot time, "armed MODE" at send, setpoint)."""
    commands: list[tuple[float, str]] = field(default_factory=list)
    status_texts: deque[str] = field(default_factory=lambda: deque(maxlen=32))
    state: AutopilotState | None = None
    fresh_attitude: list[AttitudeSample] = field(default_factory=list)
    position: PositionSample | None = None
    autopilot_time_s: float | None = None
    last_rx_s: float | None = None
    closed: bool = False
    on_tick: Any = None
    heartbeat_period_s: float = 0.0
    """PX4's HEARTBEAT period (1 s on a MAVLink instance); 0: a fresh state at every service."""
    _next_heartbeat_s: float = -math.inf

    # --- time and telemetry ----------------------------------------------------------------
    def wait_readable(self, timeout_s: float) -> bool:
        self.clock.t += PERIOD_S
        if self.autopilot_clock_runs:
            self.t_ap += PERIOD_S
        return True

    def _px4(self) -> None:
        """PX4's offboard failsafe and its return to OFFBOARD (failsafe.cpp checkModeFallback)."""
        fresh = self.t_ap - self.last_setpoint_ap <= self.offboard_loss_s
        if self.intention == OFFBOARD and self.armed:
            if not fresh and not self.failsafe:
                self.failsafe, self.mode = True, POSCTL
            elif fresh and self.failsafe:
                self.failsafe, self.mode = False, OFFBOARD

    def service(self) -> list[Any]:
        if self.on_tick is not None:
            self.on_tick(self)
        self._px4()
        self.fresh_attitude = []
        if self.heartbeat and self.clock.t >= self._next_heartbeat_s:
            self._next_heartbeat_s = self.clock.t + self.heartbeat_period_s
            n = 1 if self.state is None else self.state.heartbeats + 1
            self.state = AutopilotState(self.armed, self.mode, 0, M.MAV_STATE_ACTIVE, n)
            self.last_rx_s = self.clock.t
        if self.telemetry:
            att = AttitudeSample(self.t_ap, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
            self.fresh_attitude = [att]
            self.position = PositionSample(self.t_ap, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
            self.autopilot_time_s = self.t_ap
        return []

    def wait_heartbeat(self, timeout_s: float = 5.0) -> bool:
        end = self.clock.t + timeout_s
        while self.clock.t < end:
            self.service()
            if self.state is not None:
                return True
            self.clock.t += 0.5
        return self.state is not None

    def request_streams(self) -> list[StreamRequest]:
        return [
            StreamRequest(M.MAVLINK_MSG_ID_ATTITUDE, 250.0, self.stream_result),
            StreamRequest(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0, self.stream_result),
        ]

    def reset_rate_measurement(self) -> None:
        pass

    def measured_rate_hz(self, msg_id: int) -> float:
        return self.attitude_rate_hz

    # --- commands ----------------------------------------------------------------------------
    keepalive_restarts: int = 0

    def restart_keepalive(self) -> None:
        self.keepalive_restarts += 1

    def send_setpoint(self, setpoint: RotorSetpoint | RateSetpoint) -> bool:
        self.setpoints.append((self.t_ap, f"{'armed' if self.armed else 'disarmed'} {self.mode}", setpoint))
        self.last_setpoint_ap = self.t_ap
        return True

    def _done(self, command: int, result: int) -> CommandRequest:
        req = CommandRequest(command, (0.0,) * 7)  # type: ignore[arg-type]
        req.result, req.done, req.attempts = result, True, 1
        return req

    def request_mode(self, mode: Px4Mode) -> CommandRequest:
        self.commands.append((self.t_ap, f"mode {mode}"))
        fresh = self.t_ap - self.last_setpoint_ap <= self.offboard_loss_s
        if mode == OFFBOARD and self.armed and not fresh:
            return self._done(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_TEMPORARILY_REJECTED)
        if mode == HOLD and self.hold_result != M.MAV_RESULT_ACCEPTED:
            return self._done(M.MAV_CMD_DO_SET_MODE, self.hold_result)
        self.mode = self.intention = mode
        self.failsafe = False
        return self._done(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED)

    def request_arm(self) -> CommandRequest:
        self.commands.append((self.t_ap, "arm"))
        if self.arm_refusals > 0:
            self.arm_refusals -= 1
            self.status_texts.append("Arming denied: Resolve system health failures first")
            return self._done(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_TEMPORARILY_REJECTED)
        if self.mode == OFFBOARD and self.t_ap - self.last_setpoint_ap > self.offboard_loss_s:
            self.status_texts.append("Arming denied: No offboard signal")
            return self._done(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_DENIED)
        self.armed = True
        return self._done(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED)

    def disarm(self, force: bool = False) -> CommandOutcome:
        self.commands.append((self.t_ap, "disarm force" if force else "disarm"))
        self.armed = False
        self.failsafe = False
        self.service()
        return CommandOutcome(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED, True, 1)

    def set_hold(self) -> CommandOutcome:
        req = self.request_mode(HOLD)
        self.service()
        return CommandOutcome(M.MAV_CMD_DO_SET_MODE, req.result, req.accepted and self.mode == HOLD, 1)

    def counters(self) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        self.closed = True

    # --- what an operator does (MAVSDK: offboard start, arm) ---------------------------------
    def operator_enters_offboard(self) -> None:
        assert self.request_mode(OFFBOARD).accepted
        if not self.armed:
            assert self.request_arm().accepted


@dataclass
class FakeDrives:
    is_ready: bool = True
    lost: list[str] = field(default_factory=list)
    axis_error: dict[str, int] = field(default_factory=lambda: {"left": 0, "right": 0})
    armed: bool = False
    wheel_commands: list[tuple[float, float]] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    firmware_refusals: list[str] = field(default_factory=list)

    def check_firmware(self, timeout_s: float = 2.0) -> list[str]:
        self.events.append("check_firmware")
        return list(self.firmware_refusals)

    def arm(self) -> None:
        self.armed = True
        self.events.append("arm")

    def ready(self) -> bool:
        return self.is_ready and not self.lost and not any(self.axis_error.values())

    def poll(self) -> int:
        return 0

    def lost_sides(self) -> list[str]:
        return list(self.lost)

    def status(self, side: str) -> Any:
        return SimpleNamespace(axis_error=self.axis_error[side], closed_loop=self.ready())

    def clear_errors(self) -> None:
        self.events.append("clear")
        self.axis_error = {"left": 0, "right": 0}

    def set_wheel_speeds(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        self.wheel_commands.append((left_rad_s, right_rad_s))
        return (left_rad_s, right_rad_s)

    def stop(self) -> None:
        self.armed = False
        self.events.append("idle")

    def measured_wheel_speeds_rad_s(self) -> tuple[float | None, float | None]:
        return (None, None)


@dataclass
class Rig:
    app: CompanionApp
    link: FakeAutopilot
    drives: FakeDrives
    clock: FakeClock

    def run_until(self, predicate: Any, max_steps: int = 5000) -> None:
        """Step the loop until ``predicate(rig)``; fails after ``max_steps`` (a bug, not slowness)."""
        for _ in range(max_steps):
            if predicate(self):
                return
            if self.app.state.value == "stopped":
                break
            self.app.step()
        assert predicate(self), f"not reached; state {self.app.state.value}"

    def states(self) -> list[str]:
        return [new for _t, _old, new in self.app.stats.transitions]


def make_rig(overrides: list[str] | None = None, prearm_check: Any = None, **link_kw: Any) -> Rig:
    base = ["can.bus=none", 'run.log=""', "mission.name=hold", "mission.duration_s=1.0"]
    settings: Settings = load_settings(None, base + list(overrides or []))
    clock = FakeClock()
    link = FakeAutopilot(clock, **link_kw)
    drives = FakeDrives()
    app = CompanionApp(settings, link=link, driver=drives, clock=clock, prearm_check=prearm_check)
    return Rig(app, link, drives, clock)


@pytest.fixture
def rig_factory():
    return make_rig
