"""The water plant as PX4's external simulator (PX4's ``simulator_mavlink`` HIL interface).

PX4 SITL started with ``-m none_iris`` (1.14, 1.15; ``iris`` on 1.13) connects as a TCP client to
127.0.0.1:4560 + instance and retries until a simulator listens. The protocol, as PX4 reads it
(``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp`` in 1.14/1.15,
``src/modules/simulator/simulator_mavlink.cpp`` in 1.13):

- HIL_SENSOR (id 0) carries the IMU (specific force, m/s², and body rates, rad/s, FRD), the
  magnetometer (gauss, FRD), the barometer (hPa, °C, pressure altitude m) with the
  ``fields_updated`` bits saying which groups are new (accel 0–2, gyro 3–5, mag 6–8, baro
  9, 11, 12; PX4's ``SensorSource``). Its ``time_usec`` **is PX4's clock** in lockstep
  (``px4_clock_settime``): PX4 advances only when the next HIL_SENSOR arrives.
- HIL_GPS (fix type 3, lat/lon 1e-7 deg, alt mm, velocity cm/s NED, eph/epv cm).
- HIL_ACTUATOR_CONTROLS comes back: ``controls[0..3]`` are PX4's motor outputs 1–4, 0..1
  (``actuator_outputs`` of the output functions PWM_MAIN_FUNCn in SITL), ``mode`` has bit 128
  while armed, ``flags`` bit 0 in lockstep.

Each sensor step (``HilConfig.sensor_hz``, 250 Hz as SITL's IMU_INTEG_RATE): sensors from the
true state of ``sitl_plant.physics.dynamics`` (exact accelerations from its derivative, seeded
white noise, since PX4's sensor voting flags a value that never changes as stale), the step is
sent, then, once PX4 has answered once, the simulator waits for the HIL_ACTUATOR_CONTROLS of that
step (the lockstep of Gazebo's ``mavlink_interface``) and for the companion's answer to the last
ATTITUDE (``CompanionRelay``), and advances the physics by one step.

Rotor mapping: PX4 motor i (quad-X order) → paper rotor via ``PAPER_TO_PX4_MOTOR``,
ω = u·ω_max (the stand-in's convention). The paddle-wheel drives stay emulated on CAN.
"""

from __future__ import annotations

import argparse
import bisect
import itertools
import json
import math
import random
import select
import signal
import socket
import statistics
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge import fastpath
from mavlink_bridge.px4_modes import Px4MainMode
from sitl_plant.physics.disturbance import Disturbance, DisturbanceSpec
from sitl_plant.physics.dynamics import WaterSurfacePlant, derivative, initial_state, ned_velocity
from vehicle.geometry import PAPER_TO_PX4_MOTOR
from vehicle.model import RobotParams

TWO_PI = 2.0 * math.pi

#: ``fields_updated`` groups of HIL_SENSOR (PX4 SimulatorMavlink.hpp ``SensorSource``).
ACCEL_BITS = 0b111
GYRO_BITS = 0b111000
MAG_BITS = 0b111000000
BARO_BITS = 0b1101000000000

#: Setpoint messages of the companion's profiles (what ends its control cycle); a COMMAND_LONG
#: is one only as MAV_CMD_DO_SET_ACTUATOR (actuator-set), not a stream request, arm or mode change.
SETPOINT_IDS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
    }
)


#: What the relay reads of PX4's traffic to the companion (the rest is forwarded unread).
WATCHED_FROM_PX4 = frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_HEARTBEAT})


def _robust_parser() -> mavlink.MAVLink:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser


def is_setpoint(msg: Any) -> bool:
    """The companion's message ends a control cycle (a setpoint of one of its profiles)."""
    mid = msg.get_msgId()
    if mid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
        return bool(msg.command == mavlink.MAV_CMD_DO_SET_ACTUATOR)
    return mid in SETPOINT_IDS


def is_disarm_command(msg: Any) -> bool:
    """MAV_CMD_COMPONENT_ARM_DISARM with param1 0 (disarm, forced or not)."""
    return bool(
        msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_LONG
        and msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        and msg.param1 == 0.0
    )


def is_offboard_exit_command(msg: Any) -> bool:
    """MAV_CMD_DO_SET_MODE to a PX4 main mode (param2) other than OFFBOARD: HOLD, the rates
    profile's safe stop when the operator chose it."""
    return bool(
        msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_LONG
        and msg.command == mavlink.MAV_CMD_DO_SET_MODE
        and math.isfinite(msg.param2)
        and int(msg.param2) != Px4MainMode.OFFBOARD
    )


TRUTH_COLUMNS = (
    "px4_time_s",
    "x",
    "y",
    "z",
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
    "u1",
    "u2",
    "u3",
    "u4",
    "armed",
)
"""Truth-log columns: PX4's clock (s; = ATTITUDE time_boot_ms / 1000), the true pose (NED m,
rad), body rates (rad/s), rotor and wheel speeds (rad/s), PX4's motor outputs 1–4 (0..1) and
PX4's armed flag."""


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """Where the local NED origin is on Earth, and the magnetic field there (WMM)."""

    lat_deg: float = 47.397742  # PX4 SITL's default home (Zürich)
    lon_deg: float = 8.545594
    alt_m: float = 488.0
    mag_ned_gauss: tuple[float, float, float] = (0.2150, 0.0117, 0.4279)
    """World Magnetic Model at the home: 0.479 G, declination 3.1°, inclination 63.3°."""


@dataclass(frozen=True, slots=True)
class SensorNoise:
    """White-noise standard deviations: m/s², rad/s, gauss, hPa."""

    accel: float = 0.02
    gyro: float = 0.002
    mag: float = 0.001
    baro_hpa: float = 0.0012


