"""Collision avoidance, Section 5: the potentials (35)-(37), their derivatives (A.1) and the
controller (40)-(42), alone and in closed loop with allocation, speed loop and vehicle model."""

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from dataclasses import dataclass, replace
from pathlib import Path

from cloudtrack.scenario import load_scenario
from companion.control.allocation import body_rate_commands, commanded_acceleration
from companion.control.avoidance import (
    attractive_gradient, attractive_potential, control, min_pairwise_distance,
    neighbours_all_pairs, repulsive_gradient, repulsive_hessian, repulsive_potential,
)
from companion.control.formation import FormationTarget, desired_states
from companion.control.frames import WindFrame, flight_path_angle
from companion.control.leader import LeaderState
from companion.control.speed_loop import SpeedLoopParams, SpeedLoopState, speed_loop_step
from sitl.vehicle_model import VehicleCommand, initial_state, step

PAPER = load_scenario(Path(__file__).parents[2] / "scripts" / "scenarios" / "paper.toml")
GAINS = PAPER.avoidance
unit = (  # unit vectors; components below 1e-6 snapped to 0 (no subnormal products)
    st.tuples(*[st.floats(-1, 1)] * 3).map(np.array).map(lambda u: np.where(np.abs(u) < 1e-6, 0.0, u))
    .filter(lambda u: np.linalg.norm(u) > 0.1).map(lambda u: u / np.linalg.norm(u))
)


def _fd(f, x, h):
    return np.stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(3)], -1)


# --------------------------------------------------------------------------- potentials


@given(unit, st.floats(0.01, 60), st.floats(0.05, 2.0), st.floats(0.5, 30))
def test_eq36_attractive_gradient_matches_finite_differences(u, r, k_a, r_a):
    assume(abs(r - r_a) > 1e-3)
    e = r * u
    f = lambda x: attractive_potential(x, k_a, r_a)  # noqa: E731
    np.testing.assert_allclose(attractive_gradient(e, k_a, r_a), _fd(f, e, 1e-5), rtol=1e-5, atol=1e-7)


@given(unit, st.floats(0.05, 2.0), st.floats(0.5, 30))
def test_attractive_potential_and_gradient_are_continuous_at_r_a(u, k_a, r_a):
    inside, outside = r_a * (1 - 1e-9) * u, r_a * (1 + 1e-9) * u
    assert attractive_potential(outside, k_a, r_a) == pytest.approx(attractive_potential(inside, k_a, r_a), rel=1e-7)
    np.testing.assert_allclose(attractive_gradient(outside, k_a, r_a), attractive_gradient(inside, k_a, r_a), rtol=1e-7, atol=1e-12)


def test_attractive_gradient_is_eq36_as_printed_for_r_a_1_and_bounded_by_k_a_r_a():
    e = np.array([[0.3, 0.4, 0.0], [30.0, 40.0, 0.0]])
    np.testing.assert_allclose(attractive_gradient(e, 0.25, 1.0), [[0.075, 0.1, 0.0], [0.15, 0.2, 0.0]])
    assert np.linalg.norm(attractive_gradient(e[1], 0.25, 10.0)) == pytest.approx(2.5)
    assert attractive_potential(np.zeros(3), 0.25, 10.0) == 0.0


@given(unit, st.floats(0.5, 19.99), st.floats(1e3, 1e5))
def test_eq37_repulsive_gradient_matches_finite_differences(u, r, k_r):
    r_o = 20.0
    assume(abs(r - r_o) > 1e-3)
    d = r * u
    f = lambda x: repulsive_potential(x, k_r, r_o)  # noqa: E731
    g = repulsive_gradient(d, k_r, r_o)
    np.testing.assert_allclose(g, _fd(f, d, 1e-6 * r), rtol=1e-5, atol=1e-9 * np.abs(g).max())
    assert g @ d < 0  # the potential falls away from the obstacle


