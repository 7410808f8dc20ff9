"""One tick of telemetry out of its three messages."""

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.vehicle.telemetry import TickAssembler

SQ = 0.5 ** 0.5


def msgs(t_ms, density=3.0):
    return [mavlink.MAVLink_attitude_quaternion_message(t_ms, SQ, 0.0, 0.0, SQ, 0, 0, 0),
            mavlink.MAVLink_local_position_ned_message(t_ms, 1.0, 2.0, -100.0, 0.0, 16.0, 0.0),
            mavlink.MAVLink_named_value_float_message(t_ms, b"PDENS", density)]


def test_three_messages_of_one_stamp_make_a_sample_in_any_order():
    a = TickAssembler()
    att, pos, dens = msgs(1240)
    assert a.add(dens) is None and a.add(att) is None
    s = a.add(pos)
    assert s.time_boot_ms == 1240 and s.t_s == 1.24 and s.density == 3.0
    np.testing.assert_allclose(s.R_vn @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)  # heading east
    assert s.speed_mps == 16.0
    other = mavlink.MAVLink_named_value_float_message(1260, b"AIRSPD", 1.0)
    assert a.add(other) is None, "another named value is not the sensor"


def test_a_lost_message_loses_its_tick_and_late_ones_are_dropped():
    a = TickAssembler()
    att, pos, _ = msgs(20)
    a.add(att)
    a.add(pos)
    for m in msgs(40)[:2]:
        assert a.add(m) is None
    assert a.add(msgs(40)[2]).time_boot_ms == 40
    assert a.counters.superseded == 2
    assert all(a.add(m) is None for m in msgs(20))
    assert a.counters.stale == 3


def test_a_window_joins_streams_stamped_apart_and_a_reset_forgets():
    a = TickAssembler(window_ms=10)
    att, _, _ = msgs(100)
    _, pos, dens = msgs(105)
    a.add(att)
    a.add(pos)
    assert a.add(dens).time_boot_ms == 105
    a.reset()
    *_, last = [a.add(m) for m in msgs(50)]
    assert last is not None and last.time_boot_ms == 50, "after a reset (vehicle restarted) old stamps count"
