"""The companion computer's side of the PX4 link.

Identity: HEARTBEAT at 1 Hz as MAV_TYPE_ONBOARD_CONTROLLER, component 191.
Streams: SET_MESSAGE_INTERVAL for ATTITUDE (control rate, default 250 Hz) and
LOCAL_POSITION_NED (50 Hz), acks checked; the delivered rates are then measured on the
autopilot's clock (:meth:`AutopilotLink.measured_rate_hz`), since PX4 sends ATTITUDE only
at its estimator's rate. Commands go through :class:`~mavlink_bridge.commands.CommandSender`:
``request_*`` return a non-blocking :class:`~mavlink_bridge.commands.CommandRequest`
advanced by :meth:`AutopilotLink.service`; the blocking helpers (arm, disarm, OFFBOARD,
HOLD) wait for the COMMAND_ACK *and* for the heartbeat showing the new state. STATUSTEXT
is kept (``status_texts``) so a refusal can be shown with PX4's reason. Setpoints go out in
the configured :class:`SetpointProfile`.

Commands' ack and confirmation windows, and the blocking helpers' waits, run on
:meth:`AutopilotLink.command_time`: the injected clock (wall clock on the real companion), or
with ``on_autopilot_time`` (lockstep SITL) the autopilot's time, so that a loaded
machine, which slows the plant and with it the autopilot's clock, does not shorten them; the
wall clock then only ends a wait whose autopilot time stands still (``dead_peer_timeout_s``).
``autopilot_time_s`` is the newest time_boot_ms of a validated sample, s.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge.telemetry import AttitudeSample, PositionSample, TelemetryGuard

from .budget import LinkBudget, link_budget
from .commands import CommandRequest, CommandSender, arm_params, disarm_params, message_interval_params
from .connection import MavConnection, MavMessage, SourceFilter
from .links import open_transport, parse_link
from .profiles import (
    MavTarget,
    NonFiniteSetpoint,
    RateSetpoint,
    RotorSetpoint,
    Setpoint,
    SetpointProfile,
    encode_actuator_legacy,
    encode_actuator_set,
    encode_rates,
    profile_message_ids,
    validate_finite,
)
from .px4_modes import HOLD, OFFBOARD, Px4Mode, decode_custom_mode, do_set_mode_params
from .signing import LinkSigning, SigningConfig

T = TypeVar("T")

log = logging.getLogger(__name__)

ONBOARD_COMPUTER_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191


@dataclass(frozen=True)
class AutopilotLinkConfig:
    """Companion link configuration. Rates in Hz, times in seconds."""

    link: str = "udpin://127.0.0.1:14540"
    own_sysid: int = 1
    own_compid: int = ONBOARD_COMPUTER_COMPID
    autopilot_sysid: int = 1
    autopilot_compid: int = 1
    profile: SetpointProfile = SetpointProfile.RATES
    control_rate_hz: float = 250.0  # ATTITUDE stream and setpoint rate
    local_position_rate_hz: float = 50.0
    heartbeat_period_s: float = 1.0
    command_ack_timeout_s: float = 0.5  # per attempt
    command_attempts: int = 3
    state_confirm_timeout_s: float = 2.5  # heartbeat must show the state within this
    offboard_keepalive_hz: float = 10.0  # zero-rate SET_ATTITUDE_TARGET with actuator-set
    on_autopilot_time: bool = False
    """Run the link's timers on the autopilot's time (time_boot_ms of its samples, as in lockstep
    SITL where the plant is the clock) instead of the link's wall clock: the keep-alive's
    schedule, and the commands' ack and confirmation windows (``command_ack_timeout_s``,
    ``state_confirm_timeout_s``; see :meth:`AutopilotLink.command_time`)."""
    dead_peer_timeout_s: float = 10.0
    """With ``on_autopilot_time``: a blocking wait gives up once the autopilot's time has not
    advanced for this long on the link's (wall) clock, s."""
    signing: SigningConfig | None = None  # MAVLink 2 signing (None = unsigned link)
    rx_ids: frozenset[int] | None = None
    """Receive only these message ids (``MavConnection``'s ``rx_ids``; None: all). A link that
    only watches (an operator on PX4's GCS port) skips the streams it does not read."""


