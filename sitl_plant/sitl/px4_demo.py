"""``scripts/sitl-demo --px4``: the circle flown with companion ⇄ real PX4 SITL ⇄ the water plant.

Processes: PX4's own SITL build (``PX4_SITL_DIR``, instance 5 by default; model ``none_iris``,
``iris`` on 1.13), the water plant as its external simulator (``sitl_plant.px4sitl.simulator``:
HIL sensors out, PX4's motor outputs in, lockstep on HIL_SENSOR time, the emulated ODrives on
the simulator's Unix-socket CAN hub (``--can remote``: a python-can-remote server), and a relay
on PX4's onboard link so that the plant also waits for the companion's answer to each
ATTITUDE), and ``cdr-companion``.

Sequence (the demo on PX4's GCS link, UDP 18570 + i, sets PX4 up; the companion flies):

1. the airframe: our rotor geometry (CA_ROTOR*) on PX4's control allocation, and EKF2_GPS_DELAY
   for this simulator's GPS (``estimator_params``);
2. the pre-flight check of the profile (``companion.process.preflight``), ``apply`` on the
   disarmed vehicle, the check again (the run stops if it still fails);
3. the companion starts and streams its idle setpoints;
4. the companion itself (``--arm --lockstep``): its pre-arm check
   (``companion.process.preflight.prearm_check``), OFFBOARD first (PX4 ≥ 1.14 accepts it while
   disarmed), then ARM, retried while PX4 refuses (estimator settling); the demo only watches
   on the GCS link and keeps PX4's STATUSTEXTs for the report;
5. the mission; then the summary and judge of the stand-in demo, from the plant's truth log
   shifted to the companion's mission clock (PX4's clock is the plant's, so the shift is exact).

With ``actuator-legacy`` on 1.13 the demo runs steps 1–4 and reports what PX4's lockstep SITL
does with SET_ACTUATOR_CONTROL_TARGET (its log line), since it refuses the message.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from companion.control.position import circle_reference
from companion.process import preflight
from mavlink_bridge.autopilot import AutopilotLink
from mavlink_bridge.params import ParamClient, ParamError
from mavlink_bridge.profiles import SetpointProfile
from mavlink_bridge.px4_modes import OFFBOARD
from sitl_plant.px4sitl.runner import OPERATOR_RX_IDS, Px4Sitl, Px4SitlError, find_build, gcs_link
from sitl_plant.px4sitl.simulator import GeoOrigin, airframe_params, estimator_params
from sitl_plant.sitl.demo import (
    companion_stop_reason,
    interrupted_message,
    judge,
    read_csv,
    stop_signals,
    truth_summary,
)
from sitl_plant.sitl.plant_cli import CIRCLE_DISTURBANCE
from sitl_plant.sitl.procs import (
    CAN_TRANSPORTS,
    can_host_args,
    companion_can_bus,
    console_command,
    free_udp_port,
    read_tagged,
    terminate,
)
from vehicle.model import RobotParams

LOCKSTEP_REFUSAL = "not supported with lockstep enabled"
#: PX4 time the demo leaves PX4 disarmed after setting the airframe (two allocator polls), s.
ALLOCATOR_SETTLE_S = 2.5
STALL_S = 60.0
"""Wall time PX4's own clock may stand still before the demo gives up, s."""


def set_ekf_origin(
    link: AutopilotLink, origin: GeoOrigin, start: tuple[float, float, float]
) -> dict[str, Any]:
    """Put PX4's local origin on the plant's NED origin (SET_GPS_GLOBAL_ORIGIN), as the circle
    is defined about it; EKF2 otherwise takes the first GPS fix, the robot's start position.
    Returns PX4's LOCAL_POSITION_NED before and after (m)."""

    def local() -> tuple[float, float] | None:
        m = link.latest.get("LOCAL_POSITION_NED")
        return None if m is None else (round(m.x, 3), round(m.y, 3))

    link.wait_until(lambda: local() is not None, 30.0)
    before = local()
    deadline = time.monotonic() + 30.0
    ok = False
    while not ok and time.monotonic() < deadline:
        link.connection.send(
            link.connection.mav.set_gps_global_origin_encode(
                link.target.sysid,
                round(origin.lat_deg * 1e7),
                round(origin.lon_deg * 1e7),
                round(origin.alt_m * 1000.0),
            )
        )
        link.latest.pop("LOCAL_POSITION_NED", None)
        ok = link.wait_until(
            lambda: (p := local()) is not None and math.hypot(p[0] - start[0], p[1] - start[1]) < 0.5, 2.0
        )
    if not ok:
        raise RuntimeError(f"PX4 did not move its local origin to the plant's (local position {local()})")
    return {"local_before_m": before, "local_after_m": local()}


