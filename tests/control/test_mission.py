"""The mission state machine (companion/control/mission.py) on synthetic observations.

A leader "circles" a Gaussian patch of the real field model; the gradient is the field's own
(oracle_gradient) unless a test makes it insignificant on purpose.
"""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import GuidanceConfig, load_scenario
from companion.control.convergence import WINDOW_BINS
from companion.control.estimation import GradientEstimate, oracle_gradient
from companion.control.field import GaussianField
from companion.control.guidance import fly_heading, initial_leader, track_gradient
from companion.control.leader import LeaderState
from companion.control.params import ControlParams
from companion.control.mission import (
    FlyHeading,
    ForcedLeg,
    FoundPatch,
    GroupObservation,
    MissionParams,
    MissionParamsError,
    Phase,
    TrackGradient,
    altitude_se_m,
    initial_groups,
    leader_command,
    step_group,
)

R_D = 80.0
V = 16.0
DT = 0.1
CENTER = np.array([0.0, -200.0, -100.0])
FIELD = GaussianField(CENTER[None], np.array([100.0]), np.array([120.0]))


def params(**kw) -> MissionParams:
    base = dict(holder_policy="last", converge_time_s=40.0, converge_tol_m=5.0, cancel_scale=1.2,
                search_heading_deg=(), search_leg_m=300.0, significance=4.0, holding_radius_m=R_D)
    base.update(kw)
    return MissionParams(**base)


def leader_at(t, pos, chi) -> LeaderState:
    return LeaderState(t_s=t, pos_w_m=np.asarray(pos, dtype=float), chi=chi, gamma=0.0,
                       chi_dot=0.0, gamma_dot=0.0, speed_mps=V)


def circle_obs(t, radius=R_D, theta0=0.0, formation_error_m=0.0, drift_mps=0.0):
    """The leader at angle theta on a circle of `radius` around CENTER (which may drift along
    x), flying the circle clockwise seen from above; the field's exact gradient there."""
    theta = theta0 + V / radius * t
    center = CENTER + np.array([drift_mps * t, 0.0, 0.0])
    pos = center + radius * np.array([math.cos(theta), math.sin(theta), 0.0])
    field = GaussianField(center[None], FIELD.amplitudes, FIELD.sigmas_m)
    g = oracle_gradient(field, pos)
    return GroupObservation(t, leader_at(t, pos, theta + math.pi / 2), g, g.density, formation_error_m)


def insignificant_obs(t, pos, chi):
    g = GradientEstimate(np.array([1e-4, 0.0, 0.0]), np.full(3, 1.0), 30, True)
    return GroupObservation(t, leader_at(t, pos, chi), g, 0.01, 0.0)


def run(group, obs_at, p, t0=0.0, t1=100.0, requests=None):
    """Step `group` from t0 to t1 (DT) until it splits or holds; (groups, events, t_last)."""
    events = []
    requests = requests or {}
    t = t0
    while t <= t1 + 1e-9:
        step = step_group(group, obs_at(t), p, requests.get(round(t, 3)))
        events += step.events
        if len(step.groups) > 1 or step.groups[0].phase is Phase.HOLD:
            return step.groups, events, t
        group = step.groups[0]
        t = round(t + DT, 10)
    return (group,), events, t


def kinds(events):
    return [e.kind for e in events]


def converged_at(events) -> float:
    """When the group converged (the split follows once the leader heads the release heading)."""
    return next(e.t_s for e in events if e.kind == "converged")


def test_acquires_the_gradient_at_the_first_step_when_it_is_significant():
    (group,) = initial_groups(3)
    assert group.members == (1, 2, 3) and group.phase is Phase.SEARCH
    step = step_group(group, circle_obs(0.0), params())
    assert step.groups[0].phase is Phase.TRACK
    assert kinds(step.events) == ["gradient_acquired"]
    assert isinstance(leader_command(step.groups[0], circle_obs(0.0), params()), TrackGradient)


