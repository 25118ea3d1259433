"""cdr-companion settings: typed, frozen, parsed once from TOML and checked before anything moves.

Sources, merged in order: the embedded ``default_config.toml``, the user's ``--config FILE``,
then ``--set SECTION.KEY=VALUE`` overrides whose values are TOML literals (a bare word is a
string: ``--set mission.name=hold``). :func:`load_settings` returns one :class:`Settings`
or raises :class:`SettingsError` with one line naming the key, the value and what is
allowed. Booleans are ``true``/``false`` only; every number has a unit and a range; the
cross-field rules are in :func:`check_settings`. :func:`settings_toml` prints TOML that
``--config`` reads back, and :func:`reference_markdown` the reference page (docs/settings.md).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import can
import tomli_w

from can_paddles.bus import BusConfig
from companion.control.barrier import ErrorBounds
from companion.control.flight import FlightConfig, FlightController
from companion.control.prediction import butterworth2_group_delay_s
from companion.control.registry import ATTITUDE_IDS, YAW_IDS, make_attitude_law, make_yaw_law
from mavlink_bridge.links import LinkStringError, parse_link
from mavlink_bridge.profiles import SetpointProfile
from vehicle.model import RobotParams

MISSION_NAMES = ("hold", "circle", "attitude-steps", "attitude-sine", "yaw-rate", "waypoints")
PROFILE_NAMES = tuple(p.value for p in SetpointProfile)
AXES = ("roll", "pitch", "yaw")


class SettingsError(ValueError):
    """A setting that cannot be used; the message is one line naming key, value and what is allowed."""


def setting(
    default: Any,
    doc: str,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    choices: tuple[str, ...] | None = None,
    lo_open: bool = False,
) -> Any:
    """A settings field: default, meaning, unit, range [lo, hi] (``lo_open``: lo excluded), choices."""
    meta = {"doc": doc, "unit": unit, "lo": lo, "hi": hi, "choices": choices, "lo_open": lo_open}
    if isinstance(default, dict):
        frozen = types.MappingProxyType(dict(default))
        return field(default_factory=lambda: frozen, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class MavlinkSettings:
    link: str = setting(
        "udpin://127.0.0.1:14540",
        "link to the autopilot: udpin://HOST:PORT, udpout://HOST:PORT, tcpin://, tcpout://, "
        "serial:///dev/ttyX:BAUD (PX4 SITL's onboard link is udpin://127.0.0.1:14540)",
    )
    autopilot_sysid: int = setting(1, "the autopilot's MAVLink system id", lo=1, hi=255)
    autopilot_compid: int = setting(1, "the autopilot's MAVLink component id", lo=1, hi=255)
    own_sysid: int = setting(1, "the companion's system id (component 191, onboard computer)", lo=1, hi=255)
    profile: str = setting(
        "actuator-legacy",
        "how the command reaches PX4: actuator-legacy (PX4 <= 1.13), actuator-set (>= 1.14), "
        "rates (stock PX4, its rate loop)",
        choices=PROFILE_NAMES,
    )
    position_rate_hz: float = setting(50.0, "LOCAL_POSITION_NED stream rate requested", "Hz", 1.0, 1000.0)
    signing_key: str = setting(
        "", "MAVLink 2 signing key file (32 raw bytes or 64 hex digits); empty = unsigned link"
    )
    require_signed: bool = setting(False, "refuse every unsigned or wrongly signed frame (needs signing_key)")
    link_id: int = setting(0, "link id put in our signatures", lo=0, hi=255)
    min_rate_fraction: float = setting(
        0.9,
        "refuse to fly when the delivered ATTITUDE rate, measured after requesting it, is below "
        "this fraction of control.rate_hz (PX4 sends ATTITUDE only at its estimator's rate)",
        lo=0.1,
        hi=1.0,
    )
    rate_measure_s: float = setting(
        1.0, "how long the delivered stream rates are measured, on the autopilot's clock", "s", 0.1, 10.0
    )


@dataclass(frozen=True)
class CanSettings:
    bus: str = setting(
        "remote:ws://127.0.0.1:54701/",
        "CAN bus of the paddle drives: INTERFACE:CHANNEL[@BITRATE][,KEY=VALUE] "
        "(socketcan:can0 on the robot, remote:ws://HOST:PORT/ for cdr-plant's server) or none",
    )
    left_node: int = setting(0, "CANSimple node id of the left drive", lo=0, hi=63)
    right_node: int = setting(1, "CANSimple node id of the right drive", lo=0, hi=63)
    gear_ratio: float = setting(1.0, "motor revolutions per wheel revolution", "rev/rev", 0.01, 100.0)
    invert_left: bool = setting(False, "the left motor turns backwards for a forward wheel speed")
    invert_right: bool = setting(False, "the right motor turns backwards for a forward wheel speed")
    lost_timeout_s: float = setting(
        0.5, "a drive is lost after this long without a heartbeat", "s", 0.05, 10.0
    )
    resend_period_s: float = setting(
        0.05, "re-send the wheel speeds at least this often (feeds the drives' watchdog)", "s", 0.001, 10.0
    )
    input_mode: str = setting(
        "passthrough",
        "ODrive input mode (the drive's own ramp adds lag to the yaw loop)",
        choices=("passthrough", "vel_ramp"),
    )
    require_drives: bool = setting(True, "refuse to fly when a drive is missing or in error")
    ready_timeout_s: float = setting(3.0, "how long to wait for both drives in closed loop", "s", 0.1, 60.0)


@dataclass(frozen=True)
class GainSettings:
    """Per-law gain overrides of the law's parameter dataclass (names checked against it)."""

    roll: Mapping[str, float] = setting({}, "roll law gain overrides, e.g. {k1 = 1.0}")
    pitch: Mapping[str, float] = setting({}, "pitch law gain overrides")
    yaw: Mapping[str, float] = setting(
        {"k1": 3.0, "i1": 0.5},
        "yaw law gain overrides (Table 3's k1 = 10, i1 = 2 ring with the wheels' lag); "
        "the yaw-rate limit is limits.yaw_rate_rad_s, not r_max here",
    )


