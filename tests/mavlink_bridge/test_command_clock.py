"""The companion's command windows on the autopilot's time (``on_autopilot_time``, set by
``control.clock = autopilot`` in lockstep): a loaded machine slows the plant and with it the
autopilot's clock, and PX4 confirms a disarm only with its next 1 Hz HEARTBEAT on that clock.
The parameter reads (``ParamClient``) and the version read of the pre-flight check run on the
same clock: PX4 answers them on its clock too, and an answer late on the wall clock must not
make a parameter look absent."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as M

from companion.process.preflight import read_version
from mavlink_bridge.autopilot import ONBOARD_COMPUTER_COMPID, AutopilotLink, AutopilotLinkConfig
from mavlink_bridge.connection import MavConnection, SourceFilter
from mavlink_bridge.params import REAL32, ParamClient, param_name

VERSION_ID = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION


class _SlowAutopilot:
    """A PX4-like peer on an injected wall clock: every read advances the wall clock by 10 ms
    and the autopilot's clock by ``speed`` times that (ATTITUDE every 4 ms and HEARTBEAT every
    1 s of autopilot time); it acks each COMMAND_LONG ACCEPTED and disarms on ARM_DISARM 0.
    It answers a PARAM_REQUEST_READ of a name in ``params`` and a request for AUTOPILOT_VERSION
    ``answer_delay_ms`` of its time later (PX4's parameter and command handlers run on its
    clock), and a read of any other name never."""

    is_datagram = True
    write_errors = 0

    def __init__(self, speed: float, answer_delay_ms: float = 20.0) -> None:
        self.speed = speed
        self.answer_delay_ms = answer_delay_ms
        self.params = {"COM_DISARM_PRFLT": 10.0}
        self.reads: list[str] = []
        self._answers: list[tuple[float, bytes]] = []
        self.wall_s = 0.0
        self.time_ms = 10_000.0
        self.armed = True
        self._next_att_ms = self.time_ms
        self._next_hb_ms = self.time_ms
        self._acks: list[int] = []
        self._px4 = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self._rx = M.MAVLink(None)

    def clock(self) -> float:
        return self.wall_s

    def write(self, data: bytes) -> None:
        px4, due = self._px4, self.time_ms + self.answer_delay_ms
        for msg in self._rx.parse_buffer(bytes(data)) or []:
            if msg.get_type() == "COMMAND_LONG":
                if msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 == 0.0:
                    self.armed = False
                if msg.command == M.MAV_CMD_REQUEST_MESSAGE and msg.param1 == VERSION_ID:
                    version = (1 << 24) | (15 << 16) | (2 << 8) | 0xFF  # 1.15.2
                    frame = px4.autopilot_version_encode(0, version, 0, 0, 0, *[[0] * 8] * 3, 0, 0, 0)
                    self._answers.append((due, frame.pack(px4)))
                self._acks.append(msg.command)
            elif msg.get_type() == "PARAM_REQUEST_READ":
                name = param_name(msg.param_id)
                self.reads.append(name)
                if name in self.params:
                    frame = px4.param_value_encode(name.encode(), self.params[name], REAL32, 1, 0)
                    self._answers.append((due, frame.pack(px4)))

    def read(self) -> list[bytes]:
        self.wall_s += 0.01
        self.time_ms += 10.0 * self.speed
        px4, out = self._px4, []
        for command in self._acks:
            out.append(px4.command_ack_encode(command, M.MAV_RESULT_ACCEPTED).pack(px4))
        self._acks = []
        out += [frame for due, frame in self._answers if due <= self.time_ms]
        self._answers = [(due, frame) for due, frame in self._answers if due > self.time_ms]
        while self._next_att_ms <= self.time_ms:
            out.append(px4.attitude_encode(int(self._next_att_ms), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(px4))
            self._next_att_ms += 4.0
        while self._next_hb_ms <= self.time_ms:
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            out.append(px4.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, 0, 4).pack(px4))
            self._next_hb_ms += 1000.0
        return [bytes(b) for b in out]

    def fileno_list(self) -> list[int]:
        return []

    def close(self) -> None:
        pass


def _link(peer: _SlowAutopilot, on_autopilot_time: bool) -> AutopilotLink:
    config = AutopilotLinkConfig(
        link="udpin://127.0.0.1:0",
        state_confirm_timeout_s=2.5,
        on_autopilot_time=on_autopilot_time,
        dead_peer_timeout_s=10.0,
    )
    conn = MavConnection(peer, 1, ONBOARD_COMPUTER_COMPID, SourceFilter(1, 1))
    link = AutopilotLink(config, connection=conn, clock=peer.clock)
    assert link.wait_until(lambda: link.state is not None and link.state.armed, 1.0)
    return link


def test_a_disarm_on_a_slow_autopilot_clock_is_confirmed_on_its_time_not_on_the_wall_clock() -> None:
    """At a fifth of real time PX4's next HEARTBEAT comes up to 5 s of wall time after the ack:
    2.5 s of the autopilot's time waits for it, 2.5 s of wall time does not."""
    peer = _SlowAutopilot(speed=0.2)
    link = _link(peer, on_autopilot_time=True)
    t_ap0, t_wall0 = link.autopilot_time_s, peer.wall_s
    out = link.disarm()
    assert out.result == M.MAV_RESULT_ACCEPTED and out.state_confirmed
    assert link.autopilot_time_s is not None and t_ap0 is not None
    assert link.autopilot_time_s - t_ap0 <= 1.05  # the next heartbeat, on PX4's clock
    assert peer.wall_s - t_wall0 > 2.5  # longer than the window would have been on the wall clock

    peer = _SlowAutopilot(speed=0.2)
    link = _link(peer, on_autopilot_time=False)
    out = link.disarm()
    assert out.result == M.MAV_RESULT_ACCEPTED and not out.state_confirmed  # the wall clock's verdict


