"""The virtual leader's guidance, Eq. (11)-(26), alone and in closed loop with a particle field."""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cloudtrack.scenario import GuidanceConfig, load_scenario
from companion.control.estimation import estimate_gradient, oracle_gradient
from companion.control.fit_settings import DEFAULT_FORMATION_WINDOW_S
from companion.control.field import GaussianField
from companion.control.formation import desired_states
from companion.control.frames import WindFrame
from companion.control.leader import LeaderState
from companion.control.guidance import (
    UndefinedDirectionError,
    a_chi_circle,
    floor_gamma,
    fly_heading,
    initial_leader,
    leader_step,
    los_angles,
    maximum_estimate,
    patch_estimate,
    track_gradient,
)
from companion.control.sample_window import add_samples, empty_window

PAPER_TOML = Path(__file__).parents[2] / "scripts" / "scenarios" / "paper.toml"
PAPER = GuidanceConfig(holding_radius_m=80, L1_m=80, L2_m=80, T_chi_s=0.5, T_gamma_s=0.5, speed_mps=16)
DESIGN_2D = GuidanceConfig(holding_radius_m=60, L1_m=40, L2_m=40, T_chi_s=0.5, T_gamma_s=0.5, speed_mps=15)
TRIANGLE = np.array([[0.0, 0.0, 0.0], [-20.0, -20.0, 0.0], [-20.0, 20.0, 0.0]])
"""The paper's formation (Section 6): flat, so the vertical gradient is unobservable."""
PLUS = np.vstack([TRIANGLE, [[-20.0, 0.0, -12.0], [-20.0, 0.0, 12.0]]])
TILTED = TRIANGLE + [[0.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, -2.0]]
"""The triangle with its slots at +-2 m: three UAVs in a plane tilted 5.7 deg (issue 10, defect 1)."""
TWO_LEVELS = np.vstack([TRIANGLE, [[-20.0, 0.0, -15.0]]])
"""Four UAVs on two altitudes: g_z cannot be told from H_zz (issue 10, defect 1)."""
"""The triangle with a UAV above and one below: samples three altitudes, so the vertical too."""
WIND = WindFrame(np.eye(3), np.array([1.0, 0.5, 0.0]))


def _field(center_w, amplitude=100.0, sigma_m=120.0) -> GaussianField:
    return GaussianField(np.array([center_w], dtype=float), np.array([amplitude]), np.array([sigma_m]))


# --------------------------------------------------------------------------- parameters


def test_params_refuse_L1_beyond_twice_the_holding_radius():
    with pytest.raises(ValueError, match="L1 = 121 m exceeds 2 r_d = 120 m"):
        GuidanceConfig(holding_radius_m=60, L1_m=121, L2_m=40, T_chi_s=0.5, T_gamma_s=0.5, speed_mps=15)


def test_params_refuse_nonpositive_speed():
    with pytest.raises(ValueError, match="guidance.speed: must be > 0"):
        GuidanceConfig(holding_radius_m=60, L1_m=40, L2_m=40, T_chi_s=0.5, T_gamma_s=0.5, speed_mps=0)


def test_params_from_the_paper_scenario():
    params = load_scenario(PAPER_TOML).guidance
    assert params == PAPER
    assert math.degrees(params.phi_rad) == pytest.approx(30.0)


# --------------------------------------------------------------------------- Eq. (25)-(26)


@pytest.mark.parametrize("bearing_deg", [0.0, 60.0, 135.0, 180.0, -100.0, -30.0])
def test_eq25_lambda_is_the_bearing_from_the_maximum_in_every_quadrant(bearing_deg):
    b = math.radians(bearing_deg)
    leader_from_max = np.array([math.cos(b), math.sin(b), 0.0])
    lam, gamma_d = los_angles(-3.0 * leader_from_max)  # the gradient points at the maximum
    assert math.cos(lam - b) == pytest.approx(1.0)
    assert gamma_d == pytest.approx(0.0)