@dataclass(frozen=True)
class ControlSettings:
    rate_hz: float = setting(
        250.0, "ATTITUDE stream rate requested; one control cycle per ATTITUDE", "Hz", 10.0, 1000.0
    )
    roll: str = setting("ntsmbc_rbf", "roll law", choices=ATTITUDE_IDS)
    pitch: str = setting("ntsmbc_rbf", "pitch law", choices=ATTITUDE_IDS)
    yaw: str = setting("aismbc_rbf", "yaw law", choices=YAW_IDS)
    torque_limit_nm: tuple[float, float, float] = setting(
        (1.5, 1.5, 0.8), "torque limits roll, pitch, yaw", "N·m", 0.0, 20.0, lo_open=True
    )
    ref_filter_rad_s: float = setting(8.0, "roll/pitch reference filter bandwidth", "rad/s", 0.1, 100.0)
    attitude_timeout_s: float = setting(
        0.1, "attitude older than this: wheels to 0, no setpoints, state link-lost", "s", 0.005, 10.0
    )
    position_timeout_s: float = setting(
        0.5,
        "in a position mission, a position older than this (autopilot time) is a link loss",
        "s",
        0.02,
        10.0,
    )
    clock: str = setting(
        "wall",
        "what the staleness timeouts run on: wall (real time) or autopilot (the time_boot_ms the "
        "autopilot's messages carry; lockstep SITL, where the plant is the clock)",
        choices=("wall", "autopilot"),
    )
    yaw_rate_prediction: str = setting(
        "model",
        "yaw rate the laws see: model (predicted over the loop's delay, gyro_cutoff_hz's group "
        "delay + loop_delay_s, from the commanded yaw torque through the wheels' lag; "
        "docs/paper.md §8) or measured (the autopilot's rate as it arrives, the paper's law)",
        choices=("model", "measured"),
    )
    gyro_cutoff_hz: float = setting(
        40.0,
        "the autopilot's gyro low-pass cut-off (PX4 IMU_GYRO_CUTOFF; 0 = unfiltered): its group "
        "delay sqrt(2)/(2 pi f) is part of the yaw-rate prediction horizon",
        "Hz",
        0.0,
        1000.0,
    )
    loop_delay_s: float = setting(
        0.008,
        "the rest of the delay from the autopilot's rate sample to the wheels acting (ATTITUDE "
        "transport, the cycle, the CAN path): part of the yaw-rate prediction horizon",
        "s",
        0.0,
        0.05,
    )
    gains: GainSettings = field(default_factory=GainSettings, metadata={"doc": "per-law gain overrides"})


