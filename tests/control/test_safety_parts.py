"""The safety layer's parts (companion/control/safety/): the cheap bound that skips a pair never
skips one the prediction would find at risk, and the roundabout rule binds only a searcher
whose way enters a holder's circle at its altitude."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import load_scenario
from companion.control.safety import Rings, SafetyParams
from companion.control.safety import one
from companion.control.safety.prediction import Grid, chord_min_distance, horizon_times, motion
from companion.control.safety.roundabout import route_around_rings
from companion.control.allocation import body_rate_command_one
from companion.control.params import ControlParams
from companion.control.tick import Obstacles
from sitl import vehicle_model

SCENARIO = load_scenario(Path(__file__).resolve().parents[2] / "scripts" / "scenarios" / "paper.toml")
PARAMS = ControlParams.from_scenario(SCENARIO)
PRM, DT = PARAMS.safety, PARAMS.dt_s
KM_1E_12 = 1e-12 * 1e3
"""Positions here are up to a few hundred metres: two forms of the same arithmetic agree to
1e-12 of a kilometre (rounding only)."""


def random_pairs(rng, n_cases):
    """Seeded states of one follower and 9 neighbours within 150 m, at any heading and speed in
    [v_min, v_max], with accelerations up to a few m/s^2 (and some far beyond the limits)."""
    for _ in range(n_cases):
        chi, V = rng.uniform(-np.pi, np.pi, 1), rng.uniform(PRM.v_min_mps, PRM.v_max_mps, 1)
        own = vehicle_model.initial_state(np.array([[0.0, 0.0, -100.0]]), chi, V)
        nb_p = rng.normal(0.0, rng.choice([20.0, 60.0, 150.0]), (1, 9, 3))
        nb_p[..., 2] = -100.0 + rng.normal(0.0, 3.0, (1, 9))
        nb_chi = rng.uniform(-np.pi, np.pi, (1, 9))
        nb_v = np.stack([np.cos(nb_chi), np.sin(nb_chi), 0 * nb_chi], -1) \
            * rng.uniform(PRM.v_min_mps, PRM.v_max_mps, (1, 9, 1))
        nb_a = rng.normal(0.0, rng.choice([0.1, 1.0, 5.0]), (1, 9, 3))
        a_nom = rng.normal(0.0, rng.choice([0.1, 1.0, 5.0, 50.0]), (1, 3))
        yield own, Obstacles(nb_p, nb_v, nb_a, np.ones((1, 9), bool)), a_nom


def screened(own, obs, a_nom):
    """one.screen of the follower of a random_pairs case."""
    a_own = [one.own_accel_bound(a_nom[0].tolist(), float(own.speed_mps[0]), PRM, own.R_vn[0].tolist())]
    return one.screen(own.pos_ned_m, own.vel_ned_mps, own.speed_mps, a_own, obs.pos_ned_m,
                      obs.vel_ned_mps, obs.acc_ned_mps2, obs.valid, np.zeros((1, 9)), PRM, DT)


def test_a_pair_the_bound_clears_is_kept_clear_by_the_prediction_too():
    # Given 300 seeded encounters (2 700 pairs)
    rng = np.random.default_rng(11)
    cleared_total = 0
    for own, obs, a_nom in random_pairs(rng, 300):
        a0 = np.array(one.limited(own.R_vn[0].tolist(), float(own.speed_mps[0]), a_nom[0].tolist(), PRM))
        # (the bound on the own acceleration holds)
        assert np.linalg.norm(a0) <= one.own_accel_bound(a_nom[0].tolist(), float(own.speed_mps[0]), PRM,
                                                         own.R_vn[0].tolist()) + 1e-12
        sc = screened(own, obs, a_nom)
        if not sc.any_near[0]:  # nobody within the gate
            continue
        # When the bound clears a near pair
        cleared = sc.near[0] & ~sc.check[0]
        # Then the predicted paths (the nominal command for a period, then held) keep it clear
        t = horizon_times(PRM, DT, True)
        p1 = own.pos_ned_m + (own.vel_ned_mps + 0.5 * a0 * DT) * DT
        mine = motion(p1, own.vel_ned_mps + a0 * DT, a0[None], horizon_times(PRM), PRM)
        theirs = motion(obs.pos_ned_m, obs.vel_ned_mps, obs.acc_ned_mps2, t, PRM)
        sep = chord_min_distance(theirs[..., 1:, :] - mine[:, None])[0]
        assert (sep[cleared] >= sc.threshold_m[0][cleared]).all()
        cleared_total += int(cleared.sum())
    # and it clears a good share of them (else it would be no use)
    assert cleared_total > 0.3 * 2700


def test_the_compiled_check_predicts_the_paths_of_the_vectorised_one():
    # Given 300 seeded encounters, each follower's nominal command and its neighbours'
    rng = np.random.default_rng(12)
    grid = horizon_times(PRM, DT, True)
    for own, obs, a_nom in random_pairs(rng, 300):
        a0 = np.array(one.limited(own.R_vn[0].tolist(), float(own.speed_mps[0]), a_nom[0].tolist(), PRM))
        # When one follower's paths are predicted one by one, compiled (one.path, one.chord_min),
        # and all of them at once with numpy (prediction.motion, chord_min_distance)
        mine = one.path(own.pos_ned_m[0], own.vel_ned_mps[0], a0, grid.times_s, PRM)
        theirs = [one.path(p, v, a, grid.times_s, PRM) for p, v, a in zip(
            obs.pos_ned_m[0], obs.vel_ned_mps[0], obs.acc_ned_mps2[0])]
        paths = motion(np.concatenate([own.pos_ned_m[:, None], obs.pos_ned_m], 1),
                       np.concatenate([own.vel_ned_mps[:, None], obs.vel_ned_mps], 1),
                       np.concatenate([a0[None, None], obs.acc_ned_mps2], 1), grid, PRM)[0]
        # Then the two give the same paths and closest approaches
        np.testing.assert_allclose(np.array([mine] + theirs), paths, rtol=0, atol=KM_1E_12)
        np.testing.assert_allclose([one.chord_min(mine, q) for q in theirs],
                                   chord_min_distance(paths[1:] - paths[:1]), rtol=0, atol=KM_1E_12)


LAGGED = replace(SCENARIO.vehicle, speed_lag_s=0.5)
"""The paper's airframe with PX4's SIH plane's speed lag: the speed floor's tau e L = 1.36 s."""
PRM_LAGGED = SafetyParams.derive(SCENARIO.safety.min_separation_m, LAGGED, PARAMS.speed_loop, DT)


@pytest.mark.parametrize("speed", [PRM.v_min_mps - 2.0, PRM.v_min_mps - 0.3, PRM.v_min_mps,
                                   PRM.v_min_mps + 0.4, PRM.v_min_mps + 3.0, PRM.v_max_mps - 1.0])
def test_the_predicted_speed_is_the_speed_the_allocation_flies(speed):
    # Given a follower of an airframe with a speed lag flying straight at a speed below, at and
    # above v_min, asked along its path for brakes and pushes gentler and harder than the
    # allocation's speed floor
    prm = PRM_LAGGED
    assert prm.floor_tau_s > DT
    grid = Grid.of(np.linspace(0.0, prm.horizon_s, 401))  # fine: the trapezoid's error is nil
    for a_t in (-1.2, -0.5, -0.1, 0.0, 0.2, 0.8):
        # When its path is predicted (vectorised and compiled) under that acceleration held
        p0, v0, a = np.zeros(3), np.array([speed, 0.0, 0.0]), np.array([a_t, 0.0, 0.0])
        ahead = motion(p0, v0, a, grid, prm)[:, 0]
        compiled = one.path(p0, v0, a, grid.times_s, prm)[:, 0]
        # Then it is where the allocation's own dV/dt (Eq. 34 with its speed floor, the speed
        # loop's tau) takes it, integrated finely: the filter predicts the speed that is flown
        V, x, flown = speed, 0.0, [0.0]
        R = np.eye(3)
        for t0, t1 in zip(grid.times_s[:-1], grid.times_s[1:]):
            h = (t1 - t0) / 8.0
            for _ in range(8):
                vdot, _, _ = body_rate_command_one(R, V, a, LAGGED, h, PARAMS.speed_loop.tau_s)
                x, V = x + h * (V + 0.5 * h * vdot), V + h * vdot
            flown.append(x)
        np.testing.assert_allclose(ahead, flown, rtol=0, atol=1e-3)
        np.testing.assert_allclose(compiled, ahead, rtol=0, atol=KM_1E_12)


# --------------------------------------------------------------------------- the roundabout


def searcher_towards(centre_down_m, target_north_m=300.0):
    """A searcher 200 m south of a holder's circle (r_d 80 m about the origin, at 100 m
    altitude), flying north at 16 m/s to a slot straight across the circle; its command with
    the rule applied, and Eq. (40)'s own (a small pull to the right)."""
    p = np.array([[-200.0, 0.0, -100.0]])
    v = np.array([[16.0, 0.0, 0.0]])
    a = np.array([[0.0, 0.3, 0.0]])
    rings = Rings(np.array([[[0.0, 0.0, centre_down_m]]]), np.zeros((1, 1, 3)), np.full((1, 1), 80.0),
                  np.ones((1, 1), bool))
    target = np.array([[target_north_m, 0.0, -100.0]])
    return a, route_around_rings(p, v, np.array([16.0]), target, v, a, rings, PRM)