@given(unit, st.floats(0.5, 19.99), st.floats(1e3, 1e5))
def test_A1_hessian_matches_finite_differences_of_the_gradient(u, r, k_r):
    r_o = 20.0
    d = r * u
    H = repulsive_hessian(d, k_r, r_o)
    fd = _fd(lambda x: repulsive_gradient(x, k_r, r_o), d, 1e-6 * r)
    np.testing.assert_allclose(H, fd, rtol=1e-4, atol=1e-6 * np.abs(H).max())
    np.testing.assert_allclose(H, H.T, rtol=1e-12, atol=1e-12 * np.abs(H).max())


@given(unit, st.floats(0.5, 19.99))
def test_A1_as_printed_element_by_element(u, r):
    k_r, r_o = 1e4, 20.0
    d = r * u
    n, f = np.linalg.norm(d), 1 / np.linalg.norm(d) - 1 / r_o
    printed = k_r * np.array(
        [[d[i] * d[j] / n**6 + 3 * d[i] * d[j] / n**5 * f - (i == j) / n**3 * f for j in range(3)] for i in range(3)]
    )
    np.testing.assert_allclose(repulsive_hessian(d, k_r, r_o), printed, rtol=1e-12, atol=1e-15)


@given(unit, st.floats(20.001, 500.0))
def test_repulsive_terms_vanish_outside_r_o(u, r):
    d = r * u
    assert repulsive_potential(d, 1e4, 20.0) == 0.0
    np.testing.assert_array_equal(repulsive_gradient(d, 1e4, 20.0), 0.0)
    np.testing.assert_array_equal(repulsive_hessian(d, 1e4, 20.0), 0.0)


def test_repulsive_terms_stay_finite_at_zero_distance():
    for f in (repulsive_potential, repulsive_gradient, repulsive_hessian):
        assert np.isfinite(f(np.zeros(3), 1e4, 20.0)).all()


# --------------------------------------------------------------------------- controller


def _target(p_d, v_d, a_d):
    return FormationTarget(np.atleast_2d(p_d).astype(float), np.atleast_2d(v_d).astype(float), np.atleast_2d(a_d).astype(float))


def _eq40_one_by_one(p, v, tg, obs_p, obs_v, obs_a, valid, g):
    """Eq. (40) written out with explicit loops and full Hessians: the reference."""
    out = np.zeros_like(p)
    for i in range(p.shape[0]):
        a = tg.acc_ned_mps2[i] - attractive_gradient(p[i] - tg.pos_ned_m[i], g.k_a, g.r_a)
        inside = False
        for j in range(obs_p.shape[1]):
            if not valid[i, j]:
                continue
            d = p[i] - obs_p[i, j]
            inside |= np.linalg.norm(d) <= g.r_o
            dvd = tg.vel_ned_mps[i] - obs_v[i, j]
            a -= g.k * repulsive_hessian(d, g.k_r, g.r_o) @ (v[i] - obs_v[i, j]) * (dvd @ dvd)
            a -= 2 * g.k * repulsive_gradient(d, g.k_r, g.r_o) * (dvd @ (tg.acc_ned_mps2[i] - obs_a[i, j]))
            a -= repulsive_gradient(d, g.k_r, g.r_o)
        out[i] = a - (0.0 if inside else g.xi) * (v[i] - tg.vel_ned_mps[i])
    return out


def test_eq40_vectorised_equals_the_equation_written_out():
    rng = np.random.default_rng(8)
    n = 7
    p = rng.uniform(-12, 12, (n, 3))
    v = rng.normal(0, 5, (n, 3)) + [16, 0, 0]
    a_now = rng.normal(0, 2, (n, 3))
    tg = _target(p + rng.normal(0, 15, (n, 3)), v + rng.normal(0, 3, (n, 3)), rng.normal(0, 1, (n, 3)))
    obs_p, obs_v, obs_a, valid = neighbours_all_pairs(p, v, a_now)
    valid = valid & (rng.uniform(size=valid.shape) > 0.2)
    assert (np.linalg.norm(p[:, None] - obs_p, axis=-1) < GAINS.r_o)[valid].sum() > 5  # obstacles in range
    np.testing.assert_allclose(control(p, v, tg, obs_p, obs_v, obs_a, valid, GAINS),
                               _eq40_one_by_one(p, v, tg, obs_p, obs_v, obs_a, valid, GAINS), rtol=1e-10, atol=1e-10)


