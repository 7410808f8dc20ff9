"""All the vehicles of one SITL process and their physics, free of sockets and clocks.

    fleet = Fleet.from_options(options)
    out = fleet.start()          # telemetry at t = 0
    out = fleet.step()           # one physics step of every vehicle, then their telemetry
    out = fleet.receive(k, Link.COMPANION, datagram, addr)   # at the current sim time

`out` is a list of (system id, Link, datagram). Physics is the paper's model
(`sitl.vehicle_model`, Eq. 27-33), or the airframe that banks to turn (`sitl.banked`) when
the scenario's `[vehicle] airframe` says "banked", vectorised over the vehicles: each flies its
offboard setpoint or, when it is not in OFFBOARD, the autopilot's level loiter (`sitl.hold`,
banked through `sitl.banked.loiter_command` on that airframe). Vehicles
whose parameters differ (a PARAM_SET on one of them) are stepped in groups of equal parameters.
The sim clock is an integer count of microseconds; the run is deterministic.
"""

from __future__ import annotations

import numpy as np

from cloudtrack.geometry import euler_rpy_from_R
from cloudtrack.mavio.units import quat_from_R
from cloudtrack.sensor import SensorNoise
from sitl import banked
from sitl.cloud import ParticleCloud
from sitl.config import SitlOptions
from sitl.guard import Address
from sitl.hold import HoldTarget, loiter_command
from sitl.params import ParamTable
from sitl.routing import Link
from sitl.telemetry import VehicleSample, default_intervals_us
from sitl.vehicle_endpoint import EndpointConfig, VehicleEndpoint
from sitl.vehicle_model import VehicleCommand, VehicleState, clip_rates, initial_state, step

Output = list[tuple[int, Link, bytes]]



def _as_commanded(state: VehicleState, rates_rps: np.ndarray) -> np.ndarray:
    """The paper's airframe follows its (clipped) rates as they are."""
    return rates_rps


AIRFRAMES = {"paper": (_as_commanded, loiter_command),
             "banked": (banked.flown_rates, banked.loiter_command)}
"""Per [vehicle] airframe: the body rates it follows for commanded ones (what the physics step
obeys and the telemetry echoes), and the autopilot's hold on it."""


def link_intervals_us(options: SitlOptions, link: Link) -> dict[int, int]:
    """Default stream intervals of a link with the --rate overrides applied."""
    if link is Link.COMPANION:
        out = default_intervals_us(int(round(1e6 / options.fast_hz)), options.tick_us)
    else:
        gcs_us = int(round(1e6 / options.gcs_telemetry_hz))
        out = default_intervals_us(gcs_us, gcs_us)
    for msg_id, hz in options.rate_overrides_hz.items():
        out[msg_id] = int(round(1e6 / hz)) if hz > 0 else -1
    return out


