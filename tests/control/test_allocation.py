"""Control allocation, Eq. (32)-(34), with the limits of Section 4."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cloudtrack.scenario import VehicleConfig
from companion.control.allocation import (
    B, B_inv, body_rate_command_one, body_rate_commands, commanded_acceleration,
    commanded_acceleration_one, speed_floor_tau_s,
)
from companion.control.frames import rot_y, rot_z

LIMITS = VehicleConfig()
LIMITS_89 = VehicleConfig(flight_path_max_deg=89.0)  # Eq. (34)'s own limits, the path's far off
DT = 0.02
TAU = 1.0  # the speed loop's 1 / k_p (SpeedLoopParams)


def _random_frames(rng, n, pitch_rad=0.5):
    R = rot_z(rng.uniform(-np.pi, np.pi, n)) @ rot_y(rng.uniform(-pitch_rad, pitch_rad, n))
    roll = rng.uniform(-1, 1, n)  # the velocity frame may be rolled about its x axis
    c, s = np.cos(roll), np.sin(roll)
    Rx = np.zeros((n, 3, 3))
    Rx[:, 0, 0], Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = 1, c, -s, s, c
    return R @ Rx


@given(st.lists(st.floats(0.5, 40.0), min_size=1, max_size=20))
def test_eq33_B_inv_inverts_B(V):
    V = np.array(V)
    I = np.broadcast_to(np.eye(3), (len(V), 3, 3))
    np.testing.assert_allclose(B_inv(V) @ B(V), I, atol=1e-12)
    np.testing.assert_allclose(B(V) @ B_inv(V), I, atol=1e-12)


def test_B_is_singular_at_zero_speed():
    with pytest.raises(ValueError, match="V > 0"):
        B_inv(np.array([16.0, 0.0]))


def test_eq34_reproduces_the_acceleration_within_limits():
    rng = np.random.default_rng(4)
    n = 200
    R = _random_frames(rng, n, pitch_rad=0.1)  # far from the pitch limit (its bound >= 0.92 omega)
    V = rng.uniform(12, 23, n)
    a = rng.normal(size=(n, 3)) * 2.0  # |a| ~ 3.5 m/s^2: |omega| < 0.7 at V >= 12 mostly
    cmd = body_rate_commands(R, V, a, LIMITS_89, DT, TAU)
    # within the limits: the rate limit, and no brake beyond the airframe's own (drag)
    a_x = np.einsum("nji,nj->ni", R, a)[:, 0]
    ok = ((np.linalg.norm(cmd.rates_rps, axis=-1) < LIMITS.omega_max_rps - 1e-9)
          & (a_x >= -LIMITS.drag_coeff_per_m * V**2))
    assert ok.mean() > 0.6
    u = np.stack([cmd.vdot_mps2, cmd.rates_rps[:, 1], cmd.rates_rps[:, 2]], -1)
    a_back = np.einsum("nij,njk,nk->ni", R, B(V), u)  # Eq. (32)
    np.testing.assert_allclose(a_back[ok], a[ok], atol=1e-12)
    np.testing.assert_array_equal(cmd.rates_rps[:, 0], 0.0)


def test_lateral_and_vertical_acceleration_map_to_yaw_and_pitch_rate():
    R = rot_z(np.array([0.0, 0.0]))
    V = np.array([16.0, 16.0])
    a = np.array([[0.0, 3.2, 0.0], [0.0, 0.0, -3.2]])  # turn right (east); climb (up = -z)
    cmd = body_rate_commands(R, V, a, LIMITS, DT, TAU)
    np.testing.assert_allclose(cmd.rates_rps, [[0.0, 0.0, 0.2], [0.0, 0.2, 0.0]])
    np.testing.assert_allclose(cmd.vdot_mps2, 0.0)


def test_rates_are_scaled_to_omega_max_keeping_their_axis():
    R = rot_z(np.zeros(1))
    a = np.array([[0.0, 30.0, -40.0]])  # asks |omega| = 50 / 10 = 5 rad/s
    cmd = body_rate_commands(R, np.array([10.0]), a, LIMITS, DT, TAU)
    assert np.linalg.norm(cmd.rates_rps) == pytest.approx(LIMITS.omega_max_rps)
    np.testing.assert_allclose(cmd.rates_rps[0, 1:] / np.linalg.norm(cmd.rates_rps), [0.8, 0.6])


def test_vdot_keeps_the_speed_within_v_min_v_max():
    R = rot_z(np.zeros(3))
    V = np.array([LIMITS.v_max_mps, LIMITS.v_min_mps + 0.01, 16.0])
    a = np.array([[5.0, 0, 0], [-5.0, 0, 0], [-5.0, 0, 0]])
    cmd = body_rate_commands(R, V, a, LIMITS, DT, TAU)
    np.testing.assert_allclose(cmd.vdot_mps2, [0.0, -0.5, -5.0])


def test_with_a_speed_lag_v_comes_to_v_min_at_e_times_the_lag_never_in_one_period():
    # Given an airframe whose airspeed answers the throttle 0.5 s late, asked to brake by
    # 5 m/s^2 just above v_min, 2 m/s above it and well above it, and below v_min
    lagged = replace(LIMITS, speed_lag_s=0.5)
    tau = np.e * 0.5
    assert speed_floor_tau_s(lagged, DT) == pytest.approx(tau)
    v_min = LIMITS.v_min_mps
    V = np.array([v_min + 0.01, v_min + 2.0, 24.0, v_min - 1.0])
    a = np.array([[-5.0, 0, 0]] * 4)
    cmd = body_rate_commands(rot_z(np.zeros(4)), V, a, lagged, DT, TAU)
    # Then V - v_min falls as exp(-t / (e L)) (no overshoot behind the lag), the brake flown
    # where it is gentler, and below v_min V comes back up at the same rate
    np.testing.assert_allclose(cmd.vdot_mps2, [-0.01 / tau, -2.0 / tau, -5.0, 1.0 / tau])
    # and without a lag (the built-in SITL's model) the floor is one period, as it was
    assert speed_floor_tau_s(LIMITS, DT) == DT


def test_eq34_for_one_follower_in_plain_floats_equals_the_vectorised_law():
    """The daemon's one-follower path (plain floats) and the offline simulation's vectorised one
    are the same law: Eq. (34) with the limits, and Eq. (32) back to NED, agree to 1e-12 over
    random frames, speeds and accelerations, clipped ones included."""
    rng = np.random.default_rng(14)
    n = 2000
    R = _random_frames(rng, n)
    V = rng.uniform(LIMITS.v_min_mps - 2.0, LIMITS.v_max_mps + 2.0, n)  # past the speed limits too
    a = rng.normal(0.0, 15.0, (n, 3))  # rates up to several omega_max: the scaling acts
    vec = body_rate_commands(R, V, a, LIMITS, DT, TAU)
    one = np.array([body_rate_command_one(R[i], V[i], a[i], LIMITS, DT, TAU) for i in range(n)])
    np.testing.assert_allclose(one[:, 0], vec.vdot_mps2, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(one[:, 1:], vec.rates_rps[:, 1:], rtol=0.0, atol=1e-12)
    assert np.mean(np.linalg.norm(vec.rates_rps, axis=1) >= LIMITS.omega_max_rps - 1e-9) > 0.2
    acc = commanded_acceleration(R, V, vec)
    acc_one = np.array([commanded_acceleration_one(R[i], V[i], *one[i]) for i in range(n)])
    np.testing.assert_allclose(acc_one, acc, rtol=0.0, atol=1e-12)


def test_below_v_min_the_climb_yields_to_speed_and_the_plane_regains_it():
    # Given a plane whose full throttle holds at most v_min - 1 level (a real plane in a turn:
    # PX4's SIH plane fell to 8 m/s for its v_min 10), 2 m/s below v_min and asked to climb
    # hard (Eq. 40's pull of 3 m/s^2 up), at full throttle
    from sitl.vehicle_model import VehicleCommand, initial_state, step

    v_min, g = 10.0, 9.80665
    limits = VehicleConfig(v_min_mps=v_min, v_max_mps=20.0, omega_max_rps=0.5,
                           thrust_accel_mps2=0.11 * (v_min - 1.0) ** 2, drag_coeff_per_m=0.11)
    dt, a_up = 0.02, np.array([[0.0, 0.0, -3.0]])
    state = initial_state(np.zeros((1, 3)), np.zeros(1), np.array([v_min - 2.0]))
    speeds, gammas = [], []
    for _ in range(int(30.0 / dt)):
        cmd = body_rate_commands(state.R_vn, state.speed_mps, a_up, limits, dt, TAU)
        state = step(state, VehicleCommand(cmd.rates_rps, np.ones(1)), limits, dt)
        speeds.append(state.speed_mps[0])
        gammas.append(np.arcsin(-state.R_vn[0, 2, 0]))
    speeds, gammas = np.array(speeds), np.array(gammas)
    # Then it never climbs while below v_min and never loses speed: gravity makes up what the
    # throttle cannot, and the speed settles where D V^2 - T = (v_min - V) / tau (the speed
    # loop's own correction), above the plane's level best v_min - 1
    assert gammas.max() <= 1e-9
    assert speeds.min() >= v_min - 2.0 - 1e-9
    T, D = limits.thrust_accel_mps2, limits.drag_coeff_per_m
    v_eq = (-1.0 / TAU + np.sqrt(1.0 / TAU**2 + 4 * D * (T + v_min / TAU))) / (2 * D)
    assert v_min - 1.0 < v_eq < v_min
    assert abs(speeds[-1] - v_eq) < 0.05
    # and the flight path is gamma_u = -asin((v_min - V) / (g tau)) there
    assert abs(gammas[-1] + np.arcsin((v_min - v_eq) / (g * TAU))) < 1e-3


@pytest.mark.parametrize("up", [1.0, -1.0])
def test_a_vertical_acceleration_held_on_levels_off_at_the_pitch_limit_instead_of_looping(up):
    # Given a plane asked for a vertical acceleration tick after tick (the safety filter's escape
    # over or under a holder's circle: PX4's SIH plane pitched to +84 and -84 deg on it)
    from sitl.vehicle_model import VehicleCommand, initial_state, step

    dt, a = 0.02, np.array([[0.0, 0.0, -3.0 * up]])
    state = initial_state(np.zeros((1, 3)), np.zeros(1), np.array([16.0]))
    gammas = []
    for _ in range(int(30.0 / dt)):
        cmd = body_rate_commands(state.R_vn, state.speed_mps, a, LIMITS, dt, TAU)
        state = step(state, VehicleCommand(cmd.rates_rps, np.ones(1)), LIMITS, dt)
        gammas.append(np.degrees(np.arcsin(-state.R_vn[0, 2, 0])))
    gammas = np.array(gammas) * up
    # Then its flight path comes to the limit and never passes it (a first-order approach: no
    # overshoot beyond the step's rounding); climbing, it then yields to speed below v_min
    limit = LIMITS.flight_path_max_deg
    assert limit - 0.5 < gammas.max() <= limit + 1e-6
    assert gammas.min() > -1e-6, "no loop: the path never comes round"


def test_within_the_envelope_eq34_is_flown_as_it_is():
    # Given level flight at 16 m/s (inside [v_min, v_max]) and a turn with a gentle climb
    R = np.eye(3)[None]
    a = np.array([[0.0, 2.0, -1.0]])
    cmd = body_rate_commands(R, np.array([16.0]), a, LIMITS, DT, TAU)
    # Then q and r are Eq. (34)'s, q = -a_z / V and r = a_y / V
    np.testing.assert_array_equal(cmd.rates_rps, [[0.0, 1.0 / 16.0, 2.0 / 16.0]])


@pytest.mark.parametrize("gamma0_deg", [-5.0, 5.0])
def test_a_brake_the_speed_floor_refuses_is_not_flown_by_pitching_the_path(gamma0_deg):
    # Given a plane at v_min slightly off level, asked tick after tick for a horizontal brake of
    # 17 m/s^2 along its heading (Eq. 40's demand when its slot runs the other way: PX4's SIH
    # plane dived at -84 deg on it, the path steepening as gamma_dot = |a_h| sin(gamma) / V)
    from sitl.vehicle_model import VehicleCommand, initial_state, step

    dt = 0.02
    state = initial_state(np.zeros((1, 3)), np.zeros(1), np.array([LIMITS.v_min_mps]),
                          np.radians(gamma0_deg))
    a = np.array([[-17.0, 0.0, 0.0]])  # heading north: straight back, horizontal
    cmd = body_rate_commands(state.R_vn, state.speed_mps, a, LIMITS, dt, TAU)
    # Then the refused brake asks no pitch rate at all (nor a turn)
    np.testing.assert_allclose(cmd.rates_rps, 0.0, atol=1e-15)
    assert cmd.vdot_mps2[0] == 0.0  # the floor: no slower than v_min
    # and held for 10 s at that speed (PX4's plane stayed at v_min at full throttle in its turn)
    # the path stays where it was, nowhere near the pitch limit
    from dataclasses import replace
    gammas = []
    for _ in range(int(10.0 / dt)):
        cmd = body_rate_commands(state.R_vn, state.speed_mps, a, LIMITS, dt, TAU)
        state = step(state, VehicleCommand(cmd.rates_rps, np.ones(1)), LIMITS, dt)
        state = replace(state, speed_mps=np.full(1, LIMITS.v_min_mps))
        gammas.append(np.degrees(np.arcsin(-state.R_vn[0, 2, 0])))
    assert np.abs(np.array(gammas) - gamma0_deg).max() < 0.5
