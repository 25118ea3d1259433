"""CompanionApp driven directly: a fake PX4 link, fake drives and a fake clock (tests/.../conftest.py).

Every wait advances the fake clock by one 4 ms period, so each test runs a few thousand cycles
of the real state machine and controller in well under a second, independent of the machine.
"""

from __future__ import annotations

import itertools
import logging

import pytest
from pymavlink.dialects.v20 import common as M

from can_paddles.protocol import AxisError
from companion.process.app import ExitCode, State, stop_action
from mavlink_bridge.profiles import RateSetpoint, RotorSetpoint, SetpointProfile
from mavlink_bridge.px4_modes import HOLD, OFFBOARD

pytestmark = pytest.mark.timeout(20)


def in_mission(r):
    return r.app.state is State.MISSION


def stopped(r):
    return r.app.state is State.STOPPED


def streaming_for(seconds):
    start = {}

    def pred(r):
        if r.app.state is not State.STREAMING:
            return False
        start.setdefault("t", r.link.t_ap)
        return r.link.t_ap - start["t"] >= seconds

    return pred


def test_operator_flight_every_set_up_state_then_disarm_at_mission_end(rig_factory):
    r = rig_factory()
    assert r.app.setup()
    assert r.states() == ["wait-autopilot", "configure-streams", "check-drives", "streaming"]
    assert r.drives.events == ["check_firmware", "arm"]
    r.run_until(streaming_for(0.5))
    assert r.link.setpoints and all(sp == RotorSetpoint((0.0,) * 4) for _t, _s, sp in r.link.setpoints)
    r.link.operator_enters_offboard()
    r.run_until(in_mission)
    r.run_until(stopped)
    assert r.states()[-3:] == ["mission", "stopping", "stopped"]
    assert r.app._exit_code is ExitCode.OK and r.app.stats.mission_cycles >= 240
    assert not r.link.armed and r.link.commands[-1][1] == "disarm"  # actuator-legacy: disarm, not HOLD
    assert r.drives.events[-1] == "idle" and r.drives.wheel_commands[-1] == (0.0, 0.0)
    assert r.app.stats.stop["confirmed"] is True


def test_run_arm_enters_offboard_first_then_arms_retrying_with_px4s_reason(rig_factory, caplog):
    caplog.set_level(logging.INFO, "cdr.companion")
    r = rig_factory(["run.arm=true", "run.arm_retry_s=0.2"], arm_refusals=3)
    assert r.app.setup()
    r.run_until(in_mission)
    kinds = [c for _t, c in r.link.commands]
    assert kinds[0] == "mode OFFBOARD" and kinds[1:5] == ["arm"] * 4  # OFFBOARD first (PX4 >= 1.14)
    assert r.link.commands[1][0] - r.link.commands[0][0] < 0.01  # ARM right after OFFBOARD's ack
    assert "Arming denied: Resolve system health failures first" in caplog.text
    assert "TEMPORARILY_REJECTED" in caplog.text
    t_arm = [t for t, c in r.link.commands if c == "arm"]
    assert all(b - a >= 0.2 - 1e-9 for a, b in itertools.pairwise(t_arm))
    # setpoints streamed all along: PX4 needs the signal to arm in OFFBOARD
    assert max(b[0] - a[0] for a, b in zip(r.link.setpoints, r.link.setpoints[1:], strict=False)) < 0.01


def test_an_accepted_arm_is_not_sent_again_before_px4s_heartbeat_can_show_it(rig_factory):
    """PX4 reports armed in its 1 Hz HEARTBEAT: after an ACCEPTED arm the companion waits for
    it (one request per run.arm_retry_s), not one more ARM per control cycle until it comes."""
    r = rig_factory(["run.arm=true"], heartbeat_period_s=1.0)
    assert r.app.setup()
    r.run_until(in_mission)
    kinds = [c for _t, c in r.link.commands]
    assert kinds == ["mode OFFBOARD", "arm"], kinds
    assert r.app.stats.arm_requests == 2


