"""One mission orchestration: how a group and its virtual leader advance by one tick, the same
for the daemon's leader node (companion.node) and the offline simulation (ground.offline).

- `first_leader`: the mission's first virtual leader, where the starting UAV's formation offset
  puts it (p_l = p_f - R_l^w p_{l,f}^l, Eq. 8 solved for the leader), flying where that UAV
  flies.
- `advance_group`: `group_tick` (the mission step and the leader's step) and the hand-off's
  split. A holder split off gets a leader of its own, started from its own vehicle state
  (`leader_from_vehicle`, so nothing jumps) and flown with formation offset 0
  (`ControlParams.offsets_for`), and is ticked in the same tick, so that it comes out at t + dt
  like the remaining group's. The caller gives the states it has: the offline simulation has
  every UAV's; a leader node has only its own, and a holder it has no state of comes out
  without a leader, for the holder's own node to start the same way when it takes its group
  over.
- `formed`: the formation has *formed* (the `ct:formed` status text, `converged_t_s` in a
  run's summary) at the first tick at which the mission's first group, before any hand-off,
  has every member present, each within `converge_tol_m` of its desired position |p - p_d|
  (Eq. 8). It is a property of the formation, not of the mission: the mission's own
  convergence (companion.control.mission) further asks the maximum estimates to agree for
  `converge_time_s`. "Present" is what makes it mean the same on both sides: offline every UAV
  is; a leader node counts the members whose states are fresh, so that a formation missing a
  UAV is not reported formed. (The offline simulation used to ask for "one group only", the
  node for "the first group before any release"; before the first hand-off these are the same
  group, and after it neither holds, so no run's formed time changes.)

Pure: no I/O, no clock; time comes as an argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Mapping

import numpy as np

from companion.control import mission
from companion.control.leader import LeaderState
from companion.control.params import ControlParams
from companion.control.sample_window import SampleWindow
from companion.control.tick import group_tick, leader_from_vehicle

VehicleStates = Mapping[int, tuple[np.ndarray, np.ndarray]]
"""UAV id -> (pos_ned_m (3,), vel_ned_mps (3,)) at the tick's time."""


@dataclass(frozen=True)
class Successor:
    group: mission.GroupState
    leader: LeaderState | None
    """Its leader at t + dt; None: a holder whose state the caller does not have (its own node
    starts its leader from that state: `leader_from_vehicle`)."""


@dataclass(frozen=True)
class GroupAdvance:
    remaining: Successor
    """The group itself, after a hand-off the searchers; its leader is always known."""
    split: tuple[Successor, ...]
    """The holders split off at this tick, each a group of its own."""
    events: tuple[mission.MissionEvent, ...]
    formed: bool
    """The group counted as formed at this tick (`formed`, before its mission step)."""


def first_leader(uav: int, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, t_s: float,
                 params: ControlParams) -> LeaderState:
    """The mission's first virtual leader, from the state of UAV `uav` (module docstring)."""
    leader = leader_from_vehicle(pos_ned_m, vel_ned_mps, t_s, params)
    offset_w = leader.R_lw() @ params.offsets_l_m[uav - 1]
    return replace(leader, pos_w_m=leader.pos_w_m - offset_w)


def group_error(errors_m: Mapping[int, float]) -> float:
    """The group's formation error: max over the members given of their finite |p - p_d|;
    a member's NaN (it flies no leader yet) or any other non-finite value is left out, so that
    one member's bad state cannot hold up its group's convergence. Infinite when none is
    finite."""
    return max((e for e in errors_m.values() if math.isfinite(e)), default=math.inf)


def formed(group: mission.GroupState, errors_m: Mapping[int, float], params: ControlParams) -> bool:
    """The formed rule (module docstring): `errors_m` holds |p - p_d| of the members present,
    every member's finite."""
    return (group.group_id == mission.FIRST_GROUP_ID and group.releases == 0
            and all(m in errors_m and math.isfinite(errors_m[m]) for m in group.members)
            and group_error(errors_m) < params.mission.converge_tol_m)


def advance_group(group: mission.GroupState, leader: LeaderState, errors_m: Mapping[int, float],
                  t_s: float, params: ControlParams, window: SampleWindow | None,
                  handoff_request: int | None = None,
                  states: VehicleStates | None = None) -> GroupAdvance:
    """One tick of `group`, whose leader is `leader`, at time t_s.

    errors_m: |p - p_d| (m) of the members present (at least one); the mission converges on
    them (a missing UAV does not hold it up) and names its holder among them. states: the
    vehicle states the caller has, for the holders' own leaders."""
    is_formed = formed(group, errors_m, params)
    gt = group_tick(group, leader, group_error(errors_m), params, window, handoff_request,
                    frozenset(errors_m))
    remaining, *split = gt.step.groups
    events = list(gt.step.events)
    holders = []
    for new in split:
        holder = new.members[0]
        if states is None or holder not in states:
            holders.append(Successor(new, None))
            continue
        pos, vel = states[holder]
        own = group_tick(new, leader_from_vehicle(pos, vel, t_s, params),
                         group_error({holder: errors_m.get(holder, math.inf)}), params, window)
        events += own.step.events
        holders.append(Successor(own.step.groups[0], own.leader))
    return GroupAdvance(Successor(remaining, gt.leader), tuple(holders), tuple(events), is_formed)