@dataclass(frozen=True)
class LimitSettings:
    roll_deg: tuple[float, float] = setting(
        (-12.0, 12.0), "roll limits (barrier bounds and the position loop's clip)", "deg", -45.0, 45.0
    )
    pitch_deg: tuple[float, float] = setting(
        (-15.0, 5.0), "pitch limits (barrier bounds and the position loop's clip)", "deg", -45.0, 45.0
    )
    yaw_rate_rad_s: float = setting(
        0.3,
        "yaw-rate limit: the yaw law's r_max (its rate reference is kept below it) and the "
        "rates profile's body yaw-rate clip",
        "rad/s",
        0.0,
        3.0,
        lo_open=True,
    )


@dataclass(frozen=True)
class MissionSettings:
    name: str = setting("circle", "mission", choices=MISSION_NAMES)
    duration_s: float = setting(60.0, "mission length", "s", 0.0, 86400.0, lo_open=True)
    radius_m: float = setting(10.0, "circle radius", "m", 0.0, 1000.0, lo_open=True)
    omega_rad_s: float = setting(0.2, "circle angular rate (= its yaw rate)", "rad/s", 0.0, 3.0, lo_open=True)
    yaw_rate_rad_s: float = setting(0.2, "yaw-rate mission's rate", "rad/s", -3.0, 3.0)
    waypoints: tuple[tuple[float, float], ...] = setting(
        ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0)), "waypoints, NED x, y", "m", -1e5, 1e5
    )
    speed_m_s: float = setting(1.0, "waypoints cruise speed", "m/s", 0.0, 10.0, lo_open=True)
    spinup_s: float = setting(
        1.5,
        "before the mission's clock starts: hold the start pose under flight thrust this long, so "
        "the autopilot's estimator has seen the vehicle leave rest before it moves (PX4's land "
        "detector republishes within 1 s a change that EKF2 dropped); 0 = none",
        "s",
        0.0,
        60.0,
    )


@dataclass(frozen=True)
class RunSettings:
    arm: bool = setting(
        False, "enter OFFBOARD and arm ourselves (normally the operator does); retried while PX4 refuses"
    )
    log: str = setting(
        "out/flight.csv", "flight log CSV path (relative to the working directory); empty = none"
    )
    connect_timeout_s: float = setting(
        30.0, "how long to wait for the autopilot's heartbeat and for the CAN server", "s", 0.1, 3600.0
    )
    stop_action: str = setting(
        "disarm",
        "what a safe stop commands: disarm, or hold (AUTO.LOITER; rates profile only, since PX4 "
        "keeps driving actuator-profile outputs in Hold)",
        choices=("disarm", "hold"),
    )
    stop_confirm_timeout_s: float = setting(
        3.0,
        "how long a safe stop waits for the autopilot to confirm (with control.clock = autopilot, "
        "on the autopilot's time)",
        "s",
        0.1,
        60.0,
    )
    arm_timeout_s: float = setting(
        60.0,
        "with arm: how long to retry arming while PX4 refuses (its estimator settles ~25 s after boot)",
        "s",
        1.0,
        3600.0,
    )
    arm_retry_s: float = setting(1.0, "with arm: period of the OFFBOARD and arm requests", "s", 0.1, 10.0)
    dead_peer_timeout_s: float = setting(
        10.0,
        "with control.clock = autopilot: no message at all for this long (wall clock) is a dead peer, "
        "and a command's or parameter read's wait ends once the autopilot's time has stood still this long",
        "s",
        0.5,
        3600.0,
    )
    status_period_s: float = setting(
        1.0, "status line period during the mission, autopilot time; 0 = none", "s", 0.0, 3600.0
    )


