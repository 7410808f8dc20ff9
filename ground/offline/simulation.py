"""The offline simulation: the laws of companion.control closed around the SITL's vehicle model
in one process, no MAVLink and no sockets (for tests, tuning and batch runs).

It imports both packages, which never import each other (DESIGN.md): the laws through
`companion.control.tick` — the very chain each daemon runs — and the airframe through
`sitl.vehicle_model`. Everything is vectorised over the UAVs; groups (a formation and its
virtual leader) are few and looped over.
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
from companion.control.avoidance import neighbours_all_pairs
from companion.control.estimation import SampleWindow, add_samples
from companion.control.field import GaussianField
from companion.control.frames import WindFrame
from companion.control.leader import LeaderState
from companion.control.speed_loop import SpeedLoopState
from companion.control.tick import (
    ControlParams,
    Obstacles,
    OwnState,
    follower_tick,
    formation_targets,
    group_tick,
    leader_from_vehicle,
    sample_window,
)
from ground.report.record import HolderRecord, RunRecord
from sitl import vehicle_model

log = logging.getLogger("ground.offline")

PHYSICS_SUBSTEPS = 2
"""Vehicle-model steps per control step (the SITL runs physics at twice the telemetry rate)."""


@dataclass
class OfflineRun:
    """What a run produced: the record for the report and the mission's events."""

    record: RunRecord
    events: list[mission.MissionEvent] = field(default_factory=list)
    groups: tuple[mission.GroupState, ...] = ()


Progress = Callable[[float, tuple[mission.GroupState, ...], int], None]
"""progress(t_s, groups, n_found): called about once per sim-time percent."""


def _first_leader(own: OwnState, params: ControlParams, members: tuple[int, ...]) -> LeaderState:
    """The initial virtual leader: where the first UAV's formation offset puts it."""
    i = members[0] - 1
    leader = leader_from_vehicle(own.pos_ned_m[i], own.vel_ned_mps[i], 0.0, params)
    offset_w = leader.R_lw() @ params.offsets_l_m[i]
    return LeaderState(**{**leader.__dict__, "pos_w_m": leader.pos_w_m - offset_w})


def simulate(scenario: Any, progress: Progress | None = None) -> OfflineRun:
    """Fly `scenario` (cloudtrack.scenario.Scenario) for its run.duration_s."""
    params = ControlParams.from_scenario(scenario)
    vparams = vehicle_model.VehicleParams.from_config(scenario.vehicle)
    wind = WindFrame.from_config(scenario.wind)
    cloud = GaussianField.from_maxima(scenario.field.maxima, wind)
    rng = np.random.default_rng(scenario.run.seed)
    sensor = SensorNoise.from_config(scenario.sensor)
    n = scenario.n_uav
    ids = np.arange(1, n + 1)
    dt = params.dt_s
    n_steps = int(round(scenario.run.duration_s / dt))

    state = vehicle_model.initial_state(
        np.array([u.start_position_ned_m for u in scenario.uavs]),
        np.radians([u.start_heading_deg for u in scenario.uavs]),
        np.array([u.speed_mps for u in scenario.uavs]),
    )
    speed_state = SpeedLoopState.initial(state.speed_mps)
    groups = list(mission.initial_groups(n))
    leaders = {groups[0].group_id: _first_leader(_own(state), params, groups[0].members)}
    window: SampleWindow | None = None
    if params.truth is None:
        window = sample_window(params, n)
    acc_prev = np.zeros((n, 3))
    holders: list[HolderRecord] = []
    events: list[mission.MissionEvent] = []
    formed_t: float | None = None

    t_rec = np.zeros(n_steps + 1)
    pos_rec = np.zeros((n_steps + 1, n, 3))
    pos_rec[0] = state.pos_ned_m
    wall0 = time.perf_counter()
    report_every = max(1, n_steps // 100)

    for k in range(n_steps):
        t = k * dt
        own = _own(state)
        if window is not None:
            pos_w = wind.pos_from_ned(own.pos_ned_m, t)
            window = add_samples(window, t, pos_w, sensor.read(cloud.density(pos_w), rng), ids)

        group_of = {m: g for g in groups for m in g.members}
        is_holder = np.array([group_of[u].phase is mission.Phase.HOLD for u in ids])
        offsets = params.offsets_for(ids, is_holder)
        target = formation_targets([leaders[group_of[u].group_id] for u in ids], offsets, wind)
        err = np.linalg.norm(own.pos_ned_m - target.pos_ned_m, axis=1)

        next_groups: list[mission.GroupState] = []
        queue = list(groups)
        while queue:
            g = queue.pop(0)
            members = np.asarray(g.members) - 1
            gt = group_tick(g, leaders[g.group_id], float(err[members].max()), params, window)
            events.extend(gt.step.events)
            for ev in gt.step.events:
                log.info("t=%.1f s %s", ev.t_s, ev.text)
                if ev.kind == "hold":
                    holders.append(HolderRecord(ev.uav, ev.patch.center_w_m, ev.t_s))
            remaining, *split = gt.step.groups
            next_groups.append(remaining)
            leaders[remaining.group_id] = gt.leader
            for new in split:  # a holder: its own leader from its own state, ticked now
                i = new.members[0] - 1
                leaders[new.group_id] = leader_from_vehicle(own.pos_ned_m[i], own.vel_ned_mps[i], t, params)
                queue.append(new)
        groups = next_groups
        if formed_t is None and len(groups) == 1 and err.max() < params.mission.converge_tol_m:
            formed_t = t

        obs = Obstacles(*neighbours_all_pairs(own.pos_ned_m, own.vel_ned_mps, acc_prev))
        cmd, speed_state = follower_tick(own, target, obs, speed_state, params)
        acc_prev = cmd.acc_achieved_ned_mps2
        command = vehicle_model.VehicleCommand(cmd.body.rates_rps, cmd.throttle)
        for _ in range(PHYSICS_SUBSTEPS):
            state = vehicle_model.step(state, command, vparams, dt / PHYSICS_SUBSTEPS)
        t_rec[k + 1] = (k + 1) * dt
        pos_rec[k + 1] = state.pos_ned_m
        if progress is not None and (k + 1) % report_every == 0:
            progress(t_rec[k + 1], tuple(groups), len(holders))

    record = RunRecord.for_scenario(scenario, t_rec, pos_rec, ids, holders, formed_t,
                                    time.perf_counter() - wall0)
    return OfflineRun(record, events, tuple(groups))


def _own(state: vehicle_model.VehicleState) -> OwnState:
    return OwnState(state.pos_ned_m, state.vel_ned_mps, state.R_vn, state.speed_mps)
