"""Lockstep over a lossy link (issue 13): a lost telemetry or setpoint datagram costs a resend
of the tick (a few telemetry periods), not the answer timeout, and the sim never runs past an
unanswered tick. The SITL in process, a raw companion that answers every tick it hears (a
repeated one again), and a seeded `LossProxy` between them losing 20 % each way."""

from __future__ import annotations

import asyncio
import logging

from conftest import HOST, SCENARIO, RawClient, TickAnswerer

from cloudtrack.scenario import load_scenario
from ground.run.loss_proxy import LossProxy
from sitl.clock import Presence
from sitl.config import SitlOptions, VehiclePorts
from sitl.server import SitlServer
from pymavlink.dialects.v20 import common as ml

LOSS = 0.2
SIM_S = 2.0


async def test_twenty_percent_loss_each_way_costs_resends_and_every_tick_is_answered(caplog):
    # Given a companion behind a link that loses 20 % of the datagrams each way
    companion = await RawClient.open(1, 191)
    proxy = await LossProxy.open((HOST, companion.port), to_target=LOSS, to_client=LOSS, seed=3)
    opts = SitlOptions(scenario=load_scenario(SCENARIO), system_ids=(1,),
                       ports={1: VehiclePorts(0, proxy.listen_address, 0, None)}, clock="lockstep",
                       duration_s=SIM_S, bind_host=HOST, answer_timeout_s=1.0)
    answerer = TickAnswerer(companion, 1, lambda t: (0.0, 0.0, 0.1, 0.5))
    try:
        async with SitlServer(opts) as server:
            with caplog.at_level(logging.WARNING, logger="sitl.server"):
                run = asyncio.create_task(server.run())
                # the vehicle's start-up HEARTBEATs reach the companion, through the proxy
                await companion.wait_for(lambda m: m.get_type() == "HEARTBEAT", timeout_s=10)
                for _ in range(10):  # one of its HEARTBEATs that gets through binds it
                    companion.send(companion.mav.heartbeat_encode(
                        ml.MAV_TYPE_ONBOARD_CONTROLLER, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0))
                async with asyncio.timeout(60):
                    await run
            # Then every tick was answered before the sim went past it: none waited out
            assert "did not answer" not in caplog.text
            assert server.gate.presence[1] is Presence.PRESENT
            ticks = list(range(0, int(SIM_S * 1000) + 1, 20))
            assert sorted(set(answerer.ticks)) == ticks
            # And what was lost was made good by resends
            assert proxy.to_target.counters.lost > 0 and proxy.to_client.counters.lost > 0
            assert server.resent_ticks >= proxy.to_client.counters.lost // 2
    finally:
        proxy.close()
        companion.close()


async def test_one_seed_gives_one_sequence_of_losses():
    a = await LossProxy.open((HOST, 9), to_target=0.3, to_client=0.3, seed=5)
    b = await LossProxy.open((HOST, 9), to_target=0.3, to_client=0.3, seed=5)
    try:
        fates = [[p.to_target.fate() is None for _ in range(200)] for p in (a, b)]
        assert fates[0] == fates[1] and 30 < sum(fates[0]) < 90
    finally:
        a.close()
        b.close()
