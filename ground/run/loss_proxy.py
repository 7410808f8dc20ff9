"""A UDP relay that loses and delays datagrams, deterministically (seeded): a bad radio link, for
loss tests, benchmarks and `run_mission.py --loss`.

    proxy = await LossProxy.open(("127.0.0.1", 14540), to_target=0.05, to_client=0.05, seed=1)
    # a vehicle sends to proxy.listen_address instead of to its companion at 14540

The relay listens on one address for its clients (whoever writes to it) and passes what each
sends on to the `target` from a socket of that client's own (as a NAT does), so the target sees
every client at a distinct address and its answers, to that address, go back to the right
client. One relay can so stand in a vehicle-companion link (the daemon answers whoever wrote),
a swarm-bus peer (every daemon that sends to it gets its own source address) or the ground
station's port (every vehicle of the SITL its own). Each direction draws its losses and delays
from its own generator seeded from (seed, direction), one draw per datagram, so that the k-th
datagram each way always meets the same fate. Delays are `delay_s` +- `jitter_s` (uniform);
datagrams may overtake each other.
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

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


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
    def __init__(self, target: Address, to_target: float, to_client: float, delay_s: float,
                 jitter_s: float, seed: int):
        if not (0.0 <= to_target < 1.0 and 0.0 <= to_client < 1.0 and delay_s >= 0
                and 0 <= jitter_s <= delay_s):
            raise ValueError(f"losses must be in [0, 1), 0 <= jitter <= delay; got "
                             f"{to_target}, {to_client}, {delay_s}, {jitter_s}")
        self.target = target
        self.to_target = _Direction(to_target, delay_s, jitter_s, seed, 0)
        self.to_client = _Direction(to_client, delay_s, jitter_s, seed, 1)
        self._listen: _Side | None = None
        self._upstream: dict[Address, _Side] = {}
        self._pending: dict[Address, list[bytes]] = {}
        self._host = "127.0.0.1"
        self._loop: asyncio.AbstractEventLoop | None = None

    @classmethod
    async def open(cls, target: Address, *, to_target: float, to_client: float,
                   delay_s: float = 0.0, jitter_s: float = 0.0, seed: int = 0,
                   listen: Address = ("127.0.0.1", 0)) -> "LossProxy":
        """`to_target`, `to_client`: the fraction of datagrams lost each way; `listen`: where
        the clients write (port 0: any free one, see `listen_address`)."""
        proxy = cls(target, to_target, to_client, delay_s, jitter_s, seed)
        proxy._host = listen[0]
        loop = proxy._loop = asyncio.get_running_loop()
        _, proxy._listen = await loop.create_datagram_endpoint(
            lambda: _Side(proxy._from_client), local_addr=listen)
        return proxy

    @property
    def listen_address(self) -> Address:
        """Where the clients send what is meant for the target."""
        return self._listen.address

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

    def _from_client(self, data: bytes, client: Address) -> None:
        side = self._upstream.get(client)
        if side is None:  # the client's own socket to the target, opened on its first datagram
            if client not in self._pending:
                self._pending[client] = []
                self._loop.create_task(self._open_upstream(client))
            self._pending[client].append(data)
            return
        self._pass(self.to_target, side, data, self.target)

    async def _open_upstream(self, client: Address) -> None:
        _, side = await self._loop.create_datagram_endpoint(
            lambda: _Side(lambda data, _addr: self._from_target(data, client)),
            local_addr=(self._host, 0))
        if self._listen is None or self._listen.transport.is_closing():
            side.close()
            return
        self._upstream[client] = side
        for data in self._pending.pop(client):
            self._pass(self.to_target, side, data, self.target)

    def _from_target(self, data: bytes, client: Address) -> None:
        self._pass(self.to_client, self._listen, data, client)

    def close(self) -> None:
        for side in (self._listen, *self._upstream.values()):
            if side is not None:
                side.close()
        self._upstream.clear()
