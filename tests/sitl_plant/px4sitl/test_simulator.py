"""The water plant as PX4's simulator: sensor synthesis, output mapping, airframe geometry, and
(with ``PX4_SITL_DIR``) real PX4 SITL booting, settling and driving the plant through it."""

from __future__ import annotations

import itertools
import math
import random
import socket
import time
from collections import deque
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.control.allocation import ActuatorSpeeds, wrench_from_speeds
from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig
from mavlink_bridge.params import ParamClient
from sitl_plant.physics.dynamics import derivative, initial_state
from sitl_plant.px4sitl.runner import ENV_VAR, Px4Sitl, gcs_link, list_builds
from sitl_plant.px4sitl.simulator import (
    ACCEL_BITS,
    BARO_BITS,
    GYRO_BITS,
    MAG_BITS,
    CompanionRelay,
    GeoOrigin,
    HilConfig,
    HilSimulator,
    SimulatorThread,
    airframe_params,
    estimator_params,
    is_setpoint,
    isa_pressure_hpa,
    local_to_geodetic,
    ned_to_body,
    rotor_speeds_from_outputs,
    specific_force_frd,
)
from vehicle.geometry import PAPER_TO_PX4_MOTOR
from vehicle.model import RobotParams

P = RobotParams()


def test_accelerometer_reads_minus_g_floating_at_rest() -> None:
    s = initial_state(params=P)
    s[12:16] = [0.0] * 4
    ds = derivative(s, [0.0] * 6, [0.0] * 6, P)
    assert specific_force_frd(s, ds, P.gravity_m_s2) == pytest.approx((0.0, 0.0, -P.gravity_m_s2), abs=1e-9)


def test_accelerometer_sees_gravity_tilt_and_thrust() -> None:
    s = initial_state(pitch_rad=0.1, params=P)
    ds = derivative(s, [*s[12:16], 0.0, 0.0], [0.0] * 6, P)
    ax, _, az = specific_force_frd(s, ds, P.gravity_m_s2)
    assert ax == pytest.approx(ds[3] + P.gravity_m_s2 * math.sin(0.1))
    assert az == pytest.approx(ds[5] - P.gravity_m_s2 * math.cos(0.1))


def test_magnetic_north_seen_from_a_vehicle_facing_east() -> None:
    s = initial_state(yaw_rad=math.pi / 2, params=P)
    assert ned_to_body(s, (1.0, 0.0, 0.0)) == pytest.approx((0.0, -1.0, 0.0), abs=1e-12)
    assert ned_to_body(s, (0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, 1.0), abs=1e-12)


def test_barometer_and_gps_geometry() -> None:
    assert isa_pressure_hpa(0.0) == pytest.approx(1013.25)
    # PX4's own pressure → altitude (lib/atmosphere/atmosphere.cpp getAltitudeFromPressure)
    t1, a, r, g = 288.15, -6.5e-3, 287.05287, 9.80665
    p_pa = isa_pressure_hpa(488.0) * 100.0
    alt = ((p_pa / 101325.0) ** (-(a * r) / g) * t1 - t1) / a
    assert alt == pytest.approx(488.0, abs=0.05)
    o = GeoOrigin()
    lat, lon = local_to_geodetic(100.0, 0.0, o)
    assert (lat - o.lat_deg) == pytest.approx(math.degrees(100.0 / 6371000.0), rel=1e-6)
    assert lon == pytest.approx(o.lon_deg, abs=1e-12)
    lat, lon = local_to_geodetic(0.0, 100.0, o)
    east = math.radians(lon - o.lon_deg) * 6371000.0 * math.cos(math.radians(o.lat_deg))
    assert east == pytest.approx(100.0, rel=1e-6)


def test_outputs_map_px4_motor_order_to_paper_rotors_and_scale_by_function() -> None:
    """PWMSim.cpp: motors 0..1, other functions (Actuator Set) −1..1."""
    px4 = [0.1, 0.2, 0.3, 0.4]
    w = rotor_speeds_from_outputs(px4, P)
    assert w == pytest.approx([px4[PAPER_TO_PX4_MOTOR[i]] * P.rotor_speed_max_rad_s for i in range(4)])
    signed = rotor_speeds_from_outputs([-1.0, 1.0, 0.0, math.nan], P, signed=True)
    by_px4 = {PAPER_TO_PX4_MOTOR[i]: signed[i] for i in range(4)}
    assert by_px4 == pytest.approx(
        {0: 0.0, 1: P.rotor_speed_max_rad_s, 2: 0.5 * P.rotor_speed_max_rad_s, 3: 0.0}
    )


