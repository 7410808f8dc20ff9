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
from companion.control.coordinated import euler_rates_to_body
from companion.vehicle.flavour import (ARDUPLANE_GUIDED, ARDUPLANE_LOITER, ARDUPLANE_TAKEOFF,
                                       ARDUPLANE_TCONST_S, SIN2_BANK_MAX,
                                       ArduPlaneGuided, Rz_Ry_Rx)
from companion.vehicle.params import ARDUPLANE_PARAMS
from companion.vehicle.supervisor import Stage
from tests.companion.test_core import T0, Bench, realtime_scenario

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


LEVEL_16 = np.array([16.0, 0.0, 0.0])
"""A plane flying level north at 16 m/s."""


def arduplane_takes(sp) -> tuple[float, float, int]:
    """What ArduPlane makes of a SET_ATTITUDE_TARGET's q (GCS_MAVLink_Plane.cpp with
    AP_Math/quaternion.cpp's get_euler_roll / get_euler_pitch / get_euler_yaw): the roll and
    pitch targets in rad, and the rudder in centidegrees (Attitude.cpp,
    calc_nav_yaw_coordinated: the yaw as commanded_rudder, clipped to +-4500)."""
    q1, q2, q3, q4 = (float(x) for x in sp.q)
    roll = math.atan2(2.0 * (q1 * q2 + q3 * q4), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (q1 * q3 - q4 * q2))))
    yaw = math.atan2(2.0 * (q1 * q4 + q2 * q3), 1.0 - 2.0 * (q3 * q3 + q4 * q4))
    return roll, pitch, max(-4500, min(4500, int(math.degrees(yaw) * 100.0)))


def guided(flavour):
    assert flavour.in_offboard(arduplane_heartbeat(mode=ARDUPLANE_GUIDED))
    return flavour


def test_the_roll_target_advances_the_bank_along_the_commanded_roll_rate_the_pitch_target_is_the_flight_path():
    flavour = ArduPlaneGuided(load(), 1)
    phi, theta, psi = math.radians(20.0), math.radians(4.0), math.radians(130.0)
    q_now = quat_from_R(Rz_Ry_Rx(psi, theta, phi))
    p, q, r = 0.1, 0.05, 0.2
    vel = np.array([-10.0, 12.0, -1.0])  # climbing: gamma = 3.7 deg
    sp = decode(flavour.setpoint(4242, np.array([p, q, r]), 0.63, q_now, vel))
    assert sp.get_type() == "SET_ATTITUDE_TARGET" and sp.time_boot_ms == 4242
    assert sp.type_mask == mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, \
        "roll and pitch from q, the throttle from thrust (ArduPlane's partial-attitude mask)"
    assert math.isclose(sp.thrust, 0.63, rel_tol=1e-6)
    roll, pitch, rudder_cd = arduplane_takes(sp)
    phi_dot = p + (q * math.sin(phi) + r * math.cos(phi)) * math.tan(theta)
    gamma_dot = q * math.cos(phi) - r * math.sin(phi)  # the commanded Euler pitch rate
    gamma = math.asin(1.0 / np.linalg.norm(vel))
    assert math.isclose(roll, phi + phi_dot * ARDUPLANE_TCONST_S, abs_tol=1e-6)
    # not in GUIDED: the level-flight pitch is what the plane flies on its own, theta - gamma
    assert math.isclose(pitch, gamma + gamma_dot * ARDUPLANE_TCONST_S + (theta - gamma), abs_tol=1e-6)
    assert rudder_cd == 0, "the yaw is ArduPlane's rudder: neutral, not the heading"


