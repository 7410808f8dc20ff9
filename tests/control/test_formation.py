"""Rigid formation, Eq. (8)-(10): desired follower states from the virtual leader."""

import numpy as np
import pytest

from cloudtrack.scenario import WindConfig
from companion.control.formation import desired_state_one, desired_states
from companion.control.frames import WindFrame
from companion.control.leader import LeaderState

OFFSETS = np.array([[0.0, 0.0, 0.0], [-20.0, -20.0, 0.0], [-20.0, 20.0, 0.0], [5.0, -3.0, 12.0]])
WIND = WindFrame.from_config(WindConfig(velocity_ned_mps=np.array([3.0, -1.5, 0.4]), frame_yaw_deg=40.0))
V = 16.0

# A curving, climbing leader: chi(t), gamma(t) analytic, with their first two derivatives.
chi = lambda t: 0.3 + 0.2 * t + 0.5 * np.sin(0.4 * t)  # noqa: E731
chi_d = lambda t: 0.2 + 0.2 * np.cos(0.4 * t)  # noqa: E731
chi_dd = lambda t: -0.08 * np.sin(0.4 * t)  # noqa: E731
gam = lambda t: 0.05 + 0.15 * np.sin(0.3 * t)  # noqa: E731
gam_d = lambda t: 0.045 * np.cos(0.3 * t)  # noqa: E731
gam_dd = lambda t: -0.0135 * np.sin(0.3 * t)  # noqa: E731


def _vel_w(t):
    return V * np.array([np.cos(chi(t)) * np.cos(gam(t)), np.sin(chi(t)) * np.cos(gam(t)), -np.sin(gam(t))])


def _leader_track(t_end, dt):
    """p_{w,l}^w on a grid of step dt by RK4 of Eq. (20) from p(0) = (10, -20, -100)."""
    ts = np.arange(0.0, t_end + dt / 2, dt)
    p = np.empty((ts.size, 3))
    p[0] = [10.0, -20.0, -100.0]
    for k, t in enumerate(ts[:-1]):
        k1, k2, k4 = _vel_w(t), _vel_w(t + dt / 2), _vel_w(t + dt)
        p[k + 1] = p[k] + dt / 6 * (k1 + 4 * k2 + k4)  # RK4 with a right side in t only
    return ts, p


def _leader(t, pos_w):
    return LeaderState(t_s=t, pos_w_m=pos_w, chi=chi(t), gamma=gam(t), chi_dot=chi_d(t),
                       gamma_dot=gam_d(t), chi_ddot=chi_dd(t), gamma_ddot=gam_dd(t), speed_mps=V)


def test_eq9_eq10_are_the_derivatives_of_eq8_along_a_curving_climbing_leader():
    dt, h_steps = 1e-3, 10
    ts, p_w = _leader_track(30.0, dt)
    h = h_steps * dt
    for t_check in (3.0, 11.7, 24.2):
        k = int(round(t_check / dt))
        p_d = [desired_states(_leader(ts[j], p_w[j]), OFFSETS, WIND).pos_ned_m for j in (k - h_steps, k, k + h_steps)]
        target = desired_states(_leader(ts[k], p_w[k]), OFFSETS, WIND)
        v_fd = (p_d[2] - p_d[0]) / (2 * h)
        a_fd = (p_d[2] - 2 * p_d[1] + p_d[0]) / h**2
        np.testing.assert_allclose(target.vel_ned_mps, v_fd, atol=1e-4)
        np.testing.assert_allclose(target.acc_ned_mps2, a_fd, atol=1e-4)
        # the curvature terms matter here: an offset follower's acceleration differs from the leader's
        assert np.linalg.norm(target.acc_ned_mps2[1] - target.acc_ned_mps2[0]) > 0.1


def test_zero_offset_follows_the_leader_eq2_to_eq4():
    t = 7.0
    L = _leader(t, np.array([50.0, 60.0, -80.0]))
    tg = desired_states(L, np.zeros((1, 3)), WIND)
    np.testing.assert_allclose(tg.pos_ned_m[0], WIND.origin_ned(t) + WIND.R_wn @ L.pos_w_m)
    np.testing.assert_allclose(tg.vel_ned_mps[0], WIND.vel_ned_mps + WIND.R_wn @ L.vel_w())
    np.testing.assert_allclose(tg.acc_ned_mps2[0], WIND.R_wn @ L.acc_w())


def test_offsets_are_rigid_in_the_leader_frame():
    ts, p_w = _leader_track(20.0, 0.01)
    spacing = []
    for k in range(0, ts.size, 100):
        p = desired_states(_leader(ts[k], p_w[k]), OFFSETS, WIND).pos_ned_m
        spacing.append(np.linalg.norm(p[:, None] - p[None], axis=-1))
    np.testing.assert_allclose(np.array(spacing), np.broadcast_to(spacing[0], (len(spacing),) + spacing[0].shape), atol=1e-9)


def test_on_a_circle_the_outer_follower_must_fly_faster_than_the_inner():
    # Given the paper's triangle around a leader circling r_d = 80 m to the right at 16 m/s
    r_d = 80.0
    L = LeaderState(t_s=0.0, pos_w_m=np.zeros(3), chi=0.0, gamma=0.0, chi_dot=V / r_d, gamma_dot=0.0, speed_mps=V)
    tg = desired_states(L, OFFSETS[:3], WindFrame.still())
    air_speed = np.linalg.norm(tg.vel_ned_mps, axis=-1)
    # Then each flies at chi_dot times its distance from the circle's centre (0, 80, 0)
    np.testing.assert_allclose(air_speed, [16.0, V / r_d * np.hypot(20, 100), V / r_d * np.hypot(20, 60)])
    assert air_speed[1] == pytest.approx(20.4, abs=0.05) and air_speed[2] == pytest.approx(12.65, abs=0.01)
    # and its acceleration is centripetal: v^2 / radius towards the centre
    to_c = np.array([0.0, r_d, 0.0]) - tg.pos_ned_m
    np.testing.assert_allclose(tg.acc_ned_mps2, (V / r_d) ** 2 * to_c, atol=1e-12)


def test_one_followers_plain_float_target_equals_the_vectorised_eq8_to_eq10():
    rng = np.random.default_rng(7)
    winds = [WIND, WindFrame.still()]
    for k in range(200):
        leader = LeaderState(t_s=float(rng.uniform(0, 900)), pos_w_m=rng.uniform(-2000, 2000, 3),
                             chi=float(rng.uniform(-4, 4)), gamma=float(rng.uniform(-0.3, 0.3)),
                             chi_dot=float(rng.uniform(-0.3, 0.3)), gamma_dot=float(rng.uniform(-0.1, 0.1)),
                             chi_ddot=float(rng.uniform(-0.2, 0.2)), gamma_ddot=float(rng.uniform(-0.1, 0.1)),
                             speed_mps=float(rng.uniform(10, 25)))
        offset = rng.uniform(-120, 120, 3)
        wind = winds[k % 2]
        one = desired_state_one(leader, tuple(offset.tolist()), wind)
        vec = desired_states(leader, offset[None], wind)
        for a, b in ((one.pos_ned_m, vec.pos_ned_m), (one.vel_ned_mps, vec.vel_ned_mps),
                     (one.acc_ned_mps2, vec.acc_ned_mps2)):
            assert a.shape == b.shape == (1, 3)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