@dataclass(frozen=True)
class AutopilotState:
    """What the autopilot's last HEARTBEAT said."""

    armed: bool
    mode: Px4Mode
    base_mode: int
    system_status: int
    heartbeats: int


@dataclass(frozen=True)
class CommandOutcome:
    """Result of a command helper: the ack and whether the heartbeat confirmed it."""

    command: int
    result: int | None  # MAV_RESULT, None = no ack
    state_confirmed: bool
    attempts: int

    @property
    def ok(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED and self.state_confirmed


@dataclass(frozen=True)
class StreamRequest:
    """One SET_MESSAGE_INTERVAL request and its ack."""

    msg_id: int
    rate_hz: float
    result: int | None

    @property
    def ok(self) -> bool:
        return bool(self.result == mavlink.MAV_RESULT_ACCEPTED)


@dataclass
class SetpointCounters:
    sent: int = 0
    rejected_non_finite: int = 0
    keepalives_sent: int = 0


def planned_rates(config: AutopilotLinkConfig) -> tuple[dict[int, float], dict[int, float]]:
    """(downlink, uplink) message rates in Hz this configuration asks for (pure)."""
    down = {
        mavlink.MAVLINK_MSG_ID_ATTITUDE: config.control_rate_hz,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: config.local_position_rate_hz,
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    }
    up = {mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0 / config.heartbeat_period_s}
    for msg_id in profile_message_ids(config.profile):
        up[msg_id] = up.get(msg_id, 0.0) + config.control_rate_hz
    if config.profile is SetpointProfile.ACTUATOR_SET:
        down[mavlink.MAVLINK_MSG_ID_COMMAND_ACK] = config.control_rate_hz  # every command is acked
        up[mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET] = config.offboard_keepalive_hz
    return down, up


def budget_for(config: AutopilotLinkConfig, baud_bps: int) -> LinkBudget:
    """Link budget of ``config`` on a UART at ``baud_bps``."""
    down, up = planned_rates(config)
    return link_budget(baud_bps, down, up)


class AutopilotLink:
    """Companion endpoint of the PX4 link (one :class:`MavConnection`)."""

    def __init__(
        self,
        config: AutopilotLinkConfig,
        connection: MavConnection | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.target = MavTarget(config.autopilot_sysid, config.autopilot_compid)
        self.link_spec = parse_link(config.link)
        if connection is None:
            signing = LinkSigning(config.signing) if config.signing is not None else None
            connection = MavConnection(
                open_transport(self.link_spec),
                config.own_sysid,
                config.own_compid,
                SourceFilter(config.autopilot_sysid, config.autopilot_compid),
                signing=signing,
                rx_ids=config.rx_ids,
            )
        self.connection = connection
        self._clock = clock
        self._t0 = clock()
        self._ap_elapsed_s = 0.0
        """Autopilot time passed since it was first known, s (monotonic across a reboot)."""
        self._ap_known_at: float | None = None
        """:meth:`command_time` when the autopilot's time was first known (None: not yet)."""
        self._ap_advanced_wall_s = self._t0
        """The link's clock when the autopilot's time last advanced."""
        self._next_heartbeat_s = -math.inf
        self._next_keepalive_us: int | None = None
        self._keepalive_from_us = 0
        self.state: AutopilotState | None = None
        self.latest: dict[str, MavMessage] = {}
        self.guard = TelemetryGuard()
        self.attitude: AttitudeSample | None = None  # last validated attitude (for the controllers)
        self.fresh_attitude: list[AttitudeSample] = []  # validated ATTITUDE samples of the last service()
        self.position: PositionSample | None = None  # last validated local position
        self.setpoints = SetpointCounters()
        self.commands = CommandSender(
            connection,
            self.target,
            self.command_time,
            config.command_ack_timeout_s,
            config.command_attempts,
            config.state_confirm_timeout_s,
        )
        self.status_texts: deque[str] = deque(maxlen=32)
        """The autopilot's recent STATUSTEXT lines, oldest first."""
        self.autopilot_time_s: float | None = None
        """Newest time_boot_ms of a validated ATTITUDE or LOCAL_POSITION_NED, s."""
        self._reboots_seen = 0
        self.last_rx_s: float | None = None
        """Clock time of the last service() that received anything from the autopilot."""
        self._stamps_ms: dict[int, deque[int]] = {}
        self.budget: LinkBudget | None = (
            budget_for(config, self.link_spec.baud_bps) if self.link_spec.is_serial else None
        )
        if self.budget is not None:
            (log.info if self.budget.fits else log.warning)(self.budget.summary())

    # --- receive side -------------------------------------------------------------------
    def service(self) -> list[MavMessage]:
        """Poll the link, update state, send the heartbeat when due. Never blocks."""
        now = self._clock()
        if now >= self._next_heartbeat_s:
            self._send_heartbeat()
            self._next_heartbeat_s = now + self.config.heartbeat_period_s
        msgs = self.connection.poll()
        self.fresh_attitude = []
        for msg in msgs:
            self._handle(msg)
        if msgs:
            self.last_rx_s = now
        self.commands.service()
        return msgs

    def _handle(self, msg: MavMessage) -> None:
        msg_id = msg.get_msgId()
        self.latest[msg.get_type()] = msg
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            count = 1 if self.state is None else self.state.heartbeats + 1
            self.state = AutopilotState(
                armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                mode=decode_custom_mode(msg.custom_mode),
                base_mode=msg.base_mode,
                system_status=msg.system_status,
                heartbeats=count,
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            if msg.target_system in (0, self.config.own_sysid):
                self.commands.on_ack(msg)
        elif msg_id == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
            self.status_texts.append(text.rstrip("\x00"))
        elif msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            self._stamps_ms.setdefault(msg_id, deque(maxlen=4096)).append(msg.time_boot_ms)
            sample = self.guard.attitude(msg)
            if sample is not None:
                self.attitude = sample
                self.fresh_attitude.append(sample)
                self._advance_time(sample.time_s)
        elif msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            self.attitude = self.guard.attitude_quaternion(msg) or self.attitude
        elif msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            self._stamps_ms.setdefault(msg_id, deque(maxlen=4096)).append(msg.time_boot_ms)
            position = self.guard.local_position(msg)
            if position is not None:
                self.position = position
                self._advance_time(position.time_s)

    def _advance_time(self, t_s: float) -> None:
        """Newest autopilot time; an autopilot reboot (the guard re-bases) starts it again."""
        reboots = self.guard.counters["autopilot_reboot"]
        if self.autopilot_time_s is None or reboots != self._reboots_seen:
            if self._ap_known_at is None:
                self._ap_known_at = self._clock() - self._t0
            self.autopilot_time_s = t_s
            self._reboots_seen = reboots
            self._ap_advanced_wall_s = self._clock()
        elif t_s > self.autopilot_time_s:
            self._ap_elapsed_s += t_s - self.autopilot_time_s
            self.autopilot_time_s = t_s
            self._ap_advanced_wall_s = self._clock()

    def command_time(self) -> float:
        """The clock of the commands' windows and the blocking waits, s: the link's clock; with
        ``on_autopilot_time`` the link's time since start until the autopilot's time
        is known, and from then on advancing with the autopilot's time only (monotonic, also
        across an autopilot reboot)."""
        if not self.config.on_autopilot_time:
            return self._clock()
        if self._ap_known_at is None:
            return self._clock() - self._t0
        return self._ap_known_at + self._ap_elapsed_s

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Service the link until ``predicate()`` holds or ``timeout_s`` passed on
        :meth:`command_time`; on the autopilot's time also once that time has stood still for
        ``dead_peer_timeout_s`` of the link's clock (a dead or frozen autopilot)."""
        return self._wait(lambda _msgs: True if predicate() else None, timeout_s) is not None

    def wait_for(self, match: Callable[[MavMessage], T | None], timeout_s: float) -> T | None:
        """Service the link until ``match`` gives a value (not None) for a received message,
        and return it; None once the wait ends as :meth:`wait_until`'s does."""

        def first(msgs: list[MavMessage]) -> T | None:
            for msg in msgs:
                found = match(msg)
                if found is not None:
                    return found
            return None

        return self._wait(first, timeout_s)

    def _wait(self, step: Callable[[list[MavMessage]], T | None], timeout_s: float) -> T | None:
        """``step(messages of one service())`` until it gives a value; None after ``timeout_s``
        on :meth:`command_time`, or on the autopilot's time once that time has stood still for
        ``dead_peer_timeout_s`` of the link's clock."""
        deadline = self.command_time() + timeout_s
        on_autopilot_time = self.config.on_autopilot_time
        while True:
            found = step(self.service())
            if found is not None:
                return found
            remaining = deadline - self.command_time()
            if remaining <= 0:
                return None
            if (
                on_autopilot_time
                and self._ap_known_at is not None
                and self._clock() - self._ap_advanced_wall_s > self.config.dead_peer_timeout_s
            ):
                return None
            self.connection.wait_readable(min(0.01, remaining))

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until the link has input or ``timeout_s`` passed."""
        return self.connection.wait_readable(timeout_s)

    def counters(self) -> dict[str, Any]:
        """Telemetry refusals, link counters and setpoints, for a summary."""
        return {
            "guard_rejects": dict(self.guard.counters),
            "mavlink": self.connection.counters.__dict__.copy(),
            "setpoints": self.setpoints.__dict__.copy(),
        }

    def wait_heartbeat(self, timeout_s: float = 5.0) -> bool:
        return self.wait_until(lambda: self.state is not None, timeout_s)

    def measured_rate_hz(self, msg_id: int) -> float:
        """Rate of a stream measured on the autopilot's clock (time_boot_ms), Hz."""
        stamps = self._stamps_ms.get(msg_id)
        if not stamps or len(stamps) < 2 or stamps[-1] <= stamps[0]:
            return 0.0
        return 1000.0 * (len(stamps) - 1) / (stamps[-1] - stamps[0])

    def reset_rate_measurement(self) -> None:
        self._stamps_ms.clear()

    # --- commands -------------------------------------------------------------------------
    def _send_heartbeat(self) -> None:
        self.connection.send(
            self.connection.mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )

    def request(self, command: int, params: tuple[float, ...] = ()) -> CommandRequest:
        """Send COMMAND_LONG now, non-blocking; :meth:`service` advances it (ack, re-send, give up)."""
        return self.commands.request(command, params)

    def request_arm(self) -> CommandRequest:
        return self.request(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, arm_params())

    def request_disarm(self, force: bool = False) -> CommandRequest:
        return self.request(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, disarm_params(force))

    def request_mode(self, mode: Px4Mode) -> CommandRequest:
        return self.request(mavlink.MAV_CMD_DO_SET_MODE, do_set_mode_params(mode))

    def command_long(
        self,
        command: int,
        params: tuple[float, ...],
        confirm: Callable[[AutopilotState], bool] | None = None,
    ) -> CommandOutcome:
        """Send COMMAND_LONG, wait (retrying) for the ack, then for the heartbeat to confirm."""
        req = self.request(command, params)
        budget_s = (
            self.config.command_attempts * self.config.command_ack_timeout_s
            + self.config.state_confirm_timeout_s
        )
        self.wait_until(lambda: req.done, budget_s)
        confirmed = False
        if req.accepted:
            confirmed = (
                True
                if confirm is None
                else self.wait_until(
                    lambda: self.state is not None and confirm(self.state),
                    self.config.state_confirm_timeout_s,
                )
            )
        return CommandOutcome(command, req.result, confirmed, req.attempts)

    def arm(self) -> CommandOutcome:
        return self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), lambda s: s.armed)

    def disarm(self, force: bool = False) -> CommandOutcome:
        return self.command_long(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, disarm_params(force), lambda s: not s.armed
        )

    def set_mode(self, mode: Px4Mode) -> CommandOutcome:
        return self.command_long(
            mavlink.MAV_CMD_DO_SET_MODE, do_set_mode_params(mode), lambda s: s.mode == mode
        )

    def set_offboard(self) -> CommandOutcome:
        """Switch to OFFBOARD; PX4 refuses unless setpoints already stream at >= 2 Hz."""
        return self.set_mode(OFFBOARD)

    def set_hold(self) -> CommandOutcome:
        return self.set_mode(HOLD)

    def request_streams(self) -> list[StreamRequest]:
        """SET_MESSAGE_INTERVAL for ATTITUDE (control rate) and LOCAL_POSITION_NED."""
        wanted = (
            (mavlink.MAVLINK_MSG_ID_ATTITUDE, self.config.control_rate_hz),
            (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.config.local_position_rate_hz),
        )
        out = []
        for msg_id, rate_hz in wanted:
            outcome = self.command_long(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_interval_params(msg_id, rate_hz)
            )
            out.append(StreamRequest(msg_id, rate_hz, outcome.result))
            if outcome.result != mavlink.MAV_RESULT_ACCEPTED:
                log.warning(
                    "stream request for message %d at %.0f Hz: result %s", msg_id, rate_hz, outcome.result
                )
        return out

    # --- setpoints ------------------------------------------------------------------------
    def send_setpoint(self, setpoint: Setpoint) -> bool:
        """Encode ``setpoint`` in the configured profile and send it.

        Returns False (and counts it) for a non-finite setpoint or one of the
        wrong kind for the profile; nothing is sent then.
        """
        try:
            validate_finite(setpoint)
        except NonFiniteSetpoint:
            self.setpoints.rejected_non_finite += 1
            return False
        mav = self.connection.mav
        profile = self.config.profile
        elapsed_s = self._clock() - self._t0
        if profile is SetpointProfile.RATES:
            if not isinstance(setpoint, RateSetpoint):
                raise TypeError("the rates profile takes a RateSetpoint")
            msg = encode_rates(mav, self.target, int(elapsed_s * 1000), setpoint)
        elif not isinstance(setpoint, RotorSetpoint):
            raise TypeError(f"the {profile.value} profile takes a RotorSetpoint")
        elif profile is SetpointProfile.ACTUATOR_LEGACY:
            msg = encode_actuator_legacy(mav, self.target, int(elapsed_s * 1e6), setpoint)
        else:
            msg = encode_actuator_set(mav, self.target, setpoint)
            t_ap = self.autopilot_time_s
            on_ap = self.config.on_autopilot_time and t_ap is not None
            self._maybe_send_keepalive(t_ap if on_ap and t_ap is not None else elapsed_s)
        self.connection.send(msg)
        self.setpoints.sent += 1
        return True

    def restart_keepalive(self) -> None:
        """Send the offboard keep-alive (actuator-set) with the next set-point and run its
        schedule from there. The companion calls it as its mission begins: in lockstep SITL the
        plant's physics starts with the mission's first command, so the keep-alives then fall
        on the same instants of the mission in every run, however long the start-up took."""
        self._next_keepalive_us = None

    def _maybe_send_keepalive(self, elapsed_s: float) -> None:
        """Send the keep-alive when ``elapsed_s`` (s, on the schedule's clock) reaches its time:
        with the first set-point (or the first after :meth:`restart_keepalive`), then at each
        whole period after it (µs, so periods of the autopilot's millisecond time are exact).
        A clock that went back (an autopilot reboot) restarts the schedule."""
        period_us = round(1e6 / self.config.offboard_keepalive_hz)
        t_us = round(elapsed_s * 1e6)
        due_us = self._next_keepalive_us
        if due_us is not None and t_us < due_us:
            if due_us - t_us <= period_us:
                return
            due_us = None  # the clock went back
        if due_us is None:
            self._keepalive_from_us = t_us
        k = (t_us - self._keepalive_from_us) // period_us + 1
        self._next_keepalive_us = self._keepalive_from_us + k * period_us
        self.connection.send(
            encode_rates(
                self.connection.mav, self.target, int(elapsed_s * 1000), RateSetpoint(0.0, 0.0, 0.0, 0.0)
            )
        )
        self.setpoints.keepalives_sent += 1

    def close(self) -> None:
        self.connection.close()