def wait_px4_time(link: AutopilotLink, seconds: float, timeout_s: float = 60.0) -> None:
    """Wait until PX4's clock (ATTITUDE.time_boot_ms on the GCS link) has advanced ``seconds``.

    PX4's control allocator takes changed CA_* parameters only while disarmed, at most once a
    second (``ControlAllocator::Run``: ``_parameter_update_sub.updated() && !_armed``); armed
    sooner it keeps the model's geometry."""

    def boot_ms() -> int | None:
        m = link.latest.get("ATTITUDE")
        return None if m is None else int(m.time_boot_ms)

    link.wait_until(lambda: boot_ms() is not None, timeout_s)
    t0 = boot_ms()
    if t0 is None or not link.wait_until(lambda: (boot_ms() or 0) >= t0 + seconds * 1e3, timeout_s):
        raise RuntimeError(f"PX4's clock did not advance {seconds:g} s after the airframe parameters")


def statustexts(msgs: list[Any]) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


class Px4Clock:
    """PX4's own time as the GCS link sees it (time_boot_ms of its samples), s, and how long
    (wall, s) it has not advanced: the demo's limits are on PX4's time, and the wall clock only
    tells a PX4 that has stopped."""

    def __init__(self, link: AutopilotLink) -> None:
        self._link = link
        self._last: float | None = None
        self._wall_at_last = time.monotonic()
        self.start: float | None = None

    def now(self) -> float | None:
        t = self._link.autopilot_time_s
        if t is not None and (self._last is None or t > self._last):
            self._last = t
            self._wall_at_last = time.monotonic()
            self.start = t if self.start is None else self.start
        return self._last

    def elapsed(self) -> float:
        """PX4 time since this clock first saw one, s (0 before)."""
        t = self.now()
        return 0.0 if t is None or self.start is None else t - self.start

    def stalled_s(self) -> float:
        self.now()
        return time.monotonic() - self._wall_at_last


#: How often (wall s) the demo's watchers read PX4's GCS link: what came meanwhile waits in
#: the socket (about 0.1 s of PX4's GCS streams is a few dozen datagrams, far below the
#: receive buffer), where waking for every datagram cost a wake-up each (hundreds a second).
WATCH_POLL_S = 0.1


def _watch(link: AutopilotLink, seconds: float) -> list[Any]:
    """Read the link every :data:`WATCH_POLL_S` for ``seconds`` of wall time; what it read."""
    got: list[Any] = []
    deadline = time.monotonic() + seconds
    while True:
        got += link.service()
        left = deadline - time.monotonic()
        if left <= 0:
            return got
        time.sleep(min(WATCH_POLL_S, left))


def watch_arming(
    link: AutopilotLink, companion: subprocess.Popen[bytes], timeout_s: float, stall_s: float = STALL_S
) -> dict[str, Any]:
    """Watch (on the GCS link) the companion enter OFFBOARD and arm PX4 by itself; PX4's
    STATUSTEXTs meanwhile (its refusals while the estimator settles) are kept for the report.
    Returns when PX4 is armed in OFFBOARD, the companion has exited, ``timeout_s`` of PX4's time
    passed, or PX4's time stood still for ``stall_s`` of wall time."""
    seen: list[str] = []
    clock = Px4Clock(link)
    while clock.elapsed() < timeout_s and clock.stalled_s() < stall_s and companion.poll() is None:
        for msg in link.service():
            if msg.get_type() == "STATUSTEXT" and msg.text not in seen:
                seen.append(msg.text)
        st = link.state
        if st is not None and st.armed and st.mode == OFFBOARD:
            break
        time.sleep(WATCH_POLL_S)
    st = link.state
    return {
        "offboard": bool(st and st.mode == OFFBOARD),
        "armed": bool(st and st.armed),
        "mode": str(st.mode) if st else None,
        "px4_messages": seen[-8:],
    }


