"""PX4 stand-in: the autopilot side of the companion link, driven by an injected time.

No threads and no clock of its own: :meth:`Px4StandIn.step` takes the time ``t_s`` [s] (the
simulated time in lockstep, the paced wall time in real time), drains every endpoint
(non-blocking), dispatches what arrived to the commander (:mod:`.commander`, pure), the
parameters (:mod:`.params`), FTP (:mod:`.ftp`) and the outputs (:mod:`.outputs`), and sends
the streams due at ``t_s`` (:mod:`.streams`, :mod:`.messages`). The offboard-loss timer, the
stream schedules and ``time_boot_ms`` all run on ``t_s``. Where the stand-in differs from PX4
is listed in docs/px4-standin.md.
"""

from __future__ import annotations

import contextlib
import logging
import math
import select
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge.connection import MavLinkCounters, MavMessage
from mavlink_bridge.links import Transport
from mavlink_bridge.profiles import SetpointProfile, clamp, decode_actuator_values
from mavlink_bridge.px4_modes import Px4MainMode, Px4Mode
from mavlink_bridge.signing import SigningConfig

from . import commander as cmd
from . import ftp
from . import messages as enc
from .endpoints import (
    Endpoint,
    UdpEndpointConfig,
    check_bind_hosts,
    close_endpoint,
    make_endpoint,
    serial_transport,
    tcp_transport,
    udp_transport,
)
from .mixer import sitl_airframe_params
from .outputs import ZERO4, ActuatorSetLatch, RateLoop
from .params import (
    COM_DISARM_PRFLT,
    COM_OBL_ACT,
    COM_OBL_RC_ACT,
    COM_OF_LOSS_T,
    ParamStore,
    ParamValue,
    decode_param_value,
    default_specs,
    encode_param_value,
    param_id_text,
)
from .state import SAFE_BODY_RATE_RAD_S, ActuatorRequest, StandInCounters
from .streams import ONBOARD_DEFAULT_RATES_HZ, STREAMABLE_IDS, StreamSchedule
from .telemetry import VehicleTelemetry, is_finite_telemetry

__all__ = ["Px4StandIn", "Px4StandInConfig", "UdpEndpointConfig", "version_code"]

log = logging.getLogger(__name__)
M = mavlink

