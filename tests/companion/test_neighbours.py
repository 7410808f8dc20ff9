"""Neighbours on the bus and their age: fresh ones extrapolated, stale ones never used as if
fresh (held as fixed obstacles, not alive), old ones forgotten; only states from before the
tick count."""

from dataclasses import replace

import numpy as np
import pytest

from cloudtrack.scenario import VehicleConfig
from companion.swarm.neighbours import NeighbourLimits, NeighbourTable, Standing
from companion.swarm.wire import MemberState


def state(sysid, t_s, pos=(0.0, 0.0, -100.0), vel=(16.0, 0.0, 0.0), acc=(0.0, 1.0, 0.0)):
    return MemberState(sysid, int(round(t_s * 1000)), np.array(pos), np.array(vel), np.array(acc),
                       5.0, 1.0, 0, False)


def test_a_fresh_neighbour_is_where_its_state_and_commanded_acceleration_put_it_now():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0)
    table.add(state(2, 10.0), 10.0)
    o, log = table.update(10.5)
    assert o.sysid == (2,) and o.standing == (Standing.FRESH,) and o.age_s == pytest.approx([0.5])
    np.testing.assert_allclose(o.pos_ned_m, [[8.0, 0.125, -100.0]])  # p + v t + a t^2 / 2
    np.testing.assert_allclose(o.vel_ned_mps, [[16.0, 0.5, 0.0]])
    np.testing.assert_allclose(o.acc_ned_mps2, [[0.0, 1.0, 0.0]])
    assert log == ["neighbour 2: fresh (state 0.50 s old)"]
    assert table.alive(2, 10.5) and table.update(10.6)[1] == [], "a standing is logged once"


def test_a_stale_neighbour_is_a_fixed_obstacle_where_it_was_at_the_timeout_and_not_alive():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0)
    table.add(state(2, 10.0), 10.0)
    for t in (11.5, 14.0, 30.0):
        o, _ = table.update(t)
        assert o.standing == (Standing.STALE,)
        np.testing.assert_allclose(o.pos_ned_m, [[16.0, 0.5, -100.0]])  # extrapolated 1 s, no more
        np.testing.assert_array_equal(o.vel_ned_mps, 0.0)
        np.testing.assert_array_equal(o.acc_ned_mps2, 0.0)
        assert not table.alive(2, t)
    assert table.alive(1, 30.0), "this UAV itself is always alive"


def test_a_neighbour_silent_past_the_forget_time_is_dropped_and_comes_back_when_heard():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0, forget_s=5.0)
    table.add(state(2, 10.0), 10.0)
    table.update(11.5)
    obstacles, log = table.update(15.5)
    assert len(obstacles) == 0 and obstacles.pos_ned_m.shape == (0, 3)
    assert log == ["neighbour 2: forgotten after 5.5 s without a state"]
    table.add(state(2, 16.0), 16.0)
    o, log = table.update(16.02)
    assert o.standing == (Standing.FRESH,) and log[0].startswith("neighbour 2: fresh")


def test_only_states_stamped_before_the_tick_are_used_whatever_arrived_first():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0)
    table.add(state(2, 10.02, pos=(1.0, 0.0, 0.0)), 10.02)  # this tick's state arrived early
    table.add(state(2, 10.00, pos=(0.0, 0.0, 0.0)), 10.02)  # the tick before's, reordered
    assert table.latest_before(2, 10.02).time_boot_ms == 10000
    assert table.latest_before(2, 10.04).time_boot_ms == 10020
    assert table.late == 1
    table.add(state(1, 10.0), 10.0)
    assert table.latest_before(1, 11.0) is None, "its own echo is not a neighbour"
    assert table.offset_s(2) == 0.0, "one clock for all: the stamps are used as they are"
    assert [s.time_boot_ms for s in table.states_between(9999, 10030)] == [10000, 10020]


@pytest.mark.parametrize("skew_s", [0.5, -5.0])
def test_a_neighbour_with_a_clock_of_its_own_is_put_in_ours_and_stays_usable(skew_s):
    """Its clock ahead (stamps in our future: never 'before the tick') or behind by more than
    the timeout (never fresh): shifted by the offset its arrivals show, and logged once."""
    table = NeighbourTable(own_sysid=1, timeout_s=1.0)
    logs = []
    for k in range(100):
        t = 10.0 + 0.02 * k
        logs += table.add(state(2, t + skew_s), t)
        o, _ = table.update(t + 0.02)
        assert o.standing == (Standing.FRESH,) and o.age_s == pytest.approx([0.02])
    assert table.offset_s(2) == pytest.approx(-skew_s)
    assert logs == [f"neighbour 2: its clock is {skew_s:+.3f} s from ours; its times are shifted into ours"]


