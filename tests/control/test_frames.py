"""Frames of Section 2: S(.) of Eq. (1), Eq. (22)'s rotations, the drifting wind frame (Eq. 2-4)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cloudtrack.scenario import WindConfig
from companion.control.frames import (
    WindFrame, flight_path_angle, heading, rot_y, rot_z, skew,
)
from companion.control.leader import LeaderState

vec = arrays(float, 3, elements=st.floats(-100, 100))
angle = st.floats(-3.1, 3.1)


@given(vec, vec)
def test_skew_eq1_is_the_cross_product(a, b):
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-9)
    np.testing.assert_allclose(skew(a).T, -skew(a))


def test_skew_broadcasts_over_leading_axes():
    v = np.random.default_rng(0).normal(size=(4, 5, 3))
    S = skew(v)
    assert S.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(S[2, 3], skew(v[2, 3]))


@given(angle, st.floats(-1.5, 1.5))
def test_rot_z_rot_y_is_eq22_of_the_leader(chi, gamma):
    leader = LeaderState(t_s=0.0, pos_w_m=np.zeros(3), chi=chi, gamma=gamma, chi_dot=0.0, gamma_dot=0.0)
    np.testing.assert_allclose(rot_z(chi) @ rot_y(gamma), leader.R_lw(), atol=1e-12)


@given(angle, st.floats(-1.5, 1.5))
def test_heading_and_flight_path_angle_recover_chi_gamma(chi, gamma):
    R = rot_z(chi) @ rot_y(gamma)
    assert heading(R) == pytest.approx(chi, abs=1e-9)
    assert flight_path_angle(R) == pytest.approx(gamma, abs=1e-9)
    # the x axis is the Eq. (20) velocity direction: positive gamma climbs (z down)
    np.testing.assert_allclose(
        R[:, 0], [np.cos(chi) * np.cos(gamma), np.sin(chi) * np.cos(gamma), -np.sin(gamma)], atol=1e-12
    )


def test_rotations_broadcast_and_are_orthonormal():
    a = np.linspace(-3, 3, 12).reshape(3, 4)
    for R in (rot_z(a), rot_y(a)):
        assert R.shape == (3, 4, 3, 3)
        np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(R), 1.0)


def _yawed_wind():
    return WindFrame.from_config(WindConfig(velocity_ned_mps=np.array([1.0, 0.5, -0.2]), frame_yaw_deg=35.0))


@given(vec, st.floats(0, 1000))
def test_wind_positions_round_trip(p, t):
    w = _yawed_wind()
    np.testing.assert_allclose(w.pos_from_ned(w.pos_to_ned(p, t), t), p, atol=1e-9)


def test_wind_frame_origin_is_ned_origin_at_t0_and_drifts_with_the_wind():
    w = _yawed_wind()
    np.testing.assert_allclose(w.origin_ned(0.0), 0.0)
    np.testing.assert_allclose(w.origin_ned(10.0), [10.0, 5.0, -2.0])
    # a point fixed in the wind frame moves in NED at the wind velocity (Eq. 3 with v^w = 0)
    p_w = np.array([100.0, -50.0, -30.0])
    np.testing.assert_allclose((w.pos_to_ned(p_w, 7.0) - w.pos_to_ned(p_w, 2.0)) / 5.0, w.vel_ned_mps)


def test_wind_velocity_eq3_is_the_derivative_of_eq2():
    w = _yawed_wind()
    p_w = lambda t: np.array([np.cos(t), 3 * t, t**2])  # noqa: E731
    v_w = lambda t: np.array([-np.sin(t), 3.0, 2 * t])  # noqa: E731
    t, h = 1.3, 1e-5
    fd = (w.pos_to_ned(p_w(t + h), t + h) - w.pos_to_ned(p_w(t - h), t - h)) / (2 * h)
    np.testing.assert_allclose(w.vel_to_ned(v_w(t)), fd, atol=1e-8)
    np.testing.assert_allclose(w.vel_from_ned(w.vel_to_ned(v_w(t))), v_w(t), atol=1e-12)


def test_wind_vectors_rotate_without_the_drift():
    w = _yawed_wind()
    v = np.random.default_rng(1).normal(size=(6, 3))
    out = w.vec_to_ned(v)
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), np.linalg.norm(v, axis=-1))
    np.testing.assert_allclose(out[:, 2], v[:, 2])  # a yaw keeps the vertical
    np.testing.assert_allclose(w.vec_from_ned(out), v, atol=1e-12)
    assert w.vec_to_ned(np.array([1.0, 0, 0]))[1] == pytest.approx(np.sin(np.radians(35.0)))