INT32_MAX = 2**31 - 1  # MESSAGE_INTERVAL.interval_us is an int32 (a huge requested interval is clamped)
PARAM_MESSAGE_IDS = frozenset(
    {M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ, M.MAVLINK_MSG_ID_PARAM_SET}
)
#: Messages that command the vehicle: subject to ``Px4StandInConfig.command_sources``.
CONTROL_MESSAGE_IDS = frozenset(
    {
        M.MAVLINK_MSG_ID_COMMAND_LONG,
        M.MAVLINK_MSG_ID_COMMAND_INT,
        M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
        M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        M.MAVLINK_MSG_ID_PARAM_SET,
    }
)
RATES_IGNORE_MASK = (
    M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
ROLL_PITCH_RATE_IGNORE = (
    M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
)
MAV_TYPE_ONBOARD_CONTROLLER = 18


def version_code(version: tuple[int, int, int]) -> int:
    """(1, 14, 0) -> 114."""
    return version[0] * 100 + version[1]


@dataclass(frozen=True)
class Px4StandInConfig:
    """Stand-in configuration. Ports 0 = ephemeral. Times in seconds (on the injected clock)."""

    onboard_udp: UdpEndpointConfig | None = field(default_factory=lambda: UdpEndpointConfig(14580, 14540))
    gcs_udp: UdpEndpointConfig | None = field(default_factory=lambda: UdpEndpointConfig(18570, 14550))
    tcp_port: int | None = None
    tcp_bind_host: str = "127.0.0.1"
    serial_link_path: str | None = None  # e.g. "/tmp/cdr-telem2": symlink to the pty's companion end
    px4_version: tuple[int, int, int] = (1, 14, 0)
    sysid: int = 1
    compid: int = 1
    com_of_loss_t_s: float = 1.0
    com_obl_rc_act: int = 0
    #: Estimator settling after boot [s]: arming is refused before it (PX4 SITL: ≈ 25 s).
    estimator_settle_s: float = cmd.PX4_SITL_SETTLE_S
    #: Parameter values set at boot over PX4's defaults and the SITL airframe's rotor geometry
    #: (``mixer.sitl_airframe_params``), e.g. ``mixer.airframe_params(robot)``; PX4 names.
    param_overrides: Mapping[str, ParamValue] = field(default_factory=dict)
    rate_loop_hz: float = 250.0  # PX4's rate loop (gyro) rate
    estimator_rate_hz: float = 250.0  # attitude topic rate: bounds ATTITUDE (PX4 SITL, SIH: 250 Hz)
    stream_rates_hz: Mapping[int, float] = field(default_factory=lambda: dict(ONBOARD_DEFAULT_RATES_HZ))
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    signing: SigningConfig | None = None  # MAVLink 2 signing on every endpoint (None = off)
    # Systems whose commands, setpoints and PARAM_SETs are obeyed (None = any, as PX4);
    # e.g. (1, 255): the companion's system and the GCS. Others are ignored and counted.
    command_sources: tuple[int, ...] | None = None
    # Endpoints bind loopback; any other bind address is refused unless this is set.
    allow_non_loopback: bool = False

    def bind_hosts(self) -> list[str]:
        """Addresses the configured UDP/TCP endpoints would bind."""
        hosts = [udp.bind_host for udp in (self.onboard_udp, self.gcs_udp) if udp is not None]
        return hosts + ([self.tcp_bind_host] if self.tcp_port is not None else [])


class Px4StandIn:
    """Emulated PX4 (sysid 1, compid 1) over UDP, TCP and a pty serial link."""

    def __init__(self, config: Px4StandInConfig | None = None) -> None:
        config = config if config is not None else Px4StandInConfig()
        self.config = config
        self.counters = StandInCounters()
        overrides: dict[str, ParamValue] = sitl_airframe_params(config.px4_version)
        overrides[COM_OF_LOSS_T] = config.com_of_loss_t_s
        overrides[COM_OBL_RC_ACT] = config.com_obl_rc_act
        overrides.update(config.param_overrides)
        self.params = ParamStore(default_specs(config.px4_version), overrides)
        self.settings = cmd.CommanderSettings(config.px4_version, config.estimator_settle_s)
        self.state = cmd.boot(self.settings)
        self.endpoints: dict[str, Endpoint] = {}
        self._open_endpoints()
        self.t_s = 0.0
        self._last_setpoint_t: float | None = None  # last offboard signal (any kind)
        self._offboard_kind: str | None = None  # "rates", "attitude", "position", "actuator"
        self._rates: tuple[tuple[float, float, float], float] | None = None
        self._legacy_controls: tuple[float, float, float, float] | None = None
        self._actuator_set = ActuatorSetLatch(skip_non_finite=config.px4_version[:2] >= (1, 15))
        self.rate_loop = RateLoop(self.params, config.rate_loop_hz)
        self._companion_hb_t: float | None = None
        self.companion_lost = False
        self.status_texts: list[tuple[float, str]] = []
        self._telemetry = VehicleTelemetry()
        self._telemetry_ok = True
        self._thrust_sp = 0.0
        self._rotor: tuple[float, float, float, float] = ZERO4
        self._profile: SetpointProfile | None = None
        self._commander_params: tuple[int, cmd.CommanderParams] | None = None
        self._request = self._compute_request(0.0)

    # --- endpoints ------------------------------------------------------------------------
    def _open_endpoints(self) -> None:
        c = self.config
        check_bind_hosts(c.bind_hosts(), c.allow_non_loopback)

        def add(name: str, transport: Transport, **extra: Any) -> None:
            topic_hz = {
                M.MAVLINK_MSG_ID_ATTITUDE: c.estimator_rate_hz,
                M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: c.estimator_rate_hz,
            }
            schedule = StreamSchedule(c.stream_rates_hz, topic_hz)
            self.endpoints[name] = make_endpoint(
                name, transport, c.sysid, c.compid, c.signing, schedule, **extra
            )

        for name, udp in (("onboard", c.onboard_udp), ("gcs", c.gcs_udp)):
            if udp is not None:
                add(name, udp_transport(udp))
        if c.tcp_port is not None:
            add("tcp", tcp_transport(c.tcp_bind_host, c.tcp_port))
        if c.serial_link_path is not None:
            transport, slave, path = serial_transport(c.serial_link_path)
            add("serial", transport, pty_slave_fd=slave, pty_path=path)

    def udp_port(self, name: str) -> int:
        """Actual local port of a UDP endpoint ("onboard" or "gcs")."""
        return int(self.endpoints[name].connection.transport.local_address[1])  # type: ignore[attr-defined]

    @property
    def tcp_port(self) -> int:
        return int(self.endpoints["tcp"].connection.transport.local_address[1])  # type: ignore[attr-defined]

    @property
    def serial_path(self) -> str | None:
        ep = self.endpoints.get("serial")
        return None if ep is None else ep.pty_path

    def link_counters(self) -> dict[str, MavLinkCounters]:
        return {name: ep.connection.counters for name, ep in self.endpoints.items()}

    # --- public state ---------------------------------------------------------------------
    @property
    def px4_version(self) -> tuple[int, int, int]:
        return self.config.px4_version

    @property
    def legacy_actuator_supported(self) -> bool:
        return self.px4_version[:2] < (1, 14)

    @property
    def armed(self) -> bool:
        return self.state.armed

    @property
    def mode(self) -> Px4Mode:
        return self.state.mode

    @property
    def failsafe_active(self) -> bool:
        return self.state.failsafe

    @property
    def flying_offboard(self) -> bool:
        """Armed in OFFBOARD, no failsafe: the companion's set-points drive the outputs."""
        return self.state.armed and self._offboard_active()

    @property
    def actuator_request(self) -> ActuatorRequest:
        return self._request

    @property
    def setpoints_received(self) -> int:
        return self.counters.setpoints_received

    def commander_params(self) -> cmd.CommanderParams:
        p = self.params
        cached = self._commander_params
        if cached is not None and cached[0] == p.version:
            return cached[1]
        params = cmd.CommanderParams(
            com_of_loss_t_s=p.get_float(COM_OF_LOSS_T, 1.0),
            com_obl_rc_act=int(p.get_float(COM_OBL_RC_ACT, 0.0)),
            com_obl_act=int(p.get_float(COM_OBL_ACT, 0.0)),
            com_disarm_prflt_s=p.get_float(COM_DISARM_PRFLT, 10.0),
        )
        self._commander_params = (p.version, params)
        return params

    # --- the step -------------------------------------------------------------------------
    def step(self, t_s: float, telemetry: VehicleTelemetry) -> ActuatorRequest:
        """Advance to time ``t_s`` [s] with the plant's ``telemetry``: receive, then transmit."""
        request = self.receive(t_s, telemetry)
        self.transmit()
        return request

    def receive(self, t_s: float, telemetry: VehicleTelemetry) -> ActuatorRequest:
        """Drain all endpoints at ``t_s`` [s], run the commander and the outputs."""
        self.t_s = float(t_s)
        if telemetry is self._telemetry and self._telemetry_ok:
            telemetry_ok = True  # the same (immutable) sample again, already checked
        elif is_finite_telemetry(telemetry):
            self._telemetry = telemetry
            telemetry_ok = True
        else:
            self.counters.telemetry_non_finite += 1
            telemetry_ok = False
        self._drain_all()
        self._update_commander()
        self._run_outputs()
        self._request = self._compute_request(self.t_s)
        self._telemetry_ok = telemetry_ok
        return self._request

    def transmit(self) -> dict[str, list[int]]:
        """Send every stream due at the time of the last :meth:`receive`; the ids sent, per endpoint.

        ``step`` = ``receive`` + ``transmit``. A lockstep simulator calls them apart to act
        on a mode change (e.g. start its physics) before the telemetry of that instant goes out.
        """
        sent: dict[str, list[int]] = {}
        for name, ep in self.endpoints.items():
            # ATTITUDE last: a companion that runs a control cycle per ATTITUDE then has the
            # position (and everything else) of the same instant when it does.
            due = sorted(ep.schedule.due(self.t_s), key=lambda m: m == M.MAVLINK_MSG_ID_ATTITUDE)
            for msg_id in due:
                if self._telemetry_ok or msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
                    self._send_stream(ep, msg_id)
                    sent.setdefault(name, []).append(msg_id)
        return sent

    def restart_streams(self, t_s: float) -> None:
        """Restart every enabled stream's period at ``t_s`` (phase-align them, for lockstep)."""
        for ep in self.endpoints.values():
            ep.schedule.restart(t_s)

    def drain(self) -> None:
        """Handle what arrived on every endpoint at the time of the last :meth:`receive`
        (counts setpoints, answers commands); the commander and the outputs run at the next
        :meth:`receive`."""
        self._drain_all()

    def wait_for_setpoints(self, after_count: int, timeout_s: float) -> bool:
        """Block (select on all endpoints) until more than ``after_count`` setpoints arrived;
        handles what arrives at the current time. ``timeout_s`` is wall time: it only detects
        a peer that has stopped answering (lockstep)."""
        deadline = time.monotonic() + timeout_s
        while self.counters.setpoints_received <= after_count:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            fds = [fd for ep in self.endpoints.values() for fd in ep.connection.transport.fileno_list()]
            with contextlib.suppress(OSError, ValueError):
                select.select(fds, [], [], min(remaining, 0.05))
            self._drain_all()
        self._update_commander()
        self._run_outputs(direct_only=True)
        self._request = self._compute_request(self.t_s)
        return True

    def close(self) -> None:
        for ep in self.endpoints.values():
            close_endpoint(ep, self.config.serial_link_path)

    # --- receive --------------------------------------------------------------------------
    def _drain_all(self) -> None:
        for ep in self.endpoints.values():
            for msg in ep.connection.poll():
                try:
                    self._handle(ep, msg)
                except Exception:
                    self.counters.handler_errors += 1
                    log.exception("handler failed for %s", msg.get_type())

    def _for_us(self, target_system: int, target_component: int, allow_broadcast: bool = True) -> bool:
        sys_ok = target_system == self.config.sysid or (allow_broadcast and target_system == 0)
        comp_ok = target_component in (self.config.compid, 0)
        return sys_ok and comp_ok

    def _source_allowed(self, msg: MavMessage) -> bool:
        sources = self.config.command_sources
        return sources is None or msg.get_srcSystem() in sources

    def _handle(self, ep: Endpoint, msg: MavMessage) -> None:
        msg_id = msg.get_msgId()
        if msg_id in CONTROL_MESSAGE_IDS and not self._source_allowed(msg):
            if msg_id in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
                self.counters.commands_foreign_source += 1
            elif msg_id in PARAM_MESSAGE_IDS:
                self.counters.params_foreign_source += 1
            else:
                self.counters.setpoints_foreign_source += 1
            return
        if msg_id == M.MAVLINK_MSG_ID_COMMAND_LONG:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self._handle_command(ep, msg, msg.command, p)
        elif msg_id == M.MAVLINK_MSG_ID_COMMAND_INT:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
            self._handle_command(ep, msg, msg.command, p)
        elif msg_id == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            self._handle_attitude_target(msg)
        elif msg_id == M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
            self._handle_actuator_control_target(msg)
        elif msg_id == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if not self._for_us(msg.target_system, msg.target_component, allow_broadcast=False):
                self.counters.setpoints_foreign_target += 1
                return
            self.counters.setpoints_unsupported += 1  # keeps OFFBOARD alive like PX4, drives nothing here
            self._note_signal("position")
        elif msg_id in PARAM_MESSAGE_IDS:
            self._handle_param(ep, msg)
        elif msg_id == M.MAVLINK_MSG_ID_TIMESYNC:
            self.counters.timesync_received += 1
            if msg.tc1 == 0:
                ep.connection.send(ep.connection.mav.timesync_encode(int(self.t_s * 1e9), msg.ts1))
        elif msg_id == M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL:
            self._handle_ftp(ep, msg)
        elif msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            self.counters.messages_unhandled += 1
            if msg.type == MAV_TYPE_ONBOARD_CONTROLLER:
                self._companion_hb_t = self.t_s
                if self.companion_lost:
                    self.companion_lost = False
                    self._status_text(M.MAV_SEVERITY_INFO, "Connection to mission computer regained")
        else:
            self.counters.messages_unhandled += 1

    def _handle_ftp(self, ep: Endpoint, msg: MavMessage) -> None:
        self.counters.messages_unhandled += 1
        if msg.target_system not in (0, self.config.sysid) or msg.target_component not in (
            0,
            self.config.compid,
        ):
            return
        reply = ftp.answer(msg.payload)
        if reply is not None:
            ep.connection.send(
                ep.connection.mav.file_transfer_protocol_encode(
                    0, msg.get_srcSystem(), msg.get_srcComponent(), reply
                )
            )

    # --- setpoints ------------------------------------------------------------------------
    def _note_signal(self, kind: str) -> None:
        """An offboard_control_mode publication (what keeps OFFBOARD alive)."""
        self._last_setpoint_t = self.t_s
        self._offboard_kind = kind

    def _accept_setpoint(self) -> None:
        self.counters.setpoints_received += 1

    def _handle_attitude_target(self, msg: MavMessage) -> None:
        if not self._for_us(msg.target_system, msg.target_component, allow_broadcast=False):
            self.counters.setpoints_foreign_target += 1
            return
        rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        values = (*rates, msg.thrust, *tuple(msg.q))
        if not all(math.isfinite(v) for v in values):
            self.counters.setpoints_non_finite += 1
            return
        mask = msg.type_mask
        if not (mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE):
            self.counters.setpoints_unsupported += 1  # attitude setpoints: PX4 accepts, not emulated here
            self._note_signal("attitude")
            return
        if mask & ROLL_PITCH_RATE_IGNORE:
            # PX4 (mavlink_receiver.cpp): no body-rate publication, no offboard signal.
            self.counters.setpoints_unsupported += 1
            return
        thrust = 0.0 if mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE else clamp(msg.thrust, 0.0, 1.0)
        yaw = 0.0 if mask & M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE else float(rates[2])
        self._rates = ((float(rates[0]), float(rates[1]), yaw), thrust)
        self._accept_setpoint()
        self._note_signal("rates")

    def _handle_actuator_control_target(self, msg: MavMessage) -> None:
        if not self._for_us(msg.target_system, msg.target_component, allow_broadcast=False):
            self.counters.setpoints_foreign_target += 1
            return
        if not self.legacy_actuator_supported:
            self.counters.setpoints_ignored_version += 1  # removed in PX4 v1.14
            return
        if not all(math.isfinite(v) for v in msg.controls):
            self.counters.setpoints_non_finite += 1
            return
        self._note_signal("actuator")  # any group, any mode (mavlink_receiver.cpp)
        if msg.group_mlx != 0:
            self.counters.setpoints_unsupported += 1
            return
        self._legacy_controls = decode_actuator_values(msg.controls)
        self._accept_setpoint()

    # --- commands -------------------------------------------------------------------------
    def _ack(self, ep: Endpoint, msg: MavMessage, command: int, result: int) -> None:
        if result == M.MAV_RESULT_UNSUPPORTED:
            self.counters.commands_unsupported += 1
        elif result != M.MAV_RESULT_ACCEPTED:
            self.counters.commands_denied += 1
        ep.connection.send(
            ep.connection.mav.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _status_text(self, severity: int, text: str) -> None:
        """STATUSTEXT on the GCS link only: PX4 SITL's onboard link delivered none (v1.15.2,
        tests/px4_conformance); kept in :attr:`status_texts` for every link's observer."""
        self.status_texts.append((self.t_s, text))
        del self.status_texts[:-50]
        for name, ep in self.endpoints.items():
            if name == "gcs":
                ep.connection.send(ep.connection.mav.statustext_encode(severity, text.encode("ascii")[:50]))

    def _handle_command(self, ep: Endpoint, msg: MavMessage, command: int, p: tuple[float, ...]) -> None:
        if msg.target_system != self.config.sysid or msg.target_component not in (self.config.compid, 0):
            # PX4 acks a command for another system FAILED; target_system 0 is rejected too.
            self.counters.commands_foreign_target += 1
            self._ack(ep, msg, command, M.MAV_RESULT_FAILED)
            return
        self.counters.commands_received += 1
        flying = self.flying_offboard
        followups: list[int] = []
        result: int | None
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._cmd_arm(p)
        elif command == M.MAV_CMD_DO_SET_MODE:
            self.state, answer = cmd.request_mode(
                self.state,
                self.settings,
                self.commander_params(),
                self.t_s,
                p[0],
                p[1],
                p[2],
                self._last_setpoint_t,
            )
            result = answer.result
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id = int(p[0]) if math.isfinite(p[0]) else -1
            ok = msg_id != M.MAVLINK_MSG_ID_HEARTBEAT and ep.schedule.set_interval_us(msg_id, p[1], self.t_s)
            result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED
        elif command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p[0]) if math.isfinite(p[0]) and 0 <= p[0] <= 0xFFFF else -1
            if msg_id < 0:
                result = M.MAV_RESULT_FAILED
            else:
                # PX4: MESSAGE_INTERVAL before the ack; 0 for a stream it does not send, never -1.
                interval = ep.schedule.interval_s(msg_id) if msg_id in STREAMABLE_IDS else math.inf
                interval_us = 0 if math.isinf(interval) else min(round(interval * 1e6), INT32_MAX)
                ep.connection.send(ep.connection.mav.message_interval_encode(msg_id, interval_us))
                result = M.MAV_RESULT_ACCEPTED
        elif command in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = (
                M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
                if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
                else (int(p[0]) if math.isfinite(p[0]) else -1)
            )
            supported = msg_id in STREAMABLE_IDS or msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            result = M.MAV_RESULT_ACCEPTED if supported else M.MAV_RESULT_UNSUPPORTED
            if supported:
                followups.append(msg_id)
        elif command == M.MAV_CMD_DO_SET_ACTUATOR:
            result = self._cmd_set_actuator(p)
        else:
            result = M.MAV_RESULT_UNSUPPORTED
        if flying and self.state.armed and not self.flying_offboard:
            self.counters.offboard_exits_commanded += 1
        if result is not None:
            self._ack(ep, msg, command, result)
        for msg_id in followups:
            self._send_stream(ep, msg_id)
        self._request = self._compute_request(self.t_s)

    def _cmd_arm(self, p: tuple[float, ...]) -> int:
        if p[0] == 1.0:
            self.state, answer = cmd.request_arm(
                self.state,
                self.settings,
                self.commander_params(),
                self.t_s,
                self._last_setpoint_t,
                force=p[1] == cmd.ARM_FORCE_MAGIC,
            )
            if answer.result == M.MAV_RESULT_ACCEPTED:
                self.rate_loop.reset()
            if answer.text:
                self._status_text(M.MAV_SEVERITY_CRITICAL, answer.text)
            return answer.result
        if p[0] == 0.0:
            self.counters.disarm_commands += 1
            self.state, answer = cmd.request_disarm(self.state, self.t_s)
            return answer.result
        return int(M.MAV_RESULT_DENIED)

    def _cmd_set_actuator(self, p: tuple[float, ...]) -> int | None:
        version = self.px4_version
        if version[:2] < (1, 14):
            # 1.13 commander acks it ACCEPTED; it drives outputs only with SYS_CTRL_ALLOC = 1,
            # which the stand-in does not emulate.
            return int(M.MAV_RESULT_ACCEPTED)
        ack: int | None = None if version[:3] == (1, 14, 0) else int(M.MAV_RESULT_ACCEPTED)
        if not math.isfinite(p[6]) or int(p[6]) != 0:
            return ack  # only actuator set 1-6 (index 0) drives the actuator-set functions here
        self.counters.setpoints_from_commands += 1  # the command is also counted as a setpoint outcome
        if not all(math.isfinite(v) for v in p[:4]):
            self.counters.setpoints_non_finite += 1
        else:
            self._accept_setpoint()
        self._actuator_set.store(p[:4])
        self._apply_direct_outputs()
        return ack

    # --- params ---------------------------------------------------------------------------
    def _send_param(self, ep: Endpoint, name: str) -> None:
        spec = self.params.spec(name)
        assert spec is not None
        ep.connection.send(
            ep.connection.mav.param_value_encode(
                name.encode("ascii"),
                encode_param_value(self.params.get(name), spec.param_type),
                spec.param_type,
                len(self.params),
                self.params.index(name),
            )
        )

    def _handle_param(self, ep: Endpoint, msg: MavMessage) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters.params_foreign_target += 1
            return
        self.counters.params_received += 1
        msg_id = msg.get_msgId()
        if msg_id == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            for name in self.params.names():
                self._send_param(ep, name)
            return
        if msg_id == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            names = self.params.names()
            if msg.param_index >= 0:
                if msg.param_index < len(names):
                    self._send_param(ep, names[msg.param_index])
                return
            name = param_id_text(msg.param_id)
            if self.params.spec(name) is not None:
                self._send_param(ep, name)
            return
        name = param_id_text(msg.param_id)
        spec = self.params.spec(name)
        if spec is None:
            return
        taken = self.params.set(name, decode_param_value(msg.param_value, spec.param_type))
        if taken and name.startswith(("MC_", "CA_", "IMU_", "THR_MDL")):
            self.rate_loop.reload()
        self._send_param(ep, name)

    # --- commander and outputs ------------------------------------------------------------
    def _update_commander(self) -> None:
        before = self.state
        thrust = 0.0  # the land detector's throttle: the rate setpoint's, or ≤ 1.13 actuator_controls_0[3]
        if self._offboard_active():
            if self.legacy_actuator_supported and self._legacy_controls is not None:
                thrust = 2.0 * self._legacy_controls[3] - 1.0
            elif self._rates is not None:
                thrust = self._rates[1]
        self.state = cmd.update(
            self.state, self.settings, self.commander_params(), self.t_s, self._last_setpoint_t, thrust
        )
        if self.state.failsafe and not before.failsafe:
            self.counters.failsafes += 1
            log.warning("offboard signal lost: failsafe, mode %s", self.state.mode)
            self._status_text(M.MAV_SEVERITY_CRITICAL, "Failsafe activated: No offboard signal")
        if before.armed and not self.state.armed and self.state.disarm_reason:
            self._status_text(M.MAV_SEVERITY_INFO, f"Disarmed: {self.state.disarm_reason}")
        self._watch_companion()

    def _watch_companion(self) -> None:
        limit = self.params.get_float("COM_OBC_LOSS_T", 5.0)
        if (
            self._companion_hb_t is not None
            and not self.companion_lost
            and self.t_s - self._companion_hb_t > limit
        ):
            self.companion_lost = True
            self._status_text(M.MAV_SEVERITY_CRITICAL, "Connection to mission computer lost")

    def _offboard_active(self) -> bool:
        return self.state.mode.main == Px4MainMode.OFFBOARD and not self.state.failsafe

    def _run_outputs(self, direct_only: bool = False) -> None:
        """Advance the rate loop (on its own schedule) and update what the outputs drive."""
        if direct_only:
            self._apply_direct_outputs()
            return
        v = self._telemetry
        gyro = (v.rollspeed_rad_s, v.pitchspeed_rad_s, v.yawspeed_rad_s)
        rate_sp, thrust = SAFE_BODY_RATE_RAD_S, 0.0
        if self._offboard_active() and self._rates is not None:
            rate_sp, thrust = self._rates
        landed = not (self.state.armed and self.state.took_off)
        if self.state.armed:
            self.rate_loop.step(self.t_s, gyro, rate_sp, thrust, landed)
        self._thrust_sp = thrust
        self._apply_direct_outputs()

    def _apply_direct_outputs(self) -> None:
        state = self.state
        profile: SetpointProfile | None = None
        if cmd.outputs_locked(state):
            rotor = ZERO4
        elif self.legacy_actuator_supported and self._legacy_controls is not None:
            profile = SetpointProfile.ACTUATOR_LEGACY
            rotor = (
                self._legacy_controls
                if self._offboard_active()
                else self.rate_loop.passthrough(self._thrust_sp)
            )
        elif self._actuator_set.values is not None:
            profile, rotor = SetpointProfile.ACTUATOR_SET, self._actuator_set.outputs()
        else:
            rotor = self.rate_loop.motors
            if self._offboard_active() and self._rates is not None:
                profile = SetpointProfile.RATES
        self._rotor = rotor
        self._profile = profile

    def _compute_request(self, t_s: float) -> ActuatorRequest:
        rates, thrust = SAFE_BODY_RATE_RAD_S, 0.0
        if self._profile is SetpointProfile.RATES and self._rates is not None:
            rates, thrust = self._rates
        return ActuatorRequest(
            t_s=t_s,
            armed=self.state.armed,
            mode=self.state.mode,
            failsafe_active=self.state.failsafe,
            profile=self._profile,
            rotor_cmd_norm=self._rotor,
            body_rate_sp_rad_s=rates,
            thrust_sp_norm=thrust,
            last_setpoint_t_s=self._last_setpoint_t,
            setpoints_received=self.counters.setpoints_received,
        )

    # --- send -----------------------------------------------------------------------------
    def _send_stream(self, ep: Endpoint, msg_id: int) -> None:
        mav, t, v, r = ep.connection.mav, self.t_s, self._telemetry, self._request
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            msg = enc.heartbeat_fields(
                mav,
                self.state.mode,
                self.state.armed,
                cmd.system_status(self.state, self.settings),
                self._offboard_kind,
            )
        elif msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            msg = enc.sys_status(mav)
        elif msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            msg = enc.extended_sys_state(mav, self.state.armed)
        elif msg_id == M.MAVLINK_MSG_ID_ATTITUDE:  # the four most frequent: from their values
            ep.connection.send_values(M.MAVLink_attitude_message, enc.attitude_values(t, v))
            return
        elif msg_id == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            ep.connection.send_values(
                M.MAVLink_attitude_quaternion_message, enc.attitude_quaternion_values(t, v)
            )
            return
        elif msg_id == M.MAVLINK_MSG_ID_HIGHRES_IMU:
            ep.connection.send_values(M.MAVLink_highres_imu_message, enc.highres_imu_values(t, v))
            return
        elif msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            ep.connection.send_values(
                M.MAVLink_local_position_ned_message, enc.local_position_ned_values(t, v)
            )
            return
        elif msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            c = self.config
            msg = enc.home_position(mav, t, c.home_lat_deg, c.home_lon_deg, c.home_alt_m)
        elif msg_id == M.MAVLINK_MSG_ID_TIMESYNC:
            msg = enc.timesync_beacon(mav, t)
        elif msg_id == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            msg = enc.servo_output_raw(mav, t, r)
        elif msg_id == M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS:
            msg = enc.actuator_output_status(mav, t, r)
        elif msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            msg = enc.autopilot_version(
                mav, self.px4_version, self.legacy_actuator_supported, uid=0x4344520001
            )
        else:
            return
        ep.connection.send(msg)
