"""What the swarm bus brought, datagram by datagram: flood control, decoding, own echoes.

    inbox = BusInbox(codec)
    inbox.add(datagram, now_s)           # every datagram the bus socket read, at wall time now_s
    members, groups = inbox.take()       # everything since the last take

A flood beyond MAX_DATAGRAMS_PER_S is dropped undecoded (`flood` in the codec's counters);
messages from this daemon's own system id (multicast loopback) are dropped and counted in
`own_echoes`; with a signing key the codec refuses what is not signed. Pure: no socket, no
clock (the time is the caller's).
"""

from __future__ import annotations

from dataclasses import dataclass

from cloudtrack.mavio.codec import DropReason, MavCodec
from cloudtrack.mavio.flood import TokenBucket
from companion.swarm.wire import BusDecoder, GroupBroadcast, MemberState

MAX_DATAGRAMS_PER_S = 20000.0
"""Beyond this the bus input is dropped as a flood: 100 daemons at 50 Hz send 5000 a second."""
FLOOD_BURST = 2000.0


@dataclass
class InboxCounters:
    datagrams_in: int = 0
    own_echoes: int = 0


class BusInbox:
    def __init__(self, codec: MavCodec):
        self.codec = codec
        self.counters = InboxCounters()
        self.decoder = BusDecoder()
        self._own = codec.system_id
        self._bucket = TokenBucket(MAX_DATAGRAMS_PER_S, FLOOD_BURST)
        self._members: list[MemberState] = []
        self._groups: list[GroupBroadcast] = []

    def add(self, datagram: bytes, now_s: float) -> None:
        """One datagram read from the bus at wall time now_s."""
        self.counters.datagrams_in += 1
        if not self._bucket.take(now_s):
            self.codec.counters.add(DropReason.FLOOD)
            return
        msgs = self.codec.decode(datagram)
        if msgs and msgs[0].get_srcSystem() == self._own:
            self.counters.own_echoes += 1
            return
        members, groups = self.decoder.decode(msgs)
        self._members += members
        self._groups += groups

    def take(self) -> tuple[list[MemberState], list[GroupBroadcast]]:
        """Hand over (and forget) everything added since the last take."""
        members, groups = self._members, self._groups
        self._members, self._groups = [], []
        return members, groups
