"""Opening the links from the settings: one-line errors saying which side, progress while waiting."""

from __future__ import annotations

import logging
import socket

import pytest

from companion.process.app import CompanionApp, ExitCode, State
from companion.process.links import open_autopilot, open_drives
from companion.process.settings import load_settings


@pytest.fixture
def closed_tcp_port():
    """A loopback TCP port that refuses connections for the whole test: bound here and never
    listened on, so no other process (a CAN server of a test beside this one) can take it."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        yield s.getsockname()[1]


def test_unreachable_can_server_waits_with_progress_then_says_which_side(caplog, closed_tcp_port):
    caplog.set_level(logging.INFO)
    port = closed_tcp_port
    s = load_settings(None, [f'can.bus="remote:ws://127.0.0.1:{port}/"', "run.connect_timeout_s=12"])
    t = [0.0]

    def sleep(dt):
        t[0] += dt

    log = logging.getLogger("test.links")
    with pytest.raises(OSError) as e:
        open_drives(s, clock=lambda: t[0], log=log, sleep=sleep)
    msg = str(e.value)
    assert msg.startswith(f"CAN bus remote:ws://127.0.0.1:{port}/: cannot open it") and "\n" not in msg
    assert "--can-server" in msg and "after 12 s" in msg
    assert caplog.text.count("waiting for the CAN bus") == 2  # at 5 s and 10 s


def test_mavlink_link_that_cannot_open_says_so():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        s = load_settings(None, [f'mavlink.link="udpin://127.0.0.1:{port}"'])
        with pytest.raises(OSError, match=f"MAVLink link udpin://127.0.0.1:{port}: cannot open it"):
            open_autopilot(s)


def test_app_run_reports_an_unopenable_link_as_a_runtime_failure(closed_tcp_port):
    port = closed_tcp_port
    s = load_settings(
        None,
        [
            'mavlink.link="udpin://127.0.0.1:0"',
            f'can.bus="remote:ws://127.0.0.1:{port}/"',
            "run.connect_timeout_s=0.1",
            'run.log=""',
        ],
    )
    app = CompanionApp(s)
    assert app.run() == ExitCode.RUNTIME_FAILURE
    assert app.state is State.STOPPED and "CAN bus" in app.stats.failures[0]
