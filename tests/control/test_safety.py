"""The safety layer (companion.control.safety) closed around the SITL's vehicle model: two
UAVs, or two groups of three, on collision courses at the same altitude never come closer than
d_s, measured at every physics step; the filter leaves Eq. (40)'s command alone when nothing is
at risk, treats a stale neighbour by its reachable set, says when it cannot keep d_s, and keeps
a searcher clear of a holder's circle."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import load_scenario
from companion.control.avoidance import min_pairwise_distance, neighbours_all_pairs
from companion.control.formation import FormationTarget
from companion.control.safety import Rings, filter_acceleration
from companion.control.speed_loop import SpeedLoopState
from companion.control.params import ControlParams
from companion.control.tick import Obstacles, OwnState, follower_tick
from sitl import vehicle_model

SCENARIOS = Path(__file__).resolve().parents[2] / "scripts" / "scenarios"
SCENARIO = load_scenario(SCENARIOS / "paper.toml")
PARAMS = ControlParams.from_scenario(SCENARIO)
VPARAMS = SCENARIO.vehicle
D_S = SCENARIO.safety.min_separation_m
SUBSTEPS = 4
"""Physics steps per control step here (the offline simulation takes 2): the separation is
measured at 100 Hz."""
TRIANGLE = np.array([[0.0, 0.0], [-20.0, -20.0], [-20.0, 20.0]])
"""The paper's formation offsets (forward, right), m."""


def unit(deg):
    return np.array([np.cos(np.radians(deg)), np.sin(np.radians(deg)), 0.0])


def right_of(deg):
    return np.array([-np.sin(np.radians(deg)), np.cos(np.radians(deg)), 0.0])


def fly(start_ned, heading_deg, speed, duration_s, params=PARAMS, target=None, rings=None):
    """Closed loop: every UAV flies Eq. (40) towards its own straight track (start + v t) through
    the filter; returns (min separation at the physics rate, per-tick positions, filter
    activations, unsafe ticks)."""
    start = np.asarray(start_ned, dtype=float)
    chi = np.radians(heading_deg)
    v = np.stack([np.cos(chi), np.sin(chi), np.zeros_like(chi)], -1) * np.asarray(speed)[:, None]
    state = vehicle_model.initial_state(start, chi, speed)
    speed_state = SpeedLoopState.initial(state.speed_mps)
    dt, n = params.dt_s, len(start)
    acc_prev = np.zeros((n, 3))
    min_sep, active, unsafe, track = min_pairwise_distance(start), 0, 0, []
    for k in range(int(round(duration_s / dt))):
        t = k * dt
        own = OwnState(state.pos_ned_m, state.vel_ned_mps, state.R_vn, state.speed_mps,
                       state.wind_ned_mps)
        tgt = target(t) if target else FormationTarget(start + v * t, v, np.zeros((n, 3)))
        obs = Obstacles(*neighbours_all_pairs(own.pos_ned_m, own.vel_ned_mps, acc_prev))
        cmd, speed_state = follower_tick(own, tgt, obs, speed_state, params,
                                         rings(t) if rings else None)
        acc_prev = cmd.acc_achieved_ned_mps2
        if cmd.safety is not None:
            active += int(cmd.safety.active.sum())
            unsafe += int(cmd.safety.unsafe.sum())
        command = vehicle_model.VehicleCommand(cmd.body.rates_rps, cmd.throttle)
        for _ in range(SUBSTEPS):
            state = vehicle_model.step(state, command, VPARAMS, dt / SUBSTEPS)
            min_sep = min(min_sep, min_pairwise_distance(state.pos_ned_m))
        track.append(state.pos_ned_m.copy())
    return min_sep, np.array(track), active, unsafe


def meeting(point, heading_deg, speed, time_s):
    """Starts that put UAVs flying heading_deg at speed at `point` at the same time."""
    return np.array([point - s * time_s * unit(h) for h, s in zip(heading_deg, speed)])


# --------------------------------------------------------------------------- two UAVs


V_MIN, V_MAX = VPARAMS.v_min_mps, VPARAMS.v_max_mps
SPEEDS = (V_MIN, 0.5 * (V_MIN + V_MAX), V_MAX)
"""The encounters are flown at the airframe's slowest, middle and fastest commanded speeds."""


