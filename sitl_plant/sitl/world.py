"""The simulated world behind the autopilot stand-in and the emulated paddle drives.

One ``SitlWorld`` owns the 6-DOF plant (``sitl_plant.physics.dynamics``), the PX4 stand-in
(``sitl_plant.px4``) and the emulated drive pair (``sitl_plant.odrive.emulated``); either side may be
absent for a hardware-in-the-loop bench. It advances in physics steps (1 kHz default):

- each step: the stand-in receives (setpoints, commands) and transmits what is due, the
  drives step, the applied outputs are mapped to actuator commands and the plant advances;
- real time (default): each step is paced by the wall clock;
- lockstep: after every ATTITUDE it sends, the world waits until the companion's rotor
  setpoint (MAVLink) and both wheel commands (CAN) for that control instant have arrived,
  and does not pace. Simulated time is the only clock for behaviour: the wait has no
  deadline that a slow or loaded machine can reach. The wall clock only detects a peer
  that has died (``peer_timeout_s``, generous, user-set); a channel that has not delivered
  yet, or whose peer was declared dead, is not waited for until it delivers again, so
  set-up, a lost link or a killed companion never stall the world. The wheel command of an
  instant is the Set_Input_Vel that arrives after the ATTITUDE: one per side per control
  period. A second one within one period (a driver's wall-clock resend after a stall) is
  counted (``extra_wheel_frames``): the plant cannot order a CAN frame against a UDP
  datagram, so such a run is not guaranteed deterministic; the companion's driver keeps
  its resends on the autopilot's time in lockstep. The physics (and the disturbance
  generator) start at the first control instant at which the autopilot is armed and in
  OFFBOARD, with every stream re-phased to that instant, so two runs with the same seed
  are identical whatever the operator's wall-clock timing before it; a companion found one
  instant behind at that instant is waited for (its answer to that ATTITUDE starts the
  physics). Before that the robot sits at its initial pose. Disarmed by a command (the
  companion's safe stop) the world paces in real time; disarmed by a loss action it stays
  in lockstep.

Actuator mapping: the stand-in's outputs 1-4 (``ActuatorRequest.rotor_cmd_norm``, PX4's
motor order, see ``vehicle.geometry.PAPER_TO_PX4_MOTOR``) are ω/ω_max;
what PX4 drives on them in each mode and profile (latched actuator-set values, pass-through
controls, or PX4's own rate loop and control allocation for ``rates``) is the stand-in's
business (``sitl_plant.px4.outputs``); disarmed it outputs zeros and the rotors spin down.
Wheel speeds come from the drives' velocity setpoints through the gear ratio, and the
plant's wheel speeds are fed back as the drives' measured velocity.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge.profiles import SetpointProfile
from mavlink_bridge.px4_modes import OFFBOARD
from sitl_plant.odrive.emulated import EmulatedDrive, EmulatedDrivePair
from sitl_plant.physics.disturbance import Disturbance, DisturbanceSpec
from sitl_plant.physics.dynamics import (
    BODY_RATES,
    BODY_VELOCITY,
    EULER_ANGLES,
    StateIndex,
    WaterSurfacePlant,
    initial_state,
    ned_velocity,
)
from sitl_plant.px4 import ActuatorRequest, Px4StandIn, VehicleTelemetry
from sitl_plant.sitl.faults import FaultInjector, FaultSpec
from vehicle.gear import motor_rev_s_to_wheel_rad_s, wheel_rad_s_to_motor_rev_s
from vehicle.geometry import PAPER_TO_PX4_MOTOR, PX4_TO_PAPER_MOTOR
from vehicle.model import RobotParams

ATTITUDE_ID = mavlink.MAVLINK_MSG_ID_ATTITUDE

TRUTH_COLUMNS = (
    "t_s",
    "x",
    "y",
    "z",
    "u",
    "v",
    "w",
    "roll",
    "pitch",
    "yaw",
    "p",
    "q",
    "r",
    "w1",
    "w2",
    "w3",
    "w4",
    "wl",
    "wr",
    "cmd_w1",
    "cmd_w2",
    "cmd_w3",
    "cmd_w4",
    "cmd_wl",
    "cmd_wr",
    "d_surge",
    "d_sway",
    "d_heave",
    "d_roll",
    "d_pitch",
    "d_yaw",
    "armed",
    "offboard",
    "failsafe",
    "sp_age_s",
    "faults",
    "drive_cl_l",
    "drive_cl_r",
    "drive_err_l",
    "drive_err_r",
)
"""Truth-log columns. ``cmd_*`` are the commands the plant applies (rad/s). ``sp_age_s``: the
stand-in time since the last accepted setpoint (s; nan before the first; to the ns, as both
times are on the world's step grid and the float noise of their difference would depend on how
far the clock had run before the mission, which varies between runs). ``faults``: bitmask
of the active injected faults (``sitl_plant.sitl.faults.FAULT_BITS``). ``drive_cl_*``: 1 while that
emulated drive is in closed loop; ``drive_err_*``: its active axis-error bits."""


@dataclass(frozen=True)
class WorldConfig:
    """World parameters. Rates in Hz, times in s, pose NED m / rad."""

    physics_hz: float = 1000.0
    lockstep: bool = False
    peer_timeout_s: float = 30.0
    """Lockstep: wall seconds without an answer after which the companion counts as dead
    (never a behaviour timer: no run on a loaded machine should reach it)."""
    seed: int = 0
    disturbance: tuple[DisturbanceSpec, ...] = ()
    x0_m: float = 0.0
    y0_m: float = 0.0
    yaw0_rad: float = 0.0
    params: RobotParams = field(default_factory=RobotParams)
    gear_ratio: float = 1.0
    truth_log: Path | None = None
    truth_log_every: int = 4
    io_every_steps: int = 1
    """Step the stand-in and the drives every this many physics steps. Real time: 1 (a
    setpoint is applied within 1 ms). Lockstep: the control period (4 at 1 kHz / 250 Hz),
    which quantises the other streams and the drives' cyclic frames to that grid."""
    companion_endpoints: tuple[str, ...] = ("onboard", "serial", "tcp")
    """Stand-in endpoints the companion may be on: lockstep follows the ATTITUDE sent there
    (never the GCS link's, whose streams run on their own schedule)."""
    faults: tuple[FaultSpec, ...] = ()
    """Injected faults (``sitl_plant.sitl.faults``), at physics times."""