def test_airframe_geometry_gives_px4_the_plants_wrench() -> None:
    """PX4's rotor effectiveness (ActuatorEffectivenessRotors.cpp: moment = ct·(r × a) − ct·km·a,
    a = (0, 0, −1)) from airframe_params equals the plant's wrench_from_speeds, rotor by rotor."""
    fr = airframe_params(P)
    assert fr["CA_ROTOR_COUNT"] == 4 and fr["CA_AIRFRAME"] == 0
    rng = random.Random(1)
    for _ in range(20):
        w = [rng.uniform(0.0, 1000.0) for _ in range(4)]
        thrust = tx = ty = tz = 0.0
        for paper in range(4):
            k = PAPER_TO_PX4_MOTOR[paper]
            t = P.thrust_coeff_n_s2 * w[paper] ** 2
            px, py, km = fr[f"CA_ROTOR{k}_PX"], fr[f"CA_ROTOR{k}_PY"], fr[f"CA_ROTOR{k}_KM"]
            thrust += t
            tx += -py * t
            ty += px * t
            tz += km * t
        ref = wrench_from_speeds(ActuatorSpeeds(tuple(w), (0.0, 0.0)), P)  # type: ignore[arg-type]
        assert (thrust, tx, ty, tz) == pytest.approx((ref.thrust_n, ref.roll_nm, ref.pitch_nm, ref.yaw_nm))
    assert "PWM_MAIN_FUNC5" not in fr and airframe_params(P, actuator_set=True)["PWM_MAIN_FUNC5"] == 101


def test_sensor_step_carries_the_groups_due() -> None:
    sim = HilSimulator(HilConfig(gps_hz=10.0, mag_hz=50.0, baro_hz=25.0))
    first = sim.sensor_messages()
    assert [m.get_type() for m in first] == ["HIL_GPS", "HIL_SENSOR"]
    assert first[1].fields_updated == ACCEL_BITS | GYRO_BITS | MAG_BITS | BARO_BITS
    assert (
        first[1].time_usec == 4000 and first[1].zacc < -9.0
    )  # buoyancy and the spinning-down rotors push up
    sim._step = 1
    only_imu = sim.sensor_messages()
    assert [m.get_type() for m in only_imu] == ["HIL_SENSOR"]
    assert only_imu[0].fields_updated == ACCEL_BITS | GYRO_BITS and only_imu[0].time_usec == 8000


def test_sensor_frames_are_pymavlinks_send_of_the_sensor_messages() -> None:
    """The bytes that go to PX4 each step (``fastpath.pack_values``) are what pymavlink's
    ``MAVLink.send`` writes for the step's messages, sequence numbers included, over steps with
    and without GPS, magnetometer and barometer."""
    fast = HilSimulator(HilConfig(gps_hz=10.0, mag_hz=50.0, baro_hz=25.0, seed=5))
    ref = HilSimulator(HilConfig(gps_hz=10.0, mag_hz=50.0, baro_hz=25.0, seed=5))
    sent: list[bytes] = []
    ref.mav.file = type("F", (), {"write": lambda self, b: sent.append(bytes(b))})()
    for step in range(60):
        fast._step = ref._step = step
        frames = fast.sensor_frames()
        sent.clear()
        for msg in ref.sensor_messages():
            ref.mav.send(msg)
        assert frames == b"".join(sent), step
    assert fast.mav.seq == ref.mav.seq == (60 + 3) % 256  # 60 HIL_SENSOR, 3 HIL_GPS (10 Hz of 250 Hz)


def test_sensor_rates_must_divide_the_physics() -> None:
    with pytest.raises(ValueError, match="multiple"):
        HilConfig(physics_hz=1000.0, sensor_hz=300.0)


BUILDS = {b.version: b for b in list_builds()}