def test_arming_that_never_succeeds_ends_in_a_safe_stop(rig_factory):
    r = rig_factory(["run.arm=true", "run.arm_timeout_s=2.0"], arm_refusals=10**6)
    assert r.app.setup()
    r.run_until(stopped)
    assert r.app._exit_code is ExitCode.RUNTIME_FAILURE
    assert "not accepted within 2 s" in r.app.stats.failures[-1]
    assert "TEMPORARILY_REJECTED" in r.app.stats.failures[-1]
    assert not r.link.armed and r.drives.events[-1] == "idle"


def test_link_loss_sends_nothing_then_hold_before_idle_and_waits_for_the_operator(rig_factory):
    r = rig_factory(["mission.duration_s=30"])
    assert r.app.setup()
    r.run_until(streaming_for(0.5))
    r.link.operator_enters_offboard()
    r.run_until(in_mission)
    n_before = len(r.link.setpoints)
    r.link.telemetry = False  # downlink silent: PX4 still runs, the companion sees nothing
    r.run_until(lambda r: r.app.state is State.LINK_LOST)
    assert 0.1 <= r.clock.t - r.app._last_att_wall <= 0.11
    assert r.drives.wheel_commands[-1] == (0.0, 0.0)
    for _ in range(400):  # 1.6 s: PX4's offboard-loss failsafe fires
        r.app.step()
    assert r.link.failsafe and r.link.mode != OFFBOARD
    assert len(r.link.setpoints) == n_before  # nothing sent while the link is lost
    r.link.telemetry = True
    r.run_until(lambda r: r.app.state is State.STREAMING)
    # HOLD was commanded before any setpoint flowed again, so PX4 did not return to OFFBOARD itself
    t_hold = next(t for t, c in r.link.commands if c == "mode AUTO.LOITER")
    assert all(t > t_hold for t, _s, _sp in r.link.setpoints[n_before:])
    for _ in range(500):
        r.app.step()
    assert r.link.mode == HOLD and r.app.state is State.STREAMING and r.link.armed
    assert "offboard" not in " ".join(s for _t, s, _sp in r.link.setpoints[n_before:]).lower()
    r.link.operator_enters_offboard()  # the explicit re-entry
    assert r.link.keepalive_restarts == 1
    r.run_until(in_mission)
    assert r.app.stats.stale_events == 1
    # each mission entry restarts the offboard keep-alive's schedule with its first set-point
    assert r.link.keepalive_restarts == 2


def test_autopilot_clock_ignores_a_wall_clock_stall_but_not_an_autopilot_time_gap(rig_factory):
    r = rig_factory(['control.clock="autopilot"', "mission.duration_s=30", "run.dead_peer_timeout_s=2.0"])
    assert r.app.setup()
    r.run_until(streaming_for(0.5))
    r.link.operator_enters_offboard()
    r.run_until(in_mission)
    # the plant (the clock) pauses: wall time runs, autopilot time does not, nothing arrives
    r.link.autopilot_clock_runs = r.link.telemetry = r.link.heartbeat = False
    for _ in range(250):  # 1 s of wall time, below the dead-peer limit
        r.app.step()
    assert r.app.state is State.MISSION
    r.link.autopilot_clock_runs = r.link.telemetry = r.link.heartbeat = True
    for _ in range(50):
        r.app.step()
    assert r.app.state is State.MISSION and r.app.stats.stale_events == 0
    # a gap of 0.2 s in the autopilot's own time is a loss
    r.link.t_ap += 0.2
    r.app.step()
    assert r.app.state is State.LINK_LOST
    assert r.app.stats.stale_events == 1


def test_autopilot_clock_dead_peer_after_the_wall_clock_limit(rig_factory):
    r = rig_factory(['control.clock="autopilot"', "mission.duration_s=30", "run.dead_peer_timeout_s=2.0"])
    assert r.app.setup()
    r.run_until(streaming_for(0.5))
    r.link.autopilot_clock_runs = r.link.telemetry = r.link.heartbeat = False
    steps = 0
    while r.app.state is not State.LINK_LOST:
        r.app.step()
        steps += 1
    assert 2.0 <= steps * 0.004 <= 2.01