def test_a_neighbour_whose_time_jumps_back_once_its_old_timeline_is_silent_has_restarted():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0)
    table.add(state(2, 50.0), 50.0)
    assert table.add(state(2, 0.04), 50.02) == [] and table.implausible == 1, \
        "while its own states still arrive, a state stamped far back is no restart"
    log = table.add(state(2, 1.1), 51.1)
    assert log[0] == "neighbour 2: its time went back from 50.00 s to 1.10 s: it restarted"
    o, _ = table.update(51.12)
    assert o.standing == (Standing.FRESH,), "its new clock is put into ours"


def test_forged_states_stamped_far_back_never_wipe_a_live_neighbours_history():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0, limits=PAPER_LIMITS)
    for i in range(100):
        t = 10.0 + 0.02 * i
        table.add(state(2, t, pos=(16.0 * (t - 10.0), 0.0, -100.0)), t)
        assert table.add(state(2, t - 2.5, pos=(900.0, 50.0, -100.0)), t) == []
    assert table.implausible == 100 and table.offset_s(2) == 0.0
    assert table.latest_before(2, 12.0).pos_ned_m[0] == pytest.approx(16.0 * 1.98)


def test_fresh_and_stale_neighbours_come_as_rows_by_system_id_each_extrapolated_by_its_own_age():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0)
    table.add(state(3, 10.0, pos=(0.0, 50.0, -100.0)), 10.0)
    table.add(state(2, 8.5), 8.5)
    o, _ = table.update(10.5)
    assert o.sysid == (2, 3) and o.standing == (Standing.STALE, Standing.FRESH)
    np.testing.assert_allclose(o.age_s, [2.0, 0.5])
    np.testing.assert_allclose(o.pos_ned_m, [[16.0, 0.5, -100.0], [8.0, 50.125, -100.0]])
    np.testing.assert_allclose(o.vel_ned_mps, [[0.0, 0.0, 0.0], [16.0, 0.5, 0.0]])
    np.testing.assert_allclose(o.acc_ned_mps2, [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _updates(table, heard, late, ticks, prepare):
    """`update` at each tick after hearing heard[tick], then (after preparing the tick, when
    asked to) late[tick]; both lists of (state, arrival time)."""
    out = []
    for t in ticks:
        for s, t_arrival in heard.get(t, ()):
            table.add(s, t_arrival)
        if prepare:
            table.prepare(t)
        for s, t_arrival in late.get(t, ()):
            table.add(s, t_arrival)
        out.append(table.update(t))
    return out


def test_an_update_prepared_ahead_returns_exactly_what_the_update_alone_returns():
    # 2 goes stale and comes back; states arrive after a tick was prepared: one it uses
    # (11.48 at 11.5: the prepared evaluation is dropped), one it does not (12.02 at 12.02)
    heard = {10.02: [(state(2, 10.0), 10.0), (state(3, 10.0), 10.0)],
             12.0: [(state(2, 11.98, acc=(0.5, 0.0, 0.0)), 12.0)]}
    late = {11.5: [(state(3, 11.48, pos=(5.0, 0.0, -90.0)), 11.5)],
            12.02: [(state(3, 12.02), 12.02)]}
    ticks = [10.02, 11.5, 12.0, 12.02, 13.2]
    alone = _updates(NeighbourTable(1, 1.0), heard, late, ticks, prepare=False)
    prepared = _updates(NeighbourTable(1, 1.0), heard, late, ticks, prepare=True)
    assert [log for _, log in alone] == [log for _, log in prepared]
    assert any("stale" in line for _, log in alone for line in log)
    for (a, _), (p, _) in zip(alone, prepared):
        assert (a.sysid, a.standing) == (p.sysid, p.standing)
        for name in ("pos_ned_m", "vel_ned_mps", "acc_ned_mps2", "age_s"):
            np.testing.assert_array_equal(getattr(a, name), getattr(p, name))
    np.testing.assert_allclose(prepared[1][0].pos_ned_m[1], [5.32, 0.0002, -90.0])  # the late state


def test_an_update_at_another_time_than_prepared_is_evaluated_at_its_own():
    table = NeighbourTable(1, 1.0)
    table.add(state(2, 10.0), 10.0)
    table.prepare(10.02)
    o, log = table.update(10.5)
    assert o.age_s == pytest.approx([0.5]) and log == ["neighbour 2: fresh (state 0.50 s old)"]
    assert table.update(10.6)[1] == [], "a standing is logged once"


PAPER_LIMITS = NeighbourLimits.of(VehicleConfig())


def test_non_finite_too_fast_and_teleported_states_are_dropped_and_counted():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0, limits=PAPER_LIMITS)
    table.add(state(2, 10.0), 10.0)
    nan = state(2, 10.02, pos=(0.32, float("nan"), -100.0))
    table.add(nan, 10.02)
    assert table.non_finite == 1
    assert table.add(replace(state(2, 10.02), formation_error_m=float("inf")), 10.02) == []
    assert table.non_finite == 2, "an infinite formation error is no error at all"
    table.add(state(2, 10.02, pos=(0.32 + 1.0, 0.0, -100.0)), 10.02)  # 1 m off its own path
    table.add(state(2, 10.02, pos=(0.32, 0.0, -100.0), vel=(60.0, 0.0, 0.0)), 10.02)  # past 2 v_max
    assert table.implausible == 2
    table.add(state(2, 10.02, pos=(0.32, 0.0, -100.0)), 10.02)  # where it really flew
    assert table.latest_before(2, 10.03).t_s == 10.02 and table.implausible == 2
    assert table.add(replace(state(2, 10.04, pos=(0.64, 0.0, -100.0)), formation_error_m=float("nan")),
                     10.04) == [] and \
        table.latest_before(2, 10.05).t_s == 10.04, "NaN (flies no leader yet) is a state"


def test_a_sender_silent_past_the_timeout_starts_afresh_wherever_it_is():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0, limits=PAPER_LIMITS)
    table.add(state(2, 10.0), 10.0)
    table.add(state(2, 11.5, pos=(500.0, 0.0, -100.0)), 11.5)
    assert table.implausible == 0 and table.latest_before(2, 11.6).pos_ned_m[0] == 500.0


