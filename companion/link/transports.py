"""The byte carriers under the vehicle link: UDP (listen or send), TCP and serial.

Each transport decodes what arrives with the link's `MavCodec` and hands the messages to
`deliver(msgs)`; `send_bytes(frame)` puts one encoded frame on the wire, or raises
`LinkDown` when there is no peer to send to (nothing heard yet on a listening socket, a TCP
connection or serial port that is not open). UDP uses cloudtrack.mavio's endpoint; the stream
transports cut frames with `StreamFramer` and reopen themselves when the connection drops.
"""

from __future__ import annotations

import abc
import asyncio
import logging
import os
import time
from typing import Callable

import serial

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.udp import Address, MavUdpEndpoint
from companion.counters import LinkCounters
from companion.link.address import LinkAddress, Serial, Tcp, UdpIn, UdpOut
from companion.link.framing import StreamFramer

logger = logging.getLogger(__name__)

Deliver = Callable[[list], None]
REOPEN_INTERVAL_S = 0.5
"""Wall time between attempts to reopen a dropped TCP connection or serial port."""
MAX_DATAGRAMS_PER_S = 20000.0
"""Beyond this a UDP vehicle link's input is dropped as a flood (`flood`) before decoding, so a
flooding sender cannot starve the control loop; a lockstep SITL at 20x real time sends about
7000 a second."""
FLOOD_BURST = 2000.0
REBIND_AFTER_S = 3.0
"""udpin: wall time the bound vehicle address must be silent before frames claiming to be the
vehicle from another address are believed (it restarted on another port); the daemon's default
link timeout, after which it counts the vehicle lost anyway."""


class LinkDown(ConnectionError):
    """Nothing to send to right now (the link is not up)."""


class LinkOpenError(OSError):
    """The link cannot be opened at all (port in use, no such device, bad host)."""


class UdpTransport:
    """UDP: `udpin` answers the address the vehicle's (component 1's) frames come from, bound
    to it at link-up, and hears only that address: a datagram from any other is dropped and
    counted (`foreign_source`), so a forged frame can neither move the daemon's reply address
    nor reach the daemon (a ground station's commands come routed by the vehicle, from its
    address), unless it carries the vehicle's frames and the bound address has been silent for
    REBIND_AFTER_S (then it is the vehicle's new address, logged); `udpout` sends to a fixed
    address from an ephemeral port."""

    def __init__(self, address: UdpIn | UdpOut, codec: MavCodec, deliver: Deliver, vehicle_sysid: int,
                 counters: LinkCounters | None = None, clock: Callable[[], float] = time.monotonic):
        self.address = address
        self.counters = counters if counters is not None else LinkCounters()
        self._clock = clock
        self._heard_s = -float("inf")
        """When the bound address was last heard."""
        self._codec = codec
        self._deliver = deliver
        self._vehicle_sysid = vehicle_sysid
        self._endpoint: MavUdpEndpoint | None = None
        self._listening = isinstance(address, UdpIn)
        self._remote: Address | None = None if self._listening else (address.host, address.port)
        """Where to send: the vehicle's address as last heard (udpin), or the fixed one."""

    async def open(self) -> None:
        local = (self.address.host, self.address.port) if self._listening else ("0.0.0.0", 0)
        try:
            self._endpoint = await MavUdpEndpoint.open(
                self._codec, self._received, local=local,
                max_datagrams_per_s=MAX_DATAGRAMS_PER_S, burst=FLOOD_BURST)
        except OSError as exc:
            raise LinkOpenError(f"cannot open {self.address}: {exc.strerror or exc}") from None

    def _received(self, msgs: list, addr: Address) -> None:
        if self._listening:
            now = self._clock()
            if addr == self._remote:
                self._heard_s = now
            else:
                vehicle = any(m.get_srcSystem() == self._vehicle_sysid and m.get_srcComponent() == 1
                              for m in msgs)
                if not vehicle or now - self._heard_s <= REBIND_AFTER_S:
                    self.counters.foreign_source += 1
                    return
                if self._remote is not None:
                    logger.warning("%s: vehicle %d silent at %s:%d for %.1f s, now heard from "
                                   "%s:%d: answering there", self.address, self._vehicle_sysid,
                                   *self._remote, now - self._heard_s, *addr)
                self._remote, self._heard_s = addr, now
        self._deliver(msgs)

    @property
    def is_up(self) -> bool:
        return self._endpoint is not None and self._remote is not None

    def send_bytes(self, data: bytes) -> None:
        if not self.is_up:
            raise LinkDown(f"{self.address}: no vehicle heard yet")
        self._endpoint.send_bytes(data, self._remote)

    def close(self) -> None:
        if self._endpoint is not None:
            self._endpoint.close()


