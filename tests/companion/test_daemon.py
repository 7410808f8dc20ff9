"""The daemon's asyncio shell over real UDP on 127.0.0.1, against a raw pymavlink vehicle: it
moves the core's datagrams both ways, in real time the rest of a tick follows its setpoint on
the shell's one timer, and a stop between the two halves loses nothing and leaves nothing
running after the sockets are closed. What the core decides is tested in memory (test_core)."""

import asyncio
import contextlib
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.dialects import load
from companion.config import build_config
from companion.core import VehicleUnreachable
from companion.daemon import Daemon
from companion.swarm.wire import BusDecoder
from tests.companion.peers import RawPeer, eventually, free_udp_port
from tests.companion.test_core import VEHICLE_PARAMS, realtime_scenario, tick, vehicle_heartbeat

SCENARIO = "tests/companion/scenarios/single.toml"


class Harness:
    def __init__(self, **options):
        self.port = free_udp_port()
        self.vehicle = RawPeer(1, 1)
        self.config = build_config({"scenario": SCENARIO, "uav": 1,
                                    "vehicle": f"udpin://127.0.0.1:{self.port}",
                                    "bus_bind": f"127.0.0.1:{free_udp_port()}", **options})
        self.daemon = Daemon(self.config)
        self.stop = asyncio.Event()
        self.got = []

    async def __aenter__(self):
        self.task = asyncio.create_task(self.daemon.run(self.stop))
        await eventually(lambda: self.daemon.bus._sock is not None)
        return self

    async def __aexit__(self, *exc):
        self.stop.set()
        await asyncio.wait_for(self.task, 5)
        self.vehicle.close()

    def send(self, *msgs):
        for m in msgs:
            self.vehicle.send(m, ("127.0.0.1", self.port))

    async def receive(self, kind, timeout_s=2.0, where=lambda m: True):
        def found():
            self.got += self.vehicle.poll()
            return next((m for m in self.got if m.get_type() == kind and where(m)), None)
        return await eventually(found, timeout_s)


async def test_heartbeats_and_answers_each_tick_over_udp():
    async with Harness() as h:
        h.send(vehicle_heartbeat())
        hb = await h.receive("HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent(), hb.type) == (
            1, 191, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
        for t_ms in (20, 40):
            h.send(*tick(t_ms))
            await h.receive("SET_ATTITUDE_TARGET", where=lambda m, t=t_ms: m.time_boot_ms == t)
        assert h.daemon.core.link_counters.received >= 7 and h.daemon.core.link_counters.sent >= 3


async def test_a_vehicle_never_heard_ends_the_run_with_vehicle_unreachable():
    h = Harness(vehicle_wait=0.2)
    with pytest.raises(VehicleUnreachable):
        await asyncio.wait_for(h.daemon.run(h.stop), 5)
    h.vehicle.close()
    assert h.daemon.bus._sock is None


async def test_in_real_time_a_stop_between_the_halves_of_a_tick_loses_nothing_and_runs_nothing_after(tmp_path):
    bus = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bus.bind(("127.0.0.1", 0))
    bus.setblocking(False)
    try:
        async with Harness(scenario=realtime_scenario(tmp_path),
                           bus_peer=[f"127.0.0.1:{bus.getsockname()[1]}"]) as h:
            h.send(vehicle_heartbeat())
            await h.receive("HEARTBEAT")
            await h.receive("PARAM_REQUEST_READ")  # answered all at once
            h.send(*(mavlink.MAVLink_param_value_message(name.encode(), value,
                                                         mavlink.MAV_PARAM_TYPE_REAL32, 6, 0)
                     for name, value in VEHICLE_PARAMS.items()))
            await eventually(lambda: h.daemon.core.supervisor.params is not None)
            for t_ms in (20, 40, 60):
                h.send(*tick(t_ms))
                await h.receive("SET_ATTITUDE_TARGET", where=lambda m, t=t_ms: m.time_boot_ms == t)
            h.stop.set()  # right after the last setpoint: the rest of its tick is still due
        d = h.daemon
        assert d.core.closed and d._timer is None and d.bus._sock is None
        d._on_timer()  # a stray timer after the sockets closed (issue 14's crash) does nothing
        d._on_vehicle(tick(80))  # nor a tick delivered late: no half of it runs, no send on the
        assert d.core.counters.ticks == 3 and d._timer is None  # closed bus (BusClosed) or link
        codec, decoder, sent = MavCodec(250, 191, dialect=load()), BusDecoder(), []
        with contextlib.suppress(BlockingIOError):
            while True:
                sent += decoder.decode(codec.decode(bus.recv(65536)))[0]
        assert [m.time_boot_ms for m in sent] == [20, 40, 60]
    finally:
        bus.close()
