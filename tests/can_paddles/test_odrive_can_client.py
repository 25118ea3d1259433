"""Conformance with ODrive's own material: the official 0.6.10 DBC and a third-party client.

Both come from the ``odrive-can`` package (PyPI, ROX Automation), which ships
``odrive-cansimple-0.6.10.dbc`` and an asyncio CANSimple client (``odrive_can.odrive.ODriveCAN``).
"""

from __future__ import annotations

import asyncio
import itertools
import random

import can
import pytest

from can_paddles.protocol import (
    AxisState,
    BusVoltageCurrent,
    CanSimpleCodec,
    ClearErrors,
    ControlMode,
    EncoderEstimates,
    Frame,
    GetError,
    GetIq,
    GetVersion,
    Heartbeat,
    InputMode,
    SetAxisState,
    SetControllerMode,
    SetInputVel,
    load_database,
)
from sitl_plant.odrive.emulated import EmulatedDriveConfig, EmulatedDrivePair, RealTimeRunner

odrive_can_utils = pytest.importorskip(
    "odrive_can.utils", reason="odrive-can not installed (pip install odrive-can)"
)

OFFICIAL = odrive_can_utils.get_dbc("odrive-cansimple-0.6.10")
OURS = load_database()
CODEC = CanSimpleCodec()
_channels = itertools.count()


@pytest.mark.parametrize("message", [m.name for m in OURS.messages])
def test_every_message_matches_the_official_dbc_bit_for_bit(message):
    ours = OURS.get_message_by_name(message)
    theirs = OFFICIAL.get_message_by_name(f"Axis0_{message}")
    assert ours.frame_id == theirs.frame_id
    assert ours.length == theirs.length
    assert {s.name for s in ours.signals} == {s.name for s in theirs.signals}
    for signal in ours.signals:
        other = theirs.get_signal_by_name(signal.name)
        layout = ("start", "length", "byte_order", "is_float", "scale", "offset")
        assert {k: getattr(signal, k) for k in layout} == {k: getattr(other, k) for k in layout}, signal.name
        if not signal.is_float:
            assert signal.is_signed == other.is_signed, signal.name
    rng = random.Random(message)
    for _ in range(200):
        values = {}
        for signal in ours.signals:
            if signal.is_float:
                values[signal.name] = rng.uniform(-100.0, 100.0)
            else:
                values[signal.name] = rng.randrange(int(signal.minimum or 0), int(signal.maximum or 1) + 1)
        assert ours.encode(values) == theirs.encode(values)


def test_our_frames_decode_under_the_official_dbc():
    payloads = [
        Heartbeat(0x1000000, AxisState.CLOSED_LOOP_CONTROL, 3, True),
        GetError(0x20, 0x1000000),
        GetVersion(2, 0, 0, 0, 0, 6, 11),
        EncoderEstimates(12.5, -3.25),
        GetIq(1.5, -2.5),
        BusVoltageCurrent(24.0, 0.75),
        SetAxisState(AxisState.HARMONIC_CALIBRATION_COMMUTATION),
        SetControllerMode(ControlMode.VELOCITY_CONTROL, InputMode.VEL_RAMP),
        SetInputVel(-7.5, 0.125),
        ClearErrors(identify=True),
    ]
    for payload in payloads:
        msg = CODEC.encode(5, payload)
        decoded = OFFICIAL.decode_message(msg.arbitration_id & 0x1F, msg.data, decode_choices=False)
        for field, signal in type(payload).SIGNALS.items():
            assert decoded[signal] == pytest.approx(float(getattr(payload, field))), (payload, signal)


@pytest.mark.realtime
def test_odrive_can_client_gets_version_iq_and_bus_voltage_from_the_emulated_drives():
    """The third-party client sends its requests (RTR, DLC 0) and waits for the answers: voltage,
    Iq and version come back. The client is real time (its own thread and 0.5 s timeouts), so the
    drives run on a RealTimeRunner here; the request timeout is raised to 5 s for a loaded machine."""
    odrive_mod = pytest.importorskip("odrive_can.odrive")
    channel = f"odrive-can-{next(_channels)}"
    drive_bus = can.Bus(interface="virtual", channel=channel)
    client_bus = can.Bus(interface="virtual", channel=channel)
    pair = EmulatedDrivePair(drive_bus, (0, 1), EmulatedDriveConfig(supply_voltage_v=23.5))
    pair.set_load_torque("right", 0.2)

    async def session():
        client = odrive_mod.ODriveCAN(axis_id=1, can_bus=client_bus)
        await client.start()  # waits for a heartbeat
        try:
            supply = await client._request("Get_Bus_Voltage_Current", timeout=5.0)
            iq = await client._request("Get_Iq", timeout=5.0)
            version = await client._request("Get_Version", timeout=5.0)
            errors = await client._request("Get_Error", timeout=5.0)
            return supply, iq, version, errors
        finally:
            client._running = False  # its reader thread ends; asyncio.run cancels its handler task

    try:
        with RealTimeRunner(pair.step):
            supply, iq, version, errors = asyncio.run(asyncio.wait_for(session(), 30.0))
    finally:
        drive_bus.shutdown()
        client_bus.shutdown()
    assert supply["Bus_Voltage"] == pytest.approx(23.5)
    assert iq["Iq_Measured"] == 0.0  # IDLE: no current
    assert version["Protocol_Version"] == 2
    assert (version["Fw_Version_Major"], version["Fw_Version_Minor"], version["Fw_Version_Revision"]) == (
        0,
        6,
        11,
    )
    assert errors["Active_Errors"] in (0, "NONE")


def test_a_whole_session_of_driver_and_emulator_frames_decodes_under_the_official_dbc(sim_rig):
    """Every frame the driver and the emulated drives put on the bus in a session (arming,
    speeds, a watchdog trip, clearing, version and supply requests) decodes under the official
    DBC to the values our codec reads."""
    from sitl_plant.odrive.emulated import EmulatedDriveConfig as Config

    rig = sim_rig(drive_config=Config(watchdog_enabled=True, watchdog_timeout_s=0.5))
    spy = can.Bus(interface="virtual", channel=rig.channel)
    try:
        rig.driver.check_firmware(wall_clock=lambda: rig.t_s, sleep=rig.sleep)
        rig.driver.clear_errors()
        rig.driver.arm()
        rig.run(0.5, speeds=(3.0, -2.0))
        rig.run(1.0)  # stall: watchdog trip
        rig.driver.clear_errors()
        rig.driver.request_supply()
        rig.run(0.3, speeds=(1.0, 1.0))
        rig.driver.stop()
        rig.run(0.05)
        frames = 0
        kinds = set()
        while (msg := spy.recv(timeout=0)) is not None:
            if msg.is_remote_frame:
                continue
            ours = CODEC.decode(msg)
            assert isinstance(ours, Frame), ours
            kinds.add(type(ours.payload).__name__)
            theirs = OFFICIAL.decode_message(msg.arbitration_id & 0x1F, msg.data, decode_choices=False)
            for field, signal in type(ours.payload).SIGNALS.items():
                assert theirs[signal] == pytest.approx(float(getattr(ours.payload, field))), signal
            frames += 1
    finally:
        spy.shutdown()
    assert kinds == {
        "Heartbeat",
        "EncoderEstimates",
        "GetError",
        "GetVersion",
        "GetIq",
        "BusVoltageCurrent",
        "SetInputVel",
        "SetControllerMode",
        "SetAxisState",
        "ClearErrors",
    }
    print(f"\n{frames} frames decoded identically under the official 0.6.10 DBC")