def watch_flight(
    link: AutopilotLink,
    companion: subprocess.Popen[bytes],
    companion_log: Path,
    budget_s: float,
    stall_s: float = STALL_S,
) -> str | None:
    """Wait for the companion to finish its mission. Returns why it was stopped early, if it was:
    PX4 disarmed (10 s of PX4's time), or the companion left its mission (it then waits for an
    operator's re-entry that this demo does not make), or ``budget_s`` of PX4's time passed, or
    PX4's time stood still for ``stall_s`` of wall time (a slow machine only slows it down)."""
    clock = Px4Clock(link)
    disarmed_since: float | None = None
    while companion.poll() is None:
        if clock.elapsed() > budget_s:
            companion.terminate()
            return f"the companion did not finish within {budget_s:.0f} s of PX4's time"
        if clock.stalled_s() > stall_s:
            companion.terminate()
            return f"PX4's time stood still for {stall_s:.0f} s"
        _watch(link, 1.0)
        text = companion_log.read_text(errors="replace") if companion_log.exists() else ""
        tail = text.split("-> mission", 1)[1] if "-> mission" in text else ""
        for needle in ("mission -> link-lost", "mission -> streaming"):
            if needle in tail:
                line = next(ln for ln in tail.splitlines() if needle in ln)
                companion.terminate()
                return "companion left its mission: " + line.split("INFO ", 1)[-1]
        t = clock.now()
        if link.state is not None and not link.state.armed and t is not None:
            disarmed_since = t if disarmed_since is None else disarmed_since
            if t - disarmed_since > 10.0:
                companion.terminate()
                return "PX4 disarmed during the mission"
        else:
            disarmed_since = None
    return None


def mission_t0(flight_csv: Path) -> float | None:
    """PX4 time (s) at which the companion's mission clock read 0, from its flight log."""
    import csv

    with open(flight_csv) as f:
        for row in csv.DictReader(f):
            if row.get("state") == "mission":
                return float(row["autopilot_time_s"]) - float(row["t_s"])
    return None


#: the companion summary's counts of its own trouble that the PX4 demo's summary carries
COMPANION_COUNTERS = (
    "skipped_attitude",
    "stale_events",
    "drive_faults",
    "setpoints_not_sent",
    "guard_rejects",
)


#: the flight log's columns the PX4 demo's summary reads (``read_csv`` of flight.csv, once)
FLIGHT_LOG_COLUMNS = ("autopilot_time_s", "roll", "pitch", "yaw", "r")


def attitude_gaps_ms(flight: np.ndarray, t_from: float, t_to: float) -> dict[int, int]:
    """Gaps between the ATTITUDEs the companion's cycles ran on over PX4 time [t_from, t_to)
    (``flight``: its flight log, ``read_csv`` with at least ``autopilot_time_s``, the ATTITUDE's
    time_boot_ms in s), ms rounded → count: the control period the mission got."""
    t = flight["autopilot_time_s"]
    t = t[(t >= t_from - 1e-9) & (t < t_to - 1e-9)]
    gaps, counts = np.unique(np.round(np.diff(t) * 1000.0).astype(int), return_counts=True)
    return dict(zip(gaps.tolist(), counts.tolist(), strict=True))


def shift_truth(
    truth: np.ndarray, t0: float, out_csv: Path, duration_s: float, spinup_s: float = 0.0
) -> None:
    """Write the truth log of the mission on the mission clock (``truth``: the simulator's log,
    ``read_csv`` of truth_px4.csv; t_s = PX4 time − t0, −spinup_s ≤ t_s < duration: the
    companion's spin-up before the mission, then the mission).

    After the mission the companion holds and stops; what PX4 then does with the last
    outputs is not the mission's tracking (the summary reports it apart)."""
    names = list(truth.dtype.names or ())
    t = truth["px4_time_s"] - t0
    keep = (t >= -spinup_s - 1e-9) & (t < duration_s - 1e-9)
    rows = np.column_stack([t[keep], *(truth[n][keep] for n in names[1:])]).tolist()
    with open(out_csv, "w") as f:
        f.write(",".join(["t_s", *names[1:]]) + "\n")
        f.writelines(",".join(map(repr, row)) + "\n" for row in rows)


