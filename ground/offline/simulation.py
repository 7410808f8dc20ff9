"""The offline simulation: the laws of companion.control closed around the SITL's vehicle model
in one process, no MAVLink and no sockets (for tests, tuning and batch runs). The vehicles fly in
the scenario's wind as the SITL's do (sitl.vehicle_model: airspeed vector plus wind).

It imports both packages, which never import each other (DESIGN.md): the laws through
`companion.control.tick` — the very chain each daemon runs — and the mission orchestration
through `companion.control.orchestration`, the one each leader node runs; the airframe the
scenario's `[vehicle] airframe` names through `sitl.banked.airframe_model` (the SITL's models),
flown with the rate encoder the daemon picks for it (`companion.control.encoders`).
Everything is vectorised over the UAVs; groups (a formation and its virtual leader) are few and
looped over.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from cloudtrack.sensor import SensorNoise
from companion.control import mission
from companion.control.avoidance import closest_pair, neighbours_all_pairs
from companion.control.encoders import ENCODER_OF_AIRFRAME, RateEncoder, encoder_for
from companion.control.field import GaussianField
from companion.control.frames import WindFrame
from companion.control.orchestration import advance_group, first_leader
from companion.control.sample_window import SampleWindow, add_samples
from companion.control.speed_loop import SpeedLoopState
from companion.control.group_gradient import sample_window
from companion.control.params import ControlParams
from companion.control.tick import (
    Obstacles,
    OwnState,
    follower_tick,
    formation_targets,
    holding_rings,
)
from ground.report.record import HolderRecord, RunRecord
from sitl import vehicle_model
from sitl.banked import airframe_model

log = logging.getLogger("ground.offline")

PHYSICS_SUBSTEPS = 2
"""Vehicle-model steps per control step (the SITL runs physics at twice the telemetry rate)."""


@dataclass
class OfflineRun:
    """What a run produced: the record for the report and the mission's events."""

    record: RunRecord
    events: list[mission.MissionEvent] = field(default_factory=list)
    groups: tuple[mission.GroupState, ...] = ()
    min_separation_physics_m: float = math.inf
    """The smallest distance of any pair at any physics step (the record is at the control rate)."""
    min_separation_physics_pair: tuple[int, int] | None = None
    """The UAV ids of that pair (None: fewer than two UAVs)."""
    min_separation_physics_t_s: float = math.nan
    """When, s."""
    safety_active_ticks: int = 0
    """Follower ticks at which the safety filter changed the command (its onsets of being
    unable to keep d_s are the record's `unsafe_events`)."""


Progress = Callable[[float, tuple[mission.GroupState, ...], int], None]
"""progress(t_s, groups, n_found): called about once per sim-time percent."""


