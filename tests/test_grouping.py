"""How ``scripts/test`` splits and orders the suite (``tests/conftest.py``): the real-PX4 demo's
lockstep flights run with the tests on simulated clocks, first; PX4 SIH's modules stay real-time,
on one of the real-time part's two workers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.conftest import PX4_LOCKSTEP_MODULES, xdist_group_of, xdist_order

ROOT = Path(__file__).resolve().parents[1]
DEMO = "tests/sitl_plant/px4sitl/test_px4_demo.py"


def test_the_demo_module_has_its_own_group_and_the_other_px4_modules_are_real_time() -> None:
    assert DEMO in PX4_LOCKSTEP_MODULES
    assert xdist_group_of(f"{DEMO}::test_x[rates_1_15]") == (DEMO, False)
    assert xdist_group_of("tests/sitl_plant/px4sitl/test_runner.py::test_y") == ("px4-sitl", True)
    assert xdist_group_of("tests/px4_conformance/test_side_by_side.py::test_z[a]") == ("px4-sitl", True)
    path = "tests/sitl_plant/sitl/test_demo.py"
    assert xdist_group_of(f"{path}::test_w") == (path, False)


def test_workers_take_the_lockstep_px4_flights_first_then_the_largest_groups() -> None:
    sizes = {"a.py": 3, "b.py": 40, "c.py": 3, DEMO: 12, "d.py": 7}
    assert xdist_order(sizes) == [DEMO, "b.py", "d.py", "a.py", "c.py"]


def test_the_test_command_keeps_that_order() -> None:
    """pytest-xdist reorders the groups by size unless told not to."""
    script = (ROOT / "scripts" / "test").read_text()
    first_part = next(line for line in script.splitlines() if '-m "not realtime"' in line)
    assert "--dist loadgroup" in first_part and "--no-loadscope-reorder" in first_part


def test_the_real_time_part_runs_two_at_a_time_and_px4s_real_time_modules_one_after_another() -> None:
    """Two workers, whatever the cores (the real-time margins are for a loaded 2-core machine);
    the PX4 SITL modules share one group, so no two of them run at once (their PX4 instances)."""
    script = (ROOT / "scripts" / "test").read_text()
    second_part = next(line for line in script.splitlines() if "-m realtime" in line)
    assert "-n 2 " in second_part and "--dist loadgroup" in second_part
    groups = {
        xdist_group_of(f"{path}::test_a")
        for path in (
            "tests/px4_conformance/test_side_by_side.py",
            "tests/sitl_plant/px4sitl/test_rate_step.py",
            "tests/sitl_plant/px4sitl/test_simulator.py",
            "tests/sitl_plant/px4sitl/test_runner.py",
        )
    }
    assert groups == {("px4-sitl", True)}


def test_not_realtime_selects_the_demo_flights_and_leaves_px4_sih_to_the_real_time_part() -> None:
    args = ["-m", "not realtime", "tests/sitl_plant/px4sitl", "tests/px4_conformance"]
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--collect-only", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    ).stdout
    selected = {line.split("::", 1)[0] for line in out.splitlines() if "::" in line}
    assert DEMO in selected
    assert "tests/sitl_plant/px4sitl/test_runner.py" not in selected
    assert "tests/px4_conformance/test_side_by_side.py" not in selected
