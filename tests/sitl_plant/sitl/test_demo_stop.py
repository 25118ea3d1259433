"""Stopping ``scripts/sitl-demo`` in flight: Ctrl-C at its terminal (SIGINT to its process group,
which the companion shares and the plant does not) or SIGTERM to the demo alone. Either way the
companion stops first, while the plant's autopilot still answers (wheels 0, disarm confirmed),
then the plant; the demo says so in one line, without a traceback. In lockstep: the plant is
the clock, so the stop does not depend on the machine's load."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from sitl_plant.sitl.demo import Terminated, stop_signals, wait_for_log_line

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

#: dead-process guard only: the companion reaches its mission in seconds of sim time
MISSION_WAIT_S = 180.0


def _start_demo(out: Path) -> subprocess.Popen[str]:
    """The demo as a terminal starts it: in its own process group (the terminal's foreground group)."""
    cmd = [
        sys.executable,
        "-m",
        "sitl_plant.sitl.demo",
        "--companion-arm",
        "--duration",
        "60",
        "--out",
        str(out),
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, process_group=0)


@pytest.mark.parametrize(
    ("how", "exit_code"),
    [("ctrl-c", 128 + signal.SIGINT.value), ("sigterm", 128 + signal.SIGTERM.value)],
)
def test_a_demo_stopped_in_flight_stops_the_companion_disarmed_then_the_plant(tmp_path, how, exit_code):
    proc = _start_demo(tmp_path)
    try:
        wait_for_log_line(tmp_path / "companion.log", "-> mission", proc, MISSION_WAIT_S, "no mission")
        if how == "ctrl-c":
            os.killpg(proc.pid, signal.SIGINT)  # what the terminal sends its foreground group
        else:
            proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == exit_code, (out, err)
    assert "Traceback" not in out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sitl-demo: interrupted; the companion stopped:"), err
    assert "wheels 0, drives IDLE" in lines[0] and "disarm confirmed" in lines[0]
    stop = json.loads((tmp_path / "companion_summary.json").read_text())["stop"]
    assert stop["action"] == "disarm" and stop["confirmed"] is True
    # the plant was stopped after the companion, cleanly: its summary is written
    plant = json.loads((tmp_path / "plant_summary.json").read_text())
    assert plant["physics_time_s"] > 0.0


def test_stop_signals_take_ctrl_c_even_when_ignored_and_restore_the_handlers() -> None:
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a background job starts
    try:
        term_before = signal.getsignal(signal.SIGTERM)
        with pytest.raises(KeyboardInterrupt) as interrupt, stop_signals():
            signal.raise_signal(signal.SIGINT)
        assert getattr(interrupt.value, "exit_code", 130) == 130
        with pytest.raises(Terminated) as term, stop_signals():
            signal.raise_signal(signal.SIGTERM)
        assert term.value.exit_code == 143
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is term_before
    finally:
        signal.signal(signal.SIGINT, before)
