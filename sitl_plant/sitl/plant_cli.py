"""``cdr-plant``: the simulated robot, its PX4 autopilot and its paddle drives, in one process.

    cdr-plant                                  # real time, UDP 14580 → 14540 (PX4 SITL ports)
    cdr-plant --lockstep --can-hub @cdr-plant --duration 60   # companion: --can unixcan:@cdr-plant
    cdr-plant --lockstep --can-server 127.0.0.1:0 --duration 60   # python-can-remote instead
    cdr-plant --serial /tmp/cdr-telem2         # also a virtual serial port (pty) for MAVLink
    cdr-plant --can socketcan:vcan0            # drives on a SocketCAN bus instead
    cdr-plant --no-autopilot --can socketcan:can0   # HIL: real PX4, emulated drives only
    cdr-plant --no-drives                      # HIL: real ODrives, emulated autopilot only

Once everything is open it prints one line ``READY {json}`` (ports, serial path, CAN URL)
on stdout, and at exit one line ``PLANT_SUMMARY {json}``. Every server binds 127.0.0.1
unless ``--bind`` names another address explicitly. SIGINT/SIGTERM stop cleanly, with the
truth log complete.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from pathlib import Path
from typing import Any

import can

from can_paddles.bus import BusConfig, RemoteCanServer, open_bus, parse_host_port
from companion.control.position import circle_reference
from sitl_plant.odrive.emulated import EmulatedDriveConfig, EmulatedDrivePair
from sitl_plant.physics.disturbance import CHANNELS, DisturbanceSpec
from sitl_plant.px4 import Px4StandIn, Px4StandInConfig, UdpEndpointConfig
from sitl_plant.px4.mixer import airframe_params
from sitl_plant.sitl.faults import FaultSpec, FaultSpecError, parse_fault
from sitl_plant.sitl.world import SitlWorld, WorldConfig
from vehicle.model import RobotParams
from vehicle.version import add_version_argument

log = logging.getLogger("cdr.plant")
#: The stand-in's defaults, which the CLI's defaults are.
STANDIN_DEFAULTS = Px4StandInConfig()
#: Where the drives' python-can-remote server listens when no CAN option is given: the bus that
#: cdr-companion's default ``can.bus`` (remote:ws://127.0.0.1:54701/) joins.
DEFAULT_CAN_SERVER = "127.0.0.1:54701"

#: The circle scenario's disturbance (docs/paper.md §6): 1 + N(0, 0.1) on roll and pitch.
CIRCLE_DISTURBANCE = (DisturbanceSpec("roll", 1.0, 0.1), DisturbanceSpec("pitch", 1.0, 0.1))


def _disturbance(text: str) -> DisturbanceSpec:
    """CHANNEL:MEAN[,VARIANCE[,STEP_TIME,STEP_VALUE]]"""
    try:
        ch, _, rest = text.partition(":")
        vals = [float(x) for x in rest.split(",")] if rest else []
        mean = vals[0] if vals else 0.0
        var = vals[1] if len(vals) > 1 else 0.0
        step_t = vals[2] if len(vals) > 2 else None
        step_v = vals[3] if len(vals) > 3 else 0.0
        return DisturbanceSpec(ch, mean, var, step_t, step_v)
    except ValueError as e:
        raise argparse.ArgumentTypeError(
            f"{text!r}: {e}; form CHANNEL:MEAN[,VAR[,T,STEP]], channels {', '.join(CHANNELS)}"
        ) from None


def _fault(text: str) -> FaultSpec:
    try:
        return parse_fault(text)
    except FaultSpecError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _version(text: str) -> tuple[int, int, int]:
    try:
        parts = [int(x) for x in text.split(".")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected MAJOR.MINOR[.PATCH]") from None
    return tuple(([*parts, 0, 0, 0])[:3])  # type: ignore[return-value]


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number of seconds") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be finite and > 0")
    return v


def _pose(text: str) -> tuple[float, float, float]:
    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected X,Y,YAW (m, m, rad)") from None
    return x, y, yaw


def _px4_param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name.strip().upper(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a number") from None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="cdr-plant", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_version_argument(ap)
    ap.add_argument("--lockstep", action="store_true", help="the plant is the clock (deterministic)")
    ap.add_argument("--duration", type=float, help="stop after this much physics time, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--disturbance",
        type=_disturbance,
        action="append",
        help="CHANNEL:MEAN[,VAR[,T,STEP]] (repeatable); default: the circle's",
    )
    ap.add_argument("--no-disturbance", action="store_true")
    ap.add_argument("--start", type=_pose, help="initial X,Y,YAW; default: the circle's start (-2,-8,ψ_d(0))")
    ap.add_argument("--physics-rate", type=float, default=1000.0, help="Hz")
    ap.add_argument(
        "--control-rate",
        type=float,
        default=250.0,
        help="lockstep I/O grid, Hz: the companion's ATTITUDE rate (default 250)",
    )
    ap.add_argument(
        "--peer-timeout",
        "--lockstep-timeout",
        dest="peer_timeout",
        type=_positive,
        default=30.0,
        help="lockstep: wall s without an answer before the companion counts as dead (default 30; "
        "no behaviour depends on it)",
    )
    ap.add_argument("--truth-log", type=Path, help="CSV of the true state, applied outputs, disturbances")
    ap.add_argument("--bind", default="127.0.0.1", help="address every server binds (explicit!)")
    ap.add_argument(
        "--allow-non-loopback",
        action="store_true",
        help="let --bind name an address other than loopback (the servers are then reachable)",
    )
    ap.add_argument("--summary-json", type=Path)
    ap.add_argument(
        "--fault",
        type=_fault,
        action="append",
        default=[],
        metavar="KIND@T[:DURATION][:ARG]",
        help="inject a fault at physics time T (repeatable): mavlink-silence@T:D, "
        "drive-watchdog@T:SIDE, drive-error@T:SIDE:CODE, drive-silent@T:D:SIDE "
        "(see sitl_plant/sitl/faults.py)",
    )
    g = ap.add_argument_group("autopilot stand-in")
    g.add_argument("--no-autopilot", action="store_true", help="no stand-in (a real PX4 is on the bench)")
    g.add_argument(
        "--mavlink-udp",
        default="14580:14540",
        metavar="LOCAL:REMOTE",
        help="onboard UDP link, PX4 SITL style (0 = ephemeral local port)",
    )
    g.add_argument("--gcs-udp", default="18570:14550", metavar="LOCAL:REMOTE|none", help="GCS UDP link")
    g.add_argument("--tcp", type=int, metavar="PORT", help="also serve MAVLink on TCP")
    g.add_argument("--serial", metavar="PATH", help="also a pty serial link, symlinked at PATH")
    g.add_argument(
        "--px4-version", type=_version, default=STANDIN_DEFAULTS.px4_version, help="emulated PX4 version"
    )
    g.add_argument("--com-of-loss-t", type=float, default=1.0, help="offboard loss timeout, s")
    g.add_argument(
        "--com-obl-rc-act",
        type=int,
        default=STANDIN_DEFAULTS.com_obl_rc_act,
        help="offboard loss action (PX4's COM_OBL_RC_ACT; default PX4's)",
    )
    g.add_argument(
        "--px4-settle", type=float, default=0.0, help="s after boot before arming is allowed (PX4 SITL: 25)"
    )
    g.add_argument(
        "--px4-param",
        type=_px4_param,
        action="append",
        metavar="NAME=VALUE",
        help="a PX4 parameter of the stand-in at boot, e.g. COM_DISARM_PRFLT=-1 (repeatable)",
    )
    d = ap.add_argument_group("paddle drives")
    d.add_argument("--no-drives", action="store_true", help="no emulated drives (real ones on the bench)")
    d.add_argument(
        "--can-server",
        metavar="HOST:PORT",
        help=f"host a python-can-remote server (0 = ephemeral); the default when no other CAN option "
        f"is given: {DEFAULT_CAN_SERVER}, where cdr-companion's default bus looks",
    )
    d.add_argument(
        "--can-hub",
        metavar="NAME",
        help="host a Unix-socket CAN hub (unixcan; '@NAME' abstract, else a socket path); "
        "peers join with --can unixcan:NAME",
    )
    d.add_argument("--can", metavar="BUS", help="put the drives on this bus (e.g. socketcan:vcan0)")
    d.add_argument("--nodes", default="0,1", help="LEFT,RIGHT node ids")
    d.add_argument("--watchdog-timeout", type=float, default=0.5, help="drive watchdog, s")
    d.add_argument("--gear-ratio", type=float, default=1.0, help="motor rev per wheel rev")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def _udp(text: str, bind: str) -> UdpEndpointConfig | None:
    if text == "none":
        return None
    local, _, remote = text.partition(":")
    return UdpEndpointConfig(int(local), int(remote), bind_host=bind)


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if a.verbose else logging.INFO,
        stream=sys.stderr,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    if a.no_autopilot and a.no_drives:
        print("cdr-plant: nothing to run (--no-autopilot and --no-drives)", file=sys.stderr)
        return 2
    # The CAN server's websocket threads need the GIL to hand a frame over; with the default
    # 5 ms switch interval a CPU-bound physics loop delays every CAN frame by up to 5 ms
    # (the world also sleeps on the bus, not polls it, while it waits for the companion).
    sys.setswitchinterval(1e-3)
    start = a.start or (-2.0, -8.0, circle_reference(0.0).yaw_rad)
    dist = () if a.no_disturbance else tuple(a.disturbance or CIRCLE_DISTURBANCE)
    ready: dict[str, Any] = {"lockstep": a.lockstep}
    standin = server = bus = None
    try:
        if not a.no_autopilot:
            standin = Px4StandIn(
                Px4StandInConfig(
                    onboard_udp=_udp(a.mavlink_udp, a.bind),
                    gcs_udp=_udp(a.gcs_udp, a.bind),
                    tcp_port=a.tcp,
                    tcp_bind_host=a.bind,
                    allow_non_loopback=a.allow_non_loopback,
                    serial_link_path=a.serial,
                    px4_version=a.px4_version,
                    com_of_loss_t_s=a.com_of_loss_t,
                    com_obl_rc_act=a.com_obl_rc_act,
                    estimator_settle_s=a.px4_settle,
                    param_overrides={**airframe_params(RobotParams()), **dict(a.px4_param or ())},
                )
            )
            ready["mavlink_udp_port"] = (
                standin.udp_port("onboard") if "onboard" in standin.endpoints else None
            )
            ready["gcs_udp_port"] = standin.udp_port("gcs") if "gcs" in standin.endpoints else None
            ready["tcp_port"] = standin.tcp_port if "tcp" in standin.endpoints else None
            ready["serial"] = standin.serial_path
        drives = None
        if not a.no_drives:
            if a.can_hub:
                bus = open_bus(BusConfig("unixcan", a.can_hub, kwargs={"listen": True}))
                ready["can_bus"] = f"unixcan:{a.can_hub}"
            elif a.can_server or not a.can:
                host, port = parse_host_port(a.can_server or DEFAULT_CAN_SERVER)
                server = RemoteCanServer(
                    host,
                    port,
                    channel=f"cdr-plant-{time.monotonic_ns()}",
                    allow_non_loopback=a.allow_non_loopback,
                ).start()
                bus = open_bus(server.local_config())
                ready["can_url"] = server.url
            else:
                bus = open_bus(BusConfig.parse(a.can or "virtual:cdr"))
                ready["can_bus"] = a.can or "virtual:cdr"
            left, right = (int(x) for x in a.nodes.split(","))
            drives = EmulatedDrivePair(
                bus,
                (left, right),
                EmulatedDriveConfig(watchdog_enabled=True, watchdog_timeout_s=a.watchdog_timeout),
            )
    except (OSError, ValueError, can.CanError) as e:
        print(f"cdr-plant: {e}", file=sys.stderr)
        return 2
    try:
        world = SitlWorld(
            WorldConfig(
                physics_hz=a.physics_rate,
                lockstep=a.lockstep,
                peer_timeout_s=a.peer_timeout,
                seed=a.seed,
                disturbance=dist,
                x0_m=start[0],
                y0_m=start[1],
                yaw0_rad=start[2],
                gear_ratio=a.gear_ratio,
                truth_log=a.truth_log,
                io_every_steps=max(1, round(a.physics_rate / a.control_rate)) if a.lockstep else 1,
                faults=tuple(a.fault),
            ),
            standin,
            drives,
        )
    except ValueError as e:
        print(f"cdr-plant: {e}", file=sys.stderr)
        if standin is not None:
            standin.close()
        return 2
    stop = False

    def on_signal(signum: int, _frame: object) -> None:
        nonlocal stop
        stop = True
        world.stop_requested = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    print("READY " + json.dumps(ready), flush=True)
    if a.lockstep:
        print(
            "cdr-plant: lockstep: simulated time runs with the wall clock until the companion answers "
            "an ATTITUDE, then steps once per answer; the physics start when PX4 is armed in OFFBOARD",
            file=sys.stderr,
            flush=True,
        )
    wall0 = time.monotonic()
    try:
        while not stop:
            world.step()
            if a.duration is not None and world.physics_t_s >= a.duration - 1e-9:
                break
            world.pace()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        wall = time.monotonic() - wall0
        world.close()
        summary = {
            "physics_time_s": world.physics_t_s,
            "sim_time_s": world.t_s,
            "wall_time_s": wall,
            "epoch_s": world.epoch_s,
            "world": world.counters.__dict__,
            "physics_wall_s": (time.monotonic() - world.epoch_wall_s) if world.epoch_wall_s else None,
            "control_rate_hz": a.control_rate,
            "physics_cpu_s": (time.process_time() - world.epoch_cpu_s)
            if world.epoch_cpu_s is not None
            else None,
            "faults": world.faults.report(),
        }
        if standin is not None:
            summary["standin"] = standin.counters.__dict__
            summary["mavlink"] = {k: c.__dict__ for k, c in standin.link_counters().items()}
            standin.close()
        if drives is not None:
            summary["can"] = drives.counters.as_dict()
        if bus is not None:
            bus.shutdown()
        if server is not None:
            server.stop()
        line = json.dumps(summary, default=str)
        print("PLANT_SUMMARY " + line, flush=True)
        if a.summary_json:
            a.summary_json.parent.mkdir(parents=True, exist_ok=True)
            a.summary_json.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
