"""``cdr-paddles`` bench commands against the emulated drives over a python-can bus.

The commands run on an injected clock and sleep: each ``sleep`` advances simulated time and
steps the emulated pair, so the runs are exact on a loaded machine.
"""

from __future__ import annotations

import io
import itertools
import math
import re
import signal

import can
import pytest

from can_paddles.bench_cli import main
from can_paddles.protocol import AxisError, AxisState
from sitl_plant.odrive.emulated import EmulatedDriveConfig, EmulatedDrivePair

_channels = itertools.count()
WATCHDOG_ON = EmulatedDriveConfig(watchdog_enabled=True, watchdog_timeout_s=0.5)


class Bench:
    """Emulated drives on a virtual channel and a simulated clock for the bench commands."""

    def __init__(self, config=None, node_ids=(0, 1)):
        self.channel = f"bench-{next(_channels)}"
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.pair = EmulatedDrivePair(self.bus, node_ids=node_ids, config=config)
        self.t_s = 0.0
        self.hooks = []  # (t_s, callable) run once when simulated time reaches t_s
        self.pair.step(0.0)

    def clock(self):
        return self.t_s

    def sleep(self, seconds):
        for _ in range(max(1, round(seconds / 0.001))):
            self.t_s = round(self.t_s + 0.001, 9)
            self.pair.step(self.t_s)
            for hook in [h for h in self.hooks if h[0] <= self.t_s]:
                self.hooks.remove(hook)
                hook[1]()

    def run(self, *argv):
        out = io.StringIO()
        code = main(["--can", f"virtual:{self.channel}", *argv], clock=self.clock, sleep=self.sleep, out=out)
        return code, out.getvalue()

    def close(self):
        self.bus.shutdown()


@pytest.fixture
def bench():
    benches = []

    def make(**kwargs):
        b = Bench(**kwargs)
        benches.append(b)
        return b

    yield make
    for b in benches:
        b.close()


def test_scan_lists_the_answering_nodes(bench):
    b = bench(
        node_ids=(3, 7), config=(EmulatedDriveConfig(), EmulatedDriveConfig(firmware_version=(0, 5, 6)))
    )
    b.pair.set_supply_voltage(22.5)
    code, out = b.run("scan")
    assert code == 0
    lines = out.strip().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("node 3: state IDLE")
    assert "firmware 0.6.11" in lines[0] and "22.50 V" in lines[0]
    assert lines[1].startswith("node 7: state IDLE")
    assert "no Get_Version reply (firmware 0.5.x? not supported" in lines[1]


def test_scan_on_an_empty_bus_fails(bench):
    b = bench()
    b.pair.drives.clear()  # nothing answers
    code, out = b.run("scan", "--timeout", "0.2")
    assert code == 1 and "no drive answered" in out


def test_monitor_decodes_traffic_with_rates(bench):
    b = bench()
    code, out = b.run("monitor", "--duration", "1.0", "--rates-every", "0.5")
    assert code == 0
    assert re.search(r"node 0 Heartbeat state=IDLE error=none", out)
    assert re.search(r"node 1 EncoderEstimates pos_rev=0, vel_rev_s=0", out)
    rates = [line for line in out.splitlines() if "rates (Hz)" in line]
    assert len(rates) == 2
    hb = re.search(r"node 0 Heartbeat ([0-9.]+)", rates[1])
    enc = re.search(r"node 0 EncoderEstimates ([0-9.]+)", rates[1])
    assert float(hb.group(1)) == pytest.approx(10.0, rel=0.25)  # 100 ms cyclic
    assert float(enc.group(1)) == pytest.approx(100.0, rel=0.05)  # 10 ms cyclic
    assert out.strip().splitlines()[-1].endswith("frames")