def test_the_rudder_arduplane_reads_from_the_target_is_neutral_on_every_heading_and_bank():
    """Flown with the heading as the target's yaw, SITL's plane had full rudder (+-4500 cd,
    by the heading's sign) and turned left banked right; the roll and pitch targets must not
    depend on the heading either (each from a fresh flavour: not in GUIDED, the level-flight
    pitch is what it flies)."""
    seen = set()
    for k, psi_deg in enumerate(range(-180, 180, 15)):
        for phi_deg in (-40.0, 0.0, 35.0):
            phi, theta = math.radians(phi_deg), math.radians(3.0)
            chi = math.radians(psi_deg)
            vel = np.array([16.0 * math.cos(chi), 16.0 * math.sin(chi), 0.0])
            sp = decode(ArduPlaneGuided(load(), 1).setpoint(
                1000 + 40 * k, np.array([0.05, 0.02, 0.1]), 0.4,
                quat_from_R(Rz_Ry_Rx(chi, theta, phi)), vel))
            roll, pitch, rudder_cd = arduplane_takes(sp)
            assert rudder_cd == 0
            seen.add((phi_deg, round(roll, 9), round(pitch, 9)))
    assert len(seen) == 3, "one roll and pitch target per bank, whatever the heading"


def test_the_pitch_target_does_not_follow_the_pitch_arduplane_holds_off_it():
    """The first SITL flight's climb: ArduPlane flew 5 deg above the pitch target in a turn;
    a target from the pitch now followed it up. From the flight path it stays put."""
    flavour = guided(ArduPlaneGuided(load(), 1))
    bank = math.radians(30.0)
    targets = []
    for k in range(100):  # 4 s at 25 Hz, the plane levelled, pitched 5 deg above each target
        pitch = (targets[-1] if targets else 0.0) + math.radians(5.0)
        sp = decode(flavour.setpoint(1000 + 40 * k, np.zeros(3), 0.5,
                                     quat_from_R(Rz_Ry_Rx(0.0, pitch, bank)), LEVEL_16))
        targets.append(float(euler_rpy_from_R(R_from_quat(np.array(sp.q, dtype=float)))[1]))
    assert abs(targets[-1] - targets[0]) < 1e-9, "level flight, no climb asked: the same target"


def test_in_guided_the_altitude_holds_on_a_plane_that_flies_off_its_pitch_target():
    """Closed loop through the bytes: ArduPlane holds its pitch BIAS above the target (its
    angle loop's offset in a 30 deg turn), the airframe flies its flight path ALPHA below its
    pitch with a lag T_P; the climb command is the laws' in the linear zone of Eq. (40)
    (a = -k_a dh - xi dh/dt, the one-plane scenario's k_a and xi). The learned level-flight
    pitch takes BIAS up: the altitude comes back to the one commanded."""
    BIAS, ALPHA, T_P, V, DT = math.radians(5.0), math.radians(1.0), 1.0, 16.0, 0.04
    K_A, XI = 0.25, 1.0
    flavour = ArduPlaneGuided(load(), 1)
    bank, h, gamma, pitch = math.radians(30.0), 0.0, 0.0, ALPHA  # level on its own
    decode(flavour.setpoint(960, np.zeros(3), 0.5, quat_from_R(Rz_Ry_Rx(0.0, pitch, bank)), LEVEL_16))
    guided(flavour)
    heights = []
    for k in range(int(180.0 / DT)):  # 3 minutes
        vel = np.array([V * math.cos(gamma), 0.0, -V * math.sin(gamma)])
        a_up = -K_A * h - XI * V * math.sin(gamma)
        gamma_dot = a_up / V  # q_v, flown as the Euler pitch rate
        rates = euler_rates_to_body(bank, pitch, np.array([0.0, gamma_dot, 0.0]))
        sp = decode(flavour.setpoint(1000 + 40 * k, rates, 0.5,
                                     quat_from_R(Rz_Ry_Rx(0.0, pitch, bank)), vel))
        pitch = float(euler_rpy_from_R(R_from_quat(np.array(sp.q, dtype=float)))[1]) + BIAS
        gamma += (pitch - ALPHA - gamma) * DT / T_P
        h += V * math.sin(gamma) * DT
        heights.append(h)
    heights = np.array(heights)
    assert heights.max() < 5.0, "within +-5 m all along (the acceptance's band)"
    assert np.abs(heights[-1500:]).max() < 0.5, "and back on the commanded altitude"
    c0, c2 = flavour.level_pitch_coef
    assert math.isclose(c0 + c2 * math.sin(bank) ** 2 / SIN2_BANK_MAX, ALPHA - BIAS, abs_tol=math.radians(0.1))


