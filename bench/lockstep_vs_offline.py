"""Benchmark: lockstep SITL against the offline loop, same plant, laws, mission and seed.

- offline: ``sitl_plant.offline.sim.run_flight`` with ``FlightController(FlightConfig())`` on
  the circle (seed 0, the circle's disturbance, start (-2, -8, ψ_d(0))), in this process;
  speed = simulated s / wall s.
- lockstep: ``sitl-demo`` (``sitl_plant.sitl.demo.run_demo``, ``--companion-arm``, no
  figures): ``cdr-plant --lockstep`` + ``cdr-companion`` as two processes, MAVLink over
  loopback UDP, CAN over the plant's Unix-socket hub (or python-can-remote with
  ``--can remote``); speed = physics s / physics wall s (from the first armed OFFBOARD
  instant to the end, as the demo reports it).

The two alternate (offline, lockstep, offline, ...) so both see the same machine load, which
is recorded beside each run (1-minute load average before and after). ratio = lockstep
speed / offline speed (median of each); the goal is ≥ 1/3.

Beside it, from CPU time per 4 ms control period (``cpu_bounds``): ``cpu_ratio`` = (plant +
companion) / offline, and ``plant_only_bound`` = offline / plant, the ratio this plant would
give with a free companion and free hops (a period cannot take less than the plant's own
work, which the companion's answer gates).
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.common import Result, median


def offline_speed(duration_s: float) -> tuple[float, float]:
    """(simulated s / wall s, CPU µs per 4 ms control period) of the offline loop."""
    from companion.control.flight import FlightConfig, FlightController
    from companion.control.position import circle_reference
    from sitl_plant.offline.sim import run_flight
    from sitl_plant.physics.dynamics import initial_state
    from sitl_plant.sitl.plant_cli import CIRCLE_DISTURBANCE

    x0 = initial_state(-2.0, -8.0, circle_reference(0.0).yaw_rad)
    fc = FlightController(FlightConfig())
    t0, c0 = time.perf_counter(), time.process_time()
    run_flight(fc, circle_reference, duration_s, disturbance=CIRCLE_DISTURBANCE, x0=x0, seed=0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return duration_s / wall, cpu / (duration_s * 250.0) * 1e6


def lockstep_speed(duration_s: float, can: str, out: Path) -> dict[str, Any]:
    from sitl_plant.sitl.demo import run_demo

    args = argparse.Namespace(
        realtime=False,
        serial=False,
        duration=duration_s,
        mission="circle",
        profile="actuator-legacy",
        px4_version="1.13.3",
        seed=0,
        out=str(out),
        summary_json=None,
        companion_arm=True,
        companion_set=[],
        plant_arg=[],
        can=can,
        stall_timeout=60.0,
        plots=False,
    )
    s = run_demo(args)
    return {
        k: s.get(k)
        for k in (
            "real_time_factor",
            "wall_time_s",
            "max_lockstep_wait_s",
            "extra_wheel_frames",
            "plant_cpu_per_period_us",
            "companion_cpu_per_cycle_us",
        )
    }


def cpu_bounds(offline_us: float, plant_us: float | None, companion_us: float | None) -> dict[str, float]:
    """``cpu_ratio`` (plant + companion CPU per period over the offline loop's) and
    ``plant_only_bound`` (offline over plant CPU per period: the speed ratio with a companion
    and hops that cost nothing); NaN where a process reported no CPU figure."""
    if not plant_us or companion_us is None or not offline_us:
        return {"cpu_ratio": math.nan, "plant_only_bound": math.nan}
    return {
        "cpu_ratio": (plant_us + companion_us) / offline_us,
        "plant_only_bound": offline_us / plant_us,
    }


def run(quick: bool = False, can: str = "hub") -> list[Result]:
    duration = 10.0 if quick else 30.0
    repeats = 2 if quick else 3
    tmp = Path(tempfile.mkdtemp(prefix="cdr-bench-lockstep-"))
    off, lock, runs = [], [], []
    for k in range(repeats):
        load0 = os.getloadavg()[0]
        speed, cpu_us = offline_speed(duration)
        off.append(speed)
        d = lockstep_speed(duration, can, tmp / f"run{k}")
        lock.append(d["real_time_factor"])
        runs.append(
            {
                "offline_x": off[-1],
                "offline_cpu_per_period_us": cpu_us,
                **d,
                **cpu_bounds(cpu_us, d["plant_cpu_per_period_us"], d["companion_cpu_per_cycle_us"]),
                "load_1min_before": load0,
                "load_1min_after": os.getloadavg()[0],
            }
        )
    lo, of = median(lock), median(off)
    bounds = [r["plant_only_bound"] for r in runs if math.isfinite(r["plant_only_bound"])]
    bound = median(bounds) if bounds else math.nan
    return [
        Result(
            "lockstep_vs_offline",
            lo / of,
            "lockstep / offline speed",
            ">= 0.333",
            peer=f"offline loop, same plant and laws ({of:.1f}x real time)",
            peer_value=None,
            note=f"lockstep SITL {lo:.2f}x real time vs offline {of:.1f}x, {duration:g} s circle, "
            f"median of {repeats} alternating runs, CAN {can}; with a free companion and free "
            f"hops this plant's CPU per period would allow {bound:.2f}",
            higher_is_better=True,
            details={
                "lockstep_x": lo,
                "offline_x": of,
                "plant_only_bound": bound,
                "runs": runs,
                "logs": str(tmp),
            },
        )
    ]


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--can", choices=["hub", "remote"], default="hub")
    a = ap.parse_args()
    for r in run(a.quick, a.can):
        loads = [round(x["load_1min_before"], 2) for x in r.details["runs"]]
        print(f"{r.name}: {r.value:.3f} ({r.note}); load {loads}")
        for x in r.details["runs"]:
            print("  ", x)
