"""Faults and load: link loss, drive faults, a killed companion, a foreign flood.

Every SITL claim is judged from the plant's side: its truth log (applied commands, failsafe,
setpoint age, drive state, active faults) and its fault report (``PLANT_SUMMARY.faults``).
The behaviour tests run in lockstep, where the plant is the clock and physics time is what
is asserted on, so they hold on a loaded machine; wall-clock figures (deadline misses under
a flood, latency) are measured by ``scripts/bench`` with the machine's load beside them.
Measured numbers are printed (``pytest -s``) and summarised in docs/robustness.md.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.process.settings import load_settings
from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig
from mavlink_bridge.connection import MavConnection, SourceFilter
from mavlink_bridge.links import UdpTransport
from sitl_plant.sitl.demo import SETUP_STALL_FACTOR, lockstep_companion_settings, read_csv, run_demo
from sitl_plant.sitl.faults import FAULT_BITS, FaultSpecError, parse_fault
from sitl_plant.sitl.procs import console_command, free_udp_port, physics_time, read_tagged, terminate
from vehicle.limits import PITCH_LIMITS_RAD, ROLL_LIMITS_RAD

ATTITUDE_TIMEOUT_S = 0.1  # companion default (control.attitude_timeout_s)
PERIOD_S = 1.0 / 250.0  # control period
SPINUP_S = load_settings().mission.spinup_s  # the companion's default spin-up before a mission, s
COM_OF_LOSS_T = 1.0  # cdr-plant default


# --- unit: fault specs and the UDP peer lock ---------------------------------------------------


def test_fault_specs_parse_and_reject():
    f = parse_fault("mavlink-silence@8:3")
    assert (f.kind, f.t_s, f.duration_s) == ("mavlink-silence", 8.0, 3.0)
    f = parse_fault("drive-error@2.5:right:DRV_FAULT")
    assert (f.side, f.code) == ("right", 0x20)
    assert parse_fault("drive-error@1:left:0x40").code == 0x40
    assert parse_fault("drive-watchdog@1:left").code == 0x1000000
    f = parse_fault("drive-silent@4:1.5:left")
    assert (f.t_s, f.duration_s, f.side) == (4.0, 1.5, "left")
    for bad in (
        "nope@1",
        "mavlink-silence@1",
        "drive-watchdog@1:middle",
        "drive-error@1:left:0",
        "drive-error@1:left:BOGUS",
        "drive-silent@-1:1:left",
        "mavlink-silence@x:1",
    ):
        with pytest.raises(FaultSpecError):
            parse_fault(bad)


def _udp_pair():
    """A companion-like udpin connection (filter: autopilot 1/1) and an autopilot socket."""
    comp = MavConnection(UdpTransport(("127.0.0.1", 0)), 1, 191, SourceFilter(1, 1))
    port = comp.transport.local_address[1]
    ap = MavConnection(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port)), 1, 1)
    return comp, ap, port


def _recv(conn: MavConnection, wait_s: float = 0.3) -> list:
    deadline = time.monotonic() + wait_s
    out: list = []
    while time.monotonic() < deadline:
        conn.wait_readable(0.02)
        out += conn.poll()
    return out


def test_udp_replies_stay_with_the_accepted_autopilot_under_a_foreign_flood():
    comp, ap, port = _udp_pair()
    foreign = MavConnection(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port)), 42, 1)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        ap.send(ap.mav.heartbeat_encode(2, 12, 0, 0, 4))
        assert len(_recv(comp)) == 1
        assert comp.transport.remote == ap.transport.local_address
        for _ in range(200):  # valid frames from another system, then garbage, then a forged 1/1 frame
            foreign.send(foreign.mav.heartbeat_encode(2, 12, 0, 0, 4))
        junk.sendto(b"\xfd\x09garbage", ("127.0.0.1", port))
        assert _recv(comp) == []
        assert comp.counters.foreign_source == 200
        assert comp.transport.remote == ap.transport.local_address
        comp.send(comp.mav.heartbeat_encode(18, 8, 0, 0, 4))
        assert [m.get_type() for m in _recv(ap)] == ["HEARTBEAT"]
        assert _recv(foreign, 0.1) == []
        # a peer whose datagram carries an accepted message is followed (PX4-style re-binding)
        ap2 = MavConnection(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port)), 1, 1)
        ap2.send(ap2.mav.heartbeat_encode(2, 12, 0, 0, 4))
        assert len(_recv(comp)) == 1 and comp.transport.remote == ap2.transport.local_address
        ap2.close()
    finally:
        for c in (comp, ap, foreign):
            c.close()
        junk.close()


def test_standin_side_udp_is_not_redirected_by_garbage():
    """Without a source filter (the stand-in) every well-formed message is accepted, but a
    datagram that parses to nothing no longer moves the reply address."""
    server = MavConnection(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", 9)), 1, 1)
    port = server.transport.local_address[1]
    client = MavConnection(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port)), 1, 191)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        client.send(client.mav.heartbeat_encode(18, 8, 0, 0, 4))
        assert len(_recv(server)) == 1 and server.transport.remote == client.transport.local_address
        junk.sendto(b"\x00" * 40, ("127.0.0.1", port))
        assert _recv(server) == [] and server.transport.remote == client.transport.local_address
    finally:
        server.close()
        client.close()
        junk.close()


# --- the SITL rig --------------------------------------------------------------------------


#: The emulated autopilot and the companion's profile: current PX4 with actuator-set.
PX4_VERSION, PROFILE = "1.15.2", "actuator-set"


class Rig:
    """cdr-plant + cdr-companion as processes, with a pymavlink operator on the GCS link."""

    def __init__(
        self, out: Path, lockstep: bool, faults=(), plant_duration_s: float = 60.0, patient: bool = True
    ) -> None:
        """``patient`` (lockstep): the companion's timers as the demo sets them
        (``lockstep_companion_settings``), so a loaded machine's stalls are not link losses;
        the link-loss tests keep the companion's defaults (its 0.1 s attitude timeout: during
        a silence the world paces in real time)."""
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        self.truth = out / "truth.csv"
        self.companion_port, self.gcs_port = free_udp_port(), free_udp_port()
        cmd = (
            console_command("cdr-plant")
            + [
                "--can-hub",
                f"@cdr-test-{self.companion_port}-{os.getpid()}",
                "--mavlink-udp",
                f"0:{self.companion_port}",
                "--gcs-udp",
                f"0:{self.gcs_port}",
                "--truth-log",
                str(self.truth),
                "--summary-json",
                str(out / "plant_summary.json"),
                "--duration",
                str(plant_duration_s),
                "--px4-version",
                PX4_VERSION,
            ]
            + [f"--fault={f}" for f in faults]
            + (["--lockstep"] if lockstep else [])
        )
        with open(out / "plant.out", "w") as p_out, open(out / "plant.log", "w") as p_err:
            self.plant = subprocess.Popen(cmd, stdout=p_out, stderr=p_err)
        self.companions: list[subprocess.Popen] = []
        self.companion_settings = lockstep_companion_settings() if lockstep and patient else []
        self.operator: AutopilotLink | None = None
        deadline = time.monotonic() + 60.0
        self.ready = None
        while self.ready is None and time.monotonic() < deadline and self.plant.poll() is None:
            time.sleep(0.05)
            self.ready = read_tagged(out / "plant.out", "READY")
        assert self.ready is not None, (out / "plant.log").read_text()
        # As a user sets a vehicle up before its first flight (the companion's pre-arm check
        # refuses PX4's defaults for the profile): over the GCS link, as a ground station.
        r = subprocess.run(
            [
                *console_command("cdr-companion"),
                "preflight",
                "--apply",
                "--mavlink",
                f"udpin://127.0.0.1:{self.gcs_port}",
                "--profile",
                PROFILE,
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0, r.stdout + r.stderr

    def start_companion(
        self,
        tag: str,
        arm: bool,
        mission: str = "circle",
        duration_s: float = 60.0,
        extra: tuple[str, ...] = (),
    ) -> subprocess.Popen:
        cmd = (
            console_command("cdr-companion")
            + [
                "--mavlink",
                f"udpin://127.0.0.1:{self.companion_port}",
                "--can",
                self.ready["can_bus"],
                "--mission",
                mission,
                "--profile",
                PROFILE,
                "--duration",
                str(duration_s),
                "--log",
                str(self.out / f"flight-{tag}.csv"),
                "--summary-json",
                str(self.out / f"companion-{tag}.json"),
                *[a for o in self.companion_settings for a in ("--set", o)],
                *extra,
            ]
            + (["--arm"] if arm else [])
        )
        with (
            open(self.out / f"companion-{tag}.out", "w") as c_out,
            open(self.out / f"companion-{tag}.log", "w") as c_err,
        ):
            p = subprocess.Popen(cmd, stdout=c_out, stderr=c_err)
        self.companions.append(p)
        return p

    def op(self) -> AutopilotLink:
        if self.operator is None:
            self.operator = AutopilotLink(
                AutopilotLinkConfig(
                    link=f"udpin://127.0.0.1:{self.gcs_port}",
                    own_sysid=255,
                    own_compid=190,
                    command_ack_timeout_s=1.0,
                )
            )
            assert self.operator.wait_heartbeat(10.0)
        return self.operator

    def operator_offboard(self, arm: bool = True, timeout_s: float = 60.0) -> None:
        """Arm (optionally) and switch OFFBOARD, retried until the stand-in confirms it."""
        op = self.op()
        deadline = time.monotonic() + timeout_s
        if arm:
            while not op.arm().ok:
                assert time.monotonic() < deadline, "operator could not arm"
        while not op.set_offboard().ok:
            assert time.monotonic() < deadline, "operator could not switch OFFBOARD"
            time.sleep(0.2)

    def physics_time(self) -> float:
        return physics_time(self.truth)

    def wait_physics(self, t_s: float, stall_s: float = 60.0) -> None:
        """Wait until physics time reaches ``t_s``; fail only if it stops advancing for ``stall_s``."""
        last, since = self.physics_time(), time.monotonic()
        while (now := self.physics_time()) < t_s:
            if now > last:
                last, since = now, time.monotonic()
            limit = stall_s * (SETUP_STALL_FACTOR if now < 0 else 1.0)  # slow starts on a loaded machine
            assert time.monotonic() - since < limit, f"physics stopped at {now} s (waiting for {t_s} s)"
            assert self.plant.poll() is None, (self.out / "plant.log").read_text()[-2000:]
            if self.operator is not None:
                self.operator.service()
            time.sleep(0.02)

    def close(self) -> dict:
        for p in self.companions:
            terminate(p)
        terminate(self.plant)
        if self.operator is not None:
            self.operator.close()
        return json.loads((self.out / "plant_summary.json").read_text())

    def companion_summary(self, tag: str) -> dict:
        return json.loads((self.out / f"companion-{tag}.json").read_text())


def wait_exit(rig: Rig, proc: subprocess.Popen, stall_s: float = 60.0) -> None:
    """Wait for ``proc`` to exit while physics time keeps advancing (fail on a stall only)."""
    last, since = rig.physics_time(), time.monotonic()
    while proc.poll() is None:
        assert rig.plant.poll() is None or proc.poll() is not None, "cdr-plant exited first"
        now = rig.physics_time()
        if now > last:
            last, since = now, time.monotonic()
        assert time.monotonic() - since < stall_s, f"physics stopped at {now} s"
        time.sleep(0.05)


def truth(path: Path) -> np.ndarray:
    d = read_csv(path)
    assert d.size > 100
    return d


def attitude_kept(d: np.ndarray, mask=None) -> tuple[bool, float, float]:
    m = np.ones(len(d), bool) if mask is None else mask
    roll, pitch = d["roll"][m], d["pitch"][m]
    ok = bool(
        np.all(
            (roll >= ROLL_LIMITS_RAD[0])
            & (roll <= ROLL_LIMITS_RAD[1])
            & (pitch >= PITCH_LIMITS_RAD[0])
            & (pitch <= PITCH_LIMITS_RAD[1])
        )
    )
    return ok, float(np.max(np.abs(roll))), float(np.min(pitch))


def rotor_cmds(d: np.ndarray) -> np.ndarray:
    return np.stack([d[f"cmd_w{i}"] for i in range(1, 5)], axis=1)


# --- link loss -----------------------------------------------------------------------------
#
# The fault rig's autopilot is PX4 1.15.2 set up by ``preflight --apply`` for actuator-set:
# COM_OBL_RC_ACT = Disarm and COM_DISARM_PRFLT < 0. On PX4 the DO_SET_ACTUATOR outputs are
# latched until disarm, so the safe sequence on a lost link is: no setpoint and no wheel
# command from the companion, the stand-in disarms COM_OF_LOSS_T after the last setpoint
# (holding the latched outputs until then), the drives' watchdog stops the wheels, and
# nothing flies again until the operator re-arms and re-enters OFFBOARD. The companion runs
# on the autopilot's clock (lockstep), so the whole sequence is on simulated time.

DRIVE_WATCHDOG_S = 0.5  # cdr-plant --watchdog-timeout default
WATCHDOG_EXPIRED = 0x1000000  # ODrive AxisError.WATCHDOG_TIMER_EXPIRED


def _loss_sequence(d: np.ndarray, t0: float) -> dict:
    """Plant-side instants of a loss whose last actuator command was applied before physics
    time ``t0``: the last offboard signal (from the stand-in's setpoint age at the disarm;
    with actuator-set the 10 Hz zero-rate keep-alive), the disarm, and the rotor commands
    applied from ``t0`` until the disarm (the latched outputs)."""
    t = d["t_s"]
    disarm = int(np.argmax((t >= t0) & (d["armed"] == 0)))
    assert t[disarm] >= t0 and d["armed"][disarm] == 0, "the stand-in never disarmed"
    age = float(d["sp_age_s"][disarm])
    last = float(t[disarm]) - age
    held = (t >= t0 - 1e-9) & (t < t[disarm])
    return dict(
        disarm_row=disarm,
        disarm_at_s=float(t[disarm]),
        last_setpoint_s=last,
        disarm_after_last_setpoint_s=age,
        held=rotor_cmds(d)[held],
    )


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_link_loss_disarms_stops_the_wheels_and_needs_the_operator_to_rearm_and_reenter(tmp_path):
    """Silence 3 s from t = 4 s; the operator flies (no --arm). During the silence the plant
    receives no setpoint; the stand-in holds the latched outputs and disarms COM_OF_LOSS_T
    after the last setpoint; the drives' watchdog stops both wheels. With the link back the
    vehicle stays disarmed (rotors and wheels 0) while the companion streams idle setpoints,
    until the operator re-arms and switches OFFBOARD (t = 9 s): then it flies again; the
    wheels turn again after the operator clears the drives' latched watchdog expiry (SIGUSR1,
    t = 10 s)."""
    rig = Rig(tmp_path, lockstep=True, faults=["mavlink-silence@4:3"], plant_duration_s=40.0)
    try:
        comp = rig.start_companion("a", arm=False, duration_s=30.0)
        _wait_log(rig, tmp_path / "companion-a.log", "-> streaming")  # as an operator waits for it
        rig.operator_offboard()
        rig.wait_physics(9.0)
        reentry_t = rig.physics_time()
        rig.operator_offboard(arm=True)
        rig.wait_physics(10.0)
        clear_t = rig.physics_time()
        comp.send_signal(signal.SIGUSR1)
        rig.wait_physics(12.0)
        end_t = rig.physics_time()
    finally:
        plant = rig.close()
    d = truth(rig.truth)
    t = d["t_s"]
    cmds = rotor_cmds(d)
    fault = plant["faults"]["faults"][0]
    t0, t1 = fault["started_s"], fault["ended_s"]
    s = _loss_sequence(d, t0)
    wheels_zero_s = fault["wheels_zero_at_s"] - t0
    print(
        f"\nlink loss (lockstep): setpoints during the silence {fault['setpoints_during']}; disarmed "
        f"{s['disarm_after_last_setpoint_s']:.3f} s after the last setpoint; wheels 0 "
        f"{wheels_zero_s:.3f} s into the silence (drive watchdog); re-entry at {reentry_t:.2f} s"
    )
    assert fault["setpoints_during"] == 0
    assert COM_OF_LOSS_T <= s["disarm_after_last_setpoint_s"] <= COM_OF_LOSS_T + 2 * PERIOD_S
    assert s["disarm_at_s"] < t1  # the loss action, not the link's return
    # until the disarm the stand-in drives the latched DO_SET_ACTUATOR values, nothing new
    assert len(s["held"]) > 0 and np.all(s["held"] == s["held"][0]) and s["held"][0].max() > 100.0
    # the drives' watchdog (no wheel command during the silence) stops both wheels
    assert 0.0 < wheels_zero_s <= DRIVE_WATCHDOG_S + 2 * PERIOD_S
    stopped = (t >= fault["wheels_zero_at_s"]) & (t < clear_t)
    assert np.all(d["cmd_wl"][stopped] == 0.0) and np.all(d["cmd_wr"][stopped] == 0.0)
    assert np.all(d["drive_cl_l"][stopped] == 0) and np.all(d["drive_cl_r"][stopped] == 0)
    # disarmed, rotors at 0, from the disarm until the operator's re-entry, link back or not
    down = (t >= s["disarm_at_s"]) & (t < reentry_t)
    assert down.sum() > 500
    assert np.all(d["armed"][down] == 0) and np.all(cmds[down] == 0.0)
    # link back: the companion streams (idle) setpoints again, which move nothing while disarmed
    back = (t > t1) & (t < reentry_t)
    assert back.sum() > 100 and np.nanmin(d["sp_age_s"][back]) <= PERIOD_S + 1e-9
    # the operator re-armed and re-entered: it flies again; the wheels after the clear
    after = (t > reentry_t + 1.0) & (t < end_t)  # the companion's safe stop comes after end_t
    assert np.all(d["armed"][after] == 1) and np.all(d["offboard"][after] == 1)
    assert np.all(cmds[after].max(axis=1) > 100.0)
    assert np.any(d["cmd_wl"][t > clear_t] != 0.0)
    assert np.all(np.isfinite(cmds)) and plant["world"]["non_finite_commands"] == 0
    c = rig.companion_summary("a")
    assert c["stale_events"] == 1 and c["drive_clear_requests"] == 1


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_link_loss_with_arm_rearms_only_after_the_link_is_back(tmp_path):
    """run_demo (lockstep, PX4 1.15.2, actuator-set, the companion arms itself) with the
    silence passed through --plant-arg: the same plant-side sequence (no setpoint during the
    silence, disarm COM_OF_LOSS_T after the last setpoint, wheels stopped by the drives'
    watchdog); the companion re-arms and re-enters (--arm) only after the link is back and
    0.5 s of idle streaming; the wheels stay at 0 (the drives' latched watchdog expiry is
    the operator's to clear) and the companion reports the drive fault."""
    args = argparse.Namespace(
        realtime=False,
        serial=False,
        duration=9.0,
        mission="circle",
        profile=PROFILE,
        px4_version=PX4_VERSION,
        seed=0,
        out=str(tmp_path),
        summary_json=None,
        companion_arm=True,
        companion_set=[],
        plant_arg=["--fault=mavlink-silence@3:2"],
        plots=False,
    )
    run_demo(args)
    plant = json.loads((tmp_path / "plant_summary.json").read_text())
    comp = json.loads((tmp_path / "companion_summary.json").read_text())
    d = truth(tmp_path / "truth.csv")
    t = d["t_s"]
    cmds = rotor_cmds(d)
    fault = plant["faults"]["faults"][0]
    t0, t1 = fault["started_s"], fault["ended_s"]
    s = _loss_sequence(d, t0)
    rearm = int(np.argmax((t > s["disarm_at_s"]) & (d["armed"] == 1)))
    flying = int(np.argmax((t > s["disarm_at_s"]) & (cmds.max(axis=1) > 100.0)))
    print(
        f"\nlink loss (lockstep, --arm): disarmed {s['disarm_after_last_setpoint_s']:.3f} s after the "
        f"last setpoint; link back at {t1:.2f} s; re-armed at {t[rearm]:.2f} s, flying at {t[flying]:.2f} s"
    )
    assert fault["setpoints_during"] == 0
    assert COM_OF_LOSS_T <= s["disarm_after_last_setpoint_s"] <= COM_OF_LOSS_T + 2 * PERIOD_S
    assert len(s["held"]) > 0 and np.all(s["held"] == s["held"][0])
    assert 0.0 < fault["wheels_zero_at_s"] - t0 <= DRIVE_WATCHDOG_S + 2 * PERIOD_S
    # disarmed with the rotors at 0 until the companion re-armed, which it did only after
    # 0.5 s of idle setpoints (125 at 250 Hz, the first at the link's return) on the link
    down = (t >= s["disarm_at_s"]) & (t < t[rearm])
    assert np.all(d["armed"][down] == 0) and np.all(cmds[down] == 0.0)
    assert d["armed"][rearm] == 1 and t[rearm] >= t1 + 0.5 - PERIOD_S - 1e-9
    assert d["offboard"][flying] == 1 and t[flying] >= t[rearm]
    # the wheels stay stopped: the watchdog expiry is latched in the drives
    late = t >= fault["wheels_zero_at_s"]
    assert np.all(d["cmd_wl"][late] == 0.0) and np.all(d["cmd_wr"][late] == 0.0)
    assert comp["stale_events"] == 1 and comp["state"] == "stopped" and comp["exit_code"] == 0
    assert comp["drive_faults"] >= 1
    assert comp["drive_fault_events"][0]["axis_error"]["left"] & WATCHDOG_EXPIRED


# --- drive faults --------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_drive_faults_stop_both_wheels_hold_attitude_and_clear_on_sigusr1(tmp_path):
    """Watchdog expiry (left, t = 3.05 s), an error code (right, DRV_FAULT, t = 6.05 s; off the
    drives' 0.1 s heartbeat grid), a drive
    silent for 2 s (left, t = 9 s). Each time both wheels go to 0 while the rotors keep
    roll and pitch inside their limits; SIGUSR1 (the operator's clear) at 4.5 s and 7.5 s
    brings the drive back to closed loop and the wheels are used again; the silent drive
    comes back by itself. Reported: three drive faults, two clear requests."""
    faults = ["drive-watchdog@3.05:left", "drive-error@6.05:right:DRV_FAULT", "drive-silent@9:2:left"]
    lockstep = True
    rig = Rig(tmp_path, lockstep, faults=faults, plant_duration_s=40.0)
    try:
        # The driver's "lost" timeout is wall-clock; in lockstep 2 s of physics can pass in
        # under 0.5 s of wall time, so the companion gets a 0.25 s timeout there (lost inside
        # the silence at lockstep speeds up to ~8x, still 2.5 heartbeats of margin at 1x).
        extra = ("--set", "can.lost_timeout_s=0.25") if lockstep else ()
        comp = rig.start_companion("a", arm=True, duration_s=13.0, extra=extra)
        clears = []
        for t_clear in (4.5, 7.5):
            rig.wait_physics(t_clear)
            clears.append(rig.physics_time())
            comp.send_signal(signal.SIGUSR1)
        wait_exit(rig, comp)
    finally:
        plant = rig.close()
    s = rig.companion_summary("a")
    d = truth(rig.truth)
    t = d["t_s"]
    reps = plant["faults"]["faults"]
    both_zero = (d["cmd_wl"] == 0.0) & (d["cmd_wr"] == 0.0)
    lines = []
    windows = [
        (reps[0]["started_s"], clears[0]),
        (reps[1]["started_s"], clears[1]),
        (reps[2]["started_s"], reps[2]["ended_s"]),
    ]
    for (t0, t_end), rep in zip(windows, reps[:3], strict=True):
        stop = rep["wheels_zero_at_s"] - t0
        # both wheels 0 from the stop until the clear (or the drive is back), then used again
        held = (t >= rep["wheels_zero_at_s"]) & (t < t_end)
        assert np.all(both_zero[held]), rep["fault"]
        k = np.argmax((t > t_end) & ~both_zero)
        assert t[k] > t_end and not both_zero[k], rep["fault"]
        ok, max_roll, min_pitch = attitude_kept(d, (t >= t0) & (t < t[k]))
        lines.append(
            f"{rep['fault']}: both wheels 0 after {stop:.3f} s, wheels used again {t[k] - t_end:.3f} s "
            f"after the clear/return; |roll| <= {max_roll:.3f}, pitch >= {min_pitch:.3f} rad"
        )
        assert ok, lines[-1]
        # error codes arrive with the next heartbeat (0.1 s); a silent drive is "lost" after the
        # driver's lost_timeout_s = 0.5 s of *wall* time (in lockstep physics may run faster)
        assert stop <= (rep["duration_s"] if rep["kind"] == "drive-silent" else 0.25), lines[-1]
    # the faulted drive back in closed loop without errors after each clear
    for side, t_clear in (("l", clears[0]), ("r", clears[1])):
        after = (t > t_clear + 0.5) & (t < t_clear + 1.0)
        assert np.all(d[f"drive_cl_{side}"][after] == 1) and np.all(d[f"drive_err_{side}"][after] == 0)
    print(f"\ndrive faults ({'lockstep' if lockstep else 'real time'}):\n  " + "\n  ".join(lines))
    assert s["drive_faults"] == 3 and s["drive_clear_requests"] == 2
    errs = [e["axis_error"] for e in s["drive_fault_events"]]
    assert errs[0]["left"] == 0x1000000 and errs[1]["right"] & 0x20
    assert "left" in s["drive_fault_events"][2]["lost"]
    assert s["state"] == "stopped" and s["mission_cycles"] >= 0.97 * 13 * 250
    ok, _, _ = attitude_kept(d, t < 13.0)
    assert ok
    assert d["faults"].max() >= FAULT_BITS["drive-silent"]


# --- companion killed and restarted --------------------------------------------------------


def _wait_log(rig: Rig, path: Path, text: str, stall_s: float = SETUP_STALL_FACTOR * 60.0) -> None:
    """Wait until ``text`` appears in ``path`` while the plant runs (fail after ``stall_s``
    wall seconds of nothing: a dead-process guard, not a behaviour timer)."""
    since = time.monotonic()
    while text not in (path.read_text() if path.exists() else ""):
        if rig.plant.poll() is not None or time.monotonic() - since >= stall_s:
            summary = rig.out / "plant_summary.json"
            world = json.loads(summary.read_text()).get("world") if summary.exists() else None
            log = path.read_text()[-1500:] if path.exists() else "(none)"
            raise AssertionError(
                f"{text!r} never in {path.name} (plant exit {rig.plant.poll()}):\n{log}\n"
                f"plant: {(rig.out / 'plant.log').read_text()[-1500:]}\nworld: {world}"
            )
        time.sleep(0.05)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_companion_sigkill_disarms_stops_the_wheels_and_a_restart_does_not_resume_by_itself(tmp_path):
    """SIGKILL at t = 4 s (lockstep: the plant's CAN hub sees the companion hang up and the
    world paces in real time). PX4 holds the latched outputs and disarms COM_OF_LOSS_T
    after the last setpoint (offboard loss, Disarm); the drives' watchdog stops the wheels.
    A companion restarted without --arm clears the drives' latched watchdog expiry, streams
    idle setpoints and does not fly: the vehicle stays disarmed for 2 s of simulated time
    after it streams, until the operator re-arms and re-enters; then it flies again, wheels
    included. Nothing non-finite ever reaches the plant."""
    rig = Rig(tmp_path, lockstep=True, plant_duration_s=60.0)
    try:
        first = rig.start_companion("a", arm=True, duration_s=30.0)
        rig.wait_physics(4.0)
        kill_t = rig.physics_time()
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        second = rig.start_companion("b", arm=False, duration_s=3.0)
        _wait_log(rig, tmp_path / "companion-b.log", "-> streaming")
        streaming_t = rig.physics_time()
        rig.wait_physics(streaming_t + 2.0)
        reentry_t = rig.physics_time()
        rig.operator_offboard(arm=True)
        wait_exit(rig, second)
    finally:
        plant = rig.close()
    d = truth(rig.truth)
    t = d["t_s"]
    cmds = rotor_cmds(d)
    # the first companion's last logged cycle on the physics clock (mission time + the spin-up
    # before it: the physics starts with the spin-up): a killed process may have sent one more
    # command than it logged
    flight_a = np.genfromtxt(tmp_path / "flight-a.csv", delimiter=",", names=True)
    last_cycle_s = float(np.nanmax(flight_a["t_s"])) + SPINUP_S
    assert last_cycle_s >= kill_t - PERIOD_S
    s = _loss_sequence(d, last_cycle_s + PERIOD_S)
    wheels = int(np.argmax((t > last_cycle_s) & (d["cmd_wl"] == 0.0) & (d["cmd_wr"] == 0.0)))
    back = int(np.argmax((t > reentry_t) & (d["armed"] == 1) & (cmds.max(axis=1) > 100.0)))
    b = rig.companion_summary("b")
    log_b = (tmp_path / "companion-b.log").read_text()
    print(
        f"\nSIGKILL (lockstep): last setpoint {s['last_setpoint_s']:.3f} s, disarmed "
        f"{s['disarm_after_last_setpoint_s']:.3f} s later, wheels 0 {t[wheels] - last_cycle_s:.3f} s "
        f"after the last logged cycle (drive watchdog); restarted companion streaming at "
        f"{streaming_t:.2f} s, operator re-entry at {reentry_t:.2f} s, flying again at {t[back]:.2f} s"
    )
    # times are whole physics steps: compared to the µs, so a difference that lands on a bound
    # (4.5120000000000005 - 4.004 against 0.508) is not decided by the float subtraction's last bit
    assert COM_OF_LOSS_T <= round(s["disarm_after_last_setpoint_s"], 6) <= COM_OF_LOSS_T + 2 * PERIOD_S
    # between the last setpoint and the disarm the plant held the latched command, nothing new
    assert len(s["held"]) > 0 and np.all(s["held"] == s["held"][0]) and s["held"][0].max() > 100.0
    assert round(t[wheels] - last_cycle_s, 6) <= DRIVE_WATCHDOG_S + 2 * PERIOD_S
    # the restarted companion streams but does not fly: disarmed, rotors 0 until the operator
    down = (t >= s["disarm_at_s"]) & (t < reentry_t)
    assert np.all(d["armed"][down] == 0) and np.all(cmds[down] == 0.0)
    assert np.sum((t >= streaming_t) & (t < reentry_t)) >= 2.0 / PERIOD_S - 1
    assert np.all(d["cmd_wl"][down & (t >= t[wheels])] == 0.0)
    # the operator's re-entry: it flies again, wheels included
    assert t[back] > reentry_t and d["offboard"][back] == 1
    assert np.any(d["cmd_wl"][t > t[back]] != 0.0)
    assert np.all(np.isfinite(np.stack([d[c] for c in d.dtype.names], axis=1)[:, :25]))
    assert plant["world"]["non_finite_commands"] == 0
    assert "watchdog expiry latched" in log_b
    assert (
        b["state"] == "stopped"
        and b["exit_code"] == 0
        and b["mission_cycles"] == round((3 + SPINUP_S) * 250) + 1
    )


# --- load: a foreign flood -----------------------------------------------------------------


def udp_drops(port: int) -> int | None:
    """Datagrams the kernel dropped at the UDP socket bound to 127.0.0.1:``port`` (its receive
    buffer was full: the receiver was descheduled), from /proc/net/udp; None if not found."""
    local = f"0100007F:{port:04X}"
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        f = line.split()
        if len(f) > 12 and f[1] == local:
            return int(f[12])
    return None


class Flooder(threading.Thread):
    """Sends ``rate_hz`` valid MAVLink 2 frames/s (sysid 42: HEARTBEAT, forged ATTITUDE and
    COMMAND_LONG) to the companion's UDP port, found in its log, for ``duration_s``."""

    def __init__(
        self,
        companion_log: Path,
        rate_hz: float = 5000.0,
        duration_s: float = 8.0,
        start_after_s: float = 1.5,
    ) -> None:
        super().__init__(daemon=True)
        self.log, self.rate_hz, self.duration_s, self.start_after_s = (
            companion_log,
            rate_hz,
            duration_s,
            start_after_s,
        )
        self.sent = 0
        self.wall_s = 0.0
        self.kernel_drops: int | None = None
        self.error: str | None = None

    def _frames(self) -> list[bytes]:
        mav = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
        frames = []
        for i in range(256):
            kind = i % 3
            if kind == 0:
                msg = mav.heartbeat_encode(2, 12, 0, 0, 4)
            elif kind == 1:
                msg = mav.attitude_encode(i * 4, 1.0, -1.0, 3.0, 10.0, 10.0, 10.0)
            else:
                msg = mav.command_long_encode(
                    1, 191, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0
                )
            frames.append(bytes(msg.pack(mav)))
            mav.seq = (mav.seq + 1) % 256
        return frames

    def run(self) -> None:
        port = None
        deadline = time.monotonic() + 30.0
        while port is None and time.monotonic() < deadline:
            m = re.search(r"udpin://127\.0\.0\.1:(\d+)", self.log.read_text() if self.log.exists() else "")
            port = int(m.group(1)) if m else None
            time.sleep(0.05)
        if port is None:
            self.error = "companion port not found"
            return
        mission = time.monotonic() + 30.0
        while "-> mission" not in self.log.read_text() and time.monotonic() < mission:
            time.sleep(0.05)
        time.sleep(self.start_after_s)
        frames = self._frames()
        total = int(self.rate_hz * self.duration_s)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.monotonic()
        batch = max(1, int(self.rate_hz * 0.002))  # every 2 ms
        try:
            while self.sent < total:
                due = min(total, int((time.monotonic() - t0) * self.rate_hz) + batch)
                while self.sent < due:
                    sock.sendto(frames[self.sent % 256], ("127.0.0.1", port))
                    self.sent += 1
                if self.sent % 250 < batch:
                    self._read_drops(port)
                time.sleep(0.002)
        finally:
            self.wall_s = time.monotonic() - t0
            sock.close()
        # The companion drains what is queued (nothing more can be dropped); its socket may
        # close meanwhile (a fast machine ends the mission), so the last count read stands.
        drain_end = time.monotonic() + 0.5
        while time.monotonic() < drain_end:
            self._read_drops(port)
            time.sleep(0.01)

    def _read_drops(self, port: int) -> None:
        """Keep the kernel's drop count of the companion's socket while it is open."""
        n = udp_drops(port)
        if n is not None:
            self.kernel_drops = n


#: The flooded mission, s of simulated time: longer than the flood (4 s of wall time from the
#: mission's start, with the drain) at up to 10x real time; lockstep runs 3-4x real time on an
#: idle machine (15 s ended mid-flood there), slower when the machine is busy.
MISSION_S = 40.0


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.realtime
def test_a_5000_per_s_foreign_flood_is_counted_and_changes_nothing(tmp_path):
    """15,000 valid MAVLink frames from a foreign system (forged ATTITUDE, ARM commands) at
    5,000/s into the companion's port during a lockstep circle: every one that reaches the
    socket is counted and dropped (the ones the kernel drops while the companion is
    descheduled are counted by the kernel: together they are the flood) and the limits hold.
    Unless the kernel dropped the autopilot's own datagrams too (its receive buffer full), the
    companion never goes stale and flies its whole mission on simulated time without a
    lockstep timeout, and the stand-in never fails over. How fast the companion is under a flood (deadline
    misses, cycles per wall second) is a wall-clock figure: ``scripts/bench``."""
    flood = Flooder(tmp_path / "companion.log", rate_hz=5000.0, duration_s=3.0, start_after_s=0.5)
    flood.start()
    args = argparse.Namespace(
        realtime=False,
        serial=False,
        duration=MISSION_S,
        mission="circle",
        profile="actuator-legacy",
        px4_version="1.13.3",
        seed=0,
        out=str(tmp_path),
        summary_json=None,
        companion_arm=True,
        companion_set=[],
        plant_arg=[],
        plots=False,
    )
    s = run_demo(args)
    flood.join(30)
    comp = json.loads((tmp_path / "companion_summary.json").read_text())
    plant = json.loads((tmp_path / "plant_summary.json").read_text())
    foreign = comp["mavlink"]["foreign_source"]
    flight = np.genfromtxt(tmp_path / "flight.csv", delimiter=",", names=True)
    mission_t = flight["t_s"][~np.isnan(flight["t_s"])]
    print(
        f"\nflood: sent {flood.sent} in {flood.wall_s:.2f} s, counted foreign_source {foreign}, "
        f"dropped by the kernel {flood.kernel_drops}; stale events {comp['stale_events']}, "
        f"skipped ATTITUDE {comp['skipped_attitude']}, mission cycles {comp['mission_cycles']}"
    )
    assert flood.error is None and flood.sent == 15_000
    assert not flood.is_alive(), "the flood outlasted the companion"
    assert flood.kernel_drops is not None
    # every flood frame was either counted and dropped by the companion or dropped by the kernel
    assert foreign <= flood.sent <= foreign + flood.kernel_drops
    own_drops = flood.kernel_drops - (flood.sent - foreign)  # the autopilot's own datagrams lost
    print(f"the autopilot's datagrams dropped by the kernel beside the flood: {own_drops}")
    assert comp["state"] == "stopped"
    if own_drops == 0:
        # the companion lost nothing it needed: no stale event, the stand-in never failed over
        # (replies kept going to the autopilot), the mission ran to its end on the autopilot's
        # clock at 250 Hz without a gap, no lockstep timeout
        assert comp["stale_events"] == 0 and comp["exit_code"] == 0
        assert plant["standin"]["failsafes"] == 0
        assert s["lockstep_timeouts_in_mission"] == 0
        assert mission_t[0] == -SPINUP_S and mission_t[-1] >= MISSION_S
        assert np.max(np.diff(mission_t)) <= PERIOD_S + 1e-6
        assert s["duration_s"] >= MISSION_S
    # else a full receive buffer (the companion descheduled on a loaded machine) also dropped
    # the autopilot's datagrams; a lost ATTITUDE is then a link loss (the link-loss tests)
    assert s["roll_limit_kept"] and s["pitch_limit_kept"]
