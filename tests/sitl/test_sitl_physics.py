"""The SITL's vehicles as physics: the autopilot's level loiter, offboard rates obeyed through
Eq. (29)-(31) with the omega_max limit, throttle through the longitudinal model (not Vdot), the
drifting cloud and the noisy sensor. Driven in memory on explicit sim time (no sockets)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SCENARIO as SCENARIO_FILE
from pymavlink.dialects.v20 import common as ml

from cloudtrack.scenario import load_scenario
from sitl.cloud import ParticleCloud
from sitl.config import SitlOptions, plan_ports
from sitl.fleet import Fleet
from sitl.hold import HoldTarget, loiter_command
from sitl.routing import Link
from sitl.sensor import DensitySensor
from cloudtrack.scenario import VehicleConfig
from sitl.vehicle_model import initial_state, step

SCENARIO = load_scenario(SCENARIO_FILE)
PARAMS = VehicleConfig(v_min_mps=10.0, v_max_mps=25.0, omega_max_rps=0.7, thrust_accel_mps2=8.0,
                       drag_coeff_per_m=0.0128)


def _fleet(ids=(1,)) -> Fleet:
    opts = SitlOptions(SCENARIO, ids, plan_ports(ids), clock="lockstep", duration_s=600.0)
    fleet = Fleet.from_options(opts)
    fleet.start()
    return fleet


class _Companion:
    """Vehicle k's companion, in memory from ADDRESS; its HEARTBEAT binds it at link-up."""

    ADDRESS = ("127.0.0.1", 14540)

    def __init__(self, fleet: Fleet, k: int):
        self.fleet, self.k = fleet, k
        self.mav = ml.MAVLink(None, srcSystem=k, srcComponent=191)
        self.send(self.mav.heartbeat_encode(ml.MAV_TYPE_ONBOARD_CONTROLLER,
                                            ml.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def send(self, msg) -> list:
        """Deliver one message, return the messages the vehicle sent back."""
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        parser = ml.MAVLink(None)
        out = []
        for _, _, data in self.fleet.receive(self.k, Link.COMPANION, frame, self.ADDRESS):
            out += parser.parse_buffer(data) or []
        return out

    def setpoint(self, p: float, q: float, r: float, throttle: float, mask: int = 128) -> None:
        self.send(self.mav.set_attitude_target_encode(
            self.fleet.t_us // 1000, self.k, 1, mask, [1, 0, 0, 0], p, q, r, throttle))

    def fly_offboard(self, p: float, q: float, r: float, throttle: float) -> None:
        self.setpoint(p, q, r, throttle)
        self.send(self.mav.command_long_encode(self.k, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                               1, 0, 0, 0, 0, 0, 0))
        [ack] = [m for m in self.send(self.mav.command_long_encode(
            self.k, 1, ml.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)) if m.get_type() == "COMMAND_ACK"]
        assert ack.result == ml.MAV_RESULT_ACCEPTED

    def hold_for(self, seconds: float, p: float, q: float, r: float, throttle: float) -> None:
        """Keep streaming the setpoint at 50 Hz for `seconds` of sim time."""
        for i in range(int(round(seconds * 100))):
            if i % 2 == 0:
                self.setpoint(p, q, r, throttle)
            self.fleet.step()


def test_the_hold_settles_a_disturbed_plane_into_a_level_loiter_at_its_altitude_and_trim():
    state = initial_state(np.array([[0.0, 0.0, -90.0]]), 0.4, 20.0, gamma_rad=math.radians(5))
    target = HoldTarget(np.array([-100.0]), np.array([16.0]), np.array([100.0]))
    track = []
    for i in range(6000):  # 60 s at 100 Hz
        cmd = loiter_command(state, target, np.array([8.0]), np.array([0.0128]))
        state = step(state, cmd, PARAMS, 0.01)
        if i >= 3000:
            track.append(state.pos_ned_m[0, :2].copy())
    assert state.pos_ned_m[0, 2] == pytest.approx(-100.0, abs=0.05)
    assert state.speed_mps[0] == pytest.approx(16.0, abs=0.01)
    assert cmd.rates_rps[0, 2] == pytest.approx(16.0 / 100.0, rel=1e-3)  # r = V / R, level
    assert abs(state.euler_rpy[0, 0]) < 1e-3 and abs(state.euler_rpy[0, 1]) < 1e-3
    xy = np.array(track)  # a least-squares circle through the last 30 s of track
    (a, b, c), *_ = np.linalg.lstsq(np.c_[xy, np.ones(len(xy))], (xy**2).sum(axis=1), rcond=None)
    centre = np.array([a, b]) / 2
    assert np.linalg.norm(xy - centre, axis=1) == pytest.approx(100.0, abs=0.05)


def test_offboard_body_rates_turn_the_velocity_frame_as_eq_29_says():
    fleet = _fleet()
    c = _Companion(fleet, 1)
    chi0 = fleet.state.euler_rpy[0, 2]
    c.fly_offboard(0.0, 0.0, 0.2, 0.5)
    c.hold_for(5.0, 0.0, 0.0, 0.2, 0.5)
    roll, pitch, yaw = fleet.state.euler_rpy[0]
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert math.remainder(yaw - chi0 - 0.2 * 5.0, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
    assert fleet.state.pos_ned_m[0, 2] == pytest.approx(-100.0, abs=1e-6)  # r alone stays level


def test_rates_beyond_omega_max_are_scaled_back_along_their_axis_and_echoed_as_obeyed():
    fleet = _fleet()
    c = _Companion(fleet, 1)
    c.fly_offboard(0.0, 0.6, 0.6, 0.5)
    c.hold_for(0.1, 0.0, 0.6, 0.6, 0.5)
    att = [m for m in c.send(c.mav.command_long_encode(
        1, 1, ml.MAV_CMD_REQUEST_MESSAGE, 0, ml.MAVLINK_MSG_ID_ATTITUDE_TARGET, 0, 0, 0, 0, 0, 0))
        if m.get_type() == "ATTITUDE_TARGET"][0]
    s = 0.7 / math.hypot(0.6, 0.6)
    assert (att.body_roll_rate, att.body_pitch_rate, att.body_yaw_rate) == pytest.approx(
        (0.0, 0.6 * s, 0.6 * s), rel=1e-6)
    assert att.type_mask == ml.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


def test_throttle_sets_the_speed_through_thrust_and_drag_not_vdot():
    fleet = _fleet()
    c = _Companion(fleet, 1)
    c.fly_offboard(0.0, 0.0, 0.0, 0.5)
    v0 = fleet.state.speed_mps[0]
    # Vdot = T u - k V^2, level: V(t) = V_inf tanh(sqrt(T u k) t + atanh(V0 / V_inf))
    a, k = 8.0 * 0.5, 0.0128
    v_inf = math.sqrt(a / k)

    def exact(t: float) -> float:
        return v_inf * math.tanh(math.sqrt(a * k) * t + math.atanh(v0 / v_inf))

    c.hold_for(2.0, 0.0, 0.0, 0.0, 0.5)
    assert fleet.state.speed_mps[0] == pytest.approx(exact(2.0), rel=1e-5)
    c.hold_for(30.0, 0.0, 0.0, 0.0, 0.5)
    assert fleet.state.speed_mps[0] == pytest.approx(exact(32.0), rel=1e-5)
    assert fleet.state.speed_mps[0] == pytest.approx(v_inf, abs=0.01)  # 17.68 m/s, not 16


def test_a_setpoint_with_a_mask_it_cannot_honour_is_refused_and_counted_not_half_obeyed():
    fleet = _fleet()
    c = _Companion(fleet, 1)
    c.fly_offboard(0.0, 0.0, 0.1, 0.5)
    ep = fleet.by_system_id[1]
    c.setpoint(0.0, 0.0, 0.5, 0.9, mask=0)  # attitude not ignored: cannot honour
    c.setpoint(0.0, 0.0, 0.5, 0.9, mask=128 | 64)  # throttle ignored
    c.setpoint(0.0, float("nan"), 0.5, 0.9)
    assert ep.setpoints_refused == 3
    assert ep.command().rates_rps == pytest.approx((0.0, 0.0, 0.1)) and ep.command().throttle == 0.5
    for _ in range(60):  # and a refused setpoint does not keep OFFBOARD alive
        fleet.step()
        c.setpoint(0.0, 0.0, 0.5, 0.9, mask=0)
    assert ep.modes.failsafe and ep.command() is None


def test_a_param_set_on_one_vehicle_changes_only_that_vehicle():
    fleet = _fleet((1, 2))
    c1, c2 = _Companion(fleet, 1), _Companion(fleet, 2)
    c2.send(c2.mav.param_set_encode(2, 1, b"CT_OMEGA_MAX", 0.3, ml.MAV_PARAM_TYPE_REAL32))
    for c in (c1, c2):
        c.fly_offboard(0.0, 0.0, 0.5, 0.5)
    yaw0 = fleet.state.euler_rpy[:, 2].copy()
    for _ in range(100):
        c1.setpoint(0.0, 0.0, 0.5, 0.5)
        c2.setpoint(0.0, 0.0, 0.5, 0.5)
        fleet.step()
    turned = np.remainder(fleet.state.euler_rpy[:, 2] - yaw0, 2 * math.pi)
    assert turned == pytest.approx([0.5, 0.3], rel=1e-6)


def test_the_cloud_is_eq_23_drifting_with_the_wind():
    wind = np.array([1.0, 0.5, 0.0])
    p_m = np.array([0.0, -200.0, -100.0])
    cloud = ParticleCloud(maxima_ned0_m=p_m[None, :], amplitude=np.array([100.0]),
                          sigma_m=np.array([120.0]), wind_ned_mps=wind)
    at = cloud.density(np.array([p_m, p_m + 100.0 * wind, p_m + 100.0 * wind + [0, 120, 0]]), 100.0)
    assert at[1] == pytest.approx(50.0)  # A / 2 where the patch has drifted to
    assert at[0] == pytest.approx(50.0 * math.exp(-(np.linalg.norm(100.0 * wind) / 120.0) ** 2))
    assert at[2] == pytest.approx(50.0 * math.exp(-1.0))  # one sigma away
    paper = ParticleCloud.from_scenario(SCENARIO)  # the maxima add up
    both = paper.density(np.array([m.position_ned_m for m in SCENARIO.field.maxima]), 0.0)
    assert both == pytest.approx([50.0] * 3, abs=0.02) and np.all(both > 50.0)


def test_the_sensor_adds_seeded_gaussian_noise_of_the_configured_size():
    readings = np.array([DensitySensor(1, 2).read(10.0, 0.5)] +
                        [DensitySensor(1, 2).read(10.0, 0.5)])
    assert readings[0] == readings[1]  # same seed and vehicle, same first reading
    s = DensitySensor(1, 3)
    many = np.array([s.read(10.0, 0.5) for _ in range(20_000)])
    assert many.mean() == pytest.approx(10.0, abs=0.02)
    assert many.std() == pytest.approx(0.5, rel=0.03)
    assert DensitySensor(1, 3).read(10.0, 0.5) != DensitySensor(1, 4).read(10.0, 0.5)


def test_in_the_wind_the_vehicle_flies_its_airspeed_through_the_air_and_drifts_with_it():
    """Ground velocity = airspeed vector + wind; LOCAL_POSITION_NED carries the ground velocity,
    VFR_HUD the airspeed and the ground speed, and the position integrates the ground velocity."""
    fleet = _fleet()
    wind = np.asarray(SCENARIO.wind.velocity_ned_mps, dtype=float)
    assert np.linalg.norm(wind) > 1.0  # the SITL's scenario has a wind
    c = _Companion(fleet, 1)
    drag, thrust = 0.0128, 8.0
    level = drag * 16.0 ** 2 / thrust  # the throttle that holds 16 m/s level
    c.fly_offboard(0.0, 0.0, 0.0, level)
    c.hold_for(1.0, 0.0, 0.0, 0.0, level)
    p0, x_v = fleet.state.pos_ned_m[0].copy(), fleet.state.R_vn[0, :, 0].copy()
    V = float(fleet.state.speed_mps[0])
    assert V == pytest.approx(16.0, abs=0.01)
    c.hold_for(10.0, 0.0, 0.0, 0.0, level)
    np.testing.assert_allclose(fleet.state.pos_ned_m[0] - p0, (V * x_v + wind) * 10.0, atol=0.05)
    parser, seen = ml.MAVLink(None), {}
    for i in range(50):
        if i % 2 == 0:
            c.setpoint(0.0, 0.0, 0.0, level)
        for _, link, data in fleet.step():
            if link is Link.COMPANION:
                for m in parser.parse_buffer(data) or []:
                    seen[m.get_type()] = m
    lp, hud = seen["LOCAL_POSITION_NED"], seen["VFR_HUD"]
    ground = V * x_v + wind
    np.testing.assert_allclose([lp.vx, lp.vy, lp.vz], ground, atol=0.01)
    assert hud.airspeed == pytest.approx(V, abs=0.01)
    assert hud.groundspeed == pytest.approx(math.hypot(ground[0], ground[1]), abs=0.01)
