"""The swarm bus socket: MAVLink 2 over UDP to a list of peers and/or a multicast group.

    bus = BusSocket(config)
    bus.open()                         # bind (and join the group); raises BusOpenError
    for data in bus.receive_all(): ... # every datagram waiting now (non-blocking)
    bus.send(data, peer)
    bus.close()

Bytes only: what the datagrams mean is `companion.swarm.inbox` (in) and `companion.core` (out).
The event loop does not watch this socket: the daemon reads it right before each of its events
(a vehicle datagram, its timer), so that what a tick uses does not depend on when the loop got
round to reading, and a peer's datagram never wakes the process on its own (ten daemons on two
cores do not spend their ticks waking each other: scripts/bench_latency.py).
"""

from __future__ import annotations

import logging
import socket
import struct
from typing import Iterator

from companion.config import BusConfig
from companion.counters import BusSendCounters

logger = logging.getLogger(__name__)

RECEIVE_BYTES = 65536
SOCKET_BUFFER_BYTES = 1 << 20

Address = tuple[str, int]


class BusOpenError(OSError):
    """The bus socket cannot be bound or joined to its group."""


class BusSocket:
    def __init__(self, config: BusConfig, counters: BusSendCounters | None = None):
        self.config = config
        self.counters = counters if counters is not None else BusSendCounters()
        self._sock: socket.socket | None = None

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

    def receive_all(self) -> Iterator[bytes]:
        """Every datagram waiting now; nothing once closed."""
        sock = self._sock
        if sock is None:
            return
        while True:
            try:
                yield sock.recv(RECEIVE_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # ICMP errors of earlier sends surface here
                logger.debug("swarm bus receive: %s", exc)

    def send(self, data: bytes, peer: Address) -> None:
        """One datagram to one peer; a failure is counted, never raised (UDP carries on)."""
        if self._sock is None:
            raise BusClosed("the swarm bus is closed")
        try:
            self._sock.sendto(data, peer)
        except OSError as exc:  # a peer not (yet) listening, an unreachable network
            self.counters.send_errors += 1
            logger.debug("swarm bus send to %s: %s", peer, exc)
            return
        self.counters.datagrams_out += 1

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class BusClosed(ConnectionError):
    """A send on a closed bus: the daemon sent after its shutdown (a bug, never expected)."""
