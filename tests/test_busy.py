"""The ``--busy N`` processes end with the session that started them, also when it is killed."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from tests.conftest import BUSY_LOOP


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie has ended; only its parent (init here) has not reaped it yet
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] != "Z"


def test_a_busy_process_ends_when_its_session_is_killed() -> None:
    parent = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import os, subprocess, sys, time\n"
            f"p = subprocess.Popen([sys.executable, '-c', {BUSY_LOOP!r}, str(os.getpid())])\n"
            "print(p.pid, flush=True)\n"
            "time.sleep(600)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert parent.stdout is not None
    busy = int(parent.stdout.readline())
    assert _alive(busy)
    parent.kill()  # as SIGKILL or a SIGTERM pytest does not survive: no sessionfinish (also
    # before the busy process has started: it gets its parent's pid as an argument)
    parent.wait()
    deadline = time.monotonic() + 60.0  # the loop checks its parent every 200,000 iterations
    while _alive(busy) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(busy)
