"""One tick of telemetry out of its three messages."""

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.vehicle.telemetry import JUMP_CONFIRM_S, TelemetryLimits, TickAssembler

SQ = 0.5 ** 0.5


def msgs(t_ms, density=3.0):
    return [mavlink.MAVLink_attitude_quaternion_message(t_ms, SQ, 0.0, 0.0, SQ, 0, 0, 0),
            mavlink.MAVLink_local_position_ned_message(t_ms, 1.0, 2.0, -100.0, 0.0, 16.0, 0.0),
            mavlink.MAVLink_named_value_float_message(t_ms, b"PDENS", density)]


def test_three_messages_of_one_stamp_make_a_sample_in_any_order():
    a = TickAssembler()
    att, pos, dens = msgs(1240)
    assert a.add(dens, 0.0) is None and a.add(att, 0.0) is None
    s = a.add(pos, 0.0)
    assert s.time_boot_ms == 1240 and s.t_s == 1.24 and s.density == 3.0
    np.testing.assert_allclose(s.R_vn @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)  # heading east
    assert s.speed_mps == 16.0
    other = mavlink.MAVLink_named_value_float_message(1260, b"AIRSPD", 1.0)
    assert a.add(other, 0.0) is None, "another named value is not the sensor"


def test_a_lost_message_loses_its_tick_and_late_ones_are_dropped():
    a = TickAssembler()
    att, pos, _ = msgs(20)
    a.add(att, 0.0)
    a.add(pos, 0.0)
    for m in msgs(40)[:2]:
        assert a.add(m, 0.0) is None
    assert a.add(msgs(40)[2], 0.0).time_boot_ms == 40
    assert a.counters.superseded == 2
    assert all(a.add(m, 0.0) is None for m in msgs(20))
    assert a.counters.stale == 3


def test_a_window_joins_streams_stamped_apart_and_a_reset_forgets():
    a = TickAssembler(window_ms=10)
    att, _, _ = msgs(100)
    _, pos, dens = msgs(105)
    a.add(att, 0.0)
    a.add(pos, 0.0)
    assert a.add(dens, 0.0).time_boot_ms == 105
    a.reset()
    *_, last = [a.add(m, 0.0) for m in msgs(50)]
    assert last is not None and last.time_boot_ms == 50, "after a reset (vehicle restarted) old stamps count"


def add_all(a, ms, now_s=0.0):
    """The last sample the messages complete, heard at wall time now_s, if any."""
    out = None
    for m in ms:
        out = a.add(m, now_s) or out
    return out


LIMITS = TelemetryLimits.of(v_max_mps=25.0, link_timeout_s=3.0, time_rate=1.0)


def test_a_tick_with_a_non_finite_or_impossible_value_is_dropped_and_counted():
    a = TickAssembler(limits=LIMITS)
    assert add_all(a, msgs(20)) is not None
    att, pos, dens = msgs(40, density=float("nan"))
    assert add_all(a, [att, pos, dens]) is None and a.counters.non_finite == 1
    fast = mavlink.MAVLink_local_position_ned_message(60, 1.0, 2.0, -100.0, 0.0, 51.0, 0.0)
    assert add_all(a, [msgs(60)[0], fast, msgs(60)[2]]) is None and a.counters.out_of_range == 1
    skew = mavlink.MAVLink_attitude_quaternion_message(80, 1.0, 0.0, 0.0, 0.5, 0, 0, 0)
    assert add_all(a, [skew] + msgs(80)[1:]) is None and a.counters.out_of_range == 2
    assert add_all(a, msgs(100)).time_boot_ms == 100, "good ticks still flow"


def test_forged_ticks_stamped_far_ahead_never_move_the_clock_while_the_vehicle_feeds_it():
    a = TickAssembler(limits=LIMITS)
    assert add_all(a, msgs(20)).time_boot_ms == 20
    assert add_all(a, msgs(0xFFFFFF00)) is None and a.counters.implausible_step == 1
    # a forger's timeline, ticks 20 ms apart as fast as it likes, for longer than JUMP_CONFIRM_S,
    # and the vehicle's own ticks between them at 50 Hz
    forged = 0x00FFFF00
    for i in range(1, int(3 * JUMP_CONFIRM_S / 0.02)):
        now_s = 0.02 * i
        for j in range(5):
            assert add_all(a, msgs(forged + 100 * i + 20 * j), now_s) is None
        t = 20 + 20 * i
        assert add_all(a, msgs(t), now_s).time_boot_ms == t, "the real ticks are not stale"
    assert a.counters.stale == 0 and a.counters.clock_jumps == 0


def test_a_jump_of_the_vehicles_clock_is_taken_once_it_has_gone_on_alone_for_the_confirm_time():
    a = TickAssembler(limits=LIMITS)
    assert add_all(a, msgs(80)).time_boot_ms == 80
    jump = 80 + LIMITS.max_step_ms + 1000
    n = int(JUMP_CONFIRM_S / 0.02)
    out = [add_all(a, msgs(jump + 20 * i), 0.02 * i) for i in range(n + 1)]
    assert out[:-1] == [None] * n, "not before the confirm time"
    assert out[-1].time_boot_ms == jump + 20 * n and a.counters.clock_jumps == 1
    assert add_all(a, msgs(100)) is None and a.counters.stale == 3, "the old timeline is gone"
