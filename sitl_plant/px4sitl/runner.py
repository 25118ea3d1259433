"""Find a PX4 SITL build and run it headless in a fresh work directory.

A build is a folder with ``bin/px4`` and ``etc/`` (PX4's ROMFS): either a version folder of a
bundle of builds (``$PX4_SITL_DIR/v1.15.2/``) or a user's own ``make px4_sitl`` output
(``PX4-Autopilot/build/px4_sitl_default``). :func:`find_build` looks, in order, at an explicit
path, then at ``$PX4_SITL_DIR``. PX4 is started as its own ``Tools/sitl_run.sh`` /
``px4-rc`` scripts expect: from ``WORKDIR/rootfs`` with ``bin`` and ``etc`` beside it, so
parameters and logs stay in ``WORKDIR``.

Ports of PX4 SITL instance ``i`` (``px4-rc.mavlink``): the GCS link listens on UDP 18570 + i and
sends to 14550 (every instance: it is started without ``-o``) until a ground station has sent it a
datagram, then answers that address; the onboard (companion) link listens on 14580 + i and sends
to 14540 + i (to 14549 for every instance above 9: ``[ "$px4_instance" -gt 9 ] &&
udp_offboard_port_remote=14549``), likewise until it has heard a datagram; an external
simulator (``-m none_iris``; ``iris`` on 1.13) is a TCP server on 4560 + i. The instance's
MAVLink system id is i + 1 (``rcS``: ``MAV_SYS_ID $((px4_instance+1))``).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig

#: Environment variable naming a build or a folder of version builds.
ENV_VAR = "PX4_SITL_DIR"
DEFAULT_VERSION = "v1.15.2"
_READY_LINES = ("Startup script returned", "Waiting for simulator")


class Px4SitlError(RuntimeError):
    """A PX4 SITL build is missing or did not start; the message says which and why."""


@dataclass(frozen=True, slots=True)
class Px4SitlBuild:
    """One PX4 SITL build: ``root/bin/px4`` and ``root/etc``."""

    root: Path
    version: str  # "v1.15.2"; from the folder name or the build's version file, "unknown" otherwise

    @property
    def px4(self) -> Path:
        return self.root / "bin" / "px4"

    @property
    def etc(self) -> Path:
        return self.root / "etc"

    @property
    def version_tuple(self) -> tuple[int, int, int]:
        m = re.match(r"v?(\d+)\.(\d+)\.(\d+)", self.version)
        return (int(m[1]), int(m[2]), int(m[3])) if m else (0, 0, 0)

    @property
    def has_sih(self) -> bool:
        """PX4's built-in SIH physics in SITL (1.14 and later)."""
        return self.version_tuple >= (1, 14, 0)


@dataclass(frozen=True, slots=True)
class Px4Ports:
    """UDP/TCP ports of one PX4 SITL instance (see the module docstring)."""

    instance: int = 0

    @property
    def onboard_px4(self) -> int:
        return 14580 + self.instance

    @property
    def onboard_remote(self) -> int:
        """Where PX4 sends its onboard link until it hears a datagram (shared 14549 above 9)."""
        return 14540 + self.instance if self.instance <= 9 else 14549

    @property
    def gcs_px4(self) -> int:
        return 18570 + self.instance

    @property
    def gcs_remote(self) -> int:
        return 14550

    @property
    def mav_sys_id(self) -> int:
        return self.instance + 1

    @property
    def simulator_tcp(self) -> int:
        return 4560 + self.instance


def _is_build(path: Path) -> bool:
    return (path / "bin" / "px4").is_file() and (path / "etc").is_dir()


def _version_of(path: Path) -> str:
    if re.match(r"v\d+\.\d+\.\d+", path.name):
        return path.name
    return "unknown"


