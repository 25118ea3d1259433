"""In-process lockstep simulation: plant at the physics rate, controller at its own rate with
zero-order hold between (defaults 1 kHz and 250 Hz). Deterministic for a given seed.

``run_channel`` runs one single-axis law on the SISO model; ``run_flight`` runs the whole
``FlightController`` on the 6-DOF plant (optionally with seeded ``SensorNoise`` on the
attitude and rates the controller measures; off by default) and an injected ``Latency``
(a pure delay of the measurement, PX4's gyro low-pass on the measured rates, pure delays of the
wheel and rotor commands; off by default). Both return a ``Trace``: numpy arrays sampled at the
controller rate; the recorded states are always the plant's true ones.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from companion.control.channel import ChannelLaw, ChannelState, Reference
from companion.control.flight import AttitudeReference, FlightController, VehicleState
from companion.control.position import PositionReference
from sitl_plant.physics.disturbance import Disturbance, DisturbanceSpec
from sitl_plant.physics.dynamics import (
    BODY_RATES,
    EULER_ANGLES,
    StateIndex,
    WaterSurfacePlant,
    initial_state,
    ned_velocity,
)
from sitl_plant.physics.siso import SisoChannel
from sitl_plant.px4.rate_control import LowPassFilter2p
from vehicle.model import RobotParams


@dataclass(frozen=True, slots=True)
class Rates:
    """Physics and controller rates, Hz. The controller period must be a whole number of steps."""

    physics_hz: float = 1000.0
    controller_hz: float = 250.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.physics_hz) and math.isfinite(self.controller_hz)):
            raise ValueError("rates must be finite")
        if not (self.physics_hz > 0 and self.controller_hz > 0):
            raise ValueError("rates must be > 0")
        n = self.physics_hz / self.controller_hz
        if abs(n - round(n)) > 1e-9 or n < 1:
            raise ValueError("physics rate must be a whole multiple of the controller rate")

    @property
    def substeps(self) -> int:
        """Physics steps per controller period."""
        return round(self.physics_hz / self.controller_hz)


#: The default rates: physics 1 kHz, controller 250 Hz.
DEFAULT_RATES = Rates()


@dataclass(frozen=True, slots=True)
class SensorNoise:
    """White Gaussian noise added to the controller's measured state (not to the plant).

    ``attitude_rad``: σ on roll, pitch and yaw (rad); ``rate_rad_s``: σ on p, q, r (rad/s),
    drawn independently each controller step from ``numpy.random.default_rng(seed)``."""

    attitude_rad: float = 0.0
    rate_rad_s: float = 0.0
    seed: int = 0


@dataclass(frozen=True, slots=True)
class Latency:
    """Delays injected between the plant and the controller, as on a real link (all 0: none).

    ``measurement_delay_s``: pure delay of everything the controller measures (the age of a
    sample at the control instant: the autopilot's transport and the companion's pick-up), s.
    ``rate_lowpass_hz``: second-order Butterworth low-pass on the measured body rates p, q, r,
    run at the physics rate as PX4's ``math::LowPassFilter2p`` (IMU_GYRO_CUTOFF, 40 Hz by
    default in PX4: group delay ≈ 5.6 ms), Hz; 0 = none.
    ``wheel_delay_s`` / ``rotor_delay_s``: pure delay from a command to the drives / rotors, s.
    Delays are rounded to whole physics steps.
    """

    measurement_delay_s: float = 0.0
    rate_lowpass_hz: float = 0.0
    wheel_delay_s: float = 0.0
    rotor_delay_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("measurement_delay_s", "rate_lowpass_hz", "wheel_delay_s", "rotor_delay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")

    def steps(self, seconds: float, physics_hz: float) -> int:
        """A delay in whole physics steps."""
        return round(seconds * physics_hz)


class _Delayed:
    """What a delayed controller sees: the plant's measured state ``n`` physics steps old (rates
    low-passed), and its commands applied ``n`` physics steps after they were issued."""

    def __init__(self, latency: Latency, rates: Rates) -> None:
        hz = rates.physics_hz
        self.meas_steps = latency.steps(latency.measurement_delay_s, hz)
        self.wheel_steps = latency.steps(latency.wheel_delay_s, hz)
        self.rotor_steps = latency.steps(latency.rotor_delay_s, hz)
        f = latency.rate_lowpass_hz
        self.filters = [LowPassFilter2p(hz, f) for _ in range(3)] if f > 0.0 else None
        self._filtering = False  # PX4's filter starts at its first sample (``reset``)
        self.history: deque[VehicleState] = deque(maxlen=self.meas_steps + 1)
        self.rotor_queue: deque[tuple[int, tuple[float, ...]]] = deque()
        self.wheel_queue: deque[tuple[int, tuple[float, ...]]] = deque()
        self.rotors: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self.wheels: tuple[float, ...] = (0.0, 0.0)

    def sense(self, s: list[float]) -> None:
        """Record the plant state of this physics step (call once per step, before stepping)."""
        vs = vehicle_state(s)
        if self.filters is not None:
            fp, fq, fr = (
                (f.apply for f in self.filters) if self._filtering else (f.reset for f in self.filters)
            )
            self._filtering = True
            vs = vs._replace(p_rad_s=fp(vs.p_rad_s), q_rad_s=fq(vs.q_rad_s), r_rad_s=fr(vs.r_rad_s))
        self.history.append(vs)

    def measured(self) -> VehicleState:
        """The state the controller sees now: the oldest of the kept steps."""
        return self.history[0]

    def command(self, step: int, rotors: tuple[float, ...], wheels: tuple[float, ...]) -> None:
        """A command issued at physics step ``step``."""
        self.rotor_queue.append((step + self.rotor_steps, rotors))
        self.wheel_queue.append((step + self.wheel_steps, wheels))

    def apply(self, step: int, plant: WaterSurfacePlant) -> None:
        """Set the plant's commands due at physics step ``step``."""
        changed = False
        while self.rotor_queue and self.rotor_queue[0][0] <= step:
            self.rotors = self.rotor_queue.popleft()[1]
            changed = True
        while self.wheel_queue and self.wheel_queue[0][0] <= step:
            self.wheels = self.wheel_queue.popleft()[1]
            changed = True
        if changed:
            plant.set_commands(self.rotors, self.wheels)


