#!/usr/bin/env python3
"""Benchmark of the SITL: sim seconds per wall second for 1, 10 and 100 vehicles.

Physics at 100 Hz, telemetry at 50 Hz (the defaults), the ground-station link off. Two modes:
- free: the SITL as fast as it goes, its telemetry drained by a sink process that never answers;
- lockstep: against a minimal companion process that answers every tick over UDP with a
  SET_ATTITUDE_TARGET (raw pymavlink: decode the tick telemetry, encode one setpoint).

Beside each result, the floor measured in the same run with the same processes: per vehicle
and per telemetry tick (one lockstep exchange, 20 ms of sim time) one pymavlink encode + decode
+ loopback UDP round trip, N of them in flight at once as in lockstep. A SITL that did nothing
but that exchange would run at `floor` sim seconds per wall second; `ratio` = measured / floor.

    .venv/bin/python scripts/bench_sitl.py [--vehicles 1 10 100] [--event-loop uvloop]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as ml  # noqa: E402

from cloudtrack.event_loop import runner  # noqa: E402
from cloudtrack.loop_choice import EVENT_LOOPS  # noqa: E402
from cloudtrack.scenario import load_scenario  # noqa: E402
from sitl.config import SitlOptions, VehiclePorts  # noqa: E402
from sitl.server import SitlServer  # noqa: E402

SCENARIO = ROOT / "scripts" / "scenarios" / "paper.toml"
HOST = "127.0.0.1"
TICK_S = 0.02
SIM_SECONDS = {1: 20.0, 10: 10.0, 100: 4.0}
FLOOR_ROUNDS = 300


# ------------------------------------------------------------------ the companion process


class _CompanionSocket(asyncio.DatagramProtocol):
    """Vehicle k's minimal companion: answers each PDENS (one per tick, stamped with it) with a setpoint."""

    def __init__(self, k: int, answer: bool):
        self.k = k
        self.answer = answer
        self.greeted = False
        self.mav = ml.MAVLink(None, srcSystem=k, srcComponent=191)
        self.transport = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        for m in self.mav.parse_buffer(data) or []:
            if self.answer and not self.greeted and m.get_msgId() == ml.MAVLINK_MSG_ID_HEARTBEAT:
                self.greeted = True  # the vehicle obeys the companion its HEARTBEAT binds
                hb = self.mav.heartbeat_encode(ml.MAV_TYPE_ONBOARD_CONTROLLER,
                                               ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.transport.sendto(hb.pack(self.mav), addr)
                self.mav.seq = (self.mav.seq + 1) & 0xFF
            if self.answer and m.get_msgId() == ml.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
                sp = self.mav.set_attitude_target_encode(m.time_boot_ms, self.k, 1, 128,
                                                         [1, 0, 0, 0], 0.0, 0.0, 0.1, 0.5)
                buf = sp.pack(self.mav)
                self.mav.seq = (self.mav.seq + 1) & 0xFF
                self.transport.sendto(buf, addr)


async def _companion_main(n: int, answer: bool) -> None:
    loop = asyncio.get_running_loop()
    ports = []
    for k in range(1, n + 1):
        transport, _ = await loop.create_datagram_endpoint(
            lambda k=k: _CompanionSocket(k, answer), local_addr=(HOST, 0))
        transport.max_size = 2048
        ports.append(transport.get_extra_info("sockname")[1])
    print(json.dumps(ports), flush=True)
    await loop.run_in_executor(None, sys.stdin.read)  # until the benchmark closes our stdin


class Companions:
    """The companion process: N sockets, answering (lockstep, floor) or only draining (free)."""

    def __init__(self, n: int, answer: bool):
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--companion", str(n)] + ([] if answer else ["--sink"]),
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
        self.ports: list[int] = json.loads(self.proc.stdout.readline())

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=10)


# ------------------------------------------------------------------ the floor


class _FloorSocket(asyncio.DatagramProtocol):
    def __init__(self, k: int, done):
        self.mav = ml.MAVLink(None, srcSystem=k, srcComponent=1)
        self.done = done
        self.transport = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        if self.mav.parse_buffer(data):
            self.done()


