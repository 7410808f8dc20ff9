"""The swarm bus: its socket over real UDP (a datagram waits in the socket until the daemon
reads it; nothing after close), and its inbox in memory on explicit time (members and group
states decoded from one datagram and taken once, floods dropped undecoded, own echoes, signing)."""

import numpy as np
import pytest

from cloudtrack.mavio.codec import MavCodec, SigningConfig
from cloudtrack.mavio.dialects import load
from companion.config import BusConfig, HostPort
from companion.control.guidance import initial_leader
from companion.control.mission import initial_groups
from companion.swarm.bus import BusClosed, BusSocket
from companion.swarm.inbox import FLOOD_BURST, MAX_DATAGRAMS_PER_S, BusInbox
from companion.swarm.wire import GroupBroadcast, MemberState, encode_group, encode_member
from tests.companion.peers import eventually, free_udp_port

M = load()
KEY = bytes(range(32))


def member(k, t_ms=1000):
    return MemberState(k, t_ms, np.zeros(3), np.zeros(3), np.zeros(3), 1.0, 0.5, 0, k == 1)


def datagram(k, msgs, signed=False):
    return MavCodec(k, 191, dialect=M, signing=SigningConfig(KEY, link_id=1) if signed else None
                    ).encode_all(msgs)


async def test_a_datagram_crosses_the_bus_socket_and_waits_there_until_read():
    ports = free_udp_port(), free_udp_port()
    one, two = (BusSocket(BusConfig(HostPort("127.0.0.1", p), ())) for p in ports)
    one.open()
    two.open()
    try:
        one.send(b"state", ("127.0.0.1", two.local_port))
        got = await eventually(lambda: list(two.receive_all()))
        assert got == [b"state"] and list(two.receive_all()) == []
        assert one.counters.datagrams_out == 1 and one.counters.send_errors == 0
    finally:
        one.close()
        two.close()
    assert list(two.receive_all()) == []
    with pytest.raises(BusClosed):
        two.send(b"late", ("127.0.0.1", ports[0]))


def test_members_and_group_states_cross_in_one_datagram_and_are_taken_once():
    inbox = BusInbox(MavCodec(2, 191, dialect=M))
    leader = initial_leader(np.zeros(3), 0.3, 0.0, 16.0, 1.02)
    group = GroupBroadcast(1, initial_groups(3)[0], leader, 1.02)
    inbox.add(datagram(1, [encode_member(M, member(1))] + encode_group(M, group)), 5.0)
    members, groups = inbox.take()
    assert [m.sysid for m in members] == [1] and groups[0].group.members == (1, 2, 3)
    assert inbox.take() == ([], []), "taken once"
    inbox.add(datagram(2, [encode_member(M, member(2))]), 5.1)  # its own, looped back
    assert inbox.take() == ([], []) and inbox.counters.own_echoes == 1
    assert inbox.counters.datagrams_in == 2


def test_a_flood_is_dropped_undecoded_and_counted_and_the_bucket_refills_with_time():
    inbox = BusInbox(MavCodec(2, 191, dialect=M))
    frame = datagram(9, [encode_member(M, member(9))])
    for _ in range(int(FLOOD_BURST) + 500):
        inbox.add(frame, 100.0)  # all of it within one instant
    assert len(inbox.take()[0]) == int(FLOOD_BURST) and inbox.codec.counters.flood == 500
    for _ in range(10):
        inbox.add(frame, 100.0 + 10 / MAX_DATAGRAMS_PER_S)
    assert len(inbox.take()[0]) == 10 and inbox.codec.counters.flood == 500


def test_with_a_key_the_bus_refuses_what_is_not_signed():
    inbox = BusInbox(MavCodec(2, 191, dialect=M, signing=SigningConfig(KEY, link_id=1)))
    inbox.add(datagram(1, [encode_member(M, member(1))]), 1.0)
    assert inbox.take() == ([], []) and inbox.codec.counters.unsigned == 1
    inbox.add(datagram(1, [encode_member(M, member(1))], signed=True), 1.1)
    assert [m.sysid for m in inbox.take()[0]] == [1]
