"""Benchmark 3: real-time loop latency over loopback UDP, and the bare UDP echo limit.

Set-up: a stand-in-like sender in this process (one UDP socket; HEARTBEAT at 1 Hz with the
mode and arming the companion commanded, COMMAND_ACK accepted for every command, the answers
the companion's pre-arm check needs: AUTOPILOT_VERSION of PX4 1.13.3 and its parameters as
``cdr-companion preflight --apply`` leaves them; ATTITUDE at 250 Hz and LOCAL_POSITION_NED at
50 Hz on a wall-clock schedule) talks to the real ``cdr-companion`` (a subprocess: ``--mavlink
udpin://127.0.0.1:PORT --can none --mission circle --profile actuator-legacy --arm``), which
enters OFFBOARD, arms and flies its mission (full FlightController each
cycle). From the same socket, half a period later, the sender also sends the same ATTITUDE
frame to a bare UDP echo (a Python subprocess: recvfrom → sendto, nothing else).

Timed: ``perf_counter_ns`` just before ``sendto`` of ATTITUDE k → ``perf_counter_ns`` just
after ``recvfrom`` returns the companion's SET_ACTUATOR_CONTROL_TARGET (resp. the echoed
datagram, tagged with k). A setpoint is paired with the newest ATTITUDE sent before it (the
companion answers the newest frame it holds; the setpoint carries no reference to its input).
Deadline miss: an ATTITUDE with no setpoint before the next ATTITUDE is sent (one period,
4 ms) — including frames the companion skipped because two arrived in one poll. Both sides run on
the same 2 cores with the sender, so the echo carries the same scheduling noise: the fair limit.
"""

from __future__ import annotations

import json
import select
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.common import Result, percentile

REPO = Path(__file__).resolve().parents[1]
ECHO = r"""
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    d, a = s.recvfrom(2048)
    if d == b"quit":
        break
    s.sendto(d, a)
"""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def companion_cmd(port: int, rate_hz: float, duration_s: float, summary: Path, extra=()) -> list[str]:
    exe = Path(sys.executable).with_name("cdr-companion")
    base = [str(exe)] if exe.exists() else [sys.executable, "-m", "companion.process.cli"]
    return [
        *base,
        "--mavlink",
        f"udpin://127.0.0.1:{port}",
        "--mission",
        "circle",
        "--duration",
        str(duration_s),
        "--profile",
        "actuator-legacy",
        "--rate",
        str(rate_hz),
        "--log",
        "",
        "--summary-json",
        str(summary),
        *extra,
    ]


#: The PX4 this bench's autopilot plays: the last that takes actuator-legacy setpoints.
PX4_VERSION = (1, 13, 3)


def fit_params() -> Any:
    """PX4 1.13.3's parameters as the stand-in holds them (``sitl_plant.px4``), with what
    ``cdr-companion preflight --apply`` would set: the companion's pre-arm check passes on them."""
    from companion.process.preflight import PreflightSettings, evaluate, required_params
    from mavlink_bridge.profiles import SetpointProfile
    from sitl_plant.px4.mixer import sitl_airframe_params
    from sitl_plant.px4.params import ParamStore, default_specs

    store = ParamStore(default_specs(PX4_VERSION), sitl_airframe_params(PX4_VERSION))
    profile, settings = SetpointProfile.ACTUATOR_LEGACY, PreflightSettings()
    names = required_params(profile, PX4_VERSION, settings)
    values = {n: store.get(n) if store.has(n) else None for n in names}
    for failure in evaluate(profile, PX4_VERSION, values, settings):
        for name, value in failure.fix:
            store.set(name, value)
    return store


@dataclass
class FakeVehicle:
    """Mode and arming as the HEARTBEAT reports them: disarmed in POSCTL until the companion
    commands OFFBOARD and arms (it refuses a vehicle armed before its first setpoint)."""

    mode: Any = None
    armed: bool = False