class _FramedProtocol(asyncio.Protocol):
    """Reads a byte stream into frames and decodes them with the codec."""

    def __init__(self, codec: MavCodec, deliver: Deliver, on_lost: Callable[[], None]):
        self._codec = codec
        self._deliver = deliver
        self._on_lost = on_lost
        self.framer = StreamFramer()

    def data_received(self, data: bytes) -> None:
        self.framer.feed(data, self._take)

    def _take(self, frame: bytes) -> bool:
        c = self._codec.counters
        corrupt_before = c.bad_crc + c.malformed
        msgs = self._codec.decode(frame)
        if msgs:
            self._deliver(msgs)
        return c.bad_crc + c.malformed == corrupt_before

    def connection_lost(self, exc: Exception | None) -> None:
        self._on_lost()


class _StreamTransport(abc.ABC):
    """What TCP and serial share: one connection at a time, reopened while the link lives."""

    def __init__(self, address: LinkAddress, codec: MavCodec, deliver: Deliver):
        self.address = address
        self._codec = codec
        self._deliver = deliver
        self._writer: asyncio.WriteTransport | None = None
        self._others: tuple[asyncio.BaseTransport, ...] = ()
        self._reopen: asyncio.Task | None = None
        self._closed = False

    @abc.abstractmethod
    async def _connect(self) -> tuple[asyncio.WriteTransport, tuple[asyncio.BaseTransport, ...]]:
        """Open the connection: (the transport to write to, other transports it holds)."""

    async def open(self) -> None:
        self._writer, self._others = await self._connect()

    def _protocol(self) -> _FramedProtocol:
        return _FramedProtocol(self._codec, self._deliver, self._lost)

    def _lost(self) -> None:
        if self._writer is None or self._closed:
            return
        logger.warning("%s: connection lost; reopening every %.1f s", self.address, REOPEN_INTERVAL_S)
        self._shut()
        self._reopen = asyncio.get_running_loop().create_task(self._reopen_loop())

    async def _reopen_loop(self) -> None:
        while not self._closed:
            await asyncio.sleep(REOPEN_INTERVAL_S)
            try:
                self._writer, self._others = await self._connect()
            except LinkOpenError:
                continue
            logger.info("%s: connection reopened", self.address)
            return

    @property
    def is_up(self) -> bool:
        return self._writer is not None

    def send_bytes(self, data: bytes) -> None:
        if self._writer is None:
            raise LinkDown(f"{self.address}: not connected")
        self._writer.write(data)

    def close(self) -> None:
        self._closed = True
        if self._reopen is not None:
            self._reopen.cancel()
        self._shut()

    def _shut(self) -> None:
        for t in (self._writer, *self._others):
            if t is not None:
                t.close()
        self._writer, self._others = None, ()


class TcpTransport(_StreamTransport):
    async def _connect(self) -> tuple[asyncio.WriteTransport, tuple[asyncio.BaseTransport, ...]]:
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_connection(self._protocol, self.address.host,
                                                        self.address.port)
        except OSError as exc:
            raise LinkOpenError(f"cannot connect to {self.address}: {exc.strerror or exc}") from None
        return transport, ()


class SerialTransport(_StreamTransport):
    """A serial port configured by pyserial (raw, 8N1) and read and written through asyncio's
    pipe transports on duplicates of its file descriptor."""

    async def _connect(self) -> tuple[asyncio.WriteTransport, tuple[asyncio.BaseTransport, ...]]:
        try:
            port = serial.Serial(self.address.device, self.address.baud, timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkOpenError(f"cannot open {self.address}: {exc}") from None
        loop = asyncio.get_running_loop()
        try:
            reader = os.fdopen(os.dup(port.fileno()), "rb", buffering=0)
            writer = os.fdopen(os.dup(port.fileno()), "wb", buffering=0)
            read_transport, _ = await loop.connect_read_pipe(self._protocol, reader)
            transport, _ = await loop.connect_write_pipe(asyncio.Protocol, writer)
        finally:
            port.close()  # the duplicates keep the configured device open
        return transport, (read_transport,)


def make_transport(address: LinkAddress, codec: MavCodec, deliver: Deliver, vehicle_sysid: int,
                   counters: LinkCounters | None = None):
    """The transport for a parsed connection string (not yet opened)."""
    if isinstance(address, (UdpIn, UdpOut)):
        return UdpTransport(address, codec, deliver, vehicle_sysid, counters)
    if isinstance(address, Tcp):
        return TcpTransport(address, codec, deliver)
    if isinstance(address, Serial):
        return SerialTransport(address, codec, deliver)
    raise TypeError(f"no transport for {address!r}")