@dataclass
class WorldCounters:
    """What the world did: steps, lockstep waits and timeouts, non-finite inputs dropped."""

    physics_steps: int = 0
    lockstep_waits: int = 0
    waits_ended_by_command: int = 0
    """Lockstep waits ended because a command took the vehicle out of armed OFFBOARD."""
    lockstep_timeouts_mavlink: int = 0
    """Lockstep waits ended by ``peer_timeout_s`` on the MAVLink setpoint (peer declared dead)."""
    lockstep_timeouts_can: int = 0
    extra_wheel_frames: int = 0
    """Lockstep: Set_Input_Vel frames beyond one per side in one control period (resends)."""
    max_wait_s: float = 0.0
    """Longest lockstep wait for the companion, wall s."""
    setpoint_delay_steps: dict[str, int] = field(default_factory=dict)
    """I/O steps (1 ms in real time) from an ATTITUDE to the next setpoint's arrival: count
    (``late``: not there when the next ATTITUDE went out)."""
    wheel_delay_steps: dict[str, int] = field(default_factory=dict)
    """The same for the next pair of wheel commands (both sides)."""
    non_finite_commands: int = 0
    realtime_overruns: int = 0
    wait_mavlink_s: float = 0.0
    wait_can_s: float = 0.0
    epoch_catch_ups: int = 0
    """Lockstep: the physics epoch waited for the companion's answer to it (it was one behind)."""
    timeout_physics_times_s: list[float] = field(default_factory=list)
    """Physics time of each lockstep timeout (the first 100)."""