def after_mission(truth: np.ndarray, t_end: float) -> dict[str, Any]:
    """What the plant did after the mission ended (PX4 time ≥ t_end; ``truth`` as in
    ``shift_truth``): duration, max |roll|, mean PX4 outputs 1–4 and whether PX4 was still
    armed at the end."""
    late = truth[truth["px4_time_s"] >= t_end]
    if late.size == 0:
        return {"duration_s": 0.0}
    return {
        "duration_s": float(late["px4_time_s"][-1] - t_end),
        "max_abs_roll_rad": float(np.max(np.abs(late["roll"]))),
        "mean_outputs": [round(float(np.mean(late[k])), 3) for k in ("u1", "u2", "u3", "u4")],
        "armed_at_end": bool(late["armed"][-1]),
    }


def estimate_error(flight: np.ndarray, truth: np.ndarray, t_from: float, t_to: float) -> dict[str, float]:
    """How far PX4's attitude estimate (``flight``: the companion's flight log, ``read_csv`` with
    ``FLIGHT_LOG_COLUMNS``) was from the plant's truth (``truth`` as in ``shift_truth``) over PX4
    time [t_from, t_to): largest |roll|, |pitch| and |yaw| difference (rad; yaw wrapped to ±π: an
    estimator's heading reset shows as a step) and |r| difference (rad/s: PX4's filtered rate
    against the true one at the same stamp), the truth interpolated to each sample's PX4 time."""
    fl = flight[(flight["autopilot_time_s"] >= t_from - 1e-9) & (flight["autopilot_time_s"] < t_to - 1e-9)]
    if fl.size == 0:
        return {}
    t, t_truth = fl["autopilot_time_s"], truth["px4_time_s"]
    out = {}
    for k in ("roll", "pitch"):
        out[f"max_{k}_estimate_error_rad"] = float(np.max(np.abs(fl[k] - np.interp(t, t_truth, truth[k]))))
    yaw = np.interp(t, t_truth, np.unwrap(truth["yaw"]))
    out["max_yaw_estimate_error_rad"] = float(np.max(np.abs(np.angle(np.exp(1j * (fl["yaw"] - yaw))))))
    out["max_yaw_rate_estimate_error_rad_s"] = float(
        np.max(np.abs(fl["r"] - np.interp(t, t_truth, truth["r"])))
    )
    return out