class Fleet:
    def __init__(self, endpoints: list[VehicleEndpoint], state: VehicleState,
                 cloud: ParticleCloud, dt_us: int, airframe: str = "paper"):
        self.endpoints = endpoints
        self.by_system_id = {ep.system_id: ep for ep in endpoints}
        self.state = state
        self.cloud = cloud
        self.dt_us = dt_us
        self.t_us = 0
        n = len(endpoints)
        self._rates = np.zeros((n, 3))
        self._throttle = np.zeros(n)
        self._obeyed, self._loiter = AIRFRAMES[airframe]

    @classmethod
    def from_options(cls, options: SitlOptions) -> "Fleet":
        sc = options.scenario
        uavs = [sc.uavs[k - 1] for k in options.system_ids]
        endpoints = []
        for k, uav in zip(options.system_ids, uavs):
            cfg = EndpointConfig(
                system_id=k, home=options.home, seed=sc.run.seed, tick_us=options.tick_us,
                physics_step_us=options.dt_us,
                companion_intervals_us=link_intervals_us(options, Link.COMPANION),
                gcs_intervals_us=link_intervals_us(options, Link.GCS),
                epoch_unix_us=options.epoch_unix_us, signing=options.signing,
                sensor=SensorNoise.from_config(sc.sensor))
            params = ParamTable.from_config(sc.vehicle, sc.sensor, trim_speed_mps=uav.speed_mps)
            endpoints.append(VehicleEndpoint(cfg, params))
        state = initial_state(
            np.array([u.start_position_ned_m for u in uavs]),
            np.radians([u.start_heading_deg for u in uavs]),
            np.array([u.speed_mps for u in uavs]),
            wind_ned_mps=np.asarray(sc.wind.velocity_ned_mps, dtype=float))
        return cls(endpoints, state, ParticleCloud.from_scenario(sc), options.dt_us,
                   sc.vehicle.airframe)

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    # ------------------------------------------------------------------ stepping

    def start(self) -> Output:
        """Telemetry of the initial state (t = 0)."""
        return self._publish()

    def beacon(self) -> Output:
        """A HEARTBEAT of every vehicle to its companion, at the current sim time and without
        touching any stream or the sensor: how a companion listening with `udpin` learns where
        its vehicle is while a lockstep start waits for it."""
        samples = self._samples(np.arange(len(self.endpoints)))
        return [o for ep, smp in zip(self.endpoints, samples)
                for o in self._tag(ep.system_id, ep.beacon(smp))]

    def step(self) -> Output:
        """Advance every vehicle by one physics step and publish what is due."""
        self._command()
        groups = self._param_groups()
        if len(groups) == 1:
            vp = groups[0][1]
            self._rates = self._obeyed(self.state, clip_rates(self._rates, vp.omega_max_rps))
            self.state = step(self.state, VehicleCommand(self._rates, self._throttle), vp,
                              self.dt_us * 1e-6)
        else:
            pos, R, V = (self.state.pos_ned_m.copy(), self.state.R_vn.copy(),
                         self.state.speed_mps.copy())
            wind = self.state.wind_ned_mps
            for idx, vp in groups:
                sub = VehicleState(pos[idx], R[idx], V[idx], wind[idx])
                self._rates[idx] = self._obeyed(sub, clip_rates(self._rates[idx], vp.omega_max_rps))
                new = step(sub, VehicleCommand(self._rates[idx], self._throttle[idx]), vp,
                           self.dt_us * 1e-6)
                pos[idx], R[idx], V[idx] = new.pos_ned_m, new.R_vn, new.speed_mps
            self.state = VehicleState(pos, R, V, wind)
        self.t_us += self.dt_us
        return self._publish()

    def repeat_tick(self, system_id: int) -> Output:
        """Vehicle `system_id`'s tick telemetry to its companion again (lockstep resend)."""
        return self._tag(system_id, self.by_system_id[system_id].repeat_tick())

    def receive(self, system_id: int, link: Link, datagram: bytes, source: Address) -> Output:
        """A datagram from `source` for vehicle `system_id` at the current sim time."""
        ep = self.by_system_id[system_id]
        return self._tag(system_id, ep.receive(link, datagram, source, self.t_us))

    def receive_messages(self, system_id: int, link: Link, msgs: list,
                         source: Address) -> Output:
        """Messages decoded by the vehicle's own link codec (`endpoint.codecs[link]`)."""
        ep = self.by_system_id[system_id]
        return self._tag(system_id, ep.receive_messages(link, msgs, source, self.t_us))

    # ------------------------------------------------------------------ internals

    @staticmethod
    def _tag(system_id: int, out: list[tuple[Link, bytes]]) -> Output:
        return [(system_id, link, data) for link, data in out]

    def _command(self) -> None:
        """Rates and throttle of every vehicle for the coming step."""
        holding = []
        for i, ep in enumerate(self.endpoints):
            sp = ep.command()
            if sp is None:
                holding.append(i)
            else:
                self._rates[i] = sp.rates_rps
                self._throttle[i] = sp.throttle
        if not holding:
            return
        idx = np.array(holding)
        targets = np.array([self.endpoints[i].hold_target() for i in holding])
        thrust = np.array([self.endpoints[i].params["CT_THR_ACC"] for i in holding])
        drag = np.array([self.endpoints[i].params["CT_DRAG_K"] for i in holding])
        sub = self.state.rows(idx)
        cmd = self._loiter(sub, HoldTarget(targets[:, 0], targets[:, 1], targets[:, 2]),
                             thrust, drag)
        self._rates[idx] = cmd.rates_rps
        self._throttle[idx] = cmd.throttle

    def _param_groups(self):
        """(indices, VehicleConfig) of the vehicles that share parameters."""
        groups: dict = {}
        for i, ep in enumerate(self.endpoints):
            groups.setdefault(ep.params.vehicle_params(), []).append(i)
        return [(np.array(idx), vp) for vp, idx in groups.items()]

    def _samples(self, idx: np.ndarray) -> list[VehicleSample]:
        """Samples of the vehicles `idx` at the current time."""
        s = self.state
        t = self.t_us
        R = s.R_vn[idx]
        cols = zip(s.pos_ned_m[idx].tolist(), s.vel_ned_mps[idx].tolist(),
                   quat_from_R(R).tolist(), euler_rpy_from_R(R).tolist(),
                   self._rates[idx].tolist(), self._throttle[idx].tolist(),
                   s.speed_mps[idx].tolist(),
                   self.cloud.density(s.pos_ned_m[idx], self.t_s).tolist())
        return [VehicleSample(t, tuple(p), tuple(v), tuple(q), tuple(e), tuple(w), th, V, d)
                for p, v, q, e, w, th, V, d in cols]

    def _publish(self) -> Output:
        """Step the endpoints that have something to do now (most steps: all or none)."""
        t = self.t_us
        due = [i for i, ep in enumerate(self.endpoints) if ep.next_event_us <= t]
        if not due:
            return []
        out: Output = []
        for i, sample in zip(due, self._samples(np.array(due))):
            ep = self.endpoints[i]
            for link, data in ep.step(sample):
                out.append((ep.system_id, link, data))
        return out
