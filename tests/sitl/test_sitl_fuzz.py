"""Bad input on the wire: 10^4 random and mutated datagrams, and a flood. The vehicle must keep
flying and serving good traffic, and count every drop under its reason, in a log line and a
STATUSTEXT."""

from __future__ import annotations

import asyncio
import struct

import numpy as np
from conftest import RawClient, TickAnswerer
from pymavlink.dialects.v20 import common as ml

from sitl.routing import Link

PER_CATEGORY = 1000
N_MUTATED = 4000
BATCH = 100


def _unknown_msgid_frame(seq: int) -> bytes:
    payload = bytes(range(8))
    header = struct.pack("<BBBBBBB", 0xFD, len(payload), 0, 0, seq & 0xFF, 255, 190)
    return header + (0xF0F0F0).to_bytes(3, "little") + payload + b"\x12\x34"


def _crafted(client: RawClient, rng: np.random.Generator) -> dict[str, list[bytes]]:
    """Datagrams that must each be dropped exactly once, under a known reason."""
    good = [client.pack(client.mav.param_request_read_encode(1, 1, b"CT_DRAG_K", -1))
            for _ in range(PER_CATEGORY)]
    bad_crc = []
    for f in good:
        g = bytearray(f)
        g[10 + int(rng.integers(0, len(f) - 12))] ^= 0x55  # a payload byte
        bad_crc.append(bytes(g))
    truncated = [f[:len(f) - int(rng.integers(1, len(f)))] for f in good]
    garbage = []
    for _ in range(PER_CATEGORY):
        g = rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
        first = g[0] if g[0] not in (0xFD, 0xFE) else 0x00
        garbage.append(bytes([first]) + g[1:])
    # half for another system (sent on the ground-station link), half for a component of this
    # system that does not exist (sent on the companion link)
    mis_targeted = [client.pack(client.mav.param_request_read_encode(
        42 if i < PER_CATEGORY // 2 else 1, 1 if i < PER_CATEGORY // 2 else 77, b"CT_DRAG_K", -1))
        for i in range(PER_CATEGORY)]
    unknown = [_unknown_msgid_frame(i) for i in range(PER_CATEGORY)]
    impostor = ml.MAVLink(None, srcSystem=1, srcComponent=1)  # claims to be the vehicle itself
    echo = [impostor.heartbeat_encode(1, 12, 0, 0, 0).pack(impostor) for _ in range(PER_CATEGORY)]
    return {"bad_crc": bad_crc, "truncated": truncated, "malformed": garbage,
            "mis_targeted": mis_targeted, "unknown_msgid": unknown, "echo": echo}


def _mutated(client: RawClient, rng: np.random.Generator) -> list[bytes]:
    """Valid frames of several kinds with 1-4 bytes changed (always to a different value)."""
    m = client.mav
    seeds = [m.heartbeat_encode(6, 8, 0, 0, 0), m.param_request_list_encode(1, 1),
             m.command_long_encode(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
             m.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0.5, 1.0),
             m.param_set_encode(1, 1, b"CT_OMEGA_MAX", 0.01, ml.MAV_PARAM_TYPE_REAL32)]
    out = []
    for i in range(N_MUTATED):
        f = bytearray(client.pack(seeds[i % len(seeds)]))
        for pos in rng.choice(len(f), size=int(rng.integers(1, 5)), replace=False):
            f[pos] ^= int(rng.integers(1, 256))
        out.append(bytes(f))
    return out


async def _deliver(sitl, sender: RawClient, k: int, link: Link, datagrams: list[bytes],
                   through=None) -> None:
    """Send in batches, each only once the vehicle has read the one before (no kernel drops):
    `through()` counts what it has read (default its drop count, for bad datagrams: each is
    counted at least once. Not the link's datagrams received there: the companion link also
    carries the answerer's good setpoints, which reached that count first and let the counts
    be read one fuzzed datagram early)."""
    counters = sitl.endpoint(k).counters
    through = through or counters.total
    addr = sitl.address(k, link)
    for i in range(0, len(datagrams), BATCH):
        target = through() + len(datagrams[i:i + BATCH])
        for d in datagrams[i:i + BATCH]:
            sender.send_raw(d, addr)
        async with asyncio.timeout(5):
            while through() < target:
                await asyncio.sleep(0.001)


def _statustexts(client: RawClient) -> list[str]:
    """STATUSTEXT messages with MAVLink 2 chunks joined."""
    texts, chunks = [], {}
    for m in client.of_type("STATUSTEXT"):
        if m.id == 0:
            texts.append(m.text)
            continue
        chunks.setdefault(m.id, []).append(m.text)
        if len(m.text) < 50:
            texts.append("".join(chunks.pop(m.id)))
    return texts


async def test_ten_thousand_bad_datagrams_are_dropped_counted_and_do_not_stop_the_vehicle(start_sitl):
    # Given a vehicle in lockstep with its companion, flood protection out of the way
    sitl = await start_sitl(max_datagrams_per_s=1e9)
    answerer = TickAnswerer(sitl.companions[1], 1, lambda t: (0.0, 0.0, 0.0, 0.5))
    fuzzer = await RawClient.open(255, 190)
    rng = np.random.default_rng(0)
    crafted = _crafted(fuzzer, rng)
    mutated = _mutated(fuzzer, rng)
    ep = sitl.endpoint(1)
    try:
        await sitl.gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT")
        # When 10^4 bad datagrams arrive on both links while the vehicle flies
        for reason, datagrams in crafted.items():
            await _deliver(sitl, fuzzer, 1, Link.GCS, datagrams[: PER_CATEGORY // 2])
            await _deliver(sitl, fuzzer, 1, Link.COMPANION, datagrams[PER_CATEGORY // 2:])
        crafted_counts = ep.counters.as_dict()
        before_mutated = ep.counters.total()
        await _deliver(sitl, fuzzer, 1, Link.GCS, mutated[: N_MUTATED // 2])
        await _deliver(sitl, fuzzer, 1, Link.COMPANION, mutated[N_MUTATED // 2:])
    finally:
        fuzzer.close()
    # Then each crafted datagram was counted once under its reason
    assert crafted_counts == {**{r: 0 for r in crafted_counts}, **{r: PER_CATEGORY for r in crafted}}
    # and every mutated one at least once (its CRC or framing gave it away)
    assert ep.counters.total() - before_mutated >= N_MUTATED
    assert ep.setpoints_refused == 0 and ep.params["CT_OMEGA_MAX"] == 0.7
    assert not ep.modes.armed
    # And the vehicle still serves good traffic on both links and its clock still runs
    ticks = len(answerer.ticks)
    gcs = sitl.gcs
    n = len(gcs.messages)
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"CT_DRAG_K", -1), sitl.address(1, Link.GCS))
    value = await gcs.wait_for(lambda m: m.get_type() == "PARAM_VALUE", since=n)
    assert value.param_id == "CT_DRAG_K"
    await sitl.companions[1].wait_for(lambda m: len(answerer.ticks) > ticks + 50)
    # And the drops are reported as they stand, on the wire
    expected = f"Dropped: {ep.counters}; setpoints refused: 0"
    await gcs.wait_for(lambda m: expected in _statustexts(gcs), timeout_s=10)
    assert ep.counters.bad_crc > 0 and ep.counters.truncated > 0 and ep.counters.malformed > 0


async def test_a_flood_is_cut_at_the_configured_rate_and_the_link_recovers(start_sitl):
    sitl = await start_sitl(clock="realtime", max_datagrams_per_s=200.0, flood_burst=100.0)
    gcs = sitl.gcs
    heartbeats = [gcs.pack(gcs.mav.heartbeat_encode(6, 8, 0, 0, 0)) for _ in range(3000)]
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    link = sitl.server.links[1, Link.GCS]  # good heartbeats: read, not dropped, below the rate
    await _deliver(sitl, gcs, 1, Link.GCS, heartbeats, through=lambda: link.datagrams_received)
    elapsed = loop.time() - t0
    flood = sitl.endpoint(1).counters.flood
    # at most burst + rate * elapsed datagrams got through
    assert flood >= len(heartbeats) - (100 + 200 * elapsed)
    # the other link was never affected, and this one serves again once the flood stops
    companion = sitl.companions[1]
    n = len(companion.messages)
    companion.send(companion.mav.param_request_read_encode(1, 1, b"CT_DRAG_K", -1),
                   sitl.address(1, Link.COMPANION))
    await companion.wait_for(lambda m: m.get_type() == "PARAM_VALUE", since=n)
    n = len(gcs.messages)
    async with asyncio.timeout(5):
        while not gcs.of_type("PARAM_VALUE", since=n):
            gcs.send(gcs.mav.param_request_read_encode(1, 1, b"CT_DRAG_K", -1),
                     sitl.address(1, Link.GCS))
            await asyncio.sleep(0.05)
