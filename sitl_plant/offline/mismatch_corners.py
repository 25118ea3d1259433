"""Corner study: ±30 % plant-parameter mismatch and sensor noise against the proposed controllers.

The controller keeps its nominal model (``RobotParams()``); the plant is
``sitl_plant.physics.mismatch.Mismatch`` applied to it (inertia, damping, C_T, C_R groups).

Runs the circle scenario (40 s, its disturbance, seed 0) with NTSMBC+RBF / AISMBC+RBF
(``FlightConfig.for_circle("proposed")``) at the 16 corners of the ±30 % box, the nominal
point and the 8 one-at-a-time ±30 % points, each without and with sensor noise
(``sim.SensorNoise``), and judges the plant's true state against the limits: roll ±12°,
pitch [−15°, 5°], |yaw rate| ≤ 0.3 rad/s. ``scripts/mismatch-report`` writes the table
(``run_point``: the scalar ``sim.run_flight``); ``run_points_fleet`` runs many points at once on
``fleet.simulate_fleet`` with the same plants, disturbance draws and sensor noise, and gives
the same rows (without ``breached_cycles``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from companion.control.flight import FlightConfig, FlightController
from companion.control.position import circle_reference
from sitl_plant.offline.fleet import DisturbanceDraws, simulate_fleet
from sitl_plant.offline.sim import DEFAULT_RATES, SensorNoise, run_flight
from sitl_plant.physics.disturbance import DisturbanceSpec
from sitl_plant.physics.dynamics import initial_state
from sitl_plant.physics.mismatch import GROUPS, Mismatch
from vehicle.limits import PITCH_LIMITS_RAD, ROLL_LIMITS_RAD, YAW_RATE_LIMIT_RAD_S
from vehicle.model import RobotParams

CIRCLE_DISTURBANCE = (DisturbanceSpec("roll", 1.0, 0.1), DisturbanceSpec("pitch", 1.0, 0.1))
#: Short names of the groups in labels.
_SHORT = {"inertia": "inertia", "damping": "damping", "thrust_coeff": "C_T", "paddle_coeff": "C_R"}
#: The sensor noise of the "noise" runs: σ 0.003 rad on attitude, 0.01 rad/s on rates (a
#: PX4 EKF attitude and a filtered gyro are of this order; chosen before the runs).
NOISE = SensorNoise(attitude_rad=0.003, rate_rad_s=0.01, seed=1)


def plant_params(factors: dict[str, float]) -> RobotParams:
    """The plant for one point (factors by group name of ``GROUPS``; missing ones are 1)."""
    return Mismatch(**factors).apply(RobotParams())


def corners(delta: float = 0.3) -> list[dict[str, float]]:
    return [
        dict(zip(GROUPS, c, strict=True))
        for c in itertools.product((1 - delta, 1 + delta), repeat=len(GROUPS))
    ]


def one_at_a_time(delta: float = 0.3) -> list[dict[str, float]]:
    out = []
    for g in GROUPS:
        for f in (1 - delta, 1 + delta):
            out.append({k: (f if k == g else 1.0) for k in GROUPS})
    return out


def label(factors: dict[str, float]) -> str:
    parts = [f"{_SHORT[g]}{(f - 1) * 100:+.0f}%" for g, f in factors.items() if abs(f - 1) > 1e-9]
    return " ".join(parts) or "nominal"


def run_point(
    factors: dict[str, float], noise: SensorNoise | None, duration_s: float = 40.0, seed: int = 0
) -> dict:
    """One circle run; the plant's true roll, pitch, yaw rate against the limits."""
    p = plant_params(factors)
    fc = FlightController(FlightConfig.for_circle("proposed"), RobotParams())
    tr = run_flight(
        fc,
        circle_reference,
        duration_s,
        p,
        CIRCLE_DISTURBANCE,
        initial_state(-2.0, -8.0, params=p),
        seed=seed,
        sensor_noise=noise,
    )
    row = point_row(
        factors, noise, tr.t, tr["x"], tr["y"], tr["x_ref"], tr["y_ref"], tr["roll"], tr["pitch"], tr["r"]
    )
    row["breached_cycles"] = int(np.sum(tr["breached"]))
    return row