def test_converged_circle_hands_off_with_the_last_uav_as_holder():
    # Given a group of three on the holding circle of a patch (A 100, sigma 120)
    groups, events, t = run(initial_groups(3)[0], circle_obs, params())
    # Then it converges after converge_time_s ...
    converged = [e for e in events if e.kind == "converged"][0]
    assert 40.0 <= converged.t_s <= 40.0 + 2 * DT
    # ... and splits within one orbit, once the leader heads the release heading (the bearing of
    # approach: from where it acquired the gradient to the centre), so it leaves on the tangent
    approach = circle_obs(0.0).leader.pos_w_m
    release = math.atan2(*(CENTER - approach)[1::-1])
    assert converged.t_s <= t <= converged.t_s + 2 * math.pi * R_D / V
    chi = circle_obs(t).leader.chi
    assert abs(math.remainder(chi - release, 2 * math.pi)) <= math.radians(3.0)
    # the remaining (1, 2) first, the holder's group (3,)
    remaining, hold = groups
    assert kinds(events) == ["gradient_acquired", "converged", "handoff", "hold"]
    assert remaining.members == (1, 2) and remaining.phase is Phase.SEARCH
    assert remaining.group_id == 0 and remaining.releases == 1
    assert hold.members == (3,) and hold.phase is Phase.HOLD and hold.group_id == 3
    # And the found patch is the true one (Section 3.1, Eq. 23-24), held by UAV 3
    patch = hold.holding
    assert patch.holder == 3 and patch.t_found_s == pytest.approx(t)
    np.testing.assert_allclose(patch.center_w_m, CENTER, atol=1e-6)
    assert patch.amplitude == pytest.approx(100.0, rel=1e-6)
    assert patch.sigma_m == pytest.approx(120.0, rel=1e-6)
    # And the searchers subtract 1.2 times it
    (cancelled,) = remaining.cancelled
    assert cancelled.amplitude == pytest.approx(1.2 * patch.amplitude)
    np.testing.assert_allclose(cancelled.center_w_m, patch.center_w_m)
    assert events[2].uav == 3 and "UAV 3" in events[2].text


def test_holder_policy_first_keeps_the_formation_leader():
    (remaining, hold), _, _ = run(initial_groups(3)[0], circle_obs, params(holder_policy="first"))
    assert hold.members == (1,) and remaining.members == (2, 3)


def test_a_handoff_request_overrides_the_policy():
    # Given a mission script asking, long before convergence, that UAV 1 stays
    (remaining, hold), events, _ = run(initial_groups(3)[0], circle_obs, params(), requests={5.0: 1})
    # Then UAV 1 holds and the others search on
    assert hold.members == (1,) and hold.group_id == 1
    assert remaining.members == (2, 3)
    assert "handoff_refused" not in kinds(events)
    assert "requested" in [e for e in events if e.kind == "handoff"][0].text


def test_a_request_for_a_uav_outside_the_group_is_refused_and_the_mission_goes_on():
    (remaining, hold), events, _ = run(initial_groups(3)[0], circle_obs, params(), requests={5.0: 7})
    refused = [e for e in events if e.kind == "handoff_refused"]
    assert len(refused) == 1 and refused[0].uav == 7 and refused[0].t_s == pytest.approx(5.0)
    assert hold.members == (3,) and remaining.members == (1, 2)


def test_a_group_of_one_holds_itself():
    (group,) = initial_groups(1)
    groups, events, _ = run(group, circle_obs, params())
    assert len(groups) == 1
    (hold,) = groups
    assert hold.phase is Phase.HOLD and hold.members == (1,) and hold.group_id == 0
    assert kinds(events) == ["gradient_acquired", "converged", "hold"]
    # And it holds for good: it follows its gradient, ignores requests, never leaves
    later = circle_obs(500.0)
    step = step_group(hold, later, params(), handoff_request=1)
    assert step.groups == (hold,) and kinds(step.events) == ["handoff_refused"]
    cmd = leader_command(hold, later, params())
    np.testing.assert_allclose(cmd.grad_w, later.grad.grad_w)
    # And without a significant gradient it still circles its found maximum (Eq. 24's direction)
    blind = insignificant_obs(500.0, CENTER + np.array([R_D, 0.0, 0.0]), math.pi / 2)
    cmd = leader_command(hold, blind, params())
    assert isinstance(cmd, TrackGradient)
    np.testing.assert_allclose(cmd.grad_w / np.linalg.norm(cmd.grad_w), [-1.0, 0.0, 0.0], atol=1e-6)


def test_formation_error_restarts_the_convergence_clock():
    # Given a follower 6 m off its desired position (tolerance 5 m) until t = 20 s
    def obs(t):
        return circle_obs(t, formation_error_m=6.0 if t < 20.0 else 1.0)

    _, events, _ = run(initial_groups(3)[0], obs, params())
    assert 60.0 <= converged_at(events) <= 60.0 + 2 * DT


