"""SitlWorld's lockstep wait against a scripted companion in a thread (real pymavlink link,
real python-can unixcan hub, the emulated drives): the wait takes the answer of each
instant, counts a resend, and knows at once when the companion hangs up (no peer timeout)."""

from __future__ import annotations

import os
import threading
import time

import pytest

from can_paddles.bus import open_bus
from can_paddles.protocol import CanSimpleCodec, SetInputVel
from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig
from mavlink_bridge.profiles import RateSetpoint, SetpointProfile
from mavlink_bridge.px4_modes import HOLD, OFFBOARD
from sitl_plant.odrive.emulated import EmulatedDrivePair
from sitl_plant.px4 import Px4StandIn, Px4StandInConfig, UdpEndpointConfig
from sitl_plant.sitl.procs import free_udp_port
from sitl_plant.sitl.world import SitlWorld, WorldConfig


class ScriptedCompanion(threading.Thread):
    """Answers ``cycles`` ATTITUDEs: both drives' Set_Input_Vel (raw CANSimple frames, so every
    frame on the bus is one the test accounts for), then the setpoint. The setpoint goes last so
    that the plant's wait for it covers the wheel frames of the same answer (each channel keeps
    its order; the plant cannot order a CAN frame against a UDP datagram): the whole answer is
    in when the wait ends, whatever the threads' timing. After ``arm_at`` answers it arms and
    asks for OFFBOARD (as an operator would), so the world's lockstep engages at the physics
    epoch, not by the timing of an answer before it. At the ATTITUDE ``resend_at`` it sends
    the previous wheel command again first (as a driver's resend after a stall). Then it hangs
    up (closes its CAN connection and its MAVLink link)."""

    arm_at = 10
    on_autopilot_time = False  # True: the link keeps time by the autopilot's clock, as in lockstep

    def __init__(self, port: int, hub: str, cycles: int, resend_at: int, settled_at: int) -> None:
        super().__init__(daemon=True)
        self.port, self.hub, self.cycles, self.resend_at = port, hub, cycles, resend_at
        self.settled_at = settled_at
        self.answered = 0
        self.error: str | None = None

    @staticmethod
    def _wheels(bus, codec: CanSimpleCodec, speed_rev_s: float) -> None:
        for node in (0, 1):
            bus.send(codec.encode(node, SetInputVel(speed_rev_s)))

    def _before_setpoint(self, bus, codec: CanSimpleCodec) -> None:
        """More frames in this answer, after its wheel commands."""

    def _after(self, link: AutopilotLink, deadline: float) -> None:
        """After the last answer, before the hang-up."""

    def run(self) -> None:
        link = AutopilotLink(
            AutopilotLinkConfig(
                link=f"udpin://127.0.0.1:{self.port}",
                own_compid=191,
                profile=SetpointProfile.RATES,
                on_autopilot_time=self.on_autopilot_time,
            )
        )
        bus = open_bus(f"unixcan:{self.hub}")
        codec = CanSimpleCodec()
        try:
            if not link.wait_heartbeat(30.0):
                self.error = "no heartbeat"
                return
            link.request_streams()
            deadline = time.monotonic() + 60.0  # a dead-plant guard, not a behaviour timer
            arm = mode = None
            while self.answered < self.cycles and time.monotonic() < deadline:
                link.connection.wait_readable(0.01)
                link.service()
                # OFFBOARD, then arm (disarmed, PX4 refuses to arm in a manual mode without RC)
                if self.answered >= self.arm_at and (mode is None or (mode.done and not mode.accepted)):
                    mode = link.request_mode(OFFBOARD)
                if mode is not None and mode.accepted and (arm is None or (arm.done and not arm.accepted)):
                    arm = link.request_arm()
                for _ in link.fresh_attitude[-1:]:
                    speed = 0.01 * self.answered
                    if self.answered == self.resend_at:
                        self._wheels(bus, codec, speed - 0.01)  # the previous command again
                    self._wheels(bus, codec, speed)
                    self._before_setpoint(bus, codec)
                    link.send_setpoint(RateSetpoint(0.0, 0.0, 0.0, 0.1 + 0.001 * self.answered))
                    self.answered += 1
            self._after(link, deadline)
        finally:
            bus.shutdown()  # the hang-up the plant's hub sees
            link.close()