#: The fleet traces ``run_points_fleet`` needs for the rows.
FLEET_RECORD: tuple[str, ...] = ("x", "y", "roll", "pitch", "r")


def simulate_points(
    points: list[dict[str, float]],
    noise: SensorNoise | None,
    duration_s: float = 40.0,
    seed: int = 0,
    record: tuple[str, ...] = (),
) -> dict[str, np.ndarray]:
    """``run_point``'s runs of ``points`` in one ``fleet.simulate_fleet`` batch: the same plants,
    start, rates, the disturbance ``run_flight`` draws for ``seed`` (``fleet.DisturbanceDraws``)
    and the same sensor noise on every run; the fleet's result with the ``FLEET_RECORD`` traces
    and those of ``record``."""
    return simulate_fleet(
        "proposed",
        [plant_params(f) for f in points],
        RobotParams(),
        circle_reference,
        duration_s,
        CIRCLE_DISTURBANCE,
        DisturbanceDraws(CIRCLE_DISTURBANCE, [seed] * len(points)),
        x0=(-2.0, -8.0),
        physics_hz=DEFAULT_RATES.physics_hz,
        controller_hz=DEFAULT_RATES.controller_hz,
        record=tuple(dict.fromkeys(FLEET_RECORD + record)),
        sensor_noise=noise,
    )


def fleet_rows(
    points: list[dict[str, float]], noise: SensorNoise | None, res: dict[str, np.ndarray]
) -> list[dict]:
    """``run_point``'s rows (without ``breached_cycles``) from ``simulate_points``' traces, by
    ``run_point``'s own definitions (the time and the reference of each controller step as in
    ``run_flight``)."""
    steps = res["trace_x"].shape[0]
    dt = DEFAULT_RATES.substeps * (1.0 / DEFAULT_RATES.physics_hz)
    t = np.array([k * dt for k in range(steps)])
    refs = [circle_reference(float(tk)) for tk in t]
    x_ref = np.array([r.x_m for r in refs])
    y_ref = np.array([r.y_m for r in refs])
    tr = {k: res[f"trace_{k}"] for k in FLEET_RECORD}
    return [
        point_row(
            f,
            noise,
            t,
            tr["x"][:, i],
            tr["y"][:, i],
            x_ref,
            y_ref,
            tr["roll"][:, i],
            tr["pitch"][:, i],
            tr["r"][:, i],
        )
        for i, f in enumerate(points)
    ]


def run_points_fleet(
    points: list[dict[str, float]], noise: SensorNoise | None, duration_s: float = 40.0, seed: int = 0
) -> list[dict]:
    """``run_point`` of each of ``points`` (without ``breached_cycles``), all on the fleet at once."""
    return fleet_rows(points, noise, simulate_points(points, noise, duration_s, seed))


def point_row(
    factors: dict[str, float],
    noise: SensorNoise | None,
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_ref: np.ndarray,
    y_ref: np.ndarray,
    roll: np.ndarray,
    pitch: np.ndarray,
    r: np.ndarray,
) -> dict:
    """``run_point``'s row (without ``breached_cycles``) from a point's true-state traces at the
    controller rate (``t``, s; positions and references, m; roll, pitch, rad; r, rad/s)."""
    err = np.hypot(x - x_ref, y - y_ref)
    late = t >= 20.0
    finite = bool(np.all(np.isfinite(np.stack([roll, pitch, r, x, y]))))
    roll_ok = finite and bool(np.all((roll >= ROLL_LIMITS_RAD[0]) & (roll <= ROLL_LIMITS_RAD[1])))
    pitch_ok = finite and bool(np.all((pitch >= PITCH_LIMITS_RAD[0]) & (pitch <= PITCH_LIMITS_RAD[1])))
    rate_ok = finite and bool(np.all(np.abs(r) <= YAW_RATE_LIMIT_RAD_S))

    def first_cross(mask: np.ndarray) -> float | None:
        return float(t[np.argmax(mask)]) if mask.any() else None

    return {
        "label": label(factors),
        "factors": factors,
        "noise": noise is not None,
        "roll_kept": roll_ok,
        "pitch_kept": pitch_ok,
        "yaw_rate_kept": rate_ok,
        "all_kept": roll_ok and pitch_ok and rate_ok,
        "max_abs_roll_rad": float(np.max(np.abs(roll))),
        "min_pitch_rad": float(np.min(pitch)),
        "max_pitch_rad": float(np.max(pitch)),
        "max_abs_yaw_rate_rad_s": float(np.max(np.abs(r))),
        "first_roll_cross_s": first_cross((roll < ROLL_LIMITS_RAD[0]) | (roll > ROLL_LIMITS_RAD[1])),
        "first_pitch_cross_s": first_cross((pitch < PITCH_LIMITS_RAD[0]) | (pitch > PITCH_LIMITS_RAD[1])),
        "first_yaw_rate_cross_s": first_cross(np.abs(r) > YAW_RATE_LIMIT_RAD_S),
        "max_pos_err_after_20s_m": float(np.max(err[late])) if late.any() else None,
    }