def test_a_flat_group_hands_off_on_its_horizontal_estimate_before_the_altitude_is_known():
    # Given a circling group whose gradient's vertical is never observed (a flat formation
    # whose lock-in has not filled its window, companion.control.weave), the maximum at the
    # leader's altitude
    def obs(t):
        o = circle_obs(t)
        blind = replace(o.grad, grad_w=np.array([*o.grad.grad_w[:2], 0.0]),
                        stderr_w=np.array([0.0, 0.0, math.inf]), vertical_observable=False)
        return replace(o, grad=blind)

    # Then it converges once the horizontal estimates agree for converge_time (40 s), as a
    # group that sees g_z does: the holder's own lock-in takes the altitude on its circle
    _, events, _ = run(initial_groups(3)[0], obs, params())
    assert converged_at(events) == pytest.approx(40.0, abs=2 * DT)
    found = next(e.patch for e in events if e.kind == "converged")
    assert np.linalg.norm(found.center_w_m - CENTER) < params().converge_tol_m


def test_a_moving_maximum_estimate_does_not_converge():
    # Given a patch whose estimate keeps moving at 0.5 m/s (the spread never settles)
    groups, events, _ = run(initial_groups(3)[0], lambda t: circle_obs(t, drift_mps=0.5), params(),
                            t1=120.0)
    assert len(groups) == 1 and groups[0].phase is Phase.TRACK
    assert "converged" not in kinds(events)


def test_the_window_of_estimates_stays_bounded():
    # 1000 steps at 100 Hz within one convergence stretch keep at most WINDOW_BINS + 1 bins
    group = initial_groups(3)[0]
    for k in range(1000):
        group = step_group(group, circle_obs(k * 0.01), params(converge_time_s=10.0)).groups[0]
    assert group.phase is Phase.TRACK and group.window.since_s == pytest.approx(0.01)
    assert WINDOW_BINS - 2 <= group.window.t_s.size <= WINDOW_BINS + 1


def test_noisy_estimates_of_a_fixed_maximum_converge():
    # Given maximum estimates scattered by 3.5 m (1-sigma per axis) around a fixed centre, as a
    # measured gradient gives them on the circle (the spread of single estimates exceeds 5 m)
    rng = np.random.default_rng(7)

    def noisy(t):
        obs = circle_obs(t)
        tangent = np.array([-math.sin(obs.leader.chi), math.cos(obs.leader.chi), 0.0])
        g = obs.grad.grad_w + np.linalg.norm(obs.grad.grad_w) * (3.5 / R_D) * rng.normal() * tangent
        return replace(obs, grad=replace(obs.grad, grad_w=g))

    groups, events, _ = run(initial_groups(3)[0], noisy, params(), t1=80.0)
    # Then the group still converges after converge_time_s, on the centre within a metre
    assert len(groups) == 2 and converged_at(events) == pytest.approx(40.0, abs=2 * DT)
    np.testing.assert_allclose(groups[1].holding.center_w_m, CENTER, atol=1.0)


def test_estimates_as_noisy_as_their_standard_error_says_converge():
    # Given a gradient read at snr 6 (3 % noise on a wide circle): its direction scatters by
    # about 1 / 6 rad, the estimates p_m by r_d / 6 = 13 m, bin means of correlated estimates
    # by several metres -- and the estimate says so through its standard error
    snr = 6.0

    def noisy(t):
        obs = circle_obs(t)
        g0 = obs.grad.grad_w
        along = np.array([math.cos(obs.leader.chi), math.sin(obs.leader.chi), 0.0])  # across grad
        # one direction error per 4 s (the fit's longest window: its samples share the error)
        err = np.random.default_rng([11, int(t / 4.0)]).normal() / snr
        se = np.full(3, np.linalg.norm(g0) / snr / math.sqrt(3.0))
        return replace(obs, grad=replace(obs.grad, grad_w=g0 + np.linalg.norm(g0) * err * along,
                                         stderr_w=se))

    groups, events, _ = run(initial_groups(3)[0], noisy, params(), t1=120.0)
    # Then the group converges (estimates within two standard errors agree), on the centre
    # within a fraction of the scatter of one estimate
    assert "converged" in kinds(events) and converged_at(events) < 60.0
    np.testing.assert_allclose(groups[1].holding.center_w_m, CENTER, atol=R_D / snr / 2)