def test_without_obstacles_eq40_is_feedforward_plus_pd():
    p, v = np.array([[5.0, 0, 0]]), np.array([[15.0, 1.0, 0]])
    tg = _target([0.0, 0, 0], [16.0, 0, 0], [0.0, 0.5, 0])
    a = control(p, v, tg, np.zeros((1, 0, 3)), np.zeros((1, 0, 3)), np.zeros((1, 0, 3)), np.zeros((1, 0), bool), GAINS)
    np.testing.assert_allclose(a, [[0.0 + 1.0 - 1.25, 0.5 - 1.0, 0.0]])


def test_masked_neighbours_are_ignored_even_on_top_of_the_follower_or_nan():
    p, v = np.array([[5.0, 0, 0]]), np.array([[15.0, 1.0, 0]])
    tg = _target([0.0, 0, 0], [16.0, 0, 0], [0.0, 0.5, 0])
    obs_p = np.array([[[5.0, 0, 0], [np.nan, np.nan, np.nan]]])
    obs_v = np.array([[[15.0, 1.0, 0], [np.nan] * 3]])
    none = np.zeros((1, 0, 3))
    expected = control(p, v, tg, none, none, none, np.zeros((1, 0), bool), GAINS)
    got = control(p, v, tg, obs_p, obs_v, obs_v, np.zeros((1, 2), bool), GAINS)
    np.testing.assert_array_equal(got, expected)


def test_eq42_velocity_feedback_is_off_inside_omega_o_only():
    p, v = np.zeros((1, 3)), np.array([[14.0, 2.0, 0.0]])
    tg = _target([-3.0, 0, 0], [16.0, 0, 0], [0.0, 0, 0])
    for dist, differs in ((15.0, False), (25.0, True)):
        obs = np.array([[[0.0, dist, 0.0]]])
        obs_v = np.array([[[16.0, 0, 0]]])
        args = (p, v, tg, obs, obs_v, np.zeros((1, 1, 3)), np.ones((1, 1), bool))
        a1 = control(*args, GAINS)
        a5 = control(*args, replace(GAINS, xi=5.0))
        if differs:
            np.testing.assert_allclose(a5 - a1, -4.0 * (v - tg.vel_ned_mps))
        else:
            np.testing.assert_array_equal(a5, a1)


def test_two_converging_uavs_are_pushed_apart():
    # Given two UAVs 6 m apart closing at 4 m/s, each on its own desired trajectory
    p = np.array([[0.0, -3.0, 0.0], [0.0, 3.0, 0.0]])
    v = np.array([[16.0, 2.0, 0.0], [16.0, -2.0, 0.0]])
    a = control(p, v, _target(p, v, np.zeros((2, 3))), *neighbours_all_pairs(p, v, np.zeros((2, 3))), GAINS)
    # Then each is accelerated away from the other, symmetrically, and only sideways
    assert a[0, 1] < -5.0
    np.testing.assert_allclose(a[1], -a[0])
    np.testing.assert_allclose(a[:, [0, 2]], 0.0, atol=1e-12)


def test_all_pairs_neighbours_and_min_distance():
    p = np.array([[0.0, 0, 0], [3.0, 4.0, 0], [0, 0, 12.0], [10.0, 10.0, 10.0]])
    obs_p, obs_v, obs_a, valid = neighbours_all_pairs(p, 2 * p, 3 * p)
    assert obs_p.shape == (4, 3, 3) and valid.all()
    for i in range(4):
        assert sorted(map(tuple, obs_p[i])) == sorted(map(tuple, np.delete(p, i, 0)))
    np.testing.assert_array_equal(obs_v, 2 * obs_p)
    assert min_pairwise_distance(p) == pytest.approx(5.0)
    assert min_pairwise_distance(p[:1]) == float("inf")


# --------------------------------------------------------------------------- closed loop

V_LEADER = PAPER.guidance.speed_mps


