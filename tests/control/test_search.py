"""Expanding-square search (companion/control/search.py): legs, turns, growing coverage."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cloudtrack.geometry import wrap_pi
from companion.control.search import ring_search, search_heading, start_search

V_MPS = 16.0
DT_S = 0.1


def fly(state, pos, n_steps, turn_rate_max_rps=None, chi=None):
    """A point that flies chi_d at V (instantly, or turning at a bounded rate).

    Returns the final state, the path (n_steps + 1, 3) and the leg starts seen along it.
    """
    path = [pos.copy()]
    starts = [state.leg_start_w_m.copy()]
    chi = state.heading_rad if chi is None else chi
    for _ in range(n_steps):
        state, chi_d = search_heading(state, pos)
        if turn_rate_max_rps is None:
            chi = chi_d
        else:
            err = wrap_pi(chi_d - chi)
            chi += float(np.clip(err, -turn_rate_max_rps * DT_S, turn_rate_max_rps * DT_S))
        pos = pos + V_MPS * DT_S * np.array([math.cos(chi), math.sin(chi), 0.0])
        path.append(pos.copy())
        if not np.array_equal(state.leg_start_w_m, starts[-1]):
            starts.append(state.leg_start_w_m.copy())
    return state, np.array(path), np.array(starts)


def test_legs_grow_L_L_2L_2L_3L_and_turn_clockwise_seen_from_above():
    # Given a search from the origin, first leg north, L = 100 m
    L = 100.0
    state = start_search(np.zeros(3), 0.0, L, t_s=0.0)
    # When a point flies the commanded headings exactly for seven legs
    n = int((L * (1 + 1 + 2 + 2 + 3 + 3 + 4)) / (V_MPS * DT_S)) + 5
    state, _, starts = fly(state, np.zeros(3), n)
    # Then the legs have lengths L, L, 2L, 2L, 3L, 3L (within one step of flight)
    legs = np.diff(starts, axis=0)
    lengths = np.linalg.norm(legs, axis=1)
    np.testing.assert_allclose(lengths[:6], L * np.array([1, 1, 2, 2, 3, 3]), atol=V_MPS * DT_S)
    # And they point north, east, south, west, north, east: +90 deg each turn (clockwise in NED)
    bearings = np.arctan2(legs[:6, 1], legs[:6, 0])
    expected = np.radians([0.0, 90.0, 180.0, 270.0, 0.0, 90.0])
    off_deg = [math.degrees(wrap_pi(b - e)) for b, e in zip(bearings, expected)]
    np.testing.assert_allclose(off_deg, 0.0, atol=1.0)


def test_heading_of_leg_k_is_heading0_plus_k_quarter_turns():
    state = start_search(np.array([5.0, -3.0, -100.0]), math.radians(30.0), 50.0, t_s=12.0)
    state, _, _ = fly(state, state.origin_w_m.copy(), 400)
    assert state.leg_index >= 4
    assert state.heading_rad == pytest.approx(wrap_pi(math.radians(30.0) + state.leg_index * math.pi / 2))
    assert state.t_start_s == 12.0


@pytest.mark.parametrize("turn_rate_max_rps", [None, 0.4])
def test_covered_area_grows_with_every_pair_of_legs(turn_rate_max_rps):
    # Given a search flown by a point that turns instantly, or at most 0.4 rad/s (a 40 m radius)
    state = start_search(np.zeros(3), math.radians(45.0), 150.0, t_s=0.0)
    state, path, starts = fly(state, np.zeros(3), 3000, turn_rate_max_rps)
    assert len(starts) >= 9
    # Then the area of the bounding box of the path flown by the end of legs 2, 4, 6, 8 grows
    # (rotated back into the pattern's own axes)
    c, s = math.cos(math.radians(45.0)), math.sin(math.radians(45.0))
    along = path[:, :2] @ np.array([[c, -s], [s, c]])
    areas = []
    for leg_end in starts[2:9:2]:
        k = int(np.argmin(np.linalg.norm(path - leg_end, axis=1)))
        box = along[: k + 1].max(axis=0) - along[: k + 1].min(axis=0)
        areas.append(box[0] * box[1])
    assert all(b > 1.5 * a for a, b in zip(areas, areas[1:])), areas
    # And the pattern stays centred near its origin (an expanding square, not a drift)
    centre = (along.max(axis=0) + along.min(axis=0)) / 2.0
    assert np.linalg.norm(centre) < 0.5 * np.sqrt(areas[-1])


@settings(max_examples=30, deadline=None)
@given(leg_m=st.floats(200.0, 500.0), rings=st.floats(0.7, 4.0), bearing=st.floats(-math.pi, math.pi),
       turn_rate_max_rps=st.sampled_from([None, 0.2]))
def test_a_square_joined_at_a_ring_goes_round_its_centre_from_there_outwards(leg_m, rings, bearing,
                                                                           turn_rate_max_rps):
    # Given a square about a centre, joined by a point r = rings sqrt(2) L out on any bearing
    centre = np.array([300.0, -700.0, -100.0])
    r = rings * math.sqrt(2.0) * leg_m
    pos = centre + r * np.array([math.cos(bearing), math.sin(bearing), 0.0])
    state = ring_search(centre, pos, leg_m, t_s=5.0)
    assert state.t_start_s == 5.0 and state.leg_length_m == leg_m
    # When the point flies two rings of it (turning at most 0.2 rad/s, or instantly)
    first, ring = state.leg_index, max(1, round(rings))
    n = int(1.2 * (16 * ring + 12) * leg_m / (V_MPS * DT_S))  # its legs 2 ring L ... (2 ring + 3) L
    state, path, _ = fly(state, pos, n, turn_rate_max_rps, chi=bearing)
    assert state.leg_index >= first + 8
    d = path[:, :2] - centre[:2]
    dist = np.hypot(d[:, 0], d[:, 1])
    # Then it goes twice round the centre, never nearer to it than a track inside where it
    # joined, nor than half a track, less a turn's radius where it turns (a leg begins where
    # the point is once it has made the last one good: a turn shifts the next leg's line by up
    # to its radius; tracks here at least 2.5 turn radii apart)
    turned = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    assert abs(turned[-1] - turned[0]) > 3.8 * math.pi
    radius = 0.0 if turn_rate_max_rps is None else V_MPS / turn_rate_max_rps
    a = r / math.sqrt(2.0)
    assert dist.min() > max(0.5 * leg_m, a - leg_m) - radius - 1e-6 * leg_m, (dist.min(), a)
    # And grows outwards: two rings on, its corner lies 2 sqrt(2) L beyond where it joined
    assert dist.max() > r + 2.0 * leg_m


def test_refuses_a_non_positive_leg():
    with pytest.raises(ValueError, match="leg length"):
        start_search(np.zeros(3), 0.0, 0.0, t_s=0.0)


def test_a_weaving_search_spreads_across_its_track_and_keeps_its_legs():
    # Given a lone searcher weaving 25 deg every 160 m, first leg east, L = 400 m
    weave, wavelength = math.radians(25.0), 160.0
    state = start_search(np.zeros(3), math.pi / 2, 400.0, 0.0, weave, wavelength)
    state, path, starts = fly(state, np.zeros(3), 700)
    assert len(starts) >= 2
    end = int(np.flatnonzero(np.all(path == starts[1], axis=1))[0])
    # Then it swings about +-weave * wavelength / 2 pi across the leg (north-south here)
    cross = path[:end, 0]
    assert cross.max() - cross.min() == pytest.approx(2 * weave * wavelength / (2 * math.pi), rel=0.1)
    assert abs(cross.max() + cross.min()) < 2.0  # centred on the leg's line
    # And the leg still ends after 400 m made good along it, turning to south
    assert starts[1][1] == pytest.approx(400.0, abs=V_MPS * DT_S)
    assert len(starts) >= 3
    np.testing.assert_allclose((starts[2] - starts[1])[:2], [-400.0, 0.0], atol=15.0)


def test_refuses_a_weave_of_90_degrees_or_more():
    with pytest.raises(ValueError, match="weave"):
        start_search(np.zeros(3), 0.0, 100.0, 0.0, math.pi / 2, 100.0)
