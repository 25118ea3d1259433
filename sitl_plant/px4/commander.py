"""PX4's commander as the stand-in emulates it: modes, arming, offboard failsafe, auto-disarm.

Pure: every function takes the state, the settings and the time [s] and returns a new state
(and, for requests, PX4's answer). No I/O, no clock of its own; the caller injects sim time
in lockstep and wall time in real time. What each rule follows, per version:

- Boot mode: ≥ 1.14 AUTO.LOITER (Hold), 1.13 MANUAL (seen on the SITL builds).
- Arming (``commander/Commander.cpp``, 1.13 ``state_machine_helper.cpp`` / ``preArmCheck.cpp``,
  ≥ 1.14 ``HealthAndArmingChecks/checks/modeCheck.cpp``): refused TEMPORARILY_REJECTED until
  the estimator has settled (``estimator_settle_s`` after boot), in a mode that needs manual
  control when there is no RC, and in OFFBOARD without an offboard signal. Force-arm
  (param2 21196) skips the checks.
- Mode requests: ≥ 1.14 ``UserModeIntention.cpp`` accepts any mode while disarmed; armed,
  OFFBOARD needs a signal. 1.13 needs the signal for OFFBOARD armed or not. An unknown main
  mode is ACCEPTED with no change.
- Offboard signal: one setpoint newer than COM_OF_LOSS_T (``offboardCheck.cpp``).
- Offboard loss (armed): ≥ 1.14 COM_OBL_RC_ACT (``commander/failsafe/failsafe.cpp``), 1.13
  without RC COM_OBL_ACT (``commander_params.c``). The fallback is recomputed from the flags
  at every update, so the vehicle goes back to OFFBOARD by itself as soon as the signal
  returns, except after Disarm, Terminate or Lockdown.
- Auto-disarm (``Commander::handleAutoDisarm``, ``MulticopterLandDetector.cpp``): armed and
  never taken off (thrust set-point at or below the low-throttle threshold) for
  COM_DISARM_PRFLT seconds → disarm (< 0 disables).
- HEARTBEAT fields (``streams/HEARTBEAT.hpp``): system_status UNINIT until the preflight
  checks pass, STANDBY, ACTIVE armed, CRITICAL armed in failsafe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge.px4_modes import HOLD, Px4AutoSubMode, Px4MainMode, Px4Mode

M = mavlink
ARM_FORCE_MAGIC = 21196
#: Estimator settling after boot before arming is allowed [s], as measured on PX4 SITL with SIH
#: (v1.14.0-v1.15.2; "Arming denied: Resolve system health failures first" before it).
PX4_SITL_SETTLE_S = 25.0
#: Thrust set-point at or below which the land detector sees low throttle (normalised).
LOW_THROTTLE = 0.1

MANUAL_CONTROL_MODES = frozenset(
    {Px4MainMode.MANUAL, Px4MainMode.ALTCTL, Px4MainMode.POSCTL, Px4MainMode.ACRO, Px4MainMode.STABILIZED}
)
KNOWN_MAIN_MODES = frozenset(
    {
        Px4MainMode.MANUAL,
        Px4MainMode.ALTCTL,
        Px4MainMode.POSCTL,
        Px4MainMode.AUTO,
        Px4MainMode.ACRO,
        Px4MainMode.OFFBOARD,
        Px4MainMode.STABILIZED,
    }
)
SETTABLE_AUTO_SUBS = frozenset(
    {
        Px4AutoSubMode.TAKEOFF,
        Px4AutoSubMode.LOITER,
        Px4AutoSubMode.MISSION,
        Px4AutoSubMode.RTL,
        Px4AutoSubMode.LAND,
    }
)
TERMINATION = Px4Mode(Px4MainMode.TERMINATION)
POSCTL = Px4Mode(Px4MainMode.POSCTL)
MANUAL = Px4Mode(Px4MainMode.MANUAL)
STABILIZED = Px4Mode(Px4MainMode.STABILIZED)
ALTCTL = Px4Mode(Px4MainMode.ALTCTL)
RTL = Px4Mode(Px4MainMode.AUTO, Px4AutoSubMode.RTL)
LAND = Px4Mode(Px4MainMode.AUTO, Px4AutoSubMode.LAND)


class LossAction(Enum):
    """What the offboard-loss failsafe does."""

    NONE = "none"
    MODE = "mode"  # switch to ``fallback_mode``
    DISARM = "disarm"
    TERMINATE = "terminate"  # outputs to their failsafe (disarmed) values, stays armed
    LOCKDOWN = "lockdown"  # outputs to their disarmed values, stays armed (1.13)


@dataclass(frozen=True)
class LossRule:
    action: LossAction
    mode: Px4Mode | None = None


def loss_rule(version: tuple[int, int, int], obl_rc_act: int, obl_act: int) -> LossRule:
    """The offboard-loss rule of ``version`` for the parameter values (no RC).

    ≥ 1.14 COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Manual (→ Stabilized), 3 Return, 4 Land,
    5 Hold, 6 Terminate, 7 Disarm. 1.13 without RC COM_OBL_ACT: −1 disabled, 0 Land, 1 Hold,
    2 Return, 3 Terminate, 4 Lockdown.
    """
    if version[:2] < (1, 14):
        table13 = {
            -1: LossRule(LossAction.NONE),
            0: LossRule(LossAction.MODE, LAND),
            1: LossRule(LossAction.MODE, HOLD),
            2: LossRule(LossAction.MODE, RTL),
            3: LossRule(LossAction.TERMINATE, TERMINATION),
            4: LossRule(LossAction.LOCKDOWN, TERMINATION),
        }
        return table13.get(obl_act, LossRule(LossAction.MODE, LAND))
    table = {
        0: LossRule(LossAction.MODE, POSCTL),
        1: LossRule(LossAction.MODE, ALTCTL),
        2: LossRule(LossAction.MODE, STABILIZED),
        3: LossRule(LossAction.MODE, RTL),
        4: LossRule(LossAction.MODE, LAND),
        5: LossRule(LossAction.MODE, HOLD),
        6: LossRule(LossAction.TERMINATE, TERMINATION),
        7: LossRule(LossAction.DISARM),
    }
    return table.get(obl_rc_act, LossRule(LossAction.MODE, POSCTL))


@dataclass(frozen=True)
class CommanderSettings:
    """What does not change while running. Times in s."""

    version: tuple[int, int, int] = (1, 15, 2)
    estimator_settle_s: float = PX4_SITL_SETTLE_S
    has_rc: bool = False

    @property
    def boot_mode(self) -> Px4Mode:
        return MANUAL if self.version[:2] < (1, 14) else HOLD

    @property
    def accepts_any_mode_disarmed(self) -> bool:
        return self.version[:2] >= (1, 14)

    @property
    def uninit_until_settled(self) -> bool:
        """HEARTBEAT system_status UNINIT until the estimator settled: seen on v1.15.2; v1.13.3,
        v1.14.0 and v1.14.3 SITL report STANDBY from their first heartbeat (and still refuse
        arming until settled)."""
        return self.version[:2] >= (1, 15)


@dataclass(frozen=True)
class CommanderParams:
    """The parameter values the commander reads each update (see :mod:`.params`)."""

    com_of_loss_t_s: float = 1.0
    com_obl_rc_act: int = 0
    com_obl_act: int = 0
    com_disarm_prflt_s: float = 10.0


@dataclass(frozen=True)
class CommanderState:
    """Commander state. ``intention``: the mode asked for; ``mode``: the one in effect."""

    intention: Px4Mode
    mode: Px4Mode
    armed: bool = False
    failsafe: bool = False
    terminal: LossAction | None = None  # Terminate / Lockdown latched until disarm
    armed_t_s: float | None = None
    took_off: bool = False
    preflight_ok: bool = False
    disarm_reason: str | None = None


@dataclass(frozen=True)
class Answer:
    """PX4's answer to a request: MAV_RESULT and the STATUSTEXT it sends (or None)."""

    result: int
    text: str | None = None


