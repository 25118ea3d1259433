"""Pre-flight check of the autopilot's configuration for a setpoint profile (``cdr-companion preflight``).

Before arming, the companion reads the autopilot's version (AUTOPILOT_VERSION) and the
parameters its profile needs to be safe, and refuses with one line per failed item naming the
values that fix it. What each profile needs, and why (PX4's files):

actuator-set (PX4 ≥ 1.14)
    outputs 1–4 on the functions "Offboard Actuator Set 1..4" (301..304; "Peripheral via
    Actuator Set" in 1.15) through ``<OUT>_FUNC1..4`` (PWM_MAIN in SITL and on the FMU outputs);
    the offboard-loss action Disarm (COM_OBL_RC_ACT 7) or Terminate (6), since Hold and Land
    cannot stop latched actuator-set outputs (``FunctionActuatorSet.hpp``); and the data rate
    of the companion's MAVLink instance (MAV_x_RATE, ``mavlink_main.cpp``) at least what the
    requested streams need.
actuator-legacy (PX4 ≤ 1.13)
    the mixer path (SYS_CTRL_ALLOC 0; the pass-through mixer itself is a file, not a
    parameter) and the rate controller kept off the pass-through outputs outside OFFBOARD:
    offboard-loss action Lockdown (COM_OBL_ACT 4) or CBRK_RATE_CTRL 140253
    (``MulticopterRateControl.cpp``).
rates (any version)
    PX4's rate loop (MC_ROLLRATE_*, MC_PITCHRATE_*, MC_YAWRATE_*) within the ranges of PX4's
    parameter metadata (``mc_rate_control_params.c``), and on 1.13 CBRK_RATE_CTRL not set;
    MC_YAWRATE_K = 0 and MC_YAWRATE_FF = 0: the paddle wheels yaw the robot and the rotors'
    yaw torque is held at zero (``companion.control.allocation``), so PX4's yaw-rate loop must
    not drive the rotors' yaw (its gains are K·P, K·I, K·D and FF,
    ``MulticopterRateControl::parameters_updated``). And the roll and pitch loops stiff enough
    for this airframe: PX4's default gains (P 0.15 normalised torque per rad/s) suit a light
    quadrotor; on ours (J ≈ 0.09 kg·m² with the water's added inertia, one unit of PX4's
    normalised roll/pitch torque ≈ 7.1 N·m) they close the rate loop at ≈ 12 rad/s, too slow for
    the companion's attitude laws, whose rate commands then lag (the circle converges seconds
    late). The check needs K·P·τ_unit / J ≥ ``rate_loop_bandwidth_rad_s`` (40 rad/s) per axis,
    and fixes MC_ROLLRATE_K / MC_PITCHRATE_K (K scales P, I and D alike); and the integrator's
    corner I/P at least 1/``rate_loop_integral_ratio`` (1/9) of that bandwidth, PX4's own
    defaults' proportion on this airframe, fixing MC_ROLLRATE_I / MC_PITCHRATE_I (the
    integrator holds the hull's restoring moment, which the companion's torque laws compensate
    from their model and PX4 cannot).

Every profile: COM_DISARM_PRFLT < 0 and COM_DISARM_LAND ≤ 0. On water PX4's land detector
(``MulticopterLandDetector.cpp``, ``Commander::handleAutoDisarm``) either never sees a takeoff
(disarm after COM_DISARM_PRFLT) or, as seen on v1.15.2 SITL with our plant, reports "Takeoff
detected" then "Landing detected" while afloat and disarms after COM_DISARM_LAND.

``check`` returns the failure lines (empty = fit to fly); ``prearm_check`` is the same check as
the companion runs it before arming (``cdr-companion`` finds it by that name); ``apply`` sets
every fixable item (PARAM_SET, read back) on a disarmed vehicle only.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig, planned_rates
from mavlink_bridge.budget import frame_bytes
from mavlink_bridge.connection import MavMessage
from mavlink_bridge.params import ParamClient, ParamError, ParamValue
from mavlink_bridge.profiles import SetpointProfile
from vehicle.model import RobotParams

ACTUATOR_SET_FUNCTIONS = (301, 302, 303, 304)
CBRK_RATE_CTRL_KEY = 140253
COM_OBL_ACT_LOCKDOWN = 4  # 1.13
COM_OBL_RC_ACT_TERMINATE = 6  # ≥ 1.14
COM_OBL_RC_ACT_DISARM = 7  # ≥ 1.14
MAV_CONFIG_ETHERNET = 1000
VERSION_RESEND_S = 0.5
"""How often :func:`read_version` asks for AUTOPILOT_VERSION again, s (the link's command clock)."""

#: PX4's rate-loop parameters: (min, max, default) from PX4's parameter metadata
#: (``mc_rate_control_params.c``; identical in 1.13.3, 1.14.3 and 1.15.2). None = unbounded.
RATE_LOOP_RANGES: dict[str, tuple[float, float | None, float]] = {
    "MC_ROLLRATE_P": (0.01, 0.5, 0.15),
    "MC_ROLLRATE_I": (0.0, None, 0.2),
    "MC_ROLLRATE_D": (0.0, 0.01, 0.003),
    "MC_ROLLRATE_K": (0.01, 5.0, 1.0),
    "MC_ROLLRATE_FF": (0.0, None, 0.0),
    "MC_PITCHRATE_P": (0.01, 0.6, 0.15),
    "MC_PITCHRATE_I": (0.0, None, 0.2),
    "MC_PITCHRATE_D": (0.0, None, 0.003),
    "MC_PITCHRATE_K": (0.01, 5.0, 1.0),
    "MC_PITCHRATE_FF": (0.0, None, 0.0),
    "MC_YAWRATE_P": (0.0, 0.6, 0.2),
    "MC_YAWRATE_I": (0.0, None, 0.1),
    "MC_YAWRATE_D": (0.0, None, 0.0),
    "MC_YAWRATE_K": (0.0, 5.0, 1.0),
    "MC_YAWRATE_FF": (0.0, None, 0.0),
}


#: rates: PX4's yaw-rate loop gives the rotors no yaw torque (MulticopterRateControl.cpp: gains
#: K·P, K·I, K·D and feed-forward FF per axis), as the companion's allocation holds the rotor yaw row at
#: zero and yaws with the paddle wheels.
ROTOR_YAW_ZERO = ("MC_YAWRATE_K", "MC_YAWRATE_FF")


@dataclass(frozen=True, slots=True)
class PreflightSettings:
    """What to check besides the profile: the output group and the companion's MAVLink instance."""

    output_prefix: str = "PWM_MAIN"
    mavlink_instance: int = 1  # MAV_1_* = TELEM2 on a Pixhawk
    control_rate_hz: float = 250.0
    local_position_rate_hz: float = 50.0
    model: RobotParams = field(default_factory=RobotParams)
    rate_loop_bandwidth_rad_s: float = 40.0
    """rates: the least K·P·τ_unit / J of PX4's roll and pitch rate loops, rad/s: five times the
    bandwidth of the attitude references the companion's laws track (control.ref_filter_rad_s,
    8 rad/s), the usual separation of an inner loop from the loop around it."""
    rate_loop_integral_ratio: float = 9.0
    """rates: the integrator's corner I/P of PX4's roll and pitch loops must be at least
    ``rate_loop_bandwidth_rad_s`` / this: PX4's default gains have ≈ 9 on this airframe
    (11.7 rad/s over 1.33 rad/s); K scales P and I alike, so a stiffer loop keeps the corner
    at 1.33 rad/s unless I follows."""


def torque_per_unit_nm(model: RobotParams) -> float:
    """N·m of roll (or pitch) torque per unit of PX4's normalised torque on our quad X.

    PX4's allocation (``ControlAllocationPseudoInverse::normalizeControlAllocationMatrix``)
    scales the roll and pitch columns of the pseudo-inverse so that one unit moves each rotor by
    ±√2/2 of its thrust range; with rotors at (±a, ±a) m of thrust C_T·ω_max² that is
    4 · (√2/2) · C_T·ω_max² · a = 2√2 · C_T·ω_max² · a (THR_MDL_FAC 1 makes thrust linear in the
    allocation's output)."""
    return 2.0 * math.sqrt(2.0) * model.thrust_coeff_n_s2 * model.rotor_speed_max_rad_s**2 * model.arm_m


def rate_loop_k(model: RobotParams, axis: str, p_gain: float, bandwidth_rad_s: float) -> float:
    """MC_{axis}RATE_K that makes PX4's rate loop K·P·τ_unit / J = ``bandwidth_rad_s`` on ``model``
    (``axis`` ROLL or PITCH; J with the water's added inertia)."""
    inertia = model.m11 if axis == "ROLL" else model.m22
    return inertia * bandwidth_rad_s / (p_gain * torque_per_unit_nm(model))


@dataclass(frozen=True, slots=True)
class Failure:
    """One failed item: the line to show and the parameter values that fix it (if any)."""

    line: str
    fix: tuple[tuple[str, ParamValue], ...] = ()


def version_of(flight_sw_version: int) -> tuple[int, int, int]:
    """AUTOPILOT_VERSION.flight_sw_version (major << 24 | minor << 16 | patch << 8 | type)."""
    return (flight_sw_version >> 24) & 0xFF, (flight_sw_version >> 16) & 0xFF, (flight_sw_version >> 8) & 0xFF


def required_params(
    profile: SetpointProfile, version: tuple[int, int, int], settings: PreflightSettings
) -> list[str]:
    """Names the checks of ``profile`` on PX4 ``version`` read."""
    i = settings.mavlink_instance
    if profile is SetpointProfile.ACTUATOR_SET:
        return [f"{settings.output_prefix}_FUNC{k}" for k in range(1, 5)] + [
            "COM_OBL_RC_ACT",
            "COM_DISARM_PRFLT",
            "COM_DISARM_LAND",
            f"MAV_{i}_CONFIG",
            f"MAV_{i}_RATE",
        ]
    if profile is SetpointProfile.ACTUATOR_LEGACY:
        return ["SYS_CTRL_ALLOC", "COM_OBL_ACT", "CBRK_RATE_CTRL", "COM_DISARM_PRFLT", "COM_DISARM_LAND"]
    names = [*RATE_LOOP_RANGES, "COM_DISARM_PRFLT", "COM_DISARM_LAND"]
    if version < (1, 14, 0):
        names.append("CBRK_RATE_CTRL")
    return names


def _vtext(v: tuple[int, int, int]) -> str:
    return f"v{v[0]}.{v[1]}.{v[2]}"


def required_link_bytes_s(settings: PreflightSettings, profile: SetpointProfile) -> float:
    """Bytes/s PX4 must be allowed to send the companion for the requested streams."""
    down, _ = planned_rates(
        AutopilotLinkConfig(
            profile=profile,
            control_rate_hz=settings.control_rate_hz,
            local_position_rate_hz=settings.local_position_rate_hz,
        )
    )
    return sum(frame_bytes(m) * r for m, r in down.items())


def evaluate(
    profile: SetpointProfile,
    version: tuple[int, int, int],
    params: Mapping[str, ParamValue | None],
    settings: PreflightSettings = PreflightSettings(),
) -> list[Failure]:
    """The failed items of ``profile`` given PX4 ``version`` and the parameter values read
    (None = the autopilot has no such parameter). Pure."""
    out: list[Failure] = []
    v = _vtext(version)

    def missing(name: str) -> bool:
        if params.get(name) is None:
            out.append(Failure(f"{name}: not on this autopilot ({v}); the profile {profile.value} needs it"))
            return True
        return False

    def preflight_disarm() -> None:
        land = params.get("COM_DISARM_LAND")
        if not missing("COM_DISARM_LAND") and float(land or 0.0) > 0.0:
            out.append(
                Failure(
                    f"COM_DISARM_LAND = {float(land or 0.0):g} s: on water the land detector reports "
                    "a landing "
                    "while afloat and disarms after that; set COM_DISARM_LAND -1",
                    (("COM_DISARM_LAND", -1.0),),
                )
            )
        prflt = params.get("COM_DISARM_PRFLT")
        if not missing("COM_DISARM_PRFLT") and float(prflt or 0.0) >= 0.0:
            out.append(
                Failure(
                    f"COM_DISARM_PRFLT = {float(prflt or 0.0):g} s: the land detector disarms after that "
                    "on water (no takeoff is ever detected); set COM_DISARM_PRFLT -1",
                    (("COM_DISARM_PRFLT", -1.0),),
                )
            )

    if profile is SetpointProfile.ACTUATOR_SET:
        if version < (1, 14, 0):
            return [
                Failure(f"PX4 {v}: actuator-set needs PX4 ≥ v1.14 (DO_SET_ACTUATOR); use actuator-legacy")
            ]
        for k, fn in enumerate(ACTUATOR_SET_FUNCTIONS, start=1):
            name = f"{settings.output_prefix}_FUNC{k}"
            if not missing(name) and int(params[name] or 0) != fn:
                out.append(
                    Failure(
                        f"{name} = {params[name]}: output {k} must be Offboard Actuator Set {k}; "
                        f"set {name} {fn}",
                        ((name, fn),),
                    )
                )
        act = params.get("COM_OBL_RC_ACT")
        if not missing("COM_OBL_RC_ACT") and int(act or 0) not in (
            COM_OBL_RC_ACT_DISARM,
            COM_OBL_RC_ACT_TERMINATE,
        ):
            out.append(
                Failure(
                    f"COM_OBL_RC_ACT = {act}: offboard loss must Disarm (7) or Terminate (6), "
                    "Hold/Land leave "
                    "actuator-set outputs latched; set COM_OBL_RC_ACT 7",
                    (("COM_OBL_RC_ACT", COM_OBL_RC_ACT_DISARM),),
                )
            )
        preflight_disarm()
        i = settings.mavlink_instance
        config, rate = params.get(f"MAV_{i}_CONFIG"), params.get(f"MAV_{i}_RATE")
        need = required_link_bytes_s(settings, profile)
        if config is not None and int(config) != 0 and rate is not None:
            if int(config) == MAV_CONFIG_ETHERNET and int(rate) == 0:
                fix = int(-(-need // 1000) * 1000 * 2)
                out.append(
                    Failure(
                        f"MAV_{i}_RATE = 0 on Ethernet: PX4 then sends 2880 B/s and thins every stream, the "
                        f"companion needs {need:.0f} B/s; set MAV_{i}_RATE {fix}",
                        ((f"MAV_{i}_RATE", fix),),
                    )
                )
            elif 0 < int(rate) < need:
                fix = int(-(-need // 1000) * 1000 * 2)
                out.append(
                    Failure(
                        f"MAV_{i}_RATE = {rate} B/s: the companion needs {need:.0f} B/s; "
                        f"set MAV_{i}_RATE {fix} (or 0 on a serial port at ≥ 921600 baud)",
                        ((f"MAV_{i}_RATE", fix),),
                    )
                )
        return out

    if profile is SetpointProfile.ACTUATOR_LEGACY:
        if version >= (1, 14, 0):
            return [
                Failure(
                    f"PX4 {v}: actuator-legacy needs PX4 ≤ v1.13 (SET_ACTUATOR_CONTROL_TARGET was removed)"
                )
            ]
        alloc = params.get("SYS_CTRL_ALLOC")
        if alloc is not None and int(alloc) != 0:
            out.append(
                Failure(
                    f"SYS_CTRL_ALLOC = {alloc}: the pass-through mixer needs the mixer path; "
                    "set SYS_CTRL_ALLOC 0",
                    (("SYS_CTRL_ALLOC", 0),),
                )
            )
        obl, cbrk = params.get("COM_OBL_ACT"), params.get("CBRK_RATE_CTRL")
        if obl is None and cbrk is None:
            out.append(Failure(f"COM_OBL_ACT, CBRK_RATE_CTRL: not on this autopilot ({v})"))
        elif (
            int(obl if obl is not None else -99) != COM_OBL_ACT_LOCKDOWN
            and int(cbrk or 0) != CBRK_RATE_CTRL_KEY
        ):
            out.append(
                Failure(
                    f"COM_OBL_ACT = {obl}, CBRK_RATE_CTRL = {cbrk}: outside OFFBOARD the rate "
                    "controller drives "
                    "the pass-through outputs; set COM_OBL_ACT 4 (Lockdown) or CBRK_RATE_CTRL 140253",
                    (("COM_OBL_ACT", COM_OBL_ACT_LOCKDOWN),),
                )
            )
        preflight_disarm()
        return out

    def in_range(name: str, value: float) -> bool:
        lo, hi, _ = RATE_LOOP_RANGES[name]
        return lo <= value and (hi is None or value <= hi)

    for name, (lo, hi, default) in RATE_LOOP_RANGES.items():
        if missing(name):
            continue
        value = float(params[name] or 0.0)
        if not in_range(name, value):
            span = f"[{lo:g}, {hi:g}]" if hi is not None else f"≥ {lo:g}"
            out.append(
                Failure(
                    f"{name} = {value:g}: outside PX4's range {span}; set {name} {default:g} (PX4's default)",
                    ((name, default),),
                )
            )
    rate_k_max = RATE_LOOP_RANGES["MC_ROLLRATE_K"][1] or math.inf
    for axis in ("ROLL", "PITCH"):
        p_name, k_name = f"MC_{axis}RATE_P", f"MC_{axis}RATE_K"
        p_gain, k_gain = params.get(p_name), params.get(k_name)
        if (
            p_gain is None
            or k_gain is None
            or not all(in_range(n, float(v)) for n, v in ((p_name, p_gain), (k_name, k_gain)))
        ):
            continue  # missing or outside PX4's range: that failure first
        inertia = settings.model.m11 if axis == "ROLL" else settings.model.m22
        bw = float(k_gain) * float(p_gain) * torque_per_unit_nm(settings.model) / inertia
        need = settings.rate_loop_bandwidth_rad_s
        if bw < need * 0.99:
            k_need = round(rate_loop_k(settings.model, axis, float(p_gain), need), 2)
            k_fix = min(k_need, rate_k_max)
            more = f" (PX4's maximum; {k_need:g} needed: raise {p_name} too)" if k_need > k_fix else ""
            out.append(
                Failure(
                    f"{k_name} = {float(k_gain):g} (with {p_name} {float(p_gain):g}): PX4's "
                    f"{axis.lower()}-rate loop on this airframe (J {inertia:.3f} kg·m², "
                    f"{torque_per_unit_nm(settings.model):.2f} N·m per unit torque) closes at "
                    f"{bw:.1f} rad/s, the companion's attitude laws need ≥ {need:g} rad/s; "
                    f"set {k_name} {k_fix:g}{more}",
                    ((k_name, k_fix),),
                )
            )
        i_name, i_gain = f"MC_{axis}RATE_I", params.get(f"MC_{axis}RATE_I")
        if i_gain is None:
            continue
        corner = float(i_gain) / float(p_gain)
        corner_need = need / settings.rate_loop_integral_ratio
        if corner < corner_need * 0.99:
            i_fix = round(float(p_gain) * corner_need, 3)
            out.append(
                Failure(
                    f"{i_name} = {float(i_gain):g} (with {p_name} {float(p_gain):g}): the integrator's "
                    f"corner I/P = {corner:.2f} rad/s is below 1/{settings.rate_loop_integral_ratio:g} "
                    f"of the loop's {need:g} rad/s (PX4's defaults' proportion); it holds "
                    f"the hull's restoring moment too slowly; set {i_name} {i_fix:g}",
                    ((i_name, i_fix),),
                )
            )
    for name in ROTOR_YAW_ZERO:
        gain = params.get(name)
        if gain is not None and float(gain) != 0.0:
            out.append(
                Failure(
                    f"{name} = {float(gain):g}: the paddles yaw the robot and the rotors' yaw torque is "
                    "held at zero (the companion's allocation); PX4's yaw-rate loop on the rotors "
                    f"would act on yaw too; set {name} 0",
                    ((name, 0.0),),
                )
            )
    preflight_disarm()
    cbrk = params.get("CBRK_RATE_CTRL")
    if version < (1, 14, 0) and cbrk is not None and int(cbrk) == CBRK_RATE_CTRL_KEY:
        out.append(
            Failure(
                "CBRK_RATE_CTRL = 140253: the rate controller is off, the rates profile needs it; "
                "set CBRK_RATE_CTRL 0",
                (("CBRK_RATE_CTRL", 0),),
            )
        )
    return out


# --- I/O: the autopilot on a link -------------------------------------------------------------


def read_version(link: AutopilotLink, timeout_s: float = 3.0) -> tuple[int, int, int] | None:
    """Ask for AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE, every 0.5 s for ``timeout_s`` on the
    link's command clock: the autopilot's time in lockstep) and decode its flight_sw_version."""
    t = link.target

    def version(msg: MavMessage) -> tuple[int, int, int] | None:
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return version_of(int(msg.flight_sw_version))
        return None

    for i in range(max(1, math.ceil(timeout_s / VERSION_RESEND_S))):
        link.connection.send(
            link.connection.mav.command_long_encode(
                t.sysid,
                t.compid,
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                0,
                float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                0,
                0,
                0,
                0,
                0,
                0,
            )
        )
        found = link.wait_for(version, min(VERSION_RESEND_S, timeout_s - i * VERSION_RESEND_S))
        if found is not None:
            return found
    return None


def _failures(
    link: AutopilotLink,
    profile: SetpointProfile,
    settings: PreflightSettings,
    client: ParamClient | None = None,
) -> tuple[tuple[int, int, int] | None, list[Failure], ParamClient]:
    client = client if client is not None else ParamClient(link)
    version = read_version(link)
    if version is None:
        return None, [Failure("AUTOPILOT_VERSION: no answer; is this a PX4 autopilot on the link?")], client
    names = required_params(profile, version, settings)
    values: dict[str, ParamValue | None] = {}
    for name in names:
        p = client.read(name)
        values[name] = None if p is None else p.value
    return version, evaluate(profile, version, values, settings), client


def check(
    link: AutopilotLink,
    profile: SetpointProfile,
    settings: PreflightSettings = PreflightSettings(),
    client: ParamClient | None = None,
) -> list[str]:
    """One line per failed item of ``profile``'s pre-flight check (empty: fit to fly). Every
    value is read afresh; ``client`` (e.g. the one :func:`apply` used) only saves asking again
    for the names the autopilot lacks."""
    return [f.line for f in _failures(link, profile, settings, client)[1]]


def prearm_check(link: AutopilotLink, profile: SetpointProfile) -> list[str]:
    """The companion's pre-arm check (``CompanionApp(prearm_check=...)``): :func:`check` with the
    default settings (outputs on PWM_MAIN, the companion on MAV_1). Empty: fit to arm."""
    return check(link, profile)


def apply(
    link: AutopilotLink,
    profile: SetpointProfile,
    settings: PreflightSettings = PreflightSettings(),
    client: ParamClient | None = None,
) -> list[str]:
    """Set what fixes each failed item (PARAM_SET, read back), only while disarmed.

    Returns one line per action: ``set NAME VALUE (was X)``, or why an item could not be fixed.
    """
    if not link.wait_heartbeat(5.0) or link.state is None:
        return ["no HEARTBEAT from the autopilot: nothing set"]
    if link.state.armed:
        return ["the vehicle is armed: nothing set (apply only on a disarmed vehicle)"]
    _, failures, client = _failures(link, profile, settings, client)
    out: list[str] = []
    for f in failures:
        if not f.fix:
            out.append(f"cannot fix: {f.line}")
            continue
        for name, value in f.fix:
            was = client.cache.get(name)
            try:
                client.set(name, value)
                out.append(f"set {name} {value} (was {was.value if was else '?'})")
            except ParamError as e:
                out.append(f"failed: {e}")
    return out


def main(
    argv: list[str] | None = None, open_link: Callable[[AutopilotLinkConfig], AutopilotLink] = AutopilotLink
) -> int:
    """``cdr-companion preflight``: 0 when the check passes (after ``--apply``, if given), 1 when not."""
    ap = argparse.ArgumentParser(prog="cdr-companion preflight", description=__doc__.split("\n\n")[0])
    ap.add_argument("--mavlink", default="udpin://127.0.0.1:14540", help="MAVLink link string")
    ap.add_argument("--profile", default="actuator-set", choices=[p.value for p in SetpointProfile])
    ap.add_argument("--autopilot-sysid", type=int, default=1)
    ap.add_argument("--outputs", default="PWM_MAIN", help="output parameter group (PWM_MAIN, PWM_AUX, ...)")
    ap.add_argument("--mavlink-instance", type=int, default=1, help="the companion's MAV_x instance")
    ap.add_argument(
        "--apply", action="store_true", help="set the values that fix each failure (disarmed only)"
    )
    a = ap.parse_args(argv)
    profile = SetpointProfile(a.profile)
    settings = PreflightSettings(output_prefix=a.outputs, mavlink_instance=a.mavlink_instance)
    try:
        link = open_link(
            AutopilotLinkConfig(link=a.mavlink, autopilot_sysid=a.autopilot_sysid, profile=profile)
        )
    except (OSError, ValueError) as e:
        print(f"cdr-companion preflight: {e}", file=sys.stderr)
        return 2
    try:
        if not link.wait_heartbeat(10.0):
            print(f"cdr-companion preflight: no HEARTBEAT from system {a.autopilot_sysid} on {a.mavlink}")
            return 1
        client = ParamClient(link)  # one for both: a name PX4 lacks is asked for once
        if a.apply:
            for line in apply(link, profile, settings, client):
                print(line)
        failures = check(link, profile, settings, client)
        for line in failures:
            print(f"FAIL {line}")
        print(f"preflight {profile.value}: {'ok' if not failures else f'{len(failures)} item(s) failed'}")
        return 0 if not failures else 1
    finally:
        link.close()


if __name__ == "__main__":
    sys.exit(main())