def test_drive_fault_stops_both_wheels_keeps_rotors_and_clears_on_request(rig_factory):
    r = rig_factory(["mission.duration_s=30"])
    assert r.app.setup()
    r.run_until(streaming_for(0.5))
    r.link.operator_enters_offboard()
    r.run_until(in_mission)
    r.drives.axis_error["left"] = 0x800  # e.g. an encoder error
    n = len(r.link.setpoints)
    for _ in range(50):
        r.app.step()
    assert r.app.stats.drive_faults == 1 and r.app.state is State.MISSION
    assert r.drives.wheel_commands[-1] == (0.0, 0.0)
    assert len(r.link.setpoints) == n + 50  # the rotors keep holding attitude
    assert r.app.stats.drive_fault_events[0]["axis_error"]["left"] == 0x800
    r.app.request_clear_drive_errors()
    r.app.step()
    assert r.drives.events[-1] == "clear" and r.app.stats.drive_clear_requests == 1
    r.drives.lost = ["right"]
    for _ in range(10):
        r.app.step()
    assert r.app.stats.drive_faults == 2
    r.drives.lost = []
    for _ in range(10):
        r.app.step()
    assert r.app._drive_fault_reported is False


def test_latched_watchdog_alone_is_cleared_once_at_start(rig_factory):
    r = rig_factory()
    r.drives.axis_error["left"] = int(AxisError.WATCHDOG_TIMER_EXPIRED)
    assert r.app.setup()
    assert r.drives.events == ["check_firmware", "arm", "clear"]


def test_drives_not_ready_refuse_to_fly(rig_factory):
    r = rig_factory(["can.ready_timeout_s=0.2"])
    r.drives.is_ready = False
    assert not r.app.setup()
    assert r.app.state is State.STOPPED and r.app._exit_code is ExitCode.RUNTIME_FAILURE
    assert "paddle drives not ready within 0.2 s" in r.app.stats.failures[0]
    assert r.link.setpoints == []


def test_prearm_refusal_one_line_per_failure_and_nothing_moves(rig_factory, caplog):
    caplog.set_level(logging.INFO, "cdr.companion")
    seen = []

    def check(link, profile):
        seen.append((link, profile))
        return ["COM_OBL_RC_ACT = 5: set 7 (Disarm)", "COM_DISARM_PRFLT = 10: set -1"]

    r = rig_factory(["run.arm=true"], prearm_check=check)
    assert not r.app.setup()
    assert seen == [(r.link, SetpointProfile.ACTUATOR_LEGACY)]
    assert "pre-arm check: COM_OBL_RC_ACT = 5: set 7 (Disarm)" in caplog.text
    assert "pre-arm check: COM_DISARM_PRFLT = 10: set -1" in caplog.text
    assert r.link.setpoints == [] and not r.link.armed and "arm" not in [c for _t, c in r.link.commands]
    assert r.app._exit_code is ExitCode.RUNTIME_FAILURE


def test_prearm_pass_flies(rig_factory):
    r = rig_factory(["run.arm=true"], prearm_check=lambda link, profile: [])
    assert r.app.setup()
    r.run_until(in_mission)


def test_delivered_attitude_rate_below_the_control_rate_is_refused(rig_factory):
    r = rig_factory(attitude_rate_hz=200.0)  # requested 250, 0.9 x 250 = 225 needed
    assert not r.app.setup()
    assert "ATTITUDE delivered at 200.0 Hz for a 250 Hz request, below 225.0 Hz" in r.app.stats.failures[0]
    r = rig_factory(attitude_rate_hz=240.0)  # what PX4 v1.15.2 SITL delivers for 250 Hz
    assert r.app.setup() and r.app.stats.attitude_rate_hz == 240.0