@dataclass(frozen=True, slots=True)
class HilConfig:
    """Simulator settings. Rates in Hz, times in s, pose NED m / rad."""

    instance: int = 0
    host: str = "127.0.0.1"
    physics_hz: float = 1000.0
    sensor_hz: float = 250.0
    gps_hz: float = 10.0
    mag_hz: float = 100.0
    baro_hz: float = 50.0
    seed: int = 0
    x0_m: float = 0.0
    y0_m: float = 0.0
    yaw0_rad: float = 0.0
    params: RobotParams = field(default_factory=RobotParams)
    origin: GeoOrigin = field(default_factory=GeoOrigin)
    noise: SensorNoise = field(default_factory=SensorNoise)
    disturbance: tuple[DisturbanceSpec, ...] = ()
    gear_ratio: float = 1.0
    signed_outputs: bool = False
    """Outputs 1–4 carry the Offboard Actuator Set functions (−1..1), not motor functions (0..1)."""
    actuator_timeout_s: float = 0.1
    """Wall time to wait for an armed PX4's HIL_ACTUATOR_CONTROLS of a step before going on."""
    attitude_timeout_s: float = 0.5
    """Wall time to hold PX4's clock for an overdue ATTITUDE of the companion's stream
    (:meth:`HilSimulator.attitude_overdue`) before going on: a dead-thread guard. PX4's mavlink
    thread got no core for up to 146 ms at a time in a suite run beside two busy processes, and
    0.1 s timed out 6 times in the companion's 1 s rate check (185.6 Hz measured, refused)."""
    attitude_give_up: int = 3
    """After this many such timeouts in a row (no hold that ended with the frame between them)
    the stream is no longer waited for: a PX4 whose stream does not come while its clock stands
    still must not cost a timeout per frame."""
    companion_timeout_s: float = 5.0
    """Wall time to wait for the companion's setpoint after an ATTITUDE before going on: only
    a companion that has stopped answering (it ended, or died) reaches it, once, as the channel
    is not waited for again until it delivers; a loaded machine must not (at 0.5 s one did, at
    load average 22 on 2 cores, and PX4's clock ran on without the companion's answer)."""
    pace_real_time_factor: float = 1.0
    """Once the companion is heard on the relay but sends no setpoints yet (it requests and
    measures its streams), PX4's clock runs at most this many times the wall clock: unpaced,
    lockstep PX4 runs several times faster than real time and the companion's socket overflows
    (frames lost, the delivered rate it measures too low). From its first setpoint on, the
    companion paces the loop itself."""

    @property
    def tcp_port(self) -> int:
        return 4560 + self.instance

    def __post_init__(self) -> None:
        steps = self.physics_hz / self.sensor_hz
        if abs(steps - round(steps)) > 1e-9 or steps < 1:
            raise ValueError(f"physics rate {self.physics_hz} Hz is not a multiple of {self.sensor_hz} Hz")
        for name in ("gps_hz", "mag_hz", "baro_hz"):
            if not 0 < getattr(self, name) <= self.sensor_hz:
                raise ValueError(f"{name} must be in (0, sensor_hz]")


# --- sensors: pure functions of the true state ---------------------------------------------


def specific_force_frd(s: Sequence[float], ds: Sequence[float], g: float) -> tuple[float, float, float]:
    """What an accelerometer reads, m/s² FRD: v̇_b + ω × v_b − Rᵀ g e_z (at rest: (0, 0, −g))."""
    u, v, w = s[3], s[4], s[5]
    p, q, r = s[9], s[10], s[11]
    sphi, cphi, sth, cth = math.sin(s[6]), math.cos(s[6]), math.sin(s[7]), math.cos(s[7])
    return (
        ds[3] + (q * w - r * v) + g * sth,
        ds[4] + (r * u - p * w) - g * cth * sphi,
        ds[5] + (p * v - q * u) - g * cth * cphi,
    )


def ned_to_body(s: Sequence[float], vec: Sequence[float]) -> tuple[float, float, float]:
    """Rᵀ(φ, θ, ψ) · vec: a NED vector in the FRD body frame."""
    sphi, cphi = math.sin(s[6]), math.cos(s[6])
    sth, cth = math.sin(s[7]), math.cos(s[7])
    spsi, cpsi = math.sin(s[8]), math.cos(s[8])
    n, e, d = vec
    return (
        cth * cpsi * n + cth * spsi * e - sth * d,
        (sphi * sth * cpsi - cphi * spsi) * n + (sphi * sth * spsi + cphi * cpsi) * e + sphi * cth * d,
        (cphi * sth * cpsi + sphi * spsi) * n + (cphi * sth * spsi - sphi * cpsi) * e + cphi * cth * d,
    )


def isa_pressure_hpa(alt_m: float) -> float:
    """International Standard Atmosphere pressure at ``alt_m`` above mean sea level, hPa."""
    return float(1013.25 * (1.0 - 2.25577e-5 * alt_m) ** 5.25588)


def isa_temperature_c(alt_m: float) -> float:
    return 15.0 - 0.0065 * alt_m


def local_to_geodetic(x_m: float, y_m: float, origin: GeoOrigin) -> tuple[float, float]:
    """NED offsets (m) → latitude, longitude (deg): the azimuthal equidistant projection PX4's
    ``MapProjection`` inverts, to well below a centimetre over a few hundred metres."""
    r_earth = 6371000.0
    lat0, lon0 = math.radians(origin.lat_deg), math.radians(origin.lon_deg)
    xr, yr = x_m / r_earth, y_m / r_earth
    c = math.hypot(xr, yr)
    if c == 0.0:
        return origin.lat_deg, origin.lon_deg
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(lat0) + xr * sin_c * math.cos(lat0) / c)
    lon = lon0 + math.atan2(yr * sin_c, c * math.cos(lat0) * cos_c - xr * math.sin(lat0) * sin_c)
    return math.degrees(lat), math.degrees(lon)