@dataclass
class Trace:
    """Signals sampled at each controller step, as numpy arrays keyed by name."""

    signals: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.signals[key]

    @property
    def t(self) -> np.ndarray:
        return self.signals["t"]


#: The plant state's heave index as a plain int (the recording is on the hot path).
_Z = int(StateIndex.Z)


class _Recorder:
    def __init__(self) -> None:
        self.rows: dict[str, list[float]] = {}

    def add(self, **kw: float) -> None:
        for k, v in kw.items():
            self.rows.setdefault(k, []).append(v)

    def trace(self) -> Trace:
        return Trace({k: np.asarray(v, dtype=float) for k, v in self.rows.items()})


def run_channel(
    law: ChannelLaw,
    inertia_kgm2: float,
    reference: Callable[[float], Reference],
    duration_s: float,
    disturbance: tuple[DisturbanceSpec, ...] = (),
    channel: str = "roll",
    x0: tuple[float, float] = (0.0, 0.0),
    rates: Rates = DEFAULT_RATES,
    seed: int = 0,
) -> Trace:
    """Single-axis closed loop on the SISO model; ``channel`` picks the disturbance channel."""
    plant = SisoChannel(inertia_kgm2, *x0)
    dist = Disturbance(disturbance, seed)
    idx = ("surge", "sway", "heave", "roll", "pitch", "yaw").index(channel)
    n = rates.substeps
    h = 1.0 / rates.physics_hz
    dt = n * h
    steps = round(duration_s * rates.controller_hz)
    rec = _Recorder()
    for k in range(steps):
        t = k * dt
        ref = reference(t)
        x1, x2 = plant.x1, plant.x2
        cmd = law.step(ChannelState(x1, x2), ref, dt)
        eta_sum = 0.0
        for i in range(n):
            eta = dist.sample(t + i * h)[idx]
            eta_sum += eta
            plant.step(cmd.torque_nm, eta, h)
        rec.add(
            t=t,
            x1=x1,
            x2=x2,
            ref=ref.y,
            ref_rate=ref.y_dot,
            torque_nm=cmd.torque_nm,
            error=cmd.error,
            tracking_error=cmd.tracking_error,
            rate_ref=cmd.rate_ref,
            breached=float(cmd.breached),
            margin=cmd.margin,
            eta_hat=cmd.eta_hat,
            gain=cmd.gain,
            eta=eta_sum / n,
        )
    return rec.trace()


def vehicle_state(s: list[float]) -> VehicleState:
    """The controller's view of a plant state: attitude, body rates, NED position/velocity."""
    vx, vy, _ = ned_velocity(s)
    roll, pitch, yaw = s[EULER_ANGLES]
    p, q, r = s[BODY_RATES]
    return VehicleState(roll, pitch, yaw, p, q, r, s[StateIndex.X], s[StateIndex.Y], vx, vy)


#: The signals of a ``run_flight`` trace, in column order (``x_ref``, ``y_ref`` follow for
#: position targets).
FLIGHT_SIGNALS: tuple[str, ...] = (
    "t", "x", "y", "z", "vx", "vy", "roll", "pitch", "yaw", "p", "q", "r",
    "roll_ref", "pitch_ref", "yaw_ref", "yaw_rate_ref",
    "u1_n", "tau_roll_nm", "tau_pitch_nm", "tau_yaw_nm",
    "eta_roll", "eta_pitch", "eta_yaw", "gain_yaw", "breached",
    "w1", "w2", "w3", "w4", "wl", "wr",
    "x_ref", "y_ref",
)  # fmt: skip


