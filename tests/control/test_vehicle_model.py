"""The SITL's follower model, Eq. (27)-(33), with the allocation (Eq. 34) and speed loop in front."""

import time
from dataclasses import replace

import numpy as np
import pytest

from cloudtrack.scenario import VehicleConfig
from companion.control.allocation import body_rate_commands
from companion.control.frames import flight_path_angle, heading, rot_y, rot_z
from companion.control.speed_loop import (
    SpeedLoopParams, SpeedLoopState, speed_loop_step, throttle_feedforward, vdot_range,
)
from cloudtrack.mavio.units import R_from_quat, R_from_quat_one, quat_from_R
from sitl.vehicle_model import (
    PaperVehicle, VehicleCommand, VehicleState, initial_state, integrate_attitude,
    step,
)

CFG = VehicleConfig()
LOOP = SpeedLoopParams.from_config(CFG)


def _level(n, speed=16.0, heading_rad=0.0):
    return initial_state(np.zeros((n, 3)), np.full(n, heading_rad), np.full(n, speed))


def test_allocation_then_model_reproduces_the_commanded_ned_acceleration():
    # Given random flight states and accelerations the limits can deliver
    rng = np.random.default_rng(5)
    n, dt = 500, 1e-3
    gamma = rng.uniform(-0.3, 0.3, n)
    state = initial_state(rng.uniform(-100, 100, (n, 3)), rng.uniform(-np.pi, np.pi, n),
                          rng.uniform(12, 22, n), gamma)
    # roll the velocity frames a little first so that R_v^n is general
    state = step(state, VehicleCommand(rng.normal(0, 0.5, (n, 3)), np.full(n, 0.5)), CFG, 0.5)
    a = rng.normal(size=(n, 3)) * 1.5
    # When Eq. (34) turns them into rates and Vdot, and the feed-forward into throttle
    # (the flight path's limit far off: the model reproduces what Eq. 34 asks, not the envelope)
    cmd = body_rate_commands(state.R_vn, state.speed_mps, a, replace(CFG, flight_path_max_deg=89.0),
                             dt, 1.0 / LOOP.kp_per_s)
    thr = throttle_feedforward(LOOP, cmd.vdot_mps2, state.speed_mps, flight_path_angle(state.R_vn))
    # (and no brake beyond the drag's: beyond it the allocation does not fly the brake as a turn)
    a_x = np.einsum("nji,nj->ni", state.R_vn, a)[:, 0]
    ok = ((np.linalg.norm(cmd.rates_rps, axis=-1) < CFG.omega_max_rps) & (thr > 0) & (thr < 1)
          & (a_x >= -CFG.drag_coeff_per_m * state.speed_mps**2))
    assert ok.sum() > 300
    nxt = step(state, VehicleCommand(cmd.rates_rps, thr), CFG, dt)
    # Then the vehicle's velocity changes at the commanded NED acceleration (Eq. 31-32)
    a_fd = (nxt.vel_ned_mps - state.vel_ned_mps) / dt
    err = np.linalg.norm(a_fd - a, axis=-1)[ok]
    assert err.max() < 0.01 * np.linalg.norm(a, axis=-1)[ok].max()


def test_attitude_stays_in_so3_over_1e5_steps():
    rng = np.random.default_rng(6)
    n = 32
    R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    omega = rng.normal(0, 0.4, (n, 3))
    for _ in range(100_000):
        R = integrate_attitude(R, omega, 0.02)
    err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max()
    assert err < 1e-12
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_exponential_map_is_exact_for_constant_rates():
    # a constant yaw rate r for T seconds turns the heading by exactly r T, in one step or many
    R0 = rot_z(np.array([0.3]))
    one = integrate_attitude(R0, np.array([[0.0, 0.0, 0.5]]), 2.0)
    np.testing.assert_allclose(one, rot_z(np.array([1.3])), atol=1e-14)


