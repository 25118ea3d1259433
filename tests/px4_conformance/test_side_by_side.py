"""Side by side: real PX4 SITL and the stand-in emulating it give a client the same outcome.

Each version's real PX4 is booted once (instances 1-4; SIH on ≥ 1.14, a resting HIL feeder on
1.13.3) and the same scenario (``scenario.observe``) runs against it and against the stand-in;
each test compares one item. The real-PX4 scenarios of every version the session selected run
at once, a thread each, started by the module's first test, while the stand-in sides run in the
test thread: they mostly wait, and what they observe is measured on PX4's own clock, so running
them together (or on a loaded machine) does not change it. Needs ``PX4_SITL_DIR`` (a bundle of
builds); each version without a build is skipped with the reason. The stand-in side alone
always runs (``test_standin_*``), with the outcomes read from PX4 written in.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_plant.px4 import ftp
from sitl_plant.px4sitl.runner import ENV_VAR, list_builds

from .scenario import heartbeat_at_1hz, observe
from .support import Px4Target, StandInTarget

M = mavlink
VERSIONS = ("v1.13.3", "v1.14.0", "v1.14.3", "v1.15.2")
INSTANCE = {"v1.13.3": 1, "v1.14.0": 2, "v1.14.3": 3, "v1.15.2": 4}
BUILDS = {b.version for b in list_builds()}

pytestmark = pytest.mark.timeout(600)


def vtuple(version: str) -> tuple[int, int, int]:
    a, b, c = (int(x) for x in version.lstrip("v").split("."))
    return (a, b, c)


def _scenario(kind: str, version: str) -> dict[str, Any] | Exception:
    """One boot and one scenario; a failure is kept too, so it is not retried per test."""
    try:
        target = (
            StandInTarget(vtuple(version)) if kind == "standin" else Px4Target(version, INSTANCE[version])
        )
    except Exception as exc:
        return exc
    try:
        return observe(target, vtuple(version))
    except Exception as exc:
        return exc
    finally:
        target.close()


#: The real-PX4 scenarios, one thread each, all started together on the first test that needs
#: one (each version on its own instance): they mostly wait on PX4's clock, so they overlap.
_PX4_RUNS: dict[str, Future[dict[str, Any] | Exception]] = {}


def _start_px4_runs(versions: Iterable[str]) -> None:
    todo = [v for v in versions if v in BUILDS and v not in _PX4_RUNS]
    if not todo:
        return
    pool = ThreadPoolExecutor(max_workers=len(todo), thread_name_prefix="px4-conformance")
    for v in todo:
        _PX4_RUNS[v] = pool.submit(_scenario, "px4", v)
    pool.shutdown(wait=False)


@pytest.fixture(scope="module", autouse=True)
def _px4_runs_of_the_session(request: pytest.FixtureRequest) -> None:
    """The versions whose real PX4 this session's selected tests compare against."""
    wanted = {
        item.callspec.params["version"]
        for item in request.session.items
        if item.module is request.module
        and hasattr(item, "callspec")
        and "version" in item.callspec.params
        and not item.name.startswith("test_standin_")
    }
    request.addfinalizer(_join_px4_runs)
    _start_px4_runs(sorted(wanted))
    for v in sorted(wanted & BUILDS):  # the stand-in sides meanwhile, in this thread
        _run("standin", v)


def _join_px4_runs() -> None:
    for run in _PX4_RUNS.values():
        run.result()


@functools.cache
def _run(kind: str, version: str) -> dict[str, Any] | Exception:
    if kind == "px4":
        _start_px4_runs([version])
        return _PX4_RUNS[version].result()
    return _scenario(kind, version)


def observed(kind: str, version: str) -> dict[str, Any]:
    got = _run(kind, version)
    if isinstance(got, Exception):
        raise AssertionError(f"{kind} {version}: scenario failed: {got}") from got
    return got


def both(version: str) -> tuple[dict[str, Any], dict[str, Any]]:
    if version not in BUILDS:
        pytest.skip(f"no PX4 SITL build {version} ({ENV_VAR} unset or without it)")
    standin = observed("standin", version)
    return observed("px4", version), standin


ITEMS = (
    "boot_mode",
    "heartbeat_1hz",
    "boot_status",
    "arm_early",
    "arm_early_text",
    "ack_misaddressed",
    "ack_unknown_interval",
    "ack_heartbeat_interval",
    "ack_get_interval",
    "interval_before_ack",
    "ack_set_actuator_disarmed",
    "ftp_answered",
    "ftp_reply",
    "companion_lost_text",
    "statustext_on_onboard_link",
    "offboard_disarmed_no_setpoints",
    "hold_disarmed",
    "loss",
    "autodisarm_armed",
    "autodisarm",
)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("item", ITEMS)
def test_same_outcome(version, item):
    px4, standin = both(version)
    why = ""
    if item == "heartbeat_1hz":
        why = f" (PX4's heartbeats at {px4['heartbeat_stamps_s']} s)"
    elif item.startswith("autodisarm"):
        why = f" (PX4's messages while arming: {px4['autodisarm_texts']})"
    assert standin[item] == px4[item], f"{item}: PX4 {px4[item]!r}, stand-in {standin[item]!r}{why}"


