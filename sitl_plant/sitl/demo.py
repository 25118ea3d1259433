"""``scripts/sitl-demo``: the whole SITL as an operator runs it, and its checks.

Starts ``cdr-plant`` (UDP MAVLink, remote CAN server, lockstep unless ``--realtime``) and
``cdr-companion`` as two processes, arms and enters OFFBOARD through MAVSDK on the GCS link,
lets the companion fly its mission (the circle, 60 s), stops both processes cleanly and
prints a summary judged from the plant's truth log (not from the companion's view):

    max_position_error_after_20s_m, roll_limit_kept, pitch_limit_kept, yaw_rate_limit_kept,
    deadline_miss_ratio, real_time_factor, mavlink_frames_dropped, can_frames_dropped, duration_s

``--serial`` carries MAVLink over the plant's virtual serial port (a pty) instead of UDP.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib.recfunctions import unstructured_to_structured

from companion.control.position import circle_reference
from sitl_plant.sitl.procs import (
    CAN_TRANSPORTS,
    can_host_args,
    companion_can_bus,
    console_command,
    free_udp_port,
    physics_time,
    read_tagged,
    terminate,
)
from vehicle.limits import PITCH_LIMITS_RAD, ROLL_LIMITS_RAD, YAW_RATE_LIMIT_RAD_S
from vehicle.version import add_version_argument

POSITION_ERROR_LIMIT_M = 0.1


def read_csv(path: Path, names: Sequence[str] | None = None) -> np.ndarray:
    """A log written as a header row and rows of numbers (the truth log, the flight log) as a
    structured array of float64 columns, ``names`` (default: all; a text column such as the
    flight log's ``state`` must be left out). numpy's C reader (``np.loadtxt``): a 60 s PX4
    truth log in ~0.4 s against ~1.8 s for ``np.genfromtxt``. The columns read must be
    complete (an empty field is refused with the file's name, not read as NaN)."""
    with open(path) as f:
        header = f.readline().strip().split(",")
    cols = list(header) if names is None else list(names)
    missing = [c for c in cols if c not in header]
    if missing:
        raise RuntimeError(f"{path}: no column {', '.join(missing)}")
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "loadtxt: input contained no data")
            data = np.loadtxt(
                path, delimiter=",", skiprows=1, ndmin=2, usecols=[header.index(c) for c in cols]
            )
    except ValueError as e:
        raise RuntimeError(f"{path}: {e}") from None
    return unstructured_to_structured(data, np.dtype([(c, np.float64) for c in cols]))


def mission_span_s(d: np.ndarray) -> tuple[float, float] | None:
    """Physics times of the first and the last truth-log rows armed and in OFFBOARD (the
    mission's start and end), s; None if there is none."""
    t = np.atleast_1d(d["t_s"])
    if "armed" not in (d.dtype.names or ()) or "offboard" not in (d.dtype.names or ()):
        return float(t[0]), float(t[-1])  # a log without the mode columns: all of it
    on = (np.atleast_1d(d["armed"]) > 0) & (np.atleast_1d(d["offboard"]) > 0)
    if not on.any():
        return None
    idx = np.flatnonzero(on)
    return float(t[idx[0]]), float(t[idx[-1]])


def truth_summary(
    truth_csv: Path,
    mission: str = "circle",
    after_s: float = 20.0,
    mission_start_s: float | None = None,
    spinup_start_s: float | None = None,
) -> dict[str, Any]:
    """Judge a run from the plant's truth log over the mission, from its start to the last armed
    OFFBOARD row: tracking error (``after_s`` s into the mission on) and limits (rad, rad/s, m).
    The start is ``mission_start_s`` (truth-log time, s: the instant the companion's mission time
    counts from) when given, else the first armed OFFBOARD row; the limits are judged from
    ``spinup_start_s`` (the companion's spin-up before it) when given. In lockstep the physics
    starts at the first armed OFFBOARD row; in real time the log also holds the time on the
    water before it, and either holds the robot in HOLD after the mission until the processes
    stop: neither is judged."""
    d = read_csv(truth_csv)
    if d.size == 0:
        raise RuntimeError(f"{truth_csv}: empty truth log")
    d = np.atleast_1d(d)
    span = mission_span_s(d)
    if span is None:
        raise RuntimeError(f"{truth_csv}: the robot was never armed in OFFBOARD (no mission to judge)")
    t0, t1 = span
    if mission_start_s is not None:
        if not t0 - 1e-6 <= mission_start_s <= t1:
            raise RuntimeError(
                f"{truth_csv}: the mission's start {mission_start_s:.3f} s is outside the armed "
                f"OFFBOARD rows ({t0:.3f}-{t1:.3f} s)"
            )
        t0 = mission_start_s
    t_lim = t0 if spinup_start_s is None else max(min(spinup_start_s, t0), span[0])
    lim = d[(d["t_s"] >= t_lim - 1e-6) & (d["t_s"] <= t1)]
    d = d[(d["t_s"] >= t0 - 1e-6) & (d["t_s"] <= t1)]
    t0 = float(d["t_s"][0])  # the row the mission starts at (its start, to rounding)
    t = d["t_s"] - t0
    out: dict[str, Any] = {
        "mission_start_s": t0,
        "spinup_s": t0 - t_lim,
        "roll_limit_kept": bool(
            np.all((lim["roll"] >= ROLL_LIMITS_RAD[0]) & (lim["roll"] <= ROLL_LIMITS_RAD[1]))
        ),
        "pitch_limit_kept": bool(
            np.all((lim["pitch"] >= PITCH_LIMITS_RAD[0]) & (lim["pitch"] <= PITCH_LIMITS_RAD[1]))
        ),
        "yaw_rate_limit_kept": bool(np.all(np.abs(lim["r"]) <= YAW_RATE_LIMIT_RAD_S)),
        "max_abs_roll_rad": float(np.max(np.abs(lim["roll"]))),
        "min_pitch_rad": float(np.min(lim["pitch"])),
        "max_abs_yaw_rate_rad_s": float(np.max(np.abs(lim["r"]))),
        # when the peaks came, on the mission clock (s; negative: in the spin-up)
        "max_abs_roll_at_s": float(lim["t_s"][np.argmax(np.abs(lim["roll"]))] - t0),
        "max_abs_yaw_rate_at_s": float(lim["t_s"][np.argmax(np.abs(lim["r"]))] - t0),
        # rows are whole physics steps apart: to the µs, free of the float sum's last digit
        "duration_s": round(float(t[-1] + (t[1] - t[0] if t.size > 1 else 0.0)), 6),
    }
    if mission == "circle":
        ref = np.array([[circle_reference(x).x_m, circle_reference(x).y_m] for x in t])
        err = np.hypot(d["x"] - ref[:, 0], d["y"] - ref[:, 1])
        late = t >= after_s
        out["max_position_error_after_20s_m"] = float(np.max(err[late])) if late.any() else None
        out["final_position_error_m"] = float(err[-1])
    return out


def mission_start_in_truth(
    plant_summary: dict[str, Any], companion_summary: dict[str, Any], key: str = "mission_start_autopilot_s"
) -> float | None:
    """The companion's mission start (the autopilot's time its mission's time counts from;
    ``key="spinup_start_autopilot_s"``: of the spin-up before it) on the truth log's clock
    (physics time = the stand-in's time − the plant's epoch), s; None when the companion never
    started one."""
    t_ap = companion_summary.get(key)
    if t_ap is None:
        return None
    return float(t_ap) - float(plant_summary.get("epoch_s") or 0.0)


def judge(summary: dict[str, Any]) -> list[str]:
    """What failed, one phrase each (empty: PASS)."""
    failed = []
    err = summary.get("max_position_error_after_20s_m")
    if err is not None and not err < POSITION_ERROR_LIMIT_M:
        failed.append(f"position error {err:.3g} m >= {POSITION_ERROR_LIMIT_M} m")
    for key, what in (
        ("roll_limit_kept", "roll limit crossed"),
        ("pitch_limit_kept", "pitch limit crossed"),
        (
            "yaw_rate_limit_kept",
            f"yaw rate {summary.get('max_abs_yaw_rate_rad_s', float('nan')):.3f} rad/s "
            f"over {YAW_RATE_LIMIT_RAD_S} rad/s",
        ),
    ):
        if not summary.get(key):
            failed.append(what)
    return failed


class _stdout_to:
    """Redirect file descriptors 1 and 2 (a native library's console log) to a file for a block."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        self._saved = {fd: os.dup(fd) for fd in (1, 2)}
        self._file = open(self.path, "ab")
        for fd in (1, 2):
            os.dup2(self._file.fileno(), fd)

    def __exit__(self, *exc: object) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, saved in self._saved.items():
            os.dup2(saved, fd)
            os.close(saved)
        self._file.close()


class DemoError(RuntimeError):
    """The demo could not run to a judgement; the message says what happened and where the logs are."""


def _wait_ready(plant: subprocess.Popen[bytes], out: Path, wall_limit_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + wall_limit_s
    while time.monotonic() < deadline:
        ready = read_tagged(out / "plant.out", "READY")
        if ready is not None:
            return ready
        if plant.poll() is not None:
            raise DemoError(
                f"cdr-plant exited with {plant.returncode} before it was ready; see {out / 'plant.log'}"
            )
        time.sleep(0.05)
    raise DemoError(f"cdr-plant was not ready within {wall_limit_s:g} s; see {out / 'plant.log'}")


class Terminated(KeyboardInterrupt):
    """SIGTERM during a demo: stops it as Ctrl-C does (its processes stopped in order), with
    exit code 143."""

    exit_code = 128 + signal.SIGTERM


def _raise_terminated(_signum: int, _frame: object) -> None:
    raise Terminated


@contextlib.contextmanager
def stop_signals() -> Iterator[None]:
    """While a demo runs: Ctrl-C raises KeyboardInterrupt, also when the process was started
    with SIGINT ignored (a background job of a script inherits the ignore), and SIGTERM raises
    :class:`Terminated`, so the demo stops its processes in order on the way out. The handlers
    before are restored after."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        for signum, handler in old.items():
            signal.signal(signum, handler)


def interrupted_message(summary_json: Path) -> str:
    """The one line a demo prints when Ctrl-C or SIGTERM stopped it: how the companion stopped."""
    try:
        stop = json.loads(summary_json.read_text()).get("stop") or {}
    except (OSError, ValueError):
        return "interrupted before the companion wrote its summary"
    how = "; ".join(str(stop[k]) for k in ("wheels", "autopilot") if stop.get(k))
    return f"interrupted; the companion stopped: {how or 'no stop record'}"


def companion_stop_reason(summary_json: Path) -> str:
    """Why the companion stopped, from its summary (its stop reason and its failures)."""
    try:
        summary = json.loads(summary_json.read_text())
    except (OSError, ValueError):
        return "it wrote no summary"
    stop = summary.get("stop") or {}
    reasons = [stop.get("reason") or "no stop reason"]
    reasons += [f for f in summary.get("failures", []) if f not in reasons]
    return "; ".join(map(str, reasons))


#: The dead-process limit before the physics starts, in units of the stall limit.
SETUP_STALL_FACTOR = 5.0


def wait_for_log_line(path: Path, text: str, proc: subprocess.Popen[Any], limit_s: float, what: str) -> None:
    """Wait until ``text`` is in the log ``path`` of ``proc``; DemoError if ``proc`` exits
    first or after ``limit_s`` wall seconds (a dead-process guard, not a behaviour timer)."""
    t0 = time.monotonic()
    while text not in (path.read_text(errors="replace") if path.exists() else ""):
        if proc.poll() is not None:
            raise DemoError(f"{what}: it exited (code {proc.returncode}); see {path}")
        if time.monotonic() - t0 > limit_s:
            raise DemoError(f"{what}: not within {limit_s:g} s of wall time; see {path}")
        time.sleep(0.1)


def wait_with_progress(
    proc: subprocess.Popen[bytes],
    progress: Callable[[], float],
    stall_s: float,
    what: str,
    peer: subprocess.Popen[bytes] | None = None,
) -> None:
    """Wait for ``proc`` to exit while ``progress()`` (sim time, s) keeps advancing; raise
    DemoError when it has not advanced for ``stall_s`` wall seconds, or when ``peer`` (the
    process ``proc`` needs) has exited first. Before the physics starts (``progress()`` < 0:
    the companion still setting up or arming, each bounded by its own timeouts on the
    autopilot's clock) the limit is ``SETUP_STALL_FACTOR`` × ``stall_s``: a loaded machine
    starts Python processes slowly."""
    last, last_change = progress(), time.monotonic()
    while proc.poll() is None:
        time.sleep(0.1)
        if peer is not None and peer.poll() is not None and proc.poll() is None:
            raise DemoError(
                f"{what}: its peer exited (code {peer.returncode}) at {max(progress(), 0.0):.2f} s"
            )
        now_progress = progress()
        if now_progress > last:
            last, last_change = now_progress, time.monotonic()
        elif time.monotonic() - last_change > stall_s * (SETUP_STALL_FACTOR if last < 0 else 1.0):
            raise DemoError(
                f"{what}: simulated time stopped at {max(last, 0.0):.2f} s for {stall_s:g} s of wall time"
            )


def plot_flight(flight: Path, out_dir: Path) -> list[Path]:
    """Draw the companion's flight log with cdr-plot; the figure paths."""
    r = subprocess.run(
        [*console_command("cdr-plot"), str(flight), "--out", str(out_dir)], capture_output=True, text=True
    )
    if r.returncode != 0:
        raise DemoError(f"cdr-plot failed on {flight}: {r.stderr.strip().splitlines()[-1:] or r.returncode}")
    return [Path(line) for line in r.stdout.splitlines() if line.strip()]


#: Lockstep, for a companion whose behaviour timers run on the wall clock only: wide enough
#: that a loaded machine's stall (the plant is the clock) is not taken for a lost link, a
#: lost drive, or a due resend (which the plant could not tell from the cycle's command).
WALL_CLOCK_COMPANION_LOCKSTEP = (
    "control.attitude_timeout_s=5.0",
    "can.lost_timeout_s=5.0",
    "can.resend_period_s=5.0",
)


def lockstep_companion_settings() -> list[str]:
    """``--set`` overrides for the companion in lockstep: its staleness timers on the
    autopilot's clock (``control.clock=autopilot``) when this cdr-companion has that
    setting, else :data:`WALL_CLOCK_COMPANION_LOCKSTEP`."""
    r = subprocess.run([*console_command("cdr-companion"), "--print-config"], capture_output=True, text=True)
    has_clock = r.returncode == 0 and re.search(r"""["'\s]clock["'\s]*[=:]""", r.stdout) is not None
    return ["control.clock=autopilot"] if has_clock else list(WALL_CLOCK_COMPANION_LOCKSTEP)


def preflight_apply(link: str, profile: str, out: Path) -> None:
    """``cdr-companion preflight --apply`` on the emulated PX4, as an operator sets up a vehicle
    before its first flight (the companion's own pre-arm check refuses PX4's defaults)."""
    cmd = [*console_command("cdr-companion"), "preflight", "--apply", "--mavlink", link, "--profile", profile]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60.0)
    (out / "preflight.log").write_text(r.stdout + r.stderr)
    if r.returncode != 0:
        raise DemoError(f"preflight --apply failed (exit {r.returncode}); see {out / 'preflight.log'}")