@pytest.mark.parametrize("version", ["v1.14.3", "v1.15.2"])
def test_ekf2_gps_delay_for_this_simulator_is_what_px4_1_15_sets_for_simulator_mavlink(version: str) -> None:
    """PX4 1.15's ``etc/init.d-posix/px4-rc.simulator`` sets EKF2_GPS_DELAY for simulator_mavlink
    (whose simulators send GPS with no receiver latency); 1.14's does not, and leaves EKF2 on the
    110 ms of a hardware receiver, so the demo sets the 1.15 value on every version."""
    if version not in BUILDS:
        pytest.skip(f"no PX4 {version} SITL build ({ENV_VAR} unset or without it)")
    rc = (BUILDS[version].etc / "init.d-posix" / "px4-rc.simulator").read_text()
    found = [
        ln.split()[-1] for ln in rc.splitlines() if ln.strip().startswith("param set-default EKF2_GPS_DELAY")
    ]
    if version == "v1.15.2":
        assert [float(v) for v in found] == [estimator_params()["EKF2_GPS_DELAY"]]
    else:
        assert found == []  # 1.14 keeps the hardware default: the demo has to set it


@pytest.mark.skipif(
    "v1.15.2" not in BUILDS, reason=f"no PX4 v1.15.2 SITL build ({ENV_VAR} unset or without it)"
)
def test_px4_1_15_settles_on_the_plant_and_its_actuator_set_outputs_drive_the_rotors(tmp_path: Path) -> None:
    """PX4 v1.15.2 none_iris, instance 7: lockstep flag set, arming accepted once EKF2 has settled
    on our sensors, and DO_SET_ACTUATOR values come back on outputs 1–4 (FunctionActuatorSet.hpp)."""
    instance = 7
    sim = HilSimulator(HilConfig(instance=instance, signed_outputs=True))
    sim.listen()
    px4 = Px4Sitl(BUILDS["v1.15.2"], tmp_path / "px4", model="none_iris", instance=instance)
    with SimulatorThread(sim) as th, px4:
        link = gcs_link(px4)
        try:
            assert link.wait_heartbeat(60.0), px4.log_text()[-1500:]
            client = ParamClient(link)
            for name, value in airframe_params(P, actuator_set=True).items():
                client.set(name, value)
            for k in range(1, 5):
                client.set(f"PWM_MAIN_FUNC{k}", 300 + k)
            client.set("COM_DISARM_PRFLT", -1.0)
            client.set("COM_DISARM_LAND", -1.0)
            # mixer_module.cpp applies a changed output function only while disarmed, on one of
            # its cycles: let PX4 run a second of its time before arming.
            t_set = sim.time_usec
            assert link.wait_until(lambda: sim.time_usec > t_set + 1_000_000, 30.0)
            armed = False
            deadline = time.monotonic() + 120.0
            while not armed and time.monotonic() < deadline:
                armed = link.arm().ok
                if not armed:
                    link.wait_until(lambda: False, 1.0)
            assert armed, px4.log_text()[-1500:]
            values = (0.2, -0.4, 0.6, -0.8)

            def latched() -> bool:
                link.connection.send(
                    link.connection.mav.command_long_encode(
                        link.target.sysid,
                        1,
                        mavlink.MAV_CMD_DO_SET_ACTUATOR,
                        0,
                        *values,
                        math.nan,
                        math.nan,
                        0,
                    )
                )
                return sim.outputs[:4] == pytest.approx(values, abs=2e-3)

            link.wait_until(latched, 20.0)
            assert sim.px4_lockstep_flag
            assert sim.px4_armed
            assert sim.outputs[:4] == pytest.approx(values, abs=2e-3)  # 1 µs of PWM_SIM's 1000..2000
            assert sim.plant.commands[PAPER_TO_PX4_MOTOR.index(0)] == pytest.approx(
                0.6 * P.rotor_speed_max_rad_s, rel=1e-2
            )
            link.disarm()
        finally:
            link.close()
        assert th.error is None


@pytest.mark.skipif(
    "v1.13.3" not in BUILDS, reason=f"no PX4 v1.13.3 SITL build ({ENV_VAR} unset or without it)"
)
def test_px4_1_13_boots_on_the_plant_and_refuses_actuator_control_targets_in_lockstep(tmp_path: Path) -> None:
    """PX4 v1.13.3 iris, instance 8: MAVLink comes up only with a simulator, and
    mavlink_receiver.cpp refuses SET_ACTUATOR_CONTROL_TARGET in a lockstep build."""
    instance = 8
    sim = HilSimulator(HilConfig(instance=instance))
    sim.listen()
    px4 = Px4Sitl(BUILDS["v1.13.3"], tmp_path / "px4", model="iris", instance=instance)
    with SimulatorThread(sim), px4:
        link = AutopilotLink(
            AutopilotLinkConfig(
                link=f"udpin://127.0.0.1:{px4.ports.onboard_remote}", autopilot_sysid=px4.ports.mav_sys_id
            )
        )
        try:
            assert link.wait_heartbeat(60.0), px4.log_text()[-1500:]
            assert link.state is not None and link.state.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            for _ in range(5):
                link.connection.send(
                    link.connection.mav.set_actuator_control_target_encode(
                        0, 0, link.target.sysid, 1, [0.0] * 8
                    )
                )
                link.wait_until(lambda: False, 0.1)
            px4.wait_for_log(("not supported with lockstep enabled",), 10.0)
        finally:
            link.close()


