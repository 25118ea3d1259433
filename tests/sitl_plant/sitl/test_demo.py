"""End-to-end SITL: cdr-plant and cdr-companion as two processes, UDP (or pty) MAVLink and
CAN over the plant's Unix-socket hub, judged from the plant's truth log.

Behaviour runs in lockstep (the plant is the clock); the one real-time test is a smoke test
with margins a loaded 2-core machine meets. Deadline misses and speed: ``scripts/bench``.
"""

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from companion.control.position import circle_reference
from companion.process.settings import flight_controller, load_settings
from sitl_plant.offline.sim import run_flight
from sitl_plant.physics.dynamics import initial_state
from sitl_plant.sitl import demo
from sitl_plant.sitl.demo import judge, mission_start_in_truth, read_csv, run_demo, truth_summary
from sitl_plant.sitl.plant_cli import CIRCLE_DISTURBANCE

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]


#: Determinism needs the companion's wall-clock timers out of the way on a loaded machine:
#: its driver's watchdog-feeding resend of the wheel speeds (every 0.05 s of wall time; the
#: plant counts such a resend as ``extra_wheel_frames``, as it cannot order it against the
#: cycle's own command) would turn a slow run into a different run. The demo sets the
#: companion's staleness timers for lockstep (``demo.lockstep_companion_settings``); the
#: plant's own waits have no behaviour deadline.


def demo_args(out: Path, **kw) -> argparse.Namespace:
    base = dict(
        realtime=False,
        serial=False,
        duration=10.0,
        mission="circle",
        profile="actuator-legacy",
        px4_version="1.13.3",
        seed=0,
        out=str(out),
        summary_json=None,
        companion_arm=True,
        companion_set=[],
        plant_arg=[],
        plots=False,
    )
    base.update(kw)
    return argparse.Namespace(**base)


def test_demo_with_mavsdk_operator_tracks_the_circle_in_lockstep(tmp_path):
    s = run_demo(demo_args(tmp_path, duration=26.0, companion_arm=False, plots=True))
    assert s["operator"]["flight_mode"].endswith("OFFBOARD")
    assert s["max_position_error_after_20s_m"] < 0.1
    assert s["roll_limit_kept"] and s["pitch_limit_kept"] and s["yaw_rate_limit_kept"]
    assert judge(s) == []
    assert s["mavlink_frames_dropped"] == 0 and s["can_frames_dropped"] == 0
    assert s["lockstep_timeouts_in_mission"] == 0
    assert s["companion_state"] == "stopped"
    assert s["duration_s"] >= 26.0
    # the companion's flight log is drawn by cdr-plot
    figures = {Path(f).name: Path(f) for f in s["figures"]}
    assert {"position.png", "attitude.png", "commands.png"} <= set(figures)
    assert figures["position.png"].stat().st_size > 10_000


