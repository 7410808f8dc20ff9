"""The coordinated-turn encoder: body rates that turn a banked plane's path as commanded."""

import numpy as np

from cloudtrack.geometry import GRAVITY_MPS2, euler_rpy_from_R
from companion.control.coordinated import (
    CoordinatedParams, coordinated_rates, desired_bank, euler_rates_to_body,
    level_velocity_frame, path_rates,
)
from companion.control.frames import rot_y, rot_z
from sitl.vehicle_model import expm_so3


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def R_zyx(phi, theta, psi):
    return rot_z(psi) @ rot_y(theta) @ rot_x(phi)


WIDE = CoordinatedParams(omega_max_rps=10.0)


def test_in_a_steady_banked_turn_the_rates_reproduce_psi_dot_equal_g_tan_phi_over_V():
    V, phi = 16.0, np.radians(25.0)
    psi_dot = GRAVITY_MPS2 * np.tan(phi) / V
    R = R_zyx(phi, 0.0, 1.0)[None]
    rates, phi_d = coordinated_rates(np.array([psi_dot]), np.zeros(1), np.array([V]), R,
                                     np.array([phi]), 0.04, WIDE)
    np.testing.assert_allclose(phi_d, [phi], atol=1e-12)
    p, q, r = rates[0]
    # steady: no roll rate; the turn is shared between pitch and yaw by the bank
    assert abs(p) < 1e-12
    np.testing.assert_allclose([q, r], [psi_dot * np.sin(phi), psi_dot * np.cos(phi)], atol=1e-12)
    # and the body's yaw rate back out of those rates is g tan(phi) / V
    psi_dot_back = (q * np.sin(phi) + r * np.cos(phi)) / np.cos(0.0)
    np.testing.assert_allclose(psi_dot_back, GRAVITY_MPS2 * np.tan(phi) / V, rtol=1e-12)


def test_integrating_the_body_rates_changes_the_euler_angles_as_commanded():
    rng = np.random.default_rng(7)
    n, dt = 200, 1e-5
    phi = rng.uniform(-0.6, 0.6, n)
    theta = rng.uniform(-0.4, 0.4, n)
    psi = rng.uniform(-3.0, 3.0, n)
    chi_dot = rng.uniform(-0.4, 0.4, n)
    gamma_dot = rng.uniform(-0.2, 0.2, n)
    V = rng.uniform(12.0, 22.0, n)
    R = np.stack([R_zyx(*a) for a in zip(phi, theta, psi)])
    params = CoordinatedParams(omega_max_rps=10.0)
    rates, phi_d = coordinated_rates(chi_dot, gamma_dot, V, R, None, 0.04, params)
    R1 = R @ expm_so3(rates * dt)  # Rdot = R S(omega)
    e0, e1 = euler_rpy_from_R(R), euler_rpy_from_R(R1)
    d = np.angle(np.exp(1j * (e1 - e0))) / dt
    np.testing.assert_allclose(d[:, 0], params.roll_gain_per_s * (phi_d - phi), atol=1e-4)
    np.testing.assert_allclose(d[:, 1], gamma_dot, atol=1e-4)
    np.testing.assert_allclose(d[:, 2], chi_dot, atol=1e-4)


def test_euler_rates_to_body_is_the_kinematics_of_z_y_x_angles():
    phi, theta, psi, h = 0.3, -0.2, 0.7, 1e-7
    rates = np.array([0.11, -0.05, 0.23])
    R = R_zyx(phi, theta, psi)
    R1 = R_zyx(phi + h * rates[0], theta + h * rates[1], psi + h * rates[2])
    S = (R.T @ R1 - np.eye(3)) / h  # R^T Rdot = S(omega)
    omega = np.array([S[2, 1], S[0, 2], S[1, 0]])
    np.testing.assert_allclose(euler_rates_to_body(np.array(phi), np.array(theta), rates),
                               omega, atol=1e-6)


def test_the_roll_loop_converges_to_the_bank_of_the_commanded_turn():
    V, chi_dot, dt = 16.0, 0.2, 0.02
    R = R_zyx(-0.3, 0.05, 0.0)[None]
    phi_d_prev = None
    errors = []
    for _ in range(250):
        rates, phi_d_prev = coordinated_rates(np.array([chi_dot]), np.zeros(1), np.array([V]), R,
                                              phi_d_prev, dt, CoordinatedParams())
        R = R @ expm_so3(rates * dt)
        errors.append(abs(euler_rpy_from_R(R)[0, 0] - phi_d_prev[0]))
    assert errors[-1] < 1e-3 * errors[0]
    assert all(b <= a + 1e-12 for a, b in zip(errors, errors[1:]))
    np.testing.assert_allclose(phi_d_prev, np.arctan(V * chi_dot / GRAVITY_MPS2))


def test_bank_and_rates_are_limited():
    assert np.allclose(desired_bank(np.array([5.0, -5.0]), np.array([20.0, 20.0]), 0.5), [0.5, -0.5])
    rates, _ = coordinated_rates(np.array([3.0]), np.array([1.0]), np.array([16.0]),
                                 np.eye(3)[None], None, 0.04, CoordinatedParams(omega_max_rps=0.7))
    np.testing.assert_allclose(np.linalg.norm(rates), 0.7)


def test_level_velocity_frame_has_x_along_v_and_y_horizontal_and_gives_the_path_rates():
    v = np.array([[10.0, 5.0, -2.0], [0.0, -16.0, 0.0]])
    R = level_velocity_frame(v)
    np.testing.assert_allclose(R[:, :, 0], v / np.linalg.norm(v, axis=1, keepdims=True))
    np.testing.assert_allclose(R[:, 2, 1], 0.0, atol=1e-15)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    gamma = np.arcsin(2.0 / np.linalg.norm(v[0]))
    np.testing.assert_allclose(R[0], rot_z(np.arctan2(5.0, 10.0)) @ rot_y(gamma), atol=1e-12)
    chi_dot, gamma_dot = path_rates(np.array([[0.0, 0.1, 0.2]]), np.array([gamma]))
    np.testing.assert_allclose([chi_dot[0], gamma_dot[0]], [0.2 / np.cos(gamma), 0.1])
