"""Harness for the SITL's wire tests: raw pymavlink clients on real UDP sockets (127.0.0.1,
free ports) around an in-process `SitlServer`.

The clients use pymavlink's own `MAVLink` parser and packer, nothing of cloudtrack.mavio, so
the tests check the SITL from outside. A client can act as the companion in lockstep: it
answers every tick (the PDENS that closes the tick telemetry) with a SET_ATTITUDE_TARGET
carrying the tick's time_boot_ms, and sends scripted messages at chosen sim times first.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import replace
from pathlib import Path
from typing import Callable

import pytest
from pymavlink.dialects.v20 import common as ml

from cloudtrack.scenario import load_scenario
from sitl.config import SitlOptions, VehiclePorts
from sitl.routing import Link
from sitl.server import SitlServer

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scripts" / "scenarios" / "paper.toml"
SCENARIO = Path(__file__).with_name("sitl_scenario.toml")
"""The tests' own scenario (fixed values; the shipped ones may be retuned)."""
HOST = "127.0.0.1"
EPOCH_UNIX_US = 1_700_000_000_000_000


class RawClient(asyncio.DatagramProtocol):
    """A MAVLink endpoint made of a UDP socket and pymavlink's MAVLink object."""

    def __init__(self, system_id: int, component_id: int):
        self.mav = ml.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.messages: list = []
        self.datagrams: list[bytes] = []
        self.peer: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None
        self.on_message: Callable[[object], None] | None = None
        self._changed = asyncio.Event()

    @classmethod
    async def open(cls, system_id: int, component_id: int) -> "RawClient":
        loop = asyncio.get_running_loop()
        _, client = await loop.create_datagram_endpoint(
            lambda: cls(system_id, component_id), local_addr=(HOST, 0))
        return client

    @property
    def port(self) -> int:
        return self.transport.get_extra_info("sockname")[1]

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self.datagrams.append(data)
        self.peer = addr
        for m in self.mav.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                continue
            self.messages.append(m)
            if self.on_message is not None:
                self.on_message(m)
        self._changed.set()

    def pack(self, msg) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, msg, addr=None) -> None:
        self.transport.sendto(self.pack(msg), addr or self.peer)

    def send_raw(self, data: bytes, addr=None) -> None:
        self.transport.sendto(data, addr or self.peer)

    def of_type(self, name: str, since: int = 0) -> list:
        return [m for m in self.messages[since:] if m.get_type() == name]

    async def wait_for(self, predicate: Callable[[object], bool], timeout_s: float = 5.0,
                       since: int = 0):
        """The first message (from index `since`) satisfying predicate."""
        async with asyncio.timeout(timeout_s):
            i = since
            while True:
                while i < len(self.messages):
                    if predicate(self.messages[i]):
                        return self.messages[i]
                    i += 1
                self._changed.clear()
                await self._changed.wait()

    def close(self) -> None:
        self.transport.close()


class TickAnswerer:
    """Makes a RawClient the lockstep companion of vehicle `system_id`.

    `setpoint(t_ms) -> (p, q, r, throttle) | None` (None: stop answering); `script` maps a sim
    time in ms to messages sent just before the answer to the tick at that time.
    """

    def __init__(self, client: RawClient, system_id: int,
                 setpoint: Callable[[int], tuple[float, float, float, float] | None],
                 script: dict[int, list] | None = None, type_mask: int = 128):
        self.client = client
        self.system_id = system_id
        self.setpoint = setpoint
        self.script = dict(script or {})
        self.type_mask = type_mask
        self.ticks: list[int] = []
        client.on_message = self._on_message

    def _on_message(self, m) -> None:
        if m.get_type() != "NAMED_VALUE_FLOAT" or m.get_srcSystem() != self.system_id:
            return
        t = m.time_boot_ms
        self.ticks.append(t)
        for msg in self.script.pop(t, []):
            self.client.send(msg)
        sp = self.setpoint(t)
        if sp is not None:
            p, q, r, thr = sp
            self.client.send(self.client.mav.set_attitude_target_encode(
                t, self.system_id, 1, self.type_mask, [1, 0, 0, 0], p, q, r, thr))


def arm_msg(client: RawClient, system_id: int, arm: bool = True):
    return client.mav.command_long_encode(system_id, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                          1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0)


def mode_msg(client: RawClient, system_id: int, main: int, sub: int = 0):
    return client.mav.command_long_encode(system_id, 1, ml.MAV_CMD_DO_SET_MODE, 0,
                                          ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub, 0, 0, 0, 0)


class Sitl:
    """An in-process SITL on free ports, with raw clients as companions and ground station."""

    def __init__(self, server: SitlServer, task: asyncio.Task,
                 companions: dict[int, RawClient], gcs: RawClient | None):
        self.server = server
        self.task = task
        self.companions = companions
        self.gcs = gcs

    def address(self, system_id: int, link: Link) -> tuple[str, int]:
        return (HOST, self.server.local_port(system_id, link))

    def endpoint(self, system_id: int):
        return self.server.fleet.by_system_id[system_id]


@pytest.fixture
async def start_sitl():
    """`await start_sitl(system_ids, clock=..., ...)` -> Sitl; everything is closed after."""
    opened: list = []

    async def start(system_ids=(1,), *, clock: str = "lockstep", duration_s: float = float("inf"),
                    gcs: bool = True, seed: int | None = None, hello: bool = True,
                    **options) -> Sitl:
        sc = load_scenario(SCENARIO)
        if seed is not None:
            sc = replace(sc, run=replace(sc.run, seed=seed))
        companions = {k: await RawClient.open(k, 191) for k in system_ids}
        gcs_client = await RawClient.open(255, 190) if gcs else None
        opened.extend(companions.values())
        if gcs_client is not None:
            opened.append(gcs_client)
        ports = {k: VehiclePorts(listen=0, companion=(HOST, companions[k].port), gcs_local=0,
                                 gcs=(HOST, gcs_client.port) if gcs_client else None)
                 for k in system_ids}
        opts = SitlOptions(scenario=sc, system_ids=tuple(system_ids), ports=ports, clock=clock,
                           duration_s=duration_s, bind_host=HOST, epoch_unix_us=EPOCH_UNIX_US,
                           **options)
        server = SitlServer(opts)
        await server.open()
        sitl = Sitl(server, None, companions, gcs_client)
        if hello:  # a first message from each companion: lockstep starts at once
            for k, c in companions.items():
                c.send(c.mav.heartbeat_encode(ml.MAV_TYPE_ONBOARD_CONTROLLER,
                                              ml.MAV_AUTOPILOT_INVALID, 0, 0, 0),
                       sitl.address(k, Link.COMPANION))
        sitl.task = asyncio.create_task(server.run())
        opened.append(sitl)
        return sitl

    yield start
    for item in reversed(opened):
        if isinstance(item, Sitl):
            item.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await item.task
            item.server.close()
        else:
            item.close()
