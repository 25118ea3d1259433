"""The PX4 group (tests/conftest.py): its tests run one after another from where its first test
stands, its modules' background runs start at its first test, and a session stopped before
they were waited for stops them. Checked on a throw-away tree of tests laid out as ours."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

CONFTEST = Path(__file__).with_name("conftest.py")

#: a module of the group with background runs: it logs each start, stop and test; its test
#: calls the start again, as the demo module's fixture does (no second start is logged)
RUNS_MODULE = """
import os

def _log(text):
    with open(os.environ["PX4_GROUP_LOG"], "a") as f:
        f.write(text + "\\n")

STARTED = []

def start_px4_runs(session):
    if not STARTED:
        STARTED.append(len(session.items))
        _log("start")

def stop_px4_runs():
    _log("stop")

def test_demo():
    start_px4_runs(None)  # as the module's fixture does: no second start
    _log("run demo")
"""


def _test(name: str, fail: bool = False) -> str:
    body = "    assert False, 'fails'\n" if fail else ""
    return (
        "import os\n\n"
        f"def test_{name}():\n"
        '    with open(os.environ["PX4_GROUP_LOG"], "a") as f:\n'
        f'        f.write("run {name}\\n")\n' + body
    )


def _tree(root: Path, conformance_fails: bool = False) -> None:
    files = {
        "tests/aaa/test_first.py": _test("first"),
        "tests/px4_conformance/test_side.py": _test("side", fail=conformance_fails),
        "tests/sitl_plant/px4/test_standin.py": _test("standin"),
        "tests/sitl_plant/px4sitl/test_demo_runs.py": RUNS_MODULE,
        "tests/sitl_plant/sitl/test_last.py": _test("last"),
    }
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    shutil.copy(CONFTEST, root / "tests" / "conftest.py")
    (root / "pytest.ini").write_text("[pytest]\naddopts = --import-mode=importlib -p no:cacheprovider\n")


def _session(root: Path, *args: str) -> list[str]:
    log = root / "log.txt"
    env = {**os.environ, "PX4_GROUP_LOG": str(log)}
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", *args, "tests"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert log.exists(), done.stdout + done.stderr
    return log.read_text().splitlines()


def test_the_group_runs_together_and_its_runs_start_at_its_first_test(tmp_path: Path) -> None:
    _tree(tmp_path)
    assert _session(tmp_path) == [
        "run first",
        "start",  # before the group's first test, not at the demo module's own
        "run side",
        "run demo",
        "run standin",  # after the group, which was split around it by path
        "run last",
        "stop",  # at the session's end; the demo module's stops only runs still going
    ]


def test_a_session_stopped_before_the_runs_were_waited_for_stops_them(tmp_path: Path) -> None:
    _tree(tmp_path, conformance_fails=True)
    assert _session(tmp_path, "-x") == ["run first", "start", "run side", "stop"]