def leader_straight(start_w_m, chi):
    """A leader flying straight and level at V from start_w_m with heading chi."""
    start = np.asarray(start_w_m, dtype=float)
    direction = np.array([np.cos(chi), np.sin(chi), 0.0])
    return lambda t: LeaderState(t_s=t, pos_w_m=start + V_LEADER * t * direction, chi=chi, gamma=0.0,
                                 chi_dot=0.0, gamma_dot=0.0, speed_mps=V_LEADER)


def leader_circle(start_w_m, chi0, radius_m):
    """A leader circling right (clockwise seen from above) at V through start_w_m, heading chi0."""
    rate = V_LEADER / radius_m
    centre = np.asarray(start_w_m, dtype=float) + radius_m * np.array([-np.sin(chi0), np.cos(chi0), 0.0])

    def at(t):
        lam = chi0 - np.pi / 2 + rate * t  # bearing of the leader from the centre
        return LeaderState(t_s=t, pos_w_m=centre + radius_m * np.array([np.cos(lam), np.sin(lam), 0.0]),
                           chi=lam + np.pi / 2, gamma=0.0, chi_dot=rate, gamma_dot=0.0, speed_mps=V_LEADER)
    return at


def random_starts(seed, n_runs, centre, radius_m, min_sep_m):
    """n_runs triples of starts uniform in a horizontal disc, pairwise >= min_sep_m, any heading."""
    rng = np.random.default_rng(seed)
    pos = np.empty((n_runs, 3, 3))
    for r in range(n_runs):
        while True:
            rad, th = radius_m * np.sqrt(rng.uniform(size=3)), rng.uniform(-np.pi, np.pi, 3)
            pos[r] = centre + np.stack([rad * np.cos(th), rad * np.sin(th), np.zeros(3)], -1)
            if min_pairwise_distance(pos[r]) >= min_sep_m:
                break
    return pos, rng.uniform(-np.pi, np.pi, (n_runs, 3))


@dataclass(frozen=True)
class FormationRun:
    t_s: np.ndarray
    """(K,) sample times."""
    formation_error_m: np.ndarray
    """(K, R): the largest |p_i - p_d,i| of each run's three followers."""
    min_separation_m: np.ndarray
    """(K, R): the smallest pairwise distance within each run."""

    def formed_at_s(self, tol_m):
        """(R,) time from which the formation error stays below tol_m (inf if it never does)."""
        bad = self.formation_error_m >= tol_m
        last_bad = np.where(bad.any(0), bad.shape[0] - 1 - np.argmax(bad[::-1], 0), -1)
        return np.where(last_bad == bad.shape[0] - 1, np.inf, self.t_s[np.minimum(last_bad + 1, bad.shape[0] - 1)])

    def min_separation_before(self, t_s):
        return np.where(self.t_s[:, None] < t_s, self.min_separation_m, np.inf).min(0)

    def min_separation_after(self, t_s):
        return np.where(self.t_s[:, None] >= t_s, self.min_separation_m, np.inf).min(0)


