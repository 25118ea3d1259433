"""Companion-side driver for the two paddle-wheel ODrive axes (CANSimple).

One :class:`PaddleDriver` owns the pair. It never blocks and never starts a
thread: call :meth:`PaddleDriver.poll` from the control loop; it drains the bus
with ``recv(timeout=0)``, updates each drive's :class:`DriveStatus`, and does the
periodic work (set-point resend, arming, error queries). Every timeout (drive
lost, resend, set-point age, retries) runs on the ``clock`` of
:class:`PaddleDriverConfig` (s): ``time.monotonic`` by default, for real drives; the
companion's simulated clock in lockstep.

What the driver relies on, and what it does not (ODrive 0.6):

* a drive keeps its Input_Vel in every state, so Set_Input_Vel goes out before every
  Set_Axis_State to CLOSED_LOOP_CONTROL: the controller's wheel speed if it is fresh,
  0 otherwise (a stalled controller re-arms a drive at zero speed);
* Heartbeat's Axis_Error is ``active_errors | disarm_reason``, and the disarm reason may
  outlive Clear_Errors, so the driver asks Get_Error and arms a drive only when a reply
  newer than its last arming request shows no active error;
* a drive that leaves closed loop no longer gets the controller's wheel speed (it gets 0
  while the controller runs, so its kept Input_Vel is 0) and the driver logs it once;
* every frame addressed to a drive feeds its watchdog, so the driver sends nothing
  periodic to a closed-loop drive once the controller stops setting speeds;
* :meth:`PaddleDriver.check_firmware` asks Get_Version at start-up and refuses a drive
  that does not speak 0.6's CANSimple (firmware 0.5.x does not answer Get_Version).

Units at the boundary: wheel speeds in rad/s (what the mixer of docs/paper.md
uses, u4 = C_R/b (ω_l − ω_r)); on the bus, motor velocity in rev/s, converted by
``vehicle.gear``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from vehicle.gear import motor_rev_s_to_wheel_rad_s, wheel_rad_s_to_motor_rev_s

from .fastpack import FastFrame
from .protocol import (
    AxisError,
    AxisState,
    BusVoltageCurrent,
    CanFrameCounters,
    CanSimpleCodec,
    ClearErrors,
    CmdId,
    ControlMode,
    EncoderEstimates,
    Estop,
    GetError,
    GetIq,
    GetVersion,
    Heartbeat,
    InputMode,
    Payload,
    Rejection,
    SetAxisState,
    SetControllerMode,
    SetInputVel,
    Side,
    check_node_id,
)

__all__ = [
    "DriveStatus",
    "PaddleDriver",
    "PaddleDriverConfig",
    "Side",
    "error_text",
    "motor_rev_s_to_wheel_rad_s",
    "wheel_rad_s_to_motor_rev_s",
]

logger = logging.getLogger(__name__)

#: Input_Vel range declared in the DBC, rev/s.
MAX_MOTOR_VEL_REV_S = 1000.0
#: Get_Version's Protocol_Version of firmware 0.6.x ("Always reported as 2", 0.6.10 DBC).
CANSIMPLE_PROTOCOL_VERSION = 2


@dataclass(frozen=True)
class PaddleDriverConfig:
    """Parameters of the paddle-wheel pair."""

    clock: Callable[[], float] | None = field(default=None, compare=False)
    """Time source, s, for every timeout of the driver; None: ``time.monotonic`` (real drives).
    In lockstep the companion passes its simulated clock."""

    left_node_id: int = 0
    right_node_id: int = 1
    gear_ratio: float = 1.0
    """Motor revolutions per wheel revolution (> 0)."""
    invert_left: bool = False
    """Left motor turns backwards for a forward wheel speed (mirrored mounting)."""
    invert_right: bool = False
    max_wheel_speed_rad_s: float = 20.0
    """Wheel speed commands are clipped to ±this, rad/s."""
    input_mode: InputMode = InputMode.VEL_RAMP
    """ODrive input mode for VELOCITY_CONTROL (VEL_RAMP or PASSTHROUGH)."""
    lost_timeout_s: float = 0.5
    """A drive is lost after this long without a heartbeat, s."""
    resend_period_s: float = 0.05
    """Re-send the wheel speeds at least this often, s (feeds the drive watchdog)."""
    setpoint_max_age_s: float = 0.25
    """Stop re-sending a set-point older than this, s, so the drive watchdog trips if the
    controller stops calling :meth:`PaddleDriver.set_wheel_speeds`."""
    arm_retry_period_s: float = 0.5
    """While armed, ask Get_Error this often from a drive out of closed loop, s; a reply without
    an active error, newer than the last closed-loop request, arms it."""
    error_query_period_s: float = 0.5
    """While a heartbeat reports errors, ask Get_Error (RTR) this often, s."""

    def __post_init__(self) -> None:
        check_node_id(self.left_node_id, "left_node_id")
        check_node_id(self.right_node_id, "right_node_id")
        if self.left_node_id == self.right_node_id:
            raise ValueError("left and right node ids must differ")
        for name in (
            "gear_ratio",
            "max_wheel_speed_rad_s",
            "lost_timeout_s",
            "resend_period_s",
            "setpoint_max_age_s",
            "arm_retry_period_s",
            "error_query_period_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        max_motor_rev_s = wheel_rad_s_to_motor_rev_s(self.max_wheel_speed_rad_s, self.gear_ratio)
        if max_motor_rev_s > MAX_MOTOR_VEL_REV_S:
            raise ValueError(
                f"max_wheel_speed_rad_s * gear_ratio = {max_motor_rev_s:.1f} rev/s exceeds the "
                f"DBC range of Input_Vel (±{MAX_MOTOR_VEL_REV_S} rev/s)"
            )
        if self.input_mode not in (InputMode.VEL_RAMP, InputMode.PASSTHROUGH):
            raise ValueError(f"input_mode must be VEL_RAMP or PASSTHROUGH, got {self.input_mode!r}")


@dataclass(frozen=True)
class DriveStatus:
    """Snapshot of what the driver knows about one drive. Times are clock seconds."""

    side: Side
    node_id: int
    lost: bool
    """No heartbeat for longer than ``lost_timeout_s`` (or none yet since start)."""
    last_heartbeat_s: float | None
    axis_state: AxisState | None
    axis_error: int
    """Axis_Error bits of the last heartbeat (``active_errors | disarm_reason``), see :class:`AxisError`."""
    procedure_result: int | None
    active_errors: int | None
    """From the last Get_Error reply (None before the first)."""
    disarm_reason: int | None
    """From the last Get_Error reply (None before the first)."""
    last_encoder_s: float | None
    motor_vel_rev_s: float | None
    motor_pos_rev: float | None
    measured_speed_rad_s: float | None
    """Wheel speed from the encoder estimate, rad/s."""
    commanded_speed_rad_s: float
    """Last wheel speed accepted by :meth:`PaddleDriver.set_wheel_speeds`, rad/s."""
    version: GetVersion | None = None
    """Last Get_Version reply (None before the first)."""
    bus_voltage_v: float | None = None
    """From the last Get_Bus_Voltage_Current reply, V."""
    iq_measured_a: float | None = None
    """From the last Get_Iq reply, A."""

    @property
    def closed_loop(self) -> bool:
        return self.axis_state == AxisState.CLOSED_LOOP_CONTROL

    @property
    def errors(self) -> AxisError:
        """Heartbeat error bits as flags (unknown bits kept)."""
        return AxisError(self.axis_error)


@dataclass
class _Track:
    """Mutable per-drive state inside the driver."""

    side: Side
    node_id: int
    direction: int
    last_heartbeat_s: float | None = None
    axis_state: AxisState | None = None
    axis_error: int = 0
    procedure_result: int | None = None
    active_errors: int | None = None
    disarm_reason: int | None = None
    last_encoder_s: float | None = None
    motor_vel_rev_s: float | None = None
    motor_pos_rev: float | None = None
    setpoint_rad_s: float = 0.0
    last_vel_sent_s: float = -math.inf
    last_arm_request_s: float = -math.inf
    last_error_query_s: float = -math.inf
    errors_reply_s: float = -math.inf
    """When the last Get_Error reply arrived."""
    axis_error_changed_s: float = -math.inf
    """When the heartbeat's error field last changed."""
    was_closed_loop: bool = False
    arm_pending: bool = False
    """A closed-loop request went out and no heartbeat has come since."""
    version: GetVersion | None = None
    bus_voltage_v: float | None = None
    iq_measured_a: float | None = None