def test_forced_leg_after_release_ignores_the_gradient_then_tracks():
    # Given a hand-off with a release heading of 90 deg (east) and the gradient significant
    p = params(search_heading_deg=(90.0,))
    (remaining, _), _, t = run(initial_groups(3)[0], circle_obs, p)
    leg = remaining.forced_leg
    assert leg.heading_rad == pytest.approx(math.pi / 2)
    assert leg.margin_m == pytest.approx(R_D + 120.0)
    # When the searchers fly east from the circle's north point
    start = CENTER + np.array([R_D, 0.0, 0.0])
    group = remaining
    for k in range(1, 400):
        pos = start + np.array([0.0, V * DT * k, 0.0])
        g = oracle_gradient(FIELD, pos)
        obs = GroupObservation(t + k * DT, leader_at(t + k * DT, pos, math.pi / 2), g, g.density, 0.0)
        step = step_group(group, obs, p)
        group = step.groups[0]
        east_of_center = pos[1] - CENTER[1]
        if east_of_center < R_D + 120.0:
            # Then until 200 m past the centre they stay on the leg, whatever the gradient says
            assert group.phase is Phase.SEARCH and step.events == ()
            assert leader_command(group, obs, p) == FlyHeading(math.pi / 2, 0.0)
        else:
            # And then they are released and follow the gradient again
            assert kinds(step.events) == ["released", "gradient_acquired"]
            assert group.phase is Phase.TRACK and group.forced_leg is None
            assert isinstance(leader_command(group, obs, p), TrackGradient)
            break
    else:
        pytest.fail("the forced leg never ended")


def test_release_heading_defaults_to_the_heading_of_approach():
    # Given a group that acquires the gradient 300 m south-west of the patch, then circles it
    p = params()
    approach_from = CENTER + 300.0 / math.sqrt(2) * np.array([-1.0, -1.0, 0.0])
    g0 = oracle_gradient(FIELD, approach_from)
    first = step_group(initial_groups(2)[0],
                       GroupObservation(0.0, leader_at(0.0, approach_from, math.pi / 4), g0, g0.density, 0.0), p)
    (remaining, hold), _, _ = run(first.groups[0], circle_obs, p, t0=DT)
    # Then the searchers leave north-east, the way they came
    assert math.degrees(remaining.forced_leg.heading_rad) == pytest.approx(45.0, abs=0.5)


def test_lost_gradient_falls_back_to_the_search_after_lost_time():
    # Given a tracking group whose gradient becomes insignificant at t = 10 s
    p = params(lost_time_s=10.0)
    group = step_group(initial_groups(3)[0], circle_obs(0.0), p).groups[0]
    pos, chi = np.array([500.0, 500.0, -100.0]), 0.3
    for k in range(1, 200):
        t = 10.0 + k * DT
        obs = insignificant_obs(t, pos, chi)
        step = step_group(group, obs, p)
        group = step.groups[0]
        if t - (10.0 + DT) < 10.0 - 1e-9:
            # Then it keeps tracking (holding its course) for lost_time_s
            assert group.phase is Phase.TRACK and step.events == ()
            assert leader_command(group, obs, p) == FlyHeading(chi, 0.0)
        else:
            # And then searches: an expanding square starting on its heading
            assert kinds(step.events) == ["gradient_lost"]
            assert group.phase is Phase.SEARCH and group.search.heading0_rad == pytest.approx(chi)
            assert leader_command(group, obs, p) == FlyHeading(group.search.heading_rad, 0.0)
            break
    else:
        pytest.fail("the gradient was never declared lost")


def test_a_brief_gradient_dropout_steers_for_the_latest_estimate_and_keeps_the_window():
    # Given a group tracking on the circle for 20 s, then 5 s without a significant gradient
    p = params()
    group = run(initial_groups(3)[0], circle_obs, p, t1=20.0)[0][0]
    since = group.window.since_s
    blind_pos = CENTER + np.array([0.0, R_D, 0.0])
    for k in range(50):
        obs = insignificant_obs(20.0 + DT + k * DT, blind_pos, math.pi)
        group = step_group(group, obs, p).groups[0]
        # Then it steers for its latest maximum estimate (the true centre here)
        cmd = leader_command(group, obs, p)
        np.testing.assert_allclose(cmd.grad_w / np.linalg.norm(cmd.grad_w), [0.0, -1.0, 0.0], atol=1e-6)
    # And when the gradient is back, convergence goes on from where it was: 40 s after t = 0
    assert group.phase is Phase.TRACK and group.window.since_s == since
    groups, events, _ = run(group, circle_obs, p, t0=25.0 + DT)
    assert len(groups) == 2 and converged_at(events) == pytest.approx(40.0, abs=2 * DT)


