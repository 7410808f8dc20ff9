#!/usr/bin/env python3
"""Benchmark of one control tick's wire path, in process (no sockets read, no other processes).

Per message, pymavlink's bare `MAVLink.decode` (the baseline) beside `MavCodec.decode`; then what
a daemon does per tick: its 9 neighbours' CT_MEMBER_STATE datagrams decoded into MemberStates
(the swarm bus's codec and BusDecoder), the vehicle's 3 telemetry datagrams from the UDP
endpoint's `datagram_received` through the vehicle link to the TickAssembler, and the setpoint
and bus state encoded. Each figure is the minimum over repeats of the mean time per call.

    .venv/bin/python scripts/bench_wire.py [--repeats 7] [--number 2000]
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from cloudtrack.mavio.codec import MavCodec  # noqa: E402
from cloudtrack.mavio.dialects import load  # noqa: E402
from cloudtrack.mavio.flood import TokenBucket  # noqa: E402
from companion.link.address import UdpIn  # noqa: E402
from companion.link.vehicle_link import VehicleLink  # noqa: E402
from companion.swarm.wire import BusDecoder, MemberState, encode_member  # noqa: E402
from companion.vehicle.flavour import flavour_for  # noqa: E402
from companion.vehicle.telemetry import TickAssembler  # noqa: E402

M = load()
NEIGHBOURS = 9
OWN, VEHICLE, COMPANION = 1, 1, 191


def per_call_us(f: Callable[[], object], number: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            f()
        best = min(best, (time.perf_counter() - t0) / number)
    return best * 1e6


def member(k: int, t_ms: int) -> MemberState:
    v = np.array([16.0, 0.1 * k, 0.0])
    return MemberState(k, t_ms, np.array([-300.0 + k, 40.0 * k, -100.0]), v, np.array([0.0, 0.3, 0.0]),
                       3.2, float("nan"), 0, k == 1)


def telemetry(vehicle: MavCodec, t_ms: int) -> list[bytes]:
    """One tick of what the SITL sends its companion, one datagram per message."""
    m = vehicle.mav
    return [vehicle.encode(m.attitude_quaternion_encode(t_ms, 0.99, 0.01, 0.02, 0.1, 0.0, 0.0, 0.1)),
            vehicle.encode(m.local_position_ned_encode(t_ms, -300.0, 40.0, -100.0, 16.0, 0.1, 0.0)),
            vehicle.encode(m.named_value_float_encode(t_ms, b"PDENS", 3.25))]


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--number", type=int, default=2000)
    a = ap.parse_args()
    run = lambda f: per_call_us(f, a.number, a.repeats)  # noqa: E731

    vehicle = MavCodec(OWN, VEHICLE, dialect=M)
    bus_datagrams = [MavCodec(k, COMPANION, dialect=M).encode(encode_member(M, member(k, 1000)))
                     for k in range(2, 2 + NEIGHBOURS)]
    frames = {"CT_MEMBER_STATE": bus_datagrams[0]}
    frames.update(zip(("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT"),
                      telemetry(vehicle, 1000)))
    print("decode one message, us        pymavlink  MavCodec")
    bare, codec = M.MAVLink(None), MavCodec(OWN, COMPANION, dialect=M)
    for name, frame in frames.items():
        print(f"  {name:26s} {run(lambda: bare.decode(bytearray(frame))):9.2f} "
              f"{run(lambda: codec.decode(frame)):9.2f}")

    bus_codec, decoder = MavCodec(OWN, COMPANION, dialect=M), BusDecoder()
    def bus_tick() -> None:
        for d in bus_datagrams:
            decoder.decode(bus_codec.decode(d))
    print(f"per tick, us\n  {NEIGHBOURS} bus datagrams -> MemberStates  {run(bus_tick):8.2f}")

    ticks = iter([telemetry(vehicle, 1000 + 20 * i) for i in range(a.number * a.repeats + 1)])
    assembler = TickAssembler()
    link = VehicleLink(UdpIn("127.0.0.1", 0), MavCodec(OWN, COMPANION, dialect=M),
                       lambda msgs: [assembler.add(m, 0.0) for m in msgs], vehicle_sysid=OWN)
    await link.open()
    endpoint, sender = link._transport._endpoint, ("127.0.0.1", 14580)
    endpoint._bucket = TokenBucket(1e12, 1e12)  # as costly, but this burst is not a flood
    def telemetry_tick() -> None:
        for d in next(ticks):
            endpoint.datagram_received(d, sender)
    print(f"  3 telemetry datagrams -> sample    {run(telemetry_tick):8.2f}")
    assert assembler.counters.ticks == a.number * a.repeats

    flavour, own, rates = flavour_for("px4", M, OWN), member(OWN, 1000), np.array([0.0, 0.01, 0.1])
    level = np.array([1.0, 0.0, 0.0, 0.0])
    print(f"  setpoint encoded                   "
          f"{run(lambda: link.codec.encode(flavour.setpoint(1000, rates, 0.6, level, np.array([12.0, 0.0, 0.0])))):8.2f}")
    print(f"  member state encoded               "
          f"{run(lambda: bus_codec.encode_all([encode_member(M, own)])):8.2f}")
    link.close()


if __name__ == "__main__":
    asyncio.run(main())