def run_px4_demo(args: argparse.Namespace) -> dict[str, Any]:
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    build = find_build(args.px4_version)
    profile = SetpointProfile(args.profile)
    instance = args.px4_instance
    legacy = profile is SetpointProfile.ACTUATOR_LEGACY
    companion_port = free_udp_port()
    start = (-2.0, -8.0, circle_reference(0.0).yaw_rad)
    sim_cmd = [
        sys.executable,
        "-m",
        "sitl_plant.px4sitl.simulator",
        "--instance",
        str(instance),
        "--relay-to",
        str(companion_port),
        *can_host_args(args.can, "cdr-px4-demo"),
        "--start=" + ",".join(repr(v) for v in start),
        "--seed",
        str(args.seed),
        "--sensor-hz",
        str(args.sensor_hz),
        "--truth-log",
        str(out / "truth_px4.csv"),
        "--summary-json",
        str(out / "sim_summary.json"),
    ]
    if profile is SetpointProfile.ACTUATOR_SET:
        sim_cmd.append("--signed-outputs")
    for d in CIRCLE_DISTURBANCE:
        sim_cmd += ["--disturbance", f"{d.channel}:{d.mean},{d.variance}"]
    result: dict[str, Any] = {"px4_version": build.version, "profile": profile.value, "instance": instance}
    t_start = time.monotonic()
    sim_out = open(out / "sim.out", "w")  # noqa: SIM115 - closed in finally
    sim_log = open(out / "sim.log", "w")  # noqa: SIM115
    # its own process group, as PX4's: a Ctrl-C at the terminal reaches this process and the
    # companion, whose safe stop needs PX4's clock (the simulator's steps) to be answered
    sim = subprocess.Popen(sim_cmd, stdout=sim_out, stderr=sim_log, process_group=0)
    companion = None
    px4 = Px4Sitl(
        build,
        out / "px4",
        model="iris" if build.version_tuple < (1, 14, 0) else "none_iris",
        instance=instance,
    )
    try:
        ready = None
        deadline = time.monotonic() + 30.0
        while ready is None and time.monotonic() < deadline and sim.poll() is None:
            time.sleep(0.05)
            ready = read_tagged(out / "sim.out", "READY")
        if ready is None:
            raise RuntimeError(f"the simulator did not start; see {out / 'sim.log'}")
        px4.start()
        # PX4's other GCS streams are skipped unread. PX4 runs on the simulator's clock: the
        # operator's parameter reads and waits run on PX4's (a loaded machine slows it), and a
        # name PX4 lacks costs its 1.5 s of PX4's time, not of the wall clock.
        gcs = gcs_link(px4, OPERATOR_RX_IDS, on_autopilot_time=True)
        if not gcs.wait_heartbeat(60.0):
            raise RuntimeError(f"no HEARTBEAT from PX4 on UDP {px4.ports.gcs_px4}; see {px4.log_path}")
        client = ParamClient(gcs)
        airframe = airframe_params(RobotParams(), profile is SetpointProfile.ACTUATOR_SET)
        for name, value in {**airframe, **estimator_params()}.items():
            try:
                client.set(name, value)
            except ParamError as e:
                raise RuntimeError(f"airframe: {e}") from None
        for name, value in args.px4_param:
            try:
                client.set(name, value)
            except ParamError as e:
                raise RuntimeError(f"--px4-param: {e}") from None
        wait_px4_time(gcs, ALLOCATOR_SETTLE_S)
        result["px4_params_set"] = dict(args.px4_param)
        result["companion_set"] = list(args.companion_set)
        result["sensor_hz"] = args.sensor_hz
        result["ekf_origin"] = set_ekf_origin(gcs, GeoOrigin(), start)
        settings = preflight.PreflightSettings()
        # one client: a name this PX4 lacks (MAV_1_CONFIG on SITL) is asked for once, not thrice
        result["preflight_before"] = preflight.check(gcs, profile, settings, client)
        result["preflight_apply"] = preflight.apply(gcs, profile, settings, client)
        result["preflight_after"] = preflight.check(gcs, profile, settings, client)
        if result["preflight_after"] and not legacy:
            raise RuntimeError("pre-flight check still fails: " + "; ".join(result["preflight_after"]))
        companion_cmd = [
            *console_command("cdr-companion"),
            "--mavlink",
            f"udpin://127.0.0.1:{companion_port}",
            "--can",
            companion_can_bus(ready),
            "--mission",
            "circle",
            "--duration",
            str(args.duration),
            "--log",
            str(out / "flight.csv"),
            "--profile",
            profile.value,
            "--summary-json",
            str(out / "companion_summary.json"),
            "--set",
            f"mavlink.autopilot_sysid={px4.ports.mav_sys_id}",
            # PX4's clock is the plant's: the companion's staleness timeouts run on it.
            "--lockstep",
            # OFFBOARD first, then ARM, retried while PX4 refuses, after its pre-arm check
            # (companion.process.preflight.prearm_check) has passed.
            "--arm",
        ]
        if legacy:
            companion_cmd += ["--set", "run.arm_timeout_s=15.0"]
        for kv in args.companion_set:
            companion_cmd += ["--set", kv]
        companion = subprocess.Popen(
            companion_cmd,
            stdout=open(out / "companion.out", "w"),  # noqa: SIM115
            stderr=open(out / "companion.log", "w"),  # noqa: SIM115
        )
        if legacy:
            result["operator"] = watch_arming(gcs, companion, timeout_s=60.0)
            lines = [ln for ln in px4.log_text().splitlines() if LOCKSTEP_REFUSAL in ln]
            result["px4_log_lockstep_refusal"] = lines[:3]
            result["flown"] = False
            return result
        result["operator"] = watch_arming(gcs, companion, timeout_s=180.0)
        result["stopped_early"] = watch_flight(gcs, companion, out / "companion.log", args.duration + 60.0)
        gcs.close()
    finally:
        if companion is not None:
            result["companion_exit"] = terminate(companion)
        result["sim_exit"] = terminate(sim)
        px4.stop()
        sim_out.close()
        sim_log.close()
    result["flown"] = True
    result["px4_log"] = [
        ln.strip() for ln in px4.log_text().splitlines() if "[commander]" in ln or "[failsafe]" in ln
    ][-12:]
    comp_path = out / "companion_summary.json"
    comp = json.loads(comp_path.read_text()) if comp_path.exists() else {}
    t0 = mission_t0(out / "flight.csv")
    if t0 is None:
        why = companion_stop_reason(comp_path)
        raise RuntimeError(f"the companion never entered its mission ({why}); see {out / 'companion.log'}")
    spin0 = comp.get("spinup_start_autopilot_s")
    spinup = max(t0 - float(spin0), 0.0) if spin0 is not None else 0.0
    truth = read_csv(out / "truth_px4.csv")
    shift_truth(truth, t0, out / "truth.csv", args.duration, spinup)
    summary = truth_summary(out / "truth.csv", "circle", mission_start_s=0.0, spinup_start_s=-spinup)
    summary["after_mission"] = after_mission(truth, t0 + args.duration)
    flight = read_csv(out / "flight.csv", FLIGHT_LOG_COLUMNS)
    summary.update(estimate_error(flight, truth, t0 - spinup, t0 + args.duration))
    simsum = json.loads((out / "sim_summary.json").read_text())
    cycles = max(comp.get("mission_cycles", 0), 1)
    summary.update(
        deadline_miss_ratio=comp.get("deadline_misses", 0) / cycles,
        real_time_factor=simsum["px4_time_s"] / simsum["wall_time_s"] if simsum.get("wall_time_s") else None,
        simulator_cpu_s=simsum.get("cpu_s"),
        mavlink_frames_dropped=int(
            sum(
                comp.get("mavlink", {}).get(k, 0)
                for k in ("seq_dropped", "bad_crc", "bad_frame", "truncated")
            )
        ),
        can_frames_dropped=int(sum(v for k, v in simsum.get("can", {}).items() if k.startswith("rejected"))),
        lockstep=True,
        link="udp",
        wall_time_s=time.monotonic() - t_start,
        companion_state=comp.get("state"),
        companion_stop=comp.get("stop"),
        mission_cycles=comp.get("mission_cycles"),
        # what the companion counted of its own trouble (a failed limit's report shows them)
        companion_counters={k: comp.get(k) for k in COMPANION_COUNTERS},
        simulator=simsum.get("counters"),
        # the lockstep's timeouts on the mission clock (s): where it was lost, if it was
        simulator_events=[(round(t - t0, 3), what) for t, what in simsum.get("events", [])],
        relay=simsum.get("relay"),
        attitude_gaps_in_mission_ms=attitude_gaps_ms(flight, t0, t0 + args.duration),
        **result,
    )
    return summary


