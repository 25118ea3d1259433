"""What the stand-in applies, as typed values for the plant."""

from __future__ import annotations

from dataclasses import dataclass

from mavlink_bridge.profiles import SetpointProfile
from mavlink_bridge.px4_modes import Px4Mode

SAFE_ROTOR_CMD_NORM = (0.0, 0.0, 0.0, 0.0)
SAFE_BODY_RATE_RAD_S = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ActuatorRequest:
    """Outputs the emulated PX4 applies at time ``t_s`` [s].

    ``rotor_cmd_norm``: outputs 1-4 in [0, 1], PX4's motor order, as PX4 drives them
    (``sitl_plant.px4.outputs``): zero when disarmed or in Terminate/Lockdown; otherwise
    latched DO_SET_ACTUATOR values (any mode, failsafe included), pass-through controls (≤ 1.13),
    or PX4's rate loop and allocation. ``profile``: the companion's profile driving them (None
    when PX4 drives them on its own). ``body_rate_sp_rad_s`` (roll, pitch, yaw; body FRD) and
    ``thrust_sp_norm`` [0, 1]: the ``rates`` set-point in use (zero otherwise).
    """

    t_s: float
    armed: bool
    mode: Px4Mode
    failsafe_active: bool
    profile: SetpointProfile | None
    rotor_cmd_norm: tuple[float, float, float, float] = SAFE_ROTOR_CMD_NORM
    body_rate_sp_rad_s: tuple[float, float, float] = SAFE_BODY_RATE_RAD_S
    thrust_sp_norm: float = 0.0
    last_setpoint_t_s: float | None = None
    setpoints_received: int = 0

    @property
    def main_mode(self) -> int:
        return self.mode.main

    @property
    def sub_mode(self) -> int:
        return self.mode.sub


@dataclass
class StandInCounters:
    """Everything the stand-in refused or ignored, by reason."""

    setpoints_received: int = 0  # valid setpoint messages (any profile)
    setpoints_non_finite: int = 0  # NaN/inf: rejected, never applied
    setpoints_foreign_target: int = 0  # addressed to another system
    setpoints_ignored_version: int = 0  # SET_ACTUATOR_CONTROL_TARGET when emulating >= v1.14
    setpoints_unsupported: int = 0  # kinds the stand-in does not emulate (attitude, position)
    commands_received: int = 0
    commands_foreign_target: int = 0  # not for us: ignored, not acked
    commands_unsupported: int = 0  # acked MAV_RESULT_UNSUPPORTED
    commands_denied: int = 0  # acked DENIED / TEMPORARILY_REJECTED / FAILED
    params_foreign_target: int = 0
    params_received: int = 0  # PARAM_REQUEST_LIST / _READ / PARAM_SET for us (handled)
    commands_foreign_source: int = 0  # from a system not in ``command_sources``: ignored, not acked
    setpoints_foreign_source: int = 0  # likewise for setpoints
    params_foreign_source: int = 0  # PARAM_SET from a system not in ``command_sources``
    timesync_received: int = 0
    setpoints_from_commands: int = 0  # DO_SET_ACTUATOR commands that also counted a setpoint outcome
    messages_unhandled: int = 0  # well-formed, nothing to do (PING, GCS heartbeats, ...)
    handler_errors: int = 0  # a handler raised: message dropped
    telemetry_non_finite: int = 0  # steps whose telemetry was not finite: streams skipped
    failsafes: int = 0
    disarm_commands: int = 0  # COMPONENT_ARM_DISARM with param1 = 0 (any source; also counted above)
    offboard_exits_commanded: int = 0  # commands that took it from armed OFFBOARD to another mode, armed

    def messages_accounted(self) -> int:
        """Messages the handlers disposed of, each counted exactly once by outcome.

        Equals the sum of ``messages_received`` over the endpoints' link counters
        (every message a link accepted ends in exactly one of these counters).
        """
        return (
            self.setpoints_received
            + self.setpoints_non_finite
            + self.setpoints_foreign_target
            + self.setpoints_ignored_version
            + self.setpoints_unsupported
            + self.setpoints_foreign_source
            + self.commands_received
            + self.commands_foreign_target
            + self.commands_foreign_source
            + self.params_received
            + self.params_foreign_target
            + self.params_foreign_source
            + self.timesync_received
            + self.messages_unhandled
            + self.handler_errors
            - self.setpoints_from_commands
        )