def test_only_setpoints_count_for_the_lockstep_handshake() -> None:
    """The relay waits for the companion's answer to each ATTITUDE: a setpoint of its profile.
    Stream requests, arming and mode changes (also COMMAND_LONG) are not answers."""
    mav = mavlink.MAVLink(None)

    def cmd(command: int) -> object:
        return mav.command_long_encode(6, 1, command, 0, 0, 0, 0, 0, 0, 0, 0)

    assert is_setpoint(cmd(mavlink.MAV_CMD_DO_SET_ACTUATOR))
    assert not is_setpoint(cmd(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL))
    assert not is_setpoint(cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM))
    assert not is_setpoint(cmd(mavlink.MAV_CMD_DO_SET_MODE))
    assert is_setpoint(mav.set_attitude_target_encode(0, 6, 1, 0, [1, 0, 0, 0], 0, 0, 0.1, 0.5))
    assert not is_setpoint(mav.heartbeat_encode(18, 8, 0, 0, 4))


class _FakeRelay:
    """The relay's view the pacing reads (datagrams from the companion, its setpoints), on a
    simulated wall clock that advances only while the simulator waits."""

    def __init__(self) -> None:
        self.forwarded = [0, 0]
        self.setpoints = 0
        self.attitudes = 0
        self.stop_pending = False
        self.now = 100.0
        self.waits = 0
        self.last_attitude_ms: int | None = None
        self.attitude_interval_ms: float | None = None
        self.recent_attitude_gaps_ms: deque[int] = deque(maxlen=16)
        self.arrival: tuple[float, int] | None = None
        """(wall time, time_boot_ms) of the next ATTITUDE from PX4, taken by ``pump``."""
        self.disarm_at: float | None = None
        """Wall time at which the companion's disarm command arrives, taken by ``pump``."""

    def clock(self) -> float:
        return self.now

    def wait_readable(self, timeout_s: float) -> None:
        self.waits += 1
        self.now += timeout_s

    def pump(self) -> None:
        if self.disarm_at is not None and self.now >= self.disarm_at:
            self.stop_pending, self.disarm_at = True, None
        if self.arrival is not None and self.now >= self.arrival[0]:
            ms = self.arrival[1]
            if self.last_attitude_ms is not None:
                self.recent_attitude_gaps_ms.append(ms - self.last_attitude_ms)
            self.last_attitude_ms, self.arrival = ms, None


def _with_fake_relay(config: HilConfig, drives: Any = None) -> tuple[HilSimulator, _FakeRelay]:
    """A simulator (with ``drives``, if given) on a fake relay whose wall clock is the relay's
    (advanced by its waits)."""
    sim = HilSimulator(config, drives)
    relay = _FakeRelay()
    sim.relay = relay  # type: ignore[assignment]
    sim.wall_clock = relay.clock
    return sim, relay