def campaign(duration_s: float = 40.0, points: str = "all") -> list[dict]:
    pts = [dict.fromkeys(GROUPS, 1.0)] + (one_at_a_time() if points == "all" else []) + corners()
    out = []
    for noise in (None, NOISE):
        for f in pts:
            out.append(run_point(f, noise, duration_s))
    return out


def _deg(x: float) -> str:
    return f"{np.degrees(x):.2f}"


def _kept(ok: bool) -> str:
    return "kept" if ok else "**broken**"


def markdown(rows: list[dict], duration_s: float) -> str:
    lim = (
        f"roll ±{_deg(ROLL_LIMITS_RAD[1])}°, "
        f"pitch [{_deg(PITCH_LIMITS_RAD[0])}°, {_deg(PITCH_LIMITS_RAD[1])}°], "
        f"|r| ≤ {YAW_RATE_LIMIT_RAD_S} rad/s"
    )
    lines = [
        "# Mismatch and sensor-noise report",
        "",
        f"Circle, {duration_s:g} s, seed 0, NTSMBC+RBF (roll, pitch) / AISMBC+RBF (yaw), "
        f"nominal model in the controller, plant scaled by group (±30 %). "
        f"Noise: σ = {NOISE.attitude_rad} rad on attitude, "
        f"{NOISE.rate_rad_s} rad/s on rates (seed {NOISE.seed}). Limits (plant's true state): {lim}.",
        "",
        "| plant | noise | roll | pitch | yaw rate | max abs roll (deg) | pitch min / max (deg) "
        "| max abs r (rad/s) | first crossing (s) | pos. error after 20 s (m) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cross = [
            f"{k}@{r[f'first_{k}_cross_s']:.2f}"
            for k in ("roll", "pitch", "yaw_rate")
            if r[f"first_{k}_cross_s"] is not None
        ]
        lines.append(
            f"| {r['label']} | {'yes' if r['noise'] else 'no'} | {_kept(r['roll_kept'])} "
            f"| {_kept(r['pitch_kept'])} "
            f"| {_kept(r['yaw_rate_kept'])} | {_deg(r['max_abs_roll_rad'])} | {_deg(r['min_pitch_rad'])} / "
            f"{_deg(r['max_pitch_rad'])} | {r['max_abs_yaw_rate_rad_s']:.3f} | {' '.join(cross) or '-'} "
            f"| {r['max_pos_err_after_20s_m']:.3f} |"
        )
    broken = [r for r in rows if not r["all_kept"]]
    lines += ["", f"{len(rows) - len(broken)} of {len(rows)} runs keep every limit."]
    if broken:
        lines.append(
            "Broken: " + "; ".join(f"{r['label']}{' + noise' if r['noise'] else ''}" for r in broken) + "."
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="mismatch-report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", default="out/mismatch", help="report.md and results.json go here")
    ap.add_argument("--duration", type=float, default=40.0, help="circle length, s")
    ap.add_argument("--corners-only", action="store_true", help="skip the one-at-a-time points")
    a = ap.parse_args(argv)
    t0 = time.monotonic()
    rows = campaign(a.duration, "corners" if a.corners_only else "all")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    text = markdown(rows, a.duration)
    (out / "report.md").write_text(text)
    print(text)
    print(f"({len(rows)} runs in {time.monotonic() - t0:.0f} s; {out / 'report.md'})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