@dataclass
class DriverCounters(CanFrameCounters):
    """Frame counters plus set-point sanitising counts."""

    setpoint_non_finite: int = 0
    """Wheel speed commands that were NaN/inf and were replaced by 0."""
    setpoint_clipped: int = 0
    """Wheel speed commands clipped to ``max_wheel_speed_rad_s``."""
    left_closed_loop: int = 0
    """Times a drive was seen leaving closed loop while the driver wanted it there."""
    by_message: dict[str, int] = field(default_factory=dict)
    """Accepted received frames by message type name."""

    def as_dict(self) -> dict[str, int]:
        flat = super().as_dict()
        flat.update(
            setpoint_non_finite=self.setpoint_non_finite,
            setpoint_clipped=self.setpoint_clipped,
            left_closed_loop=self.left_closed_loop,
        )
        flat.update({f"rx_{name}": n for name, n in sorted(self.by_message.items())})
        return flat


class PaddleDriver:
    """Both paddle-wheel drives: arm, command wheel speeds (rad/s), monitor.

    :param bus: python-can bus (see :mod:`can_paddles.bus`); the driver does not close it.
    :param config: node ids, gear ratio, limits, timing and the clock.
    :param clock: overrides ``config.clock`` (s).
    """

    def __init__(
        self,
        bus: can.BusABC,
        config: PaddleDriverConfig | None = None,
        clock: Callable[[], float] | None = None,
        codec: CanSimpleCodec | None = None,
    ) -> None:
        self.bus = bus
        self.config = config or PaddleDriverConfig()
        self.clock: Callable[[], float] = clock or self.config.clock or time.monotonic
        self.codec = codec or CanSimpleCodec()
        self._fast_vel = FastFrame(self.codec.database.get_message_by_name(SetInputVel.DBC_NAME))
        self.counters = DriverCounters()
        self.armed = False
        """True between :meth:`arm` and :meth:`stop`/:meth:`estop`: the driver wants closed loop."""
        self._started_s = self.clock()
        self._last_setpoint_s = -math.inf
        cfg = self.config
        self._tracks = {
            Side.LEFT: _Track(Side.LEFT, cfg.left_node_id, -1 if cfg.invert_left else 1),
            Side.RIGHT: _Track(Side.RIGHT, cfg.right_node_id, -1 if cfg.invert_right else 1),
        }
        self._by_node = {t.node_id: t for t in self._tracks.values()}

    # --- commands -------------------------------------------------------------------

    def arm(self) -> None:
        """Want both axes in closed loop: ask their errors now; :meth:`poll` arms each drive whose
        Get_Error reply shows no active error (Set_Input_Vel, Set_Controller_Mode VELOCITY_CONTROL,
        Set_Axis_State CLOSED_LOOP_CONTROL), and retries."""
        self.armed = True
        now = self.clock()
        for track in self._tracks.values():
            if track.axis_state != AxisState.CLOSED_LOOP_CONTROL:
                self._query_errors(track, now)

    def set_wheel_speeds(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        """Command wheel speeds, rad/s. Non-finite -> 0, clipped to ±``max_wheel_speed_rad_s``.

        Sent at once if armed, then re-sent from :meth:`poll` every ``resend_period_s``
        for at most ``setpoint_max_age_s``. Returns the (left, right) speeds used, rad/s.
        """
        now = self.clock()
        applied = (self._sanitize(left_rad_s), self._sanitize(right_rad_s))
        self._last_setpoint_s = now
        for track, speed in zip((self._tracks[Side.LEFT], self._tracks[Side.RIGHT]), applied, strict=True):
            track.setpoint_rad_s = speed
            if self.armed:
                self._send_velocity(track, now, self._speed_for(track))
        return applied

    def estop(self) -> None:
        """Send Estop to both drives (they disarm with ESTOP_REQUESTED) and disarm the driver."""
        self.armed = False
        for track in self._tracks.values():
            track.setpoint_rad_s = 0.0
            track.arm_pending = False
            self._send(track.node_id, Estop())

    def clear_errors(self) -> None:
        """Send Clear_Errors to both drives and ask for their error registers.

        If the driver is still armed (e.g. after a watchdog expiry), :meth:`poll`
        re-arms each drive once its Get_Error reply shows no active error.
        """
        now = self.clock()
        for track in self._tracks.values():
            self._send(track.node_id, ClearErrors())
            self._query_errors(track, now)

    def stop(self) -> None:
        """Zero speed, then IDLE on both drives; the driver stays disarmed until :meth:`arm`."""
        self.armed = False
        now = self.clock()
        for track in self._tracks.values():
            track.setpoint_rad_s = 0.0
            self._send_velocity(track, now, 0.0)
            self._send(track.node_id, SetAxisState(AxisState.IDLE))
            track.was_closed_loop = False
            track.arm_pending = False

    # --- receive and periodic work -----------------------------------------------------

    def poll(self) -> int:
        """Drain received frames (non-blocking) and do the periodic work. Returns frames read."""
        n = 0
        while True:
            try:
                msg = self.bus.recv(timeout=0)
            except Exception:  # I/O edge: a dead bus shows up as lost drives, not a crash
                self.counters.rx_errors += 1
                logger.debug("CAN receive failed", exc_info=True)
                break
            if msg is None:
                break
            n += 1
            self._process(msg)
        self._service(self.clock())
        return n

    def _process(self, msg: can.Message) -> None:
        self.counters.rx += 1
        decoded = self.codec.decode(msg)
        if isinstance(decoded, Rejection):
            self.counters.rejected[decoded.reason.value] += 1
            logger.debug("rejected frame: %s", decoded.detail)
            return
        track = self._by_node.get(decoded.node_id)
        payload = decoded.payload
        if track is None or not isinstance(
            payload, (Heartbeat, EncoderEstimates, GetError, GetVersion, GetIq, BusVoltageCurrent)
        ):
            self.counters.ignored += 1  # other nodes, or master-to-drive traffic
            return
        name = type(payload).__name__
        self.counters.by_message[name] = self.counters.by_message.get(name, 0) + 1
        now = self.clock()
        if isinstance(payload, Heartbeat):
            track.last_heartbeat_s = now
            if payload.axis_error != track.axis_error:
                track.axis_error_changed_s = now
            track.axis_state = payload.axis_state
            track.axis_error = payload.axis_error
            track.procedure_result = payload.procedure_result
            track.arm_pending = False
            self._note_state(track)
        elif isinstance(payload, EncoderEstimates):
            track.last_encoder_s = now
            track.motor_vel_rev_s = payload.vel_rev_s
            track.motor_pos_rev = payload.pos_rev
        elif isinstance(payload, GetError):
            track.active_errors = payload.active_errors
            track.disarm_reason = payload.disarm_reason
            track.errors_reply_s = now
        elif isinstance(payload, GetVersion):
            track.version = payload
        elif isinstance(payload, GetIq):
            track.iq_measured_a = payload.iq_measured_a
        else:
            track.bus_voltage_v = payload.bus_voltage_v

    def _note_state(self, track: _Track) -> None:
        """Track closed-loop entry and exit; say once when a wanted drive leaves closed loop."""
        closed = track.axis_state == AxisState.CLOSED_LOOP_CONTROL
        if closed:
            track.was_closed_loop = True
        elif track.was_closed_loop:
            track.was_closed_loop = False
            if self.armed:
                self.counters.left_closed_loop += 1
                logger.warning(
                    "paddle drive %s (node %d) left closed loop: state %s, errors %s; "
                    "it gets no wheel speed until it is back in closed loop",
                    track.side.value,
                    track.node_id,
                    track.axis_state.name if track.axis_state is not None else "?",
                    error_text(track.axis_error),
                )

    def _service(self, now: float) -> None:
        cfg = self.config
        fresh = self._setpoint_fresh(now)
        for track in self._tracks.values():
            if self.armed and fresh and now - track.last_vel_sent_s >= cfg.resend_period_s:
                self._send_velocity(track, now, self._speed_for(track))
            wants_arm = (
                self.armed
                and track.axis_state != AxisState.CLOSED_LOOP_CONTROL
                and not self._is_lost(track, now)
            )
            if wants_arm and track.errors_reply_s > track.last_arm_request_s and track.active_errors == 0:
                self._send_arm(track, now)  # news since the last request: no active error
            elif (wants_arm and now - track.last_error_query_s >= cfg.arm_retry_period_s) or (
                track.axis_error
                and not self._is_lost(track, now)
                and now - track.last_error_query_s >= cfg.error_query_period_s
            ):
                self._query_errors(track, now)

    def _setpoint_fresh(self, now: float) -> bool:
        return now - self._last_setpoint_s <= self.config.setpoint_max_age_s

    def _speed_for(self, track: _Track) -> float:
        """Wheel speed to send, rad/s: the set-point to a drive in closed loop (or asked for it
        since its last heartbeat), 0 to a drive out of it."""
        in_loop = track.arm_pending or track.axis_state == AxisState.CLOSED_LOOP_CONTROL
        return track.setpoint_rad_s if in_loop else 0.0

    # --- firmware -------------------------------------------------------------------

    def request_versions(self) -> None:
        """Ask both drives for Get_Version (replies land in :meth:`status` ``.version``)."""
        for track in self._tracks.values():
            self._send_frame(self.codec.encode_request(track.node_id, CmdId.GET_VERSION))

    def firmware_refusals(self) -> list[str]:
        """One line per drive whose firmware this driver does not speak (or that has not answered)."""
        reasons = []
        for track in self._tracks.values():
            who = f"{track.side.value} paddle drive (node {track.node_id})"
            v = track.version
            if v is None:
                reasons.append(
                    f"{who}: no reply to Get_Version; firmware 0.5.x (ODrive v3.6) does not answer it "
                    "and speaks another CANSimple; firmware 0.6.x is needed"
                )
            elif v.protocol_version != CANSIMPLE_PROTOCOL_VERSION or (v.fw_major, v.fw_minor) < (0, 6):
                reasons.append(
                    f"{who}: firmware {v.firmware} with CANSimple protocol {v.protocol_version}; "
                    f"firmware 0.6.x (protocol {CANSIMPLE_PROTOCOL_VERSION}) is needed"
                )
        return reasons

    def check_firmware(
        self,
        timeout_s: float = 2.0,
        wall_clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> list[str]:
        """Start-up check: ask Get_Version, poll until both drives answer or ``timeout_s`` passes.

        Returns :meth:`firmware_refusals` (empty: both drives speak 0.6's CANSimple). The wait is
        on the wall clock (only a drive that is absent or on 0.5.x reaches it), re-asking every
        0.2 s; ``sleep`` between polls.
        """
        deadline = wall_clock() + timeout_s
        next_ask = -math.inf
        while True:
            now = wall_clock()
            if now >= next_ask:
                self.request_versions()
                next_ask = now + 0.2
            self.poll()
            if all(t.version is not None for t in self._tracks.values()) or now >= deadline:
                return self.firmware_refusals()
            sleep(0.005)

    def request_supply(self) -> None:
        """Ask both drives for Get_Bus_Voltage_Current and Get_Iq (replies in :meth:`status`)."""
        for track in self._tracks.values():
            self._send_frame(self.codec.encode_request(track.node_id, CmdId.GET_BUS_VOLTAGE_CURRENT))
            self._send_frame(self.codec.encode_request(track.node_id, CmdId.GET_IQ))

    # --- status -------------------------------------------------------------------

    def status(self, side: Side | str) -> DriveStatus:
        """Snapshot of one drive (``"left"``/``"right"``)."""
        track = self._tracks[Side(side)]
        now = self.clock()
        measured = self._measured(track)
        return DriveStatus(
            side=track.side,
            node_id=track.node_id,
            lost=self._is_lost(track, now),
            last_heartbeat_s=track.last_heartbeat_s,
            axis_state=track.axis_state,
            axis_error=track.axis_error,
            procedure_result=track.procedure_result,
            active_errors=track.active_errors,
            disarm_reason=track.disarm_reason,
            last_encoder_s=track.last_encoder_s,
            motor_vel_rev_s=track.motor_vel_rev_s,
            motor_pos_rev=track.motor_pos_rev,
            measured_speed_rad_s=measured,
            commanded_speed_rad_s=track.setpoint_rad_s,
            version=track.version,
            bus_voltage_v=track.bus_voltage_v,
            iq_measured_a=track.iq_measured_a,
        )

    def measured_wheel_speeds_rad_s(self) -> tuple[float | None, float | None]:
        """(left, right) wheel speeds from the encoder estimates, rad/s (None before the first);
        ``status(side).measured_speed_rad_s`` of each side."""
        return self._measured(self._tracks[Side.LEFT]), self._measured(self._tracks[Side.RIGHT])

    def _measured(self, track: _Track) -> float | None:
        if track.motor_vel_rev_s is None:
            return None
        return motor_rev_s_to_wheel_rad_s(track.motor_vel_rev_s, self.config.gear_ratio, track.direction)

    def lost_sides(self) -> list[Side]:
        """Drives without a heartbeat for longer than ``lost_timeout_s``."""
        now = self.clock()
        return [side for side, track in self._tracks.items() if self._is_lost(track, now)]

    def ready(self) -> bool:
        """Both drives present, closed loop, without active errors.

        Without errors: the heartbeat shows none, or a Get_Error reply newer than the last
        change of the heartbeat's error field shows no active error (a kept disarm reason).
        """
        now = self.clock()
        return all(
            not self._is_lost(t, now) and t.axis_state == AxisState.CLOSED_LOOP_CONTROL and self._healthy(t)
            for t in self._tracks.values()
        )

    @staticmethod
    def _healthy(track: _Track) -> bool:
        if track.axis_error == 0:
            return True
        return track.errors_reply_s >= track.axis_error_changed_s and track.active_errors == 0

    # --- internals --------------------------------------------------------------------

    def _is_lost(self, track: _Track, now: float) -> bool:
        last = track.last_heartbeat_s if track.last_heartbeat_s is not None else self._started_s
        return now - last > self.config.lost_timeout_s

    def _sanitize(self, wheel_rad_s: float) -> float:
        try:
            value = float(wheel_rad_s)
        except (TypeError, ValueError):
            value = math.nan
        if not math.isfinite(value):
            self.counters.setpoint_non_finite += 1
            return 0.0
        limit = self.config.max_wheel_speed_rad_s
        if abs(value) > limit:
            self.counters.setpoint_clipped += 1
            return math.copysign(limit, value)
        return value

    def _send_velocity(self, track: _Track, now: float, wheel_rad_s: float) -> None:
        motor_rev_s = wheel_rad_s_to_motor_rev_s(wheel_rad_s, self.config.gear_ratio, track.direction)
        self._send_frame(self._fast_vel.message(track.node_id, motor_rev_s, 0.0))  # Input_Vel, Torque_FF
        track.last_vel_sent_s = now

    def _send_arm(self, track: _Track, now: float) -> None:
        """Set_Input_Vel (fresh set-point or 0: the drive keeps whatever it had), mode, closed loop."""
        speed = track.setpoint_rad_s if self._setpoint_fresh(now) else 0.0
        self._send_velocity(track, now, speed)
        self._send(track.node_id, SetControllerMode(ControlMode.VELOCITY_CONTROL, self.config.input_mode))
        self._send(track.node_id, SetAxisState(AxisState.CLOSED_LOOP_CONTROL))
        track.last_arm_request_s = now
        track.arm_pending = True

    def _query_errors(self, track: _Track, now: float) -> None:
        self._send_frame(self.codec.encode_request(track.node_id, CmdId.GET_ERROR))
        track.last_error_query_s = now

    def _send(self, node_id: int, payload: Payload) -> None:
        self._send_frame(self.codec.encode(node_id, payload))

    def _send_frame(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
            self.counters.tx += 1
        except Exception:  # I/O edge (bus down, buffer full): counted, the watchdog covers the gap
            self.counters.tx_errors += 1
            logger.debug("CAN send failed", exc_info=True)


def error_text(bits: int) -> str:
    """``0x1000000 (WATCHDOG_TIMER_EXPIRED)``; unknown bits stay in the hex value."""
    if not bits:
        return "none"
    names = [e.name for e in AxisError if e.value and bits & e.value and e.name]
    return f"{bits:#x} ({'|'.join(names)})" if names else f"{bits:#x}"