def test_stream_request_refused_stops(rig_factory):
    r = rig_factory(stream_result=M.MAV_RESULT_FAILED)
    assert not r.app.setup()
    assert "stream request for message 30 at 250 Hz: FAILED" in r.app.stats.failures[0]


def test_no_autopilot_waits_with_progress_lines_then_fails(rig_factory, caplog):
    caplog.set_level(logging.INFO, "cdr.companion")
    r = rig_factory(["run.connect_timeout_s=12"], heartbeat=False)
    assert not r.app.setup()
    assert caplog.text.count("waiting for the autopilot's heartbeat") == 2
    assert "within 12 s (run.connect_timeout_s)" in r.app.stats.failures[0]
    assert r.app.stats.stop["autopilot"].startswith("never connected")


@pytest.mark.parametrize("where", ["streaming", "arming", "mission", "link-lost"])
def test_stop_request_from_each_state_disarms_and_idles_the_drives(rig_factory, where):
    r = rig_factory(["mission.duration_s=30", "run.arm=true"], arm_refusals=10**6 if where == "arming" else 0)
    assert r.app.setup()
    r.run_until(lambda r: r.app.state.value == ("mission" if where == "link-lost" else where))
    if where == "arming":
        r.link.armed = True  # armed outside the companion: the stop must still disarm
        r.link.service()
    if where == "link-lost":
        r.link.telemetry = False
        r.run_until(lambda r: r.app.state is State.LINK_LOST)
    r.app.request_stop()
    assert r.app.loop() == ExitCode.OK
    assert r.app.state is State.STOPPED and not r.link.armed
    assert r.drives.events[-1] == "idle"
    assert r.app.stats.stop["reason"] == "stop requested"


def test_exception_in_the_loop_ends_disarmed_with_exit_1(rig_factory):
    r = rig_factory(["mission.duration_s=30", "run.arm=true"])
    assert r.app.setup()
    r.run_until(in_mission)

    class Boom:
        def step(self, *_a):
            raise ZeroDivisionError("float division by zero")

    r.app.controller = Boom()  # type: ignore[assignment]
    assert r.app.loop() == ExitCode.RUNTIME_FAILURE
    assert not r.link.armed and r.drives.events[-1] == "idle"
    assert "ZeroDivisionError" in r.app.stats.stop["reason"]


def test_rates_profile_holds_when_chosen_and_actuator_set_idles_before_disarm(rig_factory):
    r = rig_factory(['mavlink.profile="rates"', 'run.stop_action="hold"', "run.arm=true"])
    assert r.app.setup()
    r.run_until(stopped)
    assert r.link.armed and r.link.mode == HOLD and r.app.stats.stop["action"] == "hold"
    assert isinstance(r.link.setpoints[-1][2], RateSetpoint)
    r = rig_factory(['mavlink.profile="actuator-set"', "run.arm=true"])
    assert r.app.setup()
    r.run_until(stopped)
    assert not r.link.armed and r.link.setpoints[-1][2] == RotorSetpoint((0.0,) * 4)


def test_hold_refused_falls_back_to_disarm(rig_factory):
    r = rig_factory(['mavlink.profile="rates"', 'run.stop_action="hold"', "run.arm=true"])
    assert r.app.setup()
    r.run_until(in_mission)
    r.link.hold_result = M.MAV_RESULT_DENIED
    r.run_until(stopped)
    assert not r.link.armed and r.app.stats.stop["action"] == "disarm"


def test_stop_action_per_profile():
    assert stop_action(SetpointProfile.ACTUATOR_SET, "hold") == "disarm"
    assert stop_action(SetpointProfile.ACTUATOR_LEGACY, "hold") == "disarm"
    assert stop_action(SetpointProfile.RATES, "hold") == "hold"
    assert stop_action(SetpointProfile.RATES, "disarm") == "disarm"