@pytest.mark.parametrize("speed", SPEEDS)
@pytest.mark.parametrize("lateral_m", [0.0, 4.0])
def test_head_on_pair_never_comes_below_d_s(speed, lateral_m):
    # Given two UAVs on the same line (or 4 m apart), nose to nose, 12 s from meeting
    heading, v = np.array([0.0, 180.0]), np.array([speed, speed])
    start = meeting(np.zeros(3) + [0, 0, -100.0], heading, v, 12.0)
    start[1, 1] += lateral_m
    # When each flies Eq. (40) to its straight track through the filter
    sep, _, active, _ = fly(start, heading, v, 24.0)
    # Then they turn away in time: never closer than d_s at any physics step
    assert active > 0
    assert sep >= D_S, sep
    # and without the filter Eq. (40) alone lets them collide
    alone, _, _, _ = fly(start, heading, v, 24.0, replace(PARAMS, safety=None))
    assert alone < D_S


@pytest.mark.parametrize("angle_deg", [45.0, 90.0, 135.0])
@pytest.mark.parametrize("speeds", [(SPEEDS[1], SPEEDS[1]), (V_MIN, V_MAX)])
def test_crossing_pair_never_comes_below_d_s(angle_deg, speeds):
    heading, v = np.array([0.0, angle_deg]), np.array(speeds)
    start = meeting(np.array([0.0, 0.0, -100.0]), heading, v, 12.0)
    sep, _, _, _ = fly(start, heading, v, 24.0)
    assert sep >= D_S, sep


@pytest.mark.parametrize("speeds", [(V_MAX, V_MIN), (V_MAX, SPEEDS[1]), (SPEEDS[1], V_MIN)])
def test_overtaking_on_the_same_track_never_comes_below_d_s(speeds):
    # the faster one 60 m behind the slower, both on the same line
    heading, v = np.array([30.0, 30.0]), np.array(speeds)
    start = np.array([[0.0, 0.0, -100.0], [0.0, 0.0, -100.0]]) + np.outer([0.0, 60.0], unit(30.0))
    sep, _, _, _ = fly(start, heading, v, 30.0)
    assert sep >= D_S, sep


# --------------------------------------------------------------------------- two groups


def group_starts(centre, heading_deg, speed, time_s):
    """A triangle of three (the paper's offsets) whose leader reaches `centre` at time_s."""
    lead = centre - speed * time_s * unit(heading_deg)
    return np.array([lead + f * unit(heading_deg) + r * right_of(heading_deg) for f, r in TRIANGLE])


GROUP_MEETINGS = [
    (180.0, V_MIN),
    (180.0, SPEEDS[1]),
    (180.0, V_MAX),
    (135.0, V_MIN),
    (135.0, SPEEDS[1]),
    (135.0, V_MAX),
    (90.0, V_MIN),
    (90.0, SPEEDS[1]),
    (90.0, V_MAX),
    (45.0, V_MIN),
    (45.0, SPEEDS[1]),
    (45.0, V_MAX),
]
"""(angle between the groups' tracks, speed of both): head-on, crossing, at v_min, mid, v_max."""


@pytest.mark.parametrize("angle_deg,speed", GROUP_MEETINGS)
def test_two_groups_meeting_at_the_same_altitude_never_come_below_d_s(angle_deg, speed):
    # Given two triangles of three whose leaders meet at the same point and altitude, head-on
    # (180 deg) or crossing, both at the same speed
    centre = np.array([0.0, 0.0, -100.0])
    start = np.concatenate([group_starts(centre, 0.0, speed, 14.0),
                            group_starts(centre, angle_deg, speed, 14.0)])
    heading = np.array([0.0] * 3 + [angle_deg] * 3)
    # When every UAV flies Eq. (40) to its slot through the filter
    sep, _, _, _ = fly(start, heading, np.full(6, speed), 30.0)
    # Then no pair comes below d_s at any physics step
    assert sep >= D_S, sep