def test_an_arduplane_is_asked_for_its_own_parameters_switched_to_guided_and_fed_attitude_targets(
        tmp_path):
    b = Bench(scenario=realtime_scenario(tmp_path), encoder="coordinated")  # ArduPlane: real time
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


def test_arduplane_takes_off_in_mode_takeoff_to_tkoff_alt_above_home():
    """A fixed-wing ArduPlane refuses MAV_CMD_NAV_TAKEOFF; its take-off is mode TAKEOFF (13)
    to TKOFF_ALT metres above home."""
    flavour = ArduPlaneGuided(load(), 1)
    assert flavour.takeoff_messages(588.0, None) == [], "nothing before the home is heard"
    param, mode = (decode(m) for m in flavour.takeoff_messages(588.0, 489.5))
    assert param.get_type() == "PARAM_SET" and param.param_id == "TKOFF_ALT"
    assert math.isclose(param.param_value, 98.5, abs_tol=1e-4)
    assert (mode.command, mode.param1, mode.param2) == (
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPLANE_TAKEOFF)


def test_the_level_flight_pitch_is_learnt_as_a_function_of_the_bank():
    """The SITL plane needs about -1 deg of pitch target wings level and 17 deg x sin^2 phi
    more in a turn (fitted on its first flight); the search and the circle alternate banks.
    Flown through the bytes with the bank switching between 0 and 35 deg every 10 s, the
    learner finds both terms, and the altitude settles onto the commanded one."""
    C0, C2, ALPHA, T_P, V, DT = math.radians(-1.0), math.radians(17.0), math.radians(1.0), 1.0, 16.0, 0.04
    K_A, XI = 0.25, 1.0  # the one-plane scenario's Eq. (40) gains, as above
    flavour = ArduPlaneGuided(load(), 1)
    h, gamma, pitch = 0.0, 0.0, ALPHA
    decode(flavour.setpoint(960, np.zeros(3), 0.5, quat_from_R(Rz_Ry_Rx(0.0, pitch, 0.0)), LEVEL_16))
    guided(flavour)
    heights = []
    for k in range(int(240.0 / DT)):
        bank = math.radians(35.0) if int(k * DT / 10.0) % 2 else 0.0
        vel = np.array([V * math.cos(gamma), 0.0, -V * math.sin(gamma)])
        gamma_dot = (-K_A * h - XI * V * math.sin(gamma)) / V
        rates = euler_rates_to_body(bank, pitch, np.array([0.0, gamma_dot, 0.0]))
        sp = decode(flavour.setpoint(1000 + 40 * k, rates, 0.5,
                                     quat_from_R(Rz_Ry_Rx(0.0, pitch, bank)), vel))
        pitch = float(euler_rpy_from_R(R_from_quat(np.array(sp.q, dtype=float)))[1])
        level = C0 + C2 * math.sin(bank) ** 2  # the target that flies level at this bank
        gamma += (pitch - level - gamma) * DT / T_P
        h += V * math.sin(gamma) * DT
        heights.append(h)
    heights = np.array(heights)
    assert np.abs(heights).max() < 5.0, "within +-5 m all along (the acceptance's band)"
    assert np.abs(heights[int(120.0 / DT):]).max() < 1.0, "after two minutes within a metre"
    c0, c2 = flavour.level_pitch_coef
    assert abs(c0 - C0) < math.radians(0.5) and abs(c2 / SIN2_BANK_MAX - C2) < math.radians(1.0)