def simulate(scenario: Any, progress: Progress | None = None, encoder: str | None = None,
             end_after_last_hold_s: float | None = None) -> OfflineRun:
    """Fly `scenario` (cloudtrack.scenario.Scenario) for its run.duration_s. `encoder`: the rate
    encoder (one of companion.control.encoders.ENCODERS, the daemon's `--encoder`); default
    the one the daemon picks for the scenario's airframe. `end_after_last_hold_s`: end the run
    this long after the mission's M-th hold, M the scenario's number of maxima (the mission is
    done; a sweep's worlds, ground.sweep.outcome), else at run.duration_s; what was flown until
    then is exactly what the whole run flies until then."""
    params = ControlParams.from_scenario(scenario)
    model = airframe_model(scenario.vehicle.airframe, scenario.vehicle)
    rate_encoder = encoder_for(encoder or ENCODER_OF_AIRFRAME[scenario.vehicle.airframe],
                               scenario.vehicle.omega_max_rps)
    wind = WindFrame.from_config(scenario.wind)
    cloud = GaussianField.from_maxima(scenario.field.maxima, wind)
    rng = np.random.default_rng(scenario.run.seed)
    sensor = SensorNoise.from_config(scenario.sensor)
    n = scenario.n_uav
    ids = np.arange(1, n + 1)
    uav_ids = ids.tolist()  # the same ids as Python ints, for the per-UAV dictionaries
    dt = params.dt_s
    n_steps = int(round(scenario.run.duration_s / dt))

    state = vehicle_model.initial_state(
        np.array([u.start_position_ned_m for u in scenario.uavs]),
        np.radians([u.start_heading_deg for u in scenario.uavs]),
        np.array([u.speed_mps for u in scenario.uavs]),
        wind_ned_mps=wind.vel_ned_mps,
    )
    speed_state = SpeedLoopState.initial(state.speed_mps)
    groups = list(mission.initial_groups(n))
    first = groups[0].members[0]
    leaders = {groups[0].group_id: first_leader(first, state.pos_ned_m[first - 1],
                                                state.vel_ned_mps[first - 1], 0.0, params)}
    window: SampleWindow | None = None
    if params.truth is None:
        window = sample_window(params, n)
    acc_prev = np.zeros((n, 3))
    offsets_of: dict[tuple[bool, ...], np.ndarray] = {}
    holders: list[HolderRecord] = []
    events: list[mission.MissionEvent] = []
    formed_t: float | None = None

    t_rec = np.zeros(n_steps + 1)
    pos_rec = np.zeros((n_steps + 1, n, 3))
    pos_rec[0] = state.pos_ned_m
    closest = _Closest.start(state.pos_ned_m)
    active_ticks, unsafe_events = 0, 0
    unsafe_prev = np.zeros(n, dtype=bool)
    wall0 = time.perf_counter()
    report_every = max(1, n_steps // 100)

    n_maxima = len(scenario.field.maxima)
    for k in range(n_steps):
        t = k * dt
        if (end_after_last_hold_s is not None and 0 < n_maxima <= len(holders)
                and t >= holders[n_maxima - 1].t_found_s + end_after_last_hold_s):
            t_rec, pos_rec = t_rec[:k + 1], pos_rec[:k + 1]
            break
        own = _own(state, rate_encoder)
        if window is not None:
            pos_w = wind.pos_from_ned(own.pos_ned_m, t)
            window = add_samples(window, t, pos_w, sensor.read(cloud.density(pos_w), rng), ids)

        group_of = {m: g for g in groups for m in g.members}
        holding = tuple(group_of[u].phase is mission.Phase.HOLD for u in uav_ids)
        if holding not in offsets_of:  # the holders change a few times a mission
            offsets_of[holding] = params.offsets_for(ids, np.array(holding))
        target = formation_targets([leaders[group_of[u].group_id] for u in uav_ids], offsets_of[holding], wind)
        dp = own.pos_ned_m - target.pos_ned_m
        err = np.sqrt(np.add.reduce(dp * dp, axis=1))  # |p - p_d| per UAV, as np.linalg.norm

        states = dict(zip(uav_ids, zip(own.pos_ned_m, own.vel_ned_mps)))  # rows of UAVs 1..n
        advances = [advance_group(g, leaders[g.group_id], {u: err[u - 1] for u in g.members}, t,
                                  params, window, states=states) for g in groups]
        for adv in advances:
            events.extend(adv.events)
            for ev in adv.events:
                log.info("t=%.1f s %s", ev.t_s, ev.text)
                if ev.kind == "hold":
                    holders.append(HolderRecord(ev.uav, ev.patch.center_w_m, ev.t_s))
            for s in (adv.remaining, *adv.split):
                leaders[s.group.group_id] = s.leader
        groups = [a.remaining.group for a in advances] + [s.group for a in advances for s in a.split]
        if formed_t is None and any(a.formed for a in advances):
            formed_t = t

        obs = Obstacles(*neighbours_all_pairs(own.pos_ned_m, own.vel_ned_mps, acc_prev))
        rings = holding_rings(ids, groups, params, t)
        cmd, speed_state = follower_tick(own, target, obs, speed_state, params, rings)
        if cmd.safety is not None:
            active_ticks += int(cmd.safety.active.sum())
            unsafe_events += int((cmd.safety.unsafe & ~unsafe_prev).sum())
            unsafe_prev = cmd.safety.unsafe
        acc_prev = cmd.acc_achieved_ned_mps2
        rates = rate_encoder.body_rates(t, own.air_vel_ned_mps, state.R_vn, own.speed_mps,
                                        cmd.body.rates_rps)
        command = vehicle_model.VehicleCommand(rates, cmd.throttle)
        for sub in range(PHYSICS_SUBSTEPS):
            state = model.step(state, command, dt / PHYSICS_SUBSTEPS)
            closest.update(state.pos_ned_m, t + (sub + 1) * dt / PHYSICS_SUBSTEPS)
        t_rec[k + 1] = (k + 1) * dt
        pos_rec[k + 1] = state.pos_ned_m
        if progress is not None and (k + 1) % report_every == 0:
            progress(t_rec[k + 1], tuple(groups), len(holders))

    record = RunRecord.for_scenario(scenario, t_rec, pos_rec, ids, holders, formed_t,
                                    time.perf_counter() - wall0, unsafe_events)
    pair = None if closest.i < 0 else (int(ids[closest.i]), int(ids[closest.j]))
    return OfflineRun(record, events, tuple(groups), closest.dist_m, pair, closest.t_s,
                      active_ticks)


@dataclass
class _Closest:
    """The closest pair so far at the physics rate: distance, rows i < j, time."""

    dist_m: float
    i: int
    j: int
    t_s: float

    @classmethod
    def start(cls, pos_ned_m: np.ndarray) -> "_Closest":
        c = cls(math.inf, -1, -1, math.nan)
        c.update(pos_ned_m, 0.0)
        return c

    def update(self, pos_ned_m: np.ndarray, t_s: float) -> None:
        d, i, j = closest_pair(pos_ned_m)
        if d < self.dist_m:
            self.dist_m, self.i, self.j, self.t_s = d, i, j, float(t_s)


def _own(state: vehicle_model.VehicleState, encoder: RateEncoder) -> OwnState:
    """The followers' states as a daemon measures them (ground velocity, attitude, the
    scenario's wind), in the velocity frame the encoder gives Eq. (34)."""
    return OwnState.flying(state.pos_ned_m, state.vel_ned_mps, state.R_vn, state.wind_ned_mps, encoder)
