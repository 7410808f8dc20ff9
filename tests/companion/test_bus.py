"""The swarm bus over real UDP sockets: one datagram per tick to every peer, read only when the
daemon asks (before a tick, and by its slow poll), never by the event loop on its own; floods and
unsigned traffic dropped and counted."""

import asyncio

import socket

import numpy as np

from cloudtrack.mavio.codec import MavCodec, SigningConfig
from cloudtrack.mavio.dialects import load
from companion.config import BusConfig, HostPort
from companion.control.guidance import initial_leader
from companion.control.mission import initial_groups
from companion.swarm.bus import FLOOD_BURST, SwarmBus
from companion.swarm.wire import GroupBroadcast, MemberState, encode_group, encode_member
from tests.companion.peers import eventually, free_udp_port

M = load()
KEY = bytes(range(32))


def member(k, t_ms=1000):
    return MemberState(k, t_ms, np.zeros(3), np.zeros(3), np.zeros(3), 1.0, 0.5, 0, k == 1)


def pair(signed=(False, False), wall_clock=None):
    ports = [free_udp_port(), free_udp_port()]
    buses = []
    for i, k in enumerate((1, 2)):
        cfg = BusConfig(HostPort("127.0.0.1", ports[i]), (HostPort("127.0.0.1", ports[1 - i]),))
        signing = SigningConfig(KEY, link_id=1) if signed[i] else None
        codec = MavCodec(k, 191, dialect=M, signing=signing)
        buses.append(SwarmBus(cfg, codec, wall_clock) if wall_clock else SwarmBus(cfg, codec))
    for b in buses:
        b.open()
    return buses


async def test_members_and_group_states_cross_in_one_datagram_and_wait_for_the_tick():
    one, two = pair()
    try:
        leader = initial_leader(np.zeros(3), 0.3, 0.0, 16.0, 1.02)
        group = GroupBroadcast(1, initial_groups(3)[0], leader, 1.02)
        one.send([encode_member(M, member(1))] + encode_group(M, group))
        await asyncio.sleep(0.05)
        assert two.counters.datagrams_in == 0, "a peer's datagram does not wake the loop"
        two.drain()  # the daemon's slow poll
        assert two.counters.datagrams_in == 1
        members, groups = two.take()
        assert [m.sysid for m in members] == [1] and groups[0].group.members == (1, 2, 3)
        assert two.take() == ([], []), "taken once"
        one.send([encode_member(M, member(1, 1020))])
        members, _ = two.take()  # no loop turn: the synchronous drain reads it
        assert [m.time_boot_ms for m in members] == [1020]
        assert one.counters.datagrams_out == 2 and one.counters.send_errors == 0
    finally:
        one.close()
        two.close()


async def test_a_flood_is_dropped_undecoded_and_counted():
    one, two = pair(wall_clock=lambda: 100.0)  # all of it within one instant
    try:
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        frame = MavCodec(9, 191, dialect=M).encode(encode_member(M, member(9)))
        for _ in range(int(FLOOD_BURST) + 500):
            raw.sendto(frame, ("127.0.0.1", two.local_port))
        raw.close()
        members, _ = two.take()
        assert len(members) == int(FLOOD_BURST) and two.codec.counters.flood == 500
    finally:
        one.close()
        two.close()


async def test_with_a_key_the_bus_refuses_what_is_not_signed():
    one, two = pair(signed=(False, True))
    try:
        one.send([encode_member(M, member(1))])
        await eventually(lambda: two.take() == ([], []) and two.counters.datagrams_in == 1)
        assert two.codec.counters.unsigned == 1
    finally:
        one.close()
        two.close()
    one, two = pair(signed=(True, True))
    try:
        one.send([encode_member(M, member(1))])
        members = await eventually(lambda: two.take()[0])
        assert [m.sysid for m in members] == [1]
    finally:
        one.close()
        two.close()