def fly_formation(leader, pos0, hdg0, gains, duration_s, dt_s=0.02):
    """R independent runs of three followers (pos0 (R, 3, 3) NED, hdg0 (R, 3)) behind one leader,
    through Eq. (8)-(10), Eq. (40), allocation (34), the speed loop and the vehicle model.
    Each follower sees the two others of its run, with the acceleration they command."""
    n_runs = pos0.shape[0]
    n = 3 * n_runs
    wind = WindFrame.from_config(PAPER.wind)
    offsets = np.asarray(PAPER.formation.offsets_l_m)
    vehicle = limits = PAPER.vehicle
    loop_params = SpeedLoopParams.from_config(PAPER.vehicle)
    state = initial_state(pos0.reshape(n, 3), hdg0.reshape(n), np.full(n, V_LEADER))
    loop = SpeedLoopState.initial(state.speed_mps)
    run = np.arange(n).reshape(n_runs, 3)
    others = np.stack([run[:, [1, 2]], run[:, [2, 0]], run[:, [0, 1]]], axis=1).reshape(n, 2)
    valid = np.ones((n, 2), dtype=bool)
    acc = np.zeros((n, 3))
    steps = int(round(duration_s / dt_s))
    err, sep = np.empty((steps, n_runs)), np.empty((steps, n_runs))
    for k in range(steps):
        one = desired_states(leader(k * dt_s), offsets, wind)
        target = FormationTarget(*(np.tile(x, (n_runs, 1)) for x in (one.pos_ned_m, one.vel_ned_mps, one.acc_ned_mps2)))
        p, v = state.pos_ned_m, state.vel_ned_mps
        err[k] = np.linalg.norm(p - target.pos_ned_m, axis=-1).reshape(n_runs, 3).max(1)
        pr = p.reshape(n_runs, 3, 1, 3) - p.reshape(n_runs, 1, 3, 3)
        sep[k] = np.linalg.norm(pr, axis=-1)[:, [0, 0, 1], [1, 2, 2]].min(1)
        a = control(p, v, target, p[others], v[others], acc[others], valid, gains)
        cmd = body_rate_commands(state.R_vn, state.speed_mps, a, limits, dt_s,
                                 1.0 / loop_params.kp_per_s)
        acc = commanded_acceleration(state.R_vn, state.speed_mps, cmd)
        loop, throttle = speed_loop_step(loop, loop_params, cmd.vdot_mps2, state.speed_mps,
                                         flight_path_angle(state.R_vn), dt_s)
        state = step(state, VehicleCommand(cmd.rates_rps, throttle), vehicle, dt_s)
    return FormationRun(np.arange(steps) * dt_s, err, sep)



@pytest.mark.parametrize("leader_kind", ["straight", "circle"])
def test_followers_form_the_paper_triangle_and_keep_r_o_once_formed(leader_kind):
    # Given the scenario's three starts (>= 40 m apart) and a leader flying straight or circling
    pos0 = np.array([[u.start_position_ned_m for u in PAPER.uavs]])
    hdg0 = np.radians([[u.start_heading_deg for u in PAPER.uavs]])
    assert min_pairwise_distance(pos0[0]) >= 40.0
    if leader_kind == "straight":
        leader = leader_straight(pos0[0, 0], hdg0[0, 0])
    else:
        leader = leader_circle(pos0[0, 0], hdg0[0, 0], radius_m=80.0)
    # When the Eq. (40) controller flies them through allocation, speed loop and vehicle model
    run = fly_formation(leader, pos0, hdg0, GAINS, duration_s=90.0)
    # Then they are in formation after 60 s, stay there, and no pair comes inside r_o
    formed = run.t_s >= 60.0
    assert run.formation_error_m[formed].max() < 0.1
    assert run.min_separation_m[formed].min() > GAINS.r_o
    assert run.min_separation_m[formed].min() == pytest.approx(np.hypot(20.0, 20.0), abs=0.5)


@pytest.mark.slow
def test_random_starts_form_up_and_report_the_separation_while_forming():
    # Given 20 seeded random starts within 100 m of the leader's start, >= 40 m apart, any heading
    centre = np.array([0.0, 0.0, -100.0])
    pos0, hdg0 = random_starts(seed=1, n_runs=20, centre=centre, radius_m=100.0, min_sep_m=40.0)
    run = fly_formation(leader_straight(centre, 0.0), pos0, hdg0, GAINS, duration_s=120.0)
    formed_at = run.formed_at_s(tol_m=2.0)
    forming_min = run.min_separation_before(formed_at)
    print("\nmin separation while forming over 20 random starts (m): "
          f"worst {forming_min.min():.1f}, p25 {np.percentile(forming_min, 25):.1f}, "
          f"median {np.median(forming_min):.1f}, best {forming_min.max():.1f}; "
          f"formed by {formed_at.max():.0f} s (median {np.median(formed_at):.0f} s)")
    # Then every run forms up; once formed none comes inside r_o (forming is not asserted: a
    # fixed-wing cannot back off from an overshoot, DESIGN.md)
    assert np.isfinite(formed_at).all()
    assert run.min_separation_after(formed_at).min() > GAINS.r_o