def _param(text: str) -> tuple[str, int | float]:
    name, sep, value = text.partition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name, int(value) if value.lstrip("-").isdigit() else float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=VALUE (a number)") from None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="sitl-demo --px4", description=__doc__.split("\n\n")[0])
    ap.add_argument("--px4", action="store_true", help="(this demo)")
    ap.add_argument("--px4-version", default="v1.15.2")
    ap.add_argument("--px4-instance", type=int, default=5, help="PX4 SITL instance (ports + i)")
    ap.add_argument("--profile", default="actuator-set", choices=[p.value for p in SetpointProfile])
    ap.add_argument("--duration", type=float, default=60.0, help="mission length, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--px4-param",
        type=_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a PX4 parameter before the pre-flight check (experiments; repeatable)",
    )
    ap.add_argument(
        "--sensor-hz",
        type=float,
        default=500.0,
        help="the simulator's HIL_SENSOR rate = PX4's lockstep clock step, Hz (at 250 Hz PX4 "
        "delivers ATTITUDE at 210-234 Hz for a 250 Hz request)",
    )
    ap.add_argument(
        "--companion-set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="a setting passed to cdr-companion --set (experiments; repeatable)",
    )
    ap.add_argument(
        "--can",
        choices=CAN_TRANSPORTS,
        default="hub",
        help="cross-process CAN: the simulator's Unix-socket hub (default) or python-can-remote",
    )
    ap.add_argument("--out", default="out/sitl-demo-px4")
    ap.add_argument("--summary-json", type=Path)
    a = ap.parse_args(argv)
    try:
        with stop_signals():
            summary = run_px4_demo(a)
    except KeyboardInterrupt as e:  # Ctrl-C (130) or SIGTERM (143)
        why = interrupted_message(Path(a.out) / "companion_summary.json")
        print(f"sitl-demo --px4: {why}", file=sys.stderr)
        return getattr(e, "exit_code", 130)
    except (RuntimeError, OSError, Px4SitlError) as e:
        print(f"sitl-demo --px4: {e}", file=sys.stderr)
        return 1
    if a.summary_json:
        a.summary_json.parent.mkdir(parents=True, exist_ok=True)
        a.summary_json.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    print(
        f"SITL demo with PX4 {summary['px4_version']} ({summary['profile']}, instance {summary['instance']})"
    )
    if not summary.get("flown"):
        refusal = summary.get("px4_log_lockstep_refusal") or []
        if refusal:
            print(f"  PX4 refused SET_ACTUATOR_CONTROL_TARGET: {refusal[0].strip()}")
            print(
                "  actuator-legacy cannot fly on PX4's lockstep SITL (mavlink_receiver.cpp); it needs "
                "a flight controller with PX4 <= 1.13 or a 1.13 SITL built without lockstep "
                "(docs/px4.md)"
            )
        elif summary.get("profile") == "actuator-legacy":
            print("  PX4's log has no refusal of SET_ACTUATOR_CONTROL_TARGET; not flown")
        for k in (
            "preflight_before",
            "preflight_apply",
            "preflight_after",
            "operator",
            "px4_log_lockstep_refusal",
        ):
            print(f"  {k}: {summary.get(k)}")
        return 3
    keys = (
        "max_position_error_after_20s_m",
        "roll_limit_kept",
        "pitch_limit_kept",
        "yaw_rate_limit_kept",
        "deadline_miss_ratio",
        "real_time_factor",
        "mavlink_frames_dropped",
        "can_frames_dropped",
        "duration_s",
    )
    for k in keys:
        v = summary.get(k)
        print(f"  {k:32s} {v:.4g}" if isinstance(v, float) else f"  {k:32s} {v}")
    print(
        f"  preflight before apply: {len(summary['preflight_before'])} failed; "
        f"after: {summary['preflight_after']}"
    )
    print(f"  operator: {summary.get('operator')}")
    print(f"  after the mission: {summary.get('after_mission')}")
    if summary.get("stopped_early"):
        print(f"  stopped early: {summary['stopped_early']}; PX4's log:")
        for ln in summary.get("px4_log", []):
            print(f"    {ln}")
    print(f"  (lockstep, profile {summary['profile']}, wall {summary['wall_time_s']:.1f} s, logs in {a.out})")
    failed = judge(summary)
    err = summary.get("max_position_error_after_20s_m")
    if err is None or not math.isfinite(err):
        failed.insert(0, "no position error after 20 s (the mission was shorter)")
    if summary.get("stopped_early"):
        failed.insert(0, f"stopped early: {summary['stopped_early']}")
    print("sitl-demo: PASS" if not failed else "sitl-demo: FAIL (" + "; ".join(failed) + ")")
    return 0 if not failed else 3


if __name__ == "__main__":
    sys.exit(main())
