"""MAVSDK (the `mavsdk` 4.x package, a third party's client) flies the SITL, with no help from
the project's MAVLink code: it finds the autopilot, reads telemetry, arms, streams an
attitude-rate setpoint and starts Offboard; stopping the setpoints triggers the failsafe.

The SITL runs as a separate process in real time; one MAVSDK instance is on its companion link
(as MAVSDK apps are on PX4 SITL's 14540) and a second one, the observer, on its ground-station
link, so that the observer still sees the vehicle once the first one has gone quiet.
"""

from __future__ import annotations

import asyncio
import math
import socket
import sys

import pytest
from conftest import ROOT, SCENARIO

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

pytestmark = pytest.mark.e2e

PITCH_RATE_DPS = 3.0
YAW_RATE_DPS = 12.0
SETPOINT_TIMEOUT_S = 0.5
MAVSDK_SETPOINT_PERIOD_S = 0.05  # MAVSDK re-sends the offboard setpoint at 20 Hz


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _first(agen, predicate, timeout_s: float = 10.0):
    async with asyncio.timeout(timeout_s):
        async for item in agen:
            if predicate(item):
                return item


async def test_mavsdk_flies_offboard_rates_and_sees_the_failsafe():
    companion_port, gcs_port = _free_udp_port(), _free_udp_port()
    sitl = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sitl.cli", "--scenario", str(SCENARIO), "--uav", "1",
        "--clock", "realtime", "--duration", "60", "--bind", "127.0.0.1",
        "--listen-port-base", "0", "--gcs-local-port-base", "0",
        "--companion-port-base", str(companion_port), "--gcs-port", str(gcs_port),
        "--log-level", "WARNING", cwd=ROOT)
    loop = asyncio.get_running_loop()
    try:
        app_cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        observer_cfg = Configuration.create_manual(250, 190, True)
        async with Mavsdk(app_cfg) as app, Mavsdk(observer_cfg) as observer:
            handle = await app.add_any_connection(f"udpin://127.0.0.1:{companion_port}")
            await observer.add_any_connection(f"udpin://127.0.0.1:{gcs_port}")
            vehicle = await app.first_autopilot(timeout_s=10.0)
            watched = await observer.first_autopilot(timeout_s=10.0)
            assert vehicle is not None and watched is not None
            assert await vehicle.get_system_id() == 1
            telemetry, action, offboard = (TelemetryAsync(vehicle), ActionAsync(vehicle),
                                           OffboardAsync(vehicle))
            # telemetry: airborne at the scenario's start (100 m up), holding
            position = await _first(telemetry.subscribe_position(), lambda p: True)
            assert position.relative_altitude_m == pytest.approx(100.0, abs=1.0)
            assert await telemetry.flight_mode() == FlightMode.HOLD
            # arm, stream rates, start Offboard
            await action.arm()
            await _first(telemetry.subscribe_armed(), bool)
            await offboard.set_attitude_rate(AttitudeRate(0.0, PITCH_RATE_DPS, YAW_RATE_DPS, 0.6))
            await offboard.start()
            await _first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD)
            # the body rates in telemetry are the commanded ones, within 5 %
            samples = []
            await _first(telemetry.subscribe_attitude_angular_velocity_body(),
                         lambda w: samples.append(w) or len(samples) >= 25)
            for w in samples[-10:]:
                assert math.degrees(w.yaw_rad_s) == pytest.approx(YAW_RATE_DPS, rel=0.05)
                assert math.degrees(w.pitch_rad_s) == pytest.approx(PITCH_RATE_DPS, rel=0.05)
            # stop the setpoints (the app's link goes away); the observer sees the failsafe hold
            watch = TelemetryAsync(watched)
            assert await watch.flight_mode() == FlightMode.OFFBOARD
            hold = asyncio.create_task(_first(watch.subscribe_flight_mode(),
                                              lambda m: m == FlightMode.HOLD))
            await asyncio.sleep(0)
            t_stop = loop.time()
            await app.remove_connection(handle)
            await hold
            delay = loop.time() - t_stop
            # the last setpoint left up to a period or two before the stop (MAVSDK thread timing)
            assert SETPOINT_TIMEOUT_S - 2 * MAVSDK_SETPOINT_PERIOD_S <= delay <= SETPOINT_TIMEOUT_S + 0.1
    finally:
        sitl.terminate()
        await sitl.wait()
