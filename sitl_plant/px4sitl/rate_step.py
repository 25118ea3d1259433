"""Body-rate step responses on our water plant: real PX4 SITL (as its HIL simulator) beside the
stand-in's port of PX4's rate loop, on the same schedule.

The schedule (:class:`StepPlan`), on the armed vehicle's clock: zero body rates at
``thrust_norm`` (half the weight: the paper's operating point) for ``settle_s``; then per axis
(roll, pitch, yaw) a step of ``step_rad_s`` held for that axis' window, the opposite step for the
same time (the angle comes back), zero rates for ``settle_s``. The response is the plant's true
body rate; :func:`step_metrics` gives rise time (10 → 90 % of the step) and overshoot (% of the
step) in the window of the first step.

- :func:`standin_steps`: ``sitl_plant.px4.outputs.RateLoop`` (PX4's gyro filters, RateControl,
  control allocation, thrust model, with the parameters of the emulated version) stepped at
  250 Hz on ``WaterSurfacePlant`` at 1 kHz, as the HIL simulator steps the plant;
- :func:`px4_steps`: PX4's own SITL build (``none_iris``) on :class:`HilSimulator` (HIL_SENSOR at
  250 Hz, lockstep), the same airframe parameters set on its GCS link, armed in OFFBOARD; the
  body-rate set-points (SET_ATTITUDE_TARGET, attitude ignored) go to its onboard link every
  sensor step from the thread that steps the simulator, so they follow PX4's clock.

Rise time and overshoot do not depend on when the set-point reached PX4's rate loop (its onset
is one or two sensor steps after the step on PX4, at the tick on the stand-in).
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from sitl_plant.physics.dynamics import WaterSurfacePlant, initial_state
from sitl_plant.px4.outputs import RateLoop
from sitl_plant.px4.params import ParamStore, ParamValue, default_specs
from sitl_plant.px4sitl.runner import Px4Sitl, Px4SitlBuild, gcs_link
from sitl_plant.px4sitl.simulator import HilConfig, HilSimulator, airframe_params
from vehicle.geometry import PAPER_TO_PX4_MOTOR
from vehicle.model import RobotParams

AXES = ("roll", "pitch", "yaw")
#: SET_ATTITUDE_TARGET type_mask: attitude ignored, body rates and thrust used.
RATES_ONLY_MASK = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
#: PX4 parameters both loops get for the step, besides the airframe: no land-detector disarm.
STEP_PARAMS: dict[str, ParamValue] = {"COM_DISARM_PRFLT": -1.0, "COM_DISARM_LAND": -1.0}
#: PX4 time to stay disarmed after setting the airframe, µs (two of the allocator's 1 s polls).
ALLOCATOR_SETTLE_US = 2_500_000


def half_weight_thrust(robot: RobotParams) -> float:
    """Normalised collective thrust [0, 1] that lifts ``lift_fraction`` of the weight."""
    t_max = 4.0 * robot.thrust_coeff_n_s2 * robot.rotor_speed_max_rad_s**2
    return robot.lift_fraction * robot.mass_kg * robot.gravity_m_s2 / t_max


@dataclass(frozen=True, slots=True)
class StepPlan:
    """The step schedule: step size rad/s, windows s per axis, settling s, thrust [0, 1]."""

    step_rad_s: float = 0.2
    window_s: Mapping[str, float] = field(default_factory=lambda: {"roll": 0.6, "pitch": 0.6, "yaw": 4.0})
    settle_s: float = 2.0
    thrust_norm: float = field(default_factory=lambda: half_weight_thrust(RobotParams()))
    axes: tuple[str, ...] = AXES

    def segments(self) -> list[tuple[float, str, float]]:
        """(start s, axis, set-point rad/s) of each first step, from the start of the schedule."""
        out, t = [], self.settle_s
        for axis in self.axes:
            out.append((t, axis, self.step_rad_s))
            t += 2.0 * self.window_s[axis] + self.settle_s
        return out

    @property
    def duration_s(self) -> float:
        return self.settle_s + sum(2.0 * self.window_s[a] + self.settle_s for a in self.axes)

    def setpoint(self, t_s: float) -> tuple[float, float, float]:
        """Body-rate set-point (p, q, r) rad/s at ``t_s`` s into the schedule."""
        sp = [0.0, 0.0, 0.0]
        for start, axis, value in self.segments():
            w = self.window_s[axis]
            if start <= t_s < start + w:
                sp[AXES.index(axis)] = value
            elif start + w <= t_s < start + 2.0 * w:
                sp[AXES.index(axis)] = -value
        return (sp[0], sp[1], sp[2])


@dataclass(frozen=True, slots=True)
class StepTrace:
    """One axis' response in its first step's window: time since the step s, true rate rad/s."""

    axis: str
    step_rad_s: float
    t_s: tuple[float, ...]
    rate_rad_s: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class StepMetrics:
    """Rise time 10 → 90 % of the step, s (crossings interpolated between samples; None: 90 %
    not reached in the window); overshoot, %
    of the step (peak − step, negative when the peak stays below); peak and final rate, rad/s."""

    rise_s: float | None
    overshoot_pct: float
    peak_rad_s: float
    final_rad_s: float


def crossing_s(t_s: tuple[float, ...], y: tuple[float, ...], level: float) -> float | None:
    """First time ``y`` reaches ``level`` (a fraction of the step, y normalised), linearly
    interpolated between the samples around it (the samples are one 4 ms sensor step apart)."""
    for i, yi in enumerate(y):
        if yi >= level:
            if i == 0 or y[i] == y[i - 1]:
                return t_s[i]
            return t_s[i - 1] + (level - y[i - 1]) / (y[i] - y[i - 1]) * (t_s[i] - t_s[i - 1])
    return None


def step_metrics(trace: StepTrace) -> StepMetrics:
    s = trace.step_rad_s
    pairs = list(zip(trace.t_s, trace.rate_rad_s, strict=True))
    norm = tuple(y / s for y in trace.rate_rad_s)
    t10 = crossing_s(trace.t_s, norm, 0.1)
    t90 = crossing_s(trace.t_s, norm, 0.9)
    peak = max(y / s for _, y in pairs) * s
    rise = None if t10 is None or t90 is None else t90 - t10
    return StepMetrics(rise, 100.0 * (peak - s) / s, peak, trace.rate_rad_s[-1])


def cut_traces(plan: StepPlan, samples: list[tuple[float, float, float, float]]) -> dict[str, StepTrace]:
    """The window of each first step from (t s since the schedule's start, p, q, r) samples."""
    out = {}
    for start, axis, value in plan.segments():
        i = AXES.index(axis)
        w = [(t - start, row[i]) for t, *row in samples if start <= t < start + plan.window_s[axis]]
        out[axis] = StepTrace(axis, value, tuple(t for t, _ in w), tuple(y for _, y in w))
    return out


def step_params(robot: RobotParams, extra: Mapping[str, ParamValue] | None = None) -> dict[str, ParamValue]:
    """PX4 parameters of the step on either loop: our airframe (CA_*, THR_MDL_FAC), no
    land-detector disarm, then ``extra`` (e.g. the rates profile's MC_ROLLRATE_K)."""
    return {**airframe_params(robot), **STEP_PARAMS, **(extra or {})}


# --- the stand-in -------------------------------------------------------------------------------


def standin_steps(
    plan: StepPlan,
    version: tuple[int, int, int] = (1, 15, 2),
    extra: Mapping[str, ParamValue] | None = None,
    robot: RobotParams | None = None,
    rate_hz: float = 250.0,
    physics_hz: float = 1000.0,
) -> dict[str, StepTrace]:
    """The schedule through the stand-in's rate loop (PX4 ``version``'s defaults) on the plant."""
    robot = robot or RobotParams()
    plant = WaterSurfacePlant(robot, initial_state(0.0, 0.0, 0.0, params=robot))
    values = step_params(robot, extra)
    loop = RateLoop(ParamStore(default_specs(version), values), rate_hz)
    n = round(physics_hz / rate_hz)
    h = 1.0 / physics_hz
    samples: list[tuple[float, float, float, float]] = []
    for k in range(round(plan.duration_s * rate_hz)):
        t = k / rate_hz
        s = plant.state
        samples.append((t, s[9], s[10], s[11]))
        loop.step(t, (s[9], s[10], s[11]), plan.setpoint(t), plan.thrust_norm, landed=False)
        rotors = [loop.motors[PAPER_TO_PX4_MOTOR[i]] * robot.rotor_speed_max_rad_s for i in range(4)]
        plant.set_commands(rotors, [0.0, 0.0])
        for _ in range(n):
            plant.step(h, [0.0] * 6)
    return cut_traces(plan, samples)


# --- real PX4 -----------------------------------------------------------------------------------


class _StepDriver:
    """Steps the simulator on a thread and, every sensor step, sends PX4's onboard link the
    schedule's set-point (zero rates before ``begin``); records the true rates from ``begin``."""

    def __init__(self, sim: HilSimulator, plan: StepPlan, onboard_port: int, sysid: int) -> None:
        self.sim = sim
        self.plan = plan
        self.addr = ("127.0.0.1", onboard_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid + 100, srcComponent=191)
        self.sysid = sysid
        self.t0_us: int | None = None
        self.samples: list[tuple[float, float, float, float]] = []
        self.error: BaseException | None = None
        self.done = threading.Event()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="rate-step", daemon=True)

    def begin(self) -> None:
        """Start the schedule at the next step (PX4 armed in OFFBOARD)."""
        self.t0_us = self.sim.time_usec

    def _send(self, rates: tuple[float, float, float]) -> None:
        msg = self.mav.set_attitude_target_encode(
            (self.sim.time_usec // 1000) & 0xFFFFFFFF,
            self.sysid,
            1,
            RATES_ONLY_MASK,
            (1.0, 0.0, 0.0, 0.0),
            *rates,
            self.plan.thrust_norm,
        )
        self.sock.sendto(msg.pack(self.mav), self.addr)
        while True:  # PX4 answers this address: drop what it sends
            try:
                self.sock.recv(65535)
            except BlockingIOError:
                break

    def _run(self) -> None:
        try:
            self.sim.accept(120.0)
            while not self._stop:
                t0 = self.t0_us
                t = None if t0 is None else (self.sim.time_usec - t0) * 1e-6
                if t is not None and t >= self.plan.duration_s:
                    self.done.set()
                    t = None
                    self.t0_us = None
                self._send((0.0, 0.0, 0.0) if t is None else self.plan.setpoint(t))
                if t is not None:
                    s = self.sim.plant.state
                    self.samples.append((t, s[9], s[10], s[11]))
                self.sim.step()
        except (OSError, ConnectionError, TimeoutError) as e:
            self.error = e
            self.done.set()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop = True
        self._thread.join(10.0)
        self.sim.close()
        self.sock.close()


def px4_steps(
    build: Px4SitlBuild,
    plan: StepPlan,
    workdir: Path,
    instance: int,
    extra: Mapping[str, ParamValue] | None = None,
    robot: RobotParams | None = None,
    timeout_s: float = 300.0,
) -> dict[str, StepTrace]:
    """The schedule on real PX4 ``build`` (instance ``instance``) flying the plant. Raises
    ``RuntimeError`` with PX4's log tail when PX4 does not come up, arm or finish."""
    from mavlink_bridge.params import ParamClient
    from mavlink_bridge.px4_modes import OFFBOARD

    robot = robot or RobotParams()
    sim = HilSimulator(HilConfig(instance=instance, params=robot))
    sim.listen()
    px4 = Px4Sitl(
        build, workdir, model="none_iris" if build.version_tuple >= (1, 14, 0) else "iris", instance=instance
    )
    driver = _StepDriver(sim, plan, px4.ports.onboard_px4, px4.ports.mav_sys_id)
    driver.start()
    try:
        with px4:
            link = gcs_link(px4)
            try:
                if not link.wait_heartbeat(60.0):
                    raise RuntimeError("no HEARTBEAT from PX4: " + px4.log_text()[-800:])
                client = ParamClient(link)
                for name, value in step_params(robot, extra).items():
                    client.set(name, value)
                # PX4's control allocator takes changed parameters only while disarmed, at most
                # once a second (ControlAllocator::Run: ``_parameter_update_sub.updated() &&
                # !_armed``, a 1 s SubscriptionInterval): armed sooner, it keeps none_iris's
                # geometry (seen: the yaw loop then runs with the opposite KM signs and diverges).
                t_set = sim.time_usec
                if not link.wait_until(lambda: sim.time_usec > t_set + ALLOCATOR_SETTLE_US, 60.0):
                    raise RuntimeError("PX4's clock did not advance after the parameters were set")
                deadline = time.monotonic() + timeout_s
                while time.monotonic() < deadline and driver.error is None:
                    st = link.state
                    if st is not None and st.armed and st.mode == OFFBOARD:
                        break
                    if st is None or st.mode != OFFBOARD:
                        link.set_mode(OFFBOARD)
                    elif not link.arm().ok:
                        link.wait_until(lambda: False, 1.0)
                else:
                    raise RuntimeError(f"PX4 not armed in OFFBOARD ({link.state}): " + px4.log_text()[-800:])
                driver.begin()
                if not driver.done.wait(timeout_s) or driver.error is not None:
                    raise RuntimeError(f"the step schedule did not finish ({driver.error})")
                link.disarm(force=True)
            finally:
                link.close()
    finally:
        driver.stop()
    return cut_traces(plan, driver.samples)


def format_table(rows: list[tuple[str, str, StepMetrics]]) -> list[str]:
    """Lines: loop, axis, rise ms, overshoot %, peak and final rad/s."""
    out = [f"{'loop':28s} {'axis':5s} {'rise 10-90 %':>12s} {'overshoot':>9s} {'peak':>7s} {'final':>7s}"]
    for loop, axis, m in rows:
        rise = "never" if m.rise_s is None else f"{m.rise_s * 1e3:.0f} ms"
        out.append(
            f"{loop:28s} {axis:5s} {rise:>12s} {m.overshoot_pct:8.1f}% "
            f"{m.peak_rad_s:7.4f} {m.final_rad_s:7.4f}"
        )
    return out


def agreement(a: StepMetrics, b: StepMetrics) -> tuple[float | None, float]:
    """(|Δ rise| / rise of ``b``, None if either never rose; |Δ overshoot| in % of the step).
    The overshoot is compared in points of the step, not relative to itself, since it may be
    near zero (a peak below the step)."""
    rise = None if a.rise_s is None or not b.rise_s else abs(a.rise_s - b.rise_s) / b.rise_s
    return rise, abs(a.overshoot_pct - b.overshoot_pct)
