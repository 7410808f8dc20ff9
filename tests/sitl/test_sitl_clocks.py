"""Lockstep (deterministic, waits for companions, gives up on dead ones), real time, and
several vehicles in one process, over real UDP with raw pymavlink clients."""

from __future__ import annotations

import asyncio
import math

from cloudtrack.mavio.dialect import mavlink

from conftest import TickAnswerer, arm_msg, mode_msg

from sitl.clock import Presence
from sitl.routing import Link

OFFBOARD_MAIN = 6
HOLD_MODE = (4 << 16) | (3 << 24)


def _scripted_setpoints(t_ms: int) -> tuple[float, float, float, float]:
    return (0.05 * math.sin(t_ms / 700), 0.1 * math.cos(t_ms / 300), 0.3, 0.4 + 0.3 * math.sin(t_ms / 500))


def first_copies(datagrams: list[bytes]) -> list[tuple[int, bytes]]:
    """Every message of the datagrams as (id, payload), each only where it first came: a tick
    resent after a late answer (the lockstep resend) repeats its messages with new sequence
    numbers, and when that happens depends on the machine's load, not on the sim."""
    parser = mavlink.MAVLink(None)
    msgs = [m for d in datagrams for m in parser.parse_buffer(d) or []]
    return list(dict.fromkeys((m.get_msgId(), bytes(m.get_payload())) for m in msgs))


async def _lockstep_run(start_sitl, seed: int) -> tuple[list[bytes], list[bytes]]:
    sitl = await start_sitl(seed=seed, duration_s=3.0)
    c = sitl.companions[1]
    TickAnswerer(c, 1, _scripted_setpoints,
                 script={100: [arm_msg(c, 1)], 200: [mode_msg(c, 1, OFFBOARD_MAIN)],
                         1500: [c.mav.param_set_encode(1, 1, b"CT_SENS_NOISE", 2.0, 9)]})
    async with asyncio.timeout(15):
        await sitl.task
    return c.datagrams, sitl.gcs.datagrams


async def test_two_lockstep_runs_with_one_seed_and_one_setpoint_sequence_are_byte_identical(start_sitl):
    companion_a, gcs_a = await _lockstep_run(start_sitl, seed=7)
    companion_b, gcs_b = await _lockstep_run(start_sitl, seed=7)
    assert len(companion_a) > 150  # 3 s of 50 Hz ticks
    assert first_copies(companion_a) == first_copies(companion_b)
    assert gcs_a == gcs_b


async def test_another_seed_gives_other_sensor_readings(start_sitl):
    companion_a, _ = await _lockstep_run(start_sitl, seed=7)
    companion_b, _ = await _lockstep_run(start_sitl, seed=8)
    a, b = first_copies(companion_a), first_copies(companion_b)
    assert len(a) == len(b)
    assert a != b


async def test_a_companion_that_stops_answering_is_given_up_and_its_vehicle_fails_safe(start_sitl):
    # Given a vehicle in OFFBOARD whose companion answers every tick until 2 s, then goes quiet
    sitl = await start_sitl(answer_timeout_s=0.2)
    c = sitl.companions[1]
    quiet = (2000, 4000)
    answerer = TickAnswerer(
        c, 1, lambda t: None if quiet[0] < t < quiet[1] else (0.0, 0.0, 0.2, 0.6),
        script={100: [arm_msg(c, 1)], 200: [mode_msg(c, 1, OFFBOARD_MAIN)]})
    # Then the sim goes on without it (it would take 20 s of wall time waiting 0.2 s a tick)
    await c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms >= 3900,
                     timeout_s=5)
    # And the vehicle left OFFBOARD for the hold setpoint_timeout (0.5 s) after the last setpoint
    failsafe = await c.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == HOLD_MODE
                                and m.system_status == 5)  # MAV_STATE_CRITICAL
    i = c.messages.index(failsafe)
    before = [m.time_boot_ms for m in c.messages[:i] if m.get_type() == "LOCAL_POSITION_NED"][-1]
    after = next(m.time_boot_ms for m in c.messages[i:] if m.get_type() == "LOCAL_POSITION_NED")
    assert (before, after) == (quiet[0] + 500, quiet[0] + 520)
    assert any(m.get_type() == "STATUSTEXT" and m.text.startswith("Failsafe") for m in c.messages[i - 3:])
    # And once it answers again it is waited for again
    await c.wait_for(lambda m: len(answerer.ticks) and answerer.ticks[-1] > quiet[1] + 100)
    assert sitl.server.gate.presence[1] is Presence.PRESENT