def test_a_dead_neighbour_is_avoided_where_its_failsafe_loiter_puts_it_and_never_forgotten():
    table = NeighbourTable(own_sysid=1, timeout_s=1.0, loiter_radius_m=100.0, failsafe_s=0.5)
    table.add(state(2, 10.0, acc=(0.0, 0.0, 0.0)), 10.0)  # flying north at 16 m/s
    o, _ = table.update(10.5)
    np.testing.assert_allclose(o.pos_ned_m, [[8.0, 0.0, -100.0]])  # on its last command
    quarter_s = 0.5 * np.pi * 100.0 / 16.0  # then a quarter of the right turn round (8, 100)
    o, _ = table.update(10.5 + quarter_s)
    assert o.standing == (Standing.STALE,)
    np.testing.assert_allclose(o.pos_ned_m, [[108.0, 100.0, -100.0]], atol=1e-9)
    np.testing.assert_allclose(o.vel_ned_mps, [[0.0, 16.0, 0.0]], atol=1e-9)  # heading east
    np.testing.assert_allclose(o.acc_ned_mps2, [[-2.56, 0.0, 0.0]], atol=1e-9)  # V^2 / R inwards
    o, _ = table.update(3600.0)
    assert o.standing == (Standing.STALE,), "an hour later it is still avoided"
    assert np.hypot(*(o.pos_ned_m[0, :2] - [8.0, 100.0])) == pytest.approx(100.0)


def test_in_a_wind_a_dead_neighbours_loiter_circles_through_the_air_and_drifts_with_it():
    wind = (0.0, 3.0, 0.0)
    table = NeighbourTable(own_sysid=1, timeout_s=1.0, loiter_radius_m=100.0, failsafe_s=0.5,
                           wind_ned_mps=wind)
    table.add(state(2, 10.0, vel=(16.0, 3.0, 0.0), acc=(0.0, 0.0, 0.0)), 10.0)  # 16 m/s north, air
    o, _ = table.update(10.5)
    np.testing.assert_allclose(o.pos_ned_m, [[8.0, 1.5, -100.0]])  # on its last command
    quarter_s = 0.5 * np.pi * 100.0 / 16.0  # a quarter of the right turn round (8, 101.5) in the air
    o, _ = table.update(10.5 + quarter_s)
    np.testing.assert_allclose(o.pos_ned_m, [[108.0, 101.5 + 3.0 * quarter_s, -100.0]], atol=1e-9)
    np.testing.assert_allclose(o.vel_ned_mps, [[0.0, 16.0 + 3.0, 0.0]], atol=1e-9)  # east, and the wind
    np.testing.assert_allclose(o.acc_ned_mps2, [[-2.56, 0.0, 0.0]], atol=1e-9)  # V^2 / R inwards


def test_a_clock_a_few_ms_ahead_is_shifted_once_and_stays_shifted_as_the_ticks_drift():
    """Three PX4 SITLs: a neighbour's clock 7 ms ahead, its 25 Hz ticks drifting against ours,
    so that the smallest apparent age (our tick minus its stamp) wanders about 0; the shift went
    off and on with it 187 times in 15 minutes."""
    table = NeighbourTable(own_sysid=1, timeout_s=1.0)
    logs, offsets = [], []  # offset_s after each of our ticks
    tick, ahead, latency = 0.04, 0.007, 0.002
    sent = 0
    for j in range(4000):
        t = 10.0 + tick * j  # our tick
        while True:  # its states sent by now (its ticks 0.1 % slower, stamped in its clock)
            t_sent = 10.0 + tick * 1.001 * sent
            if t_sent + latency > t:
                break
            logs += table.add(state(2, round(t_sent + ahead, 3)), t)
            sent += 1
        offsets.append(table.offset_s(2))
        o, _ = table.update(t + tick)
        assert o.standing == ((Standing.FRESH,) if sent else ())
    assert len(logs) == 1 and logs[0].startswith("neighbour 2: its clock is +0.00"), logs[:4]
    assert max(abs(o) for o in offsets) <= tick + ahead, "shifted by the smallest age only"