def rotor_speeds_from_outputs(
    controls: Sequence[float], params: RobotParams, signed: bool = False
) -> list[float]:
    """PX4 outputs 1–4 (quad-X order) → paper-order rotor speed commands, rad/s.

    ``pwm_out_sim`` (``PWMSim.cpp``) scales an output with a motor function to 0..1 and every
    other function, Offboard Actuator Set included, to −1..1: ``signed`` says the latter
    (u = (c + 1)/2). A non-finite output counts as 0 (the rotor stops)."""
    out = []
    for i in range(4):
        u = float(controls[PAPER_TO_PX4_MOTOR[i]])
        if signed:
            u = (u + 1.0) / 2.0
        u = min(max(u, 0.0), 1.0) if math.isfinite(u) else 0.0
        out.append(u * params.rotor_speed_max_rad_s)
    return out


#: Paper rotors 1 FL, 2 FR, 3 RR, 4 RL (``companion.control.allocation``): (x, y) in units of the
#: arm (FRD) and spin (+1 counter-clockwise seen from above, PX4's positive CA_ROTORn_KM).
_PAPER_ROTORS = ((1.0, -1.0, 1), (1.0, 1.0, -1), (-1.0, 1.0, 1), (-1.0, -1.0, -1))


def airframe_params(params: RobotParams, actuator_set: bool = False) -> dict[str, int | float]:
    """PX4 parameters of our airframe on the none_iris model: control allocation of our rotor
    geometry (CA_AIRFRAME 0 = multirotor; CA_ROTORn_PX/PY in m FRD, CA_ROTORn_KM = ±C_Q/C_T in m,
    + = CCW; PX4's motor order).

    ``actuator_set``: also PWM_MAIN_FUNC5 = 101 (Motor 1) on an output the plant ignores. In SITL
    ``pwm_out_sim`` publishes its outputs only on a cycle in which a motor or servo topic updated
    (``PWMSim::updateOutputs``: "only publish once we receive actuator_controls"), so with outputs
    1–4 on Actuator Set functions alone PX4 sends no HIL_ACTUATOR_CONTROLS at all; a motor
    function elsewhere clocks them. Hardware output drivers have no such gate.

    THR_MDL_FAC 1: our rotors' speed is linear in the output (ω = u·ω_max) and thrust quadratic
    in speed, so thrust ∝ u²; PX4's thrust model with factor 1 inverts exactly that, so that its
    own allocation (the rates profile) delivers the thrust it computes."""
    out: dict[str, int | float] = {"CA_AIRFRAME": 0, "CA_ROTOR_COUNT": 4, "THR_MDL_FAC": 1.0}
    if actuator_set:
        out["PWM_MAIN_FUNC5"] = 101
    km = params.torque_coeff_nm_s2 / params.thrust_coeff_n_s2
    for paper, (x, y, spin) in enumerate(_PAPER_ROTORS):
        k = PAPER_TO_PX4_MOTOR[paper]
        out[f"CA_ROTOR{k}_PX"] = x * params.arm_m
        out[f"CA_ROTOR{k}_PY"] = y * params.arm_m
        out[f"CA_ROTOR{k}_KM"] = spin * km
    return out


#: EKF2_GPS_DELAY for this simulator, ms. Its HIL_GPS carries the true state of the sensor step
#: it is sent at (no receiver latency); PX4 ≥ 1.15 sets this value for simulator_mavlink in its
#: own ``etc/init.d-posix/px4-rc.simulator``. PX4 1.14 leaves the 110 ms default of a hardware
#: receiver, so EKF2 fuses each fix 100 ms too early and its position leads the truth.
SIM_GPS_DELAY_MS = 10.0


def estimator_params() -> dict[str, int | float]:
    """PX4 parameters that tell EKF2 what this simulator's sensors are (on every PX4 version)."""
    return {"EKF2_GPS_DELAY": SIM_GPS_DELAY_MS}


# --- the companion relay ---------------------------------------------------------------------


