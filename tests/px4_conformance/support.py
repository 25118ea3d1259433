"""Targets for the side-by-side suite: real PX4 SITL and the stand-in emulating the same version.

A target is a MAVLink client on the autopilot's onboard link (the companion's side: sysid 1,
compid 191) with two clocks: :meth:`Target.now` for timeouts, and :meth:`Target.clock`, the
autopilot's own. :meth:`Target.advance` runs for a duration on the autopilot's clock, calling
``each`` at a fixed period, and records every message received with both times. For the
stand-in both are its simulated time (it is stepped in the same thread: exact and fast); for
PX4, ``now`` is the wall clock and ``clock`` PX4's boot time as its messages carry it, so that
durations and rates a scenario measures do not depend on how late a loaded machine lets the
reader run.

PX4 v1.13.3 finishes booting only once a simulator is connected: :class:`RestFeeder` is a
minimal one (``simulator_mavlink`` protocol: PX4 connects to TCP 4560 + instance; HIL_SENSOR
at 250 Hz and HIL_GPS at 10 Hz of a vehicle at rest at the stand-in's home, with sensor noise).
"""

from __future__ import annotations

import contextlib
import math
import random
import socket
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from sitl_plant.px4 import Px4StandIn, Px4StandInConfig, UdpEndpointConfig, VehicleTelemetry
from sitl_plant.px4sitl.runner import Px4Ports, Px4Sitl, find_build
from sitl_plant.px4sitl.simulator import GeoOrigin, SensorNoise, isa_pressure_hpa, isa_temperature_c

M = mavlink
COMPANION = (1, 191)
STANDARD_GRAVITY_M_S2 = 9.80665
RCVBUF_BYTES = 4 * 1024 * 1024
#: Messages whose ``time_usec`` is PX4's boot time (others carry ``time_boot_ms``).
_BOOT_USEC = frozenset({"HIGHRES_IMU", "ODOMETRY"})