def test_a_slow_and_a_fast_group_crossing_never_come_below_d_s():
    centre = np.array([0.0, 0.0, -100.0])
    start = np.concatenate([group_starts(centre, 0.0, V_MIN, 14.0),
                            group_starts(centre, 90.0, V_MAX, 14.0)])
    heading = np.array([0.0] * 3 + [90.0] * 3)
    sep, _, _, _ = fly(start, heading, np.array([V_MIN] * 3 + [V_MAX] * 3), 30.0)
    assert sep >= D_S, sep


@pytest.mark.parametrize("slow,fast", [(V_MIN, V_MAX), (V_MIN, SPEEDS[1]), (SPEEDS[1], V_MAX)])
def test_a_faster_group_overtaking_a_slower_one_never_comes_below_d_s(slow, fast):
    # Given a group 70 m behind another on the same track, faster by (fast - slow)
    centre = np.array([0.0, 0.0, -100.0])
    lead, chase = group_starts(centre, 0.0, slow, 0.0), group_starts(centre, 0.0, fast, 0.0) - [70, 0, 0]
    # When it catches up and passes (150 m relative: the 70 m, both triangles' 20 m depth, and
    # 40 m beyond; at most 40 s)
    duration = min(40.0, 150.0 / (fast - slow))
    sep, _, _, _ = fly(np.concatenate([lead, chase]), np.zeros(6),
                       np.array([slow] * 3 + [fast] * 3), duration)
    assert sep >= D_S, sep


# --------------------------------------------------------------------------- the filter itself


def one(p, v, nb_p, nb_v, nb_a=None, reach=None, a_nom=(0.0, 0.0, 0.0), rings=None):
    """The filter for one follower flying level along v with neighbours nb_* (M, 3)."""
    p, v = np.asarray(p, float)[None], np.asarray(v, float)[None]
    speed = np.linalg.norm(v, axis=1)
    R = vehicle_model.initial_state(p, np.arctan2(v[:, 1], v[:, 0]), speed).R_vn
    nb_p = np.asarray(nb_p, float)[None]
    nb_a = np.zeros_like(nb_p) if nb_a is None else np.asarray(nb_a, float)[None]
    obs = Obstacles(nb_p, np.asarray(nb_v, float)[None], nb_a, np.ones(nb_p.shape[:2], bool),
                    None if reach is None else np.asarray(reach, float)[None])
    a = np.array(a_nom, float)[None]
    return a, filter_acceleration(p, v, R, speed, a, obs, PARAMS.safety, rings, PARAMS.dt_s)


def test_far_apart_the_nominal_command_is_returned_as_it_is():
    a, out = one([0, 0, -100], [16, 0, 0], [[0, 400, -100], [-300, 0, -100]], [[0, -16, 0], [16, 0, 0]],
                 a_nom=(0.3, -1.2, 0.1))
    assert out.acc_ned_mps2 is a  # the very array: bit for bit
    assert not out.active.any() and not out.unsafe.any()


def test_a_formation_flying_parallel_is_left_alone():
    # 28 m abeam, same velocity: Eq. (40) flies as if there were no filter
    a, out = one([0, 0, -100], [16, 0, 0], [[0, 28.3, -100], [-20, -20, -100]], [[16, 0, 0]] * 2,
                 a_nom=(0.1, 0.5, 0.0))
    assert out.acc_ned_mps2 is a


def pass_a_still_neighbour(reach_m, duration_s=20.0):
    """One UAV flying Eq. (40) along the north axis past a neighbour held still 150 m ahead and
    30 m to the east; its closest distance to the neighbour at the physics rate."""
    point = np.array([150.0, 30.0, -100.0])
    state = vehicle_model.initial_state(np.array([[0.0, 0.0, -100.0]]), np.zeros(1), np.array([16.0]))
    speed_state, dt, closest = SpeedLoopState.initial(state.speed_mps), PARAMS.dt_s, np.inf
    obs = Obstacles(point[None, None], np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), np.ones((1, 1), bool),
                    np.full((1, 1), reach_m))
    for k in range(int(duration_s / dt)):
        own = OwnState(state.pos_ned_m, state.vel_ned_mps, state.R_vn, state.speed_mps,
                       state.wind_ned_mps)
        tgt = FormationTarget(np.array([[16.0 * k * dt, 0.0, -100.0]]), np.array([[16.0, 0, 0]]), np.zeros((1, 3)))
        cmd, speed_state = follower_tick(own, tgt, obs, speed_state, PARAMS)
        command = vehicle_model.VehicleCommand(cmd.body.rates_rps, cmd.throttle)
        for _ in range(SUBSTEPS):
            state = vehicle_model.step(state, command, VPARAMS, dt / SUBSTEPS)
            closest = min(closest, float(np.linalg.norm(state.pos_ned_m[0] - point)))
    return closest


