"""The daemon's MAVLink link to its autopilot: transport + codec + tlog + send accounting.

    link = VehicleLink(parse_address("udpin://0.0.0.0:14540"), codec, on_messages, vehicle_sysid=1)
    await link.open()
    link.send_frames(frames)   # one datagram (one write): frames encoded by `codec`
    link.send(msg)             # encode and send

`on_messages(msgs)` is called in the event loop's thread with the messages of each datagram
(or stream frame) the transport decoded with `codec`; which of them are addressed to this
daemon is the core's business (companion.core). `--tlog` records every frame of the link, both
ways, stamped with wall time (tlogs are).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Callable

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.tlog import TlogWriter
from companion.counters import LinkCounters
from companion.link.address import LinkAddress
from companion.link.transports import LinkDown, make_transport

logger = logging.getLogger(__name__)


class VehicleLink:
    def __init__(self, address: LinkAddress, codec: MavCodec, on_messages: Callable[[list], None],
                 *, vehicle_sysid: int, tlog: TlogWriter | None = None,
                 counters: LinkCounters | None = None, wall_clock: Callable[[], float] = time.time):
        self.address = address
        self.codec = codec
        self.counters = counters if counters is not None else LinkCounters()
        self._on_messages = on_messages
        self._tlog = tlog
        self._wall = wall_clock
        self._transport = make_transport(address, codec, self._deliver, vehicle_sysid, self.counters)

    async def open(self) -> None:
        """Bind or connect; raises LinkOpenError when the link cannot be opened."""
        await self._transport.open()

    @property
    def is_up(self) -> bool:
        """There is someone to send to (a vehicle heard on UDP-in, a connection open)."""
        return self._transport.is_up

    def _deliver(self, msgs: list) -> None:
        if self._tlog is not None:
            now_us = int(self._wall() * 1e6)
            for msg in msgs:
                self._tlog.write(msg.get_msgbuf(), now_us)
        self._on_messages(msgs)

    def send(self, *msgs) -> bool:
        """Encode and send messages, together in one datagram (one write on a stream)."""
        return self.send_frames([self.codec.encode(m) for m in msgs])

    def send_frames(self, frames: tuple[bytes, ...] | list[bytes]) -> bool:
        """Send encoded frames together in one datagram (one write on a stream); False
        (counted `unsent`) when the link is down."""
        try:
            self._transport.send_bytes(b"".join(frames))
        except LinkDown:
            self.counters.unsent += len(frames)
            return False
        self.counters.sent += len(frames)
        if self._tlog is not None:
            now_us = int(self._wall() * 1e6)
            for frame in frames:
                self._tlog.write(frame, now_us)
        return True

    def close(self) -> None:
        self._transport.close()
        if self._tlog is not None:
            self._tlog.close()
