"""Several UavNodes and their vehicles in one process, on explicit time: the swarm bus passes
through the real wire (encode, MAVLink 2 frames, decode), vehicles are the SITL's model."""

from __future__ import annotations

import numpy as np

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.dialects import load
from companion.control.field import GaussianField
from companion.control.frames import WindFrame
from companion.control.params import ControlParams
from companion.node import UavNode
from companion.swarm.wire import BusDecoder, encode_group, encode_member
from companion.vehicle.telemetry import VehicleSample
from sitl import vehicle_model as vm

M = load()


class Swarm:
    def __init__(self, scenario, neighbour_timeout_s=1.0, leader_timeout_s=1.0, record=False):
        self.scenario = scenario
        self.record = record
        self.params = ControlParams.from_scenario(scenario)
        self.vparams = scenario.vehicle
        self.wind = WindFrame.from_config(scenario.wind)
        self.cloud = GaussianField.from_maxima(scenario.field.maxima, self.wind)
        u = scenario.uavs
        self.state = vm.initial_state(np.array([x.start_position_ned_m for x in u]),
                                      np.radians([x.start_heading_deg for x in u]),
                                      np.array([x.speed_mps for x in u]),
                                      wind_ned_mps=self.wind.vel_ned_mps)  # flown in the air mass
        self.n = scenario.n_uav
        self.timeouts = (neighbour_timeout_s, leader_timeout_s)
        self.nodes = {k: self._node(k) for k in range(1, self.n + 1)}
        self.codecs = {k: MavCodec(k, 191, dialect=M) for k in self.nodes}
        self.rx = MavCodec(99, 191, dialect=M)
        self.decoders = {k: BusDecoder() for k in self.nodes}
        self.inbox = {k: [] for k in self.nodes}
        self.rates = np.zeros((self.n, 3))
        self.throttle = np.full(self.n, 0.5)
        self.k = 0
        self.outputs: dict[int, list] = {k: [] for k in self.nodes}

    def _node(self, k):
        return UavNode(k, self.params, self.n, *self.timeouts, record=self.record)

    @property
    def t_s(self) -> float:
        return self.k * self.params.dt_s

    def restart(self, k):
        """A fresh daemon for UAV k (as after a crash): no memory of the mission."""
        self.nodes[k] = self._node(k)
        self.inbox[k] = []

    def sample(self, i) -> VehicleSample:
        t = self.t_s
        p = self.state.pos_ned_m[i].copy()
        return VehicleSample(int(round(t * 1000)), p, self.state.vel_ned_mps[i].copy(),
                             self.state.q_wxyz[i], self.state.R_vn[i],
                             float(self.cloud.density(self.wind.pos_from_ned(p, t))))

    def step(self, alive=None, order=None):
        """One tick: every alive node in `order` (default by id), then the vehicles. A node's
        bus datagram reaches the others at once (so later nodes in the order see it during
        this same tick, as on a real machine they may)."""
        alive = set(self.nodes) if alive is None else set(alive)
        for k in order or sorted(self.nodes):
            if k not in alive:  # its vehicle flies straight on (a loiter, roughly)
                self.rates[k - 1] = 0.0
                continue
            members, groups = self._take(k)
            out = self.nodes[k].tick(self.sample(k - 1), members, groups)
            self.outputs[k].append(out)
            msgs = [encode_member(M, out.member)] + [m for b in out.broadcasts for m in encode_group(M, b)]
            data = self.codecs[k].encode_all(msgs)
            for j in self.inbox:
                if j != k:
                    self.inbox[j].append(data)
            self.rates[k - 1], self.throttle[k - 1] = out.rates_rps, out.throttle
        cmd = vm.VehicleCommand(self.rates.copy(), self.throttle.copy())
        for _ in range(2):
            self.state = vm.step(self.state, cmd, self.vparams, self.params.dt_s / 2)
        self.k += 1

    def hear_between_ticks(self):
        """Every node hears what waits in its inbox now, for the coming tick (as a daemon in
        real time does while idle), at that tick's time as its vehicle stamps it."""
        t_s = int(round(self.t_s * 1000)) / 1000.0
        for k, node in self.nodes.items():
            members, groups = self._take(k)
            node.hear(members, groups, t_s)

    def _take(self, k):
        members, groups = [], []
        for datagram in self.inbox[k]:
            ms, gs = self.decoders[k].decode(self.rx.decode(datagram))
            members += ms
            groups += gs
        self.inbox[k] = []
        return members, groups

    def run_until(self, t_s, **kw):
        while self.t_s < t_s - 1e-9:
            self.step(**kw)
