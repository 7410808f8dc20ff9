"""The daemon's MAVLink link to its autopilot: transport + codec + tlog + drop accounting.

    link = VehicleLink(parse_address("udpin://0.0.0.0:14540"), codec, on_message, vehicle_sysid=1)
    await link.open()
    link.send(msg)

`on_message(msg)` is called in the event loop's thread for every decoded message addressed to
this daemon (broadcast, or target system = its system id with component 0 or its own); a
message for someone else is counted `mis_targeted` in the codec's drop counters and dropped.
`--tlog` records every frame of the link, both ways, stamped with wall time (tlogs are).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Callable

from cloudtrack.mavio.codec import DropReason, MavCodec, target_of
from cloudtrack.mavio.tlog import TlogWriter
from companion.link.address import LinkAddress
from companion.link.transports import LinkDown, make_transport

logger = logging.getLogger(__name__)


@dataclass
class LinkCounters:
    received: int = 0
    sent: int = 0
    unsent: int = 0
    """Messages that found the link down (nothing to send to) and were not sent."""


class VehicleLink:
    def __init__(self, address: LinkAddress, codec: MavCodec, on_message: Callable[[object], None],
                 *, vehicle_sysid: int, tlog: TlogWriter | None = None,
                 wall_clock: Callable[[], float] = time.time):
        self.address = address
        self.codec = codec
        self.counters = LinkCounters()
        self.last_rx_wall_s: float | None = None
        """Wall time of the last message from the vehicle link (for link-loss detection)."""
        self._on_message = on_message
        self._tlog = tlog
        self._wall = wall_clock
        self._transport = make_transport(address, codec, self._deliver, vehicle_sysid)

    async def open(self) -> None:
        """Bind or connect; raises LinkOpenError when the link cannot be opened."""
        await self._transport.open()

    @property
    def is_up(self) -> bool:
        """There is someone to send to (a vehicle heard on UDP-in, a connection open)."""
        return self._transport.is_up

    def _deliver(self, msgs: list) -> None:
        now = self._wall()
        self.last_rx_wall_s = now
        own = self.codec.system_id, self.codec.component_id
        for msg in msgs:
            if self._tlog is not None:
                self._tlog.write(msg.get_msgbuf(), int(now * 1e6))
            target = target_of(msg)
            if target is not None and target[0] != 0 and (
                target[0] != own[0] or target[1] not in (0, own[1])
            ):
                self.codec.counters.add(DropReason.MIS_TARGETED)
                continue
            self.counters.received += 1
            self._on_message(msg)

    def send(self, *msgs) -> bool:
        """Encode and send messages, together in one datagram (one write on a stream); False
        (counted `unsent`) when the link is down."""
        frames = [self.codec.encode(m) for m in msgs]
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
