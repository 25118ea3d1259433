"""ParamClient against a scripted autopilot: reads, sets, and the names the autopilot lacks.

The fake link answers as PX4's parameter protocol does (``mavlink_parameters.cpp``): a
PARAM_REQUEST_READ of a known name gets its PARAM_VALUE, one of an unknown name gets nothing,
and a PARAM_SET gets the PARAM_VALUE now held. It counts what the client asked for.
"""

from __future__ import annotations

from collections import Counter
from types import SimpleNamespace
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.process import preflight
from mavlink_bridge.params import INT32, REAL32, ParamClient, decode_value, encode_value, param_name

M = mavlink


class ScriptedAutopilot:
    """The parts of ``AutopilotLink`` the parameter client and ``preflight.main`` use (the
    windows on the link's clock are ``tests/mavlink_bridge/test_command_clock.py``'s)."""

    def __init__(self, params: dict[str, tuple[float | int, int]], version: tuple[int, int, int]) -> None:
        self.params = dict(params)
        self.version = version
        self.asked: Counter[str] = Counter()
        self.sets: Counter[str] = Counter()
        self.target = SimpleNamespace(sysid=1, compid=1)
        self.state = SimpleNamespace(armed=False)
        self._pending: list[Any] = []
        mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
        self.connection = SimpleNamespace(mav=mav, send=self._receive, wait_readable=lambda _t: False)

    def _value(self, name: str) -> Any:
        value, kind = self.params[name]
        names = sorted(self.params)
        return M.MAVLink_param_value_message(
            name.encode(), encode_value(value, kind), kind, len(names), names.index(name)
        )

    def _receive(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_READ":
            name = param_name(msg.param_id)
            self.asked[name] += 1
            if name in self.params:
                self._pending.append(self._value(name))
        elif kind == "PARAM_SET":
            name = param_name(msg.param_id)
            self.sets[name] += 1
            if name in self.params:
                ptype = self.params[name][1]
                self.params[name] = (decode_value(msg.param_value, ptype), ptype)
                self._pending.append(self._value(name))
        elif kind == "COMMAND_LONG" and int(msg.param1) == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            a, b, c = self.version
            self._pending.append(
                M.MAVLink_autopilot_version_message(
                    0, (a << 24) | (b << 16) | (c << 8) | 0xFF, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
                )
            )

    def service(self) -> list[Any]:
        out, self._pending = self._pending, []
        return out

    def wait_for(self, match: Any, timeout_s: float) -> Any:
        """``AutopilotLink.wait_for`` for a peer that answers at once or never."""
        for msg in self.service():
            found = match(msg)
            if found is not None:
                return found
        return None

    def wait_heartbeat(self, timeout_s: float = 5.0) -> bool:
        return True

    def close(self) -> None:
        pass


def test_a_name_the_autopilot_lacks_is_asked_for_attempts_times_then_known_absent() -> None:
    ap = ScriptedAutopilot({"COM_DISARM_PRFLT": (10.0, REAL32)}, (1, 15, 2))
    client = ParamClient(ap, timeout_s=0.01, attempts=3)  # type: ignore[arg-type]
    assert client.read("MAV_1_CONFIG") is None
    assert ap.asked["MAV_1_CONFIG"] == 3
    assert client.read("MAV_1_CONFIG") is None
    assert ap.asked["MAV_1_CONFIG"] == 3, "a name known absent is not asked for again"
    # present names are read afresh every time: a value is never taken from memory
    assert client.read("COM_DISARM_PRFLT").value == 10.0  # type: ignore[union-attr]
    ap.params["COM_DISARM_PRFLT"] = (-1.0, REAL32)
    assert client.read("COM_DISARM_PRFLT").value == -1.0  # type: ignore[union-attr]
    assert ap.asked["COM_DISARM_PRFLT"] == 2
    # a fresh client asks again
    assert ParamClient(ap, timeout_s=0.01).read("MAV_1_CONFIG") is None  # type: ignore[arg-type]
    assert ap.asked["MAV_1_CONFIG"] == 6


def test_setting_a_name_the_autopilot_lacks_fails_with_its_name() -> None:
    ap = ScriptedAutopilot({}, (1, 15, 2))
    client = ParamClient(ap, timeout_s=0.01)  # type: ignore[arg-type]
    with pytest.raises(Exception, match="MAV_1_RATE: no such parameter"):
        client.set("MAV_1_RATE", 2000)
    assert ap.sets["MAV_1_RATE"] == 0


#: PX4 1.15 SITL defaults for what the actuator-set check reads; SITL has no MAV_1_CONFIG.
V115_SITL = {
    **{f"PWM_MAIN_FUNC{k}": (100 + k, INT32) for k in range(1, 5)},
    "COM_OBL_RC_ACT": (0, INT32),
    "COM_DISARM_PRFLT": (10.0, REAL32),
    "COM_DISARM_LAND": (2.0, REAL32),
    "MAV_1_RATE": (0, INT32),
}


def test_preflight_apply_then_check_asks_for_a_missing_name_once_and_reads_the_rest_again(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``cdr-companion preflight --apply``: the check after the fixes reads every value again
    (it judges what the autopilot now holds), but the name PX4 SITL lacks costs one read's
    attempts, not two (each is 1.5 s of waiting for no answer)."""
    ap = ScriptedAutopilot(V115_SITL, (1, 15, 2))
    real = preflight.ParamClient
    monkeypatch.setattr(preflight, "ParamClient", lambda link: real(link, timeout_s=0.01))
    code = preflight.main(["--profile", "actuator-set", "--apply"], open_link=lambda _cfg: ap)  # type: ignore[arg-type,return-value]
    out = capsys.readouterr().out
    assert code == 0, out
    assert "set PWM_MAIN_FUNC1 301 (was 101)" in out and "preflight actuator-set: ok" in out
    assert ap.asked["MAV_1_CONFIG"] == 3
    assert ap.asked["COM_DISARM_PRFLT"] >= 2  # read by apply and again by the check
    assert ap.params["COM_DISARM_PRFLT"][0] < 0 and ap.params["PWM_MAIN_FUNC4"][0] == 304