def boot(settings: CommanderSettings) -> CommanderState:
    return CommanderState(intention=settings.boot_mode, mode=settings.boot_mode)


def offboard_signal(last_setpoint_t_s: float | None, t_s: float, params: CommanderParams) -> bool:
    """One setpoint newer than COM_OF_LOSS_T is a signal (offboardCheck.cpp)."""
    return last_setpoint_t_s is not None and t_s - last_setpoint_t_s <= params.com_of_loss_t_s


def request_arm(
    state: CommanderState,
    settings: CommanderSettings,
    params: CommanderParams,
    t_s: float,
    last_setpoint_t_s: float | None,
    force: bool = False,
) -> tuple[CommanderState, Answer]:
    if state.armed:
        return state, Answer(M.MAV_RESULT_ACCEPTED)
    if not force:
        if t_s < settings.estimator_settle_s:
            return state, Answer(
                M.MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: Resolve system health failures first"
            )
        if state.mode.main in MANUAL_CONTROL_MODES and not settings.has_rc:
            text = (
                "Arming denied: manual control lost"
                if settings.version[:2] < (1, 14)
                else ("Arming denied: No manual control input")
            )
            return state, Answer(M.MAV_RESULT_TEMPORARILY_REJECTED, text)
        if state.mode.main == Px4MainMode.OFFBOARD and not offboard_signal(last_setpoint_t_s, t_s, params):
            return state, Answer(M.MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: No offboard signal")
    armed = replace(
        state, armed=True, armed_t_s=t_s, took_off=False, failsafe=False, terminal=None, disarm_reason=None
    )
    return armed, Answer(M.MAV_RESULT_ACCEPTED)


def request_disarm(
    state: CommanderState, t_s: float, reason: str = "command"
) -> tuple[CommanderState, Answer]:
    del t_s
    return _disarmed(state, reason), Answer(M.MAV_RESULT_ACCEPTED)


def _disarmed(state: CommanderState, reason: str) -> CommanderState:
    if not state.armed:
        return state
    mode = state.intention if state.terminal is None else state.mode
    return replace(
        state, armed=False, failsafe=False, terminal=None, armed_t_s=None, mode=mode, disarm_reason=reason
    )


def request_mode(
    state: CommanderState,
    settings: CommanderSettings,
    params: CommanderParams,
    t_s: float,
    base_mode: float,
    main: float,
    sub: float,
    last_setpoint_t_s: float | None,
) -> tuple[CommanderState, Answer]:
    """MAV_CMD_DO_SET_MODE (param1 base_mode, param2 main, param3 sub)."""
    if not all(math.isfinite(v) for v in (base_mode, main, sub)):
        return state, Answer(M.MAV_RESULT_DENIED)
    if not int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return state, Answer(M.MAV_RESULT_UNSUPPORTED)
    main_i, sub_i = int(main), int(sub)
    if main_i not in KNOWN_MAIN_MODES:
        return state, Answer(M.MAV_RESULT_ACCEPTED)  # PX4: accepted, nothing changes
    if main_i == Px4MainMode.AUTO:
        sub_i = sub_i or Px4AutoSubMode.LOITER
        if sub_i not in SETTABLE_AUTO_SUBS:
            return state, Answer(M.MAV_RESULT_ACCEPTED)
    else:
        sub_i = 0
    mode = Px4Mode(main_i, sub_i)
    if state.terminal is not None:
        return state, Answer(M.MAV_RESULT_TEMPORARILY_REJECTED)
    needs_signal = main_i == Px4MainMode.OFFBOARD and (state.armed or not settings.accepts_any_mode_disarmed)
    if needs_signal and not offboard_signal(last_setpoint_t_s, t_s, params):
        return state, Answer(M.MAV_RESULT_TEMPORARILY_REJECTED)
    new = replace(state, intention=mode, mode=mode, failsafe=False)
    return update(new, settings, params, t_s, last_setpoint_t_s, 0.0), Answer(M.MAV_RESULT_ACCEPTED)


def update(
    state: CommanderState,
    settings: CommanderSettings,
    params: CommanderParams,
    t_s: float,
    last_setpoint_t_s: float | None,
    thrust_sp: float,
) -> CommanderState:
    """One commander cycle at ``t_s``: preflight, failsafe fallback or return, auto-disarm."""
    if not state.preflight_ok and t_s >= settings.estimator_settle_s:
        state = replace(state, preflight_ok=True)
    if not state.armed:
        return state
    if state.terminal is not None:
        return state
    if state.intention.main == Px4MainMode.OFFBOARD:
        if offboard_signal(last_setpoint_t_s, t_s, params):
            if state.failsafe or state.mode != state.intention:
                state = replace(state, mode=state.intention, failsafe=False)
        else:
            rule = loss_rule(settings.version, params.com_obl_rc_act, params.com_obl_act)
            if rule.action is LossAction.DISARM:
                return _disarmed(replace(state, failsafe=True), "offboard loss")
            if rule.action in (LossAction.TERMINATE, LossAction.LOCKDOWN):
                return replace(state, failsafe=True, terminal=rule.action, mode=rule.mode or state.mode)
            if rule.action is LossAction.MODE and rule.mode is not None:
                state = replace(state, failsafe=True, mode=rule.mode)
    if thrust_sp > LOW_THROTTLE and not state.took_off:
        state = replace(state, took_off=True)
    prflt = params.com_disarm_prflt_s
    if prflt > 0.0 and not state.took_off and state.armed_t_s is not None and t_s - state.armed_t_s > prflt:
        return _disarmed(state, "auto disarm: no takeoff")
    return state


def system_status(state: CommanderState, settings: CommanderSettings | None = None) -> int:
    """HEARTBEAT.system_status as PX4 reports it."""
    if not state.preflight_ok and (settings is None or settings.uninit_until_settled):
        return int(M.MAV_STATE_UNINIT)
    if state.armed:
        return int(M.MAV_STATE_CRITICAL if state.failsafe else M.MAV_STATE_ACTIVE)
    return int(M.MAV_STATE_STANDBY)


def outputs_locked(state: CommanderState) -> bool:
    """Outputs forced to their disarmed values (disarmed, Terminate, Lockdown)."""
    return not state.armed or state.terminal is not None
