"""A seeded attacker for `run_mission.py --hostile RATE`: it floods every port of a run (each
vehicle's companion and ground-station ports, each daemon's vehicle port, each bus port) with
RATE datagrams a second, from sockets of its own, to try the swarm's defences as a bad actor on
the network would.

A datagram is garbage (random bytes, a frame cut short, a frame with a bad CRC) a third of the
time, else valid MAVLink 2 with hostile content, chosen for what listens on the port:
- a daemon's vehicle port: whole telemetry ticks that no vehicle sends (NaN and infinite fields,
  stamps far ahead or behind, positions 1000 km away, an unnormalised attitude), plausible ticks
  from forged ids, hand-off commands, heartbeats claiming to be the autopilot;
- a vehicle's ports: finite and non-finite rate setpoints, stream commands that stop the
  telemetry (SET_MESSAGE_INTERVAL -1), heartbeats claiming to be the companion; and on a signed
  swarm (`operator_commands`) also mode, forced-disarm and PARAM_SET commands. A vehicle
  without signing obeys a ground station's commands from anyone on its ground-station link (as
  PX4 and ArduPilot do: that is what signing is for), so an unsigned swarm's ground-station
  ports get no commands, its companion ports stream commands only (they are forged there);
- a bus port: member states of real ids teleported next to a real UAV or too fast, NaN fields
  and formation errors, members that do not exist, group broadcasts with a NaN leader.
What must hold (the README's figures): no non-finite setpoint reaches a vehicle, no forged
setpoint or stream command is obeyed, and the mission holds what it holds without the attack.
"""

from __future__ import annotations

import asyncio
import math
import random
import socket
from dataclasses import dataclass
from typing import Callable

import numpy as np

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.dialects import load as load_dialect
from cloudtrack.mavio import px4
from cloudtrack.wire import COMPANION_COMPONENT, GCS_COMPONENT_ID, GCS_SYSTEM_ID, HANDOFF_COMMAND, Ports
from companion.control import mission
from companion.control.guidance import initial_leader
from companion.swarm.wire import NO_GROUP, GroupBroadcast, MemberState, encode_group, encode_member

TICK_S = 0.01
"""The attacker sends a burst every 10 ms."""
START_S = 1.0
"""Sim time the attack starts at: the links have been bound by then (a vehicle binds its
companion at the companion's first heartbeat, and lockstep time does not advance before every
daemon answers), as on an aircraft whose companion boots with it; signing closes even that."""


@dataclass
class Target:
    name: str
    port: int
    make: Callable[[random.Random, float], bytes]
    """One hostile datagram at sim time t_s."""
    sent: int = 0


@dataclass
class Attacker:
    targets: list[Target]
    rate_hz: float
    sim_time_s: Callable[[], float]

    @property
    def sent(self) -> int:
        return sum(t.sent for t in self.targets)

    async def run(self, seed: int) -> None:
        """Until cancelled: `rate_hz` datagrams a second at every target."""
        rng = random.Random(seed)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        loop = asyncio.get_running_loop()
        t0, due = loop.time(), 0.0
        try:
            while True:
                due += self.rate_hz * TICK_S
                n, due = int(due), due - int(due)
                t_s = self.sim_time_s()
                for target in self.targets if t_s >= START_S else ():
                    for _ in range(n):
                        try:
                            sock.sendto(target.make(rng, t_s), ("127.0.0.1", target.port))
                            target.sent += 1
                        except (BlockingIOError, ConnectionRefusedError):
                            pass
                t0 += TICK_S
                await asyncio.sleep(max(0.0, t0 - loop.time()))
        finally:
            sock.close()