class Target:
    """The companion's end of one autopilot's onboard link (see the module docstring)."""

    kind = "target"

    def __init__(self, sock: socket.socket, dest: tuple[str, int], sysid: int = 1) -> None:
        self.sysid = sysid  # the autopilot's system id (PX4 SITL: 1 + instance)
        self.sock = sock
        self.dest = dest
        self.mav = M.MAVLink(None, *COMPANION)
        self.mav.robust_parsing = True
        self.received: list[tuple[float, M.MAVLink_message]] = []
        self.stamps: list[float] = []
        """The autopilot's clock (s) at each of ``received``: see :meth:`clock`."""
        self._last_setpoint_s: float | None = None
        self.max_setpoint_gap_s = 0.0
        """The longest time (s, :meth:`now`) between two setpoints since :meth:`reset_setpoint_gap`."""

    # --- clock ----------------------------------------------------------------------------
    def now(self) -> float:
        raise NotImplementedError

    def clock(self) -> float:
        """The autopilot's own clock, s since its boot (the stand-in's simulated time; PX4's
        boot time, read from the messages it sends: what PX4's timers and loss detectors run
        on); NaN while unknown."""
        raise NotImplementedError

    def _record(self, t: float, msg: M.MAVLink_message) -> None:
        self.received.append((t, msg))
        self.stamps.append(self.clock())

    def advance(
        self, duration_s: float, each: Callable[[float], None] | None = None, period_s: float = 0.05
    ) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.sock.close()

    # --- I/O ------------------------------------------------------------------------------
    def send(self, msg: M.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav), self.dest)

    def _drain(self, t: float) -> None:
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, TimeoutError):
                return
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == 1:
                    self._record(t, msg)

    def since(self, t0: float, kind: str) -> list[tuple[float, M.MAVLink_message]]:
        return [(t, m) for t, m in self.received if t >= t0 and m.get_type() == kind]

    def on_clock(self, kind: str, start: int = 0) -> list[tuple[float, M.MAVLink_message]]:
        """(autopilot clock s, message) of each ``kind`` in ``received[start:]`` whose time on
        the autopilot's clock is known."""
        return [
            (c, m)
            for c, (_, m) in zip(self.stamps[start:], self.received[start:], strict=True)
            if m.get_type() == kind and not math.isnan(c)
        ]

    def wait_for(
        self,
        kind: str,
        predicate: Callable[[M.MAVLink_message], bool],
        timeout_s: float,
        each: Callable[[float], None] | None = None,
    ) -> M.MAVLink_message | None:
        """The first ``kind`` message received from now on that satisfies ``predicate``, within
        ``timeout_s`` on the autopilot's clock (on :meth:`now` while that is unknown; at most
        4 × ``timeout_s`` + 5 s of :meth:`now`, should the autopilot stop sending)."""
        w0, c0 = self.now(), self.clock()
        i = len(self.received)
        while True:
            c = self.clock()
            elapsed = self.now() - w0 if math.isnan(c0) or math.isnan(c) else c - c0
            if elapsed >= timeout_s or self.now() - w0 >= 4.0 * timeout_s + 5.0:
                return None
            self.advance(0.02, each)
            for _, m in self.received[i:]:
                if m.get_type() == kind and predicate(m):
                    return m
            i = len(self.received)

    def catch_up(self) -> None:
        """Read what has already arrived, so that :meth:`clock` is current before a request."""

    def command(
        self,
        command: int,
        *params: float,
        target: tuple[int, int] | None = None,
        timeout_s: float = 1.0,
        each: Callable[[float], None] | None = None,
    ) -> int | None:
        """COMMAND_LONG (to the autopilot unless ``target``); the COMMAND_ACK result (None: none
        within ``timeout_s``). ``each`` keeps running while the ack is awaited (setpoints)."""
        p = (list(params) + [0.0] * 7)[:7]
        to = target if target is not None else (self.sysid, 1)
        self.catch_up()
        self.send(self.mav.command_long_encode(to[0], to[1], command, 0, *p))
        ack = self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s, each)
        return None if ack is None else int(ack.result)

    def heartbeat(self, each: Callable[[float], None] | None = None) -> M.MAVLink_message | None:
        return self.wait_for("HEARTBEAT", lambda _m: True, 2.5, each)

    def reset_setpoint_gap(self) -> None:
        self._last_setpoint_s = None
        self.max_setpoint_gap_s = 0.0

    def rates_setpoint(self, thrust: float = 0.0) -> None:
        now = self.now()
        if self._last_setpoint_s is not None:
            self.max_setpoint_gap_s = max(self.max_setpoint_gap_s, now - self._last_setpoint_s)
        self._last_setpoint_s = now
        mask = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        self.send(
            self.mav.set_attitude_target_encode(
                0, self.sysid, 1, mask, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust
            )
        )

    def companion_heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def param(self, name: str, timeout_s: float = 1.0) -> tuple[int, float] | None:
        """(param_type, raw param_value) of ``name``, None if not answered."""
        self.catch_up()
        self.send(self.mav.param_request_read_encode(self.sysid, 1, name.encode(), -1))
        msg = self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)
        return None if msg is None else (int(msg.param_type), float(msg.param_value))

    def set_param(self, name: str, raw_value: float, param_type: int) -> None:
        self.catch_up()
        self.send(self.mav.param_set_encode(self.sysid, 1, name.encode(), raw_value, param_type))
        self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, 1.0)

    def texts(self, t0: float = 0.0) -> list[str]:
        return [m.text for _, m in self.since(t0, "STATUSTEXT")]


