"""Fuzz of each of the daemon's ports with valid-but-hostile MAVLink (issue 13): well-formed
messages with NaN and infinite fields, huge and backward stamps, impossible values, forged ids,
teleporting and unknown neighbours, non-finite group broadcasts, interleaved with the real
traffic. One core in memory on explicit time (tests/companion/test_core's Bench), seeded: what
must hold is that no non-finite setpoint or bus state ever goes out and every real tick is
still answered with its setpoint."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.dialects import load
from companion.control import mission
from companion.control.guidance import initial_leader
from companion.swarm.wire import NO_GROUP, GroupBroadcast, MemberState, encode_group, encode_member
from ground.run.hostile import hostile_tick
from tests.companion.test_core import Bench, bus_states, tick

TRIO = Path("tests/companion/scenarios/trio.toml")
M = load()
TICKS = 300
"""12 s at 25 Hz: the mission starts (after 1 s of listening) and flies."""


def setpoints_finite(bench: Bench) -> bool:
    sps = bench.of("SET_ATTITUDE_TARGET")
    return all(math.isfinite(x) for sp in sps for x in (sp.body_roll_rate, sp.body_pitch_rate,
                                                        sp.body_yaw_rate, sp.thrust))


def test_the_vehicle_port_under_hostile_telemetry_answers_every_real_tick_with_a_finite_setpoint():
    rng = random.Random(13)
    b = Bench()
    b.up()
    forged_ids = [mavlink.MAVLink(None, srcSystem=1, srcComponent=2),
                  mavlink.MAVLink(None, srcSystem=7, srcComponent=1)]
    answered = []
    for k in range(1, TICKS + 1):
        t_ms = 20 * k
        b.got.clear()
        b.send(*tick(t_ms))
        answered.append([sp.time_boot_ms for sp in b.of("SET_ATTITUDE_TARGET")])
        for _ in range(rng.randint(1, 4)):
            b.send(*hostile_tick(mavlink, rng, t_ms))
        # plausible telemetry, stamped a tick ahead, but not from the autopilot's ids
        b.send(*tick(t_ms + 10), sender=forged_ids[k % 2])
        assert setpoints_finite(b)
    assert answered == [[20 * k] for k in range(1, TICKS + 1)], "every real tick, nothing else"
    c, core = b.core.feed.assembler.counters, b.core.counters
    assert c.non_finite > 0 and c.out_of_range > 0 and c.implausible_step > 0 and c.stale > 0
    assert c.clock_jumps == 0 and core.foreign_telemetry == 3 * TICKS
    assert core.nonfinite_setpoints == 0 and b.core.node is not None


def test_a_vehicle_at_a_standstill_gets_the_neutral_setpoint_not_a_crash():
    b = Bench()
    b.up()
    for t_ms in range(20, 2000, 20):
        b.send(*tick(t_ms))
    assert b.core.node.leader is not None, "flying the laws"
    b.got.clear()
    still = tick(2000)
    still[2] = mavlink.MAVLink_local_position_ned_message(2000, -118.0, -80.0, -100.0, 0.0, 0.0, 0.0)
    b.send(*still)  # V = 0: Eq. (33)'s B is singular there
    sp, = b.of("SET_ATTITUDE_TARGET")
    assert (sp.time_boot_ms, sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate) == (2000, 0, 0, 0)
    assert math.isfinite(sp.thrust) and b.core.counters.below_stall == 1
    b.got.clear()
    b.send(*tick(2020))
    assert [s.time_boot_ms for s in b.of("SET_ATTITUDE_TARGET")] == [2020] and setpoints_finite(b)


def member(sysid, t_ms, pos, vel=(16.0, 0.0, 0.0), err=math.nan, acc=(0.0, 0.0, 0.0)):
    return MemberState(sysid, t_ms, np.array(pos, dtype=float), np.array(vel, dtype=float),
                       np.array(acc, dtype=float), 12.5, err, NO_GROUP, False)


def real_neighbour(sysid, t_ms):
    """UAVs 2 and 3 of TRIO flying north at 16 m/s from their starts."""
    east = {2: -100.0, 3: -60.0}[sysid]
    return member(sysid, t_ms, (-170.0 + 0.016 * t_ms, east, -100.0))


def hostile_bus_datagram(rng, t_ms: int, own: np.ndarray) -> bytes:
    kind = rng.integers(6)
    sysid = int(rng.choice([2, 3]))
    real = real_neighbour(sysid, t_ms - 10)
    if kind == 0:  # a real id, a NaN somewhere
        s = member(sysid, real.time_boot_ms, [real.pos_ned_m[0], math.nan, -100.0])
    elif kind == 1:
        s = member(sysid, real.time_boot_ms, real.pos_ned_m, err=float(rng.choice([math.inf, -1.0])))
    elif kind == 2:  # a real id teleported next to this UAV
        s = member(sysid, real.time_boot_ms, own + [1.0, 0.0, 0.0])
    elif kind == 3:  # a real id, too fast
        s = member(sysid, real.time_boot_ms, real.pos_ned_m, vel=(0.0, 300.0, 0.0))
    elif kind == 4:  # no UAV of the swarm, 1 m away
        s = member(9, t_ms - 10, own + [0.0, 1.0, 0.0])
    else:  # a group broadcast from a real id with a NaN leader
        leader = initial_leader(np.array([math.nan, 0.0, -100.0]), 0.5, 0.0, 16.0, t_ms / 1000.0)
        b = GroupBroadcast(sysid, mission.initial_groups(3)[0], leader, t_ms / 1000.0)
        return MavCodec(sysid, 191, dialect=M).encode_all(encode_group(M, b))
    return MavCodec(s.sysid, 191, dialect=M).encode_all([encode_member(M, s)])


def test_the_bus_port_under_forged_states_flies_the_mission_with_finite_setpoints_and_bus_states():
    rng = np.random.default_rng(7)
    b = Bench(scenario=str(TRIO))
    b.up()
    codecs = {k: MavCodec(k, 191, dialect=M) for k in (2, 3)}
    for k in range(1, TICKS + 1):
        t_ms = 20 * k
        for sysid in (2, 3):
            state = real_neighbour(sysid, t_ms - 20)
            b.core.bus_datagram(codecs[sysid].encode_all([encode_member(M, state)]), b.now)
        own = np.array([-150.0 + 0.016 * t_ms, -80.0, -100.0])
        for _ in range(int(rng.integers(1, 5))):
            b.core.bus_datagram(hostile_bus_datagram(rng, t_ms, own), b.now)
        b.got.clear()
        b.send(*tick(t_ms))
        assert [sp.time_boot_ms for sp in b.of("SET_ATTITUDE_TARGET")] == [t_ms]
        assert setpoints_finite(b)
    node = b.core.node
    n = node.neighbours
    assert n.non_finite > 0 and n.implausible > 0 and n.foreign > 0 and node.bad_broadcasts > 0
    assert all(n.alive(k, TICKS * 0.02) for k in (2, 3)), "the real neighbours stay fresh"
    assert node.leading is not None and node.leader is not None, "UAV 1 started and leads the mission"
    obstacles, _ = n.update(TICKS * 0.02)
    assert obstacles.sysid == (2, 3)
    assert np.linalg.norm(obstacles.pos_ned_m - own, axis=1).min() > 15.0, "no forged one nearby"
    sent = bus_states(b)
    assert sent and all(s.finite for s in sent) and b.core.counters.nonfinite_bus_states == 0
    assert b.core.counters.nonfinite_setpoints == 0
