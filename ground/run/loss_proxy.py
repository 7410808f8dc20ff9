"""A UDP proxy that loses and delays datagrams, deterministically (seeded), for loss tests and
benchmarks: a bad radio link between a vehicle and its companion.

    proxy = await LossProxy.open(("127.0.0.1", 14540), to_companion=0.05, to_vehicle=0.05, seed=1)
    # the vehicle sends to proxy.vehicle_side (as its companion), the daemon answers the proxy

Two sockets: `vehicle_side` is where the vehicle sends what is meant for the companion; the
proxy passes it on from `companion_side` to the daemon's address, and what the daemon sends back
there (a `udpin` daemon answers whoever wrote to it) goes to the vehicle from `vehicle_side`, to
the address the vehicle last wrote from. Each direction draws its losses and delays from its own
generator seeded from (seed, direction), so a run's k-th datagram each way always meets the
same fate. Delays are `delay_s` +- `jitter_s` (uniform), datagrams may overtake each other.
"""

from __future__ import annotations

import asyncio
import random
from dataclasses import dataclass

Address = tuple[str, int]


@dataclass
class LossCounters:
    passed: int = 0
    lost: int = 0


class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_datagram):
        self.on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.on_datagram(data, addr)

    @property
    def address(self) -> Address:
        return self.transport.get_extra_info("sockname")[:2]


class _Direction:
    def __init__(self, loss: float, delay_s: float, jitter_s: float, seed: int, index: int):
        self.loss, self.delay_s, self.jitter_s = loss, delay_s, jitter_s
        self.rng = random.Random(f"{seed}/{index}")
        self.counters = LossCounters()

    def fate(self) -> float | None:
        """The delay of the next datagram, None when it is lost (one draw each, always)."""
        lost = self.rng.random() < self.loss
        delay = self.delay_s + self.jitter_s * (2.0 * self.rng.random() - 1.0)
        if lost:
            self.counters.lost += 1
            return None
        self.counters.passed += 1
        return max(delay, 0.0)


class LossProxy:
    def __init__(self, daemon: Address, to_companion: float, to_vehicle: float, delay_s: float,
                 jitter_s: float, seed: int):
        if not (0.0 <= to_companion < 1.0 and 0.0 <= to_vehicle < 1.0 and delay_s >= 0
                and 0 <= jitter_s <= delay_s):
            raise ValueError(f"losses must be in [0, 1), 0 <= jitter <= delay; got "
                             f"{to_companion}, {to_vehicle}, {delay_s}, {jitter_s}")
        self.daemon = daemon
        self.to_companion = _Direction(to_companion, delay_s, jitter_s, seed, 0)
        self.to_vehicle = _Direction(to_vehicle, delay_s, jitter_s, seed, 1)
        self._vehicle: Address | None = None
        self._vside: _Side | None = None
        self._cside: _Side | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    @classmethod
    async def open(cls, daemon: Address, *, to_companion: float, to_vehicle: float,
                   delay_s: float = 0.0, jitter_s: float = 0.0, seed: int = 0,
                   host: str = "127.0.0.1") -> "LossProxy":
        """`to_companion`, `to_vehicle`: the fraction of datagrams lost each way."""
        proxy = cls(daemon, to_companion, to_vehicle, delay_s, jitter_s, seed)
        loop = proxy._loop = asyncio.get_running_loop()
        _, proxy._vside = await loop.create_datagram_endpoint(
            lambda: _Side(proxy._from_vehicle), local_addr=(host, 0))
        _, proxy._cside = await loop.create_datagram_endpoint(
            lambda: _Side(proxy._from_companion), local_addr=(host, 0))
        return proxy

    @property
    def vehicle_side(self) -> Address:
        """Where the vehicle sends what is meant for its companion."""
        return self._vside.address

    def _pass(self, direction: _Direction, side: _Side, data: bytes, to: Address) -> None:
        delay = direction.fate()
        if delay is None:
            return
        if delay == 0.0:
            side.transport.sendto(data, to)
        else:
            self._loop.call_later(delay, self._send_late, side, data, to)

    @staticmethod
    def _send_late(side: _Side, data: bytes, to: Address) -> None:
        if side.transport is not None and not side.transport.is_closing():
            side.transport.sendto(data, to)

    def _from_vehicle(self, data: bytes, addr: Address) -> None:
        self._vehicle = addr
        self._pass(self.to_companion, self._cside, data, self.daemon)

    def _from_companion(self, data: bytes, addr: Address) -> None:
        if self._vehicle is not None:
            self._pass(self.to_vehicle, self._vside, data, self._vehicle)

    def close(self) -> None:
        for side in (self._vside, self._cside):
            if side is not None and side.transport is not None:
                side.transport.close()