def test_an_overdue_attitude_holds_px4s_clock_until_it_comes() -> None:
    """PX4's mavlink thread is outside its lockstep: late on PX4's clock it skips frames. The
    simulator holds the next sensor step while a frame of the companion's stream is overdue
    (a usual gap past the one due), and goes on after ``attitude_timeout_s`` without it."""
    sim = HilSimulator(HilConfig(sensor_hz=500.0))
    relay = _FakeRelay()
    sim.relay = relay  # type: ignore[assignment]
    sim.wall_clock = relay.clock
    relay.last_attitude_ms = 20
    sim._step = 13  # PX4 at 28 ms
    sim._wait_for_attitude()
    assert sim.counters.attitude_waits == 0  # the companion has not asked: PX4's own stream
    relay.attitude_interval_ms = 4.0  # it asked for 250 Hz
    relay.recent_attitude_gaps_ms.extend([12] * 8)  # PX4's loop still delivers 12 ms gaps
    sim._wait_for_attitude()
    assert sim.counters.attitude_waits == 0  # 28 ms < 20 + 2 x 12: not yet due at that pace
    relay.recent_attitude_gaps_ms.extend([4] * 10)  # now at 250 Hz
    sim._step = 11  # 24 ms: the frame of 24 ms may still come in this step
    sim._wait_for_attitude()
    assert sim.counters.attitude_waits == 0
    sim._step = 13  # 28 ms: the frame of 24 ms is a step late
    relay.arrival = (relay.now + 0.003, 24)
    start = relay.now
    sim._wait_for_attitude()
    assert sim.counters.attitude_waits == 1 and relay.last_attitude_ms == 24
    assert sim.counters.attitude_timeouts == 0 and relay.now - start < 0.01
    sim._step = 15  # 32 ms, last 24 ms: due, and it never comes
    start = relay.now
    sim._wait_for_attitude()
    assert sim.counters.attitude_timeouts == 1
    assert relay.now - start == pytest.approx(sim.config.attitude_timeout_s, abs=0.006)
    waits = relay.waits
    sim._step = 16
    sim._wait_for_attitude()  # not again until the next ATTITUDE
    assert relay.waits == waits and sim.counters.attitude_timeouts == 1
    relay.arrival = (relay.now, 36)
    relay.pump()
    sim._step = 21  # 44 ms: due, and it comes: the timeouts in a row start again
    relay.arrival = (relay.now + 0.002, 40)
    sim._wait_for_attitude()
    assert sim.counters.attitude_timeouts == 1 and relay.last_attitude_ms == 40
    for k in range(3):  # three timeouts in a row, each after a new frame
        relay.arrival = (relay.now, 44 + 4 * k)
        relay.pump()
        sim._step = (relay.last_attitude_ms + 8) // 2 - 1
        sim._wait_for_attitude()
    assert sim.counters.attitude_timeouts == 4 and sim.config.attitude_give_up == 3
    # each timeout is recorded at PX4's clock of its step, the one that gave up as such
    assert [round(t * 1000) for t, _ in sim.events] == [32, 52, 56, 60]
    assert [what for _, what in sim.events] == ["attitude timeout"] * 3 + [
        "attitude timeout: the stream is no longer waited for"
    ]
    relay.arrival = (relay.now, 60)
    relay.pump()
    sim._step = 34  # 70 ms: overdue, but given up
    waits = relay.waits
    sim._wait_for_attitude()  # given up for good
    assert relay.waits == waits


def test_pacing_holds_px4_to_wall_time_only_while_the_companion_sends_no_setpoints() -> None:
    """Unpaced, lockstep PX4 outruns a companion that is still measuring its streams; paced, PX4
    time advances no faster than the wall clock; once setpoints flow the companion paces it."""
    sim, relay = _with_fake_relay(HilConfig())
    sim._pace()
    assert sim.paced_steps == 0 and relay.waits == 0  # companion not heard yet: PX4 boots at full speed
    relay.forwarded[1] = 1
    start = relay.now
    for _ in range(6):
        sim._pace()
        sim._step += 1
    # the anchor is the first paced step; 5 sensor periods (4 ms) of PX4 time later, 20 ms of wall time
    assert relay.now - start == pytest.approx(5 * 0.004, abs=1e-9)
    assert sim.paced_steps == 6
    relay.setpoints = 1
    waits = relay.waits
    sim._pace()
    assert sim.paced_steps == 6 and relay.waits == waits


def test_a_companion_that_commanded_a_disarm_is_not_waited_for_and_px4_runs_in_real_time() -> None:
    """The companion's safe stop sends no setpoint until PX4's HEARTBEAT confirms the disarm: a
    wait for its answer would hold PX4's clock (companion_timeout_s), and PX4 would acknowledge
    the disarm only after the companion had given up on it. Its next setpoint ends that."""
    sim, relay = _with_fake_relay(HilConfig())
    relay.forwarded[1], relay.setpoints, relay.attitudes = 1, 100, 1
    sim._companion_engaged = True
    start = relay.now
    sim._wait_for_companion(0, 100, ())  # an ATTITUDE went out, no setpoint came
    assert relay.now - start == pytest.approx(sim.config.companion_timeout_s, abs=0.006)
    sim._companion_engaged = True
    relay.attitudes, relay.disarm_at = 2, relay.now + 0.003  # it answers with its disarm
    start = relay.now
    sim._wait_for_companion(1, 100, ())
    assert relay.now - start < 0.01 and sim.counters.waits_ended_stop == 1
    assert sim.counters.companion_timeouts == 1  # the first wait's only
    assert sim.events == [(sim.time_usec * 1e-6, "companion timeout (setpoint)")]
    relay.attitudes = 3
    waits = relay.waits
    sim._wait_for_companion(2, 100, ())  # and is not waited for while it waits for the HEARTBEAT
    assert relay.waits == waits and sim.counters.waits_ended_stop == 2
    start = relay.now
    for _ in range(6):
        sim._pace()
        sim._step += 1
    assert relay.now - start == pytest.approx(5 * 0.004, abs=1e-9)  # PX4 paced in real time
    relay.stop_pending = False  # a setpoint: it flies again (re-armed by the operator)
    waits = relay.waits
    sim._pace()
    assert relay.waits == waits


