"""Typed settings: every key takes a valid value and refuses an invalid one; TOML round trip;
cross-field rules; the reference page and the embedded default cannot drift."""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

import pytest

from companion.control.flight import VehicleState
from companion.control.position import PositionReference
from companion.process.cli import main
from companion.process.links import driver_config, link_config
from companion.process.missions import MISSIONS, build_mission
from companion.process.settings import (
    Settings,
    SettingsError,
    flight_config,
    flight_controller,
    load_settings,
    parse_override,
    reference_markdown,
    settings_toml,
)
from mavlink_bridge.signing import write_key_file
from vehicle.model import RobotParams

REPO = Path(__file__).resolve().parents[3]

#: Keys whose valid/invalid values cannot be derived from type and range alone.
EXPLICIT: dict[str, tuple[str, str]] = {
    "mavlink.link": ('"tcpout://127.0.0.1:5760"', '"udp://x"'),
    "mavlink.signing_key": ("KEYFILE", '"/nonexistent/key"'),
    "mavlink.require_signed": ("true", '"yes"'),
    "mavlink.position_rate_hz": ("25.0", "0.5"),
    "can.bus": ('"socketcan:vcan0"', '"sockecan:can0"'),
    "can.left_node": ("2", "64"),
    "can.right_node": ("3", "0"),
    "can.lost_timeout_s": ("1.0", "0.04"),
    "control.gains.roll": ("{k1 = 2.0}", "{kk = 1.0}"),
    "control.gains.pitch": ("{k2 = 4.0}", '{k1 = "a"}'),
    "control.gains.yaw": ("{k1 = 2.0}", "{r_max = 1.0}"),
    "limits.roll_deg": ("[-10.0, 11.0]", "[12.0, -12.0]"),
    "limits.pitch_deg": ("[-16.0, 6.0]", "[-15.0]"),
    "limits.yaw_rate_rad_s": ("0.5", "0.1"),  # 0.1 is below the circle's 0.2 rad/s
    "mission.omega_rad_s": ("0.1", "0.3"),
    "mission.yaw_rate_rad_s": ("0.1", "true"),
    "mission.waypoints": ("[[0.0, 0.0], [5.0, 5.0]]", "[[0.0, 0.0, 1.0]]"),
    "run.log": ('"x/y.csv"', "3"),
    "run.stop_action": ('"disarm"', '"hold"'),
    "control.rate_hz": ("100.0", '"abc"'),
}


def leaf_keys() -> list[tuple[str, typing.Any, dataclasses.Field]]:
    out = []

    def walk(cls, prefix):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            tp = hints[f.name]
            if dataclasses.is_dataclass(tp) and tp is not RobotParams:
                walk(tp, f"{prefix}{f.name}.")
            else:
                out.append((f"{prefix}{f.name}", tp, f))

    walk(Settings, "")
    return out


def get(s: Settings, key: str):
    v: typing.Any = s
    for part in key.split("."):
        v = getattr(v, part)
    return v


def derived(key: str, tp, f, default) -> tuple[str, str]:
    meta = f.metadata
    if tp is bool:
        return ("false" if default else "true"), '"off"'
    if meta.get("choices"):
        other = next(c for c in meta["choices"] if c != default)
        return f'"{other}"', '"bogus"'
    if tp in (int, float):
        lo, hi = meta.get("lo"), meta.get("hi")
        if tp is int:
            valid = default + 1 if default + 1 <= hi else default - 1
            return str(valid), str(hi + 1)
        valid = default * 0.9 if default else (hi if hi else 1.0) * 0.5
        if lo is not None and valid <= lo:
            valid = (lo + (hi or lo + 1)) / 2
        return repr(valid), repr(hi * 2 + 1 if hi is not None else math.nan)
    if typing.get_origin(tp) is tuple:
        return "[" + ", ".join(repr(v * 0.9) for v in default) + "]", "[" + ", ".join(
            ['"a"'] * len(default)
        ) + "]"
    raise AssertionError(f"no derived values for {key}")


KEYS = leaf_keys()


def test_every_key_is_walked():
    names = {k for k, _t, _f in KEYS}
    assert "model" in names and "control.gains.yaw" in names and "can.invert_right" in names
    assert len(names) == len(KEYS) >= 50


