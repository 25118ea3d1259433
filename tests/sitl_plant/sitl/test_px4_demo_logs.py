"""The PX4 demo's readers of the companion's flight log (no PX4 needed)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.lib.recfunctions import unstructured_to_structured

from sitl_plant.sitl.demo import read_csv
from sitl_plant.sitl.px4_demo import FLIGHT_LOG_COLUMNS, attitude_gaps_ms, estimate_error, mission_t0


def _flight_log(path: Path, stamps_s: list[float], mission_from: int) -> Path:
    rows = ["t_s,autopilot_time_s,state,r"]
    for k, t in enumerate(stamps_s):
        mission = k >= mission_from
        t_s = t - stamps_s[mission_from] if mission else ""
        rows.append(f"{t_s},{t!r},{'mission' if mission else 'streaming'},0.2")
    path.write_text("\n".join(rows) + "\n")
    return path


def test_attitude_gaps_count_the_control_periods_of_the_window_only(tmp_path: Path) -> None:
    """Gaps of 4 ms, one 8 ms (a frame PX4 did not send) and one 2/6 pair in the mission;
    the streaming rows before it (12 ms apart) and the rows after its end are not counted."""
    before = [0.012 * k for k in range(10)]
    t = before[-1] + 0.012
    mission = [t]
    for gap_ms in [4] * 20 + [8] + [2, 6] + [4] * 5:
        t += gap_ms / 1000.0
        mission.append(t)
    after = [t + 0.004 * k for k in range(1, 6)]
    log = _flight_log(tmp_path / "flight.csv", before + mission + after, len(before))
    t0 = mission_t0(log)
    assert t0 is not None and abs(t0 - mission[0]) < 1e-9
    flight = read_csv(log, ("autopilot_time_s",))
    assert attitude_gaps_ms(flight, t0, mission[-1] + 1e-6) == {2: 1, 4: 25, 6: 1, 8: 1}


def test_estimate_error_wraps_the_heading_and_shows_a_reset_as_a_step(tmp_path: Path) -> None:
    """Crossing ±π is no error (the truth is unwrapped, the difference wrapped); a 0.1 rad
    heading step in the estimate (an estimator reset) and a rate 0.05 rad/s off show as such."""
    t = np.arange(0.0, 1.0, 0.004)
    yaw_true = np.angle(np.exp(1j * (math.pi - 0.1 + 0.2 * t)))  # passes π at 0.5 s
    truth = unstructured_to_structured(
        np.column_stack([t, 0.01 * t, -0.02 * t, yaw_true, np.full_like(t, 0.2)]),
        np.dtype([(n, np.float64) for n in ("px4_time_s", "roll", "pitch", "yaw", "r")]),
    )
    yaw_est = np.angle(np.exp(1j * (yaw_true + 0.003 + np.where(t >= 0.8, 0.1, 0.0))))
    r_est = 0.2 + np.where((t > 0.3) & (t < 0.32), 0.05, 0.0)
    log = tmp_path / "flight.csv"
    log.write_text(
        "autopilot_time_s,state,roll,pitch,yaw,r\n"
        + "".join(
            f"{a!r},mission,{0.01 * a!r},{-0.02 * a!r},{y!r},{r!r}\n"
            for a, y, r in zip(t.tolist(), yaw_est.tolist(), r_est.tolist(), strict=True)
        )
    )
    flight = read_csv(log, FLIGHT_LOG_COLUMNS)
    before_step = estimate_error(flight, truth, 0.0, 0.79)
    assert before_step["max_yaw_estimate_error_rad"] == pytest.approx(0.003, abs=1e-9)
    assert before_step["max_roll_estimate_error_rad"] == pytest.approx(0.0, abs=1e-12)
    assert before_step["max_yaw_rate_estimate_error_rad_s"] == pytest.approx(0.05, abs=1e-9)
    whole = estimate_error(flight, truth, 0.0, 1.0)
    assert whole["max_yaw_estimate_error_rad"] == pytest.approx(0.103, abs=1e-9)