def run_flight(
    controller: FlightController,
    target: Callable[[float], PositionReference | AttitudeReference],
    duration_s: float,
    plant_params: RobotParams | None = None,
    disturbance: tuple[DisturbanceSpec, ...] = (),
    x0: list[float] | None = None,
    rates: Rates = DEFAULT_RATES,
    seed: int = 0,
    sensor_noise: SensorNoise | None = None,
    timing: dict[str, float] | None = None,
    latency: Latency | None = None,
) -> Trace:
    """Full closed loop: ``FlightController`` on the 6-DOF ``WaterSurfacePlant``.

    ``sensor_noise`` (default None: exact measurements, as before) perturbs only what the
    controller sees. ``latency`` (default None: none) delays what the controller sees and what
    it commands (``Latency``); before the first sample is old enough the controller sees the
    initial state, and the actuators hold the plant's initial (zero) commands. The trace is
    written into one preallocated array (a row per controller step). ``timing`` (a dict,
    optional) receives the wall seconds spent in ``controller`` (measurement and
    ``FlightController.step``), ``plant`` (commands, disturbance, RK4) and ``recording``."""
    params = plant_params or RobotParams()
    plant = WaterSurfacePlant(params, list(x0) if x0 is not None else initial_state(params=params))
    dist = Disturbance(disturbance, seed)
    n = rates.substeps
    h = 1.0 / rates.physics_hz
    dt = n * h
    steps = round(duration_s * rates.controller_hz)
    buf = np.full((steps, len(FLIGHT_SIGNALS)), np.nan)
    has_position_ref = False
    rng = np.random.default_rng(sensor_noise.seed) if sensor_noise is not None else None
    clock = time.perf_counter
    t_ctrl = t_plant = t_rec = 0.0
    timed = timing is not None
    delayed = _Delayed(latency, rates) if latency is not None else None
    if delayed is not None:
        delayed.sense(plant.state)
    for k in range(steps):
        if timed:
            c0 = clock()
        t = k * dt
        s = plant.state
        vs = vehicle_state(s)
        seen = vs if delayed is None else delayed.measured()
        tgt = target(t)
        if rng is not None and sensor_noise is not None:
            na = (
                rng.normal(0.0, sensor_noise.attitude_rad, 3) if sensor_noise.attitude_rad > 0 else (0.0,) * 3
            )
            nr = rng.normal(0.0, sensor_noise.rate_rad_s, 3) if sensor_noise.rate_rad_s > 0 else (0.0,) * 3
            measured = VehicleState(
                seen.roll_rad + na[0],
                seen.pitch_rad + na[1],
                seen.yaw_rad + na[2],
                seen.p_rad_s + nr[0],
                seen.q_rad_s + nr[1],
                seen.r_rad_s + nr[2],
                seen.x_m,
                seen.y_m,
                seen.vx_m_s,
                seen.vy_m_s,
            )
            out = controller.step(measured, tgt, dt)
        else:
            out = controller.step(seen, tgt, dt)
        if timed:
            c1 = clock()
        sp = out.allocation.speeds
        if delayed is None:
            plant.set_commands(sp.rotors_rad_s, sp.wheels_rad_s)
            for i in range(n):
                plant.step(h, dist.sample(t + i * h))
        else:
            delayed.command(k * n, sp.rotors_rad_s, sp.wheels_rad_s)
            for i in range(n):
                delayed.apply(k * n + i, plant)
                plant.step(h, dist.sample(t + i * h))
                delayed.sense(plant.state)
        if timed:
            c2 = clock()
        rotors, wheels = sp.rotors_rad_s, sp.wheels_rad_s
        wr = out.wrench
        position = isinstance(tgt, PositionReference)
        x_ref, y_ref = (tgt.x_m, tgt.y_m) if isinstance(tgt, PositionReference) else (np.nan, np.nan)
        has_position_ref = has_position_ref or position
        buf[k] = (
            t,
            vs.x_m,
            vs.y_m,
            s[_Z],
            vs.vx_m_s,
            vs.vy_m_s,
            vs.roll_rad,
            vs.pitch_rad,
            vs.yaw_rad,
            vs.p_rad_s,
            vs.q_rad_s,
            vs.r_rad_s,
            out.roll_ref.y,
            out.pitch_ref.y,
            out.yaw_ref.y,
            out.yaw.rate_ref,
            wr.thrust_n,
            wr.roll_nm,
            wr.pitch_nm,
            wr.yaw_nm,
            out.roll.eta_hat,
            out.pitch.eta_hat,
            out.yaw.eta_hat,
            out.yaw.gain,
            float(out.roll.breached or out.pitch.breached or out.yaw.breached),
            rotors[0],
            rotors[1],
            rotors[2],
            rotors[3],
            wheels[0],
            wheels[1],
            x_ref,
            y_ref,
        )
        if timed:
            c3 = clock()
            t_ctrl += c1 - c0
            t_plant += c2 - c1
            t_rec += c3 - c2
    if timing is not None:
        timing.update(controller=t_ctrl, plant=t_plant, recording=t_rec)
    names = FLIGHT_SIGNALS if has_position_ref else FLIGHT_SIGNALS[:-2]
    return Trace({name: np.ascontiguousarray(buf[:, j]) for j, name in enumerate(names)})