@pytest.mark.parametrize("key", [k for k, _t, _f in KEYS if k != "model"])
def test_each_key_takes_a_valid_value_and_refuses_an_invalid_one(key, tmp_path):
    tp, f = next((t, f) for k, t, f in KEYS if k == key)
    default = get(Settings(), key)
    valid, invalid = EXPLICIT.get(key) or derived(key, tp, f, default)
    base = []
    if key.startswith("mission.") and key not in (
        "mission.name",
        "mission.duration_s",
        "mission.omega_rad_s",
    ):
        base = ['mission.name="waypoints"'] if key == "mission.waypoints" else ['mission.name="yaw-rate"']
        if key in ("mission.radius_m",):
            base = []
    if key == "run.stop_action":
        base = ['mavlink.profile="rates"']
        valid, invalid = '"hold"', '"land"'
    if key == "mavlink.signing_key":
        keyfile = tmp_path / "k.key"
        write_key_file(keyfile)
        valid = f'"{keyfile}"'
    if key == "mavlink.require_signed":
        keyfile = tmp_path / "k.key"
        write_key_file(keyfile)
        base = [f'mavlink.signing_key="{keyfile}"']
    s = load_settings(None, [*base, f"{key}={valid}"])
    assert get(s, key) != default or key == "run.stop_action", key
    with pytest.raises(SettingsError) as e:
        load_settings(None, [*base, f"{key}={invalid}"])
    msg = str(e.value)
    assert "\n" not in msg
    assert key.split(".")[-1] in msg or key.rsplit(".", 1)[0] in msg, msg


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(RobotParams)])
def test_every_model_key_takes_effect(name):
    s = load_settings(None, [f"model.{name}={getattr(RobotParams(), name) * 1.1 + 0.01!r}"])
    assert getattr(s.model, name) != getattr(RobotParams(), name)
    with pytest.raises(SettingsError, match=f"model.{name}"):
        load_settings(None, [f'model.{name}="x"'])


def test_settings_reach_every_place_they_limit():
    s = load_settings(
        None,
        [
            "limits.roll_deg=[-8.0, 9.0]",
            "limits.pitch_deg=[-11.0, 4.0]",
            "limits.yaw_rate_rad_s=0.25",
            "can.invert_right=true",
            "can.gear_ratio=3.5",
            "control.torque_limit_nm=[1.0, 1.2, 0.5]",
        ],
    )
    fc = flight_config(s)
    assert fc.gains["yaw"]["r_max"] == 0.25 and fc.torque_limit_nm == (1.0, 1.2, 0.5)
    assert fc.roll_bounds.state_min == pytest.approx(math.radians(-8.0))
    c = flight_controller(s)
    assert c.position.roll_limits == pytest.approx((math.radians(-8.0), math.radians(9.0)))
    assert c.position.pitch_limits == pytest.approx((math.radians(-11.0), math.radians(4.0)))
    assert c.yaw_law.params.r_max == 0.25
    d = driver_config(s)
    assert d.invert_right and not d.invert_left and d.gear_ratio == 3.5


def test_signing_from_settings(tmp_path):
    keyfile = tmp_path / "link.key"
    write_key_file(keyfile)
    s = load_settings(
        None, [f'mavlink.signing_key="{keyfile}"', "mavlink.require_signed=true", "mavlink.link_id=3"]
    )
    cfg = link_config(s)
    assert cfg.signing is not None and cfg.signing.key_path == str(keyfile)
    assert cfg.signing.require_signed and cfg.signing.link_id == 3
    assert link_config(load_settings()).signing is None


def test_booleans_are_true_or_false_only():
    for text in ("off", "1", '"true"', "yes"):
        with pytest.raises(SettingsError, match=r"run\.arm .*expected true or false"):
            load_settings(None, [f"run.arm={text}"])