def test_search_flies_the_expanding_square_until_the_gradient_is_significant():
    p = params(search_leg_m=50.0)
    group = initial_groups(2)[0]
    pos, chi, headings = np.array([900.0, 900.0, -100.0]), 0.0, []
    for k in range(200):
        obs = insignificant_obs(k * DT, pos, chi)
        group = step_group(group, obs, p).groups[0]
        cmd = leader_command(group, obs, p)
        chi = cmd.chi_d_rad
        headings.append(round(math.degrees(chi)) % 360)
        pos = pos + V * DT * np.array([math.cos(chi), math.sin(chi), 0.0])
    assert group.phase is Phase.SEARCH
    assert list(dict.fromkeys(headings)) == [0, 90, 180, 270]
    g = oracle_gradient(FIELD, CENTER + np.array([100.0, 0.0, 0.0]))
    step = step_group(group, GroupObservation(20.0, leader_at(20.0, pos, chi), g, g.density, 0.0), p)
    assert step.groups[0].phase is Phase.TRACK and step.groups[0].search is None


@pytest.mark.parametrize("n_uav, weaves", [(1, True), (3, False)])
def test_a_lone_searcher_weaves_a_formation_flies_straight_legs(n_uav, weaves):
    # A lone UAV's samples along a straight line leave the cross-track gradient unknown
    p = params()
    group = initial_groups(n_uav)[0]
    pos, chi, headings = np.array([900.0, 900.0, -100.0]), 0.0, []
    for k in range(100):
        obs = insignificant_obs(k * DT, pos, chi)
        group = step_group(group, obs, p).groups[0]
        chi = leader_command(group, obs, p).chi_d_rad
        headings.append(math.degrees(chi))
        pos = pos + V * DT * np.array([math.cos(chi), math.sin(chi), 0.0])
    swing = max(headings) - min(headings)
    assert swing == pytest.approx(2 * p.lone_weave_deg, abs=1.0) if weaves else swing == 0.0


def test_a_lone_searchers_leader_swings_as_wide_as_its_observer_needs():
    # The weave is a heading command; the leader flies the heading loop's response to it
    # (Eq. 12 through the rate filter 16), which at the paper's weave passes 0.68 of the swing:
    # commanded 21.5 deg it swung 14.5 deg and its samples spread 5.4 m across the leg, not the
    # 2 e = 8 m the lone observer's floor asks for (mission_params.lone_weave), and the last
    # lone searcher of paper-measured.toml saw the third patch's gradient at almost no tick.
    # The swing is measured on the leader flown by fly_heading, over each whole weave period
    # of a long leg after the first; 5 %: the sin of Eq. (12) at the weave's 30 deg heading
    # error keeps 1 - a^2 / 8 = 97 % of the loop's linear gain (its describing function).
    scenario = load_scenario(Path(__file__).resolve().parents[2] / "scripts" / "scenarios"
                             / "paper-measured.toml")
    cp = ControlParams.from_scenario(scenario)
    p, e = replace(cp.mission, search_leg_m=3000.0), cp.fit.min_extent_m
    group, dt = initial_groups(1)[0], cp.dt_s
    leader = initial_leader(np.array([900.0, 900.0, -100.0]), 0.0, 0.0, cp.guidance.speed_mps, 0.0)
    track = []
    while leader.t_s < 150.0:
        obs = insignificant_obs(leader.t_s, leader.pos_w_m, leader.chi)
        group = step_group(group, replace(obs, leader=leader), p).groups[0]
        cmd = leader_command(group, replace(obs, leader=leader), p)
        leader = fly_heading(leader, cmd.chi_d_rad, cmd.gamma_d_rad, cp.guidance, dt)
        track.append(leader.pos_w_m[:2] - group.search.origin_w_m[:2])
    along, across = np.asarray(track).T
    periods = np.floor(along / p.weave_wavelength_m)
    spreads = [float(np.std(across[periods == k])) for k in range(1, int(periods.max()))]
    assert len(spreads) >= 8
    assert min(spreads) >= 0.95 * 2.0 * e, spreads


def test_params_from_the_paper_scenario_and_refused_values():
    sc = load_scenario("scripts/scenarios/paper.toml")
    p = MissionParams.from_config(sc.mission, sc.guidance)
    assert p.holding_radius_m == sc.guidance.holding_radius_m
    assert p.significance == sc.guidance.significance
    assert p.cancel_scale == sc.mission.cancel_scale and p.lost_time_s == 10.0
    with pytest.raises(MissionParamsError, match="holder_policy"):
        replace(p, holder_policy="middle")
    with pytest.raises(MissionParamsError, match="cancel_scale"):
        replace(p, cancel_scale=0.0)


# --------------------------------------------------------------------------- closed loop

C2 = np.array([200.0, 100.0, -100.0])
TWO_PATCHES = GaussianField(np.stack([CENTER, C2]), np.array([100.0, 100.0]), np.array([120.0, 120.0]))
GUIDANCE = GuidanceConfig(holding_radius_m=R_D, L1_m=80.0, L2_m=80.0, T_chi_s=0.5, T_gamma_s=0.5,
                          speed_mps=V)
