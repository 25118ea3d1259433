"""``sitl-demo --px4``: companion ⇄ real PX4 SITL ⇄ our water plant (lockstep), judged as the
stand-in demo is (error after 20 s ≤ 0.1 m; roll ±0.209 rad, pitch −0.262…0.087 rad,
|r| ≤ 0.3 rad/s, from the plant's truth on the companion's mission clock).

Needs ``PX4_SITL_DIR`` (skipped with the reason otherwise). Each case runs the demo once (a
60 s mission) and the tests read its summary; the cases run at the same time (``RUNS``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from companion.control.position import PositionLoop
from sitl_plant.px4sitl.runner import ENV_VAR, list_builds
from sitl_plant.sitl.demo import read_csv

BUILDS = {b.version for b in list_builds()}
DEMO_TIMEOUT_S = 900.0


def start_demo(version: str, profile: str, instance: int, out: Path) -> subprocess.Popen[str]:
    """Start the demo as a user runs it (no experiment options)."""
    cmd = [
        sys.executable,
        "-m",
        "sitl_plant.sitl.px4_demo",
        "--px4",
        "--px4-version",
        version,
        "--profile",
        profile,
        "--px4-instance",
        str(instance),
        "--out",
        str(out),
        "--summary-json",
        str(out / "summary.json"),
    ]
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "demo.out", "w") as f:  # a file, not a pipe: nobody reads while the runs go
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, text=True)


def finish_demo(proc: subprocess.Popen[str], out: Path) -> tuple[int, dict[str, Any], str]:
    """(exit code, summary, output) of a started demo."""
    try:
        proc.wait(timeout=DEMO_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    summary = out / "summary.json"
    data = json.loads(summary.read_text()) if summary.exists() else {}
    return proc.returncode, data, (out / "demo.out").read_text(errors="replace")


def _logs_tail(out: Path, lines: int = 15) -> str:
    """The last lines of the companion's and the simulator's logs (what a failure shows)."""
    text = ""
    for name in ("companion.log", "sim.log"):
        path = out / name
        if path.exists():
            tail = path.read_text(errors="replace").splitlines()[-lines:]
            text += f"\n--- {name} (last {len(tail)} lines)\n" + "\n".join(tail)
    return text


#: a finished run: exit code, summary, output, output folder
Run = tuple[int, dict[str, Any], str, Path]

#: case -> (PX4 version, profile, PX4 instance). All of them run at the same time, each on its
#: own instance (ports offset by it; 14 is the rate-step test's): lockstep makes each run's
#: outcome independent of the others' load. Measured here, the module took 181 s this way
#: against 165-169 s flying two at a time (a version's two profiles, then the other version's,
#: PX4 1.13.3's refusal alone or beside the first two) on an idle machine, and 258 s against
#: about 345 s beside two busy processes, whose share of the cores four flights take.
RUNS = {
    "actuator_set_1_15": ("v1.15.2", "actuator-set", 12),
    "rates_1_15": ("v1.15.2", "rates", 13),
    "actuator_set_1_14": ("v1.14.3", "actuator-set", 15),
    "rates_1_14": ("v1.14.3", "rates", 16),
    "legacy_1_13": ("v1.13.3", "actuator-legacy", 17),
}
#: the cases that fly the circle (legacy on 1.13 is refused by PX4's lockstep SITL)
CASES = [case for case in RUNS if case != "legacy_1_13"]


@pytest.fixture(scope="module")
def demo_runs(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Run]:
    """The (exit code, summary, output, output folder) of every case the session's selected
    tests of this module judge (each test is parametrized by its ``case``), all at once.
    All of them finish before any is judged: a run left going would hold its PX4 instance's
    ports. A case whose PX4 build is missing is left out (its tests skip)."""
    wanted = {
        item.callspec.params["case"]
        for item in request.session.items
        if item.module is request.module and hasattr(item, "callspec")
    }
    started = {}
    for case, (version, profile, instance) in RUNS.items():
        if case in wanted and version in BUILDS:
            out = tmp_path_factory.mktemp(f"demo-{profile}-{version}")
            started[case] = (start_demo(version, profile, instance, out), out)
    done: dict[str, Run] = {}
    for case, (proc, out) in started.items():
        code, summary, text = finish_demo(proc, out)
        done[case] = (code, summary, text, out)
    return done


def run_of(case: str, runs: dict[str, Run]) -> Run:
    """One case's run; skipped with the reason when its PX4 build is missing."""
    if case not in runs:
        pytest.skip(f"no PX4 {RUNS[case][0]} SITL build ({ENV_VAR} unset or without it)")
    return runs[case]