def test_autopilot_leaving_offboard_needs_an_explicit_reentry(rig_factory):
    r = rig_factory(["mission.duration_s=30"])
    assert r.app.setup()
    r.run_until(streaming_for(0.5))
    r.link.operator_enters_offboard()
    r.run_until(in_mission)
    r.link.request_mode(HOLD)  # e.g. the operator's ground station
    r.app.step()
    assert r.app.state is State.STREAMING and r.drives.wheel_commands[-1] == (0.0, 0.0)
    r.link.request_mode(OFFBOARD)
    r.run_until(in_mission)


def test_a_companion_started_while_armed_in_offboard_does_not_fly_by_itself(rig_factory):
    """A restart after a crash: the vehicle is still armed in OFFBOARD (or PX4 returns there
    as soon as the new process's idle setpoints flow). The new companion
    commands HOLD before its first setpoint (PX4 would otherwise return to OFFBOARD by itself),
    streams idle and starts the mission only on the operator's explicit re-entry."""
    r = rig_factory(["mission.duration_s=30"])
    r.link.armed, r.link.mode, r.link.intention = True, OFFBOARD, OFFBOARD
    r.link.last_setpoint_ap = r.link.t_ap
    assert r.app.setup()
    assert r.app.state is State.LINK_LOST  # HOLD before any setpoint
    r.run_until(streaming_for(2.0))
    assert r.link.armed and r.link.mode == HOLD and r.app.stats.mission_cycles == 0
    # no setpoint while PX4 could still return to OFFBOARD by itself; idle ones once in HOLD
    assert r.link.setpoints and all(m == f"armed {HOLD}" for _t, m, _sp in r.link.setpoints)
    assert all(sp == RotorSetpoint((0.0,) * 4) for _t, _m, sp in r.link.setpoints)
    assert all(w == (0.0, 0.0) for w in r.drives.wheel_commands)
    r.link.request_mode(OFFBOARD)  # the operator's explicit re-entry
    r.run_until(in_mission)


def test_stale_position_in_a_position_mission_is_a_link_loss(rig_factory):
    r = rig_factory(["mission.duration_s=30"])
    assert r.app.setup()
    r.run_until(streaming_for(0.5))
    r.link.operator_enters_offboard()
    r.run_until(in_mission)

    saved, orig_service = r.link.position, r.link.service
    assert saved is not None

    def service():  # attitude continues, the position stream stops updating
        out = orig_service()
        r.link.position = saved
        return out

    r.link.service = service  # type: ignore[method-assign]
    steps = 0
    while r.app.state is State.MISSION:
        r.app.step()
        steps += 1
    assert r.app.state is State.LINK_LOST and r.app.stats.stale_events == 1
    assert abs(steps * 0.004 - 0.5) <= 0.01  # control.position_timeout_s, autopilot time


def test_drive_clock_is_the_autopilots_time_in_lockstep(rig_factory):
    r = rig_factory(['control.clock="autopilot"'])
    clock = r.app.drive_clock()
    assert clock() == 0.0  # nothing received yet
    r.link.service()
    assert clock() == r.link.t_ap
    r.clock.t += 5.0  # wall time alone does not move the drives' timers
    assert clock() == r.link.t_ap
    w = rig_factory()
    assert w.app.drive_clock() is w.clock


def test_status_line_every_period_of_mission_time(rig_factory, caplog):
    caplog.set_level(logging.INFO, "cdr.companion")
    r = rig_factory(["run.arm=true", "mission.duration_s=2.5", "run.status_period_s=1.0"])
    assert r.app.setup()
    r.run_until(stopped)
    lines = [m for m in caplog.messages if m.startswith("t ") and " mission pos_err " in m]
    assert [line.split()[1] for line in lines] == ["0.0", "1.0", "2.0"]
    assert "deadline misses" in lines[0]


