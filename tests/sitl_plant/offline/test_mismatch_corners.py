"""±30 % plant mismatch (inertia, damping, C_T, C_R) and sensor noise on attitude and
rates vs the proposed controllers on the circle (offline). scripts/mismatch-report writes the
full table (docs/robustness.md summarises it) on the scalar path; the corner test runs its 16
corners in one batch on the fleet (``run_points_fleet``, the scalar runs' plants, disturbance
draws and noise; tests/sitl_plant/offline/test_fleet.py checks the two agree): every run keeps
the roll, pitch and yaw-rate limits; what breaks is tracking with C_T −30 % (3–6 m after 20 s)."""

import numpy as np
import pytest

from companion.control.flight import FlightConfig, FlightController
from companion.control.position import circle_reference
from sitl_plant.offline.mismatch_corners import (
    CIRCLE_DISTURBANCE,
    GROUPS,
    NOISE,
    corners,
    plant_params,
    run_points_fleet,
)
from sitl_plant.offline.sim import SensorNoise, run_flight
from sitl_plant.physics.dynamics import initial_state
from vehicle.model import RobotParams

pytestmark = [pytest.mark.timeout(900)]  # a hang guard: CPU-bound, ~10x slower on a loaded machine


def test_plant_params_scale_whole_groups():
    p = plant_params({"inertia": 1.3, "damping": 0.7, "thrust_coeff": 1.0, "paddle_coeff": 1.3})
    n = RobotParams()
    assert p.m11 == pytest.approx(1.3 * n.m11) and p.izz_kgm2 == pytest.approx(1.3 * n.izz_kgm2)
    assert p.roll_lin_nm_s == pytest.approx(0.7 * n.roll_lin_nm_s)
    assert p.sway_quad_n_s2_m2 == pytest.approx(0.7 * n.sway_quad_n_s2_m2)
    assert p.thrust_coeff_n_s2 == n.thrust_coeff_n_s2 and p.paddle_coeff == pytest.approx(
        1.3 * n.paddle_coeff
    )
    assert p.mass_kg == n.mass_kg
    assert len(corners()) == 16 and set(GROUPS) == {"inertia", "damping", "thrust_coeff", "paddle_coeff"}


def test_sensor_noise_is_off_by_default_and_seeded():
    def run(noise):
        fc = FlightController(FlightConfig.for_circle("proposed"), RobotParams())
        return run_flight(
            fc, circle_reference, 1.0, None, CIRCLE_DISTURBANCE, initial_state(-2.0, -8.0), sensor_noise=noise
        )

    base = run(None)
    assert np.array_equal(base["roll"], run(SensorNoise(0.0, 0.0))["roll"])
    a, b = run(NOISE), run(NOISE)
    assert np.array_equal(a["roll"], b["roll"]) and not np.array_equal(a["roll"], base["roll"])


@pytest.mark.slow
def test_proposed_controllers_keep_the_limits_at_every_corner_with_sensor_noise():
    """The 16 corners of ±30 % on inertia, damping, C_T and C_R, with σ = 0.003 rad attitude and
    0.01 rad/s rate noise, 40 s circle: roll ±12°, pitch [−15°, 5°], |r| ≤ 0.3 rad/s held.
    ``run_point``'s rows (seed 0), all 16 on the fleet at once."""
    rows = run_points_fleet(corners(), NOISE, 40.0)
    broken = [r["label"] for r in rows if not r["all_kept"]]
    worst_pitch = min(r["min_pitch_rad"] for r in rows)
    worst_roll = max(r["max_abs_roll_rad"] for r in rows)
    worst_r = max(r["max_abs_yaw_rate_rad_s"] for r in rows)
    print(
        f"\nmismatch corners + noise: worst |roll| {np.degrees(worst_roll):.2f} deg, min pitch "
        f"{np.degrees(worst_pitch):.2f} deg, max |r| {worst_r:.3f} rad/s; broken: {broken}"
    )
    assert broken == []
    # what does break: tracking when the rotors give 30 % less thrust (attitude-limited speed)
    weak = [r["max_pos_err_after_20s_m"] for r in rows if r["factors"]["thrust_coeff"] < 1.0]
    strong = [r["max_pos_err_after_20s_m"] for r in rows if r["factors"]["thrust_coeff"] > 1.0]
    assert min(weak) > 1.0 and max(strong) < 0.2