ORBIT_S = 2 * math.pi * R_D / V


def fly_group(field0, p, at_handoff, t_end_s, stderr=None):
    """A two-UAV group from 250 m south-west of CENTER, closed through the real guidance on the
    oracle gradient of `field0` minus the group's cancelled patches (its standard error
    `stderr` when given, so that a slope fades into noise far from a patch as a measured one
    does). At the hand-off the searchers' group is replaced by `at_handoff(group)`. Returns the
    events."""
    leader = initial_leader(CENTER + 250.0 / math.sqrt(2) * np.array([-1.0, -1.0, 0.0]),
                            math.radians(45.0), 0.0, V, 0.0)
    group, events = initial_groups(2)[0], []
    for k in range(int(t_end_s / DT)):
        t = k * DT
        c = group.cancelled
        field = field0.with_patches(np.array([q.center_w_m for q in c]).reshape(-1, 3),
                                    [-q.amplitude for q in c], [q.sigma_m for q in c])
        g = oracle_gradient(field, leader.pos_w_m)
        if stderr is not None:
            g = replace(g, stderr_w=np.full(3, stderr))
        obs = GroupObservation(t, leader, g, g.density, 0.0)
        step = step_group(group, obs, p)
        events += step.events
        group = step.groups[0]
        if len(step.groups) == 2:
            group = at_handoff(group)
        if group.phase is Phase.HOLD:
            break
        cmd = leader_command(group, obs, p)
        if isinstance(cmd, TrackGradient):
            leader = track_gradient(leader, cmd.grad_w, GUIDANCE, DT)
        else:
            leader = fly_heading(leader, cmd.chi_d_rad, cmd.gamma_d_rad, GUIDANCE, DT)
    return events


def fly_mission(p, error_w_m, t_end_s=300.0):
    """fly_group on CENTER and C2, the cancelled patch's centre set at the hand-off to the true
    maximum + `error_w_m`: a maximum estimated that far off. Returns the converged events and
    all events."""
    def off(group):
        held = replace(group.cancelled[0], center_w_m=CENTER + error_w_m)
        return replace(group, cancelled=(held,), forced_leg=replace(group.forced_leg, center_w_m=held.center_w_m))
    events = fly_group(TWO_PATCHES, p, off, t_end_s)
    return [e for e in events if e.kind == "converged"], events


@pytest.mark.parametrize("k", range(6))
def test_released_searchers_leave_a_maximum_estimated_1m_off_and_reach_the_next(k):
    # Given the first maximum estimated 1 m off (in six directions) and the release at six
    # phases of the holding orbit (converge_time_s spread over one orbit)
    error = np.array([math.cos(k * math.pi / 3), math.sin(k * math.pi / 3), 0.0])
    p = params(converge_time_s=40.0 + k * ORBIT_S / 6)
    converged, events = fly_mission(p, error)
    # Then UAV 2 holds the first maximum
    assert len(converged) == 2, [e.text for e in events]
    first, second = converged[0].patch, converged[1].patch
    assert np.linalg.norm(first.center_w_m - CENTER) < 1.0 and first.holder == 2
    # And the searcher, cancelling 1.2x the estimate 1 m off, is not trapped: it converges on
    # the other maximum's circle and holds it
    assert np.linalg.norm(second.center_w_m - C2) < 2.0
    assert second.holder == 1
    assert kinds(events)[-2:] == ["converged", "hold"]


@pytest.mark.parametrize("members, sigmas_m, leg_m", [((1, 2, 3), (), 2 * 150.0 + 40.0),
                                                      ((1, 2), (140.0,), 2 * 150.0 + 20.0),
                                                      ((1,), (140.0,), 2 * 150.0),
                                                      ((1, 2), (250.0,), 2 * 150.0 + 20.0),
                                                      ((1,), (130.0, 250.0), 2 * 150.0)])