def test_yaw_rate_command_turns_at_V_r():
    # Given level flight at 16 m/s with the throttle that balances drag
    V, r = 16.0, 0.2
    period = 2 * np.pi / r
    n_steps = 1600
    dt = period / n_steps
    state = _level(1, V)
    thr = throttle_feedforward(LOOP, 0.0, V, 0.0)
    cmd = VehicleCommand(np.array([[0.0, 0.0, r]]), np.array([thr]))
    # When it holds a yaw rate r for one full turn
    pts = []
    for _ in range(n_steps):
        state = step(state, cmd, CFG, dt)
        pts.append(state.pos_ned_m[0].copy())
    pts = np.array(pts)
    # Then it flies a circle of radius V / r (centre V / r to its right) and closes it
    centre = np.array([0.0, V / r, 0.0])
    np.testing.assert_allclose(np.linalg.norm(pts - centre, axis=-1), V / r, rtol=1e-4)
    np.testing.assert_allclose(pts[-1], 0.0, atol=0.05)
    assert heading(state.R_vn)[0] == pytest.approx(0.0, abs=1e-9)
    assert state.speed_mps[0] == pytest.approx(V, abs=1e-9)


def test_rates_beyond_omega_max_are_clipped():
    state = _level(1)
    cmd = VehicleCommand(np.array([[0.0, 0.0, 3.0]]), np.array([0.5]))
    nxt = step(state, cmd, CFG, 0.1)
    assert heading(nxt.R_vn)[0] == pytest.approx(CFG.omega_max_rps * 0.1)


@pytest.mark.parametrize("throttle", [1.0, 0.5, 0.2])
def test_speed_settles_where_thrust_balances_drag(throttle):
    state = _level(1, 12.0)
    cmd = VehicleCommand(np.zeros((1, 3)), np.array([throttle]))
    for _ in range(3000):
        state = step(state, cmd, CFG, 0.05)
    v_eq = np.sqrt(CFG.thrust_accel_mps2 * throttle / CFG.drag_coeff_per_m)
    assert state.speed_mps[0] == pytest.approx(v_eq, rel=1e-6)
    if throttle == 1.0:
        assert v_eq == pytest.approx(CFG.v_max_mps)


def test_pitch_rate_climbs_and_gravity_slows():
    state = _level(1, 16.0)
    thr = throttle_feedforward(LOOP, 0.0, 16.0, 0.0)
    cmd = VehicleCommand(np.array([[0.0, 0.1, 0.0]]), np.array([thr]))
    for _ in range(100):
        state = step(state, cmd, CFG, 0.01)  # 1 s at q = 0.1 rad/s
    assert flight_path_angle(state.R_vn)[0] == pytest.approx(0.1, abs=1e-9)
    assert state.pos_ned_m[0, 2] < 0  # up is -z
    assert state.speed_mps[0] < 16.0  # climbing at level-flight throttle loses speed


def test_closed_throttle_cannot_stall_below_the_floor():
    state = initial_state(np.zeros((1, 3)), np.zeros(1), np.array([12.0]), 0.5)
    cmd = VehicleCommand(np.zeros((1, 3)), np.zeros(1))
    for _ in range(500):
        state = step(state, cmd, CFG, 0.05)
    assert state.speed_mps[0] == pytest.approx(0.5 * CFG.v_min_mps)
    assert np.isfinite(state.pos_ned_m).all()