def test_eq26_climbs_to_a_maximum_above_and_descends_to_one_below():
    _, up = los_angles(np.array([1.0, 0.0, -1.0]))  # z down: the maximum is above
    _, down = los_angles(np.array([1.0, 0.0, 1.0]))
    assert up == pytest.approx(math.radians(45.0))
    assert down == pytest.approx(-math.radians(45.0))


def test_los_angles_refuse_a_zero_gradient():
    with pytest.raises(UndefinedDirectionError):
        los_angles(np.zeros(3))


# --------------------------------------------------------------------------- Eq. (13): the sign


def _radius_history(sign: float, heading_deg: float, params: GuidanceConfig, t_end_s: float, dt_s: float):
    """2-D leader flying Eq. (13) (times sign) around a maximum at the origin from 300 m."""
    leader = initial_leader(np.array([300.0, 0.0, 0.0]), math.radians(heading_deg), 0.0, params.speed_mps, 0.0)
    radii = []
    for _ in range(int(t_end_s / dt_s)):
        lam, _ = los_angles(-leader.pos_w_m)
        a = sign * a_chi_circle(leader.chi, lam, params)
        leader = leader_step(leader, float(a) / params.speed_mps, 0.0, params, dt_s)  # Eq. (15)
        radii.append(math.hypot(leader.pos_w_m[0], leader.pos_w_m[1]))
    return np.array(radii)