def list_builds(sitl_dir: str | os.PathLike[str] | None = None) -> list[Px4SitlBuild]:
    """Every build in ``sitl_dir`` (default ``$PX4_SITL_DIR``): the folder itself or its version folders."""
    where = sitl_dir if sitl_dir is not None else os.environ.get(ENV_VAR)
    if not where:
        return []
    root = Path(where).expanduser().resolve()
    if _is_build(root):
        return [Px4SitlBuild(root, _version_of(root))]
    if not root.is_dir():
        return []
    found = [Px4SitlBuild(p, _version_of(p)) for p in sorted(root.iterdir()) if _is_build(p)]
    return sorted(found, key=lambda b: b.version_tuple)


def find_build(version: str | None = None, sitl_dir: str | os.PathLike[str] | None = None) -> Px4SitlBuild:
    """The build of ``version`` (e.g. "v1.15.2"; default the newest) or :class:`Px4SitlError`."""
    builds = list_builds(sitl_dir)
    if not builds:
        where = sitl_dir if sitl_dir is not None else os.environ.get(ENV_VAR)
        raise Px4SitlError(
            f"no PX4 SITL build found (set {ENV_VAR} to a folder with bin/px4 and etc/, "
            f"or to a folder of version folders; looked at {where!r})"
        )
    if version is None:
        return builds[-1]
    want = version if version.startswith("v") else "v" + version
    for b in builds:
        if b.version == want:
            return b
    raise Px4SitlError(f"no PX4 SITL build {want} (have {', '.join(b.version for b in builds)})")


def prepare_workdir(build: Px4SitlBuild, workdir: Path) -> Path:
    """Lay out ``workdir`` (bin/ with px4 and its command links, etc/ → the build, rootfs/)."""
    bin_dir = workdir / "bin"
    bin_dir.mkdir(parents=True, exist_ok=True)
    (workdir / "rootfs").mkdir(exist_ok=True)

    def link(target: Path, name: Path) -> None:
        if name.is_symlink() or name.exists():
            name.unlink()
        name.symlink_to(target)

    link(build.px4, bin_dir / "px4")
    alias = build.root / "bin" / "px4-alias.sh"
    if alias.is_file():
        (bin_dir / "px4-alias.sh").write_bytes(alias.read_bytes())
    commands = build.root / "bin" / "commands.txt"
    if commands.is_file():
        names = [c.strip() for c in commands.read_text().split() if c.strip()]
    else:  # a make build: bin/ already holds px4-<command> links
        names = [p.name for p in (build.root / "bin").iterdir() if p.name.startswith("px4-")]
    for c in names:
        if c != "px4-alias.sh":
            link(Path("px4"), bin_dir / c)
    link(build.etc, workdir / "etc")
    return workdir / "rootfs"