def test_spin_runs_the_wheels_and_stops_safely(bench):
    b = bench(config=WATCHDOG_ON)
    code, out = b.run(
        "spin", "2.0", "-1.0", "--duration", "1.0", "--gear-ratio", "3", "--invert-right", "--clear-errors"
    )
    assert code == 0, out
    assert "closed loop; 2.0 / -1.0 rad/s" in out
    # While spinning, the drives got motor speeds through the gear ratio and the inversion.
    measured = [line for line in out.splitlines() if "measured" in line]
    last = re.search(r"measured ([-+0-9.]+) / ([-+0-9.]+)", measured[-1])
    assert float(last.group(1)) == pytest.approx(2.0, abs=0.05)
    assert float(last.group(2)) == pytest.approx(-1.0, abs=0.05)
    for drive in (b.pair.left, b.pair.right):
        assert drive.axis_state == AxisState.IDLE  # safe stop: IDLE
        assert drive.input_vel_rev_s == 0.0  # and a zero set-point kept for the next arm
        assert drive.active_errors == 0
    assert "stopped (zero speed, IDLE requested): left IDLE, right IDLE" in out
    assert b.pair.left.events["rx_SetInputVel"] >= 20  # fed every 50 ms for 1 s


def test_spin_stops_safely_on_ctrl_c(bench):
    b = bench(config=WATCHDOG_ON)
    before = signal.getsignal(signal.SIGINT)  # Python's default, or SIG_IGN in a pytest-xdist worker
    b.hooks.append((0.6, lambda: signal.raise_signal(signal.SIGINT)))  # Ctrl-C during the spin
    code, out = b.run("spin", "1.0", "1.0", "--duration", "30", "--clear-errors")
    assert b.t_s < 2.0  # did not run the 30 s
    assert "spin: interrupted" in out
    assert code == 0
    assert b.pair.left.axis_state == AxisState.IDLE and b.pair.right.axis_state == AxisState.IDLE
    assert b.pair.left.input_vel_rev_s == 0.0
    assert signal.getsignal(signal.SIGINT) is before  # handler restored


def test_spin_stops_when_a_drive_leaves_closed_loop(bench):
    b = bench(config=WATCHDOG_ON)
    b.hooks.append((0.8, lambda: b.pair.right._disarm(AxisError.DRV_FAULT)))
    code, out = b.run("spin", "1.0", "1.0", "--duration", "5", "--clear-errors")
    assert code == 1
    assert "right drive (node 1) left closed loop (IDLE), heartbeat error 0x20 (DRV_FAULT)" in out
    assert b.pair.left.axis_state == AxisState.IDLE and b.pair.left.input_vel_rev_s == 0.0


def test_spin_refuses_0_5_x_firmware_and_bad_speeds(bench):
    b = bench(config=(EmulatedDriveConfig(firmware_version=(0, 5, 6)), EmulatedDriveConfig()))
    code, out = b.run("spin", "1.0", "1.0", "--duration", "1")
    assert code == 2
    assert "spin: refused: left paddle drive (node 0): no reply to Get_Version" in out
    assert b.pair.left.events["rx_SetAxisState"] == 0 and b.pair.right.events["rx_SetAxisState"] == 0
    code, out = b.run("spin", "25", "0", "--duration", "1")
    assert code == 2 and "beyond --max-wheel-speed" in out
    with pytest.raises(SystemExit):
        b.run("spin", "nan", "0", "--duration", "1")


def test_spin_reports_drives_that_do_not_arm(bench):
    b = bench(config=WATCHDOG_ON)  # expired since power-up and not cleared
    code, out = b.run("spin", "1.0", "1.0", "--duration", "1")
    assert code == 1
    assert "left drive (node 0) not in closed loop after 3 s" in out
    assert "active errors 0x1000000 (WATCHDOG_TIMER_EXPIRED)" in out
    assert b.pair.left.input_vel_rev_s == 0.0


def test_clear_clears_and_reports(bench):
    b = bench(config=WATCHDOG_ON)
    b.sleep(0.01)
    assert b.pair.left.active_errors == AxisError.WATCHDOG_TIMER_EXPIRED
    code, out = b.run("clear", "--nodes", "0,1")
    assert code == 0, out
    assert "node 0: active errors none, disarm reason none" in out
    assert "node 1: active errors none" in out
    code, out = b.run("clear", "--nodes", "0,5")
    assert code == 1 and "node 5: no Get_Error reply" in out


def test_bad_bus_string_is_one_line_error(capsys):
    assert main(["--can", "nonsense", "scan"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cdr-paddles: cannot open bus 'nonsense'")
    with pytest.raises(SystemExit):
        main(["--can", "virtual:x", "spin", "1", "1", "--duration", "1", "--nodes", "0,63"])
    assert not math.isnan(0.0)