def test_the_relay_marks_a_disarm_command_until_the_next_setpoint() -> None:
    """Parsed from the companion's datagrams (forwarded unchanged): disarm and forced disarm
    count; arm, mode changes and stream requests do not; a setpoint clears the mark. The
    ATTITUDE interval the companion asks for is kept (the overdue-frame hold's schedule)."""

    relay = CompanionRelay(23, companion_port=9)  # above 9: binds a free port, PX4 not there
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(msg: object) -> None:
        tx.sendto(msg.pack(mav), relay.comp_sock.getsockname())  # type: ignore[attr-defined]
        deadline = time.monotonic() + 5.0
        before = relay.forwarded[1]
        while relay.forwarded[1] == before and time.monotonic() < deadline:
            relay.wait_readable(0.05)
            relay.pump()

    def cmd(command: int, p1: float, p2: float = 0.0) -> object:
        return mav.command_long_encode(1, 1, command, 0, p1, p2, 0, 0, 0, 0, 0)

    try:
        send(mav.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0.1, 0.5))
        assert relay.setpoints == 1 and not relay.stop_pending
        for not_disarm in (
            cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0),
            cmd(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0),
            cmd(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 31.0, 4000.0),
        ):
            send(not_disarm)
        assert not relay.stop_pending and relay.disarm_commands == 0
        assert relay.attitude_interval_ms is None  # message 31, not ATTITUDE (30)
        send(cmd(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30.0, 4000.0))
        assert relay.attitude_interval_ms == 4.0
        send(cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))
        send(cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0))
        assert relay.stop_pending and relay.disarm_commands == 2
        send(mav.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0.1, 0.5))
        assert not relay.stop_pending and relay.setpoints == 2
        # HOLD (AUTO, LOITER), the rates profile's stop when the operator chose it: also a stop
        send(cmd(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0))
        assert relay.stop_pending and relay.offboard_exit_commands == 1 and relay.disarm_commands == 2
        send(mav.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0.1, 0.5))
        assert not relay.stop_pending and relay.setpoints == 3
    finally:
        tx.close()
        relay.close()


def _outputs_due_by_definition(gaps: list[int], age_us: int, half_step_us: float) -> bool:
    """outputs_due's rule as its docstring states it, on the whole history at every call."""
    after_last = [b for a, b in itertools.pairwise(gaps) if abs(a - gaps[-1]) < half_step_us]
    longer = [g for g in (after_last or gaps) if g > age_us - half_step_us]
    ending_now = [g for g in longer if g < age_us + half_step_us]
    return not longer or 2 * len(ending_now) >= len(longer)


@pytest.mark.parametrize("sensor_hz", [250.0, 500.0, 1000.0])
def test_outputs_due_weighs_the_gap_history_as_its_rule_states(sensor_hz: float) -> None:
    """outputs_due keeps the gaps it weighs sorted between outputs; its answer is the rule's on
    the whole history for random gap sequences (PX4's 4 ms with rare 2 ms, 2 and 6 ms in turn,
    jitter) at every step between outputs, ages past every gap included."""
    rng = random.Random(7)
    mav = mavlink.MAVLink(None)
    step_us = round(1e6 / sensor_hz)
    for trial in range(30):
        sim = HilSimulator(HilConfig(sensor_hz=sensor_hz))
        t, seen = 4000, []
        sim._step = t // step_us - 1
        sim._take_outputs(mav.hil_actuator_controls_encode(t, [0.0] * 16, 128, 1))
        pattern = trial % 3
        for k in range(rng.randint(1, 90)):
            gap = (
                rng.choice([4000] * 20 + [2000])
                if pattern == 0
                else (2000 if k % 2 else 6000)
                if pattern == 1
                else step_us * rng.randint(1, 6)
            )
            prev, t = t, t + gap
            sim._step = t // step_us - 1
            sim._take_outputs(mav.hil_actuator_controls_encode(t, [0.0] * 16, 128, 1))
            seen.append(t - prev)
            for ahead in range(0, 8):  # the steps after these outputs, until past every gap
                sim._step = t // step_us - 1 + ahead
                age = sim.time_usec - t
                expect = _outputs_due_by_definition(seen[-64:], age, 500_000 / sensor_hz)
                assert sim.outputs_due() == expect, (trial, k, ahead)


