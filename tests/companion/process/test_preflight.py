"""The pre-flight check of the autopilot's configuration, per profile and PX4 version.

Pure checks against parameter values; then against the stand-in over UDP; then against real
PX4 SITL (``PX4_SITL_DIR``; skipped with the reason otherwise): a default-configured PX4 fails
the actuator-set check, the companion's ``cdr-companion preflight`` refuses, and after
``apply`` the check passes.
"""

from __future__ import annotations

import json
import lzma
from pathlib import Path

import pytest

from companion.process import preflight
from companion.process.preflight import PreflightSettings, evaluate
from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig
from mavlink_bridge.profiles import SetpointProfile
from sitl_plant.px4 import Px4StandIn, Px4StandInConfig, UdpEndpointConfig, VehicleTelemetry
from sitl_plant.px4.runner import start_realtime_thread
from sitl_plant.px4sitl.runner import ENV_VAR, Px4Sitl, Px4SitlBuild, list_builds
from sitl_plant.px4sitl.simulator import HilConfig, HilSimulator, SimulatorThread

pytestmark = pytest.mark.realtime  # a stand-in in a real-time thread

V115 = (1, 15, 2)
V113 = (1, 13, 3)
#: Defaults of a stock PX4 1.15 none_iris SITL (its airframe file and parameters.json).
STOCK_115 = {
    "PWM_MAIN_FUNC1": 101,
    "PWM_MAIN_FUNC2": 102,
    "PWM_MAIN_FUNC3": 103,
    "PWM_MAIN_FUNC4": 104,
    "COM_OBL_RC_ACT": 0,
    "COM_DISARM_PRFLT": 10.0,
    "COM_DISARM_LAND": 2.0,
    "MAV_1_CONFIG": None,
    "MAV_1_RATE": 0,
}


def test_stock_px4_fails_actuator_set_with_the_values_that_fix_it() -> None:
    fails = evaluate(SetpointProfile.ACTUATOR_SET, V115, STOCK_115)
    lines = [f.line for f in fails]
    assert len(lines) == 7
    assert any("set PWM_MAIN_FUNC1 301" in ln for ln in lines)
    assert any("set COM_OBL_RC_ACT 7" in ln for ln in lines)
    assert any("set COM_DISARM_PRFLT -1" in ln for ln in lines)
    fixes = dict(kv for f in fails for kv in f.fix)
    assert evaluate(SetpointProfile.ACTUATOR_SET, V115, {**STOCK_115, **fixes}) == []


@pytest.mark.parametrize("action, ok", [(5, False), (4, False), (6, True), (7, True)])
def test_actuator_set_loss_action_must_stop_latched_outputs(action: int, ok: bool) -> None:
    """FunctionActuatorSet.hpp latches values with no timeout: only Disarm/Terminate stop them."""
    good = {**STOCK_115, **{f"PWM_MAIN_FUNC{k}": 300 + k for k in range(1, 5)}, "COM_DISARM_PRFLT": -1.0}
    good["COM_DISARM_LAND"] = -1.0
    fails = evaluate(SetpointProfile.ACTUATOR_SET, V115, {**good, "COM_OBL_RC_ACT": action})
    assert (fails == []) is ok


def test_actuator_set_on_1_13_and_legacy_on_1_15_are_refused_by_version() -> None:
    assert "≥ v1.14" in evaluate(SetpointProfile.ACTUATOR_SET, V113, {})[0].line
    assert "≤ v1.13" in evaluate(SetpointProfile.ACTUATOR_LEGACY, V115, {})[0].line