def test_a_searcher_whose_way_crosses_a_holders_circle_turns_onto_its_clockwise_tangent():
    a, routed = searcher_towards(-100.0)
    # it turns left, so that the circle is on its right (the sense every holder flies)
    assert routed[0, 1] < 0.0
    # at most the rate limit, its along-track and vertical command kept
    assert abs(routed[0, 1]) <= 16.0 * PRM.omega_max_rps + 1e-9
    assert routed[0, 0] == a[0, 0] and routed[0, 2] == a[0, 2]


@pytest.mark.parametrize("centre_down_m", [-100.0 - 30.0, -100.0 + 30.0])
def test_a_searcher_at_another_altitude_band_is_not_routed(centre_down_m):
    # 30 m above or below the circle: more than 2 (d_s + margin) away, the ring does not bind
    a, routed = searcher_towards(centre_down_m)
    assert routed is a


def test_a_searcher_whose_way_stays_clear_of_the_circle_is_not_routed():
    # its slot 120 m short of the keep-out disc, ahead of it by less than a horizon's flight
    a, routed = searcher_towards(-100.0, target_north_m=-190.0)
    assert routed is a


def test_a_searcher_released_on_the_circle_and_leaving_it_is_not_routed():
    # just outside the holder's 80 m circle (inside the keep-out), its slot and the slot's way
    # leading away east: a searcher its group has just released; turning it onto the tangent
    # would keep it beside the holder
    p = np.array([[0.0, 90.0, -100.0]])
    v = np.array([[0.0, 16.0, 0.0]])
    a = np.array([[0.0, 0.0, 0.0]])
    rings = Rings(np.zeros((1, 1, 3)) + [0.0, 0.0, -100.0], np.zeros((1, 1, 3)),
                  np.full((1, 1), 80.0), np.ones((1, 1), bool))
    slot = np.array([[-20.0, 70.0, -100.0]])  # its slot behind the new leader, still near the circle
    routed = route_around_rings(p, v, np.array([16.0]), slot, v, a, rings, PRM)
    assert routed is a


