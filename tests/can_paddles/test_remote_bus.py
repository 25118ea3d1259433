"""Remote CAN (python-can-remote on 127.0.0.1): in-process server, and driver <-> emulated
drives across two processes (the CLI in a subprocess, the driver here, real time).

Real-time waits poll until a condition holds or a generous deadline passes; the
assertions are on the final state, never on how long it took.
"""

from __future__ import annotations

import subprocess
import sys
import time

import can
import pytest

from can_paddles.bus import RemoteCanServer, close_bus, open_bus
from can_paddles.driver import PaddleDriver, PaddleDriverConfig
from can_paddles.protocol import AxisError, AxisState
from sitl_plant.odrive.cli import main

pytestmark = pytest.mark.realtime  # the drives in another process, on the wall clock


def wait_until(condition, driver=None, timeout_s=5.0, command=None):
    """Poll ``driver`` (and re-send ``command`` speeds) until ``condition()`` or timeout; returns it."""
    deadline = time.monotonic() + timeout_s
    while True:
        if command is not None:
            driver.set_wheel_speeds(*command)
        if driver is not None:
            driver.poll()
        if condition():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)


def test_in_process_server_bridges_clients_and_local_bus():
    with RemoteCanServer(channel="test-remote-bridge") as server:
        assert server.url.startswith("ws://127.0.0.1:") and server.port > 0
        local = open_bus(server.local_config())
        client = open_bus(server.client_config())
        try:
            client.send(can.Message(arbitration_id=0x02D, data=b"\x01\x02", is_extended_id=False))
            got = local.recv(timeout=5)
            assert got is not None and got.arbitration_id == 0x02D and bytes(got.data) == b"\x01\x02"
            local.send(can.Message(arbitration_id=0x021, data=b"\x08", is_extended_id=False))
            got = client.recv(timeout=5)
            assert got is not None and got.arbitration_id == 0x021
        finally:
            close_bus(client)
            local.shutdown()
        port = server.port
    # Stopped: the port is released and can be bound again.
    with RemoteCanServer(port=port, channel="test-remote-bridge-2") as again:
        assert again.port == port


@pytest.fixture
def drive_process():
    """The emulated pair in another process behind ``--can-server 127.0.0.1:0``."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_plant.odrive",
            "--can-server",
            "127.0.0.1:0",
            "--nodes",
            "0,1",
            "--watchdog-timeout",
            "0.5",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = proc.stdout.readline().split()
        assert first[:1] == ["CAN_SERVER_URL"], (first, proc.stderr.read() if proc.poll() is not None else "")
        assert proc.stdout.readline().startswith("READY")
        yield proc, first[1]
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()


@pytest.fixture
def remote_driver(drive_process):
    proc, url = drive_process
    assert url.startswith("ws://127.0.0.1:")
    bus = open_bus(f"remote:{url}")
    driver = PaddleDriver(bus, PaddleDriverConfig(gear_ratio=3.0, lost_timeout_s=0.5))
    yield proc, driver
    close_bus(bus)


def test_remote_tracking_watchdog_and_clear(remote_driver):
    _proc, driver = remote_driver
    driver.clear_errors()  # the watchdog is enabled: expired since power-up until fed and cleared
    driver.arm()
    assert wait_until(lambda: driver.ready(), driver, command=(4.0, -1.5))
    speeds = driver.measured_wheel_speeds_rad_s

    def tracking():
        left, right = speeds()
        return left is not None and abs(left - 4.0) < 0.04 and abs(right + 1.5) < 0.015

    assert wait_until(tracking, driver, command=(4.0, -1.5))

    # Controller goes quiet: the driver stops feeding, the drives' watchdog trips.
    def tripped():
        return all(
            driver.status(side).errors & AxisError.WATCHDOG_TIMER_EXPIRED for side in ("left", "right")
        )

    assert wait_until(tripped, driver)
    status = driver.status("left")
    assert status.axis_state == AxisState.IDLE
    assert wait_until(
        lambda: driver.status("right").disarm_reason == AxisError.WATCHDOG_TIMER_EXPIRED, driver
    )

    driver.clear_errors()  # still armed: re-arms once the errors are gone
    assert wait_until(lambda: driver.ready(), driver, command=(1.0, 1.0))
    assert wait_until(lambda: driver.status("left").active_errors == 0, driver, command=(1.0, 1.0))
    assert driver.counters.rejected == {}


def test_remote_estop_and_lost(remote_driver):
    proc, driver = remote_driver
    driver.clear_errors()  # the watchdog is enabled: expired since power-up until fed and cleared
    driver.arm()
    assert wait_until(lambda: driver.ready(), driver, command=(2.0, 2.0))
    driver.estop()
    assert wait_until(
        lambda: all(driver.status(s).errors & AxisError.ESTOP_REQUESTED for s in ("left", "right")), driver
    )
    assert driver.status("left").axis_state == AxisState.IDLE
    assert driver.lost_sides() == []

    proc.terminate()
    proc.wait(timeout=10)
    assert wait_until(lambda: len(driver.lost_sides()) == 2, driver)
    assert not driver.ready()


def test_cli_rejects_bad_arguments(capsys):
    assert main(["--can-server", "0.0.0.0:0"]) == 2
    assert "loopback" in capsys.readouterr().err
    assert main(["--can", "nonsense"]) == 2
    assert main(["--can", "no_such_interface:x"]) == 2
    with pytest.raises(SystemExit):
        main(["--can", "virtual:x", "--nodes", "1,1"])
    with pytest.raises(SystemExit):  # 0x3F is the unaddressed node id of 0.6
        main(["--can", "virtual:x", "--nodes", "0,63"])


def test_cli_on_virtual_bus_runs_and_exits(capsys):
    assert main(["--can", "virtual:test-cli", "--duration", "0.2"]) == 0
    out = capsys.readouterr()
    assert "READY nodes=0,1 bus=virtual:test-cli" in out.out
    assert "'tx':" in out.err  # counters reported on exit


def test_bench_scan_and_clear_over_the_remote_bus(drive_process):
    """``cdr-paddles`` against ``cdr-odrive-sim`` in another process, over python-can-remote
    (wall clock: a smoke test with a 2 s listening window)."""
    import io

    from can_paddles.bench_cli import main as bench_main

    _proc, url = drive_process
    out = io.StringIO()
    assert bench_main(["--can", f"remote:{url}", "clear", "--nodes", "0,1", "--timeout", "2"], out=out) == 0
    assert "node 0: active errors none" in out.getvalue()
    out = io.StringIO()
    assert bench_main(["--can", f"remote:{url}", "scan", "--timeout", "2"], out=out) == 0
    lines = out.getvalue().strip().splitlines()
    assert [line.split(":")[0] for line in lines] == ["node 0", "node 1"]
    assert all("firmware 0.6.11" in line for line in lines)