def test_outputs_are_awaited_only_on_steps_px4s_rate_loop_runs() -> None:
    """With 500 Hz sensor steps PX4's rate loop (IMU_GYRO_RATEMAX) may run every other step: the
    simulator learns the period from HIL_ACTUATOR_CONTROLS' time_usec and waits only when due."""
    sim = HilSimulator(HilConfig(sensor_hz=500.0))
    mav = mavlink.MAVLink(None)

    def outputs(t_us: int) -> None:
        sim._take_outputs(mav.hil_actuator_controls_encode(t_us, [0.0] * 16, 128, 1))

    assert sim.outputs_due()  # nothing seen yet: wait
    sim._step = 1  # PX4 at 4 ms
    outputs(4000)
    assert sim.outputs_due()  # one output, no period known yet
    sim._step = 3  # 8 ms
    outputs(8000)  # period 4 ms
    sim._step = 4  # 10 ms: 2 ms after the last outputs
    assert not sim.outputs_due()
    sim._step = 5  # 12 ms: a period after them
    assert sim.outputs_due()
    # PX4 1.15 at 500 Hz steps: every 4 ms with a rare 2 ms gap (seen: 2 in 215). The rare
    # gap must not make the step after each output wait (0.1 s in vain, 250 times a second)
    t = 8000  # the last outputs above
    for k in range(40):
        t += 2000 if k == 10 else 4000
        sim._step = t // 2000 - 1  # the step at t (step k is at (k + 1) · 2 ms)
        outputs(t)
    sim._step = t // 2000  # 2 ms after the last outputs
    assert not sim.outputs_due()
    sim._step = t // 2000 + 1  # 4 ms after: due
    assert sim.outputs_due()
    sim._step = t // 2000 + 2  # 6 ms: longer than every recent gap, PX4 is late: wait
    assert sim.outputs_due()
    # with actuator-set (its commands publish outputs too) 2 and 6 ms in turn: after a 2 ms gap
    # the next comes at 6 ms, after a 6 ms gap at 2 ms
    alt = HilSimulator(HilConfig(sensor_hz=500.0))
    t = 4000
    for k in range(40):
        t += 2000 if k % 2 else 6000
        alt._step = t // 2000 - 1
        alt._take_outputs(mav.hil_actuator_controls_encode(t, [0.0] * 16, 128, 1))
    assert alt._output_gaps_us[-1] == 2000
    alt._step = t // 2000  # 2 ms after a 2 ms gap: not due
    assert not alt.outputs_due()
    alt._step = t // 2000 + 1  # 4 ms: not due
    assert not alt.outputs_due()
    alt._step = t // 2000 + 2  # 6 ms: due
    assert alt.outputs_due()
    t += 6000
    alt._step = t // 2000 - 1
    alt._take_outputs(mav.hil_actuator_controls_encode(t, [0.0] * 16, 128, 1))
    alt._step = t // 2000  # 2 ms after a 6 ms gap: due
    assert alt.outputs_due()
    every_step = HilSimulator(HilConfig())  # 250 Hz: outputs every step
    every_step._take_outputs(mav.hil_actuator_controls_encode(4000, [0.0] * 16, 128, 1))
    every_step._step = 1
    every_step._take_outputs(mav.hil_actuator_controls_encode(8000, [0.0] * 16, 128, 1))
    every_step._step = 2  # 12 ms
    assert every_step.outputs_due()