def test_a_stale_neighbour_is_avoided_by_its_reachable_set():
    # Given a neighbour known exactly, held still 30 m off the track: the UAV passes it at 30 m
    assert pass_a_still_neighbour(0.0) == pytest.approx(30.0, abs=0.5)
    # When its state is a second older than what was extrapolated, it may be anywhere within
    # v_max x 1 s of where it is held
    reach = PARAMS.limits.v_max_mps * 1.0
    # Then the UAV keeps d_s from that whole ball
    assert pass_a_still_neighbour(reach) >= reach + D_S


def test_when_no_command_keeps_d_s_the_least_bad_one_is_taken_and_flagged():
    # two UAVs head-on at 25 m/s each, 20 m apart: nothing within the limits avoids a pass below d_s
    a, out = one([0, 0, -100], [25, 0, 0], [[20, 0, -100]], [[-25, 0, 0]])
    assert out.active[0] and out.unsafe[0]
    # the least bad: a turn at the rate limit (the largest lateral acceleration, V omega_max)
    lateral = np.hypot(*out.acc_ned_mps2[0, 1:])
    assert lateral == pytest.approx(25.0 * PARAMS.limits.omega_max_rps, rel=1e-6)
    assert out.closest_m[0] < D_S


# --------------------------------------------------------------------------- a holder's circle


def fly_across_a_holders_circle():
    """A holder circling r_d = 80 m clockwise around the origin at 16 m/s, and a searcher whose
    track runs straight through the circle's centre, flown 50 s (the track crosses the circle
    at 14-24 s and 26-36 s): (min separation at the physics rate, the searcher's distances
    from the centre per tick, filter activations, unsafe ticks)."""
    r_d, V = PARAMS.guidance.holding_radius_m, 16.0
    w = V / r_d
    centre = np.array([0.0, 0.0, -100.0])

    def targets(t):
        ang = 0.3 + w * t  # the holder's slot on the circle; the searcher's on its line
        holder_p = centre + r_d * np.array([np.cos(ang), np.sin(ang), 0.0])
        holder_v = V * np.array([-np.sin(ang), np.cos(ang), 0.0])
        holder_a = -w * w * r_d * np.array([np.cos(ang), np.sin(ang), 0.0])
        s_p = np.array([-300.0 + V * t, 10.0, -100.0])
        return FormationTarget(np.stack([holder_p, s_p]), np.stack([holder_v, [V, 0, 0]]),
                               np.stack([holder_a, np.zeros(3)]))

    def rings(t):
        return Rings(np.broadcast_to(centre, (2, 1, 3)), np.zeros((2, 1, 3)), np.full((2, 1), r_d),
                     np.array([[False], [True]]))

    t0 = targets(0.0)
    heading = np.degrees(np.arctan2(t0.vel_ned_mps[:, 1], t0.vel_ned_mps[:, 0]))
    sep, track, active, unsafe = fly(t0.pos_ned_m, heading, np.array([V, V]), 50.0, target=targets,
                                     rings=rings)
    return sep, np.hypot(track[:, 1, 0] - centre[0], track[:, 1, 1] - centre[1]), active, unsafe


def test_a_searcher_plans_around_a_holders_circle_instead_of_crossing_it():
    # Given a searcher whose slot runs straight through a holder's circle, and the holder on it
    sep, rho, active, unsafe = fly_across_a_holders_circle()
    # Then it flies around the circle by rule (the roundabout, 2 (d_s + margin) outside it),
    # never nearer the circle than the filter's wall, and the filter never has to act
    assert rho.min() >= PARAMS.guidance.holding_radius_m + D_S + PARAMS.safety.margin_m, rho.min()
    assert active == 0 and unsafe == 0
    # and keeps d_s from the holder
    assert sep >= D_S, sep
