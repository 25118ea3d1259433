"""Shared fixtures and options. Tests are grouped in folders that mirror the packages they test.

``--busy N`` keeps N CPU-bound processes spinning for the whole session, to run the suite
as on a loaded machine (``scripts/test-under-load N`` does the same from the shell).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import pytest

from sitl_plant.sitl.procs import free_udp_port

_BUSY: list[subprocess.Popen] = []

#: A busy process (``python -c BUSY_LOOP PARENT_PID``): spins, and ends once its parent (the
#: pytest session) has gone, also when that was killed before it could stop its busy processes
#: (or before this one started: the parent's pid comes as an argument).
BUSY_LOOP = (
    "import os, sys\n"
    "parent = int(sys.argv[1])\n"
    "while os.getppid() == parent:\n"
    "    for _ in range(200_000):\n"
    "        pass\n"
)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--busy",
        type=int,
        default=0,
        metavar="N",
        help="keep N busy (CPU-bound) processes running during the session",
    )


def pytest_configure(config: pytest.Config) -> None:
    """Give the session its own base temporary directory. pytest's default one,
    /tmp/pytest-of-USER/pytest-N, keeps only the newest three sessions of that user and
    removes older ones when a session starts: on a machine where several suites run under
    one user, a session that starts would delete the files of a SITL test still running
    (its truth log, its processes' logs). ``--basetemp`` still wins."""
    if config.option.basetemp is None and not hasattr(config, "workerinput"):
        config.option.basetemp = tempfile.mkdtemp(prefix="cdr-pytest-")


#: Test folders that run real PX4 SITL builds. With pytest-xdist (``scripts/test`` runs
#: ``-n 2×cores --dist loadgroup``) they share one group, so one worker runs them one module after
#: another: each assigns its PX4 instances (ports) knowing only its own.
PX4_TEST_DIRS = ("tests/px4_conformance/", "tests/sitl_plant/px4sitl/")

#: PX4 SITL modules that fly PX4 in lockstep only: PX4 runs on the simulator's clock, the
#: companion on PX4's, and the judge reads the plant's truth on the mission's sim time. They
#: run with the tests on simulated clocks, each in its own group (PX4 instances 12, 13 and 15-18,
#: which no other module uses), and first: their flights take the longest.
PX4_LOCKSTEP_MODULES = (
    "tests/sitl_plant/px4sitl/test_px4_demo.py",
    "tests/sitl_plant/px4sitl/test_px4_demo_stop.py",
)


def xdist_group_of(nodeid: str) -> tuple[str, bool]:
    """(pytest-xdist group, runs on the wall clock) of a test."""
    path = nodeid.split("::", 1)[0]
    if path in PX4_LOCKSTEP_MODULES:
        return path, False
    if path.startswith(PX4_TEST_DIRS):
        return "px4-sitl", True
    return path, False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group the tests for pytest-xdist's ``loadgroup``: a module's tests stay together (its
    module-scoped fixtures run once), and the other PX4 SITL modules form one group, marked
    ``realtime``: PX4 SIH runs on the wall clock (the short lockstep checks there stay with
    it: ``test_simulator`` flies PX4 instance 8 as ``test_runner``'s SIH run does). On a
    pytest-xdist worker the lockstep PX4 modules come first, then the groups by
    their number of tests, largest first, as pytest-xdist orders them by default
    (``scripts/test`` keeps this order with ``--no-loadscope-reorder``)."""
    groups: dict[str, list[pytest.Item]] = {}
    for item in items:
        group, realtime = xdist_group_of(item.nodeid)
        item.add_marker(pytest.mark.xdist_group(group))
        if realtime:
            item.add_marker(pytest.mark.realtime)
        groups.setdefault(group, []).append(item)
    if hasattr(config, "workerinput"):
        order = xdist_order({group: len(members) for group, members in groups.items()})
        items[:] = [item for group in order for item in groups[group]]


def xdist_order(sizes: dict[str, int]) -> list[str]:
    """The groups (name -> number of tests, in collection order) in the order the workers
    take them: the lockstep PX4 modules first, then the largest first; ties keep their order."""
    return sorted(sizes, key=lambda g: (g not in PX4_LOCKSTEP_MODULES, -sizes[g]))


def pytest_sessionstart(session: pytest.Session) -> None:
    n = session.config.getoption("--busy") or 0
    if n < 0:
        raise pytest.UsageError("--busy N needs N >= 0")
    if hasattr(session.config, "workerinput"):
        return  # with pytest-xdist the controller keeps the busy processes, not each worker
    for _ in range(n):
        _BUSY.append(subprocess.Popen([sys.executable, "-c", BUSY_LOOP, str(os.getpid())]))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    while _BUSY:
        p = _BUSY.pop()
        p.kill()
        p.wait()


def pytest_report_header(config: pytest.Config) -> str | None:
    n = config.getoption("--busy") or 0
    return f"busy processes: {n}" if n else None


@pytest.fixture
def udp_port() -> int:
    """A free UDP port on 127.0.0.1."""
    return free_udp_port()