async def measure_floor(companions: Companions) -> float:
    """Sim seconds per wall second of an exchange-only SITL with these companions."""
    loop = asyncio.get_running_loop()
    n = len(companions.ports)
    pending = {"left": 0}
    all_back = asyncio.Event()

    def one_back() -> None:
        pending["left"] -= 1
        if pending["left"] == 0:
            all_back.set()

    socks = []
    for k in range(1, n + 1):
        transport, proto = await loop.create_datagram_endpoint(
            lambda k=k: _FloorSocket(k, one_back), local_addr=(HOST, 0))
        socks.append(proto)
    t0 = 0.0
    for rnd in range(FLOOR_ROUNDS + 10):
        if rnd == 10:  # warmed up
            t0 = loop.time()
        all_back.clear()
        pending["left"] = n
        for proto, port in zip(socks, companions.ports):
            msg = proto.mav.named_value_float_encode(rnd * 20, b"PDENS", 1.0)
            buf = msg.pack(proto.mav)
            proto.mav.seq = (proto.mav.seq + 1) & 0xFF
            proto.transport.sendto(buf, (HOST, port))
        await all_back.wait()
    wall = loop.time() - t0
    for proto in socks:
        proto.transport.close()
    return FLOOR_ROUNDS * TICK_S / wall


# ------------------------------------------------------------------ the SITL


async def run_sitl(n: int, clock: str, companions: Companions) -> tuple[float, float]:
    """(sim seconds, wall seconds) of one in-process SITL run."""
    sc = load_scenario(SCENARIO)  # n vehicles: the paper's three, repeated 50 m further east
    uavs = tuple(replace(sc.uavs[i % sc.n_uav], start_position_ned_m=sc.uavs[i % sc.n_uav]
                         .start_position_ned_m + [0.0, 50.0 * (i // sc.n_uav), 0.0])
                 for i in range(n))
    sc = replace(sc, uavs=uavs, formation=replace(sc.formation, offsets_l_m=np.zeros((n, 3))))
    ids = tuple(range(1, n + 1))
    ports = {k: VehiclePorts(listen=0, companion=(HOST, companions.ports[k - 1]), gcs_local=0,
                             gcs=None) for k in ids}
    opts = SitlOptions(scenario=sc, system_ids=ids, ports=ports, clock=clock,
                       duration_s=SIM_SECONDS[n], physics_hz=100.0, telemetry_hz=1.0 / TICK_S,
                       bind_host=HOST, startup_timeout_s=0.01, max_datagrams_per_s=1e9)
    loop = asyncio.get_running_loop()
    async with SitlServer(opts) as server:
        t0 = loop.time()
        await server.run()
        wall = loop.time() - t0
    return server.fleet.t_s, wall


async def bench(vehicle_counts: list[int]) -> list[dict]:
    rows = []
    for n in vehicle_counts:
        sink = Companions(n, answer=False)
        answering = Companions(n, answer=True)
        try:
            floor = await measure_floor(answering)
            for clock, comp in (("free", sink), ("lockstep", answering)):
                sim, wall = await run_sitl(n, clock, comp)
                rows.append({"vehicles": n, "mode": clock, "sim_s": sim, "wall_s": wall,
                             "speed": sim / wall, "floor": floor, "ratio": sim / wall / floor})
                print(f"{n:8d}  {clock:8s}  {sim:6.1f}  {wall:7.2f}  {sim / wall:10.2f}  "
                      f"{floor:10.2f}  {sim / wall / floor:6.3f}", flush=True)
        finally:
            sink.close()
            answering.close()
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicles", type=int, nargs="+", default=[1, 10, 100],
                   choices=sorted(SIM_SECONDS), help="vehicle counts to run (default 1 10 100)")
    p.add_argument("--event-loop", choices=EVENT_LOOPS, default="asyncio",
                   help="the SITL side's event loop (default asyncio, as the README's figures; "
                        "the SITL itself runs on uvloop where installed)")
    p.add_argument("--json", type=Path, help="also write the rows to this file")
    p.add_argument("--companion", type=int, help=argparse.SUPPRESS)
    p.add_argument("--sink", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.companion:
        asyncio.run(_companion_main(args.companion, answer=not args.sink))
        return 0
    logging.basicConfig(level=logging.ERROR)  # start-up notes of the SITL are expected here
    print("sim seconds per wall second; physics 100 Hz, telemetry 50 Hz, floor = one encode + "
          "decode + UDP round trip per vehicle per 20 ms tick")
    print("vehicles  mode       sim_s   wall_s  sim/wall_s  floor       ratio")
    t0 = time.perf_counter()
    rows = runner(args.event_loop)(bench(args.vehicles))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    print(f"({time.perf_counter() - t0:.1f} s in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