class CompanionRelay:
    """A UDP forwarder on PX4's onboard link: PX4 (14580 + i → 14540 + i, 14549 above 9) ⇄ the companion.

    It binds 14540 + i (where PX4 sends) for instances 0–9, forwards every datagram to the
    companion's UDP port and the companion's replies back to 14580 + i, unchanged. Above 9
    PX4 sends to 14549, shared by all of them (``px4-rc.mavlink``); the relay then binds a free
    port and sends PX4 a one-byte datagram (which PX4's MAVLink parser discards) every
    ``KNOCK_INTERVAL_S`` until PX4 answers: PX4 answers the first address it hears from
    (``mavlink_receiver.cpp``, "partner IP"). It parses both directions only to see PX4's
    ATTITUDE (the companion's control clock), PX4's HEARTBEAT (armed, mode) and the
    companion's setpoints, for the lockstep handshake.
    """

    KNOCK_INTERVAL_S = 0.5

    def __init__(self, instance: int, companion_port: int, host: str = "127.0.0.1") -> None:
        self.px4_addr = (host, 14580 + instance)
        self.companion_addr = (host, companion_port)
        self.px4_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.px4_sock.bind((host, 14540 + instance if instance <= 9 else 0))
        self.px4_sock.setblocking(False)
        self._knock = instance > 9
        self._knocked_at = -math.inf
        self.heard_px4 = False
        self.comp_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.comp_sock.bind((host, 0))
        self.comp_sock.setblocking(False)
        self._parser = _robust_parser()
        self._decoder = fastpath.HotDecoder(self._parse_datagram)
        self.attitudes = 0
        self.setpoints = 0
        self.attitude_interval_ms: float | None = None
        """The ATTITUDE interval the companion asked PX4 for (SET_MESSAGE_INTERVAL), ms."""
        self.disarm_commands = 0
        self.offboard_exit_commands = 0
        """The companion's DO_SET_MODE commands to a mode other than OFFBOARD (HOLD)."""
        self.stop_pending = False
        """The companion commanded a disarm or HOLD and has sent no setpoint since (its safe
        stop waits for the HEARTBEAT that confirms it and sends none meanwhile)."""
        self.px4_custom_mode: int | None = None
        self.px4_armed = False
        self.forwarded = [0, 0]
        self.last_attitude_ms: int | None = None
        self.recent_attitude_gaps_ms: deque[int] = deque(maxlen=16)
        """The last gaps, ms (:meth:`HilSimulator.attitude_overdue`: never due sooner than PX4 delivers)."""
        self.attitude_gaps_ms: dict[int, int] = {}
        """Gaps between successive forwarded ATTITUDEs on PX4's clock (time_boot_ms) → count."""

    def pump(self) -> None:
        """Forward everything pending, both ways (and knock on PX4 until it has answered)."""
        if self._knock and not self.heard_px4 and time.monotonic() - self._knocked_at > self.KNOCK_INTERVAL_S:
            self._knocked_at = time.monotonic()
            self.px4_sock.sendto(b"\x00", self.px4_addr)
        while True:
            try:
                data = self.px4_sock.recv(65535)
            except BlockingIOError:
                break
            self.heard_px4 = True
            self.comp_sock.sendto(data, self.companion_addr)
            self.forwarded[0] += 1
            for msg in self._decoder.decode(data, WATCHED_FROM_PX4):
                mid = msg.get_msgId()
                if mid == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                    self.attitudes += 1
                    ms = int(msg.time_boot_ms)
                    if self.last_attitude_ms is not None:
                        gap = ms - self.last_attitude_ms
                        self.attitude_gaps_ms[gap] = self.attitude_gaps_ms.get(gap, 0) + 1
                        self.recent_attitude_gaps_ms.append(gap)
                    self.last_attitude_ms = ms
                elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT and msg.get_srcComponent() == 1:
                    self.px4_custom_mode = msg.custom_mode
                    self.px4_armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        while True:
            try:
                data = self.comp_sock.recv(65535)
            except BlockingIOError:
                break
            self.px4_sock.sendto(data, self.px4_addr)
            self.forwarded[1] += 1
            for msg in self._decoder.decode(data, SETPOINT_IDS):
                if is_setpoint(msg):
                    self.setpoints += 1
                    self.stop_pending = False
                elif is_disarm_command(msg):
                    self.disarm_commands += 1
                    self.stop_pending = True
                elif is_offboard_exit_command(msg):
                    self.offboard_exit_commands += 1
                    self.stop_pending = True
                elif (
                    msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_LONG
                    and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
                    and int(msg.param1) == mavlink.MAVLINK_MSG_ID_ATTITUDE
                ):
                    # param2: interval in µs; 0 = PX4's default rate, -1 = off
                    self.attitude_interval_ms = msg.param2 / 1000.0 if msg.param2 > 0 else None

    def _parse_datagram(self, data: bytes) -> list[Any]:
        """pymavlink's messages of one datagram (or one frame of it); a truncated frame's
        leftovers are dropped with it, not joined to the next datagram."""
        msgs = self._parser.parse_buffer(data) or []
        if self._parser.buf_len() > 0:
            self._parser = _robust_parser()
        return msgs

    def wait_readable(self, timeout_s: float) -> None:
        select.select([self.px4_sock, self.comp_sock], [], [], timeout_s)

    def close(self) -> None:
        self.px4_sock.close()
        self.comp_sock.close()


# --- the simulator ---------------------------------------------------------------------------


@dataclass
class HilCounters:
    sensor_steps: int = 0
    gps_sent: int = 0
    actuator_msgs: int = 0
    actuator_timeouts: int = 0
    attitude_waits: int = 0
    attitude_timeouts: int = 0
    companion_timeouts: int = 0
    waits_ended_stop: int = 0
    non_finite_outputs: int = 0
    bad_frames: int = 0
    px4_armed_steps: int = 0


