"""``sitl-demo --px4``: companion ⇄ real PX4 SITL ⇄ our water plant (lockstep), judged as the
stand-in demo is (error after 20 s ≤ 0.1 m; roll ±0.209 rad, pitch −0.262…0.087 rad,
|r| ≤ 0.3 rad/s, from the plant's truth on the companion's mission clock).

Needs ``PX4_SITL_DIR`` (skipped with the reason otherwise). Each case runs the demo once (a
60 s mission: 1.5–3.5 min wall on a loaded 2-core machine) and the tests read its summary. The
two profiles of a version fly at the same time, on instances 12 and 13 (ports offset by them;
14 is the rate-step test's): lockstep makes each run's outcome independent of the other's load.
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

BUILDS = {b.version for b in list_builds()}
DEMO_TIMEOUT_S = 900.0


def start_demo(version: str, profile: str, instance: int, out: Path) -> subprocess.Popen[str]:
    """Start the demo as a user runs it (no experiment options)."""
    if version not in BUILDS:
        pytest.skip(f"no PX4 {version} SITL build ({ENV_VAR} unset or without it)")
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
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def finish_demo(proc: subprocess.Popen[str], out: Path) -> tuple[int, dict[str, Any], str]:
    """(exit code, summary, output) of a started demo."""
    try:
        text, _ = proc.communicate(timeout=DEMO_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        text, _ = proc.communicate()
    summary = out / "summary.json"
    data = json.loads(summary.read_text()) if summary.exists() else {}
    return proc.returncode, data, text


def run_demo(version: str, profile: str, instance: int, out: Path) -> tuple[int, dict[str, Any], str]:
    return finish_demo(start_demo(version, profile, instance, out), out)


def fly_both_profiles(version: str, tmp: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """actuator-set (instance 12) and rates (13) on ``version``, flown at the same time."""
    runs = {}
    for profile, instance in (("actuator-set", 12), ("rates", 13)):
        out = tmp.mktemp(f"demo-{profile}-{version}")
        runs[profile] = (start_demo(version, profile, instance, out), out)
    # Both finish before either is judged: a run left going would hold its PX4 instance's
    # ports when the next version's pair starts on them.
    done = {profile: (finish_demo(proc, out), out) for profile, (proc, out) in runs.items()}
    failed = [
        f"{profile} on {version}: exit {code}:\n{text[-3000:]}{_logs_tail(out)}"
        for profile, ((code, summary, text), out) in done.items()
        if not summary.get("flown")
    ]
    assert not failed, "\n".join(failed)
    return {profile: summary for profile, ((_, summary, _), _) in done.items()}


def _logs_tail(out: Path, lines: int = 15) -> str:
    """The last lines of the companion's and the simulator's logs (what a failure shows)."""
    text = ""
    for name in ("companion.log", "sim.log"):
        path = out / name
        if path.exists():
            tail = path.read_text(errors="replace").splitlines()[-lines:]
            text += f"\n--- {name} (last {len(tail)} lines)\n" + "\n".join(tail)
    return text


@pytest.fixture(scope="module")
def flights_1_15(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    return fly_both_profiles("v1.15.2", tmp_path_factory)


@pytest.fixture(scope="module")
def flights_1_14(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    return fly_both_profiles("v1.14.3", tmp_path_factory)


#: case -> (the module fixture that flies its version, profile)
FLIGHTS = {
    "actuator_set_1_15": ("flights_1_15", "actuator-set"),
    "rates_1_15": ("flights_1_15", "rates"),
    "actuator_set_1_14": ("flights_1_14", "actuator-set"),
    "rates_1_14": ("flights_1_14", "rates"),
}
CASES = list(FLIGHTS)


def flight(case: str, request: pytest.FixtureRequest) -> dict[str, Any]:
    """The summary of one case's flight (its version's two flights run once per module)."""
    flights, profile = FLIGHTS[case]
    summaries: dict[str, dict[str, Any]] = request.getfixturevalue(flights)
    return summaries[profile]


pytestmark = [pytest.mark.slow, pytest.mark.timeout(DEMO_TIMEOUT_S + 60.0)]


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_tracks_the_circle_within_a_decimetre_after_20_s(
    case: str, request: pytest.FixtureRequest
) -> None:
    s = flight(case, request)
    assert s["stopped_early"] is None
    assert s["max_position_error_after_20s_m"] <= 0.1


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_keeps_the_roll_and_pitch_limits(case: str, request: pytest.FixtureRequest) -> None:
    s = flight(case, request)
    assert s["roll_limit_kept"], s["max_abs_roll_rad"]
    assert s["pitch_limit_kept"]


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_px4s_attitude_estimate_follows_the_truth(case: str, request: pytest.FixtureRequest) -> None:
    """The companion keeps PX4's estimate inside the limits and its references
    ``PositionLoop.ref_margin_rad`` inside them, so the truth keeps the limits only while the
    estimate is closer to it than that margin: here over the spin-up and the mission. Without
    the spin-up, on v1.15.2 EKF2 missed the land detector's change to not landed
    (``EstimatorInterface::setSystemFlagData`` drops a flag update within its minimum interval
    of the last; commander publishes vehicle_status every 10 ms until takeoff) and fused zero
    velocity and zero rotation while the robot accelerated: up to 0.040 rad of roll off the
    truth, and the roll limit crossed (docs/px4.md §3)."""
    s = flight(case, request)
    margin = PositionLoop().ref_margin_rad
    assert s["max_roll_estimate_error_rad"] < margin
    assert s["max_pitch_estimate_error_rad"] < margin


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_keeps_the_yaw_rate_limit(case: str, request: pytest.FixtureRequest) -> None:
    s = flight(case, request)
    assert s["yaw_rate_limit_kept"], f"max |r| {s['max_abs_yaw_rate_rad_s']:.3f} rad/s"


@pytest.mark.parametrize("case", CASES)
def test_px4_demo_ends_with_px4_disarmed_by_the_companions_safe_stop(
    case: str, request: pytest.FixtureRequest
) -> None:
    """At the mission's end the companion's safe stop commands the disarm and PX4 confirms it:
    PX4's lockstep clock runs while the companion waits for that (it answers no ATTITUDE then)."""
    s = flight(case, request)
    stop = s["companion_stop"]
    assert stop["action"] == "disarm" and stop["confirmed"], stop
    assert any("Disarmed by external command" in ln for ln in s["px4_log"]), s["px4_log"]


def test_px4_demo_rates_preflight_sets_the_rate_loop_for_our_airframe(
    flights_1_15: dict[str, dict[str, Any]],
) -> None:
    """The rates profile's pre-flight apply sets PX4's roll/pitch K and I for our inertia and
    turns PX4's yaw-rate loop off the rotors; the check passes after it."""
    rates_1_15 = flights_1_15["rates"]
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


def test_px4_demo_reports_px4_1_13s_lockstep_refusal_of_actuator_legacy(tmp_path: Path) -> None:
    """PX4 1.13 lockstep SITL refuses SET_ACTUATOR_CONTROL_TARGET (mavlink_receiver.cpp): the demo
    says so and what to use instead, exits 3 (not flown), and does not crash."""
    code, summary, text = run_demo("v1.13.3", "actuator-legacy", 12, tmp_path)
    assert code == 3, text[-3000:]
    assert summary["flown"] is False
    assert any(
        "SET_ACTUATOR_CONTROL_TARGET not supported with lockstep enabled" in ln
        for ln in summary["px4_log_lockstep_refusal"]
    )
    assert "PX4 refused SET_ACTUATOR_CONTROL_TARGET" in text
    assert "Traceback" not in text
