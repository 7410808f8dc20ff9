"""An asyncio UDP endpoint speaking MAVLink through a `MavCodec`.

    endpoint = await MavUdpEndpoint.open(codec, on_messages, local=("0.0.0.0", 14540))
    endpoint.send(codec.mav.heartbeat_encode(...), ("127.0.0.1", 14580))

Each datagram received is decoded by the codec and its messages, if any, are handed to
`on_messages(messages, addr)` in the event loop's thread (bad input never reaches the callback;
the codec counts it). The transport reads with a 2 KiB buffer (`transport.max_size = 2048`),
four times the throughput of asyncio's 256 KiB default (DESIGN.md, measured); MAVLink frames
are at most 280 bytes, so a bigger datagram is cut at 2 KiB and its last frame counted
`truncated`. An optional token bucket (`max_datagrams_per_s`, `burst`) drops floods before
decoding them (`flood`), so that a flooding sender cannot starve the process.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Callable

from cloudtrack.mavio.codec import DropReason, MavCodec
from cloudtrack.mavio.flood import TokenBucket

logger = logging.getLogger(__name__)

Address = tuple[str, int]
MAX_DATAGRAM_BYTES = 2048


class MavUdpEndpoint(asyncio.DatagramProtocol):
    """One UDP socket; decodes what arrives with `codec`, encodes what is sent with it."""

    def __init__(self, codec: MavCodec, on_messages: Callable[[list, Address], None], *,
                 remote: Address | None = None, max_datagrams_per_s: float | None = None,
                 burst: float = 200.0):
        self.codec = codec
        self.on_messages = on_messages
        self.remote = remote
        """Where `send` goes when no address is given."""
        self.transport: asyncio.DatagramTransport | None = None
        self.datagrams_received = 0
        self._bucket = TokenBucket(max_datagrams_per_s, burst) if max_datagrams_per_s else None
        self._loop: asyncio.AbstractEventLoop | None = None

    @classmethod
    async def open(cls, codec: MavCodec, on_messages: Callable[[list, Address], None], *,
                   local: Address = ("0.0.0.0", 0), remote: Address | None = None,
                   max_datagrams_per_s: float | None = None, burst: float = 200.0,
                   ) -> "MavUdpEndpoint":
        """Bind `local` (port 0: any free port) and return the endpoint once it listens."""
        loop = asyncio.get_running_loop()
        _, endpoint = await loop.create_datagram_endpoint(
            lambda: cls(codec, on_messages, remote=remote,
                        max_datagrams_per_s=max_datagrams_per_s, burst=burst),
            local_addr=local,
        )
        return endpoint

    # ------------------------------------------------------------------ DatagramProtocol

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        self._loop = asyncio.get_running_loop()
        if hasattr(transport, "max_size"):  # asyncio's selector transport; uvloop sizes its own
            transport.max_size = MAX_DATAGRAM_BYTES  # type: ignore[attr-defined]

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.datagrams_received += 1
        if self._bucket is not None and not self._bucket.take(self._loop.time()):
            self.codec.counters.add(DropReason.FLOOD)
            return
        msgs = self.codec.decode(data)
        if msgs:
            self.on_messages(msgs, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable when the peer is not (yet) listening: UDP carries on.
        logger.debug("udp %s: %s", self.local_address, exc)

    # ------------------------------------------------------------------ sending

    @property
    def local_address(self) -> Address | None:
        if self.transport is None:
            return None
        return self.transport.get_extra_info("sockname")[:2]

    def send(self, msg, addr: Address | None = None) -> None:
        """Encode one message and send it (to `remote` unless `addr` is given)."""
        self.send_bytes(self.codec.encode(msg), addr)

    def send_bytes(self, data: bytes, addr: Address | None = None) -> None:
        """Send an already encoded datagram (one or more frames)."""
        target = addr or self.remote
        if self.transport is None or target is None:
            raise ConnectionError("endpoint is closed or has no address to send to")
        self.transport.sendto(data, target)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None
