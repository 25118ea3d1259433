"""sitl_plant.offline.fleet against the scalar path (FlightController + WaterSurfacePlant, run_flight,
circle_metrics) on a few runs with ±30 % mismatch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.flight import FlightConfig, FlightController
from companion.control.position import circle_reference
from sitl_plant.offline import mismatch_corners
from sitl_plant.offline.campaign import MismatchSpread, full_plant, mismatch_factors, noise_seed, run_seed
from sitl_plant.offline.fleet import RunNoise, simulate_fleet
from sitl_plant.offline.scenarios import SCENARIOS, circle_metrics
from sitl_plant.offline.sim import Trace, run_flight, vehicle_state
from sitl_plant.physics.disturbance import CHANNELS, DisturbanceSpec
from sitl_plant.physics.dynamics import WaterSurfacePlant, initial_state
from vehicle.model import RobotParams

NOMINAL = RobotParams()
CIRCLE = SCENARIOS["circle"]
DURATION = 14.0  # past the metrics' 10 s start; long enough for the laws to leave their start-up
RECORD = ("x", "y", "roll", "pitch", "yaw", "r", "u1_n", "tau_roll_nm", "tau_pitch_nm", "tau_yaw_nm")
METRICS = (
    "max_abs_error",
    "max_abs_error_after_5s",
    "rms_error",
    "steady_state_error",
    "min_margin_to_bound",
    "max_position_error_m",
    "u1_N",
    "tau_roll_Nm",
    "tau_pitch_Nm",
    "tau_yaw_Nm",
)


def _plants(n: int, mismatch: float = 0.3) -> tuple[list[int], list[RobotParams]]:
    seeds = [run_seed(7, i) for i in range(n)]
    return seeds, [full_plant(NOMINAL, mismatch_factors(s, MismatchSpread.uniform(mismatch))) for s in seeds]


def _trace_of(rows: dict[str, list[float]]) -> Trace:
    return Trace({k: np.asarray(v) for k, v in rows.items()})


def _scalar(plant_params: RobotParams, dist_of_step) -> Trace:
    """The scalar closed loop of ``run_flight`` with the disturbance of each physics step given."""
    fc = FlightController(FlightConfig.for_circle("proposed"), NOMINAL)
    plant = WaterSurfacePlant(plant_params, initial_state(-2.0, -8.0, params=plant_params))
    rows: dict[str, list[float]] = {}
    steps, dt = round(DURATION * 250), 0.004
    for k in range(steps):
        t = k * dt
        s = plant.state
        tgt = circle_reference(t)
        out = fc.step(vehicle_state(s), tgt, dt)
        plant.set_commands(out.allocation.speeds.rotors_rad_s, out.allocation.speeds.wheels_rad_s)
        for i in range(4):
            plant.step(0.001, dist_of_step(4 * k + i))
        row = {
            "t": t,
            "x": s[0],
            "y": s[1],
            "roll": s[6],
            "pitch": s[7],
            "yaw": s[8],
            "r": s[11],
            "x_ref": tgt.x_m,
            "y_ref": tgt.y_m,
            "u1_n": out.wrench.thrust_n,
            "tau_roll_nm": out.wrench.roll_nm,
            "tau_pitch_nm": out.wrench.pitch_nm,
            "tau_yaw_nm": out.wrench.yaw_nm,
        }
        for key, v in row.items():
            rows.setdefault(key, []).append(v)
    return _trace_of(rows)


def _compare(fleet: dict, i: int, tr: Trace) -> None:
    for key in RECORD:
        np.testing.assert_allclose(fleet[f"trace_{key}"][:, i], tr[key], rtol=1e-7, atol=1e-9, err_msg=key)
    ref = circle_metrics(CIRCLE, "proposed", tr)
    for key in METRICS:
        assert fleet[key][i] == pytest.approx(ref[key], rel=1e-7, abs=1e-9), key
    for key in ("bound_violated", "roll_limit_kept", "pitch_limit_kept", "yaw_rate_limit_kept"):
        assert bool(fleet[key][i]) == ref[key], key
    st = fleet["settle_time_s"][i]
    assert (math.isnan(st) and ref["settle_time_s"] is None) or st == pytest.approx(ref["settle_time_s"])


def test_deterministic_disturbance_equals_run_flight() -> None:
    """Mean-1 roll and pitch disturbance, no noise: the fleet against run_flight itself."""
    dist = (
        DisturbanceSpec("roll", 1.0),
        DisturbanceSpec("pitch", 1.0),
        DisturbanceSpec("sway", 0.2, 0.0, 6.0, 0.3),
    )
    _, plants = _plants(3)
    fleet = simulate_fleet("proposed", plants, NOMINAL, circle_reference, DURATION, dist, None, record=RECORD)
    for i, p in enumerate(plants):
        fc = FlightController(FlightConfig.for_circle("proposed"), NOMINAL)
        tr = run_flight(fc, circle_reference, DURATION, p, dist, initial_state(-2.0, -8.0, params=p))
        _compare(fleet, i, tr)


def test_seeded_noise_equals_the_scalar_loop_fed_the_same_draws() -> None:
    """The circle's mean-1 + N(0, σ²) disturbance: the scalar loop gets the fleet's draws."""
    seeds, plants = _plants(3)
    noise_seeds = [noise_seed(s) for s in seeds]
    fleet = simulate_fleet(
        "proposed",
        plants,
        NOMINAL,
        circle_reference,
        DURATION,
        CIRCLE.disturbance,
        RunNoise(noise_seeds),
        record=RECORD,
    )
    noisy = [d for d in CIRCLE.disturbance if d.variance > 0]
    assert noisy, "the circle scenario has noisy disturbance"
    n_phys = round(DURATION * 1000)
    for i, p in enumerate(plants):
        z = np.random.default_rng(noise_seeds[i]).standard_normal((n_phys, len(noisy)))

        def dist_of_step(j: int, z: np.ndarray = z) -> list[float]:
            out = [0.0] * 6
            t = j * 0.001
            jj = 0
            for d in CIRCLE.disturbance:
                v = d.mean + d.step_value if d.step_time_s is not None and t >= d.step_time_s else d.mean
                if d.variance > 0:
                    v += math.sqrt(d.variance) * z[j, jj]
                    jj += 1
                out[CHANNELS.index(d.channel)] += v
            return out

        _compare(fleet, i, _scalar(p, dist_of_step))


def test_sensor_noise_at_two_mismatch_corners_equals_run_flight() -> None:
    """Two ±30 % corners (C_T −30 % and +30 %) with ``mismatch_corners.NOISE`` on the measured
    attitude and rates and the circle disturbance of seed 0: the fleet, fed ``Disturbance``'s
    own draws (``DisturbanceDraws``), against run_flight itself; the corner rows of both."""
    points = [mismatch_corners.corners()[0], mismatch_corners.corners()[-1]]
    noise = mismatch_corners.NOISE
    assert noise.attitude_rad > 0 and noise.rate_rad_s > 0
    duration = 12.0  # past the metrics' 10 s start; the fleet's ~2 ms a step is most of the cost
    fleet = mismatch_corners.simulate_points(points, noise, duration, seed=0, record=RECORD)
    rows = mismatch_corners.fleet_rows(points, noise, fleet)
    for i, f in enumerate(points):
        p = mismatch_corners.plant_params(f)
        fc = FlightController(FlightConfig.for_circle("proposed"), NOMINAL)
        tr = run_flight(
            fc,
            circle_reference,
            duration,
            p,
            mismatch_corners.CIRCLE_DISTURBANCE,
            initial_state(-2.0, -8.0, params=p),
            seed=0,
            sensor_noise=noise,
        )
        _compare(fleet, i, tr)
        ref = mismatch_corners.point_row(
            f, noise, tr.t, tr["x"], tr["y"], tr["x_ref"], tr["y_ref"], tr["roll"], tr["pitch"], tr["r"]
        )
        assert rows[i].keys() == ref.keys()
        for key, v in ref.items():
            if isinstance(v, float):
                assert rows[i][key] == pytest.approx(v, rel=1e-7, abs=1e-9), key
            else:
                assert rows[i][key] == v, key


def test_noise_is_per_run_and_chunking_independent() -> None:
    seeds, plants = _plants(4)
    ns = [noise_seed(s) for s in seeds]
    args = (NOMINAL, circle_reference, 11.0, CIRCLE.disturbance)
    whole = simulate_fleet("proposed", plants, *args, RunNoise(ns))
    part = simulate_fleet("proposed", plants[2:], *args, RunNoise(ns[2:]))
    np.testing.assert_array_equal(whole["rms_error"][2:], part["rms_error"])
    assert len(set(np.round(whole["rms_error"], 12))) == 4  # different runs differ


def test_unbatched_controller_refused() -> None:
    _, plants = _plants(1)
    with pytest.raises(ValueError, match="not batched"):
        simulate_fleet("pid", plants, NOMINAL, circle_reference, 11.0, (), None)
