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


def in_px4_group(item: pytest.Item) -> bool:
    """The test is in one of :data:`PX4_TEST_DIRS`."""
    return item.nodeid.split("::", 1)[0].startswith(PX4_TEST_DIRS)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group the tests for pytest-xdist's ``loadgroup``: a module's tests stay together (its
    module-scoped fixtures run once), and the PX4 SITL modules form one group. The PX4 SITL
    modules are ``realtime`` too: PX4 SIH runs on the wall clock, and in lockstep PX4's mavlink
    thread still needs a core in time. The group's tests run one after another, from where its
    first test stands (see :func:`pytest_runtest_setup`)."""
    group: list[pytest.Item] = []
    rest: list[pytest.Item] = []
    first = 0  # where the group's first test stands among the others
    for item in items:
        px4 = in_px4_group(item)
        item.add_marker(pytest.mark.xdist_group("px4-sitl" if px4 else item.nodeid.split("::", 1)[0]))
        if px4:
            item.add_marker(pytest.mark.realtime)
            if not group:
                first = len(rest)
            group.append(item)
        else:
            rest.append(item)
    items[:] = rest[:first] + group + rest[first:]


#: The PX4 group's modules whose background runs this session started (``start_px4_runs``).
_PX4_RUNS_STARTED: list[object] = []
_px4_group_started = False


def pytest_runtest_setup(item: pytest.Item) -> None:
    """At the PX4 group's first test, start the background PX4 runs of every module of the group
    that has them: each such module defines ``start_px4_runs(session)`` (it starts the runs
    its selected tests judge, and is called again, with no effect, by the module's own fixture
    that waits for them) and ``stop_px4_runs()``. The runs are made not to depend on the load
    (lockstep, or measured on PX4's own clock), so they fly at once while the group's first
    tests go: the real-PX4 demo's flights beside the side-by-side conformance runs, where
    they flew one module after the other."""
    global _px4_group_started
    if _px4_group_started or not in_px4_group(item):
        return
    _px4_group_started = True
    modules = dict.fromkeys(getattr(i, "module", None) for i in item.session.items if in_px4_group(i))
    for module in modules:
        start = getattr(module, "start_px4_runs", None)
        if start is not None:
            _PX4_RUNS_STARTED.append(module)
            start(item.session)


def pytest_sessionstart(session: pytest.Session) -> None:
    n = session.config.getoption("--busy") or 0
    if n < 0:
        raise pytest.UsageError("--busy N needs N >= 0")
    if hasattr(session.config, "workerinput"):
        return  # with pytest-xdist the controller keeps the busy processes, not each worker
    for _ in range(n):
        _BUSY.append(subprocess.Popen([sys.executable, "-c", BUSY_LOOP, str(os.getpid())]))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    while _PX4_RUNS_STARTED:  # runs a stopped session did not wait for (-x, Ctrl-C)
        stop = getattr(_PX4_RUNS_STARTED.pop(), "stop_px4_runs", None)
        if stop is not None:
            stop()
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