def test_lockstep_wait_answers_counts_a_resend_and_sees_the_hang_up():
    """Before the physics epoch the world paces in real time and the script's answers land at
    wall-clock instants (a late first answer may count as a resend there); from the epoch on
    (armed in OFFBOARD) both channels are waited for and each wait takes one whole answer. The
    claim on the resend is therefore counted from ``settled_at`` answers on. The last answer
    comes with the hang-up: neither channel is waited for after it (no peer timeout)."""
    port, hub = free_udp_port(), f"@cdr-test-world-{os.getpid()}-{time.monotonic_ns()}"
    standin = Px4StandIn(
        Px4StandInConfig(onboard_udp=UdpEndpointConfig(0, port), gcs_udp=None, estimator_settle_s=0.0)
    )
    drives = EmulatedDrivePair(open_bus(f"unixcan:{hub},listen=true"))
    world = SitlWorld(WorldConfig(lockstep=True, io_every_steps=4, peer_timeout_s=30.0), standin, drives)
    companion = ScriptedCompanion(port, hub, cycles=300, resend_at=200, settled_at=100)
    companion.start()
    t0 = time.monotonic()
    extra_settled = engaged = None
    try:
        while companion.is_alive() or time.monotonic() - t0 < 1.0:
            world.step()
            world.pace()
            if extra_settled is None and companion.answered >= companion.settled_at:
                extra_settled = world.counters.extra_wheel_frames
                engaged = (world.physics_running, world._mav_engaged, world._can_engaged)
            assert time.monotonic() - t0 < 120.0, "the world stalled"
        for _ in range(200):  # after the hang-up: nothing to wait for, real-time pacing
            world.step()
            world.pace()
        wall = time.monotonic() - t0
    finally:
        world.close()
        standin.close()
        drives.bus.shutdown()
    c = world.counters
    print(
        f"\nwaits {c.lockstep_waits}, extra wheel frames {c.extra_wheel_frames} "
        f"({extra_settled} before {companion.settled_at} answers), wall {wall:.1f} s"
    )
    assert companion.error is None and companion.answered == 300
    assert standin.counters.setpoints_received == 300  # every answer's setpoint was taken
    assert c.lockstep_waits >= 300
    assert c.lockstep_timeouts_mavlink == 0 and c.lockstep_timeouts_can == 0  # the hub saw the hang-up
    assert wall < world.config.peer_timeout_s  # not one peer timeout was waited out
    assert extra_settled is not None
    assert engaged == (True, True, True)  # armed in OFFBOARD: both channels waited for
    assert c.extra_wheel_frames - extra_settled == 2  # the one resend, on both sides
    assert not world._mav_engaged and not world._can_engaged


def test_deferred_truth_rows_are_the_same_text_and_all_on_disk_at_close(tmp_path):
    """Lockstep defers the truth log's rows to the wait; what reaches the file is the text the
    row-at-once log writes, nothing is lost at close, and no more than MAX_PENDING rows wait."""
    from sitl_plant.sitl.world import TRUTH_COLUMNS, _Truth

    rows = [[k * 0.004 + i * 1e-3 + 1.0 / 3.0 for i in range(len(TRUTH_COLUMNS))] for k in range(60)]
    now, later = _Truth(tmp_path / "now.csv"), _Truth(tmp_path / "later.csv", defer=True)
    for k, r in enumerate(rows):
        now.row(r)
        later.row(r)
        if k == 9:
            later.flush()  # the wait after an ATTITUDE
        written = len((tmp_path / "later.csv").read_text().splitlines()) - 1
        assert k + 1 - written <= _Truth.MAX_PENDING
    later.close()
    now.close()
    text = (tmp_path / "later.csv").read_text()
    assert text == (tmp_path / "now.csv").read_text()
    assert len(text.splitlines()) == 1 + len(rows)