class HilSimulator:
    """Serve one PX4 SITL instance: accept its TCP connection, then step the plant with it."""

    MAX_EVENTS = 200

    def __init__(self, config: HilConfig, drives: Any = None, relay: CompanionRelay | None = None) -> None:
        self.config = config
        self.drives = drives
        self._wheel_drives: tuple[Any, ...] = () if drives is None else (drives.left, drives.right)
        """The (left, right) drives of ``drives``, read directly in every step."""
        self.relay = relay
        p = config.params
        self.plant = WaterSurfacePlant(p, initial_state(config.x0_m, config.y0_m, config.yaw0_rad, params=p))
        self.plant.set_commands([0.0] * 4, [0.0, 0.0])
        self.disturbance = Disturbance(config.disturbance, config.seed)
        self.rng = random.Random(config.seed)
        self.steps_per_sensor = round(config.physics_hz / config.sensor_hz)
        self.h = 1.0 / config.physics_hz
        self.counters = HilCounters()
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
        self.mav.robust_parsing = True
        self.outputs: list[float] = [0.0] * 16
        self.px4_armed = False
        self.px4_lockstep_flag = False
        self._server: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._companion_engaged = False
        self._can_engaged = False
        self._step = 0
        self._truth: IO[str] | None = None
        self._pace_anchor: tuple[float, float] | None = None
        self._last_output_us: int | None = None
        self._output_gaps_us: deque[int] = deque(maxlen=64)
        self._weighed_gaps_us: list[int] | None = None
        """The gaps :meth:`outputs_due` weighs, sorted; None: to be taken from the history again."""
        self.wall_clock: Callable[[], float] = time.monotonic
        """The wall clock of the pacing (s); tests inject their own."""
        self.attitude_age_ms: dict[int, int] = {}
        """PX4's clock at the step in which an ATTITUDE reached the relay minus that ATTITUDE's
        time_boot_ms (ms) → steps: how old the companion's attitude is when it answers."""
        self.paced_steps = 0
        self.events: list[tuple[float, str]] = []
        """The lockstep's timeouts as they happened: (PX4 time s, what), the first
        ``MAX_EVENTS`` (the counters count them all): where a flight lost its lockstep."""
        self._attitude_timed_out_at: int | None = None
        self._attitude_timeouts_in_a_row = 0
        self._answered: tuple[int, int, tuple[int, ...]] | None = None
        """(ATTITUDEs forwarded, setpoints, wheel commands per drive) when the companion's last
        answer was waited for: an ATTITUDE forwarded after it, in whatever part of a step the
        relay was pumped, is waited for in the next wait (not only those of one step's window)."""

    def _event(self, what: str) -> None:
        if len(self.events) < self.MAX_EVENTS:
            self.events.append((self.time_usec * 1e-6, what))

    @property
    def time_usec(self) -> int:
        """PX4's clock at the current step, µs (starts at one sensor period)."""
        return (self._step + 1) * round(1e6 / self.config.sensor_hz)

    # --- connection ---------------------------------------------------------------------
    def listen(self) -> None:
        """Open the TCP server PX4's simulator_mavlink connects to (4560 + instance)."""
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((self.config.host, self.config.tcp_port))
        srv.listen(1)
        self._server = srv

    def accept(self, timeout_s: float) -> None:
        """Wait (wall clock) for PX4 to connect; ``TimeoutError`` with the port otherwise."""
        assert self._server is not None, "listen() first"
        self._server.settimeout(timeout_s)
        try:
            conn, _ = self._server.accept()
        except TimeoutError:
            raise TimeoutError(
                f"PX4 did not connect to TCP {self.config.host}:{self.config.tcp_port} in {timeout_s:.0f} s"
            ) from None
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self._conn = conn

    def open_truth_log(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._truth = open(path, "w", buffering=1)  # noqa: SIM115 - closed in close()
        self._truth.write(",".join(TRUTH_COLUMNS) + "\n")

    # --- one step -----------------------------------------------------------------------
    def sensor_values(self) -> list[tuple[type[mavlink.MAVLink_message], tuple[Any, ...]]]:
        """(class, constructor values) of this sensor step's messages: HIL_GPS when due, then
        HIL_SENSOR. Draws the step's sensor noise, so call it once per step."""
        c, s = self.config, self.plant.state
        p = c.params
        t_us = self.time_usec
        n = self._step
        ds = derivative(s, self.plant.commands, self.disturbance.sample(self.plant.t_s), p)
        gauss = self.rng.gauss
        acc = [a + gauss(0.0, c.noise.accel) for a in specific_force_frd(s, ds, p.gravity_m_s2)]
        gyro = [w + gauss(0.0, c.noise.gyro) for w in (s[9], s[10], s[11])]
        fields = ACCEL_BITS | GYRO_BITS
        mag = [0.0, 0.0, 0.0]
        if n % round(c.sensor_hz / c.mag_hz) == 0:
            fields |= MAG_BITS
            mag = [m + gauss(0.0, c.noise.mag) for m in ned_to_body(s, c.origin.mag_ned_gauss)]
        alt = c.origin.alt_m - s[2]
        pressure, temp = 0.0, 0.0
        if n % round(c.sensor_hz / c.baro_hz) == 0:
            fields |= BARO_BITS
            pressure = isa_pressure_hpa(alt) + gauss(0.0, c.noise.baro_hpa)
            temp = isa_temperature_c(alt)
        out: list[tuple[type[mavlink.MAVLink_message], tuple[Any, ...]]] = []
        if n % round(c.sensor_hz / c.gps_hz) == 0:
            lat, lon = local_to_geodetic(s[0], s[1], c.origin)
            vn, ve, vd = ned_velocity(s)
            cog = math.degrees(math.atan2(ve, vn)) % 360.0
            gps = (
                t_us,
                3,
                round(lat * 1e7),
                round(lon * 1e7),
                round(alt * 1000.0),
                30,
                40,
                round(math.hypot(vn, ve) * 100.0),
                round(vn * 100.0),
                round(ve * 100.0),
                round(vd * 100.0),
                round(cog * 100.0) % 36000,
                10,
            )
            out.append((mavlink.MAVLink_hil_gps_message, gps))
            self.counters.gps_sent += 1
        sensor = (t_us, *acc, *gyro, *mag, pressure, 0.0, alt, temp, fields, 0)
        out.append((mavlink.MAVLink_hil_sensor_message, sensor))
        return out

    def sensor_messages(self) -> list[Any]:
        """This sensor step's messages as pymavlink objects (:meth:`sensor_values`)."""
        return [cls(*values) for cls, values in self.sensor_values()]

    def sensor_frames(self) -> bytes:
        """This sensor step's messages as the bytes that go to PX4: ``fastpath.pack_values``
        (pymavlink's own layouts and CRC), the sequence number advancing per frame as
        ``MAVLink.send`` advances it (:meth:`sensor_values`)."""
        return b"".join(fastpath.pack_values(cls, values, self.mav) for cls, values in self.sensor_values())

    def _send(self, data: bytes) -> None:
        assert self._conn is not None
        self._conn.setblocking(True)
        try:
            self._conn.sendall(data)
        finally:
            self._conn.setblocking(False)

    def _receive(self) -> int:
        """Read what PX4 sent; the number of HIL_ACTUATOR_CONTROLS among it."""
        assert self._conn is not None
        got = 0
        while True:
            try:
                data = self._conn.recv(65536)
            except BlockingIOError:
                return got
            if not data:
                raise ConnectionError("PX4 closed the simulator connection")
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    self.counters.bad_frames += 1
                elif msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
                    got += 1
                    self._take_outputs(msg)

    def _take_outputs(self, msg: Any) -> None:
        self.counters.actuator_msgs += 1
        t = int(msg.time_usec)
        if self._last_output_us is not None and t > self._last_output_us:
            self._output_gaps_us.append(t - self._last_output_us)
            self._weighed_gaps_us = None
        self._last_output_us = t
        self.px4_armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.px4_lockstep_flag = bool(msg.flags & 1)
        controls = list(msg.controls)
        if not all(math.isfinite(x) for x in controls[:4]):
            self.counters.non_finite_outputs += 1
        self.outputs = controls

    def outputs_due(self) -> bool:
        """PX4's rate loop likely runs in this step (µs to the step): of the recent gaps between
        HIL_ACTUATOR_CONTROLS stamps that followed a gap like the last one, those at least as
        long as the time since the last outputs, half or more ended at this age (the hazard of
        the next gap given the last). With sensor steps finer than PX4's rate loop
        (``sensor_hz`` above IMU_GYRO_RATEMAX) not every step has outputs, and a wait in vain
        costs ``actuator_timeout_s``. Seen at 500 Hz on PX4 1.15: every 4 ms with a rare 2 ms
        gap, and with actuator-set (its commands publish outputs too) 2 and 6 ms in turn. At
        250 Hz every step has outputs. With no such history, or an age longer than all of it,
        it waits."""
        if self._last_output_us is None or not self._output_gaps_us:
            return True
        half_step = 500_000 / self.config.sensor_hz
        weighed = self._weighed_gaps_us
        if weighed is None:  # a gap came since the last call: weigh the history again
            gaps = self._output_gaps_us
            last = gaps[-1]
            after_last = [b for a, b in itertools.pairwise(gaps) if abs(a - last) < half_step]
            weighed = self._weighed_gaps_us = sorted(after_last or gaps)
        age = self.time_usec - self._last_output_us
        shorter = bisect.bisect_right(weighed, age - half_step)  # gaps over before this step
        longer = len(weighed) - shorter
        if not longer:
            return True
        ending_now = bisect.bisect_left(weighed, age + half_step) - shorter
        return 2 * ending_now >= longer

    def _wait_for_actuators(self) -> None:
        """Take PX4's outputs of this step. While PX4 is armed (its last HIL_ACTUATOR_CONTROLS
        says so) and its rate loop runs in this step (:meth:`outputs_due`) wait for them,
        bounded by ``actuator_timeout_s``; disarmed PX4 drives nothing and publishes its
        outputs irregularly, so then the step goes on at once."""
        assert self._conn is not None
        deadline = time.monotonic() + self.config.actuator_timeout_s
        while True:
            if self.relay is not None:
                self.relay.pump()
            if self._receive() or not self.px4_armed or not self.outputs_due():
                return
            left = deadline - time.monotonic()
            if left <= 0:
                self.counters.actuator_timeouts += 1
                self._event("actuator timeout")
                return
            socks: list[Any] = [self._conn]
            if self.relay is not None:
                socks += [self.relay.px4_sock, self.relay.comp_sock]
            select.select(socks, [], [], min(left, 0.01))

    def attitude_overdue(self) -> bool:
        """The companion's ATTITUDE stream is a frame behind: the step about to go to PX4
        (``time_usec``) reaches the last ATTITUDE's time_boot_ms plus twice the interval the
        companion asked for (4 ms at 250 Hz; the commonest of the last 16 gaps when that is
        longer), so the frame due between them has not come. PX4's
        mavlink thread is not in PX4's lockstep: on a loaded machine it runs late on PX4's clock
        and sends only the newest attitude, and the companion loses a control period (seen under
        load on 1.15.2: 7 % of the gaps 8–16 ms). Not waited for: before the companion has asked
        for the stream (PX4's boot and its default stream are not the companion's: on them the
        frames need not come while PX4's clock stands), after a timeout until the next ATTITUDE,
        and for good after ``attitude_give_up`` timeouts in a row."""
        r = self.relay
        if r is None or r.last_attitude_ms is None or r.attitude_interval_ms is None:
            return False
        if len(r.recent_attitude_gaps_ms) < 8:
            return False
        if self._attitude_timed_out_at == r.last_attitude_ms:
            return False
        if self._attitude_timeouts_in_a_row >= self.config.attitude_give_up:
            return False
        # Not shorter than the gaps PX4 delivers: its mavlink loop sleeps on PX4's clock, so a
        # frame due sooner than its loop wakes does not come while that clock stands.
        now_ms = self.time_usec // 1000
        if now_ms < r.last_attitude_ms + 2 * r.attitude_interval_ms:
            return False  # not due even at the asked interval (the commonest gap is not shorter)
        usual = max(r.attitude_interval_ms, statistics.mode(r.recent_attitude_gaps_ms))
        return now_ms >= r.last_attitude_ms + 2 * usual

    def _wait_for_attitude(self) -> None:
        """Hold PX4's clock while :meth:`attitude_overdue`, bounded by ``attitude_timeout_s``."""
        r = self.relay
        if r is None:
            return
        r.pump()
        if not self.attitude_overdue():
            return
        self.counters.attitude_waits += 1
        deadline = self.wall_clock() + self.config.attitude_timeout_s
        while self.attitude_overdue():
            left = deadline - self.wall_clock()
            if left <= 0:
                self.counters.attitude_timeouts += 1
                self._attitude_timeouts_in_a_row += 1
                self._attitude_timed_out_at = r.last_attitude_ms
                gave_up = self._attitude_timeouts_in_a_row >= self.config.attitude_give_up
                self._event("attitude timeout" + (": the stream is no longer waited for" if gave_up else ""))
                return
            r.wait_readable(min(left, 0.005))
            r.pump()
        self._attitude_timeouts_in_a_row = 0

    def _can_counts(self) -> tuple[int, ...]:
        """Set_Input_Vel commands each drive (left, right) has taken so far."""
        return tuple(d.input_vel_count for d in self._wheel_drives)

    def _wait_for_companion(
        self, attitudes_before: int, setpoints_before: int, can_before: tuple[int, ...]
    ) -> None:
        """If an ATTITUDE went to the companion during the step, wait (bounded) for its answer:
        the next setpoint on MAVLink and, once it has sent any, a wheel command to each drive.
        A channel that timed out is not waited for again until it delivers (a stopped or
        killed companion never stalls the plant)."""
        r = self.relay
        if r is None:
            return
        r.pump()
        if r.attitudes == attitudes_before or r.setpoints == 0:
            # no ATTITUDE out since the last answer, or the companion has not started
            self._answered = (
                r.attitudes if r.setpoints == 0 else attitudes_before,
                r.setpoints,
                self._can_counts(),
            )
            return
        covered = r.attitudes

        def mav_ok() -> bool:
            # A disarm or HOLD command answers too: the companion's safe stop sends no setpoint
            # until the HEARTBEAT confirms it, and that needs PX4's clock to run (a wait held it
            # companion_timeout_s: PX4 acknowledged the disarm after the companion had given up
            # on it, and a HOLD stop took 5 s of wall time). PX4 is then paced in real time
            # (``_pace``).
            return r.setpoints > setpoints_before or not self._companion_engaged or r.stop_pending

        def can_ok() -> bool:
            # after its disarm or HOLD command the companion's safe stop has set the wheels to 0 and the
            # drives to IDLE: it sends no wheel command per ATTITUDE until its next setpoint
            if self.drives is None or not self._can_engaged or r.stop_pending:
                return True
            return all(a > b for a, b in zip(self._can_counts(), can_before, strict=True))

        deadline = self.wall_clock() + self.config.companion_timeout_s
        while not (mav_ok() and can_ok()):
            left = deadline - self.wall_clock()
            if left <= 0:
                self.counters.companion_timeouts += 1
                missing = ("" if mav_ok() else " (setpoint)") + ("" if can_ok() else " (wheels)")
                self._event("companion timeout" + missing)
                self._companion_engaged = self._companion_engaged and r.setpoints > setpoints_before
                self._can_engaged = self._can_engaged and can_ok()
                break
            if self.drives is not None and mav_ok():
                # frames only: the drives run their control loop once per step, after the wait
                self.drives.receive(self.time_usec * 1e-6, wait_s=min(left, 0.005))
            else:
                r.wait_readable(min(left, 0.005))
            r.pump()
        if r.stop_pending:
            self.counters.waits_ended_stop += 1
        if r.setpoints > setpoints_before:
            self._companion_engaged = True
        if self.drives is not None and all(
            a > b for a, b in zip(self._can_counts(), can_before, strict=True)
        ):
            self._can_engaged = True
        self._answered = (covered, r.setpoints, self._can_counts())

    def _pace(self) -> None:
        """Hold PX4's clock to ``pace_real_time_factor`` × wall time while the companion is heard
        on the relay but not yet answering each ATTITUDE with a setpoint (see ``HilConfig``), or
        has commanded a disarm or HOLD and sent no setpoint since."""
        r = self.relay
        if r is None or r.forwarded[1] == 0 or (r.setpoints > 0 and not r.stop_pending):
            self._pace_anchor = None
            return
        t = self.time_usec * 1e-6
        if self._pace_anchor is None:
            self._pace_anchor = (self.wall_clock(), t)
        wall0, t0 = self._pace_anchor
        due = wall0 + (t - t0) / self.config.pace_real_time_factor
        self.paced_steps += 1
        while (left := due - self.wall_clock()) > 0:
            r.wait_readable(min(left, 0.005))
            r.pump()

    def step(self) -> None:
        """One sensor step: sensors out, PX4's outputs in, physics for one sensor period."""
        self._pace()
        self._wait_for_attitude()
        r = self.relay
        if r is not None and self._answered is None:
            self._answered = (r.attitudes, r.setpoints, self._can_counts())
        # what the companion had answered when it was last waited for: an ATTITUDE the relay
        # forwarded since, also one it forwarded while holding for it or pacing at the start of
        # this step (after the last wait), is answered before the physics steps
        att_mark, sp_mark, can_before = self._answered if self._answered is not None else (0, 0, ())
        before = (att_mark, sp_mark)
        self._send(self.sensor_frames())
        self._wait_for_actuators()
        self._wait_for_companion(*before, can_before)
        if r is not None and r.attitudes > before[0] and r.last_attitude_ms is not None:
            age = self.time_usec // 1000 - r.last_attitude_ms
            self.attitude_age_ms[age] = self.attitude_age_ms.get(age, 0) + 1
        p = self.config.params
        rotors = (
            rotor_speeds_from_outputs(self.outputs[:4], p, self.config.signed_outputs)
            if self.px4_armed
            else [0.0] * 4
        )
        wheels = [0.0, 0.0]
        t = self.time_usec * 1e-6
        if self.drives is not None:
            g = self.config.gear_ratio
            s = self.plant.state
            left, right = self._wheel_drives
            left.set_measured_velocity(s[16] * g / TWO_PI)
            right.set_measured_velocity(s[17] * g / TWO_PI)
            self.drives.step(t)
            wheels = [left.commanded_velocity_rev_s * TWO_PI / g, right.commanded_velocity_rev_s * TWO_PI / g]
        self.plant.set_commands(rotors, wheels)
        if self.px4_armed:
            self.counters.px4_armed_steps += 1
        if self._truth is not None:
            s = self.plant.state
            row = [t, *s[0:3], *s[6:18], *self.outputs[:4], float(self.px4_armed)]
            self._truth.write(",".join(map(repr, map(float, row))) + "\n")
        for _ in range(self.steps_per_sensor):
            self.plant.step(self.h, self.disturbance.sample(self.plant.t_s))
        self._step += 1
        self.counters.sensor_steps += 1

    def close(self) -> None:
        for sock in (self._conn, self._server):
            if sock is not None:
                sock.close()
        self._conn = self._server = None
        if self._truth is not None:
            self._truth.close()
            self._truth = None

    def run(self, duration_s: float | None, stop: Callable[[], bool] = lambda: False) -> None:
        """Step until ``duration_s`` of PX4 time has passed or ``stop()`` says so."""
        end = None if duration_s is None else duration_s * 1e6
        while not stop() and (end is None or self.time_usec <= end):
            self.step()


class SimulatorThread:
    """Run a :class:`HilSimulator` on a thread (tests, the demo): ``start`` accepts PX4's
    connection and steps until ``stop``; an error ends the thread and is kept in ``error``."""

    def __init__(self, sim: HilSimulator, connect_timeout_s: float = 120.0) -> None:
        import threading

        self.sim = sim
        self.connect_timeout_s = connect_timeout_s
        self.error: BaseException | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="hil-simulator", daemon=True)

    def _run(self) -> None:
        try:
            self.sim.accept(self.connect_timeout_s)
            self.sim.run(None, lambda: self._stop)
        except (OSError, ConnectionError, TimeoutError) as e:
            self.error = e

    def start(self) -> SimulatorThread:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop = True
        self._thread.join(10.0)
        self.sim.close()

    def __enter__(self) -> SimulatorThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --- the process -------------------------------------------------------------------------------