class _Truth:
    """The truth log, line-buffered. With ``defer``, rows are kept (as numbers) until
    :meth:`flush`: the lockstep world formats and writes them while it waits for the
    companion, off the path from its answer to the next ATTITUDE."""

    MAX_PENDING = 25

    def __init__(self, path: Path, defer: bool = False) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        # Open for the world's lifetime (rows arrive one step at a time); close() closes it.
        self._f: IO[str] | None = open(path, "w", buffering=1)  # noqa: SIM115
        self._f.write(",".join(TRUTH_COLUMNS) + "\n")
        self._defer = defer
        self._pending: list[list[float]] = []

    def row(self, values: list[float]) -> None:
        if self._f is None:
            return
        self._pending.append(values)
        if not self._defer or len(self._pending) >= self.MAX_PENDING:
            self.flush()

    def flush(self) -> None:
        if self._f is not None and self._pending:
            rows, self._pending = self._pending, []
            self._f.write("".join(",".join(map(repr, map(float, r))) + "\n" for r in rows))

    def close(self) -> None:
        if self._f is not None:
            self.flush()
            self._f.close()
            self._f = None


class SitlWorld:
    """Plant + stand-in + drives, stepped in real time or in lockstep (see module docstring)."""

    def __init__(
        self, config: WorldConfig, standin: Px4StandIn | None, drives: EmulatedDrivePair | None = None
    ) -> None:
        self.config = config
        self.standin = standin
        self.drives = drives
        p = config.params
        self.plant = WaterSurfacePlant(p, initial_state(config.x0_m, config.y0_m, config.yaw0_rad, params=p))
        self.plant.set_commands([0.0] * 4, [0.0, 0.0])
        self.disturbance = Disturbance(config.disturbance, config.seed)
        self.h = 1.0 / config.physics_hz
        self.t_s = 0.0  # stand-in / drive clock, s
        self.physics_t_s = 0.0  # physics time since the epoch, s
        self.epoch_s: float | None = None if config.lockstep else 0.0
        self.epoch_wall_s: float | None = None if config.lockstep else time.monotonic()
        self.epoch_cpu_s: float | None = None if config.lockstep else time.process_time()
        """This process's CPU time (user + system, s) at the physics epoch."""
        self.counters = WorldCounters()
        self._step_index = 0
        self._prev_body_v = self.plant.state[BODY_VELOCITY]
        self._telemetry = self._make_telemetry()
        self._truth = _Truth(config.truth_log, defer=config.lockstep) if config.truth_log else None
        self._mav_engaged = False
        self._can_engaged = False
        self._can_after_wait: list[int] | None = None
        self._can_at_last_instant: list[int] | None = None
        self._ended_wait = False
        """The last lockstep wait ended because a command took the vehicle out of armed
        OFFBOARD: pace in real time."""
        self._disarm_commands_armed = 0
        """The stand-in's disarm-command count when it was last seen armed."""
        self._exits_when_flying = 0
        """The stand-in's ``offboard_exits_commanded`` when it was last seen armed in OFFBOARD."""
        self.stop_requested = False
        self._att_step: int | None = None
        self._answer_pending = [False, False]
        self._seen_sp = 0
        self._seen_can: list[int] = []
        """Set (e.g. from a signal handler) to end a lockstep wait at once."""
        self._last_dist = [0.0] * 6
        self._request: ActuatorRequest | None = None
        self._wall0: float | None = None
        self.faults = FaultInjector(config.faults, standin, drives, config.companion_endpoints)
        self._drive_lr: tuple[EmulatedDrive, EmulatedDrive] | None = (
            (drives.left, drives.right) if drives is not None else None
        )

    # --- telemetry ------------------------------------------------------------------------
    def _make_telemetry(self) -> VehicleTelemetry:
        s = self.plant.state
        u, v, w = s[BODY_VELOCITY]
        phi, th, psi = s[EULER_ANGLES]
        p, q, r = s[BODY_RATES]
        sp, cp, st, ct = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
        vx, vy, vz = ned_velocity(s)
        pu, pv, pw = self._prev_body_v
        h = self.h
        g = self.config.params.gravity_m_s2
        # specific force in FRD: v̇_b + ω × v_b − Rᵀ g e_z
        ax = (u - pu) / h + (q * w - r * v) + g * st
        ay = (v - pv) / h + (r * u - p * w) - g * ct * sp
        az = (w - pw) / h + (p * v - q * u) - g * ct * cp
        w_max = self.config.params.rotor_speed_max_rad_s
        n1, n2, n3, n4 = (s[StateIndex.ROTOR_1 + i] / w_max for i in _PX4_TO_PAPER)
        return VehicleTelemetry(
            roll_rad=phi,
            pitch_rad=th,
            yaw_rad=math.atan2(math.sin(psi), math.cos(psi)),
            rollspeed_rad_s=p,
            pitchspeed_rad_s=q,
            yawspeed_rad_s=r,
            x_m=s[StateIndex.X],
            y_m=s[StateIndex.Y],
            z_m=s[StateIndex.Z],
            vx_m_s=vx,
            vy_m_s=vy,
            vz_m_s=vz,
            ax_m_s2=ax,
            ay_m_s2=ay,
            az_m_s2=az,
            rotor_applied_norm=(n1, n2, n3, n4),
        )

    # --- actuator mapping -----------------------------------------------------------------
    def _rotor_commands(self, req: ActuatorRequest | None) -> list[float]:
        """The autopilot's outputs 1-4 (PX4 order, [0, 1], its own mixer and rate loop) as ω."""
        p = self.config.params
        if req is None:
            return [0.0] * 4
        norm = req.rotor_cmd_norm
        return [norm[PAPER_TO_PX4_MOTOR[i]] * p.rotor_speed_max_rad_s for i in range(4)]

    def _wheel_commands(self) -> list[float]:
        if self._drive_lr is None:
            return [0.0, 0.0]
        g = self.config.gear_ratio
        left, right = self._drive_lr  # drives.velocity_setpoint_rev_s("left"), ("right")
        return [
            motor_rev_s_to_wheel_rad_s(left.commanded_velocity_rev_s, g),
            motor_rev_s_to_wheel_rad_s(right.commanded_velocity_rev_s, g),
        ]

    # --- stepping -------------------------------------------------------------------------
    @property
    def physics_running(self) -> bool:
        return self.epoch_s is not None

    def step(self) -> None:
        """One physics step of the world (see the module docstring)."""
        t = self.t_s
        if self.faults.specs:
            self.faults.update(self.physics_t_s, self.physics_running)
        if self._step_index % self.config.io_every_steps:
            # Between I/O instants (lockstep): physics only, commands held.
            if self.physics_running:
                self._physics_step()
            self._step_index += 1
            self.t_s = self._step_index * self.h
            return
        self._telemetry = self._make_telemetry()
        self._feed_drives()
        sent: dict[str, list[int]] = {}
        if self.standin is not None:
            req = self.standin.receive(t, self._telemetry)
            self._request = req
            epoch_now = False
            if self.epoch_s is None and req.armed and req.mode == OFFBOARD and not req.failsafe_active:
                self.epoch_s = t
                self.epoch_wall_s = time.monotonic()
                self.epoch_cpu_s = time.process_time()
                self.standin.restart_streams(t)
                epoch_now = True
            if self.drives is not None:
                self.drives.step(t)
            # Counts before the ATTITUDE goes out: a fast companion may answer before we look.
            before = (self.standin.setpoints_received, self._can_counts())
            if epoch_now and self.config.lockstep:
                # PX4 entered OFFBOARD, so the companion streams setpoints (in lockstep one per
                # ATTITUDE), and wheel commands too if each drive got one since the last instant:
                # wait for both from this ATTITUDE on, so the physics starts with the companion's
                # answer to it rather than with whatever a not yet engaged channel held.
                self._mav_engaged = True
                last = self._can_at_last_instant
                if last is not None and all(a > b for a, b in zip(before[1], last, strict=False)):
                    self._can_engaged = True
            self._can_at_last_instant = before[1]
            if self.config.lockstep and self._can_after_wait is not None and self._can_engaged:
                # Frames that came between the end of the last wait and this ATTITUDE: resends.
                self.counters.extra_wheel_frames += sum(
                    max(0, a - b) for a, b in zip(before[1], self._can_after_wait, strict=False)
                )
                self._can_after_wait = None
            sent = self.standin.transmit()
            for name in self.faults.muted_endpoints:
                sent.pop(name, None)  # muted by a mavlink-silence fault: nothing went out there
        elif self.drives is not None:
            self.drives.step(t)
        att_sent = any(
            ATTITUDE_ID in ids for name, ids in sent.items() if name in self.config.companion_endpoints
        )
        if self.config.lockstep and att_sent:
            self._lockstep_wait(t, *before)
            if epoch_now and self._behind_at_epoch(req):
                # The companion answered the instant before this one only now (a late answer
                # at the engagement of a channel keeps it one instant behind a world with
                # nothing to compute): its answer to this ATTITUDE is on its way. Take it, so
                # the physics starts with the companion's first command of the mission.
                self.counters.epoch_catch_ups += 1
                self._lockstep_wait(t, before[0] + 1, [c + 1 for c in before[1]])
        elif self._truth is not None:
            self._truth.flush()  # no wait at this instant: keep the log current
        if self.standin is not None:
            self._note_answer_delays(att_sent)
        if self.faults.specs:
            self.faults.observe(self.physics_t_s, self._request)
        rotors = self._rotor_commands(self._request)
        wheels = self._wheel_commands()
        if not all(math.isfinite(x) for x in rotors + wheels):
            self.counters.non_finite_commands += 1
        self.plant.set_commands(rotors, wheels)
        if self.physics_running:
            self._physics_step()
        self._step_index += 1
        self.t_s = self._step_index * self.h

    def _physics_step(self) -> None:
        s0 = self.plant.state
        self._prev_body_v = s0[BODY_VELOCITY]
        dist = self.disturbance.sample(self.physics_t_s)
        self._last_dist = dist
        if self._truth is not None and self.counters.physics_steps % self.config.truth_log_every == 0:
            req = self._request
            last_sp = req.last_setpoint_t_s if req is not None else None
            drv = self._drive_columns()
            self._truth.row(
                [
                    self.physics_t_s,
                    *s0,
                    *self.plant.commands,
                    *dist,
                    float(bool(req and req.armed)),
                    float(bool(req and req.mode == OFFBOARD)),
                    float(bool(req and req.failsafe_active)),
                    round(self.t_s - last_sp, 9) if last_sp is not None else math.nan,
                    float(self.faults.active_mask),
                    *drv,
                ]
            )
        self.plant.step(self.h, dist)
        self.counters.physics_steps += 1
        self.physics_t_s = self.counters.physics_steps * self.h

    def _feed_drives(self) -> None:
        """Give the drives the plant's wheel speeds (motor rev/s) before they step."""
        if self._drive_lr is not None and self.physics_running:
            g = self.config.gear_ratio
            s = self.plant.state
            left, right = self._drive_lr  # drives.set_measured_velocity("left" / "right", ...)
            left.set_measured_velocity(wheel_rad_s_to_motor_rev_s(s[StateIndex.WHEEL_LEFT], g))
            right.set_measured_velocity(wheel_rad_s_to_motor_rev_s(s[StateIndex.WHEEL_RIGHT], g))

    def _drive_columns(self) -> list[float]:
        if self._drive_lr is None:
            return [math.nan] * 4
        left, right = self._drive_lr
        return [
            float(left.closed_loop),
            float(right.closed_loop),
            float(int(left.active_errors)),
            float(int(right.active_errors)),
        ]

    def _lockstep_wait(self, t: float, mav_before: int, can_before: list[int]) -> None:
        """Wait until the setpoint counter and each side's Set_Input_Vel counter pass the
        values they had when the ATTITUDE went out: the companion's outputs for this
        control instant have arrived. Sleeps on the sockets (no polling); only a peer
        silent for ``peer_timeout_s`` of wall time ends the wait otherwise."""
        assert self.standin is not None
        need_mav, need_can = self._mav_engaged, self._can_engaged and self.drives is not None
        if self._truth is not None:
            self._truth.flush()  # the ATTITUDE is out: write while the companion computes
        t0 = time.monotonic()
        deadline = t0 + self.config.peer_timeout_s
        self.counters.lockstep_waits += 1
        self._ended_wait = False
        if self.standin.armed:
            self._disarm_commands_armed = self.standin.counters.disarm_commands
        if self.standin.flying_offboard:
            self._exits_when_flying = self.standin.counters.offboard_exits_commanded
        t_mav = None
        gone = False
        while True:
            mav_ok = self.standin.setpoints_received > mav_before
            if mav_ok and t_mav is None:
                t_mav = time.monotonic()
            can_ok = self.drives is None or all(
                a > b for a, b in zip(self._can_counts(), can_before, strict=True)
            )
            if (mav_ok or not need_mav) and (can_ok or not need_can):
                t1 = time.monotonic()
                self.counters.wait_mavlink_s += (t_mav or t1) - t0
                self.counters.wait_can_s += t1 - (t_mav or t1)
                self.counters.max_wait_s = max(self.counters.max_wait_s, t1 - t0)
                break
            now = time.monotonic()
            if self.stop_requested:
                break
            if self.epoch_s is not None and self._out_by_command():
                # A command took the vehicle out of the companion's hands: disarmed since it was
                # last armed, or armed in another mode since it last flew in OFFBOARD (the
                # companion's safe stop: disarm, or HOLD in the rates profile; or the operator's).
                # A companion waiting for the HEARTBEAT that confirms its command answers no
                # ATTITUDE, so waiting would only stall the autopilot's clock. The world then
                # paces in real time (``pace``), as with nothing to wait for, until the vehicle
                # is armed (disarmed) or flies in OFFBOARD (HOLD) again. Taken out by a loss
                # action instead (a failsafe), the companion keeps answering every ATTITUDE and
                # the world stays in lockstep.
                self.counters.waits_ended_by_command += 1
                self._ended_wait = True
                break
            if (need_can or self._can_engaged) and self._can_peer_gone():
                # The hub saw the companion hang up: it is gone, wait for neither channel
                # until they deliver again. Also when only its setpoint is awaited (killed
                # between its wheel commands of one instant and its setpoint of the next):
                # a companion that used the hub is dead once it has left it.
                self._can_engaged = self._mav_engaged = need_can = need_mav = False
                gone = True
                continue
            if now > deadline:
                if len(self.counters.timeout_physics_times_s) < 100:
                    self.counters.timeout_physics_times_s.append(self.physics_t_s)
                if need_mav and not mav_ok:
                    self.counters.lockstep_timeouts_mavlink += 1
                    self._mav_engaged = False
                if need_can and not can_ok:
                    self.counters.lockstep_timeouts_can += 1
                    self._can_engaged = False
                break
            wait = min(deadline - now, 0.05)
            if need_can and not can_ok:
                # The wheel commands are the companion's last words of a cycle: once they are
                # here the setpoint (sent before them) is too, so one wake-up serves both.
                assert self.drives is not None
                self.drives.receive(t, wait_s=wait)  # sleeps on the bus until a frame comes
                # Same instant; the receive after the wait runs the rest. Also once the set-point
                # is in: a command that came with it (the companion's disarm in its safe stop)
                # is handled now, so a stop that sends no more wheel commands ends this wait.
                self.standin.drain()
            elif need_mav and not mav_ok:
                if self._can_engaged and self.drives is not None:
                    # The hub sees a peer hang up only when it reads from it: read what is
                    # pending (same instant), so a killed companion's hang-up ends this wait
                    # now, not after peer_timeout_s, while the autopilot's clock and its
                    # heartbeat stand still and a restarted companion hears none.
                    self.drives.receive(t)
                self.standin.wait_for_setpoints(mav_before, wait)
            else:
                time.sleep(0.0001)
        if self.drives is not None:
            self.drives.step(t)  # whatever else came with the answer
        self._request = self.standin.receive(t, self._telemetry)
        if gone:
            # Its last answer may have come with the hang-up: a channel of a companion that
            # has gone is not waited for (with no CAN peer left, no hang-up would end the wait).
            self._can_after_wait = None
            return
        # A channel that delivered is waited for from the next ATTITUDE on.
        self._mav_engaged = self.standin.setpoints_received > mav_before or self._mav_engaged
        if self.drives is not None:
            counts = self._can_counts()
            if self._can_engaged:  # more than one per side within the wait: a resend too
                self.counters.extra_wheel_frames += sum(
                    max(0, a - b - 1) for a, b in zip(counts, can_before, strict=True)
                )
            self._can_engaged = (
                all(a > b for a, b in zip(counts, can_before, strict=True)) or self._can_engaged
            )
            self._can_after_wait = counts

    def _out_by_command(self) -> bool:
        """Disarmed by a command since last seen armed, or commanded out of OFFBOARD (still
        armed) since last seen flying in it (see :meth:`_lockstep_wait`)."""
        assert self.standin is not None
        c = self.standin.counters
        if not self.standin.armed:
            return c.disarm_commands > self._disarm_commands_armed
        return not self.standin.flying_offboard and c.offboard_exits_commanded > self._exits_when_flying

    def _behind_at_epoch(self, before_wait: ActuatorRequest) -> bool:
        """At the physics epoch: did the wait take the companion's answer to the previous
        instant? The set-point in use is still the one from before this instant's ATTITUDE
        (the companion's first mission command differs from the idle stream it sent while
        waiting for OFFBOARD). Not judged by the number of setpoints: one answer may hold two
        (actuator-set's zero-rate keep-alive beside DO_SET_ACTUATOR). A companion that does
        not start flying at that instant answers idle too: the world then waits for it up to
        ``peer_timeout_s``, as for any silent peer."""
        if not self._mav_engaged:
            return False
        return _setpoint_key(self._request) == _setpoint_key(before_wait)

    def _note_answer_delays(self, att_sent: bool) -> None:
        """Histogram the stand-in steps from each ATTITUDE to the arrival of the setpoint
        and of both wheel commands that followed it (real time: the answer's timing)."""
        assert self.standin is not None
        c = self.counters
        if att_sent:
            # An answer still missing when the next ATTITUDE goes out came a period or more late.
            if self._answer_pending[0]:
                c.setpoint_delay_steps["late"] = c.setpoint_delay_steps.get("late", 0) + 1
            if self._answer_pending[1] and self._seen_can:
                c.wheel_delay_steps["late"] = c.wheel_delay_steps.get("late", 0) + 1
            self._att_step = self._step_index
            self._answer_pending = [True, True]
        if self._att_step is None:
            return
        delay = str((self._step_index - self._att_step) // self.config.io_every_steps)
        sp, can = self.standin.setpoints_received, self._can_counts()
        if self._answer_pending[0] and sp != self._seen_sp:
            c.setpoint_delay_steps[delay] = c.setpoint_delay_steps.get(delay, 0) + 1
            self._answer_pending[0] = False
        if self._answer_pending[1] and can and all(a != b for a, b in zip(can, self._seen_can, strict=False)):
            c.wheel_delay_steps[delay] = c.wheel_delay_steps.get(delay, 0) + 1
            self._answer_pending[1] = False
        self._seen_sp, self._seen_can = sp, can

    def _can_peer_gone(self) -> bool:
        """True when the drives' bus is a hub and no peer is connected any more."""
        peers = getattr(self.drives.bus, "peer_count", None) if self.drives is not None else None
        return peers == 0

    def _can_counts(self) -> list[int]:
        if self._drive_lr is None:
            return []
        left, right = self._drive_lr  # drives.input_vel_count("left"), ("right")
        return [left.input_vel_count, right.input_vel_count]

    def pace(self) -> None:
        """Real time (or lockstep with nothing to wait for): sleep until the wall clock
        reaches the simulated time."""
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0 = now - self.t_s
        waiting = (self._mav_engaged or self._can_engaged) and not self._ended_wait
        if self.config.lockstep and waiting and not self.faults.silenced:
            self._wall0 = now - self.t_s  # re-anchor: never sprint to catch up later
            return
        ahead = self._wall0 + self.t_s - now
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -0.05:
            self.counters.realtime_overruns += 1
            self._wall0 = now - self.t_s

    def close(self) -> None:
        if self._truth is not None:
            self._truth.close()


#: For each PX4 motor index, the paper rotor index (inverse of PAPER_TO_PX4_MOTOR).
_PX4_TO_PAPER = PX4_TO_PAPER_MOTOR


def _setpoint_key(req: ActuatorRequest | None) -> tuple[object, ...]:
    """The companion's set-point in use: its body rates and thrust with ``rates`` (the outputs
    there come from the stand-in's own rate loop), else the outputs it set."""
    if req is None:
        return ()
    if req.profile is SetpointProfile.RATES:
        return (req.profile, req.body_rate_sp_rad_s, req.thrust_sp_norm)
    return (req.profile, req.rotor_cmd_norm)