class StoppingCompanion(ScriptedCompanion):
    """Flies ``cycles`` answers as :class:`ScriptedCompanion` (no resend), then stops as the
    companion's safe stop does: its wheels to 0 before the last set-point of that answer, so the
    world takes them at the same instant and no wheel command follows; then, at the next
    ATTITUDE, ``stop`` = "disarm": a last set-point and, once the stand-in has taken it
    (``setpoints_taken``: the ordering that let the disarm wait unread behind the wheel wait),
    the disarm; "hold": HOLD (the rates profile's stop the operator may choose). Either waits
    for PX4's HEARTBEAT to confirm it on the autopilot's time, as the companion does in lockstep."""

    on_autopilot_time = True

    def __init__(self, port: int, hub: str, stop: str, setpoints_taken) -> None:
        super().__init__(port, hub, cycles=60, resend_at=-1, settled_at=0)
        self.stop, self.setpoints_taken = stop, setpoints_taken
        self.outcome = None

    def _before_setpoint(self, bus, codec: CanSimpleCodec) -> None:
        if self.answered == self.cycles - 1:
            self._wheels(bus, codec, 0.0)  # the stop's wheels, in this answer before its set-point

    def _after(self, link: AutopilotLink, deadline: float) -> None:
        link.fresh_attitude = []  # the next ATTITUDE, not the one just answered
        while not link.fresh_attitude and time.monotonic() < deadline:
            link.connection.wait_readable(0.01)
            link.service()
        if self.stop == "disarm":
            taken = self.setpoints_taken()
            link.send_setpoint(RateSetpoint(0.0, 0.0, 0.0, 0.0))
            while self.setpoints_taken() == taken and time.monotonic() < deadline:
                time.sleep(0.001)
            self.outcome = link.disarm()
        else:
            self.outcome = link.set_hold()


@pytest.mark.parametrize("stop", ["disarm", "hold"])
def test_a_safe_stop_that_sends_no_more_wheel_commands_is_confirmed_without_a_peer_timeout(stop):
    """The companion's safe stop sends its wheels to 0 and then only MAVLink: a disarm after its
    last set-point, or HOLD. The world waits for each ATTITUDE's wheel commands; it must still
    handle that command (the disarm came after the set-point it was waiting for) and stop waiting
    once a command has taken the vehicle out of armed OFFBOARD, so that the autopilot's clock runs
    and its HEARTBEAT confirms the stop; otherwise the stop waits out the peer timeout."""
    port, hub = free_udp_port(), f"@cdr-test-world-stop-{os.getpid()}-{time.monotonic_ns()}"
    standin = Px4StandIn(
        Px4StandInConfig(onboard_udp=UdpEndpointConfig(0, port), gcs_udp=None, estimator_settle_s=0.0)
    )
    drives = EmulatedDrivePair(open_bus(f"unixcan:{hub},listen=true"))
    world = SitlWorld(WorldConfig(lockstep=True, io_every_steps=4, peer_timeout_s=30.0), standin, drives)
    companion = StoppingCompanion(port, hub, stop, lambda: standin.counters.setpoints_received)
    companion.start()
    t0 = time.monotonic()
    try:
        while companion.is_alive():
            world.step()
            world.pace()
            assert time.monotonic() - t0 < 120.0, "the world stalled"
    finally:
        world.close()
        standin.close()
        drives.bus.shutdown()
    c = world.counters
    assert companion.error is None and companion.outcome is not None
    assert world.physics_running  # the stop came in flight
    assert companion.outcome.ok, companion.outcome  # acked and confirmed by the HEARTBEAT
    assert c.lockstep_timeouts_mavlink == 0 and c.lockstep_timeouts_can == 0
    assert c.waits_ended_by_command >= 1
    if stop == "disarm":
        assert not standin.armed
    else:
        assert standin.armed and standin.mode == HOLD