async def test_several_vehicles_have_their_own_ids_and_ports_and_obey_only_their_own_setpoints(start_sitl):
    sitl = await start_sitl((1, 2, 3))
    c1, c2, c3 = (sitl.companions[k] for k in (1, 2, 3))
    # companion 1 also tries to steer vehicle 2 and to arm vehicle 3, through vehicle 1
    stray = {t: [c1.mav.set_attitude_target_encode(t, 2, 1, 128, [1, 0, 0, 0], 0, 0, -0.5, 1.0),
                 arm_msg(c1, 3)] for t in range(0, 2000, 100)}
    TickAnswerer(c1, 1, lambda t: (0.0, 0.0, 0.6, 0.5), script=stray)
    TickAnswerer(c2, 2, lambda t: (0.0, 0.0, 0.3, 0.6),
                 script={100: [arm_msg(c2, 2)], 200: [mode_msg(c2, 2, OFFBOARD_MAIN)]})
    TickAnswerer(c3, 3, lambda t: (0.0, 0.0, 0.6, 0.5))
    await c3.wait_for(lambda m: m.get_type() == "ATTITUDE_TARGET" and m.time_boot_ms >= 2000)
    ports = [sitl.server.local_port(k, link) for k in (1, 2, 3) for link in Link]
    assert len(set(ports)) == 6
    for k, c in sitl.companions.items():
        from_vehicles = {m.get_srcSystem() for m in c.messages if m.get_srcComponent() == 1}
        assert from_vehicles == {k}
    late = {k: [m for m in c.of_type("ATTITUDE_TARGET") if m.time_boot_ms >= 1000]
            for k, c in sitl.companions.items()}
    assert {round(m.body_yaw_rate, 6) for m in late[2]} == {0.3}
    for k in (1, 3):  # still in their hold: a 100 m loiter at 16 m/s
        assert max(abs(m.body_yaw_rate - 0.16) for m in late[k]) < 0.01
    hb3 = [m for m in c3.of_type("HEARTBEAT") if m.get_srcSystem() == 3]
    assert hb3 and not any(m.base_mode & 128 for m in hb3)


async def test_realtime_clock_paces_sim_time_at_the_speedup(start_sitl):
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    sitl = await start_sitl(clock="realtime", speedup=4.0, duration_s=1.0)
    async with asyncio.timeout(10):
        await sitl.task
    wall = loop.time() - t0
    c = sitl.companions[1]
    await c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms == 1000)
    assert wall >= 1.0 / 4.0  # never ahead of the wall clock times the speed-up


async def test_lockstep_waits_at_start_for_a_companion_that_starts_late(start_sitl):
    sitl = await start_sitl(hello=False, startup_timeout_s=5.0)
    c = sitl.companions[1]
    await asyncio.sleep(0.5)  # the daemon is slow to start: it answers nothing yet
    # the vehicle has not started without it: it only says it is there (HEARTBEATs, so that a
    # companion listening with udpin can answer), no telemetry yet
    heard = [m for d in c.datagrams for m in mavlink.MAVLink(None).parse_buffer(d) or []]
    assert len(heard) >= 2 and {m.get_type() for m in heard} == {"HEARTBEAT"}
    answerer = TickAnswerer(c, 1, lambda t: (0.0, 0.0, 0.0, 0.5))
    c.send(c.mav.heartbeat_encode(18, 8, 0, 0, 0), sitl.address(1, Link.COMPANION))
    await c.wait_for(lambda m: len(set(answerer.ticks)) >= 50)
    ticks = list(dict.fromkeys(answerer.ticks))  # a tick resent after a late answer comes twice
    assert ticks[:50] == list(range(0, 1000, 20))  # it joined from t = 0
    assert sitl.server.gate.presence[1] is Presence.PRESENT
