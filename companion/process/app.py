"""The companion's state machine and its safety rules (settings, outputs and log rows live elsewhere).

States (each transition logged): CONNECT → WAIT_AUTOPILOT → CONFIGURE_STREAMS → CHECK_DRIVES →
STREAMING (idle setpoints: the proof of life PX4 needs for OFFBOARD) → [ARMING with
``run.arm``] → MISSION (armed and in OFFBOARD) → STOPPING → STOPPED. LINK_LOST is entered from
STREAMING/ARMING/MISSION when the telemetry goes stale.

Set-up, before anything moves: the autopilot's heartbeat (a progress line every 5 s), the
streams requested and their *delivered* rates measured on the autopilot's clock (refused below
``mavlink.min_rate_fraction`` × ``control.rate_hz``), the injected pre-arm check of the
autopilot's configuration (``prearm_check(link, profile)`` → one-line failures; empty = pass),
then the drives' firmware and closed loop: no drive is enabled before the autopilot passed.

Arming (``run.arm``), the order real PX4 needs: OFFBOARD first (PX4 ≥ 1.14 accepts it while
disarmed), then ARM, each requested every ``run.arm_retry_s`` without blocking the loop; a
refusal is logged with PX4's STATUSTEXT reason (for ~25 s after boot PX4 answers
TEMPORARILY_REJECTED until its estimator settles); given up after ``run.arm_timeout_s``.

Safety rules:

- stale telemetry (``control.clock``: ``wall``: attitude older than ``control.attitude_timeout_s``
  of wall time; ``autopilot``: a gap of more than that in the autopilot's own time_boot_ms, or
  no message at all for ``run.dead_peer_timeout_s`` of wall time, the dead peer): wheels to 0,
  no setpoints at all, LINK_LOST. When attitude returns, the autopilot is armed and it was in
  OFFBOARD during the loss, HOLD is commanded first (PX4's failsafe returns to OFFBOARD by
  itself as soon as setpoints flow again), and only once it is confirmed (or the vehicle is
  disarmed, or it was never in OFFBOARD) do idle setpoints resume, in STREAMING,
  waiting for an explicit re-entry: the operator switching to OFFBOARD again (with
  ``run.arm``, the companion does it itself);
- the autopilot leaving OFFBOARD during the mission: STREAMING, wheels 0, explicit re-entry;
- a drive lost or in error: both wheels 0, rotors keep holding attitude, reported once per
  fault; :meth:`CompanionApp.request_clear_drive_errors` (SIGUSR1) clears and re-arms; at
  start-up a latched WATCHDOG_TIMER_EXPIRED alone is cleared once;
- safe stop (a stop request, mission end, a set-up or arming failure, any exception in the
  loop): wheels 0 and drives IDLE, then per profile (:func:`stop_action`) HOLD or disarm,
  waiting for the heartbeat to confirm (forced disarm if a disarm is refused), logged and
  kept in the summary (``stop``).

The loop runs once per received ATTITUDE, with its time_boot_ms as the control clock. A cycle
whose compute time exceeds the period is a deadline miss; ATTITUDE queued behind a late cycle
is skipped (counted).
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from can_paddles.protocol import AxisError
from companion.control.flight import FlightOutput, VehicleState
from companion.control.measurement import vehicle_state
from companion.control.position import PositionReference
from companion.process.actuation import Actuation
from companion.process.flightlog import FlightLog, flight_row
from companion.process.missions import Mission, Target, build_mission, spinup_target
from companion.process.settings import Settings, flight_controller
from mavlink_bridge.autopilot import AutopilotState, CommandOutcome
from mavlink_bridge.commands import CommandRequest, result_name
from mavlink_bridge.profiles import Setpoint, SetpointProfile
from mavlink_bridge.px4_modes import HOLD, OFFBOARD, Px4Mode
from mavlink_bridge.telemetry import AttitudeSample, PositionSample

log = logging.getLogger("cdr.companion")

__all__ = ["CompanionApp", "ExitCode", "State", "stop_action"]


class ExitCode(enum.IntEnum):
    """Exit codes of every cdr-* command."""

    OK = 0
    RUNTIME_FAILURE = 1
    USAGE = 2
    JUDGED_FAIL = 3


class State(enum.Enum):
    CONNECT = "connect"
    WAIT_AUTOPILOT = "wait-autopilot"
    CONFIGURE_STREAMS = "configure-streams"
    CHECK_DRIVES = "check-drives"
    STREAMING = "streaming"
    ARMING = "arming"
    MISSION = "mission"
    LINK_LOST = "link-lost"
    STOPPING = "stopping"
    STOPPED = "stopped"


class Autopilot(Protocol):
    """What the state machine needs of the autopilot link (``AutopilotLink`` in the process)."""

    state: AutopilotState | None
    fresh_attitude: list[AttitudeSample]
    position: PositionSample | None
    autopilot_time_s: float | None
    last_rx_s: float | None
    status_texts: Any

    def service(self) -> Any: ...
    def wait_readable(self, timeout_s: float) -> bool: ...
    def wait_heartbeat(self, timeout_s: float = 5.0) -> bool: ...
    def request_streams(self) -> list[Any]: ...
    def reset_rate_measurement(self) -> None: ...
    def measured_rate_hz(self, msg_id: int) -> float: ...
    def send_setpoint(self, setpoint: Setpoint) -> bool: ...
    def restart_keepalive(self) -> None: ...
    def request_mode(self, mode: Px4Mode) -> CommandRequest: ...
    def request_arm(self) -> CommandRequest: ...
    def disarm(self, force: bool = False) -> CommandOutcome: ...
    def set_hold(self) -> CommandOutcome: ...
    def counters(self) -> dict[str, Any]: ...
    def close(self) -> None: ...


class Drives(Protocol):
    """What the state machine needs of the paddle driver (``can_paddles.driver.PaddleDriver``)."""

    def check_firmware(self, timeout_s: float = 2.0) -> list[str]: ...
    def arm(self) -> None: ...
    def ready(self) -> bool: ...
    def poll(self) -> int: ...
    def lost_sides(self) -> list[Any]: ...
    def status(self, side: Any) -> Any: ...
    def clear_errors(self) -> None: ...
    def set_wheel_speeds(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]: ...
    def stop(self) -> None: ...
    def measured_wheel_speeds_rad_s(self) -> tuple[float | None, float | None]: ...


PrearmCheck = Callable[[Any, SetpointProfile], list[str]]
"""(autopilot link, profile) → one-line failures; empty = pass."""


def stop_action(profile: SetpointProfile, chosen: str) -> str:
    """``hold`` or ``disarm`` for a safe stop (pure).

    actuator-set: PX4 latches DO_SET_ACTUATOR outputs with no timeout and Hold cannot stop them;
    actuator-legacy: PX4's rate controller drives pass-through outputs outside OFFBOARD; so both
    disarm. rates: HOLD if the operator chose it (``run.stop_action``), else disarm.
    """
    return "hold" if profile is SetpointProfile.RATES and chosen == "hold" else "disarm"


def offboard_armed(st: AutopilotState | None) -> bool:
    return st is not None and st.armed and st.mode == OFFBOARD


@dataclass
class LoopStats:
    """Counters of the control loop."""

    cycles: int = 0
    mission_cycles: int = 0
    deadline_misses: int = 0
    skipped_attitude: int = 0
    stale_events: int = 0
    drive_faults: int = 0
    setpoints_not_sent: int = 0
    max_compute_us: float = 0.0
    deadline_misses_incl_rx: int = 0
    """Cycles whose time from the loop's wake-up to the end of the cycle exceeded the period."""
    max_cycle_incl_rx_us: float = 0.0
    drive_clear_requests: int = 0
    arm_requests: int = 0
    attitude_rate_hz: float = 0.0
    """ATTITUDE rate delivered after the request, measured on the autopilot's clock, Hz."""
    mission_cpu_s: float = 0.0
    """This process's CPU time (user + system, s) spent in MISSION."""
    mission_start_autopilot_s: float | None = None
    """The autopilot's time (time_boot_ms, s) of the sample the mission's time counts from."""
    spinup_start_autopilot_s: float | None = None
    """The autopilot's time (s) the spin-up before the mission began (= the mission start
    when ``mission.spinup_s`` is 0)."""
    drive_fault_events: list[dict[str, Any]] = field(default_factory=list)
    """The first 50 drive-fault reports: autopilot time, lost sides, error bits."""
    transitions: list[tuple[float, str, str]] = field(default_factory=list)
    stop: dict[str, Any] = field(default_factory=dict)
    """What the safe stop did: reason, wheels, autopilot action, result, confirmed."""
    failures: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "transitions"}