def _cpu_per_period_us(cpu_s: float | None, periods: float) -> float | None:
    """CPU time per control period, µs (None without a figure)."""
    return None if cpu_s is None or periods <= 0 else cpu_s / periods * 1e6


def run_demo(args: argparse.Namespace) -> dict[str, Any]:
    """Run plant + companion (+ MAVSDK operator), stop both, judge from the truth log."""
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    truth = out / "truth.csv"
    flight = out / "flight.csv"
    companion_json = out / "companion_summary.json"
    plant_json = out / "plant_summary.json"
    for old in (truth, flight, companion_json, plant_json, out / "plant.out"):
        old.unlink(missing_ok=True)
    stall_s = float(getattr(args, "stall_timeout", 60.0) or 60.0)
    transport = getattr(args, "can", "hub")
    hub = transport != "remote"
    companion_port, gcs_port = free_udp_port(), free_udp_port()
    plant_cmd = [
        *console_command("cdr-plant"),
        *can_host_args(transport, "cdr-demo"),
        "--mavlink-udp",
        f"0:{companion_port}",
        "--gcs-udp",
        f"0:{gcs_port}",
        "--truth-log",
        str(truth),
        "--seed",
        str(args.seed),
        "--summary-json",
        str(plant_json),
        "--px4-version",
        args.px4_version,
        "--duration",
        str(args.duration + 30.0),
        "--peer-timeout",
        str(stall_s),
    ]
    plant_cmd += list(getattr(args, "plant_arg", None) or [])
    if not args.realtime:
        plant_cmd.append("--lockstep")
    serial_path = None
    if args.serial:
        serial_path = os.path.join(tempfile.gettempdir(), f"cdr-telem2-{os.getpid()}")
        plant_cmd += ["--serial", serial_path]
    t_start = time.monotonic()
    with open(out / "plant.out", "w") as plant_out, open(out / "plant.log", "w") as plant_err:
        # its own process group: a Ctrl-C at the terminal reaches this process and the companion,
        # whose safe stop (wheels 0, disarm confirmed) needs the plant's autopilot; the plant
        # is stopped after the companion, on the way out
        plant = subprocess.Popen(plant_cmd, stdout=plant_out, stderr=plant_err, process_group=0)
    companion = None
    result: dict[str, Any] = {}
    try:
        ready = _wait_ready(plant, out, stall_s)
        can = companion_can_bus(ready)
        link = f"serial://{serial_path}:921600" if args.serial else f"udpin://127.0.0.1:{companion_port}"
        # Over the GCS link, as a ground station sets parameters: the companion's own link then
        # carries one source from its first frame (no sequence jump from a second process).
        preflight_apply(f"udpin://127.0.0.1:{gcs_port}", args.profile, out)
        companion_cmd = [
            *console_command("cdr-companion"),
            "--mavlink",
            link,
            "--can",
            can,
            "--mission",
            args.mission,
            "--duration",
            str(args.duration),
            "--log",
            str(flight),
            "--profile",
            args.profile,
            "--summary-json",
            str(companion_json),
        ]
        overrides = ([] if args.realtime else lockstep_companion_settings()) + list(args.companion_set)
        for override in overrides:
            companion_cmd += ["--set", override]
        if args.companion_arm:
            companion_cmd.append("--arm")
        with open(out / "companion.out", "w") as c_out, open(out / "companion.log", "w") as c_err:
            companion = subprocess.Popen(companion_cmd, stdout=c_out, stderr=c_err)
        if not args.companion_arm:
            from sitl_plant.sitl.operator import OperatorError, run_operator

            # As an operator waits for the companion to report ready: it streams once its
            # checks passed (a loaded machine starts it slowly); then PX4 accepts the arming.
            wait_for_log_line(
                out / "companion.log",
                "-> streaming",
                companion,
                SETUP_STALL_FACTOR * stall_s,
                "the companion did not start streaming",
            )
            try:
                with _stdout_to(out / "operator.log"):  # MAVSDK's native library logs to the console
                    # as patient as the stall limit: the companion streams once its checks passed
                    result["operator"] = run_operator(
                        f"udpin://127.0.0.1:{gcs_port}",
                        timeout_s=stall_s,
                        mode_attempts=max(10, int(stall_s)),
                    )
            except OperatorError as e:
                raise DemoError(f"operator: {e} (logs in {out})") from None
        wait_with_progress(
            companion, lambda: physics_time(truth), stall_s, "the companion did not finish", peer=plant
        )
        if companion.returncode != 0:
            why = companion_stop_reason(companion_json)
            raise DemoError(
                f"cdr-companion exited with {companion.returncode} ({why}); see {out / 'companion.log'}"
            )
    finally:
        if companion is not None:
            result["companion_exit"] = terminate(companion)
        result["plant_exit"] = terminate(plant)
    wall = time.monotonic() - t_start
    if not plant_json.exists():
        raise DemoError(f"cdr-plant wrote no summary (exit {result['plant_exit']}); see {out / 'plant.log'}")
    plant_summary = json.loads(plant_json.read_text())
    comp_summary = json.loads(companion_json.read_text())
    summary = truth_summary(
        truth,
        args.mission,
        mission_start_s=mission_start_in_truth(plant_summary, comp_summary),
        spinup_start_s=mission_start_in_truth(plant_summary, comp_summary, "spinup_start_autopilot_s"),
    )
    cycles = max(comp_summary.get("mission_cycles", 0), 1)
    mav_comp = comp_summary.get("mavlink", {})
    mav_plant = plant_summary.get("mavlink", {})
    drop_keys = ("seq_dropped", "bad_crc", "bad_frame", "truncated", "decode_error")
    can_comp = comp_summary.get("can", {})
    can_plant = plant_summary.get("can", {})
    phys_wall = plant_summary.get("physics_wall_s") or wall
    world = plant_summary["world"]
    t0 = summary["mission_start_s"]
    summary.update(
        deadline_miss_ratio=comp_summary.get("deadline_misses", 0) / cycles,
        real_time_factor=plant_summary["physics_time_s"] / phys_wall if phys_wall else None,
        mavlink_frames_dropped=int(
            sum(mav_comp.get(k, 0) for k in drop_keys)
            + sum(c.get(k, 0) for c in mav_plant.values() for k in drop_keys)
        ),
        can_frames_dropped=int(
            sum(v for k, v in can_comp.items() if k.startswith("rejected"))
            + sum(v for k, v in can_plant.items() if k.startswith("rejected"))
            + can_comp.get("tx_errors", 0)
            + can_comp.get("rx_errors", 0)
        ),
        lockstep=not args.realtime,
        link="serial" if args.serial else "udp",
        can_transport="unixcan hub" if hub else "python-can-remote",
        profile=args.profile,
        wall_time_s=wall,
        companion_state=comp_summary.get("state"),
        mission_cycles=comp_summary.get("mission_cycles"),
        lockstep_timeouts_in_mission=sum(
            1 for t in world.get("timeout_physics_times_s", []) if t0 < t < t0 + args.duration
        ),
        extra_wheel_frames=world.get("extra_wheel_frames", 0),
        epoch_catch_ups=world.get("epoch_catch_ups", 0),
        max_lockstep_wait_s=world.get("max_wait_s"),
        plant_cpu_per_period_us=_cpu_per_period_us(
            plant_summary.get("physics_cpu_s"),
            plant_summary["physics_time_s"] * plant_summary.get("control_rate_hz", 250.0),
        ),
        companion_cpu_per_cycle_us=_cpu_per_period_us(
            comp_summary.get("mission_cpu_s"), comp_summary.get("mission_cycles", 0)
        ),
        **result,
    )
    if getattr(args, "plots", True) and flight.exists():
        summary["figures"] = [str(p) for p in plot_flight(flight, out / "plots")]
    return summary


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="cdr-sitl-demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_version_argument(ap)
    ap.add_argument("--realtime", action="store_true", help="physics paced by the wall clock")
    ap.add_argument("--serial", action="store_true", help="MAVLink over the plant's virtual serial port")
    ap.add_argument("--duration", type=float, default=60.0, help="mission length, s")
    ap.add_argument("--mission", default="circle")
    ap.add_argument("--profile", default="actuator-set", choices=["actuator-legacy", "actuator-set", "rates"])
    ap.add_argument(
        "--px4-version", default=None, help="emulated PX4 (default: 1.15.2, or 1.13.3 for actuator-legacy)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/sitl-demo", help="logs, truth log, summaries and figures go here")
    ap.add_argument("--summary-json", type=Path, help="write the summary here")
    ap.add_argument(
        "--can",
        choices=CAN_TRANSPORTS,
        default="hub",
        help="cross-process CAN: the plant's Unix-socket hub (default) or python-can-remote",
    )
    ap.add_argument(
        "--stall-timeout",
        type=float,
        default=60.0,
        help="wall s without progress of simulated time before the demo gives up (also the "
        "plant's --peer-timeout); default 60",
    )
    ap.add_argument("--no-plots", dest="plots", action="store_false", help="skip cdr-plot")
    ap.add_argument(
        "--companion-arm",
        action="store_true",
        help="no MAVSDK operator: the companion arms and enters OFFBOARD itself (--arm)",
    )
    ap.add_argument(
        "--companion-set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="extra cdr-companion --set override (repeatable)",
    )
    ap.add_argument(
        "--plant-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="extra cdr-plant argument, repeatable (e.g. --plant-arg=--fault=mavlink-silence@8:3)",
    )
    return ap


