"""A swarm in one process over a seeded lossy network: CompanionCores (companion.core) and the
SITL's pure fleet (sitl.fleet) exchange their real datagrams (MAVLink 2 frames, both links and
the bus) through `LossyNet`, which drops each with a probability and delays the rest, all on
explicit time. The clock is the sim's (real time at speed 1: the cores' wall time is the sim
time), advanced one physics step at a time; nothing sleeps and a seed gives one run.

Tests may import both sides; companion and sitl never import each other.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.scenario import Scenario, load_scenario
from cloudtrack.wire import BUS_PORT_BASE, COMPANION_PORT_BASE, parse_formed, parse_hold
from companion.config import build_config
from companion.core import CompanionCore
from companion.transmit import ToVehicle
from sitl.config import SitlOptions, plan_ports
from sitl.fleet import Fleet
from sitl.routing import Link


@dataclass
class LossyNet:
    """Every datagram lost with probability `loss`, else delivered delay_s +- jitter_s later
    (uniform), in arrival order; ties in the order sent."""

    seed: int
    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    sent: int = 0
    lost: int = 0
    _rng: np.random.Generator = field(init=False)
    _queue: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def send(self, to: tuple, data: bytes, now_s: float) -> None:
        self.sent += 1
        if self._rng.random() < self.loss:
            self.lost += 1
            return
        delay = max(0.0, self.delay_s + self._rng.uniform(-self.jitter_s, self.jitter_s))
        heapq.heappush(self._queue, (now_s + delay, self.sent, to, data))

    def due(self, now_s: float):
        """The datagrams that have arrived by now_s, one by one (a delivery may send more)."""
        while self._queue and self._queue[0][0] <= now_s + 1e-12:
            _, _, to, data = heapq.heappop(self._queue)
            yield to, data


def realtime(scenario_path: Path, tmp_path: Path) -> Path:
    """The scenario on the real-time clock at speed 1."""
    text = scenario_path.read_text().replace('clock = "lockstep"', 'clock = "realtime"')
    out = tmp_path / f"{scenario_path.stem}-realtime.toml"
    out.write_text(text)
    return out


class LossySwarm:
    """Cores 1..n and their vehicles; `run_until(t_s)`; what the ground station saw."""

    def __init__(self, scenario_path: Path, net: LossyNet, start_s: dict[int, float] | None = None,
                 kill_s: dict[int, float] | None = None, mission_epoch_s: float | None = None):
        """`mission_epoch_s`: the SITL's epoch and every daemon's --mission-epoch (None: the
        daemons take the vehicles' boot time as mission time)."""
        self.scenario: Scenario = load_scenario(scenario_path)
        n = self.scenario.n_uav
        ids = tuple(range(1, n + 1))
        epoch_us = 0 if mission_epoch_s is None else int(round(mission_epoch_s * 1e6))
        self.fleet = Fleet.from_options(SitlOptions(self.scenario, ids, plan_ports(ids),
                                                    clock="realtime", duration_s=math.inf,
                                                    epoch_unix_us=epoch_us))
        self.net = net
        self.start_s = start_s or {k: 0.0 for k in ids}
        """When each daemon comes up (sim time)."""
        self.kill_s = kill_s or {}
        """When a daemon dies (kill -9: it sends nothing more, its vehicle fails safe)."""
        self.killed: set[int] = set()
        self.cores: dict[int, CompanionCore] = {}
        self._configs = {k: build_config({
            "scenario": str(scenario_path), "uav": k, "arm": True, "mission_epoch": mission_epoch_s,
            "bus_peer": [f"127.0.0.1:{BUS_PORT_BASE + j - 1}" for j in ids if j != k]})
            for k in ids}
        self.gcs = MavCodec(255, 190)
        self.holds: dict[int, str] = {}
        """UAV -> its first ct:hold line the ground station got."""
        self.hold_copies = 0
        self.formed_t_s: float | None = None
        self.setpoints = 0
        self.nonfinite_setpoints = 0
        self.min_separation_m = math.inf
        self.min_to_dead_m = math.inf
        """Closest approach of any UAV to a killed one's vehicle (its failsafe loiter), since
        the kill."""
        self._reader = MavCodec(250, 191)
        self._route(self.fleet.start())

    @property
    def t_s(self) -> float:
        return self.fleet.t_s

    def run_until(self, t_s: float) -> None:
        while self.t_s < t_s - 1e-9:
            now = self.t_s
            for k, at in self.kill_s.items():
                if k in self.cores and now >= at:
                    del self.cores[k]
                    self.killed.add(k)
            for k, at in self.start_s.items():
                if k not in self.cores and k not in self.killed and now >= at:
                    self.cores[k] = core = CompanionCore(self._configs[k], unix_time_s=1.8e9)
                    self._transmit(k, core.start(now), now)
            for to, data in self.net.due(now):
                self._deliver(to, data, now)
            for k, core in self.cores.items():
                while (at := core.next_timer_s) is not None and at <= now:
                    self._transmit(k, core.timer(now), now)
            self._route(self.fleet.step())
            p = self.fleet.state.pos_ned_m
            d = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(len(p), 1)]
            if d.size:
                self.min_separation_m = min(self.min_separation_m, float(d.min()))
            for k in self.killed:
                others = np.delete(p, k - 1, axis=0)
                to_dead = float(np.linalg.norm(others - p[k - 1], axis=1).min())
                self.min_to_dead_m = min(self.min_to_dead_m, to_dead)

    def _route(self, out) -> None:
        for sysid, link, data in out:
            self.net.send(("companion", sysid) if link is Link.COMPANION else ("gcs",), data, self.t_s)

    def _deliver(self, to: tuple, data: bytes, now: float) -> None:
        kind = to[0]
        if kind == "companion":
            core = self.cores.get(to[1])
            if core is not None:
                self._transmit(to[1], core.vehicle_datagram(data, now), now)
        elif kind == "bus":
            core = self.cores.get(to[1])
            if core is not None:
                core.bus_datagram(data, now)
        elif kind == "vehicle":
            # each companion from an address of its own, as over UDP (the SITL binds it)
            source = ("127.0.0.1", COMPANION_PORT_BASE + to[1] - 1)
            self._route(self.fleet.receive(to[1], Link.COMPANION, data, source))
        else:
            self._ground_station(data)

    def _transmit(self, k: int, out, now: float) -> None:
        for d in out:
            if type(d) is ToVehicle:
                for msg in self._reader.decode(b"".join(d.frames)):
                    if msg.get_type() == "SET_ATTITUDE_TARGET":
                        self.setpoints += 1
                        if not all(map(math.isfinite, (msg.body_roll_rate, msg.body_pitch_rate,
                                                       msg.body_yaw_rate, msg.thrust))):
                            self.nonfinite_setpoints += 1
                self.net.send(("vehicle", k), b"".join(d.frames), now)
            else:
                self.net.send(("bus", d.peer[1] - BUS_PORT_BASE + 1), d.data, now)

    def _ground_station(self, data: bytes) -> None:
        for msg in self.gcs.decode(data):
            if msg.get_type() != "STATUSTEXT":
                continue
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            hold = parse_hold(text)
            if hold is not None:
                self.hold_copies += 1
                self.holds.setdefault(hold.uav, text)
            formed = parse_formed(text)
            if formed is not None and self.formed_t_s is None:
                self.formed_t_s = formed