def test_print_config_is_toml_that_config_reads_back(tmp_path, capsys):
    assert (
        main(
            [
                "--print-config",
                "--rate",
                "500",
                "--can",
                "socketcan:vcan0",
                "--arm",
                "--set",
                "mission.name=hold",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    f = tmp_path / "c.toml"
    f.write_text(text)
    s = load_settings(f)
    assert (
        s.control.rate_hz == 500.0
        and s.can.bus == "socketcan:vcan0"
        and s.run.arm
        and s.mission.name == "hold"
    )
    assert settings_toml(s) == text


def test_embedded_default_equals_the_settings_defaults():
    assert load_settings() == Settings()


def test_reference_page_is_up_to_date():
    page = (REPO / "docs" / "settings.md").read_text()
    assert page == reference_markdown(), "regenerate: cdr-companion --settings-reference > docs/settings.md"
    for key, _t, _f in KEYS:
        assert f"`{key}" in page


def test_file_and_overrides_merge_in_order(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[control]\nrate_hz = 500.0\n[mission]\nname = "hold"\n')
    s = load_settings(f, ["mission.name=waypoints", "control.gains.roll={k1=2.0}", "can.bus=none"])
    assert s.control.rate_hz == 500.0 and s.mission.name == "waypoints"
    assert dict(s.control.gains.roll) == {"k1": 2.0} and s.can.bus == "none"


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("mavlink.lnk=x", "mavlink.lnk"),
        ("nosection.key=1", "[nosection]"),
        ("control", "SECTION.KEY=VALUE"),
        ("control.rate_hz", "SECTION.KEY=VALUE"),
    ],
)
def test_unknown_keys_and_malformed_overrides(text, where):
    with pytest.raises(SettingsError, match=where.replace("[", r"\[").replace("]", r"\]")):
        load_settings(None, [text])


def test_unreadable_or_malformed_config_file(tmp_path):
    with pytest.raises(SettingsError, match="cannot read"):
        load_settings(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[control\n")
    with pytest.raises(SettingsError, match="not TOML"):
        load_settings(bad)


def test_override_values_are_toml_literals_or_strings():
    assert parse_override("a.b=3")["a"]["b"] == 3
    assert parse_override("a.b=[1, 2]")["a"]["b"] == [1, 2]
    assert parse_override("a.b=socketcan:can0")["a"]["b"] == "socketcan:can0"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "run.arm=off"], "run.arm = 'off': expected true or false"),
        (["--mavlink", "udp://nonsense"], "mavlink.link = 'udp://nonsense'"),
        (["--set", "mavlink.link=bogus"], "expected udpin://HOST:PORT"),
        (["--can", "sockecan:can0"], "can.bus = 'sockecan:can0': unknown interface"),
        (["--set", "control.rate_hz=abc"], "control.rate_hz = 'abc': expected a number in [10, 1000] Hz"),
        (["--set", "control.torque_limit_nm=[1,1]"], "control.torque_limit_nm = [1, 1]: expected 3 values"),
        (["--set", "limits.roll_deg=[12, -12]"], "min < 0 < max"),
        (["--mission", "circel", "--arm"], "mission.name = 'circel': allowed hold, circle"),
        (["--require-signed"], "needs mavlink.signing_key"),
    ],
)
def test_cli_bad_settings_are_one_line_and_exit_2_before_anything_opens(args, message, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("cdr-companion: ") and message in err, err


def test_cli_version_and_usage_exit_codes(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("cdr-companion ")
    assert main(["--no-such-flag"]) == 2


@pytest.mark.parametrize("name", MISSIONS)
def test_every_mission_gives_finite_references(name):
    s = load_settings(None, [f'mission.name="{name}"'])
    m = build_mission(s.mission, VehicleState(0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0, 2.0))
    for t in (0.0, 0.004, 1.0, 7.5, 30.0):
        target = m.target(t)
        values = (
            [target.x_m, target.y_m, target.yaw_rad]
            if isinstance(target, PositionReference)
            else [target.roll.y, target.pitch.y, target.yaw.y]
        )
        assert all(math.isfinite(v) for v in values)


def test_attitude_missions_must_fit_the_limits():
    with pytest.raises(SettingsError, match="attitude-sine"):
        load_settings(None, ['mission.name="attitude-sine"', "limits.pitch_deg=[-12.0, 5.0]"])
    load_settings(None, ['mission.name="attitude-sine"'])


def test_preflight_subcommand_and_prearm_seam_use_the_preflight_module(monkeypatch, capsys):
    import sys
    import types

    from companion.process import cli

    monkeypatch.delitem(sys.modules, cli.PREFLIGHT_MODULE, raising=False)
    import importlib.util

    if importlib.util.find_spec(cli.PREFLIGHT_MODULE) is None:  # this build has no preflight module
        assert main(["preflight"]) == 2
        assert "not available" in capsys.readouterr().err
    fake = types.ModuleType(cli.PREFLIGHT_MODULE)
    calls = []
    fake.main = lambda argv: calls.append(argv) or 0  # type: ignore[attr-defined]
    fake.prearm_check = lambda link, profile: []  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, cli.PREFLIGHT_MODULE, fake)
    assert main(["preflight", "--apply"]) == 0 and calls == [["--apply"]]
    assert cli.default_prearm_check() is fake.prearm_check


def test_yaw_rate_prediction_horizon_from_the_gyro_cutoff_and_the_loop_delay() -> None:
    from companion.process.settings import flight_config, yaw_rate_horizon_s

    default = load_settings()
    assert default.control.yaw_rate_prediction == "model"
    # PX4's default IMU_GYRO_CUTOFF 40 Hz: √2/(2π·40) = 5.63 ms, plus loop_delay_s 8 ms
    assert yaw_rate_horizon_s(default) == pytest.approx(0.013627, abs=1e-6)
    assert flight_config(default).yaw_rate_horizon_s == yaw_rate_horizon_s(default)
    unfiltered = load_settings(overrides=["control.gyro_cutoff_hz=0", "control.loop_delay_s=0.003"])
    assert yaw_rate_horizon_s(unfiltered) == pytest.approx(0.003)
    paper = load_settings(overrides=["control.yaw_rate_prediction=measured"])
    assert flight_config(paper).yaw_rate_horizon_s == 0.0
    with pytest.raises(SettingsError):
        load_settings(overrides=["control.yaw_rate_prediction=quaternion"])