def test_spinup_holds_the_start_pose_then_the_mission_clock_starts(rig_factory):
    """``mission.spinup_s`` of autopilot time under flight control at the start pose before
    the mission's reference (here the circle, whose start is 2.8 m away) begins at t = 0."""
    r = rig_factory(["mission.name=circle", "mission.duration_s=0.5", "mission.spinup_s=1.5"])
    assert r.app.setup()
    r.run_until(streaming_for(0.5))
    r.link.operator_enters_offboard()
    r.run_until(in_mission)
    targets = []

    class Recorder:  # the controller, with the targets it is given recorded
        def __init__(self, inner):
            self.inner = inner

        def step(self, vs, target, dt):
            targets.append((r.link.t_ap, target))
            return self.inner.step(vs, target, dt)

    r.app.controller = Recorder(r.app.controller)  # type: ignore[assignment]
    r.run_until(stopped)
    st = r.app.stats
    assert st.mission_start_autopilot_s - st.spinup_start_autopilot_s == pytest.approx(1.5)
    start = targets[0][1]
    hold = [tg for t, tg in targets if t < st.mission_start_autopilot_s - 1e-6]
    flown = [tg for t, tg in targets if t >= st.mission_start_autopilot_s - 1e-6]
    assert len(hold) == pytest.approx(1.5 / 0.004, abs=2) and all(tg == start for tg in hold)
    assert (start.vx_m_s, start.vy_m_s) == (0.0, 0.0)
    assert flown and flown[0] != start and abs(flown[0].y_m + 10.0) < 1e-9  # circle(0) = (0, -10)
    assert len(flown) == pytest.approx(0.5 / 0.004, abs=2)


def test_no_spinup_starts_the_mission_at_once(rig_factory):
    r = rig_factory(["mission.spinup_s=0", "run.arm=true"])
    assert r.app.setup()
    r.run_until(stopped)
    assert r.app.stats.mission_start_autopilot_s == r.app.stats.spinup_start_autopilot_s


def test_link_loss_outside_offboard_resumes_idle_without_hold(rig_factory):
    r = rig_factory(["mission.duration_s=30"])
    assert r.app.setup()
    r.run_until(streaming_for(0.5))
    assert r.link.request_arm().accepted  # the operator arms first (in HOLD), as MAVSDK's arm() does
    r.link.telemetry = False
    r.run_until(lambda r: r.app.state is State.LINK_LOST)
    r.link.telemetry = True
    r.app.step()
    assert r.app.state is State.STREAMING and "mode AUTO.LOITER" not in [c for _t, c in r.link.commands]


def test_stop_request_while_waiting_for_the_autopilot_exits_0(rig_factory):
    r = rig_factory(heartbeat=False)
    r.link.on_tick = lambda link: r.app.request_stop() if r.clock.t > 102.0 else None
    assert not r.app.setup()
    assert r.app._exit_code is ExitCode.OK and r.app.stats.stop["reason"] == "stop requested during set-up"
    assert r.clock.t < 104.0


def test_run_arm_reenters_after_leaving_offboard_with_a_fresh_arming_timeout(rig_factory):
    r = rig_factory(["run.arm=true", "mission.duration_s=30", "run.arm_timeout_s=2.0"])
    assert r.app.setup()
    r.run_until(in_mission)
    for _ in range(1000):  # 4 s of mission, longer than run.arm_timeout_s
        r.app.step()
    r.link.request_mode(HOLD)  # the ground station takes it out of OFFBOARD
    r.app.step()
    assert r.app.state is State.STREAMING
    r.run_until(in_mission)  # the companion re-enters by itself (run.arm), no timeout
    assert r.app.stats.failures == []


def test_a_drive_on_unsupported_firmware_is_refused_before_anything_moves(rig_factory):
    """A 0.5.x drive (no Get_Version answer) ends the start-up before any drive is armed."""
    r = rig_factory([])
    r.drives.firmware_refusals = ["left paddle drive (node 0): no reply to Get_Version"]
    assert not r.app.setup()
    assert "check_firmware" in r.drives.events and "arm" not in r.drives.events
    assert "Get_Version" in r.app.stats.failures[-1]
    assert not r.link.armed