def answer_setup(mav: Any, msg: Any, params: Any, vehicle: FakeVehicle) -> list[Any]:
    """What PX4 answers to the companion's set-up messages (as ``sitl_plant.px4.standin`` does):
    COMMAND_ACK to every command (DO_SET_MODE and ARM_DISARM taken into ``vehicle``),
    AUTOPILOT_VERSION when asked for it, PARAM_VALUE to a read by name. Empty for anything else."""
    from pymavlink.dialects.v20 import common as mavlink

    from mavlink_bridge.px4_modes import Px4Mode
    from sitl_plant.px4 import messages as enc
    from sitl_plant.px4.params import encode_param_value, param_id_text

    mid = msg.get_msgId()
    if mid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
        if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            vehicle.mode = Px4Mode(int(msg.param2), int(msg.param3))
        elif msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            vehicle.armed = msg.param1 == 1.0
        out = [
            mav.command_ack_encode(
                msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        ]
        if (
            msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE
            and int(msg.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        ):
            out.append(enc.autopilot_version(mav, PX4_VERSION, True, 1))
        return out
    if mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
        name = param_id_text(msg.param_id)
        spec = params.spec(name)
        if spec is None:
            return []
        value = encode_param_value(params.get(name), spec.param_type)
        return [
            mav.param_value_encode(name.encode(), value, spec.param_type, len(params), params.index(name))
        ]
    return []


def measure(duration_s: float, rate_hz: float = 250.0) -> dict:
    from pymavlink.dialects.v20 import common as mavlink

    from mavlink_bridge.px4_modes import POSCTL, base_mode_flags

    params = fit_params()
    vehicle = FakeVehicle(POSCTL)
    tmp = Path(tempfile.mkdtemp(prefix="cdr-bench-lat-"))
    port = _free_port()
    summary = tmp / "companion.json"
    # The child holds its own copies of the log descriptors; the parent's close at the block's end.
    with open(tmp / "companion.out", "w") as out, open(tmp / "companion.log", "w") as err:
        comp = subprocess.Popen(
            companion_cmd(port, rate_hz, duration_s + 5.0, summary, ["--can", "none", "--arm"]),
            stdout=out,
            stderr=err,
            cwd=REPO,
        )
    echo = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    assert echo.stdout is not None
    echo_port = int(echo.stdout.readline())
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    comp_addr, echo_addr = ("127.0.0.1", port), ("127.0.0.1", echo_port)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    period = 1.0 / rate_hz
    pc = time.perf_counter_ns
    sent_att: list[int] = []
    lat: list[int] = []
    answered: set[int] = set()
    late = 0
    echo_sent: dict[int, int] = {}
    echo_lat: list[int] = []
    in_mission = False
    t_start = time.perf_counter()
    next_hb = next_att = t_start
    next_pos = t_start
    k = 0
    measuring_from = None
    half_done = True
    x = -2.0
    try:
        while True:
            now = time.perf_counter()
            if now - t_start > duration_s + 4.0 or comp.poll() is not None:
                break
            if now >= next_hb:
                hb = mav.heartbeat_encode(
                    mavlink.MAV_TYPE_QUADROTOR,
                    mavlink.MAV_AUTOPILOT_PX4,
                    base_mode_flags(vehicle.mode, vehicle.armed),
                    vehicle.mode.custom_mode,
                    mavlink.MAV_STATE_ACTIVE,
                )
                sock.sendto(hb.pack(mav), comp_addr)
                next_hb += 1.0
            if now >= next_att:
                t_ms = int((now - t_start) * 1000) + 1
                att = mav.attitude_encode(t_ms, 0.01, -0.05, 0.3, 0.0, 0.0, 0.0).pack(mav)
                if in_mission and measuring_from is not None:
                    sent_att.append(pc())
                sock.sendto(att, comp_addr)
                next_att += period
                half_done = False
                att_frame = att
            elif not half_done and now >= next_att - period / 2 and measuring_from is not None:
                half_done = True
                key = k
                k += 1
                echo_sent[key] = pc()
                sock.sendto(key.to_bytes(4, "little") + att_frame, echo_addr)
            if now >= next_pos:
                x += 0.02
                pos = mav.local_position_ned_encode(
                    int((now - t_start) * 1000) + 1, x, -8.0, 0.0, 1.0, 0.0, 0.0
                )
                sock.sendto(pos.pack(mav), comp_addr)
                next_pos += 0.02
            timeout = max(0.0, min(next_att, next_hb, next_pos) - time.perf_counter())
            if not half_done:
                timeout = min(timeout, max(0.0, next_att - period / 2 - time.perf_counter()))
            r, _, _ = select.select([sock], [], [], timeout)
            while r:
                try:
                    data, addr = sock.recvfrom(4096)
                except BlockingIOError:
                    break
                t_rx = pc()
                if addr == echo_addr:
                    key = int.from_bytes(data[:4], "little")
                    if key in echo_sent:
                        echo_lat.append(t_rx - echo_sent.pop(key))
                else:
                    for msg in parser.parse_buffer(data) or []:
                        mid = msg.get_msgId()
                        for answer in answer_setup(mav, msg, params, vehicle):
                            sock.sendto(answer.pack(mav), comp_addr)
                        if mid == mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
                            if any(abs(c) > 1e-9 and c != -1.0 for c in msg.controls[:4]) and not in_mission:
                                in_mission = True  # first non-idle setpoint: the mission runs
                            elif in_mission and measuring_from is None:
                                measuring_from = time.perf_counter()
                            elif in_mission and measuring_from is not None and sent_att:
                                idx = len(sent_att) - 1  # the newest ATTITUDE sent before this answer
                                if idx in answered:
                                    late += 1  # a second answer in one period: an older frame's, late
                                else:
                                    answered.add(idx)
                                    lat.append(t_rx - sent_att[idx])
                r, _, _ = select.select([sock], [], [], 0)
            if measuring_from is not None and time.perf_counter() - measuring_from >= duration_s:
                break
    finally:
        sock.sendto(b"quit", echo_addr)
        comp.terminate()
        try:
            comp.wait(10)
        except subprocess.TimeoutExpired:
            comp.kill()
        echo.wait(5)
        sock.close()
    comp_summary = json.loads(summary.read_text()) if summary.exists() else {}
    lat_us = [x / 1e3 for x in lat]
    echo_us = [x / 1e3 for x in echo_lat]
    period_us = period * 1e6
    misses = sum(1 for x in lat_us if x > period_us) + (len(sent_att) - len(answered))
    return {
        "rate_hz": rate_hz,
        "measured_s": duration_s,
        "frames_sent": len(sent_att),
        "answered_in_period": len(answered),
        "late_answers": late,
        "p50_us": percentile(lat_us, 50),
        "p99_us": percentile(lat_us, 99),
        "max_us": max(lat_us) if lat_us else None,
        "deadline_misses": misses,
        "deadline_miss_ratio": misses / max(len(sent_att), 1),
        "echo_p50_us": percentile(echo_us, 50),
        "echo_p99_us": percentile(echo_us, 99),
        "echo_max_us": max(echo_us) if echo_us else None,
        "echo_samples": len(echo_us),
        "companion_skipped_attitude": comp_summary.get("skipped_attitude"),
        "companion_deadline_misses": comp_summary.get("deadline_misses"),
        "companion_state": comp_summary.get("state"),
        "companion_stop": (comp_summary.get("stop") or {}).get("reason"),
        "logs": str(tmp),
    }


def run(quick: bool = False) -> list[Result]:
    d = measure(30.0 if quick else 60.0)
    flew = bool(d["answered_in_period"])
    why = "" if flew else f"; the companion did not fly: {d['companion_stop']}"
    worst = f"max {d['max_us']:.0f} us, " if d["max_us"] is not None else ""
    return [
        Result(
            "loop_latency_p50",
            d["p50_us"],
            "us",
            "<= 2 x peer",
            "bare UDP echo, same socket, same run",
            d["echo_p50_us"],
            note="ATTITUDE sent → rotor setpoint received, cdr-companion in MISSION" + why,
            details=d,
        ),
        Result(
            "loop_latency_p99",
            d["p99_us"],
            "us",
            "<= 3 x peer",
            "bare UDP echo p99, same socket, same run",
            d["echo_p99_us"],
            note=f"{worst}deadline misses {d['deadline_misses']} of {d['frames_sent']}" + why,
            details=d,
        ),
    ]


if __name__ == "__main__":
    print(json.dumps(measure(float(sys.argv[1]) if len(sys.argv) > 1 else 8.0), indent=1))