class CompanionApp:
    """The companion process around a ``FlightController``.

    ``link``/``driver`` may be injected (tests); otherwise :meth:`open` opens them from the
    settings. ``clock`` is the wall clock (s) of timeouts and deadlines. ``prearm_check`` runs
    before anything moves.
    """

    def __init__(
        self,
        settings: Settings,
        link: Autopilot | None = None,
        driver: Drives | None = None,
        clock: Callable[[], float] = time.monotonic,
        prearm_check: PrearmCheck | None = None,
    ) -> None:
        self.settings = settings
        self.clock = clock
        self.prearm_check = prearm_check
        self.model = settings.model
        self.profile = settings.profile
        self.rate_hz = settings.control.rate_hz
        self.period_s = 1.0 / self.rate_hz
        self.link = link
        self.driver = driver
        self.actuation: Actuation | None = None
        self.stats = LoopStats()
        self.state = State.CONNECT
        self.controller = flight_controller(settings)
        self.mission: Mission | None = None
        self._mission_t0: float | None = None
        self._spinup_target: Target | None = None
        self._position: PositionSample | None = None
        self._last_att: AttitudeSample | None = None
        self._last_att_wall: float | None = None
        # A mission starts on an entry into armed OFFBOARD seen by this process: a companion
        # (re)started while the vehicle is already armed in OFFBOARD (PX4 returns there by
        # itself once setpoints flow again) streams idle until the operator re-enters.
        self._await_reentry = True
        self._seen_not_offboard = False
        self._stop_requested = False
        self._exit_code = ExitCode.OK
        self._drive_fault_reported = False
        self._stopped_from: State = State.CONNECT
        self._streaming_t0: float | None = None
        self._arm_t0: float | None = None
        self._next_request_s = -math.inf
        self._last_refusal = ""
        self._clear_requested = False
        self._next_zero_wheels_s = -math.inf
        self._next_status_s = 0.0
        self._t_wake = 0.0
        self._mission_cpu0 = 0.0
        self._closers: list[Callable[[], None]] = []
        self.flight_log: FlightLog | None = None

    # --- requests (signal handlers call these; the work happens in the loop) ------------------
    def request_stop(self) -> None:
        self._stop_requested = True

    def request_clear_drive_errors(self) -> None:
        self._clear_requested = True

    def _transition(self, new: State, why: str = "") -> None:
        if new is self.state:
            return
        t = self._last_att.time_s if self._last_att else 0.0
        if new is State.MISSION:
            self._mission_cpu0 = time.process_time()
        elif self.state is State.MISSION:
            self.stats.mission_cpu_s += time.process_time() - self._mission_cpu0
        self.stats.transitions.append((t, self.state.value, new.value))
        log.info("state %s -> %s%s", self.state.value, new.value, f" ({why})" if why else "")
        self.state = new

    # --- lifecycle --------------------------------------------------------------------------
    def open(self) -> None:
        """Open the links from the settings unless injected (OSError with a one-line message)."""
        from companion.process.links import open_autopilot, open_drives

        if self.link is None:
            self.link = open_autopilot(self.settings, self.clock)
            self._closers.append(self.link.close)
        if self.driver is None and self.settings.can.bus != "none":
            driver, close = open_drives(self.settings, self.clock, log, driver_clock=self.drive_clock())
            self.driver = driver
            self._closers.append(close)
        self.actuation = Actuation(
            self.link, self.profile, self.model, self.driver, self.settings.limits.yaw_rate_rad_s
        )
        if self.settings.run.log:
            self.flight_log = FlightLog(self.settings.run.log)

    def drive_clock(self) -> Callable[[], float]:
        """The paddle driver's clock: the wall clock, or with ``control.clock = "autopilot"`` the
        autopilot's time (its resend, lost and error-query periods then run on sim time)."""
        if self.settings.control.clock == "wall":
            return self.clock
        link = self.link

        def autopilot_time_s() -> float:
            t = link.autopilot_time_s if link is not None else None
            return 0.0 if t is None else t

        return autopilot_time_s

    def close(self) -> None:
        """Close the log and the links opened here. Safe to call twice."""
        if self.flight_log is not None:
            self.flight_log.close()
        while self._closers:
            try:
                self._closers.pop()()
            except Exception:
                log.exception("closing a link failed")

    def run(self) -> int:
        """Open, set up, fly until the mission ends or a stop; always a safe stop. Exit code."""
        try:
            try:
                self.open()
            except OSError as e:
                log.error("%s", e)
                self.stats.failures.append(str(e))
                return self._finish(ExitCode.RUNTIME_FAILURE)
            if self.setup():
                self.loop()
            return self._exit_code
        finally:
            self.close()

    def _finish(self, code: ExitCode) -> int:
        self._exit_code = code
        self._transition(State.STOPPED)
        return int(code)

    # --- set-up ------------------------------------------------------------------------------
    def setup(self) -> bool:
        """WAIT_AUTOPILOT … CHECK_DRIVES → STREAMING; False after a safe stop when a check fails."""
        if self.actuation is None:
            assert self.link is not None
            self.actuation = Actuation(
                self.link, self.profile, self.model, self.driver, self.settings.limits.yaw_rate_rad_s
            )
        try:
            failure = (
                self._wait_autopilot() or self._configure_streams() or self._prearm() or self._check_drives()
            )
        except Exception as e:
            log.exception("set-up failed")
            failure = f"internal error in set-up: {e}"
        if failure and self._stop_requested:
            self.safe_stop("stop requested during set-up", ExitCode.OK)
            return False
        if failure:
            self.stats.failures.append(failure)
            log.error("%s", failure)
            self.safe_stop(failure, ExitCode.RUNTIME_FAILURE)
            return False
        self._streaming_t0 = None
        st = self.link.state if self.link is not None else None
        if st is not None and st.armed:
            # Armed before this process sent anything (a restart): PX4 may be in OFFBOARD or in
            # its offboard failsafe, and returns to OFFBOARD by itself once setpoints flow. As
            # after a link loss: HOLD first, then idle setpoints and an explicit re-entry.
            self._lost_in_offboard = True
            self._hold_requested_ok = False
            self._hold_request = None
            self._next_request_s = -math.inf
            self._transition(State.LINK_LOST, "autopilot armed at start: HOLD before any setpoint")
            return True
        self._transition(State.STREAMING, "sending idle setpoints")
        return True

    def _wait_autopilot(self) -> str:
        assert self.link is not None
        run = self.settings.run
        self._transition(State.WAIT_AUTOPILOT, self.settings.mavlink.link)
        t0 = self.clock()
        next_progress = t0 + 5.0
        while not self.link.wait_heartbeat(min(1.0, max(t0 + run.connect_timeout_s - self.clock(), 0.0))):
            waited = self.clock() - t0
            if self._stop_requested:
                return "stop requested while waiting for the autopilot"
            if waited >= run.connect_timeout_s:
                return (
                    f"no heartbeat from autopilot {self.settings.mavlink.autopilot_sysid}/"
                    f"{self.settings.mavlink.autopilot_compid} on {self.settings.mavlink.link} "
                    f"within {run.connect_timeout_s:g} s (run.connect_timeout_s)"
                )
            if self.clock() >= next_progress:
                next_progress += 5.0
                log.info(
                    "waiting for the autopilot's heartbeat on %s: %.0f s of %.0f s",
                    self.settings.mavlink.link,
                    waited,
                    run.connect_timeout_s,
                )
        return ""

    def _configure_streams(self) -> str:
        assert self.link is not None
        self._transition(State.CONFIGURE_STREAMS)
        for req in self.link.request_streams():
            log.info("stream %d at %.0f Hz: %s", req.msg_id, req.rate_hz, result_name(req.result))
            if not req.ok:
                result = result_name(req.result)
                return f"stream request for message {req.msg_id} at {req.rate_hz:g} Hz: {result}"
        m = self.settings.mavlink
        self.link.reset_rate_measurement()
        t_wall0 = self.clock()
        first: float | None = None
        wall_budget_s = max(5.0, 10.0 * m.rate_measure_s)
        while self.clock() - t_wall0 < wall_budget_s:
            self.link.wait_readable(0.01)
            self.link.service()
            if self.driver is not None:
                self.driver.poll()
            t = self.link.autopilot_time_s
            if t is not None:
                first = t if first is None else first
                if t - first >= m.rate_measure_s:
                    break
        rate = self.link.measured_rate_hz(mavlink.MAVLINK_MSG_ID_ATTITUDE)
        self.stats.attitude_rate_hz = rate
        need = m.min_rate_fraction * self.rate_hz
        log.info("ATTITUDE delivered at %.1f Hz (requested %.0f Hz, need %.1f Hz)", rate, self.rate_hz, need)
        if rate < need:
            return (
                f"ATTITUDE delivered at {rate:.1f} Hz for a {self.rate_hz:g} Hz request, below {need:.1f} Hz "
                f"(mavlink.min_rate_fraction = {m.min_rate_fraction:g}); lower control.rate_hz or raise the "
                "autopilot's estimator rate"
            )
        return ""

    def _check_drives(self) -> str:
        assert self.link is not None
        self._transition(State.CHECK_DRIVES)
        d = self.driver
        if d is None:
            return ""
        refusals = d.check_firmware(timeout_s=min(2.0, self.settings.can.ready_timeout_s))
        if refusals:
            return "; ".join(refusals)
        d.arm()
        deadline = self.clock() + self.settings.can.ready_timeout_s
        cleared_watchdog = False
        while self.clock() < deadline and not d.ready():
            self.link.wait_readable(0.005)
            d.poll()
            self.link.service()
            # An armed ODrive's watchdog needs frames: zero speed until the controller runs
            # (a drive cleared and re-armed here would otherwise trip again while we wait).
            d.set_wheel_speeds(0.0, 0.0)
            if not cleared_watchdog and self._only_watchdog_latched():
                log.warning(
                    "paddle drive watchdog expiry latched before this start "
                    "(the previous companion stopped feeding it): clearing it once"
                )
                d.clear_errors()
                cleared_watchdog = True
        if d.ready():
            return ""
        text = (
            f"paddle drives not ready within {self.settings.can.ready_timeout_s:g} s: lost "
            f"{[getattr(s, 'value', s) for s in d.lost_sides()]}, errors "
            f"{ {s: hex(d.status(s).axis_error) for s in ('left', 'right')} }"
        )
        if self.settings.can.require_drives:
            return text
        log.warning("%s; flying without them (can.require_drives = false)", text)
        return ""

    def _prearm(self) -> str:
        if self.prearm_check is None:
            return ""
        failures = self.prearm_check(self.link, self.profile)
        for line in failures:
            log.error("pre-arm check: %s", line)
        if failures:
            return f"pre-arm check refused ({len(failures)} item(s)): " + "; ".join(failures)
        log.info("pre-arm check passed")
        return ""

    def _only_watchdog_latched(self) -> bool:
        """Some drive shows exactly WATCHDOG_TIMER_EXPIRED and none shows another error."""
        if self.driver is None:
            return False
        errs = [self.driver.status(s).axis_error for s in ("left", "right")]
        watchdog = int(AxisError.WATCHDOG_TIMER_EXPIRED)
        return any(e == watchdog for e in errs) and all(e in (0, watchdog) for e in errs)

    # --- the loop ------------------------------------------------------------------------------
    def loop(self) -> int:
        """Until the mission ends or a stop is requested; any exception ends in a safe stop."""
        assert self.link is not None
        # Wall clock: wake at least every half period to see a stale link in time. Autopilot
        # clock (lockstep): staleness is judged on the autopilot's time as messages come, so
        # a wake-up without input is only for the wall-clock work (dead peer, retries, 1 Hz
        # heartbeat): a slow or loaded peer then costs no idle wake-ups.
        wait_s = min(self.period_s / 2.0, 0.005) if self.settings.control.clock == "wall" else 0.02
        while self.state is not State.STOPPED:
            try:
                if self._stop_requested:
                    self.safe_stop("stop requested", ExitCode.OK)
                    break
                self.step(wait_s)
            except Exception as e:
                log.exception("internal error in the control loop")
                self.stats.failures.append(f"internal error: {type(e).__name__}: {e}")
                self.safe_stop(f"internal error: {type(e).__name__}: {e}", ExitCode.RUNTIME_FAILURE)
        return int(self._exit_code)

    def step(self, wait_s: float = 0.0) -> None:
        """One loop iteration: wait for input, service the links, run a cycle or the stale check."""
        assert self.link is not None
        self.link.wait_readable(wait_s)
        self._t_wake = self.clock()
        if self._clear_requested:
            self._clear_requested = False
            self.clear_drive_errors()
        self.link.service()
        t_rx = self.clock()
        fresh = self.link.fresh_attitude
        att = fresh[-1] if fresh else None
        self.stats.skipped_attitude += max(len(fresh) - 1, 0)
        self._position = self.link.position
        if self.driver is not None:
            self.driver.poll()
        if att is not None:
            self._last_att_wall = t_rx
            self._cycle(att, t_rx)
        else:
            self._check_stale(self.clock())

    # --- staleness -----------------------------------------------------------------------------
    def _stale_reason(self, now: float) -> str:
        c = self.settings.control
        if self._last_att is None or self._last_att_wall is None:
            return ""
        if c.clock == "wall":
            age = now - self._last_att_wall
            return f"no attitude for {age:.3f} s" if age > c.attitude_timeout_s else ""
        assert self.link is not None
        t = self.link.autopilot_time_s
        if t is not None and t - self._last_att.time_s > c.attitude_timeout_s:
            return f"no attitude for {t - self._last_att.time_s:.3f} s of autopilot time"
        last_rx = self.link.last_rx_s if self.link.last_rx_s is not None else self._last_att_wall
        if now - last_rx > self.settings.run.dead_peer_timeout_s:
            return f"no message from the autopilot for {now - last_rx:.1f} s (run.dead_peer_timeout_s)"
        return ""

    def _check_stale(self, now: float) -> None:
        if self.state is State.LINK_LOST:
            self._feed_zero_wheels(now)
            return
        if self.state not in (State.STREAMING, State.ARMING, State.MISSION):
            return
        why = self._stale_reason(now)
        if why:
            self._link_lost(why)

    def _link_lost(self, why: str) -> None:
        self.stats.stale_events += 1
        st = self.link.state if self.link is not None else None
        self._lost_in_offboard = st is not None and st.mode == OFFBOARD
        self._hold_requested_ok = False
        self._hold_request = None
        self._next_request_s = -math.inf
        assert self.actuation is not None
        self.actuation.set_wheels(0.0, 0.0)
        self._next_zero_wheels_s = self.clock() + 0.05
        self._await_reentry = True
        self._seen_not_offboard = False
        self._transition(State.LINK_LOST, f"{why}; no setpoints until HOLD and an explicit re-entry")

    def _feed_zero_wheels(self, now: float) -> None:
        if self.driver is not None and now >= self._next_zero_wheels_s:
            self.driver.set_wheel_speeds(0.0, 0.0)  # keeps the drives' watchdogs fed with 0
            self._next_zero_wheels_s = now + 0.05

    def _link_back(self, att: AttitudeSample) -> bool:
        """Attitude is back in LINK_LOST: HOLD first if armed. True once idle setpoints may resume."""
        assert self.link is not None
        st = self.link.state
        self._feed_zero_wheels(self.clock())
        if st is not None and st.mode == OFFBOARD:
            self._lost_in_offboard = True
        hold_needed = st is not None and st.armed and self._lost_in_offboard
        if not hold_needed or (st is not None and st.mode == HOLD and self._hold_requested_ok):
            self._transition(State.STREAMING, "attitude back; waiting for an explicit re-entry")
            self._seen_not_offboard = True
            self._reset_arming()
            return True
        now = self.clock()
        if now >= self._next_request_s:
            self._next_request_s = now + self.settings.run.arm_retry_s
            self._hold_request = self.link.request_mode(HOLD)
        req = getattr(self, "_hold_request", None)
        if req is not None and req.done:
            self._hold_requested_ok = req.accepted
            if not req.accepted:
                log.warning("HOLD after the link loss: %s %s", req.result_text, self._reason())
            self._hold_request = None
        return False

    _hold_requested_ok = False
    _hold_request: CommandRequest | None = None
    _lost_in_offboard = False
    """PX4 was (or was seen) in OFFBOARD during this loss: its failsafe may return to OFFBOARD."""

    # --- one cycle per ATTITUDE -----------------------------------------------------------------
    def _cycle(self, att: AttitudeSample, t_rx: float) -> None:
        assert self.link is not None and self.actuation is not None
        prev = self._last_att
        c = self.settings.control
        if (
            c.clock == "autopilot"
            and prev is not None
            and att.time_s - prev.time_s > c.attitude_timeout_s
            and self.state in (State.STREAMING, State.ARMING, State.MISSION)
        ):
            self._link_lost(f"attitude gap of {att.time_s - prev.time_s:.3f} s of autopilot time")
        self._last_att = att
        # time_boot_ms is whole milliseconds: differences rounded to 1 ms are exact, whatever
        # the absolute time (a float difference of two stamps is not: 5.688 - 5.684 != 0.004).
        dt = self.period_s if prev is None else round((att.time_s - prev.time_s) * 1000.0) / 1000.0
        if not (0.25 * self.period_s <= dt <= 4.0 * self.period_s):
            dt = self.period_s  # first cycle, a gap or a duplicated stamp: nominal step
        self.stats.cycles += 1
        vs = vehicle_state(att, self._position)
        if self.state is State.LINK_LOST and not self._link_back(att):
            self._log(att, vs, t_rx)
            return
        st = self.link.state
        offboard = offboard_armed(st)
        if not offboard:
            self._seen_not_offboard = True
        if self.state is State.MISSION and not offboard:
            self._await_reentry = True
            self._transition(State.STREAMING, "autopilot left OFFBOARD; waiting for an explicit re-entry")
            self._reset_arming()
        if self.state is State.MISSION and self._position_stale(att):
            return
        if self.state in (State.STREAMING, State.ARMING):
            if offboard and (not self._await_reentry or self._seen_not_offboard):
                self._start_mission(att, vs)
            elif self.settings.run.arm:
                self._arming_step(att)
        if self.state is State.MISSION:
            self._mission_cycle(att, vs, dt, t_rx)
        elif self.state is not State.STOPPED:
            self.actuation.idle()
            self._log(att, vs, t_rx)

    def _position_stale(self, att: AttitudeSample) -> bool:
        if self.mission is None or not self.mission.uses_position:
            return False
        pos = self._position
        age = math.inf if pos is None else att.time_s - pos.time_s
        if age > self.settings.control.position_timeout_s:
            self._link_lost(f"no position for {age:.3f} s of autopilot time")
            return True
        return False

    def _reason(self) -> str:
        texts = list(self.link.status_texts) if self.link is not None else []
        return f"({texts[-1]})" if texts else ""

    def _reset_arming(self) -> None:
        """A fresh arming sequence (timeout, stream wait, requests) for the next entry."""
        self._streaming_t0 = None
        self._arm_t0 = None
        self._arm_request = None
        self._offboard_acked_s = -math.inf
        self._last_refusal = ""

    def _arming_step(self, att: AttitudeSample) -> None:
        """``run.arm``: OFFBOARD first, then ARM; one request per ``run.arm_retry_s``, never blocking."""
        assert self.link is not None
        run = self.settings.run
        if self._streaming_t0 is None:
            self._streaming_t0 = att.time_s
        if att.time_s - self._streaming_t0 < 0.5:  # PX4 wants a setpoint stream first
            return
        if self._arm_t0 is None:
            self._arm_t0 = att.time_s
            self._transition(State.ARMING, "OFFBOARD first, then arm")
        if att.time_s - self._arm_t0 > run.arm_timeout_s:
            why = f"OFFBOARD / arming not accepted within {run.arm_timeout_s:g} s: {self._last_refusal}"
            self.stats.failures.append(why)
            log.error("%s", why)
            self.safe_stop(why, ExitCode.RUNTIME_FAILURE)
            return
        req = getattr(self, "_arm_request", None)
        if req is not None and req.accepted:
            self._arm_request = None
            if req.command == mavlink.MAV_CMD_DO_SET_MODE:
                self._next_request_s = -math.inf  # the arm request at the next step
                self._offboard_acked_s = att.time_s  # PX4's heartbeat (1 Hz) may show it later
            else:  # armed: PX4's next heartbeat shows it; ask again only if it does not
                self._next_request_s = self.clock() + run.arm_retry_s
        elif req is not None and req.done:
            refusal = f"{'ARM' if req.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM else 'OFFBOARD'} " + (
                f"{req.result_text} {self._reason()}".strip()
            )
            if refusal != self._last_refusal:
                log.warning("%s; retrying every %g s", refusal, run.arm_retry_s)
            self._last_refusal = refusal
            self._arm_request = None
        now = self.clock()
        if now < self._next_request_s:
            return
        self._next_request_s = now + run.arm_retry_s
        st = self.link.state
        if st is None:
            return
        self.stats.arm_requests += 1
        offboard = st.mode == OFFBOARD or att.time_s - self._offboard_acked_s < 2.0
        self._arm_request = self.link.request_arm() if offboard else self.link.request_mode(OFFBOARD)

    _arm_request: CommandRequest | None = None
    _offboard_acked_s = -math.inf

    def _start_mission(self, att: AttitudeSample, vs: VehicleState) -> None:
        assert self.link is not None
        if self.mission is None:
            self.mission = build_mission(self.settings.mission, vs)
            # The spin-up: the mission's time runs from −spinup_s, holding the start pose
            # until 0 (whole ms, so the mission's samples fall on the same instants as without).
            spinup = round(self.settings.mission.spinup_s * 1000.0) / 1000.0
            self._spinup_target = spinup_target(self.mission, vs)
            self._mission_t0 = att.time_s + spinup
            self.stats.spinup_start_autopilot_s = att.time_s
            self.stats.mission_start_autopilot_s = self._mission_t0
        self.controller = flight_controller(self.settings)
        self._await_reentry = False
        self.link.restart_keepalive()  # with the mission's first set-point (lockstep: same instants)
        self._next_status_s = max(att.time_s - (self._mission_t0 or 0.0), 0.0)  # none in the spin-up
        self._transition(State.MISSION, f"{self.mission.name} for {self.mission.duration_s:g} s")

    def _mission_cycle(self, att: AttitudeSample, vs: VehicleState, dt: float, t_rx: float) -> None:
        assert self.mission is not None and self._mission_t0 is not None and self.actuation is not None
        t = round((att.time_s - self._mission_t0) * 1000.0) / 1000.0  # whole ms, exact (see above)
        target = self.mission.target(t) if t >= 0.0 or self._spinup_target is None else self._spinup_target
        out = self.controller.step(vs, target, dt)
        self.stats.mission_cycles += 1
        wheels = self.actuation.flight(out, vs, self._drives_ok())
        self.stats.setpoints_not_sent = self.actuation.setpoints_not_sent
        self._log(att, vs, t_rx, t, out, target, wheels)
        self._status_line(t, out, vs, target)
        if self.mission.done(t):
            self.safe_stop("mission complete", ExitCode.OK)

    def _status_line(self, t: float, out: FlightOutput, vs: VehicleState, target: object) -> None:
        period = self.settings.run.status_period_s
        if period <= 0 or t < self._next_status_s:
            return
        self._next_status_s = t + period
        pos = ""
        if isinstance(target, PositionReference):
            pos = f" pos_err {math.hypot(target.x_m - vs.x_m, target.y_m - vs.y_m):.2f} m"
        log.info(
            "t %6.1f s %s%s roll_err %+.3f pitch_err %+.3f yaw_err %+.3f rad, deadline misses %d",
            t,
            self.state.value,
            pos,
            out.roll.error,
            out.pitch.error,
            out.yaw.tracking_error,
            self.stats.deadline_misses,
        )

    # --- drives --------------------------------------------------------------------------------
    def _drives_ok(self) -> bool:
        d = self.driver
        if d is None:
            return True
        ok = d.ready() and not d.lost_sides()
        if not ok and not self._drive_fault_reported:
            self.stats.drive_faults += 1
            self._drive_fault_reported = True
            lost = [getattr(s, "value", s) for s in d.lost_sides()]
            errors = {s: d.status(s).axis_error for s in ("left", "right")}
            if len(self.stats.drive_fault_events) < 50:
                self.stats.drive_fault_events.append(
                    {
                        "autopilot_time_s": self._last_att.time_s if self._last_att else None,
                        "lost": lost,
                        "axis_error": errors,
                        "closed_loop": {s: d.status(s).closed_loop for s in ("left", "right")},
                    }
                )
            log.error(
                "paddle drive fault: lost %s, errors %s; both wheels to 0, rotors hold attitude",
                lost,
                {s: hex(e) for s, e in errors.items()},
            )
        elif ok and self._drive_fault_reported:
            self._drive_fault_reported = False
            log.info("paddle drives ok again")
        return ok

    def clear_drive_errors(self) -> None:
        """Operator request: clear the drives' errors (the driver re-arms them)."""
        self.stats.drive_clear_requests += 1
        if self.driver is not None:
            log.info("operator request: clearing the paddle drives' errors")
            self.driver.clear_errors()

    # --- safe stop -----------------------------------------------------------------------------
    def safe_stop(self, reason: str, code: ExitCode) -> None:
        """Wheels 0 and drives IDLE; HOLD or disarm per profile, confirmed; logged; STOPPED."""
        self._exit_code = code
        self._stopped_from = self.state
        self._transition(State.STOPPING, reason)
        done: dict[str, Any] = {"reason": reason}
        try:
            if self.actuation is not None:
                self.actuation.stop_wheels()
                done["wheels"] = "wheels 0, drives IDLE" if self.driver is not None else "no drives"
        except Exception as e:
            log.exception("stopping the drives failed")
            done["wheels"] = f"stopping the drives failed: {e}"
        try:
            done.update(self._stop_autopilot())
        except Exception as e:
            log.exception("stopping the autopilot failed")
            done["autopilot"] = f"failed: {e}"
        self.stats.stop = done
        line = f"safe stop ({reason}): {done.get('wheels', '-')}; autopilot {done.get('autopilot', '-')}"
        (log.info if code is ExitCode.OK else log.error)("%s", line)
        self._transition(State.STOPPED, reason)

    def _stop_autopilot(self) -> dict[str, Any]:
        link = self.link
        if link is None or link.state is None:
            return {"autopilot": "never connected: nothing to command"}
        # PX4's HEARTBEAT is 1 Hz: a vehicle armed (by this companion or by the operator) within
        # the last second still reads disarmed. Once setpoints flowed, the stop is commanded anyway
        # (PX4 acks a disarm of a disarmed vehicle ACCEPTED).
        flowing = self._stopped_from in (State.STREAMING, State.ARMING, State.MISSION, State.LINK_LOST)
        if not link.state.armed and not flowing and self.stats.arm_requests == 0:
            return {"autopilot": f"already disarmed ({link.state.mode})", "confirmed": True}
        action = stop_action(self.profile, self.settings.run.stop_action)
        if action == "hold":
            out = link.set_hold()
            if out.ok:
                return {"autopilot": "HOLD confirmed", "action": "hold", "confirmed": True}
            log.warning("HOLD not confirmed (%s %s): disarming", result_name(out.result), self._reason())
        if self.actuation is not None and self.profile is SetpointProfile.ACTUATOR_SET:
            link.send_setpoint(self.actuation.idle_setpoint())  # latched outputs to idle first
        out = link.disarm()
        if not out.ok:
            log.warning("disarm %s %s: forcing it", result_name(out.result), self._reason())
            out = link.disarm(force=True)
        state = "confirmed disarmed" if out.ok else f"NOT confirmed ({result_name(out.result)})"
        return {"autopilot": f"disarm {state}", "action": "disarm", "confirmed": out.ok}

    # --- log and summary -----------------------------------------------------------------------
    def _log(
        self,
        att: AttitudeSample,
        vs: VehicleState,
        t_rx: float,
        t_mission: float = math.nan,
        out: FlightOutput | None = None,
        target: object = None,
        wheels: tuple[float, float] = (math.nan, math.nan),
    ) -> None:
        now = self.clock()
        compute_us = (now - t_rx) * 1e6
        miss = compute_us > self.period_s * 1e6
        self.stats.deadline_misses += int(miss)
        self.stats.max_compute_us = max(self.stats.max_compute_us, compute_us)
        with_rx_us = (now - min(self._t_wake, t_rx)) * 1e6
        self.stats.deadline_misses_incl_rx += int(with_rx_us > self.period_s * 1e6)
        self.stats.max_cycle_incl_rx_us = max(self.stats.max_cycle_incl_rx_us, with_rx_us)
        if self.flight_log is None:
            return
        measured = self.driver.measured_wheel_speeds_rad_s() if self.driver is not None else None
        self.flight_log.row(
            flight_row(
                self.state.value, att.time_s, vs, compute_us, miss, t_mission, out, target, wheels, measured
            )
        )

    def summary(self) -> dict[str, Any]:
        """Counters for the end-of-run report."""
        out: dict[str, Any] = {
            "state": self.state.value,
            "exit_code": int(self._exit_code),
            **self.stats.as_dict(),
        }
        if self.link is not None:
            out.update(self.link.counters())
        if self.driver is not None and hasattr(self.driver, "counters"):
            out["can"] = self.driver.counters.as_dict()
        out["log_rows"] = self.flight_log.rows if self.flight_log else 0
        return out