@pytest.mark.parametrize("heading_deg", [0.0, 90.0, 180.0, 270.0])
def test_eq13_printed_sign_spirals_away_corrected_sign_settles_on_r_d(heading_deg):
    dt = 0.05
    corrected = _radius_history(+1.0, heading_deg, DESIGN_2D, 200.0, dt)
    printed = _radius_history(-1.0, heading_deg, DESIGN_2D, 200.0, dt)
    last_30s = corrected[-int(30 / dt):]
    assert last_30s.mean() == pytest.approx(60.0, abs=0.5)  # DESIGN.md: 59.8 m
    assert np.ptp(last_30s) < 0.2
    assert printed[-1] > 900.0 and printed[-1] > printed[len(printed) // 2]


# --------------------------------------------------------------------------- the leader's motion


def test_eq20_leader_closes_its_circle_at_50_hz():
    V, R = 16.0, 80.0
    lap_s = 2 * math.pi * R / V
    n = 2 * round(lap_s / 0.04)  # even, so that step n / 2 is half a lap
    start = LeaderState(t_s=0.0, pos_w_m=np.array([0.0, -R, -100.0]), chi=0.0, gamma=0.0,
                        chi_dot=V / R, gamma_dot=0.0, speed_mps=V)
    leader = start
    for k in range(n):
        leader = leader_step(leader, V / R, 0.0, PAPER, lap_s / n)
        if k == n // 2 - 1:
            np.testing.assert_allclose(leader.pos_w_m, [0.0, R, -100.0], atol=1e-6)
    np.testing.assert_allclose(leader.pos_w_m, start.pos_w_m, atol=1e-6)
    assert leader.t_s == pytest.approx(lap_s)


def test_eq16_heading_rate_follows_its_reference_through_a_first_order_lag():
    leader = initial_leader(np.zeros(3), 0.0, 0.0, 16.0, 0.0)
    rate_r, dt = 0.2, 0.02
    for _ in range(round(PAPER.T_chi_s / dt)):
        leader = leader_step(leader, rate_r, 0.0, PAPER, dt)
    assert leader.chi_dot == pytest.approx(rate_r * (1 - math.exp(-1.0)), rel=1e-9)
    assert leader.chi_ddot == pytest.approx(-(leader.chi_dot - rate_r) / PAPER.T_chi_s)
    assert leader.chi == pytest.approx(rate_r * (PAPER.T_chi_s - PAPER.T_chi_s * (1 - math.exp(-1.0))))


def test_eq14_climb_levels_off_at_the_bound_and_speed_stays_constant():
    leader = initial_leader(np.zeros(3), 0.3, 0.0, 16.0, 0.0)
    for _ in range(500):
        before = leader.pos_w_m
        leader = fly_heading(leader, 0.3, math.radians(80.0), PAPER, 0.02)  # gamma_d clipped to 20 deg
        assert abs(leader.gamma) <= PAPER.gamma_max_rad
        assert np.linalg.norm(leader.pos_w_m - before) == pytest.approx(16.0 * 0.02, rel=1e-6)
    assert leader.gamma == pytest.approx(PAPER.gamma_max_rad, abs=0.01)


def test_leader_step_holds_gamma_at_its_bound_against_a_steeper_reference():
    leader = initial_leader(np.zeros(3), 0.0, 0.0, 16.0, 0.0)
    for _ in range(200):
        leader = leader_step(leader, 0.0, -1.0, PAPER, 0.02)  # diving at 1 rad/s
        assert leader.gamma >= -PAPER.gamma_max_rad
    assert leader.gamma == -PAPER.gamma_max_rad
    assert leader.gamma_dot == 0.0 and leader.gamma_ddot == 0.0


@settings(max_examples=60, deadline=None)
@given(speed=st.floats(10.0, 35.0), L2=st.floats(40.0, 250.0), T_gamma=st.floats(0.2, 2.0),
       gamma_max_deg=st.floats(10.0, 45.0), above=st.floats(0.0, 3.0), diving=st.booleans(),
       track=st.booleans())
def test_a_leader_led_down_levels_off_on_the_floor_and_never_passes_it(speed, L2, T_gamma,
                                                                         gamma_max_deg, above,
                                                                         diving, track):
    """Asked to dive at gamma_max (a heading's gamma_d, or a gradient pointing straight down
    at a maximum below the ground), from level flight at any height above the floor or from a
    dive at gamma_max begun where the floor's bound does not yet act (`above` times that
    height, 4 V tau gamma_max): the leader never goes below the floor, and settles on it
    within 8 T_a (T_a = 4 tau, the approach's time constant: 1e-3 of the way left)."""
    params = GuidanceConfig(holding_radius_m=max(80.0, L2 / 2.0), L1_m=80.0, L2_m=L2, T_chi_s=0.5,
                            T_gamma_s=T_gamma, speed_mps=speed, gamma_max_deg=gamma_max_deg)
    floor, dt = 50.0, 0.02
    tau = L2 / (2.0 * speed) + T_gamma
    reach = 4.0 * speed * tau * params.gamma_max_rad
    height = floor + (1.0 + above) * reach if diving else floor + above * reach
    leader = initial_leader(np.array([0.0, 0.0, -height]), 0.0,
                            -params.gamma_max_rad if diving else 0.0, speed, 0.0)
    down = np.array([0.0, 0.0, 1.0])
    lowest = math.inf
    settle_s = 8.0 * 4.0 * tau + (height - floor) / (speed * math.sin(params.gamma_max_rad))
    for _ in range(int(settle_s / dt)):
        leader = (track_gradient(leader, down, params, dt, 0.0, floor) if track else
                  fly_heading(leader, 0.0, -params.gamma_max_rad, params, dt, 0.0, floor))
        lowest = min(lowest, -float(leader.pos_w_m[2]))
    assert lowest >= floor - 1e-9
    assert -float(leader.pos_w_m[2]) - floor <= 1e-3 * max(height - floor, 1.0)


def test_the_floor_changes_nothing_where_it_is_out_of_reach():
    """Above 4 V tau gamma_max over the floor the bound is past -gamma_max: the same steps."""
    leader = initial_leader(np.array([0.0, 0.0, -300.0]), 0.0, -PAPER.gamma_max_rad, 16.0, 0.0)
    assert floor_gamma(leader, 100.0, PAPER) < -PAPER.gamma_max_rad
    free = bounded = leader
    for _ in range(100):
        free = fly_heading(free, 0.3, -1.0, PAPER, 0.02)
        bounded = fly_heading(bounded, 0.3, -1.0, PAPER, 0.02, 0.0, 100.0)
    assert np.array_equal(free.pos_w_m, bounded.pos_w_m) and free.gamma == bounded.gamma


@pytest.mark.parametrize("turn_deg", [90.0, -120.0, 180.0])
def test_eq12_fly_heading_settles_on_the_commanded_heading_even_for_a_reversal(turn_deg):
    leader = initial_leader(np.zeros(3), 0.0, 0.0, 16.0, 0.0)
    chi_d = math.radians(turn_deg)
    for _ in range(round(30 / 0.05)):
        leader = fly_heading(leader, chi_d, 0.0, PAPER, 0.05)
    assert math.cos(leader.chi - chi_d) == pytest.approx(1.0, abs=1e-6)


# --------------------------------------------------------------------------- Section 3.1


def test_maximum_estimate_recovers_the_centre_from_the_holding_circle():
    field = _field([30.0, -40.0, -100.0])
    bearings = np.linspace(0, 2 * math.pi, 7)
    on_circle = np.array([30.0, -40.0, -100.0]) + 80.0 * np.stack(
        [np.cos(bearings), np.sin(bearings), np.zeros(7)], -1
    )
    centres = maximum_estimate(on_circle, field.gradient(on_circle), 80.0)
    np.testing.assert_allclose(centres, np.tile([30.0, -40.0, -100.0], (7, 1)), atol=1e-9)


@pytest.mark.parametrize("amplitude, sigma", [(100.0, 120.0), (40.0, 60.0)])
def test_patch_estimate_recovers_amplitude_and_sigma_at_r_d(amplitude, sigma):
    field = _field([0.0, 0.0, 0.0], amplitude, sigma)
    at_r_d = np.array([[80.0, 0.0, 0.0], [0.0, -80.0, 0.0]])
    A, s = patch_estimate(field.density(at_r_d), field.gradient(at_r_d), 80.0)
    np.testing.assert_allclose(A, amplitude, rtol=1e-9)
    np.testing.assert_allclose(s, sigma, rtol=1e-9)


# --------------------------------------------------------------------------- closed loop


@dataclass(frozen=True)
class Flight:
    radius_m: np.ndarray
    """Horizontal distance of the leader from the maximum, per step."""
    alt_err_m: np.ndarray
    """Leader's z minus the maximum's z, per step."""
    followed: np.ndarray
    """Whether the step followed a significant gradient."""


def _fly(field, params, start_w, chi0, t_end_s, dt_s, offsets=None, noise_std=0.0, seed=0, z=3.0):
    """Leader guided by the oracle (offsets None) or by the formation's own samples.

    Formation: each follower sits exactly at its desired position from Eq. (8) (E1's
    formation.desired_states), measures the density there (plus noise), and the group's window
    feeds estimate_gradient at the leader. While the gradient is not significant at z the
    leader holds its heading and levels.
    """
    rng = np.random.default_rng(seed)
    leader = initial_leader(np.asarray(start_w, float), chi0, 0.0, params.speed_mps, 0.0)
    window = empty_window(DEFAULT_FORMATION_WINDOW_S, 1000)
    centre = field.centers_w_m[0]
    radius, alt, followed = [], [], []
    for _ in range(int(t_end_s / dt_s)):
        if offsets is None:
            est = oracle_gradient(field, leader.pos_w_m)
        else:
            pos_w = WIND.pos_from_ned(desired_states(leader, offsets, WIND).pos_ned_m, leader.t_s)
            measured = field.density(pos_w) + noise_std * rng.standard_normal(len(pos_w))
            window = add_samples(window, leader.t_s, pos_w, measured)
            est = estimate_gradient(window, leader.pos_w_m, leader.t_s)
        ok = est.significant(z)
        if ok:
            leader = track_gradient(leader, est.grad_w, params, dt_s)
        else:
            leader = fly_heading(leader, leader.chi, 0.0, params, dt_s)
        radius.append(math.hypot(*(leader.pos_w_m[:2] - centre[:2])))
        alt.append(leader.pos_w_m[2] - centre[2])
        followed.append(ok)
    return Flight(np.array(radius), np.array(alt), np.array(followed))


def _start_300m_out(centre, alt_offset_m):
    """300 m from the maximum, its bearing 0.3 rad; returns (position, heading 0.2 rad off the LOS)."""
    return np.asarray(centre) + [-300 * math.cos(0.3), -300 * math.sin(0.3), alt_offset_m], 0.5


@pytest.mark.parametrize(
    "params, sigma, start_m",
    [(PAPER, 120.0, 300.0), (GuidanceConfig(40, 30, 30, 0.5, 0.5, 12), 60.0, 150.0)],
    ids=["paper", "small"],
)
def test_closed_loop_oracle_gradient_settles_on_r_d_at_the_maximums_altitude(params, sigma, start_m):
    centre = [50.0, -200.0, -100.0]
    field = _field(centre, 100.0, sigma)
    start = np.array(centre) + [-start_m, 0.0, 40.0]  # 40 m below the maximum
    flight = _fly(field, params, start, 0.7, 150.0, 0.05)
    last = slice(-int(40 / 0.05), None)
    r_d = params.holding_radius_m
    assert np.all(np.abs(flight.radius_m[last] - r_d) < 0.02 * r_d)
    assert np.all(np.abs(flight.alt_err_m[last]) < 0.5)


@pytest.mark.parametrize("noise_std", [0.0, 0.5], ids=["noise-free", "noise-1pct"])
@pytest.mark.parametrize("offsets, alt_offset_m",
                         [(TRIANGLE, 0.0), (PLUS, 40.0), (TILTED, 0.0), (TWO_LEVELS, 0.0)],
                         ids=["triangle", "plus", "tilted", "two-levels"])
def test_closed_loop_formation_estimate_settles_on_r_d_from_300m(offsets, alt_offset_m, noise_std):
    centre = [0.0, -200.0, -100.0]
    field = _field(centre)  # paper.toml: A = 100, sigma = 120, noise 1 % of the peak
    start, chi0 = _start_300m_out(centre, alt_offset_m)
    flight = _fly(field, PAPER, start, chi0, 170.0, 0.04, offsets, noise_std, seed=1)
    last = slice(-int(40 / 0.04), None)
    assert np.all(np.abs(flight.radius_m[last] - 80.0) < 0.05 * 80.0)
    assert flight.followed[last].mean() > 0.95
    if offsets is PLUS:  # the vertical is observable: the leader reaches the maximum's altitude
        assert np.all(np.abs(flight.alt_err_m[last]) < 2.0)
    else:  # unobserved (flat, tilted, two levels): the leader keeps its altitude, here the maximum's
        assert np.all(np.abs(flight.alt_err_m) < 1.0)


def test_the_leaders_floor_is_the_lowest_slot_kept_at_min_altitude():
    """ControlParams' leader floor: [safety] min_altitude plus the formation's depth below its
    leader, a slot's offset down plus its distance along the track times sin gamma_max (the
    paper's triangle: 20 m behind, 10 + 20 sin 20 deg); and a scenario's own min_altitude."""
    from dataclasses import replace

    from companion.control.params import ControlParams

    paper = load_scenario(PAPER_TOML)
    g_max = paper.guidance.gamma_max_rad
    params = ControlParams.from_scenario(paper)
    assert params.leader_floor_m == pytest.approx(10.0 + 20.0 * math.sin(g_max), abs=1e-12)
    stacked = replace(paper, formation=replace(paper.formation, offsets_l_m=TILTED),
                      safety=replace(paper.safety, min_altitude_m=30.0))
    assert ControlParams.from_scenario(stacked).leader_floor_m == pytest.approx(
        30.0 + 2.0 + 20.0 * math.sin(g_max), abs=1e-12)