def _busy(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def test_same_seed_gives_the_same_truth_log_idle_and_with_both_cores_busy(tmp_path):
    """Over the mission (after it the processes stop on the wall clock, so the tail varies),
    every column, in the profile ``sitl-demo`` flies by default (actuator-set, with its
    offboard keep-alive on the autopilot's time: the stand-in's set-point age ``sp_age_s``
    is the same too). The physics starts with the companion's first mission command, also
    when the companion was one instant behind the plant at the epoch (``epoch_catch_ups``)."""
    kw = dict(duration=6.0, seed=3, profile="actuator-set", px4_version="1.15.2")
    a = run_demo(demo_args(tmp_path / "a", **kw))
    spinners = _busy(2)
    try:
        b = run_demo(demo_args(tmp_path / "b", **kw))
    finally:
        for p in spinners:
            p.kill()
            p.wait()

    def mission_rows(path):
        lines = path.read_text().splitlines()
        return [row for row in lines[1:] if float(row.split(",", 1)[0]) < 6.0]

    rows_a, rows_b = mission_rows(tmp_path / "a" / "truth.csv"), mission_rows(tmp_path / "b" / "truth.csv")
    print(
        f"\nidle run {a['real_time_factor']:.2f}x, busy run {b['real_time_factor']:.2f}x real time; "
        f"extra wheel frames {a['extra_wheel_frames']}, {b['extra_wheel_frames']}; epoch catch-ups "
        f"{a['epoch_catch_ups']}, {b['epoch_catch_ups']}"
    )
    assert len(rows_a) == 1500
    assert rows_a == rows_b
    run_demo(demo_args(tmp_path / "c", **{**kw, "seed": 4}))
    assert mission_rows(tmp_path / "c" / "truth.csv") != rows_a  # the seed matters


def test_lockstep_sitl_agrees_with_the_offline_simulation(tmp_path):
    """Same mission, seed and plant in and out of process; position traces within 1 cm.

    The companion asks for LOCAL_POSITION_NED at the control rate here, as the offline loop
    sees the position every cycle (at the default 50 Hz the traces differ by a few cm). The
    offline loop runs the companion's own controller, built from its default settings (the
    yaw-rate prediction on; the paper's law alone ends 4-5 cm away on this circle), with no
    spin-up: the offline loop starts the mission at once (it has no autopilot estimator to wait
    for)."""
    duration = 12.0
    run_demo(
        demo_args(
            tmp_path,
            duration=duration,
            companion_set=["mavlink.position_rate_hz=250", "mission.spinup_s=0"],
        )
    )
    d = read_csv(tmp_path / "truth.csv")
    fc = flight_controller(load_settings())
    x0 = initial_state(-2.0, -8.0, circle_reference(0.0).yaw_rad)
    tr = run_flight(fc, circle_reference, duration, disturbance=CIRCLE_DISTURBANCE, x0=x0, seed=0)
    n = min(len(d), len(tr.t))
    assert n > 2500
    assert np.allclose(d["t_s"][:n], tr.t[:n])
    ref = np.array([[circle_reference(t).x_m, circle_reference(t).y_m] for t in tr.t[:n]])
    e_sitl = np.hypot(d["x"][:n] - ref[:, 0], d["y"][:n] - ref[:, 1])
    e_off = np.hypot(tr["x"][:n] - ref[:, 0], tr["y"][:n] - ref[:, 1])
    assert np.max(np.abs(e_sitl - e_off)) < 0.01


def test_serial_link_actuator_set_profile_and_python_can_remote(tmp_path):
    s = run_demo(demo_args(tmp_path / "serial", duration=5.0, serial=True))
    assert s["link"] == "serial" and s["roll_limit_kept"] and s["mission_cycles"] >= 1200
    s = run_demo(
        demo_args(tmp_path / "set", duration=5.0, profile="actuator-set", px4_version="1.14.0", can="remote")
    )
    assert s["can_transport"] == "python-can-remote"
    assert s["mission_cycles"] >= 1200 and s["pitch_limit_kept"]
    # the robot moved toward the circle: the stand-in applied the actuator-set commands
    d = read_csv(tmp_path / "set" / "truth.csv")
    assert np.hypot(d["x"][-1] + 2.0, d["y"][-1] + 8.0) > 0.5
    # a normal stop leaves no library traceback behind
    for log in ("plant.log", "companion.log"):
        text = (tmp_path / "set" / log).read_text()
        assert "Traceback" not in text and "not properly shut down" not in text, log


@pytest.mark.realtime
def test_realtime_sitl_smoke(tmp_path):
    """Real time runs end to end and flies the whole mission on the autopilot's clock, never
    faster than real time. How many cycles the companion manages per wall second on a loaded
    machine (it skips ATTITUDEs queued behind a late cycle), deadline misses and the real-time
    factor's spread are wall-clock figures: scripts/bench."""
    s = run_demo(demo_args(tmp_path, duration=15.0, realtime=True))
    assert s["companion_state"] == "stopped" and s["mission_cycles"] > 0
    assert s["duration_s"] >= 15.0
    assert s["real_time_factor"] <= 1.05  # paced by the wall clock: never sprints
    comp = json.loads((tmp_path / "companion_summary.json").read_text())
    if comp["stale_events"] == 0:
        assert s["roll_limit_kept"] and s["pitch_limit_kept"]
    else:
        # descheduled past control.attitude_timeout_s of wall time (seen with two busy processes
        # on 2 cores): the companion left its mission as it must, and what the autopilot then
        # does with its last command is the link-loss tests' (tests/sitl_plant/sitl/test_faults.py)
        print(f"\nreal time on this machine: {comp['stale_events']} attitude timeout(s); limits not judged")


def _truth(path: Path, rows: list[tuple]) -> Path:
    cols = "t_s,x,y,roll,pitch,r,armed,offboard"
    path.write_text(cols + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def test_read_csv_reads_what_genfromtxt_reads_and_refuses_an_empty_field(tmp_path):
    """The logs' reader (numpy's C ``loadtxt``) gives the columns ``np.genfromtxt`` gives, NaN
    and exponents included, picks columns by name, and names the file of a field it cannot read
    instead of turning it into NaN; a log with its header only is empty."""
    rng = np.random.default_rng(1)
    vals = rng.normal(size=(50, 3)) * 10.0 ** rng.integers(-12, 12, size=(50, 3))
    vals[3, 1] = math.nan
    text = "t_s,x,roll\n" + "".join(",".join(map(repr, row)) + "\n" for row in vals.tolist())
    (tmp_path / "a.csv").write_text(text)
    ref = np.genfromtxt(tmp_path / "a.csv", delimiter=",", names=True)
    got = read_csv(tmp_path / "a.csv")
    assert got.dtype.names == ref.dtype.names
    assert all(np.array_equal(got[n], ref[n], equal_nan=True) for n in ref.dtype.names)
    picked = read_csv(tmp_path / "a.csv", ("roll", "t_s"))
    assert picked.dtype.names == ("roll", "t_s") and np.array_equal(picked["roll"], ref["roll"])
    (tmp_path / "b.csv").write_text("t_s,state,x\n0.0,mission,1.0\n0.004,mission,\n")
    assert np.array_equal(read_csv(tmp_path / "b.csv", ("t_s",))["t_s"], [0.0, 0.004])
    with pytest.raises(RuntimeError, match=r"b\.csv: could not convert"):
        read_csv(tmp_path / "b.csv", ("t_s", "x"))
    with pytest.raises(RuntimeError, match="no column y"):
        read_csv(tmp_path / "b.csv", ("y",))
    (tmp_path / "c.csv").write_text("t_s,x\n")
    assert read_csv(tmp_path / "c.csv").size == 0


def test_truth_summary_flags_a_limit_crossing(tmp_path):
    rows = [(0.004 * k, 0.0, -10.0, 0.0 if k < 5 else math.radians(13), 0.0, 0.1, 1, 1) for k in range(10)]
    s = truth_summary(_truth(tmp_path / "truth.csv", rows))
    assert not s["roll_limit_kept"] and s["pitch_limit_kept"] and s["yaw_rate_limit_kept"]
    assert judge(s) == ["roll limit crossed"]
    assert s["max_abs_roll_at_s"] == pytest.approx(0.02)  # when it crossed, on the mission clock


def test_judge_counts_from_the_mission_start(tmp_path):
    """Rows before the first armed OFFBOARD row (a real-time log's time on the water) and
    after the last (HOLD once the mission is over) are not judged, and the reference starts
    at the mission's start."""
    pre = [(0.004 * k, 50.0, 50.0, 0.5, 0.0, 0.5, 0, 0) for k in range(500)]  # far off, limits crossed
    t0 = 0.004 * 500
    mission = []
    for k in range(6000):
        t = 0.004 * k
        ref = circle_reference(t)
        mission.append((t0 + t, ref.x_m, ref.y_m, 0.0, 0.0, 0.1, 1, 1))
    post = [(t0 + 24.0 + 0.004 * k, 0.0, 0.0, 0.3, 0.2, 0.5, 1, 0) for k in range(200)]  # HOLD after it
    s = truth_summary(_truth(tmp_path / "truth.csv", pre + mission + post))
    assert s["mission_start_s"] == pytest.approx(t0)
    assert s["max_position_error_after_20s_m"] == pytest.approx(0.0, abs=1e-9)
    assert judge(s) == []
    assert s["duration_s"] == pytest.approx(24.0)
    never = [(0.004 * k, 0.0, 0.0, 0.0, 0.0, 0.0, 1, 0) for k in range(10)]
    with pytest.raises(RuntimeError, match="never armed in OFFBOARD"):
        truth_summary(_truth(tmp_path / "never.csv", never))


def test_judge_counts_from_the_companions_mission_start_when_it_is_later(tmp_path):
    """In real time PX4's 1 Hz heartbeat tells the companion of OFFBOARD up to a second after
    the plant's first armed OFFBOARD row; the circle's reference starts at the companion's
    mission start, so the judge counts from there (judged from the first row, the same flight
    is off by the distance the circle moves in that second)."""
    t_on, lag = 2.0, 1.0
    rows = [(0.004 * k, -2.0, -8.0, 0.0, 0.0, 0.0, 0, 0) for k in range(500)]  # on the water
    rows += [(t_on + 0.004 * k, -2.0, -8.0, 0.0, 0.0, 0.0, 1, 1) for k in range(250)]  # companion not yet
    for k in range(6000):
        ref = circle_reference(0.004 * k)
        rows.append((t_on + lag + 0.004 * k, ref.x_m, ref.y_m, 0.0, 0.0, 0.1, 1, 1))
    truth = _truth(tmp_path / "truth.csv", rows)
    start = mission_start_in_truth({"epoch_s": 0.0}, {"mission_start_autopilot_s": t_on + lag})
    s = truth_summary(truth, mission_start_s=start)
    assert s["mission_start_s"] == pytest.approx(t_on + lag)
    assert s["max_position_error_after_20s_m"] == pytest.approx(0.0, abs=1e-9)
    assert judge(s) == []
    assert truth_summary(truth)["max_position_error_after_20s_m"] > 0.1  # from the first row
    # lockstep: the truth log's clock is the stand-in's less the plant's epoch
    assert mission_start_in_truth(
        {"epoch_s": 12.004}, {"mission_start_autopilot_s": 12.004}
    ) == pytest.approx(0.0)
    assert mission_start_in_truth({"epoch_s": 12.0}, {}) is None
    with pytest.raises(RuntimeError, match="outside the armed OFFBOARD rows"):
        truth_summary(truth, mission_start_s=1.0)


def test_demo_prints_pass_or_fail_and_exits_3_when_judged_fail(monkeypatch, capsys, tmp_path):
    base = dict(
        max_position_error_after_20s_m=0.05,
        roll_limit_kept=True,
        pitch_limit_kept=True,
        yaw_rate_limit_kept=True,
        max_abs_yaw_rate_rad_s=0.2,
        lockstep=True,
        link="udp",
        can_transport="unixcan hub",
        profile="actuator-legacy",
        wall_time_s=1.0,
        figures=["/x/position.png"],
    )
    monkeypatch.setattr(demo, "run_demo", lambda a: dict(base))
    assert demo.main(["--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.rstrip().endswith("sitl-demo: PASS") and "figure: /x/position.png" in out
    monkeypatch.setattr(
        demo, "run_demo", lambda a: dict(base, yaw_rate_limit_kept=False, max_abs_yaw_rate_rad_s=0.309)
    )
    assert demo.main(["--out", str(tmp_path)]) == 3
    assert "sitl-demo: FAIL (yaw rate 0.309 rad/s over 0.3 rad/s)" in capsys.readouterr().out

    def broken(a):
        raise demo.DemoError("cdr-plant was not ready within 60 s; see plant.log")

    monkeypatch.setattr(demo, "run_demo", broken)
    assert demo.main(["--out", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert "sitl-demo: cdr-plant was not ready within 60 s" in captured.err
    assert "FAIL" in captured.out


def test_wait_with_progress_fails_only_when_sim_time_stalls():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        ticks = iter(range(10**6))
        t_end = time.monotonic() + 1.0

        def advancing() -> float:
            if time.monotonic() > t_end:
                proc.kill()
            return float(next(ticks))

        demo.wait_with_progress(proc, advancing, stall_s=0.5, what="x")  # advances: no error
    finally:
        proc.kill()
        proc.wait()
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        with pytest.raises(demo.DemoError, match=r"simulated time stopped at 2\.00 s"):
            demo.wait_with_progress(proc, lambda: 2.0, stall_s=0.5, what="x")
    finally:
        proc.kill()
        proc.wait()


def test_a_companion_failure_is_reported_with_its_stop_reason(tmp_path):
    """A companion that exits non-zero is reported with why it stopped (its summary's stop
    reason and failures), so a run whose logs are gone still says what went wrong."""
    path = tmp_path / "companion_summary.json"
    assert demo.companion_stop_reason(path) == "it wrote no summary"
    path.write_text("{not json")
    assert demo.companion_stop_reason(path) == "it wrote no summary"
    summary = {
        "stop": {"reason": "paddle drives not ready within 2 s: lost ['left']"},
        "failures": ["paddle drives not ready within 2 s: lost ['left']", "closing a link failed"],
    }
    path.write_text(json.dumps(summary))
    assert demo.companion_stop_reason(path) == (
        "paddle drives not ready within 2 s: lost ['left']; closing a link failed"
    )