def test_ethernet_link_at_the_default_rate_is_refused() -> None:
    """mavlink_main.cpp: MAV_x_RATE 0 on a network link keeps 57600/20 = 2880 B/s (PX4-BEHAVIOUR §13)."""
    good = {**STOCK_115, **{f"PWM_MAIN_FUNC{k}": 300 + k for k in range(1, 5)}}
    good.update(
        COM_OBL_RC_ACT=7, COM_DISARM_PRFLT=-1.0, COM_DISARM_LAND=-1.0, MAV_1_CONFIG=1000, MAV_1_RATE=0
    )
    fails = evaluate(SetpointProfile.ACTUATOR_SET, V115, good)
    assert len(fails) == 1 and "MAV_1_RATE" in fails[0].line
    rate = dict(fails[0].fix)["MAV_1_RATE"]
    assert rate >= preflight.required_link_bytes_s(PreflightSettings(), SetpointProfile.ACTUATOR_SET)
    assert evaluate(SetpointProfile.ACTUATOR_SET, V115, {**good, "MAV_1_RATE": rate}) == []
    assert evaluate(SetpointProfile.ACTUATOR_SET, V115, {**good, "MAV_1_CONFIG": 102}) == []  # serial


def test_legacy_needs_lockdown_or_the_rate_controller_breaker() -> None:
    """MulticopterRateControl.cpp (1.13) drives the pass-through outputs unless CBRK_RATE_CTRL is set."""
    base = {
        "SYS_CTRL_ALLOC": 0,
        "COM_OBL_ACT": 0,
        "CBRK_RATE_CTRL": 0,
        "COM_DISARM_PRFLT": -1.0,
        "COM_DISARM_LAND": 0.0,
    }
    assert len(evaluate(SetpointProfile.ACTUATOR_LEGACY, V113, base)) == 1
    assert evaluate(SetpointProfile.ACTUATOR_LEGACY, V113, {**base, "COM_OBL_ACT": 4}) == []
    assert evaluate(SetpointProfile.ACTUATOR_LEGACY, V113, {**base, "CBRK_RATE_CTRL": 140253}) == []
    alloc = evaluate(SetpointProfile.ACTUATOR_LEGACY, V113, {**base, "COM_OBL_ACT": 4, "SYS_CTRL_ALLOC": 1})
    assert [f.fix for f in alloc] == [(("SYS_CTRL_ALLOC", 0),)]


#: PX4's rate-loop defaults with what the rates profile sets on our airframe.
RATES_OK = {n: d for n, (_, _, d) in preflight.RATE_LOOP_RANGES.items()} | {
    "COM_DISARM_PRFLT": -1.0,
    "COM_DISARM_LAND": -1.0,
    "MC_YAWRATE_K": 0.0,
    "MC_ROLLRATE_K": 3.43,
    "MC_PITCHRATE_K": 3.17,
    "MC_ROLLRATE_I": 0.667,
    "MC_PITCHRATE_I": 0.667,
}


def test_rates_out_of_range_gain_is_refused_and_defaults_with_no_rotor_yaw_pass() -> None:
    defaults = RATES_OK
    assert evaluate(SetpointProfile.RATES, V115, defaults) == []
    fails = evaluate(SetpointProfile.RATES, V115, {**defaults, "MC_ROLLRATE_P": 0.9})
    assert len(fails) == 1 and "set MC_ROLLRATE_P 0.15" in fails[0].line


@pytest.mark.parametrize("name, value", [("MC_YAWRATE_K", 1.0), ("MC_YAWRATE_FF", 0.1)])
def test_rates_refuses_px4s_yaw_rate_loop_on_the_rotors(name: str, value: float) -> None:
    """The paddles yaw the robot; the rotors' yaw torque is held at zero (allocation). PX4's yaw
    gains are K·P, K·I, K·D plus FF (MulticopterRateControl.cpp, parameters_updated): K = 0 and
    FF = 0 leave its yaw-rate loop no torque. PX4's default K = 1 is refused with the fix."""
    fails = evaluate(SetpointProfile.RATES, V115, {**RATES_OK, name: value})
    assert [f.fix for f in fails] == [((name, 0.0),)]
    assert f"set {name} 0" in fails[0].line