def test_an_attitude_forwarded_after_the_last_wait_is_answered_before_the_physics_steps() -> None:
    """PX4's mavlink thread can send a step's ATTITUDE after the simulator has looked for it;
    the relay then forwards it while it holds or paces at the start of the next step. It is
    still waited for: the marks are those of the last wait, not of the step's start (without
    this the companion fell out of lockstep and its wheel commands reached the drives up to
    280 ms of PX4 time late, seen on v1.14.3 in the demo test)."""
    sim, relay = _with_fake_relay(HilConfig())
    relay.forwarded[1], relay.setpoints, relay.attitudes = 1, 11, 5
    sim._companion_engaged = True
    start = relay.now
    sim._wait_for_companion(5, 11, ())  # nothing new out since ATTITUDE 5 was answered
    assert sim._answered == (5, 11, ()) and relay.now == start
    relay.attitudes = 6  # forwarded at the start of the next step, before it looks
    att, sp, can = sim._answered
    sim._wait_for_companion(att, sp, can)  # its answer is waited for (here: never comes)
    assert relay.now - start == pytest.approx(sim.config.companion_timeout_s, abs=0.006)
    assert sim.counters.companion_timeouts == 1 and sim._answered == (6, 11, ())
    sim._companion_engaged = True
    relay.attitudes, relay.setpoints = 7, 12  # the next is answered by the time it looks
    start = relay.now
    sim._wait_for_companion(*sim._answered[:2], sim._answered[2])
    assert relay.now == start and sim._answered == (7, 12, ())


class _SpyDrive:
    """One drive as the simulator reads it: its Set_Input_Vel count and commanded speed."""

    def __init__(self) -> None:
        self.input_vel_count = 0
        self.commanded_velocity_rev_s = 0.0
        self.measured_rev_s: float | None = None

    def set_measured_velocity(self, vel_rev_s: float) -> None:
        self.measured_rev_s = vel_rev_s


class _SpyDrivePair:
    """The drives' interface the simulator uses; the wheel commands arrive on the ``frames_at``
    call of ``receive`` (the companion answering while the simulator waits)."""

    def __init__(self, frames_at: int) -> None:
        self.left, self.right = _SpyDrive(), _SpyDrive()
        self.frames_at = frames_at
        self.relay: _FakeRelay | None = None
        """The simulator's relay, once wired: a wait on the bus advances its wall clock."""
        self.received: list[float] = []
        self.stepped: list[float] = []

    def _wait(self, wait_s: float) -> None:
        assert self.relay is not None, "wire the simulator's relay first"
        self.relay.now += wait_s  # a wait on the bus takes the wall time it may

    def receive(self, t_s: float, wait_s: float = 0.0) -> None:
        self._wait(wait_s)
        self.received.append(t_s)
        if len(self.received) == self.frames_at:
            for d, rev_s in ((self.left, 1.5), (self.right, -0.5)):
                d.input_vel_count += 1
                d.commanded_velocity_rev_s = rev_s

    def step(self, t_s: float, wait_s: float = 0.0) -> None:
        self._wait(wait_s)
        self.stepped.append(t_s)


def test_wheel_commands_that_come_during_the_wait_are_taken_and_the_drives_advance_once_per_step() -> None:
    """While the simulator waits for the companion's wheel commands it only takes the frames
    (``EmulatedDrivePair.receive``, at the step's instant); the drives run their control loop
    once per step, after the wait (as the cdr-plant world does), and the physics steps on the
    speeds the frames commanded."""
    drives = _SpyDrivePair(frames_at=3)
    sim, relay = _with_fake_relay(HilConfig(), drives)
    drives.relay = relay  # its waits on the bus take the simulator's wall time
    sim._send = lambda _msgs: None  # type: ignore[method-assign]  # no PX4 here: its side is
    sim._wait_for_actuators = lambda: None  # type: ignore[method-assign]  # tested above
    relay.forwarded[1], relay.setpoints, relay.attitudes = 1, 11, 5
    sim._companion_engaged = sim._can_engaged = True
    sim._answered = (5, 11, (0, 0))
    relay.attitudes, relay.setpoints = 6, 12  # ATTITUDE 6 out, its setpoint in, no wheels yet
    t = sim.time_usec * 1e-6
    sim.plant.state[16], sim.plant.state[17] = 2.0, -1.0  # wheel speeds, rad/s
    sim.step()
    assert drives.received == [t, t, t] and drives.stepped == [t]
    assert sim.counters.companion_timeouts == 0 and sim._answered == (6, 12, (1, 1))
    g = sim.config.gear_ratio
    assert drives.left.measured_rev_s == pytest.approx(2.0 * g / (2 * math.pi))
    assert drives.right.measured_rev_s == pytest.approx(-1.0 * g / (2 * math.pi))
    assert sim.plant.commands[4:] == pytest.approx([1.5 * 2 * math.pi / g, -0.5 * 2 * math.pi / g])
