"""A tick out of what an autopilot streams: each position with the newest attitude, aligned."""

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.vehicle.telemetry import (ATTITUDE_BOUND_INTERVALS, JUMP_CONFIRM_S,
                                         TelemetryLimits, TickAssembler, align_attitude)

SQ = 0.5 ** 0.5


def attitude(t_ms, q=(SQ, 0.0, 0.0, SQ), rates=(0.0, 0.0, 0.0)):
    return mavlink.MAVLink_attitude_quaternion_message(t_ms, *q, *rates)


def position(t_ms, vy=16.0):
    return mavlink.MAVLink_local_position_ned_message(t_ms, 1.0, 2.0, -100.0, 0.0, vy, 0.0)


def msgs(t_ms):
    return [attitude(t_ms), position(t_ms)]


def add_all(a, ms, now_s=0.0):
    """The last sample the messages complete, heard at wall time now_s, if any."""
    out = None
    for m in ms:
        out = a.add(m, now_s) or out
    return out


def test_a_position_with_the_attitude_of_its_stamp_is_a_tick_and_the_density_is_not_part_of_it():
    a = TickAssembler(attitude_interval_ms=20.0)
    assert a.add(attitude(1240), 0.0) is None
    assert a.add(mavlink.MAVLink_named_value_float_message(1240, b"PDENS", 3.0), 0.0) is None
    s = a.add(position(1240), 0.0)
    assert s.t_ms == 1240 and s.stamp_ms == 1240 and s.t_s == 1.24 and math.isnan(s.density)
    np.testing.assert_allclose(s.R_vn @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)  # heading east
    assert s.airspeed_mps(np.zeros(3)) == 16.0
    assert s.airspeed_mps(np.array([0.0, 4.0, 0.0])) == 12.0  # a tailwind of 4 m/s


def test_streams_at_rates_of_their_own_tick_on_every_position_with_the_newest_attitude():
    """PX4-like: attitude at 50 Hz, position at 30 Hz, stamped separately."""
    a = TickAssembler(attitude_interval_ms=20.0)
    events = sorted([(t, "a") for t in range(0, 1000, 20)] + [(t + 7, "p") for t in range(0, 990, 33)])
    ticks = [a.add(attitude(t) if k == "a" else position(t), 0.0) for t, k in events]
    stamps = [s.stamp_ms for s in ticks if s is not None]
    assert stamps == [t + 7 for t in range(0, 990, 33)], "one tick per position, none lost"
    assert a.rates.interval_ms("ATTITUDE_QUATERNION") == 20.0
    assert a.rates.interval_ms("LOCAL_POSITION_NED") == 33.0


def test_the_attitude_is_turned_on_by_its_body_rates_to_the_positions_stamp():
    a = TickAssembler(attitude_interval_ms=20.0)
    yaw_rate = 0.5
    a.add(attitude(1000, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, yaw_rate)), 0.0)
    s = a.add(position(1030), 0.0)
    heading = math.atan2(s.R_vn[1, 0], s.R_vn[0, 0])
    assert math.isclose(heading, yaw_rate * 0.030, rel_tol=1e-9)
    q = align_attitude(np.array([1.0, 0, 0, 0]), np.array([0.1, -0.2, 0.3]), 0.0)
    assert q == (1.0, 0.0, 0.0, 0.0), "equal stamps: the attitude as it came"


def test_a_position_without_an_attitude_within_the_bound_is_no_tick():
    a = TickAssembler(attitude_interval_ms=20.0)
    bound = ATTITUDE_BOUND_INTERVALS * 20.0
    a.add(attitude(1000), 0.0)
    assert a.add(position(1000 + int(bound)), 0.0) is not None, "one attitude datagram lost"
    assert a.add(position(1001 + int(bound)), 0.0) is None and a.counters.no_attitude == 1
    assert TickAssembler().add(position(5), 0.0) is None, "no attitude at all"


def test_late_messages_are_dropped_and_a_reset_forgets():
    a = TickAssembler(attitude_interval_ms=20.0)
    assert add_all(a, msgs(40)).t_ms == 40
    assert a.add(position(20), 0.0) is None and a.counters.stale == 1
    a.reset()
    assert add_all(a, msgs(20)).t_ms == 20, "after a reset (vehicle restarted) old stamps count"


def test_mission_time_is_the_vehicles_stamp_less_the_offset_and_the_setpoint_keeps_the_stamp():
    a = TickAssembler(attitude_interval_ms=20.0, offset_ms=48_000)
    s = add_all(a, msgs(50_020))
    assert s.t_ms == 2_020 and s.stamp_ms == 50_020


LIMITS = TelemetryLimits.of(v_max_mps=25.0, link_timeout_s=3.0, time_rate=1.0)


def test_a_tick_with_a_non_finite_or_impossible_value_is_dropped_and_counted():
    a = TickAssembler(limits=LIMITS)
    assert add_all(a, msgs(20)) is not None
    assert add_all(a, [attitude(40), position(40, vy=float("nan"))]) is None
    assert a.counters.non_finite == 1
    assert add_all(a, [attitude(60), position(60, vy=51.0)]) is None and a.counters.out_of_range == 1
    skew = attitude(80, q=(1.0, 0.0, 0.0, 0.5))
    assert add_all(a, [skew, position(80)]) is None and a.counters.out_of_range == 2
    assert add_all(a, msgs(100)).t_ms == 100, "good ticks still flow"


def test_forged_ticks_stamped_far_ahead_never_move_the_clock_while_the_vehicle_feeds_it():
    a = TickAssembler(limits=LIMITS)
    assert add_all(a, msgs(20)).t_ms == 20
    assert add_all(a, msgs(0xFFFFFF00)) is None and a.counters.implausible_step == 1
    # a forger's timeline, ticks 20 ms apart as fast as it likes, for longer than JUMP_CONFIRM_S,
    # and the vehicle's own ticks between them at 50 Hz
    forged = 0x00FFFF00
    for i in range(1, int(3 * JUMP_CONFIRM_S / 0.02)):
        now_s = 0.02 * i
        for j in range(5):
            assert add_all(a, msgs(forged + 100 * i + 20 * j), now_s) is None
        t = 20 + 20 * i
        assert add_all(a, msgs(t), now_s).t_ms == t, "the real ticks are not stale"
    assert a.counters.stale == 0 and a.counters.clock_jumps == 0


def test_a_jump_of_the_vehicles_clock_is_taken_once_it_has_gone_on_alone_for_the_confirm_time():
    a = TickAssembler(limits=LIMITS)
    assert add_all(a, msgs(80)).t_ms == 80
    jump = 80 + LIMITS.max_step_ms + 1000
    n = int(JUMP_CONFIRM_S / 0.02)
    out = [add_all(a, msgs(jump + 20 * i), 0.02 * i) for i in range(n + 1)]
    assert out[:-1] == [None] * n, "not before the confirm time"
    assert out[-1].t_ms == jump + 20 * n and a.counters.clock_jumps == 1
    assert add_all(a, msgs(100)) is None and a.counters.stale == 2, "the old timeline is gone"