def print_summary(summary: dict[str, Any], out: str) -> list[str]:
    """Print the summary table and the final PASS/FAIL line; what failed."""
    keys = (
        "max_position_error_after_20s_m",
        "roll_limit_kept",
        "pitch_limit_kept",
        "yaw_rate_limit_kept",
        "max_abs_yaw_rate_rad_s",
        "deadline_miss_ratio",
        "real_time_factor",
        "mavlink_frames_dropped",
        "can_frames_dropped",
        "duration_s",
    )
    print("SITL demo summary (judged from the plant's truth log, from the mission's start)")
    for k in keys:
        v = summary.get(k)
        print(f"  {k:32s} {v:.4g}" if isinstance(v, float) else f"  {k:32s} {v}")
    print(
        f"  (lockstep {summary['lockstep']}, link {summary['link']}, CAN {summary['can_transport']}, "
        f"profile {summary['profile']}, wall {summary['wall_time_s']:.1f} s, logs in {out})"
    )
    for f in summary.get("figures", []):
        print(f"  figure: {f}")
    failed = judge(summary)
    print("sitl-demo: PASS" if not failed else "sitl-demo: FAIL (" + "; ".join(failed) + ")")
    return failed


def main(argv: list[str] | None = None) -> int:
    if "--px4" in (sys.argv[1:] if argv is None else argv):  # real PX4 SITL: sitl_plant.sitl.px4_demo
        from sitl_plant.sitl.px4_demo import main as px4_main

        return px4_main(argv)
    a = build_parser().parse_args(argv)
    if a.px4_version is None:
        a.px4_version = "1.13.3" if a.profile == "actuator-legacy" else "1.15.2"
    try:
        with stop_signals():
            summary = run_demo(a)
    except KeyboardInterrupt as e:  # Ctrl-C (130) or SIGTERM (143)
        print(f"sitl-demo: {interrupted_message(Path(a.out) / 'companion_summary.json')}", file=sys.stderr)
        return getattr(e, "exit_code", 130)
    except (RuntimeError, OSError) as e:
        print(f"sitl-demo: {type(e).__name__ + ': ' if not str(e) else ''}{e or 'failed'}", file=sys.stderr)
        print("sitl-demo: FAIL (no judgement)")
        return 1
    failed = print_summary(summary, a.out)
    if a.summary_json:
        a.summary_json.parent.mkdir(parents=True, exist_ok=True)
        a.summary_json.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return 3 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
