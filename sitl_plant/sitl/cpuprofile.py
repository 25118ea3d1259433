"""Run a console module under cProfile timed by CPU time, from the mission's start.

``python -m sitl_plant.sitl.cpuprofile OUT MODULE [ARGS...]`` runs ``MODULE`` as ``__main__``
(e.g. ``sitl_plant.sitl.plant_cli``, ``companion.process.cli``) and writes a ``pstats`` file
to ``OUT`` when it exits. The profiler's clock is ``time.process_time``, so time spent asleep
in ``select`` is not counted: the profile is where the CPU goes. It is enabled at the physics
epoch in the plant (``Px4StandIn.restart_streams``) and when the companion enters MISSION,
so set-up is left out. A measuring aid: cProfile multiplies the cost of every call, most for
the smallest functions. The demo uses it for both processes with ``CDR_PROFILE_DIR=DIR`` and
``CDR_PROFILE_CLOCK=cpu`` (``sitl_plant.sitl.procs.console_command``).
"""

from __future__ import annotations

import cProfile
import runpy
import sys
import time
from typing import Any


def main(argv: list[str]) -> None:
    out, module, *args = argv
    sys.argv = [module, *args]
    prof = cProfile.Profile(time.process_time)

    from companion.process.app import CompanionApp
    from sitl_plant.px4.standin import Px4StandIn

    restart_streams = Px4StandIn.restart_streams
    start_mission = CompanionApp._start_mission

    def profiled_restart(self: Px4StandIn, t_s: float) -> None:
        prof.enable()
        restart_streams(self, t_s)

    def profiled_start(self: CompanionApp, *a: Any) -> None:
        prof.enable()
        start_mission(self, *a)

    Px4StandIn.restart_streams = profiled_restart  # type: ignore[method-assign]
    CompanionApp._start_mission = profiled_start  # type: ignore[method-assign,assignment]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit:
        pass
    finally:
        prof.disable()
        prof.dump_stats(out)


if __name__ == "__main__":
    main(sys.argv[1:])