def flight(case: str, runs: dict[str, Run]) -> dict[str, Any]:
    """The summary of one case's flight (``runs``: ``demo_runs``)."""
    code, summary, text, out = run_of(case, runs)
    assert summary.get("flown"), f"{case}: exit {code}:\n{text[-3000:]}{_logs_tail(out)}"
    return summary


def _num(x: Any) -> str:
    return "?" if x is None else f"{x:.3f}"


def lockstep_report(s: dict[str, Any]) -> str:
    """What a failed limit's message shows of the flight's timing: the peaks' times, the
    simulator's lockstep timeouts, the ATTITUDE gaps the mission's cycles ran on, how old each
    ATTITUDE was when it reached the companion (ms → count), how far PX4's yaw and yaw rate
    were from the truth (a heading reset or a stale rate), and both processes' counters. A
    CI run keeps only its output, so this is all a failure there tells."""
    relay = s.get("relay") or {}
    return (
        f"; peaks (mission s): |roll| at {_num(s.get('max_abs_roll_at_s'))}, "
        f"|r| at {_num(s.get('max_abs_yaw_rate_at_s'))}"
        f"; simulator events (mission s): {s.get('simulator_events', [])[:20]}"
        f"; ATTITUDE gaps in the mission (ms: count): {s.get('attitude_gaps_in_mission_ms')}"
        f"; ATTITUDE age at the relay (ms: count): {relay.get('attitude_age_ms')}"
        f"; PX4's estimate off the truth by up to {_num(s.get('max_yaw_estimate_error_rad'))} rad "
        f"in yaw, {_num(s.get('max_yaw_rate_estimate_error_rad_s'))} rad/s in r"
        f"; companion: {s.get('companion_counters')}; simulator: {s.get('simulator')}"
    )


def around_peak(out: Path, t_peak_s: float | None, columns: tuple[str, ...], half_s: float = 0.4) -> str:
    """The truth log's ``columns`` every 40 ms over ±``half_s`` of a peak (mission s): a ringing
    loop and a single kick read differently."""
    if t_peak_s is None or not (out / "truth.csv").exists():
        return "no truth log"
    d = read_csv(out / "truth.csv", ("t_s", *columns))
    near = d[(d["t_s"] >= t_peak_s - half_s) & (d["t_s"] <= t_peak_s + half_s)]
    if near.size > 1:  # one row per sensor step (2 ms at the demo's 500 Hz)
        near = near[:: max(round(0.04 / float(near["t_s"][1] - near["t_s"][0])), 1)]
    return "; ".join(
        f"{c} from {t_peak_s - half_s:.2f} s every 40 ms: {[round(float(v), 3) for v in near[c]]}"
        for c in columns
    )