def test_quaternions_round_trip_in_mavlink_order():
    rng = np.random.default_rng(7)
    q = rng.normal(size=(1000, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q[:4] = [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1e-9, 0.6, 0.8, 0]]  # half turns
    R = R_from_quat(q)
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(R_from_quat(quat_from_R(R)), R, atol=1e-12)
    q_back = quat_from_R(R)
    np.testing.assert_allclose(np.abs(np.sum(q_back * q, -1)), 1.0, atol=1e-12)
    # yaw by 90 deg: w = cos 45, z = sin 45
    np.testing.assert_allclose(_level(1, heading_rad=np.pi / 2).q_wxyz[0], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)


def test_one_quaternions_plain_float_rotation_equals_the_vectorised_one():
    rng = np.random.default_rng(11)
    q = rng.normal(size=(1000, 4)) * rng.uniform(0.5, 2.0, size=(1000, 1))  # not normalised
    q[:3] = [[0, 1, 0, 0], [1e-9, 0.6, 0.8, 0], [1, 0, 0, 0]]
    R = R_from_quat(q)
    for qi, Ri in zip(q, R):
        np.testing.assert_allclose(R_from_quat_one(*qi.tolist()), Ri, rtol=0.0, atol=1e-12)


def test_state_reports_eq30_velocity_and_euler_angles():
    s = initial_state(np.zeros((2, 3)), np.array([0.5, -2.0]), np.array([15.0, 20.0]), np.array([0.1, -0.2]))
    np.testing.assert_allclose(s.vel_ned_mps[0], 15 * np.array([np.cos(0.5) * np.cos(0.1), np.sin(0.5) * np.cos(0.1), -np.sin(0.1)]))
    np.testing.assert_allclose(s.euler_rpy, [[0.0, 0.1, 0.5], [0.0, -0.2, -2.0]], atol=1e-12)
    np.testing.assert_allclose(s.R_vn, rot_z(np.array([0.5, -2.0])) @ rot_y(np.array([0.1, -0.2])))


def test_paper_vehicle_is_the_bound_step():
    s = _level(2)
    cmd = VehicleCommand(np.array([[0, 0.1, 0.2], [0.3, 0, 0]]), np.array([0.4, 0.9]))
    a, b = PaperVehicle(CFG).step(s, cmd, 0.1), step(s, cmd, CFG, 0.1)
    np.testing.assert_array_equal(a.pos_ned_m, b.pos_ned_m)
    np.testing.assert_array_equal(a.R_vn, b.R_vn)


def test_speed_loop_tracks_vdot_despite_a_wrong_drag_parameter():
    # Given a vehicle whose drag is 30 % higher than the speed loop believes
    true = replace(CFG, drag_coeff_per_m=1.3 * CFG.drag_coeff_per_m)
    dt = 0.02
    state = _level(1, 14.0)
    loop = SpeedLoopState.initial(state.speed_mps)
    # When it is commanded +0.5 m/s^2 for 8 s, then holds
    for k in range(1500):
        vdot = 0.5 if k * dt < 8.0 else 0.0
        loop, thr = speed_loop_step(loop, LOOP, np.array([vdot]), state.speed_mps,
                                    flight_path_angle(state.R_vn), dt)
        assert 0.0 <= thr[0] <= 1.0
        state = step(state, VehicleCommand(np.zeros((1, 3)), thr), true, dt)
    # Then it ends at 14 + 4 = 18 m/s; feed-forward alone would settle well short of it
    assert state.speed_mps[0] == pytest.approx(18.0, abs=0.05)
    thr_ff = throttle_feedforward(LOOP, 0.0, 18.0, 0.0)
    v_ff_only = np.sqrt(true.thrust_accel_mps2 * thr_ff / true.drag_coeff_per_m)
    assert v_ff_only < 17.0


def test_speed_loop_reference_does_not_wind_up_beyond_full_throttle():
    lo, hi = vdot_range(LOOP, np.array([24.0]), np.array([0.0]))
    assert hi[0] == pytest.approx(8.0 - 0.0128 * 24**2)
    assert lo[0] == pytest.approx(-0.0128 * 24**2)
    loop = SpeedLoopState.initial(np.array([24.0]))
    loop, thr = speed_loop_step(loop, LOOP, np.array([5.0]), np.array([24.0]), np.array([0.0]), 0.1)
    assert thr[0] == 1.0
    assert loop.v_ref_mps[0] == pytest.approx(24.0 + hi[0] * 0.1)


def test_speed_loop_resets_a_reference_far_from_the_measurement():
    loop = SpeedLoopState(np.array([30.0]))
    loop, thr = speed_loop_step(loop, LOOP, np.array([0.0]), np.array([16.0]), np.array([0.0]), 0.02)
    assert loop.v_ref_mps[0] == pytest.approx(16.0)
    assert thr[0] == pytest.approx(throttle_feedforward(LOOP, 0.0, 16.0, 0.0))


def test_a_non_finite_command_or_measurement_never_enters_the_speed_loops_state():
    start = SpeedLoopState(np.array([16.0, 16.0, 16.0]), np.array([0.1, 0.1, 0.1]))
    vdot = np.array([np.nan, 0.5, 0.0])
    speed = np.array([16.0, 16.0, np.inf])
    with np.errstate(invalid="ignore"):  # inf - inf: the NaN the state must not keep
        loop, _ = speed_loop_step(start, LOOP, vdot, speed, np.zeros(3), 0.02)
    assert np.isfinite(loop.v_ref_mps).all() and np.isfinite(loop.bias_mps2).all()
    np.testing.assert_array_equal(loop.v_ref_mps[[0, 2]], 16.0)  # kept
    np.testing.assert_array_equal(loop.bias_mps2[[0, 2]], 0.1)
    assert loop.v_ref_mps[1] == pytest.approx(16.0 + 0.5 * 0.02), "the good vehicle integrates"
    loop, thr = speed_loop_step(loop, LOOP, np.zeros(3), np.full(3, 16.0), np.zeros(3), 0.02)
    assert np.isfinite(thr).all(), "the next good input gives a finite throttle again"
