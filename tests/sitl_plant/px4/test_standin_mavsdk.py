"""MAVSDK (4.x native binding), unmodified, flies the PX4 stand-in over UDP."""

import asyncio
import math

import pytest

from mavlink_bridge.px4_modes import HOLD, Px4MainMode
from sitl_plant.px4 import (
    Px4StandIn,
    Px4StandInConfig,
    UdpEndpointConfig,
    VehicleTelemetry,
    start_realtime_thread,
)
from sitl_plant.sitl.procs import free_udp_port

# Skip (with pytest's reason) where MAVSDK is not installed; its imports must follow the check.
mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

pytestmark = [pytest.mark.timeout(60), pytest.mark.realtime]  # a stand-in in a real-time thread


async def first(gen, predicate=lambda _x: True, timeout_s=10.0):
    async def run():
        async for item in gen:
            if predicate(item):
                return item

    return await asyncio.wait_for(run(), timeout_s)


async def collect(gen, n, timeout_s=10.0):
    async def run():
        out = []
        async for item in gen:
            out.append(item)
            if len(out) == n:
                return out

    return await asyncio.wait_for(run(), timeout_s)


def test_mavsdk_connects_streams_arms_offboard_and_sees_failsafe():
    port = free_udp_port()
    standin = Px4StandIn(
        Px4StandInConfig(onboard_udp=UdpEndpointConfig(0, port), gcs_udp=None, estimator_settle_s=0.0)
    )
    plant = VehicleTelemetry(x_m=1.5, y_m=-2.0, z_m=0.1, roll_rad=0.05, yaw_rad=-0.3)
    thread, stop = start_realtime_thread(standin, lambda _t, _r: plant, rate_hz=1000.0)

    async def scenario():
        drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await drone.first_autopilot(timeout_s=10.0)
            assert system is not None
            telemetry = TelemetryAsync(system)

            # attitude and NED position at the requested rates (measured on the autopilot clock)
            await telemetry.set_rate_attitude_euler(200.0)
            await telemetry.set_rate_position_velocity_ned(50.0)
            att = await collect(telemetry.subscribe_attitude_euler(), 60)
            span_s = (att[-1].timestamp_us - att[0].timestamp_us) * 1e-6
            assert (len(att) - 1) / span_s == pytest.approx(200.0, rel=0.1)
            assert att[-1].roll_deg == pytest.approx(math.degrees(0.05), abs=0.01)
            assert att[-1].yaw_deg == pytest.approx(math.degrees(-0.3), abs=0.01)
            pv = await first(telemetry.subscribe_position_velocity_ned())
            assert (pv.position.north_m, pv.position.east_m, pv.position.down_m) == pytest.approx(
                (1.5, -2.0, 0.1)
            )

            # parameter protocol: failsafe action Hold
            await ParamAsync(system).set_param_int("COM_OBL_RC_ACT", 5)
            assert standin.params.get("COM_OBL_RC_ACT") == 5

            await ActionAsync(system).arm()
            assert await first(telemetry.subscribe_armed(), lambda a: a)
            assert standin.actuator_request.armed

            offboard = OffboardAsync(system)
            await offboard.set_attitude_rate(AttitudeRate(10.0, -5.0, 20.0, 0.4))
            await asyncio.sleep(0.4)  # one setpoint newer than COM_OF_LOSS_T is enough (offboardCheck.cpp)
            await offboard.start()
            assert await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD)
            req = standin.actuator_request
            assert req.mode.main == Px4MainMode.OFFBOARD and req.profile.value == "rates"
            assert req.body_rate_sp_rad_s == pytest.approx(
                tuple(math.radians(v) for v in (10.0, -5.0, 20.0)), rel=1e-5
            )
            assert req.thrust_sp_norm == pytest.approx(0.4)

            # stop the setpoint stream: after COM_OF_LOSS_T the failsafe switches to Hold
            offboard.destroy()
            assert await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD)
            req = standin.actuator_request
            assert req.failsafe_active and req.mode == HOLD
            assert req.profile is None and req.thrust_sp_norm == 0.0
        finally:
            drone.destroy()

    try:
        asyncio.run(scenario())
    finally:
        stop.set()
        thread.join(5.0)
        standin.close()
    assert standin.counters.handler_errors == 0
    assert standin.counters.failsafes == 1