class StandInTarget(Target):
    """The stand-in emulating ``version``, stepped on a simulated clock at ``dt_s``."""

    kind = "standin"

    def __init__(self, version: tuple[int, int, int], dt_s: float = 0.004) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))  # bound at once: a port probed free can be taken meanwhile
        port = int(sock.getsockname()[1])
        sock.setblocking(False)
        self.standin = Px4StandIn(
            Px4StandInConfig(onboard_udp=UdpEndpointConfig(0, port), gcs_udp=None, px4_version=version)
        )
        super().__init__(sock, ("127.0.0.1", self.standin.udp_port("onboard")))
        self.dt_s = dt_s
        self._k = 0
        self._next_each = 0.0

    def now(self) -> float:
        return self._k * self.dt_s

    def clock(self) -> float:
        return self.now()

    def advance(
        self, duration_s: float, each: Callable[[float], None] | None = None, period_s: float = 0.05
    ) -> None:
        end = self._k + max(1, round(duration_s / self.dt_s))
        while self._k < end:
            self._k += 1
            t = self.now()
            if each is not None and t + 1e-9 >= self._next_each:
                each(t)
                self._next_each = t + period_s
            self.standin.step(t, VehicleTelemetry())
            self._drain(t)

    def close(self) -> None:
        self.standin.close()
        super().close()


class RestFeeder:
    """A simulator for PX4 SITL's ``simulator_mavlink``: a vehicle at rest at ``origin``, level,
    heading north (HIL_SENSOR at 250 Hz with the field and pressure of the place, HIL_GPS at
    10 Hz), with seeded white noise on every sensor (``noise``): PX4's sensor voting
    (``DataValidator``) flags a value that stays equal for 100 samples as stale, and PX4 1.13 fed
    constant values reports no gyroscope and no accelerometer (SYS_STATUS) and refuses to arm."""

    def __init__(
        self,
        port: int,
        seed: int = 0,
        noise: SensorNoise | None = None,
        origin: GeoOrigin | None = None,
    ) -> None:
        self.seed = seed
        self.noise = noise if noise is not None else SensorNoise()
        self.origin = origin if origin is not None else GeoOrigin()
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", port))
        self.server.listen(1)
        self.server.settimeout(0.2)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="px4-rest-feeder", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        conn = None
        while conn is None and not self.stop.is_set():
            with contextlib.suppress(TimeoutError):
                conn, _ = self.server.accept()
        if conn is None:
            return
        conn.setblocking(False)
        mav = M.MAVLink(None, 1, 51)
        rng = random.Random(self.seed)
        noise, origin = self.noise, self.origin
        gauss = rng.gauss
        pressure_hpa = isa_pressure_hpa(origin.alt_m)
        temperature_c = isa_temperature_c(origin.alt_m)
        t0 = time.monotonic()
        k = 0
        try:
            while not self.stop.is_set():
                k += 1
                t_us = k * 4000
                lag = t0 + t_us * 1e-6 - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
                # white noise on every field: PX4's sensor voting (DataValidator) flags a value
                # that stays equal for 100 samples as stale, and 1.13 then reports no gyro/accel
                msgs = [
                    mav.hil_sensor_encode(
                        t_us,
                        gauss(0.0, noise.accel),
                        gauss(0.0, noise.accel),
                        -STANDARD_GRAVITY_M_S2 + gauss(0.0, noise.accel),
                        gauss(0.0, noise.gyro),
                        gauss(0.0, noise.gyro),
                        gauss(0.0, noise.gyro),
                        *(m + gauss(0.0, noise.mag) for m in origin.mag_ned_gauss),
                        pressure_hpa + gauss(0.0, noise.baro_hpa),
                        0.0,
                        origin.alt_m,
                        temperature_c,
                        0x1FFF,
                        0,
                    )
                ]
                if k % 25 == 0:
                    msgs.append(
                        mav.hil_gps_encode(
                            t_us,
                            3,
                            round(origin.lat_deg * 1e7),
                            round(origin.lon_deg * 1e7),
                            round(origin.alt_m * 1000),
                            30,
                            40,
                            0,
                            0,
                            0,
                            0,
                            0,
                            10,
                        )
                    )
                for m in msgs:
                    conn.sendall(m.pack(mav))
                with contextlib.suppress(BlockingIOError):
                    conn.recv(65536)  # HIL_ACTUATOR_CONTROLS etc.: not used (the vehicle rests)
        except OSError:
            pass
        finally:
            conn.close()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        self.server.close()