@pytest.mark.parametrize("version", [v for v in VERSIONS if vtuple(v) >= (1, 14, 0)])
def test_same_arming_refusal_in_offboard_without_signal(version):
    px4, standin = both(version)
    for item in ("arm_offboard_no_signal", "arm_no_signal_text"):
        assert standin[item] == px4[item], f"{item}: PX4 {px4[item]!r}, stand-in {standin[item]!r}"


@pytest.mark.xfail(
    strict=True,
    reason="the stand-in emulates no RC-loss failsafe: on 1.13 it behaves as if COM_RCL_EXCEPT had "
    "its Offboard bit, where PX4 1.13.3 without RC leaves OFFBOARD for Return (NAV_RCL_ACT)",
)
def test_same_mode_in_offboard_without_rc_on_1_13():
    """1.13 state_machine_helper.cpp: OFFBOARD (disarmed, setpoints flowing) with RC never
    connected and COM_RCL_EXCEPT 0 falls to the RC-loss action; the rest of the scenario sets
    COM_RCL_EXCEPT's Offboard bit on both sides."""
    px4, standin = both("v1.13.3")
    assert standin["offboard_without_rc"] == px4["offboard_without_rc"], (
        f"PX4 {px4['offboard_without_rc']!r}, stand-in {standin['offboard_without_rc']!r}"
    )


@pytest.mark.parametrize("version", VERSIONS)
def test_same_parameters(version):
    """Names and types always; values where neither side's airframe sets them."""
    px4, standin = both(version)
    diffs = {
        n: (px4["params"][n], standin["params"][n])
        for n in px4["params"]
        if px4["params"][n] != standin["params"][n]
    }
    assert not diffs, f"(PX4, stand-in) differ: {diffs}"


@pytest.mark.parametrize("version", VERSIONS)
def test_attitude_rate_bounded_by_the_estimator(version):
    """streams/ATTITUDE.hpp: sent on attitude updates only; 500 Hz asked, ≤ the estimator's 250 Hz."""
    px4, standin = both(version)
    assert px4["attitude_hz"] <= 255.0 and standin["attitude_hz"] <= 255.0
    assert standin["attitude_hz"] >= 0.8 * px4["attitude_hz"] - 1.0


# --- the stand-in side alone, with the outcomes seen on PX4 written in --------------------------


@pytest.mark.parametrize("version", VERSIONS)
def test_standin_outcomes_as_seen_on_px4(version):
    """What the SITL builds showed (PX4-BEHAVIOUR and the side-by-side runs), on the stand-in alone."""
    s = observed("standin", version)
    v = vtuple(version)
    if v >= (1, 14, 0):
        assert s["boot_mode"] == (0x03040000, 0x1D)
        assert s["offboard_disarmed_no_setpoints"] == M.MAV_RESULT_ACCEPTED
        assert s["arm_offboard_no_signal"] == M.MAV_RESULT_TEMPORARILY_REJECTED
    else:
        assert s["boot_mode"] == (0x00010000, 0x51)
        assert s["offboard_disarmed_no_setpoints"] == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert s["heartbeat_1hz"]
    assert s["boot_status"] == (M.MAV_STATE_UNINIT if v >= (1, 15, 0) else M.MAV_STATE_STANDBY)
    assert s["arm_early"] == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert s["ack_misaddressed"] == M.MAV_RESULT_FAILED
    assert s["ack_unknown_interval"] == M.MAV_RESULT_FAILED
    assert s["ftp_answered"] and s["ftp_reply"][0] == ftp.OP_NAK
    expected_ack = None if v == (1, 14, 0) else M.MAV_RESULT_ACCEPTED
    assert s["ack_set_actuator_disarmed"] == expected_ack
    assert not s["statustext_on_onboard_link"]  # PX4 SITL's onboard link: no STATUSTEXT seen
    if v >= (1, 15, 0):
        entry, armed, in_offboard, lost, back = s["loss"]["COM_OBL_RC_ACT=0"]
        assert (entry, armed) == (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_ACCEPTED)
        assert in_offboard == (6, 0, True) and lost == (3, 0, True) and back == (6, 0, True)
    if v < (1, 14, 0):  # COM_RCL_EXCEPT = 4; the loss action Land (0) or Hold (1), then back
        for action, fallback in (("COM_OBL_ACT=0", (4, 6, True)), ("COM_OBL_ACT=1", (4, 3, True))):
            entry, armed, in_offboard, lost, back = s["loss"][action]
            assert (entry, armed) == (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_ACCEPTED)
            assert in_offboard == (6, 0, True) and lost == fallback and back == (6, 0, True)
        assert s["hold_disarmed"] == M.MAV_RESULT_ACCEPTED
    assert s["autodisarm"] == (True, False)


def test_heartbeat_judged_as_px4_schedules_it():
    """The 1 Hz judgment takes PX4's own stream schedule (a late heartbeat keeps the schedule:
    1.45 s then 0.55 s) and refuses 2 Hz, a burst on change, and too few heartbeats."""
    assert heartbeat_at_1hz([0.0, 1.0, 2.0, 3.0, 4.0])
    assert heartbeat_at_1hz([0.0, 1.0, 2.45, 3.0, 4.0, 5.0])
    assert not heartbeat_at_1hz([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    assert not heartbeat_at_1hz([0.0, 1.0, 1.1, 2.0, 3.0])
    assert not heartbeat_at_1hz([0.0, 1.0])
    assert not heartbeat_at_1hz([0.0, 2.0, 4.0, 6.0])