@dataclass(frozen=True)
class Settings:
    mavlink: MavlinkSettings = field(default_factory=MavlinkSettings)
    can: CanSettings = field(default_factory=CanSettings)
    control: ControlSettings = field(default_factory=ControlSettings)
    model: RobotParams = field(default_factory=RobotParams)
    limits: LimitSettings = field(default_factory=LimitSettings)
    mission: MissionSettings = field(default_factory=MissionSettings)
    run: RunSettings = field(default_factory=RunSettings)

    @property
    def profile(self) -> SetpointProfile:
        return SetpointProfile(self.mavlink.profile)


# --- parsing ------------------------------------------------------------------------------------


def default_text() -> str:
    """The embedded default configuration (TOML)."""
    return resources.files("companion.process").joinpath("default_config.toml").read_text()


def _show(value: Any) -> str:
    """A value as one line of TOML-like text."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _range_text(meta: Mapping[str, Any]) -> str:
    lo, hi, unit = meta.get("lo"), meta.get("hi"), meta.get("unit") or ""
    if lo is None and hi is None:
        return ""
    left = "(" if meta.get("lo_open") else "["
    return f"{left}{lo:g}, {hi:g}]" + (f" {unit}" if unit else "")


def _number(key: str, value: Any, kind: type, meta: Mapping[str, Any]) -> float | int:
    rng = _range_text(meta)
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or (kind is int and isinstance(value, float))
    ):
        want = "an integer" if kind is int else "a number"
        raise SettingsError(f"{key} = {_show(value)}: expected {want}" + (f" in {rng}" if rng else ""))
    if not math.isfinite(value):
        raise SettingsError(f"{key} = {_show(value)}: expected a finite number in {rng}")
    lo, hi = meta.get("lo"), meta.get("hi")
    too_low = lo is not None and (value <= lo if meta.get("lo_open") else value < lo)
    if too_low or (hi is not None and value > hi):
        raise SettingsError(f"{key} = {_show(value)}: out of range, allowed {rng}")
    return int(value) if kind is int else float(value)


def _coerce(key: str, value: Any, tp: Any, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if tp is bool:
        if not isinstance(value, bool):
            raise SettingsError(f"{key} = {_show(value)}: expected true or false")
        return value
    if tp is int or tp is float:
        return _number(key, value, tp, meta)
    if tp is str:
        if not isinstance(value, str):
            raise SettingsError(f"{key} = {_show(value)}: expected a string")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise SettingsError(f"{key} = {_show(value)}: allowed {', '.join(choices)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise SettingsError(f"{key} = {_show(value)}: expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{key}[{i}]", v, args[0], meta) for i, v in enumerate(value))
        if len(value) != len(args):
            raise SettingsError(f"{key} = {_show(value)}: expected {len(args)} values")
        return tuple(
            _coerce(f"{key}[{i}]", v, a, meta) for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin is Mapping or origin is dict:
        if not isinstance(value, dict):
            raise SettingsError(f"{key} = {_show(value)}: expected a table of name = number")
        _, vt = typing.get_args(tp)
        return types.MappingProxyType({k: _coerce(f"{key}.{k}", v, vt, {}) for k, v in value.items()})
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise SettingsError(f"{key} = {_show(value)}: expected a table")
        return _build(tp, value, key)
    raise TypeError(f"unsupported settings type {tp!r} for {key}")  # a programming error


def _build(cls: Any, table: Mapping[str, Any], where: str) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise SettingsError(f"{where}.{unknown[0]}: unknown key; known in [{where}]: {', '.join(fields)}")
    kwargs = {
        name: _coerce(f"{where}.{name}", table[name], hints[name], fields[name].metadata)
        for name in fields
        if name in table
    }
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise SettingsError(f"[{where}]: {e}") from e


def _merge(base: dict[str, Any], extra: Mapping[str, Any]) -> None:
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = value


def parse_override(text: str) -> dict[str, Any]:
    """``a.b.c=VALUE`` → {"a": {"b": {"c": VALUE}}}, VALUE a TOML literal (a bare word is a string)."""
    key, eq, value = text.partition("=")
    parts = [p.strip() for p in key.strip().split(".")]
    if not eq or len(parts) < 2 or not all(parts):
        raise SettingsError(f"--set {text!r}: expected SECTION.KEY=VALUE, e.g. control.rate_hz=500")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    out: dict[str, Any] = {}
    node = out
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = parsed
    return out


def settings_from_tables(table: Mapping[str, Any]) -> Settings:
    """Typed settings from a merged TOML table, checked (:func:`check_settings`)."""
    sections = {f.name for f in dataclasses.fields(Settings)}
    unknown = sorted(set(table) - sections)
    if unknown:
        raise SettingsError(f"[{unknown[0]}]: unknown section; known: {', '.join(sections)}")
    hints = typing.get_type_hints(Settings)
    kwargs = {}
    for name in sections & set(table):
        value = table[name]
        if not isinstance(value, dict):
            raise SettingsError(f"{name} = {_show(value)}: expected a section [{name}]")
        kwargs[name] = _build(hints[name], value, name)
    settings = Settings(**kwargs)
    check_settings(settings)
    return settings


def load_settings(path: Path | str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Settings:
    """Default ⊕ file ⊕ overrides, parsed and checked once."""
    table = tomllib.loads(default_text())
    if path is not None:
        try:
            user = tomllib.loads(Path(path).read_text())
        except OSError as e:
            raise SettingsError(f"--config {path}: cannot read it ({e.strerror or e})") from e
        except tomllib.TOMLDecodeError as e:
            raise SettingsError(f"--config {path}: not TOML ({e})") from e
        _merge(table, user)
    for text in overrides:
        _merge(table, parse_override(text))
    return settings_from_tables(table)


# --- cross-field rules ----------------------------------------------------------------------------

#: The largest |roll|, |pitch| references of the attitude missions, rad (missions.py).
ATTITUDE_MISSION_EXTREMES_RAD = {
    "attitude-steps": ((-0.10, 0.15), (-0.20, 0.03)),
    "attitude-sine": ((-0.1745, 0.1745), (-0.1396 - 0.0873, 0.1396 - 0.0873)),
}


def check_settings(s: Settings) -> None:
    """The rules that span keys (one-line :class:`SettingsError` for the first broken one)."""
    for key, (lo, hi) in (("limits.roll_deg", s.limits.roll_deg), ("limits.pitch_deg", s.limits.pitch_deg)):
        if not lo < 0.0 < hi:
            raise SettingsError(f"{key} = [{lo:g}, {hi:g}]: expected [min, max] with min < 0 < max, deg")
    for axis in AXES:
        if "r_max" in getattr(s.control.gains, axis):
            raise SettingsError(
                f"control.gains.{axis}.r_max: the yaw-rate limit is limits.yaw_rate_rad_s; remove r_max"
            )
    try:
        parse_link(s.mavlink.link)
    except LinkStringError as e:
        raise SettingsError(
            f"mavlink.link = {s.mavlink.link!r}: {e}; expected udpin://HOST:PORT, udpout://HOST:PORT, "
            "tcpin://HOST:PORT, tcpout://HOST:PORT or serial:///dev/ttyX:BAUD"
        ) from None
    if s.can.bus != "none":
        try:
            interface = BusConfig.parse(s.can.bus).interface
        except ValueError:
            raise SettingsError(
                f"can.bus = {s.can.bus!r}: expected INTERFACE:CHANNEL[@BITRATE][,KEY=VALUE] "
                "(socketcan:can0, remote:ws://127.0.0.1:54701/) or none"
            ) from None
        if interface not in can.interfaces.VALID_INTERFACES:
            raise SettingsError(
                f"can.bus = {s.can.bus!r}: unknown interface {interface!r}; known: "
                + ", ".join(sorted(can.interfaces.VALID_INTERFACES))
            )
    if s.can.left_node == s.can.right_node:
        raise SettingsError(f"can.right_node = {s.can.right_node}: must differ from can.left_node")
    if s.mavlink.require_signed and not s.mavlink.signing_key:
        raise SettingsError("mavlink.require_signed = true: needs mavlink.signing_key (a key file)")
    if s.mavlink.signing_key:
        from mavlink_bridge.signing import KeyFileError, read_key_file

        try:
            read_key_file(s.mavlink.signing_key)
        except KeyFileError as e:
            raise SettingsError(f"mavlink.signing_key = {s.mavlink.signing_key!r}: {e}") from None
    if s.mavlink.position_rate_hz > s.control.rate_hz:
        raise SettingsError(
            f"mavlink.position_rate_hz = {s.mavlink.position_rate_hz:g}: at most control.rate_hz "
            f"= {s.control.rate_hz:g} Hz"
        )
    if s.run.stop_action == "hold" and s.profile is not SetpointProfile.RATES:
        raise SettingsError(
            f"run.stop_action = 'hold': allowed only with mavlink.profile = 'rates' (with "
            f"{s.mavlink.profile!r} PX4 keeps driving the outputs in Hold); use disarm"
        )
    m, r_max = s.mission, s.limits.yaw_rate_rad_s
    if m.name == "circle" and m.omega_rad_s >= r_max:
        raise SettingsError(
            f"mission.omega_rad_s = {m.omega_rad_s:g}: the circle turns at this yaw rate; "
            f"must be below limits.yaw_rate_rad_s = {r_max:g} rad/s"
        )
    if m.name == "yaw-rate" and abs(m.yaw_rate_rad_s) >= r_max:
        raise SettingsError(
            f"mission.yaw_rate_rad_s = {m.yaw_rate_rad_s:g}: |rate| must be below "
            f"limits.yaw_rate_rad_s = {r_max:g} rad/s"
        )
    if m.name == "waypoints":
        pts = m.waypoints
        if len(pts) < 2 or all(math.hypot(x - pts[0][0], y - pts[0][1]) == 0.0 for x, y in pts):
            raise SettingsError(
                f"mission.waypoints = {_show([list(p) for p in pts])}: need two distinct points"
            )
    if m.name in ATTITUDE_MISSION_EXTREMES_RAD:
        (rlo, rhi), (plo, phi) = ATTITUDE_MISSION_EXTREMES_RAD[m.name]
        lim_r = [math.radians(v) for v in s.limits.roll_deg]
        lim_p = [math.radians(v) for v in s.limits.pitch_deg]
        if not (lim_r[0] < rlo and rhi < lim_r[1] and lim_p[0] < plo and phi < lim_p[1]):
            raise SettingsError(
                f"mission.name = {m.name!r}: its references (roll {math.degrees(rlo):.1f}.."
                f"{math.degrees(rhi):.1f}, pitch {math.degrees(plo):.1f}..{math.degrees(phi):.1f} deg) "
                "leave limits.roll_deg / limits.pitch_deg"
            )
    fc, tl = flight_config(s), s.control.torque_limit_nm
    laws = {"roll": s.control.roll, "pitch": s.control.pitch, "yaw": s.control.yaw}
    for axis, law in laws.items():
        gains = fc.gains[axis]
        try:  # the laws check their own gain names
            if axis == "yaw":
                make_yaw_law(law, 1.0, tl[2], gains=gains)
            else:
                bounds = fc.roll_bounds if axis == "roll" else fc.pitch_bounds
                make_attitude_law(law, 1.0, bounds, tl[AXES.index(axis)], gains=gains)
        except ValueError as e:
            raise SettingsError(f"control.gains.{axis} = {_show(gains)}: for {law}, {e}") from None


# --- settings → objects ---------------------------------------------------------------------------


def flight_config(s: Settings) -> FlightConfig:
    """The laws, bounds, torque limits and gains; limits.yaw_rate_rad_s is every yaw law's r_max."""
    roll = tuple(math.radians(v) for v in s.limits.roll_deg)
    pitch = tuple(math.radians(v) for v in s.limits.pitch_deg)
    g = s.control.gains
    gains = {"roll": dict(g.roll), "pitch": dict(g.pitch), "yaw": {**g.yaw, "r_max": s.limits.yaw_rate_rad_s}}
    return FlightConfig(
        roll_law=s.control.roll,
        pitch_law=s.control.pitch,
        yaw_law=s.control.yaw,
        roll_bounds=ErrorBounds(state_min=roll[0], state_max=roll[1]),
        pitch_bounds=ErrorBounds(state_min=pitch[0], state_max=pitch[1]),
        torque_limit_nm=s.control.torque_limit_nm,
        ref_filter_rad_s=s.control.ref_filter_rad_s,
        gains=gains,
        yaw_rate_horizon_s=yaw_rate_horizon_s(s),
    )