class Px4Sitl:
    """A running PX4 SITL instance (a context manager: started on enter, stopped on exit).

    ``model``: ``sihsim_quadx`` (PX4's SIH physics, ≥ 1.14) or ``none_iris`` (external simulator
    on TCP 4560 + instance; on 1.13 the model is ``iris``, always external). Parameters are
    set over MAVLink once it runs (``mavlink_bridge.params.ParamClient``): the builds' start-up
    scripts (``etc/init.d-posix/rcS``, 1.13.3 to 1.15.2) read no parameter from the environment.
    """

    def __init__(
        self,
        build: Px4SitlBuild,
        workdir: Path,
        model: str = "sihsim_quadx",
        instance: int = 0,
        env: Mapping[str, str] | None = None,
        fresh_params: bool = True,
    ) -> None:
        if model.startswith("sihsim") and not build.has_sih:
            raise Px4SitlError(f"PX4 {build.version} has no SIH in SITL: use an external simulator model")
        self.build, self.workdir, self.model, self.ports = build, Path(workdir), model, Px4Ports(instance)
        self.extra_env = dict(env or {})
        self.fresh_params = fresh_params
        self.process: subprocess.Popen[bytes] | None = None

    @property
    def log_path(self) -> Path:
        return self.workdir / "px4.log"

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def start(self, ready_timeout_s: float = 60.0) -> None:
        """Start PX4 and return once its start-up script has run (or it waits for a simulator)."""
        rootfs = prepare_workdir(self.build, self.workdir)
        if self.fresh_params:  # PX4 keeps PARAM_SETs in rootfs/parameters*.bson across boots
            for name in ("parameters.bson", "parameters_backup.bson"):
                (rootfs / name).unlink(missing_ok=True)
        env = dict(os.environ)
        env.update(self.extra_env)
        env["HEADLESS"] = "1"
        external = not self.model.startswith("sihsim")
        env["PX4_SIMULATOR"] = "none" if external else "sihsim"
        if self.build.version_tuple < (1, 14, 0):
            env["PX4_SIM_MODEL"] = self.model.removeprefix("none_")
            argv = [
                "../bin/px4",
                "-i",
                str(self.ports.instance),
                "-d",
                "../etc",
                "-s",
                "etc/init.d-posix/rcS",
            ]
        else:
            env["PX4_SIM_MODEL"] = self.model
            # -w makes PX4 link rootfs/etc to the data path itself (without it, it assumes the
            # working directory already is a prepared rootfs).
            argv = [
                "../bin/px4",
                "-i",
                str(self.ports.instance),
                "-d",
                "-w",
                str(rootfs),
                str(self.workdir / "etc"),
            ]
        log = open(self.log_path, "wb")  # noqa: SIM115 - the child owns it for its lifetime
        self.process = subprocess.Popen(
            argv,
            cwd=rootfs,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        log.close()
        self.wait_for_log(_READY_LINES, ready_timeout_s)

    def wait_for_log(
        self, needles: tuple[str, ...], timeout_s: float, sleep: Callable[[float], None] = time.sleep
    ) -> str:
        """Wait until one of ``needles`` is in PX4's log; the needle found. Raises if PX4 exits."""
        deadline = time.monotonic() + timeout_s
        while True:
            text = self.log_text()
            for n in needles:
                if n in text:
                    return n
            if self.process is not None and self.process.poll() is not None:
                tail = "\n".join(text.splitlines()[-5:])
                raise Px4SitlError(f"PX4 {self.build.version} exited with {self.process.returncode}: {tail}")
            if time.monotonic() > deadline:
                raise Px4SitlError(
                    f"PX4 {self.build.version} did not print {needles} within {timeout_s:.0f} s"
                )
            sleep(0.1)

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after ``timeout_s`` (a PX4 waiting for its simulator needs it)."""
        p = self.process
        if p is None or p.poll() is not None:
            return None if p is None else p.returncode
        try:
            os.killpg(p.pid, signal.SIGTERM)
            return p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            return p.wait()
        except ProcessLookupError:
            return p.wait()

    def __enter__(self) -> Px4Sitl:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


GCS_SYSID = 255
GCS_COMPID = 190


#: What an operator that sets PX4 up and watches a flight reads on the GCS link: the state
#: (HEARTBEAT), PX4's clock and local position (ATTITUDE, LOCAL_POSITION_NED), its messages,
#: and the replies to its commands, parameter reads and version request.
OPERATOR_RX_IDS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mavlink.MAVLINK_MSG_ID_STATUSTEXT,
        mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
        mavlink.MAVLINK_MSG_ID_PARAM_VALUE,
        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    }
)


def gcs_link(
    px4: Px4Sitl, rx_ids: frozenset[int] | None = None, on_autopilot_time: bool = False
) -> AutopilotLink:
    """An operator's MAVLink link to PX4's GCS port (PX4 answers the address it hears from).
    ``rx_ids`` (e.g. :data:`OPERATOR_RX_IDS`): read only those messages of PX4's GCS streams.
    ``on_autopilot_time``: the link's command, parameter and wait windows on PX4's clock
    (:meth:`AutopilotLink.command_time`), for a PX4 in lockstep with a simulator."""
    return AutopilotLink(
        AutopilotLinkConfig(
            link=f"udpout://127.0.0.1:{px4.ports.gcs_px4}",
            own_sysid=GCS_SYSID,
            own_compid=GCS_COMPID,
            autopilot_sysid=px4.ports.mav_sys_id,
            rx_ids=rx_ids,
            on_autopilot_time=on_autopilot_time,
        )
    )