def _pose(text: str) -> tuple[float, float, float]:
    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected X,Y,YAW (m, m, rad)") from None
    return x, y, yaw


def _disturbance(text: str) -> DisturbanceSpec:
    ch, _, rest = text.partition(":")
    try:
        vals = [float(x) for x in rest.split(",")] if rest else [0.0]
        return DisturbanceSpec(ch, vals[0], vals[1] if len(vals) > 1 else 0.0)
    except (ValueError, IndexError) as e:
        raise argparse.ArgumentTypeError(f"{text!r}: {e}; form CHANNEL:MEAN[,VAR]") from None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="cdr-px4-sim", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--instance", type=int, default=0, help="PX4 SITL instance (TCP 4560 + i)")
    ap.add_argument("--start", type=_pose, default=(0.0, 0.0, 0.0), help="initial X,Y,YAW (m, m, rad)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sensor-hz", type=float, default=250.0, help="HIL_SENSOR rate = PX4's clock step, Hz")
    ap.add_argument("--duration", type=float, help="stop after this much PX4 time, s")
    ap.add_argument("--connect-timeout", type=float, default=120.0, help="wall s to wait for PX4")
    ap.add_argument("--truth-log", type=Path)
    ap.add_argument("--summary-json", type=Path)
    ap.add_argument(
        "--signed-outputs",
        action="store_true",
        help="outputs 1-4 are on Offboard Actuator Set functions (-1..1, the actuator-set profile)",
    )
    ap.add_argument("--relay-to", type=int, metavar="PORT", help="relay PX4's onboard link to this UDP port")
    can = ap.add_mutually_exclusive_group()
    can.add_argument(
        "--can-server", metavar="HOST:PORT", help="emulated ODrives on a python-can-remote server"
    )
    can.add_argument(
        "--can-hub",
        metavar="NAME",
        help="emulated ODrives on a Unix-socket CAN hub (unixcan; '@NAME' abstract, else a socket "
        "path); peers join with --can unixcan:NAME",
    )
    ap.add_argument(
        "--disturbance",
        type=_disturbance,
        action="append",
        default=[],
        metavar="CHANNEL:MEAN[,VAR]",
        help="disturbance acceleration on a channel (repeatable; default none)",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    sys.setswitchinterval(1e-3)
    relay = server = bus = drives = None
    try:
        cfg = HilConfig(
            instance=a.instance,
            seed=a.seed,
            sensor_hz=a.sensor_hz,
            x0_m=a.start[0],
            y0_m=a.start[1],
            yaw0_rad=a.start[2],
            disturbance=tuple(a.disturbance),
            signed_outputs=a.signed_outputs,
        )
        ready: dict[str, Any] = {"tcp_port": cfg.tcp_port}
        if a.relay_to:
            relay = CompanionRelay(a.instance, a.relay_to)
            ready["relay_companion_port"] = a.relay_to
        if a.can_server or a.can_hub:
            from can_paddles.bus import BusConfig, RemoteCanServer, open_bus, parse_host_port
            from sitl_plant.odrive.emulated import EmulatedDrivePair

            if a.can_hub:
                bus = open_bus(BusConfig("unixcan", a.can_hub, kwargs={"listen": True}))
                ready["can_bus"] = f"unixcan:{a.can_hub}"
            else:
                host, port = parse_host_port(a.can_server)
                server = RemoteCanServer(host, port, channel=f"cdr-px4-sim-{time.monotonic_ns()}").start()
                bus = open_bus(server.local_config())
                ready["can_url"] = server.url
            drives = EmulatedDrivePair(bus, (0, 1))
        sim = HilSimulator(cfg, drives, relay)
        sim.listen()
        if a.truth_log:
            sim.open_truth_log(a.truth_log)
    except (OSError, ValueError) as e:
        where = f"instance {a.instance}: " if isinstance(e, OSError) else ""
        print(f"cdr-px4-sim: {where}{e}", file=sys.stderr)
        if relay is not None:
            relay.close()
        if bus is not None:
            bus.shutdown()
        if server is not None:
            server.stop()
        return 2
    stop = False

    def on_signal(_signum: int, _frame: object) -> None:
        nonlocal stop
        stop = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    print("READY " + json.dumps(ready), flush=True)
    wall0 = time.monotonic()
    code = 0
    try:
        sim.accept(a.connect_timeout)
        sim.run(a.duration, lambda: stop)
    except (TimeoutError, ConnectionError, OSError) as e:
        print(f"cdr-px4-sim: {e}", file=sys.stderr)
        code = 1
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        wall = time.monotonic() - wall0
        sim.close()
        summary: dict[str, Any] = {
            "px4_time_s": sim.time_usec * 1e-6,
            "wall_time_s": wall,
            # CPU s of this process (all its threads) from start-up: what a flight costs here
            "cpu_s": time.process_time(),
            "counters": sim.counters.__dict__,
            "px4_lockstep": sim.px4_lockstep_flag,
            "events": sim.events,
        }
        if relay is not None:
            summary["relay"] = {
                "attitudes": relay.attitudes,
                "setpoints": relay.setpoints,
                "disarm_commands": relay.disarm_commands,
                "offboard_exit_commands": relay.offboard_exit_commands,
                "paced_steps": sim.paced_steps,
                "attitude_age_ms": dict(sorted(sim.attitude_age_ms.items())),
                "attitude_gaps_ms": dict(sorted(relay.attitude_gaps_ms.items())),
            }
            relay.close()
        if drives is not None:
            summary["can"] = drives.counters.as_dict()
        if bus is not None:
            bus.shutdown()
        if server is not None:
            server.stop()
        print("SIM_SUMMARY " + json.dumps(summary, default=str), flush=True)
        if a.summary_json:
            a.summary_json.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return code


if __name__ == "__main__":
    sys.exit(main())