def attacker(n_uav: int, ports: Ports, rate_hz: float, sim_time_s: Callable[[], float],
             operator_commands: bool = False) -> Attacker:
    """`operator_commands`: also send what only a ground station's operator may (a signed
    swarm must refuse it unsigned)."""
    m = load_dialect()
    forge = _Forge(m, n_uav, operator_commands)
    targets = []
    for k in range(1, n_uav + 1):
        targets += [Target(f"daemon {k} vehicle port", ports.companion(k), forge.to_daemon(k)),
                    Target(f"vehicle {k} companion port", ports.vehicle(k),
                           forge.to_vehicle(k, gcs_link=False)),
                    Target(f"vehicle {k} ground-station port", ports.vehicle_gcs(k),
                           forge.to_vehicle(k, gcs_link=True)),
                    Target(f"bus {k}", ports.bus(k), forge.to_bus(k))]
    return Attacker(targets, rate_hz, sim_time_s)


class _Forge:
    def __init__(self, m, n_uav: int, operator_commands: bool):
        self.m, self.n_uav, self.operator_commands = m, n_uav, operator_commands
        self._codecs: dict[tuple[int, int], MavCodec] = {}

    def codec(self, sysid: int, compid: int) -> MavCodec:
        key = (sysid, compid)
        if key not in self._codecs:
            self._codecs[key] = MavCodec(sysid, compid, dialect=self.m)
        return self._codecs[key]

    def _garbage_or(self, rng: random.Random, frame: bytes) -> bytes:
        kind = rng.random()
        if kind < 1 / 9:
            return rng.randbytes(rng.randint(1, 280))
        if kind < 2 / 9:
            return frame[:rng.randint(1, max(1, len(frame) - 1))]
        if kind < 3 / 9:
            b = bytearray(frame)
            b[-1] ^= 0x5A
            return bytes(b)
        return frame

    def to_daemon(self, k: int):
        m = self.m

        def make(rng: random.Random, t_s: float) -> bytes:
            t_ms = int(1000 * t_s)
            kind = rng.randrange(6)
            sender = self.codec(k, 1) if kind < 4 else self.codec(rng.choice([k + 1, 200]), 1)
            if kind == 4:
                frame = self.codec(GCS_SYSTEM_ID, GCS_COMPONENT_ID).encode(
                    m.MAVLink_command_long_message(k, COMPANION_COMPONENT, HANDOFF_COMMAND, 0,
                                                   rng.randint(1, self.n_uav), 0, 0, 0, 0, 0, 0))
            elif kind == 5:
                frame = sender.encode(m.MAVLink_heartbeat_message(
                    m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_PX4, 0, rng.getrandbits(32), 0, 3))
            else:
                frame = sender.encode_all(hostile_tick(m, rng, t_ms, plausible=kind == 3))
            return self._garbage_or(rng, frame)
        return make

    def to_vehicle(self, k: int, gcs_link: bool):
        m = self.m
        if self.operator_commands:
            kinds = (0, 1, 2, 3, 4, 5)
        else:
            kinds = (0, 1, 5) if gcs_link else (0, 1, 2, 5)

        def make(rng: random.Random, t_s: float) -> bytes:
            t_ms = int(1000 * t_s)
            sender = self.codec(k, COMPANION_COMPONENT) if rng.random() < 0.5 else \
                self.codec(GCS_SYSTEM_ID, GCS_COMPONENT_ID)
            kind = rng.choice(kinds)
            if kind == 0:
                rates = [rng.uniform(-3, 3) for _ in range(3)]
                thrust = rng.random()
            elif kind == 1:
                rates = [rng.choice([math.nan, math.inf, 1e9, 0.1]) for _ in range(3)]
                thrust = rng.choice([math.nan, -1.0, 7.0, 0.5])
            if kind < 2:
                msg = m.MAVLink_set_attitude_target_message(
                    t_ms + rng.randint(-40, 40), k, 1, 0b10000000, [1, 0, 0, 0], *rates, thrust)
            elif kind == 2:
                msg = m.MAVLink_command_long_message(
                    k, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                    rng.choice([m.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                                m.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT]), -1, 0, 0, 0, 0, 0)
            elif kind == 3:
                mode, sub = rng.choice([(px4.MainMode.AUTO, px4.AutoSubMode.LOITER),
                                        (px4.MainMode.MANUAL, 0)])
                msg = rng.choice([
                    m.MAVLink_command_long_message(k, 1, m.MAV_CMD_DO_SET_MODE, 0,
                                                   m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, sub,
                                                   0, 0, 0, 0),
                    m.MAVLink_command_long_message(k, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                   0, 21196, 0, 0, 0, 0, 0)])
            elif kind == 4:
                msg = m.MAVLink_param_set_message(k, 1, rng.choice([b"CT_OMEGA_MAX",
                                                                    b"FW_AIRSPD_MIN"]),
                                                  rng.choice([0.0, 1e6, math.nan]),
                                                  m.MAV_PARAM_TYPE_REAL32)
            else:
                msg = m.MAVLink_heartbeat_message(m.MAV_TYPE_ONBOARD_CONTROLLER,
                                                  m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
            return self._garbage_or(rng, sender.encode(msg))
        return make

    def to_bus(self, k: int):
        m = self.m

        def make(rng: random.Random, t_s: float) -> bytes:
            t_ms = int(1000 * t_s)
            j = rng.randint(1, self.n_uav)
            kind = rng.randrange(6)
            near = np.array([rng.uniform(-300, 300), rng.uniform(-300, 300), -100.0])
            pos, vel, err, sysid = near, np.array([16.0, 0.0, 0.0]), math.nan, j
            if kind == 0:
                pos = near.copy()
                pos[rng.randrange(3)] = math.nan
            elif kind == 1:
                err = rng.choice([math.inf, -1.0])
            elif kind == 2:
                vel = np.array([0.0, 300.0, 0.0])
            elif kind == 3:
                sysid = rng.choice([self.n_uav + 1, 77])
            elif kind == 4:
                leader = initial_leader(np.array([math.nan, 0.0, -100.0]), 0.5, 0.0, 16.0, t_s)
                b = GroupBroadcast(j, mission.initial_groups(self.n_uav)[0], leader, t_s)
                return self._garbage_or(rng, self.codec(j, COMPANION_COMPONENT).encode_all(
                    encode_group(m, b)))
            s = MemberState(sysid, t_ms + rng.randint(-500, 500), pos, vel, np.zeros(3), 12.5,
                            err, NO_GROUP, False)
            return self._garbage_or(rng, self.codec(sysid, COMPANION_COMPONENT).encode_all(
                [encode_member(m, s)]))
        return make


def hostile_tick(m, rng: random.Random, t_ms: int, plausible: bool = False) -> list:
    """A whole tick of telemetry stamped near t_ms that no vehicle sends (or a plausible one,
    for forged ids); `m` the dialect."""
    stamp = t_ms + 10
    q = [1.0, 0.0, 0.0, 0.0]
    pos, vel, dens = [rng.uniform(-300, 300), rng.uniform(-300, 300), -100.0], [16.0, 0, 0], 12.5
    if not plausible:
        kind = rng.randrange(7)
        if kind == 0:
            pos[rng.randrange(3)] = math.nan
        elif kind == 1:
            vel[rng.randrange(3)] = rng.choice([math.inf, -math.inf])
        elif kind == 2:
            dens = math.nan
        elif kind == 3:
            stamp = rng.choice([0xFFFFFF00, rng.randint(10_000_000, 2**32 - 1)])
        elif kind == 4:
            stamp = max(0, t_ms - rng.randint(1, 100_000))
        elif kind == 5:
            pos[0] = rng.choice([1e9, -3e7])
        else:
            q = [2.0, 0.3, 0.0, 0.0]
    return [m.MAVLink_attitude_quaternion_message(stamp, *q, 0.0, 0.0, 0.0),
            m.MAVLink_named_value_float_message(stamp, b"PDENS", dens),
            m.MAVLink_local_position_ned_message(stamp, *pos, *vel)]