# --------------------------------------------------------------------------- the vertical rule


def test_the_two_of_any_pair_are_told_opposite_vertical_senses():
    # Given 1000 seeded pairs of velocities (any heading, speeds in [v_min, v_max], head-on
    # along the cardinal axes among them)
    from companion.control.safety.candidates import vertical_sense
    rng = np.random.default_rng(13)
    chi = np.concatenate([rng.uniform(-np.pi, np.pi, (1000, 2)),
                          np.array([[0.0, np.pi], [0.5 * np.pi, -0.5 * np.pi]])])
    V = rng.uniform(PRM.v_min_mps, PRM.v_max_mps, chi.shape)
    v = np.stack([np.cos(chi), np.sin(chi), np.zeros_like(chi)], -1) * V[..., None]
    # When each of the two decides alone against the other
    mine, theirs = vertical_sense(v[:, 0], v[:, 1]), vertical_sense(v[:, 1], v[:, 0])
    # Then one climbs and the other descends
    assert set(np.unique(mine)) <= {-1.0, 1.0}
    np.testing.assert_array_equal(mine, -theirs)


# --------------------------------------------------------------------------- the flight path's room


def test_every_path_the_filter_predicts_for_itself_keeps_the_flight_path_within_its_limit():
    # Given 300 seeded followers at any flight path within the limit in their wings-level
    # velocity frames (a banked plane's, the coordinated encoder's), and nominal commands up to
    # far beyond the limits
    from companion.control.safety.candidates import candidates, path_room
    rng = np.random.default_rng(13)
    s_max = PRM.sin_path_max
    assert s_max == pytest.approx(np.sin(np.radians(SCENARIO.vehicle.flight_path_max_deg)))
    grid = horizon_times(PRM)
    for own, _, a_nom in random_pairs(rng, 300):
        gamma = rng.uniform(-1.0, 1.0) * np.arcsin(s_max)
        c, s = np.cos(gamma), np.sin(gamma)
        R = own.R_vn[0] @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        V = float(own.speed_mps[0])
        sense = np.array([rng.choice([-1.0, 1.0])])
        # When the filter limits the nominal command and makes its candidates
        a0 = np.array(one.limited(R.tolist(), V, a_nom[0].tolist(), PRM))
        cand = candidates(R[None], np.array([V]), a0[None], sense, PRM)[0]
        # Then its two forms of the room agree, in any frame (rolled too: the paper encoder's)
        a_y = rng.uniform(-1.0, 1.0, 5) * PRM.omega_max_rps * V
        cr, sr = np.cos(roll := rng.uniform(-0.6, 0.6)), np.sin(roll)
        for Rr in (R, R @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])):
            lo, hi = path_room(Rr[None], np.array([V]), a_y[None], PRM)
            np.testing.assert_allclose(np.array([one.path_room(Rr.tolist(), V, y, PRM) for y in a_y]).T,
                                       np.concatenate([lo, hi]), rtol=1e-12, atol=1e-12)
        # and each of those commands, held over the horizon, keeps the path inside +-gamma_max
        # (and within the rate limit)
        acc = np.concatenate([a0[None], cand])
        paths = motion(np.zeros((len(acc), 3)), np.broadcast_to(V * R[:, 0], (len(acc), 3)), acc,
                       grid, PRM)
        vel = np.diff(paths, axis=1)
        sin_path = -vel[..., 2] / np.linalg.norm(vel, axis=-1)
        assert np.abs(sin_path).max() <= s_max + 1e-9
        a_perp = acc - (acc @ R[:, 0])[:, None] * R[:, 0]
        assert (np.linalg.norm(a_perp, axis=-1) <= PRM.omega_max_rps * V * (1 + 1e-12)).all()
