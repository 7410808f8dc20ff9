"""The swarm bus socket: MAVLink 2 over UDP to a list of peers and/or a multicast group.

Each tick the daemon sends one datagram (its CT_MEMBER_STATE and, as a leader node, its group
states) to every peer and to the group. What arrives is read by `drain()`, a non-blocking read
until the socket is empty: right before each control tick, so that what a tick uses does not
depend on when the loop got round to reading, and by the daemon's slow poll, so that the kernel
buffer never fills while no ticks come. The event loop does not watch the socket: a peer's
datagram then never wakes this process, and ten daemons on two cores do not spend their ticks
waking each other (scripts/bench_latency.py).
Messages from this daemon's own system id (multicast loopback) are dropped; with a signing
key every bus message is signed and unsigned ones are refused.
"""

from __future__ import annotations

import logging
import socket
import struct
import time
from dataclasses import dataclass
from typing import Callable

from cloudtrack.mavio.codec import DropReason, MavCodec
from cloudtrack.mavio.udp import TokenBucket
from companion.config import BusConfig
from companion.swarm.wire import BusDecoder, GroupBroadcast, MemberState

logger = logging.getLogger(__name__)

RECEIVE_BYTES = 65536
SOCKET_BUFFER_BYTES = 1 << 20
MAX_DATAGRAMS_PER_S = 20000.0
"""Beyond this the bus input is dropped as a flood (`flood` in the bus codec's counters): 100
daemons at 50 Hz send 5000 a second."""
FLOOD_BURST = 2000.0


class BusOpenError(OSError):
    """The bus socket cannot be bound or joined to its group."""


@dataclass
class BusCounters:
    datagrams_in: int = 0
    datagrams_out: int = 0
    send_errors: int = 0
    own_echoes: int = 0


class SwarmBus:
    def __init__(self, config: BusConfig, codec: MavCodec,
                 wall_clock: Callable[[], float] = time.monotonic):
        self._wall = wall_clock
        self.config = config
        self.codec = codec
        self.counters = BusCounters()
        self.decoder = BusDecoder()
        self._sock: socket.socket | None = None
        self._members: list[MemberState] = []
        self._groups: list[GroupBroadcast] = []
        self._bucket = TokenBucket(MAX_DATAGRAMS_PER_S, FLOOD_BURST)
        self._targets = [(p.host, p.port) for p in config.peers]
        if config.group is not None:
            self._targets.append((config.group.host, config.group.port))

    def open(self) -> None:
        """Bind (and join the multicast group); raises BusOpenError."""
        b = self.config.bind
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SOCKET_BUFFER_BYTES)
            if self.config.group is not None:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((b.host, b.port))
            if self.config.group is not None:
                mreq = struct.pack("4s4s", socket.inet_aton(self.config.group.host),
                                   socket.inet_aton("0.0.0.0"))
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        except OSError as exc:
            sock.close()
            raise BusOpenError(f"cannot open the swarm bus on {b}: {exc.strerror or exc}") from None
        sock.setblocking(False)
        self._sock = sock

    @property
    def local_port(self) -> int:
        return self._sock.getsockname()[1]

    def drain(self) -> None:
        """Read every datagram waiting now and decode it into the inbox (a flood beyond
        MAX_DATAGRAMS_PER_S is read and dropped undecoded). Nothing once closed."""
        if self._sock is None:
            return
        own = self.codec.system_id
        while True:
            try:
                data = self._sock.recv(RECEIVE_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # ICMP errors of earlier sends surface here
                logger.debug("swarm bus receive: %s", exc)
                continue
            self.counters.datagrams_in += 1
            if not self._bucket.take(self._wall()):
                self.codec.counters.add(DropReason.FLOOD)
                continue
            msgs = self.codec.decode(data)
            if msgs and msgs[0].get_srcSystem() == own:
                self.counters.own_echoes += 1
                continue
            members, groups = self.decoder.decode(msgs)
            self._members.extend(members)
            self._groups.extend(groups)

    def take(self) -> tuple[list[MemberState], list[GroupBroadcast]]:
        """Drain, then hand over (and forget) everything received since the last take."""
        self.drain()
        members, groups = self._members, self._groups
        self._members, self._groups = [], []
        return members, groups

    def send(self, msgs: list) -> None:
        """One datagram of these messages to every peer and the group."""
        data = self.codec.encode_all(msgs)
        for target in self._targets:
            try:
                self._sock.sendto(data, target)
            except OSError as exc:  # a peer not (yet) listening, an unreachable network
                self.counters.send_errors += 1
                logger.debug("swarm bus send to %s: %s", target, exc)
                continue
            self.counters.datagrams_out += 1

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
