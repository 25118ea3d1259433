"""cdr-plant and cdr-companion with no arguments meet on loopback (MAVLink and CAN), and the
plant's CLI defaults are the stand-in's own."""

from __future__ import annotations

from can_paddles.bus import BusConfig, parse_host_port
from companion.process.settings import load_settings
from mavlink_bridge.links import parse_link
from sitl_plant.px4.standin import Px4StandInConfig
from sitl_plant.sitl.plant_cli import DEFAULT_CAN_SERVER, build_parser


def test_default_mavlink_and_can_meet() -> None:
    plant = build_parser().parse_args([])
    companion = load_settings(None, [])
    # MAVLink: the plant's onboard endpoint sends to the port the companion listens on.
    _local, remote = (int(x) for x in plant.mavlink_udp.split(":"))
    link = parse_link(companion.mavlink.link)
    assert link.port == remote and link.host in ("127.0.0.1", "localhost", "0.0.0.0")
    # CAN: with no CAN option the plant hosts the python-can-remote server the companion joins.
    assert plant.can is None and plant.can_hub is None and plant.can_server is None
    host, port = parse_host_port(DEFAULT_CAN_SERVER)
    bus = BusConfig.parse(companion.can.bus)
    assert bus.interface == "remote" and bus.channel == f"ws://{host}:{port}/"


def test_plant_cli_defaults_are_the_standin_defaults() -> None:
    plant = build_parser().parse_args([])
    standin = Px4StandInConfig()
    assert plant.px4_version == standin.px4_version
    assert plant.com_obl_rc_act == standin.com_obl_rc_act
    assert plant.com_of_loss_t == standin.com_of_loss_t_s


def test_profiling_runs_the_console_module_and_makes_its_directory(tmp_path, monkeypatch) -> None:
    """With CDR_PROFILE_DIR the plant runs under the CPU-clock profiler, whose file is written
    at exit: a directory that does not exist yet is made first (the profile was lost)."""
    from sitl_plant.sitl.procs import console_command

    prof = tmp_path / "not" / "there"
    monkeypatch.setenv("CDR_PROFILE_DIR", str(prof))
    monkeypatch.setenv("CDR_PROFILE_CLOCK", "cpu")
    cmd = console_command("cdr-plant")
    assert cmd[1:3] == ["-m", "sitl_plant.sitl.cpuprofile"] and cmd[3].startswith(str(prof / "cdr-plant-"))
    assert prof.is_dir()