pytestmark = [pytest.mark.slow, pytest.mark.timeout(DEMO_TIMEOUT_S + 60.0)]


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_tracks_the_circle_within_a_decimetre_after_20_s(
    case: str, demo_runs: dict[str, Run]
) -> None:
    s = flight(case, demo_runs)
    assert s["stopped_early"] is None
    assert s["max_position_error_after_20s_m"] <= 0.1, lockstep_report(s)


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_keeps_the_roll_and_pitch_limits(case: str, demo_runs: dict[str, Run]) -> None:
    s = flight(case, demo_runs)
    assert s["roll_limit_kept"], f"max |roll| {s['max_abs_roll_rad']:.3f} rad{lockstep_report(s)}"
    assert s["pitch_limit_kept"]


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_px4s_attitude_estimate_follows_the_truth(case: str, demo_runs: dict[str, Run]) -> None:
    """The companion keeps PX4's estimate inside the limits and its references
    ``PositionLoop.ref_margin_rad`` inside them, so the truth keeps the limits only while the
    estimate is closer to it than that margin: here over the spin-up and the mission. Without
    the spin-up, on v1.15.2 EKF2 missed the land detector's change to not landed
    (``EstimatorInterface::setSystemFlagData`` drops a flag update within its minimum interval
    of the last; commander publishes vehicle_status every 10 ms until takeoff) and fused zero
    velocity and zero rotation while the robot accelerated: up to 0.040 rad of roll off the
    truth, and the roll limit crossed (docs/px4.md §3)."""
    s = flight(case, demo_runs)
    margin = PositionLoop().ref_margin_rad
    assert s["max_roll_estimate_error_rad"] < margin
    assert s["max_pitch_estimate_error_rad"] < margin


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_keeps_the_yaw_rate_limit(case: str, demo_runs: dict[str, Run]) -> None:
    s = flight(case, demo_runs)
    if not s["yaw_rate_limit_kept"]:
        around = around_peak(run_of(case, demo_runs)[3], s.get("max_abs_yaw_rate_at_s"), ("r", "wl", "wr"))
        pytest.fail(f"max |r| {s['max_abs_yaw_rate_rad_s']:.3f} rad/s{lockstep_report(s)}; {around}")


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_ends_with_px4_disarmed_by_the_companions_safe_stop(
    case: str, demo_runs: dict[str, Run]
) -> None:
    """At the mission's end the companion's safe stop commands the disarm and PX4 confirms it:
    PX4's lockstep clock runs while the companion waits for that (it answers no ATTITUDE then)."""
    s = flight(case, demo_runs)
    stop = s["companion_stop"]
    assert stop["action"] == "disarm" and stop["confirmed"], stop
    assert any("Disarmed by external command" in ln for ln in s["px4_log"]), s["px4_log"]


@pytest.mark.parametrize("case", ["rates_1_15"])
def test_px4_demo_rates_preflight_sets_the_rate_loop_for_our_airframe(
    case: str, demo_runs: dict[str, Run]
) -> None:
    """The rates profile's pre-flight apply sets PX4's roll/pitch K and I for our inertia and
    turns PX4's yaw-rate loop off the rotors; the check passes after it."""
    rates_1_15 = flight(case, demo_runs)
    applied = " ".join(rates_1_15["preflight_apply"])
    for item in (
        "set MC_ROLLRATE_K 3.43",
        "set MC_PITCHRATE_K 3.17",
        "set MC_ROLLRATE_I 0.667",
        "set MC_PITCHRATE_I 0.667",
        "set MC_YAWRATE_K 0.0",
    ):
        assert item in applied
    assert rates_1_15["preflight_after"] == []


@pytest.mark.parametrize("case", ["legacy_1_13"])
def test_px4_demo_reports_px4_1_13s_lockstep_refusal_of_actuator_legacy(
    case: str, demo_runs: dict[str, Run]
) -> None:
    """PX4 1.13 lockstep SITL refuses SET_ACTUATOR_CONTROL_TARGET (mavlink_receiver.cpp): the demo
    says so and what to use instead, exits 3 (not flown), and does not crash."""
    code, summary, text, _ = run_of(case, demo_runs)
    assert code == 3, text[-3000:]
    assert summary["flown"] is False
    assert any(
        "SET_ACTUATOR_CONTROL_TARGET not supported with lockstep enabled" in ln
        for ln in summary["px4_log_lockstep_refusal"]
    )
    assert "PX4 refused SET_ACTUATOR_CONTROL_TARGET" in text
    assert "Traceback" not in text
