"""Body-rate steps on our plant: the schedule and metrics, and (with ``PX4_SITL_DIR``) real PX4
v1.15.2 beside the stand-in's port of its rate loop, with PX4's default gains and filters."""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl_plant.px4sitl.rate_step import (
    AXES,
    StepMetrics,
    StepPlan,
    StepTrace,
    px4_steps,
    standin_steps,
    step_metrics,
)
from sitl_plant.px4sitl.runner import ENV_VAR, list_builds

#: PX4 SITL instance of this module (12-14 are the real-PX4 demo and rate-step tests').
INSTANCE = 14
BUILDS = {b.version: b for b in list_builds()}


def test_schedule_steps_each_axis_then_reverses_it() -> None:
    plan = StepPlan(step_rad_s=0.2, window_s={"roll": 0.5, "pitch": 0.5, "yaw": 1.0}, settle_s=1.0)
    assert [(a, v) for _, a, v in plan.segments()] == [("roll", 0.2), ("pitch", 0.2), ("yaw", 0.2)]
    assert plan.setpoint(0.5) == (0.0, 0.0, 0.0)
    assert plan.setpoint(1.2) == (0.2, 0.0, 0.0)
    assert plan.setpoint(1.7) == (-0.2, 0.0, 0.0)
    assert plan.setpoint(2.5) == (0.0, 0.0, 0.0)
    assert plan.setpoint(3.1) == (0.0, 0.2, 0.0)
    assert plan.setpoint(6.5) == (0.0, 0.0, -0.2)
    assert plan.duration_s == pytest.approx(1.0 + 2.0 + 2.0 + 3.0)


def test_metrics_of_a_ramp_and_of_a_response_that_never_rises() -> None:
    t = tuple(i * 0.01 for i in range(101))
    ramp = StepTrace("roll", 0.2, t, tuple(min(x, 0.5) * 0.5 for x in t))  # 0.25 peak
    m = step_metrics(ramp)
    assert m.rise_s == pytest.approx(0.36 - 0.04, abs=0.011)
    assert m.overshoot_pct == pytest.approx(25.0)
    slow = step_metrics(StepTrace("yaw", 0.2, t, tuple(0.1 * x for x in t)))
    assert slow.rise_s is None and slow.overshoot_pct == pytest.approx(-50.0)


def test_standin_rate_loop_with_px4_defaults_is_slow_on_our_plant() -> None:
    """PX4 1.15.2's defaults on our inertia: roll/pitch rise ≈ 0.16 s, yaw (rotor drag torque
    only) ≈ 1.6 s; the roll/pitch peak stays below the step (the hull's restoring moment)."""
    m = {a: step_metrics(tr) for a, tr in standin_steps(StepPlan()).items()}
    assert 0.12 < (m["roll"].rise_s or 0.0) < 0.2 and 0.12 < (m["pitch"].rise_s or 0.0) < 0.2
    assert 1.2 < (m["yaw"].rise_s or 0.0) < 2.0
    assert m["roll"].overshoot_pct < 0.0 and m["pitch"].overshoot_pct < 0.0


def agree(standin: StepMetrics, px4: StepMetrics) -> list[str]:
    """Disagreements over 10 %: rise time relative to PX4's; overshoot relative to PX4's, with
    a floor of 1 % of the step (10 % of 10 %) as the overshoot may be near zero."""
    out = []
    if standin.rise_s is None or px4.rise_s is None:
        out.append(f"rise: stand-in {standin.rise_s}, PX4 {px4.rise_s}")
    elif abs(standin.rise_s - px4.rise_s) > 0.1 * px4.rise_s:
        out.append(f"rise: stand-in {standin.rise_s:.3f} s, PX4 {px4.rise_s:.3f} s")
    if abs(standin.overshoot_pct - px4.overshoot_pct) > 0.1 * max(abs(px4.overshoot_pct), 10.0):
        out.append(f"overshoot: stand-in {standin.overshoot_pct:.1f} %, PX4 {px4.overshoot_pct:.1f} %")
    return out


@pytest.fixture(scope="module")
def px4_1_15_steps(tmp_path_factory: pytest.TempPathFactory) -> dict[str, StepMetrics]:
    if "v1.15.2" not in BUILDS:
        pytest.skip(f"no PX4 v1.15.2 SITL build ({ENV_VAR} unset or without it)")
    tmp: Path = tmp_path_factory.mktemp("rate-step")
    traces = px4_steps(BUILDS["v1.15.2"], StepPlan(), tmp / "px4", INSTANCE)
    return {a: step_metrics(tr) for a, tr in traces.items()}


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("axis", AXES)
def test_standin_step_response_is_real_px4s_within_10_percent(
    px4_1_15_steps: dict[str, StepMetrics], axis: str
) -> None:
    """Real PX4 v1.15.2 SITL on the plant (HIL, lockstep) and the stand-in emulating 1.15.2,
    both with PX4's defaults (IMU_GYRO_CUTOFF 40 Hz, IMU_DGYRO_CUTOFF 30 Hz, MC_*RATE_*) and our
    airframe's allocation: rise time and overshoot of a 0.2 rad/s body-rate step agree."""
    standin = step_metrics(standin_steps(StepPlan(), (1, 15, 2))[axis])
    assert agree(standin, px4_1_15_steps[axis]) == []
