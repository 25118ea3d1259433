"""Ctrl-C at the terminal of ``sitl-demo --px4`` in flight (SIGINT to its process group, which
the companion shares and the simulator and PX4 do not): the companion stops first, while the
simulator still steps PX4's lockstep clock, so PX4 confirms the disarm; then the simulator and
PX4 stop, and the demo says so in one line, without a traceback.

Needs ``PX4_SITL_DIR`` (skipped with the reason otherwise). PX4 instance 18 (no other module's).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from sitl_plant.px4sitl.runner import ENV_VAR, list_builds
from sitl_plant.sitl.demo import wait_for_log_line

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

VERSION = "v1.15.2"
INSTANCE = 18
#: dead-process guard only: PX4 boots and the mission starts within seconds of sim time
MISSION_WAIT_S = 300.0


def _alive(pattern: str) -> list[str]:
    out = subprocess.run(["pgrep", "-fa", pattern], capture_output=True, text=True, check=False).stdout
    return [line for line in out.splitlines() if "pgrep" not in line]


@pytest.mark.skipif(
    VERSION not in {b.version for b in list_builds()}, reason=f"no PX4 {VERSION} SITL build ({ENV_VAR})"
)
def test_ctrl_c_in_flight_on_real_px4_ends_with_px4s_disarm_confirmed(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "sitl_plant.sitl.px4_demo", "--px4", "--px4-version", VERSION]
    cmd += ["--profile", "rates", "--px4-instance", str(INSTANCE), "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, process_group=0)
    try:
        wait_for_log_line(tmp_path / "companion.log", "-> mission", proc, MISSION_WAIT_S, "no mission")
        os.killpg(proc.pid, signal.SIGINT)  # what the terminal sends its foreground group
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + signal.SIGINT.value, (out, err)
    assert "Traceback" not in out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sitl-demo --px4: interrupted; the companion stopped:"), (
        err
    )
    assert "wheels 0, drives IDLE" in lines[0] and "disarm confirmed" in lines[0]
    stop = json.loads((tmp_path / "companion_summary.json").read_text())["stop"]
    assert stop["action"] == "disarm" and stop["confirmed"] is True
    assert not _alive(f"px4 -i {INSTANCE} ") and not _alive(str(tmp_path))  # PX4 and the simulator ended