def test_torque_unit_is_that_of_px4s_allocation_on_our_airframe() -> None:
    """One unit of PX4's normalised roll/pitch torque, as the stand-in's port of PX4's allocation
    (ControlAllocationPseudoInverse.cpp) mixes it for our CA_ROTOR* geometry, in N·m."""
    from sitl_plant.px4.mixer import ControlAllocation, airframe_params, geometry_from_params
    from sitl_plant.px4.params import ParamStore, default_specs
    from vehicle.model import RobotParams

    model = RobotParams()
    rotors = geometry_from_params(ParamStore(default_specs(V115), airframe_params(model)))
    motors = ControlAllocation(rotors).allocate((0.1, 0.0, 0.0), 0.5)
    roll_nm = sum(r.ct * r.py * u for r, u in zip(rotors, motors, strict=True))
    assert abs(roll_nm) / 0.1 == pytest.approx(preflight.torque_per_unit_nm(model), rel=1e-9)


def test_rates_refuses_px4s_default_roll_and_pitch_gains_on_our_airframe() -> None:
    """PX4's default K = 1 (P 0.15) closes the rate loop at ≈ 12 rad/s on our inertia; the fix is
    the K that gives 40 rad/s with the vehicle's own P; a stiffer K, or a larger P, passes."""
    fails = evaluate(SetpointProfile.RATES, V115, {**RATES_OK, "MC_ROLLRATE_K": 1.0, "MC_PITCHRATE_K": 1.0})
    assert [f.fix for f in fails] == [(("MC_ROLLRATE_K", 3.43),), (("MC_PITCHRATE_K", 3.17),)]
    assert "closes at 11.7 rad/s" in fails[0].line
    assert evaluate(SetpointProfile.RATES, V115, {**RATES_OK, "MC_ROLLRATE_K": 3.6}) == []
    soft_p = evaluate(SetpointProfile.RATES, V115, {**RATES_OK, "MC_ROLLRATE_P": 0.1})
    assert [f.fix for f in soft_p] == [(("MC_ROLLRATE_K", 5.0),)]  # 5.15 needed: PX4's K ≤ 5
    stiff_p = {**RATES_OK, "MC_ROLLRATE_P": 0.3, "MC_ROLLRATE_K": 1.72, "MC_ROLLRATE_I": 1.334}
    assert evaluate(SetpointProfile.RATES, V115, stiff_p) == []


def test_rates_refuses_an_integrator_left_at_px4s_corner_under_a_stiffer_loop() -> None:
    """K scales P and I alike: with K 3.43 the integrator's corner I/P stays at PX4's 1.33 rad/s
    while the loop is 40 rad/s; the fix keeps PX4's default proportion (≈ 1/9 of the loop)."""
    fails = evaluate(SetpointProfile.RATES, V115, {**RATES_OK, "MC_ROLLRATE_I": 0.2, "MC_PITCHRATE_I": 0.2})
    assert [f.fix for f in fails] == [(("MC_ROLLRATE_I", 0.667),), (("MC_PITCHRATE_I", 0.667),)]
    assert "corner I/P = 1.33 rad/s" in fails[0].line
    stiff_p = {**RATES_OK, "MC_ROLLRATE_P": 0.3, "MC_ROLLRATE_K": 1.72}  # the corner is I/P: 0.667/0.3
    assert [f.fix for f in evaluate(SetpointProfile.RATES, V115, stiff_p)] == [(("MC_ROLLRATE_I", 1.333),)]


@pytest.mark.skipif(not list_builds(), reason=f"no PX4 SITL build ({ENV_VAR} unset or empty)")
@pytest.mark.parametrize("build", list_builds(), ids=lambda b: b.version)
def test_rate_loop_ranges_are_px4s_metadata(build: Px4SitlBuild) -> None:
    """The embedded ranges and defaults are those of the build's parameters.json.xz."""
    meta = build.root / "parameters.json.xz"
    if not meta.is_file():
        pytest.skip(f"{build.version}: no parameters.json.xz")
    params = {p["name"]: p for p in json.loads(lzma.decompress(meta.read_bytes()))["parameters"]}
    for name, (lo, hi, default) in preflight.RATE_LOOP_RANGES.items():
        p = params[name]
        assert (p.get("min"), p.get("max"), p["default"]) == pytest.approx((lo, hi, default)), name