def test_the_search_spaces_its_tracks_by_the_narrowest_patch_width_and_the_groups_swath(
        members, sigmas_m, leg_m):
    """The expanding square's tracks lie L apart; L = 2 sigma + W (mission_params.search_spacing_m):
    sigma the narrowest patch width the search must not miss, the scenario's, whatever the
    widths found so far (spaced for wide found patches the square passed a narrow one in its
    flat tail; for estimates narrower than the scenario's it crawled), and W the cross-track
    width of the group's slots (the paper's triangle: 40 m; its pair 20 m; one UAV 0)."""
    # Given a scenario whose narrowest patch is 150 m wide, flown by the paper's triangle, and
    # a group of some of its UAVs that has handed off patches sigmas_m wide (or none)
    sc = load_scenario("scripts/scenarios/paper.toml")
    p = MissionParams.from_config(sc.mission, sc.guidance, sigma_m=150.0,
                                  offsets_l_m=sc.formation.offsets_l_m)
    found = tuple(FoundPatch(CENTER, 120.0, s, 3, 0.0) for s in sigmas_m)
    group = replace(initial_groups(3)[0], members=members, cancelled=found)
    # When it searches where the gradient is insignificant
    obs = insignificant_obs(0.0, np.array([900.0, 900.0, -100.0]), 0.0)
    group = step_group(group, obs, p).groups[0]
    # Then the first leg (and the tracks' spacing) is 2 sigma + W
    assert group.phase is Phase.SEARCH and group.search.leg_length_m == pytest.approx(leg_m)


def test_after_the_forced_leg_the_searchers_square_is_centred_on_the_found_patch():
    """The next patch lies some sigma from the found one in a direction nobody knows: the
    expanding square after a release rings the found centre (its first leg's progress counted
    from there), so its first ring, 2S wide, passes every direction within S of the centre;
    a square about the leg's end (r_d + sigma past the centre) left the far side of the found
    patch for its second ring."""
    # Given a pair of searchers released from a patch (sigma 120 m) found at CENTER, flying
    # their forced leg north from the holding circle, where no gradient stands out
    p = params(search_leg_m=None, search_sigma_m=120.0, slot_cross_m=(0.0, -20.0, 20.0))
    patch = FoundPatch(CENTER, 1.2 * 100.0, 120.0, 3, 0.0)
    group = replace(initial_groups(3)[0], members=(1, 2), cancelled=(patch,), releases=1,
                    forced_leg=ForcedLeg(0.0, CENTER, R_D + 120.0))
    pos, chi, path = CENTER + np.array([0.0, -R_D, 0.0]), 0.0, []
    # When they fly the leg and the search for five legs of it
    t, legs = 0.0, []
    while group.search is None or group.search.leg_index < 5:
        obs = insignificant_obs(t, pos, chi)
        group = step_group(group, obs, p).groups[0]
        chi = leader_command(group, obs, p).chi_d_rad
        pos, t = pos + V * DT * np.array([math.cos(chi), math.sin(chi), 0.0]), t + DT
        if group.search is not None:
            path.append(pos - CENTER)
            legs.append(group.search.leg_index)
    # Then the square's tracks (S = 2 x 120 + 20 m) ring the found centre: its first legs lie
    # S from it north and south, and the search goes (all but) once round it
    S = 2 * 120.0 + 20.0
    assert group.search.leg_length_m == pytest.approx(S)
    path, legs = np.array(path), np.array(legs)
    first_ring = path[legs < 4]
    assert first_ring[:, 0].max() == pytest.approx(S, abs=0.05 * S)
    assert first_ring[:, 0].min() == pytest.approx(-S, abs=0.05 * S)
    turned = np.unwrap(np.arctan2(path[:, 1], path[:, 0]))
    assert abs(turned[-1] - turned[0]) > 1.9 * math.pi


@pytest.mark.parametrize("bearing_deg, out_m", [(90.0, 900.0), (200.0, 1500.0), (-30.0, 500.0)])
def test_a_lead_lost_far_from_the_found_patch_leaves_the_square_ringing_that_patch(bearing_deg, out_m):
    """A group that tracked a lead (a tail, a residue) away from the patch it last found and lost
    it there joins the square about that patch at the ring it has reached (search.ring_search):
    its next ring goes round the found centre. A square begun at the leader (its first leg,
    along the bearing from the centre, already made good) rang the leader, and the far side of
    the patch waited for rings as wide as the leader was far out (robustness seed 1's world 9:
    two patches beyond its third never reached in 2 600 s)."""
    # Given a pair released from a patch (sigma 120 m) found at CENTER, which lost its lead
    # out_m from it
    p = params(search_leg_m=None, search_sigma_m=120.0, slot_cross_m=(0.0, -20.0, 20.0),
               lost_time_s=10.0)
    patch = FoundPatch(CENTER, 1.2 * 100.0, 120.0, 3, 0.0)
    group = replace(initial_groups(3)[0], members=(1, 2), cancelled=(patch,), releases=1,
                    phase=Phase.TRACK)
    b = math.radians(bearing_deg)
    pos, chi, t = CENTER + out_m * np.array([math.cos(b), math.sin(b), 0.0]), b, 0.0
    while group.phase is Phase.TRACK:
        group = step_group(group, insignificant_obs(t, pos, chi), p).groups[0]
        t += DT
    # When it searches for one ring of the square
    first, path = group.search.leg_index, []
    while group.search.leg_index < first + 4:
        obs = insignificant_obs(t, pos, chi)
        group = step_group(group, obs, p).groups[0]
        chi = leader_command(group, obs, p).chi_d_rad
        pos, t = pos + V * DT * np.array([math.cos(chi), math.sin(chi), 0.0]), t + DT
        path.append(pos - CENTER)
    # Then that ring goes once round the found centre, no nearer to it than a track (S) inside
    # the leader's r / sqrt(2) (the square's half-width, rounded to whole tracks: its centre
    # S / 2 either way off the patch's in each of its axes)
    S = 2 * 120.0 + 20.0
    path = np.array(path)
    turned = np.unwrap(np.arctan2(path[:, 1], path[:, 0]))
    assert abs(turned[-1] - turned[0]) > 1.9 * math.pi
    assert np.hypot(path[:, 0], path[:, 1]).min() > out_m / math.sqrt(2) - S


