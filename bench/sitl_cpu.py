"""Benchmarks 4 and 5: CPU use of ``cdr-companion`` against a real-time ``cdr-plant`` at 250 and
500 Hz; lockstep SITL speed (plant + companion); MAVLink frames/s through the bridge.

CPU: ``cdr-plant`` (real time, UDP MAVLink, Unix-socket CAN hub, emulated drives) and
``cdr-companion --arm`` (flies the circle; its SET_MESSAGE_INTERVAL sets the plant's
ATTITUDE rate to ``--rate``). After the companion is in its mission, utime + stime of the
companion's process is read from ``/proc/PID/stat`` at the start and end of a window:
share of one core = Δ(cpu s) / Δ(wall s). Lockstep: the same two processes with
``--lockstep``; real_time_factor = physics time / physics wall time (as ``sitl_plant.sitl.demo``).
Frames/s: ``AutopilotLink.service`` (``MavConnection.poll``: pymavlink parse, source filter,
sequence check; then dispatch into state, attitude and position samples) over an in-memory
transport holding a 250:50:1 mix of ATTITUDE, LOCAL_POSITION_NED and HEARTBEAT datagrams.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.common import Result, median
from bench.loop_latency import _free_port, companion_cmd
from sitl_plant.sitl.demo import preflight_apply

REPO = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")


def proc_cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` in seconds, from /proc/PID/stat (Linux)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _plant_cmd(port: int, gcs_port: int, lockstep: bool, duration_s: float, summary: Path) -> list[str]:
    exe = Path(sys.executable).with_name("cdr-plant")
    base = [str(exe)] if exe.exists() else [sys.executable, "-m", "sitl_plant.sitl.plant_cli"]
    cmd = [
        *base,
        "--can-hub",
        f"@cdr-bench-{port}",
        "--mavlink-udp",
        f"0:{port}",
        "--gcs-udp",
        f"0:{gcs_port}",
        "--duration",
        str(duration_s),
        "--summary-json",
        str(summary),
        # The companion flies actuator-legacy (SET_ACTUATOR_CONTROL_TARGET), which PX4 took up
        # to 1.13 only: the stand-in's default (1.14) ignores it and the companion never flew.
        "--px4-version",
        "1.13.3",
    ]
    return cmd + (["--lockstep"] if lockstep else [])


def _pair(rate_hz: float, lockstep: bool, mission_s: float, window=None) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="cdr-bench-sitl-"))
    port, gcs_port = _free_port(), _free_port()
    psum, csum = tmp / "plant.json", tmp / "companion.json"
    # The children hold their own copies of the log descriptors; the parent's close after Popen.
    with open(tmp / "plant.out", "w") as p_out, open(tmp / "plant.log", "w") as p_err:
        plant = subprocess.Popen(
            _plant_cmd(port, gcs_port, lockstep, mission_s + 30.0, psum), stdout=p_out, stderr=p_err, cwd=REPO
        )
    comp = None
    out: dict = {"logs": str(tmp)}
    try:
        ready = None
        deadline = time.monotonic() + 30
        while ready is None and time.monotonic() < deadline and plant.poll() is None:
            time.sleep(0.05)
            for line in (tmp / "plant.out").read_text().splitlines():
                if line.startswith("READY "):
                    ready = json.loads(line[6:])
        if ready is None:
            raise RuntimeError(f"cdr-plant did not start ({tmp})")
        # As an operator sets the vehicle up before its first flight: the companion's pre-arm
        # check refuses PX4's defaults (it never flew without this, and the bench timed out).
        preflight_apply(f"udpin://127.0.0.1:{gcs_port}", "actuator-legacy", tmp)
        with open(tmp / "companion.out", "w") as c_out, open(tmp / "companion.log", "w") as c_err:
            comp = subprocess.Popen(
                companion_cmd(port, rate_hz, mission_s, csum, ["--can", ready["can_bus"], "--arm"]),
                stdout=c_out,
                stderr=c_err,
                cwd=REPO,
            )
        if window is not None:
            settle, length = window
            time.sleep(settle)
            c0, w0 = proc_cpu_s(comp.pid), time.monotonic()
            time.sleep(length)
            c1, w1 = proc_cpu_s(comp.pid), time.monotonic()
            out["cpu_share_of_one_core"] = (c1 - c0) / (w1 - w0)
            out["window_s"] = w1 - w0
        try:
            comp.wait(mission_s * (1.0 if lockstep else 1.5) + 120)
            out["companion_finished"] = True
        except subprocess.TimeoutExpired:  # e.g. the link lost under load: stopped below, measured kept
            out["companion_finished"] = False
    finally:
        for p in (comp, plant):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
    cs = json.loads(csum.read_text()) if csum.exists() else {}
    ps = json.loads(psum.read_text()) if psum.exists() else {}
    out.update(
        companion_state=cs.get("state"),
        companion_stop=(cs.get("stop") or {}).get("reason"),
        mission_cycles=cs.get("mission_cycles"),
        deadline_misses=cs.get("deadline_misses"),
        physics_time_s=ps.get("physics_time_s"),
        physics_wall_s=ps.get("physics_wall_s"),
    )
    if ps.get("physics_wall_s"):
        out["real_time_factor"] = ps["physics_time_s"] / ps["physics_wall_s"]
    return out


def frames_per_s(n: int = 30000) -> float:
    from pymavlink.dialects.v20 import common as mavlink

    from bench.control_cycle import _MemTransport
    from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig
    from mavlink_bridge.connection import MavConnection, SourceFilter

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = []
    for k in range(300):
        if k % 300 == 0:
            m = mav.heartbeat_encode(2, 12, 129, 6 << 16, 4)
        elif k % 6 == 0:
            m = mav.local_position_ned_encode(k, 1.0, 2.0, 0.0, 0.1, 0.2, 0.0)
        else:
            m = mav.attitude_encode(k, 0.01, 0.02, 0.3, 0.0, 0.1, 0.2)
        frames.append(bytes(m.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    tp = _MemTransport()
    comp = AutopilotLink(
        AutopilotLinkConfig(link="udpin://127.0.0.1:0"), MavConnection(tp, 1, 191, SourceFilter(1, 1))
    )
    rates = []
    for _ in range(5):
        t0 = time.perf_counter()
        for k in range(n // 5):
            tp.pending.append(frames[k % 300])
            if k % 10 == 9:
                comp.service()
        comp.service()
        rates.append((n // 5) / (time.perf_counter() - t0))
    return median(rates)


def run(quick: bool = False) -> list[Result]:
    out = []
    mission = 20.0 if quick else 40.0
    window = (6.0, 10.0) if quick else (8.0, 25.0)
    for hz in (250.0, 500.0):
        d = _pair(hz, False, mission, window)
        share = d.get("cpu_share_of_one_core")
        flew = bool(d.get("mission_cycles"))
        refused = "" if flew else f"; the companion did not fly: {d.get('companion_stop')}"
        out.append(
            Result(
                f"companion_cpu_{int(hz)}hz",
                None if share is None or not flew else 100.0 * share,
                "% of one core",
                "< 50 %",
                note="cdr-companion vs real-time cdr-plant, /proc/PID/stat utime+stime (the value is "
                "itself a ratio: CPU time over wall time)" + refused,
                details=d,
            )
        )
        if hz == 500.0:
            cycles, misses = d.get("mission_cycles"), d.get("deadline_misses")
            out.append(
                Result(
                    "deadline_misses_500hz",
                    None if not cycles or misses is None else 100.0 * misses / cycles,
                    "% of cycles",
                    "< 1 %",
                    note=f"{misses} of {cycles} mission cycles over 2 ms; the goal is for an idle "
                    "machine (see the load average in the machine description)"
                    + ("" if d.get("companion_finished") else "; the mission did not finish (stopped)")
                    + refused,
                    details=d,
                )
            )
    d = _pair(250.0, True, 15.0 if quick else 40.0)
    out.append(
        Result(
            "lockstep_sitl_speed",
            d.get("real_time_factor"),
            "x real time",
            ">= 10 x",
            note="cdr-plant --lockstep + cdr-companion (circle), physics time / physics wall time",
            higher_is_better=True,
            details=d,
        )
    )
    fps = frames_per_s(20000 if quick else 60000)
    out.append(
        Result(
            "mavlink_frames_per_s",
            fps,
            "frames/s",
            None,
            note="AutopilotLink.service: MavConnection parse + filter + dispatch (no goal; "
            "the 250 Hz link carries ~300 frames/s)",
            higher_is_better=True,
        )
    )
    return out


if __name__ == "__main__":
    for r in run(quick=True):
        print(r.name, r.value, r.details)
