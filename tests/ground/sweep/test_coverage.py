"""The sweep's duration from the way the mission flies: the expanding square's path to the next
patch after a hand-off (ground.sweep.coverage), against the square's geometry by hand."""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import parse_scenario
from cloudtrack.sensor import SensorNoise
from ground.sweep.coverage import square_reach_m, turn_overshoot_m, visibility_radius_m
from ground.sweep.spec import DurationSpec
from ground.sweep.worlds import derive_duration

PAPER_MEASURED = Path(__file__).resolve().parents[3] / "scripts" / "scenarios" / "paper-measured.toml"
DURATION = DurationSpec(travel_factor=1.5, orbits_per_maximum=3.0, forming_orbits=1.0, max_s=None)


def test_the_square_passes_a_patch_on_the_ring_of_its_chebyshev_distance():
    # legs L, L, 2L, 2L, ... from the centre, north first, turning clockwise (L = 100 m):
    # N 100, E 100, S 200, W 200, N 300, E 300 (1200 m), then S 400 along east = 200: the
    # track of ring 2 (Chebyshev distance 2L) that passes (-150, 200) comes within 10 m at
    # north = -140, 340 m down the leg
    path, where = square_reach_m(np.zeros(3), 0.0, np.zeros(3), 100.0, 0.0,
                                 np.array([-150.0, 200.0, 0.0]), 10.0)
    assert path == pytest.approx(1200.0 + 340.0, abs=1e-6)
    np.testing.assert_allclose(where[:2], [-140.0, 200.0], atol=1e-6)


def test_each_turn_sets_the_next_track_its_overshoot_farther_out():
    # with 20 m past each leg's end along it (the leader's turn), ring 2's south leg runs
    # along east = 220 and starts 6 overshoots later: 1200 + 6 x 20 m, then 220 + 140 m down
    path, where = square_reach_m(np.zeros(3), 0.0, np.zeros(3), 100.0, 20.0,
                                 np.array([-150.0, 220.0, 0.0]), 10.0)
    assert path == pytest.approx(1200.0 + 120.0 + 360.0, abs=1e-6)
    np.testing.assert_allclose(where[:2], [-140.0, 220.0], atol=1e-6)


def test_the_turn_overshoot_is_what_the_leader_flies():
    # guidance.fly_heading turning 90 deg at V 16, L1 80 (the paper's) ran 62.5 m on
    assert turn_overshoot_m(80.0) == pytest.approx(62.5, abs=1.0)


def test_a_patch_is_visible_where_its_density_stands_five_readings_clear():
    # P = 50 exp(-d^2 / sigma^2) = 5 noise_std: d = sigma sqrt(ln(50 / 5)); a counter of
    # volume v reads sqrt(P / v): P = 25 / v, d = sigma sqrt(ln(50 v / 25))
    gaussian = SensorNoise("gaussian", 1.0)
    assert visibility_radius_m(100.0, 100.0, gaussian) == pytest.approx(100.0 * math.sqrt(math.log(10.0)))
    counts = SensorNoise("counts", 0.0, sample_volume=4.0)
    assert visibility_radius_m(100.0, 100.0, counts) == pytest.approx(100.0 * math.sqrt(math.log(8.0)))
    assert visibility_radius_m(100.0, 100.0, SensorNoise("gaussian", 20.0)) == 0.0
    assert visibility_radius_m(100.0, 100.0, SensorNoise("gaussian", 0.0)) == math.inf


def _two_patch_world(second_ne):
    """paper-measured.toml's triangle (r_d 80 m, L1 80 m, V 16 m/s), no wind, noise_std 1,
    patches of A 100, sigma 100 at (0, 0) and `second_ne`, the starts about (-200, 0)."""
    data = tomllib.loads(PAPER_MEASURED.read_text())
    data["wind"]["velocity_ned"] = [0.0, 0.0, 0.0]
    data["sensor"]["noise_std"] = 1.0
    data["field"]["maximum"] = [
        {"position": [0.0, 0.0, -100.0], "amplitude": 100.0, "sigma": 100.0},
        {"position": [*second_ne, -100.0], "amplitude": 100.0, "sigma": 100.0}]
    for uav, start in zip(data["uav"], ([-200.0, -30.0], [-200.0, 30.0], [-230.0, 0.0])):
        uav["start_position"] = [*start, -100.0]
    return parse_scenario(data)


# the way there, by hand: the first patch 200 m north of the starts, straight, x 1.5
FIRST_M = 1.5 * 200.0
REACH_M = 100.0 * math.sqrt(math.log(10.0))  # 151.74 m: 50 exp(-d^2 / 100^2) = 5 x 1
ORBIT_S = 2.0 * math.pi * 80.0 / 16.0
PER_MAXIMUM_S = 40.0 + 3.0 * ORBIT_S  # converge_time + 3 orbits
FORMING_S = ORBIT_S  # closing_m = 0 below


def test_a_patch_behind_the_found_one_takes_the_squares_time_not_the_straight_tours():
    sc = _two_patch_world([-600.0, 0.0])
    duration, tour_m, path_m = derive_duration(DURATION, sc, np.array([-200.0, 0.0, -100.0]), 0.0)
    # Released heading north (the way it came), UAV 3 stays: UAVs 1, 2 (slots y 0, -20) fly
    # tracks L = 2 x 100 + 20 = 220 m apart. From the circle's west point (0, -80) the forced
    # leg runs r_d + sigma = 180 m north; the square about (0, 0) turns 62.83 m (pi L1 / 4)
    # past each leg's end. Leg 0 has 40 m left; then legs of 220, 440, 440, 660, 660, 880,
    # 880 (its track at north = -440 passes the patch 160 m off, beyond its reach), 1100,
    # 1100, 1320, each after a turn; leg 11 runs west along north = -660 (ring 3, the patch's
    # Chebyshev distance 600 = 2.7 L) from east = 580 + 62.83 and comes within the reach of
    # (-600, 0) at east = sqrt(151.74^2 - 60^2) = 139.39.
    turn = math.pi * 80.0 / 4.0
    square = 40.0 + 220.0 + 2 * 440.0 + 2 * 660.0 + 2 * 880.0 + 2 * 1100.0 + 1320.0 + 11 * turn
    square += 580.0 + turn - math.sqrt(REACH_M**2 - (660.0 - 600.0)**2)
    second = 180.0 + square + (REACH_M - 80.0)  # the forced leg, the square, the way in to r_d
    assert tour_m == pytest.approx(800.0)
    assert path_m == pytest.approx(FIRST_M + second, abs=0.05)
    expected = path_m / 16.0 + FORMING_S + 2 * PER_MAXIMUM_S
    assert duration == math.ceil(expected)
    # the straight tour allowed less than half: the search for the patch behind was cut short
    assert 1.5 * tour_m / 16.0 + FORMING_S + 2 * PER_MAXIMUM_S < 0.5 * duration


def test_a_patch_the_forced_leg_ends_in_sight_of_keeps_the_straight_tour():
    sc = _two_patch_world([300.0, -80.0])
    duration, tour_m, path_m = derive_duration(DURATION, sc, np.array([-200.0, 0.0, -100.0]), 0.0)
    # the forced leg ends at (180, -80), 120 m from the patch, within its reach: the square
    # flies nothing, the way in is 120 - 80 m; 300 + 180 + 40 < 1.5 (200 + 310.4)
    assert tour_m == pytest.approx(200.0 + math.hypot(300.0, 80.0))
    assert path_m == pytest.approx(1.5 * tour_m)
    assert duration == math.ceil(path_m / 16.0 + FORMING_S + 2 * PER_MAXIMUM_S)
