"""The companion relay on PX4's onboard link for instances above 9, whose PX4 sends to the
shared UDP 14549 (``px4-rc.mavlink``) until it hears a datagram, then answers its sender."""

from __future__ import annotations

import socket
import time

from sitl_plant.px4sitl.runner import Px4Ports
from sitl_plant.px4sitl.simulator import CompanionRelay


def test_px4s_onboard_remote_port_is_shared_above_instance_9() -> None:
    assert [Px4Ports(i).onboard_remote for i in (0, 5, 9, 10, 12, 14)] == [14540, 14545, 14549] + [14549] * 3


def test_relay_above_instance_9_knocks_until_px4_answers_and_then_forwards() -> None:
    """A fake PX4 on 14580 + 19 receives the relay's one-byte knock; what it sends back to the
    knock's address reaches the companion's port unchanged, and the relay stops knocking."""
    instance = 19  # no other test runs a PX4 with this number (their ports would clash)
    px4 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    px4.bind(("127.0.0.1", 14580 + instance))
    px4.settimeout(2.0)
    companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    companion.bind(("127.0.0.1", 0))
    companion.settimeout(2.0)
    relay = CompanionRelay(instance, companion.getsockname()[1])
    try:
        assert relay.px4_sock.getsockname()[1] != 14549
        relay.pump()
        knock, addr = px4.recvfrom(100)
        assert knock == b"\x00" and addr == relay.px4_sock.getsockname()
        px4.sendto(b"\xfd heartbeat bytes", addr)
        deadline = time.monotonic() + 2.0
        while not relay.heard_px4 and time.monotonic() < deadline:
            relay.wait_readable(0.05)
            relay.pump()
        assert companion.recv(100) == b"\xfd heartbeat bytes"
        relay._knocked_at = -1e9  # a knock would be due now, were PX4 still silent
        relay.pump()
        px4.settimeout(0.2)
        try:
            extra = px4.recv(100)
        except TimeoutError:
            extra = None
        assert extra is None
    finally:
        relay.close()
        px4.close()
        companion.close()
