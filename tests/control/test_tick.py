"""The tick's gradient (companion/control/group_gradient.py): measured and oracle agree on the field a
group follows, which is the cloud minus the patches it has handed off (Section 3.1)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import load_scenario
from companion.control import mission
from companion.control.allocation import body_rate_commands
from companion.control.encoders import PaperRates
from companion.control.estimation import estimate_gradient_adaptive
from companion.control.field import GaussianField
from companion.control.guidance import initial_leader, track_gradient
from companion.control.group_gradient import group_gradient
from companion.control.params import ControlParams
from companion.control.sample_window import add_samples, empty_window
from companion.control.tick import OwnState, group_tick

SCENARIOS = Path(__file__).resolve().parents[2] / "scripts" / "scenarios"
FIRST = np.array([0.0, -200.0, -100.0])


def bearing_deg(g):
    return np.degrees(np.arctan2(g[1], g[0]))


@pytest.mark.parametrize("radius", [82.0, 150.0])
def test_measured_gradient_of_the_field_minus_a_held_patch_matches_the_oracle(radius):
    # Given three searchers right after a hand-off at the paper's first maximum, which they
    # cancel 1.2x (the truth is known here: the patch is exact)
    oracle = ControlParams.from_scenario(load_scenario(SCENARIOS / "paper.toml"))
    measured = ControlParams.from_scenario(load_scenario(SCENARIOS / "paper-measured.toml"))
    held = mission.FoundPatch(FIRST, 1.2 * 100.0, 120.0, 3, 0.0)
    group = mission.GroupState(0, (1, 2, 3), mission.Phase.SEARCH, cancelled=(held,))
    cloud = oracle.truth
    # and their samples of the cloud over the last second, flying north-east out of the circle
    window, heading = empty_window(8.0, 1000), np.radians(45.0)
    fwd, right = np.array([np.cos(heading), np.sin(heading), 0]), np.array([-np.sin(heading), np.cos(heading), 0])
    start = FIRST + radius * np.array([np.cos(-0.3), np.sin(-0.3), 0.0])
    for k in range(26):
        t, lead = k * 0.04, start + 16.0 * k * 0.04 * fwd
        pos = np.stack([lead, lead - 20 * fwd - 20 * right, lead - 20 * fwd + 20 * right])
        window = add_samples(window, t, pos, cloud.density(pos), np.array([1, 2, 3]))
    leader = initial_leader(lead, heading, 0.0, 16.0, t)
    # When both estimate the gradient the group follows
    exact = group_gradient(group, leader, oracle, None)
    est = group_gradient(group, leader, measured, window)
    # Then the residual is negative and pushes them out, and the measurement agrees
    assert exact.density < 0 and exact.grad_w[:2] @ (lead - FIRST)[:2] > 0
    assert est.density == pytest.approx(exact.density, rel=0.1)
    assert abs((bearing_deg(est.grad_w) - bearing_deg(exact.grad_w) + 180) % 360 - 180) < 10.0


@pytest.mark.parametrize("distance_m", [270.0, 600.0])
def test_oracle_leader_follows_the_analytic_gradient_from_t_0(distance_m):
    """Section 6 (issue 10, defect 4): with gradient = "oracle" the leader follows the analytic
    gradient from the first tick, however weak it is there; an invented standard error made it
    search first (270 m out, where paper.toml starts, the oracle stood 0.5 errors clear)."""
    # Given paper.toml's oracle world and a group whose leader is far from every maximum
    params = ControlParams.from_scenario(load_scenario(SCENARIOS / "paper.toml"))
    group = mission.initial_groups(3)[0]
    bearing = np.radians(225.0)
    start = FIRST + distance_m * np.array([np.cos(bearing), np.sin(bearing), 0.0])
    leader = initial_leader(start, 0.0, 0.0, params.guidance.speed_mps, 0.0)
    # When the group ticks at t = 0
    tick = group_tick(group, leader, 0.0, params, None)
    # Then it tracks the gradient at once, and the leader turns as Eq. (13) with it commands
    assert tick.step.groups[0].phase is mission.Phase.TRACK
    assert [e.kind for e in tick.step.events] == ["gradient_acquired"]
    g = params.truth.gradient(start)
    np.testing.assert_allclose(tick.grad.grad_w, g)
    expected = track_gradient(leader, g, params.guidance, params.dt_s)
    np.testing.assert_allclose(tick.leader.pos_w_m, expected.pos_w_m)
    assert tick.leader.chi_dot == pytest.approx(expected.chi_dot)


def tangential_triangle_samples(cloud, centre, radius_m, bearing_rad, seconds=4.0):
    """The paper's triangle flying the tangent (clockwise) radius_m from `centre` at 16 m/s:
    its noise-free samples of `cloud` over `seconds` at 25 Hz, and its leader at the end."""
    heading = bearing_rad + np.pi / 2
    fwd = np.array([np.cos(heading), np.sin(heading), 0.0])
    right = np.array([-np.sin(heading), np.cos(heading), 0.0])
    start = centre + radius_m * np.array([np.cos(bearing_rad), np.sin(bearing_rad), 0.0])
    window = empty_window(20.0, 4000)
    for k in range(int(seconds * 25) + 1):
        t, lead = k * 0.04, start + 16.0 * k * 0.04 * fwd
        pos = np.stack([lead, lead - 20 * fwd - 20 * right, lead - 20 * fwd + 20 * right])
        window = add_samples(window, t, pos, cloud.density(pos), np.array([1, 2, 3]))
    return window, initial_leader(lead, heading, 0.0, 16.0, t)


def test_searchers_do_not_follow_the_residue_of_a_patch_estimated_a_percent_narrow():
    """Section 3.1's cancellation is only as good as the patch estimate: world 5 of
    robustness.toml (seed 1) estimated a patch of sigma 227.8 m as 225.8 m (A 100.6 for 102.8)
    and its searchers, 310 m out, acquired the residue's slope on the sensor noise alone, flew
    it outwards and lost it, again and again. The measured gradient carries the cancelled
    patch's own uncertainty (as the oracle's does), so the residue does not count."""
    # Given the searchers of a group that cancelled that estimate 1.2x, 310 m from its centre,
    # reading a sensor ten times quieter than paper-measured's (the slope is then clear of it)
    params = ControlParams.from_scenario(load_scenario(SCENARIOS / "paper-measured.toml"))
    params = replace(params, sensor=params.sensor.with_noise_std(0.05))
    truth = GaussianField.empty().with_patches(FIRST[None], np.array([102.8]), np.array([227.8]))
    held = mission.FoundPatch(FIRST, 1.2 * 100.6, 225.8, 3, 0.0)
    group = mission.GroupState(0, (1, 2, 3), mission.Phase.SEARCH, cancelled=(held,))
    window, leader = tangential_triangle_samples(truth, FIRST, 310.0, 0.3)
    # When they estimate the gradient they follow
    est = group_gradient(group, leader, params, window)
    # Then the residue's slope is seen (outwards), but it does not stand out of the patch's
    # uncertainty: the gradient is not significant, the searchers keep searching
    assert est.grad_w[:2] @ (leader.pos_w_m - FIRST)[:2] > 0
    assert not est.significant(params.mission.significance)
    # while a real patch of the paper's width, 3 of its sigma beyond, stands out at 1 sigma
    nxt = FIRST + np.array([0.0, 3 * 227.8, 0.0])
    both = truth.with_patches(nxt[None], np.array([100.0]), np.array([120.0]))
    window, leader = tangential_triangle_samples(both, nxt, 120.0, np.pi)
    assert group_gradient(group, leader, params, window).significant(params.mission.significance)


def test_a_uav_alone_from_the_start_sees_the_gradient_on_its_circle_with_the_expected_patch_width():
    """One ArduPlane (arduplane/one-plane.toml: V 16, r_d 100, sigma 150, no patch found yet)
    on its holding circle flies a level set of the cloud, where the free quadratic cannot tell
    the slope across its track from the curvature: it lost the gradient every 25 s and never
    held. With no width found yet, the observer takes the scenario's (the narrowest patch's)
    where the free fit cannot see, and points at the maximum."""
    # Given the lone UAV's noisy samples over the last 12 s of its circle about the patch
    sc = load_scenario(SCENARIOS / "arduplane" / "one-plane.toml")
    params = ControlParams.from_scenario(sc)
    patch = sc.field.maxima[0]
    centre, r_d, V = np.asarray(patch.position_ned_m, dtype=float), 100.0, 16.0
    cloud = GaussianField.from_maxima(sc.field.maxima, params.wind)
    rng = np.random.default_rng(1)
    window = empty_window(params.fit.max_window_s, 4000)
    omega, dt = V / r_d, params.dt_s
    for k in range(int(12.0 / dt) + 1):
        t = k * dt
        b = omega * t
        pos = (centre + r_d * np.array([np.cos(b), np.sin(b), 0.0]))[None]
        window = add_samples(window, t, pos, cloud.density(pos) + rng.normal(0.0, sc.sensor.noise_std, 1),
                             np.array([1]))
    leader = initial_leader(pos[0], b + np.pi / 2, 0.0, V, t)
    group = mission.GroupState(0, (1,), mission.Phase.TRACK)
    # When it estimates the gradient
    est = group_gradient(group, leader, params, window)
    # Then it stands out and points at the patch's centre (within the 5 m the convergence asks
    # of the maximum estimates, r_d away: 3 deg)
    assert est.significant(params.mission.significance)
    to_centre = centre - pos[0]
    assert abs((bearing_deg(est.grad_w) - bearing_deg(to_centre) + 180) % 360 - 180) < np.degrees(5.0 / r_d)
    # while the free fit alone, all it had before, does not see it
    free = estimate_gradient_adaptive(window, leader.pos_w_m, leader.t_s, params.fit,
                                      params.sensor.variance(window.value))
    assert not free.significant(params.mission.significance)


def test_eq_34_limits_airspeed_not_ground_speed():
    # Given a follower at v_min through the air, 4 m/s of tailwind carrying it at 14 m/s over
    # the ground (attitude along its path, the paper's airframe)
    limits = load_scenario(SCENARIOS / "paper.toml").vehicle
    v_min, wind = limits.v_min_mps, np.array([4.0, 0.0, 0.0])
    own = OwnState.flying(np.zeros((1, 3)), np.array([[v_min + 4.0, 0.0, 0.0]]), np.eye(3)[None],
                          wind, PaperRates())
    # its V is the airspeed, and a command to slow down is refused (already at v_min) ...
    assert own.speed_mps[0] == pytest.approx(v_min)
    body = body_rate_commands(own.R_vn, own.speed_mps, np.array([[-5.0, 0.0, 0.0]]), limits, 0.04,
                              1.0)
    assert body.vdot_mps2[0] == pytest.approx(0.0, abs=1e-12)
    # ... while one to turn is flown at the rate the airspeed gives: a_lat / V
    body = body_rate_commands(own.R_vn, own.speed_mps, np.array([[0.0, 2.0, 0.0]]), limits, 0.04,
                              1.0)
    assert body.rates_rps[0, 2] == pytest.approx(2.0 / v_min)


def test_a_searching_pair_below_the_patch_observers_floor_follows_no_free_fit():
    """A pair flies two tracks, on which the free quadratic cannot tell the cross-track slope
    from the curvature; in the square's turns the tracks bend apart and the fit extrapolates:
    on the sweep's world 192 (seed 1) the pair searching for its second patch acquired slopes
    of 5-77 density units per m (its patches' steepest is 0.8) three times in 130 s. Where the
    density is below the patch observer's floor, a pair's gradient is unknown: it searches on.
    A lone searcher, whose weave spreads its track, keeps the free fit."""
    # Given a pair of paper-measured's triangle (the leader and its (-20, -20) slot) searching
    # 600 m from the patch it handed off, in a 90 deg turn of its square through sensor noise
    params = ControlParams.from_scenario(load_scenario(SCENARIOS / "paper-measured.toml"))
    held = mission.FoundPatch(FIRST, 1.2 * 100.0, 120.0, 3, 0.0)
    group = mission.GroupState(0, (1, 2), mission.Phase.SEARCH, cancelled=(held,))
    rng = np.random.default_rng(3)
    centre, radius, V = FIRST + np.array([600.0, 0.0, 0.0]), 80.0, 16.0
    window, dt = empty_window(params.fit.max_window_s, 4000), params.dt_s
    for k in range(int(6.0 / dt) + 1):
        t = k * dt
        b = V / radius * t
        lead = centre + radius * np.array([np.cos(b), np.sin(b), 0.0])
        fwd = np.array([-np.sin(b), np.cos(b), 0.0])
        right = np.array([np.cos(b), np.sin(b), 0.0])
        pos = np.stack([lead, lead - 20.0 * fwd - 20.0 * right])
        noise = rng.normal(0.0, float(params.sensor.variance(0.0)) ** 0.5, 2)
        window = add_samples(window, t, pos, noise, np.array([1, 2]))  # the cloud is 0 there
    leader = initial_leader(lead, b + np.pi / 2, 0.0, V, t)
    # When it estimates the gradient it follows
    est = group_gradient(group, leader, params, window)
    # Then the gradient is unknown
    assert np.all(np.isinf(est.stderr_w)) and not est.significant(params.mission.significance)
