"""The PX4 demo's readers of the companion's flight log (no PX4 needed)."""

from __future__ import annotations

from pathlib import Path

from sitl_plant.sitl.px4_demo import attitude_gaps_ms, mission_t0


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
    assert attitude_gaps_ms(log, t0, mission[-1] + 1e-6) == {2: 1, 4: 25, 6: 1, 8: 1}