def test_a_wait_on_a_frozen_autopilot_clock_ends_after_the_dead_peer_limit() -> None:
    peer = _SlowAutopilot(speed=1.0)
    link = _link(peer, on_autopilot_time=True)
    peer.speed = 0.0  # the plant stopped: no ATTITUDE, no HEARTBEAT any more, acks still come
    t_wall0 = peer.wall_s
    out = link.disarm()
    assert out.result == M.MAV_RESULT_ACCEPTED and not out.state_confirmed
    assert 10.0 <= peer.wall_s - t_wall0 <= 10.2  # run.dead_peer_timeout_s of wall time


def test_before_the_autopilots_time_is_known_commands_run_on_the_link_clock() -> None:
    """No ATTITUDE yet (a heartbeat only): an unanswered command is resent and given up on the
    link's clock, as without the option, instead of waiting for a time that never comes."""
    peer = _SlowAutopilot(speed=1.0)
    peer._next_att_ms = float("inf")  # no samples: the autopilot's time is unknown
    link = _link(peer, on_autopilot_time=True)
    assert link.autopilot_time_s is None
    peer.write = lambda data: None  # type: ignore[method-assign]  # commands go unanswered
    t_wall0 = peer.wall_s
    out = link.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, (30.0, 4000.0))
    assert out.result is None and out.attempts == link.config.command_attempts
    budget = (
        link.config.command_attempts * link.config.command_ack_timeout_s + link.config.state_confirm_timeout_s
    )
    assert peer.wall_s - t_wall0 <= budget + 0.05


def test_a_parameter_answered_late_on_the_wall_clock_is_read_on_the_autopilots_time() -> None:
    """PX4 at a tenth of real time answers a read 0.2 s later on its clock, 2 s of wall time:
    the client's 0.5 s window per read is on PX4's clock, so the value is read at the first
    ask; on the wall clock the three asks' windows (1.5 s) pass first and the parameter is
    taken for absent."""
    peer = _SlowAutopilot(speed=0.1, answer_delay_ms=200.0)
    client = ParamClient(_link(peer, on_autopilot_time=True))
    p = client.read("COM_DISARM_PRFLT")
    assert p is not None and p.value == 10.0 and peer.reads == ["COM_DISARM_PRFLT"]

    peer = _SlowAutopilot(speed=0.1, answer_delay_ms=200.0)
    client = ParamClient(_link(peer, on_autopilot_time=False))
    assert client.read("COM_DISARM_PRFLT") is None  # the wall clock's verdict: absent
    assert peer.reads == ["COM_DISARM_PRFLT"] * 3 and "COM_DISARM_PRFLT" in client.absent


def test_a_name_the_autopilot_lacks_costs_its_time_not_the_wall_clocks() -> None:
    """Lockstep PX4 several times faster than real time: the three unanswered reads of a name
    it lacks take 1.5 s of its time, a fraction of that of wall time."""
    peer = _SlowAutopilot(speed=5.0)
    link = _link(peer, on_autopilot_time=True)
    t_ap0, t_wall0 = link.command_time(), peer.wall_s
    assert ParamClient(link).read("MAV_1_CONFIG") is None
    assert peer.reads == ["MAV_1_CONFIG"] * 3
    assert 1.5 <= link.command_time() - t_ap0 <= 1.6
    assert peer.wall_s - t_wall0 <= 0.35


def test_a_parameter_read_from_a_frozen_autopilot_ends_after_the_dead_peer_limit() -> None:
    peer = _SlowAutopilot(speed=1.0)
    link = _link(peer, on_autopilot_time=True)
    peer.speed = 0.0  # the plant stopped: PX4's clock stands, and so do its answers
    t_wall0 = peer.wall_s
    assert ParamClient(link).read("COM_DISARM_PRFLT") is None
    assert 10.0 <= peer.wall_s - t_wall0 <= 10.2  # run.dead_peer_timeout_s of wall time, once


def test_the_version_read_waits_on_the_autopilots_time() -> None:
    peer = _SlowAutopilot(speed=0.1, answer_delay_ms=200.0)  # 2 s of wall time per answer
    assert read_version(_link(peer, on_autopilot_time=True)) == (1, 15, 2)
    peer = _SlowAutopilot(speed=0.1, answer_delay_ms=200.0)
    t_wall0 = peer.wall_s
    assert read_version(_link(peer, on_autopilot_time=False), timeout_s=1.0) is None
    assert peer.wall_s - t_wall0 <= 1.05
