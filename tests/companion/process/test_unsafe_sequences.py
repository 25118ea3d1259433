"""The unsafe sequences end with the vehicle disarmed or in HOLD, on the PX4 stand-in.

The companion (CompanionApp, real AutopilotLink over UDP) flies the stand-in, which runs in a
thread on its own sim clock. Assertions are about end states, never about timing: each wait
is bounded only to turn a hang into a failure.
"""

from __future__ import annotations

import threading
import time

import pytest

from companion.process.app import CompanionApp, ExitCode, State
from companion.process.cli import main
from companion.process.settings import load_settings
from mavlink_bridge.px4_modes import HOLD
from sitl_plant.px4 import (
    Px4StandIn,
    Px4StandInConfig,
    UdpEndpointConfig,
    VehicleTelemetry,
    start_realtime_thread,
)
from sitl_plant.sitl.procs import free_udp_port

pytestmark = [pytest.mark.timeout(120), pytest.mark.realtime]  # a stand-in in a real-time thread


#: What ``cdr-companion preflight --apply`` sets on a default PX4 for these profiles.
CONFIGURED = {
    **{f"PWM_MAIN_FUNC{i}": 300 + i for i in range(1, 5)},
    "COM_OBL_RC_ACT": 7,
    "COM_DISARM_PRFLT": -1.0,
    "COM_DISARM_LAND": -1.0,
    "MC_YAWRATE_K": 0.0,
    "MC_YAWRATE_FF": 0.0,
}


@pytest.fixture
def standin():
    port = free_udp_port()
    s = Px4StandIn(
        Px4StandInConfig(
            onboard_udp=UdpEndpointConfig(0, port),
            gcs_udp=None,
            px4_version=(1, 14, 0),
            param_overrides=CONFIGURED,
            estimator_settle_s=2.0,  # arming refused at first (PX4 SITL: ~25 s), then accepted
        )
    )
    thread, stop = start_realtime_thread(s, lambda _t, _r: VehicleTelemetry(x_m=3.0))
    yield s, port
    stop.set()
    thread.join(5.0)
    s.close()


def companion(port: int, *extra: str, **kw) -> CompanionApp:
    settings = load_settings(
        None,
        [
            f'mavlink.link="udpin://127.0.0.1:{port}"',
            "can.bus=none",
            'run.log=""',
            "run.arm=true",
            "run.arm_retry_s=0.2",
            "mission.name=hold",
            'mavlink.profile="actuator-set"',  # PX4 >= 1.14 (the stand-in emulates 1.14.0)
            "mission.duration_s=600",
            "control.attitude_timeout_s=2.0",  # a loaded machine must not turn these into link losses
            *extra,
        ],
    )
    return CompanionApp(settings, **kw)


def run_in_thread(app: CompanionApp) -> tuple[threading.Thread, dict]:
    result: dict = {}
    t = threading.Thread(target=lambda: result.setdefault("code", app.run()), daemon=True)
    t.start()
    return t, result


def wait_for(pred, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < end, "not reached"
        time.sleep(0.01)


def test_typo_then_arm_refused_before_anything_connects(standin, capsys):
    s, port = standin
    code = main(["--mavlink", f"udpin://127.0.0.1:{port}", "--can", "none", "--mission", "circel", "--arm"])
    assert code == 2 and "mission.name = 'circel'" in capsys.readouterr().err
    time.sleep(0.3)
    assert not s.armed and s.counters.commands_received == 0


def test_ctrl_c_in_flight_ends_disarmed(standin):
    s, port = standin
    app = companion(port)
    thread, result = run_in_thread(app)
    wait_for(lambda: app.state is State.MISSION)
    assert s.armed
    app.request_stop()  # what SIGINT / SIGTERM do
    thread.join(30.0)
    assert result["code"] == ExitCode.OK and app.state is State.STOPPED
    assert not s.armed and app.stats.stop["confirmed"] is True


def test_ctrl_c_in_flight_with_rates_and_hold_ends_in_hold(standin):
    s, port = standin
    app = companion(port, 'mavlink.profile="rates"', 'run.stop_action="hold"')
    thread, result = run_in_thread(app)
    wait_for(lambda: app.state is State.MISSION)
    app.request_stop()
    thread.join(30.0)
    assert result["code"] == ExitCode.OK
    assert s.armed and s.mode == HOLD and app.stats.stop["action"] == "hold"


def test_exception_in_the_loop_ends_disarmed(standin):
    s, port = standin
    app = companion(port)
    thread, result = run_in_thread(app)
    wait_for(lambda: app.state is State.MISSION)

    class Broken:
        def step(self, *_a):
            raise FloatingPointError("a law blew up")

    app.controller = Broken()  # type: ignore[assignment]
    thread.join(30.0)
    assert result["code"] == ExitCode.RUNTIME_FAILURE and "FloatingPointError" in app.stats.stop["reason"]
    assert not s.armed


def test_sigint_to_the_cdr_companion_process_in_flight_ends_disarmed(standin, tmp_path):
    import signal
    import subprocess
    import sys

    from mavlink_bridge.px4_modes import OFFBOARD

    s, port = standin
    summary = tmp_path / "summary.json"
    cmd = [
        sys.executable,
        "-m",
        "companion.process.cli",
        "--mavlink",
        f"udpin://127.0.0.1:{port}",
        "--can",
        "none",
        "--profile",
        "actuator-set",
        "--mission",
        "hold",
        "--duration",
        "600",
        "--arm",
        "--log",
        str(tmp_path / "flight.csv"),
        "--summary-json",
        str(summary),
        "--set",
        "control.attitude_timeout_s=2.0",
    ]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_for(lambda: s.armed and s.mode == OFFBOARD, 90.0)
        time.sleep(0.5)  # flying
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert not s.armed, out
    assert "safe stop (stop requested): no drives; autopilot disarm confirmed disarmed" in out
    assert "Traceback" not in out