def test_a_found_centres_altitude_is_known_only_where_the_fit_observed_g_z():
    """Given a maximum estimate p_m = p_l + r_d grad / |grad| on the circle, when the fit
    observed g_z (a stacked formation), then the altitude's standard error is r_d se(g_z) /
    |grad| (the error of the vertical direction cosine); when it did not (a flat formation,
    whose p_m lies at its leader's altitude), it is unknown, so a holder does not take its
    leader's altitude for the maximum's."""
    stacked = GradientEstimate(np.array([0.15, 0.0, 0.01]), np.array([0.01, 0.01, 0.011]), 300, True)
    flat = GradientEstimate(np.array([0.15, 0.0, 0.0]), np.array([0.01, 0.01, math.inf]), 300, False)
    assert altitude_se_m(stacked, 117.0) == pytest.approx(117.0 * 0.011 / math.hypot(0.15, 0.01))
    assert math.isinf(altitude_se_m(flat, 117.0))


FAR = np.array([-250.0, 550.0, -100.0])
"""A second maximum 800 m from the first, outside the forced leg's line (north of it)."""


def fly_past_a_hole(amplitude_scale: float, stderr: float, t_end_s: float = 900.0):
    """fly_group on CENTER and FAR with a constant standard error `stderr`, the cancelled
    patch's amplitude scaled at the hand-off by `amplitude_scale`: a held patch's amplitude
    over-estimated. Returns the events."""
    field0 = GaussianField(np.stack([CENTER, FAR]), np.array([100.0, 100.0]), np.array([120.0, 120.0]))
    p = params(search_leg_m=None, search_sigma_m=120.0, slot_cross_m=(0.0, 20.0))

    def over(group):
        held = group.cancelled[0]
        return replace(group, cancelled=(replace(held, amplitude=held.amplitude * amplitude_scale),))
    return fly_group(field0, p, over, t_end_s, stderr)


@pytest.mark.parametrize("stderr", [0.002, 0.005])
def test_a_searcher_is_not_trapped_by_the_hole_an_over_estimated_held_patch_leaves(stderr):
    """A held patch cancelled by more than it holds (world 2 of the robustness sweep, seed 1:
    amplitude estimated 181 for a true 119.5, times cancel_scale 1.2) leaves a hole in the field
    the searchers follow, whose slope points away from the held centre. On the old rule the
    searchers took it for the next patch's gradient wherever it stood out of the noise, tracked
    outwards until it faded, lost it, began their square about the held patch again and were
    pushed out again: 11 acquisitions and 10 losses in 900 s, the second maximum never held.
    Where the followed field is not positive there is no maximum to find: the square goes on."""
    # Given a pair that holds CENTER and cancels it at 1.5x the amplitude it estimated
    events = fly_past_a_hole(1.5, stderr)
    # Then the remaining UAV holds the second maximum, FAR, as when the amplitude is exact
    converged = [e.patch for e in events if e.kind == "converged"]
    assert len(converged) == 2, [e.text for e in events]
    assert np.linalg.norm(converged[1].center_w_m - FAR) < 2.0
    exact = [e for e in fly_past_a_hole(1.0, stderr) if e.kind == "converged"]
    assert [e.t_s for e in events if e.kind == "converged"][1] == pytest.approx(exact[1].t_s)
    # And the hole's slope was never taken for a patch's: the gradient was acquired twice, at
    # the start and at FAR, and never lost
    assert kinds(events).count("gradient_acquired") == 2 and "gradient_lost" not in kinds(events)