def test_standin_with_px4_defaults_is_refused_then_passes_after_apply() -> None:
    """The stand-in serves PX4's parameters with PX4's defaults (its table comes from PX4's own
    metadata), so the check refuses it as it refuses a default PX4, and passes once ``apply``
    has set it up; the companion's pre-arm check is this check."""
    standin = Px4StandIn(
        Px4StandInConfig(onboard_udp=UdpEndpointConfig(0, 0), gcs_udp=None, px4_version=(1, 15, 2))
    )
    port = standin.udp_port("onboard")
    thread, stop = start_realtime_thread(standin, lambda _t, _r: VehicleTelemetry())
    link = AutopilotLink(AutopilotLinkConfig(link=f"udpout://127.0.0.1:{port}"))
    try:
        assert link.wait_heartbeat(5.0)
        lines = preflight.check(link, SetpointProfile.ACTUATOR_SET)
        assert any(ln.startswith("PWM_MAIN_FUNC1") for ln in lines)
        assert any("COM_OBL_RC_ACT" in ln for ln in lines)
        assert any("COM_DISARM_PRFLT" in ln for ln in lines)
        assert preflight.prearm_check(link, SetpointProfile.ACTUATOR_SET) == lines
        actions = preflight.apply(link, SetpointProfile.ACTUATOR_SET)
        assert any(a.startswith("set PWM_MAIN_FUNC1 301") for a in actions)
        assert preflight.check(link, SetpointProfile.ACTUATOR_SET) == []
    finally:
        link.close()
        stop.set()
        thread.join(5.0)
        standin.close()


V115_BUILD = [b for b in list_builds() if b.version == "v1.15.2"]


@pytest.mark.skipif(not V115_BUILD, reason=f"no PX4 v1.15.2 SITL build ({ENV_VAR} unset or without it)")
def test_real_px4_default_config_refused_then_passes_after_apply(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """PX4 v1.15.2 none_iris with the water plant as its simulator (instance 6)."""
    instance = 6
    sim = HilSimulator(HilConfig(instance=instance))
    sim.listen()
    px4 = Px4Sitl(V115_BUILD[0], tmp_path / "px4", model="none_iris", instance=instance)
    with SimulatorThread(sim), px4:
        # The onboard link (PX4 sends to 14540 + i): each run of main() opens its own link, and
        # PX4's GCS port keeps answering the first ground-station address it heard from.
        url = f"udpin://127.0.0.1:{px4.ports.onboard_remote}"
        args = ["--mavlink", url, "--autopilot-sysid", str(px4.ports.mav_sys_id), "--profile", "actuator-set"]
        assert preflight.main(args) == 1
        out = capsys.readouterr().out
        assert "FAIL PWM_MAIN_FUNC1 = 101" in out and "FAIL COM_DISARM_PRFLT = 10 s" in out
        code = preflight.main([*args, "--apply"])
        out = capsys.readouterr().out
        assert code == 0, out
        assert "set COM_OBL_RC_ACT 7 (was 0)" in out and "preflight actuator-set: ok" in out
        assert preflight.main(args) == 0


def test_cdr_companion_preflight_subcommand_reaches_the_check(capsys: pytest.CaptureFixture[str]) -> None:
    from companion.process.cli import main

    with pytest.raises(SystemExit) as e:
        main(["preflight", "--help"])
    assert e.value.code == 0 and "--apply" in capsys.readouterr().out


def test_the_companions_prearm_check_is_the_preflight_check() -> None:
    """``cdr-companion`` finds ``preflight.prearm_check`` and hands it to CompanionApp."""
    from companion.process.cli import default_prearm_check

    assert default_prearm_check() is preflight.prearm_check
