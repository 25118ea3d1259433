"""Emulated ODrive axes (plant side), driven by explicit simulated time.

:class:`EmulatedDrive` is the axis model without I/O: feed it decoded messages
with :meth:`EmulatedDrive.handle` and advance it with :meth:`EmulatedDrive.advance`;
both return the messages the axis sends. :class:`EmulatedDrivePair` is the bus
edge for the two paddle wheels: :meth:`EmulatedDrivePair.step` drains the bus
(non-blocking), advances both axes to the given time and sends what is due.
No threads and no wall clock: the caller owns time (the SITL world passes its
simulated time, so the watchdog runs on it). :class:`RealTimeRunner` calls
``step`` from a thread for standalone use.

The model follows ODrive firmware 0.6 where its public material (the 0.6 docs, the
0.6.10 DBC, the ``odrive`` 0.6.11 enums) says what the drive does, and the 0.5.x
source (``Firmware/communication/can/can_simple.cpp``, ``Firmware/MotorControl/axis.cpp``,
``controller.cpp``, ``main.cpp``) where 0.6 is silent:

* **Set-point kept across states.** Set_Input_Vel stores Input_Vel in every state and
  nothing but another Set_Input_Vel changes it (0.5.x ``set_input_vel_callback``);
  arming resets only the controller's internal set-point (``Controller::reset``), which
  then follows Input_Vel again (at once in PASSTHROUGH, ramped in VEL_RAMP).
* **Velocity limit.** The set-point is clamped to ``vel_limit_rev_s`` (0.5.x
  ``controller.cpp``, ``enable_vel_limit``); a *measured* speed above
  ``vel_limit_tolerance * vel_limit_rev_s`` raises VELOCITY_LIMIT_VIOLATION and disarms
  (``enable_overspeed_error``; ERROR_OVERSPEED in 0.5.x).
* **Watchdog** (``axis.config.enable_watchdog``, off on a factory drive): every frame
  addressed to the axis feeds it (0.5.x ``CANSimple::do_command`` calls
  ``watchdog_feed()`` first), it is checked in every state (``main.cpp``
  ``control_loop_checks``) and it starts expired at power-up (``watchdog_current_value_``
  is 0 in ``axis.hpp``). Expiry sets WATCHDOG_TIMER_EXPIRED and disarms if armed.
* **Errors.** Heartbeat's Axis_Error is ``active_errors | disarm_reason`` (0.6.10 DBC);
  Clear_Errors clears the active errors of the board (``odrv.clear_errors()``; each
  emulated drive is a single-axis board); the disarm reason stays until the next
  successful arm. A request for CLOSED_LOOP_CONTROL with active errors is refused
  (procedure result DISARMED); the calibration states are not modelled and are refused
  with INVALID_STATE.
* **Requests.** An RTR frame or an empty data frame (0.6 docs) for Heartbeat, Get_Error,
  Get_Encoder_Estimates, Get_Iq, Get_Bus_Voltage_Current and Get_Version is answered at
  once. Firmware below 0.6 does not answer Get_Version (0.5.x has no such message).
* **Node id 0x3F** is the unaddressed id of 0.6: no emulated axis may use it.
* Measured velocity comes from the plant (:meth:`EmulatedDrivePair.set_measured_velocity`)
  or, until the plant has reported once, from a first-order response with time constant
  ``velocity_time_constant_s``; position is its integral. Iq is the torque the wheel
  needs (load torque from the plant, :meth:`EmulatedDrivePair.set_load_torque`, plus the
  rotor's inertia times its acceleration) over the torque constant; the bus current is
  the mechanical power over the supply voltage (:meth:`EmulatedDrivePair.set_supply_voltage`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from can_paddles.protocol import (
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
    ProcedureResult,
    Rejection,
    Request,
    SetAxisState,
    SetControllerMode,
    SetInputVel,
    Side,
    check_node_id,
    split_arbitration_id,
)

__all__ = [
    "EmulatedDrive",
    "EmulatedDriveConfig",
    "EmulatedDrivePair",
    "RealTimeRunner",
    "Side",
]

logger = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class EmulatedDriveConfig:
    """Parameters of one emulated axis. Velocities and torques are motor side.

    Defaults are a factory drive's where ODrive has one (watchdog off); the SITL and a
    bench user set the watchdog explicitly.
    """

    vel_limit_rev_s: float = 50.0
    """Velocity limit, rev/s (``controller.config.vel_limit``; set for the paddle motors)."""
    vel_limit_tolerance: float = 1.2
    """Overspeed trips at this times the limit (``controller.config.vel_limit_tolerance``)."""
    enable_overspeed_error: bool = True
    """``controller.config.enable_overspeed_error``."""
    vel_ramp_rate_rev_s2: float = 100.0
    """Acceleration limit in VEL_RAMP, rev/s² (``controller.config.vel_ramp_rate``)."""
    velocity_time_constant_s: float = 0.02
    """Time constant of the internal first-order velocity response, s (no plant attached)."""
    watchdog_enabled: bool = False
    """``axis.config.enable_watchdog`` (factory: off)."""
    watchdog_timeout_s: float = 0.0
    """``axis.config.watchdog_timeout``, s; must be > 0 when the watchdog is enabled."""
    heartbeat_period_s: float = 0.1
    """``axis.config.can.heartbeat_msg_rate_ms`` / 1000."""
    encoder_period_s: float = 0.01
    """``axis.config.can.encoder_msg_rate_ms`` / 1000."""
    initial_control_mode: ControlMode = ControlMode.POSITION_CONTROL
    """ODrive's factory default; the driver switches it to VELOCITY_CONTROL."""
    initial_input_mode: InputMode = InputMode.PASSTHROUGH
    supply_voltage_v: float = 24.0
    """DC bus voltage reported by Get_Bus_Voltage_Current, V (settable at run time)."""
    torque_constant_nm_per_a: float = 0.04
    """``motor.config.torque_constant``, N·m/A (0.5.x default)."""
    rotor_inertia_kgm2: float = 1e-4
    """Motor-side inertia for the Iq of an acceleration, kg·m²."""
    firmware_version: tuple[int, int, int] = (0, 6, 11)
    """Reported by Get_Version; below (0, 6) the drive does not answer it, as 0.5.x."""
    hardware_version: tuple[int, int, int] = (0, 0, 0)
    """Hw_Version_Major/Minor/Variant of Get_Version (0.0.0: emulated)."""

    def __post_init__(self) -> None:
        for name in (
            "vel_limit_rev_s",
            "vel_limit_tolerance",
            "vel_ramp_rate_rev_s2",
            "heartbeat_period_s",
            "encoder_period_s",
            "supply_voltage_v",
            "torque_constant_nm_per_a",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        for name in ("velocity_time_constant_s", "rotor_inertia_kgm2", "watchdog_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if self.watchdog_enabled and self.watchdog_timeout_s <= 0:
            raise ValueError("watchdog_enabled needs watchdog_timeout_s > 0")
        for name in ("firmware_version", "hardware_version"):
            value = getattr(self, name)
            if len(value) != 3 or not all(isinstance(v, int) and 0 <= v <= 255 for v in value):
                raise ValueError(f"{name} must be three integers in 0..255, got {value!r}")


def _ramp(current: float, target: float, max_step: float) -> float:
    """Move ``current`` toward ``target`` by at most ``max_step``."""
    return current + max(-max_step, min(max_step, target - current))


def _first_order(current: float, target: float, dt_s: float, tau_s: float) -> float:
    """Exact discrete first-order lag step."""
    if tau_s <= 0.0:
        return target
    return target + (current - target) * math.exp(-dt_s / tau_s)


class EmulatedDrive:
    """One emulated ODrive axis (a single-axis board), no I/O. All times are simulated seconds."""

    def __init__(self, node_id: int, config: EmulatedDriveConfig | None = None) -> None:
        self.node_id = check_node_id(node_id)
        self.config = config or EmulatedDriveConfig()
        self.axis_state = AxisState.IDLE
        self.active_errors = AxisError.NONE
        self.disarm_reason = AxisError.NONE
        self.procedure_result = ProcedureResult.SUCCESS
        self.control_mode = self.config.initial_control_mode
        self.input_mode = self.config.initial_input_mode
        self.input_vel_rev_s = 0.0
        """Last Input_Vel received, rev/s; kept in every state (``controller.input_vel``)."""
        self.input_torque_ff_nm = 0.0
        self.vel_setpoint_rev_s = 0.0
        """Controller velocity set-point (after ramp and limit), rev/s; reset on arming."""
        self.vel_estimate_rev_s = 0.0
        self.pos_estimate_rev = 0.0
        self.plant_attached = False
        self.load_torque_nm = 0.0
        """Torque the wheel needs at the motor shaft, N·m (from the plant)."""
        self.supply_voltage_v = self.config.supply_voltage_v
        self.torque_nm = 0.0
        """Motor torque of the last step, N·m (0 unless closed loop)."""
        self.input_vel_count = 0
        """Set_Input_Vel messages accepted so far."""
        self.events: Counter[str] = Counter()
        """Per-axis event counts (rx_<Message>, vel_limited, arm_refused, watchdog_expired, ...)."""
        self._t_s: float | None = None
        self._last_feed_s: float | None = None
        """Time of the last frame addressed to this axis; None: never fed (expired at power-up)."""
        self._next_heartbeat_s: float | None = None
        self._next_encoder_s: float | None = None

    # --- observation ------------------------------------------------------------

    @property
    def closed_loop(self) -> bool:
        return self.axis_state == AxisState.CLOSED_LOOP_CONTROL

    @property
    def commanded_velocity_rev_s(self) -> float:
        """Velocity set-point for the wheel-motor model, rev/s; 0 unless closed loop."""
        return self.vel_setpoint_rev_s if self.closed_loop else 0.0

    @property
    def time_s(self) -> float | None:
        return self._t_s

    @property
    def axis_error(self) -> AxisError:
        """Heartbeat Axis_Error: ``active_errors | disarm_reason``."""
        return AxisError(self.active_errors | self.disarm_reason)

    @property
    def iq_a(self) -> float:
        """q-axis current for the torque of the last step, A."""
        return self.torque_nm / self.config.torque_constant_nm_per_a

    @property
    def bus_current_a(self) -> float:
        """DC bus current: mechanical power over supply voltage, A (losses not modelled)."""
        return self.torque_nm * TWO_PI * self.vel_estimate_rev_s / self.supply_voltage_v

    def heartbeat(self) -> Heartbeat:
        return Heartbeat(
            axis_error=int(self.axis_error),
            axis_state=self.axis_state,
            procedure_result=int(self.procedure_result),
            trajectory_done=True,
        )

    def encoder_estimates(self) -> EncoderEstimates:
        return EncoderEstimates(pos_rev=self.pos_estimate_rev, vel_rev_s=self.vel_estimate_rev_s)

    def errors(self) -> GetError:
        return GetError(active_errors=int(self.active_errors), disarm_reason=int(self.disarm_reason))

    def iq(self) -> GetIq:
        return GetIq(iq_setpoint_a=self.iq_a, iq_measured_a=self.iq_a)

    def bus_voltage_current(self) -> BusVoltageCurrent:
        return BusVoltageCurrent(bus_voltage_v=self.supply_voltage_v, bus_current_a=self.bus_current_a)

    def version(self) -> GetVersion | None:
        """Get_Version reply; None for firmware below 0.6 (0.5.x does not answer)."""
        fw = self.config.firmware_version
        if fw < (0, 6, 0):
            return None
        hw = self.config.hardware_version
        return GetVersion(2, hw[0], hw[1], hw[2], fw[0], fw[1], fw[2], 0)

    # --- input ------------------------------------------------------------------

    def set_measured_velocity(self, vel_rev_s: float) -> None:
        """Take the motor velocity from the plant, rev/s; non-finite values are counted and dropped."""
        if not math.isfinite(vel_rev_s):
            self.events["plant_non_finite"] += 1
            return
        self.plant_attached = True
        self.vel_estimate_rev_s = float(vel_rev_s)

    def set_load_torque(self, torque_nm: float) -> None:
        """Torque the wheel needs at the motor shaft, N·m; non-finite values are counted and dropped."""
        if not math.isfinite(torque_nm):
            self.events["plant_non_finite"] += 1
            return
        self.load_torque_nm = float(torque_nm)

    def set_supply_voltage(self, voltage_v: float) -> None:
        """DC supply voltage, V (> 0); other values are counted and dropped."""
        if not (math.isfinite(voltage_v) and voltage_v > 0):
            self.events["bad_supply_voltage"] += 1
            return
        self.supply_voltage_v = float(voltage_v)

    def feed_watchdog(self, t_s: float) -> None:
        """A frame addressed to this axis arrived at ``t_s`` (any content, even a malformed one)."""
        self._last_feed_s = t_s if self._last_feed_s is None else max(self._last_feed_s, t_s)

    def handle(self, payload: Payload | Request, t_s: float) -> list[Payload]:
        """Apply one received message at time ``t_s``; returns immediate replies.

        Feeds the watchdog, as every frame addressed to the axis does.
        """
        self.feed_watchdog(t_s)
        self.events[f"rx_{type(payload).__name__}"] += 1
        if isinstance(payload, SetInputVel):
            self.input_vel_rev_s = payload.vel_rev_s
            self.input_torque_ff_nm = payload.torque_ff_nm
            self.input_vel_count += 1
        elif isinstance(payload, SetAxisState):
            self._request_state(payload.requested_state)
        elif isinstance(payload, SetControllerMode):
            self.control_mode = payload.control_mode
            self.input_mode = payload.input_mode
        elif isinstance(payload, Estop):
            self._disarm(AxisError.ESTOP_REQUESTED)
        elif isinstance(payload, ClearErrors):
            self.active_errors = AxisError.NONE
            self.procedure_result = ProcedureResult.SUCCESS
            if payload.identify:
                self.events["identify"] += 1
        elif isinstance(payload, Request):
            reply = self._reply(payload.cmd_id)
            if reply is not None:
                return [reply]
            self.events["unanswered_request"] += 1
        else:  # a drive-to-master message from another drive: not for us
            self.events["ignored"] += 1
        return []

    def _reply(self, cmd_id: CmdId) -> Payload | None:
        if cmd_id == CmdId.GET_VERSION:
            return self.version()
        builders: dict[CmdId, Callable[[], Payload]] = {
            CmdId.HEARTBEAT: self.heartbeat,
            CmdId.GET_ERROR: self.errors,
            CmdId.GET_ENCODER_ESTIMATES: self.encoder_estimates,
            CmdId.GET_IQ: self.iq,
            CmdId.GET_BUS_VOLTAGE_CURRENT: self.bus_voltage_current,
        }
        build = builders.get(cmd_id)
        return None if build is None else build()

    # --- time -------------------------------------------------------------------

    def advance(self, t_s: float) -> list[Payload]:
        """Advance to ``t_s`` (s): watchdog, ramp, velocity, overspeed; returns the cyclic messages due."""
        if not math.isfinite(t_s):
            raise ValueError(f"time must be finite, got {t_s!r}")
        if self._t_s is None:
            self._t_s = t_s
            self._next_heartbeat_s = t_s
            self._next_encoder_s = t_s
        dt_s = max(0.0, t_s - self._t_s)
        self._t_s = max(self._t_s, t_s)
        cfg = self.config

        if cfg.watchdog_enabled and self._watchdog_expired(t_s):
            if not self.active_errors & AxisError.WATCHDOG_TIMER_EXPIRED:
                self.events["watchdog_expired"] += 1
            if self.closed_loop:
                self._disarm(AxisError.WATCHDOG_TIMER_EXPIRED)
            else:
                self.active_errors |= AxisError.WATCHDOG_TIMER_EXPIRED

        self._update_setpoint(dt_s)
        closed = self.axis_state == AxisState.CLOSED_LOOP_CONTROL  # self.closed_loop from here on
        vel_before = self.vel_estimate_rev_s
        if not self.plant_attached:
            self.vel_estimate_rev_s = _first_order(
                vel_before,
                self.vel_setpoint_rev_s if closed else 0.0,  # self.commanded_velocity_rev_s
                dt_s,
                cfg.velocity_time_constant_s,
            )
        vel = self.vel_estimate_rev_s
        self.pos_estimate_rev += vel * dt_s
        if closed:
            accel_rev_s2 = (vel - vel_before) / dt_s if dt_s > 0 else 0.0
            self.torque_nm = self.load_torque_nm + cfg.rotor_inertia_kgm2 * TWO_PI * accel_rev_s2
            if cfg.enable_overspeed_error and abs(vel) > cfg.vel_limit_tolerance * cfg.vel_limit_rev_s:
                self._disarm(AxisError.VELOCITY_LIMIT_VIOLATION)
        else:
            self.torque_nm = 0.0

        assert self._next_heartbeat_s is not None and self._next_encoder_s is not None
        out: list[Payload] = []
        if t_s >= self._next_heartbeat_s:
            out.append(self.heartbeat())
            self._next_heartbeat_s = self._next_due(self._next_heartbeat_s, cfg.heartbeat_period_s, t_s)
        if t_s >= self._next_encoder_s:
            out.append(self.encoder_estimates())
            self._next_encoder_s = self._next_due(self._next_encoder_s, cfg.encoder_period_s, t_s)
        return out

    def _watchdog_expired(self, t_s: float) -> bool:
        if not self.config.watchdog_enabled:
            return False
        return self._last_feed_s is None or t_s - self._last_feed_s > self.config.watchdog_timeout_s

    @staticmethod
    def _next_due(due_s: float, period_s: float, t_s: float) -> float:
        """Next deadline on the period grid; skips missed slots instead of bursting."""
        due_s += period_s
        if due_s <= t_s:
            due_s += period_s * math.ceil((t_s - due_s) / period_s + 1e-9)
        return due_s

    def _update_setpoint(self, dt_s: float) -> None:
        if not (self.closed_loop and self.control_mode == ControlMode.VELOCITY_CONTROL):
            self.vel_setpoint_rev_s = 0.0
            return
        target = self.input_vel_rev_s
        if self.input_mode == InputMode.VEL_RAMP:
            setpoint = _ramp(self.vel_setpoint_rev_s, target, self.config.vel_ramp_rate_rev_s2 * dt_s)
        else:
            setpoint = target
        limit = self.config.vel_limit_rev_s
        if abs(setpoint) > limit:  # "Never command a setpoint beyond its limit" (controller.cpp)
            self.events["vel_limited"] += 1
            setpoint = math.copysign(limit, setpoint)
        self.vel_setpoint_rev_s = setpoint

    def _request_state(self, state: AxisState) -> None:
        if state == AxisState.IDLE:
            self.axis_state = AxisState.IDLE
            self.procedure_result = ProcedureResult.SUCCESS
        elif state == AxisState.CLOSED_LOOP_CONTROL:
            if self.active_errors:
                self.procedure_result = ProcedureResult.DISARMED
                self.events["arm_refused"] += 1
                return
            if not self.closed_loop:
                self.vel_setpoint_rev_s = 0.0  # Controller::reset(); input_vel is kept
            self.axis_state = AxisState.CLOSED_LOOP_CONTROL
            self.procedure_result = ProcedureResult.SUCCESS
            self.disarm_reason = AxisError.NONE
        else:
            self.procedure_result = ProcedureResult.INVALID_STATE
            self.events["unsupported_state"] += 1

    def _disarm(self, reason: AxisError) -> None:
        """Raise ``reason`` and disarm (the path of Estop, watchdog and overspeed); Input_Vel is kept."""
        self.active_errors |= reason
        if self.closed_loop:
            self.disarm_reason = AxisError(self.disarm_reason | reason)
        self.axis_state = AxisState.IDLE
        self.vel_setpoint_rev_s = 0.0
        self.procedure_result = ProcedureResult.DISARMED


SideOrNode = Side | str | int


class EmulatedDrivePair:
    """The two paddle-wheel drives on one bus (node_ids[0] left, node_ids[1] right).

    :param bus: any python-can bus; only ``recv(timeout=0)`` and ``send`` are used.
    :param node_ids: ``(left, right)`` CANSimple node ids.
    :param config: one config for both axes, or ``(left_config, right_config)``.
    """

    def __init__(
        self,
        bus: can.BusABC,
        node_ids: Sequence[int] = (0, 1),
        config: EmulatedDriveConfig | Sequence[EmulatedDriveConfig] | None = None,
        codec: CanSimpleCodec | None = None,
    ) -> None:
        if len(node_ids) != 2 or node_ids[0] == node_ids[1]:
            raise ValueError(f"need two distinct node ids (left, right), got {node_ids!r}")
        for node in node_ids:
            check_node_id(node)
        configs = (
            (config, config) if config is None or isinstance(config, EmulatedDriveConfig) else tuple(config)
        )
        self.bus = bus
        self.codec = codec or CanSimpleCodec()
        self.drives: dict[int, EmulatedDrive] = {
            node: EmulatedDrive(node, cfg) for node, cfg in zip(node_ids, configs, strict=False)
        }
        self._side_nodes = {Side.LEFT: node_ids[0], Side.RIGHT: node_ids[1]}
        self.counters = CanFrameCounters()
        self._lock = threading.Lock()

    def drive(self, side_or_node: SideOrNode) -> EmulatedDrive:
        """The drive for ``"left"``/``"right"``/:class:`Side` or a node id."""
        if isinstance(side_or_node, int) and not isinstance(side_or_node, bool):
            return self.drives[side_or_node]
        assert isinstance(side_or_node, str)
        node = self._side_nodes.get(side_or_node)  # type: ignore[call-overload]  # "left" == Side.LEFT
        return self.drives[node if node is not None else self._side_nodes[Side(side_or_node)]]

    @property
    def left(self) -> EmulatedDrive:
        return self.drive(Side.LEFT)

    @property
    def right(self) -> EmulatedDrive:
        return self.drive(Side.RIGHT)

    # --- plant interface ----------------------------------------------------------

    def velocity_setpoint_rev_s(self, side_or_node: SideOrNode) -> float:
        """Commanded motor velocity for the wheel-motor model, rev/s (0 unless closed loop)."""
        return self.drive(side_or_node).commanded_velocity_rev_s

    def velocity_setpoints_rev_s(self) -> tuple[float, float]:
        """``(left, right)`` commanded motor velocities, rev/s."""
        return self.left.commanded_velocity_rev_s, self.right.commanded_velocity_rev_s

    def set_measured_velocity(self, side_or_node: SideOrNode, vel_rev_s: float) -> None:
        """Measured motor velocity from the plant, rev/s (reported in encoder estimates)."""
        self.drive(side_or_node).set_measured_velocity(vel_rev_s)

    def set_load_torque(self, side_or_node: SideOrNode, torque_nm: float) -> None:
        """Torque the wheel needs at the motor shaft, N·m (for Get_Iq and the bus current)."""
        self.drive(side_or_node).set_load_torque(torque_nm)

    def set_supply_voltage(self, voltage_v: float) -> None:
        """DC supply voltage of both drives, V (reported by Get_Bus_Voltage_Current)."""
        for drive in self.drives.values():
            drive.set_supply_voltage(voltage_v)

    def input_vel_count(self, side_or_node: SideOrNode) -> int:
        """Set_Input_Vel messages accepted by that drive so far (lockstep handshake)."""
        return self.drive(side_or_node).input_vel_count

    # --- time -----------------------------------------------------------------------

    def step(self, t_s: float, wait_s: float = 0.0) -> None:
        """Drain pending frames, advance both drives to ``t_s`` (s), send what is due.

        ``wait_s`` > 0 first blocks (wall clock, at most that long) for one frame when none
        is pending: a lockstep simulator waiting for the companion's wheel commands then
        sleeps on the bus instead of polling it.
        """
        with self._lock:
            if wait_s > 0.0:
                self._wait_one(t_s, wait_s)
            self._drain(t_s)
            for drive in self.drives.values():
                self._send(drive.node_id, drive.advance(t_s))

    def receive(self, t_s: float, wait_s: float = 0.0) -> None:
        """Handle the pending frames at ``t_s`` (s) without advancing the drives; ``wait_s`` > 0
        first blocks (wall clock) for one frame as :meth:`step` does. A lockstep simulator
        waiting for the companion's wheel commands calls this, then :meth:`step` once: the
        drives run their control loop once per instant, however the frames of that instant
        were spread over wake-ups."""
        with self._lock:
            if wait_s > 0.0:
                self._wait_one(t_s, wait_s)
            self._drain(t_s)

    def _wait_one(self, t_s: float, wait_s: float) -> None:
        try:
            msg = self.bus.recv(timeout=wait_s)
        except Exception:  # I/O edge: a broken bus must not kill the plant
            self.counters.rx_errors += 1
            logger.exception("CAN receive failed")
            return
        if msg is not None:
            self._handle_frame(msg, t_s)

    def _drain(self, t_s: float) -> None:
        while True:
            try:
                msg = self.bus.recv(timeout=0)
            except Exception:  # I/O edge: a broken bus must not kill the plant
                self.counters.rx_errors += 1
                logger.exception("CAN receive failed")
                return
            if msg is None:
                return
            self._handle_frame(msg, t_s)

    def _handle_frame(self, msg: can.Message, t_s: float) -> None:
        self.counters.rx += 1
        if not (msg.is_error_frame or msg.is_extended_id) and 0 <= msg.arbitration_id < (1 << 11):
            addressed = self.drives.get(split_arbitration_id(msg.arbitration_id)[0])
            if addressed is not None:  # ODrive feeds the watchdog before it looks at the command
                addressed.feed_watchdog(t_s)
        decoded = self.codec.decode(msg)
        if isinstance(decoded, Rejection):
            self.counters.rejected[decoded.reason.value] += 1
            logger.debug("rejected frame: %s", decoded.detail)
            return
        drive = self.drives.get(decoded.node_id)
        if drive is None:
            self.counters.ignored += 1
            return
        self._send(drive.node_id, drive.handle(decoded.payload, t_s))

    def _send(self, node_id: int, payloads: list[Payload]) -> None:
        for payload in payloads:
            try:
                self.bus.send(self.codec.encode(node_id, payload))
                self.counters.tx += 1
            except Exception:  # I/O edge; encode errors cannot happen for drive-built payloads
                self.counters.tx_errors += 1
                logger.exception("CAN send failed")


class RealTimeRunner:
    """Calls ``pair.step(clock() - t0)`` every ``period_s`` from a daemon thread.

    :param step: the function to call with elapsed time in s (e.g. ``pair.step``).
    :param period_s: loop period, s (1 ms default).
    :param clock: monotonic clock, s.
    """

    def __init__(
        self,
        step: Callable[[float], None],
        period_s: float = 0.001,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._step = step
        self.period_s = period_s
        self._clock = clock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def start(self) -> RealTimeRunner:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="emulated-drives", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        t0 = self._clock()
        next_s = t0
        try:
            while not self._stop.is_set():
                self._step(self._clock() - t0)
                next_s += self.period_s
                delay = next_s - self._clock()
                if delay < -10 * self.period_s:  # fell behind: do not try to catch up
                    next_s = self._clock()
                self._stop.wait(max(0.0, delay))
        except BaseException as exc:  # surfaced through .error and the log
            self.error = exc
            logger.exception("real-time runner stopped")

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def __enter__(self) -> RealTimeRunner:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
