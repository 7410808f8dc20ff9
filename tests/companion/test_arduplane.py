"""ArduPlane GUIDED, chosen from the vehicle's HEARTBEAT: its parameter names, its mode
numbers, and the attitude target + throttle it takes (ArduPlane's handle_set_attitude_target),
through real MAVLink bytes. In memory, on explicit time (the core bench of test_core)."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.geometry import euler_rpy_from_R
from cloudtrack.mavio.dialects import load
from cloudtrack.mavio.units import R_from_quat, quat_from_R
from companion.vehicle.flavour import (ARDUPLANE_GUIDED, ARDUPLANE_LOITER, ARDUPLANE_TCONST_S,
                                       ArduPlaneGuided, Rz_Ry_Rx)
from companion.vehicle.params import ARDUPLANE_PARAMS
from companion.vehicle.supervisor import Stage
from tests.companion.test_core import T0, Bench

ARDUPLANE_VALUES = {"AIRSPEED_MIN": 10.0, "AIRSPEED_MAX": 25.0,
                    "WP_LOITER_RAD": 60.0, "AIRSPEED_CRUISE": 16.0}
"""What an ArduPlane answers (it has no CT_* parameters)."""


def arduplane_heartbeat(mode=ARDUPLANE_LOITER, armed=True):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING,
                                             mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode,
                                             mavlink.MAV_STATE_ACTIVE, 3)


def decode(msg):
    """The message as the autopilot receives it: packed and parsed again."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    return mavlink.MAVLink(None).parse_buffer(msg.pack(mav))[0]


def test_the_attitude_target_advances_the_attitude_along_the_commanded_rates_by_the_loop_time_constant():
    flavour = ArduPlaneGuided(load(), 1)
    phi, theta, psi = math.radians(20.0), math.radians(4.0), math.radians(130.0)
    q_now = quat_from_R(Rz_Ry_Rx(psi, theta, phi))
    p, q, r = 0.1, 0.05, 0.2
    sp = decode(flavour.setpoint(4242, np.array([p, q, r]), 0.63, q_now))
    assert sp.get_type() == "SET_ATTITUDE_TARGET" and sp.time_boot_ms == 4242
    assert sp.type_mask == mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, \
        "roll and pitch from q, the throttle from thrust (ArduPlane's partial-attitude mask)"
    assert math.isclose(sp.thrust, 0.63, rel_tol=1e-6)
    roll, pitch, yaw = euler_rpy_from_R(R_from_quat(np.array(sp.q, dtype=float)))
    phi_dot = p + (q * math.sin(phi) + r * math.cos(phi)) * math.tan(theta)
    theta_dot = q * math.cos(phi) - r * math.sin(phi)
    assert math.isclose(roll, phi + phi_dot * ARDUPLANE_TCONST_S, abs_tol=1e-6)
    assert math.isclose(pitch, theta + theta_dot * ARDUPLANE_TCONST_S, abs_tol=1e-6)
    assert math.isclose(yaw, psi, abs_tol=1e-6), "the heading its own"


def test_an_arduplane_is_asked_for_its_own_parameters_switched_to_guided_and_fed_attitude_targets():
    b = Bench(encoder="coordinated")
    b.send(arduplane_heartbeat())
    asked = set()
    while b.core.supervisor.params is None:
        b.run_until(b.now - T0 + 0.05)
        for req in b.of("PARAM_REQUEST_READ"):
            asked.add(req.param_id)
            if req.param_id in ARDUPLANE_VALUES:
                b.send(mavlink.MAVLink_param_value_message(
                    req.param_id.encode(), ARDUPLANE_VALUES[req.param_id],
                    mavlink.MAV_PARAM_TYPE_REAL32, len(ARDUPLANE_VALUES), 0))
        b.got.clear()
    assert asked == set(ARDUPLANE_PARAMS.requested)
    assert b.core.config.scenario.vehicle.setpoint_timeout_s != 3.0  # not the scenario's:
    assert b.core.supervisor.params.setpoint_timeout_s == 3.0  # ArduPlane's hard-coded 3 s
    assert b.core.supervisor.loiter == (60.0, 16.0)
    t = 20
    while b.core.supervisor.stage is not Stage.ENGAGING and t < 3000:
        b.send(mavlink.MAVLink_attitude_quaternion_message(t, 1.0, 0.0, 0.0, 0.0, 0, 0, 0),
               mavlink.MAVLink_named_value_float_message(t, b"PDENS", 1.0),
               mavlink.MAVLink_local_position_ned_message(t, -150.0 + 0.016 * t, -80.0, -100.0,
                                                          16.0, 0.0, 0.0))
        b.run_until(b.now - T0 + 0.04)
        t += 40
    mode, = [m for m in b.of("COMMAND_LONG") if m.command == mavlink.MAV_CMD_DO_SET_MODE]
    assert (mode.param1, mode.param2) == (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPLANE_GUIDED)
    sps = b.of("SET_ATTITUDE_TARGET")
    assert sps and all(s.type_mask == mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE for s in sps)
    b.send(arduplane_heartbeat(mode=ARDUPLANE_GUIDED))
    assert b.core.supervisor.stage is Stage.OFFBOARD
