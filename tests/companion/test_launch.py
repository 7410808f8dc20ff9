"""Taking a real vehicle only once airborne, and launching it with --takeoff
(companion.vehicle.launch), against a PX4-like vehicle in memory: real MAVLink bytes, explicit
time, the vehicle's side played by the test as PX4 answers."""

from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio import px4
from tests.companion.test_core import Bench, vehicle_heartbeat
from tests.companion.test_geo_frame import home_position, origin_scenario

ON_GROUND, IN_AIR = mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_IN_AIR
TAKING_OFF, LANDING = mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_LANDING


class Plane:
    """A PX4-like vehicle's telemetry: attitude, local position, VFR_HUD, EXTENDED_SYS_STATE."""

    def __init__(self, bench: Bench):
        self.b, self.t_ms = bench, 0

    def fly(self, seconds: float, height_m: float, speed_mps: float, landed: int, **hb):
        for _ in range(int(round(seconds / 0.04))):
            self.t_ms += 40
            x = speed_mps * self.t_ms / 1000
            self.b.send(vehicle_heartbeat(**hb),
                        mavlink.MAVLink_extended_sys_state_message(0, landed),
                        mavlink.MAVLink_vfr_hud_message(speed_mps, speed_mps, 0, 50, height_m, 0),
                        mavlink.MAVLink_attitude_quaternion_message(self.t_ms, 1, 0, 0, 0, 0, 0, 0),
                        mavlink.MAVLink_local_position_ned_message(self.t_ms, x, 0.0, -height_m,
                                                                   speed_mps, 0.0, 0.0))
            self.b.run_until(self.t_ms / 1000)


def commands(b: Bench, command: int):
    return b.of("COMMAND_LONG", lambda m: m.command == command)


def offboard_requests(b: Bench):
    return [m for m in commands(b, mavlink.MAV_CMD_DO_SET_MODE) if m.param2 == px4.MainMode.OFFBOARD]


def test_a_vehicle_on_the_ground_is_not_taken_nor_armed_without_takeoff(caplog):
    caplog.set_level(logging.INFO, logger="companion.vehicle.supervisor")
    b = Bench(arm=True)
    b.up()
    Plane(b).fly(3.0, 0.0, 0.0, ON_GROUND)
    assert not offboard_requests(b) and not commands(b, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert not commands(b, mavlink.MAV_CMD_NAV_TAKEOFF)
    assert "waiting for the vehicle to be airborne" in caplog.text


def test_a_climbing_vehicle_is_taken_only_above_the_safe_height_and_airspeed():
    # Given the pilot's plane climbing out at 14 m/s (v_min 10), armed, [launch] min_height 30 m
    b = Bench()
    b.up()
    plane = Plane(b)
    plane.fly(1.0, 20.0, 14.0, IN_AIR, armed=True)
    assert not offboard_requests(b), "20 m is below the safe height"
    plane.fly(1.0, 40.0, 8.0, IN_AIR, armed=True)
    assert not offboard_requests(b), "8 m/s through the air is below v_min"
    plane.fly(1.0, 40.0, 14.0, ON_GROUND, armed=True)
    assert not offboard_requests(b), "its autopilot still says it is on the ground"
    plane.fly(1.0, 40.0, 14.0, LANDING, armed=True)
    assert not offboard_requests(b), "a landing is the pilot's"
    plane.fly(2.0, 40.0, 14.0, TAKING_OFF, armed=True)
    assert offboard_requests(b), "PX4 says TAKEOFF for the whole climb of its take-off mode"


def test_takeoff_arms_then_asks_the_autopilot_to_climb_to_the_start_altitude(tmp_path):
    # Given a PX4 on its runway, home at the origin (488 m above sea level), the UAV's start
    # position at z = -100 m
    b = Bench(scenario=origin_scenario(tmp_path), takeoff=True)
    b.up()
    b.send(home_position([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    plane = Plane(b)
    plane.fly(1.5, 0.0, 0.0, ON_GROUND)
    arm = commands(b, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert arm and arm[0].param1 == 1.0 and not commands(b, mavlink.MAV_CMD_NAV_TAKEOFF)
    # When it is armed: the take-off, to 488 + 100 m above sea level, and nothing else
    plane.fly(1.5, 0.0, 0.0, ON_GROUND, armed=True)
    takeoff = commands(b, mavlink.MAV_CMD_NAV_TAKEOFF)
    assert takeoff and math.isclose(takeoff[0].param7, 588.0, abs_tol=0.01)
    assert math.isnan(takeoff[0].param5) and math.isnan(takeoff[0].param6)
    b.send(mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_RESULT_ACCEPTED))
    b.got.clear()
    plane.fly(1.5, 15.0, 13.0, IN_AIR, armed=True)
    assert not commands(b, mavlink.MAV_CMD_NAV_TAKEOFF), "accepted: not sent again"
    assert not offboard_requests(b), "still below the safe height"
    # Then, airborne above 30 m at 13 m/s, into offboard
    plane.fly(2.5, 45.0, 13.0, TAKING_OFF, armed=True)
    assert offboard_requests(b)