def yaw_rate_horizon_s(s: Settings) -> float:
    """The yaw-rate prediction horizon, s: the gyro low-pass's group delay + control.loop_delay_s
    (0 with control.yaw_rate_prediction = measured)."""
    c = s.control
    if c.yaw_rate_prediction != "model":
        return 0.0
    return butterworth2_group_delay_s(c.gyro_cutoff_hz) + c.loop_delay_s


def flight_controller(s: Settings) -> FlightController:
    """A fresh controller whose position loop clips its roll/pitch references to limits.*_deg."""
    c = FlightController(flight_config(s), s.model)
    c.position.roll_limits = (math.radians(s.limits.roll_deg[0]), math.radians(s.limits.roll_deg[1]))
    c.position.pitch_limits = (math.radians(s.limits.pitch_deg[0]), math.radians(s.limits.pitch_deg[1]))
    return c


# --- output ---------------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def settings_table(s: Settings) -> dict[str, Any]:
    """The settings as a plain nested table (TOML-ready)."""
    out: dict[str, Any] = _plain(s)
    return out


def settings_toml(s: Settings) -> str:
    """TOML that :func:`load_settings` reads back into equal settings."""
    return "# cdr-companion settings (--print-config); read back with --config FILE\n" + tomli_w.dumps(
        settings_table(s)
    )