class Px4Target(Target):
    """Real PX4 SITL of ``version`` (instance 1-4); SIH on ≥ 1.14, the rest feeder on 1.13."""

    kind = "px4"

    def __init__(self, version: str, instance: int) -> None:
        assert 1 <= instance <= 4, "instances 1-4 only"
        self.ports = Px4Ports(instance)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # PX4's onboard link sends ~300 datagrams/s; the default buffer (≈ 200 of them) drops
        # some, HEARTBEATs too, whenever a loaded machine keeps the reader away for a second
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        sock.bind(("127.0.0.1", self.ports.onboard_remote))
        sock.settimeout(0.005)
        super().__init__(sock, ("127.0.0.1", self.ports.onboard_px4), sysid=1 + instance)
        build = find_build(version)
        self._tmp = tempfile.TemporaryDirectory(prefix=f"px4conf-{version}-")
        self.feeder = RestFeeder(self.ports.simulator_tcp) if not build.has_sih else None
        model = "sihsim_quadx" if build.has_sih else "iris"
        self.px4 = Px4Sitl(build, Path(self._tmp.name) / "px4", model=model, instance=instance)
        self.t0 = time.monotonic()
        self._clock_s: float | None = None
        self.px4.start(ready_timeout_s=120.0)

    def now(self) -> float:
        return time.monotonic() - self.t0

    def clock(self) -> float:
        """PX4's boot time from the latest ``time_boot_ms`` (or HIGHRES_IMU's ``time_usec``)
        received; NaN until one arrives. PX4 stamps these from its own clock, so a reader that
        is late (a loaded machine) does not shift them; in lockstep (1.13, fed by
        :class:`RestFeeder`) it is the simulator's time."""
        return math.nan if self._clock_s is None else self._clock_s

    def _record(self, t: float, msg: M.MAVLink_message) -> None:
        kind = msg.get_type()
        stamp = None
        if kind in _BOOT_USEC:
            stamp = msg.time_usec * 1e-6
        elif hasattr(msg, "time_boot_ms"):
            stamp = msg.time_boot_ms * 1e-3
        if stamp is not None and (self._clock_s is None or stamp > self._clock_s):
            self._clock_s = stamp
        super()._record(t, msg)

    def advance(
        self, duration_s: float, each: Callable[[float], None] | None = None, period_s: float = 0.05
    ) -> None:
        """Run for ``duration_s`` of PX4's clock (the wall clock until PX4 sends a timestamp;
        at most 3 × ``duration_s`` + 1 s of wall time, should PX4's clock stop). It starts from
        the latest message already arrived: a reader that was kept waiting would otherwise start
        from a stale clock and end early."""
        self.catch_up()
        wall0 = self.now()
        clock0 = self._clock_s
        wall_end = wall0 + 3.0 * duration_s + 1.0
        next_each = wall0
        while True:
            t = self.now()
            if clock0 is not None and self._clock_s is not None:
                done = self._clock_s - clock0 >= duration_s
            else:
                done = t - wall0 >= duration_s
            if done or t >= wall_end:
                break
            if each is not None and t >= next_each:
                each(t)
                next_each = t + period_s
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            self._parse(t, data)

    def catch_up(self) -> None:
        self.sock.setblocking(False)
        try:
            while True:
                try:
                    data = self.sock.recv(65536)
                except BlockingIOError:
                    return
                self._parse(self.now(), data)
        finally:
            self.sock.settimeout(0.005)

    def _parse(self, t: float, data: bytes) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == 1:
                self._record(t, msg)

    def close(self) -> None:
        try:
            self.px4.stop()
        finally:
            if self.feeder is not None:
                self.feeder.close()
            super().close()
            self._tmp.cleanup()


def float_bits(raw: float) -> float:
    """A PARAM_VALUE float as it arrived (INT32 values are bytewise; compare raw)."""
    return raw if math.isfinite(raw) else math.nan
