"""Body-rate step response on our water plant: real PX4 SITL beside the stand-in's PX4 rate loop.

    PX4_SITL_DIR=/path/to/bundle .venv/bin/python bench/px4_rate_step.py \\
        [--version v1.15.2] [--instance 14] [--step 0.2] [--axis roll --axis pitch --axis yaw] \\
        [--param MC_ROLLRATE_K=3.43 ...] [--standin-only]

Roll-, pitch- and yaw-rate steps (``sitl_plant.px4sitl.rate_step``: thrust at half the weight,
each step held for its window, then reversed) through PX4's own SITL build on our plant as its
HIL simulator, and through the stand-in's port of the same version's rate loop; both with PX4's
default gains and filters unless ``--param`` sets others (on both). Prints rise time (10 → 90 %)
and overshoot side by side, their agreement, and the machine's load (the responses are in
simulated time and do not depend on it; the wall time does).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from sitl_plant.px4sitl.rate_step import (
    AXES,
    StepPlan,
    agreement,
    format_table,
    px4_steps,
    standin_steps,
    step_metrics,
)
from sitl_plant.px4sitl.runner import Px4SitlError, find_build


def _param(text: str) -> tuple[str, float]:
    name, _, value = text.partition("=")
    return name, float(value)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--version", default="v1.15.2", help="PX4 version (bundle folder) and the emulated one")
    ap.add_argument("--instance", type=int, default=14, help="PX4 SITL instance (ports + i)")
    ap.add_argument("--step", type=float, default=0.2, help="rate step, rad/s")
    ap.add_argument("--axis", action="append", choices=AXES, help="axes (default all three)")
    ap.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--standin-only", action="store_true", help="no real PX4")
    a = ap.parse_args(argv)
    plan = StepPlan(step_rad_s=a.step, axes=tuple(a.axis or AXES))
    extra = dict(a.param)
    version = tuple(int(x) for x in a.version.lstrip("v").split("."))
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    rows = []
    standin = {ax: step_metrics(tr) for ax, tr in standin_steps(plan, version, extra).items()}  # type: ignore[arg-type]
    real = {}
    if not a.standin_only:
        try:
            build = find_build(a.version)
        except Px4SitlError as e:
            print(f"px4_rate_step: {e}", file=sys.stderr)
            return 2
        t0 = time.monotonic()
        with tempfile.TemporaryDirectory() as tmp:
            traces = px4_steps(build, plan, Path(tmp) / "px4", a.instance, extra)
        real = {ax: step_metrics(tr) for ax, tr in traces.items()}
        print(f"real PX4 {build.version}: {time.monotonic() - t0:.0f} s wall")
    for ax in plan.axes:
        if ax in real:
            rows.append((f"PX4 {a.version} SITL", ax, real[ax]))
        rows.append((f"stand-in {a.version}", ax, standin[ax]))
    print(f"step {a.step} rad/s, params {extra or 'PX4 defaults'} (+ airframe)")
    for line in format_table(rows):
        print(line)
    for ax in real:
        rise, over = agreement(standin[ax], real[ax])
        rise_txt = "n/a" if rise is None else f"{100 * rise:.1f} %"
        print(f"agreement {ax:5s}: rise {rise_txt}, overshoot {over:.1f} points of the step")
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