def _rows(cls: Any, prefix: str, instance: Any) -> list[str]:
    hints = typing.get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        key, tp, meta = f"{prefix}.{f.name}", hints[f.name], f.metadata
        value = getattr(instance, f.name)
        if dataclasses.is_dataclass(tp):
            rows += _rows(tp, key, value)
            continue
        if tp is bool:
            allowed = "true, false"
        elif meta.get("choices"):
            allowed = ", ".join(meta["choices"])
        elif tp in (int, float) or typing.get_origin(tp) is tuple:
            allowed = _range_text({**meta, "unit": ""}) or "finite"
        else:
            allowed = "table name = number" if typing.get_origin(tp) is Mapping else "string"
        doc = meta.get("doc", "")
        if cls is RobotParams:
            doc = "nominal model parameter (vehicle.model.RobotParams)"
            allowed = "finite"
        unit = meta.get("unit", "") or (f.name.rsplit("_", 1)[-1] if cls is RobotParams else "")
        default = _show(_plain(value)).replace("|", "\\|")
        rows.append(f"| `{key}` | {unit} | {allowed} | `{default}` | {doc} |")
    return rows


def reference_markdown() -> str:
    """docs/settings.md: every key with unit, range, default and meaning, from the settings objects."""
    defaults = load_settings()
    out = [
        "# cdr-companion settings",
        "",
        "Generated from `companion/process/settings.py` (`cdr-companion --settings-reference`); "
        "a test keeps it up to date. Set a key in a TOML file (`--config FILE`) or with "
        "`--set SECTION.KEY=VALUE` (a TOML literal; a bare word is a string). Booleans are "
        "`true`/`false` only. Every error names the key, the value and what is allowed.",
        "",
    ]
    for f in dataclasses.fields(Settings):
        cls = typing.get_type_hints(Settings)[f.name]
        out += [f"## [{f.name}]", "", "| key | unit | allowed | default | meaning |", "|---|---|---|---|---|"]
        out += _rows(cls, f.name, getattr(defaults, f.name))
        out.append("")
    out += [
        "## Rules across keys",
        "",
        "- `limits.roll_deg`, `limits.pitch_deg`: [min, max] with min < 0 < max.",
        "- `control.gains.AXIS`: names of the chosen law's parameters; `r_max` is `limits.yaw_rate_rad_s`.",
        "- `mavlink.link` and `can.bus` must parse; `can.left_node` ≠ `can.right_node`;",
        "  `mavlink.position_rate_hz` ≤ `control.rate_hz`.",
        "- `mavlink.require_signed = true` needs `mavlink.signing_key`, a readable valid key file.",
        '- `run.stop_action = "hold"` only with `mavlink.profile = "rates"`.',
        "- circle: `mission.omega_rad_s` < `limits.yaw_rate_rad_s`; yaw-rate: |`mission.yaw_rate_rad_s`| <",
        "  `limits.yaw_rate_rad_s`; waypoints: two distinct points; attitude missions inside the limits.",
        "",
    ]
    return "\n".join(out)
